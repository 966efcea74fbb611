//! Simulation outputs: particle frames as legacy VTK (ParaView) and binary PLY (splashsurf),
//! the per-step statistics table `stats.csv`, and boundary transforms per frame. Every file
//! is written to a temporary file in its directory and renamed, so a crash never leaves a
//! partial frame.
//!
//! ```
//! use seam_bake::frames::{write_ply, read_ply_positions};
//! use seam_runtime::dfsph::Particles;
//! let dir = tempfile::tempdir()?;
//! let p = Particles::block([0.0; 3], [0.1; 3], 0.025);
//! let path = dir.path().join("frame.ply");
//! write_ply(&path, &p)?;
//! assert_eq!(read_ply_positions(&path)?.len(), p.len());
//! # Ok::<(), std::io::Error>(())
//! ```

use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Read, Write};
use std::path::Path;

use seam_runtime::dfsph::{Particles, StepStats};
use vtkio::model::{
    Attribute, Attributes, ByteOrder, DataSet, PolyDataPiece, Version, VertexNumbers, Vtk,
};

/// Writes a file through `f` atomically: a temporary file next to `path`, readable by all
/// (mode 0644, as assets are), synced, then renamed to `path`; on error nothing is left
/// behind. Every non-container output of seam-bake (frames, images, meshes, recordings, scene
/// files, man pages) goes through here.
pub fn write_atomic(
    path: &Path,
    f: impl FnOnce(&mut BufWriter<&mut File>) -> io::Result<()>,
) -> io::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let mut tmp = tempfile::Builder::new()
        .prefix(".seam-")
        .suffix(".tmp")
        .tempfile_in(dir)?;
    {
        let mut w = BufWriter::new(tmp.as_file_mut());
        f(&mut w)?;
        w.flush()?;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file()
            .set_permissions(std::fs::Permissions::from_mode(0o644))?;
    }
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// The particles as legacy binary VTK polydata: points and one vertex cell each, with point
/// data `velocity` (vectors), `density`, `pressure` and `id` (scalars).
pub fn write_vtk(path: &Path, p: &Particles, pressure: &[f64]) -> io::Result<()> {
    let n = p.len();
    let points: Vec<f32> =
        p.x.iter()
            .flat_map(|x| [x.x, x.y, x.z])
            .map(|v| v as f32)
            .collect();
    let velocity: Vec<f32> =
        p.v.iter()
            .flat_map(|v| [v.x, v.y, v.z])
            .map(|v| v as f32)
            .collect();
    let density: Vec<f32> = p.density.iter().map(|&v| v as f32).collect();
    let pressure: Vec<f32> = pressure.iter().map(|&v| v as f32).collect();
    let ids: Vec<i32> = p.id.iter().map(|&v| v as i32).collect();
    let mut vertices = Vec::with_capacity(2 * n);
    for i in 0..n as u32 {
        vertices.extend_from_slice(&[1, i]);
    }
    let vtk = Vtk {
        version: Version::new((4, 2)),
        title: "seam particles".into(),
        byte_order: ByteOrder::BigEndian,
        file_path: None,
        data: DataSet::inline(PolyDataPiece {
            points: points.into(),
            verts: Some(VertexNumbers::Legacy {
                num_cells: n as u32,
                vertices,
            }),
            lines: None,
            polys: None,
            strips: None,
            data: Attributes {
                point: vec![
                    Attribute::vectors("velocity").with_data(velocity),
                    Attribute::scalars("density", 1).with_data(density),
                    Attribute::scalars("pressure", 1).with_data(pressure),
                    Attribute::scalars("id", 1).with_data(ids),
                ],
                cell: Vec::new(),
            },
        }),
    };
    write_atomic(path, |w| {
        vtk.write_legacy(w)
            .map_err(|e| io::Error::other(format!("VTK: {e}")))
    })
}

/// The particle positions (and velocities) as a binary little-endian PLY point cloud with
/// float properties `x y z vx vy vz`, which splashsurf reads for surface reconstruction.
pub fn write_ply(path: &Path, p: &Particles) -> io::Result<()> {
    write_atomic(path, |w| {
        write!(
            w,
            "ply\nformat binary_little_endian 1.0\ncomment seam particles\nelement vertex {}\n\
             property float x\nproperty float y\nproperty float z\n\
             property float vx\nproperty float vy\nproperty float vz\nend_header\n",
            p.len()
        )?;
        for (x, v) in p.x.iter().zip(&p.v) {
            for c in [x.x, x.y, x.z, v.x, v.y, v.z] {
                w.write_all(&(c as f32).to_le_bytes())?;
            }
        }
        Ok(())
    })
}

/// Reads the positions back from a PLY written by [`write_ply`] (for tests and tools).
pub fn read_ply_positions(path: &Path) -> io::Result<Vec<[f32; 3]>> {
    let mut r = BufReader::new(File::open(path)?);
    let mut count = None;
    let mut line = String::new();
    loop {
        line.clear();
        if r.read_line(&mut line)? == 0 {
            return Err(io::Error::new(io::ErrorKind::InvalidData, "no end_header"));
        }
        if let Some(n) = line.trim().strip_prefix("element vertex ") {
            count = n.trim().parse::<usize>().ok();
        }
        if line.trim() == "end_header" {
            break;
        }
    }
    let n = count.ok_or_else(|| io::Error::new(io::ErrorKind::InvalidData, "no vertex count"))?;
    let mut out = Vec::with_capacity(n);
    let mut buf = [0u8; 24];
    for _ in 0..n {
        r.read_exact(&mut buf)?;
        let f = |i: usize| f32::from_le_bytes([buf[i], buf[i + 1], buf[i + 2], buf[i + 3]]);
        out.push([f(0), f(4), f(8)]);
    }
    Ok(out)
}

/// The header of `stats.csv`: one row per step.
pub const STATS_HEADER: &str = "time,dt,particles,iterations_density,iterations_divergence,\
avg_density_error,max_density_error,avg_divergence_error,kinetic_energy,min_boundary_distance,\
projected,seconds_neighborhood,seconds_boundary,seconds_factors,seconds_non_pressure,\
seconds_density_solver,seconds_divergence_solver,seconds_bodies";

/// One row of `stats.csv` for the step that ended at `time`.
pub fn stats_row(time: f64, particles: usize, s: &StepStats) -> String {
    let mut row = format!(
        "{time:.6},{:.6e},{particles},{},{},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{}",
        s.dt,
        s.density_iterations,
        s.divergence_iterations,
        s.avg_density_error,
        s.max_density_error,
        s.avg_divergence_error,
        s.kinetic_energy,
        s.min_boundary_distance,
        s.projected,
    );
    for part in s.timings.parts() {
        row.push_str(&format!(",{part:.4e}"));
    }
    row
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vtk_frames_read_back_with_vtkio() {
        let dir = tempfile::tempdir().unwrap();
        let mut p = Particles::block([0.0; 3], [0.1, 0.15, 0.05], 0.025);
        p.v[1].y = 2.5;
        let pressure: Vec<f64> = (0..p.len()).map(|i| i as f64).collect();
        let path = dir.path().join("f.vtk");
        write_vtk(&path, &p, &pressure).unwrap();
        let vtk = Vtk::import(&path).unwrap();
        let DataSet::PolyData { pieces, .. } = vtk.data else {
            panic!("not polydata")
        };
        let vtkio::model::Piece::Inline(piece) = &pieces[0] else {
            panic!("not inline")
        };
        assert_eq!(piece.num_points(), p.len());
        assert_eq!(piece.data.point.len(), 4);
        let names: Vec<String> = piece
            .data
            .point
            .iter()
            .map(|a| match a {
                Attribute::DataArray(d) => d.name.clone(),
                Attribute::Field { name, .. } => name.clone(),
            })
            .collect();
        assert_eq!(names, ["velocity", "density", "pressure", "id"]);
        let pts: Vec<f32> = piece.points.clone().cast_into().unwrap();
        assert_eq!(pts[3 * 5 + 1], p.x[5].y as f32);
    }

    #[test]
    fn stats_rows_have_as_many_columns_as_the_header() {
        let row = stats_row(0.1, 10, &StepStats::default());
        assert_eq!(row.split(',').count(), STATS_HEADER.split(',').count());
    }
}
