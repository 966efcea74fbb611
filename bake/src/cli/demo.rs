//! `seam demo`: the main job of the README, end to end.

use std::path::PathBuf;

use super::bake::{GridArgs, bake_grid};
use super::{CliResult, Failure, info, open};

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Bakes the dense signed distance grid of a torus into DIR and prints \
                        what `seam info` prints about it.\n\n\
                        Example:\n  cargo run --release -p seam-bake -- demo -o seam-demo"
)]
pub(crate) struct Args {
    /// Directory for the demo's assets (created if missing).
    #[arg(short, long, default_value = "seam-demo")]
    output: PathBuf,
}

pub(crate) fn run(args: &Args) -> CliResult {
    std::fs::create_dir_all(&args.output).map_err(|e| {
        Failure::input(anyhow::Error::new(e).context(format!(
            "cannot create the demo directory {}",
            args.output.display()
        )))
    })?;
    let grid = args.output.join("torus-grid.seam");
    bake_grid(&GridArgs::demo(grid.clone()))?;
    let c = open(&grid)?;
    c.verify().map_err(|e| Failure::container(e, &grid))?;
    println!();
    print!("{}", info::describe(&c));
    Ok(())
}
