//! EXR export: linear float scanlines; the image as R, G, B, then named layers
//! (`count.nb`, `raw.*`, `terms.*`, `sigma.*`, `tail.*`, `count.iterations`) and header attributes
//! with the settings. Written to a temporary file and renamed, so a failed write never
//! leaves a half-written file behind.

use crate::output::atomic::Pending;
use crate::render::Renderer;
use anyhow::{bail, Context, Result};
use exr::prelude::*;
use std::path::Path;

/// How the EXR's pixels are compressed (all lossless). The 512x512 snapshot of 18 float
/// channels after one iteration of SmallVCM's scene, computed and written on one core
/// (`cargo bench --bench outputs`, 2026-12-21): none 18.9 MB in 45-53 ms, RLE 15.4 MB in
/// 112-121 ms, ZIP (16 scanlines) 8.7 MB in 487-588 ms. Noise in float channels leaves RLE
/// little to remove, so the snapshot is written uncompressed unless asked.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ExrCompression {
    #[default]
    None,
    Rle,
    Zip,
}

impl ExrCompression {
    fn exr(self) -> Compression {
        match self {
            ExrCompression::Rle => Compression::RLE,
            ExrCompression::Zip => Compression::ZIP16,
            ExrCompression::None => Compression::Uncompressed,
        }
    }
}

/// The per-pixel channels of a snapshot, in file order (the tail map's follow).
const PIXEL_CHANNELS: [&str; 15] = [
    "R",
    "G",
    "B",
    "count.nb",
    "count.iterations",
    "raw.L",
    "raw.Cm",
    "raw.B",
    "raw.F",
    "raw.L2",
    "terms.interaction",
    "terms.camera",
    "terms.light",
    "sigma.predicted",
    "sigma.measured",
];

/// All channels of a snapshot, by name. Every per-pixel value comes from one parallel pass
/// over the accumulators (each pixel's record is read once).
pub fn channels(r: &Renderer) -> Vec<(String, Vec<f32>)> {
    use rayon::prelude::*;
    let s = &r.settings;
    let (est, nf) = (s.estimator, s.nf as f64);
    let nan = f32::NAN;
    let root = |v: Option<f64>| v.map_or(nan, |x| x.max(0.0).sqrt() as f32);
    // Each channel filled in place, pixel chunks in parallel: no per-pixel rows to transpose
    // (a buffer as large as the channels, in fresh pages, and a pass over it).
    const CHUNK: usize = 4096;
    let n = r.accum.len();
    let mut cols: Vec<Vec<f32>> = (0..PIXEL_CHANNELS.len()).map(|_| vec![0.0; n]).collect();
    let mut chunks: Vec<Vec<&mut [f32]>> = (0..n.div_ceil(CHUNK)).map(|_| Vec::new()).collect();
    for col in cols.iter_mut() {
        for (c, part) in col.chunks_mut(CHUNK).enumerate() {
            chunks[c].push(part);
        }
    }
    chunks
        .into_par_iter()
        .enumerate()
        .for_each(|(c, mut outs)| {
            for i in 0..outs[0].len() {
                let p = c * CHUNK + i;
                let a = r.accum.pixel(p);
                let nb = r.nb_at(p);
                let rgb = a.mean_rgb();
                let (m, v) = a.moments_and_values(est, nf, nb as f64);
                let term = |k: usize| root(v.terms.map(|t| t[k]));
                let row = [
                    rgb[0] as f32,
                    rgb[1] as f32,
                    rgb[2] as f32,
                    nb as f32,
                    a.iterations() as f32,
                    m.l as f32,
                    m.cm as f32,
                    m.b.map_or(nan, |x| x as f32),
                    m.f.map_or(nan, |x| x as f32),
                    m.l2 as f32,
                    term(0),
                    term(1),
                    term(2),
                    root(v.var_predicted),
                    root(v.var_measured),
                ];
                for (out, x) in outs.iter_mut().zip(row) {
                    out[i] = x;
                }
            }
        });
    let mut out: Vec<(String, Vec<f32>)> = PIXEL_CHANNELS
        .iter()
        .zip(cols)
        .map(|(name, col)| (name.to_string(), col))
        .collect();
    let tails = r.tail_map();
    for (k, name) in ["tail.interaction", "tail.camera", "tail.light"]
        .iter()
        .enumerate()
    {
        out.push((name.to_string(), tails.iter().map(|t| t[k]).collect()));
    }
    out
}

/// Write the snapshot to `path` atomically.
pub fn write_exr(r: &Renderer, path: &Path, seconds: f64) -> Result<()> {
    prepare_exr(r, path, seconds)?.commit()
}

/// The snapshot written to its temporary file, to be committed with the run's other outputs.
pub fn prepare_exr(r: &Renderer, path: &Path, seconds: f64) -> Result<Pending> {
    prepare_exr_with(r, path, seconds, Vec::new(), ExrCompression::default())
}

/// The snapshot with `extra` layers (e.g. `error.bias` against a reference).
pub fn prepare_exr_with(
    r: &Renderer,
    path: &Path,
    seconds: f64,
    extra: Vec<(String, Vec<f32>)>,
    compression: ExrCompression,
) -> Result<Pending> {
    prepare_snapshot(r, path, seconds, extra, Vec::new(), compression)
}

/// The snapshot with `extra` layers and `extra_attrs` header attributes.
pub fn prepare_snapshot(
    r: &Renderer,
    path: &Path,
    seconds: f64,
    extra: Vec<(String, Vec<f32>)>,
    extra_attrs: Vec<(String, AttributeValue)>,
    compression: ExrCompression,
) -> Result<Pending> {
    let mut chans = channels(r);
    chans.extend(extra);
    let mut attrs = attributes(r, seconds);
    attrs.extend(extra_attrs);
    prepare_compressed(path, r.width, r.height, chans, &attrs, compression)
}

/// The snapshot of a render whose image combines a kept pilot with the iterations after it
/// (`analysis::mixture`): R, G, B are the combined `image`, every other layer the renderer's
/// own (its moments pool both parts); the attributes `pilot_iterations` and `pilot_weight`
/// say how: `pilot` = (its iterations, their weight).
pub fn prepare_mixture(
    r: &Renderer,
    path: &Path,
    seconds: f64,
    (image, pilot): (&[[f32; 3]], (u64, f64)),
    compression: ExrCompression,
) -> Result<Pending> {
    let mut chans = channels(r);
    for (k, (_, col)) in chans.iter_mut().take(3).enumerate() {
        *col = image.iter().map(|c| c[k]).collect();
    }
    let mut attrs = attributes(r, seconds);
    attrs.push((
        "pilot_iterations".into(),
        AttributeValue::I32(pilot.0.min(i32::MAX as u64) as i32),
    ));
    attrs.push(("pilot_weight".into(), AttributeValue::F64(pilot.1)));
    prepare_compressed(path, r.width, r.height, chans, &attrs, compression)
}

/// The scene as the EXR names it: its absolute path where it is a file (a relative name
/// would mean nothing beside a file written elsewhere), else its name (`embedded:...`).
pub fn scene_identity(name: &str) -> String {
    std::fs::canonicalize(name).map_or_else(|_| name.to_string(), |p| p.display().to_string())
}

/// The `scene` attribute of a file made for the scene `name` (`scene_identity`).
pub fn scene_attribute(name: &str) -> (String, AttributeValue) {
    (
        "scene".into(),
        AttributeValue::Text(Text::from(scene_identity(name).as_str())),
    )
}

/// The attributes that tie a file to the scene it was made for: its path (`scene`) and the
/// fingerprint of what it renders (`scene_fingerprint`, as shards carry): a copy of the scene
/// elsewhere is the same scene, an edited file at the same path is not.
pub fn scene_attributes(scene: &crate::scene::Scene) -> Vec<(String, AttributeValue)> {
    vec![
        scene_attribute(&scene.name),
        (
            "scene_fingerprint".into(),
            AttributeValue::Text(Text::from(format!("{:016x}", scene.fingerprint()).as_str())),
        ),
    ]
}

fn attributes(r: &Renderer, seconds: f64) -> Vec<(String, AttributeValue)> {
    let s = &r.settings;
    let est = s.estimator.name();
    vec![
        ("nf".into(), AttributeValue::F64(s.nf as f64)),
        ("nb".into(), AttributeValue::F64(s.nb as f64)),
        ("radius".into(), AttributeValue::F64(s.radius as f64)),
        (
            "diffuse_depth".into(),
            AttributeValue::I32(s.diffuse_depth as i32),
        ),
        (
            "max_length".into(),
            AttributeValue::I32(s.max_length as i32),
        ),
        (
            "iterations".into(),
            AttributeValue::I32(r.iterations_run().min(i32::MAX as u64) as i32),
        ),
        (
            "first_iteration".into(),
            AttributeValue::Text(Text::from(r.first_iteration.to_string().as_str())),
        ),
        (
            "seed".into(),
            AttributeValue::Text(Text::from(s.seed.to_string().as_str())),
        ),
        ("seconds".into(), AttributeValue::F64(seconds)),
        (
            "scene".into(),
            AttributeValue::Text(Text::from(scene_identity(&r.scene.name).as_str())),
        ),
        ("estimator".into(), AttributeValue::Text(Text::from(est))),
        (
            "integrator".into(),
            AttributeValue::Text(Text::from(
                format!("{:?}", s.integrator).to_lowercase().as_str(),
            )),
        ),
        (
            "bdpm_version".into(),
            AttributeValue::Text(Text::from(concat!("bdpm ", env!("CARGO_PKG_VERSION")))),
        ),
    ]
}

pub fn write_channels(
    path: &Path,
    width: u32,
    height: u32,
    chans: Vec<(String, Vec<f32>)>,
    attrs: &[(String, AttributeValue)],
) -> Result<()> {
    prepare_channels(path, width, height, chans, attrs)?.commit()
}

pub fn prepare_channels(
    path: &Path,
    width: u32,
    height: u32,
    chans: Vec<(String, Vec<f32>)>,
    attrs: &[(String, AttributeValue)],
) -> Result<Pending> {
    prepare_compressed(path, width, height, chans, attrs, ExrCompression::default())
}

fn prepare_compressed(
    path: &Path,
    width: u32,
    height: u32,
    chans: Vec<(String, Vec<f32>)>,
    attrs: &[(String, AttributeValue)],
    compression: ExrCompression,
) -> Result<Pending> {
    let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = chans
        .into_iter()
        .map(|(name, data)| AnyChannel::new(name.as_str(), FlatSamples::F32(data)))
        .collect();
    let mut la = LayerAttributes::default();
    for (k, v) in attrs {
        la.other.insert(Text::from(k.as_str()), v.clone());
    }
    let encoding = Encoding {
        compression: compression.exr(),
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let layer = Layer::new(
        (width as usize, height as usize),
        la,
        encoding,
        AnyChannels::sort(list),
    );
    let image = Image::from_layer(layer);
    // exr compresses blocks on a thread pool of its own, as many threads as cores: where the
    // caller's pool has one thread (`--threads 1`), it compresses on the calling thread.
    let one_thread = rayon::current_num_threads() == 1;
    crate::output::atomic::prepare(path, "EXR", |tmp| {
        let w = image.write();
        if one_thread {
            w.non_parallel().to_file(tmp)
        } else {
            w.to_file(tmp)
        }
        .map_err(|e| anyhow::anyhow!("{e}"))
    })
}

/// Every channel of an EXR, read back (references, NB maps, tests).
pub struct ExrContents {
    pub width: usize,
    pub height: usize,
    /// (name, samples row-major), in the file's order.
    pub channels: Vec<(String, Vec<f32>)>,
    /// (name, value as text) of the header attributes that are not the standard ones.
    pub attributes: Vec<(String, String)>,
}

impl ExrContents {
    /// The samples of channel `name`.
    pub fn channel(&self, name: &str) -> Option<&[f32]> {
        self.channels
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }
}

/// The exr crate's error for `path`, said as what it means to a user: its "reference to
/// missing bytes" (a chunk table pointing past the end) and a read past the end are a file cut
/// short or damaged.
pub(crate) fn exr_error(path: &Path, e: exr::error::Error) -> anyhow::Error {
    let text = e.to_string();
    if std::fs::metadata(path).is_ok_and(|m| m.len() == 0) {
        return anyhow::anyhow!(
            "{}: the file is empty (0 bytes), not an EXR",
            path.display()
        );
    }
    if text.contains("file identifier missing") {
        return anyhow::anyhow!(
            "{}: not an EXR (it does not begin as one: another kind of file)",
            path.display()
        );
    }
    if text.contains("missing bytes")
        || text.contains("end of file")
        || text.contains("UnexpectedEof")
    {
        anyhow::anyhow!(
            "{}: the EXR is truncated or damaged ({text}): render it again or copy it whole",
            path.display()
        )
    } else {
        anyhow::anyhow!("{}: not a readable EXR: {text}", path.display())
    }
}

/// An EXR's size from its header alone (nothing decoded); refuses what is not a regular file.
pub fn exr_size(path: &Path) -> Result<(usize, usize)> {
    let m = std::fs::metadata(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    if !m.is_file() {
        anyhow::bail!("{}: not a regular file", path.display());
    }
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(|e| exr_error(path, e))?;
    let h = meta
        .headers
        .first()
        .ok_or_else(|| anyhow::anyhow!("{}: an EXR without a layer", path.display()))?;
    Ok((h.layer_size.0, h.layer_size.1))
}

pub fn read_exr(path: &Path) -> Result<ExrContents> {
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| exr_error(path, e))?;
    let layer = image.layer_data;
    let size = layer.size;
    let chans = layer
        .channel_data
        .list
        .iter()
        .map(|c| (c.name.to_string(), c.sample_data.values_as_f32().collect()))
        .collect();
    let attrs = layer
        .attributes
        .other
        .iter()
        .map(|(k, v)| {
            let text = match v {
                AttributeValue::Text(t) => t.to_string(),
                AttributeValue::F64(x) => x.to_string(),
                AttributeValue::F32(x) => x.to_string(),
                AttributeValue::I32(x) => x.to_string(),
                other => format!("{other:?}"),
            };
            (k.to_string(), text)
        })
        .collect();
    Ok(ExrContents {
        width: size.0,
        height: size.1,
        channels: chans,
        attributes: attrs,
    })
}

/// Read a per-pixel NB map written by `suggest --nb-map-out` (EXR channel `nb`).
/// `scene`: the scene the render is of; a map made for another (`suggest --nb-map-out` tags
/// its maps with the scene's fingerprint, `scene_attributes`) is refused, whatever the paths
/// say. A map tagged only with a path is checked by the path; one without a tag (made
/// elsewhere) is taken on its size.
pub fn read_nb_map(
    path: &Path,
    width: u32,
    height: u32,
    scene: &crate::scene::Scene,
) -> Result<Vec<u32>> {
    // The size from the header first: a map of the wrong size is refused before it is decoded.
    let (w, h) = exr_size(path)?;
    if (w as u32, h as u32) != (width, height) {
        bail!(
            "{}: the NB map is {w}x{h} but the image is {width}x{height}",
            path.display()
        );
    }
    let ExrContents {
        width: w,
        height: h,
        channels: chans,
        attributes,
    } = read_exr(path)?;
    if (w as u32, h as u32) != (width, height) {
        bail!(
            "{}: the NB map is {w}x{h} but the image is {width}x{height}",
            path.display()
        );
    }
    let nb =
        chans.iter().find(|c| c.0 == "nb").with_context(|| {
            format!(
            "{}: not an NB map: no channel `nb` (it has {}; `suggest --nb-map-out` writes NB maps)",
            path.display(),
            chans.iter().map(|c| c.0.as_str()).collect::<Vec<_>>().join(", ")
        )
        })?;
    let ours = scene_identity(&scene.name);
    let attr = |k: &str| attributes.iter().find(|a| a.0 == k).map(|a| a.1.clone());
    let made_for = attr("scene").unwrap_or_else(|| "another scene".into());
    match attr("scene_fingerprint") {
        Some(f) => {
            let mine = format!("{:016x}", scene.fingerprint());
            if f != mine {
                bail!(
                    "{}: the NB map was made for another scene ({made_for}, fingerprint {f}; \
                     {ours} has {mine}: its geometry, materials, lights or camera differ)",
                    path.display()
                );
            }
        }
        None if attr("scene").is_some_and(|m| m != ours) => bail!(
            "{}: the NB map was made for the scene {made_for}, not {ours}",
            path.display()
        ),
        None => {}
    }
    nb.1.iter()
        .map(|&x| {
            if x.is_finite() && x >= 1.0 && x <= (1 << 24) as f32 {
                Ok(x.round() as u32)
            } else {
                bail!(
                    "{}: NB map value {x} is not a count in [1, 2^24]",
                    path.display()
                )
            }
        })
        .collect()
}
