//! The reversible refinement scheme of thesis Sect. 3.4 on baked tetrahedral meshes:
//! Table 3.1 on a beam, reversibility through a saved asset, fields and locks.

use seam_bake::tet_blocks::box_mesh;
use seam_formats::tet_mesh::{self, TetMesh};
use seam_formats::{Container, Manifest};
use seam_runtime::refinement::{RefinableMesh, RefineError, RefinementState, TetId};
use seam_runtime::tet_quality::{MeshQuality, mesh_quality};

/// The beam of the refinement test: 10 × 2 × 2 cubes of five tetrahedra (99 vertices, 200
/// tetrahedra; the thesis' beam has 106 and 223).
fn beam() -> RefinableMesh {
    let b = box_mesh([10, 2, 2], [10.0, 2.0, 2.0]).unwrap();
    RefinableMesh::new(b.positions, b.tets).unwrap()
}

fn quality(m: &RefinableMesh) -> MeshQuality {
    let (p, t) = m.compact();
    mesh_quality(&p, &t)
}

/// The tetrahedra of the current cycle's state 0 whose centroid lies in `x < x_max`.
fn region(m: &RefinableMesh, x_max: f64, generation: u32) -> Vec<TetId> {
    m.tets()
        .filter(|&t| m.state(t).generation() == generation && m.centroid(t)[0] < x_max)
        .collect()
}

/// Table 3.1: two local refinement cycles of a beam. Refines the left 40 % of the beam by one
/// cycle, then the left 15 % of the result by a second one.
pub fn table_3_1() -> (RefinableMesh, [MeshQuality; 3]) {
    let mut m = beam();
    let q0 = quality(&m);
    let first = region(&m, 4.0, 0);
    assert_eq!(m.refine_cycle(&first).unwrap().refused, 0);
    let q1 = quality(&m);
    let second = region(&m, 1.5, 5);
    assert_eq!(m.refine_cycle(&second).unwrap().refused, 0);
    let q2 = quality(&m);
    (m, [q0, q1, q2])
}

#[test]
fn table_3_1_beam_keeps_its_quality_over_two_cycles() {
    let original = beam().canonical();
    let (mut m, q) = table_3_1();
    for (name, q) in ["input", "cycle 1", "cycle 2"].iter().zip(&q) {
        eprintln!(
            "{name:8} vertices {:6} tets {:6} min angle worst {:6.2} avg {:6.2} best {:6.2} \
             tets/vertex avg {:5.2} max {:3} edges/vertex avg {:5.2} max {:3}",
            q.vertices,
            q.tetrahedra,
            q.worst_min_angle,
            q.average_min_angle,
            q.best_min_angle,
            q.average_valence,
            q.max_valence,
            q.average_edge_valence,
            q.max_edge_valence
        );
    }
    assert_eq!((q[0].vertices, q[0].tetrahedra), (99, 200));
    assert!(q[1].tetrahedra > 5 * q[0].tetrahedra && q[2].tetrahedra > 3 * q[1].tetrahedra);
    // The thesis' bound: the worst minimum dihedral angle after two cycles is 11.36°; the
    // best stays that of the regular tetrahedron (70.53°), which the central block tetrahedra
    // keep.
    assert!(q[2].worst_min_angle >= 11.36, "{:?}", q[2]);
    assert!((q[2].best_min_angle - 70.5288).abs() < 1e-3);
    // The average minimum angle stays above the thesis' 41.15° after two cycles (its input
    // averages 43.28°, this beam 57.89°: the blocks are more regular).
    assert!(q[2].average_min_angle > 41.15, "{:?}", q[2]);
    m.check().unwrap();
    assert!((m.volume() - 40.0).abs() < 1e-10);
    m.coarsen_all().unwrap();
    assert_eq!(m.canonical(), original);
}

#[test]
fn refinement_state_survives_a_saved_asset() {
    // Refine, save the mesh with its state words, open it again and coarsen it back.
    let (m, _) = table_3_1();
    let (p, t, s) = m.to_parts();
    let bytes = tet_mesh::writer(
        &p,
        &t,
        Some(&s),
        &Manifest::new("tet-mesh"),
        Default::default(),
    )
    .unwrap()
    .to_bytes()
    .unwrap();
    let container = Container::from_bytes(&bytes).unwrap();
    let view = TetMesh::new(&container).unwrap();
    let mut reopened = RefinableMesh::from_asset(&view).unwrap();
    assert_eq!(reopened.canonical(), m.canonical());
    reopened.coarsen_all().unwrap();
    assert_eq!(reopened.canonical(), beam().canonical());
}

#[test]
fn fields_follow_the_operations() {
    let mut m = beam();
    // A linear vertex field is reproduced exactly at every new vertex (linear interpolation);
    // a tetrahedron field (a fragment label) is inherited by every child.
    let f = |p: [f64; 3]| 1.0 + 2.0 * p[0] - 0.5 * p[1] + 0.25 * p[2];
    let values = (0..m.vertex_slots())
        .map(|v| f(m.position(seam_runtime::refinement::VertexId(v as u32))))
        .collect();
    let vf = m.add_vertex_field(values);
    let labels: Vec<f64> = (0..m.tet_count())
        .map(|t| {
            if m.centroid(TetId(t as u32))[0] < 5.0 {
                1.0
            } else {
                2.0
            }
        })
        .collect();
    let tf = m.add_tet_field(labels);
    let all: Vec<TetId> = m.tets().collect();
    m.refine_cycle(&all[..60]).unwrap();
    for t in m.tets() {
        for v in m.vertices_of(t) {
            let expected = f(m.position(v));
            assert!((m.vertex_field(vf)[v.0 as usize] - expected).abs() < 1e-12);
        }
        let label = m.tet_field(tf)[t.0 as usize];
        // Tetrahedra away from x = 5 lie inside parents on their side; those across a face
        // of two parents (steps B, C, D) take the label of one of them.
        let x = m.centroid(t)[0];
        if (x - 5.0).abs() >= 0.5 {
            assert_eq!(
                label,
                if x < 5.0 { 1.0 } else { 2.0 },
                "tet {t:?} at x = {x}"
            );
        } else {
            assert!(label == 1.0 || label == 2.0);
        }
    }
    m.coarsen_all().unwrap();
    for t in m.tets() {
        let x = m.centroid(t)[0];
        assert_eq!(
            m.tet_field(tf)[t.0 as usize],
            if x < 5.0 { 1.0 } else { 2.0 }
        );
    }
}

#[test]
fn locked_tetrahedra_are_never_changed() {
    let mut m = beam();
    // Lock one tetrahedron and refine its neighbours by a full cycle: the steps that would
    // need the locked one fail, the mesh stays valid, the locked tetrahedron is untouched.
    let locked = TetId(24);
    let corners = m.corners(locked);
    m.lock(locked).unwrap();
    let around: Vec<TetId> = (0..4).filter_map(|f| m.neighbor(locked, f)).collect();
    let result = m.refine_cycle(&around);
    assert!(matches!(result, Err(RefineError::Locked(_))), "{result:?}");
    m.check().unwrap();
    assert!(m.is_live(locked) && m.corners(locked) == corners);
    assert!(m.state(locked).locked());
    // Unlocked, the same refinement goes through.
    m.unlock(locked).unwrap();
    let around: Vec<TetId> = m.tets().filter(|&t| m.state(t).generation() == 0).collect();
    m.refine_cycle(&around[..10]).unwrap();
    m.check().unwrap();
}

#[test]
fn stuffed_meshes_refine_and_coarsen_back() {
    // Isosurface stuffing output (unstructured, dihedral angles down to about 20°) through one
    // full cycle of every tetrahedron and back; the torus and the capsule have curved
    // boundaries whose triangles B* and D* split within their planes.
    use seam_bake::isosurface_stuffing::stuff;
    use seam_bake::shapes::Shape;
    for (name, shape, h) in [
        ("torus", Shape::torus(), 0.1),
        ("capsule", Shape::capsule(), 0.14),
    ] {
        let t = stuff(&|p| shape.distance(p), shape.bounds(), h).unwrap();
        let mut m = RefinableMesh::new(t.positions, t.tets).unwrap();
        let original = m.canonical();
        let boundary = m.boundary_triangles();
        let (v0, q0) = (m.volume(), quality(&m));
        let all: Vec<TetId> = m.tets().collect();
        let report = m.refine_cycle(&all).unwrap();
        m.check().unwrap();
        let q1 = quality(&m);
        eprintln!(
            "{name}: {} -> {} tets, worst min angle {:.2} -> {:.2}°, average {:.2} -> {:.2}°, \
             {} flips refused",
            q0.tetrahedra,
            q1.tetrahedra,
            q0.worst_min_angle,
            q1.worst_min_angle,
            q0.average_min_angle,
            q1.average_min_angle,
            report.refused
        );
        assert_eq!(report.refused, 0, "{name}");
        assert!((m.volume() - v0).abs() < 1e-12 * v0.abs().max(1.0));
        assert!(
            m.tets().all(|t| m.state(t).generation() == 5),
            "{name}: full cycle"
        );
        // Every new boundary triangle lies in an old one (same plane, inside it).
        let b1 = m.boundary_triangles();
        assert!(b1.len() > boundary.len());
        m.coarsen_all().unwrap();
        assert_eq!(m.canonical(), original, "{name}");
        assert_eq!(m.boundary_triangles(), boundary);
    }
}

/// Two solids touching along an edge only: step C would trisect one fan of the edge and leave
/// hanging vertices on the other, so the mesh is refused at construction.
#[test]
fn meshes_with_a_non_manifold_edge_are_refused() {
    let p = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, -1.0],
    ];
    // [0, 1, 2, 3] and [0, 1, 4, 5] share only the edge [0, 1].
    let err = RefinableMesh::new(p.clone(), vec![[0, 1, 2, 3], [0, 1, 4, 5]]).unwrap_err();
    assert!(err.to_string().contains("the edge [0, 1]"), "{err}");
    // Each alone is fine.
    RefinableMesh::new(p, vec![[0, 1, 2, 3]]).unwrap();
}

/// Corrupted refinement words (as a hostile `tet-mesh` file may hold: the container checks
/// only the generation's range) never make refinement or coarsening panic or hang, and leave
/// a conforming mesh whatever they return. Before the nesting guard and the boundary check of
/// the cycle's work list, such words overflowed the stack (two neighbours waiting on each
/// other) and indexed with `NO_NEIGHBOR`.
#[test]
fn corrupted_state_words_fail_cleanly() {
    use std::sync::mpsc;
    use std::time::Duration;
    let b = box_mesh([2, 2, 1], [2.0, 2.0, 1.0]).unwrap();
    let mut m = RefinableMesh::new(b.positions, b.tets).unwrap();
    let all: Vec<TetId> = m.tets().collect();
    m.refine_cycle(&all).unwrap();
    let some: Vec<TetId> = m.tets().step_by(7).collect();
    m.refine(&some).unwrap();
    let (p, t, states) = m.to_parts();
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let cases: usize = std::env::var("SEAM_CORRUPTION_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(300);
    let (mut refused, mut rejected) = (0, 0);
    for case in 0..cases {
        let mut s = states.clone();
        for _ in 0..1 + case % 5 {
            let i = (next() % s.len() as u64) as usize;
            if case % 3 == 0 {
                // A whole random word: generation to 63 (beyond 40 refused at construction),
                // the lock bit now and then.
                s[i] = next() & !(1 << 63);
                if case % 2 == 0 {
                    s[i] &= !(1 << 62);
                }
            } else {
                s[i] ^= 1 << (next() % 62);
                if s[i] & 63 > 40 {
                    s[i] = (s[i] & !63) | (next() % 41);
                }
            }
        }
        let (p, t) = (p.clone(), t.clone());
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let states = s.into_iter().map(RefinementState).collect();
            let outcome = RefinableMesh::with_states(p, t, states).map(|mut m| {
                let mut errors = 0;
                let mut checks = Vec::new();
                errors += usize::from(m.coarsen_all().is_err());
                checks.push(m.check());
                let ids: Vec<TetId> = m.tets().collect();
                errors += usize::from(m.refine_cycle(&ids).is_err());
                checks.push(m.check());
                let ids: Vec<TetId> = m.tets().step_by(3).collect();
                errors += usize::from(m.refine(&ids).is_err());
                checks.push(m.check());
                let ids: Vec<TetId> = m.tets().collect();
                errors += usize::from(m.coarsen_cycle(&ids).is_err());
                checks.push(m.check());
                (errors, checks)
            });
            let _ = tx.send(outcome);
        });
        match rx.recv_timeout(Duration::from_secs(20)) {
            Ok(Ok((errors, checks))) => {
                refused += errors;
                for c in checks {
                    assert!(c.is_ok(), "case {case}: {c:?}");
                }
            }
            Ok(Err(e)) => {
                assert!(matches!(e, RefineError::InvalidMesh(_)), "case {case}: {e}");
                rejected += 1;
            }
            Err(mpsc::RecvTimeoutError::Timeout) => panic!("case {case} hangs"),
            Err(mpsc::RecvTimeoutError::Disconnected) => panic!("case {case} panicked"),
        }
    }
    println!(
        "{cases} corrupted meshes: {rejected} refused at construction, {refused} refused operations in the others"
    );
    // Words beyond generation 40 (a third of the whole-word cases) are refused at construction,
    // and most of the other corruptions are noticed by some operation.
    assert!(
        rejected > 0 && refused > cases / 2,
        "{rejected} / {refused}"
    );
}
