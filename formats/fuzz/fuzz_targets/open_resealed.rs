//! Like `open`, but the header checksum is recomputed first, so the fuzzer gets past it and
//! explores the validation of the section table, decompression, the manifest and the views.
#![no_main]

#[path = "common.rs"]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let mut bytes = data.to_vec();
    seam_formats::layout::reseal(&mut bytes);
    if let Ok(c) = seam_formats::Container::from_bytes_with(&bytes, &common::OPTIONS) {
        common::exercise(&c);
    }
});
