//! Shape from shading of an oblique camera's frames, rectified, against the top view of the
//! same waves on the same ground grid (issue 32).
//! Run: `cargo run -p sfs --release --example oblique_eval [tilt_deg] [height_m] [fov_deg] [image_width]`
//! (`MODEL=lambert|nosheen` for other shading, `PRE=none` without preprocessing)
use sfs::geometry::{CameraPose, Homography, Rectification, RectifyParams};
use sfs::synthetic::WaveScene;
use sfs::{
    CameraModel, Frame, HeightField, Light, PreprocessParams, SfsParams, SfsSolver, Transfer,
    preprocess, render_camera, render_camera_oblique,
};

/// Relative RMSE (mean removed) of `a` against `b` over cells with `keep`.
fn rel_error(a: &[f32], b: &[f32], keep: &[bool]) -> f64 {
    let sel: Vec<(f64, f64)> = a
        .iter()
        .zip(b)
        .zip(keep)
        .filter(|(_, k)| **k)
        .map(|((x, y), _)| (f64::from(*x), f64::from(*y)))
        .collect();
    let n = sel.len() as f64;
    let (ma, mb) = sel
        .iter()
        .fold((0.0, 0.0), |s, (x, y)| (s.0 + x / n, s.1 + y / n));
    let (mut e, mut v) = (0.0, 0.0);
    for (x, y) in &sel {
        e += ((x - ma) - (y - mb)).powi(2);
        v += (y - mb).powi(2);
    }
    (e / v).sqrt()
}

fn solve(frame: &Frame, light: Light, width: f32, mask: Option<&[bool]>) -> HeightField {
    let mut f = frame.clone();
    Transfer::Srgb.decode_in_place(&mut f.data);
    let pre = if std::env::var("PRE").is_ok_and(|m| m == "none") {
        PreprocessParams {
            illumination_threshold: 1e9,
            lowpass_sigma_px: 0.0,
            despeckle: false,
            ..PreprocessParams::default()
        }
    } else {
        PreprocessParams::default()
    };
    let f = preprocess(&f, &pre);
    let params = SfsParams {
        light,
        width,
        ..SfsParams::default()
    };
    let solver = match mask {
        Some(m) => SfsSolver::with_mask(f.width, f.height, &params, m).unwrap(),
        None => SfsSolver::new(f.width, f.height, &params).unwrap(),
    };
    solver.solve(&f).unwrap()
}

fn main() {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    let tilt = args.first().copied().unwrap_or(45.0);
    let height = args.get(1).copied().unwrap_or(1.2);
    let fov = args.get(2).copied().unwrap_or(50.0);
    let iw = args.get(3).map_or(320, |&w| w as usize);
    let ih = iw * 3 / 4;
    let pose = CameraPose {
        height,
        tilt_deg: tilt,
        heading_deg: 0.0,
        fov_deg: Some(fov),
        focal_px: None,
    };
    let hom = Homography::from_camera(&pose, iw, ih).unwrap();
    let rect = Rectification::new(&hom, (iw, ih), &RectifyParams::default()).unwrap();
    let d = rect.domain;
    println!(
        "tilt {tilt}° height {height} m fov {fov}°: domain x {:.3}..{:.3} y {:.3}..{:.3} ({:.3}×{:.3} m), grid {}×{} cell {:.4} m, footprint {:.4}..{:.4}, seen {:.3}",
        d.x0,
        d.x1,
        d.y0,
        d.y1,
        d.width(),
        d.height(),
        rect.cols,
        rect.rows,
        rect.cell,
        rect.finest_footprint,
        rect.coarsest_footprint,
        rect.valid_fraction()
    );
    {
        // Read without geometry, the pixel grid stands for the ground: the best a user's
        // width and offset can do is a similarity; its residual is the position error left.
        let (mut zs, mut ws) = (Vec::new(), Vec::new());
        for r in 0..ih {
            for c in 0..iw {
                if let Some(g) = hom.ground([c as f64 + 0.5, r as f64 + 0.5])
                    && g[0] >= d.x0
                    && g[0] <= d.x1
                    && g[1] >= d.y0
                    && g[1] <= d.y1
                {
                    zs.push([c as f64, -(r as f64)]);
                    ws.push(g);
                }
            }
        }
        let n = zs.len() as f64;
        let zm = zs
            .iter()
            .fold([0.0, 0.0], |a, z| [a[0] + z[0] / n, a[1] + z[1] / n]);
        let wm = ws
            .iter()
            .fold([0.0, 0.0], |a, w| [a[0] + w[0] / n, a[1] + w[1] / n]);
        // a = Σ conj(z − z̄)(w − w̄) / Σ |z − z̄|² (complex), the best rotation and scale.
        let (mut re, mut im, mut zz) = (0.0, 0.0, 0.0);
        for (z, w) in zs.iter().zip(&ws) {
            let (zx, zy, wx, wy) = (z[0] - zm[0], z[1] - zm[1], w[0] - wm[0], w[1] - wm[1]);
            re += zx * wx + zy * wy;
            im += zx * wy - zy * wx;
            zz += zx * zx + zy * zy;
        }
        let (ar, ai) = (re / zz, im / zz);
        let mut ss = 0.0;
        for (z, w) in zs.iter().zip(&ws) {
            let (zx, zy) = (z[0] - zm[0], z[1] - zm[1]);
            let (px, py) = (ar * zx - ai * zy + wm[0], ar * zy + ai * zx + wm[1]);
            ss += (px - w[0]).powi(2) + (py - w[1]).powi(2);
        }
        let rms = (ss / n).sqrt();
        println!(
            "without geometry: best-fit uniform pixel grid misplaces the water by {rms:.4} m rms ({:.1} % of the domain width, {:.1} pixel footprints)",
            100.0 * rms / d.width(),
            rms / rect.mean_footprint
        );
    }
    // The validation's analytic scene, its mound at (0.3, 0.3) m of the domain.
    let waves = WaveScene::validation(1.0, 0.75);
    let light = Light::new(45.0, 0.0);
    let camera = if std::env::var("MODEL").is_ok_and(|m| m == "lambert") {
        CameraModel::lambert_with_ambient(light, 0.45, 0.0)
    } else if std::env::var("MODEL").is_ok_and(|m| m == "nosheen") {
        CameraModel {
            light,
            specular: 0.0,
            ..CameraModel::default()
        }
    } else {
        CameraModel {
            light,
            ..CameraModel::default()
        }
    };
    let depth = 0.1f32;
    let (cols, rows, cell) = (rect.cols, rect.rows, rect.cell as f32);
    // A fine field over the domain plus a margin, for the oblique renderer.
    let margin = 0.1f64;
    let fine = 0.25 * rect.cell;
    let fcols = ((d.width() + 2.0 * margin) / fine).round() as usize;
    let frows = ((d.height() + 2.0 * margin) / fine).round() as usize;
    let origin = [d.x0 - margin, d.y0 - margin];
    let keep = vec![true; cols * rows];
    let mut sums = [0.0f64; 10];
    let frames = 8;
    for k in 0..frames {
        let t = k as f32 / 25.0;
        // Scene coordinates: the domain's lower-left corner at the scene's origin.
        let at = |x: f64, y: f64| waves.height((x - d.x0) as f32, (y - d.y0) as f32, t);
        let fine_field = HeightField::from_fn(fcols, frows, fine as f32, |x, y| {
            depth + at(origin[0] + f64::from(x), origin[1] + f64::from(y))
        });
        let truth = HeightField::from_fn(cols, rows, cell, |x, y| {
            depth + at(d.x0 + f64::from(x), d.y0 + f64::from(y))
        });
        let cam = CameraModel {
            seed: k as u64,
            ..camera.clone()
        };
        let oblique = render_camera_oblique(&fine_field, origin, depth, &hom, (iw, ih), &cam);
        if k == 0 {
            sfs::save_png(&oblique, std::path::Path::new("/tmp/oblique0.png")).ok();
        }
        let top_frame = render_camera(&truth, &cam);
        let top = solve(&top_frame, light, d.width() as f32, None);
        let rectified = rect.apply(&oblique).unwrap();
        let obl = solve(&rectified, light, d.width() as f32, None);
        let moved = rect.undo_parallax(&obl, depth).unwrap();
        // Read without geometry: the whole frame as a top view, the truth sampled where each
        // pixel really looks.
        let raw = solve(&oblique, light, d.width() as f32, None);
        let (mut rt, mut rs, mut rk) = (Vec::new(), Vec::new(), Vec::new());
        for r in 0..ih {
            for c in 0..iw {
                if let Some(g) = hom.ground([c as f64 + 0.5, r as f64 + 0.5]) {
                    let inside = g[0] >= d.x0 && g[0] <= d.x1 && g[1] >= d.y0 && g[1] <= d.y1;
                    rt.push(depth + at(g[0], g[1]));
                    rs.push(raw.data[r * iw + c]);
                    rk.push(inside);
                }
            }
        }
        let seen_truth = HeightField::from_fn(cols, rows, cell, |x, y| {
            // The truth where the ray through the plane point meets the surface.
            let q = [d.x0 + f64::from(x), d.y0 + f64::from(y)];
            let cam = hom.camera.unwrap();
            let mut s = q;
            for _ in 0..20 {
                let eta = f64::from(at(s[0], s[1]));
                s = [
                    q[0] + eta * (cam[0] - q[0]) / cam[2],
                    q[1] + eta * (cam[1] - q[1]) / cam[2],
                ];
            }
            depth + at(s[0], s[1])
        });
        if k == 0 {
            let dec = |f: &Frame| {
                let mut g = f.clone();
                Transfer::Srgb.decode_in_place(&mut g.data);
                g
            };
            let seen_frame = render_camera(&seen_truth, &cam);
            let (a, b, c) = (dec(&rectified), dec(&top_frame), dec(&seen_frame));
            println!(
                "frame 0 intensities: rectified vs top {:.3}, rectified vs top of seen truth {:.3}; means {:.4} {:.4}",
                rel_error(&a.data, &b.data, &keep),
                rel_error(&a.data, &c.data, &keep),
                a.mean(),
                b.mean()
            );
            let sc = solve(&seen_frame, light, d.width() as f32, None);
            println!(
                "frame 0 SfS of the top render of the seen truth vs seen truth {:.3}, vs truth {:.3}",
                rel_error(&sc.data, &seen_truth.data, &keep),
                rel_error(&sc.data, &truth.data, &keep)
            );
        }
        let e = [
            rel_error(&top.data, &truth.data, &keep),
            rel_error(&obl.data, &truth.data, &keep),
            rel_error(&moved.data, &truth.data, &keep),
            rel_error(&rs, &rt, &rk),
            rel_error(&moved.data, &top.data, &keep),
            rel_error(&seen_truth.data, &truth.data, &keep),
            rel_error(&obl.data, &seen_truth.data, &keep),
            {
                let mut neg = obl.clone();
                neg.data.iter_mut().for_each(|z| *z = 2.0 * depth - *z);
                let mut back = rect.undo_parallax(&neg, depth).unwrap();
                back.data.iter_mut().for_each(|z| *z = 2.0 * depth - *z);
                rel_error(&back.data, &truth.data, &keep)
            },
            rel_error(
                &rect.undo_parallax(&seen_truth, depth).unwrap().data,
                &truth.data,
                &keep,
            ),
            {
                let warped = rect.undo_parallax_frame(&rectified, &obl, depth).unwrap();
                let second = solve(&warped, light, d.width() as f32, None);
                if std::env::var("THIRD").is_ok() {
                    let w3 = rect
                        .undo_parallax_frame(&rectified, &second, depth)
                        .unwrap();
                    let third = solve(&w3, light, d.width() as f32, None);
                    println!(
                        "  2nd {:.3} 3rd {:.3}",
                        rel_error(&second.data, &truth.data, &keep),
                        rel_error(&third.data, &truth.data, &keep)
                    );
                }
                rel_error(&second.data, &truth.data, &keep)
            },
        ];
        for (s, v) in sums.iter_mut().zip(e) {
            *s += v / frames as f64;
        }
    }
    println!(
        "SfS error / σ (mean of {frames} frames): top view {:.3} | oblique rectified {:.3}, parallax undone {:.3} | without geometry {:.3} | oblique vs top {:.3} | parallax of the truth {:.3}, rectified vs seen truth {:.3} | opposite shift {:.3} | seen truth undone {:.3} | frame unwarped, 2nd SfS {:.3}",
        sums[0], sums[1], sums[2], sums[3], sums[4], sums[5], sums[6], sums[7], sums[8], sums[9]
    );
}
