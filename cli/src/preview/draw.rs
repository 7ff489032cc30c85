//! Drawing for the previews: the diverging colour scale, map panels with a colour bar, the
//! shaded 3D view of a surface, and line plots (plotters with the embedded font).

use super::style::{LightArrow, PreviewStyle, diverging, nice_floor};
use anyhow::{Context, Result};
use image::{ImageFormat, Rgb, RgbImage};
use plotters::coord::Shift;
use plotters::prelude::*;
use sfs::Frame;
use sph_core::Vec3;
use std::io::Cursor;
use std::path::Path;
use std::sync::Once;

/// The embedded font of the plots (DejaVu Sans; licence in `cli/assets/`).
const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

pub(super) const HOLE: Rgb<u8> = Rgb([60, 60, 60]);
pub(super) const BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);

/// Register the embedded DejaVu Sans as plotters' `"sans-serif"` (normal style), once per
/// process: call it before drawing text with plotters (the previews do, so do `xtask
/// validate`'s plots). No system font is needed.
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is embedded and valid; a failure here would be a build defect.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

pub(super) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Draw on `img` with plotters (text, arrows) over what is already there.
pub(super) fn annotate(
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

pub(super) fn text_style(size: u32) -> TextStyle<'static> {
    ("sans-serif", size).into_font().color(&BLACK)
}

/// Round tick values of the 1–2–5 series within `[-span, span]`, about five of them.
pub(super) fn ticks(span: f32) -> Vec<f32> {
    let step = nice_floor(span / 2.0).max(f32::MIN_POSITIVE);
    let n = (span / step).floor() as i32;
    (-n..=n).map(|k| k as f32 * step).collect()
}

/// A vertical colour bar at `(x, y)` of `h` pixels for values `[-span, span]` in mm (top =
/// high), with ticks and a label above it.
pub(super) fn colour_bar(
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
pub(super) fn panel_scale(cols: usize) -> u32 {
    (320usize.div_ceil(cols.max(1))).max(1) as u32
}

pub(super) fn map_panel(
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
pub(super) fn panels_image(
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
pub(super) fn surface_view(
    cols: usize,
    rows: usize,
    data: &[f32],
    style: &PreviewStyle,
) -> Result<RgbImage> {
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
pub(super) fn raster_triangle(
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

pub(super) fn gray(frame: &Frame, c: usize, r: usize) -> Rgb<u8> {
    let v = (frame.get(c, r).clamp(0.0, 1.0) * 255.0) as u8;
    Rgb([v, v, v])
}

pub(super) fn png(img: &RgbImage) -> Result<Vec<u8>> {
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, ImageFormat::Png)
        .context("cannot encode a preview PNG")?;
    Ok(out.into_inner())
}

/// One line of a plot: its label and a value per frame (`None` = not measured).
pub(super) type Series<'a> = (&'a str, Vec<Option<f64>>);

/// A line plot of `series` against the frame index into a PNG. The y range spans the data
/// (and 0 when `from_zero`).
pub(super) fn line_plot(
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
