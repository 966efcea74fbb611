//! `seam info`: describe a container.

use std::path::PathBuf;

use indicatif::HumanBytes;
use seam_formats::{Container, SectionInfo};
use serde_json::{Value, json};

use super::{CliResult, Failure, open};

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  seam info torus.seam\n  seam info torus.seam --json | jq .sections"
)]
pub(crate) struct Args {
    /// The asset file.
    file: PathBuf,
    /// Print machine-readable JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(args: &Args) -> CliResult {
    let c = open(&args.file)?;
    if args.json {
        let text = serde_json::to_string_pretty(&describe_json(&c)).map_err(Failure::input)?;
        println!("{text}");
    } else {
        print!("{}", describe(&c));
    }
    Ok(())
}

fn version(major: u16, minor: u16) -> String {
    format!("{major}.{minor}")
}

/// The JSON description printed by `seam info --json`.
pub(crate) fn describe_json(c: &Container) -> Value {
    let h = c.header();
    let sections: Vec<Value> = c.sections().iter().map(section_json).collect();
    json!({
        "file": c.path().map(|p| p.display().to_string()),
        "format_version": version(h.format_major, h.format_minor),
        "kind": c.kind().name(),
        "kind_code": c.kind().code(),
        "kind_version": version(h.kind_major, h.kind_minor),
        "flags": h.flags,
        "file_length": c.file_len(),
        "sections": sections,
        "manifest": serde_json::to_value(c.manifest()).unwrap_or(Value::Null),
    })
}

fn section_json(s: &SectionInfo) -> Value {
    json!({
        "index": s.index,
        "tag": s.tag.as_str(),
        "type": s.type_name(),
        "count": s.element_count,
        "offset": s.offset,
        "stored_length": s.stored_len,
        "uncompressed_length": s.uncompressed_len,
        "compression": s.compression.name(),
        "critical": s.flags.is_critical(),
        "checksum": format!("{:016x}", s.checksum),
    })
}

/// The text description printed by `seam info`.
pub(crate) fn describe(c: &Container) -> String {
    use std::fmt::Write;
    let h = c.header();
    let mut out = String::new();
    let name = c
        .path()
        .map_or_else(|| "<memory>".to_owned(), |p| p.display().to_string());
    let _ = writeln!(
        out,
        "{name}: Seam container {}, {} ({} bytes){}",
        version(h.format_major, h.format_minor),
        HumanBytes(c.file_len()),
        c.file_len(),
        if c.is_mapped() { ", memory-mapped" } else { "" }
    );
    let _ = writeln!(
        out,
        "kind:     {} (layout {})",
        c.kind(),
        version(h.kind_major, h.kind_minor)
    );
    let _ = writeln!(out, "flags:    {:#010x}", h.flags);
    let _ = writeln!(out, "sections: {}", c.sections().len());
    let _ = writeln!(
        out,
        "  {:>3}  {:<8}  {:<7}  {:>12}  {:>11}  {:>12}  {:<4}  flags",
        "#", "tag", "type", "count", "stored", "uncompressed", "comp"
    );
    for s in c.sections() {
        let _ = writeln!(
            out,
            "  {:>3}  {:<8}  {:<7}  {:>12}  {:>11}  {:>12}  {:<4}  {}",
            s.index,
            s.tag,
            s.type_name(),
            s.element_count,
            HumanBytes(s.stored_len).to_string(),
            HumanBytes(s.uncompressed_len).to_string(),
            s.compression,
            if s.flags.is_critical() {
                "critical"
            } else {
                "-"
            }
        );
    }
    let _ = writeln!(out, "manifest:");
    for line in c.manifest().to_pretty_json().lines() {
        let _ = writeln!(out, "  {line}");
    }
    out
}
