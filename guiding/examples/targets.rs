//! `fluidrec targets FRAMES --light X,Y,Z --out OUT` from sfs, optflow and guiding alone: the
//! same `OUT/heights/NNNN.npy` and `OUT/targets/NNNN.ply`, byte for byte (cli's
//! `crate_examples` test), at the CLI's defaults (1 m wide, 0.1 m deep, 25 fps); with `fluid`,
//! `fluidrec reconstruct`'s guided fluid too (`OUT/fluid/NNNN.ply`, `OUT/surface/NNNN.npy`).
//! `cargo run -p guiding --example targets -- FRAMES OUT X,Y,Z [fluid]`
use guiding::{Grid2, GuidedRun, RunParams, Scene, SurfaceStream, VelocitySource};
use sfs::{FrameReader, FrameSelection, Light, MeanFrame, PreprocessParams, SequencePreprocessor};
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let fluid = args.len() == 5 && args[4] == "fluid";
    let [_, input, out, light] = &args[..args.len() - usize::from(fluid)] else {
        return Err("usage: FRAMES OUT X,Y,Z [fluid]".into());
    };
    let l: Vec<f32> = light.split(',').map(str::parse).collect::<Result<_, _>>()?;
    let (width, depth, fps) = (1.0, 0.1, 25.0);
    let frames = || FrameReader::open(input.as_ref(), &FrameSelection::default());
    let mut mean = MeanFrame::default(); // 1. the illumination, fitted on the mean frame
    for frame in frames()? {
        mean.add(&frame?);
    }
    let mean = mean.mean().ok_or("no frames")?;
    let (cols, rows, dx) = (mean.width, mean.height, width / mean.width as f32);
    let pre = SequencePreprocessor::fit(&mean, &PreprocessParams::default());
    let light = Light::from_direction([l[0], l[1], l[2]]); // 2. SfS, the fluid for ΔH only
    let mut sfs_params = sfs::SfsParams::default();
    (sfs_params.light, sfs_params.width, sfs_params.depth) = (light, width, depth);
    let solver = sfs::SfsSolver::new(cols, rows, &sfs_params)?;
    let height = dx * rows as f32;
    let scene = Scene {
        width,
        height,
        depth,
    };
    let mut params = RunParams::for_scene(&scene, guiding::default_spacing(width, depth));
    if !fluid {
        params.start_time = 0.0; // the targets need only ΔH
    }
    let mut run = GuidedRun::new(scene, params)?;
    let mut stream = SurfaceStream::new(VelocitySource::Auto, depth, 1.0 / fps)?;
    let hs = optflow::HornSchunckParams::for_size(cols, rows);
    let path = |k: &str, n: usize, e| Path::new(out).join(k).join(format!("{n:04}.{e}"));
    for dir in ["heights", "targets", "fluid", "surface"]
        .iter()
        .take(2 + 2 * fluid as usize)
    {
        std::fs::create_dir_all(Path::new(out).join(dir))?;
    }
    let (mut previous, mut read, mut written) = (None, 0, 0);
    let mut frames = frames()?.peekable();
    while let Some(frame) = frames.next() {
        let p = pre.apply(&frame?); // 3. heights and the flow from the previous frame
        let h = solver.solve(&p)?;
        h.check_plausible(depth)?;
        sfs::npy::write_npy_f32(&path("heights", read, "npy"), rows, cols, &h.data)?;
        let image = optflow::Image::new(cols, rows, p.data)?;
        let flow = match &previous {
            Some(a) => Some(optflow::horn_schunck(a, &image, &hs)?.to_domain_velocity(width, fps)?),
            None => None,
        };
        let flow = flow.map(|v| Grid2::velocity_pair(cols, rows, dx, v.vx, v.vy));
        stream.push(Grid2::new(cols, rows, dx, h.data)?, flow.transpose()?)?;
        (previous, read) = (Some(image), read + 1);
        if frames.peek().is_none() {
            stream.finish();
        }
        while let Some(surface) = stream.next_frame()? {
            // 4. targets once the successor is known
            if run.delta_h().is_none() {
                run.settle_into(&surface)?;
            }
            let targets = run.targets(&surface)?;
            targets.write_ply(&path("targets", written, "ply"))?;
            if fluid {
                run.advance_frame(&targets)?; // 5. the guided fluid and its surface
                guiding::sph_core::ply::write_fluid(&path("fluid", written, "ply"), run.fluid())?;
                let surface = run.surface_map(cols, rows, dx);
                sfs::npy::write_npy_f32(
                    &path("surface", written, "npy"),
                    rows,
                    cols,
                    &surface.data,
                )?;
            }
            written += 1;
        }
    }
    Ok(())
}
