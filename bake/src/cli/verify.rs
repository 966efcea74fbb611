//! `seam verify`: full validation plus checksums.

use std::path::PathBuf;

use indicatif::HumanBytes;
use serde_json::json;

use super::{CliResult, Failure, open};

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Checks the header, the section table, every section's checksum and the \
                        rules of the asset kind.\n\
                        Exit codes: 0 sound, 1 damaged (the reason names the section), 2 usage \
                        or input error.\n\n\
                        Example:\n  seam verify torus.seam"
)]
pub(crate) struct Args {
    /// The asset file.
    file: PathBuf,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(args: &Args) -> CliResult {
    let path = args.file.display().to_string();
    let c = match open(&args.file) {
        Ok(c) => c,
        Err(f) => {
            if args.json && f.code == super::EXIT_CHECK {
                println!(
                    "{}",
                    json!({ "file": path, "ok": false, "errors": [format!("{:#}", f.error)] })
                );
            }
            return Err(f);
        }
    };
    let mut errors: Vec<String> = c.verify_all().iter().map(|e| e.to_string()).collect();
    if errors.is_empty()
        && let Err(e) = seam_formats::view::validate(&c)
    {
        errors.push(e.to_string());
    }
    // Bytes hashed: the content of every section, and the stored bytes of compressed ones.
    let checked: u64 = c
        .sections()
        .iter()
        .map(|s| match s.compression {
            seam_formats::Compression::None => s.uncompressed_len,
            seam_formats::Compression::Zstd => s.uncompressed_len + s.stored_len,
        })
        .sum();
    if args.json {
        println!(
            "{}",
            json!({ "file": path, "ok": errors.is_empty(), "sections": c.sections().len(),
                    "kind": c.kind().name(), "errors": errors })
        );
    } else if errors.is_empty() {
        println!(
            "{path}: OK ({}, {} sections, {} of section data checked)",
            c.kind(),
            c.sections().len(),
            HumanBytes(checked)
        );
    }
    if errors.is_empty() {
        Ok(())
    } else {
        Err(Failure::check(anyhow::anyhow!(
            "{path} is damaged:\n  {}",
            errors.join("\n  ")
        )))
    }
}
