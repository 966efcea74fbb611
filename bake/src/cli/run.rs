//! `seam run`: simulate a scene file and write frames, statistics and a summary.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use seam_bake::frames::{self, STATS_HEADER};
use seam_bake::scene::{FrameFormat, Scene};
use seam_bake::simulation::{Simulation, quaternion_wxyz};
use serde_json::json;

use super::{CliResult, Failure};

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Reads a scene (docs/scenes.md), bakes or reuses the density map of \
every boundary (cached under DIR/cache, keyed by a hash of the geometry and its parameters), \
and simulates the fluid with DFSPH. Writes into DIR:\n  \
frames/particles_NNNN.vtk (and .ply)  particles per frame (ParaView; splashsurf reads the PLY)\n  \
stats.csv                           one row per step (iterations, errors, energy, timings)\n  \
bodies.csv                          boundary transforms per frame\n  \
summary.json                        totals and averages\n\
With --rrd OUT.rrd (a seam built with the cargo feature `rerun`), also a rerun recording: \
fluid/particles coloured by speed, boundaries/I/surface placed by boundaries/I, stats/* per \
frame (docs/scenes.md).\n\n\
Examples:\n  seam run assets/scenes/dam_break.json -o out/dam_break\n  \
seam run assets/scenes/obstacle.json -o out/obstacle --until 1 --fps 30 --threads 2\n  \
seam run assets/scenes/dam_break.json --rrd dam_break.rrd && rerun dam_break.rrd"
)]
pub(crate) struct Args {
    /// The scene file (JSON).
    scene: PathBuf,
    /// Output directory (created if missing).
    #[arg(short, long, value_name = "DIR")]
    output: Option<PathBuf>,
    /// Stop at this simulated time instead of the scene's `output.until` (s).
    #[arg(long, value_name = "T")]
    until: Option<f64>,
    /// Frames per simulated second instead of the scene's `output.fps` (0: none).
    #[arg(long, value_name = "F")]
    fps: Option<f64>,
    /// Worker threads (default: all cores). A fixed count gives bit-identical runs.
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Density-map cache directory (default DIR/cache).
    #[arg(long, value_name = "DIR")]
    cache: Option<PathBuf>,
    /// Also write a rerun recording of the run, one entry per frame (needs a seam built with
    /// `--features rerun`).
    #[arg(long, value_name = "OUT.rrd")]
    rrd: Option<PathBuf>,
}

/// What a run measured, for the summary and the demo.
pub(crate) struct RunSummary {
    pub(crate) steps: usize,
    pub(crate) particles: usize,
    pub(crate) seconds: f64,
    pub(crate) avg_density_iterations: f64,
    pub(crate) avg_divergence_iterations: f64,
    pub(crate) max_density_error: f64,
    pub(crate) min_boundary_distance: f64,
    pub(crate) frames: usize,
}

pub(crate) fn run(args: &Args) -> CliResult {
    // Refuse a recording that cannot be written before baking or creating anything.
    if let Some(rrd) = &args.rrd {
        if !cfg!(feature = "rerun") {
            return Err(Failure::input(anyhow::anyhow!(
                "this seam was built without rerun recordings, so it cannot write {}; rebuild \
it with the cargo feature `rerun` (`cargo install --path bake --features rerun`), or drop --rrd",
                rrd.display()
            )));
        }
        let dir = rrd
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        if !dir.is_dir() {
            return Err(Failure::input(anyhow::anyhow!(
                "cannot write the recording {}: {} is not a directory",
                rrd.display(),
                dir.display()
            )));
        }
    }
    let mut scene = Scene::load(&args.scene).map_err(Failure::input)?;
    if let Some(t) = args.until {
        scene.output.until = t;
    }
    if let Some(f) = args.fps {
        scene.output.fps = f;
    }
    scene.validate(&args.scene).map_err(Failure::input)?;
    if let Some(n) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .map_err(Failure::input)?;
    }
    let output = args.output.clone().unwrap_or_else(|| {
        let stem = args
            .scene
            .file_stem()
            .map_or_else(|| "scene".into(), |s| s.to_string_lossy().into_owned());
        PathBuf::from("out").join(stem)
    });
    let scene_dir = args
        .scene
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_path_buf();
    let cache = args.cache.clone().unwrap_or_else(|| output.join("cache"));
    run_scene(
        &scene,
        &scene_dir,
        &output,
        &cache,
        args.rrd.as_deref(),
        super::quiet(),
    )
    .map(|_| ())
}

fn io_failure(path: &Path) -> impl Fn(std::io::Error) -> Failure + '_ {
    move |e| Failure::input(anyhow::Error::new(e).context(format!("writing {}", path.display())))
}

fn bar(quiet: bool, len: u64, template: &str) -> ProgressBar {
    let target = if quiet {
        ProgressDrawTarget::hidden()
    } else {
        super::progress_target()
    };
    let bar = ProgressBar::with_draw_target(Some(len), target);
    bar.set_style(
        ProgressStyle::with_template(template)
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar
}

/// Runs `scene` into `output`; shared with `seam demo`.
pub(crate) fn run_scene(
    scene: &Scene,
    scene_dir: &Path,
    output: &Path,
    cache: &Path,
    rrd: Option<&Path>,
    quiet: bool,
) -> CliResult<RunSummary> {
    let frames_dir = output.join("frames");
    let baking = bar(quiet, 1000, "{elapsed_precise} [{bar:30}] {msg}");
    let mut stages = super::StageLog::new();
    let mut progress = |stage: &str, f: f64| {
        stages.stage(stage);
        baking.set_position((f.clamp(0.0, 1.0) * 1000.0) as u64);
        baking.set_message(stage.to_owned());
    };
    let mut sim =
        Simulation::new(scene, scene_dir, cache, &mut progress).map_err(Failure::input)?;
    stages.finish();
    baking.finish_and_clear();
    // Only now, with a scene that can run: no output directory for a refused scene.
    std::fs::create_dir_all(&frames_dir).map_err(io_failure(&frames_dir))?;
    let say = |s: String| {
        if !quiet {
            println!("{s}");
        }
    };
    for (i, b) in sim.boundaries.iter().enumerate() {
        say(format!(
            "boundaries[{i}]: {} {} ({:.1} MB{})",
            if b.baked { "baked" } else { "reused" },
            b.path.display(),
            b.bytes as f64 / 1e6,
            if b.baked {
                format!(", {:.1} s", b.seconds)
            } else {
                String::new()
            }
        ));
    }
    for (i, k) in sim.boundary_particles.iter().enumerate() {
        if *k > 0 {
            say(format!(
                "boundaries[{i}]: {k} boundary particles (Akinci et al. 2012)"
            ));
        }
    }
    for (i, b) in sim.solver.boundaries.iter().enumerate() {
        if let Some(body) = sim.solver.body_of(i) {
            say(format!(
                "boundaries[{i}]: rigid body of {:.3} kg, centre of mass {:?}, {} contact points{}",
                body.mass_properties.mass,
                body.position.as_slice(),
                body.contact_points.len(),
                if b.friction > 0.0 {
                    format!(", fluid friction µ = {}", b.friction)
                } else {
                    String::new()
                }
            ));
        }
    }
    let n = sim.solver.particles.len();
    say(format!(
        "{n} fluid particles (r_p = {} m){}",
        scene.solver.particle_radius,
        match (sim.pushed_particles, sim.removed_particles) {
            (0, 0) => String::new(),
            (p, 0) => format!(
                "; {p} pushed out of a boundary they started in (relaxed to rest density in {} \
                 pseudo-steps, largest density error {:.2} %)",
                sim.relaxation.0,
                100.0 * sim.relaxation.1
            ),
            (0, r) => format!("; {r} removed because they start inside a boundary"),
            (p, r) => format!(
                "; {p} pushed out of a boundary they started in, {r} removed (inside a boundary)"
            ),
        }
    ));
    let out = &scene.output;
    let write_frame = |sim: &Simulation, frame: usize| -> CliResult {
        let p = &sim.solver.particles;
        for f in &out.formats {
            let path = frames_dir.join(format!(
                "particles_{frame:04}.{}",
                match f {
                    FrameFormat::Vtk => "vtk",
                    FrameFormat::Ply => "ply",
                }
            ));
            match f {
                FrameFormat::Vtk => frames::write_vtk(&path, p, &sim.solver.pressures()),
                FrameFormat::Ply => frames::write_ply(&path, p),
            }
            .map_err(io_failure(&path))?;
        }
        Ok(())
    };
    let mut stats = String::from(STATS_HEADER);
    stats.push('\n');
    let mut bodies = String::from("frame,time,boundary,tx,ty,tz,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz\n");
    let log_bodies = |sim: &Simulation, frame: usize, bodies: &mut String| {
        for (i, b) in sim.solver.boundaries.iter().enumerate() {
            let [qw, qx, qy, qz] = quaternion_wxyz(&b.rotation);
            let (t, v, w) = (b.translation, b.linear_velocity, b.angular_velocity);
            let _ = writeln!(
                bodies,
                "{frame},{:.6},{i},{},{},{},{qw},{qx},{qy},{qz},{},{},{},{},{},{}",
                sim.solver.time(),
                t.x,
                t.y,
                t.z,
                v.x,
                v.y,
                v.z,
                w.x,
                w.y,
                w.z
            );
        }
    };
    let frame_dt = if out.fps > 0.0 {
        1.0 / out.fps
    } else {
        f64::INFINITY
    };
    let mut recording = match rrd {
        Some(path) => Some(Recording::create(path, &sim)?),
        None => None,
    };
    let mut frame = 0;
    if out.fps > 0.0 {
        write_frame(&sim, frame)?;
        log_bodies(&sim, frame, &mut bodies);
        if let Some(r) = &mut recording {
            r.frame(frame, &sim, None)?;
        }
        frame += 1;
    }
    let running = bar(
        quiet,
        1000,
        "{elapsed_precise} [{bar:30}] {msg} (eta {eta})",
    );
    let start = Instant::now();
    let (mut steps, mut it_d, mut it_v) = (0usize, 0usize, 0usize);
    let (mut max_err, mut min_phi) = (0.0f64, f64::INFINITY);
    while sim.solver.time() < out.until {
        let s = sim.step();
        steps += 1;
        it_d += s.density_iterations;
        it_v += s.divergence_iterations;
        max_err = max_err.max(s.avg_density_error);
        min_phi = min_phi.min(s.min_boundary_distance);
        let t = sim.solver.time();
        stats.push_str(&frames::stats_row(t, n, &s));
        stats.push('\n');
        if !sim
            .solver
            .particles
            .x
            .iter()
            .all(|x| x.iter().all(|v| v.is_finite()))
        {
            return Err(Failure::check(anyhow::anyhow!(
                "the simulation became unstable at t = {t:.4} s (non-finite positions)"
            )));
        }
        while out.fps > 0.0 && t + 1e-9 >= frame as f64 * frame_dt {
            write_frame(&sim, frame)?;
            log_bodies(&sim, frame, &mut bodies);
            if let Some(r) = &mut recording {
                r.frame(frame, &sim, Some(&s))?;
            }
            frame += 1;
        }
        running.set_position((t / out.until * 1000.0).min(1000.0) as u64);
        running.set_message(format!(
            "t = {t:.3} s, Δt = {:.2} ms, iterations {}/{}, ρ error {:.3} %",
            s.dt * 1e3,
            s.density_iterations,
            s.divergence_iterations,
            s.avg_density_error * 100.0
        ));
    }
    running.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let write_text = |name: &str, text: &str| -> CliResult {
        let path = output.join(name);
        frames::write_atomic(&path, |w| w.write_all(text.as_bytes())).map_err(io_failure(&path))
    };
    write_text("stats.csv", &stats)?;
    write_text("bodies.csv", &bodies)?;
    if let (Some(r), Some(path)) = (recording, rrd) {
        let bytes = r.finish()?;
        say(format!(
            "rerun recording {} ({:.1} MB)",
            path.display(),
            bytes as f64 / 1e6
        ));
    }
    let summary = RunSummary {
        steps,
        particles: n,
        seconds,
        avg_density_iterations: it_d as f64 / steps.max(1) as f64,
        avg_divergence_iterations: it_v as f64 / steps.max(1) as f64,
        max_density_error: max_err,
        min_boundary_distance: min_phi,
        frames: frame,
    };
    let json = json!({
        "scene": scene.name,
        "particles": n,
        "removed_particles": sim.removed_particles,
        "pushed_particles": sim.pushed_particles,
        "relaxation_steps": sim.relaxation.0,
        "boundary_model": scene.solver.boundary_model,
        "boundary_particles": sim.boundary_particles,
        "simulated_seconds": sim.solver.time(),
        "steps": steps,
        "wall_seconds": seconds,
        "particle_steps_per_second": (n * steps) as f64 / seconds.max(1e-9),
        "avg_density_iterations": summary.avg_density_iterations,
        "avg_divergence_iterations": summary.avg_divergence_iterations,
        "max_avg_density_error": max_err,
        "min_boundary_distance": if min_phi.is_finite() { json!(min_phi) } else { json!(null) },
        "frames": frame,
        "threads": rayon::current_num_threads(),
    });
    write_text(
        "summary.json",
        &serde_json::to_string_pretty(&json).unwrap_or_default(),
    )?;
    say(format!(
        "simulated {:.3} s in {steps} steps and {seconds:.1} s wall ({:.0} particle-steps/s on {} threads); \
         iterations per step {:.2} density, {:.2} divergence; worst average density error {:.3} %; \
         smallest Φ at a particle {:.4} m; {frame} frames in {}",
        sim.solver.time(),
        (n * steps) as f64 / seconds.max(1e-9),
        rayon::current_num_threads(),
        summary.avg_density_iterations,
        summary.avg_divergence_iterations,
        max_err * 100.0,
        min_phi,
        frames_dir.display()
    ));
    Ok(summary)
}

/// The rerun recording of a run (`--rrd`); without the `rerun` feature `run` refuses `--rrd`
/// before a recording could be made.
struct Recording {
    #[cfg(feature = "rerun")]
    inner: seam_bake::run_recording::RunRecording,
}

impl Recording {
    #[cfg(feature = "rerun")]
    fn create(path: &Path, sim: &Simulation) -> CliResult<Recording> {
        let inner =
            seam_bake::run_recording::RunRecording::create(path, &sim.solver, 64).map_err(|e| {
                Failure::input(anyhow::Error::new(e).context(format!("{}", path.display())))
            })?;
        Ok(Recording { inner })
    }

    #[cfg(not(feature = "rerun"))]
    fn create(path: &Path, _: &Simulation) -> CliResult<Recording> {
        Err(Failure::input(anyhow::anyhow!(
            "{}: this seam was built without rerun recordings",
            path.display()
        )))
    }

    #[cfg(feature = "rerun")]
    fn frame(
        &mut self,
        frame: usize,
        sim: &Simulation,
        stats: Option<&seam_runtime::dfsph::StepStats>,
    ) -> CliResult {
        self.inner
            .frame(frame, &sim.solver, stats)
            .map_err(Failure::input)
    }

    #[cfg(not(feature = "rerun"))]
    fn frame(
        &mut self,
        _: usize,
        _: &Simulation,
        _: Option<&seam_runtime::dfsph::StepStats>,
    ) -> CliResult {
        Ok(())
    }

    #[cfg(feature = "rerun")]
    fn finish(self) -> CliResult<u64> {
        self.inner.finish().map_err(Failure::input)
    }

    #[cfg(not(feature = "rerun"))]
    fn finish(self) -> CliResult<u64> {
        Ok(0)
    }
}
