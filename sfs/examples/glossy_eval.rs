//! Issue 36: shape from shading on glossy water (`sfs::glossy`) against its matte twin, and
//! the remedies, each measured (the tables are in the `sfs::glossy` module docs).
//!
//! Scenes: the five-wave field, the Gaussian bumps (both of `evaluate`) and two isotropic
//! 40-wave random seas (as `sea`), moving, 176×144, analytic normals; the sun at slant 30°,
//! tilt 40°; materials: linear Lambert (no ambient, no noise, linear 8-bit), matte (the glossy
//! model with `F₀ = 0`: Lambert + ambient 0.06 + noise, sRGB 8-bit) and glossy at GGX roughness
//! 0.2, 0.45, 0.7 (`GlossyModel::default()` otherwise). Per frame as the CLI with the light
//! given: decode, `sfs::preprocess` (defaults), `SfsSolver` (defaults, ambient 0, albedo
//! calibrated per frame); error `rms(z − z_true)/std(z_true)`, means removed, averaged over
//! the frames.
//!
//! Run: `cargo run -p sfs --release --example glossy_eval [frames]` (default 8 frames);
//! `SCAN=1` adds the slant scan of the lobe fit, `RATIOS=1` the second-order ratios (two
//! estimators of the lobe from the frames that did not pay, on stderr); `OFFSET=1` a
//! prototype of a given albedo with the offset calibrated instead (a solver change, see
//! `offset_run`).
//! The glint gain column of `estimate_glossy` is in the rendering's units (`k_g` at the
//! rendering's irradiance).
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::{Surface, bumps_scene, random_sea, waves_scene};
use sfs::{
    Frame, GlossyModel, HeightField, Light, PreprocessParams, SfsParams, SfsSolver, Transfer,
    estimate_glossy, estimate_light_frames, estimate_shading, fit_glossy,
};

const COLS: usize = 176;
const ROWS: usize = 144;

/// A scene: its surface at frame `t` (deep-water dispersion for the waves, a drift for the
/// bumps).
fn surface_at(base: &Surface, t: usize, drift: bool) -> Surface {
    let mut s = base.clone();
    let dt = 0.04 * t as f32;
    for w in &mut s.waves {
        let k = w.kx.hypot(w.ky);
        w.phase += (9.81 * k).sqrt() * dt;
    }
    if drift {
        for b in &mut s.bumps {
            b.x += 0.05 * dt;
        }
    }
    s
}

/// Stored frames (codes/255) and the truths of a scene under a model.
fn render(
    base: &Surface,
    drift: bool,
    model: &GlossyModel,
    n: usize,
) -> (Vec<Frame>, Vec<HeightField>) {
    let dx = 1.0 / COLS as f32;
    (0..n)
        .map(|t| {
            let s = surface_at(base, t, drift);
            let lin = Frame::from_fn(COLS, ROWS, |c, r| {
                let (x, y) = sfs::pixel_centre(c, r, ROWS, dx);
                let [p, q] = s.grad(x, y);
                model.radiance(p, q)
            });
            let stored = GlossyModel {
                seed: model.seed + t as u64,
                ..model.clone()
            }
            .expose(&lin);
            (stored, s.height_field(COLS, ROWS, 1.0, 0.1))
        })
        .unzip()
}

/// The least-squares plane of a field removed (mean kept).
fn deplane(v: &[f64]) -> Vec<f64> {
    let (w, h) = (COLS as f64, ROWS as f64);
    let (mut sxx, mut syy, mut sxz, mut syz, mut sz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (k, &z) in v.iter().enumerate() {
        let x = (k % COLS) as f64 - 0.5 * (w - 1.0);
        let y = (k / COLS) as f64 - 0.5 * (h - 1.0);
        sxx += x * x;
        syy += y * y;
        sxz += x * z;
        syz += y * z;
        sz += z;
    }
    let (a, b, m) = (sxz / sxx, syz / syy, sz / v.len() as f64);
    v.iter()
        .enumerate()
        .map(|(k, &z)| {
            let x = (k % COLS) as f64 - 0.5 * (w - 1.0);
            let y = (k / COLS) as f64 - 0.5 * (h - 1.0);
            z - m - a * x - b * y
        })
        .collect()
}

/// `(error, error with the plane of the difference removed)` over std(truth), means removed.
fn errors(rec: &HeightField, gt: &HeightField) -> (f64, f64) {
    let (mr, mg) = (f64::from(rec.mean()), f64::from(gt.mean()));
    let d: Vec<f64> = rec
        .data
        .iter()
        .zip(&gt.data)
        .map(|(&a, &b)| (f64::from(a) - mr) - (f64::from(b) - mg))
        .collect();
    let var = gt
        .data
        .iter()
        .map(|&b| (f64::from(b) - mg).powi(2))
        .sum::<f64>();
    let e = (d.iter().map(|v| v * v).sum::<f64>() / var).sqrt();
    let dp = deplane(&d);
    let ep = (dp.iter().map(|v| v * v).sum::<f64>() / var).sqrt();
    (e, ep)
}

/// Mean (error, plane-removed error, calibrated albedo) of SfS over the frames.
fn sfs_run(frames: &[Frame], truth: &[HeightField], params: &SfsParams) -> (f64, f64, f64) {
    let Ok(solver) = SfsSolver::new(COLS, ROWS, params) else {
        // An albedo outside the solver's range.
        return (f64::NAN, f64::NAN, f64::NAN);
    };
    let (mut e, mut ep, mut a) = (0.0, 0.0, 0.0);
    for (f, gt) in frames.iter().zip(truth) {
        match solver.solve_detailed(f) {
            Ok(sol) => {
                let (x, y) = errors(&sol.height, gt);
                e += x;
                ep += y;
                a += f64::from(sol.albedo);
            }
            Err(err) => {
                eprintln!("solve failed: {err}");
                e += f64::NAN;
            }
        }
    }
    let n = frames.len() as f64;
    (e / n, ep / n, a / n)
}

/// The heights of every frame.
fn heights(frames: &[Frame], params: &SfsParams) -> Vec<HeightField> {
    let solver = SfsSolver::new(COLS, ROWS, params).unwrap();
    frames.iter().map(|f| solver.solve(f).unwrap()).collect()
}

/// Tried for remedy (c) from the frames with only the sun known (`SCAN=1`): SfS under the
/// sun's tilt at trial slants, the model's ambient, body and lobe fitted to the frames on those
/// heights ([`sfs::fit_glossy`]), and the fitted model's own effective slant: a slant the
/// frames support would map to itself and others away from it.
fn slant_scan(frames: &[Frame], template: &GlossyModel, truth: &[HeightField]) -> String {
    let mut out = String::new();
    for slant in [30.0f32, 35.0, 40.0, 45.0, 50.0, 55.0, 60.0, 65.0, 70.0] {
        let light = Light::new(slant, template.light.tilt_deg);
        let params = SfsParams {
            light,
            ..SfsParams::default()
        };
        let z = heights(frames, &params);
        let fit = fit_glossy(frames, &z, template).unwrap();
        let e = z
            .iter()
            .zip(truth)
            .map(|(a, b)| errors(a, b).0)
            .sum::<f64>()
            / z.len() as f64;
        out += &format!(
            " {slant}°→{:.1}° k {:.1} e {e:.2};",
            fit.model.effective_shading(0.0).light.slant_deg,
            fit.model.glint_gain
        );
    }
    out
}

/// Second-order Taylor coefficients `(c_s, c_ss, c_tt)` of a model's radiance in the slope
/// along (`s`) and across (`t`) the light's tilt, at the flat surface.
fn taylor(m: &GlossyModel) -> (f64, f64, f64) {
    let t = m.light.tilt_deg.to_radians();
    let (ct, st) = (t.cos(), t.sin());
    // Slope s along the tilt points *down* towards the light: n·l falls with s, as in the
    // solver's convention (p, q) = s (cos τ, sin τ).
    let f = |s: f32, u: f32| f64::from(m.radiance(s * ct - u * st, s * st + u * ct));
    let e = 0.01f32;
    let c_s = (f(e, 0.0) - f(-e, 0.0)) / (2.0 * f64::from(e));
    let c_ss = (f(e, 0.0) - 2.0 * f(0.0, 0.0) + f(-e, 0.0)) / (2.0 * f64::from(e * e));
    let c_tt = (f(0.0, e) - 2.0 * f(0.0, 0.0) + f(0.0, -e)) / (2.0 * f64::from(e * e));
    (c_s, c_ss, c_tt)
}

/// Observed scale-free ratios `(c_ss/c_s², c_tt/c_s²)` of frames against the slopes of their
/// linear SfS (no refinement) under `light`.
fn observed_ratios(frames: &[Frame], light: Light) -> (f64, f64) {
    let z = heights(
        frames,
        &SfsParams {
            light,
            refinement_iterations: 0,
            ..SfsParams::default()
        },
    );
    let t = light.tilt_deg.to_radians();
    let (ct, st) = (t.cos(), t.sin());
    // Normal equations of I ~ 1, s, s², t² (border of 8 px left out).
    let mut ata = [[0.0f64; 4]; 4];
    let mut atb = [0.0f64; 4];
    for (f, h) in frames.iter().zip(&z) {
        let g = h.gradients();
        for r in 8..ROWS - 8 {
            for c in 8..COLS - 8 {
                let k = r * COLS + c;
                let [p, q] = g[k];
                let (s, u) = (f64::from(p * ct + q * st), f64::from(-p * st + q * ct));
                let x = [1.0, s, s * s, u * u];
                for i in 0..4 {
                    atb[i] += x[i] * f64::from(f.data[k]);
                    for j in 0..4 {
                        ata[i][j] += x[i] * x[j];
                    }
                }
            }
        }
    }
    // Gaussian elimination.
    let mut a = ata;
    let mut b = atb;
    for i in 0..4 {
        for r in i + 1..4 {
            let m = a[r][i] / a[i][i];
            let pivot = a[i];
            for (v, p) in a[r].iter_mut().zip(pivot).skip(i) {
                *v -= m * p;
            }
            b[r] -= m * b[i];
        }
    }
    let mut x = [0.0; 4];
    for i in (0..4).rev() {
        x[i] = (b[i] - (i + 1..4).map(|j| a[i][j] * x[j]).sum::<f64>()) / a[i][i];
    }
    (x[2] / (x[1] * x[1]), x[3] / (x[1] * x[1]))
}

fn decode(frames: &[Frame], transfer: Transfer) -> Vec<Frame> {
    frames
        .iter()
        .map(|f| {
            let mut g = f.clone();
            transfer.decode_in_place(&mut g.data);
            g
        })
        .collect()
}

/// Prototype of a solver change: the albedo given and the offset (ambient) calibrated
/// instead, `a = mean(I) − ρ mean(R(∇z))` re-evaluated on the solution (4 rounds per frame).
fn offset_run(frames: &[Frame], truth: &[HeightField], params: &SfsParams, albedo: f32) -> f64 {
    let l = params.light.direction();
    let mut e = 0.0;
    for (f, gt) in frames.iter().zip(truth) {
        let mut ambient = (f.mean() - albedo * l[2]).max(0.0);
        let mut z = None;
        for _ in 0..4 {
            let p = SfsParams {
                albedo: Some(albedo),
                ambient,
                ..params.clone()
            };
            let Ok(solver) = SfsSolver::new(COLS, ROWS, &p) else {
                return f64::NAN;
            };
            let h = solver.solve(f).unwrap();
            let g = h.gradients();
            let r = g
                .iter()
                .map(|&[p, q]| sfs::lambertian(p, q, l))
                .sum::<f32>()
                / g.len() as f32;
            ambient = (f.mean() - albedo * r).max(0.0);
            z = Some(h);
        }
        e += errors(&z.unwrap(), gt).0;
    }
    e / frames.len() as f64
}

/// SfS with a per-frame validity mask of the saturated pixels (one factorisation per frame).
fn masked_run(
    decoded: &[Frame],
    frames: &[Frame],
    truth: &[HeightField],
    params: &SfsParams,
) -> f64 {
    let mut e = 0.0;
    for ((raw, f), gt) in decoded.iter().zip(frames).zip(truth) {
        let valid: Vec<bool> = raw
            .data
            .iter()
            .map(|&v| v < sfs::preprocess::SATURATION)
            .collect();
        let solver = SfsSolver::with_mask(COLS, ROWS, params, &valid).unwrap();
        e += errors(&solver.solve(f).unwrap(), gt).0;
    }
    e / frames.len() as f64
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(8);
    let light = Light::new(30.0, 40.0);
    let scenes: Vec<(&str, Surface, bool)> = vec![
        ("waves", waves_scene(), false),
        ("bumps", bumps_scene(), true),
        ("sea 1", random_sea(1, 40, 0.12), false),
        ("sea 2", random_sea(2, 40, 0.12), false),
    ];
    let glossy = GlossyModel {
        light,
        ..GlossyModel::default()
    };
    let linear = GlossyModel {
        ambient: 0.0,
        read_noise: 0.0,
        shot_noise: 0.0,
        transfer: Transfer::Linear,
        ..glossy.matte()
    };
    let rough = |a: f32| GlossyModel {
        roughness: a,
        ..glossy.clone()
    };
    let materials: Vec<(&str, GlossyModel)> = vec![
        ("linear Lambert", linear),
        ("matte", glossy.matte()),
        ("glossy α 0.2", rough(0.2)),
        ("glossy α 0.45", glossy.clone()),
        ("glossy α 0.7", rough(0.7)),
    ];
    let pre = PreprocessParams::default();
    let pre_clip = PreprocessParams {
        deglint: Some(f32::INFINITY),
        ..pre.clone()
    };
    let pre_mad = PreprocessParams {
        deglint: Some(4.0),
        ..pre.clone()
    };
    println!(
        "{n} frames per scene, {COLS}x{ROWS}, sun slant {} tilt {}, body radiance ρ_b E/π = {:.3}; \
         SfS default params, light = the sun, ambient 0, albedo calibrated per frame (as the CLI)",
        light.slant_deg,
        light.tilt_deg,
        glossy.body_radiance()
    );
    let mut table_b = Vec::new();
    let mut table_c = Vec::new();
    println!(
        "| scene | material | clipped % | lobe share (flat) | SfS e/σ | plane removed | deglint sat. | deglint 4 MAD | eff. light (lobe known) | plane removed | + deglint sat. | + mask sat. | eff. α 0.45 assumed | eff. gain ×0.5 | eff. gain ×2 |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (name, surface, drift) in &scenes {
        for (label, model) in &materials {
            let (stored, truth) = render(surface, *drift, model, n);
            let clipped = stored
                .iter()
                .flat_map(|f| &f.data)
                .filter(|&&v| v >= 1.0)
                .count() as f64
                / (n * COLS * ROWS) as f64;
            let decoded = decode(&stored, model.transfer);
            let prep = |p: &PreprocessParams| -> Vec<Frame> {
                decoded.iter().map(|f| sfs::preprocess(f, p)).collect()
            };
            let frames = prep(&pre);
            let frames_clip = prep(&pre_clip);
            let frames_mad = prep(&pre_mad);
            let base = SfsParams {
                light,
                ..SfsParams::default()
            };
            let with_light = |l: Light| SfsParams {
                light: l,
                ..base.clone()
            };
            let (e, ep, a) = sfs_run(&frames, &truth, &base);
            let (ec, _, _) = sfs_run(&frames_clip, &truth, &base);
            let (em, _, _) = sfs_run(&frames_mad, &truth, &base);
            let eff = model.effective_shading(0.0);
            let (ee, eep, _) = sfs_run(&frames, &truth, &with_light(eff.light));
            let (eec, _, _) = sfs_run(&frames_clip, &truth, &with_light(eff.light));
            let eem = masked_run(&decoded, &frames, &truth, &with_light(eff.light));
            let variant = |m: GlossyModel| {
                let l = m.effective_shading(0.0).light;
                (sfs_run(&frames, &truth, &with_light(l)).0, l.slant_deg)
            };
            let (e45, s45) = variant(GlossyModel {
                roughness: 0.45,
                ..model.clone()
            });
            let (eg05, s05) = variant(GlossyModel {
                glint_gain: 0.5 * model.glint_gain,
                ..model.clone()
            });
            let (eg2, s2) = variant(GlossyModel {
                glint_gain: 2.0 * model.glint_gain,
                ..model.clone()
            });
            let lobe_share = model.lobe(0.0, 0.0) / model.radiance(0.0, 0.0);
            // Remedy (c) from the frames: the lobe estimated with the sun and the roughness
            // given (0.45 for the matte and linear renders, which a user would call water).
            let assumed = if model.f0 > 0.0 {
                model.roughness
            } else {
                0.45
            };
            let est = estimate_glossy(&frames, light, assumed, 0.02, 0.0).unwrap();
            let (eg, egp, _) = sfs_run(&frames, &truth, &with_light(est.effective.light));
            let est45 = estimate_glossy(&frames, light, 0.45, 0.02, 0.0).unwrap();
            let (eg45, _, _) = sfs_run(&frames, &truth, &with_light(est45.effective.light));
            table_c.push(format!(
                "| {name} | {label} | {e:.3} | {eg:.3} ({:.1}°{}) | {egp:.3} | {:.3} | {:.1} | {eg45:.3} ({:.1}°) | {ee:.3} ({:.1}°) | {:+.3} | {} |",
                est.effective.light.slant_deg,
                if est.matched { "" } else { ", unmatched" },
                est.model.body_radiance(),
                est.model.glint_gain * est.model.irradiance / model.irradiance,
                est45.effective.light.slant_deg,
                eff.light.slant_deg,
                est45.skewness,
                if est45.lobe_evident() {
                    format!("{eg45:.3}")
                } else {
                    format!("{e:.3}")
                },
            ));
            println!(
                "| {name} | {label} | {:.2} | {:.2} | {e:.3} | {ep:.3} | {ec:.3} | {em:.3} | {ee:.3} ({:.1}°) | {eep:.3} | {eec:.3} | {eem:.3} | {e45:.3} ({s45:.1}°) | {eg05:.3} ({s05:.1}°) | {eg2:.3} ({s2:.1}°) |",
                100.0 * clipped,
                lobe_share,
                eff.light.slant_deg,
            );
            // Albedo, shading and light estimates.
            let body = model.body_radiance();
            let (eb, ebp, _) = sfs_run(
                &frames,
                &truth,
                &SfsParams {
                    albedo: Some(body),
                    ..base.clone()
                },
            );
            let (eab, eabp, _) = sfs_run(
                &frames,
                &truth,
                &SfsParams {
                    albedo: Some(eff.albedo),
                    ..with_light(eff.light)
                },
            );
            let fit_template = GlossyModel {
                f0: 0.02,
                ..model.clone()
            };
            let fit = fit_glossy(
                &frames,
                &heights(&frames, &with_light(eff.light)),
                &fit_template,
            )
            .unwrap();
            let fit_true = fit_glossy(&frames, &truth, &fit_template).unwrap();
            let shading = estimate_shading(&frames, &light).unwrap();
            if std::env::var("OFFSET").is_ok() {
                let eff_a = model.effective_shading(model.ambient);
                eprintln!(
                    "{name} {label}: body albedo given, offset calibrated {:.3}; effective light and albedo (a = true) given, offset calibrated {:.3} (albedo {:.3}); calibrated albedo {e:.3}",
                    offset_run(&frames, &truth, &base, body),
                    offset_run(&frames, &truth, &with_light(eff_a.light), eff_a.albedo),
                    eff_a.albedo
                );
            }
            let (es, _, _) = sfs_run(
                &frames,
                &truth,
                &SfsParams {
                    ambient: shading.ambient,
                    ..base.clone()
                },
            );
            let le = estimate_light_frames(&frames).unwrap();
            let tilt_err =
                ((le.light.tilt_deg - light.tilt_deg + 540.0).rem_euclid(360.0) - 180.0).abs();
            table_b.push(format!(
                "| {name} | {label} | {a:.3} | {body:.3} | {eb:.3} / {ebp:.3} | {:.3} | {eab:.3} / {eabp:.3} | {:.3}, {:.3}, {:.1} | {:.3}, {:.3}, {:.1} | {:.3}, {:.3}{} | {es:.3} | {:.1}° | {:.0}° (axis {:.0}°) | {:.2} | {}{} |",
                eff.albedo,
                fit.body_radiance,
                fit.model.ambient,
                fit.model.glint_gain,
                fit_true.body_radiance,
                fit_true.model.ambient,
                fit_true.model.glint_gain,
                shading.ambient,
                shading.albedo,
                if shading.clamped { " (clamped)" } else { "" },
                le.light.slant_deg,
                tilt_err,
                tilt_err.min(180.0 - tilt_err),
                le.albedo,
                if le.sign.ambiguous { "sign ambiguous" } else { "sign sure" },
                if le.is_uncertain() { format!(", {} doubt(s)", le.doubts.len()) } else { String::new() },
            ));
            if std::env::var("RATIOS").is_ok() {
                let (cs, css, ctt) = taylor(model);
                let (os, ot) = observed_ratios(&frames, light);
                let (ts, tt) = observed_ratios(
                    &truth
                        .iter()
                        .map(|h| sfs::glossy_radiance(h, model))
                        .collect::<Vec<_>>(),
                    light,
                );
                eprintln!(
                    "{name} {label}: model c_ss/c_s² {:.2} c_tt/c_s² {:.2}; frames {os:.2} {ot:.2}; noise-free radiance of the truth {ts:.2} {tt:.2}",
                    css / (cs * cs),
                    ctt / (cs * cs)
                );
            }
            if std::env::var("SCAN").is_ok() && model.f0 > 0.0 {
                eprintln!("{name} {label} scan:{}", slant_scan(&frames, model, &truth));
            }
        }
    }
    println!();
    println!(
        "| scene | material | SfS e/σ (sun) | SfS, estimate_glossy's light (roughness given) | plane removed | est. body ρ_b E/π (true 0.45) | est. glint gain (true 40) | roughness 0.45 assumed | oracle eff. light | skewness | auto: α 0.45 estimate where lobe_evident, else the sun |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for line in table_c {
        println!("{line}");
    }
    println!();
    println!(
        "| scene | material | calibrated albedo | body albedo ρ_b E/π | SfS e/σ, albedo = body given / plane removed | eff. albedo | SfS eff. light + eff. albedo given / plane removed | fit_glossy on eff. SfS: ρ_b, a, gain | fit_glossy on the truth: ρ_b, a, gain | estimate_shading a, ρ | SfS with its ambient | light estimate slant (true 30°) | tilt error | est. albedo | flags |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for line in table_b {
        println!("{line}");
    }
}
