//! `dcspose bank build`: the command line around [`dcspose_engine::build::build_bank`]
//! (render every template of a viewpoint grid for one mesh, extract their features, write
//! the bank file; docs/bank-format.md, docs/estimate.md), with a progress bar.

use std::path::{Path, PathBuf};

use anyhow::Context;
use dcspose_engine::bank::DepthVariant;
use dcspose_engine::build::{build_bank, BuildSpec};
use dcspose_engine::extractor::{Extractor, ExtractorConfig, ModelContract};
use dcspose_vision::mesh::Units;
use dcspose_vision::viewpoints::TemplateGrid;

/// The default extractor model (docs/training.md).
pub const DEFAULT_MODEL: &str = "models/edge.int8.onnx";
/// The ONNX Runtime library of the repository's venv (docs/engine.md), used when neither
/// `--ort-lib` nor `ORT_DYLIB_PATH` is given.
pub const DEFAULT_ORT_LIB: &str = dcspose_engine::extractor::VENV_LIBRARY;

/// Arguments of `dcspose bank`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to do.
    #[command(subcommand)]
    pub action: Action,
}

/// `dcspose bank` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Action {
    /// Render, extract and write one object's template bank.
    Build(BuildArgs),
}

/// Arguments of `dcspose bank build`.
#[derive(Debug, clap::Args)]
pub struct BuildArgs {
    /// The object's mesh (PLY or STL).
    #[arg(long)]
    pub mesh: PathBuf,
    /// The object's id (BOP obj_id), stored in the bank.
    #[arg(long)]
    pub obj_id: u32,
    /// The bank file to write (`obj_XXXXXX.bank` by convention).
    #[arg(long)]
    pub out: PathBuf,
    /// The extractor ONNX model.
    #[arg(long, default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// Icosphere level of the viewpoint grid (2: 602 views, the paper's).
    #[arg(long, default_value_t = 2)]
    pub level: u32,
    /// In-plane rotation steps (36: 10 degrees).
    #[arg(long, default_value_t = 36)]
    pub inplane: u32,
    /// Units of the mesh file.
    #[arg(long, default_value = "mm")]
    pub units: Units,
    /// The ONNX Runtime library (ORT_DYLIB_PATH overrides it).
    #[arg(long, default_value = DEFAULT_ORT_LIB)]
    pub ort_lib: PathBuf,
    /// Query depth variant the bank is labelled for (templates are the same for both).
    #[arg(long, default_value = "masked", value_parser = parse_variant)]
    pub variant: DepthVariant,
    /// Templates per extractor batch.
    #[arg(long, default_value_t = 16)]
    pub batch: usize,
    /// ONNX Runtime intra-op threads (0: its default).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Parses `basic` / `masked`.
pub fn parse_variant(s: &str) -> Result<DepthVariant, String> {
    match s {
        "basic" => Ok(DepthVariant::Basic),
        "masked" => Ok(DepthVariant::Masked),
        o => Err(format!("unknown depth variant {o:?} (basic or masked)")),
    }
}

/// Loads the extractor with the contract's defaults (`spinning`: [`ExtractorConfig`]).
pub fn load_extractor(
    model: &Path,
    ort_lib: &Path,
    threads: usize,
    spinning: bool,
) -> anyhow::Result<Extractor> {
    Extractor::load(&ExtractorConfig {
        library: ort_lib.to_path_buf(),
        model: model.to_path_buf(),
        intra_threads: threads,
        spinning,
        contract: ModelContract::default(),
    })
    .context("loading the extractor")
}

/// Runs `dcspose bank`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.action {
        Action::Build(a) => run_build(a),
    }
}

fn run_build(a: BuildArgs) -> anyhow::Result<()> {
    let mesh = dcspose_bop::mesh_file::load_mesh(&a.mesh, a.units)
        .with_context(|| format!("loading mesh {}", a.mesh.display()))?;
    let grid = TemplateGrid::new(a.level, a.inplane)
        .with_context(|| format!("grid level {} x {} in-plane", a.level, a.inplane))?;
    let mut extractor = load_extractor(&a.model, &a.ort_lib, a.threads, true)?;
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let n = grid.num_poses();
    let bar = if a.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(n as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg} [{bar:40}] {pos}/{len} templates, {per_sec}, eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_message(format!("obj {}", a.obj_id));
        b
    };
    let spec = BuildSpec {
        mesh: &mesh,
        obj_id: a.obj_id,
        grid: &grid,
        variant: a.variant,
        batch: a.batch,
    };
    let st = build_bank(&spec, &mut extractor, &a.out, &mut |n| bar.inc(n as u64))
        .with_context(|| format!("building the bank {}", a.out.display()))?;
    bar.finish_and_clear();
    println!(
        "wrote {} ({} templates, level {} x {} in-plane) in {:.1} s: render {:.1} s, extract {:.1} s ({:.1} ms/template), write {:.2} s ({} render threads)",
        a.out.display(),
        st.templates,
        a.level,
        a.inplane,
        st.total.as_secs_f64(),
        st.render.as_secs_f64(),
        st.extract.as_secs_f64(),
        st.extract.as_secs_f64() * 1e3 / st.templates.max(1) as f64,
        st.write.as_secs_f64(),
        rayon::current_num_threads()
    );
    Ok(())
}
