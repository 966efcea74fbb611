//! `seam query`: field values of an hp-SDF or a density map for points read from stdin.

use std::io::{BufRead, BufWriter, Write};
use std::path::PathBuf;
use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use seam_formats::AssetKind;
use seam_runtime::boundary::{BoundarySample, DensityMap};
use seam_runtime::sdf::HpSdf;

use super::{CliResult, Failure, open};

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Reads one point per line from standard input, as three numbers \
`x y z` separated by spaces, tabs or commas, in the asset's query frame (the mesh's own units, \
or the normalized frame for hp-SDFs baked with --normalize). Writes one line per point, in the \
same order:\n\
  hp-SDF:      `d`, or `d gx gy gz` with --gradient\n\
  density map: `phi rho` (and `volume` for maps with a volume map), or with --gradient\n\
               `phi gx gy gz rho rx ry rz` (and `volume vx vy vz`)\n\
Outside the density map's kept cells phi is `inf` and the other values are 0. A malformed \
line stops the command with exit code 2 and names the line.\n\n\
Examples:\n  printf '0 0 0\\n0.1 0.2 0.3\\n' | seam query bunny.seam --gradient\n  \
printf '0 0.1 0\\n' | seam query bunny-density.seam"
)]
pub(crate) struct Args {
    /// The hp-SDF or density-map asset.
    file: PathBuf,
    /// Also write the gradients.
    #[arg(long)]
    gradient: bool,
}

/// Points are answered in batches of this many lines (in parallel).
const BATCH: usize = 1 << 16;

/// Answers one batch of points by writing one line per point.
type Answer<'a> = dyn FnMut(&[Point3<f64>], &mut dyn Write) -> std::io::Result<()> + 'a;

pub(crate) fn run(args: &Args) -> CliResult {
    let container = Arc::new(open(&args.file)?);
    match container.kind() {
        AssetKind::HpSdf => {
            let sdf =
                HpSdf::from_container(container).map_err(|e| Failure::container(e, &args.file))?;
            let mut values = vec![0.0; BATCH];
            let mut grads = vec![(0.0, Vector3::zeros()); BATCH];
            let gradient = args.gradient;
            answer_stdin(&mut |points, out| {
                let n = points.len();
                if gradient {
                    sdf.distances_and_gradients(points, &mut grads[..n]);
                    for (d, g) in &grads[..n] {
                        writeln!(out, "{d} {} {} {}", g.x, g.y, g.z)?;
                    }
                } else {
                    sdf.distances(points, &mut values[..n]);
                    for d in &values[..n] {
                        writeln!(out, "{d}")?;
                    }
                }
                Ok(())
            })
        }
        AssetKind::DensityMap => {
            let map = DensityMap::from_container(container)
                .map_err(|e| Failure::container(e, &args.file))?;
            let volume = map.get().has_volume();
            let mut samples = vec![BoundarySample::OUTSIDE; BATCH];
            let gradient = args.gradient;
            answer_stdin(&mut |points, out| {
                let n = points.len();
                map.get().sample_many(points, &mut samples[..n]);
                for s in &samples[..n] {
                    let (g, r, v) = (s.grad_phi, s.grad_rho, s.grad_volume);
                    match (gradient, volume) {
                        (false, false) => writeln!(out, "{} {}", s.phi, s.rho)?,
                        (false, true) => writeln!(out, "{} {} {}", s.phi, s.rho, s.volume)?,
                        (true, false) => writeln!(
                            out,
                            "{} {} {} {} {} {} {} {}",
                            s.phi, g.x, g.y, g.z, s.rho, r.x, r.y, r.z
                        )?,
                        (true, true) => writeln!(
                            out,
                            "{} {} {} {} {} {} {} {} {} {} {} {}",
                            s.phi, g.x, g.y, g.z, s.rho, r.x, r.y, r.z, s.volume, v.x, v.y, v.z
                        )?,
                    }
                }
                Ok(())
            })
        }
        other => Err(Failure::input(anyhow::anyhow!(
            "{} is a {other} asset; `seam query` answers hp-SDFs and density maps",
            args.file.display()
        ))),
    }
}

/// Reads points from standard input in batches and lets `answer` write their lines.
fn answer_stdin(answer: &mut Answer<'_>) -> CliResult {
    let stdin = std::io::stdin();
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let io = |e: std::io::Error| {
        Failure::input(anyhow::Error::new(e).context("writing to standard output"))
    };
    let mut points = Vec::with_capacity(BATCH);
    for (i, line) in stdin.lock().lines().enumerate() {
        let line_no = i + 1;
        let line = line.map_err(|e| {
            Failure::input(
                anyhow::Error::new(e).context(format!("reading line {line_no} of standard input")),
            )
        })?;
        let parsed: Option<Vec<f64>> = line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .map(|s| s.parse::<f64>().ok())
            .collect();
        match parsed.as_deref() {
            Some(&[x, y, z]) => points.push(Point3::new(x, y, z)),
            _ => {
                return Err(Failure::input(anyhow::anyhow!(
                    "line {line_no} of standard input is not three numbers `x y z`: {line:?}"
                )));
            }
        }
        if points.len() == BATCH {
            answer(&points, &mut out).map_err(io)?;
            points.clear();
        }
    }
    answer(&points, &mut out).map_err(io)?;
    out.flush().map_err(io)?;
    Ok(())
}
