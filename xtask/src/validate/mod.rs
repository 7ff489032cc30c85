//! `cargo xtask validate [--quick] [--out DIR]`: the method's evidence (paper §7.2–7.3) from
//! synthetic ground truth, as one report.
//!
//! 1. Ground truth ([`scenes`]): an analytic wave scene (travelling sines + a drifting mound),
//!    optionally degraded (illumination ramp, specks, noise), and a WCSPH sloshing tank, each
//!    rendered as a top-view Lambertian video under a known light.
//! 2. Each video goes through the full `reconstruct` pipeline
//!    ([`fluidrec::pipeline::reconstruct_frames`]), which sees the frames only (and the light
//!    when a run says "light given"); the SfS heights and the fluid's surface map it writes are
//!    compared per frame with the truth ([`metrics`]): the paper's Table 1.
//! 3. The same video with the single-layer baseline (Nie et al. 2019) at ΔH = 0 and
//!    ΔH = −0.015: surface error, holes, detail kept, run time (Figs. 9–10).
//! 4. The ball drop of Fig. 11 on the guiding crate directly ([`balldrop`]).
//!
//! Output in `DIR` (default `<target>/validation`): `report.md`, CSV files, PNG plots, and the
//! pipeline's result folders under `runs/`. `--quick` runs the analytic scene small and fails
//! (exit code 1) when a documented bound is missed; the figures are printed either way.

mod balldrop;
mod metrics;
mod plots;
mod recon;
mod scale;
mod scenes;
mod sea;
mod sweep;

use anyhow::{Context, Result, bail};
use fluidrec::pipeline::Method;
use guiding::GuidingParams;
use metrics::{FrameMetrics, mean_max};
use plots::{Panel, Series};
use recon::{Recon, RunOptions, RunSpec};
use scenes::{Degradation, GroundTruth};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Bound of `--quick` on the analytic scene: mean SfS error over the wave σ.
pub const SFS_BOUND: f32 = 0.3;
/// Bound of `--quick` on the analytic scene: mean fluid-surface shape error over the wave σ.
pub const SURFACE_BOUND: f32 = 0.45;

/// Bound of `--quick` (issue 16): tracking correlation of the multilayer run over all frames.
pub const TRACK_CORR_BOUND: f32 = 0.95;
/// Bound of `--quick`: tracking amplitude ratio (min, max) over all frames.
pub const TRACK_AMP_BOUND: (f32, f32) = (0.85, 1.15);
/// Bound of `--quick`: tracking error over the targets' std over all frames.
pub const TRACK_ERR_BOUND: f32 = 0.35;
/// Bound of `--quick`: the warm-up frames' surface error over the later frames'.
pub const WARMUP_BOUND: f32 = 1.3;

/// The paper's Table 1: (frame number, depth error).
const PAPER_TABLE1: [(usize, f32); 18] = [
    (1, 0.0052),
    (11, 0.0026),
    (21, 0.0026),
    (31, 0.0067),
    (41, 0.0074),
    (51, 0.0022),
    (61, 0.0032),
    (71, 0.003),
    (81, 0.0023),
    (91, 0.0039),
    (101, 0.0027),
    (111, 0.0083),
    (121, 0.0036),
    (141, 0.0018),
    (151, 0.002),
    (161, 0.0035),
    (171, 0.0023),
    (181, 0.021),
];

/// Options of `cargo xtask validate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Small frames, few frames, the analytic scene only; exit non-zero when a bound fails.
    #[arg(long)]
    pub quick: bool,
    /// Output folder (default: `<target dir>/validation`).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Worker threads of the pipeline (default: all cores).
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Skip the sloshing-tank scene (full mode).
    #[arg(long)]
    pub no_sph_scene: bool,
    /// Skip the ball drop.
    #[arg(long)]
    pub no_ball_drop: bool,
    /// Pressure solver of the guided runs: dfsph (default, the pipeline's) or wcsph (the
    /// paper's).
    #[arg(long, value_enum, default_value = "dfsph")]
    pub solver: fluidrec::pipeline::Solver,
    /// Time constant (s) of the far-field flow the absorbing layer relaxes to (default: the
    /// pipeline's).
    #[arg(long, value_name = "S")]
    pub far_field_time: Option<f32>,
    /// Step of the multilayer target copies: `h` (the support radius, eq. 4, default) or `d`
    /// (the spacing).
    #[arg(long, value_name = "h|d", default_value = "h", value_parser = ["h", "d"])]
    pub layer_step: String,
    /// The guided fluid's box whatever the model (`ReconstructConfig::fluid_box`): `model`
    /// (default), `open` (generation and extinction) or `closed`.
    #[arg(long, value_name = "BOX", default_value = "model", value_parser = ["model", "open", "closed"])]
    pub fluid_box: String,
    /// How the targets move within a frame (`ReconstructConfig::target_motion`):
    /// `interpolated` (the pipeline's default) or `held` (the paper's).
    #[arg(long, value_name = "MOTION", default_value = "interpolated", value_parser = ["interpolated", "held"])]
    pub target_motion: String,
    /// The viscosity factor α of μ = ρ₀ α c d / 10 (default: the pipeline's).
    #[arg(long, value_name = "ALPHA")]
    pub viscosity_factor: Option<f32>,
    /// The paper's fixed schedule: N guiding iterations per video frame (20 is the paper's,
    /// 0.002 s at 25 fps; default: the pipeline's adaptive steps).
    #[arg(long, value_name = "N")]
    pub iterations_per_frame: Option<usize>,
    /// Longest guided SPH step (s) of the adaptive schedule (default: the pipeline's).
    #[arg(long, value_name = "S")]
    pub max_step: Option<f32>,
    /// The targets' horizontal velocity: `flow` (the optical flow, the paper's),
    /// `mass-conserving` (the linear-wave potential flow of the height change) or `auto` (the
    /// pipeline's default: the second when the first frames move as linear waves over still
    /// water).
    #[arg(long, value_name = "SOURCE", default_value = "auto", value_parser = ["flow", "mass-conserving", "auto"])]
    pub velocity: String,
    /// Remove the static part of the time-mean SfS heights' plane (off in the pipeline by
    /// default).
    #[arg(long)]
    pub remove_static_tilt: bool,
    /// Oblique scene: keep the heights where the rectified frames show them (the pipeline's
    /// `--no-parallax`).
    #[arg(long)]
    pub no_parallax: bool,
    /// Give the pipeline the albedo the frames were rendered with on camera-like and glossy
    /// scenes too (their body's radiance), as a user who knows it would.
    #[arg(long)]
    pub give_albedo: bool,
    /// The pipeline's `--specular` (auto, its default; on; off).
    #[arg(long, value_enum, default_value = "auto")]
    pub specular: fluidrec::pipeline::Specular,
    /// Leave out the Nie 2019 baseline runs of the full mode (a quicker look at the multilayer
    /// model alone).
    #[arg(long)]
    pub no_baselines: bool,
    /// Run only these sections (comma separated: analytic, camera, glossy, oblique, sweep,
    /// degraded, sea, sloshing, balldrop).
    #[arg(long, value_delimiter = ',', value_name = "SECTION")]
    pub only: Vec<String>,
}

impl Args {
    fn run_options(&self) -> RunOptions {
        RunOptions {
            threads: self.threads,
            solver: self.solver,
            far_field_time: self.far_field_time,
            viscosity_factor: self.viscosity_factor,
            iterations_per_frame: self.iterations_per_frame,
            max_step: self.max_step,
            remove_static_tilt: self.remove_static_tilt,
            parallax: !self.no_parallax,
            specular: self.specular,
            give_albedo: self.give_albedo,
            velocity: match self.velocity.as_str() {
                "mass-conserving" => guiding::VelocitySource::MassConserving,
                "auto" => guiding::VelocitySource::Auto,
                _ => guiding::VelocitySource::Flow,
            },
            layer_step: if self.layer_step == "d" {
                guiding::LayerStep::Spacing
            } else {
                guiding::LayerStep::SupportRadius
            },
            fluid_box: match self.fluid_box.as_str() {
                "open" => guiding::FluidBox::Open,
                "closed" => guiding::FluidBox::Closed,
                _ => guiding::FluidBox::Model,
            },
            target_motion: if self.target_motion == "held" {
                guiding::TargetMotion::Held
            } else {
                guiding::TargetMotion::Interpolated
            },
        }
    }

    fn wants(&self, section: &str) -> bool {
        self.only.is_empty() || self.only.iter().any(|s| s == section)
    }
}

/// Sizes of one mode.
#[derive(Debug, Clone, Copy)]
struct Sizes {
    cols: usize,
    rows: usize,
    frames: usize,
    sph_frames: usize,
    sea_frames: usize,
    ball_frames: usize,
}

impl Sizes {
    fn for_mode(quick: bool) -> Self {
        if quick {
            Self {
                cols: 88,
                rows: 72,
                frames: 16,
                sph_frames: 0,
                sea_frames: 0,
                ball_frames: 25,
            }
        } else {
            Self {
                cols: 176,
                rows: 144,
                frames: 60,
                sph_frames: 50,
                sea_frames: 30,
                ball_frames: 125,
            }
        }
    }

    /// The analytic scene's frames: [`WIDTH`] wide over [`DEPTH`], `frames` at 25 fps.
    fn footage(&self) -> scenes::Footage {
        scenes::Footage {
            width: WIDTH,
            depth: DEPTH,
            cols: self.cols,
            rows: self.rows,
            frames: self.frames,
            fps: 25.0,
        }
    }
}

/// Domain width of the analytic scene (m).
const WIDTH: f32 = 0.64;
/// Still depth (m).
const DEPTH: f32 = 0.1;
/// Particle spacing of the reconstructions (m).
const SPACING: f32 = 0.02;
/// ΔH of the second baseline run (the paper's Fig. 10(b)).
const NIE_LOW: f32 = -0.015;

/// Frames at the start of a guided run left out of the steady-state figures (0.2 s at
/// 25 fps): the fluid starts in the first frame's shape (the multilayer model) or settled flat
/// (the baseline, pulled into shape over these frames); kept out so that the steady-state
/// figures compare like with like, and reported on their own as the warm-up ratio.
pub const WARMUP: usize = 5;

fn spec(label: &str, stem: &str, method: Method, light_known: bool, illumination: bool) -> RunSpec {
    RunSpec {
        label: label.into(),
        stem: stem.into(),
        method,
        light_known,
        sun_elevation_known: false,
        light_given: None,
        spacing: Some(SPACING),
        illumination,
        fluid_box: None,
    }
}

/// The runs of the glossy scenes (issue 36): the sun given; in the full mode also all
/// defaults (the light estimated) and the sun's elevation alone.
fn glossy_specs(quick: bool) -> Vec<RunSpec> {
    let mut v = specs(!quick, Baselines::None, false);
    if !quick {
        v.push(RunSpec {
            label: "multilayer, sun elevation given".into(),
            stem: "multilayer_elevation".into(),
            sun_elevation_known: true,
            ..spec("", "", Method::Multilayer, false, true)
        });
    }
    v
}

/// The one run of the twin scenes (glossy against matte, oblique against top): the
/// multilayer model, light given, no illumination correction.
fn multilayer_known_light() -> RunSpec {
    spec("multilayer", "multilayer", Method::Multilayer, true, false)
}

/// Which baselines a scene runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Baselines {
    /// None.
    None,
    /// Nie 2019 at ΔH = 0 and the paper's Fig. 10 value −0.015 (`--quick`).
    Two,
    /// Nie 2019 at ΔH ∈ {0, −0.5 d, −0.75 d (= −0.015, the paper's), −d, −1.5 d} (issue 16: the
    /// multilayer model at defaults against the best of them).
    Sweep,
}

/// The runs of a scene: the multilayer model with the scene's known conditions (light given,
/// evenly lit so no illumination correction), the same with every pipeline default (light
/// estimated, illumination correction on), and the baselines under the known conditions.
/// `illumination`: the scene has an illumination ramp, so correct it.
fn specs(all_defaults: bool, baselines: Baselines, illumination: bool) -> Vec<RunSpec> {
    let mut v = vec![spec(
        "multilayer",
        "multilayer",
        Method::Multilayer,
        true,
        illumination,
    )];
    if all_defaults {
        v.push(spec(
            "multilayer, all pipeline defaults",
            "multilayer_defaults",
            Method::Multilayer,
            false,
            true,
        ));
    }
    let offsets: &[(f32, &str)] = match baselines {
        Baselines::None => &[],
        Baselines::Two => &[(0.0, "nie0"), (NIE_LOW, "nie_low")],
        Baselines::Sweep => &[
            (0.0, "nie0"),
            (-0.5 * SPACING, "nie_half"),
            (NIE_LOW, "nie_low"),
            (-SPACING, "nie_one"),
            (-1.5 * SPACING, "nie_one_half"),
        ],
    };
    for &(delta_h, stem) in offsets {
        v.push(spec(
            &format!("Nie 2019 ΔH={delta_h}"),
            stem,
            Method::Nie2019 { delta_h },
            true,
            illumination,
        ));
    }
    v
}

/// The degraded scene's defects: a ±35 % illumination ramp, 1 % white specks, noise 0.02.
const DEGRADATION: Degradation = Degradation {
    ramp: 0.35,
    specks: 0.01,
    noise: 0.02,
    seed: 7,
};

/// Run the validation.
pub fn run(args: &Args, default_out: &Path) -> Result<()> {
    let started = Instant::now();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out.to_path_buf());
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let runs_dir = out.join("runs");
    let sizes = Sizes::for_mode(args.quick);
    let mut log = |s: &str| eprintln!("[{:>6.1} s] {s}", started.elapsed().as_secs_f64());
    let mut report = String::new();
    let mut gates: Vec<Gate> = Vec::new();
    let mode = if args.quick { "--quick" } else { "full" };
    writeln!(
        report,
        "# fluidrec validation against synthetic ground truth\n\n\
         Generated by `cargo xtask validate{}` ({mode} mode). Every number below is measured \
         by that command; the paper's figures are quoted beside ours.\n",
        if args.quick { " --quick" } else { "" }
    )?;

    // `--no-baselines` (full mode only: `--quick`'s gates compare against them).
    let sweep = if args.quick {
        Baselines::Two
    } else if args.no_baselines {
        Baselines::None
    } else {
        Baselines::Sweep
    };
    // 1. The analytic scene.
    let analytic = scenes::analytic("analytic", &sizes.footage(), &Degradation::default());
    if args.wants("analytic") {
        let runs = run_scene(
            &analytic,
            &specs(!args.quick, sweep, false),
            &runs_dir,
            args.run_options(),
            &mut log,
        )?;
        scene_section(&mut report, &analytic, &runs, &out)?;
        gates.extend(analytic_gates(&runs));
        if !args.quick
            && args.wants("sweep")
            && let Some(base) = find(&runs, "multilayer")
        {
            sweep_section(&mut report, &analytic, &base.dir, &out, &mut log)?;
        }
    }

    // 1b. The same heights as a camera records them (issue 15): sRGB 8-bit, ambient, a
    // non-Lambertian diffuse term, a sheen and noise, read back from PNG files. `--quick`
    // runs the multilayer model with the light given; the full mode adds every default.
    if args.wants("camera") {
        let camera = scenes::camera_like(&analytic, "camera");
        let runs = run_scene(
            &camera,
            &specs(!args.quick, Baselines::None, false),
            &runs_dir,
            args.run_options(),
            &mut log,
        )?;
        scene_section(&mut report, &camera, &runs, &out)?;
        gates.extend(camera_gates(&runs));
    }

    // 1b'. The same heights as glossy water reflecting the sun (issue 36), next to its matte
    // twin; `--quick` runs roughness 0.45, the full mode adds 0.2 and 0.7. Light given.
    if args.wants("glossy") {
        // The full mode adds each scene's all-defaults run (the light estimated from glossy
        // frames, issue 36) and a run with only the sun's elevation given.
        let one = glossy_specs(args.quick);
        let roughnesses: &[f32] = if args.quick {
            &[0.45]
        } else {
            &[0.2, 0.45, 0.7]
        };
        let matte = scenes::glossy_like(&analytic, "matte", None);
        let matte_runs = run_scene(&matte, &one, &runs_dir, args.run_options(), &mut log)?;
        scene_section(&mut report, &matte, &matte_runs, &out)?;
        for &r in roughnesses {
            let name = format!("glossy{}", (r * 100.0).round());
            let glossy = scenes::glossy_like(&analytic, &name, Some(r));
            let runs = run_scene(&glossy, &one, &runs_dir, args.run_options(), &mut log)?;
            scene_section(&mut report, &glossy, &runs, &out)?;
            if (r - 0.45).abs() < 1e-6 {
                gates.extend(glossy_gates(&matte_runs, &runs));
            }
        }
    }

    // 1c. The same waves filmed 45° from vertical through a perspective camera (issue 32),
    // rectified by the camera's pose, against the top view of the same waves on the same grid.
    if args.wants("oblique") {
        let (oblique, top) = scenes::oblique("oblique", &sizes.footage())?;
        let one = [multilayer_known_light()];
        let top_runs = run_scene(&top, &one, &runs_dir, args.run_options(), &mut log)?;
        let oblique_runs = run_scene(&oblique, &one, &runs_dir, args.run_options(), &mut log)?;
        scene_section(&mut report, &top, &top_runs, &out)?;
        scene_section(&mut report, &oblique, &oblique_runs, &out)?;
        gates.extend(oblique_gates(&top_runs, &oblique_runs));
    }

    if !args.quick && args.wants("degraded") {
        let degraded = scenes::analytic("degraded", &sizes.footage(), &DEGRADATION);
        let runs = run_scene(
            &degraded,
            &specs(true, sweep, true),
            &runs_dir,
            args.run_options(),
            &mut log,
        )?;
        scene_section(&mut report, &degraded, &runs, &out)?;
        // The same degradation on the camera-like render (issue 15: the degraded scene
        // re-rendered camera-like), the light given and every default.
        let camera = scenes::camera_like_with(&degraded, "camera_degraded", Some(&DEGRADATION));
        let runs = run_scene(
            &camera,
            &specs(true, Baselines::None, true),
            &runs_dir,
            args.run_options(),
            &mut log,
        )?;
        scene_section(&mut report, &camera, &runs, &out)?;
    }

    if !args.quick && args.wants("sea") {
        sea_section(
            &mut report,
            &sizes,
            &runs_dir,
            &out,
            args.run_options(),
            sweep,
            &mut log,
        )?;
    }

    if !args.quick && !args.no_sph_scene && args.wants("sloshing") {
        let slosh = scenes::sloshing_tank(
            "sloshing",
            &scenes::SloshOptions {
                footage: scenes::Footage {
                    width: 0.48,
                    frames: sizes.sph_frames,
                    ..sizes.footage()
                },
                spacing: 0.0125,
                spin_up: 1.2,
                shake: 0.6,
            },
            &mut log,
        )?;
        let runs = run_scene(
            &slosh,
            &specs(false, sweep, false),
            &runs_dir,
            args.run_options(),
            &mut log,
        )?;
        scene_section(&mut report, &slosh, &runs, &out)?;
    }

    if !args.quick && !args.no_ball_drop && args.wants("balldrop") {
        log("ball drop");
        ball_drop_section(
            &mut report,
            &out,
            sizes.ball_frames,
            args.run_options(),
            &mut log,
        )?;
    }

    // Gates.
    let mut gate_md = String::from(
        "## Bounds (`--quick` fails when one is missed)\n\n| bound | measured | limit | result |\n|---|---|---|---|\n",
    );
    for g in &gates {
        writeln!(
            gate_md,
            "| {} | {} | {} | {} |",
            g.what,
            g.measured,
            g.limit,
            match (g.pass, g.gating) {
                (true, _) => "pass",
                (false, true) => "**FAIL**",
                (false, false) => "over (not gated)",
            }
        )?;
    }
    let total = started.elapsed().as_secs_f64();
    writeln!(
        gate_md,
        "\nWall time of the whole command: {total:.0} s (threads: {}).\n",
        args.threads.map_or_else(
            || format!("all {}", rayon::current_num_threads()),
            |n| n.to_string()
        )
    )?;
    let report = report.replacen("\n\n", &format!("\n\n{gate_md}"), 1);
    let path = out.join("report.md");
    std::fs::write(&path, &report).with_context(|| format!("cannot write {}", path.display()))?;
    println!("{gate_md}");
    println!("report: {}", path.display());
    let failed: Vec<&Gate> = gates.iter().filter(|g| g.gating && !g.pass).collect();
    if args.quick && !failed.is_empty() {
        bail!(
            "{} validation bound(s) failed: {}",
            failed.len(),
            failed
                .iter()
                .map(|g| g.what.as_str())
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
    Ok(())
}

/// The random sea (issue 15), rendered linearly and camera-like: their scene sections, then
/// how much of each run's SfS error lies on the components near perpendicular to the light's
/// azimuth (which one light barely observes).
fn sea_section(
    report: &mut String,
    sizes: &Sizes,
    runs_dir: &Path,
    out: &Path,
    opts: RunOptions,
    baselines: Baselines,
    log: &mut dyn FnMut(&str),
) -> Result<()> {
    let (linear, sea) = sea::random_sea(
        "sea",
        &sea::SeaOptions::validation(sizes.cols, sizes.rows, sizes.sea_frames),
    );
    let camera = scenes::camera_like(&linear, "sea_camera");
    // The sea as glossy water at roughness 0.45 and its matte twin (issue 36).
    let one = glossy_specs(false);
    for gt in [
        scenes::glossy_like(&linear, "sea_matte", None),
        scenes::glossy_like(&linear, "sea_glossy45", Some(0.45)),
    ] {
        let runs = run_scene(&gt, &one, runs_dir, opts, log)?;
        scene_section(report, &gt, &runs, out)?;
    }
    for gt in [&linear, &camera] {
        // With the baselines, the multilayer model in the closed box too: what the open box
        // costs it (issue 33).
        let mut sea_specs = specs(true, baselines, false);
        if baselines != Baselines::None {
            sea_specs.insert(
                2,
                RunSpec {
                    label: "multilayer, closed box".into(),
                    stem: "multilayer_closed".into(),
                    fluid_box: Some(guiding::FluidBox::Closed),
                    ..multilayer_known_light()
                },
            );
        }
        let runs = run_scene(gt, &sea_specs, runs_dir, opts, log)?;
        scene_section(report, gt, &runs, out)?;
        // Issue 33: which wavelengths each model's fluid loses or adds.
        let by_scale = scale::error_by_scale(gt, &runs.iter().collect::<Vec<_>>())?;
        let by_scale = scale::table(&by_scale);
        log(&format!("{}: error by scale\n{by_scale}", gt.name));
        writeln!(
            report,
            "Error by scale of `{}` (issue 33): each field's RMS in bands of wavelength λ in \
             particle spacings d (2D DCT of the interior, a border of 2 d left out; the bands' \
             squares add up to the level-removed total), over the frame's wave σ, mean over \
             frames. The floor is what a surface of spacing d cannot carry.\n\n{by_scale}",
            gt.name
        )?;
        // The baselines share the multilayer runs' SfS heights, so their split is the same.
        let runs: Vec<&Recon> = runs
            .iter()
            .filter(|r| !matches!(r.spec.method, Method::Nie2019 { .. }))
            .collect();
        writeln!(
            report,
            "SfS error of `{}` split over the sea's Fourier components (orthogonal projection; \
             mean over frames, over the frame's wave σ):\n\n| run | SfS e/σ | on components \
             within ±30° of perpendicular to the light's azimuth | on the other components | \
             without the perpendicular part | truth's share within ±30° |\n|---|---|---|---|---|---|",
            gt.name
        )?;
        let mut band_lines = Vec::new();
        for r in &runs {
            // ±30°, then narrower sectors: within ±5° a component's shading is under 9 % of
            // its full contrast, so its error is its whole amplitude whatever the solver does.
            let half_widths = [30.0, 5.0, 10.0, 20.0];
            let splits = sea::error_splits(gt, &sea, &r.dir, &half_widths)?;
            let s = &splits[0];
            let mut bands = Vec::new();
            for (hw, b) in half_widths[1..].iter().zip(&splits[1..]) {
                bands.push(format!(
                    "±{hw:.0}°: error {:.3}, truth {:.3}",
                    b.perpendicular, b.truth_perpendicular
                ));
            }
            let bands = bands.join("; ");
            log(&format!(
                "{} / {}: near-perpendicular sectors {bands}",
                gt.name, r.spec.label
            ));
            band_lines.push(format!("- {}: {bands}", r.spec.label));
            let without = (s.total * s.total - s.perpendicular * s.perpendicular)
                .max(0.0)
                .sqrt();
            log(&format!(
                "{} / {}: SfS e/σ {:.3}, of which {:.3} on the near-perpendicular components \
                 ({:.0} % of the error variance), {:.3} on the others",
                gt.name,
                r.spec.label,
                s.total,
                s.perpendicular,
                100.0 * (s.perpendicular / s.total).powi(2),
                s.other
            ));
            writeln!(
                report,
                "| {} | {:.3} | {:.3} ({:.0} % of the error variance) | {:.3} | {:.3} | {:.3} |",
                r.spec.label,
                s.total,
                s.perpendicular,
                100.0 * (s.perpendicular / s.total).powi(2),
                s.other,
                without,
                s.truth_perpendicular
            )?;
        }
        writeln!(
            report,
            "\nThe same error and the truth on narrower sectors about the perpendicular (over σ):\n\n{}\n",
            band_lines.join("\n")
        )?;
    }
    Ok(())
}

fn run_scene(
    gt: &GroundTruth,
    specs: &[RunSpec],
    runs_dir: &Path,
    opts: RunOptions,
    log: &mut dyn FnMut(&str),
) -> Result<Vec<Recon>> {
    log(&format!(
        "{}: {} frames {}×{}, wave σ {:.4} m",
        gt.name,
        gt.frames.len(),
        gt.size().0,
        gt.size().1,
        gt.wave_std()
    ));
    let first = runs_dir.join(format!("{}_input_0000.png", gt.name));
    std::fs::create_dir_all(runs_dir)?;
    sfs::frame::save_png(&gt.frames[0], &first)?;
    let mut run = |spec: &RunSpec| -> Result<Recon> {
        let r = recon::reconstruct(gt, spec, runs_dir, opts, log)?;
        let s = Summary::of(&r.frames);
        log(&format!(
            "{} / {}: SfS e/σ {:.3}, surface shape e/σ {:.3} (raw {:.3}), holes {:.1}/frame, \
             detail gain {:.2}, {:.1} s",
            gt.name,
            spec.label,
            s.sfs_rel,
            s.surf_shape_rel,
            s.surf_raw_rel,
            s.holes_mean,
            s.detail_gain,
            r.wall
        ));
        Ok(r)
    };
    let mut out = Vec::new();
    for spec in specs {
        let r = run(spec)?;
        // An estimated light whose tilt sign the run flagged as ambiguous and got wrong: the
        // run again with the flag's other candidate, as a user who reads the warning would.
        let other = r.manifest.light.as_ref().filter(|l| {
            let off = (l.tilt_deg - gt.light.tilt_deg).rem_euclid(360.0);
            spec.light_given.is_none() && l.ambiguous && off.min(360.0 - off) > 90.0
        });
        let retry = other
            .and_then(|l| l.alternative)
            .map(|alternative| RunSpec {
                label: format!("{}, the flag's other candidate", spec.label),
                stem: format!("{}_other", spec.stem),
                light_given: Some(sfs::Light::from_direction(alternative)),
                ..spec.clone()
            });
        out.push(r);
        if let Some(retry) = retry {
            out.push(run(&retry)?);
        }
    }
    Ok(out)
}

/// Means and maxima over the frames of one run.
#[derive(Debug, Clone, Copy, Default)]
struct Summary {
    sfs_raw: (f32, f32),
    sfs_rel: f32,
    surf_raw: (f32, f32),
    surf_shape: (f32, f32),
    surf_raw_rel: f32,
    surf_shape_rel: f32,
    offset: f32,
    nan_mean: f32,
    holes_mean: f32,
    holes_total: usize,
    /// Mean interior-void fraction.
    voids: f32,
    detail_gain: f32,
    hp_energy: f32,
    particles: f32,
    simulate: f64,
    steps: f32,
    /// Means of the tracking fidelity over the frames that have it.
    track_corr: f32,
    track_amp: f32,
    track_err: f32,
}

impl Summary {
    fn of(f: &[FrameMetrics]) -> Self {
        let rel = |v: fn(&FrameMetrics) -> f32| mean_max(f.iter().map(|m| v(m) / m.wave_std)).0;
        let n = f.len().max(1) as f32;
        Self {
            sfs_raw: mean_max(f.iter().map(|m| m.sfs_raw)),
            sfs_rel: rel(|m| m.sfs_raw),
            surf_raw: mean_max(f.iter().map(|m| m.surf_raw)),
            surf_shape: mean_max(f.iter().map(|m| m.surf_shape)),
            surf_raw_rel: rel(|m| m.surf_raw),
            surf_shape_rel: rel(|m| m.surf_shape),
            offset: mean_max(f.iter().map(|m| m.surf_offset)).0,
            nan_mean: f.iter().map(|m| m.surf_nan as f32).sum::<f32>() / n,
            holes_mean: f.iter().map(|m| m.holes as f32).sum::<f32>() / n,
            holes_total: f.iter().map(|m| m.holes).sum(),
            voids: finite_mean(f.iter().map(|m| m.interior_voids)),
            detail_gain: mean_max(f.iter().map(|m| m.detail_gain)).0,
            hp_energy: mean_max(f.iter().map(|m| m.hp_energy)).0,
            particles: f.iter().map(|m| m.particles as f32).sum::<f32>() / n,
            simulate: f.iter().map(|m| m.simulate_seconds).sum(),
            steps: f.iter().map(|m| m.steps as f32).sum::<f32>() / n,
            track_corr: finite_mean(f.iter().map(|m| m.tracking_correlation)),
            track_amp: finite_mean(f.iter().map(|m| m.tracking_amplitude_ratio)),
            track_err: finite_mean(f.iter().map(|m| m.tracking_error)),
        }
    }
}

/// Mean of the finite values (NaN if none).
fn finite_mean(v: impl Iterator<Item = f32>) -> f32 {
    let (s, n) = v
        .filter(|x| x.is_finite())
        .fold((0.0f64, 0usize), |(s, n), x| (s + x as f64, n + 1));
    if n == 0 {
        f32::NAN
    } else {
        (s / n as f64) as f32
    }
}

/// The warm-up's level-removed surface error over the later frames':
/// mean e/σ of frames 0..WARMUP over the mean of the frames after them.
fn warmup_ratio(r: &Recon) -> f32 {
    let rel = |f: &[FrameMetrics]| finite_mean(f.iter().map(|m| m.surf_shape / m.wave_std));
    let k = WARMUP.min(r.frames.len());
    rel(&r.frames[..k]) / rel(&r.frames[k..])
}

/// One checked bound.
#[derive(Debug, Clone)]
struct Gate {
    what: String,
    measured: String,
    limit: String,
    pass: bool,
    /// False for figures printed beside the bounds without failing the run.
    gating: bool,
}

fn find<'a>(runs: &'a [Recon], stem: &str) -> Option<&'a Recon> {
    runs.iter().find(|r| r.spec.stem == stem)
}

fn steady(r: &Recon) -> &[FrameMetrics] {
    &r.frames[WARMUP.min(r.frames.len().saturating_sub(1))..]
}

fn analytic_gates(runs: &[Recon]) -> Vec<Gate> {
    let mut g = Vec::new();
    let Some(ours) = find(runs, "multilayer") else {
        return g;
    };
    let all = Summary::of(&ours.frames);
    let st = Summary::of(steady(ours));
    g.push(Gate {
        what: "analytic, multilayer (light given): SfS e / σ, mean over all frames".into(),
        measured: format!("{:.3}", all.sfs_rel),
        limit: format!("≤ {SFS_BOUND}"),
        pass: all.sfs_rel <= SFS_BOUND,
        gating: true,
    });
    g.push(Gate {
        what: format!(
            "analytic, multilayer: fluid surface e / σ, level removed, mean over frames > {WARMUP}"
        ),
        measured: format!("{:.3}", st.surf_shape_rel),
        limit: format!("≤ {SURFACE_BOUND}"),
        pass: st.surf_shape_rel <= SURFACE_BOUND,
        gating: true,
    });
    g.push(Gate {
        what: "analytic, multilayer: the same over all frames, warm-up included".into(),
        measured: format!(
            "{:.3} (raw, level kept: {:.3})",
            all.surf_shape_rel, all.surf_raw_rel
        ),
        limit: format!("≤ {SURFACE_BOUND}"),
        pass: all.surf_shape_rel <= SURFACE_BOUND,
        gating: true,
    });
    let tracking = |s: &Summary| {
        (
            format!(
                "{}; {}; {}",
                f3(s.track_corr),
                f3(s.track_amp),
                f3(s.track_err)
            ),
            s.track_corr >= TRACK_CORR_BOUND
                && (TRACK_AMP_BOUND.0..=TRACK_AMP_BOUND.1).contains(&s.track_amp)
                && s.track_err <= TRACK_ERR_BOUND,
        )
    };
    let limit = format!(
        "≥ {TRACK_CORR_BOUND}; {}–{}; ≤ {TRACK_ERR_BOUND}",
        TRACK_AMP_BOUND.0, TRACK_AMP_BOUND.1
    );
    let (measured, pass) = tracking(&all);
    g.push(Gate {
        what: "analytic, multilayer: tracking over all frames (correlation; amplitude ratio; error / std of targets)".into(),
        measured,
        limit: limit.clone(),
        pass,
        gating: true,
    });
    let (measured, pass) = tracking(&st);
    g.push(Gate {
        what: format!("(not gated) the same after the warm-up (frames > {WARMUP})"),
        measured,
        limit,
        pass,
        gating: false,
    });
    let wr = warmup_ratio(ours);
    g.push(Gate {
        what: format!(
            "analytic, multilayer: warm-up, surface e/σ of frames 1–{WARMUP} over the later frames'"
        ),
        measured: f3(wr),
        limit: format!("≤ {WARMUP_BOUND}"),
        pass: wr <= WARMUP_BOUND,
        gating: true,
    });
    // The paper's claim on the small scene: the multilayer model at its defaults is no worse
    // (shape, level removed, from the first frame on) than the baseline at either ΔH, the
    // tuned one included; after the warm-up it is reported beside, not gated.
    for stem in ["nie0", "nie_low"] {
        if let Some(b) = find(runs, stem) {
            let (ba, bs) = (Summary::of(&b.frames), Summary::of(steady(b)));
            g.push(Gate {
                what: format!(
                    "analytic: surface e / σ over all frames, multilayer vs {}",
                    b.spec.label
                ),
                measured: format!("{:.3} vs {:.3}", all.surf_shape_rel, ba.surf_shape_rel),
                limit: "no worse".into(),
                pass: all.surf_shape_rel <= ba.surf_shape_rel,
                gating: true,
            });
            g.push(Gate {
                what: format!(
                    "(not gated) the same after the warm-up, multilayer vs {}",
                    b.spec.label
                ),
                measured: format!("{:.3} vs {:.3}", st.surf_shape_rel, bs.surf_shape_rel),
                limit: "no worse".into(),
                pass: st.surf_shape_rel <= bs.surf_shape_rel,
                gating: false,
            });
        }
    }
    for stem in ["nie0", "nie_low"] {
        if let Some(b) = find(runs, stem) {
            // The bound is against the baseline's default ΔH = 0; ΔH = −0.015 is reported.
            let gating = stem == "nie0";
            let h = Summary::of(steady(b)).holes_total;
            g.push(Gate {
                what: format!(
                    "{}analytic: holes in frames > {WARMUP}, multilayer vs {}",
                    if gating { "" } else { "(not gated) " },
                    b.spec.label
                ),
                measured: format!("{} vs {h}", st.holes_total),
                limit: "strictly fewer".into(),
                pass: st.holes_total < h,
                gating,
            });
            let ha = Summary::of(&b.frames).holes_total;
            g.push(Gate {
                what: format!(
                    "(not gated) holes in all frames, multilayer vs {}",
                    b.spec.label
                ),
                measured: format!("{} vs {ha}", all.holes_total),
                limit: "strictly fewer".into(),
                pass: all.holes_total < ha,
                gating: false,
            });
        }
    }
    if let Some(d) = find(runs, "multilayer_defaults") {
        let s = Summary::of(&d.frames);
        let st = Summary::of(steady(d));
        g.push(Gate {
            what: "(not gated) analytic, all pipeline defaults (light estimated): SfS e / σ; surface e / σ after warm-up".into(),
            measured: format!("{:.3}; {:.3}", s.sfs_rel, st.surf_shape_rel),
            limit: format!("≤ {SFS_BOUND}; ≤ {SURFACE_BOUND}"),
            pass: s.sfs_rel <= SFS_BOUND && st.surf_shape_rel <= SURFACE_BOUND,
            gating: false,
        });
    }
    g
}

/// Bound of `--quick` on the camera-like analytic scene (light given): mean SfS error over
/// the wave σ (issue 15 asks ≤ 0.30 σ on its camera-like sea).
pub const CAMERA_SFS_BOUND: f32 = 0.3;

fn camera_gates(runs: &[Recon]) -> Vec<Gate> {
    let mut g = Vec::new();
    if let Some(ours) = find(runs, "multilayer") {
        let all = Summary::of(&ours.frames);
        g.push(Gate {
            what: "camera-like analytic (sRGB 8-bit PNG, ambient, Oren–Nayar, sheen, noise), \
                   multilayer, light given, albedo calibrated: SfS e / σ; surface e / σ over \
                   all frames"
                .into(),
            measured: format!("{:.3}; {:.3}", all.sfs_rel, all.surf_shape_rel),
            limit: format!("≤ {CAMERA_SFS_BOUND}; ≤ {SURFACE_BOUND}"),
            pass: all.sfs_rel <= CAMERA_SFS_BOUND && all.surf_shape_rel <= SURFACE_BOUND,
            gating: true,
        });
    }
    g
}

/// Bound of `--quick` on the glossy analytic scene (roughness 0.45, sun given): SfS e / σ (the
/// issue's bound; measured 0.285 at the quick size, 0.273 at the full one).
pub const GLOSSY_SFS_BOUND: f32 = 0.35;

/// The multilayer runs' summaries of a scene and its twin (the matte twin of a glossy scene,
/// the top view of an oblique one), and the gate's "reference → twin" figures of SfS; surface.
fn twin_summaries(reference: &[Recon], twin: &[Recon]) -> Option<(Summary, Summary, String)> {
    let (r, t) = (find(reference, "multilayer")?, find(twin, "multilayer")?);
    let (r, t) = (Summary::of(&r.frames), Summary::of(&t.frames));
    let measured = format!(
        "{:.3} → {:.3}; {:.3} → {:.3}",
        r.sfs_rel, t.sfs_rel, r.surf_shape_rel, t.surf_shape_rel
    );
    Some((r, t, measured))
}

fn glossy_gates(matte: &[Recon], glossy: &[Recon]) -> Vec<Gate> {
    let Some((_, g, measured)) = twin_summaries(matte, glossy) else {
        return Vec::new();
    };
    vec![Gate {
        what: "glossy analytic (GGX roughness 0.45, F₀ 0.02, sRGB 8-bit), multilayer, sun given, \
               --specular auto: SfS e / σ (matte twin → glossy); surface e / σ"
            .into(),
        measured,
        limit: format!("SfS ≤ {GLOSSY_SFS_BOUND}"),
        pass: g.sfs_rel <= GLOSSY_SFS_BOUND,
        gating: true,
    }]
}

/// Bound of the oblique scene (issue 32): SfS and fluid-surface error over σ no more than this
/// above the top-view run of the same waves.
pub const OBLIQUE_MARGIN: f32 = 0.05;

fn oblique_gates(top: &[Recon], oblique: &[Recon]) -> Vec<Gate> {
    let Some((t, o, measured)) = twin_summaries(top, oblique) else {
        return Vec::new();
    };
    vec![Gate {
        what: "oblique camera (45° from vertical, rectified by its pose) against the top view of \
               the same waves, multilayer, light given: SfS e / σ; surface e / σ (top view → \
               oblique)"
            .into(),
        measured,
        limit: format!("≤ top view + {OBLIQUE_MARGIN} each"),
        pass: o.sfs_rel <= t.sfs_rel + OBLIQUE_MARGIN
            && o.surf_shape_rel <= t.surf_shape_rel + OBLIQUE_MARGIN,
        gating: true,
    }]
}

fn f4(v: f32) -> String {
    if v.is_finite() {
        format!("{v:.4}")
    } else {
        "–".into()
    }
}

fn f3(v: f32) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        "–".into()
    }
}

fn scene_section(report: &mut String, gt: &GroundTruth, runs: &[Recon], out: &Path) -> Result<()> {
    let sigma = gt.wave_std();
    let (cols, rows) = gt.size();
    writeln!(report, "## Scene `{}`\n\n{}.\n", gt.name, gt.description)?;
    writeln!(
        report,
        "Wave σ (std of the true height over all frames) = {sigma:.4} m; reconstruction spacing \
         d = {} m; fluid-surface measures over the interior (a border of 2 d left out).\n",
        runs.first()
            .map_or(f32::NAN, |r| r.manifest.particles.spacing)
    )?;

    // Summary table (Figs. 9–10 as numbers).
    writeln!(
        report,
        "| run | light | SfS e mean / max (m) | SfS e/σ | surface e raw mean / max (m) | raw e/σ | \
         surface e, level removed, mean / max (m) | level-removed e/σ | level offset (m) | NaN px/frame | \
         holes/frame (of {}) | interior voids (%) | detail gain | HP energy ratio | fluid particles | guided sim (s) | pipeline wall (s) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        runs.first()
            .and_then(|r| r.frames.first())
            .map_or(0, |f| f.interior)
    )?;
    let mut csv = String::from(
        "scene,run,light,sfs_raw_mean,sfs_raw_max,sfs_rel,surf_raw_mean,surf_raw_max,surf_raw_rel,\
         surf_shape_mean,surf_shape_max,surf_shape_rel,offset,nan_per_frame,holes_per_frame,\
         holes_total,detail_gain,hp_energy,particles,simulate_s,wall_s,settle_s,delta_h,light_slant,light_tilt,interior_voids\n",
    );
    for r in runs {
        let s = Summary::of(&r.frames);
        let light = r.manifest.light.as_ref();
        let light_txt = format!(
            "{}{}",
            match light {
                Some(l) if l.estimated => format!(
                    "estimated (slant {:.1}°, tilt {:.1}°, albedo {:.2})",
                    l.slant_deg, l.tilt_deg, l.albedo
                ),
                Some(_) => "given".to_string(),
                None => "–".to_string(),
            },
            if r.spec.illumination {
                ", illumination correction on"
            } else {
                ", correction off"
            }
        );
        writeln!(
            report,
            "| {} | {} | {} / {} | {} | {} / {} | {} | {} / {} | {} | {} | {:.1} | {:.1} | {:.2} | {} | {} | {:.0} | {:.1} | {:.1} |",
            r.spec.label,
            light_txt,
            f4(s.sfs_raw.0),
            f4(s.sfs_raw.1),
            f3(s.sfs_rel),
            f4(s.surf_raw.0),
            f4(s.surf_raw.1),
            f3(s.surf_raw_rel),
            f4(s.surf_shape.0),
            f4(s.surf_shape.1),
            f3(s.surf_shape_rel),
            f4(s.offset),
            s.nan_mean,
            s.holes_mean,
            100.0 * s.voids,
            f3(s.detail_gain),
            f3(s.hp_energy),
            s.particles,
            s.simulate,
            r.wall
        )?;
        writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            gt.name,
            r.spec.stem,
            if r.spec.light_known {
                "given"
            } else if r.spec.light_given.is_some() {
                "the estimate's other candidate"
            } else if r.spec.sun_elevation_known {
                "elevation given"
            } else {
                "estimated"
            },
            s.sfs_raw.0,
            s.sfs_raw.1,
            s.sfs_rel,
            s.surf_raw.0,
            s.surf_raw.1,
            s.surf_raw_rel,
            s.surf_shape.0,
            s.surf_shape.1,
            s.surf_shape_rel,
            s.offset,
            s.nan_mean,
            s.holes_mean,
            s.holes_total,
            s.detail_gain,
            s.hp_energy,
            s.particles,
            s.simulate,
            r.wall,
            r.manifest
                .timings
                .get("settle")
                .copied()
                .unwrap_or(f64::NAN),
            r.manifest.particles.delta_h,
            light.map_or(f32::NAN, |l| l.slant_deg),
            light.map_or(f32::NAN, |l| l.tilt_deg),
            s.voids,
        )?;
        write_frames_csv(
            &out.join(format!("{}_{}.csv", gt.name, r.spec.stem)),
            &r.frames,
        )?;
    }
    std::fs::write(out.join(format!("{}_summary.csv", gt.name)), csv)?;
    claim_section(report, runs)?;
    writeln!(
        report,
        "\nAfter the warm-up (frames {}–{}; the multilayer fluid starts in the first frame's \
         shape, the baseline's settles flat and is pulled into shape during the first {WARMUP} \
         frames):\n\n| run | surface e raw / σ | surface e, level removed (m) | / σ | \
         holes/frame | detail gain | HP energy ratio |\n|---|---|---|---|---|---|---|",
        WARMUP + 1,
        gt.heights.len()
    )?;
    for r in runs {
        let s = Summary::of(steady(r));
        writeln!(
            report,
            "| {} | {} | {} | {} | {:.1} | {} | {} |",
            r.spec.label,
            f3(s.surf_raw_rel),
            f4(s.surf_shape.0),
            f3(s.surf_shape_rel),
            s.holes_mean,
            f3(s.detail_gain),
            f3(s.hp_energy)
        )?;
    }
    writeln!(
        report,
        "\nTracking fidelity (fluid surface against the run's own surface target layer, both \
         level-removed; independent of SfS errors; `run.json` frame records) and warm-up \
         (mean level-removed surface e/σ of frames 1–{WARMUP} over that of the later frames):\n\n\
         | run | correlation, all / after warm-up | amplitude ratio, all / after | tracking error / std of targets, all / after | warm-up ratio | settle (s wall) | SPH steps/frame |\n\
         |---|---|---|---|---|---|---|"
    )?;
    for r in runs {
        let (a, s) = (Summary::of(&r.frames), Summary::of(steady(r)));
        writeln!(
            report,
            "| {} | {} / {} | {} / {} | {} / {} | {} | {:.1} | {:.1} |",
            r.spec.label,
            f3(a.track_corr),
            f3(s.track_corr),
            f3(a.track_amp),
            f3(s.track_amp),
            f3(a.track_err),
            f3(s.track_err),
            f3(warmup_ratio(r)),
            r.manifest
                .timings
                .get("settle")
                .copied()
                .unwrap_or(f64::NAN),
            a.steps
        )?;
    }
    writeln!(
        report,
        "\n*raw* is the paper's e = √(Σ(z_GT − z_RE)²/n) as printed; *level removed* subtracts \
         each frame's mean difference first (the settled level of the open box can differ from \
         the still depth, and the baseline's ΔH shifts its level by design). Holes: interior \
         pixels without fluid or more than d below the run's own surface target layer \
         ΔH + (H − mean H). Detail gain: ⟨HP_RE, HP_GT⟩/⟨HP_GT, HP_GT⟩ with HP = z − G(3d) z \
         (the share of the true small-scale relief reproduced in phase); HP energy ratio: \
         ⟨HP_RE, HP_RE⟩/⟨HP_GT, HP_GT⟩ (noise included). Timings per stage are in each run's \
         `run.json`.\n"
    )?;
    if let Some(r) = runs.first() {
        let mut t = String::new();
        for (k, v) in &r.manifest.timings {
            write!(t, "{k} {v:.1} s, ")?;
        }
        writeln!(
            report,
            "Stage timings of `{}`: {}\n",
            r.spec.label,
            t.trim_end_matches(", ")
        )?;
    }

    // Table 1 beside ours.
    if let Some(ours) = runs.first() {
        writeln!(
            report,
            "### Table 1 beside ours (`{}`, `{}`)\n\n| frame | paper e | our SfS e | our surface e raw | our surface e, level removed | / σ |\n|---|---|---|---|---|---|",
            gt.name, ours.spec.label
        )?;
        for (frame, paper) in PAPER_TABLE1 {
            let ours_txt = ours.frames.get(frame - 1).map_or_else(
                || "| – | – | – | – |".to_string(),
                |m| {
                    format!(
                        "| {} | {} | {} | {} |",
                        f4(m.sfs_raw),
                        f4(m.surf_raw),
                        f4(m.surf_shape),
                        f3(m.surf_shape / m.wave_std)
                    )
                },
            );
            writeln!(report, "| {frame} | {paper} {ours_txt}")?;
        }
        let s = Summary::of(&ours.frames);
        let paper_mean = PAPER_TABLE1.iter().map(|p| p.1).sum::<f32>() / PAPER_TABLE1.len() as f32;
        writeln!(
            report,
            "| **mean** (all {} frames) | {paper_mean:.4} | {} | {} | {} | {} |\n| **max** | 0.021 | {} | {} | {} | |\n",
            ours.frames.len(),
            f4(s.sfs_raw.0),
            f4(s.surf_raw.0),
            f4(s.surf_shape.0),
            f3(s.surf_shape_rel),
            f4(s.sfs_raw.1),
            f4(s.surf_raw.1),
            f4(s.surf_shape.1),
        )?;
        writeln!(
            report,
            "The paper's frame size and units are not given, so its absolute figures compare only \
             loosely; the ratios to the wave σ are ours to judge by.\n"
        )?;
    }

    // Plots.
    let err: Vec<Series> = runs
        .iter()
        .map(|r| Series {
            name: format!("surface, level removed: {}", r.spec.label),
            points: r
                .frames
                .iter()
                .map(|m| (m.frame as f32 + 1.0, m.surf_shape))
                .collect(),
        })
        .chain(runs.first().map(|r| {
            Series {
                name: format!("SfS: {}", r.spec.label),
                points: r
                    .frames
                    .iter()
                    .map(|m| (m.frame as f32 + 1.0, m.sfs_raw))
                    .collect(),
            }
        }))
        .collect();
    let name = |s: &str| format!("{}_{s}.png", gt.name);
    plots::line_chart(
        &out.join(name("error")),
        &format!("{}: depth error per frame", gt.name),
        "frame",
        "e (m)",
        &err,
    )?;
    let raw: Vec<Series> = runs
        .iter()
        .map(|r| Series {
            name: format!("surface raw: {}", r.spec.label),
            points: r
                .frames
                .iter()
                .map(|m| (m.frame as f32 + 1.0, m.surf_raw))
                .collect(),
        })
        .collect();
    plots::line_chart(
        &out.join(name("error_raw")),
        &format!(
            "{}: raw depth error of the fluid surface per frame",
            gt.name
        ),
        "frame",
        "e (m)",
        &raw,
    )?;
    let tracking: Vec<Series> = runs
        .iter()
        .flat_map(|r| {
            let series = |what: &str, v: fn(&FrameMetrics) -> f32| Series {
                name: format!("{what}: {}", r.spec.label),
                points: r
                    .frames
                    .iter()
                    .filter(|m| v(m).is_finite())
                    .map(|m| (m.frame as f32 + 1.0, v(m)))
                    .collect(),
            };
            [
                series("correlation", |m| m.tracking_correlation),
                series("amplitude ratio", |m| m.tracking_amplitude_ratio),
                series("error / std", |m| m.tracking_error),
            ]
        })
        .collect();
    plots::line_chart(
        &out.join(name("tracking")),
        &format!(
            "{}: fluid surface against its surface targets per frame",
            gt.name
        ),
        "frame",
        "ratio",
        &tracking,
    )?;
    let particles: Vec<Series> = runs
        .iter()
        .map(|r| Series {
            name: r.spec.label.clone(),
            points: r
                .frames
                .iter()
                .map(|m| (m.frame as f32 + 1.0, m.particles as f32))
                .collect(),
        })
        .collect();
    plots::line_chart(
        &out.join(name("particles")),
        &format!("{}: fluid particles per frame", gt.name),
        "frame",
        "particles",
        &particles,
    )?;
    let time: Vec<Series> = runs
        .iter()
        .map(|r| Series {
            name: r.spec.label.clone(),
            points: r
                .frames
                .iter()
                .map(|m| (m.frame as f32 + 1.0, m.simulate_seconds as f32))
                .collect(),
        })
        .collect();
    plots::line_chart(
        &out.join(name("runtime")),
        &format!("{}: guided simulation time per frame (Fig. 9)", gt.name),
        "frame",
        "s",
        &time,
    )?;
    // Residual depth like Fig. 7: the last frame.
    let k = gt.heights.len() - 1;
    let truth = &gt.heights[k].data;
    let mut panels = vec![Panel {
        title: format!("truth z − depth (frame {})", k + 1),
        data: truth.iter().map(|z| z - gt.depth).collect(),
        range: 3.0 * sigma,
    }];
    for r in runs {
        let (_, surf) = recon::read_frame(&r.dir, k)?;
        panels.push(Panel {
            title: format!("z_GT − z_RE: {}", r.spec.label),
            data: truth.iter().zip(&surf).map(|(a, b)| a - b).collect(),
            range: 3.0 * sigma,
        });
    }
    plots::heat_panels(
        &out.join(name("residual")),
        &format!(
            "{}: residual depth of the fluid surface (top view)",
            gt.name
        ),
        &panels,
        cols,
        rows,
    )?;
    if let Some(r) = runs.first() {
        let (sfs, _) = recon::read_frame(&r.dir, k)?;
        let panels = vec![
            Panel {
                title: "truth z − depth".into(),
                data: truth.iter().map(|z| z - gt.depth).collect(),
                range: 3.0 * sigma,
            },
            Panel {
                title: format!("SfS z − depth ({})", r.spec.label),
                data: sfs.iter().map(|z| z - gt.depth).collect(),
                range: 3.0 * sigma,
            },
            Panel {
                title: "z_GT − z_SfS".into(),
                data: truth.iter().zip(&sfs).map(|(a, b)| a - b).collect(),
                range: 3.0 * sigma,
            },
        ];
        plots::heat_panels(
            &out.join(name("sfs_residual")),
            &format!("{}: shape from shading, frame {}", gt.name, k + 1),
            &panels,
            cols,
            rows,
        )?;
    }
    writeln!(
        report,
        "Plots: `{0}_error.png`, `{0}_error_raw.png` (per frame), `{0}_particles.png`, \
         `{0}_runtime.png` (Fig. 9), `{0}_residual.png` (Fig. 7, last frame), \
         `{0}_sfs_residual.png`; per-frame CSV `{0}_<run>.csv`, summary `{0}_summary.csv`.\n",
        gt.name
    )?;
    Ok(())
}

/// The paper's claim on one scene (issue 16): the multilayer model at its defaults against
/// the best baseline ΔH, over all frames (the warm-up included: both start from rest), when
/// the scene ran more than one baseline.
fn claim_section(report: &mut String, runs: &[Recon]) -> Result<()> {
    let Some(ours) = find(runs, "multilayer") else {
        return Ok(());
    };
    let baselines: Vec<(&Recon, Summary)> = runs
        .iter()
        .filter(|r| matches!(r.spec.method, Method::Nie2019 { .. }))
        .map(|r| (r, Summary::of(&r.frames)))
        .collect();
    if baselines.len() < 2 {
        return Ok(());
    }
    let o = Summary::of(&ours.frames);
    let best_shape = baselines
        .iter()
        .map(|(r, s)| (s.surf_shape_rel, r.spec.label.as_str()))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let best_holes = baselines
        .iter()
        .map(|(r, s)| (s.holes_total, r.spec.label.as_str()))
        .min_by_key(|a| a.0);
    let zero = baselines
        .iter()
        .find(|(r, _)| r.spec.stem == "nie0")
        .map(|(_, s)| s.holes_total);
    writeln!(
        report,
        "\nThe paper's claim on this scene, all frames: the multilayer model at its defaults \
         against the best of {} baseline ΔH values.\n\n| measure | multilayer | best baseline | \
         holds |\n|---|---|---|---|",
        baselines.len()
    )?;
    if let Some((shape, label)) = best_shape {
        writeln!(
            report,
            "| surface e/σ, level removed | {} | {} ({label}) | {} |",
            f3(o.surf_shape_rel),
            f3(shape),
            if o.surf_shape_rel <= shape {
                "yes"
            } else {
                "no"
            }
        )?;
    }
    if let Some((holes, label)) = best_holes {
        writeln!(
            report,
            "| holes (all frames) | {} | {holes} ({label}) | {} |",
            o.holes_total,
            if o.holes_total <= holes { "yes" } else { "no" }
        )?;
    }
    if let Some(h0) = zero {
        writeln!(
            report,
            "| holes, strictly fewer than ΔH = 0 | {} | {h0} | {} |",
            o.holes_total,
            if o.holes_total < h0 { "yes" } else { "no" }
        )?;
    }
    writeln!(
        report,
        "\n| run | interior voids (%) | fluid particles | guided s/frame |\n|---|---|---|---|"
    )?;
    for (r, s) in std::iter::once((ours, &o)).chain(baselines.iter().map(|(r, s)| (*r, s))) {
        writeln!(
            report,
            "| {} | {:.2} | {:.0} | {:.2} |",
            r.spec.label,
            100.0 * s.voids,
            s.particles,
            s.simulate / r.frames.len().max(1) as f64
        )?;
    }
    Ok(())
}

fn write_frames_csv(path: &Path, frames: &[FrameMetrics]) -> Result<()> {
    let mut s = String::from(
        "frame,wave_std,sfs_raw,sfs_shape,surf_raw,surf_shape,surf_offset,surf_nan,interior,holes,detail_gain,hp_energy,particles,simulate_s,steps,tracking_correlation,tracking_amplitude_ratio,tracking_error,interior_voids\n",
    );
    for m in frames {
        writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            m.frame + 1,
            m.wave_std,
            m.sfs_raw,
            m.sfs_shape,
            m.surf_raw,
            m.surf_shape,
            m.surf_offset,
            m.surf_nan,
            m.interior,
            m.holes,
            m.detail_gain,
            m.hp_energy,
            m.particles,
            m.simulate_seconds,
            m.steps,
            m.tracking_correlation,
            m.tracking_amplitude_ratio,
            m.tracking_error,
            m.interior_voids
        )?;
    }
    std::fs::write(path, s).with_context(|| format!("cannot write {}", path.display()))
}

fn ball_drop_section(
    report: &mut String,
    out: &Path,
    frames: usize,
    run: RunOptions,
    log: &mut dyn FnMut(&str),
) -> Result<()> {
    let o = balldrop::BallDropOptions {
        width: 0.48,
        height: 0.32,
        depth: DEPTH,
        spacing: SPACING,
        frames,
        current: 0.2,
        radius: 0.04,
        run,
    };
    let runs = [
        balldrop::run(&o, "multilayer", GuidingParams::default())?,
        balldrop::run(&o, "Nie 2019 ΔH=0", GuidingParams::nie2019(0.0))?,
    ];
    for r in &runs {
        let last = r.samples.last();
        log(&format!(
            "ball drop / {}: {} dropped, {} left after {} frames, mean displacement {:.3} m, {:.1} s",
            r.model,
            r.dropped,
            last.map_or(0, |s| s.tagged),
            r.samples.len(),
            last.map_or(f32::NAN, |s| s.mean_displacement),
            r.seconds
        ));
    }
    writeln!(
        report,
        "## Ball drop (Fig. 11)\n\nA ball of tagged particles (radius {} m, d = {} m) dropped \
         into the settled water of a {}×{} m frame, {} m deep; then {} frames guided by flowing \
         water (a {} m/s current along +x carrying a travelling wave). Guiding crate directly, \
         pressure solver {:?}.\n",
        o.radius, o.spacing, o.width, o.height, o.depth, frames, o.current, o.run.solver
    )?;
    writeln!(
        report,
        "| time (s) | {} |\n|---|{}",
        runs.iter()
            .map(|r| format!(
                "{0}: tagged left | {0}: mean horizontal displacement (m)",
                r.model
            ))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|---|".repeat(runs.len())
    )?;
    let mut csv =
        String::from("model,frame,time,tagged,mean_displacement,mean_dx,mean_z,particles\n");
    let step = (frames / 10).max(1);
    for k in 0..frames {
        if k % step == step - 1 || k == 0 {
            let mut row = format!("| {:.2} |", runs[0].samples[k].time);
            for r in &runs {
                let s = &r.samples[k];
                write!(
                    row,
                    " {} of {} | {} |",
                    s.tagged,
                    r.dropped,
                    f3(s.mean_displacement)
                )?;
            }
            writeln!(report, "{row}")?;
        }
        for r in &runs {
            let s = &r.samples[k];
            writeln!(
                csv,
                "{},{},{},{},{},{},{},{}",
                r.model,
                s.frame,
                s.time,
                s.tagged,
                s.mean_displacement,
                s.mean_dx,
                s.mean_z,
                s.particles
            )?;
        }
    }
    std::fs::write(out.join("balldrop.csv"), csv)?;
    writeln!(
        report,
        "\nRun time: {}. Plots `balldrop_tagged.png`, `balldrop_displacement.png`; CSV `balldrop.csv`.\n",
        runs.iter()
            .map(|r| format!("{} {:.1} s", r.model, r.seconds))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    let series = |f: fn(&balldrop::BallSample) -> f32| -> Vec<Series> {
        runs.iter()
            .map(|r| Series {
                name: r.model.clone(),
                points: r.samples.iter().map(|s| (s.time, f(s))).collect(),
            })
            .collect()
    };
    plots::line_chart(
        &out.join("balldrop_tagged.png"),
        "Ball drop: tagged particles left",
        "time since the drop (s)",
        "tagged particles",
        &series(|s| s.tagged as f32),
    )?;
    plots::line_chart(
        &out.join("balldrop_displacement.png"),
        "Ball drop: mean horizontal displacement of the tagged particles",
        "time since the drop (s)",
        "m",
        &series(|s| s.mean_displacement),
    )?;
    Ok(())
}

fn sweep_section(
    report: &mut String,
    gt: &GroundTruth,
    heights_dir: &Path,
    out: &Path,
    log: &mut dyn FnMut(&str),
) -> Result<()> {
    let frames = sweep::surface_frames(gt, heights_dir)?;
    writeln!(
        report,
        "## Guiding defaults (scene `{}`)\n\nThe guiding crate driven directly with the \
         pipeline's inputs of the `multilayer` run (its SfS heights, the frames' Horn–Schunck \
         flow), one parameter changed at a time; d = {SPACING} m. Surface measures as above.\n\n\
         | variant | surface e, level removed, mean (m) | / σ | raw e / σ | level offset (m) | holes/frame | detail gain | HP energy | amended px/frame | fluid particles | wall (s) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|",
        gt.name
    )?;
    let mut csv = String::from(
        "variant,surf_shape_mean,surf_shape_rel,surf_raw_rel,offset,holes_per_frame,detail_gain,hp_energy,amended_per_frame,particles,wall_s\n",
    );
    for v in sweep::variants() {
        let r = sweep::run(gt, &frames, SPACING, v)?;
        let v = r.variant;
        let s = Summary::of(&r.frames);
        log(&format!(
            "sweep / {}: shape e/σ {:.3}, holes {:.1}, detail {:.2}, {:.0} particles, {:.0} s",
            v.label, s.surf_shape_rel, s.holes_mean, s.detail_gain, s.particles, r.seconds
        ));
        writeln!(
            report,
            "| {} | {} | {} | {} | {} | {:.1} | {} | {} | {:.0} | {:.0} | {:.1} |",
            v.label,
            f4(s.surf_shape.0),
            f3(s.surf_shape_rel),
            f3(s.surf_raw_rel),
            f4(s.offset),
            s.holes_mean,
            f3(s.detail_gain),
            f3(s.hp_energy),
            r.amended,
            s.particles,
            r.seconds
        )?;
        writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{}",
            v.label.replace(',', ";"),
            s.surf_shape.0,
            s.surf_shape_rel,
            s.surf_raw_rel,
            s.offset,
            s.holes_mean,
            s.detail_gain,
            s.hp_energy,
            r.amended,
            s.particles,
            r.seconds
        )?;
    }
    std::fs::write(out.join("guiding_defaults.csv"), csv)?;
    writeln!(report, "\nCSV `guiding_defaults.csv`.\n")?;
    Ok(())
}
