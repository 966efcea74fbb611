//! `seam bake sdf`: a triangle mesh into an hp-adaptive signed distance field (chapter 5).

use std::path::PathBuf;

use clap::ValueEnum;
use indicatif::{HumanBytes, ProgressBar, ProgressStyle};
use seam_bake::distance::SignMode;
use seam_bake::hp_fit::{
    ErrorEstimate, HpOptions, HpStats, Nearness, Progress, QuadratureRule, StopMeasure,
};
use seam_bake::mesh::TriangleMesh;
use seam_bake::sdf_bake::{self, Precision, SdfBakeError, SdfBakeOptions};
use seam_formats::{Manifest, Source};
use serde_json::{Map, Value, json};

use super::{CliResult, Failure, write_error};

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub(crate) enum NearnessArg {
    /// Every cell's error counts fully.
    None,
    /// κ = (1 − |mean|/d)^θ: refinement favours cells near the surface.
    Poly,
    /// κ = exp(−θ |mean|/d): stronger focus on the surface.
    Exp,
}

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub(crate) enum SignArg {
    /// Angle-weighted pseudo-normals: exact, needs a closed oriented 2-manifold.
    PseudoNormal,
    /// Generalized winding numbers: robust for open or messy meshes (scans with holes).
    Winding,
}

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub(crate) enum EstimateArg {
    /// The fit's own squared L2 residual (∫Φ² − Σc², Gauss rule of ≥ p + 2 points per axis).
    Residual,
    /// The thesis' Eq. 5.6: the energy of the fit's highest-degree coefficients.
    TopShell,
}

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub(crate) enum CoeffPrecisionArg {
    /// 8 bytes per coefficient.
    F64,
    /// 4 bytes per coefficient (half the memory, ~1e-7 relative rounding).
    F32,
    /// Integers of 32, 16 or 8 bits by degree shell, a step per leaf: about 40 % of f32's
    /// memory; the rounding noise is 10 % of the estimated RMS error (adds 0.5 % to it).
    Quantized,
}

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Defaults: an RMS error target of 5e-4 (in the normalized frame, where the \
mesh's longest side spans [-1, 1]; about 0.025 % of the object's size), base grid 6³, p_max 30, \
l_max 10, the residual error estimate with α = 1.5, polynomial nearness weighting θ = 4 (it \
decides where to refine, not when to stop), degree truncation 0.7, f64 coefficients, \
pseudo-normal sign. The stanford bunny bakes with these in well under a minute on 2 cores.\n\n\
--tolerance E targets an RMS error E over the domain: refinement stops when the estimated squared \
L2 error Σε_e falls below E²·V; by default ε_e is the fit's own residual, so the field's RMS \
error comes out close to E. --tau T instead uses the thesis' criterion (Algorithm 5.1): stop \
when the nearness-weighted aggregate Σκ_e ε_e falls below T, with the thesis' estimate ε_e of \
Eq. 5.6 and α = 8 unless --estimate or --alpha say otherwise. Both are measured in the normalized \
frame, so the same value means the same quality at any scale. After baking, the field is compared \
with the exact distance on --verify random points and the measured RMS and maximum errors are \
printed and stored in the manifest.\n\n\
Sign modes: use pseudo-normal (default) for closed, consistently oriented meshes; the bake refuses \
other meshes with exit code 2 and a list of what is wrong. Use --sign winding for scans with \
holes, open or self-intersecting meshes: the sign then comes from generalized winding numbers.\n\n\
Examples:\n  seam bake sdf bunny.obj -o bunny.seam\n  \
seam bake sdf bunny.obj -o bunny.seam --normalize --tau 1e-6 --base-grid 6 --nearness poly --theta 4\n  \
seam bake sdf scan.ply -o scan.seam --sign winding --weld 1e-6"
)]
pub(crate) struct SdfArgs {
    /// The mesh (.obj, .ply or .stl).
    mesh: PathBuf,
    /// Where to write the asset.
    #[arg(short, long)]
    output: PathBuf,
    /// Print the summary as one JSON object (output, bytes, kind, source, parameters,
    /// stats) instead of text.
    #[arg(long)]
    json: bool,
    /// Target RMS error over the domain, normalized frame.
    #[arg(long, conflicts_with = "tau")]
    tolerance: Option<f64>,
    /// Target of the thesis' aggregate error Σκ_e ε_e (normalized frame), instead of --tolerance.
    #[arg(long)]
    tau: Option<f64>,
    /// Base grid: one value for N³ cells, or three for NX NY NZ.
    #[arg(long, num_args = 1..=3, default_values_t = [6u32])]
    base_grid: Vec<u32>,
    /// Largest polynomial degree p_max.
    #[arg(long, default_value_t = 30)]
    max_degree: u32,
    /// Deepest octree level l_max.
    #[arg(long, default_value_t = 10)]
    max_depth: u32,
    /// Each side of the bounding box moves out by F × half its longest side.
    #[arg(long, default_value_t = 0.1)]
    padding: f64,
    /// Nearness weighting of the error estimate.
    #[arg(long, value_enum, default_value_t = NearnessArg::Poly)]
    nearness: NearnessArg,
    /// Exponent or rate θ of the nearness weighting.
    #[arg(long, default_value_t = 4.0)]
    theta: f64,
    /// Bias α of the hp decision (Eq. 5.8); larger favours h-refinement. Default: 1.5 with
    /// the residual estimate, 8 (the thesis) with top-shell.
    #[arg(long)]
    alpha: Option<f64>,
    /// How a cell's error is estimated. Default: residual with --tolerance, top-shell (the
    /// thesis' Eq. 5.6) with --tau.
    #[arg(long, value_enum)]
    estimate: Option<EstimateArg>,
    /// Degree truncation: refine to F × the target (squared-error aggregate), then lower leaf
    /// degrees, cheapest error per coefficient first, back up to the target (a third fewer
    /// coefficients on the bunny at the same true error; docs/results/hp-sdf.md). 1: off.
    #[arg(long, value_name = "F", default_value_t = 0.7)]
    truncation: f64,
    /// Weak continuity post-process with regularization β (Sect. 5.4).
    #[arg(long, value_name = "BETA")]
    continuity: Option<f64>,
    /// Coefficient storage precision.
    #[arg(long, value_enum, default_value_t = CoeffPrecisionArg::F64)]
    precision: CoeffPrecisionArg,
    /// Where the sign comes from.
    #[arg(long, value_enum, default_value_t = SignArg::PseudoNormal)]
    sign: SignArg,
    /// Store the field in the normalized frame (queries in [-1, 1] units) instead of the mesh's.
    #[arg(long)]
    normalize: bool,
    /// Merge vertices closer than EPS (mesh units) before validation.
    #[arg(long, value_name = "EPS")]
    weld: Option<f64>,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Gauss–Legendre points per axis beyond p + 1 for a degree-p fit (the residual estimate
    /// uses at least p + 2, so 0 and 1 bake the same field with it). The thesis uses 4p; on the
    /// bunny p + 1 gives the same accuracy at 1/18 of the cost (docs/results/hp-sdf.md).
    #[arg(long, default_value_t = 0)]
    quadrature_extra: u32,
    /// Random points on which the result is checked against the exact distance (at most
    /// 10^8: the points are held in memory, and 10^8 exact queries already take minutes).
    #[arg(long, default_value_t = 20_000,
          value_parser = clap::value_parser!(u64).range(0..=100_000_000))]
    verify: u64,
}

/// Default RMS target (normalized units).
const DEFAULT_RMS: f64 = 5e-4;

pub(crate) fn run(args: &SdfArgs) -> CliResult {
    if let Some(n) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .map_err(Failure::input)?;
    }
    let base_grid = match args.base_grid[..] {
        [n] => [n; 3],
        [x, y, z] => [x, y, z],
        _ => {
            return Err(Failure::input(anyhow::anyhow!(
                "--base-grid takes one value (N³ cells) or three (NX NY NZ), got {:?}",
                args.base_grid
            )));
        }
    };
    let bytes = std::fs::read(&args.mesh).map_err(|e| {
        Failure::input(
            anyhow::Error::new(e).context(format!("cannot read {}", args.mesh.display())),
        )
    })?;
    let mesh = TriangleMesh::load(&args.mesh).map_err(Failure::input)?;
    let nearness = match args.nearness {
        NearnessArg::None => Nearness::None,
        NearnessArg::Poly => Nearness::Polynomial { theta: args.theta },
        NearnessArg::Exp => Nearness::Exponential { theta: args.theta },
    };
    let estimate = args.estimate.unwrap_or(if args.tau.is_some() {
        EstimateArg::TopShell
    } else {
        EstimateArg::Residual
    });
    let (estimate, default_alpha) = match estimate {
        EstimateArg::Residual => (ErrorEstimate::Residual, 1.5),
        EstimateArg::TopShell => (ErrorEstimate::TopShell, 8.0),
    };
    let alpha = args.alpha.unwrap_or(default_alpha);
    let mut hp = HpOptions {
        base_grid,
        max_degree: args.max_degree,
        max_depth: args.max_depth,
        alpha,
        estimate,
        nearness,
        quadrature: QuadratureRule::Extra(args.quadrature_extra),
        truncation: args.truncation,
        ..HpOptions::default()
    };
    let options = SdfBakeOptions {
        hp: hp.clone(),
        padding: args.padding,
        sign: match args.sign {
            SignArg::PseudoNormal => SignMode::PseudoNormal,
            SignArg::Winding => SignMode::Winding,
        },
        normalize: args.normalize,
        weld: args.weld,
        precision: match args.precision {
            CoeffPrecisionArg::F64 => Precision::F64,
            CoeffPrecisionArg::F32 => Precision::F32,
            CoeffPrecisionArg::Quantized => Precision::Quantized,
        },
        continuity: args.continuity,
        verify_samples: args.verify as usize,
    };
    // The tolerance needs the domain volume, known after normalization: compute it the same
    // way the bake does.
    let rms = match (args.tolerance, args.tau) {
        (_, Some(tau)) => {
            hp.tolerance = tau;
            hp.stop_on = StopMeasure::Weighted;
            None
        }
        (t, None) => {
            let e = t.unwrap_or(DEFAULT_RMS);
            if !(e.is_finite() && e > 0.0) {
                return Err(Failure::input(anyhow::anyhow!(
                    "--tolerance {e} must be a positive number"
                )));
            }
            // The target below depends on the padded domain: a bad padding is reported as
            // itself, not as a tolerance out of reach.
            options.check_padding().map_err(Failure::input)?;
            let volume = mesh
                .bounds()
                .map(|b| {
                    let n = sdf_bake::normalization(&b);
                    let ext = b.extent().map(|v| v * n.scale + 2.0 * args.padding);
                    ext[0] * ext[1] * ext[2]
                })
                .unwrap_or(1.0);
            hp.tolerance = e * e * volume;
            if hp.tolerance < f64::MIN_POSITIVE {
                return Err(Failure::input(anyhow::anyhow!(
                    "--tolerance {e:e}: the squared target over the domain ({:e}) is below the \
smallest normal floating-point number; no fit reaches it (f64 round-off is about 1e-16)",
                    hp.tolerance
                )));
            }
            hp.stop_on = StopMeasure::Unweighted;
            Some(e)
        }
    };
    let options = SdfBakeOptions { hp, ..options };

    let bar = ProgressBar::with_draw_target(Some(1000), super::progress_target());
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let mut first_error = None;
    let tolerance = options.hp.tolerance;
    let mut progress = |p: &Progress| {
        let e0 = *first_error.get_or_insert(p.error.max(tolerance * 1.0001));
        let frac = ((e0 / p.error).ln() / (e0 / tolerance).ln()).clamp(0.0, 1.0);
        bar.set_position((frac * 1000.0) as u64);
        tracing::debug!(
            error = p.error,
            leaves = p.leaves,
            bytes = p.memory_bytes(),
            "refinement pass"
        );
        bar.set_message(format!(
            "error {:.3e} / {:.1e} · {} leaves · {}",
            p.error,
            tolerance,
            p.leaves,
            HumanBytes(p.memory_bytes())
        ));
    };
    let baked = match sdf_bake::bake_mesh(mesh, &options, &mut progress) {
        Ok(b) => b,
        Err(
            e @ (SdfBakeError::InvalidMesh(_)
            | SdfBakeError::Unusable(_)
            | SdfBakeError::Options(_)),
        ) => {
            bar.finish_and_clear();
            return Err(Failure::input(
                anyhow::Error::new(e).context(format!("{}", args.mesh.display())),
            ));
        }
        Err(e) => {
            bar.finish_and_clear();
            return Err(Failure::input(e));
        }
    };
    bar.finish_and_clear();

    let name = args.mesh.file_name().map_or_else(
        || args.mesh.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let mut manifest = Manifest::new("hp-sdf");
    manifest.units = if args.normalize {
        "normalized".into()
    } else {
        "mesh".into()
    };
    manifest.source = Some(Source {
        name,
        content_hash: Some(seam_formats::content_hash(&bytes)),
    });
    let f = &baked.field;
    let s = &f.stats;
    manifest.parameters = object(json!({
        "tolerance_rms": rms,
        "tau": options.hp.tolerance,
        "stop_on": match options.hp.stop_on { StopMeasure::Weighted => "weighted", StopMeasure::Unweighted => "unweighted" },
        "base_grid": base_grid,
        "max_degree": args.max_degree,
        "max_depth": args.max_depth,
        "initial_degree": options.hp.initial_degree,
        "alpha": alpha,
        "error_estimate": match options.hp.estimate { ErrorEstimate::Residual => "residual", ErrorEstimate::TopShell => "top-shell" },
        "truncation": args.truncation,
        "nearness": format!("{:?}", args.nearness).to_lowercase(),
        "theta": args.theta,
        "quadrature_points": match options.hp.estimate {
            ErrorEstimate::Residual => format!("max(p + 1 + {}, p + 2)", args.quadrature_extra),
            ErrorEstimate::TopShell => format!("p + 1 + {}", args.quadrature_extra),
        },
        "padding": args.padding,
        "sign": format!("{:?}", args.sign),
        "normalize": args.normalize,
        "weld": args.weld,
        "precision": format!("{:?}", args.precision).to_lowercase(),
        "continuity_beta": args.continuity,
        "batch_size": options.hp.batch_size,
        "mesh_to_normalized": { "scale": baked.mesh_map.scale, "translation": baked.mesh_map.translation },
    }));
    if baked.precision == Precision::Quantized {
        manifest.parameters.insert(
            "quantization_noise_rms".into(),
            json!(seam_bake::coefficient_quantization::noise_for(&baked.field)),
        );
    }
    manifest.options = object(json!({
        "command": "bake sdf",
        "mesh": args.mesh.display().to_string(),
        "verify": args.verify,
    }));
    manifest.stats = object(json!({
        "leaves": f.leaf_count(),
        "nodes": f.nodes.len(),
        "coefficients": f.coeffs.len(),
        "field_bytes": sdf_bake::field_bytes(f, baked.precision),
        "estimated_error": s.estimated_error,
        "estimated_error_unweighted": s.unweighted_error,
        "estimated_rms": (s.unweighted_error / f.domain.extent().iter().product::<f64>()).sqrt(),
        "stop": format!("{:?}", s.stop),
        "iterations": s.iterations,
        "p_refinements": s.p_refinements,
        "h_refinements": s.h_refinements,
        "phi_evaluations": s.evaluations,
        "degree_histogram": s.degree_histogram.iter().map(|h| h.0).collect::<Vec<_>>(),
        "degree_volume_fraction": s.degree_histogram.iter().map(|h| h.1).collect::<Vec<_>>(),
        "depth_histogram": s.depth_histogram.iter().map(|h| h.0).collect::<Vec<_>>(),
        "depth_volume_fraction": s.depth_histogram.iter().map(|h| h.1).collect::<Vec<_>>(),
        "verified_samples": baked.verification.samples,
        "verified_rms": baked.verification.rms,
        "verified_max": baked.verification.max,
        "verified_sign_error_rate": baked.verification.sign_errors,
        "mesh": {
            "vertices": baked.report.vertices,
            "triangles": baked.report.triangles,
            "boundary_edges": baked.report.boundary_edges.count,
            "non_manifold_edges": baked.report.non_manifold_edges.count,
            "inconsistent_edges": baked.report.inconsistent_edges.count,
            "degenerate_triangles": baked.report.degenerate.count,
            "welded_vertices": baked.weld.map(|w| w.merged_vertices),
        },
        "continuity": baked.continuity.map(|c| json!({
            "interfaces": c.interfaces, "iterations": c.iterations, "residual": c.residual,
            "jump_rms_before": c.jump_before, "jump_rms_after": c.jump_after, "field_change_rms": c.change,
        })),
    }));
    let written = baked
        .with_writer(&manifest, |w| w.write_atomic(&args.output))
        .map_err(write_error(&args.output))?;
    if !super::report_written(&args.output, written, &manifest, args.json) {
        return Ok(());
    }
    let v = baked.verification;
    println!(
        "baked {} into {} ({}): {} leaves (degrees {}), {} coefficients in {:.1} s",
        args.mesh.display(),
        args.output.display(),
        HumanBytes(written),
        f.leaf_count(),
        degree_range(s),
        f.coeffs.len(),
        baked.seconds
    );
    println!(
        "  error (normalized units): estimated RMS {:.3e}; measured on {} random points: RMS {:.3e}, max {:.3e}, sign errors {:.4} %",
        (s.unweighted_error / f.domain.extent().iter().product::<f64>()).sqrt(),
        v.samples,
        v.rms,
        v.max,
        100.0 * v.sign_errors
    );
    if let Some(c) = baked.continuity {
        println!(
            "  continuity β = {}: RMS jump {:.3e} → {:.3e} over {} interfaces, field change RMS {:.3e}, {} CG iterations",
            c.beta, c.jump_before, c.jump_after, c.interfaces, c.change, c.iterations
        );
    }
    if !baked.report.is_closed_manifold() {
        eprintln!(
            "note: the mesh is not a closed manifold; the sign comes from winding numbers:\n{}",
            baked.report
        );
    }
    Ok(())
}

fn degree_range(s: &HpStats) -> String {
    match s.degree_span() {
        Some((a, b)) if a != b => format!("{a}–{b}"),
        Some((a, _)) => a.to_string(),
        None => "-".into(),
    }
}

fn object(v: Value) -> Map<String, Value> {
    match v {
        Value::Object(m) => m,
        _ => Map::new(),
    }
}
