//! `fluidrec targets FRAMES --light X,Y,Z --out OUT` (1 m wide, 0.1 m deep, 25 fps) from sfs,
//! optflow and guiding alone, byte for byte (cli's `crate_examples` test); with `fluid`, also
//! `reconstruct`'s guided fluid. Run: `cargo run -p guiding --example targets -- FRAMES OUT
//! X,Y,Z [fluid]`
use guiding::{Grid2, GuidedRun, RunParams, Scene, SurfaceStream, VelocitySource};
use sfs::{FrameReader, FrameSelection, Light, SequenceParams, npy::write_npy_f32};
type Error = Box<dyn std::error::Error + Send + Sync>;

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().collect();
    let fluid = args.len() == 5 && args[4] == "fluid";
    let [_, input, out, l] = &args[..args.len() - usize::from(fluid)] else {
        return Err("usage: FRAMES OUT X,Y,Z [fluid]".into());
    };
    let l: Vec<f32> = l.split(',').map(str::parse).collect::<Result<_, _>>()?;
    let (width, depth, fps) = (1.0, 0.1, 25.0);
    let frames = || FrameReader::open(input.as_ref(), &FrameSelection::default());
    let mut params = SequenceParams::default(); // 1. the video's shape from shading
    (params.sfs.width, params.sfs.depth) = (width, depth);
    params.light = Some(Light::from_direction([l[0], l[1], l[2]]));
    let shading = sfs::SequenceShading::from_frames(params, frames)?;
    let (cols, rows) = shading.solver.size();
    let scene = Scene::of_frames(width, depth, cols, rows);
    let dx = width / cols as f32;
    let mut params = RunParams::for_scene(&scene, guiding::default_spacing(width, depth));
    params.start_time = if fluid { params.start_time } else { 0.0 }; // 2. ΔH only without fluid
    let mut run = GuidedRun::new(scene, params)?;
    let mut flows = optflow::VelocityStream::new(cols, rows, width, fps)?;
    let path = |kind: &str, k: usize, ext| {
        let dir = std::path::Path::new(out).join(kind);
        std::fs::create_dir_all(&dir).map(|_| dir.join(format!("{k:04}.{ext}")))
    };
    let inputs = frames()?.enumerate().map(|(k, frame)| -> Result<_, Error> {
        let p = shading.preprocessor.apply(&frame?); // 3. heights, the flow from the last frame
        let h = shading.heights_of_preprocessed_frame(&p)?.height;
        h.check_plausible(depth)?;
        write_npy_f32(&path("heights", k, "npy")?, rows, cols, &h.data)?;
        let flow = flows.push(optflow::Image::new(cols, rows, p.data)?)?;
        let flow = flow.map(|v| Grid2::velocity_pair(cols, rows, dx, v.vx, v.vy));
        Ok((Grid2::new(cols, rows, dx, h.data)?, flow.transpose()?))
    });
    let stream = SurfaceStream::new(VelocitySource::Auto, depth, 1.0 / fps)?;
    for (k, surface) in stream.frames_of(inputs).enumerate() {
        let surface = surface?;
        if run.delta_h().is_none() {
            run.settle_into(&surface)?; // 4. targets once the successor is known
        }
        let targets = run.targets(&surface)?;
        targets.write_ply(&path("targets", k, "ply")?)?;
        if fluid {
            run.advance_frame(&targets)?; // 5. the guided fluid and its surface
            guiding::sph_core::ply::write_fluid(&path("fluid", k, "ply")?, run.fluid())?;
            let map = run.surface_map(cols, rows, dx).data;
            write_npy_f32(&path("surface", k, "npy")?, rows, cols, &map)?;
        }
    }
    Ok(())
}
