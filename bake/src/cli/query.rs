//! `seam query`: distances from an hp-SDF for points read from stdin.

use std::io::{BufRead, BufWriter, Write};
use std::path::PathBuf;
use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use seam_runtime::sdf::HpSdf;

use super::{CliResult, Failure, open};

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Reads one point per line from standard input, as three numbers \
`x y z` separated by spaces, tabs or commas, in the asset's query frame (the mesh's own units, \
or the normalized frame for assets baked with --normalize). Writes one line per point, in the \
same order: the signed distance `d`, or `d gx gy gz` with --gradient. A malformed line stops \
the command with exit code 2 and names the line.\n\n\
Example:\n  printf '0 0 0\\n0.1 0.2 0.3\\n' | seam query bunny.seam --gradient"
)]
pub(crate) struct Args {
    /// The hp-SDF asset.
    file: PathBuf,
    /// Also write the gradient.
    #[arg(long)]
    gradient: bool,
}

/// Points are answered in batches of this many lines (in parallel).
const BATCH: usize = 1 << 16;

pub(crate) fn run(args: &Args) -> CliResult {
    let container = open(&args.file)?;
    let sdf = HpSdf::from_container(Arc::new(container))
        .map_err(|e| Failure::container(e, &args.file))?;
    let stdin = std::io::stdin();
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let mut points = Vec::with_capacity(BATCH);
    let mut values = vec![0.0; BATCH];
    let mut grads = vec![(0.0, Vector3::zeros()); BATCH];
    let mut line_no = 0usize;
    let mut flush = |points: &mut Vec<Point3<f64>>, out: &mut BufWriter<_>| -> CliResult {
        let n = points.len();
        let io = |e: std::io::Error| {
            Failure::input(anyhow::Error::new(e).context("writing to standard output"))
        };
        if args.gradient {
            sdf.distances_and_gradients(points, &mut grads[..n]);
            for (d, g) in &grads[..n] {
                writeln!(out, "{d} {} {} {}", g.x, g.y, g.z).map_err(io)?;
            }
        } else {
            sdf.distances(points, &mut values[..n]);
            for d in &values[..n] {
                writeln!(out, "{d}").map_err(io)?;
            }
        }
        points.clear();
        Ok(())
    };
    for line in stdin.lock().lines() {
        line_no += 1;
        let line = line.map_err(|e| {
            Failure::input(
                anyhow::Error::new(e).context(format!("reading line {line_no} of standard input")),
            )
        })?;
        let fields: Vec<&str> = line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .collect();
        let parsed: Option<Vec<f64>> = fields.iter().map(|s| s.parse::<f64>().ok()).collect();
        match parsed.as_deref() {
            Some(&[x, y, z]) => points.push(Point3::new(x, y, z)),
            _ => {
                return Err(Failure::input(anyhow::anyhow!(
                    "line {line_no} of standard input is not three numbers `x y z`: {line:?}"
                )));
            }
        }
        if points.len() == BATCH {
            flush(&mut points, &mut out)?;
        }
    }
    flush(&mut points, &mut out)?;
    out.flush()
        .map_err(|e| Failure::input(anyhow::Error::new(e).context("writing to standard output")))?;
    Ok(())
}
