//! `preview/`: per-frame PNGs (input | SfS height | fluid surface, and a shaded 3D view of
//! the particles), plots of particle count and time per frame, and an `index.html` with a
//! frame slider that shows them.

use crate::manifest::FrameRecord;
use anyhow::{Context, Result};
use guiding::{Scene, TargetParticles};
use image::{Rgb, RgbImage};
use plotters::prelude::*;
use rayon::prelude::*;
use sfs::Frame;
use sph_core::{FluidParticles, Vec3};
use std::path::Path;
use std::sync::Once;

/// The embedded font of the plots (DejaVu Sans; licence in `cli/assets/`).
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// One frame's preview images, rendered while the run goes (so the particles need not be
/// kept).
#[derive(Debug, Clone)]
pub struct PreviewFrame {
    /// Input | height | surface, side by side.
    pub maps: RgbImage,
    /// Shaded oblique view of the particles.
    pub view: RgbImage,
}

/// The colour range of the height maps: the still depth ± `range`.
#[derive(Debug, Clone, Copy)]
pub struct HeightRange {
    /// Lowest height (blue).
    pub low: f32,
    /// Highest height (yellow).
    pub high: f32,
}

impl HeightRange {
    /// The 1st–99th percentile of the given heights, widened to at least ±1 mm.
    pub fn of(heights: &[f32]) -> Self {
        let mut v: Vec<f32> = heights.iter().copied().filter(|z| z.is_finite()).collect();
        if v.is_empty() {
            return Self {
                low: 0.0,
                high: 1.0,
            };
        }
        v.sort_by(f32::total_cmp);
        let at = |q: f32| v[((v.len() - 1) as f32 * q) as usize];
        let (mut low, mut high) = (at(0.01), at(0.99));
        let mid = 0.5 * (low + high);
        if high - low < 0.002 {
            (low, high) = (mid - 0.001, mid + 0.001);
        }
        Self { low, high }
    }
}

/// A perceptual blue → green → yellow ramp (viridis-like) for `t` in [0, 1].
fn colormap(t: f32) -> Rgb<u8> {
    const STOPS: [[f32; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = t.clamp(0.0, 1.0) * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f32;
    let c = |k: usize| STOPS[i][k] + f * (STOPS[i + 1][k] - STOPS[i][k]);
    Rgb([c(0) as u8, c(1) as u8, c(2) as u8])
}

fn height_image(cols: usize, rows: usize, data: &[f32], range: HeightRange) -> RgbImage {
    RgbImage::from_fn(cols as u32, rows as u32, |c, r| {
        let z = data[r as usize * cols + c as usize];
        if z.is_finite() {
            colormap((z - range.low) / (range.high - range.low))
        } else {
            Rgb([40, 40, 40])
        }
    })
}

fn gray_image(frame: &Frame) -> RgbImage {
    RgbImage::from_fn(frame.width as u32, frame.height as u32, |c, r| {
        let v = (frame.get(c as usize, r as usize).clamp(0.0, 1.0) * 255.0) as u8;
        Rgb([v, v, v])
    })
}

/// Input, height and surface side by side with a 4-pixel gap.
fn maps_image(
    frame: &Frame,
    heights: &[f32],
    surface: Option<&[f32]>,
    range: HeightRange,
) -> RgbImage {
    let (w, h) = (frame.width as u32, frame.height as u32);
    let panels = if surface.is_some() { 3 } else { 2 };
    let gap = 4;
    let mut out = RgbImage::from_pixel(panels * w + (panels - 1) * gap, h, Rgb([255, 255, 255]));
    let mut put = |img: &RgbImage, k: u32| {
        image::imageops::overlay(&mut out, img, i64::from(k * (w + gap)), 0);
    };
    put(&gray_image(frame), 0);
    put(&height_image(frame.width, frame.height, heights, range), 1);
    if let Some(s) = surface {
        put(&height_image(frame.width, frame.height, s, range), 2);
    }
    out
}

/// An orthographic view from the front-left, 35° above the horizon: particles as shaded
/// discs coloured by height, with a depth buffer.
fn particle_view(positions: &[Vec3], radius: f32, scene: &Scene, range: HeightRange) -> RgbImage {
    let (width, height) = (560u32, 340u32);
    let (az, el) = (35f32.to_radians(), 35f32.to_radians());
    let right = Vec3::new(az.cos(), az.sin(), 0.0);
    let up = Vec3::new(-az.sin() * el.sin(), az.cos() * el.sin(), el.cos());
    let toward = right.cross(&up);
    // Fit the central region (and a bit of the bands) into the image.
    let margin = 0.15 * scene.width.max(scene.height);
    let corners = [
        Vec3::new(-margin, -margin, 0.0),
        Vec3::new(scene.width + margin, -margin, 0.0),
        Vec3::new(-margin, scene.height + margin, 0.0),
        Vec3::new(scene.width + margin, scene.height + margin, 0.0),
        Vec3::new(-margin, -margin, 2.0 * scene.depth),
        Vec3::new(
            scene.width + margin,
            scene.height + margin,
            2.0 * scene.depth,
        ),
        Vec3::new(scene.width + margin, -margin, 2.0 * scene.depth),
        Vec3::new(-margin, scene.height + margin, 2.0 * scene.depth),
    ];
    let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for c in &corners {
        let (sx, sy) = (c.dot(&right), c.dot(&up));
        (x0, x1, y0, y1) = (x0.min(sx), x1.max(sx), y0.min(sy), y1.max(sy));
    }
    let scale = ((width - 8) as f32 / (x1 - x0)).min((height - 8) as f32 / (y1 - y0));
    let r_px = (radius * scale).max(1.0);
    let mut depth = vec![f32::MIN; (width * height) as usize];
    let mut img = RgbImage::from_pixel(width, height, Rgb([250, 250, 252]));
    let light = Vec3::new(-0.4, 0.5, 0.77).normalize();
    for p in positions {
        let cx = 4.0 + (p.dot(&right) - x0) * scale;
        let cy = height as f32 - 4.0 - (p.dot(&up) - y0) * scale;
        let dz = p.dot(&toward);
        let base = colormap((p.z - range.low) / (range.high - range.low));
        let (px0, px1) = ((cx - r_px).floor() as i64, (cx + r_px).ceil() as i64);
        let (py0, py1) = ((cy - r_px).floor() as i64, (cy + r_px).ceil() as i64);
        for py in py0.max(0)..py1.min(height as i64) {
            for px in px0.max(0)..px1.min(width as i64) {
                let (ux, uy) = ((px as f32 + 0.5 - cx) / r_px, (cy - py as f32 - 0.5) / r_px);
                let q = ux * ux + uy * uy;
                if q > 1.0 {
                    continue;
                }
                let nz = (1.0 - q).sqrt();
                let k = (py as u32 * width + px as u32) as usize;
                let z = dz + nz * radius;
                if z <= depth[k] {
                    continue;
                }
                depth[k] = z;
                let shade = 0.35 + 0.65 * Vec3::new(ux, uy, nz).dot(&light).max(0.0);
                img.put_pixel(
                    px as u32,
                    py as u32,
                    Rgb(base.0.map(|c| (c as f32 * shade).min(255.0) as u8)),
                );
            }
        }
    }
    img
}

impl PreviewFrame {
    /// Render the previews of a guided frame.
    pub fn capture(
        frame: &Frame,
        heights: &[f32],
        surface: Option<&[f32]>,
        fluid: &FluidParticles,
        scene: &Scene,
        range: HeightRange,
        spacing: f32,
    ) -> Self {
        Self {
            maps: maps_image(frame, heights, surface, range),
            view: particle_view(&fluid.positions, 0.5 * spacing, scene, range),
        }
    }

    /// Render the previews of a target-only frame (`fluidrec targets`).
    pub fn capture_targets(
        frame: &Frame,
        heights: &[f32],
        targets: &TargetParticles,
        scene: &Scene,
        range: HeightRange,
        spacing: f32,
    ) -> Self {
        Self {
            maps: maps_image(frame, heights, None, range),
            view: particle_view(&targets.positions, 0.4 * spacing, scene, range),
        }
    }
}

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is embedded and valid; a failure here would be a build defect.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// A line plot of `series` (label, values per frame) into a PNG.
fn line_plot(path: &Path, title: &str, y_label: &str, series: &[(&str, Vec<f64>)]) -> Result<()> {
    register_font();
    let (w, h) = (640u32, 360u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let n = series.iter().map(|s| s.1.len()).max().unwrap_or(1).max(2);
        let ymax = series
            .iter()
            .flat_map(|s| s.1.iter().copied())
            .fold(0.0f64, f64::max)
            .max(1e-9)
            * 1.1;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..(n - 1) as f64, 0f64..ymax)
            .map_err(|e| anyhow::anyhow!("plot {title}: {e}"))?;
        chart
            .configure_mesh()
            .x_desc("frame")
            .y_desc(y_label)
            .draw()
            .map_err(|e| anyhow::anyhow!("plot {title}: {e}"))?;
        let colours = [BLUE, RED, GREEN, MAGENTA];
        for (k, (label, values)) in series.iter().enumerate() {
            let colour = colours[k % colours.len()];
            chart
                .draw_series(LineSeries::new(
                    values.iter().enumerate().map(|(i, v)| (i as f64, *v)),
                    colour.stroke_width(2),
                ))
                .map_err(|e| anyhow::anyhow!("plot {title}: {e}"))?
                .label(*label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| anyhow::anyhow!("plot {title}: {e}"))?;
        root.present()
            .map_err(|e| anyhow::anyhow!("plot {title}: {e}"))?;
    }
    RgbImage::from_raw(w, h, buf)
        .context("plot buffer")?
        .save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Write one frame's `maps/NNNN.png` and `view/NNNN.png` into `dir/` (created), as the run
/// goes, so the previews of a long video are never held in memory.
pub fn write_preview_frame(dir: &Path, k: usize, frame: &PreviewFrame) -> Result<()> {
    for (sub, img) in [("maps", &frame.maps), ("view", &frame.view)] {
        std::fs::create_dir_all(dir.join(sub))
            .with_context(|| format!("cannot create {}", dir.join(sub).display()))?;
        let p = dir.join(sub).join(format!("{k:04}.png"));
        img.save(&p)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}

/// Write `dir/` (created): `maps/NNNN.png`, `view/NNNN.png`, `particles.png`, `time.png` and
/// `index.html`.
pub fn write_previews(
    dir: &Path,
    frames: &[PreviewFrame],
    records: &[FrameRecord],
    stage_seconds: &std::collections::BTreeMap<String, f64>,
) -> Result<()> {
    frames
        .par_iter()
        .enumerate()
        .try_for_each(|(k, f)| write_preview_frame(dir, k, f))?;
    write_preview_summary(dir, frames.len(), records, stage_seconds)
}

/// Write the plots and `index.html` of `dir/` for `frames` frames whose PNGs
/// [`write_preview_frame`] wrote.
pub fn write_preview_summary(
    dir: &Path,
    frames: usize,
    records: &[FrameRecord],
    stage_seconds: &std::collections::BTreeMap<String, f64>,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    line_plot(
        &dir.join("particles.png"),
        "Particles per frame",
        "particles",
        &[
            (
                "fluid",
                records.iter().map(|r| r.fluid_particles as f64).collect(),
            ),
            (
                "targets",
                records.iter().map(|r| r.target_particles as f64).collect(),
            ),
        ],
    )?;
    line_plot(
        &dir.join("time.png"),
        "Guided simulation time per frame",
        "seconds",
        &[(
            "simulate",
            records.iter().map(|r| r.simulate_seconds).collect(),
        )],
    )?;
    let rows: String = stage_seconds
        .iter()
        .map(|(name, s)| format!("<tr><td>{name}</td><td>{s:.2}</td></tr>"))
        .collect();
    let html = format!(
        r#"<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>fluidrec preview</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; color: #222; }}
img {{ max-width: 100%; image-rendering: pixelated; }}
.row {{ display: flex; gap: 1em; flex-wrap: wrap; align-items: flex-start; }}
table {{ border-collapse: collapse; }} td {{ padding: 2px 10px; border-bottom: 1px solid #ddd; }}
</style></head>
<body>
<h1>fluidrec preview</h1>
<p>Left to right: input frame, shape-from-shading height, reconstructed fluid surface (same
colour scale; grey = no fluid). Below: the fluid particles, coloured by height.</p>
<p><button id="play">play</button>
<input id="frame" type="range" min="0" max="{last}" value="0" style="width: 50%">
<span id="label">frame 0 / {last}</span></p>
<div><img id="maps" src="maps/0000.png" alt="maps"></div>
<div><img id="view" src="view/0000.png" alt="3D view"></div>
<h2>Run</h2>
<div class="row"><img src="particles.png" alt="particles per frame">
<img src="time.png" alt="time per frame">
<table><tr><th>stage</th><th>seconds</th></tr>{rows}</table></div>
<script>
const slider = document.getElementById('frame');
const pad = k => String(k).padStart(4, '0');
function show(k) {{
  document.getElementById('maps').src = 'maps/' + pad(k) + '.png';
  document.getElementById('view').src = 'view/' + pad(k) + '.png';
  document.getElementById('label').textContent = 'frame ' + k + ' / {last}';
}}
slider.addEventListener('input', () => show(+slider.value));
let timer = null;
document.getElementById('play').addEventListener('click', e => {{
  if (timer) {{ clearInterval(timer); timer = null; e.target.textContent = 'play'; return; }}
  e.target.textContent = 'pause';
  timer = setInterval(() => {{ slider.value = (+slider.value + 1) % ({last} + 1); show(+slider.value); }}, 80);
}});
</script>
</body></html>
"#,
        last = frames.saturating_sub(1),
    );
    std::fs::write(dir.join("index.html"), html).context("cannot write preview/index.html")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_render_with_the_embedded_font() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("p.png");
        line_plot(&p, "test", "y", &[("a", vec![1.0, 3.0, 2.0])]).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (640, 360));
        // Something was drawn: not all white.
        assert!(img.pixels().any(|p| p.0 != [255, 255, 255]));
    }

    #[test]
    fn particle_view_draws_the_particles() {
        let scene = Scene {
            width: 1.0,
            height: 0.8,
            depth: 0.1,
        };
        let range = HeightRange {
            low: 0.0,
            high: 0.1,
        };
        let empty = particle_view(&[], 0.01, &scene, range);
        let pts: Vec<Vec3> = (0..100)
            .map(|i| Vec3::new(0.01 * i as f32, 0.4, 0.05))
            .collect();
        let drawn = particle_view(&pts, 0.01, &scene, range);
        let differs = empty
            .pixels()
            .zip(drawn.pixels())
            .filter(|(a, b)| a != b)
            .count();
        assert!(differs > 200, "{differs} pixels changed");
    }
}
