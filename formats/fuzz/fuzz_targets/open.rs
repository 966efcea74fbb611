//! Arbitrary bytes into `Container::from_bytes` and every typed view: must never panic.
#![no_main]

#[path = "common.rs"]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(c) = seam_formats::Container::from_bytes_with(data, &common::OPTIONS) {
        common::exercise(&c);
    }
});
