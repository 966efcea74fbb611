//! The corruption suite: every truncation, every bit flip of header and section table, and
//! every data byte flip of a real container must give an error, never a panic, and the
//! checksums must name the damaged section.

mod common;

use seam_formats::dense_grid::DenseGrid;
use seam_formats::{Compression, Container, Error, SectionInfo};

/// Opens, verifies and views `bytes`; the first error, if any.
fn check(bytes: &[u8]) -> Result<(), Error> {
    let c = Container::from_bytes(bytes)?;
    c.verify()?;
    DenseGrid::new(&c)?;
    Ok(())
}

fn table_end(bytes: &[u8]) -> usize {
    let c = Container::from_bytes(bytes).unwrap();
    let h = c.header();
    (h.table_offset + u64::from(h.section_count) * u64::from(h.entry_size)) as usize
}

fn section_of(sections: &[SectionInfo], byte: usize) -> Option<&SectionInfo> {
    let b = byte as u64;
    sections
        .iter()
        .find(|s| s.offset <= b && b < s.offset + s.stored_len)
}

#[test]
fn every_truncation_is_an_error() {
    for compression in [Compression::None, Compression::Zstd] {
        let bytes = common::sample_grid(compression);
        check(&bytes).unwrap();
        for len in 0..bytes.len() {
            let err = Container::from_bytes(&bytes[..len]).unwrap_err();
            assert!(
                matches!(err, Error::Truncated { .. }),
                "truncated to {len} bytes gave {err}"
            );
        }
        println!("{compression:?}: {} truncations, all refused", bytes.len());
        // Appended bytes are caught too.
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(matches!(
            Container::from_bytes(&longer),
            Err(Error::Header {
                field: "file_length",
                ..
            })
        ));
    }
}

#[test]
fn every_bit_flip_of_header_and_table_is_an_error_at_open() {
    for compression in [Compression::None, Compression::Zstd] {
        let bytes = common::sample_grid(compression);
        let end = table_end(&bytes);
        let mut flips = 0;
        for byte in 0..end {
            for bit in 0..8 {
                let mut damaged = bytes.clone();
                damaged[byte] ^= 1 << bit;
                let result = Container::from_bytes(&damaged);
                assert!(
                    result.is_err(),
                    "flip of byte {byte} bit {bit} was not caught"
                );
                flips += 1;
            }
        }
        assert_eq!(flips, end * 8);
        println!("{compression:?}: {flips} header and table bit flips, all refused at open");
    }
}

#[test]
fn every_data_byte_flip_is_caught_and_names_its_section() {
    for compression in [Compression::None, Compression::Zstd] {
        let bytes = common::sample_grid(compression);
        let sections = Container::from_bytes(&bytes).unwrap().sections().to_vec();
        let end = table_end(&bytes);
        let mut flips = 0;
        for byte in end..bytes.len() {
            // Padding between sections belongs to no section; the format ignores it.
            let Some(section) = section_of(&sections, byte) else {
                continue;
            };
            for bit in 0..8 {
                let mut damaged = bytes.clone();
                damaged[byte] ^= 1 << bit;
                flips += 1;
                let Err(err) = check(&damaged) else {
                    panic!(
                        "flip of byte {byte} bit {bit} in `{}` ({compression:?}) was not caught",
                        section.tag
                    );
                };
                match (&err, compression) {
                    (Error::SectionChecksum { tag, index, .. }, _) => {
                        assert_eq!((*tag, *index), (section.tag, section.index), "{err}");
                    }
                    // A damaged zstd frame may fail its own checks while decompressing.
                    (Error::Decompress { tag, .. }, Compression::Zstd) => {
                        assert_eq!(*tag, section.tag, "{err}");
                    }
                    // A flipped manifest byte may already break the JSON.
                    (Error::Manifest { .. }, _) if section.tag == seam_formats::Tag::MANIFEST => {}
                    _ => panic!("flip of byte {byte} in `{}` gave {err}", section.tag),
                }
            }
        }
        println!("{compression:?}: {flips} data bit flips, all caught and located");
    }
}

#[test]
fn padding_bytes_are_not_data() {
    // The bytes between sections are zero padding that no checksum covers; flipping one must
    // neither break the file nor change any section's content.
    let bytes = common::sample_grid(Compression::None);
    let c = Container::from_bytes(&bytes).unwrap();
    let end = table_end(&bytes);
    let padding: Vec<usize> = (end..bytes.len())
        .filter(|&b| section_of(c.sections(), b).is_none())
        .collect();
    assert!(!padding.is_empty());
    for &b in &padding {
        assert_eq!(bytes[b], 0, "padding byte {b} is not zero");
    }
}

#[test]
fn view_rules_are_enforced() {
    use seam_formats::dense_grid::{self, Samples};
    use seam_formats::{Aabb, ContainerWriter, Manifest, SectionOptions, Tag};

    let domain = Aabb::new([0.0; 3], [1.0; 3]);
    let samples = vec![0.0f64; 8];
    let manifest = Manifest::new("dense-grid");

    // An unknown critical section makes the view refuse the file.
    let mut w = dense_grid::writer(
        domain,
        [2, 2, 2],
        Samples::F64(&samples),
        &manifest,
        Default::default(),
    )
    .unwrap();
    w.add_owned(
        Tag::new("future"),
        vec![1u8],
        SectionOptions::RAW.critical(),
    )
    .unwrap();
    let c = Container::from_bytes(&w.to_bytes().unwrap()).unwrap();
    assert!(matches!(
        DenseGrid::new(&c),
        Err(Error::UnknownCriticalSection { .. })
    ));

    // A missing required section is a typed error.
    let mut w = ContainerWriter::new(seam_formats::AssetKind::DenseGrid, (1, 0), &manifest);
    w.add_owned(
        dense_grid::DOMAIN,
        vec![domain.min, domain.max],
        SectionOptions::RAW,
    )
    .unwrap();
    w.add_owned(dense_grid::SAMPLES, samples.clone(), SectionOptions::RAW)
        .unwrap();
    let c = Container::from_bytes(&w.to_bytes().unwrap()).unwrap();
    let err = DenseGrid::new(&c).unwrap_err();
    assert!(
        matches!(err, Error::MissingSection { tag, .. } if tag == dense_grid::NODES),
        "{err}"
    );

    // A node count that disagrees with the samples is refused with the section named.
    let mut w = ContainerWriter::new(seam_formats::AssetKind::DenseGrid, (1, 0), &manifest);
    w.add_owned(
        dense_grid::DOMAIN,
        vec![domain.min, domain.max],
        SectionOptions::RAW,
    )
    .unwrap();
    w.add_owned(dense_grid::NODES, vec![2u32, 2, 3], SectionOptions::RAW)
        .unwrap();
    w.add_owned(dense_grid::SAMPLES, samples.clone(), SectionOptions::RAW)
        .unwrap();
    let c = Container::from_bytes(&w.to_bytes().unwrap()).unwrap();
    let err = DenseGrid::new(&c).unwrap_err();
    assert!(
        matches!(err, Error::InvalidAsset { tag, .. } if tag == dense_grid::SAMPLES),
        "{err}"
    );

    // Another major version of the kind is refused; another kind is refused.
    let w = ContainerWriter::new(seam_formats::AssetKind::DenseGrid, (2, 0), &manifest);
    let c = Container::from_bytes(&w.to_bytes().unwrap()).unwrap();
    assert!(matches!(
        DenseGrid::new(&c),
        Err(Error::UnsupportedKindVersion { major: 2, .. })
    ));
    let w = ContainerWriter::new(
        seam_formats::AssetKind::HpSdf,
        (1, 0),
        &Manifest::new("hp-sdf"),
    );
    let c = Container::from_bytes(&w.to_bytes().unwrap()).unwrap();
    assert!(matches!(DenseGrid::new(&c), Err(Error::WrongKind { .. })));
}

#[test]
fn decompression_is_bounded_by_the_limit() {
    let bytes = common::sample_grid(Compression::Zstd);
    let tight = seam_formats::ReadOptions {
        max_decompressed_bytes: 100,
    };
    assert!(matches!(
        Container::from_bytes_with(&bytes, &tight),
        Err(Error::Limit { .. })
    ));
}
