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
