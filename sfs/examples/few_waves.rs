//! SfS error on seeded random few-wave scenes (issue 15, item 5), one factor at a time against
//! the plain linear least-squares oracle of the tests, with the share of each error that lies on
//! the wave running near perpendicular to the light's azimuth.
//! Run: `cargo run -p sfs --release --example few_waves [count] [cols] [rows]`
#[path = "../tests/oracle.rs"]
mod oracle;
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::{few_wave_scene, relative_rmse, wave_projection};
use sfs::{Frame, HeightField, Light, PreprocessParams, SfsParams, SfsSolver, preprocess};

type Run = Box<dyn Fn(&Frame, Light, f32) -> HeightField>;

fn sfs_run(params: SfsParams, pre: Option<PreprocessParams>) -> Run {
    Box::new(move |img: &Frame, light: Light, _: f32| {
        let p = SfsParams {
            light,
            ..params.clone()
        };
        let f = pre
            .as_ref()
            .map_or_else(|| img.clone(), |q| preprocess(img, q));
        SfsSolver::new(img.width, img.height, &p)
            .unwrap()
            .solve(&f)
            .unwrap()
    })
}

fn main() {
    let arg = |i: usize, d: usize| {
        std::env::args()
            .nth(i)
            .map_or(d, |s| s.parse().expect("a number"))
    };
    let (count, cols, rows) = (arg(1, 24), arg(2, 176), arg(3, 144));
    let d = SfsParams::default();
    let lowpass = PreprocessParams {
        illumination: sfs::IlluminationCorrection::None,
        ..PreprocessParams::default()
    };
    let mut variants: Vec<(String, Run)> = vec![
        ("default".into(), sfs_run(d.clone(), None)),
        (
            "default + default preprocessing".into(),
            sfs_run(d.clone(), Some(PreprocessParams::default())),
        ),
        (
            "default + low-pass 1.5 px only".into(),
            sfs_run(d.clone(), Some(lowpass)),
        ),
        (
            "default, albedo given".into(),
            Box::new({
                let d = d.clone();
                move |img: &Frame, light: Light, albedo: f32| {
                    sfs_run(
                        SfsParams {
                            albedo: Some(albedo),
                            ..d.clone()
                        },
                        None,
                    )(img, light, albedo)
                }
            }),
        ),
    ];
    for lambda in [0.0005f32, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05] {
        variants.push((
            format!("λ = {lambda}"),
            sfs_run(
                SfsParams {
                    smoothness: lambda,
                    ..d.clone()
                },
                None,
            ),
        ));
    }
    for refinement_iterations in [0usize, 2, 4] {
        variants.push((
            format!("refinement {refinement_iterations}"),
            sfs_run(
                SfsParams {
                    refinement_iterations,
                    ..d.clone()
                },
                None,
            ),
        ));
    }
    for newton_iterations in [1usize, 3] {
        variants.push((
            format!("newton {newton_iterations}"),
            sfs_run(
                SfsParams {
                    newton_iterations,
                    ..d.clone()
                },
                None,
            ),
        ));
    }
    for lambda in [0.002f64, 0.01] {
        variants.push((
            format!("oracle λ = {lambda}, albedo given"),
            Box::new(move |img: &Frame, light: Light, albedo: f32| {
                oracle::linear_sfs(img, &light, Some(albedo), lambda, 1.0, 0.1)
            }),
        ));
        variants.push((
            format!("oracle λ = {lambda}, albedo mean(I)/l_z"),
            Box::new(move |img: &Frame, light: Light, _: f32| {
                oracle::linear_sfs(img, &light, None, lambda, 1.0, 0.1)
            }),
        ));
    }
    for (name, along_tilt) in [
        ("default, tilt-direction plane removed", true),
        ("default, best-fit plane removed", false),
    ] {
        let d = d.clone();
        variants.push((
            name.into(),
            Box::new(move |img: &Frame, light: Light, albedo: f32| {
                let z = sfs_run(d.clone(), None)(img, light, albedo);
                remove_plane(&z, along_tilt.then_some(light.tilt_deg))
            }),
        ));
    }
    if std::env::args().nth(4).as_deref() == Some("plane") {
        variants.retain(|(n, _)| {
            n.starts_with("default") || n.starts_with("oracle λ = 0.01, albedo given")
        });
    }
    let mut rel = vec![Vec::new(); variants.len()];
    let mut perp = vec![Vec::new(); variants.len()];
    let mut perp_truth = Vec::new();
    for seed in 0..count as u64 {
        let scene = few_wave_scene(seed);
        let gt = scene.surface.height_field(cols, rows, 1.0, 0.1);
        let img = scene.surface.render(cols, rows, 1.0, &scene.light, 0.8);
        let (truth_parts, _) = wave_projection(&gt, &scene.surface, 1.0);
        let gstd = std_of(&gt);
        perp_truth.push(truth_parts[scene.perpendicular] / gstd);
        let mut line = format!(
            "scene {seed:2}: slant {:.0}° tilt {:4.0}°, {} waves, perpendicular wave {:.2}σ |",
            scene.light.slant_deg,
            scene.light.tilt_deg,
            scene.surface.waves.len(),
            truth_parts[scene.perpendicular] / gstd
        );
        for (i, (_, run)) in variants.iter().enumerate() {
            let z = run(&img, scene.light, 0.8);
            let e = relative_rmse(&z, &gt);
            let err = HeightField {
                data: z.data.iter().zip(&gt.data).map(|(a, b)| a - b).collect(),
                ..gt.clone()
            };
            let (parts, _) = wave_projection(&err, &scene.surface, 1.0);
            rel[i].push(e);
            perp[i].push(parts[scene.perpendicular] / gstd);
            if i < 6 || i + 4 >= variants.len() {
                line += &format!(" {e:.3}");
            }
        }
        println!("{line}");
    }
    println!(
        "\n{count} scenes at {cols}×{rows}; perpendicular wave's share of the true height: median {:.3}σ",
        median(&perp_truth)
    );
    println!(
        "| variant | median e/σ | mean e/σ | worst | median error on the perpendicular wave / σ | median error without it / σ |"
    );
    println!("|---|---|---|---|---|---|");
    for (i, (name, _)) in variants.iter().enumerate() {
        let without: Vec<f32> = rel[i]
            .iter()
            .zip(&perp[i])
            .map(|(e, p)| (e * e - p * p).max(0.0).sqrt())
            .collect();
        println!(
            "| {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            median(&rel[i]),
            rel[i].iter().sum::<f32>() / count as f32,
            rel[i].iter().copied().fold(0.0, f32::max),
            median(&perp[i]),
            median(&without)
        );
    }
}

fn std_of(h: &HeightField) -> f32 {
    let m = h.mean();
    (h.data.iter().map(|v| (v - m).powi(2)).sum::<f32>() / h.data.len() as f32).sqrt()
}

fn median(v: &[f32]) -> f32 {
    let mut s = v.to_vec();
    s.sort_by(f32::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// `z` minus its least-squares plane (only the slope along `tilt_deg` when given), mean kept.
fn remove_plane(z: &HeightField, tilt_deg: Option<f32>) -> HeightField {
    let n = z.data.len() as f64;
    let coords = |i: usize| {
        let (x, y) = sfs::pixel_centre(i % z.cols, i / z.cols, z.rows, z.dx);
        (f64::from(x), f64::from(y))
    };
    let m = f64::from(z.mean());
    let (mut sx, mut sy) = (0.0, 0.0);
    for i in 0..z.data.len() {
        let (x, y) = coords(i);
        sx += x;
        sy += y;
    }
    let (mx, my) = (sx / n, sy / n);
    let dirs: Vec<(f64, f64)> = match tilt_deg {
        Some(t) => vec![(
            f64::from(t).to_radians().cos(),
            f64::from(t).to_radians().sin(),
        )],
        None => vec![(1.0, 0.0), (0.0, 1.0)],
    };
    let mut out = z.clone();
    for (cx, cy) in dirs {
        let (mut stt, mut stz) = (0.0, 0.0);
        for (i, &v) in out.data.iter().enumerate() {
            let (x, y) = coords(i);
            let t = (x - mx) * cx + (y - my) * cy;
            stt += t * t;
            stz += t * (f64::from(v) - m);
        }
        let b = stz / stt;
        for (i, v) in out.data.iter_mut().enumerate() {
            let (x, y) = coords(i);
            *v -= (b * ((x - mx) * cx + (y - my) * cy)) as f32;
        }
    }
    out
}
