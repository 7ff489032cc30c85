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

use crate::manifest::{FrameRecord, frame_path};
use anyhow::{Context, Result};
use guiding::Scene;
use image::{ImageFormat, Rgb, RgbImage};
use plotters::coord::Shift;
use plotters::prelude::*;
use rayon::prelude::*;
use sfs::{Frame, HeightField};
use sph_core::Vec3;
use std::io::Cursor;
use std::path::Path;
use std::sync::Once;

/// The embedded font of the plots (DejaVu Sans; licence in `cli/assets/`).
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The on-screen size of the waves in the 3D view: the height std times the exaggeration is
/// this fraction of the frame width.
const WAVE_FRACTION: f32 = 0.05;

/// A light direction to show as an arrow on the input frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LightArrow {
    /// Direction towards the light, z up (need not be unit).
    pub direction: [f32; 3],
    /// Label drawn at the arrow's tip (e.g. `light`, `or`).
    pub label: String,
}

/// How a run's previews look; resolved once per run from a sample of its heights.
#[derive(Debug, Clone, PartialEq)]
pub struct PreviewStyle {
    /// The frame footprint and still depth.
    pub scene: Scene,
    /// Mean of the sampled heights (m): the white of the colour scale.
    pub mean: f32,
    /// Half the colour range (m): `mean ± span` are the ends of the scale.
    pub span: f32,
    /// Standard deviation of the sampled heights about their mean (m).
    pub std: f32,
    /// Vertical exaggeration of the 3D view (heights about the mean): the 1–2–5 value nearest
    /// (on a log scale) to the one that makes `std · exaggeration = 5 %` of the frame width;
    /// at least 1.
    pub exaggeration: f32,
    /// Unit direction towards the light that shades the 3D view (the run's first light).
    pub light: Vec3,
    /// Arrows on the input frame: every candidate light (two when the azimuth's sign is
    /// ambiguous); empty when the run has no light.
    pub arrows: Vec<LightArrow>,
}

/// The value of the 1–2–5 series nearest to `x` on a log scale.
fn nice_round(x: f32) -> f32 {
    let lo = nice_floor(x);
    let m = lo / 10f32.powf(lo.log10().floor());
    let hi = lo * if (m - 2.0).abs() < 0.01 { 2.5 } else { 2.0 };
    if (x / lo).ln() <= (hi / x).ln() {
        lo
    } else {
        hi
    }
}

/// The largest value of the 1–2–5 series that is at most `x`.
fn nice_floor(x: f32) -> f32 {
    if !(x.is_finite() && x > 0.0) {
        return 1.0;
    }
    let p = 10f32.powf(x.log10().floor());
    let m = x / p;
    let f = if m >= 5.0 {
        5.0
    } else if m >= 2.0 {
        2.0
    } else {
        1.0
    };
    f * p
}

impl PreviewStyle {
    /// The style of a run over `scene` whose heights are sampled in `heights` (non-finite
    /// values ignored), lit by `lights` (directions towards the light, z up; the first shades
    /// the 3D view, each one gets an arrow).
    pub fn new(scene: Scene, heights: &[f32], lights: &[[f32; 3]]) -> Self {
        let mut v: Vec<f32> = heights.iter().copied().filter(|z| z.is_finite()).collect();
        let (mean, std, span) = if v.is_empty() {
            (scene.depth, 0.0, 0.001)
        } else {
            let n = v.len() as f64;
            let mean = v.iter().map(|&z| f64::from(z)).sum::<f64>() / n;
            let var = v
                .iter()
                .map(|&z| (f64::from(z) - mean).powi(2))
                .sum::<f64>()
                / n;
            let mean = mean as f32;
            v.sort_by(f32::total_cmp);
            let at = |q: f32| v[((v.len() - 1) as f32 * q) as usize];
            let span = (at(0.99) - mean).max(mean - at(0.01)).max(0.001);
            (mean, var.sqrt() as f32, span)
        };
        let exaggeration = if std > 0.0 {
            nice_round(WAVE_FRACTION * scene.width / std).max(1.0)
        } else {
            1.0
        };
        let unit = |d: &[f32; 3]| Vec3::new(d[0], d[1], d[2]).try_normalize(1e-9);
        let light = lights
            .first()
            .and_then(unit)
            .unwrap_or_else(|| Vec3::new(-0.4, 0.5, 0.77).normalize());
        let arrows = lights
            .iter()
            .enumerate()
            .map(|(k, d)| LightArrow {
                direction: *d,
                label: if k == 0 { "light".into() } else { "or".into() },
            })
            .collect();
        Self {
            scene,
            mean,
            span,
            std,
            exaggeration,
            light,
            arrows,
        }
    }

    fn colour(&self, z: f32) -> Rgb<u8> {
        diverging((z - self.mean) / self.span)
    }
}

/// Blue (low) → white (0) → red (high) for `t` in [−1, 1] (ColorBrewer RdBu).
fn diverging(t: f32) -> Rgb<u8> {
    const STOPS: [[f32; 3]; 5] = [
        [33.0, 102.0, 172.0],
        [103.0, 169.0, 207.0],
        [247.0, 247.0, 247.0],
        [239.0, 138.0, 98.0],
        [178.0, 24.0, 43.0],
    ];
    let t = (t.clamp(-1.0, 1.0) + 1.0) * 2.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f32;
    let c = |k: usize| STOPS[i][k] + f * (STOPS[i + 1][k] - STOPS[i][k]);
    Rgb([c(0) as u8, c(1) as u8, c(2) as u8])
}

const HOLE: Rgb<u8> = Rgb([60, 60, 60]);
const BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is embedded and valid; a failure here would be a build defect.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Draw on `img` with plotters (text, arrows) over what is already there.
fn annotate(
    img: &mut RgbImage,
    draw: impl FnOnce(&Area<'_>) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<()> {
    register_font();
    let (w, h) = img.dimensions();
    let mut raw = std::mem::take(img).into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut raw, (w, h)).into_drawing_area();
        draw(&root).map_err(|e| anyhow::anyhow!("preview drawing: {e}"))?;
        root.present()
            .map_err(|e| anyhow::anyhow!("preview drawing: {e}"))?;
    }
    *img = RgbImage::from_raw(w, h, raw).context("preview buffer")?;
    Ok(())
}

fn text_style(size: u32) -> TextStyle<'static> {
    ("sans-serif", size).into_font().color(&BLACK)
}

/// Round tick values of the 1–2–5 series within `[-span, span]`, about five of them.
fn ticks(span: f32) -> Vec<f32> {
    let step = nice_floor(span / 2.0).max(f32::MIN_POSITIVE);
    let n = (span / step).floor() as i32;
    (-n..=n).map(|k| k as f32 * step).collect()
}

/// A vertical colour bar at `(x, y)` of `h` pixels for values `[-span, span]` in mm (top =
/// high), with ticks and a label above it.
fn colour_bar(
    img: &mut RgbImage,
    (x, y, h): (u32, u32, u32),
    span_mm: f32,
    label: &str,
) -> Result<()> {
    let w = 16;
    for j in 0..h {
        let t = 1.0 - 2.0 * j as f32 / (h - 1).max(1) as f32;
        let c = diverging(t);
        for i in 0..w {
            img.put_pixel(x + i, y + j, c);
        }
    }
    let label = label.to_string();
    annotate(img, |root| {
        root.draw(&Rectangle::new(
            [(x as i32, y as i32), ((x + w) as i32, (y + h) as i32)],
            BLACK.stroke_width(1),
        ))?;
        for v in ticks(span_mm) {
            let py = y as i32 + ((1.0 - (v / span_mm + 1.0) / 2.0) * (h - 1) as f32) as i32;
            root.draw(&PathElement::new(
                vec![((x + w) as i32, py), ((x + w + 4) as i32, py)],
                BLACK,
            ))?;
            let s = if v.abs() < 1e-6 {
                "0".to_string()
            } else if (v.round() - v).abs() < 1e-3 {
                format!("{v:+.0}")
            } else {
                format!("{v:+.1}")
            };
            root.draw(&Text::new(s, ((x + w + 7) as i32, py - 7), text_style(13)))?;
        }
        let (first, second) = label.split_once(" (").unwrap_or((&label, ""));
        root.draw(&Text::new(
            first.to_string(),
            (x as i32 - 20, y as i32 - 36),
            text_style(13),
        ))?;
        if !second.is_empty() {
            root.draw(&Text::new(
                format!("({second}"),
                (x as i32 - 20, y as i32 - 20),
                text_style(13),
            ))?;
        }
        Ok(())
    })
}

/// Integer upscale so a panel of `cols` pixels is at least 320 pixels wide.
fn panel_scale(cols: usize) -> u32 {
    (320usize.div_ceil(cols.max(1))).max(1) as u32
}

fn map_panel(
    cols: usize,
    rows: usize,
    s: u32,
    pixel: impl Fn(usize, usize) -> Rgb<u8>,
) -> RgbImage {
    RgbImage::from_fn(cols as u32 * s, rows as u32 * s, |x, y| {
        pixel((x / s) as usize, (y / s) as usize)
    })
}

/// Panels side by side under their titles, a colour bar in mm at the right, arrows drawn on
/// panel 0 when given.
fn panels_image(
    panels: &[(&str, RgbImage)],
    span_mm: f32,
    bar_label: &str,
    arrows: &[LightArrow],
) -> Result<RgbImage> {
    let (pw, ph) = panels[0].1.dimensions();
    let (gap, top, bar) = (10u32, 28u32, 110u32);
    let n = panels.len() as u32;
    let (w, h) = (n * pw + (n - 1) * gap + bar, ph + top + 8);
    let mut img = RgbImage::from_pixel(w, h, BACKGROUND);
    for (k, (_, p)) in panels.iter().enumerate() {
        image::imageops::overlay(
            &mut img,
            p,
            i64::from(k as u32 * (pw + gap)),
            i64::from(top),
        );
    }
    colour_bar(
        &mut img,
        (
            n * pw + (n - 1) * gap + 30,
            top + 40,
            ph.saturating_sub(48).max(40),
        ),
        span_mm,
        bar_label,
    )?;
    annotate(&mut img, |root| {
        for (k, (title, _)) in panels.iter().enumerate() {
            root.draw(&Text::new(
                title.to_string(),
                ((k as u32 * (pw + gap)) as i32 + 2, 6),
                text_style(15),
            ))?;
        }
        // The light's azimuth on the input: from the centre towards where the light is
        // (x right, y up the image).
        let (cx, cy) = ((pw / 2) as f32, (top + ph / 2) as f32);
        let len = 0.38 * pw.min(ph) as f32;
        let colours = [RGBColor(255, 200, 0), RGBColor(0, 220, 255)];
        for (k, a) in arrows.iter().enumerate() {
            let (lx, ly) = (a.direction[0], a.direction[1]);
            let norm = lx.hypot(ly);
            if norm < 1e-6 {
                continue;
            }
            let (ux, uy) = (lx / norm, -ly / norm);
            let tip = (cx + len * ux, cy + len * uy);
            let colour = colours[k % colours.len()];
            let head = |side: f32| {
                (
                    (tip.0 - 12.0 * ux + side * 7.0 * uy) as i32,
                    (tip.1 - 12.0 * uy - side * 7.0 * ux) as i32,
                )
            };
            let shaft = vec![(cx as i32, cy as i32), (tip.0 as i32, tip.1 as i32)];
            root.draw(&PathElement::new(shaft.clone(), BLACK.stroke_width(6)))?;
            root.draw(&PathElement::new(shaft, colour.stroke_width(3)))?;
            let tri = vec![(tip.0 as i32, tip.1 as i32), head(1.0), head(-1.0)];
            root.draw(&Polygon::new(tri.clone(), colour.filled()))?;
            root.draw(&PathElement::new(
                [tri.clone(), vec![tri[0]]].concat(),
                BLACK.stroke_width(1),
            ))?;
            let azimuth = ly.atan2(lx).to_degrees();
            let elevation = a.direction[2].atan2(norm).to_degrees();
            let label = format!("{} {azimuth:.0}°, {elevation:.0}° up", a.label);
            let lx_px = (tip.0 + 6.0 * ux - if ux < 0.0 { 120.0 } else { 0.0 }) as i32;
            let ly_px = (tip.1 + 8.0 * uy - 8.0) as i32;
            let (lx_px, ly_px) = (
                lx_px.clamp(2, pw as i32 - 110),
                ly_px.clamp(top as i32 + 2, (top + ph) as i32 - 18),
            );
            root.draw(&Rectangle::new(
                [(lx_px - 2, ly_px - 1), (lx_px + 112, ly_px + 16)],
                WHITE.mix(0.8).filled(),
            ))?;
            root.draw(&Text::new(label, (lx_px, ly_px), text_style(13)))?;
        }
        Ok(())
    })?;
    Ok(img)
}

/// The oblique, lit, exaggerated view of a height map (`NaN` = no fluid).
fn surface_view(cols: usize, rows: usize, data: &[f32], style: &PreviewStyle) -> Result<RgbImage> {
    let (width, height) = (640u32, 420u32);
    let (render_w, top) = (520u32, 44u32);
    let dx = style.scene.width / cols as f32;
    let e = style.exaggeration;
    let lift = |z: f32| style.mean + e * (z - style.mean);
    let at = |c: usize, r: usize| data[r * cols + c];
    let pos = |c: usize, r: usize, z: f32| {
        Vec3::new(
            (c as f32 + 0.5) * dx,
            (rows as f32 - r as f32 - 0.5) * dx,
            z,
        )
    };
    // Camera from the front-left, 40° above the horizon, orthographic.
    let (yaw, el) = (25f32.to_radians(), 40f32.to_radians());
    let right = Vec3::new(yaw.cos(), -yaw.sin(), 0.0);
    let forward = Vec3::new(yaw.sin() * el.cos(), yaw.cos() * el.cos(), -el.sin());
    let up = right.cross(&forward);
    let (sw, sh) = (style.scene.width, style.scene.height);
    let ztop = lift(style.mean + 1.5 * style.span).max(style.scene.depth);
    let mut x0 = f32::MAX;
    let mut x1 = f32::MIN;
    let mut y0 = f32::MAX;
    let mut y1 = f32::MIN;
    for x in [0.0, sw] {
        for y in [0.0, sh] {
            for z in [0.0, ztop] {
                let p = Vec3::new(x, y, z);
                let (a, b) = (p.dot(&right), p.dot(&up));
                (x0, x1, y0, y1) = (x0.min(a), x1.max(a), y0.min(b), y1.max(b));
            }
        }
    }
    let scale = ((render_w - 16) as f32 / (x1 - x0)).min((height - top - 12) as f32 / (y1 - y0));
    let project = |p: &Vec3| {
        (
            8.0 + (p.dot(&right) - x0) * scale,
            (height - 6) as f32 - (p.dot(&up) - y0) * scale,
            p.dot(&forward),
        )
    };
    let mut img = RgbImage::from_pixel(width, height, BACKGROUND);
    let mut depth = vec![f32::MAX; (width * height) as usize];
    let light = style.light;
    let mut fill = |q: [Vec3; 4], colour: Rgb<u8>| {
        let p = q.map(|v| project(&v));
        for tri in [[p[0], p[1], p[2]], [p[0], p[2], p[3]]] {
            raster_triangle(&mut img, &mut depth, tri, colour);
        }
    };
    let shade = |n: Vec3, base: Rgb<u8>| {
        let k = 0.3 + 0.7 * n.normalize().dot(&light).max(0.0);
        Rgb(base.0.map(|c| (f32::from(c) * k).min(255.0) as u8))
    };
    for r in 0..rows.saturating_sub(1) {
        for c in 0..cols.saturating_sub(1) {
            let z = [at(c, r), at(c + 1, r), at(c + 1, r + 1), at(c, r + 1)];
            if z.iter().any(|v| !v.is_finite()) {
                continue;
            }
            let zl = z.map(lift);
            // Row r is further up the image (larger y) than row r + 1.
            let dzdx = 0.5 * ((zl[1] - zl[0]) + (zl[2] - zl[3])) / dx;
            let dzdy = 0.5 * ((zl[0] - zl[3]) + (zl[1] - zl[2])) / dx;
            let mean = 0.25 * z.iter().sum::<f32>();
            let colour = shade(Vec3::new(-dzdx, -dzdy, 1.0), style.colour(mean));
            fill(
                [
                    pos(c, r, zl[0]),
                    pos(c + 1, r, zl[1]),
                    pos(c + 1, r + 1, zl[2]),
                    pos(c, r + 1, zl[3]),
                ],
                colour,
            );
        }
    }
    // The water's front and left sides down to the floor, so the depth reads at a glance.
    let side = Rgb([150, 185, 215]);
    let front = rows - 1;
    for c in 0..cols.saturating_sub(1) {
        let (a, b) = (at(c, front), at(c + 1, front));
        if a.is_finite() && b.is_finite() {
            fill(
                [
                    pos(c, front, 0.0),
                    pos(c + 1, front, 0.0),
                    pos(c + 1, front, lift(b)),
                    pos(c, front, lift(a)),
                ],
                shade(Vec3::new(0.0, -1.0, 2.0), side),
            );
        }
    }
    for r in 0..rows.saturating_sub(1) {
        let (a, b) = (at(0, r), at(0, r + 1));
        if a.is_finite() && b.is_finite() {
            fill(
                [
                    pos(0, r, 0.0),
                    pos(0, r + 1, 0.0),
                    pos(0, r + 1, lift(b)),
                    pos(0, r, lift(a)),
                ],
                shade(Vec3::new(-1.0, 0.0, 2.0), side),
            );
        }
    }
    colour_bar(
        &mut img,
        (render_w + 36, top + 50, height - top - 100),
        1000.0 * style.span,
        "height − mean (mm)",
    )?;
    let l = style.light;
    let lines = [
        format!(
            "fluid surface: heights about the mean ×{} (vertical exaggeration)",
            e
        ),
        format!(
            "lit from the run's light: azimuth {:.0}°, elevation {:.0}°; mean {:.1} mm, std {:.1} mm",
            l.y.atan2(l.x).to_degrees(),
            l.z.atan2(l.x.hypot(l.y)).to_degrees(),
            1000.0 * style.mean,
            1000.0 * style.std,
        ),
    ];
    annotate(&mut img, |root| {
        for (k, s) in lines.iter().enumerate() {
            root.draw(&Text::new(
                s.clone(),
                (6, 4 + 18 * k as i32),
                text_style(14),
            ))?;
        }
        Ok(())
    })?;
    Ok(img)
}

/// Fill a screen-space triangle `(x, y, depth)` with a depth test (nearer = smaller).
fn raster_triangle(
    img: &mut RgbImage,
    depth: &mut [f32],
    [a, b, c]: [(f32, f32, f32); 3],
    colour: Rgb<u8>,
) {
    let (w, h) = img.dimensions();
    let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
    if area.abs() < 1e-12 {
        return;
    }
    let xmin = a.0.min(b.0).min(c.0).floor().max(0.0) as u32;
    let xmax = (a.0.max(b.0).max(c.0).ceil() as i64).clamp(0, i64::from(w) - 1) as u32;
    let ymin = a.1.min(b.1).min(c.1).floor().max(0.0) as u32;
    let ymax = (a.1.max(b.1).max(c.1).ceil() as i64).clamp(0, i64::from(h) - 1) as u32;
    for py in ymin..=ymax {
        for px in xmin..=xmax {
            let (x, y) = (px as f32 + 0.5, py as f32 + 0.5);
            let w0 = ((b.0 - x) * (c.1 - y) - (b.1 - y) * (c.0 - x)) / area;
            let w1 = ((c.0 - x) * (a.1 - y) - (c.1 - y) * (a.0 - x)) / area;
            let w2 = 1.0 - w0 - w1;
            // A small tolerance closes the cracks between neighbouring cells.
            if w0 < -1e-3 || w1 < -1e-3 || w2 < -1e-3 {
                continue;
            }
            let z = w0 * a.2 + w1 * b.2 + w2 * c.2;
            let k = (py * w + px) as usize;
            if z < depth[k] {
                depth[k] = z;
                img.put_pixel(px, py, colour);
            }
        }
    }
}

fn gray(frame: &Frame, c: usize, r: usize) -> Rgb<u8> {
    let v = (frame.get(c, r).clamp(0.0, 1.0) * 255.0) as u8;
    Rgb([v, v, v])
}

fn png(img: &RgbImage) -> Result<Vec<u8>> {
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, ImageFormat::Png)
        .context("cannot encode a preview PNG")?;
    Ok(out.into_inner())
}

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
        let mut panels = vec![
            ("input", map_panel(cols, rows, s, |c, r| gray(frame, c, r))),
            ("shape from shading", map(heights)),
        ];
        if let Some(surf) = surface {
            panels.push(("fluid surface (grey: no fluid)", map(surf)));
        }
        let maps = panels_image(
            &panels,
            1000.0 * style.span,
            // The mean itself is printed on the 3D view; a longer label is cut at the bar.
            "height − mean (mm)",
            &style.arrows,
        )?;
        let view = surface_view(cols, rows, surface.unwrap_or(heights), style)?;
        Ok(Self {
            maps: png(&maps)?,
            view: png(&view)?,
        })
    }
}

/// One line of a plot: its label and a value per frame (`None` = not measured).
type Series<'a> = (&'a str, Vec<Option<f64>>);

/// A line plot of `series` against the frame index into a PNG. The y range spans the data
/// (and 0 when `from_zero`).
fn line_plot(
    path: &Path,
    title: &str,
    y_label: &str,
    from_zero: bool,
    series: &[Series<'_>],
) -> Result<()> {
    register_font();
    let (w, h) = (560u32, 320u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("plot {title}: {e}");
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let n = series.iter().map(|s| s.1.len()).max().unwrap_or(1).max(2);
        let values = || series.iter().flat_map(|s| s.1.iter().flatten().copied());
        let (mut lo, mut hi) =
            values().fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
        if lo > hi {
            (lo, hi) = (0.0, 1.0);
        }
        if from_zero {
            lo = lo.min(0.0);
        }
        let pad = ((hi - lo) * 0.08).max(1e-9);
        let (lo, hi) = (
            if from_zero && lo >= 0.0 {
                0.0
            } else {
                lo - pad
            },
            hi + pad,
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(0f64..(n - 1) as f64, lo..hi)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("frame")
            .y_desc(y_label)
            .draw()
            .map_err(|e| err(&e))?;
        let colours = [BLUE, RED, GREEN, MAGENTA];
        for (k, (label, values)) in series.iter().enumerate() {
            let colour = colours[k % colours.len()];
            chart
                .draw_series(LineSeries::new(
                    values
                        .iter()
                        .enumerate()
                        .filter_map(|(i, v)| v.map(|v| (i as f64, v))),
                    colour.stroke_width(2),
                ))
                .map_err(|e| err(&e))?
                .label(*label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    RgbImage::from_raw(w, h, buf)
        .context("plot buffer")?
        .save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

fn per_frame(records: &[FrameRecord], f: impl Fn(&FrameRecord) -> Option<f64>) -> Vec<Option<f64>> {
    records.iter().map(f).collect()
}

/// Write one frame's `maps/NNNN.png` and `view/NNNN.png` into `dir/` (created), as the run
/// goes, so the previews of a long video are never held in memory.
pub fn write_preview_frame(dir: &Path, k: usize, frame: &PreviewFrame) -> Result<()> {
    for (sub, bytes) in [("maps", &frame.maps), ("view", &frame.view)] {
        std::fs::create_dir_all(dir.join(sub))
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

/// Write the plots (`particles.png`, `births.png`, `time.png`, and `tracking.png` /
/// `tracking_error.png` when the records have tracking figures) and `index.html` of `dir/`
/// for `frames` frames whose PNGs [`write_preview_frame`] wrote. `notes` (warnings about the
/// run, e.g. an ambiguous light) are shown at the top of the page.
pub fn write_preview_summary(
    dir: &Path,
    frames: usize,
    records: &[FrameRecord],
    stage_seconds: &std::collections::BTreeMap<String, f64>,
    notes: &[String],
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let count = |v: usize| Some(v as f64);
    line_plot(
        &dir.join("particles.png"),
        "Particles per frame",
        "particles",
        true,
        &[
            ("fluid", per_frame(records, |r| count(r.fluid_particles))),
            ("targets", per_frame(records, |r| count(r.target_particles))),
        ],
    )?;
    line_plot(
        &dir.join("births.png"),
        "Generation and extinction per frame",
        "particles",
        true,
        &[
            ("born", per_frame(records, |r| count(r.born))),
            ("died", per_frame(records, |r| count(r.died))),
        ],
    )?;
    line_plot(
        &dir.join("time.png"),
        "Guided simulation time per frame",
        "seconds",
        true,
        &[("simulate", per_frame(records, |r| Some(r.simulate_seconds)))],
    )?;
    let mut plots = vec![
        ("particles.png", "particles per frame"),
        ("births.png", "births and deaths per frame"),
        ("time.png", "time per frame"),
    ];
    let correlation = per_frame(records, |r| r.tracking_correlation);
    let ratio = per_frame(records, |r| r.tracking_amplitude_ratio);
    if correlation.iter().chain(&ratio).any(Option::is_some) {
        line_plot(
            &dir.join("tracking.png"),
            "Tracking: fluid surface vs its targets",
            "(1 = perfect)",
            true,
            &[("correlation", correlation), ("amplitude ratio", ratio)],
        )?;
        plots.push(("tracking.png", "tracking fidelity"));
    }
    let error = per_frame(records, |r| r.tracking_error.map(|e| 1000.0 * e));
    if error.iter().any(Option::is_some) {
        line_plot(
            &dir.join("tracking_error.png"),
            "Tracking: RMS fluid surface − targets",
            "mm",
            true,
            &[("RMS difference", error)],
        )?;
        plots.push(("tracking_error.png", "tracking error"));
    }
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

/// Per-frame error figures against the truth, in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameError {
    /// RMS of SfS height − truth.
    pub sfs: f64,
    /// RMS of fluid surface − truth where there is fluid (`None` without fluid).
    pub surface: Option<f64>,
    /// The same with the frame's mean offset removed.
    pub surface_level_removed: Option<f64>,
}

fn frame_error(truth: &[f32], heights: &[f32], surface: &[f32]) -> FrameError {
    let rms = |pairs: &[(f64, f64)], offset: f64| {
        (pairs
            .iter()
            .map(|(a, b)| (b - a - offset).powi(2))
            .sum::<f64>()
            / pairs.len().max(1) as f64)
            .sqrt()
    };
    let pair = |other: &[f32]| -> Vec<(f64, f64)> {
        truth
            .iter()
            .zip(other)
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .map(|(&a, &b)| (f64::from(a), f64::from(b)))
            .collect()
    };
    let h = pair(heights);
    let s = pair(surface);
    let offset = s.iter().map(|(a, b)| b - a).sum::<f64>() / s.len().max(1) as f64;
    FrameError {
        sfs: rms(&h, 0.0),
        surface: (!s.is_empty()).then(|| rms(&s, 0.0)),
        surface_level_removed: (!s.is_empty()).then(|| rms(&s, offset)),
    }
}

/// With ground truth (the demo): error maps `preview/error/NNNN.png` (SfS − truth and fluid
/// surface − truth, the latter with the frame's mean level removed, in mm) and the error
/// curve `preview/error.png`, read from the result folder `result`'s `heights/` and
/// `surface/`. Returns the per-frame errors. `index.html` shows them when present.
pub fn write_ground_truth(result: &Path, truth: &[HeightField]) -> Result<Vec<FrameError>> {
    let dir = result.join("preview");
    std::fs::create_dir_all(dir.join("error"))
        .with_context(|| format!("cannot create {}", dir.join("error").display()))?;
    let read = |kind: &str, k: usize| -> Result<Vec<f32>> {
        let (_, _, v) = crate::npy::read_npy_f32(&frame_path(result, kind, k, "npy"))?;
        Ok(v)
    };
    let grids: Vec<(Vec<f32>, Vec<f32>)> = (0..truth.len())
        .map(|k| Ok((read("heights", k)?, read("surface", k)?)))
        .collect::<Result<_>>()?;
    let errors: Vec<FrameError> = truth
        .iter()
        .zip(&grids)
        .map(|(t, (h, s))| frame_error(&t.data, h, s))
        .collect();
    // One colour range for every frame: the largest per-frame RMS, at least 1 mm.
    let span = errors
        .iter()
        .flat_map(|e| [Some(e.sfs), e.surface_level_removed])
        .flatten()
        .fold(0.001f64, f64::max) as f32
        * 2.0;
    truth
        .par_iter()
        .zip(&grids)
        .zip(&errors)
        .enumerate()
        .try_for_each(|(k, ((t, (h, s)), e))| {
            let (cols, rows) = (t.cols, t.rows);
            let sc = panel_scale(cols);
            let offset = match (e.surface, e.surface_level_removed) {
                (Some(_), Some(_)) => {
                    let (sum, n) = t
                        .data
                        .iter()
                        .zip(s)
                        .filter(|(_, b)| b.is_finite())
                        .fold((0.0f64, 0usize), |(a, n), (x, y)| {
                            (a + f64::from(y - x), n + 1)
                        });
                    (sum / n.max(1) as f64) as f32
                }
                _ => 0.0,
            };
            let diff = |data: &[f32], off: f32| {
                map_panel(cols, rows, sc, |c, r| {
                    let i = r * cols + c;
                    let d = data[i] - t.data[i] - off;
                    if d.is_finite() {
                        diverging(d / span)
                    } else {
                        HOLE
                    }
                })
            };
            let img = panels_image(
                &[
                    ("SfS − truth", diff(h, 0.0)),
                    ("fluid − truth, level removed", diff(s, offset)),
                ],
                1000.0 * span,
                "error (mm)",
                &[],
            )?;
            let p = frame_path(&dir, "error", k, "png");
            img.save(&p)
                .with_context(|| format!("cannot write {}", p.display()))
        })?;
    let mm = |v: Option<f64>| v.map(|x| 1000.0 * x);
    line_plot(
        &dir.join("error.png"),
        "Error against the ground truth",
        "RMS (mm)",
        true,
        &[
            (
                "SfS heights",
                errors.iter().map(|e| mm(Some(e.sfs))).collect(),
            ),
            (
                "fluid surface",
                errors.iter().map(|e| mm(e.surface)).collect(),
            ),
            (
                "fluid surface, level removed",
                errors.iter().map(|e| mm(e.surface_level_removed)).collect(),
            ),
        ],
    )?;
    Ok(errors)
}

#[cfg(test)]
mod tests {
    use super::*;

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
            crate::npy::write_npy_f32(&frame_path(dir.path(), "heights", k, "npy"), rows, cols, &h)
                .unwrap();
            crate::npy::write_npy_f32(&frame_path(dir.path(), "surface", k, "npy"), rows, cols, &s)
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
}
