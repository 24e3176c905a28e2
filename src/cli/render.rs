//! `bdpm render`: the render, its outputs and the region table.

use super::*;
use anyhow::Context;

/// Render per the arguments; returns the renderer and the summary (used by tests too).
pub fn render(a: &RenderArgs) -> Result<(Renderer, Summary)> {
    // Long: the command's steps in the order they must run (checks, scene, settings,
    // iterations, analysis, outputs prepared, then committed together), each a few lines; the
    // outputs commit atomically at the end, so the steps share the pending list.
    let entered = Instant::now();
    let mut outside = Outside::default();
    let mut outputs: Vec<(&str, &Path)> = Vec::new();
    if let Some(p) = &a.out {
        outputs.push(("--out", p));
    }
    if let Some(p) = &a.summary {
        outputs.push(("--summary", p));
    }
    let state = match (a.first_iteration, &a.out) {
        (None, _) => None,
        (Some(_), None) => bail!("--first-iteration renders a shard: give --out SHARD.exr (its state file is written beside it)"),
        (Some(_), Some(out)) => {
            if matches!(crate::output::atomic::target(out)?, crate::output::atomic::Target::Stream(_)) {
                bail!("--first-iteration needs --out to be a file (its state file is written beside it), not {}", out.display());
            }
            if a.nb_map.is_some() {
                bail!("--first-iteration renders shards at a uniform NB: the state file does not hold an NB map (drop --nb-map or render the map in one run)");
            }
            // The first iteration's range is Renderer::start_at's to check.
            Some(crate::output::shard::state_path(out))
        }
    };
    if let Some(p) = &state {
        outputs.push(("the state file beside --out", p));
    }
    check_args(a, &outputs)?;
    for (_, p) in &outputs {
        check_writable(p)?;
    }
    if let Some(d) = &a.figures {
        crate::output::figures::check_figures_dir(d)?;
        for (flag, p) in &outputs {
            if canonical_output(p).parent() == Some(canonical_output(d).as_path())
                && crate::output::figures::FIGURES
                    .iter()
                    .any(|f| p.file_name() == Some(std::ffi::OsStr::new(f)))
            {
                bail!("{flag} {} is also one of the figures", p.display());
            }
        }
    }
    let scene = super::open_scene_shown(&a.scene, a.width, a.height, a.quiet, a.threads)?;
    note_assumptions(&scene, a.quiet);
    check_not_inputs(&outputs, &inputs_of(&scene, a))?;
    let mut settings = settings_for(&scene, a)?;
    if a.integrator == crate::render::Integrator::Path && !a.quiet {
        let unused: Vec<&str> = [
            ("--nf", a.nf.is_some()),
            ("--radius", a.radius.is_some()),
            ("--radius-rel", !a.radius_rel.is_empty()),
            ("--diffuse-depth", a.diffuse_depth.is_some()),
            ("--estimator", a.estimator != crate::noise::Estimator::U),
            ("--components", a.components.is_some()),
        ]
        .iter()
        .filter(|x| x.1)
        .map(|x| x.0)
        .collect();
        if !unused.is_empty() {
            eprintln!(
                "note: {} not used by the path tracer (it traces NB camera paths a pixel per iteration and merges nothing)",
                unused.join(", ")
            );
        }
    }
    let (w, h) = (scene.camera.width, scene.camera.height);
    let reference = match &a.reference {
        Some(p) => Some(crate::analysis::reference::load_reference(p, w, h)?),
        None => None,
    };
    if let (Some(p), Some(nb)) = (&a.nb_map, a.nb) {
        if !a.quiet {
            eprintln!(
                "note: --nb {nb} is not used: the NB map {} sets each pixel's camera paths",
                p.display()
            );
        }
    }
    if let Some(p) = &a.nb_map {
        settings.nb_map = Some(Arc::new(crate::output::exr::read_nb_map(p, w, h, &scene)?));
    }
    let roi = region_of(a.roi, w, h)?;
    if let (Some(rf), Some(p)) = (&reference, &a.reference) {
        rf.check_region(roi, p)?;
    }
    let pool = crate::render::thread_pool(a.threads, |_| {})?;
    let threads = pool.current_num_threads();
    let mut r = pool.install(|| Renderer::new(Arc::new(scene), settings))?;
    if let Some(k) = a.first_iteration {
        r.start_at(k)?;
    }
    let iters = a
        .iters
        .unwrap_or(if a.seconds.is_some() { u64::MAX } else { 16 });
    if iters == 0 {
        bail!("--iters must be at least 1");
    }
    let bar = if a.quiet {
        indicatif::ProgressBar::hidden()
    } else if let Some(s) = a.seconds {
        let b = indicatif::ProgressBar::new((s * 1000.0) as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {wide_bar} {msg} (ETA {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    } else {
        let b = indicatif::ProgressBar::new(iters);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} iterations {msg} (ETA {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    };
    let start = Instant::now();
    outside.setup = (start - entered).as_secs_f64();
    pool.install(|| {
        for _ in 0..iters {
            let st = r.iterate();
            match a.seconds {
                Some(_) => bar.set_position(start.elapsed().as_millis() as u64),
                None => bar.inc(1),
            }
            bar.set_message(format!("{:.3} s/it", st.seconds.total));
            if interrupted().is_some() {
                break;
            }
            if let Some(s) = a.seconds {
                if start.elapsed().as_secs_f64() >= s {
                    break;
                }
            }
        }
    });
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    // A signal inside an iteration's camera pass leaves it on part of the image. A plain
    // render writes what was done (each pixel's statistics count its own iterations); a
    // shard must hold whole iterations for `merge`, so it writes nothing.
    let partial = r.history.last().is_some_and(|st| st.partial);
    if partial && state.is_some() {
        bail!(
            "interrupted inside iteration {}: a shard holds whole iterations only, so nothing was written (render the shard again)",
            r.iteration - 1
        );
    }
    let (spi, cpi) = per_iteration(&r.history);
    let timing_model = crate::analysis::timing::fit(&r.history);
    let plan_options = crate::analysis::plan::PlanOptions {
        roi,
        absolute: false,
        target_rms: 0.01,
        per_pixel: true,
    };
    let report = pool.install(|| {
        crate::analysis::report::Report::of(
            &r,
            &crate::analysis::report::ReportOptions {
                roi,
                stats: true,
                plan: timing_model.as_ref().map(|m| (m, plan_options)),
                reference: reference.as_ref().map(|rf| (rf, rf.nested_in(&r))),
            },
        )
    });
    let reference_image = reference;
    let roi_stats = report.stats;
    let reference = report.reference_or_fail()?;
    let error_estimate = report.estimate;
    let suggestion = report.plan.map(|p| p.suggestion);
    outside.statistics = report.seconds[0] + report.seconds[2];
    outside.suggestion = report.seconds[1];
    let s = &r.settings;
    let mut summary = Summary {
        scene: r.scene.name.clone(),
        interrupted: interrupted().is_some(),
        partial_last_iteration: partial,
        integrator: s.integrator,
        estimator: s.estimator,
        width: w,
        height: h,
        nf: s.nf,
        nb: s.nb,
        nb_map_mean: s.nb_map.as_deref().map(|m| crate::render::map_mean(m)),
        radius: s.radius,
        scene_size: r.scene.size() as f64,
        diffuse_depth: s.diffuse_depth,
        max_length: s.max_length,
        seed: s.seed,
        threads,
        iterations: r.iterations_run(),
        first_iteration: r.first_iteration,
        seconds,
        seconds_per_iteration: spi,
        counts_per_iteration: cpi,
        mean_rgb: r.mean_rgb(),
        roi,
        roi_stats,
        timing_model,
        suggestion,
        reference,
        error_estimate,
        memory: Memory {
            estimate_before_bytes: crate::render::memory_estimate(
                &r.scene, s, w, h, threads, None, iters,
            ),
            estimate_bytes: crate::render::memory_estimate(
                &r.scene,
                s,
                w,
                h,
                threads,
                r.held(),
                iters,
            ),
            peak_rss_bytes: None,
        },
        outside,
    };
    // Every output to its temporary file first; all put in place only when all are written.
    let t = Instant::now();
    let mut pending = Vec::new();
    let run = state.as_ref().map(|_| crate::output::shard::new_run_id());
    if let Some(p) = &a.out {
        let extra = match &reference_image {
            Some(rf) => vec![(
                "error.bias".to_string(),
                crate::analysis::reference::bias_layer(&r.accum, rf),
            )],
            None => Vec::new(),
        };
        // A shard's EXR and state file carry one run identity, which `merge` checks.
        let attrs: Vec<_> = run
            .iter()
            .map(|id| crate::output::shard::run_attribute(id))
            .collect();
        pending.push(pool.install(|| {
            crate::output::exr::prepare_snapshot(&r, p, seconds, extra, attrs, a.compression)
        })?);
    }
    if let Some(p) = &state {
        let mut info = crate::output::shard::ShardInfo::of(&r, seconds);
        info.run = run.clone().unwrap_or_default();
        pending.push(crate::output::shard::prepare_state(p, &info, &r.accum)?);
    }
    let mut scale = None;
    if let Some(d) = &a.figures {
        let noise = pool.install(|| r.noise());
        let (sc, figs) = crate::output::figures::prepare_figures(d, w, h, &r.mean_image(), &noise)?;
        pending.extend(figs);
        scale = Some(sc);
    }
    summary.outside.outputs = t.elapsed().as_secs_f64();
    summary.memory.peak_rss_bytes = peak_rss();
    if let Some(p) = &a.summary {
        pending.push(prepare_text(p, &serde_json::to_string_pretty(&summary)?)?);
    }
    commit_all(pending)?;
    // A render that is not a shard leaves no state file of an earlier shard beside its EXR:
    // `merge` would take that state for this image's.
    if let (None, Some(out)) = (&state, &a.out) {
        if let crate::output::atomic::Target::File(f) = crate::output::atomic::target(out)? {
            let stale = crate::output::shard::state_path(&f);
            if std::fs::symlink_metadata(&stale).is_ok() {
                std::fs::remove_file(&stale).with_context(|| {
                    format!(
                        "{}: a state file of an earlier shard beside the new EXR, not removed",
                        stale.display()
                    )
                })?;
            }
        }
    }
    if let (Some(d), Some(scale), false) = (&a.figures, scale, a.quiet) {
        println!(
            "wrote figures to {} (component map: full intensity = relative sigma {scale:.3})",
            d.display()
        );
    }
    Ok((r, summary))
}

fn fmt_est(e: &crate::noise::Est) -> String {
    if e.value.is_none() {
        return e.fmt_value();
    }
    format!("{:<18} {}", e.fmt_value(), tail_note(e))
}

/// The paper-style region table.
pub fn region_table(s: &Summary) -> String {
    let r = &s.roi_stats;
    let mut t = format!(
        "region [{}, {}) x [{}, {}): {} pixels, mean L = {}\n",
        s.roi[0],
        s.roi[2],
        s.roi[1],
        s.roi[3],
        r.pixels,
        r.l.value.map_or("-".into(), |v| format!("{v:.5}"))
    );
    t += &format!(
        "relative noise of one iteration (NF = {}, NB = {}):\n",
        s.nf,
        s.nb_map_mean
            .map_or(s.nb.to_string(), |m| format!("the map's, mean {m:.1}"))
    );
    for (k, (name, e)) in [
        ("interaction  sqrt((Cm-L^2)/(NF NB))", &r.term_interaction),
        ("camera       sqrt((1-1/NF)(B-L^2)/NB)", &r.term_camera),
        ("light        sqrt((1-1/NB)(F-L^2)/NF)", &r.term_light),
        ("predicted rms", &r.sigma_predicted),
        ("measured rms", &r.sigma_measured),
    ]
    .into_iter()
    .enumerate()
    {
        let cell = vanished_term(k, s.nf, s.nb as f64).unwrap_or_else(|| fmt_est(e));
        t += &format!("  {name:<40} {cell}\n");
    }
    if s.nb == 1 || s.nf == 1 {
        t += "  (at NB = 1 or NF = 1 the prediction is the measured variance itself: what more rays of the other kind would do cannot be estimated)\n";
    }
    t
}
