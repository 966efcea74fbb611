//! Opening is independent of file size: a 2 GiB raw container opens as fast as a 2 MiB one,
//! and the resident memory after open does not grow with the file.
//!
//! `cargo bench -p seam-benches --bench container_open`. The large size can be changed with
//! `SEAM_BENCH_LARGE_MIB` (default 2048) and the scratch directory with `SEAM_BENCH_DIR`.

use criterion::{Criterion, criterion_group, criterion_main};
use seam_benches::{resident_bytes, scratch_dir, write_zero_container};
use seam_formats::{Container, Tag};

fn open(c: &mut Criterion) {
    let large_mib: usize = std::env::var("SEAM_BENCH_LARGE_MIB")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2048);
    let dir = tempfile::tempdir_in(scratch_dir()).expect("scratch directory");
    let small = dir.path().join("small.seam");
    let large = dir.path().join("large.seam");
    write_zero_container(&small, 2 << 20).expect("write small");
    write_zero_container(&large, large_mib << 20).expect("write large");

    let mut group = c.benchmark_group("container_open");
    for (name, path) in [("2MiB", &small), (&*format!("{large_mib}MiB"), &large)] {
        group.bench_function(name, |b| {
            b.iter(|| {
                let c = Container::open(path).expect("open");
                std::hint::black_box(c.section::<f32>(Tag::new("blob")).expect("blob").len())
            })
        });
    }
    group.finish();

    // Resident memory right after one open of each (and the handles kept alive).
    for path in [&small, &large] {
        let before = resident_bytes();
        let c = Container::open(path).expect("open");
        let after = resident_bytes();
        let len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        match before.zip(after) {
            Some((b, a)) => println!(
                "resident memory: {} MiB file: {:+} KiB after open (total {} MiB)",
                len >> 20,
                (a as i64 - b as i64) / 1024,
                a >> 20
            ),
            None => println!("resident memory: not measurable on this OS"),
        }
        std::hint::black_box(&c);
    }
}

criterion_group!(benches, open);
criterion_main!(benches);
