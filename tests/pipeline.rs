//! Bake → file → runtime: an analytic shape baked by `seam-bake`, written, mapped and queried
//! by `seam-runtime`, checked against the exact signed distance.

use nalgebra::Point3;
use proptest::prelude::*;
use seam_bake::grid::{Precision, bake_dense_grid};
use seam_bake::shapes::Shape;
use seam_formats::{Container, SectionOptions};
use seam_runtime::dense_grid::DenseGridField;

fn bake_to_file(
    shape: Shape,
    cells: u32,
    options: SectionOptions,
    dir: &std::path::Path,
) -> std::path::PathBuf {
    let grid = bake_dense_grid(
        &|p| shape.distance(p),
        shape.bounds().padded(0.1),
        cells,
        Precision::F64,
    )
    .unwrap();
    let path = dir.join(format!("{}-{cells}.seam", shape.name()));
    grid.writer(
        &grid.manifest(&shape.source_name(), shape.parameters()),
        options,
    )
    .unwrap()
    .write_atomic(&path)
    .unwrap();
    path
}

/// Largest error of the trilinear field against the exact distance over a fixed set of
/// points, and the grid spacing.
fn max_error(shape: Shape, path: &std::path::Path) -> (f64, f64) {
    let c = Container::open(path).unwrap();
    c.verify().unwrap();
    let field = DenseGridField::from_container(&c).unwrap();
    let d = field.domain();
    let h = seam_formats::dense_grid::DenseGrid::new(&c)
        .unwrap()
        .spacing()[0];
    let mut worst: f64 = 0.0;
    let n = 23;
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                let t = [i, j, k].map(|v| (f64::from(v) + 0.37) / f64::from(n));
                let p = [0, 1, 2].map(|a| d.min[a] + t[a] * (d.max[a] - d.min[a]));
                let v = field.value(&Point3::from(p)).unwrap();
                worst = worst.max((v - shape.distance(p)).abs());
            }
        }
    }
    (worst, h)
}

#[test]
fn baked_grids_converge_to_the_exact_distance() {
    let dir = tempfile::tempdir().unwrap();
    for shape in [Shape::sphere(), Shape::torus(), Shape::cuboid()] {
        let (coarse, h) = max_error(
            shape,
            &bake_to_file(shape, 16, SectionOptions::RAW, dir.path()),
        );
        let (fine, _) = max_error(
            shape,
            &bake_to_file(shape, 64, SectionOptions::ZSTD, dir.path()),
        );
        // The distance is 1-Lipschitz, so trilinear interpolation errs by at most about the
        // spacing, even across the kinks of the box and the medial axes.
        assert!(
            coarse < h,
            "{}: error {coarse} at spacing {h}",
            shape.name()
        );
        assert!(
            fine < coarse / 3.0,
            "{}: {coarse} → {fine} at 4× the resolution",
            shape.name()
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// Near the torus' tube, where the distance is smooth, the trilinear field has the
    /// second-order accuracy its theory predicts: |error| ≤ h²/8 · Σ|∂²f| with |∂²f| ≤ 1/s for
    /// a point at distance s from the tube's centre line.
    #[test]
    fn smooth_region_error_is_second_order(
        u in 0.0f64..std::f64::consts::TAU, v in 0.0f64..std::f64::consts::TAU, s in 0.12f64..0.29,
    ) {
        static FILE: std::sync::OnceLock<(tempfile::TempDir, std::path::PathBuf)> = std::sync::OnceLock::new();
        let (_, path) = FILE.get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let p = bake_to_file(Shape::torus(), 96, SectionOptions::RAW, dir.path());
            (dir, p)
        });
        let c = Container::open(path).unwrap();
        let field = DenseGridField::from_container(&c).unwrap();
        let h = seam_formats::dense_grid::DenseGrid::new(&c).unwrap().spacing();
        let r = 0.6 + s * v.cos();
        let p = [r * u.cos(), r * u.sin(), s * v.sin()];
        let exact = Shape::torus().distance(p);
        let got = field.value(&Point3::from(p)).unwrap();
        // Curvature of the level sets: 1/s across the tube and 1/r around the ring. A cell
        // reaches h·√3/2 closer to the centre line, so bound with s − h.
        let k = 2.0 / (s - h[0]) + 1.0 / (r - s);
        let bound = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]) / 8.0 * k;
        prop_assert!((got - exact).abs() <= bound, "error {} > bound {bound}", (got - exact).abs());
    }
}
