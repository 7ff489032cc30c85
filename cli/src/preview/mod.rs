//! `preview/`: per-frame PNGs and an `index.html` with a frame slider.
//!
//! - `maps/NNNN.png`: the input frame with the light's azimuth as arrows (one per candidate
//!   light), the shape-from-shading height and the fluid's surface, on one diverging colour
//!   scale of height about the mean with a colour bar in mm.
//! - `view/NNNN.png`: the fluid surface (the surface map) as a shaded height field seen
//!   obliquely, heights about the mean exaggerated by a stated factor ([`PreviewStyle`]) so
//!   the waves are visible, lit from the run's light and coloured as the maps.
//! - plots per frame: particles, births and deaths, time, and the tracking fidelity when the
//!   frame records have it; with ground truth ([`write_ground_truth`], the demo), the error
//!   maps `error/NNNN.png` and the error curve `error.png`.
//!
//! The images are rendered while the run goes and kept PNG-encoded, so a long run's previews
//! take little memory.

mod draw;
mod style;
mod truth;

pub use draw::register_font;
pub use style::{LightArrow, PreviewStyle, diverging};
pub use truth::{FrameError, write_ground_truth};

use crate::manifest::FrameRecord;
use anyhow::{Context, Result};
use draw::{
    HOLE, Series, gray, line_plot, map_panel, panel_scale, panels_image, png, surface_view,
};
use rayon::prelude::*;
use sfs::Frame;
use std::path::Path;

/// One frame's preview images, rendered while the run goes and kept PNG-encoded.
#[derive(Debug, Clone)]
pub struct PreviewFrame {
    /// Input | height | surface, side by side, with the light arrows and a colour bar.
    pub maps: Vec<u8>,
    /// The shaded, exaggerated 3D view of the surface.
    pub view: Vec<u8>,
}

impl PreviewFrame {
    /// The previews of a guided frame: `heights` are the SfS heights, `surface` the fluid's
    /// surface map (both on the frame's pixel grid, `NaN` = no fluid), shown in 3D.
    pub fn capture(
        frame: &Frame,
        heights: &[f32],
        surface: &[f32],
        style: &PreviewStyle,
    ) -> Result<Self> {
        Self::render(frame, heights, Some(surface), style)
    }

    /// The previews of a target-only frame (`fluidrec targets`): the SfS heights in 3D.
    pub fn capture_targets(frame: &Frame, heights: &[f32], style: &PreviewStyle) -> Result<Self> {
        Self::render(frame, heights, None, style)
    }

    fn render(
        frame: &Frame,
        heights: &[f32],
        surface: Option<&[f32]>,
        style: &PreviewStyle,
    ) -> Result<Self> {
        let (cols, rows) = (frame.width, frame.height);
        let s = panel_scale(cols);
        let map = |data: &[f32]| {
            map_panel(cols, rows, s, |c, r| {
                let z = data[r * cols + c];
                if z.is_finite() { style.colour(z) } else { HOLE }
            })
        };
        let maps = || -> Result<Vec<u8>> {
            let mut panels = vec![
                ("input", map_panel(cols, rows, s, |c, r| gray(frame, c, r))),
                ("shape from shading", map(heights)),
            ];
            if let Some(surf) = surface {
                panels.push(("fluid surface (grey: no fluid)", map(surf)));
            }
            png(&panels_image(
                &panels,
                1000.0 * style.span,
                // The mean itself is printed on the 3D view; a longer label is cut at the bar.
                "height − mean (mm)",
                &style.arrows,
            )?)
        };
        let view = || {
            png(&surface_view(
                cols,
                rows,
                surface.unwrap_or(heights),
                style,
            )?)
        };
        // The two images are drawn serially each; side by side they take one core each (the
        // previews were a quarter of a guided frame's time with 4 SPH steps per frame).
        let (maps, view) = rayon::join(maps, view);
        Ok(Self {
            maps: maps?,
            view: view?,
        })
    }
}

fn per_frame(records: &[FrameRecord], f: impl Fn(&FrameRecord) -> Option<f64>) -> Vec<Option<f64>> {
    records.iter().map(f).collect()
}

/// Write one frame's `maps/NNNN.png` and `view/NNNN.png` into `dir/` (created), as the run
/// goes, so the previews of a long video are never held in memory.
pub fn write_preview_frame(dir: &Path, k: usize, frame: &PreviewFrame) -> Result<()> {
    for (sub, bytes) in [("maps", &frame.maps), ("view", &frame.view)] {
        crate::output::create_subdir(&dir.join(sub), 2)
            .with_context(|| format!("cannot create {}", dir.join(sub).display()))?;
        let p = dir.join(sub).join(format!("{k:04}.png"));
        std::fs::write(&p, bytes).with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}

/// Write `dir/` (created): `maps/NNNN.png`, `view/NNNN.png`, then the plots and
/// `index.html` ([`write_preview_summary`]).
pub fn write_previews(
    dir: &Path,
    frames: &[PreviewFrame],
    records: &[FrameRecord],
    stage_seconds: &std::collections::BTreeMap<String, f64>,
    notes: &[String],
) -> Result<()> {
    frames
        .par_iter()
        .enumerate()
        .try_for_each(|(k, f)| write_preview_frame(dir, k, f))?;
    write_preview_summary(dir, frames.len(), records, stage_seconds, notes)
}

/// One per-frame plot of the preview page: its file, title, y-axis unit and series.
struct PlotSpec<'a> {
    file: &'static str,
    alt: &'static str,
    title: &'static str,
    y_label: &'static str,
    series: Vec<Series<'a>>,
}

/// The y-axis unit of the tracking-error plot: `run.json`'s `tracking_error` is the RMS of the
/// level-removed fluid surface minus targets over the targets' standard deviation, and the plot
/// shows exactly those values.
const TRACKING_ERROR_UNIT: &str = "RMS / targets' std (as run.json)";

/// The per-frame plots that `records` carry figures for (the tracking plots only when some
/// frame has tracking figures), each series in the unit its label names.
fn summary_plots(records: &[FrameRecord]) -> Vec<PlotSpec<'static>> {
    let count = |v: usize| Some(v as f64);
    let mut plots = vec![
        PlotSpec {
            file: "particles.png",
            alt: "particles per frame",
            title: "Particles per frame",
            y_label: "particles",
            series: vec![
                ("fluid", per_frame(records, |r| count(r.fluid_particles))),
                ("targets", per_frame(records, |r| count(r.target_particles))),
            ],
        },
        PlotSpec {
            file: "births.png",
            alt: "births and deaths per frame",
            title: "Generation and extinction per frame",
            y_label: "particles",
            series: vec![
                ("born", per_frame(records, |r| count(r.born))),
                ("died", per_frame(records, |r| count(r.died))),
            ],
        },
        PlotSpec {
            file: "time.png",
            alt: "time per frame",
            title: "Guided simulation time per frame",
            y_label: "seconds",
            series: vec![("simulate", per_frame(records, |r| Some(r.simulate_seconds)))],
        },
    ];
    // The SPH steps each frame took (run.json's `steps`), when the fluid was guided at all.
    if records.iter().any(|r| r.steps > 0) {
        plots.push(PlotSpec {
            file: "steps.png",
            alt: "SPH steps per frame",
            title: "SPH steps per video frame",
            y_label: "steps",
            series: vec![("steps", per_frame(records, |r| count(r.steps)))],
        });
    }
    let correlation = per_frame(records, |r| r.tracking_correlation);
    let ratio = per_frame(records, |r| r.tracking_amplitude_ratio);
    if correlation.iter().chain(&ratio).any(Option::is_some) {
        plots.push(PlotSpec {
            file: "tracking.png",
            alt: "tracking fidelity",
            title: "Tracking: fluid surface vs its targets",
            y_label: "(1 = perfect)",
            series: vec![("correlation", correlation), ("amplitude ratio", ratio)],
        });
    }
    let error = per_frame(records, |r| r.tracking_error);
    if error.iter().any(Option::is_some) {
        plots.push(PlotSpec {
            file: "tracking_error.png",
            alt: "tracking error",
            title: "Tracking: RMS fluid surface − targets",
            y_label: TRACKING_ERROR_UNIT,
            series: vec![("RMS difference", error)],
        });
    }
    plots
}

/// Write the plots (`particles.png`, `births.png`, `time.png`, `steps.png` when the fluid was
/// guided, and `tracking.png` / `tracking_error.png` when the records have tracking figures) and `index.html` of `dir/`
/// for `frames` frames whose PNGs [`write_preview_frame`] wrote. `notes` (warnings about the
/// run, e.g. an ambiguous light) are shown at the top of the page.
/// `preview/camera.png`: the camera's first frame as read (before rectification) with the
/// rectified domain outlined, so that a user sees which water the run reconstructs.
pub fn write_camera_preview(
    dir: &Path,
    frame: &Frame,
    rect: &sfs::geometry::Rectification,
) -> Result<()> {
    use imageproc::drawing::draw_line_segment_mut;
    crate::output::create_subdir(dir, 1)
        .with_context(|| format!("cannot create {}", dir.display()))?;
    let (w, h) = (frame.width as u32, frame.height as u32);
    let mut img = image::RgbImage::from_fn(w, h, |x, y| {
        let v = frame.data[(y * w + x) as usize];
        let code = (sfs::Transfer::Srgb.encode(v.clamp(0.0, 1.0)) * 255.0).round() as u8;
        image::Rgb([code, code, code])
    });
    if let Some(corners) = rect.outline_in_image() {
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            // Two pixels wide: the line and its neighbour below-right.
            for off in [0.0, 1.0] {
                draw_line_segment_mut(
                    &mut img,
                    (a[0] as f32 - 0.5 + off, a[1] as f32 - 0.5),
                    (b[0] as f32 - 0.5 + off, b[1] as f32 - 0.5),
                    image::Rgb([255, 60, 30]),
                );
            }
        }
    }
    let path = dir.join("camera.png");
    img.save(&path)
        .with_context(|| format!("cannot write {}", path.display()))
}

pub fn write_preview_summary(
    dir: &Path,
    frames: usize,
    records: &[FrameRecord],
    stage_seconds: &std::collections::BTreeMap<String, f64>,
    notes: &[String],
) -> Result<()> {
    crate::output::create_subdir(dir, 1)
        .with_context(|| format!("cannot create {}", dir.display()))?;
    let specs = summary_plots(records);
    for spec in &specs {
        line_plot(
            &dir.join(spec.file),
            spec.title,
            spec.y_label,
            true,
            &spec.series,
        )?;
    }
    let plots: Vec<(&str, &str)> = specs.iter().map(|s| (s.file, s.alt)).collect();
    let plots: String = plots
        .iter()
        .map(|(f, alt)| format!("<img src=\"{f}\" alt=\"{alt}\">\n"))
        .collect();
    let rows: String = stage_seconds
        .iter()
        .map(|(name, s)| format!("<tr><td>{name}</td><td>{s:.2}</td></tr>"))
        .collect();
    let html = format!(
        r#"<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>fluidrec preview</title>
<style>
body {{ font-family: sans-serif; margin: 1em 1.5em; color: #222; }}
img {{ max-width: 100%; }}
.row {{ display: flex; gap: 0.8em; flex-wrap: wrap; align-items: flex-start; }}
table {{ border-collapse: collapse; }} td {{ padding: 2px 10px; border-bottom: 1px solid #ddd; }}
p {{ margin: 0.4em 0; }}
.warn {{ background: #fff3cd; border: 1px solid #e0b400; padding: 0.5em; }}
</style></head>
<body>
<h1>fluidrec preview</h1>
{notes}<p>Top: the input frame (arrow: where the light comes from), the shape-from-shading height and
the reconstructed fluid surface on one colour scale. Below: the fluid surface in 3D, heights
about the mean exaggerated by the factor printed on it, lit from the run's light.</p>
<p><button id="play">play</button>
<input id="frame" type="range" min="0" max="{last}" value="0" style="width: 50%">
<span id="label">frame 0 / {last}</span></p>
<div><img id="maps" src="maps/0000.png" alt="maps"></div>
<div class="row"><img id="view" src="view/0000.png" alt="3D view of the fluid surface">
<img id="error" src="error/0000.png" alt="error against the ground truth" onerror="this.style.display='none'"></div>
<div><img src="camera.png" alt="the camera's first frame, the rectified domain outlined in red" onerror="this.style.display='none'"></div>
<h2>Run</h2>
<div class="row">{plots}<img src="error.png" alt="error against the ground truth per frame" onerror="this.style.display='none'">
<table><tr><th>stage</th><th>seconds</th></tr>{rows}</table></div>
<script>
const slider = document.getElementById('frame');
const pad = k => String(k).padStart(4, '0');
function show(k) {{
  for (const id of ['maps', 'view', 'error']) {{
    document.getElementById(id).src = id + '/' + pad(k) + '.png';
  }}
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
        notes = notes
            .iter()
            .map(|n| format!("<p class=\"warn\">{}</p>\n", html_escape(n)))
            .collect::<String>(),
    );
    std::fs::write(dir.join("index.html"), html).context("cannot write preview/index.html")
}

/// `text` with the characters HTML gives a meaning escaped.
fn html_escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::style::{nice_floor, nice_round};
    use super::*;
    use crate::manifest::frame_path;
    use guiding::Scene;
    use sfs::HeightField;

    fn scene() -> Scene {
        Scene {
            width: 1.0,
            height: 0.8,
            depth: 0.1,
        }
    }

    #[test]
    fn plots_render_with_the_embedded_font() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("p.png");
        line_plot(
            &p,
            "test",
            "y",
            false,
            &[("a", vec![Some(1.0), None, Some(-2.0)])],
        )
        .unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (560, 320));
        // Something was drawn: not all white.
        assert!(img.pixels().any(|p| p.0 != [255, 255, 255]));
    }

    #[test]
    fn exaggeration_makes_the_height_std_five_percent_of_the_width() {
        // A 5 mm std on a 1 m frame: ×10 shows it as 5 cm.
        let h: Vec<f32> = (0..1000)
            .map(|i| 0.1 + 0.005 * std::f32::consts::SQRT_2 * (i as f32 * 0.37).sin())
            .collect();
        let s = PreviewStyle::new(scene(), &h, &[[0.5, 0.0, 0.8]]);
        assert!((s.std - 0.005).abs() < 2e-4, "std {}", s.std);
        assert_eq!(s.exaggeration, 10.0);
        assert!((s.mean - 0.1).abs() < 1e-4);
        // A 2 cm std needs ×2; still water is shown at true scale.
        let big: Vec<f32> = h.iter().map(|z| 0.1 + 4.0 * (z - 0.1)).collect();
        assert_eq!(PreviewStyle::new(scene(), &big, &[]).exaggeration, 2.0);
        assert_eq!(
            PreviewStyle::new(scene(), &[0.1; 10], &[]).exaggeration,
            1.0
        );
        assert_eq!(nice_floor(37.0), 20.0);
        assert_eq!(nice_floor(0.7), 0.5);
        assert_eq!(nice_round(4.9), 5.0);
        assert_eq!(nice_round(9.99), 10.0);
        assert_eq!(nice_round(3.0), 2.0);
        assert_eq!(nice_round(3.5), 5.0);
    }

    /// A wavy surface in the 3D view has visible contrast: the shading varies across the
    /// crests far more than over a flat surface.
    #[test]
    fn the_3d_view_shows_the_waves() {
        let (cols, rows) = (64usize, 48usize);
        let dx = 1.0 / cols as f32;
        let wave = |amp: f32| -> Vec<f32> {
            (0..rows * cols)
                .map(|i| 0.1 + amp * ((i % cols) as f32 * dx * 20.0).sin())
                .collect()
        };
        let spread = |data: &[f32]| {
            let style = PreviewStyle::new(scene(), &wave(0.005), &[[0.7, 0.0, 0.7]]);
            let img = surface_view(cols, rows, data, &style).unwrap();
            // Luminance spread over the rendered pixels in the middle of the image.
            let lum: Vec<f32> = (150..300)
                .flat_map(|y| (150..400).map(move |x| (x, y)))
                .map(|(x, y)| img.get_pixel(x, y).0.iter().map(|&c| f32::from(c)).sum())
                .collect();
            let m = lum.iter().sum::<f32>() / lum.len() as f32;
            (lum.iter().map(|l| (l - m).powi(2)).sum::<f32>() / lum.len() as f32).sqrt()
        };
        let (wavy, flat) = (spread(&wave(0.005)), spread(&wave(0.0)));
        assert!(wavy > 3.0 * flat.max(1.0), "wavy {wavy}, flat {flat}");
    }

    #[test]
    fn the_light_arrow_points_towards_the_light() {
        // Light from the right (+x): the arrow's yellow pixels lie right of the centre.
        let frame = Frame::filled(80, 60, 0.5);
        let h = vec![0.1f32; 80 * 60];
        let style = PreviewStyle::new(scene(), &h, &[[1.0, 0.0, 1.0]]);
        let maps = panels_image(
            &[("input", map_panel(80, 60, 4, |c, r| gray(&frame, c, r)))],
            1.0,
            "mm",
            &style.arrows,
        )
        .unwrap();
        let (pw, top, ph) = (320u32, 28u32, 240u32);
        let (mut left, mut right) = (0, 0);
        for y in top..top + ph {
            for x in 0..pw {
                let p = maps.get_pixel(x, y).0;
                if p[0] > 200 && p[1] > 150 && p[2] < 80 {
                    if x < pw / 2 { left += 1 } else { right += 1 }
                }
            }
        }
        assert!(right > 100 && left < 10, "left {left}, right {right}");
    }

    #[test]
    fn previews_and_ground_truth_are_written() {
        let dir = tempfile::tempdir().unwrap();
        let (cols, rows) = (40usize, 32usize);
        let dx = 1.0 / cols as f32;
        let truth: Vec<HeightField> = (0..2)
            .map(|k| {
                HeightField::from_fn(cols, rows, dx, |x, y| {
                    0.1 + 0.01 * (10.0 * x + y + k as f32).sin()
                })
            })
            .collect();
        for kind in ["heights", "surface"] {
            std::fs::create_dir_all(dir.path().join(kind)).unwrap();
        }
        let style = PreviewStyle::new(
            Scene {
                width: 1.0,
                height: 0.8,
                depth: 0.1,
            },
            &truth[0].data,
            &[[0.5, 0.5, 0.7], [-0.5, -0.5, 0.7]],
        );
        let frame = Frame::filled(cols, rows, 0.5);
        let mut previews = Vec::new();
        let mut records = Vec::new();
        for (k, t) in truth.iter().enumerate() {
            let mut s = t.data.clone();
            s[0] = f32::NAN;
            let h: Vec<f32> = t.data.iter().map(|z| z + 0.002).collect();
            sfs::npy::write_npy_f32(&frame_path(dir.path(), "heights", k, "npy"), rows, cols, &h)
                .unwrap();
            sfs::npy::write_npy_f32(&frame_path(dir.path(), "surface", k, "npy"), rows, cols, &s)
                .unwrap();
            previews.push(PreviewFrame::capture(&frame, &h, &s, &style).unwrap());
            records.push(FrameRecord {
                index: k,
                tracking_correlation: Some(0.9),
                tracking_amplitude_ratio: Some(0.8),
                ..Default::default()
            });
        }
        let p = dir.path().join("preview");
        let notes = ["warning: <ambiguous> & co".to_string()];
        write_previews(&p, &previews, &records, &Default::default(), &notes).unwrap();
        let errors = write_ground_truth(dir.path(), &truth).unwrap();
        for f in [
            "maps/0001.png",
            "view/0001.png",
            "particles.png",
            "births.png",
            "tracking.png",
            "error/0001.png",
            "error.png",
        ] {
            assert!(p.join(f).exists(), "{f}");
        }
        assert!(!p.join("tracking_error.png").exists());
        let index = std::fs::read_to_string(p.join("index.html")).unwrap();
        assert!(index.contains("tracking.png"));
        assert!(
            index.contains("<p class=\"warn\">warning: &lt;ambiguous&gt; &amp; co</p>"),
            "the note is shown, escaped"
        );
        // The SfS heights are 2 mm high everywhere; the surface is exact where there is fluid.
        assert!((errors[1].sfs - 0.002).abs() < 1e-5, "{:?}", errors[1]);
        assert!(errors[1].surface.unwrap() < 1e-6);
    }

    #[test]
    fn tracking_error_is_plotted_in_run_json_unit() {
        // run.json's tracking_error is a fraction of the targets' std; the plot shows the same
        // numbers under a label that says so (it once showed 1000× them labelled mm).
        let records: Vec<FrameRecord> = [0.11, 0.3, 0.2]
            .iter()
            .enumerate()
            .map(|(k, &e)| FrameRecord {
                index: k,
                tracking_error: Some(e),
                ..Default::default()
            })
            .collect();
        let plots = summary_plots(&records);
        let spec = plots
            .iter()
            .find(|p| p.file == "tracking_error.png")
            .expect("a tracking error plot");
        assert!(spec.y_label.contains("std"), "{}", spec.y_label);
        assert!(!spec.y_label.contains("mm"), "{}", spec.y_label);
        let plotted: Vec<f64> = spec.series[0].1.iter().map(|v| v.unwrap()).collect();
        let recorded: Vec<f64> = records.iter().map(|r| r.tracking_error.unwrap()).collect();
        assert_eq!(plotted, recorded);
        // The JSON field the label refers to holds those values.
        let json = serde_json::to_value(&records[1]).unwrap();
        assert_eq!(json["tracking_error"].as_f64(), Some(0.3));
        // No tracking figures, no tracking plots.
        let none = summary_plots(&[FrameRecord::default()]);
        assert!(none.iter().all(|p| !p.file.starts_with("tracking")));
    }

    #[test]
    fn steps_per_frame_are_plotted_as_run_json_records_them() {
        let records: Vec<FrameRecord> = [20, 23, 19]
            .iter()
            .enumerate()
            .map(|(k, &steps)| FrameRecord {
                index: k,
                steps,
                ..Default::default()
            })
            .collect();
        let plots = summary_plots(&records);
        let spec = plots
            .iter()
            .find(|p| p.file == "steps.png")
            .expect("a steps plot");
        let plotted: Vec<f64> = spec.series[0].1.iter().map(|v| v.unwrap()).collect();
        assert_eq!(plotted, [20.0, 23.0, 19.0]);
        let json = serde_json::to_value(&records[1]).unwrap();
        assert_eq!(json["steps"].as_u64(), Some(23));
        // A targets-only run guides nothing: no steps plot.
        let none = summary_plots(&[FrameRecord::default()]);
        assert!(none.iter().all(|p| p.file != "steps.png"));
    }
}
