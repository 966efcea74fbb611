//! Helpers shared by the end-to-end tests of the `seam` binary.

// Each test crate uses the helpers it needs.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `seam` with `args` in `dir`, with extra environment variables.
pub(crate) fn seam_in(dir: &Path, env: &[(&str, &str)], args: &[&str]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_seam"));
    cmd.current_dir(dir).args(args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("run seam")
}

/// Runs `seam` with `args` in `dir`.
pub(crate) fn seam(dir: &Path, args: &[&str]) -> Output {
    seam_in(dir, &[], args)
}

/// Output bytes as text.
pub(crate) fn text(o: &[u8]) -> String {
    String::from_utf8_lossy(o).into_owned()
}

/// A closed, outward-oriented cube of side 1 centred at the origin.
pub(crate) const CUBE_OBJ: &str = "v -0.5 -0.5 -0.5\nv 0.5 -0.5 -0.5\nv 0.5 0.5 -0.5\nv -0.5 0.5 -0.5\n\
v -0.5 -0.5 0.5\nv 0.5 -0.5 0.5\nv 0.5 0.5 0.5\nv -0.5 0.5 0.5\n\
f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 4 8 7\nf 4 7 3\nf 1 5 8\nf 1 8 4\n\
f 2 3 7\nf 2 7 6\n";

pub(crate) fn cube(dir: &Path) -> PathBuf {
    let mesh = dir.join("cube.obj");
    std::fs::write(&mesh, CUBE_OBJ).unwrap();
    mesh
}

/// Asserts that `out` succeeded (printing both streams if not); returns its standard output.
pub(crate) fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    text(&out.stdout)
}

/// Writes the cube mesh into `dir` and bakes its hp-SDF to `dir/cube.seam`.
pub(crate) fn cube_sdf(dir: &Path) {
    cube(dir);
    ok(&seam(
        dir,
        &[
            "bake",
            "sdf",
            "cube.obj",
            "-o",
            "cube.seam",
            "--tolerance",
            "2e-3",
        ],
    ));
}

/// Writes the cube mesh into `dir` and bakes its density map (r = 0.15, cells 0.15) to
/// `dir/rho.seam`.
pub(crate) fn cube_density_map(dir: &Path) {
    cube(dir);
    ok(&seam(
        dir,
        &[
            "bake",
            "density-map",
            "cube.obj",
            "-o",
            "rho.seam",
            "--support-radius",
            "0.15",
            "--cell-size",
            "0.15",
        ],
    ));
}

/// Copies the asset `dir/from` to `dir/to` with one bit flipped in the middle of section
/// `tag`, so that its checksum fails.
pub(crate) fn damage(dir: &Path, from: &str, tag: &str, to: &str) {
    let c = seam_formats::Container::open(dir.join(from)).unwrap();
    let info = *c.info(seam_formats::Tag::new(tag)).unwrap();
    drop(c);
    let mut bytes = std::fs::read(dir.join(from)).unwrap();
    bytes[(info.offset + info.stored_len / 2) as usize] ^= 0x10;
    std::fs::write(dir.join(to), &bytes).unwrap();
}
