//! Mesh validation before baking.
//!
//! The exact signed distance with angle-weighted pseudo-normals (Bærentzen & Aanæs 2005) is
//! correct only for closed, consistently and outward oriented 2-manifolds without degenerate
//! triangles. [`check`] finds every violation and reports counts with a few example indices,
//! so the user learns what is wrong and where.

use std::fmt;

use crate::mesh::TriangleMesh;

/// How many example indices a problem lists.
pub const EXAMPLES: usize = 5;

/// One kind of problem: how many, and the first few (vertex, triangle or edge) examples.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Problem {
    /// How many instances.
    pub count: usize,
    /// The first few, as text (`vertex 17`, `edge 3–9 (triangles 4, 8, 12)`).
    pub examples: Vec<String>,
}

impl Problem {
    fn add(&mut self, example: impl FnOnce() -> String) {
        self.count += 1;
        if self.examples.len() < EXAMPLES {
            self.examples.push(example());
        }
    }

    /// `true` when there is none.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }
}

/// Everything [`check`] found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MeshReport {
    /// Vertices in the file.
    pub vertices: usize,
    /// Triangles in the file.
    pub triangles: usize,
    /// Vertices with NaN or infinite coordinates.
    pub non_finite: Problem,
    /// Triangles of zero area (repeated or collinear corners).
    pub degenerate: Problem,
    /// Edges used by one triangle only: the surface is open.
    pub boundary_edges: Problem,
    /// Edges used by three or more triangles.
    pub non_manifold_edges: Problem,
    /// Edges whose two triangles traverse them in the same direction: inconsistent
    /// orientation.
    pub inconsistent_edges: Problem,
    /// Vertices no triangle uses (harmless; reported for information).
    pub unreferenced_vertices: Problem,
    /// Signed volume; negative means the mesh is oriented inward.
    pub signed_volume: f64,
}

impl MeshReport {
    /// `true` when the exact signed distance with pseudo-normals is well defined.
    pub fn is_closed_manifold(&self) -> bool {
        self.triangles > 0
            && self.non_finite.is_empty()
            && self.degenerate.is_empty()
            && self.boundary_edges.is_empty()
            && self.non_manifold_edges.is_empty()
            && self.inconsistent_edges.is_empty()
            && self.signed_volume > 0.0
    }

    /// `true` when the mesh can be used at all (robust sign modes included): it has
    /// triangles and only finite coordinates.
    pub fn is_usable(&self) -> bool {
        self.triangles > 0 && self.non_finite.is_empty()
    }

    /// The problems that make the mesh invalid for the pseudo-normal sign, one line each.
    pub fn errors(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.triangles == 0 {
            out.push("the mesh is empty (no triangles)".to_owned());
        }
        let mut item = |p: &Problem, what: &str| {
            if !p.is_empty() {
                out.push(format!(
                    "{} {what}, e.g. {}",
                    p.count,
                    p.examples.join("; ")
                ));
            }
        };
        item(
            &self.non_finite,
            "vertices with NaN or infinite coordinates",
        );
        item(&self.degenerate, "degenerate (zero-area) triangles");
        item(&self.boundary_edges, "boundary edges (the surface is open)");
        item(
            &self.non_manifold_edges,
            "non-manifold edges (shared by 3 or more triangles)",
        );
        item(
            &self.inconsistent_edges,
            "edges with inconsistent orientation",
        );
        if self.triangles > 0 && self.non_finite.is_empty() && self.signed_volume <= 0.0 {
            out.push(format!(
                "the mesh is oriented inward (signed volume {:.6e} ≤ 0): flip its triangles",
                self.signed_volume
            ));
        }
        out
    }
}

impl fmt::Display for MeshReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} vertices, {} triangles, signed volume {:.6e}",
            self.vertices, self.triangles, self.signed_volume
        )?;
        for e in self.errors() {
            writeln!(f, "  problem: {e}")?;
        }
        if !self.unreferenced_vertices.is_empty() {
            writeln!(
                f,
                "  note: {} unreferenced vertices (ignored), e.g. {}",
                self.unreferenced_vertices.count,
                self.unreferenced_vertices.examples.join("; ")
            )?;
        }
        Ok(())
    }
}

/// Validates `mesh`. Runs in `O(n log n)` for `n` triangles; indices are 0-based.
pub fn check(mesh: &TriangleMesh) -> MeshReport {
    let mut r = MeshReport {
        vertices: mesh.vertices.len(),
        triangles: mesh.triangles.len(),
        ..MeshReport::default()
    };
    for (i, p) in mesh.vertices.iter().enumerate() {
        if p.iter().any(|v| !v.is_finite()) {
            r.non_finite.add(|| format!("vertex {i} at {p:?}"));
        }
    }
    let mut used = vec![false; mesh.vertices.len()];
    let diag2 = mesh
        .bounds()
        .map(|b| (0..3).map(|a| (b.max[a] - b.min[a]).powi(2)).sum::<f64>())
        .unwrap_or(1.0);
    for (t, tri) in mesh.triangles.iter().enumerate() {
        for &v in tri {
            if let Some(u) = used.get_mut(v as usize) {
                *u = true;
            }
        }
        let Some(corners) = mesh.corners(t) else {
            continue;
        };
        if corners.iter().flatten().any(|v| !v.is_finite()) {
            // Already reported as non-finite vertices.
            continue;
        }
        let area2 = Some(corners).map_or(0.0, |[a, b, c]| {
            let u = [0, 1, 2].map(|k| b[k] - a[k]);
            let w = [0, 1, 2].map(|k| c[k] - a[k]);
            let n = [
                u[1] * w[2] - u[2] * w[1],
                u[2] * w[0] - u[0] * w[2],
                u[0] * w[1] - u[1] * w[0],
            ];
            n[0] * n[0] + n[1] * n[1] + n[2] * n[2]
        });
        // Twice the area is |n|; zero (up to round-off relative to the mesh size) is degenerate.
        // (NaN areas count as degenerate too.)
        if area2.is_nan() || area2 <= 1e-28 * diag2 * diag2 {
            r.degenerate.add(|| format!("triangle {t} {tri:?}"));
        }
    }
    for (i, u) in used.iter().enumerate() {
        if !u {
            r.unreferenced_vertices.add(|| format!("vertex {i}"));
        }
    }
    // Half-edges sorted by undirected edge: (low, high, triangle, forward?).
    let mut half: Vec<(u32, u32, u32, bool)> = Vec::with_capacity(3 * mesh.triangles.len());
    for (t, tri) in mesh.triangles.iter().enumerate() {
        // Triangles with a repeated index are degenerate and have no meaningful edges.
        if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
            continue;
        }
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            half.push((a.min(b), a.max(b), t as u32, a < b));
        }
    }
    half.sort_unstable();
    let mut i = 0;
    while i < half.len() {
        let mut j = i + 1;
        while j < half.len() && half[j].0 == half[i].0 && half[j].1 == half[i].1 {
            j += 1;
        }
        let group = &half[i..j];
        let (a, b) = (group[0].0, group[0].1);
        let tris = || {
            group
                .iter()
                .map(|h| h.2.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        match group.len() {
            1 => r
                .boundary_edges
                .add(|| format!("edge {a}–{b} (triangle {})", tris())),
            2 if group[0].3 == group[1].3 => r
                .inconsistent_edges
                .add(|| format!("edge {a}–{b} (triangles {})", tris())),
            2 => {}
            _ => r
                .non_manifold_edges
                .add(|| format!("edge {a}–{b} (triangles {})", tris())),
        }
        i = j;
    }
    r.signed_volume = mesh.signed_volume();
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> TriangleMesh {
        TriangleMesh {
            vertices: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        }
    }

    #[test]
    fn a_closed_tetrahedron_is_valid() {
        let r = check(&tetra());
        assert!(r.is_closed_manifold(), "{r}");
        assert!(r.errors().is_empty());
        assert!((r.signed_volume - 1.0 / 6.0).abs() < 1e-15);
    }

    #[test]
    fn every_problem_is_found() {
        let mut open = tetra();
        open.triangles.pop();
        let r = check(&open);
        assert_eq!(r.boundary_edges.count, 3);
        assert!(!r.is_closed_manifold());

        let mut flipped = tetra();
        flipped.triangles[3] = [1, 3, 2];
        let r = check(&flipped);
        assert_eq!(r.inconsistent_edges.count, 3, "{r}");

        let mut inward = tetra();
        for t in &mut inward.triangles {
            t.swap(1, 2);
        }
        let r = check(&inward);
        assert!(r.signed_volume < 0.0 && r.inconsistent_edges.is_empty());
        assert!(r.errors().iter().any(|e| e.contains("inward")));

        let mut fin = tetra();
        fin.vertices.push([0.5, 0.5, 0.5]);
        fin.triangles.push([0, 1, 4]);
        let r = check(&fin);
        assert_eq!(r.non_manifold_edges.count, 1);
        assert_eq!(
            r.non_manifold_edges.examples[0],
            "edge 0–1 (triangles 0, 1, 4)"
        );

        let mut bad = tetra();
        bad.vertices[3] = [f64::NAN, 0.0, 1.0];
        bad.vertices.push([9.0, 9.0, 9.0]);
        bad.triangles.push([0, 0, 1]);
        let r = check(&bad);
        assert_eq!(r.non_finite.count, 1);
        assert_eq!(r.degenerate.count, 1, "{r}");
        assert_eq!(r.unreferenced_vertices.count, 1);
        assert!(!r.is_usable());

        let empty = TriangleMesh::default();
        assert!(check(&empty).errors()[0].contains("empty"));
    }
}
