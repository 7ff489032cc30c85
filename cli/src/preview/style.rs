//! How the previews look: the colour scale of heights, the light arrows and the 3D view's
//! exaggeration, fixed once per run.

use guiding::Scene;
use image::Rgb;
use sph_core::Vec3;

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
pub(super) fn nice_round(x: f32) -> f32 {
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
pub(super) fn nice_floor(x: f32) -> f32 {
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

    pub(super) fn colour(&self, z: f32) -> Rgb<u8> {
        diverging((z - self.mean) / self.span)
    }
}

/// The diverging colour map of the previews (and of `xtask validate`'s heat maps): blue
/// (low) → white (0) → red (high) for `t` in [−1, 1], clamped outside, linear between five
/// ColorBrewer RdBu stops. `t` must be finite (callers draw missing values in a colour of
/// their own).
pub fn diverging(t: f32) -> Rgb<u8> {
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
