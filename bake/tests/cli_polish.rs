//! Command-line polish: shell completions, manual pages and the `--json` summaries of bakes.

use std::process::Command;

mod common;

fn seam(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_seam"))
        .args(args)
        .output()
        .expect("run seam")
}

#[test]
fn completions_for_every_shell_name_every_subcommand() {
    for shell in ["bash", "zsh", "fish", "elvish", "powershell"] {
        let out = seam(&["completions", shell]);
        assert_eq!(out.status.code(), Some(0), "{shell}");
        let script = String::from_utf8(out.stdout).unwrap();
        for sub in ["inspect", "verify", "tets", "density-map", "run"] {
            assert!(script.contains(sub), "{shell} completions lack {sub}");
        }
    }
    let out = seam(&["completions", "nosh"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("possible values"));
}

#[test]
fn man_pages_for_seam_and_every_subcommand() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("man");
    let out = seam(&["man", "-o", out_dir.to_str().unwrap()]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for page in [
        "seam.1",
        "seam-bake-tets.1",
        "seam-inspect.1",
        "seam-verify.1",
    ] {
        let text = std::fs::read_to_string(out_dir.join(page)).unwrap();
        assert!(
            text.starts_with(".ie") || text.contains(".TH"),
            "{page} is not roff"
        );
    }
    let sdf = std::fs::read_to_string(out_dir.join("seam-bake-sdf.1")).unwrap();
    assert!(sdf.contains("tolerance"), "the page documents the options");
    // An output path that is a file: exit 2, nothing written.
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let out = seam(&["man", "-o", file.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn bake_summaries_as_json() {
    let dir = tempfile::tempdir().unwrap();
    let tets = dir.path().join("beam.seam");
    let out = seam(&[
        "bake",
        "tets",
        "--box",
        "4",
        "2",
        "2",
        "--size",
        "4",
        "2",
        "2",
        "-o",
        tets.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(v["kind"], "tet-mesh");
    assert_eq!(v["stats"]["tetrahedra"], 80);
    assert_eq!(
        v["bytes"].as_u64(),
        Some(std::fs::metadata(&tets).unwrap().len())
    );
    let grid = dir.path().join("torus.seam");
    let out = seam(&[
        "bake",
        "grid",
        "--shape",
        "torus",
        "--resolution",
        "16",
        "-o",
        grid.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(v["kind"], "dense-grid");
    assert_eq!(v["parameters"]["nodes"], serde_json::json!([17, 17, 6]));
    assert_eq!(v["source"]["name"], "shape:torus");
}

#[test]
fn quiet_prints_nothing_and_verbose_logs_the_steps() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("b.seam");
    let args = [
        "bake", "tets", "--box", "2", "1", "1", "--size", "2", "1", "1", "-o",
    ];
    let mut quiet: Vec<&str> = vec!["-q"];
    quiet.extend(args);
    quiet.push(out_path.to_str().unwrap());
    let out = seam(&quiet);
    assert_eq!(out.status.code(), Some(0));
    assert!(
        out.stdout.is_empty() && out.stderr.is_empty(),
        "-q printed something"
    );
    assert!(out_path.exists());
    let mut verbose: Vec<&str> = args.to_vec();
    verbose.push(out_path.to_str().unwrap());
    verbose.push("-v");
    let out = seam(&verbose);
    assert_eq!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stderr).contains("asset written"));
    assert!(String::from_utf8_lossy(&out.stdout).contains("baked box"));
    // The two contradict each other: a usage error.
    let out = seam(&["-q", "-v", "info", out_path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    // -v logs the stages of a bake as they start and end, with their durations.
    let mesh = common::cube(dir.path());
    let rho = dir.path().join("rho.seam");
    let out = seam(&[
        "-v",
        "bake",
        "density-map",
        mesh.to_str().unwrap(),
        "--support-radius",
        "0.15",
        "--cell-size",
        "0.15",
        "-o",
        rho.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0));
    let log = String::from_utf8_lossy(&out.stderr);
    for stage in [
        "signed distance at the nodes",
        "boundary density at the nodes",
    ] {
        assert!(
            log.contains(&format!("stage started stage={stage}")),
            "{log}"
        );
        assert!(
            log.contains(&format!("stage done stage={stage} seconds=")),
            "{log}"
        );
    }
}
