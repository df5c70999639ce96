//! `dcspose bank build`: renders every template of a viewpoint grid for one mesh
//! ([`render_template`], the one template renderer), extracts their features with the ONNX
//! extractor and writes the bank file (docs/bank-format.md, docs/estimate.md).
//!
//! Rendering runs on rayon's pool, a batch at a time, on a producer thread; the extractor
//! session has one owner (this thread), which receives the rendered batches over a bounded
//! channel, so rendering batch `i + 1` overlaps extracting batch `i`.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::Context;
use dcspose_engine::bank::{BankBuilder, BankInfo, DepthVariant, Preprocessing, TemplatePose};
use dcspose_engine::extractor::{Extractor, ExtractorConfig, ModelContract};
use dcspose_vision::geometry::Pose;
use dcspose_vision::matching::mask_words;
use dcspose_vision::mesh::Units;
use dcspose_vision::pose::TemplateGeometry;
use dcspose_vision::preprocess::{cell_mask_into, Crops};
use dcspose_vision::template::{render_template, TemplateParams};
use dcspose_vision::viewpoints::TemplateGrid;
use dcspose_vision::Mesh;
use rayon::prelude::*;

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

/// Loads the extractor with the contract's defaults.
pub fn load_extractor(model: &Path, ort_lib: &Path, threads: usize) -> anyhow::Result<Extractor> {
    Extractor::load(&ExtractorConfig {
        library: ort_lib.to_path_buf(),
        model: model.to_path_buf(),
        intra_threads: threads,
        contract: ModelContract::default(),
    })
    .context("loading the extractor")
}

/// One rendered template, ready for the extractor.
struct Rendered {
    index: usize,
    geometry: TemplateGeometry,
    rgb: Vec<f32>,
    depth: Vec<f32>,
    mask: Vec<u64>,
}

/// What a build measured.
#[derive(Debug, Clone, Copy)]
pub struct BuildStats {
    /// Templates written.
    pub templates: usize,
    /// Time spent rendering (summed over batches, wall clock of the render calls).
    pub render: Duration,
    /// Time the extractor ran.
    pub extract: Duration,
    /// Writing the file.
    pub write: Duration,
    /// The whole build.
    pub total: Duration,
}

fn render_one(
    mesh: &Mesh,
    grid: &TemplateGrid,
    index: usize,
    size: u32,
    depth_channels: usize,
    cells: u32,
) -> anyhow::Result<Rendered> {
    let params = TemplateParams::default();
    let mut crops = Crops::new(size);
    let r = grid.rotation(index);
    let geometry = render_template(mesh, &r, &params, &mut crops)
        .with_context(|| format!("rendering template {index}"))?;
    let px = (size * size) as usize;
    let mut rgb = vec![0f32; 3 * px];
    for (i, p) in crops.rgb.data.iter().enumerate() {
        for (c, &v) in p.iter().enumerate() {
            rgb[c * px + i] = v as f32;
        }
    }
    let mut depth = Vec::with_capacity(depth_channels * px);
    for _ in 0..depth_channels {
        depth.extend(crops.depth.data.iter().map(|&d| d as f32));
    }
    let mut cm = vec![0u8; (cells * cells) as usize];
    cell_mask_into(&crops.mask.data, size, cells, &mut cm)?;
    let mut mask = vec![0u64; mask_words(cm.len())];
    for (c, &m) in cm.iter().enumerate() {
        if m != 0 {
            mask[c / 64] |= 1 << (c % 64);
        }
    }
    Ok(Rendered {
        index,
        geometry,
        rgb,
        depth,
        mask,
    })
}

/// Builds a bank for `mesh` on `grid` with `extractor` and writes it to `out`.
#[expect(clippy::too_many_arguments, reason = "one call site per build, flat")]
pub fn build_bank(
    mesh: &Mesh,
    obj_id: u32,
    grid: &TemplateGrid,
    extractor: &mut Extractor,
    variant: DepthVariant,
    batch: usize,
    out: &Path,
    progress: Option<&indicatif::ProgressBar>,
) -> anyhow::Result<BuildStats> {
    let start = Instant::now();
    let sh = *extractor.shape();
    let (size, cells, dch) = (sh.input_size as u32, sh.grid as u32, sh.depth_channels);
    anyhow::ensure!(
        size % cells == 0,
        "model crop {size} is not a multiple of its grid {cells}"
    );
    let n = grid.num_poses();
    let batch = batch.max(1);
    let (tx, rx) = mpsc::sync_channel::<anyhow::Result<(Vec<Rendered>, Duration)>>(2);
    let mut render_time = Duration::ZERO;
    let mut extract_time = Duration::ZERO;
    let mut builder: Option<BankBuilder> = None;
    std::thread::scope(|s| -> anyhow::Result<()> {
        s.spawn(move || {
            for first in (0..n).step_by(batch) {
                let t0 = Instant::now();
                let res: anyhow::Result<Vec<Rendered>> = (first..(first + batch).min(n))
                    .into_par_iter()
                    .map(|i| render_one(mesh, grid, i, size, dch, cells))
                    .collect();
                let failed = res.is_err();
                if tx.send(res.map(|r| (r, t0.elapsed()))).is_err() || failed {
                    return;
                }
            }
        });
        let mut rgb = Vec::new();
        let mut depth = Vec::new();
        let mut feats = Vec::new();
        let ol = extractor.output_len();
        for msg in rx.iter() {
            let (items, rt) = msg?;
            render_time += rt;
            let t0 = Instant::now();
            rgb.clear();
            depth.clear();
            for it in &items {
                rgb.extend_from_slice(&it.rgb);
                depth.extend_from_slice(&it.depth);
            }
            feats.resize(items.len() * ol, 0.0);
            extractor.extract_batch(items.len(), &rgb, &depth, &mut feats)?;
            extract_time += t0.elapsed();
            for (j, it) in items.iter().enumerate() {
                let g = &it.geometry;
                let b = builder.get_or_insert_with(|| {
                    BankBuilder::new(BankInfo {
                        object_id: obj_id,
                        extractor_sha256: *extractor.sha256(),
                        grid: cells as u16,
                        channels: sh.channels as u16,
                        preprocessing: Preprocessing {
                            variant,
                            crop_size: size,
                            depth_range: [1.0, 255.0],
                            rgb_mean: [0.0; 3],
                            rgb_std: [1.0; 3],
                        },
                        template_camera: [
                            g.k.fx as f32,
                            g.k.fy as f32,
                            g.k.cx as f32,
                            g.k.cy as f32,
                        ],
                    })
                });
                let (v, k) = grid.split(it.index);
                let rot = Pose::new(g.r, Default::default()).r_row_major();
                b.push(
                    TemplatePose {
                        index: it.index as u32,
                        view_id: v as u32,
                        inplane_id: k,
                        distance: g.distance as f32,
                        rotation: rot.map(|x| x as f32),
                        surface_depth: g.surface_depth as f32,
                    },
                    [
                        g.bbox.x as f32,
                        g.bbox.y as f32,
                        g.bbox.w as f32,
                        g.bbox.h as f32,
                    ],
                    &it.mask,
                    &feats[j * ol..(j + 1) * ol],
                )?;
            }
            if let Some(p) = progress {
                p.inc(items.len() as u64);
            }
        }
        Ok(())
    })?;
    let builder = builder.context("the grid has no template")?;
    anyhow::ensure!(
        builder.len() == n,
        "only {} of {n} templates were made",
        builder.len()
    );
    let t0 = Instant::now();
    builder
        .write(out)
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(BuildStats {
        templates: n,
        render: render_time,
        extract: extract_time,
        write: t0.elapsed(),
        total: start.elapsed(),
    })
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
    let mut extractor = load_extractor(&a.model, &a.ort_lib, a.threads)?;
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
    let st = build_bank(
        &mesh,
        a.obj_id,
        &grid,
        &mut extractor,
        a.variant,
        a.batch,
        &a.out,
        Some(&bar),
    )?;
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
