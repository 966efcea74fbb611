//! Command-line parsing and dispatch of `seam`.

mod bake;
mod bake_density;
mod bake_sdf;
mod bake_tets;
mod completions;
mod demo;
mod info;
mod inspect;
mod pack;
mod query;
mod run;
mod verify;

use std::path::Path;

use clap::{Parser, Subcommand};
use seam_formats::Container;

/// Bake triangle meshes and analytic shapes into physics assets, and inspect and check them.
#[derive(Debug, Parser)]
#[command(
    name = "seam",
    version,
    after_help = "Exit codes: 0 success, 1 a failed check (damaged or invalid file), \
                  2 a usage or input error.\n\n\
                  Examples:\n  \
                  seam demo -o seam-demo\n  \
                  seam bake grid --shape torus --resolution 64 -o torus.seam\n  \
                  seam info torus.seam --json\n  \
                  seam verify torus.seam\n  \
                  seam bake sdf bunny.obj -o bunny.seam\n  \
                  printf '0 0 0\\n' | seam query bunny.seam --gradient\n  \
                  seam pack torus.seam -o torus.packed.seam\n  \
                  seam run assets/scenes/dam_break.json -o out/dam_break"
)]
pub(crate) struct Cli {
    /// Print nothing but errors (no progress bars, no summaries; `--json` output stays).
    #[arg(short, long, global = true)]
    quiet: bool,
    /// Log what each step does to standard error: -v steps, -vv details, -vvv everything.
    #[arg(short, long, global = true, action = clap::ArgAction::Count, conflicts_with = "quiet")]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

/// Whether `-q` was given (set once, before the command runs).
static QUIET: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether `-q/--quiet` was given: commands print no progress and no text summaries.
pub(crate) fn quiet() -> bool {
    QUIET.load(std::sync::atomic::Ordering::Relaxed)
}

/// Where progress bars draw: standard error, and only when standard output is a terminal too
/// (a run whose output goes to a pipe or a file shows no bars; indicatif itself hides them
/// when standard error is not a terminal); nowhere with `-q`.
pub(crate) fn progress_target() -> indicatif::ProgressDrawTarget {
    use std::io::IsTerminal;
    if quiet() || !std::io::stdout().is_terminal() {
        indicatif::ProgressDrawTarget::hidden()
    } else {
        indicatif::ProgressDrawTarget::stderr()
    }
}

/// Logs the stages a progress callback goes through (at `-v`): each new stage when it starts,
/// and the previous one with its duration.
pub(crate) struct StageLog {
    current: String,
    since: std::time::Instant,
}

impl StageLog {
    pub(crate) fn new() -> StageLog {
        StageLog {
            current: String::new(),
            since: std::time::Instant::now(),
        }
    }

    /// Notes that the work is in `stage` now.
    pub(crate) fn stage(&mut self, stage: &str) {
        if stage == self.current {
            return;
        }
        self.finish();
        tracing::info!(stage = %stage, "stage started");
        self.current = stage.to_owned();
        self.since = std::time::Instant::now();
    }

    /// Logs the end of the current stage.
    pub(crate) fn finish(&mut self) {
        if !self.current.is_empty() {
            tracing::info!(
                stage = %self.current,
                seconds = self.since.elapsed().as_secs_f64(),
                "stage done"
            );
            self.current.clear();
        }
    }
}

impl Drop for StageLog {
    fn drop(&mut self) {
        self.finish();
    }
}

/// Sets up `-q` and the `-v` log levels (tracing to standard error; warnings by default).
fn init_output(quiet: bool, verbose: u8) {
    QUIET.store(quiet, std::sync::atomic::Ordering::Relaxed);
    let level = match (quiet, verbose) {
        (true, _) => tracing::Level::ERROR,
        (false, 0) => tracing::Level::WARN,
        (false, 1) => tracing::Level::INFO,
        (false, 2) => tracing::Level::DEBUG,
        _ => tracing::Level::TRACE,
    };
    // A second initialisation (tests calling `run` twice) keeps the first subscriber.
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(level)
        .with_target(false)
        .without_time()
        .try_init();
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print an asset's kind, versions, sections and manifest.
    Info(info::Args),
    /// Validate an asset completely, checksums included (exit 1 when damaged).
    Verify(verify::Args),
    /// Rewrite an asset with every section zstd-compressed, for shipping.
    Pack(pack::PackArgs),
    /// Rewrite an asset with every section stored raw, for zero-copy mapping.
    Unpack(pack::UnpackArgs),
    /// Bake an asset.
    #[command(subcommand)]
    Bake(bake::Command),
    /// Answer signed distance queries from an hp-SDF for points on standard input.
    Query(query::Args),
    /// Simulate a scene file (DFSPH fluid, density-map boundaries) and write frames.
    Run(run::Args),
    /// Bake the demo assets into a directory and describe them.
    Demo(demo::Args),
    /// Draw an asset (hp-SDF, density map, tet mesh) as PNG images or a rerun recording.
    Inspect(inspect::InspectArgs),
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell).
    Completions(completions::CompletionsArgs),
    /// Write the manual pages of seam and its subcommands.
    Man(completions::ManArgs),
}

/// A failed command: the message and the exit code.
pub(crate) struct Failure {
    pub(crate) code: u8,
    pub(crate) error: anyhow::Error,
}

/// Exit code of a failed check: a damaged or invalid file.
pub(crate) const EXIT_CHECK: u8 = 1;
/// Exit code of a usage or input error.
pub(crate) const EXIT_INPUT: u8 = 2;

impl Failure {
    /// A usage or input error (exit code 2).
    pub(crate) fn input(error: impl Into<anyhow::Error>) -> Failure {
        Failure {
            code: EXIT_INPUT,
            error: error.into(),
        }
    }

    /// A failed check (exit code 1).
    pub(crate) fn check(error: impl Into<anyhow::Error>) -> Failure {
        Failure {
            code: EXIT_CHECK,
            error: error.into(),
        }
    }

    /// A container error: damage is a failed check, anything else an input error.
    pub(crate) fn container(error: seam_formats::Error, path: &Path) -> Failure {
        let code = if error.is_damage() {
            EXIT_CHECK
        } else {
            EXIT_INPUT
        };
        Failure {
            code,
            error: anyhow::Error::new(error).context(format!("{}", path.display())),
        }
    }
}

pub(crate) type CliResult<T = ()> = Result<T, Failure>;

/// Opens a container, classifying failures for the exit code.
pub(crate) fn open(path: &Path) -> CliResult<Container> {
    Container::open(path).map_err(|e| match e {
        // The path is already in the message of I/O errors.
        e @ seam_formats::Error::Io { .. } => Failure::input(e),
        e => Failure::container(e, path),
    })
}

/// Prints the summary of a bake as one JSON object on standard output (the `--json` of the
/// bake subcommands): the output path, the bytes written, and the manifest's kind, source,
/// parameters and stats.
pub(crate) fn print_bake_json(output: &Path, bytes: u64, manifest: &seam_formats::Manifest) {
    let summary = serde_json::json!({
        "output": output.display().to_string(),
        "bytes": bytes,
        "kind": manifest.kind,
        "source": manifest.source,
        "parameters": manifest.parameters,
        "stats": manifest.stats,
    });
    println!("{summary}");
}

/// Reports a written asset the way every bake subcommand does: the JSON summary with
/// `--json` ([`print_bake_json`]), otherwise a log line. Returns `true` when the command's
/// human-readable summary should follow (neither `--json` nor `-q`).
pub(crate) fn report_written(
    output: &Path,
    bytes: u64,
    manifest: &seam_formats::Manifest,
    json: bool,
) -> bool {
    if json {
        print_bake_json(output, bytes, manifest);
        return false;
    }
    tracing::info!(output = %output.display(), bytes, "asset written");
    !quiet()
}

/// Maps a failure to write `path` to an input error that names it.
pub(crate) fn write_error(path: &Path) -> impl FnOnce(seam_formats::Error) -> Failure + '_ {
    move |e| Failure::input(anyhow::Error::new(e).context(format!("writing {}", path.display())))
}

pub(crate) fn run(cli: Cli) -> CliResult {
    init_output(cli.quiet, cli.verbose);
    match cli.command {
        Command::Info(args) => info::run(&args),
        Command::Verify(args) => verify::run(&args),
        Command::Pack(args) => pack::run_pack(&args),
        Command::Unpack(args) => pack::run_unpack(&args),
        Command::Bake(cmd) => bake::run(cmd),
        Command::Query(args) => query::run(&args),
        Command::Run(args) => run::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::Completions(args) => completions::run_completions(&args),
        Command::Man(args) => completions::run_man(&args),
        Command::Inspect(args) => inspect::run(&args),
    }
}
