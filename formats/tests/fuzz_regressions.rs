//! Inputs that once crashed a fuzz target (`formats/fuzz`), kept so the fixes stay fixed.
//! Each file is run through the same steps as the fuzz targets: open as is and resealed,
//! verify, and every typed view.

use seam_formats::{Container, ReadOptions};

fn exercise(bytes: &[u8]) -> Vec<String> {
    let options = ReadOptions {
        max_decompressed_bytes: 64 << 20,
    };
    let mut resealed = bytes.to_vec();
    seam_formats::layout::reseal(&mut resealed);
    let mut errors = Vec::new();
    for b in [bytes, &resealed] {
        match Container::from_bytes_with(b, &options) {
            Ok(c) => {
                errors.extend(c.verify_all().into_iter().map(|e| e.to_string()));
                if let Err(e) = seam_formats::view::validate(&c) {
                    errors.push(e.to_string());
                }
            }
            Err(e) => errors.push(e.to_string()),
        }
    }
    errors
}

#[test]
fn every_kept_crash_input_is_now_a_clean_error() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz-regressions");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let bytes = std::fs::read(&path).unwrap();
        let errors = exercise(&bytes);
        assert!(
            !errors.is_empty(),
            "{} opened without any error",
            path.display()
        );
        n += 1;
    }
    assert!(n >= 1);
}

#[test]
fn node_counts_that_overflow_u64_are_refused() {
    let bytes = std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fuzz-regressions/node-count-overflow.seam"),
    )
    .unwrap();
    let mut resealed = bytes.clone();
    seam_formats::layout::reseal(&mut resealed);
    let c = Container::from_bytes(&resealed).unwrap();
    let err = seam_formats::dense_grid::DenseGrid::new(&c).unwrap_err();
    assert!(err.to_string().contains("more than 2^64"), "{err}");
}
