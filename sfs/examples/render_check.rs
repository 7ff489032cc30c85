//! Compares SfS error on analytic-normal renders and on `render_lambertian` (finite-difference)
//! renders of the same surface. Run: `cargo run -p sfs --release --example render_check`
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::{relative_rmse, waves_scene};
use sfs::{Light, SfsParams, SfsSolver, render_lambertian};

fn main() {
    let (cols, rows) = (176, 144);
    let s = waves_scene();
    let gt = s.height_field(cols, rows, 1.0, 0.1);
    for slant in [30.0f32, 45.0] {
        for tilt in [0.0f32, 10.0, 40.0] {
            let light = Light::new(slant, tilt);
            let solver = SfsSolver::new(
                cols,
                rows,
                &SfsParams {
                    light,
                    ..SfsParams::default()
                },
            )
            .unwrap();
            let analytic = s.render(cols, rows, 1.0, &light, 0.8);
            let fd = render_lambertian(&gt, &light, 0.8);
            let ra = relative_rmse(&solver.solve(&analytic).unwrap(), &gt);
            let rf = relative_rmse(&solver.solve(&fd).unwrap(), &gt);
            println!(
                "slant {slant} tilt {tilt}: analytic render {ra:.4}, render_lambertian {rf:.4}"
            );
        }
    }
}
