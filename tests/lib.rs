//! Helpers shared by Seam's cross-crate integration tests.
//!
//! The tests themselves are the `[[test]]` targets next to this file; run them with
//! `cargo test -p seam-tests`.

use std::path::PathBuf;

/// The shared test meshes (`../shared/assets/meshes` next to the repository), or `None` with a
/// printed notice when they are absent, so that a fresh clone still passes.
pub fn shared_meshes() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/assets/meshes");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "notice: {} is absent; skipping the tests that need the shared meshes",
            dir.display()
        );
        None
    }
}

/// Resident memory of this process in bytes (Linux `/proc/self/statm`), `None` elsewhere.
pub fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

/// Writes a raw container of one `f32` section with `len_bytes` bytes of zeros to `path`
/// (plus the manifest), through the normal atomic writer.
pub fn write_zero_container(path: &std::path::Path, len_bytes: usize) -> seam_formats::Result<u64> {
    use seam_formats::{AssetKind, ContainerWriter, Manifest, SectionOptions, Tag};
    let zeros = vec![0f32; len_bytes / 4];
    let mut w = ContainerWriter::new(AssetKind::Other(1000), (1, 0), &Manifest::new("blob"));
    w.add(Tag::new("blob"), &zeros, SectionOptions::RAW)?;
    w.write_atomic(path)
}

/// The README's Rust snippets, compiled as doctests so they cannot rot.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;

/// Container bytes of an hp-SDF built from `phi` on `domain` (field frame = query frame).
pub fn hp_bytes(
    phi: &dyn seam_bake::hp_fit::SignedDistance,
    domain: seam_formats::Aabb,
    options: &seam_bake::hp_fit::HpOptions,
    precision: seam_bake::sdf_bake::Precision,
) -> (Vec<u8>, seam_bake::hp_fit::HpField) {
    use seam_formats::hp_sdf::FrameMap;
    let field = seam_bake::hp_fit::build(phi, domain, options, &mut |_| {}).expect("build");
    let bytes = seam_bake::sdf_bake::with_writer(
        &field,
        FrameMap::IDENTITY,
        FrameMap::IDENTITY,
        precision,
        &seam_formats::Manifest::new("hp-sdf"),
        |w| w.to_bytes(),
    )
    .expect("write");
    (bytes, field)
}

/// Options that stop at an RMS error `rms` over `domain`, without nearness weighting.
pub fn rms_options(rms: f64, domain: &seam_formats::Aabb) -> seam_bake::hp_fit::HpOptions {
    use seam_bake::hp_fit::{HpOptions, Nearness, StopMeasure};
    let e = domain.extent();
    HpOptions {
        base_grid: [4, 4, 4],
        tolerance: rms * rms * e[0] * e[1] * e[2],
        nearness: Nearness::None,
        stop_on: StopMeasure::Unweighted,
        ..HpOptions::default()
    }
}

/// Independent references for density maps (thesis Eq. 7.5 with γ of Eq. 7.6 and the cubic
/// spline kernel): the half-space, whose boundary density is a 1-D integral of the height, and
/// the solid ball, where it reduces to a 1-D integral of a closed-form inner integral. They
/// share no code with the bake's spherical Gauss–Kronrod integration.
pub mod density_reference {
    use seam_runtime::kernel::CubicSpline;

    /// ∫_a^c ρ0 (1 − t/r) dt for the part of [a, b] below r.
    pub fn gamma_integral(a: f64, b: f64, r: f64, rho0: f64) -> f64 {
        if a >= r {
            return 0.0;
        }
        let c = b.min(r);
        rho0 * ((c - a) - (c * c - a * a) / (2.0 * r))
    }

    /// ∫_a^b γ(t − R) t dt, closed form (γ of Eq. 7.6).
    pub fn gamma_t_integral(a: f64, b: f64, radius: f64, r: f64, rho0: f64) -> f64 {
        // γ(t − R) = ρ0 (1 − (t − R)/r) for t ≤ R + r.
        let c = b.min(radius + r);
        if a >= c {
            return 0.0;
        }
        let k = 1.0 + radius / r;
        let f = |t: f64| rho0 * (k * t * t / 2.0 - t * t * t / (3.0 * r));
        f(c) - f(a)
    }

    /// 1-D composite Gauss–Legendre of `f` on `[a, b]` with the breakpoints in `knots`.
    pub fn integrate_1d(f: impl Fn(f64) -> f64, a: f64, b: f64, knots: &[f64]) -> f64 {
        let rule = seam_bake::quadrature::GaussLegendre::new(20);
        let mut pts: Vec<f64> = std::iter::once(a)
            .chain(knots.iter().copied().filter(|&k| k > a && k < b))
            .chain(std::iter::once(b))
            .collect();
        pts.sort_by(f64::total_cmp);
        let mut total = 0.0;
        for w in pts.windows(2) {
            let panels = 64;
            for p in 0..panels {
                let lo = w[0] + (w[1] - w[0]) * p as f64 / panels as f64;
                let hi = w[0] + (w[1] - w[0]) * (p + 1) as f64 / panels as f64;
                let (m, h) = (0.5 * (lo + hi), 0.5 * (hi - lo));
                total += rule
                    .nodes
                    .iter()
                    .zip(&rule.weights)
                    .map(|(x, wt)| wt * h * f(m + h * x))
                    .sum::<f64>();
            }
        }
        total
    }

    /// Boundary density of the half-space z < 0 at height d.
    pub fn half_space_density(d: f64, r: f64, rho0: f64) -> f64 {
        let w = CubicSpline::new(r);
        integrate_1d(
            |s| {
                if s <= 0.0 {
                    return 0.0;
                }
                2.0 * std::f64::consts::PI * s * w.value(s) * gamma_integral(d - s, d + s, r, rho0)
            },
            0.0,
            r,
            &[0.5 * r, (r - d).abs()],
        )
    }

    /// The 2-D cubic spline kernel of support radius `r` (Monaghan 1992, normalized so that
    /// `∫ W dA = 1`: `σ = 40 / (7π r²)`), at distance `s`.
    pub fn cubic_spline_2d(s: f64, r: f64) -> f64 {
        let q = s / r;
        let sigma = 40.0 / (7.0 * std::f64::consts::PI * r * r);
        if q <= 0.5 {
            sigma * (6.0 * (q * q * q - q * q) + 1.0)
        } else if q <= 1.0 {
            sigma * 2.0 * (1.0 - q).powi(3)
        } else {
            0.0
        }
    }

    /// Boundary density (Eq. 7.5 in 2-D) of the solid disc of radius `radius` at distance
    /// `d` from its centre: `∫_0^r W(s) s ∫_0^{2π} γ(|x + s ω| − R) dθ ds`, both integrals by
    /// composite Gauss–Legendre with a break where `|x + s ω| = R + r` (γ's kink).
    pub fn circle_density(d: f64, radius: f64, r: f64, rho0: f64) -> f64 {
        let gamma = |phi: f64| {
            if phi <= r {
                rho0 * (1.0 - phi / r)
            } else {
                0.0
            }
        };
        let rule = seam_bake::quadrature::GaussLegendre::new(20);
        let gl = |f: &dyn Fn(f64) -> f64, a: f64, b: f64, panels: usize| -> f64 {
            let mut total = 0.0;
            for p in 0..panels {
                let lo = a + (b - a) * p as f64 / panels as f64;
                let hi = a + (b - a) * (p + 1) as f64 / panels as f64;
                let (m, h) = (0.5 * (lo + hi), 0.5 * (hi - lo));
                for (x, w) in rule.nodes.iter().zip(&rule.weights) {
                    total += w * h * f(m + h * x);
                }
            }
            total
        };
        let ring = |s: f64| -> f64 {
            // θ ∈ [0, π], doubled by symmetry; t(θ) decreases from d + s to |d − s|.
            let t = |theta: f64| (d * d + s * s + 2.0 * d * s * theta.cos()).max(0.0).sqrt();
            let g = |theta: f64| gamma(t(theta) - radius);
            let c = ((radius + r).powi(2) - d * d - s * s) / (2.0 * d * s);
            let pi = std::f64::consts::PI;
            let inner = if d * s > 0.0 && c > -1.0 && c < 1.0 {
                let kink = c.acos();
                gl(&g, 0.0, kink, 6) + gl(&g, kink, pi, 6)
            } else {
                gl(&g, 0.0, pi, 6)
            };
            2.0 * inner * s * cubic_spline_2d(s, r)
        };
        gl(&ring, 0.0, 0.5 * r, 6) + gl(&ring, 0.5 * r, r, 6)
    }

    /// The 12 shape functions of the cubic serendipity quadrilateral (the 2-D counterpart of
    /// Eq. 7.7–7.8) at `(ξ, η) ∈ [−1, 1]²`: corners 0–3 (`ξ` by bit 0, `η` by bit 1),
    /// `N = (1 + ξᵢξ)(1 + ηᵢη)(9(ξ² + η²) − 10)/32`; then for the two edges along ξ
    /// (`η = ∓1`) their nodes at `ξ = −⅓, +⅓` (4–7), `N = 9 (1 + ηᵢη)(1 − ξ²)(1 + 9ξᵢξ)/32`;
    /// then the same along η (`ξ = ∓1`, 8–11).
    pub fn serendipity_12(x: f64, y: f64) -> [f64; 12] {
        let mut n = [0.0; 12];
        let sign = |b: usize| if b == 1 { 1.0 } else { -1.0 };
        for (i, ni) in n.iter_mut().enumerate().take(4) {
            let (xi, yi) = (sign(i & 1), sign(i >> 1));
            *ni = (1.0 + xi * x) * (1.0 + yi * y) * (9.0 * (x * x + y * y) - 10.0) / 32.0;
        }
        for e in 0..2 {
            for s in 0..2 {
                let along = if s == 0 { -1.0 / 3.0 } else { 1.0 / 3.0 };
                let side = sign(e);
                n[4 + 2 * e + s] =
                    9.0 * (1.0 + side * y) * (1.0 - x * x) * (1.0 + 9.0 * along * x) / 32.0;
                n[8 + 2 * e + s] =
                    9.0 * (1.0 + side * x) * (1.0 - y * y) * (1.0 + 9.0 * along * y) / 32.0;
            }
        }
        n
    }

    /// Isoparametric coordinates of node `i` of [`serendipity_12`].
    pub fn serendipity_12_node(i: usize) -> [f64; 2] {
        let sign = |b: usize| if b == 1 { 1.0 } else { -1.0 };
        if i < 4 {
            return [sign(i & 1), sign(i >> 1)];
        }
        let (axis, e, s) = ((i - 4) / 4, (i - 4) % 4 / 2, i % 2);
        let along = if s == 0 { -1.0 / 3.0 } else { 1.0 / 3.0 };
        if axis == 0 {
            [along, sign(e)]
        } else {
            [sign(e), along]
        }
    }

    /// Boundary density of the solid ball of radius `radius` at distance `d` from its centre.
    pub fn sphere_density(d: f64, radius: f64, r: f64, rho0: f64) -> f64 {
        let w = CubicSpline::new(r);
        integrate_1d(
            |s| {
                if s <= 0.0 {
                    return 0.0;
                }
                // ∫_{S²} γ dω = 2π ∫ γ du with t = |x + s ω|, du = t dt / (d s).
                let inner = gamma_t_integral((d - s).abs(), d + s, radius, r, rho0) / (d * s);
                2.0 * std::f64::consts::PI * s * s * w.value(s) * inner
            },
            0.0,
            r,
            &[0.5 * r, (radius + r - d).abs(), (d - radius - r).abs()],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::density_reference::*;

    #[test]
    fn serendipity_12_interpolates_and_reproduces_cubics() {
        for i in 0..12 {
            let [x, y] = serendipity_12_node(i);
            let n = serendipity_12(x, y);
            for (j, v) in n.iter().enumerate() {
                assert!(
                    (v - if i == j { 1.0 } else { 0.0 }).abs() < 1e-13,
                    "N{j}(x{i}) = {v}"
                );
            }
        }
        // Every monomial of degree ≤ 3, and x³y, xy³ (the serendipity extras).
        let (x, y) = (0.37, -0.81);
        let n = serendipity_12(x, y);
        for (a, b) in [
            (0, 0),
            (1, 0),
            (0, 1),
            (2, 0),
            (1, 1),
            (0, 2),
            (3, 0),
            (2, 1),
            (1, 2),
            (0, 3),
            (3, 1),
            (1, 3),
        ] {
            let f = |p: [f64; 2]| p[0].powi(a) * p[1].powi(b);
            let interp: f64 = (0..12).map(|i| n[i] * f(serendipity_12_node(i))).sum();
            assert!((interp - f([x, y])).abs() < 1e-13, "x^{a} y^{b}");
        }
    }

    #[test]
    fn the_2d_kernel_has_unit_integral() {
        let r = 0.1;
        let total = integrate_1d(
            |s| 2.0 * std::f64::consts::PI * s * cubic_spline_2d(s, r),
            0.0,
            r,
            &[0.5 * r],
        );
        assert!((total - 1.0).abs() < 1e-12, "{total}");
    }

    #[test]
    fn a_large_circle_is_locally_a_half_plane() {
        // ρB near a circle of radius 1000 against the half-plane y < 0 integrated over the
        // kernel's square by a product rule (independent of the polar form).
        let (r, rho0, radius) = (0.1, 1000.0, 1000.0);
        let half_plane = |delta: f64| {
            let k = |y: f64| {
                integrate_1d(
                    |x| cubic_spline_2d((x * x + y * y).sqrt(), r),
                    -r,
                    r,
                    &[0.0],
                )
            };
            integrate_1d(
                |y| {
                    let phi = delta + y;
                    let g = if phi <= r {
                        rho0 * (1.0 - phi / r)
                    } else {
                        0.0
                    };
                    g * k(y)
                },
                -r,
                r,
                &[r - delta, 0.0],
            )
        };
        for delta in [-0.05, 0.0, 0.03, 0.08, 0.15] {
            let a = circle_density(radius + delta, radius, r, rho0);
            let b = half_plane(delta);
            assert!((a - b).abs() < 1e-4 * rho0, "δ = {delta}: {a} vs {b}");
        }
    }
}
