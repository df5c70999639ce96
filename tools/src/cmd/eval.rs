//! `dcspose eval`: score BOP CSV results against a BOP dataset's ground truth.
//!
//! Reads the results, runs [`dcspose_bop::eval::evaluate`] (VSD with the paper's setting,
//! BOP19 AR_VSD / AR_MSSD / AR_MSPD, rotation and translation errors), prints a table
//! per object with the means (and the seen / unseen means), and writes the whole report
//! as JSON with `--json`. See docs/evaluation.md.

use anyhow::Context;
use dcspose_bop::eval::{self, EvalConfig, EvalReport};
use dcspose_bop::mesh_file::{load_mesh, MeshFileError};
use dcspose_bop::BopError;
use dcspose_vision::mesh::Units;
use std::path::PathBuf;

/// Arguments of `dcspose eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// BOP dataset root (models/ with models_info.json, the test split folder,
    /// test_targets_bop19.json).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Results CSV (`scene_id,im_id,obj_id,score,R,t,time`).
    #[arg(long)]
    pub results: PathBuf,
    /// Write the full report as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Name of the split folder under the dataset root (default: `test_primesense` if it
    /// exists, else `test`).
    #[arg(long, conflicts_with = "split_dir")]
    pub split: Option<String>,
    /// The split folder itself (overrides --split).
    #[arg(long)]
    pub split_dir: Option<PathBuf>,
    /// Seen (trained-on) object ids, e.g. `2,4-16` (default: T-LESS's, when present).
    #[arg(long)]
    pub seen: Option<String>,
    /// Unseen object ids, e.g. `19-26,30` (default: T-LESS's, when present).
    #[arg(long)]
    pub unseen: Option<String>,
    /// VSD visibility tolerance delta (mm).
    #[arg(long, default_value_t = 15.0)]
    pub delta: f64,
    /// VSD misalignment tolerance tau (mm) of the headline recall.
    #[arg(long, default_value_t = 20.0)]
    pub tau: f64,
    /// VSD correctness threshold of the headline recall (correct when error < it).
    #[arg(long, default_value_t = 0.3)]
    pub threshold: f64,
    /// Minimum visible fraction for a ground-truth instance to count.
    #[arg(long, default_value_t = 0.1)]
    pub visib_min: f64,
}

/// Runs `dcspose eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let split_dir = match (&args.split_dir, &args.split) {
        (Some(d), _) => d.clone(),
        (None, Some(name)) => args.dataset.join(name),
        (None, None) => eval::default_split_dir(&args.dataset)?,
    };
    anyhow::ensure!(
        split_dir.is_dir(),
        "split folder {} does not exist",
        split_dir.display()
    );
    let parse = |s: &str, what: &str| -> anyhow::Result<Vec<u32>> {
        eval::parse_id_list(s).map_err(|e| anyhow::anyhow!("--{what}: {e}"))
    };
    let (seen, unseen, explicit) = match (&args.seen, &args.unseen) {
        (None, None) => (
            parse(eval::TLESS_SEEN, "seen")?,
            parse(eval::TLESS_UNSEEN, "unseen")?,
            false,
        ),
        (s, u) => (
            s.as_deref()
                .map(|s| parse(s, "seen"))
                .transpose()?
                .unwrap_or_default(),
            u.as_deref()
                .map(|u| parse(u, "unseen"))
                .transpose()?
                .unwrap_or_default(),
            true,
        ),
    };
    let estimates = dcspose_bop::results::read_results(&args.results)?;
    let cfg = EvalConfig {
        split_dir,
        vsd_delta: args.delta,
        vsd_tau: args.tau,
        vsd_threshold: args.threshold,
        visib_min: args.visib_min,
    };
    let loader = |path: &std::path::Path, _obj_id: u32| {
        load_mesh(path, Units::Millimetre).map_err(|e| match e {
            MeshFileError::Io { path, source } => BopError::io(path, source),
            other => BopError::invalid(path, format!("cannot load the model: {other}")),
        })
    };
    let mut report = eval::evaluate(&args.dataset, &cfg, &estimates, &loader)
        .with_context(|| format!("evaluating {}", args.results.display()))?;
    report.add_group("seen", &seen);
    report.add_group("unseen", &unseen);
    if !explicit && !report.groups.is_empty() {
        println!(
            "(seen/unseen: T-LESS default split {} / {})",
            eval::TLESS_SEEN,
            eval::TLESS_UNSEEN
        );
    }
    print_report(&report);
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        println!("report written to {}", path.display());
    }
    Ok(())
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.2}"))
}

fn print_report(r: &EvalReport) {
    println!(
        "dataset {} split {}: {} targets, {} valid instances, {} estimates ({} used, {} ignored){}",
        r.dataset.display(),
        r.split_dir.display(),
        r.targets,
        r.instances,
        r.estimates_read,
        r.estimates_used,
        r.estimates_ignored,
        if r.targets_from_file {
            ""
        } else {
            " [targets derived from the ground truth]"
        }
    );
    println!(
        "VSD: delta {} mm, tau {} mm, correct when error < {}; instances with visib_fract >= {}",
        r.vsd_delta, r.vsd_tau, r.vsd_threshold, r.visib_min
    );
    println!(
        "{:>5} {:>6} {:>6} {:>8} {:>7} {:>7} {:>7} {:>7} {:>8} {:>8} {:>8} {:>8} {:>4}",
        "obj",
        "inst",
        "est",
        "VSD rec",
        "AR_VSD",
        "AR_MSSD",
        "AR_MSPD",
        "AR",
        "re med",
        "re mean",
        "te med",
        "te mean",
        "sym"
    );
    for o in &r.objects {
        println!(
            "{:>5} {:>6} {:>6} {:>8.4} {:>7.4} {:>7.4} {:>7.4} {:>7.4} {:>8} {:>8} {:>8} {:>8} {:>4}",
            o.obj_id,
            o.instances,
            o.estimates,
            o.vsd_recall,
            o.ar_vsd,
            o.ar_mssd,
            o.ar_mspd,
            o.ar,
            opt(o.rot_err_deg.median),
            opt(o.rot_err_deg.mean),
            opt(o.trans_err_mm.median),
            opt(o.trans_err_mm.mean),
            if o.symmetries_known {
                o.symmetry_transforms.to_string()
            } else {
                "-".to_string()
            }
        );
    }
    println!(
        "mean over {} objects: VSD recall {:.4}, AR_VSD {:.4}, AR_MSSD {:.4}, AR_MSPD {:.4}, AR {:.4}",
        r.objects.len(),
        r.mean_vsd_recall,
        r.mean_ar_vsd,
        r.mean_ar_mssd,
        r.mean_ar_mspd,
        r.mean_ar
    );
    println!(
        "VSD recall over all instances: {:.4}",
        r.instance_vsd_recall
    );
    for g in &r.groups {
        println!(
            "{} objects {:?}: mean VSD recall {:.4}, mean AR {:.4}",
            g.name, g.obj_ids, g.mean_vsd_recall, g.mean_ar
        );
    }
}
