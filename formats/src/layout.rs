//! Byte layout of the fixed header and of section table entries (docs/format.md).
//!
//! All integers are little-endian. Encoding and decoding go through explicit byte offsets, so
//! the layout is the same on every compiler and the code needs no `unsafe`.

use crate::kind::AssetKind;

/// The eight magic bytes at offset 0: `\x89SEAM\r\n\x1a`. The high first byte and the CR LF
/// pair catch transfers that mangle binary files as text (the trick of PNG).
pub const MAGIC: [u8; 8] = [0x89, b'S', b'E', b'A', b'M', b'\r', b'\n', 0x1a];
/// The container format major version this crate reads and writes.
pub const FORMAT_MAJOR: u16 = 1;
/// The container format minor version this crate writes.
pub const FORMAT_MINOR: u16 = 0;
/// The byte-order mark, stored as `04 03 02 01`.
pub const BYTE_ORDER_MARK: u32 = 0x0102_0304;
/// Size of the fixed header written by this version.
pub const HEADER_SIZE: usize = 128;
/// Size of one section table entry written by this version.
pub const ENTRY_SIZE: usize = 64;
/// Alignment of every section's stored bytes, in bytes from the start of the file.
pub const SECTION_ALIGN: u64 = 64;
/// Largest header a reader accepts (later minor versions may grow the header).
pub const MAX_HEADER_SIZE: u32 = 4096;
/// Largest table entry a reader accepts (later minor versions may grow entries).
pub const MAX_ENTRY_SIZE: u32 = 1024;
/// Most sections in one container.
pub const MAX_SECTIONS: u32 = 65_536;
/// Header flag bits 0..16 are *required features*: a reader that finds one it does not know
/// refuses the file. Bits 16..32 are optional hints, ignored when unknown.
pub const REQUIRED_FLAGS_MASK: u32 = 0x0000_ffff;
/// The required-feature bits this reader knows (none yet).
pub const KNOWN_REQUIRED_FLAGS: u32 = 0;

/// Byte offsets of the header fields.
pub mod header_field {
    /// `magic`, 8 bytes.
    pub const MAGIC: usize = 0;
    /// `format_major`, u16.
    pub const FORMAT_MAJOR: usize = 8;
    /// `format_minor`, u16.
    pub const FORMAT_MINOR: usize = 10;
    /// `byte_order`, u32.
    pub const BYTE_ORDER: usize = 12;
    /// `header_size`, u32.
    pub const HEADER_SIZE: usize = 16;
    /// `entry_size`, u32.
    pub const ENTRY_SIZE: usize = 20;
    /// `section_count`, u32.
    pub const SECTION_COUNT: usize = 24;
    /// `flags`, u32.
    pub const FLAGS: usize = 28;
    /// `table_offset`, u64.
    pub const TABLE_OFFSET: usize = 32;
    /// `file_length`, u64.
    pub const FILE_LENGTH: usize = 40;
    /// `asset_kind`, u32.
    pub const ASSET_KIND: usize = 48;
    /// `kind_major`, u16.
    pub const KIND_MAJOR: usize = 52;
    /// `kind_minor`, u16.
    pub const KIND_MINOR: usize = 54;
    /// `header_checksum`, u64.
    pub const CHECKSUM: usize = 56;
}

/// Byte offsets of the fields of a section table entry.
pub mod entry_field {
    /// `tag`, 8 bytes.
    pub const TAG: usize = 0;
    /// `element_type`, u8.
    pub const ELEMENT_TYPE: usize = 8;
    /// `compression`, u8.
    pub const COMPRESSION: usize = 9;
    /// `flags`, u16.
    pub const FLAGS: usize = 10;
    /// `components`, u32.
    pub const COMPONENTS: usize = 12;
    /// `element_count`, u64.
    pub const ELEMENT_COUNT: usize = 16;
    /// `offset`, u64.
    pub const OFFSET: usize = 24;
    /// `stored_length`, u64.
    pub const STORED_LENGTH: usize = 32;
    /// `uncompressed_length`, u64.
    pub const UNCOMPRESSED_LENGTH: usize = 40;
    /// `checksum`, u64: xxh3-64 of the uncompressed bytes.
    pub const CHECKSUM: usize = 48;
    /// `stored_checksum`, u64: xxh3-64 of the stored bytes (equal to `checksum` for raw
    /// sections), so that damage to compressed bytes that happens to decompress to the same
    /// content is still found.
    pub const STORED_CHECKSUM: usize = 56;
}

/// The decoded fixed header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Container format major version.
    pub format_major: u16,
    /// Container format minor version.
    pub format_minor: u16,
    /// Size of the header in bytes (≥ 128).
    pub header_size: u32,
    /// Size of one section table entry in bytes (≥ 64).
    pub entry_size: u32,
    /// Number of sections.
    pub section_count: u32,
    /// Flag bits (see [`REQUIRED_FLAGS_MASK`]).
    pub flags: u32,
    /// Byte offset of the section table.
    pub table_offset: u64,
    /// Length of the whole file in bytes.
    pub file_length: u64,
    /// What the container holds.
    pub kind: AssetKind,
    /// Major version of the asset kind's layout.
    pub kind_major: u16,
    /// Minor version of the asset kind's layout.
    pub kind_minor: u16,
    /// xxh3-64 of the header (with this field zeroed) followed by the section table.
    pub checksum: u64,
}

pub(crate) fn get<const N: usize>(bytes: &[u8], at: usize) -> [u8; N] {
    // Callers pass buffers whose length they have checked; a short buffer reads as zeros
    // rather than panicking.
    bytes
        .get(at..at.saturating_add(N))
        .and_then(|s| <[u8; N]>::try_from(s).ok())
        .unwrap_or([0; N])
}

/// Recomputes and stores the header checksum of a container's bytes, after a deliberate edit
/// of the header or table (tests and migration tools). Does nothing to bytes too short to
/// hold the structures the header declares.
pub fn reseal(bytes: &mut [u8]) {
    let h = Header::decode(bytes);
    let table_len = u64::from(h.section_count) * u64::from(h.entry_size);
    let (Ok(hs), Ok(start), Ok(len)) = (
        usize::try_from(h.header_size),
        usize::try_from(h.table_offset),
        usize::try_from(table_len),
    ) else {
        return;
    };
    let (Some(header), Some(table)) =
        (bytes.get(..hs), bytes.get(start..start.saturating_add(len)))
    else {
        return;
    };
    let sum = header_checksum(header, table);
    put(bytes, header_field::CHECKSUM, &sum.to_le_bytes());
}

pub(crate) fn u16_at(bytes: &[u8], at: usize) -> u16 {
    u16::from_le_bytes(get(bytes, at))
}

pub(crate) fn u32_at(bytes: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(get(bytes, at))
}

pub(crate) fn u64_at(bytes: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(get(bytes, at))
}

pub(crate) fn put(out: &mut [u8], at: usize, src: &[u8]) {
    if let Some(dst) = out.get_mut(at..at + src.len()) {
        dst.copy_from_slice(src);
    }
}

impl Header {
    /// Decodes the fields of a header. No validation happens here.
    pub(crate) fn decode(bytes: &[u8]) -> Header {
        use header_field as f;
        Header {
            format_major: u16_at(bytes, f::FORMAT_MAJOR),
            format_minor: u16_at(bytes, f::FORMAT_MINOR),
            header_size: u32_at(bytes, f::HEADER_SIZE),
            entry_size: u32_at(bytes, f::ENTRY_SIZE),
            section_count: u32_at(bytes, f::SECTION_COUNT),
            flags: u32_at(bytes, f::FLAGS),
            table_offset: u64_at(bytes, f::TABLE_OFFSET),
            file_length: u64_at(bytes, f::FILE_LENGTH),
            kind: AssetKind::from_code(u32_at(bytes, f::ASSET_KIND)),
            kind_major: u16_at(bytes, f::KIND_MAJOR),
            kind_minor: u16_at(bytes, f::KIND_MINOR),
            checksum: u64_at(bytes, f::CHECKSUM),
        }
    }

    /// Encodes the header as written by this version (128 bytes, reserved bytes zero).
    pub(crate) fn encode(&self) -> [u8; HEADER_SIZE] {
        use header_field as f;
        let mut out = [0u8; HEADER_SIZE];
        put(&mut out, f::MAGIC, &MAGIC);
        put(&mut out, f::FORMAT_MAJOR, &self.format_major.to_le_bytes());
        put(&mut out, f::FORMAT_MINOR, &self.format_minor.to_le_bytes());
        put(&mut out, f::BYTE_ORDER, &BYTE_ORDER_MARK.to_le_bytes());
        put(&mut out, f::HEADER_SIZE, &self.header_size.to_le_bytes());
        put(&mut out, f::ENTRY_SIZE, &self.entry_size.to_le_bytes());
        put(
            &mut out,
            f::SECTION_COUNT,
            &self.section_count.to_le_bytes(),
        );
        put(&mut out, f::FLAGS, &self.flags.to_le_bytes());
        put(&mut out, f::TABLE_OFFSET, &self.table_offset.to_le_bytes());
        put(&mut out, f::FILE_LENGTH, &self.file_length.to_le_bytes());
        put(&mut out, f::ASSET_KIND, &self.kind.code().to_le_bytes());
        put(&mut out, f::KIND_MAJOR, &self.kind_major.to_le_bytes());
        put(&mut out, f::KIND_MINOR, &self.kind_minor.to_le_bytes());
        put(&mut out, f::CHECKSUM, &self.checksum.to_le_bytes());
        out
    }
}

/// The checksum of header and table (the `header_checksum` field): xxh3-64 over the header
/// bytes with the checksum field read as zero, followed by the table bytes.
pub fn header_checksum(header: &[u8], table: &[u8]) -> u64 {
    use header_field::CHECKSUM;
    let mut hasher = xxhash_rust::xxh3::Xxh3::new();
    hasher.update(header.get(..CHECKSUM).unwrap_or(&[]));
    hasher.update(&[0u8; 8]);
    hasher.update(header.get(CHECKSUM + 8..).unwrap_or(&[]));
    hasher.update(table);
    hasher.digest()
}

/// The checksum of a section's uncompressed bytes (xxh3-64, seed 0).
pub fn section_checksum(bytes: &[u8]) -> u64 {
    xxhash_rust::xxh3::xxh3_64(bytes)
}

/// Rounds `n` up to the next multiple of [`SECTION_ALIGN`], `None` on overflow.
pub(crate) fn align_up(n: u64) -> Option<u64> {
    n.checked_add(SECTION_ALIGN - 1)
        .map(|v| v & !(SECTION_ALIGN - 1))
}
