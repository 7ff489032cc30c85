//! Synthetic ground truth: height fields with known motion, rendered as top-view Lambertian
//! videos under a known light.
//!
//! - [`analytic`]: travelling sines plus a moving Gaussian mound, rendered with the analytic
//!   normals (not the solver's finite differences: no inverse crime).
//! - [`sloshing_tank`]: our own WCSPH (sph-core) in a closed tank shaken sideways near its
//!   first sloshing modes; the free surface of the tank's central window is extracted per
//!   frame as the colour field's 0.5 iso-surface ([`guiding::fluid_surface_map`]), smoothed
//!   by a Gaussian of one simulation spacing and rendered with [`sfs::render_lambertian`].
//!
//! [`Degradation`] adds what real footage has: a smooth illumination ramp, bright specks
//! (foam) and sensor noise.

use anyhow::{Context, Result};
use sfs::synthetic::WaveScene;
use sfs::{Frame, HeightField, Light, lambertian};
use sph_core::{Domain, FluidParticles, Real, SideWalls, Simulation, Vec3, WcsphParams};

/// A ground-truth video: the frames the pipeline sees and the heights it must not see.
#[derive(Debug, Clone)]
pub struct GroundTruth {
    /// Short name (file names, tables).
    pub name: String,
    /// One line on what it is.
    pub description: String,
    /// Frame width in domain units (m).
    pub width: f32,
    /// Still-water depth (m): the mean of every ground-truth height field.
    pub depth: f32,
    /// Frames per second.
    pub fps: f32,
    /// The light the frames were rendered under.
    pub light: Light,
    /// The albedo they were rendered with.
    pub albedo: f32,
    /// Ground-truth heights per frame (absolute z, row 0 = top).
    pub heights: Vec<HeightField>,
    /// The rendered (and possibly degraded) frames.
    pub frames: Vec<Frame>,
    /// True when `frames` hold a camera's 8-bit sRGB codes (`k/255`, see [`camera_like`]):
    /// the reconstruction then reads them as PNG files through the pipeline's decoder.
    pub encoded: bool,
    /// The camera geometry the frames were filmed with (`--camera`'s form), for frames seen at
    /// an angle ([`oblique`]); `None`: a top view `width` wide.
    pub camera: Option<String>,
}

impl GroundTruth {
    /// Columns and rows of the frames.
    pub fn size(&self) -> (usize, usize) {
        (self.heights[0].cols, self.heights[0].rows)
    }

    /// Standard deviation of the heights over all frames (the wave's σ).
    pub fn wave_std(&self) -> f32 {
        let all = self.heights.iter().flat_map(|h| h.data.iter().copied());
        sfs::metrics::mean_std_of(all).1
    }
}

/// The frames a synthetic ground truth records: footprint, still depth, size and rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footage {
    /// Frame width (m).
    pub width: f32,
    /// Still depth (m): the mean of every ground-truth height field.
    pub depth: f32,
    /// Frame size in pixels: columns.
    pub cols: usize,
    /// Rows.
    pub rows: usize,
    /// Frames recorded.
    pub frames: usize,
    /// Frames per second.
    pub fps: f32,
}

/// Image defects added after rendering.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Degradation {
    /// Peak relative change of a smooth diagonal illumination ramp (0.35 = ±35 %).
    pub ramp: f32,
    /// Fraction of pixels covered by bright 3×3 specks (foam).
    pub specks: f32,
    /// Standard deviation of additive Gaussian noise (luminance units).
    pub noise: f32,
    /// Seed of the specks and the noise.
    pub seed: u64,
}

impl Degradation {
    /// Apply to frame `index` (specks and noise differ per frame, the ramp does not).
    pub fn apply(&self, frame: &mut Frame, index: usize) {
        let (w, h) = (frame.width, frame.height);
        if self.ramp != 0.0 {
            for r in 0..h {
                for c in 0..w {
                    let u = (c as f32 + 0.5) / w as f32 - 0.5;
                    let v = (r as f32 + 0.5) / h as f32 - 0.5;
                    let g = 1.0 + self.ramp * (0.7 * 2.0 * u + 0.3 * 2.0 * v);
                    frame.data[r * w + c] *= g;
                }
            }
        }
        let mut rng = SplitMix::new(self.seed ^ (index as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
        if self.specks > 0.0 {
            let n = (self.specks * (w * h) as f32 / 9.0).round() as usize;
            for _ in 0..n {
                let (c0, r0) = (rng.below(w), rng.below(h));
                for r in r0.saturating_sub(1)..(r0 + 2).min(h) {
                    for c in c0.saturating_sub(1)..(c0 + 2).min(w) {
                        frame.data[r * w + c] = 1.0;
                    }
                }
            }
        }
        if self.noise > 0.0 {
            for v in &mut frame.data {
                *v += self.noise * rng.gaussian();
            }
        }
        for v in &mut frame.data {
            *v = v.clamp(0.0, 1.0);
        }
    }

    /// True when nothing is added.
    pub fn is_clean(&self) -> bool {
        self.ramp == 0.0 && self.specks == 0.0 && self.noise == 0.0
    }
}

/// A small deterministic PRNG (SplitMix64): enough for specks and noise, no dependency.
#[derive(Debug, Clone)]
pub struct SplitMix(u64);

impl SplitMix {
    /// Seeded generator.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform integer in 0..n.
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    /// Standard normal (Box–Muller).
    pub fn gaussian(&mut self) -> f32 {
        let u1 = self.uniform().max(1e-7);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }
}

/// `gt`'s heights re-rendered the way a camera stores them (`sfs::render_camera` with its
/// defaults: ambient 0.06, Oren–Nayar σ 0.1, a 0.02 Blinn–Phong sheen, read and shot noise,
/// sRGB 8-bit) under `gt`'s light, a different noise seed per frame; `albedo` records the
/// camera's diffuse radiance (0.45), which the runs are not told (no Lambertian albedo
/// describes these frames; the pipeline calibrates it).
pub fn camera_like(gt: &GroundTruth, name: &str) -> GroundTruth {
    camera_like_with(gt, name, None)
}

/// [`camera_like`], or with `degradation` applied to the linear radiance before the camera
/// stores it: the illumination ramp multiplies the radiance, the specks are white (foam at
/// the sensor's clip), and the degradation's noise replaces the camera's read and shot noise.
/// Then the sRGB curve and 8-bit quantisation, as a camera writes the frames.
pub fn camera_like_with(
    gt: &GroundTruth,
    name: &str,
    degradation: Option<&Degradation>,
) -> GroundTruth {
    let camera = sfs::CameraModel {
        light: gt.light,
        ..sfs::CameraModel::default()
    };
    let frames = gt
        .heights
        .iter()
        .enumerate()
        .map(|(k, h)| match degradation {
            None => sfs::render_camera(
                h,
                &sfs::CameraModel {
                    seed: k as u64,
                    ..camera.clone()
                },
            ),
            Some(d) => {
                let mut f = sfs::camera_radiance(h, &camera);
                d.apply(&mut f, k);
                for v in &mut f.data {
                    *v = (camera.transfer.encode(v.clamp(0.0, 1.0)) * 255.0).round() / 255.0;
                }
                f
            }
        })
        .collect();
    let noise = match degradation {
        None => "noise",
        Some(_) => "the degradation applied to the radiance",
    };
    GroundTruth {
        name: name.into(),
        description: format!(
            "{}; re-rendered camera-like (ambient {}, Oren–Nayar σ {}, sheen {}, {noise}, sRGB \
             8-bit PNG read back through the pipeline's decoder)",
            gt.description, camera.ambient, camera.roughness, camera.specular
        ),
        albedo: camera.albedo,
        frames,
        encoded: true,
        ..gt.clone()
    }
}

/// `gt`'s heights rendered as glossy water under its light (issue 36): `sfs::render_glossy`
/// with its defaults (body albedo 0.8 exposed to 0.45, ambient 0.06, mirrored sky 0.3, water's
/// F₀ 0.02, the sun's glitter 40× the body's own lobe, noise, sRGB 8-bit), GGX `roughness`,
/// or its matte twin (F₀ = 0: the same body, no lobe) when `roughness` is `None`.
pub fn glossy_like(gt: &GroundTruth, name: &str, roughness: Option<f32>) -> GroundTruth {
    let base = sfs::GlossyModel {
        light: gt.light,
        roughness: roughness.unwrap_or(0.45),
        ..sfs::GlossyModel::default()
    };
    let model = if roughness.is_some() {
        base
    } else {
        base.matte()
    };
    let frames = gt
        .heights
        .iter()
        .enumerate()
        .map(|(k, h)| {
            sfs::render_glossy(
                h,
                &sfs::GlossyModel {
                    seed: k as u64,
                    ..model.clone()
                },
            )
        })
        .collect();
    let what = match roughness {
        Some(r) => format!("glossy water (GGX roughness {r}, F₀ 0.02, glitter gain 40)"),
        None => "its matte twin (the same body, F₀ 0)".into(),
    };
    GroundTruth {
        name: name.into(),
        description: format!(
            "{}; rendered as {what}: body 0.45, ambient 0.06, sky 0.3, noise, sRGB 8-bit PNG",
            gt.description
        ),
        albedo: model.body_radiance(),
        frames,
        encoded: true,
        ..gt.clone()
    }
}

/// The analytic scene on `footage` (a frame `width` wide over water `depth` deep), light slant
/// 45° from the right (tilt 0°), albedo 0.8.
///
/// The surface is a 12 mm sine of wavelength 0.32 m travelling along +x at 0.16 m/s, a 6 mm
/// sine of wavelength 0.21 m travelling at 60° to it, and a 15 mm Gaussian mound (σ = 5 cm)
/// drifting at (0.10, 0.05) m/s; the mean is held at `depth` (volume conserved). Wavelengths
/// are ≥ 10 particle spacings at the reconstruction's 2 cm spacing, slopes ≤ 0.5.
pub fn analytic(name: &str, footage: &Footage, degradation: &Degradation) -> GroundTruth {
    let Footage {
        width,
        depth,
        cols,
        rows,
        frames,
        fps,
    } = *footage;
    let height_extent = width * rows as f32 / cols as f32;
    let scene = WaveScene::validation(width, height_extent);
    let light = Light::new(45.0, 0.0);
    let albedo = 0.8;
    let l = light.direction();
    let dx = width / cols as f32;
    let mut heights = Vec::with_capacity(frames);
    let mut out = Vec::with_capacity(frames);
    for f in 0..frames {
        let t = f as f32 / fps;
        let mut h = HeightField::from_fn(cols, rows, dx, |x, y| scene.height(x, y, t));
        let m = h.mean();
        h.data.iter_mut().for_each(|z| *z += depth - m);
        let mut frame = Frame::from_fn(cols, rows, |c, r| {
            let (x, y) = sfs::pixel_centre(c, r, rows, dx);
            let [p, q] = scene.height_and_gradient(x, y, t).1;
            (albedo * lambertian(p, q, l)).clamp(0.0, 1.0)
        });
        degradation.apply(&mut frame, f);
        heights.push(h);
        out.push(frame);
    }
    GroundTruth {
        encoded: false,
        camera: None,
        name: name.into(),
        description: format!(
            "analytic: 2 travelling sines (12 mm, λ 0.32 m, 0.16 m/s; 6 mm, λ 0.21 m at 60°) + \
             a drifting 15 mm Gaussian mound; {cols}×{rows} px, {frames} frames, {width} m wide, \
             depth {depth} m, light slant 45° tilt 0°, albedo 0.8{}",
            degradation_note(degradation)
        ),
        width,
        depth,
        fps,
        light,
        albedo,
        heights,
        frames: out,
    }
}

/// The camera's pose of [`oblique`]: 45° from vertical, looking north, 50° horizontal field of
/// view, at the height that makes the rectified domain about `width` wide.
pub fn oblique_pose(width: f32) -> sfs::geometry::CameraPose {
    sfs::geometry::CameraPose {
        // Measured: at 1.2 m the default domain is 1.167 m wide (`sfs` example oblique_eval).
        height: f64::from(width) * 1.2 / 1.167,
        tilt_deg: 45.0,
        heading_deg: 0.0,
        fov_deg: Some(50.0),
        focal_px: None,
    }
}

/// The analytic scene's waves filmed by a camera tilted 45° from vertical (issue 32):
/// [`oblique_pose`], frames `4/3 · cols × cols` pixels rendered camera-like
/// ([`sfs::render_camera_oblique`]: perspective rays meeting the surface, 3×3 rays per pixel,
/// ambient, Oren–Nayar with the true view direction, sheen, noise, sRGB 8-bit). The truth is
/// on the rectified grid the pipeline makes from the pose; `top_view` is the same waves on that
/// grid rendered straight down with the same camera (the run it is compared with).
pub fn oblique(name: &str, footage: &Footage) -> Result<(GroundTruth, GroundTruth)> {
    use sfs::geometry::{Homography, Rectification, RectifyParams};
    let Footage {
        width,
        depth,
        cols,
        frames,
        fps,
        ..
    } = *footage;
    let pose = oblique_pose(width);
    // Image pixels: ~1.36 per rectified column across at this pose (measured, as above).
    let iw = ((cols as f32 * 240.0 / 176.0).round() as usize).max(16);
    let ih = iw * 3 / 4;
    let hom = Homography::from_camera(&pose, iw, ih)?;
    let rect = Rectification::new(&hom, (iw, ih), &RectifyParams::default())?;
    let d = rect.domain;
    let (rc, rr, cell) = (rect.cols, rect.rows, rect.cell as f32);
    let scene = WaveScene::validation(d.width() as f32, d.height() as f32);
    let light = Light::new(45.0, 0.0);
    let camera = sfs::CameraModel {
        light,
        ..sfs::CameraModel::default()
    };
    // A field 4× finer than the grid over the domain and a 5 cm margin, for the renderer.
    let margin = 0.05f64;
    let fine = 0.25 * rect.cell;
    let fcols = ((d.width() + 2.0 * margin) / fine).round() as usize;
    let frows = ((d.height() + 2.0 * margin) / fine).round() as usize;
    let origin = [d.x0 - margin, d.y0 - margin];
    let (mut heights, mut oblique_frames, mut top_frames) = (Vec::new(), Vec::new(), Vec::new());
    for f in 0..frames {
        let t = f as f32 / fps;
        let at = |x: f64, y: f64| scene.height((x - d.x0) as f32, (y - d.y0) as f32, t);
        let mut h = HeightField::from_fn(rc, rr, cell, |x, y| {
            at(d.x0 + f64::from(x), d.y0 + f64::from(y))
        });
        let shift = depth - h.mean();
        h.data.iter_mut().for_each(|z| *z += shift);
        let field = HeightField::from_fn(fcols, frows, fine as f32, |x, y| {
            at(origin[0] + f64::from(x), origin[1] + f64::from(y)) + shift
        });
        let cam = sfs::CameraModel {
            seed: f as u64,
            ..camera.clone()
        };
        oblique_frames.push(sfs::render_camera_oblique(
            &field,
            origin,
            depth,
            &hom,
            (iw, ih),
            &cam,
        ));
        top_frames.push(sfs::render_camera(&h, &cam));
        heights.push(h);
    }
    let spec = format!(
        "height={},tilt={},heading={},fov={}",
        pose.height,
        pose.tilt_deg,
        pose.heading_deg,
        pose.fov_deg.unwrap_or(0.0)
    );
    let base = GroundTruth {
        name: name.into(),
        description: format!(
            "the analytic scene's waves over a {:.3}×{:.3} m domain filmed by a camera {:.3} m \
             above the water, tilted 45° from vertical (50° horizontal field of view), \
             {iw}×{ih} px camera-like (ambient, Oren–Nayar with the view direction, sheen, \
             noise, sRGB 8-bit); rectified to {rc}×{rr} cells of {:.4} m, pixel footprints \
             {:.4}..{:.4} m",
            d.width(),
            d.height(),
            pose.height,
            rect.cell,
            rect.finest_footprint,
            rect.coarsest_footprint
        ),
        width: d.width() as f32,
        depth,
        fps,
        light,
        albedo: camera.albedo,
        heights,
        frames: oblique_frames,
        encoded: true,
        camera: Some(spec),
    };
    let top = GroundTruth {
        name: format!("{name}_top"),
        description: format!(
            "the same waves on the same {rc}×{rr} grid rendered straight down, camera-like"
        ),
        frames: top_frames,
        camera: None,
        ..base.clone()
    };
    Ok((base, top))
}

fn degradation_note(d: &Degradation) -> String {
    if d.is_clean() {
        String::new()
    } else {
        format!(
            "; ramp ±{:.0} %, specks {:.1} % of pixels, noise σ {}",
            100.0 * d.ramp,
            100.0 * d.specks,
            d.noise
        )
    }
}

/// Options of the sloshing-tank ground truth.
#[derive(Debug, Clone, Copy)]
pub struct SloshOptions {
    /// The recorded frames (the tank's central window: the tank is a margin wider than the
    /// frame on every side).
    pub footage: Footage,
    /// SPH particle spacing of the ground truth (m).
    pub spacing: f32,
    /// Simulated time of shaking before the first recorded frame (s).
    pub spin_up: f32,
    /// Peak horizontal acceleration of the shaking (m/s²).
    pub shake: f32,
}

/// Angular frequency (rad/s) of a tank's first sloshing mode along a side `l` long (m) over
/// water `depth` deep (m): the dispersion relation `ω² = g k tanh(k H)` at `k = π / l`.
///
/// In `f32` on purpose: [`guiding::dispersion_omega`] (`f64`) differs in the last bit at the
/// validation's tank sizes, and the shaking frequency feeds the SPH ground truth, which would
/// then no longer be the recorded one.
pub(crate) fn sloshing_omega(l: f32, depth: f32) -> f32 {
    let k = std::f32::consts::PI / l;
    (sph_core::math::GRAVITY * k * (k * depth).tanh()).sqrt()
}

/// The sloshing tank: WCSPH water in a closed tank, shaken sideways (a uniform horizontal
/// body force, which is what shaking the tank is in the tank's frame) at the frequencies of
/// its first sloshing modes along x and y. The recorded window is the tank's centre, a margin
/// of three spacings from every wall, so the walls' kernel deficiency stays out of the frame.
pub fn sloshing_tank(
    name: &str,
    o: &SloshOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<GroundTruth> {
    let d = o.spacing;
    let margin = 3.0 * d;
    let frame_h = o.footage.width * o.footage.rows as f32 / o.footage.cols as f32;
    let (lx, ly) = (o.footage.width + 2.0 * margin, frame_h + 2.0 * margin);
    let (nx, ny) = ((lx / d).round() as usize, (ly / d).round() as usize);
    let (lx, ly) = (nx as f32 * d, ny as f32 * d);
    let offset = Vec3::new(0.5 * (lx - o.footage.width), 0.5 * (ly - frame_h), 0.0);
    let nz = (o.footage.depth / d).round() as usize;
    let mut params = WcsphParams::for_spacing(d, 1.5 * o.footage.depth);
    params.parallel = true;
    let domain = Domain::new(
        Vec3::zeros(),
        Vec3::new(lx, ly, 3.0 * o.footage.depth),
        SideWalls::CLOSED,
    )?;
    let mut sim = Simulation::new(params, domain, vec![])?;
    for p in sph_core::lattice_block(Vec3::zeros(), [nx, ny, nz], d) {
        sim.add_particle(p, Vec3::zeros())?;
    }
    progress(&format!(
        "sloshing tank: {} particles, tank {lx:.2}×{ly:.2} m, settling",
        sim.fluid.len()
    ));
    let mass = params.particle_mass() as f64;
    let energy = 0.5 * mass * (0.002f64).powi(2);
    sim.settle(0.6, 0.005, 5.0, energy)?;
    let (wx, wy) = (
        sloshing_omega(lx, o.footage.depth),
        sloshing_omega(ly, o.footage.depth),
    );
    let start = sim.time();
    let mut external = Vec::new();
    let mut advance_to = |sim: &mut Simulation, end: f64| -> Result<()> {
        while sim.time() < end - 1e-9 {
            let t = (sim.time() - start) as f32;
            // Shake along x at the x mode, half as hard along y at the y mode; ramp in over 0.5 s.
            let ramp = (t / 0.5).min(1.0);
            let a = Vec3::new(
                o.shake * ramp * (wx * t).sin(),
                0.5 * o.shake * ramp * (wy * t).sin(),
                0.0,
            );
            external.clear();
            external.resize(sim.fluid.len(), a);
            let remaining = (end - sim.time()) as Real;
            sim.step(remaining.min(0.002), Some(&external))?;
        }
        Ok(())
    };
    advance_to(&mut sim, start + o.spin_up as f64)?;
    let dx = o.footage.width / o.footage.cols as f32;
    let light = Light::new(45.0, 0.0);
    let albedo = 0.8;
    let sigma_px = d / dx;
    let mut heights = Vec::with_capacity(o.footage.frames);
    let mut frames = Vec::with_capacity(o.footage.frames);
    for f in 0..o.footage.frames {
        let end = start + o.spin_up as f64 + f as f64 / o.footage.fps as f64;
        advance_to(&mut sim, end)?;
        let mut window = FluidParticles::new();
        for (p, rho) in sim.fluid.positions.iter().zip(&sim.fluid.densities) {
            window
                .push(p - offset, Vec3::zeros(), *rho)
                .context("particle state")?;
        }
        let map = guiding::fluid_surface_map(
            &window,
            params.particle_mass(),
            params.support_radius,
            d,
            o.footage.cols,
            o.footage.rows,
            dx,
            true,
        );
        let filled: Vec<f32> = {
            let mean = map.mean();
            map.data
                .iter()
                .map(|z| if z.is_finite() { *z } else { mean })
                .collect()
        };
        let smooth = sfs::metrics::blur_grid(&filled, o.footage.cols, o.footage.rows, sigma_px);
        let mut h = HeightField {
            cols: o.footage.cols,
            rows: o.footage.rows,
            dx,
            data: smooth,
        };
        let m = h.mean();
        h.data.iter_mut().for_each(|z| *z += o.footage.depth - m);
        frames.push(sfs::render_lambertian(&h, &light, albedo));
        heights.push(h);
        if f % 10 == 9 {
            progress(&format!(
                "sloshing tank: frame {}/{}",
                f + 1,
                o.footage.frames
            ));
        }
    }
    Ok(GroundTruth {
        encoded: false,
        camera: None,
        name: name.into(),
        description: format!(
            "WCSPH sloshing tank (sph-core, spacing {d} m, {} particles), shaken at its first \
             x/y modes ({:.2}/{:.2} Hz, peak {} m/s²) for {} s before recording; central \
             {}×{:.3} m window, surface = colour-field iso-surface smoothed by σ = 1 spacing, \
             mean held at {} m; {}×{} px, {} frames; light slant 45° tilt 0°, albedo 0.8",
            sim.fluid.len(),
            wx / std::f32::consts::TAU,
            wy / std::f32::consts::TAU,
            o.shake,
            o.spin_up,
            o.footage.width,
            frame_h,
            o.footage.depth,
            o.footage.cols,
            o.footage.rows,
            o.footage.frames
        ),
        width: o.footage.width,
        depth: o.footage.depth,
        fps: o.footage.fps,
        light,
        albedo,
        heights,
        frames,
    })
}
