//! hp-adaptive SDFs (thesis chapter 5) against exact references: analytic shapes, exact
//! polynomials, the exact mesh distance, finite differences, and the bad meshes of
//! ../shared/assets/meshes.

use nalgebra::Point3;
use seam_bake::distance::{MeshDistance, SignMode};
use seam_bake::hp_fit::{ErrorEstimate, HpOptions, SignedDistance};
use seam_bake::mesh::TriangleMesh;
use seam_bake::quadrature::GaussLegendre;
use seam_bake::sdf_bake::{self, Precision, SdfBakeError, SdfBakeOptions, uniform_points};
use seam_bake::shapes::Shape;
use seam_formats::hp_sdf::FrameMap;
use seam_formats::{Aabb, Container};
use seam_runtime::sdf::HpSdfRef;
use seam_tests::{hp_bytes, rms_options, shared_meshes};

/// RMS and max error of `field` against `exact` on `n` uniform points of `domain`.
fn errors(
    sdf: &HpSdfRef<'_>,
    exact: &dyn Fn([f64; 3]) -> f64,
    domain: &Aabb,
    n: usize,
) -> (f64, f64) {
    let pts = uniform_points(domain, n, 42);
    let (mut se, mut max) = (0.0, 0.0f64);
    for p in &pts {
        let e = sdf.distance(&Point3::from(*p)) - exact(*p);
        se += e * e;
        max = max.max(e.abs());
    }
    ((se / n as f64).sqrt(), max)
}

/// Bakes `exact` on `domain` with `o` (f64) and measures it on 20,000 uniform points: the
/// field, its true RMS and max error, and the RMS its error estimate implies.
fn bake_and_measure(
    exact: &(dyn Fn([f64; 3]) -> f64 + Sync),
    domain: Aabb,
    o: &HpOptions,
) -> (seam_bake::hp_fit::HpField, f64, f64, f64) {
    let (bytes, field) = hp_bytes(&exact, domain, o, Precision::F64);
    let c = Container::from_bytes(&bytes).unwrap();
    let sdf = HpSdfRef::new(&c).unwrap();
    let (rms, max) = errors(&sdf, exact, &domain, 20_000);
    let ext = domain.extent();
    let est = (field.stats.unweighted_error / (ext[0] * ext[1] * ext[2])).sqrt();
    (field, rms, max, est)
}

#[test]
fn quadratics_are_reproduced_exactly() {
    // The quadrature is exact for polynomial fits, so a quadratic is represented exactly. Eq. 5.6
    // cannot know that the degree-2 terms are not an error: it raises the degree once, after
    // which the new top-degree coefficients vanish and the estimate is zero.
    let f = |p: [f64; 3]| 0.3 + p[0] - 2.0 * p[1] * p[2] + 0.5 * p[2] * p[2] - p[0] * p[1];
    let domain = Aabb::new([-1.0, -0.5, 0.0], [1.0, 0.5, 0.8]);
    let (bytes, field) = hp_bytes(&f, domain, &rms_options(1e-9, &domain), Precision::F64);
    assert!(
        field.stats.estimated_error < 1e-24,
        "{:?}",
        field.stats.estimated_error
    );
    assert_eq!(field.stats.h_refinements, 0);
    let c = Container::from_bytes(&bytes).unwrap();
    let sdf = HpSdfRef::new(&c).unwrap();
    for p in uniform_points(&domain, 2000, 1) {
        let (d, g) = sdf.distance_and_gradient(&Point3::from(p));
        assert!((d - f(p)).abs() < 1e-12, "{p:?}");
        let exact = [1.0 - p[1], -2.0 * p[2] - p[0], -2.0 * p[1] + p[2]];
        for a in 0..3 {
            assert!((g[a] - exact[a]).abs() < 1e-10, "gradient at {p:?}");
        }
    }
}

#[test]
fn analytic_shapes_meet_their_rms_tolerance() {
    let target = 2e-3;
    for shape in [
        Shape::sphere(),
        Shape::torus(),
        Shape::cuboid(),
        Shape::capsule(),
    ] {
        let b = shape.bounds();
        let domain = Aabb::new(b.min.map(|v| v - 0.2), b.max.map(|v| v + 0.2));
        let exact = |p: [f64; 3]| shape.distance(p);
        let (_, rms, max, est) = bake_and_measure(&exact, domain, &rms_options(target, &domain));
        assert!(est <= target * 1.0001, "{}: estimate {est}", shape.name());
        // The estimate is that of the degree p−1 embedding (Eq. 5.6): for these smooth-or-kinked
        // fields it bounds the true RMS error within a small factor.
        assert!(
            rms <= 1.5 * target,
            "{}: RMS {rms} for target {target}",
            shape.name()
        );
        assert!(max <= 25.0 * target, "{}: max {max}", shape.name());
    }
}

#[test]
fn the_residual_estimate_is_the_exact_l2_error_of_a_fit() {
    // A cubic on one cell, fitted with degree 2 and not refined (the target is above the
    // error): the residual estimate must equal ∫(Φ − field)², which a Gauss rule of 8 points
    // per axis integrates exactly (degree 6) from the runtime's own evaluation of the field.
    let f = |p: [f64; 3]| {
        0.2 + p[0] * p[1] * p[2] - 0.7 * p[0].powi(3) + 0.4 * p[1] * p[1] * p[2] + p[2] * p[0]
    };
    let domain = Aabb::new([-0.3, 0.1, -1.0], [0.9, 0.6, 0.2]);
    // Without and with the degree truncation, which then drops shells (their energy is added
    // to the estimate): the estimate must stay the field's error.
    for truncation in [1.0, 0.5] {
        let o = HpOptions {
            base_grid: [1, 1, 1],
            estimate: ErrorEstimate::Residual,
            tolerance: 1.0,
            truncation,
            ..rms_options(1.0, &domain)
        };
        let (bytes, field) = hp_bytes(&f, domain, &o, Precision::F64);
        assert_eq!(field.stats.iterations, 0);
        let expected = if truncation < 1.0 { 1 } else { 10 };
        assert_eq!(field.coeffs.len(), expected, "truncation {truncation}");
        check_residual(&f, domain, &bytes, field.stats.unweighted_error);
    }
}

/// The residual `estimate` of the one-cell field in `bytes` against ∫(f − field)² by an
/// 8-point rule per axis (exact for a cubic against a quadratic).
fn check_residual(f: &dyn Fn([f64; 3]) -> f64, domain: Aabb, bytes: &[u8], est: f64) {
    let c = Container::from_bytes(bytes).unwrap();
    let sdf = HpSdfRef::new(&c).unwrap();
    let g = GaussLegendre::new(8);
    let ext = domain.extent();
    let mut exact = 0.0;
    for (k, wk) in g.nodes.iter().zip(&g.weights) {
        for (j, wj) in g.nodes.iter().zip(&g.weights) {
            for (i, wi) in g.nodes.iter().zip(&g.weights) {
                let t = [*i, *j, *k];
                let p = [0, 1, 2].map(|a| domain.min[a] + 0.5 * (t[a] + 1.0) * ext[a]);
                let e = sdf.distance(&Point3::from(p)) - f(p);
                exact += wi * wj * wk * e * e;
            }
        }
    }
    exact *= ext[0] * ext[1] * ext[2] / 8.0;
    assert!(exact > 1e-4, "the cubic terms are an error: {exact}");
    assert!(
        (est - exact).abs() < 1e-10 * exact,
        "estimate {est}, exact {exact}"
    );
}

#[test]
fn with_the_residual_estimate_the_rms_target_is_the_rms_error() {
    // Eq. 5.6 estimates what the last degree added; the residual estimates the error itself,
    // so the true RMS error of the field lands close to the target from either side.
    let target = 1e-3;
    for shape in [Shape::sphere(), Shape::torus(), Shape::capsule()] {
        let b = shape.bounds();
        let domain = Aabb::new(b.min.map(|v| v - 0.2), b.max.map(|v| v + 0.2));
        let exact = |p: [f64; 3]| shape.distance(p);
        let o = HpOptions {
            estimate: ErrorEstimate::Residual,
            alpha: 1.5,
            ..rms_options(target, &domain)
        };
        let (field, rms, _, est) = bake_and_measure(&exact, domain, &o);
        println!(
            "{}: estimate {est:.3e}, true RMS {rms:.3e}, {} coefficients",
            shape.name(),
            field.coeffs.len()
        );
        assert!(est <= target * 1.0001, "{}: estimate {est}", shape.name());
        assert!(
            (0.6 * target..=1.2 * target).contains(&rms),
            "{}: RMS {rms} for target {target}",
            shape.name()
        );
    }
}

#[test]
fn gradients_match_finite_differences_of_the_exact_distance() {
    let shape = Shape::torus();
    let b = shape.bounds();
    let domain = Aabb::new(b.min.map(|v| v - 0.2), b.max.map(|v| v + 0.2));
    let exact = |p: [f64; 3]| shape.distance(p);
    let (bytes, _) = hp_bytes(&exact, domain, &rms_options(1e-4, &domain), Precision::F64);
    let c = Container::from_bytes(&bytes).unwrap();
    let sdf = HpSdfRef::new(&c).unwrap();
    let mut errs = Vec::new();
    for p in uniform_points(&domain, 3000, 5) {
        // Away from the medial axes (the tube's centre circle and the z axis), the exact
        // distance is smooth.
        let ring = ((p[0] * p[0] + p[1] * p[1]).sqrt() - 0.6).hypot(p[2]);
        if ring < 0.1 || (p[0] * p[0] + p[1] * p[1]).sqrt() < 0.2 {
            continue;
        }
        let h = 1e-6;
        let fd: Vec<f64> = (0..3)
            .map(|a| {
                let (mut lo, mut hi) = (p, p);
                lo[a] -= h;
                hi[a] += h;
                (exact(hi) - exact(lo)) / (2.0 * h)
            })
            .collect();
        let (_, g) = sdf.distance_and_gradient(&Point3::from(p));
        errs.push(
            ((g[0] - fd[0]).powi(2) + (g[1] - fd[1]).powi(2) + (g[2] - fd[2]).powi(2)).sqrt(),
        );
    }
    assert!(errs.len() > 1000);
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    let max = errs.iter().copied().fold(0.0, f64::max);
    // The value error is 1e-4 RMS; the gradient of a piecewise polynomial is about one order
    // less accurate, and worst in cells that a medial axis crosses.
    assert!(
        rms < 5e-3 && max < 5e-2,
        "gradient error RMS {rms}, max {max}"
    );
}

#[test]
fn outside_the_domain_the_answer_is_continuous_and_finite() {
    let shape = Shape::sphere();
    let domain = Aabb::new([-1.0; 3], [1.0; 3]);
    let exact = |p: [f64; 3]| shape.distance(p);
    let (bytes, _) = hp_bytes(&exact, domain, &rms_options(1e-3, &domain), Precision::F64);
    let c = Container::from_bytes(&bytes).unwrap();
    let sdf = HpSdfRef::new(&c).unwrap();
    for p in [[1.0 - 1e-12, 0.3, 0.2], [-1.0 + 1e-12, -0.1, 0.9]] {
        let inside = sdf.distance(&Point3::from(p));
        let mut q = p;
        q[0] += if p[0] > 0.0 { 2e-12 } else { -2e-12 };
        assert!((sdf.distance(&Point3::from(q)) - inside).abs() < 1e-9);
    }
    // Far away it grows like the distance to the box, and never becomes NaN.
    let far = sdf.distance(&Point3::new(11.0, 0.0, 0.0));
    assert!((far - (10.0 + sdf.distance(&Point3::new(1.0, 0.0, 0.0)))).abs() < 1e-9);
    for p in [
        [f64::NAN, 0.0, 0.0],
        [f64::INFINITY, 1.0, 2.0],
        [-1e300, 1e300, 0.0],
    ] {
        let (d, g) = sdf.distance_and_gradient(&Point3::from(p));
        assert!(
            !d.is_nan() && g.iter().all(|v| !v.is_nan()),
            "{p:?} → {d} {g:?}"
        );
    }
}

#[test]
fn single_precision_costs_little_accuracy() {
    let shape = Shape::torus();
    let domain = Aabb::new([-1.1, -1.1, -0.5], [1.1, 1.1, 0.5]);
    let exact = |p: [f64; 3]| shape.distance(p);
    let opts = rms_options(3e-4, &domain);
    let (b64, _) = hp_bytes(&exact, domain, &opts, Precision::F64);
    let (b32, _) = hp_bytes(&exact, domain, &opts, Precision::F32);
    assert!(b32.len() < b64.len() * 6 / 10);
    let (c64, c32) = (
        Container::from_bytes(&b64).unwrap(),
        Container::from_bytes(&b32).unwrap(),
    );
    let (s64, s32) = (HpSdfRef::new(&c64).unwrap(), HpSdfRef::new(&c32).unwrap());
    let (r64, _) = errors(&s64, &exact, &domain, 10_000);
    let (r32, _) = errors(&s32, &exact, &domain, 10_000);
    assert!((r32 - r64).abs() < 1e-6, "f64 RMS {r64}, f32 RMS {r32}");
}

/// Quantized coefficients: far fewer bytes than f32, the RMS error up by about the 0.5 % the
/// noise level implies, and the runtime's integer evaluation equal to the f64 evaluation of the
/// decoded coefficients (value and gradient).
#[test]
fn quantized_coefficients_cost_little_accuracy_in_much_less_memory() {
    use seam_formats::hp_sdf::{Coeffs, HpSdfView, LEAF_BIT, QuantizedLeaf, unpack_leaf};
    for shape in [Shape::sphere(), Shape::torus(), Shape::capsule()] {
        let b = shape.bounds();
        let domain = Aabb::new(b.min.map(|v| v - 0.2), b.max.map(|v| v + 0.2));
        let exact = |p: [f64; 3]| shape.distance(p);
        let o = HpOptions {
            estimate: ErrorEstimate::Residual,
            alpha: 1.5,
            truncation: 0.7,
            ..rms_options(2e-4, &domain)
        };
        let (b32, field) = hp_bytes(&exact, domain, &o, Precision::F32);
        let write = |field: &seam_bake::hp_fit::HpField, precision| {
            sdf_bake::with_writer(
                field,
                FrameMap::IDENTITY,
                FrameMap::IDENTITY,
                precision,
                &seam_formats::Manifest::new("hp-sdf"),
                |w| w.to_bytes(),
            )
            .unwrap()
        };
        let bq = write(&field, Precision::Quantized);
        let (c32, cq) = (
            Container::from_bytes(&b32).unwrap(),
            Container::from_bytes(&bq).unwrap(),
        );
        let (s32, sq) = (HpSdfRef::new(&c32).unwrap(), HpSdfRef::new(&cq).unwrap());
        let (r32, _) = errors(&s32, &exact, &domain, 20_000);
        let (rq, _) = errors(&sq, &exact, &domain, 20_000);
        let ratio = sq.coefficient_bytes() as f64 / s32.coefficient_bytes() as f64;
        println!(
            "{}: {} leaves, coefficient bytes f32 {} → quantized {} ({ratio:.2}), RMS {r32:.4e} → {rq:.4e} ({:+.2} %)",
            shape.name(),
            field.leaf_count(),
            s32.coefficient_bytes(),
            sq.coefficient_bytes(),
            100.0 * (rq / r32 - 1.0)
        );
        assert_eq!(sq.coefficient_count(), field.coeffs.len());
        assert!(ratio < 0.5, "{}: quantized/f32 bytes {ratio}", shape.name());
        assert!(
            rq > r32 * 0.999 && rq < r32 * 1.02,
            "{}: RMS {r32} → {rq}",
            shape.name()
        );
        // The decoded coefficients as an f64 field give the same values and gradients.
        let view = HpSdfView::new(&cq).unwrap();
        let Coeffs::Quantized(qbytes) = view.coeffs() else {
            panic!("not quantized")
        };
        let mut decoded = field.clone();
        for (node, qnode) in field.nodes.iter().zip(view.nodes()) {
            if node & LEAF_BIT != 0 {
                let (offset, degree) = unpack_leaf(*node);
                let leaf = QuantizedLeaf::parse(qbytes, unpack_leaf(*qnode).0, degree).unwrap();
                let c = leaf.coefficients();
                decoded.coeffs[offset as usize..offset as usize + c.len()].copy_from_slice(&c);
            }
        }
        assert_ne!(decoded.coeffs, field.coeffs);
        let cd = Container::from_bytes(&write(&decoded, Precision::F64)).unwrap();
        let sd = HpSdfRef::new(&cd).unwrap();
        for p in uniform_points(&domain, 2000, 9) {
            let p = Point3::from(p);
            let ((fq, gq), (fd, gd)) = (sq.distance_and_gradient(&p), sd.distance_and_gradient(&p));
            assert!((fq - fd).abs() < 1e-12, "{fq} vs {fd}");
            assert!((gq - gd).norm() < 1e-9, "{gq} vs {gd}");
            assert_eq!(sq.distance(&p), fq);
        }
    }
}

#[test]
fn bakes_are_deterministic_across_thread_counts() {
    let shape = Shape::torus();
    let domain = Aabb::new([-1.1, -1.1, -0.5], [1.1, 1.1, 0.5]);
    let exact = |p: [f64; 3]| shape.distance(p);
    let bake = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        // With the degree truncation and the residual estimate (α = 1.5) of the command line's
        // default, and with the thesis' estimate (α = 8).
        [
            (ErrorEstimate::Residual, 1.5),
            (ErrorEstimate::TopShell, 8.0),
        ]
        .map(|(estimate, alpha)| {
            let o = HpOptions {
                truncation: 0.7,
                estimate,
                alpha,
                ..rms_options(1e-3, &domain)
            };
            let (bytes, field) = pool.install(|| hp_bytes(&exact, domain, &o, Precision::F64));
            let quantized = sdf_bake::with_writer(
                &field,
                FrameMap::IDENTITY,
                FrameMap::IDENTITY,
                Precision::Quantized,
                &seam_formats::Manifest::new("hp-sdf"),
                |w| w.to_bytes(),
            )
            .unwrap();
            (bytes, quantized)
        })
    };
    let one = bake(1);
    assert_ne!(one[0], one[1]);
    assert_eq!(one, bake(2));
    assert_eq!(one, bake(3));
}

#[test]
fn continuity_post_process_reduces_jumps() {
    let shape = Shape::torus();
    let domain = Aabb::new([-1.1, -1.1, -0.5], [1.1, 1.1, 0.5]);
    let exact = |p: [f64; 3]| shape.distance(p);
    let (_, mut field) = hp_bytes(&exact, domain, &rms_options(3e-3, &domain), Precision::F64);
    let before = field.coeffs.clone();
    let r = seam_bake::continuity::enforce(&mut field, 3.0).unwrap();
    assert!(r.interfaces > field.leaf_count(), "{r:?}");
    assert!(r.jump_after < 0.5 * r.jump_before, "{r:?}");
    assert!(r.change < 3e-3, "{r:?}");
    // A larger β keeps the field closer to the original.
    let mut stiff = field.clone();
    stiff.coeffs = before;
    let r2 = seam_bake::continuity::enforce(&mut stiff, 300.0).unwrap();
    assert!(
        r2.change < r.change && r2.jump_after > r.jump_after,
        "{r:?} {r2:?}"
    );
}

fn load_normalized(dir: &std::path::Path, name: &str) -> TriangleMesh {
    let mut m = TriangleMesh::load(dir.join(name)).unwrap();
    let n = sdf_bake::normalization(&m.bounds().unwrap());
    m.transform(n.scale, n.translation);
    m
}

#[test]
fn mesh_fields_match_the_exact_distance() {
    let Some(dir) = shared_meshes() else { return };
    let mesh = load_normalized(&dir, "spot.obj");
    let exact = MeshDistance::new(&mesh, SignMode::PseudoNormal);
    // The hierarchy agrees with brute force on a few points.
    for p in uniform_points(&Aabb::new([-1.0; 3], [1.0; 3]), 20, 3) {
        let brute = (0..mesh.triangles.len())
            .map(|t| {
                let [a, b, c] = mesh.corners(t).unwrap();
                let (q, _) = seam_bake::distance::closest_point_on_triangle(p, a, b, c);
                ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        assert!((exact.unsigned_distance(p) - brute).abs() < 1e-12);
    }
    let b = mesh.bounds().unwrap();
    let domain = Aabb::new(b.min.map(|v| v - 0.1), b.max.map(|v| v + 0.1));
    let target = 2e-3;
    let (bytes, _) = hp_bytes(
        &exact,
        domain,
        &rms_options(target, &domain),
        Precision::F64,
    );
    let c = Container::from_bytes(&bytes).unwrap();
    let sdf = HpSdfRef::new(&c).unwrap();
    let (rms, max) = errors(&sdf, &|p| exact.distance(p), &domain, 5000);
    assert!(rms < 1.5 * target, "RMS {rms}");
    assert!(max < 0.05, "max {max}");
}

#[test]
fn bad_meshes_are_refused_or_baked_with_winding_numbers() {
    let Some(dir) = shared_meshes() else { return };
    let quick = SdfBakeOptions {
        hp: HpOptions {
            tolerance: 1e-3,
            base_grid: [4, 4, 4],
            ..HpOptions::default()
        },
        verify_samples: 0,
        ..SdfBakeOptions::default()
    };
    for (name, expect) in [
        ("teapot.obj", "1036 boundary edges"),
        ("suzanne.obj", "1 non-manifold edges"),
        ("bunny-scan-open.obj", "223 boundary edges"),
    ] {
        let mesh = TriangleMesh::load(dir.join(name)).unwrap();
        match sdf_bake::bake_mesh(mesh.clone(), &quick, &mut |_| {}) {
            Err(SdfBakeError::InvalidMesh(r)) => {
                let text = r.errors().join("\n");
                assert!(text.contains(expect), "{name}: {text}");
            }
            other => panic!(
                "{name}: expected an invalid-mesh error, got {:?}",
                other.map(|b| b.field.leaf_count())
            ),
        }
        let winding = SdfBakeOptions {
            sign: SignMode::Winding,
            ..quick.clone()
        };
        let baked = sdf_bake::bake_mesh(mesh, &winding, &mut |_| {}).unwrap();
        assert!(baked.field.leaf_count() > 0);
    }
}

#[test]
fn winding_numbers_give_the_scan_with_holes_the_closed_bunnys_sign() {
    let Some(dir) = shared_meshes() else { return };
    // The open scan and the closed bunny are the same shape at different scales; normalized,
    // they coincide, so the closed mesh's exact sign is a reference for the open one's.
    let open = load_normalized(&dir, "bunny-scan-open.obj");
    let closed = load_normalized(&dir, "bunny.obj");
    let winding = MeshDistance::new(&open, SignMode::Winding);
    let reference = MeshDistance::new(&closed, SignMode::PseudoNormal);
    let domain = Aabb::new([-1.1; 3], [1.1; 3]);
    let (mut wrong, mut counted) = (0, 0);
    for p in uniform_points(&domain, 4000, 9) {
        let r = reference.distance(p);
        if r.abs() < 0.02 {
            continue; // the two surfaces differ slightly; compare away from them
        }
        counted += 1;
        if (winding.distance(p) < 0.0) != (r < 0.0) {
            wrong += 1;
        }
    }
    let rate = wrong as f64 / counted as f64;
    println!(
        "winding sign errors on the open scan: {wrong} of {counted} ({:.3} %)",
        100.0 * rate
    );
    assert!(rate < 0.005, "{wrong} of {counted} signs differ");
    // The pseudo-normal sign of the open mesh, for comparison, is allowed to be worse.
    let pn = MeshDistance::new(&open, SignMode::PseudoNormal);
    let pn_wrong = uniform_points(&domain, 4000, 9)
        .iter()
        .filter(|p| {
            let r = reference.distance(**p);
            r.abs() >= 0.02 && (pn.distance(**p) < 0.0) != (r < 0.0)
        })
        .count();
    println!("pseudo-normal sign errors on the open scan: {pn_wrong} of {counted}");
}

#[test]
fn degree_truncation_keeps_the_true_error_with_fewer_coefficients() {
    // The box and the capsule have kinks (their medial axes), where refinement splits cells
    // and hands their degree down: truncation lowers those degrees again. Against the plain
    // construction at the same target, the true RMS error stays within 1.5 × the target and
    // the field gets smaller.
    let target = 1e-3;
    for shape in [Shape::cuboid(), Shape::capsule()] {
        let b = shape.bounds();
        let domain = Aabb::new(b.min.map(|v| v - 0.2), b.max.map(|v| v + 0.2));
        let exact = |p: [f64; 3]| shape.distance(p);
        let mut results = Vec::new();
        for truncation in [1.0, 0.7] {
            let o = HpOptions {
                truncation,
                ..rms_options(target, &domain)
            };
            let (field, rms, _, est) = bake_and_measure(&exact, domain, &o);
            assert!(est <= target * 1.0001, "{}: estimate {est}", shape.name());
            assert!(rms <= 1.5 * target, "{}: RMS {rms}", shape.name());
            results.push((field.coeffs.len(), rms));
        }
        let [(plain, rms_plain), (cut, rms_cut)] = results[..] else {
            unreachable!()
        };
        println!(
            "{}: {plain} coefficients (RMS {rms_plain:.3e}) -> {cut} with truncation (RMS {rms_cut:.3e})",
            shape.name()
        );
        assert!(
            (cut as f64) < 0.9 * plain as f64,
            "{}: {plain} -> {cut} coefficients",
            shape.name()
        );
    }
}
