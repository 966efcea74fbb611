//! Density maps (thesis chapter 7) against analytic references: the half-space, whose boundary
//! density is a 1-D integral of the distance alone, and the sphere, where it depends only on
//! |x| and reduces to a 1-D integral of a closed-form inner integral.

use nalgebra::{Point3, UnitQuaternion, Vector3};
use seam_bake::density_bake::{self, CellSpec, DensityBake, DensityOptions, NodePrecision};
use seam_bake::sdf_bake::uniform_points;
use seam_formats::{Aabb, Container, Manifest};
use seam_runtime::boundary::DensityMapRef;
use seam_tests::density_reference::{half_space_density, sphere_density};

fn open(bake: &DensityBake) -> Container {
    let bytes = bake
        .with_writer(&Manifest::new("density-map"), |w| w.to_bytes())
        .unwrap();
    Container::from_bytes(&bytes).unwrap()
}

/// The signed distance of the solid ball of radius `radius` about the origin.
fn ball(radius: f64) -> impl Fn([f64; 3]) -> f64 + Sync {
    move |p: [f64; 3]| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - radius
}

/// The density map of that ball, baked with `o` over its bounding box.
fn bake_ball(radius: f64, o: &DensityOptions) -> DensityBake {
    let bounds = Aabb::new([-radius; 3], [radius; 3]);
    density_bake::bake(&ball(radius), bounds, o, &mut |_, _| {}).unwrap()
}

#[test]
fn the_reference_integrals_agree_with_each_other() {
    // Far from a large sphere's surface curvature vanishes: the sphere tends to the half-space.
    let (r, rho0) = (0.1, 1000.0);
    for d in [-0.05, 0.0, 0.05, 0.15] {
        let s = sphere_density(100.0 + d, 100.0, r, rho0);
        let h = half_space_density(d, r, rho0);
        assert!(
            (s - h).abs() < 1e-3 * rho0,
            "d={d}: sphere {s}, half-space {h}"
        );
    }
    // On the surface of a half-space the density is ρ0 · (1 − ∫ W z/r over the lower half)…
    // … and it vanishes at 2r.
    assert!(half_space_density(0.2, r, rho0).abs() < 1e-12);
    assert!(half_space_density(-0.1, r, rho0) > half_space_density(0.0, r, rho0));
}

#[test]
fn half_space_density_matches_the_1d_integral() {
    let (r, rho0) = (0.1, 1000.0);
    let plane = |p: [f64; 3]| p[2];
    let bounds = Aabb::new([-0.3, -0.3, -0.01], [0.3, 0.3, 0.01]);
    let o = DensityOptions {
        radius: r,
        rest_density: rho0,
        cells: CellSpec::Size(0.05),
        tolerance: 1e-2,
        precision: NodePrecision::F64,
        ..DensityOptions::default()
    };
    let bake = density_bake::bake(&plane, bounds, &o, &mut |_, _| {}).unwrap();
    let c = open(&bake);
    let map = DensityMapRef::new(&c).unwrap();
    let inner = Aabb::new([-0.2, -0.2, -0.09], [0.2, 0.2, 0.19]);
    let mut worst: f64 = 0.0;
    for p in uniform_points(&inner, 400, 3) {
        let s = map.sample(&Point3::from(p));
        assert!(s.in_band, "{p:?}");
        let reference = half_space_density(p[2], r, rho0);
        worst = worst.max((s.rho - reference).abs() / rho0);
        assert!(
            (s.phi - p[2]).abs() < 1e-9,
            "Φ is linear and exactly interpolated"
        );
        // The density only varies with height; its gradient points up (out of the solid: −).
        assert!(s.grad_rho.x.abs() < 0.05 * rho0 && s.grad_rho.y.abs() < 0.05 * rho0);
    }
    assert!(worst < 2e-3, "largest relative error {worst}");
}

#[test]
fn sphere_density_matches_the_axisymmetric_reference() {
    let (radius, r, rho0) = (0.3, 0.1, 1000.0);
    let o = DensityOptions {
        radius: r,
        rest_density: rho0,
        cells: CellSpec::Size(0.05),
        tolerance: 1e-2,
        ..DensityOptions::default()
    };
    let bake = bake_ball(radius, &o);
    // The kept shell −r − ρ < Φ < 2r + ρ (ρ the half diagonal) is a fraction of the grid.
    let rho = 0.5 * 0.05 * 3f64.sqrt();
    let shell = 4.0 / 3.0
        * std::f64::consts::PI
        * ((radius + 2.0 * r + rho).powi(3) - (radius - r - rho).powi(3));
    let kept_volume = bake.stats.kept_cells as f64 * 0.05f64.powi(3);
    assert!(
        kept_volume <= shell * 1.05 && kept_volume >= 0.5 * shell,
        "kept {kept_volume}, shell {shell}: {:?}",
        bake.stats
    );
    let c = open(&bake);
    let map = DensityMapRef::new(&c).unwrap();
    let mut errs = Vec::new();
    for p in uniform_points(&Aabb::new([-0.42; 3], [0.42; 3]), 8_000, 8) {
        let d = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        if d - radius < -0.09 || d - radius > 0.19 {
            continue;
        }
        let s = map.sample(&Point3::from(p));
        assert!(s.in_band, "Φ = {} must be in a kept cell", d - radius);
        let reference = sphere_density(d, radius, r, rho0);
        errs.push((s.rho - reference).abs() / rho0);
    }
    assert!(errs.len() > 500);
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let max = errs.iter().copied().fold(0.0, f64::max);
    println!(
        "sphere: {} points, mean relative error {mean:.2e}, max {max:.2e}",
        errs.len()
    );
    assert!(mean < 1e-3 && max < 1e-2, "mean {mean}, max {max}");
}

#[test]
fn culling_keeps_every_cell_a_particle_can_reach() {
    let (radius, r) = (0.5, 0.1);
    let sphere = ball(radius);
    let o = DensityOptions {
        radius: r,
        cells: CellSpec::Size(0.06),
        tolerance: 1e-2,
        ..DensityOptions::default()
    };
    let bake = bake_ball(radius, &o);
    let c = open(&bake);
    let map = DensityMapRef::new(&c).unwrap();
    for p in uniform_points(&Aabb::new([-0.9; 3], [0.9; 3]), 50_000, 2) {
        let phi = sphere(p);
        let s = map.sample(&Point3::from(p));
        if phi > -r && phi < 2.0 * r {
            assert!(s.in_band, "Φ = {phi} at {p:?} is culled");
        }
        if !s.in_band {
            assert_eq!((s.rho, s.phi), (0.0, f64::INFINITY));
        } else {
            assert!(s.rho >= 0.0);
        }
    }
}

#[test]
fn rigid_transforms_rotate_the_query_and_the_gradients() {
    let (r, rho0) = (0.1, 1000.0);
    let plane = |p: [f64; 3]| p[2];
    let o = DensityOptions {
        radius: r,
        rest_density: rho0,
        cells: CellSpec::Size(0.05),
        tolerance: 1e-2,
        ..DensityOptions::default()
    };
    let bake = density_bake::bake(
        &plane,
        Aabb::new([-0.2, -0.2, -0.01], [0.2, 0.2, 0.01]),
        &o,
        &mut |_, _| {},
    )
    .unwrap();
    let c = open(&bake);
    let map = DensityMapRef::new(&c).unwrap();
    let rot = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.7);
    let t = Vector3::new(0.3, -0.2, 1.0);
    let local = Point3::new(0.05, 0.1, 0.03);
    let world = rot * local + t;
    let a = map.sample(&local);
    let b = map.sample_rigid(&world, &rot, &t);
    assert!((a.rho - b.rho).abs() < 1e-9 && (a.phi - b.phi).abs() < 1e-12);
    assert!((rot * a.grad_rho - b.grad_rho).norm() < 1e-6);
    assert!((rot * a.grad_phi - b.grad_phi).norm() < 1e-9);
}

#[test]
fn gradients_are_the_derivatives_of_the_interpolant() {
    // Every lane layout of the lookup: three fields (array lanes), and two fields (Φ and ρB in
    // one two-lane register) stored as f64 and as f32.
    let (radius, r, cell) = (0.5, 0.1, 0.06);
    let sphere = ball(radius);
    for (volume, precision) in [
        (true, NodePrecision::F64),
        (false, NodePrecision::F64),
        (false, NodePrecision::F32),
    ] {
        let o = DensityOptions {
            radius: r,
            cells: CellSpec::Size(cell),
            tolerance: 1e-2,
            volume,
            precision,
            ..DensityOptions::default()
        };
        let bake = bake_ball(radius, &o);
        let c = open(&bake);
        let map = DensityMapRef::new(&c).unwrap();
        assert_eq!(map.has_volume(), volume);
        let (min, h) = (
            bake.domain.min,
            bake.domain.extent()[0] / f64::from(bake.grid[0]),
        );
        // Points of the band, away from cell faces (the interpolant is only C0 across them).
        let b = radius + 2.0 * r;
        let inside_cell = |p: [f64; 3]| {
            (0..3).all(|a| {
                let f = ((p[a] - min[a]) / h).fract();
                f > 1e-3 && f < 1.0 - 1e-3
            })
        };
        let points: Vec<[f64; 3]> = uniform_points(&Aabb::new([-b; 3], [b; 3]), 4_000, 11)
            .into_iter()
            .filter(|&p| sphere(p) > -r && sphere(p) < 2.0 * r && inside_cell(p))
            .take(60)
            .collect();
        assert_eq!(points.len(), 60);
        for p in points {
            let s = map.sample(&Point3::from(p));
            assert!(s.in_band);
            let eps = 1e-6;
            for a in 0..3 {
                let (mut lo, mut hi) = (p, p);
                lo[a] -= eps;
                hi[a] += eps;
                let (sl, sh) = (map.sample(&Point3::from(lo)), map.sample(&Point3::from(hi)));
                let fd_rho = (sh.rho - sl.rho) / (2.0 * eps);
                let fd_phi = (sh.phi - sl.phi) / (2.0 * eps);
                assert!(
                    (fd_rho - s.grad_rho[a]).abs() < 1e-3 * (1.0 + fd_rho.abs()),
                    "{precision:?}, volume {volume}: ρ axis {a} at {p:?}: {fd_rho} vs {}",
                    s.grad_rho[a]
                );
                assert!(
                    (fd_phi - s.grad_phi[a]).abs() < 1e-5,
                    "{precision:?}, volume {volume}: Φ axis {a} at {p:?}: {fd_phi} vs {}",
                    s.grad_phi[a]
                );
                if volume {
                    let fd_v = (sh.volume - sl.volume) / (2.0 * eps);
                    assert!(
                        (fd_v - s.grad_volume[a]).abs() < 1e-3 * (1.0 + fd_v.abs()),
                        "volume axis {a} at {p:?}: {fd_v} vs {}",
                        s.grad_volume[a]
                    );
                }
            }
            // Φ is the distance: its gradient has unit length.
            assert!(
                (s.grad_phi.norm() - 1.0).abs() < 5e-2,
                "|∇Φ| = {} at {p:?}",
                s.grad_phi.norm()
            );
            // The density-only and Φ-only lookups agree with the full one.
            assert_eq!(map.density(&Point3::from(p)), s.rho);
            assert_eq!(map.phi(&Point3::from(p)), Some(s.phi));
        }
    }
}

#[test]
fn bakes_are_deterministic_across_thread_counts() {
    let o = DensityOptions {
        radius: 0.1,
        cells: CellSpec::Size(0.1),
        tolerance: 1e-2,
        ..DensityOptions::default()
    };
    let bake = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let b = bake_ball(0.5, &o);
                b.with_writer(&Manifest::new("density-map"), |w| w.to_bytes())
                    .unwrap()
            })
    };
    assert_eq!(bake(1), bake(2));
}
