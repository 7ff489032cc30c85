//! `fluidrec targets FRAMES --light X,Y,Z --out OUT` from sfs, optflow and guiding alone, at
//! the CLI's defaults (1 m wide, 0.1 m deep, 25 fps): the same `heights/` and `targets/`, byte
//! for byte (cli's `crate_examples` test); with `fluid`, `fluidrec reconstruct`'s guided fluid
//! too (`fluid/`, `surface/`). `cargo run -p guiding --example targets -- FRAMES OUT X,Y,Z [fluid]`
use guiding::{Grid2, GuidedRun, RunParams, Scene, SurfaceStream, VelocitySource};
use sfs::{FrameReader, FrameSelection, Light, SequenceParams, npy::write_npy_f32};

fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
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
    let dx = width / cols as f32; // 2. the fluid, settled for ΔH only without `fluid`
    let scene = Scene {
        width,
        height: dx * rows as f32,
        depth,
    };
    let mut params = RunParams::for_scene(&scene, guiding::default_spacing(width, depth));
    if !fluid {
        params.start_time = 0.0; // the targets need only ΔH
    }
    let mut run = GuidedRun::new(scene, params)?;
    let mut stream = SurfaceStream::new(VelocitySource::Auto, depth, 1.0 / fps)?;
    let hs = optflow::HornSchunckParams::for_size(cols, rows);
    let path = |kind: &str, k: usize, ext| {
        let dir = std::path::Path::new(out).join(kind);
        std::fs::create_dir_all(&dir).map(|_| dir.join(format!("{k:04}.{ext}")))
    };
    let (mut previous, mut read, mut written) = (None, 0, 0);
    let mut frames = frames()?.peekable();
    while let Some(frame) = frames.next() {
        let p = shading.preprocessor.apply(&frame?); // 3. heights, the flow from the last frame
        let h = shading.heights_of_preprocessed_frame(&p)?.height;
        h.check_plausible(depth)?;
        write_npy_f32(&path("heights", read, "npy")?, rows, cols, &h.data)?;
        let image = optflow::Image::new(cols, rows, p.data)?;
        let flow = previous
            .map(|a| optflow::horn_schunck(&a, &image, &hs))
            .transpose()?;
        let flow = flow.map(|f| f.to_domain_velocity(width, fps)).transpose()?;
        let flow = flow
            .map(|v| Grid2::velocity_pair(cols, rows, dx, v.vx, v.vy))
            .transpose()?;
        stream.push(Grid2::new(cols, rows, dx, h.data)?, flow)?;
        (previous, read) = (Some(image), read + 1);
        if frames.peek().is_none() {
            stream.finish();
        }
        while let Some(surface) = stream.next_frame()? {
            if run.delta_h().is_none() {
                run.settle_into(&surface)?; // 4. targets once the successor is known
            }
            let targets = run.targets(&surface)?;
            targets.write_ply(&path("targets", written, "ply")?)?;
            if fluid {
                run.advance_frame(&targets)?; // 5. the guided fluid and its surface
                guiding::sph_core::ply::write_fluid(&path("fluid", written, "ply")?, run.fluid())?;
                let map = run.surface_map(cols, rows, dx).data;
                write_npy_f32(&path("surface", written, "npy")?, rows, cols, &map)?;
            }
            written += 1;
        }
    }
    Ok(())
}
