//! Shards: one render split into ranges of iterations that run anywhere and merge exactly
//! (docs/distributed.md).
//!
//! Iteration i draws its random numbers from (seed, i, path index) and adds to block
//! i mod 16 of every pixel's accumulator, so the iterations of one render can run as separate
//! processes (`render --first-iteration K --iters N`) and their accumulators add. The EXR
//! holds f32 values derived from the sums; an exact merge needs the f64 sums themselves, so a
//! shard also writes a state file beside its EXR (`NAME.exr.state`), laid out as follows
//! (all numbers little-endian):
//!
//! - 8 bytes: `BDPMSTA3`;
//! - u64: the length of the JSON header that follows, then the header ([`ShardInfo`]);
//! - per pixel, row-major, [`RECORD_BYTES`] bytes: the RGB sum (3 f64), the running totals
//!   (6 counts as f64, 9 sums as f64, 2 nested-radius sums as f64), the 16 blocks (6 counts
//!   as u32, 9 sums and 2 nested-radius sums as f32 each; the ninth sum is the squared
//!   deviations of S from the block's mean, `noise::Block`),
//!   the six tail lists (camera, light upper and lower, interaction upper and lower, S: a u8
//!   length and 8 f32 each, largest first) and the three draw counts (u32).
//!
//! `bdpm merge` refuses shards that are not of one render (scene, size, counts, radius,
//! depth, seed, estimator, integrator, component schedule) or whose iterations overlap, and
//! records no render writes: non-finite sums, tail lists out of order, counts that do not
//! add up to their totals or exceed their block's iterations, negative squared deviations or
//! deviations in a block without measured iterations.

use crate::noise::tail::{Top, TOP};
use crate::noise::{count, sum, Accum, Pixel, PixelRecord, BLOCKS};
use crate::render::{Renderer, MAX_FIRST_ITERATION};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"BDPMSTA3";
/// The signatures of the formats before the nested-radius sums (1) and with f64 block sums (2).
const MAGIC_1: &[u8; 8] = b"BDPMSTA1";
const MAGIC_2: &[u8; 8] = b"BDPMSTA2";

/// Bytes of one pixel's record in a state file.
pub const RECORD_BYTES: usize =
    3 * 8 + 17 * 8 + BLOCKS * (6 * 4 + 9 * 4 + 2 * 4) + 6 * (1 + TOP * 4) + 3 * 4;

/// What identifies a shard's render and which iterations it holds (the state file's header).
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct ShardInfo {
    pub scene: String,
    /// FNV-1a of the scene's triangles, materials, lights and camera, in hex.
    pub scene_fingerprint: String,
    pub width: u32,
    pub height: u32,
    pub nf: u64,
    pub nb: u32,
    pub radius: f32,
    pub diffuse_depth: u32,
    pub max_length: u32,
    pub seed: u64,
    pub estimator: String,
    pub integrator: String,
    /// When the noise components were gathered ("every" or "thinned"; the iterations a
    /// thinned schedule skips hold no components, so schedules must agree).
    pub components: String,
    /// Whether the noise components were gathered at all (`--no-stats`: false).
    pub stats: bool,
    /// Half-open ranges [first, end) of the iterations held, sorted, disjoint.
    pub iterations: Vec<[u64; 2]>,
    /// Render seconds, summed over the shards.
    pub seconds: f64,
    /// The identity of the run that wrote this state and the EXR beside it (the EXR's `run`
    /// attribute): `merge` checks that the two belong together. Empty in older state files.
    #[serde(default)]
    pub run: String,
}

/// The EXR header attribute that carries a run identity.
pub fn run_attribute(id: &str) -> (String, ::exr::prelude::AttributeValue) {
    (
        "run".to_string(),
        ::exr::prelude::AttributeValue::Text(::exr::prelude::Text::from(id)),
    )
}

/// A new run identity: the process, the time and a count, in hex.
pub fn new_run_id() -> String {
    static COUNT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    format!(
        "{:x}-{:x}-{:x}",
        std::process::id(),
        nanos,
        COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    )
}

/// The `run` attribute of the EXR `exr` (its header alone is read), checked against the
/// state's: an EXR swapped, or rewritten by another run, behind its state file is refused.
pub fn check_run(exr: &Path, info: &ShardInfo) -> Result<()> {
    if info.run.is_empty() {
        return Ok(());
    }
    let bad = |e: ::exr::error::Error| {
        anyhow::anyhow!("{} (render the shard again)", super::exr::exr_error(exr, e))
    };
    let file = std::io::BufReader::new(
        std::fs::File::open(exr).with_context(|| format!("{}", exr.display()))?,
    );
    let reader = ::exr::block::read(file, false).map_err(bad)?;
    let meta = reader.meta_data().clone();
    // Every chunk read (not decoded): a truncated file or a broken offset table fails here.
    for chunk in reader.all_chunks(false).map_err(bad)? {
        chunk.map_err(bad)?;
    }
    let run = meta.headers.first().and_then(|h| {
        h.own_attributes
            .other
            .get(&::exr::prelude::Text::from("run"))
            .and_then(|v| match v {
                ::exr::prelude::AttributeValue::Text(t) => Some(t.to_string()),
                _ => None,
            })
    });
    if run.as_deref() != Some(info.run.as_str()) {
        anyhow::bail!(
            "{}: the EXR is not the image its state file describes (its run {}, the state's {}): render the shard again",
            exr.display(),
            run.as_deref().unwrap_or("none"),
            info.run
        );
    }
    Ok(())
}

impl ShardInfo {
    pub fn of(r: &Renderer, seconds: f64) -> ShardInfo {
        let s = &r.settings;
        ShardInfo {
            scene: r.scene.name.clone(),
            scene_fingerprint: format!("{:016x}", r.scene.fingerprint()),
            width: r.width,
            height: r.height,
            nf: s.nf,
            nb: s.nb,
            radius: s.radius,
            diffuse_depth: s.diffuse_depth,
            max_length: s.max_length,
            seed: s.seed,
            estimator: format!("{:?}", s.estimator).to_lowercase(),
            integrator: format!("{:?}", s.integrator).to_lowercase(),
            components: format!("{:?}", s.schedule).to_lowercase(),
            stats: s.stats,
            iterations: if r.iteration > r.first_iteration {
                vec![[r.first_iteration, r.iteration]]
            } else {
                Vec::new()
            },
            seconds,
            run: String::new(),
        }
    }

    /// Why the header cannot be a render's (values `render` refuses), if it cannot.
    fn implausible(&self) -> Option<String> {
        let max = crate::render::MAX_LENGTH;
        let checks = [
            (
                self.width == 0 || self.height == 0,
                format!("size {}x{}", self.width, self.height),
            ),
            (
                self.width > 16384 || self.height > 16384,
                format!("size {}x{}", self.width, self.height),
            ),
            (
                self.nf == 0 || self.nf > u32::MAX as u64,
                format!("NF {}", self.nf),
            ),
            (self.nb == 0 || self.nb > 1 << 24, format!("NB {}", self.nb)),
            (
                !(self.radius > 0.0 && self.radius.is_finite()),
                format!("radius {}", self.radius),
            ),
            (
                self.max_length > max,
                format!("max length {}", self.max_length),
            ),
            (
                self.diffuse_depth > max,
                format!("diffuse depth {}", self.diffuse_depth),
            ),
            (
                !(self.seconds >= 0.0 && self.seconds.is_finite()),
                format!("seconds {}", self.seconds),
            ),
            (self.iterations.is_empty(), "no iterations".to_string()),
            (
                self.iterations
                    .iter()
                    .any(|r| r[1] > MAX_FIRST_ITERATION.saturating_mul(2)),
                format!("iterations {}", self.ranges_text()),
            ),
            (
                !matches!(self.estimator.as_str(), "u" | "split"),
                format!("estimator {:?}", self.estimator),
            ),
            (
                !matches!(self.integrator.as_str(), "bdpm" | "path"),
                format!("integrator {:?}", self.integrator),
            ),
            (
                !matches!(self.components.as_str(), "every" | "thinned"),
                format!("components {:?}", self.components),
            ),
        ];
        checks
            .into_iter()
            .find(|c| c.0)
            .map(|c| format!("its header says {}, which no render writes", c.1))
    }

    /// Iterations held.
    pub fn count(&self) -> u64 {
        self.iterations.iter().map(|r| r[1] - r[0]).sum()
    }

    /// The ranges as people write them: "0-3, 8-11" (inclusive).
    pub fn ranges_text(&self) -> String {
        if self.iterations.is_empty() {
            return "none".into();
        }
        self.iterations
            .iter()
            .map(|r| format!("{}-{}", r[0], r[1] - 1))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Why `o` (from `o_name`) cannot be merged with this shard (from `name`), if it cannot.
    pub fn mismatch(&self, name: &str, o: &ShardInfo, o_name: &str) -> Option<String> {
        // The scene is identified by its contents (the fingerprint), not by the path it was
        // named by: the same file reached from another folder or machine is the same scene.
        let fields: [(&str, String, String); 12] = [
            (
                "size",
                format!("{}x{}", self.width, self.height),
                format!("{}x{}", o.width, o.height),
            ),
            (
                "scene contents (fingerprint)",
                format!("{} of {}", self.scene_fingerprint, self.scene),
                format!("{} of {}", o.scene_fingerprint, o.scene),
            ),
            ("NF", self.nf.to_string(), o.nf.to_string()),
            ("NB", self.nb.to_string(), o.nb.to_string()),
            ("radius", self.radius.to_string(), o.radius.to_string()),
            (
                "diffuse depth",
                self.diffuse_depth.to_string(),
                o.diffuse_depth.to_string(),
            ),
            (
                "max length",
                self.max_length.to_string(),
                o.max_length.to_string(),
            ),
            ("seed", self.seed.to_string(), o.seed.to_string()),
            ("estimator", self.estimator.clone(), o.estimator.clone()),
            ("integrator", self.integrator.clone(), o.integrator.clone()),
            ("components", self.components.clone(), o.components.clone()),
            (
                "noise components (off with --no-stats)",
                if self.stats { "on" } else { "off" }.to_string(),
                if o.stats { "on" } else { "off" }.to_string(),
            ),
        ];
        for (what, a, b) in fields {
            if what.starts_with("scene") && self.scene_fingerprint == o.scene_fingerprint {
                continue;
            }
            if a != b {
                return Some(format!(
                    "{o_name}: {what} {b} differs from {a} in {name} (shards of one render share \
                     the scene, size, counts, radius, depths, seed, estimator, integrator and \
                     component schedule)"
                ));
            }
        }
        for ra in &self.iterations {
            for rb in &o.iterations {
                let (lo, hi) = (ra[0].max(rb[0]), ra[1].min(rb[1]));
                if lo < hi {
                    return Some(format!(
                        "{o_name} holds iterations {} and {name} hold(s) {}: both hold {}-{} \
                         (merge shards of disjoint iterations)",
                        o.ranges_text(),
                        self.ranges_text(),
                        lo,
                        hi - 1
                    ));
                }
            }
        }
        None
    }

    /// Add `o`'s iterations and seconds (after `mismatch` said nothing).
    pub fn absorb(&mut self, o: &ShardInfo) {
        self.iterations.extend_from_slice(&o.iterations);
        self.iterations.sort_unstable();
        // Adjacent ranges join: 0-3 and 4-7 are 0-7.
        let mut joined: Vec<[u64; 2]> = Vec::with_capacity(self.iterations.len());
        for r in &self.iterations {
            match joined.last_mut() {
                Some(last) if last[1] == r[0] => last[1] = r[1],
                _ => joined.push(*r),
            }
        }
        self.iterations = joined;
        self.seconds += o.seconds;
    }
}

/// The state file beside an EXR: `NAME.exr.state`.
pub fn state_path(exr: &Path) -> PathBuf {
    let mut s = exr.as_os_str().to_owned();
    s.push(".state");
    PathBuf::from(s)
}

fn put_f64(w: &mut Vec<u8>, x: f64) {
    w.extend_from_slice(&x.to_le_bytes());
}

fn encode(a: Pixel<'_>, out: &mut Vec<u8>) {
    a.rgb.iter().for_each(|&x| put_f64(out, x));
    a.total.n.iter().for_each(|&x| put_f64(out, x));
    a.total.x.iter().for_each(|&x| put_f64(out, x));
    a.total.d.iter().for_each(|&x| put_f64(out, x));
    for b in (0..BLOCKS).map(|g| a.block(g)) {
        b.n.iter()
            .for_each(|&c| out.extend_from_slice(&c.to_le_bytes()));
        b.x.iter()
            .chain(&b.d)
            .for_each(|&x| out.extend_from_slice(&x.to_le_bytes()));
    }
    let t = &a.tails;
    for top in t.tops() {
        let v = top.values();
        out.push(v.len() as u8);
        for k in 0..TOP {
            out.extend_from_slice(&v.get(k).copied().unwrap_or(0.0).to_le_bytes());
        }
    }
    for d in [t.camera_draws, t.pair_draws, t.s_draws] {
        out.extend_from_slice(&d.to_le_bytes());
    }
}

/// Reads little-endian numbers from a record.
struct Cursor<'a> {
    b: &'a [u8],
    at: usize,
}

impl Cursor<'_> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let x = self.b.get(self.at..self.at + N)?.try_into().ok()?;
        self.at += N;
        Some(x)
    }
    fn f64(&mut self) -> Option<f64> {
        self.take().map(f64::from_le_bytes)
    }
    fn f32(&mut self) -> Option<f32> {
        self.take().map(f32::from_le_bytes)
    }
    fn u32(&mut self) -> Option<u32> {
        self.take().map(u32::from_le_bytes)
    }
}

fn decode(b: &[u8]) -> Option<PixelRecord> {
    let mut c = Cursor { b, at: 0 };
    let mut r = PixelRecord::default();
    let a = &mut r.core;
    for x in a
        .rgb
        .iter_mut()
        .chain(&mut a.total.n)
        .chain(&mut a.total.x)
        .chain(&mut a.total.d)
    {
        *x = c.f64()?;
    }
    for blk in r.blocks.iter_mut() {
        for n in blk.n.iter_mut() {
            *n = c.u32()?;
        }
        for x in blk.x.iter_mut().chain(&mut blk.d) {
            *x = c.f32()?;
        }
    }
    for top in r.core.tails.tops_mut() {
        let [len] = c.take::<1>()?;
        let mut v = [0f32; TOP];
        for x in v.iter_mut() {
            *x = c.f32()?;
        }
        *top = Top::from_values(v.get(..len as usize)?)?;
    }
    let t = &mut r.core.tails;
    [t.camera_draws, t.pair_draws, t.s_draws] = [c.u32()?, c.u32()?, c.u32()?];
    // Squared deviations are never negative, and a block with no measured iteration has
    // neither their sum nor S's since the counts changed.
    let deviations = r.blocks.iter().all(|b| {
        b.x[sum::S2_MEAS] >= 0.0
            && (b.n[count::MEAS] > 0 || (b.x[sum::S_MEAS] == 0.0 && b.x[sum::S2_MEAS] == 0.0))
    });
    (c.at == RECORD_BYTES && finite(r.view()) && counts_consistent(r.view()) && deviations)
        .then_some(r)
}

/// The counts a render writes: each total is the sum of the blocks' counts, and no count of
/// a block exceeds its iterations (the region statistics skip blocks on both grounds).
pub fn counts_consistent(a: Pixel<'_>) -> bool {
    use crate::noise::count::ALL;
    let blocks = || (0..BLOCKS).map(|g| a.block(g));
    (0..6).all(|k| a.total.n[k] == blocks().map(|b| b.n[k] as f64).sum::<f64>())
        && blocks().all(|b| b.n.iter().all(|&c| c <= b.n[ALL]))
}

/// Every sum, count and tail value of an accumulator is finite.
pub fn finite(a: Pixel<'_>) -> bool {
    let t = &a.tails;
    a.rgb
        .iter()
        .chain(&a.total.n)
        .chain(&a.total.x)
        .chain(&a.total.d)
        .all(|x| x.is_finite())
        && (0..BLOCKS).all(|g| {
            let b = a.block(g);
            b.x.iter().chain(&b.d).all(|x| x.is_finite())
        })
        && t.tops()
            .iter()
            .all(|top| top.values().iter().all(|x| x.is_finite()))
}

/// Write the state file of `info` and the accumulators to its temporary file, to be
/// committed with the run's other outputs.
pub fn prepare_state(
    path: &Path,
    info: &ShardInfo,
    accum: &Accum,
) -> Result<crate::output::atomic::Pending> {
    crate::output::atomic::prepare(path, "state file", |tmp| {
        let f = std::fs::File::create(tmp)?;
        let mut w = BufWriter::with_capacity(1 << 20, f);
        let header = serde_json::to_vec(info)?;
        w.write_all(MAGIC)?;
        w.write_all(&(header.len() as u64).to_le_bytes())?;
        w.write_all(&header)?;
        let mut rec = Vec::with_capacity(RECORD_BYTES * 64);
        for start in (0..accum.len()).step_by(64) {
            rec.clear();
            (start..(start + 64).min(accum.len())).for_each(|p| encode(accum.pixel(p), &mut rec));
            w.write_all(&rec)?;
        }
        w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        Ok(())
    })
}

/// An open state file, its header read.
pub struct StateReader {
    pub info: ShardInfo,
    reader: BufReader<std::fs::File>,
    shown: PathBuf,
}

/// Open the state file beside the EXR `exr` and read its header.
pub fn open_state(exr: &Path) -> Result<StateReader> {
    if exr.is_dir() {
        bail!("{}: a folder, not a shard's EXR", exr.display());
    }
    if !exr.is_file() {
        bail!("{}: no such file", exr.display());
    }
    let path = state_path(exr);
    let f = std::fs::File::open(&path).map_err(|e| {
        anyhow::anyhow!(
            "{}: no state file beside it ({}: {e}); a shard is rendered with \
             `bdpm render ... --first-iteration K --out {}`",
            exr.display(),
            path.display(),
            exr.display()
        )
    })?;
    let len = f.metadata()?.len();
    let mut reader = BufReader::with_capacity(1 << 20, f);
    let bad = |what: &str| anyhow::anyhow!("{}: not a bdpm state file ({what})", path.display());
    let mut magic = [0u8; 8];
    reader
        .read_exact(&mut magic)
        .map_err(|_| bad("too short"))?;
    if &magic == MAGIC_1 {
        return Err(bad(
            "written by an older bdpm, without the nested-radius sums: render the shard again",
        ));
    }
    if &magic == MAGIC_2 {
        return Err(bad(
            "written by an older bdpm, with the blocks' sums in another layout: render the shard again",
        ));
    }
    if &magic != MAGIC {
        return Err(bad("wrong signature"));
    }
    let mut n = [0u8; 8];
    reader.read_exact(&mut n).map_err(|_| bad("too short"))?;
    let n = u64::from_le_bytes(n);
    if n > 1 << 20 || 16 + n > len {
        return Err(bad("header length out of range"));
    }
    let mut header = vec![0u8; n as usize];
    reader
        .read_exact(&mut header)
        .map_err(|_| bad("too short"))?;
    let info: ShardInfo =
        serde_json::from_slice(&header).map_err(|e| bad(&format!("header: {e}")))?;
    // In u128: a header may claim any size, and the product must not wrap.
    let want = 16 + n as u128 + info.width as u128 * info.height as u128 * RECORD_BYTES as u128;
    if len as u128 != want {
        return Err(bad(&format!(
            "{len} bytes, where a {}x{} shard has {}: truncated or not of this version",
            info.width, info.height, want
        )));
    }
    if let Some(why) = info.implausible() {
        return Err(bad(&why));
    }
    let sorted = info.iterations.windows(2).all(|w| w[0][1] <= w[1][0]);
    if !sorted || info.iterations.iter().any(|r| r[0] >= r[1]) {
        return Err(bad("iteration ranges not sorted and disjoint"));
    }
    Ok(StateReader {
        info,
        reader,
        shown: path,
    })
}

impl StateReader {
    /// Read every pixel and hand it to `f(pixel index, accumulator)`.
    pub fn for_each(mut self, mut f: impl FnMut(usize, PixelRecord)) -> Result<()> {
        let pixels = self.info.width as usize * self.info.height as usize;
        let mut buf = vec![0u8; RECORD_BYTES * 64];
        let mut p = 0;
        while p < pixels {
            let k = (pixels - p).min(64);
            let b = &mut buf[..k * RECORD_BYTES];
            self.reader
                .read_exact(b)
                .with_context(|| format!("{}: cannot read pixel {p}", self.shown.display()))?;
            for (j, rec) in b.chunks_exact(RECORD_BYTES).enumerate() {
                let a = decode(rec).with_context(|| {
                    format!(
                        "{}: pixel {} holds values no render writes (a non-finite sum, \
                         counts that do not add up or a tail list out of order)",
                        self.shown.display(),
                        p + j
                    )
                })?;
                f(p + j, a);
            }
            p += k;
        }
        Ok(())
    }

    /// Read the accumulators.
    pub fn read_all(self) -> Result<Accum> {
        let n = self.info.width as usize * self.info.height as usize;
        let mut v = Accum::try_new(n)?;
        self.for_each(|p, a| v.set(p, &a))?;
        v.compact();
        Ok(v)
    }
}

#[cfg(test)]
mod tests;
