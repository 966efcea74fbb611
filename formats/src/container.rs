//! Opening and validating containers, and zero-copy access to their sections.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use bytemuck::Pod;

use crate::error::{Error, Result};
use crate::layout::{self, Header, entry_field, header_field, u16_at, u32_at, u64_at};
use crate::manifest::Manifest;
use crate::section::{
    Compression, Element, ElementType, SectionFlags, SectionInfo, Tag, UNREADABLE_TAG, type_name,
};
use crate::storage::{AlignedBytes, Storage};

/// Limits that protect a reader from hostile files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadOptions {
    /// Most bytes that the zstd sections of one container may decompress to, in total.
    /// Decompression grows its buffers only as output arrives, so a section that lies about
    /// its length costs at most this much memory. Default 16 GiB.
    pub max_decompressed_bytes: u64,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            max_decompressed_bytes: 16 << 30,
        }
    }
}

/// An opened, validated container.
///
/// Opening checks every offset, length, alignment, count and element size in the header and
/// section table, and the checksum over header and table, so that no later access can read out
/// of bounds. Section data checksums are checked by [`Container::verify`].
///
/// ```
/// use seam_formats::{AssetKind, Container, ContainerWriter, Manifest, SectionOptions, Tag};
///
/// const VALUES: Tag = Tag::new("values");
/// let data = [1.0f32, 2.0, 3.0];
/// let mut writer = ContainerWriter::new(AssetKind::Other(99), (1, 0), &Manifest::new("example"));
/// writer.add(VALUES, &data, SectionOptions::RAW)?;
/// let bytes = writer.to_bytes()?;
///
/// let container = Container::from_bytes(&bytes)?;
/// container.verify()?;
/// assert_eq!(container.section::<f32>(VALUES)?, &data);
/// # Ok::<(), seam_formats::Error>(())
/// ```
#[derive(Debug)]
pub struct Container {
    storage: Storage,
    header: Header,
    sections: Vec<SectionInfo>,
    /// Index-parallel to `sections`: the decompressed bytes of zstd sections.
    decompressed: Vec<Option<AlignedBytes>>,
    manifest: Manifest,
    path: Option<PathBuf>,
}

impl Container {
    /// Maps the file at `path` read-only and validates it.
    ///
    /// Uncompressed sections are then read straight from the map; opening costs no time or
    /// memory proportional to their size. See docs/format.md ("Mapping hazards") for what
    /// happens if another program truncates a mapped file.
    pub fn open(path: impl AsRef<Path>) -> Result<Container> {
        Container::open_with(path, &ReadOptions::default())
    }

    /// [`Container::open`] with explicit limits.
    pub fn open_with(path: impl AsRef<Path>, options: &ReadOptions) -> Result<Container> {
        let path = path.as_ref();
        check_host()?;
        let io_err = |source| Error::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::open(path).map_err(io_err)?;
        let len = file.metadata().map_err(io_err)?.len();
        let storage = if len < layout::HEADER_SIZE as u64 {
            // Too short to be a container; read it so the error names what is missing
            // (mapping an empty file fails).
            let mut bytes = Vec::new();
            (&file).read_to_end(&mut bytes).map_err(io_err)?;
            Storage::Owned(AlignedBytes::copy_of(&bytes).unwrap_or_default())
        } else {
            Storage::map(&file, path)?
        };
        let mut container = Container::parse(storage, options)?;
        container.path = Some(path.to_path_buf());
        Ok(container)
    }

    /// Validates an in-memory container. The bytes are copied once into an aligned buffer.
    pub fn from_bytes(bytes: &[u8]) -> Result<Container> {
        Container::from_bytes_with(bytes, &ReadOptions::default())
    }

    /// [`Container::from_bytes`] with explicit limits.
    pub fn from_bytes_with(bytes: &[u8], options: &ReadOptions) -> Result<Container> {
        check_host()?;
        let storage = AlignedBytes::copy_of(bytes).ok_or(Error::Build {
            problem: format!("cannot allocate {} bytes for the container", bytes.len()),
        })?;
        Container::parse(Storage::Owned(storage), options)
    }

    fn parse(storage: Storage, options: &ReadOptions) -> Result<Container> {
        let bytes = storage.bytes();
        let header = parse_header(bytes)?;
        let sections = parse_table(bytes, &header)?;
        let decompressed = decompress_all(bytes, &sections, options)?;
        let manifest = parse_manifest(bytes, &header, &sections, &decompressed)?;
        Ok(Container {
            storage,
            header,
            sections,
            decompressed,
            manifest,
            path: None,
        })
    }

    /// The decoded header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// The asset kind in the header.
    pub fn kind(&self) -> crate::AssetKind {
        self.header.kind
    }

    /// The parsed manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The raw JSON bytes of the manifest, as stored.
    pub fn manifest_bytes(&self) -> &[u8] {
        self.find(Tag::MANIFEST)
            .map(|info| self.data(info))
            .unwrap_or(&[])
    }

    /// Every section, in table order.
    pub fn sections(&self) -> &[SectionInfo] {
        &self.sections
    }

    /// The section with `tag`, if there is one.
    pub fn find(&self, tag: Tag) -> Option<&SectionInfo> {
        self.sections.iter().find(|s| s.tag == tag)
    }

    /// The section with `tag`, or [`Error::NoSuchSection`].
    pub fn info(&self, tag: Tag) -> Result<&SectionInfo> {
        self.find(tag).ok_or(Error::NoSuchSection { tag })
    }

    /// The uncompressed bytes of a section of this container.
    pub fn data(&self, info: &SectionInfo) -> &[u8] {
        match self.decompressed.get(info.index) {
            Some(Some(buf)) => buf.as_bytes(),
            // Offsets were validated against the file length at open.
            _ => self.stored(info),
        }
    }

    /// The uncompressed bytes of the section with `tag`.
    pub fn bytes(&self, tag: Tag) -> Result<&[u8]> {
        Ok(self.data(self.info(tag)?))
    }

    /// The section with `tag` as a typed slice, without copying.
    ///
    /// The section's element type and component count must match `T` (for example a section
    /// of `f64x3` reads as `[f64; 3]`).
    pub fn section<T: Element>(&self, tag: Tag) -> Result<&[T]> {
        let info = self.info(tag)?;
        if info.element_type != T::TYPE || info.components != T::COMPONENTS {
            return Err(Error::TypeMismatch {
                index: info.index,
                tag,
                offset: info.offset,
                found: info.type_name(),
                expected: type_name(T::TYPE, T::COMPONENTS),
            });
        }
        self.cast(info)
    }

    /// The section with `tag` reinterpreted as any plain-old-data type whose size divides the
    /// section's length, without copying and without checking the element type.
    pub fn section_pod<T: Pod>(&self, tag: Tag) -> Result<&[T]> {
        self.cast(self.info(tag)?)
    }

    fn cast<T: Pod>(&self, info: &SectionInfo) -> Result<&[T]> {
        let bytes = self.data(info);
        if bytes.is_empty() {
            return Ok(&[]);
        }
        bytemuck::try_cast_slice(bytes).map_err(|e| Error::TypeMismatch {
            index: info.index,
            tag: info.tag,
            offset: info.offset,
            found: format!("{} ({} bytes)", info.type_name(), bytes.len()),
            expected: format!(
                "{} (size {}, alignment {}): {e:?}",
                std::any::type_name::<T>(),
                std::mem::size_of::<T>(),
                std::mem::align_of::<T>()
            ),
        })
    }

    /// Checks the checksum of every section's uncompressed bytes; the first mismatch is the
    /// error. [`Container::verify_all`] reports every damaged section.
    pub fn verify(&self) -> Result<()> {
        match self.verify_all().into_iter().next() {
            Some(err) => Err(err),
            None => Ok(()),
        }
    }

    /// Checks every section's checksums and returns one error per damaged section.
    ///
    /// Each section's uncompressed bytes are checked against `checksum`; the stored bytes of
    /// compressed sections also against `stored_checksum`.
    pub fn verify_all(&self) -> Vec<Error> {
        self.sections
            .iter()
            .filter_map(|info| {
                let mismatch = |stored: u64, computed: u64| {
                    (computed != stored).then_some(Error::SectionChecksum {
                        index: info.index,
                        tag: info.tag,
                        offset: info.offset,
                        end: info.offset + info.stored_len,
                        stored,
                        computed,
                    })
                };
                let content = mismatch(info.checksum, layout::section_checksum(self.data(info)));
                content.or_else(|| match info.compression {
                    Compression::None => None,
                    Compression::Zstd => mismatch(
                        info.stored_checksum,
                        layout::section_checksum(self.stored(info)),
                    ),
                })
            })
            .collect()
    }

    /// The bytes of a section as stored in the file (compressed, for zstd sections).
    pub fn stored(&self, info: &SectionInfo) -> &[u8] {
        let start = info.offset as usize;
        self.storage
            .bytes()
            .get(start..start + info.stored_len as usize)
            .unwrap_or(&[])
    }

    /// Length of the container in bytes.
    pub fn file_len(&self) -> u64 {
        self.storage.bytes().len() as u64
    }

    /// `true` when the container is memory-mapped from a file (not an in-memory copy).
    pub fn is_mapped(&self) -> bool {
        self.storage.is_mapped()
    }

    /// The file the container was opened from.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }
}

fn check_host() -> Result<()> {
    if cfg!(target_endian = "little") {
        Ok(())
    } else {
        Err(Error::BigEndianHost)
    }
}

fn header_error(field: &'static str, offset: usize, problem: String) -> Error {
    Error::Header {
        field,
        offset: offset as u64,
        problem,
    }
}

fn parse_header(bytes: &[u8]) -> Result<Header> {
    use header_field as f;
    let len = bytes.len() as u64;
    if bytes.len() < layout::HEADER_SIZE {
        return Err(Error::Truncated {
            what: "fixed header",
            offset: 0,
            needed: layout::HEADER_SIZE as u64,
            len,
        });
    }
    let magic: [u8; 8] = layout::get(bytes, f::MAGIC);
    if magic != layout::MAGIC {
        return Err(Error::BadMagic { found: magic });
    }
    let bom = u32_at(bytes, f::BYTE_ORDER);
    if bom != layout::BYTE_ORDER_MARK {
        return Err(Error::ByteOrder { found: bom });
    }
    let h = Header::decode(bytes);
    if h.format_major != layout::FORMAT_MAJOR {
        return Err(Error::UnsupportedVersion {
            major: h.format_major,
            minor: h.format_minor,
            supported: layout::FORMAT_MAJOR,
        });
    }
    if h.header_size < layout::HEADER_SIZE as u32
        || h.header_size > layout::MAX_HEADER_SIZE
        || !h.header_size.is_multiple_of(8)
    {
        return Err(header_error(
            "header_size",
            f::HEADER_SIZE,
            format!(
                "{} is not a multiple of 8 in {}..={}",
                h.header_size,
                layout::HEADER_SIZE,
                layout::MAX_HEADER_SIZE
            ),
        ));
    }
    if u64::from(h.header_size) > len {
        return Err(Error::Truncated {
            what: "header",
            offset: 0,
            needed: u64::from(h.header_size),
            len,
        });
    }
    if h.entry_size < layout::ENTRY_SIZE as u32
        || h.entry_size > layout::MAX_ENTRY_SIZE
        || !h.entry_size.is_multiple_of(8)
    {
        return Err(header_error(
            "entry_size",
            f::ENTRY_SIZE,
            format!(
                "{} is not a multiple of 8 in {}..={}",
                h.entry_size,
                layout::ENTRY_SIZE,
                layout::MAX_ENTRY_SIZE
            ),
        ));
    }
    if h.section_count == 0 || h.section_count > layout::MAX_SECTIONS {
        return Err(header_error(
            "section_count",
            f::SECTION_COUNT,
            format!(
                "{} is outside 1..={} (every container has a manifest section)",
                h.section_count,
                layout::MAX_SECTIONS
            ),
        ));
    }
    let unknown = h.flags & layout::REQUIRED_FLAGS_MASK & !layout::KNOWN_REQUIRED_FLAGS;
    if unknown != 0 {
        return Err(header_error(
            "flags",
            f::FLAGS,
            format!("the file requires features {unknown:#06x} that this reader does not know"),
        ));
    }
    if h.file_length != len {
        if h.file_length > len {
            return Err(Error::Truncated {
                what: "file",
                offset: 0,
                needed: h.file_length,
                len,
            });
        }
        return Err(header_error(
            "file_length",
            f::FILE_LENGTH,
            format!(
                "declares {} bytes but the file has {len}: bytes were appended",
                h.file_length
            ),
        ));
    }
    if h.table_offset < u64::from(h.header_size) || !h.table_offset.is_multiple_of(8) {
        return Err(header_error(
            "table_offset",
            f::TABLE_OFFSET,
            format!(
                "{} is not a multiple of 8 at or after the end of the header ({})",
                h.table_offset, h.header_size
            ),
        ));
    }
    // Both factors are bounded (65 536 × 1 024), so the product cannot overflow.
    let table_len = u64::from(h.section_count) * u64::from(h.entry_size);
    let table_end = h.table_offset.saturating_add(table_len);
    if table_end > len {
        return Err(Error::Truncated {
            what: "section table",
            offset: h.table_offset,
            needed: table_len,
            len,
        });
    }
    let header_bytes = &bytes[..h.header_size as usize];
    let table_bytes = &bytes[h.table_offset as usize..table_end as usize];
    let computed = layout::header_checksum(header_bytes, table_bytes);
    if computed != h.checksum {
        return Err(Error::HeaderChecksum {
            stored: h.checksum,
            computed,
            end: table_end,
        });
    }
    Ok(h)
}

fn parse_table(bytes: &[u8], h: &Header) -> Result<Vec<SectionInfo>> {
    use entry_field as f;
    let len = bytes.len() as u64;
    let table_end = h.table_offset + u64::from(h.section_count) * u64::from(h.entry_size);
    let mut sections = Vec::with_capacity(h.section_count as usize);
    let mut by_tag = BTreeMap::new();
    for index in 0..h.section_count as usize {
        let entry_offset = h.table_offset + index as u64 * u64::from(h.entry_size);
        let e = &bytes[entry_offset as usize..(entry_offset + u64::from(h.entry_size)) as usize];
        let at = |field: usize| entry_offset + field as u64;
        let raw_tag: [u8; 8] = layout::get(e, f::TAG);
        let Some(tag) = Tag::from_bytes(raw_tag) else {
            return Err(Error::Section {
                index,
                tag: UNREADABLE_TAG,
                field: "tag",
                offset: at(f::TAG),
                problem: format!(
                    "bytes {raw_tag:02x?} are not 1 to 8 characters of [A-Za-z0-9_.-] padded \
                     with zeros"
                ),
            });
        };
        let err = |field: &'static str, offset: u64, problem: String| Error::Section {
            index,
            tag,
            field,
            offset,
            problem,
        };
        if let Some(first) = by_tag.insert(tag, index) {
            return Err(err(
                "tag",
                at(f::TAG),
                format!("repeats the tag of section {first}"),
            ));
        }
        let ty_code = e.get(f::ELEMENT_TYPE).copied().unwrap_or(0);
        let element_type = ElementType::from_code(ty_code).ok_or_else(|| {
            err(
                "element_type",
                at(f::ELEMENT_TYPE),
                format!("unknown element type code {ty_code}"),
            )
        })?;
        let comp_code = e.get(f::COMPRESSION).copied().unwrap_or(0xff);
        let compression = Compression::from_code(comp_code).ok_or_else(|| {
            err(
                "compression",
                at(f::COMPRESSION),
                format!("unknown compression code {comp_code}"),
            )
        })?;
        let flags = SectionFlags(u16_at(e, f::FLAGS));
        let components = u32_at(e, f::COMPONENTS);
        if components == 0 || components > 65_536 {
            return Err(err(
                "components",
                at(f::COMPONENTS),
                format!("{components} is outside 1..=65536"),
            ));
        }
        let element_count = u64_at(e, f::ELEMENT_COUNT);
        let offset = u64_at(e, f::OFFSET);
        let stored_len = u64_at(e, f::STORED_LENGTH);
        let uncompressed_len = u64_at(e, f::UNCOMPRESSED_LENGTH);
        let checksum = u64_at(e, f::CHECKSUM);
        let stored_checksum = u64_at(e, f::STORED_CHECKSUM);
        if compression == Compression::None && stored_checksum != checksum {
            return Err(err(
                "stored_checksum",
                at(f::STORED_CHECKSUM),
                format!(
                    "{stored_checksum:#018x} differs from the checksum {checksum:#018x} of an \
                     uncompressed section"
                ),
            ));
        }
        let element_size = element_type.size() as u64 * u64::from(components);
        let expected = element_count.checked_mul(element_size);
        if expected != Some(uncompressed_len) {
            return Err(err(
                "uncompressed_length",
                at(f::UNCOMPRESSED_LENGTH),
                format!(
                    "{uncompressed_len} bytes do not hold {element_count} elements of {} \
                     ({element_size} bytes each)",
                    type_name(element_type, components)
                ),
            ));
        }
        if compression == Compression::None && stored_len != uncompressed_len {
            return Err(err(
                "stored_length",
                at(f::STORED_LENGTH),
                format!(
                    "an uncompressed section stores {stored_len} bytes but holds \
                     {uncompressed_len}"
                ),
            ));
        }
        if !offset.is_multiple_of(layout::SECTION_ALIGN) {
            return Err(err(
                "offset",
                at(f::OFFSET),
                format!("{offset} is not a multiple of {}", layout::SECTION_ALIGN),
            ));
        }
        let end = offset.saturating_add(stored_len);
        if end > len {
            return Err(err(
                "stored_length",
                at(f::STORED_LENGTH),
                format!(
                    "data at bytes {offset}..{end} runs past the end of the file ({len} bytes)"
                ),
            ));
        }
        let overlaps = |a: u64, b: u64| stored_len > 0 && offset < b && a < end;
        if overlaps(0, u64::from(h.header_size)) || overlaps(h.table_offset, table_end) {
            return Err(err(
                "offset",
                at(f::OFFSET),
                format!("data at bytes {offset}..{end} overlaps the header or the section table"),
            ));
        }
        sections.push(SectionInfo {
            index,
            tag,
            element_type,
            components,
            compression,
            flags,
            element_count,
            offset,
            stored_len,
            uncompressed_len,
            checksum,
            stored_checksum,
            entry_offset,
        });
    }
    // No two sections may share bytes.
    let mut ranges: Vec<&SectionInfo> = sections.iter().filter(|s| s.stored_len > 0).collect();
    ranges.sort_by_key(|s| s.offset);
    for pair in ranges.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        if a.offset + a.stored_len > b.offset {
            return Err(Error::Section {
                index: b.index,
                tag: b.tag,
                field: "offset",
                offset: b.entry_offset + entry_field::OFFSET as u64,
                problem: format!(
                    "data at byte {} overlaps section {} `{}` (bytes {}..{})",
                    b.offset,
                    a.index,
                    a.tag,
                    a.offset,
                    a.offset + a.stored_len
                ),
            });
        }
    }
    Ok(sections)
}

fn decompress_all(
    bytes: &[u8],
    sections: &[SectionInfo],
    options: &ReadOptions,
) -> Result<Vec<Option<AlignedBytes>>> {
    let mut total = 0u64;
    let mut out = Vec::with_capacity(sections.len());
    for info in sections {
        if info.compression != Compression::Zstd {
            out.push(None);
            continue;
        }
        total = total.saturating_add(info.uncompressed_len);
        if total > options.max_decompressed_bytes {
            return Err(Error::Limit {
                index: info.index,
                tag: info.tag,
                offset: info.offset,
                requested: total,
                limit: options.max_decompressed_bytes,
            });
        }
        let start = info.offset as usize;
        let src = &bytes[start..start + info.stored_len as usize];
        let buf = decompress(src, info.uncompressed_len).map_err(|problem| Error::Decompress {
            index: info.index,
            tag: info.tag,
            offset: info.offset,
            problem,
        })?;
        out.push(Some(buf));
    }
    Ok(out)
}

/// Decompresses one zstd section into an aligned buffer of exactly `expected` bytes. The
/// buffer grows only as output arrives, so a false length in the table cannot make the reader
/// allocate memory that the data does not fill.
fn decompress(src: &[u8], expected: u64) -> std::result::Result<AlignedBytes, String> {
    let expected = usize::try_from(expected).map_err(|_| {
        format!("would decompress to {expected} bytes, more than this host addresses")
    })?;
    let mut decoder =
        zstd::stream::read::Decoder::with_buffer(src).map_err(|e| format!("cannot start: {e}"))?;
    let mut out = AlignedBytes::default();
    let mut filled = 0usize;
    while filled < expected {
        if filled == out.as_bytes().len() {
            let grown = expected.min(filled.saturating_mul(2).max(1 << 16));
            out.grow(grown)
                .ok_or_else(|| format!("needs {grown} bytes that cannot be allocated"))?;
        }
        let buf = &mut out.as_mut_bytes()[filled..];
        let n = decoder
            .read(buf)
            .map_err(|e| format!("fails after {filled} bytes: {e}"))?;
        if n == 0 {
            return Err(format!(
                "ends after {filled} bytes, but the table says {expected}"
            ));
        }
        filled += n;
    }
    let mut probe = [0u8; 1];
    match decoder.read(&mut probe) {
        Ok(0) => Ok(out),
        Ok(_) => Err(format!(
            "holds more than the {expected} bytes the table says"
        )),
        Err(e) => Err(format!("fails after {filled} bytes: {e}")),
    }
}

fn parse_manifest(
    bytes: &[u8],
    header: &Header,
    sections: &[SectionInfo],
    decompressed: &[Option<AlignedBytes>],
) -> Result<Manifest> {
    let Some(info) = sections.iter().find(|s| s.tag == Tag::MANIFEST) else {
        return Err(Error::Manifest {
            offset: 0,
            problem: "the container has no `manifest` section".to_owned(),
        });
    };
    if info.element_type != ElementType::U8 || info.components != 1 {
        return Err(Error::Manifest {
            offset: info.offset,
            problem: format!("holds {}, expected u8 (JSON text)", info.type_name()),
        });
    }
    let data = match decompressed.get(info.index) {
        Some(Some(buf)) => buf.as_bytes(),
        _ => &bytes[info.offset as usize..(info.offset + info.stored_len) as usize],
    };
    let manifest = Manifest::from_json(data).map_err(|e| Error::Manifest {
        offset: info.offset,
        problem: format!("is not a valid manifest: {e}"),
    })?;
    if let Some(name) = header.kind.name()
        && manifest.kind != name
    {
        return Err(Error::Manifest {
            offset: info.offset,
            problem: format!(
                "names the kind `{}`, but the header says `{name}`",
                manifest.kind
            ),
        });
    }
    Ok(manifest)
}
