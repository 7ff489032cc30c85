//! PNG plots with plotters: drawn into an RGB buffer (`BitMapBackend::with_buffer`), encoded
//! with the workspace's `image` crate; text through ab_glyph with the previews' embedded
//! DejaVu Sans ([`fluidrec::preview::register_font`]), heat maps in the previews' diverging
//! colour map ([`fluidrec::preview::diverging`]).

use anyhow::{Context, Result, anyhow};
use fluidrec::preview::{diverging, register_font};
use plotters::prelude::*;
use std::path::Path;

/// One line of a chart.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// Points (x, y); non-finite y values break the line.
    pub points: Vec<(f32, f32)>,
}

fn save_rgb(path: &Path, w: u32, h: u32, buf: Vec<u8>) -> Result<()> {
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| anyhow!("plot buffer size"))?;
    img.save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

fn colour(k: usize) -> RGBColor {
    const C: [RGBColor; 6] = [
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(90, 90, 90),
    ];
    C[k % C.len()]
}

/// A line chart of `series` into `path` (900×480 PNG).
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<()> {
    register_font();
    let (w, h) = (900u32, 480u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let finite = series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for &(x, y) in finite {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0).max(1e-6);
    let (y0, y1) = ((y0 - pad).min(0.0_f32.max(y0 - pad)), y1 + pad);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| anyhow!("{e:?}"))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow!("{e:?}"))?;
        for (k, s) in series.iter().enumerate() {
            let c = colour(k);
            // Split at non-finite values.
            let mut segments: Vec<Vec<(f32, f32)>> = vec![Vec::new()];
            for &p in &s.points {
                if p.1.is_finite() {
                    if let Some(v) = segments.last_mut() {
                        v.push(p);
                    }
                } else if !segments.last().is_some_and(|v| v.is_empty()) {
                    segments.push(Vec::new());
                }
            }
            for (i, seg) in segments.into_iter().enumerate() {
                let drawn = chart
                    .draw_series(LineSeries::new(seg, c.stroke_width(2)))
                    .map_err(|e| anyhow!("{e:?}"))?;
                if i == 0 {
                    drawn.label(s.name.clone()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                    });
                }
            }
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| anyhow!("{e:?}"))?;
        root.present().map_err(|e| anyhow!("{e:?}"))?;
    }
    save_rgb(path, w, h, buf)
}

/// One panel of a heat-map figure: `cols × rows` values, row 0 at the top.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Caption above the panel.
    pub title: String,
    /// Values (NaN drawn grey).
    pub data: Vec<f32>,
    /// Colour range ±`range` (the previews' diverging blue–white–red map).
    pub range: f32,
}

/// The colour of a heat-map value `v` (in units of the panel's range): the previews'
/// diverging map, grey for NaN.
fn heat_colour(v: f32) -> RGBColor {
    if !v.is_finite() {
        return RGBColor(150, 150, 150);
    }
    let image::Rgb([r, g, b]) = diverging(v);
    RGBColor(r, g, b)
}

/// Heat maps side by side (like the paper's Fig. 7, third column: the residual depth from a
/// top view), each `scale` screen pixels per grid pixel.
pub fn heat_panels(
    path: &Path,
    title: &str,
    panels: &[Panel],
    cols: usize,
    rows: usize,
) -> Result<()> {
    register_font();
    let scale = (360 / cols.max(1)).clamp(1, 4) as u32;
    let (pw, ph) = (cols as u32 * scale + 20, rows as u32 * scale + 50);
    let (w, h) = (pw * panels.len().max(1) as u32, ph + 40);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
        let root = root
            .titled(title, ("sans-serif", 18))
            .map_err(|e| anyhow!("{e:?}"))?;
        let areas = root.split_evenly((1, panels.len().max(1)));
        for (area, p) in areas.iter().zip(panels) {
            area.draw(&Text::new(
                p.title.clone(),
                (10, 5),
                ("sans-serif", 13).into_font(),
            ))
            .map_err(|e| anyhow!("{e:?}"))?;
            let range = if p.range > 0.0 { p.range } else { 1.0 };
            for r in 0..rows {
                for c in 0..cols {
                    let colour = heat_colour(p.data[r * cols + c] / range);
                    let (x, y) = (
                        10 + (c as u32 * scale) as i32,
                        25 + (r as u32 * scale) as i32,
                    );
                    area.draw(&Rectangle::new(
                        [(x, y), (x + scale as i32, y + scale as i32)],
                        colour.filled(),
                    ))
                    .map_err(|e| anyhow!("{e:?}"))?;
                }
            }
            area.draw(&Text::new(
                format!("blue −{range:.4}  white 0  red +{range:.4}"),
                (10, 30 + (rows as u32 * scale) as i32),
                ("sans-serif", 12).into_font(),
            ))
            .map_err(|e| anyhow!("{e:?}"))?;
        }
        root.present().map_err(|e| anyhow!("{e:?}"))?;
    }
    save_rgb(path, w, h, buf)
}
