//! Rerun recordings of simulations (`seam run SCENE --rrd OUT.rrd`, cargo feature `rerun`):
//! the fluid particles coloured by speed, every boundary's surface placed by its transform,
//! and the step statistics, per frame (docs/scenes.md lists the entities).
//!
//! The recording streams to a temporary file next to the output while the simulation runs
//! (a long run does not accumulate in memory) and is renamed to its path by
//! [`RunRecording::finish`]; a run that fails leaves no partial recording.
//!
//! Entities:
//! - `boundaries/I` (Transform3D, per frame): boundary `I`'s rotation and translation;
//! - `boundaries/I/surface` (Mesh3D, static): the Φ = 0 surface of its density map in the
//!   map's frame ([`crate::inspect_scene::density_surface`]);
//! - `fluid/particles` (Points3D, per frame): positions, radius r_p, colour by speed
//!   (sequential from 0 to [`RunRecording::speed_scale`]);
//! - `stats/…` (Scalars, per frame, from the last step): `density_iterations`,
//!   `divergence_iterations`, `avg_density_error`, `kinetic_energy`, `min_boundary_distance`.
//!
//! Timelines: `frame` (sequence) and `sim_time` (seconds of simulated time).

use std::path::{Path, PathBuf};

use rerun::{Mesh3D, Points3D, RecordingStream, RecordingStreamBuilder, Scalars, Transform3D};
use seam_runtime::dfsph::{Dfsph, StepStats};

use crate::inspect::sequential;
use crate::inspect_rerun::RecordError;
use crate::inspect_scene;

/// A recording being written while a simulation runs.
pub struct RunRecording {
    rec: RecordingStream,
    tmp: tempfile::TempPath,
    path: PathBuf,
    speed_scale: f64,
}

fn rerun_error(e: impl std::fmt::Display) -> RecordError {
    RecordError::Rerun(e.to_string())
}

impl RunRecording {
    /// Starts a recording at `path` (written to a temporary file next to it until
    /// [`RunRecording::finish`]) and logs the boundaries' surfaces, extracted with
    /// `surface_resolution` lattice points along each map's longest axis.
    ///
    /// The speed colour scale is `√(2 |g| H)` with `H` the extent of the fluid along gravity
    /// at the start (the speed of a free fall from the top of the fluid to its bottom), 1 m/s
    /// without gravity.
    pub fn create(
        path: &Path,
        solver: &Dfsph,
        surface_resolution: u32,
    ) -> Result<RunRecording, RecordError> {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let tmp = tempfile::Builder::new()
            .prefix(".seam-")
            .suffix(".rrd.tmp")
            .tempfile_in(dir)
            .map_err(|e| RecordError::Rerun(format!("creating a file in {}: {e}", dir.display())))?
            .into_temp_path();
        let rec = RecordingStreamBuilder::new("seam-run")
            .default_enabled(true)
            .save(tmp.to_path_buf())
            .map_err(rerun_error)?;
        for (i, b) in solver.boundaries.iter().enumerate() {
            let surface = inspect_scene::density_surface(b.map.get(), surface_resolution);
            let mesh = Mesh3D::new(surface.positions.iter().copied())
                .with_triangle_indices(surface.triangles.iter().copied())
                .with_vertex_normals(surface.normals.iter().copied());
            rec.log_static(format!("boundaries/{i}/surface"), &mesh)
                .map_err(rerun_error)?;
        }
        let g = solver.params.gravity;
        let g_len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        let speed_scale = if g_len > 0.0 && !solver.particles.x.is_empty() {
            let heights = solver
                .particles
                .x
                .iter()
                .map(|x| -(x.x * g[0] + x.y * g[1] + x.z * g[2]) / g_len);
            let (lo, hi) = heights.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), h| {
                (lo.min(h), hi.max(h))
            });
            (2.0 * g_len * (hi - lo)).sqrt().max(1e-3)
        } else {
            1.0
        };
        Ok(RunRecording {
            rec,
            tmp,
            path: path.to_path_buf(),
            speed_scale,
        })
    }

    /// The speed at the top of the colour scale (m/s).
    pub fn speed_scale(&self) -> f64 {
        self.speed_scale
    }

    /// Logs frame `frame`: the particles, the boundaries' transforms and `stats` (the last
    /// step's statistics, when there was a step).
    pub fn frame(
        &mut self,
        frame: usize,
        solver: &Dfsph,
        stats: Option<&StepStats>,
    ) -> Result<(), RecordError> {
        let rec = &self.rec;
        rec.set_time_sequence("frame", frame as i64);
        rec.set_duration_secs("sim_time", solver.time());
        let p = &solver.particles;
        let colours = p.v.iter().map(|v| {
            let c = sequential(v.norm() / self.speed_scale);
            rerun::Color::from_rgb(c[0], c[1], c[2])
        });
        let points = Points3D::new(p.x.iter().map(|x| [x.x as f32, x.y as f32, x.z as f32]))
            .with_colors(colours)
            .with_radii([solver.params.particle_radius as f32]);
        rec.log("fluid/particles", &points).map_err(rerun_error)?;
        for (i, b) in solver.boundaries.iter().enumerate() {
            let q = b.rotation.quaternion();
            let t = b.translation;
            let transform = Transform3D::from_translation_rotation(
                [t.x as f32, t.y as f32, t.z as f32],
                rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]),
            );
            rec.log(format!("boundaries/{i}"), &transform)
                .map_err(rerun_error)?;
        }
        if let Some(s) = stats {
            for (name, value) in [
                ("density_iterations", s.density_iterations as f64),
                ("divergence_iterations", s.divergence_iterations as f64),
                ("avg_density_error", s.avg_density_error),
                ("kinetic_energy", s.kinetic_energy),
                ("min_boundary_distance", s.min_boundary_distance),
            ] {
                rec.log(format!("stats/{name}"), &Scalars::single(value))
                    .map_err(rerun_error)?;
            }
        }
        Ok(())
    }

    /// Flushes the recording and renames it to its path; returns its size in bytes.
    pub fn finish(self) -> Result<u64, RecordError> {
        self.rec.flush_blocking().map_err(rerun_error)?;
        // Dropping the stream closes the file sink and joins its writer thread.
        drop(self.rec);
        let bytes = std::fs::metadata(&self.tmp)
            .map_err(|e| RecordError::Rerun(e.to_string()))?
            .len();
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&self.tmp, std::fs::Permissions::from_mode(0o644))
                .map_err(|e| RecordError::Rerun(e.to_string()))?;
        }
        self.tmp.persist(&self.path).map_err(|e| {
            RecordError::Rerun(format!("writing {}: {}", self.path.display(), e.error))
        })?;
        Ok(bytes)
    }
}
