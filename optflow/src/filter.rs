//! Image filters: Gaussian smoothing, bicubic sampling and warping, pyramid resampling.
//!
//! All of them clamp coordinates at the image edges (replicated border).

use rayon::prelude::*;

/// Below this many pixels a stage runs serially even when asked to run in parallel: the work
/// is too small to pay for the thread hand-off. The results are identical either way.
pub(crate) const PARALLEL_MIN_PIXELS: usize = 4096;

/// Calls `f(row_index, row)` for every `width`-long row of `out`, on the rayon pool if
/// `parallel`.
pub(crate) fn for_each_row<T, F>(out: &mut [T], width: usize, parallel: bool, f: F)
where
    T: Send,
    F: Fn(usize, &mut [T]) + Sync + Send,
{
    if width == 0 {
        return;
    }
    if parallel && out.len() >= PARALLEL_MIN_PIXELS {
        out.par_chunks_mut(width)
            .enumerate()
            .for_each(|(i, row)| f(i, row));
    } else {
        out.chunks_mut(width)
            .enumerate()
            .for_each(|(i, row)| f(i, row));
    }
}

/// Normalised Gaussian taps of standard deviation `sigma`, radius `ceil(3σ)` but at most
/// `max_radius` (taps farther out than the image is long would only re-read its border).
fn gaussian_kernel(sigma: f32, max_radius: usize) -> Vec<f32> {
    let radius = ((3.0 * sigma).ceil().max(1.0) as usize).min(max_radius.max(1));
    let taps: Vec<f32> = (0..=2 * radius)
        .map(|i| {
            let x = i as f32 - radius as f32;
            (-x * x / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let sum: f32 = taps.iter().sum();
    taps.into_iter().map(|t| t / sum).collect()
}

/// Separable Gaussian smoothing with a replicated border; `sigma <= 0` copies.
pub(crate) fn gaussian_blur(
    src: &[f32],
    width: usize,
    height: usize,
    sigma: f32,
    parallel: bool,
) -> Vec<f32> {
    if sigma <= 0.0 || src.is_empty() {
        return src.to_vec();
    }
    let k = gaussian_kernel(sigma, width.max(height));
    let r = k.len() / 2;
    let mut tmp = vec![0.0f32; src.len()];
    for_each_row(&mut tmp, width, parallel, |i, row| {
        let s = &src[i * width..(i + 1) * width];
        for (j, out) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            if j >= r && j + r < width {
                for (kt, x) in k.iter().zip(&s[j - r..=j + r]) {
                    acc += kt * x;
                }
            } else {
                for (t, kt) in k.iter().enumerate() {
                    acc += kt * s[(j + t).saturating_sub(r).min(width - 1)];
                }
            }
            *out = acc;
        }
    });
    let mut out = vec![0.0f32; src.len()];
    for_each_row(&mut out, width, parallel, |i, row| {
        for (t, kt) in k.iter().enumerate() {
            let ii = (i + t).saturating_sub(r).min(height - 1);
            for (o, x) in row.iter_mut().zip(&tmp[ii * width..(ii + 1) * width]) {
                *o += kt * x;
            }
        }
    });
    out
}

/// Keys cubic convolution weights (a = −0.5) for the taps at −1, 0, 1, 2 given the fractional
/// position `t ∈ [0, 1)`.
#[inline]
fn cubic_weights(t: f32) -> [f32; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        -0.5 * t3 + t2 - 0.5 * t,
        1.5 * t3 - 2.5 * t2 + 1.0,
        -1.5 * t3 + 2.0 * t2 + 0.5 * t,
        0.5 * t3 - 0.5 * t2,
    ]
}

/// Clamped tap indices and weights along one axis of length `n` at position `x`.
#[inline]
fn cubic_taps(x: f32, n: usize) -> ([usize; 4], [f32; 4]) {
    let last = (n - 1) as f32;
    let x = if x.is_nan() { 0.0 } else { x.clamp(0.0, last) };
    // x ≥ 0 here, so truncation is the floor.
    let i = x as isize;
    let w = cubic_weights(x - i as f32);
    let max = n as isize - 1;
    let c = |d: isize| (i + d).clamp(0, max) as usize;
    ([c(-1), c(0), c(1), c(2)], w)
}

/// Bicubic sample of `img` at column `x`, row `y` (clamped to the image).
#[inline]
pub(crate) fn sample_bicubic(img: &[f32], width: usize, height: usize, x: f32, y: f32) -> f32 {
    // Fast path: the 4×4 neighbourhood lies inside the image (then x, y ≥ 1, so truncation is
    // the floor; NaN fails the comparisons).
    if x >= 1.0 && y >= 1.0 && x < (width as f32 - 2.0) && y < (height as f32 - 2.0) {
        let (xi, yi) = (x as usize, y as usize);
        let wx = cubic_weights(x - xi as f32);
        let wy = cubic_weights(y - yi as f32);
        let base = (yi - 1) * width + xi - 1;
        let mut acc = 0.0;
        for (r, wr) in wy.iter().enumerate() {
            let row = &img[base + r * width..base + r * width + 4];
            acc += wr * (wx[0] * row[0] + wx[1] * row[1] + wx[2] * row[2] + wx[3] * row[3]);
        }
        return acc;
    }
    let (cols, wx) = cubic_taps(x, width);
    let (rows, wy) = cubic_taps(y, height);
    let mut acc = 0.0;
    for (r, wr) in rows.iter().zip(wy) {
        let row = &img[r * width..(r + 1) * width];
        let s = wx[0] * row[cols[0]]
            + wx[1] * row[cols[1]]
            + wx[2] * row[cols[2]]
            + wx[3] * row[cols[3]];
        acc += wr * s;
    }
    acc
}

/// The next coarser pyramid level: Gaussian smoothing with σ = 0.6·√(1/zoom² − 1), then
/// sampling coarse pixel `k` at fine position `k / zoom` (pixel 0 stays aligned with pixel 0).
pub(crate) fn zoom_out(
    img: &[f32],
    (width, height): (usize, usize),
    (cw, ch): (usize, usize),
    zoom: f32,
    parallel: bool,
) -> Vec<f32> {
    let sigma = 0.6 * (1.0 / (zoom * zoom) - 1.0).sqrt();
    let smooth = gaussian_blur(img, width, height, sigma, parallel);
    let mut out = vec![0.0f32; cw * ch];
    let inv = 1.0 / zoom;
    for_each_row(&mut out, cw, parallel, |i, row| {
        let y = i as f32 * inv;
        for (j, o) in row.iter_mut().enumerate() {
            *o = sample_bicubic(&smooth, width, height, j as f32 * inv, y);
        }
    });
    out
}

/// Bilinear upsampling of a coarse flow component to the finer level, scaled by `1 / zoom`
/// (fine pixel `x` reads coarse position `x · zoom`).
pub(crate) fn zoom_in_flow(
    coarse: &[f32],
    (cw, ch): (usize, usize),
    (fw, fh): (usize, usize),
    zoom: f32,
    parallel: bool,
) -> Vec<f32> {
    let mut out = vec![0.0f32; fw * fh];
    let scale = 1.0 / zoom;
    for_each_row(&mut out, fw, parallel, |i, row| {
        let y = (i as f32 * zoom).min((ch - 1) as f32);
        let y0 = y as usize; // y ≥ 0: truncation is the floor
        let y1 = (y0 + 1).min(ch - 1);
        let ty = y - y0 as f32;
        let (r0, r1) = (
            &coarse[y0 * cw..(y0 + 1) * cw],
            &coarse[y1 * cw..(y1 + 1) * cw],
        );
        for (j, o) in row.iter_mut().enumerate() {
            let x = (j as f32 * zoom).min((cw - 1) as f32);
            let x0 = x as usize;
            let x1 = (x0 + 1).min(cw - 1);
            let tx = x - x0 as f32;
            let top = r0[x0] + tx * (r0[x1] - r0[x0]);
            let bottom = r1[x0] + tx * (r1[x1] - r1[x0]);
            *o = scale * (top + ty * (bottom - top));
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_kernel_sums_to_one_and_is_symmetric() {
        for sigma in [0.3f32, 0.8, 1.04, 2.5] {
            let k = gaussian_kernel(sigma, 100);
            assert!((k.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            for (a, b) in k.iter().zip(k.iter().rev()) {
                assert!((a - b).abs() < 1e-7);
            }
        }
    }

    #[test]
    fn huge_sigma_is_capped_by_the_image_size() {
        let (w, h) = (12, 9);
        let img: Vec<f32> = (0..w * h).map(|i| i as f32).collect();
        let out = gaussian_blur(&img, w, h, 1e30, false);
        assert_eq!(gaussian_kernel(1e30, 12).len(), 25);
        assert!(out.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn blur_keeps_constants_and_serial_equals_parallel() {
        let (w, h) = (70, 65);
        let c = vec![3.5f32; w * h];
        assert!(
            gaussian_blur(&c, w, h, 1.3, false)
                .iter()
                .all(|x| (x - 3.5).abs() < 1e-5)
        );
        let img: Vec<f32> = (0..w * h).map(|i| ((i * 7919) % 101) as f32).collect();
        assert_eq!(
            gaussian_blur(&img, w, h, 1.0, false),
            gaussian_blur(&img, w, h, 1.0, true)
        );
    }

    #[test]
    fn bicubic_interpolates_pixels_and_reproduces_linear_ramps() {
        let (w, h) = (9, 7);
        let img: Vec<f32> = (0..h)
            .flat_map(|y| (0..w).map(move |x| 2.0 * x as f32 - 3.0 * y as f32 + 1.0))
            .collect();
        for y in 0..h {
            for x in 0..w {
                let s = sample_bicubic(&img, w, h, x as f32, y as f32);
                assert!((s - img[y * w + x]).abs() < 1e-5);
            }
        }
        // Cubic convolution is exact for linear functions away from the clamped border.
        let s = sample_bicubic(&img, w, h, 3.3, 2.6);
        assert!((s - (2.0 * 3.3 - 3.0 * 2.6 + 1.0)).abs() < 1e-4, "{s}");
        // Outside the image the border value is used.
        assert_eq!(sample_bicubic(&img, w, h, -5.0, 0.0), img[0]);
    }

    #[test]
    fn zoom_out_by_half_subsamples_the_smoothed_image() {
        let (w, h) = (20, 16);
        let c = vec![1.25f32; w * h];
        let out = zoom_out(&c, (w, h), (10, 8), 0.5, false);
        assert_eq!(out.len(), 80);
        assert!(out.iter().all(|x| (x - 1.25).abs() < 1e-5));
    }

    #[test]
    fn zoom_in_scales_a_constant_flow() {
        let coarse = vec![0.75f32; 10 * 8];
        let fine = zoom_in_flow(&coarse, (10, 8), (20, 16), 0.5, false);
        assert!(fine.iter().all(|x| (x - 1.5).abs() < 1e-6));
    }
}
