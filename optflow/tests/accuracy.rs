//! Accuracy against exact ground truth on textured 352×288 frames (issue 4's bounds), with the
//! 16-pixel border excluded from the average endpoint error.

use optflow::{Flow, HornSchunckParams, horn_schunck};

use crate::synthetic::{CIF, Motion, Texture, default_texture, pair};

const BORDER: usize = 16;

fn epe(motion: Motion, params: &HornSchunckParams) -> (f32, Flow, Flow) {
    let (a, b, truth) = pair(&default_texture(), motion, CIF);
    let flow = horn_schunck(&a, &b, params).unwrap();
    let e = flow.average_endpoint_error(&truth, BORDER).unwrap();
    (e, flow, truth)
}

#[test]
fn subpixel_translations_within_0_03_px() {
    for (dx, dy) in [(0.3, 0.0), (0.5, -0.25), (-0.7, 0.7), (0.0, 1.0)] {
        let (e, _, _) = epe(Motion::translation(dx, dy), &HornSchunckParams::default());
        assert!(e <= 0.03, "translation ({dx}, {dy}): EPE {e} px");
    }
}

#[test]
fn three_pixel_shift_needs_the_pyramid() {
    let motion = Motion::translation(3.0, 0.0);
    let (pyramid, _, _) = epe(motion, &HornSchunckParams::default());
    assert!(pyramid <= 0.06, "default pyramid: EPE {pyramid} px");
    // Classic single-scale Horn–Schunck fails: 3 px is outside the range of the linearisation.
    let single = HornSchunckParams::single_scale();
    let (failed, _, _) = epe(motion, &single);
    assert!(failed > 0.5, "single scale: EPE {failed} px");
    // Switching on the pyramid alone (still one linearisation per level) fixes it.
    let with_pyramid = HornSchunckParams {
        levels: HornSchunckParams::default().levels,
        ..single
    };
    let (fixed, _, _) = epe(motion, &with_pyramid);
    assert!(fixed <= 0.06, "single scale + pyramid: EPE {fixed} px");
}

#[test]
fn large_shifts_with_the_default_pyramid() {
    // The default 4 levels reach 44×36 px at the coarsest: displacements up to ~10 px.
    for (dx, dy) in [(-2.0, 2.2), (6.0, -4.0), (10.0, 0.0)] {
        let (e, _, _) = epe(Motion::translation(dx, dy), &HornSchunckParams::default());
        assert!(e <= 0.06, "shift ({dx}, {dy}): EPE {e} px");
    }
}

#[test]
fn rotation_within_0_03_px() {
    // 0.25° about the centre: up to ~1 px at the corners.
    let (e, _, truth) = epe(
        Motion::rotation(0.25f64.to_radians(), CIF),
        &HornSchunckParams::default(),
    );
    assert!(truth.max_magnitude() > 0.9 && truth.max_magnitude() <= 1.0);
    assert!(e <= 0.03, "EPE {e} px");
}

#[test]
fn expansion_within_0_03_px() {
    // 0.4 % about the centre: up to ~0.9 px at the corners.
    let (e, _, truth) = epe(Motion::expansion(1.004, CIF), &HornSchunckParams::default());
    assert!(truth.max_magnitude() > 0.8 && truth.max_magnitude() <= 1.0);
    assert!(e <= 0.03, "EPE {e} px");
}

/// Guards the choice of the 2×2×2 stencils: even the classic single-scale solver (one
/// linearisation, no warping) stays within a few percent on a sub-pixel shift of fine texture
/// (central differences with a one-sided time difference overestimate it by ~8 %), and the
/// warped multiscale solver removes what is left.
#[test]
fn subpixel_shift_bias_stays_small() {
    let (e, flow, _) = epe(
        Motion::translation(0.4, 0.0),
        &HornSchunckParams::single_scale(),
    );
    let mean = interior_mean(&flow.u, flow.width, flow.height);
    assert!(
        (mean / 0.4 - 1.0).abs() < 0.05,
        "single scale: mean u {mean} for 0.4 px"
    );
    assert!(e <= 0.03, "single scale: EPE {e} px");
    let (_, flow, _) = epe(Motion::translation(0.4, 0.0), &HornSchunckParams::default());
    let mean = interior_mean(&flow.u, flow.width, flow.height);
    assert!(
        (mean / 0.4 - 1.0).abs() < 0.01,
        "multiscale: mean u {mean} for 0.4 px"
    );
}

fn interior_mean(values: &[f32], w: usize, h: usize) -> f64 {
    let mut sum = 0.0f64;
    for y in BORDER..h - BORDER {
        sum += values[y * w + BORDER..y * w + w - BORDER]
            .iter()
            .map(|&x| f64::from(x))
            .sum::<f64>();
    }
    sum / ((w - 2 * BORDER) * (h - 2 * BORDER)) as f64
}

/// The bounds hold for other textures too: finer and coarser smoothed noise, other seeds.
#[test]
fn other_textures_within_bounds() {
    use crate::synthetic::Texture;
    let params = HornSchunckParams::default();
    for (seed, sigma) in [(21, 1.5), (22, 2.0), (23, 4.0)] {
        let texture = Texture::smoothed_noise(seed, sigma, 300);
        for (dx, dy, bound) in [(0.5, 0.5, 0.03), (-0.8, 0.3, 0.03), (3.0, -1.0, 0.06)] {
            let (a, b, truth) = pair(&texture, Motion::translation(dx, dy), CIF);
            let flow = horn_schunck(&a, &b, &params).unwrap();
            let e = flow.average_endpoint_error(&truth, BORDER).unwrap();
            assert!(
                e <= bound,
                "texture σ = {sigma} px, shift ({dx}, {dy}): EPE {e} px"
            );
        }
    }
}

/// Sensor noise degrades the flow gracefully: with Gaussian noise of 1 % of the intensity range
/// on both frames (SNR ≈ 12) a sub-pixel shift stays within 0.1 px (measured: 0.062 px).
#[test]
fn noisy_frames_degrade_gracefully() {
    use rand::SeedableRng;
    let (mut a, mut b, truth) = pair(&default_texture(), Motion::translation(0.6, -0.3), CIF);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
    let range = a.data.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x))
        - a.data.iter().fold(f32::INFINITY, |m, &x| m.min(x));
    for x in a.data.iter_mut().chain(b.data.iter_mut()) {
        *x += 0.01 * range * standard_normal(&mut rng);
    }
    let flow = horn_schunck(&a, &b, &HornSchunckParams::default()).unwrap();
    let e = flow.average_endpoint_error(&truth, BORDER).unwrap();
    assert!(e <= 0.1, "EPE {e} px");
}

/// A standard normal sample (Box–Muller), to avoid a dependency on `rand_distr`.
fn standard_normal(rng: &mut impl rand::Rng) -> f32 {
    let a: f64 = rng.random::<f64>().max(1e-12);
    let b: f64 = rng.random::<f64>();
    ((-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()) as f32
}

#[test]
fn a_finer_camera_sees_the_same_motion_with_more_levels() {
    // The CIF scene filmed at twice the resolution: the texture twice as coarse in pixels and
    // a 10 px motion at CIF now 20 px. `for_size` gives such frames the levels that bring the
    // coarsest one to the size the CIF frames reach with 4.
    let size = (2 * CIF.0, 2 * CIF.1);
    let texture = Texture::smoothed_noise(4, 5.0, 300);
    let params = HornSchunckParams::for_size(size.0, size.1);
    assert_eq!(params.levels, 5);
    assert_eq!(HornSchunckParams::for_size(CIF.0, CIF.1).levels, 4);
    for (dx, dy) in [(20.0, 0.0), (-12.0, 16.0)] {
        let (a, b, truth) = pair(&texture, Motion::translation(dx, dy), size);
        let flow = horn_schunck(&a, &b, &params).unwrap();
        let e = flow.average_endpoint_error(&truth, 2 * BORDER).unwrap();
        assert!(e <= 0.12, "shift ({dx}, {dy}) on {size:?}: EPE {e} px");
    }
}
