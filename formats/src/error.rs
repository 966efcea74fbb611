//! The one error type of the crate.
//!
//! Every way that opening, validating, reading or writing a container can fail is a variant of
//! [`Error`]. Variants about a file's content carry the byte offset that failed and, where one
//! is involved, the index and tag of the section, so a message always says *where*.

use std::path::PathBuf;

use crate::kind::AssetKind;
use crate::section::Tag;

/// A failure to open, validate, read or write a Seam container.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file could not be opened, read or mapped.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The container could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The destination (or its temporary file).
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The host is big-endian. Containers are little-endian and mapped without conversion.
    #[error(
        "this host is big-endian; Seam containers are little-endian and are only read on \
         little-endian hosts"
    )]
    BigEndianHost,
    /// The file ends before a structure that it declares.
    #[error("truncated: the {what} at byte {offset} needs {needed} bytes but the file has {len}")]
    Truncated {
        /// What was being read.
        what: &'static str,
        /// Where it starts.
        offset: u64,
        /// How many bytes it needs from `offset`.
        needed: u64,
        /// The length of the file.
        len: u64,
    },
    /// The first eight bytes are not the Seam magic.
    #[error("not a Seam container: the magic bytes at offset 0 are {found:02x?}")]
    BadMagic {
        /// The bytes found.
        found: [u8; 8],
    },
    /// The byte-order mark does not read `0x01020304`.
    #[error(
        "byte-order mark at byte 12 reads {found:#010x}, expected 0x01020304: the file was not \
         written little-endian"
    )]
    ByteOrder {
        /// The value read.
        found: u32,
    },
    /// The container's major format version is not the one this reader reads.
    #[error(
        "container format version {major}.{minor} is not supported: this reader reads major \
         version {supported} (any minor version)"
    )]
    UnsupportedVersion {
        /// Major version in the file.
        major: u16,
        /// Minor version in the file.
        minor: u16,
        /// The major version this reader reads.
        supported: u16,
    },
    /// A header field has an impossible value.
    #[error("header field `{field}` at byte {offset}: {problem}")]
    Header {
        /// The field's name as in docs/format.md.
        field: &'static str,
        /// The field's byte offset.
        offset: u64,
        /// What is wrong.
        problem: String,
    },
    /// The checksum over header and section table does not match.
    #[error(
        "header checksum mismatch (stored {stored:#018x}, computed {computed:#018x}): the header \
         or the section table (bytes 0..{end}) is damaged"
    )]
    HeaderChecksum {
        /// Checksum stored in the header.
        stored: u64,
        /// Checksum computed from the bytes.
        computed: u64,
        /// End of the checksummed bytes (end of the section table).
        end: u64,
    },
    /// A section table entry has an impossible value.
    #[error("section {index} `{tag}`: {field} at byte {offset}: {problem}")]
    Section {
        /// Index of the section in the table.
        index: usize,
        /// Tag of the section.
        tag: Tag,
        /// The entry field's name as in docs/format.md.
        field: &'static str,
        /// Byte offset of the field (or of the data) that failed.
        offset: u64,
        /// What is wrong.
        problem: String,
    },
    /// The checksum of a section's uncompressed bytes does not match.
    #[error(
        "section {index} `{tag}` is damaged: checksum of its data at bytes {offset}..{end} is \
         {computed:#018x}, the table says {stored:#018x}"
    )]
    SectionChecksum {
        /// Index of the section in the table.
        index: usize,
        /// Tag of the section.
        tag: Tag,
        /// Start of the section's stored bytes.
        offset: u64,
        /// End of the section's stored bytes.
        end: u64,
        /// Checksum stored in the table.
        stored: u64,
        /// Checksum computed from the bytes.
        computed: u64,
    },
    /// A zstd-compressed section does not decompress to its declared length.
    #[error("section {index} `{tag}` is damaged: its zstd data at byte {offset} {problem}")]
    Decompress {
        /// Index of the section in the table.
        index: usize,
        /// Tag of the section.
        tag: Tag,
        /// Start of the section's stored bytes.
        offset: u64,
        /// What went wrong.
        problem: String,
    },
    /// Decompressing would exceed the configured memory limit.
    #[error(
        "section {index} `{tag}` at byte {offset} decompresses to {requested} bytes, over the \
         limit of {limit} bytes for this open (raise `ReadOptions::max_decompressed_bytes`)"
    )]
    Limit {
        /// Index of the section in the table.
        index: usize,
        /// Tag of the section.
        tag: Tag,
        /// Start of the section's stored bytes.
        offset: u64,
        /// Total bytes requested so far.
        requested: u64,
        /// The limit.
        limit: u64,
    },
    /// The manifest section is missing or cannot be parsed.
    #[error("manifest at byte {offset}: {problem}")]
    Manifest {
        /// Byte offset of the manifest data (0 when it is missing).
        offset: u64,
        /// What is wrong.
        problem: String,
    },
    /// No section has the requested tag.
    #[error("there is no section `{tag}`")]
    NoSuchSection {
        /// The tag asked for.
        tag: Tag,
    },
    /// A section was read with a type that does not match its element type.
    #[error("section {index} `{tag}` at byte {offset} holds {found}, but was read as {expected}")]
    TypeMismatch {
        /// Index of the section in the table.
        index: usize,
        /// Tag of the section.
        tag: Tag,
        /// Start of the section's stored bytes.
        offset: u64,
        /// The element type in the file, e.g. `f32x3`.
        found: String,
        /// The element type asked for.
        expected: String,
    },
    /// A typed view was asked of a container of another asset kind.
    #[error("the container holds a {found} asset, not a {expected} asset")]
    WrongKind {
        /// The kind the view reads.
        expected: AssetKind,
        /// The kind in the header.
        found: AssetKind,
    },
    /// The asset kind's major version is not the one the view reads.
    #[error(
        "{kind} asset version {major}.{minor} is not supported: this reader reads major version \
         {supported}"
    )]
    UnsupportedKindVersion {
        /// The asset kind.
        kind: AssetKind,
        /// Major version in the header.
        major: u16,
        /// Minor version in the header.
        minor: u16,
        /// The major version this reader reads.
        supported: u16,
    },
    /// A section the asset kind requires is missing.
    #[error("{kind} asset: the required section `{tag}` is missing")]
    MissingSection {
        /// The asset kind.
        kind: AssetKind,
        /// The missing tag.
        tag: Tag,
    },
    /// A section marked critical is not known to this reader of the asset kind.
    #[error(
        "{kind} asset: section {index} `{tag}` at byte {offset} is marked critical, but this \
         reader does not know it; the file needs a newer reader"
    )]
    UnknownCriticalSection {
        /// The asset kind.
        kind: AssetKind,
        /// Index of the section in the table.
        index: usize,
        /// Tag of the section.
        tag: Tag,
        /// Byte offset of the section's table entry.
        offset: u64,
    },
    /// A section's content breaks a rule of its asset kind.
    #[error("{kind} asset: section `{tag}` at byte {offset}: {problem}")]
    InvalidAsset {
        /// The asset kind.
        kind: AssetKind,
        /// Tag of the offending section.
        tag: Tag,
        /// Byte offset of the offending data.
        offset: u64,
        /// What is wrong.
        problem: String,
    },
    /// A container could not be built from the sections given to the writer.
    #[error("cannot build the container: {problem}")]
    Build {
        /// What is wrong.
        problem: String,
    },
}

/// Result alias of the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// `true` when the error is about the bytes of a container (a damaged or foreign file)
    /// rather than about the file system, the host or the caller.
    pub fn is_damage(&self) -> bool {
        !matches!(
            self,
            Error::Io { .. } | Error::Write { .. } | Error::BigEndianHost | Error::Build { .. }
        )
    }
}
