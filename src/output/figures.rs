//! PNG figures of a snapshot: the tone-mapped image, the paper's Fig. 3 component map
//! (R interaction, G camera, B light; relative noise of one iteration, one shared scale) and
//! predicted beside measured sigma (Fig. 2). Written atomically, like the EXR.

use crate::noise::PixelNoise;
use crate::output::atomic::Pending;
use anyhow::{Context, Result};
use std::path::Path;

pub fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
    prepare_png(path, width, height, rgb)?.commit()
}

/// The PNG written to its temporary file, to be committed with the run's other outputs.
pub fn prepare_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<Pending> {
    crate::output::atomic::prepare(path, "PNG", |tmp| {
        let file = std::fs::File::create(tmp)?;
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header()?;
        w.write_image_data(rgb)?;
        w.finish()?;
        Ok(())
    })
}

/// Linear to sRGB-encoded 8 bit.
pub fn srgb8(x: f32) -> u8 {
    let x = x.clamp(0.0, 1.0);
    let s = if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// The value below which a fraction `q` of the finite, positive values lie.
pub fn percentile(values: impl Iterator<Item = f32>, q: f32) -> f32 {
    let mut v: Vec<f32> = values.filter(|x| x.is_finite() && *x > 0.0).collect();
    if v.is_empty() {
        return 1.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f32 * q) as usize]
}

/// Tone-mapped image: exposure puts the 99th percentile of luminance at 1, then sRGB.
pub fn image_rgb8(img: &[[f32; 3]], exposure: f32) -> Vec<u8> {
    img.iter()
        .flat_map(|c| c.map(|x| srgb8(x * exposure)))
        .collect()
}

pub fn auto_exposure(img: &[[f32; 3]]) -> f32 {
    1.0 / percentile(
        img.iter()
            .map(|c| 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]),
        0.99,
    )
}

/// Relative terms of one pixel: [interaction, camera, light] / L (0 where not estimable).
pub fn relative_terms(p: &PixelNoise) -> [f32; 3] {
    match p.terms {
        Some(t) if p.l > 0.0 => t.map(|x| (x.max(0.0).sqrt() / p.l) as f32),
        _ => [0.0; 3],
    }
}

/// The component map as RGB, scaled so that `scale` maps to full intensity.
pub fn component_rgb8(noise: &[PixelNoise], scale: f32) -> Vec<u8> {
    noise
        .iter()
        .flat_map(|p| relative_terms(p).map(|x| srgb8(x / scale)))
        .collect()
}

/// Predicted (left) and measured (right) relative sigma in gray, one shared scale.
pub fn sigma_pair_rgb8(noise: &[PixelNoise], width: u32, scale: f32) -> Vec<u8> {
    let rel = |v: Option<f64>, l: f64| {
        if l > 0.0 {
            v.map_or(0.0, |x| (x.max(0.0).sqrt() / l) as f32)
        } else {
            0.0
        }
    };
    let w = width as usize;
    let h = noise.len() / w;
    let gap = 4;
    let mut out = Vec::with_capacity((2 * w + gap) * h * 3);
    for y in 0..h {
        for x in 0..2 * w + gap {
            let v = if x < w {
                let p = &noise[y * w + x];
                srgb8(rel(p.var_predicted, p.l) / scale)
            } else if x >= w + gap {
                let p = &noise[y * w + x - w - gap];
                srgb8(rel(p.var_measured, p.l) / scale)
            } else {
                255
            };
            out.extend_from_slice(&[v, v, v]);
        }
    }
    out
}

/// The figures' file names inside their folder.
pub const FIGURES: [&str; 3] = [
    "image.png",
    "components.png",
    "sigma_predicted_measured.png",
];

/// Check before a render that the figures can be written into `dir` (an existing folder, or
/// one that can be created beside existing ones); creates nothing.
pub fn check_figures_dir(dir: &Path) -> Result<()> {
    if dir.exists() {
        if !dir.is_dir() {
            anyhow::bail!("{}: is a file, not a folder for the figures", dir.display());
        }
        for f in FIGURES {
            let p = dir.join(f);
            if p.exists() && !p.is_file() {
                anyhow::bail!("{}: is not a regular file", p.display());
            }
        }
        crate::output::atomic::check_writable(&dir.join(FIGURES[0]))
    } else {
        let parent = dir
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        if !parent.is_dir() {
            anyhow::bail!(
                "{}: cannot create the figures folder: {} is not a folder",
                dir.display(),
                parent.display()
            );
        }
        crate::output::atomic::check_writable(&parent.join(".bdpm-figures-probe"))
    }
}

/// Write image.png, components.png and sigma_predicted_measured.png for `dir` to their
/// temporary files (creating `dir` if needed); returns the component scale used (relative
/// sigma at full intensity) and the pending files. On an error, a folder this call created
/// is removed again.
pub fn prepare_figures(
    dir: &Path,
    width: u32,
    height: u32,
    img: &[[f32; 3]],
    noise: &[PixelNoise],
) -> Result<(f32, Vec<Pending>)> {
    let created = !dir.exists();
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create the folder", dir.display()))?;
    let r = figures_into(dir, width, height, img, noise);
    if r.is_err() && created {
        let _ = std::fs::remove_dir(dir);
    }
    r
}

fn figures_into(
    dir: &Path,
    width: u32,
    height: u32,
    img: &[[f32; 3]],
    noise: &[PixelNoise],
) -> Result<(f32, Vec<Pending>)> {
    let mut out = vec![prepare_png(
        &dir.join(FIGURES[0]),
        width,
        height,
        &image_rgb8(img, auto_exposure(img)),
    )?];
    let scale = percentile(
        noise.iter().flat_map(|p| relative_terms(p).into_iter()),
        0.99,
    );
    out.push(prepare_png(
        &dir.join(FIGURES[1]),
        width,
        height,
        &component_rgb8(noise, scale),
    )?);
    let sig_scale = percentile(
        noise
            .iter()
            .filter(|p| p.l > 0.0)
            .filter_map(|p| p.var_measured.map(|v| (v.sqrt() / p.l) as f32)),
        0.99,
    );
    out.push(prepare_png(
        &dir.join(FIGURES[2]),
        2 * width + 4,
        height,
        &sigma_pair_rgb8(noise, width, sig_scale),
    )?);
    Ok((scale, out))
}
