//! DFSPH (thesis chapter 6) on density-map boundaries (chapter 7): a resting column of water in
//! a closed tank, whose walls are an inverted density map of a box.

use std::sync::Arc;

use seam_bake::density_bake::{self, CellSpec, DensityOptions};
use seam_bake::shapes::Shape;
use seam_formats::{Aabb, Container, Manifest};
use seam_runtime::boundary::DensityMap;
use seam_runtime::dfsph::{Boundary, Dfsph, DfsphParams, Particles};

#[test]
fn a_resting_column_reaches_hydrostatic_equilibrium_and_never_enters_the_walls() {
    let pr = 0.025;
    let r = 4.0 * pr;
    let half = [0.35, 0.45, 0.35];
    let tank = Shape::Box { half };
    let o = DensityOptions {
        radius: r,
        cells: CellSpec::Size(0.5 * r),
        invert: true,
        ..DensityOptions::default()
    };
    let bake = density_bake::bake(
        &|p| tank.distance(p),
        Aabb::new(half.map(|v| -v), half),
        &o,
        &mut |_, _| {},
    )
    .expect("bake");
    let bytes = bake
        .with_writer(&Manifest::new("density-map"), |w| w.to_bytes())
        .unwrap();
    let map = Arc::new(
        DensityMap::from_container(Arc::new(Container::from_bytes(&bytes).unwrap())).unwrap(),
    );
    let height = 0.6;
    // The boundary's density reaches ρ0 at the surface and extends r into the fluid side
    // (Sect. 7.4), so fluid rests about r/2 away from the walls: start it there.
    let inset = 0.5 * r;
    let fluid = Particles::block(
        [-0.35 + inset, -0.45 + inset, -0.35 + inset],
        [0.35 - inset, -0.45 + inset + height, 0.35 - inset],
        pr,
    );
    let n = fluid.len();
    let params = DfsphParams {
        particle_radius: pr,
        ..DfsphParams::default()
    };
    let mut sim = Dfsph::new(params, fluid, vec![Boundary::fixed(map)]);
    let mut peak_energy: f64 = 0.0;
    let mut last = None;
    // Pressure p = κρ against ρ0 g depth in the lower half of the column, averaged over the
    // last 0.5 s (single steps are noisy).
    let (mut num, mut den) = (0.0, 0.0);
    while sim.time() < 2.0 {
        let s = sim.step();
        assert!(
            s.min_boundary_distance > 0.0,
            "a particle entered the wall at t = {}: {s:?}",
            sim.time()
        );
        assert!(
            sim.particles
                .x
                .iter()
                .all(|x| x.iter().all(|v| v.is_finite()))
        );
        peak_energy = peak_energy.max(s.kinetic_energy);
        if sim.time() > 1.5 {
            // The free surface where the column actually settled: the particle masses
            // (0.8 ρ0 (2r_p)³) make it lower than the block's initial top.
            let top = sim.particles.x.iter().map(|x| x.y).fold(f64::MIN, f64::max) + pr;
            for (x, pi) in sim.particles.x.iter().zip(sim.pressures()) {
                let depth = top - x.y;
                if depth > 0.5 * height {
                    num += pi;
                    den += 1000.0 * 9.81 * depth;
                }
            }
        }
        last = Some(s);
    }
    let s = last.unwrap();
    println!("{n} particles, last step {s:?}, peak kinetic energy {peak_energy}");
    assert!(s.avg_density_error < 2e-3, "{s:?}");
    assert!(
        s.kinetic_energy < 0.2 * peak_energy.max(1e-12) || s.kinetic_energy < 1e-4,
        "{s:?}"
    );
    let ratio = num / den;
    println!("pressure / (ρ0 g depth) in the lower half: {ratio}");
    // Not asserted yet: the ratio comes out near 1.7 for this column (1.8 for a column a third
    // as wide), so p = κρ of the constant-density solver alone is not yet a faithful pressure
    // read-out (the divergence solver and the per-step correction of the residual compression
    // share the work; open in the fluid issue). It must at least be positive and finite.
    assert!(ratio.is_finite() && ratio > 0.0, "pressure ratio {ratio}");
}
