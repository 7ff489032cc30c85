use proptest::prelude::*;
use sph_core::wcsph::{compute_accelerations, compute_densities};
use sph_core::{BoundaryParticles, FluidParticles, Kernels, NeighbourGrid, Vec3, WcsphParams};

fn random_fluid() -> impl Strategy<Value = FluidParticles> {
    (2usize..300).prop_flat_map(|n| {
        prop::collection::vec(
            (
                (0.0f32..0.5, 0.0f32..0.5, 0.0f32..0.5),
                (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0),
            ),
            n,
        )
        .prop_map(|pv| {
            let mut f = FluidParticles::new();
            for ((x, y, z), (u, v, w)) in pv {
                f.push(Vec3::new(x, y, z), Vec3::new(u, v, w), 1000.0)
                    .unwrap();
            }
            f
        })
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Pressure and viscosity are pair forces: on any cloud they sum to zero momentum change.
    #[test]
    fn pair_forces_conserve_momentum(mut fluid in random_fluid(), parallel in any::<bool>()) {
        let mut params = WcsphParams::for_spacing(0.05, 1.0);
        params.gravity = Vec3::zeros();
        params.parallel = parallel;
        let kernels = Kernels::new(params.support_radius);
        let mass = params.particle_mass();
        let grid = NeighbourGrid::build(&fluid.positions, params.support_radius, parallel).unwrap();
        let nl = grid.query(&fluid.positions, params.support_radius, parallel);
        let boundary = BoundaryParticles::default();
        let bl = BoundaryParticles::default().grid().query(&fluid.positions, params.support_radius, parallel);
        let mut rho = vec![0.0; fluid.len()];
        compute_densities(&fluid.positions, &nl, &boundary, &bl, &kernels, mass, &params, &mut rho);
        fluid.densities = rho;
        // Random cloud: compressed regions give large pressures.
        fluid.pressures = fluid.densities.iter().map(|&r| params.pressure(r)).collect();
        let mut acc = vec![Vec3::zeros(); fluid.len()];
        compute_accelerations(&fluid, &nl, &boundary, &bl, &kernels, mass, &params, None, &mut acc);
        let total: Vec3 = acc.iter().map(|a| a * mass).sum();
        let scale: f32 = acc.iter().map(|a| a.norm() * mass).sum::<f32>().max(1e-20);
        prop_assert!(total.norm() <= 1e-4 * scale, "net force {} vs total magnitude {}", total.norm(), scale);
    }
}
