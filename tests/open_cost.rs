//! Opening a container costs neither time nor memory proportional to its size: the data is
//! mapped, not read. Measured with a counting allocator and the resident set size.

use seam_formats::{Container, Tag};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use std::alloc::System;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

#[test]
fn opening_allocates_and_touches_nothing_proportional_to_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let small = dir.path().join("small.seam");
    let large = dir.path().join("large.seam");
    seam_tests::write_zero_container(&small, 1 << 20).unwrap();
    seam_tests::write_zero_container(&large, 256 << 20).unwrap();

    let measure = |path: &std::path::Path| {
        let rss_before = seam_tests::resident_bytes();
        let region = Region::new(GLOBAL);
        let c = Container::open(path).unwrap();
        let stats = region.change();
        let rss_after = seam_tests::resident_bytes();
        let blob = c.section::<f32>(Tag::new("blob")).unwrap();
        assert!(c.is_mapped());
        let grown = rss_before.zip(rss_after).map(|(b, a)| a.saturating_sub(b));
        (stats.bytes_allocated, grown, blob.len(), c)
    };
    let (small_alloc, _, small_len, _s) = measure(&small);
    let (large_alloc, large_rss, large_len, _l) = measure(&large);
    assert_eq!(small_len, (1 << 20) / 4);
    assert_eq!(large_len, (256 << 20) / 4);
    // The manifest, the table and the path are all that is allocated.
    assert!(small_alloc < 16 << 10, "open allocated {small_alloc} bytes");
    assert!(large_alloc < 16 << 10, "open allocated {large_alloc} bytes");
    assert!(
        large_alloc <= small_alloc + 64,
        "allocation grew with file size: {small_alloc} → {large_alloc}"
    );
    if let Some(rss) = large_rss {
        assert!(
            rss < 4 << 20,
            "opening a 256 MiB file grew the resident set by {rss} bytes"
        );
    }
}
