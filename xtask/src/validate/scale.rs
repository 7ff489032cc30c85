//! The error by scale (issue 33): a field's variance split over wavelength bands measured in
//! particle spacings, by the 2D DCT-II of the frame's interior (orthogonal, no periodicity
//! assumed; the split's squares add up to the field's variance about its mean).
//!
//! A cosine mode `(i, j)` of a `W × H` rectangle has wavelength `2 / √((i/W)² + (j/H)²)`.

use rustdct::DctPlanner;

/// Band edges, in particle spacings d: shorter than 2 d (no particle surface can hold it),
/// 2–4 d, 4–8 d, 8–16 d, and 16 d or longer.
pub const BAND_EDGES: [f64; 4] = [2.0, 4.0, 8.0, 16.0];

/// Bands of [`BAND_EDGES`].
pub const BANDS: usize = BAND_EDGES.len() + 1;

/// The names of the bands, for tables.
pub fn band_names() -> [String; BANDS] {
    let e = BAND_EDGES;
    [
        format!("λ < {}d", e[0]),
        format!("{}–{}d", e[0], e[1]),
        format!("{}–{}d", e[1], e[2]),
        format!("{}–{}d", e[2], e[3]),
        format!("λ ≥ {}d", e[3]),
    ]
}

/// RMS of `field` (row-major, `cols × rows` pixels of size `dx`) per band of wavelengths in
/// units of `spacing`, its mean left out. The squares add up to the field's variance.
pub fn band_rms(field: &[f64], cols: usize, rows: usize, dx: f64, spacing: f64) -> [f64; BANDS] {
    assert_eq!(field.len(), cols * rows, "field size");
    let mut planner = DctPlanner::<f64>::new();
    let (along_x, along_y) = (planner.plan_dct2(cols), planner.plan_dct2(rows));
    let mut data = field.to_vec();
    for row in data.chunks_mut(cols) {
        along_x.process_dct2(row);
    }
    let mut column = vec![0.0; rows];
    for c in 0..cols {
        for (r, v) in column.iter_mut().enumerate() {
            *v = data[r * cols + c];
        }
        along_y.process_dct2(&mut column);
        for (r, v) in column.iter().enumerate() {
            data[r * cols + c] = *v;
        }
    }
    // The unnormalised DCT-II: Σ x² = Σ w_i w_j X_ij², w_0 = 1/N, w_k = 2/N.
    let weight = |k: usize, n: usize| if k == 0 { 1.0 } else { 2.0 } / n as f64;
    let (width, height) = (cols as f64 * dx, rows as f64 * dx);
    let mut ms = [0.0; BANDS];
    for j in 0..rows {
        for i in 0..cols {
            if i == 0 && j == 0 {
                continue;
            }
            let wavelength =
                2.0 / ((i as f64 / width).powi(2) + (j as f64 / height).powi(2)).sqrt();
            let band = BAND_EDGES
                .iter()
                .filter(|&&e| wavelength >= e * spacing)
                .count();
            let x = data[j * cols + i];
            ms[band] += weight(i, cols) * weight(j, rows) * x * x;
        }
    }
    let n = (cols * rows) as f64;
    ms.map(|m| (m / n).sqrt())
}

/// `field` smoothed by the SPH cubic spline of support `2 · spacing` over the pixel grid
/// (normalised, cut at the frame's edges): the finest relief a particle surface of that
/// spacing can carry.
pub fn kernel_smoothed(field: &[f64], cols: usize, rows: usize, dx: f64, spacing: f64) -> Vec<f64> {
    let h = 2.0 * spacing;
    let reach = (h / dx).ceil() as i64;
    // sph-core's kernel (its 3D normalisation cancels in the weights' sum).
    let spline = sph_core::CubicSpline::new(h as f32);
    let kernel = |r: f64| f64::from(spline.value(r as f32));
    let mut out = vec![0.0; field.len()];
    for r in 0..rows as i64 {
        for c in 0..cols as i64 {
            let (mut sum, mut weights) = (0.0, 0.0);
            for dr in -reach..=reach {
                for dc in -reach..=reach {
                    let (rr, cc) = (r + dr, c + dc);
                    if rr < 0 || cc < 0 || rr >= rows as i64 || cc >= cols as i64 {
                        continue;
                    }
                    let w = kernel(((dr * dr + dc * dc) as f64).sqrt() * dx);
                    sum += w * field[(rr * cols as i64 + cc) as usize];
                    weights += w;
                }
            }
            out[(r * cols as i64 + c) as usize] = sum / weights;
        }
    }
    out
}

/// Band RMS over the frame's wave σ, averaged over the frames, of one quantity.
pub type BandRow = [f64; BANDS];

/// The error by scale of `runs` on `gt`, over the interior (a border of two spacings left
/// out, as the surface measures): rows for the truth, the floor (the truth minus its kernel
/// smoothing at the run's spacing), each run's SfS error and each run's fluid-surface error
/// (a pixel without fluid counts as no error; their count is returned). Each value is a
/// band's RMS over the frame's wave σ, averaged over the frames.
pub fn error_by_scale(
    gt: &super::scenes::GroundTruth,
    runs: &[&super::recon::Recon],
) -> anyhow::Result<Vec<(String, BandRow, usize)>> {
    let (cols, rows) = gt.size();
    let dx = f64::from(gt.width) / cols as f64;
    let Some(first) = runs.first() else {
        return Ok(Vec::new());
    };
    let d = f64::from(first.manifest.particles.spacing);
    let border = (2.0 * d / dx).ceil() as usize;
    let (ic, ir) = (
        cols.saturating_sub(2 * border),
        rows.saturating_sub(2 * border),
    );
    anyhow::ensure!(
        ic >= 4 && ir >= 4,
        "the interior of {} is too small",
        gt.name
    );
    let crop = |field: &[f64]| -> Vec<f64> {
        (border..border + ir)
            .flat_map(|r| field[r * cols + border..][..ic].to_vec())
            .collect()
    };
    let n = gt.heights.len() as f64;
    let add = |acc: &mut BandRow, field: &[f64], sigma: f64| {
        for (a, b) in acc.iter_mut().zip(band_rms(&crop(field), ic, ir, dx, d)) {
            *a += b / sigma / n;
        }
    };
    let (mut truth_row, mut floor_row) = ([0.0; BANDS], [0.0; BANDS]);
    let mut sfs_rows = vec![[0.0; BANDS]; runs.len()];
    let mut surf_rows = vec![[0.0; BANDS]; runs.len()];
    let mut missing = vec![0usize; runs.len()];
    for (k, truth) in gt.heights.iter().enumerate() {
        let z: Vec<f64> = truth.data.iter().map(|&v| f64::from(v)).collect();
        // The interior's wave σ is the truth's bands' root sum of squares.
        let truth_bands = band_rms(&crop(&z), ic, ir, dx, d);
        let sigma = truth_bands
            .iter()
            .map(|b| b * b)
            .sum::<f64>()
            .sqrt()
            .max(1e-12);
        for (a, b) in truth_row.iter_mut().zip(truth_bands) {
            *a += b / sigma / n;
        }
        let smooth = kernel_smoothed(&z, cols, rows, dx, d);
        let floor: Vec<f64> = z.iter().zip(&smooth).map(|(a, b)| a - b).collect();
        add(&mut floor_row, &floor, sigma);
        for (i, r) in runs.iter().enumerate() {
            let (heights, surface) = super::recon::read_frame(&r.dir, k)?;
            let sfs: Vec<f64> = heights
                .iter()
                .zip(&z)
                .map(|(h, t)| f64::from(*h) - t)
                .collect();
            add(&mut sfs_rows[i], &sfs, sigma);
            let surf: Vec<f64> = surface
                .iter()
                .zip(&z)
                .map(|(s, t)| {
                    if s.is_finite() {
                        f64::from(*s) - t
                    } else {
                        0.0
                    }
                })
                .collect();
            missing[i] += crop(&surf_nan(&surface))
                .iter()
                .filter(|&&m| m > 0.0)
                .count();
            add(&mut surf_rows[i], &surf, sigma);
        }
    }
    let mut out = vec![
        ("truth".to_string(), truth_row, 0),
        (
            format!("floor: truth − its kernel smoothing at d = {d:.4} m"),
            floor_row,
            0,
        ),
    ];
    for (i, r) in runs.iter().enumerate() {
        // The baselines share the multilayer run's SfS heights.
        if !matches!(r.spec.method, fluidrec::pipeline::Method::Nie2019 { .. }) {
            out.push((format!("{}: SfS − truth", r.spec.label), sfs_rows[i], 0));
        }
        out.push((
            format!("{}: fluid surface − truth", r.spec.label),
            surf_rows[i],
            missing[i],
        ));
    }
    Ok(out)
}

/// 1 where `surface` has no fluid (NaN), else 0, for cropping like the fields.
fn surf_nan(surface: &[f32]) -> Vec<f64> {
    surface
        .iter()
        .map(|s| f64::from(u8::from(!s.is_finite())))
        .collect()
}

/// [`error_by_scale`]'s rows as a Markdown table, with the total (the bands' root sum of
/// squares: the level-removed error over σ).
pub fn table(rows: &[(String, BandRow, usize)]) -> String {
    let names = band_names();
    let mut t = format!(
        "| over the wave σ | total | {} | interior pixels without fluid (all frames) |\n|---|---|{}---|\n",
        names.join(" | "),
        "---|".repeat(BANDS)
    );
    for (label, row, missing) in rows {
        let total = row.iter().map(|b| b * b).sum::<f64>().sqrt();
        let cells: Vec<String> = row.iter().map(|b| format!("{b:.3}")).collect();
        t += &format!(
            "| {label} | {total:.3} | {} | {missing} |\n",
            cells.join(" | ")
        );
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_add_up_to_the_variance_and_a_cosine_lands_in_its_band() {
        let (cols, rows, dx, d) = (40, 30, 0.01, 0.02);
        // Wavelength 0.1 m = 5 d along x (band 4–8 d), plus noise-like content.
        let field: Vec<f64> = (0..cols * rows)
            .map(|k| {
                let (c, r) = ((k % cols) as f64, (k / cols) as f64);
                0.3 + (std::f64::consts::TAU * (c + 0.5) * dx / 0.1).cos()
                    + 0.1 * ((c * 7.3 + r * 3.1).sin() * 43758.5).fract()
            })
            .collect();
        let n = field.len() as f64;
        let mean = field.iter().sum::<f64>() / n;
        let var = field.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let bands = band_rms(&field, cols, rows, dx, d);
        let total: f64 = bands.iter().map(|b| b * b).sum();
        assert!(
            (total - var).abs() < 1e-9 * var.max(1.0),
            "{total} vs {var}"
        );
        let cosine_only: Vec<f64> = (0..cols * rows)
            .map(|k| (std::f64::consts::TAU * ((k % cols) as f64 + 0.5) * dx / 0.1).cos())
            .collect();
        let b = band_rms(&cosine_only, cols, rows, dx, d);
        // 0.4 m / 0.1 m = 4 whole periods: the cosine is a DCT mode up to its phase, so most
        // of its variance (1/2) is in its band.
        assert!(b[2] * b[2] > 0.45, "{b:?}");
    }

    #[test]
    fn smoothing_keeps_a_constant_and_damps_fine_relief() {
        let (cols, rows, dx, d) = (30, 20, 0.01, 0.02);
        let flat = vec![0.1; cols * rows];
        assert!(
            kernel_smoothed(&flat, cols, rows, dx, d)
                .iter()
                .all(|v| (v - 0.1).abs() < 1e-12)
        );
        let fine: Vec<f64> = (0..cols * rows)
            .map(|k| if k % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let s = kernel_smoothed(&fine, cols, rows, dx, d);
        let rms = (s.iter().map(|v| v * v).sum::<f64>() / s.len() as f64).sqrt();
        assert!(rms < 0.1, "{rms}");
    }
}
