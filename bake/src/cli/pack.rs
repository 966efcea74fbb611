//! `seam pack` and `seam unpack`: rewrite a container with other section compression.

use std::path::{Path, PathBuf};

use indicatif::HumanBytes;
use seam_formats::{Compression, ContainerWriter};

use super::{CliResult, Failure, open, write_error};

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Every section is stored zstd-compressed; readers decompress them at \
                        open. The manifest, tags and order are kept, so `seam unpack` restores \
                        the raw file byte for byte.\n\n\
                        Example:\n  seam pack torus.seam -o torus.packed.seam --level 19"
)]
pub(crate) struct PackArgs {
    /// The asset file.
    file: PathBuf,
    /// Where to write the packed asset (may be the input itself).
    #[arg(short, long)]
    output: PathBuf,
    /// zstd level, 1 (fast) to 22 (small).
    #[arg(long, default_value_t = seam_formats::writer::DEFAULT_ZSTD_LEVEL,
          value_parser = clap::value_parser!(i32).range(1..=22))]
    level: i32,
}

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Every section is stored raw, so the runtime maps it without a copy.\n\n\
                        Example:\n  seam unpack torus.packed.seam -o torus.seam"
)]
pub(crate) struct UnpackArgs {
    /// The asset file.
    file: PathBuf,
    /// Where to write the raw asset (may be the input itself).
    #[arg(short, long)]
    output: PathBuf,
}

pub(crate) fn run_pack(args: &PackArgs) -> CliResult {
    rewrite(&args.file, &args.output, Compression::Zstd, args.level)
}

pub(crate) fn run_unpack(args: &UnpackArgs) -> CliResult {
    rewrite(
        &args.file,
        &args.output,
        Compression::None,
        seam_formats::writer::DEFAULT_ZSTD_LEVEL,
    )
}

fn rewrite(input: &Path, output: &Path, compression: Compression, level: i32) -> CliResult {
    let c = open(input)?;
    // A file that is damaged must not be laundered into one with fresh checksums.
    if let Some(e) = c.verify_all().into_iter().next() {
        return Err(Failure::container(e, input));
    }
    let mut w = ContainerWriter::repack(&c, compression);
    w.zstd_level(level);
    let written = w.write_atomic(output).map_err(write_error(output))?;
    let before = c.file_len();
    println!(
        "{} ({}) -> {} ({}, {:.1} % of the input), sections stored {}",
        input.display(),
        HumanBytes(before),
        output.display(),
        HumanBytes(written),
        100.0 * written as f64 / before.max(1) as f64,
        compression
    );
    Ok(())
}
