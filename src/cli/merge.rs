//! `bdpm merge`: shards of one render, added into one snapshot (`shard.rs`).

use super::{canonical_output, check_writable, commit_all, parse_roi, prepare_text};
use crate::noise::{Accum, RegionStats};
use crate::output::shard::{open_state, state_path, ShardInfo};
use crate::render::{Integrator, Renderer, Schedule, Settings};
use anyhow::{bail, Result};
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Args, Clone, Debug)]
pub struct MergeArgs {
    /// The shards' EXRs, as `render --first-iteration K --out SHARD.exr` wrote them (each
    /// with its `SHARD.exr.state` beside it).
    #[arg(required = true, num_args = 1..)]
    pub shards: Vec<PathBuf>,
    /// The merged snapshot (its state file is written beside it, so merges can be merged).
    #[arg(long)]
    pub out: PathBuf,
    /// Write a JSON summary: the merged iterations and the region statistics.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Region for the statistics: X0,Y0,X1,Y1 in pixels (X1, Y1 exclusive).
    #[arg(long, value_parser = parse_roi, allow_hyphen_values = true)]
    pub roi: Option<[u32; 4]>,
    /// How the EXR is compressed (lossless every way; as `render --compression`).
    #[arg(long, value_enum, default_value = "none")]
    pub compression: crate::output::exr::ExrCompression,
    /// Worker threads for the statistics (default: all cores).
    #[arg(long, allow_negative_numbers = true, value_parser = super::whole::<usize, 1, 1024>)]
    pub threads: Option<usize>,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

/// The JSON summary of a merge.
#[derive(Serialize)]
pub struct MergeSummary {
    pub shards: Vec<PathBuf>,
    #[serde(flatten)]
    pub info: ShardInfo,
    /// Iterations held, over all shards.
    pub iteration_count: u64,
    pub mean_rgb: [f64; 3],
    pub roi: [u32; 4],
    pub roi_stats: RegionStats,
}

/// Settings equal to the shards' (what the derived quantities read).
fn settings_of(info: &ShardInfo, shown: &str) -> Result<Settings> {
    let integrator = match info.integrator.as_str() {
        "bdpm" => Integrator::Bdpm,
        "path" => Integrator::Path,
        other => bail!("{shown}: unknown integrator {other:?}"),
    };
    let estimator = super::parse_estimator(&info.estimator)
        .map_err(|e| anyhow::anyhow!("{shown}: estimator {:?}: {e}", info.estimator))?;
    let schedule = match info.components.as_str() {
        "every" => Schedule::Every,
        "thinned" => Schedule::Thinned,
        other => bail!("{shown}: unknown component schedule {other:?}"),
    };
    Ok(Settings {
        nf: info.nf,
        nb: info.nb,
        // Shards render at a uniform NB (render refuses --first-iteration with --nb-map).
        nb_map: None,
        radius: info.radius,
        diffuse_depth: info.diffuse_depth,
        max_length: info.max_length,
        seed: info.seed,
        integrator,
        estimator,
        stats: info.stats,
        schedule,
    })
}

/// Merge per the arguments; returns what the merged state holds.
pub fn run(a: &MergeArgs) -> Result<ShardInfo> {
    // Long: the merge's checks and steps in order (outputs, shards, states, identity, the sum,
    // outputs committed together).
    super::check_threads(a.threads)?;
    if matches!(
        crate::output::atomic::target(&a.out)?,
        crate::output::atomic::Target::Stream(_)
    ) {
        bail!(
            "--out {}: the merge is written with its state file beside it, so --out must be a file",
            a.out.display()
        );
    }
    let out_state = state_path(&a.out);
    let mut outputs = vec![
        ("--out", a.out.clone()),
        ("the state file beside --out", out_state),
    ];
    if let Some(s) = &a.summary {
        if !a.quiet {
            super::note_text_output("--summary", s, "JSON");
        }
        outputs.push(("--summary", s.clone()));
    }
    let flagged: Vec<(&str, &std::path::Path)> =
        outputs.iter().map(|(f, p)| (*f, p.as_path())).collect();
    super::check_outputs(&flagged)?;
    for (flag, p) in &outputs {
        let key = canonical_output(p);
        for shard in &a.shards {
            if key == canonical_output(shard) || key == canonical_output(&state_path(shard)) {
                bail!(
                    "{flag} {} is one of the shards being merged ({}): write the merge elsewhere",
                    p.display(),
                    shard.display()
                );
            }
        }
        check_writable(p)?;
    }
    for (k, p) in a.shards.iter().enumerate() {
        if p.to_string_lossy().ends_with(".state") {
            bail!("{}: name the shard's EXR, not its state file", p.display());
        }
        if let Some(q) = a.shards[..k]
            .iter()
            .find(|q| canonical_output(q) == canonical_output(p))
        {
            bail!("{} is given twice (as {} too)", p.display(), q.display());
        }
    }
    // Every header first: a mismatch is refused before any pixel is read. (Each file is
    // opened again for its pixels: a merge of many shards holds one open at a time.)
    let mut merged: Option<ShardInfo> = None;
    let first_name = a.shards[0].display().to_string();
    for (k, p) in a.shards.iter().enumerate() {
        let r = open_state(p)?;
        crate::output::shard::check_run(p, &r.info)?;
        let name = p.display().to_string();
        if let Some(m) = &mut merged {
            let before = if k == 1 {
                first_name.clone()
            } else {
                "the shards before it".to_string()
            };
            if let Some(why) = m.mismatch(&before, &r.info, &name) {
                bail!("{why}");
            }
            m.absorb(&r.info);
        } else {
            merged = Some(r.info.clone());
        }
    }
    let Some(mut info) = merged else {
        bail!("no shards given");
    };
    // The merge is a run of its own: its EXR and state file carry a new identity.
    info.run = crate::output::shard::new_run_id();
    if info.count() == 0 {
        bail!("{first_name}: the shards hold no iterations");
    }
    let (w, h) = (info.width, info.height);
    let roi = super::region_of(a.roi, w, h)?;
    let pool = crate::render::thread_pool(a.threads, |_| {})?;
    let mut accum = Accum::try_new(w as usize * h as usize)?;
    for shard in &a.shards {
        let mut overflow = None;
        open_state(shard)?.for_each(|p, x| {
            if !accum.merge(p, &x) || !crate::output::shard::finite(accum.pixel(p)) {
                overflow.get_or_insert(p);
            }
        })?;
        if let Some(p) = overflow {
            bail!(
                "{}: pixel {p}'s sums or counts overflow when added to the shards before it",
                shard.display()
            );
        }
        if let Some(sig) = super::interrupted() {
            bail!(
                "interrupted by {}: nothing written",
                super::signal_name(sig)
            );
        }
    }
    accum.compact();
    let scene = crate::scene::Scene::placeholder(&info.scene, w, h)?;
    let first = info.iterations.first().map_or(0, |r| r[0]);
    let settings = settings_of(&info, &first_name)?;
    let r = Renderer::from_accum(Arc::new(scene), settings, accum, first, info.count())?;
    let ranges =
        exr::prelude::AttributeValue::Text(exr::prelude::Text::from(info.ranges_text().as_str()));
    let mut pending = vec![pool.install(|| {
        crate::output::exr::prepare_snapshot(
            &r,
            &a.out,
            info.seconds,
            Vec::new(),
            vec![
                ("iteration_ranges".to_string(), ranges),
                crate::output::shard::run_attribute(&info.run),
            ],
            a.compression,
        )
    })?];
    pending.push(crate::output::shard::prepare_state(
        &outputs[1].1,
        &info,
        &r.accum,
    )?);
    if let Some(p) = &a.summary {
        let summary = MergeSummary {
            shards: a.shards.clone(),
            info: info.clone(),
            iteration_count: info.count(),
            mean_rgb: r.mean_rgb(),
            roi,
            roi_stats: pool.install(|| r.region(roi)),
        };
        pending.push(prepare_text(p, &serde_json::to_string_pretty(&summary)?)?);
    }
    commit_all(pending)?;
    Ok(info)
}
