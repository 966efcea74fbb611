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
