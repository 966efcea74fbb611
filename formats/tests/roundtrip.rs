//! Write → open → compare, for every element type, both compressions, from memory and from
//! files, plus property tests over random section sets.

mod common;

use std::borrow::Cow;

use proptest::prelude::*;
use seam_formats::layout::{self, header_field};
use seam_formats::{
    AssetKind, Compression, Container, ContainerWriter, Element, ElementType, Error, Manifest,
    SectionOptions, Tag,
};

fn manifest() -> Manifest {
    Manifest::new("test")
}

fn check_typed<T: Element + PartialEq + std::fmt::Debug>(data: &[T], compression: Compression) {
    let tag = Tag::new("data");
    let mut w = ContainerWriter::new(AssetKind::Other(1000), (1, 0), &manifest());
    w.add(tag, data, SectionOptions::RAW.with_compression(compression))
        .unwrap();
    let bytes = w.to_bytes().unwrap();
    let c = Container::from_bytes(&bytes).unwrap();
    c.verify().unwrap();
    assert_eq!(c.section::<T>(tag).unwrap(), data);
    let info = c.info(tag).unwrap();
    assert_eq!(info.element_type, T::TYPE);
    assert_eq!(info.components, T::COMPONENTS);
    assert_eq!(info.element_count, data.len() as u64);
    assert_eq!(info.offset % 64, 0);
    assert_eq!(info.compression, compression);
}

fn check_all_lengths<T: Element + PartialEq + std::fmt::Debug>(make: impl Fn(usize) -> T) {
    for n in [0usize, 1, 7, 1000] {
        let data: Vec<T> = (0..n).map(&make).collect();
        for compression in [Compression::None, Compression::Zstd] {
            check_typed(&data, compression);
        }
    }
}

#[test]
fn every_element_type_round_trips() {
    check_all_lengths(|i| i as u8);
    check_all_lengths(|i| (i as i8).wrapping_neg());
    check_all_lengths(|i| i as u16 * 3);
    check_all_lengths(|i| (i as i16).wrapping_neg());
    check_all_lengths(|i| i as u32 * 7919);
    check_all_lengths(|i| -(i as i32) * 7919);
    check_all_lengths(|i| (i as u64) << 40);
    check_all_lengths(|i| -((i as i64) << 40));
    check_all_lengths(|i| i as f32 * 0.1);
    check_all_lengths(|i| -(i as f64) * 1e-300);
    check_all_lengths(|i| [i as f64, 2.0 * i as f64, f64::INFINITY]);
    check_all_lengths(|i| [i as u32; 4]);
    check_all_lengths(|i| [i as i8; 32]);
}

#[test]
fn reading_with_the_wrong_type_is_an_error() {
    let bytes = common::sample_grid(Compression::None);
    let c = Container::from_bytes(&bytes).unwrap();
    let samples = Tag::new("samples");
    assert!(matches!(
        c.section::<f64>(samples),
        Err(Error::TypeMismatch { .. })
    ));
    assert!(matches!(
        c.section::<[f32; 2]>(samples),
        Err(Error::TypeMismatch { .. })
    ));
    assert!(matches!(
        c.section::<u32>(samples),
        Err(Error::TypeMismatch { .. })
    ));
    // The plain-old-data escape hatch reinterprets when sizes agree.
    assert_eq!(c.section_pod::<u32>(samples).unwrap().len(), 9 * 7 * 5);
    assert!(matches!(
        c.section_pod::<[u8; 8]>(samples),
        Err(Error::TypeMismatch { .. })
    ));
    assert!(matches!(
        c.section::<f32>(Tag::new("nope")),
        Err(Error::NoSuchSection { .. })
    ));
}

#[test]
fn writer_rejects_bad_section_sets() {
    let mut w = ContainerWriter::new(AssetKind::Other(5), (1, 0), &manifest());
    w.add(Tag::new("a"), &[1u8], SectionOptions::RAW).unwrap();
    assert!(matches!(
        w.add(Tag::new("a"), &[1u8], SectionOptions::RAW),
        Err(Error::Build { .. })
    ));
    assert!(matches!(
        w.add(Tag::MANIFEST, &[1u8], SectionOptions::RAW),
        Err(Error::Build { .. })
    ));
    assert!(matches!(
        w.add_bytes(
            Tag::new("b"),
            ElementType::F64,
            1,
            Cow::Owned(vec![0; 12]),
            SectionOptions::RAW
        ),
        Err(Error::Build { .. })
    ));
    // A manifest that names another kind than the header cannot be written.
    let w = ContainerWriter::new(AssetKind::DenseGrid, (1, 0), &Manifest::new("hp-sdf"));
    assert!(matches!(w.to_bytes(), Err(Error::Build { .. })));
}

#[test]
fn output_is_deterministic() {
    assert_eq!(
        common::sample_grid(Compression::Zstd),
        common::sample_grid(Compression::Zstd)
    );
    assert_eq!(
        common::sample_grid(Compression::None),
        common::sample_grid(Compression::None)
    );
}

#[test]
fn repack_round_trips_byte_for_byte() {
    let raw = common::sample_grid(Compression::None);
    let c = Container::from_bytes(&raw).unwrap();
    let packed = ContainerWriter::repack(&c, Compression::Zstd)
        .to_bytes()
        .unwrap();
    let p = Container::from_bytes(&packed).unwrap();
    p.verify().unwrap();
    assert!(
        p.sections()
            .iter()
            .all(|s| s.compression == Compression::Zstd)
    );
    assert_eq!(p.manifest(), c.manifest());
    let unpacked = ContainerWriter::repack(&p, Compression::None)
        .to_bytes()
        .unwrap();
    assert_eq!(unpacked, raw);
}

#[test]
fn any_minor_version_of_the_major_is_read() {
    let mut bytes = common::sample_grid(Compression::None);
    bytes[header_field::FORMAT_MINOR..header_field::FORMAT_MINOR + 2]
        .copy_from_slice(&9u16.to_le_bytes());
    // Reserved header bytes may gain meaning in a minor version; readers ignore them.
    bytes[100] = 0xab;
    layout::reseal(&mut bytes);
    let c = Container::from_bytes(&bytes).unwrap();
    assert_eq!(c.header().format_minor, 9);
    seam_formats::dense_grid::DenseGrid::new(&c).unwrap();
}

#[test]
fn another_major_version_is_refused() {
    let mut bytes = common::sample_grid(Compression::None);
    bytes[header_field::FORMAT_MAJOR..header_field::FORMAT_MAJOR + 2]
        .copy_from_slice(&2u16.to_le_bytes());
    layout::reseal(&mut bytes);
    assert!(matches!(
        Container::from_bytes(&bytes),
        Err(Error::UnsupportedVersion {
            major: 2,
            supported: 1,
            ..
        })
    ));
}

#[test]
fn unknown_required_flags_are_refused_and_optional_flags_ignored() {
    let set_flags = |flags: u32| {
        let mut bytes = common::sample_grid(Compression::None);
        bytes[header_field::FLAGS..header_field::FLAGS + 4].copy_from_slice(&flags.to_le_bytes());
        layout::reseal(&mut bytes);
        Container::from_bytes(&bytes)
    };
    assert!(matches!(
        set_flags(1),
        Err(Error::Header { field: "flags", .. })
    ));
    assert!(matches!(
        set_flags(1 << 15),
        Err(Error::Header { field: "flags", .. })
    ));
    assert!(set_flags(1 << 16).is_ok());
    assert!(set_flags(0xffff_0000).is_ok());
}

#[test]
fn files_round_trip_through_the_map() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("grid.seam");
    let raw = common::sample_grid(Compression::None);
    let c = Container::from_bytes(&raw).unwrap();
    let written = ContainerWriter::repack(&c, Compression::None)
        .write_atomic(&path)
        .unwrap();
    assert_eq!(written, raw.len() as u64);
    assert_eq!(std::fs::read(&path).unwrap(), raw);
    let mapped = Container::open(&path).unwrap();
    assert!(mapped.is_mapped());
    mapped.verify().unwrap();
    assert_eq!(mapped.path(), Some(path.as_path()));
    // The mapped section is the file's bytes, not a copy.
    let samples = mapped.bytes(Tag::new("samples")).unwrap();
    let info = mapped.info(Tag::new("samples")).unwrap();
    assert_eq!(
        samples,
        &raw[info.offset as usize..(info.offset + info.stored_len) as usize]
    );
    // No temporary file is left behind.
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("grid.seam")]);
}

#[test]
fn replacing_a_mapped_file_keeps_the_old_view_intact() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("grid.seam");
    let raw = common::sample_grid(Compression::None);
    std::fs::write(&path, &raw).unwrap();
    let old = Container::open(&path).unwrap();
    let before = old.bytes(Tag::new("samples")).unwrap().to_vec();
    // Overwrite the name with a different container while `old` is mapped.
    let other = common::sample_grid(Compression::Zstd);
    let oc = Container::from_bytes(&other).unwrap();
    ContainerWriter::repack(&oc, Compression::Zstd)
        .write_atomic(&path)
        .unwrap();
    assert_eq!(old.bytes(Tag::new("samples")).unwrap(), before.as_slice());
    old.verify().unwrap();
    let new = Container::open(&path).unwrap();
    assert_eq!(
        new.info(Tag::new("samples")).unwrap().compression,
        Compression::Zstd
    );
}

#[test]
fn a_failed_write_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no-such-dir").join("grid.seam");
    let raw = common::sample_grid(Compression::None);
    let c = Container::from_bytes(&raw).unwrap();
    let err = ContainerWriter::repack(&c, Compression::None)
        .write_atomic(&missing)
        .unwrap_err();
    assert!(matches!(err, Error::Write { .. }), "{err}");
    assert!(!missing.exists());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn open_reports_missing_files_as_io_errors() {
    let err = Container::open("/nonexistent/seam/file.seam").unwrap_err();
    assert!(matches!(err, Error::Io { .. }));
    assert!(!err.is_damage());
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.seam");
    std::fs::write(&empty, b"").unwrap();
    assert!(matches!(
        Container::open(&empty),
        Err(Error::Truncated { .. })
    ));
}

#[derive(Debug, Clone)]
enum Data {
    U8(Vec<u8>),
    I16(Vec<i16>),
    U32x3(Vec<[u32; 3]>),
    I64(Vec<i64>),
    F32(Vec<f32>),
    F64x2(Vec<[f64; 2]>),
}

fn data_strategy() -> impl Strategy<Value = Data> {
    prop_oneof![
        prop::collection::vec(any::<u8>(), 0..300).prop_map(Data::U8),
        prop::collection::vec(any::<i16>(), 0..300).prop_map(Data::I16),
        prop::collection::vec(any::<[u32; 3]>(), 0..100).prop_map(Data::U32x3),
        prop::collection::vec(any::<i64>(), 0..100).prop_map(Data::I64),
        prop::collection::vec(any::<f32>(), 0..300).prop_map(Data::F32),
        prop::collection::vec(any::<[f64; 2]>(), 0..100).prop_map(Data::F64x2),
    ]
}

fn add(w: &mut ContainerWriter<'_>, tag: Tag, d: &Data, o: SectionOptions) {
    match d {
        Data::U8(v) => w.add_owned(tag, v.clone(), o),
        Data::I16(v) => w.add_owned(tag, v.clone(), o),
        Data::U32x3(v) => w.add_owned(tag, v.clone(), o),
        Data::I64(v) => w.add_owned(tag, v.clone(), o),
        Data::F32(v) => w.add_owned(tag, v.clone(), o),
        Data::F64x2(v) => w.add_owned(tag, v.clone(), o),
    }
    .unwrap();
}

fn bytes_of(d: &Data) -> Vec<u8> {
    match d {
        Data::U8(v) => bytemuck::cast_slice(v).to_vec(),
        Data::I16(v) => bytemuck::cast_slice(v).to_vec(),
        Data::U32x3(v) => bytemuck::cast_slice(v).to_vec(),
        Data::I64(v) => bytemuck::cast_slice(v).to_vec(),
        Data::F32(v) => bytemuck::cast_slice(v).to_vec(),
        Data::F64x2(v) => bytemuck::cast_slice(v).to_vec(),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_section_sets_round_trip(
        sections in prop::collection::vec((data_strategy(), any::<bool>(), any::<bool>()), 0..8),
        kind in 1u32..10,
    ) {
        let mut w = ContainerWriter::new(AssetKind::Other(100 + kind), (kind as u16, 3), &manifest());
        let tags: Vec<Tag> = (0..sections.len()).map(|i| Tag::parse(&format!("s{i}")).unwrap()).collect();
        for (tag, (d, zstd, critical)) in tags.iter().zip(&sections) {
            let mut o = if *zstd { SectionOptions::ZSTD } else { SectionOptions::RAW };
            if *critical { o = o.critical(); }
            add(&mut w, *tag, d, o);
        }
        let bytes = w.to_bytes().unwrap();
        let c = Container::from_bytes(&bytes).unwrap();
        c.verify().unwrap();
        prop_assert_eq!(c.kind(), AssetKind::Other(100 + kind));
        prop_assert_eq!((c.header().kind_major, c.header().kind_minor), (kind as u16, 3));
        prop_assert_eq!(c.sections().len(), sections.len() + 1);
        prop_assert_eq!(c.file_len(), bytes.len() as u64);
        for (tag, (d, zstd, critical)) in tags.iter().zip(&sections) {
            let info = c.info(*tag).unwrap();
            let expected = bytes_of(d);
            prop_assert_eq!(c.bytes(*tag).unwrap(), expected.as_slice());
            prop_assert_eq!(info.compression == Compression::Zstd, *zstd);
            prop_assert_eq!(info.flags.is_critical(), *critical);
            prop_assert_eq!(info.offset % 64, 0);
        }
        if let Some((Data::F64x2(v), _, _)) = sections.first() {
            let read = c.section::<[f64; 2]>(tags[0]).unwrap();
            prop_assert_eq!(bytemuck::cast_slice::<_, u8>(read), bytemuck::cast_slice::<_, u8>(v));
        }
        // Rewriting with the other compression and back gives identical bytes.
        let packed = ContainerWriter::repack(&c, Compression::Zstd).to_bytes().unwrap();
        let p = Container::from_bytes(&packed).unwrap();
        p.verify().unwrap();
        for info in c.sections() {
            prop_assert_eq!(p.data(&p.sections()[info.index]), c.data(info));
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        if let Ok(c) = Container::from_bytes(&bytes) {
            let _ = c.verify();
            let _ = seam_formats::dense_grid::DenseGrid::new(&c);
        }
    }

    #[test]
    fn mutated_containers_never_panic(
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        zstd in any::<bool>(),
    ) {
        let mut bytes = common::sample_grid(if zstd { Compression::Zstd } else { Compression::None });
        for (at, value) in edits {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        // Also with a valid header checksum, so the table's own checks are reached.
        let mut resealed = bytes.clone();
        layout::reseal(&mut resealed);
        for b in [bytes, resealed] {
            if let Ok(c) = Container::from_bytes(&b) {
                let _ = c.verify();
                let _ = seam_formats::dense_grid::DenseGrid::new(&c);
            }
        }
    }
}
