//! `dcspose estimate`: crop-match-pose on every target of a BOP dataset with the engine
//! ([`Engine`]), written as BOP results CSV (with the time column) for `dcspose eval`;
//! optionally PNG overlays of the estimated model contour. See docs/estimate.md.
//!
//! The `[pipeline]` keys the daemon has (search, `k-coarse`, `screen-n`, `refine`,
//! `top-k`, `accept-score`, `hypotheses`, and with `--config` the segmentation and the
//! detection's settings) are read through the engine's policy
//! ([`dcspose_engine::policy`]) from the config crate's defaults or `--config`, so
//! `dcspose estimate --search auto` runs what the daemon runs.
//!
//! # Layout
//! - this file: the arguments and the setup (targets, banks, meshes, options);
//! - [`targets`]: `--boxes gt` and `--boxes segment`, one query per target;
//! - [`detect`]: `--boxes detect`, every instance of every image.

mod detect;
mod options;
mod targets;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use dcspose_bop::eval::read_targets;
use dcspose_bop::mesh_file::load_mesh;
use dcspose_bop::results::{write_results, ResultRow};
use dcspose_config::{AcceptScore, HypothesisSource, PipelineConfig, SearchMethod};
use dcspose_engine::bank::DepthVariant;
use dcspose_engine::detect::DetectOptions;
use dcspose_engine::estimate::Engine;
use dcspose_engine::policy;
use dcspose_engine::pool::PoolOptions;
use dcspose_vision::edges::EdgeParams;
use dcspose_vision::mesh::Units;
use dcspose_vision::ppf::PpfParams;
use dcspose_vision::proposals::ProposalParams;
use dcspose_vision::segment::{Background, SegmentParams};
use dcspose_vision::verify::VerifyParams;
use dcspose_vision::Mesh;

use super::bank::{load_extractor, parse_variant, DEFAULT_MODEL, DEFAULT_ORT_LIB};
use options::{detect_options, estimate_options, ppf_params};

/// Where query boxes come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Boxes {
    /// Ground truth: `bbox_obj` of scene_gt_info, `mask_visib` as the mask.
    Gt,
    /// Depth segmentation against the fitted support plane (one part per image).
    Segment,
    /// Every instance of every object with a bank in `--banks`, per image: proposals,
    /// verified top-k hypotheses, suppression (several rows per image and object).
    Detect,
}

/// Bank search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SearchArg {
    /// The daemon's default: screened on banks larger than `--screen-n`, exact on the
    /// others (the engine's rule, `Search::Auto`).
    Auto,
    /// Every template.
    Exact,
    /// Coarse level first, then the children of the best candidates.
    C2f,
    /// Every template on 2x2-pooled features, then the best `--screen-n` exactly.
    Screen,
}

/// Translation z.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TranslationArg {
    /// Median measured depth (falls back to projective where depth is missing).
    Depth,
    /// Projective distance from the box size.
    Projective,
}

/// Refinement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RefineArg {
    /// None.
    None,
    /// Point-to-plane ICP against the depth.
    Icp,
}

/// Arguments of `dcspose estimate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// BOP dataset root (test_targets_bop19.json, the split folder, models/).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Folder of banks `obj_XXXXXX.bank` (made by `dcspose bank build`).
    #[arg(long)]
    pub banks: PathBuf,
    /// Results CSV to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Query boxes.
    #[arg(long, value_enum, default_value_t = Boxes::Gt)]
    pub boxes: Boxes,
    /// Query depth variant.
    #[arg(long, default_value = "masked", value_parser = parse_variant)]
    pub variant: DepthVariant,
    /// A daemon configuration (`dcsposed.toml`): its `[pipeline]` section is run through
    /// the engine's policy exactly as the daemon runs it (search, `k-coarse`,
    /// `screen-n`, `refine`, `[pipeline.segmentation]`; with `--boxes detect` also
    /// `top-k`, `max-instances`, `hypotheses` and `accept-score`). Flags given on the
    /// command line override its keys. Without it, the `[pipeline]` defaults of the
    /// config crate, and the vision library's own segmentation and proposal defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Bank search [default: `[pipeline] search`, i.e. auto].
    #[arg(long, value_enum)]
    pub search: Option<SearchArg>,
    /// Coarse candidates expanded by the coarse-to-fine search [default: `[pipeline]
    /// k-coarse`].
    #[arg(long)]
    pub k_coarse: Option<u32>,
    /// Templates rescored at full resolution by the screened search, and the bank size
    /// above which `auto` screens [default: `[pipeline] screen-n`].
    #[arg(long)]
    pub screen_n: Option<u32>,
    /// Occlusion-aware similarity: cells with cosine <= this count 0 (e.g. 0.2).
    #[arg(long)]
    pub occlusion_threshold: Option<f32>,
    /// Translation z.
    #[arg(long, value_enum, default_value_t = TranslationArg::Depth)]
    pub translation: TranslationArg,
    /// Refinement [default: `[pipeline] refine`, i.e. none].
    #[arg(long, value_enum)]
    pub refine: Option<RefineArg>,
    /// The extractor ONNX model (the banks' model).
    #[arg(long, default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// The ONNX Runtime library (ORT_DYLIB_PATH overrides it).
    #[arg(long, default_value = DEFAULT_ORT_LIB)]
    pub ort_lib: PathBuf,
    /// ONNX Runtime intra-op threads (0: its default).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// No busy-waiting of ONNX Runtime's threads after a run, so the matcher gets both
    /// cores at once (faster exact search over a full bank; docs/benchmarks.md).
    #[arg(long)]
    pub no_spin: bool,
    /// The split folder: a path, or a name under the dataset root.
    #[arg(long, default_value = "test")]
    pub split_dir: PathBuf,
    /// Write PNGs of the estimated model contour over the RGB frame here.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Oracle retrieval: skip matching and use the bank template nearest to the ground
    /// truth's rotation (seen along its ray); needs `--boxes gt`. Measures what the grid
    /// and the pose stages allow with perfect retrieval.
    #[arg(long)]
    pub oracle: bool,
    /// Only the targets of these objects, e.g. `19-26,30`.
    #[arg(long)]
    pub obj_ids: Option<String>,
    /// Stop after this many targets (for quick runs; with `--boxes detect`: images).
    #[arg(long)]
    pub limit: Option<usize>,
    /// With `--boxes detect`: write every reported instance's scores and verification
    /// counts here (CSV, one row per instance, best first within an image).
    #[arg(long)]
    pub details: Option<PathBuf>,
    /// Verify the top-k templates by render-and-compare against the depth and keep the
    /// best; the score becomes the verification score (always on with `--boxes detect`).
    #[arg(long)]
    pub verify: bool,
    /// Templates verified per query and part [default: `[pipeline] top-k`].
    #[arg(long)]
    pub top_k: Option<u32>,
    /// Hypotheses per query verified again at the full step (the first pass samples at
    /// twice the step); 0: every hypothesis at the full step.
    #[arg(long, default_value_t = DetectOptions::default().fine_k)]
    pub fine_k: usize,
    /// At most this many hypotheses per query over all parts, the best by match score
    /// (0: every part's top-k).
    #[arg(long, default_value_t = DetectOptions::default().max_hypotheses)]
    pub max_hypotheses: usize,
    /// Verification depth tolerance (mm).
    #[arg(long, default_value_t = VerifyParams::default().tol_mm)]
    pub verify_tol: f32,
    /// Weight of the verification's outline term (0..1; 0: depth agreement alone).
    #[arg(long, default_value_t = VerifyParams::default().edge_weight)]
    pub verify_edge_weight: f32,
    /// Verification sampling step (px; the render is 1/step of the frame).
    #[arg(long, default_value_t = VerifyParams::default().step)]
    pub verify_step: u32,
    /// Factor of an implausible hypothesis' score (outline almost nowhere supported, or
    /// rendered pixels mostly not inliers: docs/pose.md); 1 (the default) is the gate off,
    /// 0.5 the setting measured in docs/results.md.
    #[arg(long, default_value_t = VerifyParams::default().implausible_factor)]
    pub implausible_factor: f32,
    /// Weight of the verification's normal term (0..1; 0: off, the default): inliers
    /// whose rendered and measured normals differ by more than `--verify-normal-deg`
    /// lower the score (docs/ppf.md "Session 20").
    #[arg(long, default_value_t = VerifyParams::default().normal_weight)]
    pub verify_normal_weight: f32,
    /// The normal term's angle (degrees).
    #[arg(long, default_value_t = VerifyParams::default().normal_deg)]
    pub verify_normal_deg: f32,
    /// The normal term's half-baseline (verification samples).
    #[arg(long, default_value_t = VerifyParams::default().normal_baseline)]
    pub verify_normal_baseline: u32,
    /// Exponent of the verification's coverage factor (inliers / rendered; 0: off).
    #[arg(long, default_value_t = VerifyParams::default().coverage_exp)]
    pub verify_coverage_exp: f32,
    /// The accept value (`calibrated` or a number, on the confidence scale) at which the
    /// summary and `--details` call an instance `ok` [default: `[pipeline] accept-score`].
    #[arg(long, value_parser = parse_accept)]
    pub accept: Option<AcceptScore>,
    /// Ignore the acceptance calibrations beside the banks (`obj_XXXXXX.accept.toml`):
    /// report raw verification scores (what `dcspose calibrate accept` measures).
    #[arg(long)]
    pub raw_scores: bool,
    /// Meshes `obj_XXXXXX.ply` for verification, ICP and overlays (default: the
    /// dataset's `models/`).
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// With `--boxes detect`: only propose, and report the proposal recall (IoU >= 0.5
    /// with a ground-truth instance's `mask_visib`, instances with visib_fract >= 0.1).
    #[arg(long)]
    pub proposals_only: bool,
    /// With `--boxes detect`: what the foreground is measured against: `plane` (the
    /// fitted table) or `reference` (each image's taught empty work area,
    /// `depth_empty/NNNNNN.png` as `dcspose synth --empty-depth` writes it; the daemon's
    /// `[pipeline.segmentation] background = "reference"`).
    #[arg(long, default_value = "plane", value_parser = ["plane", "reference"])]
    pub background: String,
    /// Proposal foreground: minimum height above the support plane (mm).
    #[arg(long, default_value_t = ProposalParams::default().segment.min_height_mm)]
    pub min_height_mm: f32,
    /// Proposal depth-edge threshold, as a fraction of the depth.
    #[arg(long, default_value_t = ProposalParams::default().edge_rel)]
    pub edge_rel: f32,
    /// Proposal crease threshold (mm; `inf` turns the crease cut off).
    #[arg(long, default_value_t = ProposalParams::default().concave_mm)]
    pub crease_mm: f32,
    /// Proposals: a finer cut at every depth step over this (mm) between neighbours, its
    /// new pieces added (0: off; docs/pose.md "Proposals")...
    #[arg(long, default_value_t = ProposalParams::default().fine_edge_mm)]
    pub fine_edge_mm: f32,
    /// ...at most this many.
    #[arg(long, default_value_t = ProposalParams::default().fine_max)]
    pub fine_max: usize,
    /// With `--boxes detect`: the hypothesis sources (comma-separated: `templates`,
    /// `ppf`, `ppf-proposals`; docs/ppf.md) [default: `[pipeline] hypotheses`, i.e. all
    /// three].
    #[arg(long, value_delimiter = ',')]
    pub hypotheses: Vec<HypothesisArg>,
    /// With `--boxes detect`: the older box and distance suppression instead of joint
    /// selection.
    #[arg(long)]
    pub no_joint: bool,
    /// Point-pair voting: every this-many-th scene point is a reference.
    #[arg(long, default_value_t = PpfParams::default().ref_stride)]
    pub ppf_ref_stride: usize,
    /// Point-pair voting: hypotheses (clusters) per part.
    #[arg(long, default_value_t = PpfParams::default().max_hypotheses)]
    pub ppf_max_hypotheses: usize,
    /// Point-pair voting: no votes into the neighbouring feature bins.
    #[arg(long)]
    pub ppf_no_spread: bool,
    /// Point-pair voting: a reference casts each (feature key, angle bin) once (Vidal;
    /// off by default, docs/ppf.md "Session 10").
    #[arg(long)]
    pub ppf_skip_repeats: bool,
    /// Point-pair model sampling step, a fraction of the diameter.
    #[arg(long, default_value_t = PpfParams::default().sample_step_rel)]
    pub ppf_sample_step: f64,
    /// Point-pair hypotheses refined per part.
    #[arg(long, default_value_t = PoolOptions::default().refine_per_part)]
    pub ppf_refine: usize,
    /// Point-pair voting within each proposal's blob (`ppf-proposals`): clusters per part
    /// and blob.
    #[arg(long, default_value_t = PoolOptions::default().proposal_hypotheses)]
    pub ppf_blob_hypotheses: usize,
    /// Point-pair voting within each proposal's blob: of them refined per part and blob.
    #[arg(long, default_value_t = PoolOptions::default().proposal_refine)]
    pub ppf_blob_refine: usize,
    /// Point-pair voting within each proposal's blob: only for this many parts, those
    /// whose templates matched the blob's crop best (0: every part).
    #[arg(long, default_value_t = PoolOptions::default().proposal_parts)]
    pub ppf_blob_parts: usize,
    /// Joint selection: the work area's edge (foreground next to background) does not
    /// support an outline, and the outline weighs `--verify-edge-weight` (the session-8
    /// scoring; docs/ppf.md "Verification").
    #[arg(long)]
    pub no_foreground_outline: bool,
    /// Joint selection: the outline's weight when the work area's edge supports it.
    #[arg(long, default_value_t = PoolOptions::default().joint_edge_weight)]
    pub joint_edge_weight: f32,
    /// With `--boxes detect`: each image searches only the banks of the parts its ground
    /// truth holds (the issue's timing condition: "with the banks of the parts
    /// present"), not every bank in `--banks`. A measurement mode: it reads the answer.
    #[arg(long)]
    pub parts_present: bool,
    /// Joint selection: the colour frame's intensity edges support an outline too, where
    /// the measured surfaces on both sides are parallel (off by default; docs/ppf.md
    /// "RGB edges"). A part's calibration must be made with the same setting.
    #[arg(long)]
    pub rgb_edges: bool,
    /// Joint selection: the least intensity gradient of an edge (grey levels per pixel).
    #[arg(long, default_value_t = EdgeParams::default().min_gradient)]
    pub edge_gradient: f32,
    /// Joint selection: intensity edges are grown by this many pixels.
    #[arg(long, default_value_t = EdgeParams::default().grow)]
    pub edge_grow: u32,
    /// Joint selection: an intensity edge supports an outline only where the measured
    /// slopes on its two sides differ by at most this (mm per pixel; 0: any edge).
    #[arg(long, default_value_t = VerifyParams::default().edge_slope_tol)]
    pub edge_slope_tol: f32,
    /// Joint selection: the work area's edge supports an outline sample whose pixel this
    /// far inwards is foreground (a thin part's lower rim; 0, the default: the sample
    /// itself only; docs/ppf.md "Session 10").
    #[arg(long, default_value_t = VerifyParams::default().fg_inward)]
    pub fg_inward: u32,
    /// Verification: an outline sample finds its depth step or the work area's edge up to
    /// this many samples out (1: its neighbour only; docs/ppf.md "Session 11").
    #[arg(long, default_value_t = VerifyParams::default().edge_reach)]
    pub verify_edge_reach: u32,
    /// Verification: the outline term counts this many more samples, half unsupported (0:
    /// off; docs/ppf.md "Session 23").
    #[arg(long, default_value_t = VerifyParams::default().outline_prior)]
    pub verify_outline_prior: u32,
    /// Verification: a concave crease of the measured depth deeper than this (mm) across
    /// an outline sample supports it (0: off; docs/ppf.md "Session 17").
    #[arg(long, default_value_t = VerifyParams::default().crease_mm)]
    pub verify_crease_mm: f32,
    /// Verification: the least area (frame pixels) a hypothesis must cover to be scored; a
    /// smaller one scores 0 [default: `[pipeline.segmentation] min-area-px`, 200].
    #[arg(long)]
    pub verify_min_area: Option<u32>,
    /// Verification and ICP render each part with its vertices clustered in cells of at
    /// most this many mm (and 1/100 of its diameter); 0, the default: the mesh as loaded
    /// (1 is faster on finely modelled parts and cost correct `ok` on the development
    /// sets; docs/ppf.md "Session 12").
    #[arg(long, default_value_t = dcspose_engine::estimate::RENDER_CELL_MM)]
    pub render_cell_mm: f32,
    /// The coarse verification (every hypothesis, before ICP and the full-step
    /// verification) renders each part with its vertices clustered in cells of at most
    /// this many mm (and 1/50 of its diameter); 0: the rendering mesh (docs/ppf.md
    /// "Session 19").
    #[arg(long, default_value_t = dcspose_engine::estimate::COARSE_CELL_MM)]
    pub coarse_cell_mm: f32,
    /// Joint selection: verify each candidate in its part's box at its pose as well as in
    /// the box it came with (a template hypothesis: its proposal's); on by default since
    /// session 20, `--joint-own-box false` judges in the box it came with only (docs/ppf.md
    /// "Session 20").
    #[arg(long, default_value_t = PoolOptions::default().joint_own_box, num_args = 0..=1,
        default_missing_value = "true", action = clap::ArgAction::Set)]
    pub joint_own_box: bool,
    /// Point pairs: drop a hypothesis before ICP when the pool holds a candidate of the
    /// same part within the voting's cluster distance and angle (off by default: it cost
    /// recall; docs/ppf.md "Session 12").
    #[arg(long)]
    pub ppf_skip_known: bool,
    /// Joint selection: drop a candidate with more than this share of its surface behind
    /// the measured background (sunk into the table or the tray; 1: off).
    #[arg(long, default_value_t = PoolOptions::default().max_behind)]
    pub max_behind: f32,
    /// ...by more than this (mm).
    #[arg(long, default_value_t = PoolOptions::default().behind_tol_mm)]
    pub behind_tol_mm: f64,
    /// Point-pair model: at most this many model pairs per feature key (0: no cap).
    #[arg(long, default_value_t = PpfParams::default().max_per_key)]
    pub ppf_max_per_key: u32,
    /// Point-pair voting: at most this many reference points per part and cloud (the
    /// stride grows beyond them).
    #[arg(long, default_value_t = PpfParams::default().max_refs)]
    pub ppf_max_refs: usize,
    /// Point-pair voting: at most this many scene points a reference pairs with.
    #[arg(long, default_value_t = PpfParams::default().max_partners)]
    pub ppf_max_partners: usize,
    /// Point-pair voting: surface-to-boundary pairs as well (each reference pairs with
    /// the foreground's outline points too; docs/ppf.md "Session 14").
    #[arg(long)]
    pub ppf_boundary: bool,
    /// Joint selection: the work area's edge supports a plate-like part's lower rim this
    /// many pixels inwards (0: `--fg-inward` for every part; docs/ppf.md "Session 14").
    #[arg(long, default_value_t = PoolOptions::default().plate_fg_inward)]
    pub plate_fg_inward: u32,
    /// Joint selection: a plate-like part's outline is supported where the depth steps
    /// away by this share of its thickness (at least 2 mm; 0, the default: the 10 mm step
    /// of every part; docs/ppf.md "Session 23", measured with 0.5).
    #[arg(long, default_value_t = PoolOptions::default().plate_edge_jump_rel)]
    pub plate_edge_jump: f32,
    /// Point-pair model: at most this many model points (0: no cap); a part with more
    /// surface is sampled coarser (docs/ppf.md "Session 15"). Default: `[pipeline]
    /// ppf-max-points` (0).
    #[arg(long)]
    pub ppf_max_points: Option<u32>,
    /// Point-pair voting: poses per reference point, its accumulator's best cells
    /// (docs/ppf.md "Session 16").
    #[arg(long, default_value_t = PpfParams::default().peaks_per_ref)]
    pub ppf_peaks: usize,
    /// Point-pair voting: a reference's further poses need this share of its best one's
    /// votes.
    #[arg(long, default_value_t = PpfParams::default().peak_ratio)]
    pub ppf_peak_ratio: f32,
    /// Joint selection: a candidate sharing more than this share of its explained pixels
    /// with those already chosen is dropped.
    #[arg(long, default_value_t = PoolOptions::default().max_shared)]
    pub joint_max_shared: f32,
    /// Rounds of the point-pair voting: each further one explains away the kept
    /// instances' pixels and votes on the pieces left that border them (docs/ppf.md
    /// "Session 18"); default `[pipeline] ppf-rounds` (2).
    #[arg(long)]
    pub ppf_rounds: Option<u32>,
    /// ...explaining away the instances kept with at least this raw score.
    #[arg(long, default_value_t = PoolOptions::default().explain_score)]
    pub explain_score: f32,
    /// ...without voting within each of those pieces (only on all of them together).
    #[arg(long)]
    pub no_round_blobs: bool,
    /// The whole-area vote waits for the first joint selection and votes on what its
    /// instances leave, in the second round (with two rounds or more); off by default, the
    /// whole area votes in the first round (docs/ppf.md "Session 21").
    #[arg(long, default_value_t = PoolOptions::default().defer_whole_area, num_args = 0..=1,
        default_missing_value = "true", action = clap::ArgAction::Set)]
    pub defer_whole_area: bool,
    /// The point-pair models hold only the samples a camera outside the part can see
    /// (`false`: every sample of the surface, as before session 23; docs/ppf.md
    /// "Session 23"). The calibrations were measured with the default.
    #[arg(long, default_value_t = dcspose_vision::ppf::PpfParams::default().visible_only,
        num_args = 0..=1, default_missing_value = "true", action = clap::ArgAction::Set)]
    pub ppf_visible_only: bool,
    /// Near-symmetric alternatives tried per kept instance after the last joint selection
    /// (its part turned over, end for end...), refined and judged with it (0: none;
    /// docs/ppf.md "Session 22").
    #[arg(long, default_value_t = PoolOptions::default().alternatives)]
    pub alternatives: usize,
    /// ...for the instances of at least this raw score;
    #[arg(long, default_value_t = PoolOptions::default().alternative_min_score)]
    pub alternative_min_score: f32,
    /// ...a turned pose replaces its instance when it scores more than this above it (raw)...
    #[arg(long, default_value_t = PoolOptions::default().alternative_margin)]
    pub alternative_margin: f32,
    /// ...from the turns that map at least this share of a part's surface onto itself.
    #[arg(long, default_value_t = dcspose_vision::ppf::NearSymmetryParams::default().min_share)]
    pub near_min_share: f64,
}

/// A hypothesis source.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum HypothesisArg {
    /// Crop-match-pose on the proposals' boxes.
    Templates,
    /// Point-pair voting on the whole work area.
    Ppf,
    /// Point-pair voting within each proposal's blob.
    PpfProposals,
    /// Crop-match-pose on colour regions, for parts too thin for the depth.
    Flat,
}

/// The `[pipeline]` section this run follows: `--config`'s (or the config crate's
/// defaults) with the keys the command line gives replaced.
fn pipeline(a: &Args) -> anyhow::Result<PipelineConfig> {
    let mut p = match &a.config {
        Some(path) => {
            dcspose_config::load(Some(path))
                .with_context(|| format!("reading {}", path.display()))?
                .config
                .pipeline
        }
        None => PipelineConfig::default(),
    };
    if let Some(s) = a.search {
        p.search = match s {
            SearchArg::Auto => SearchMethod::Auto,
            SearchArg::Exact => SearchMethod::Exact,
            SearchArg::C2f => SearchMethod::CoarseToFine,
            SearchArg::Screen => SearchMethod::Screen,
        };
    }
    p.k_coarse = a.k_coarse.unwrap_or(p.k_coarse);
    p.screen_n = a.screen_n.unwrap_or(p.screen_n);
    p.top_k = a.top_k.unwrap_or(p.top_k);
    p.accept_score = a.accept.unwrap_or(p.accept_score);
    if let Some(r) = a.refine {
        p.refine = r == RefineArg::Icp;
    }
    if !a.hypotheses.is_empty() {
        p.hypotheses = a
            .hypotheses
            .iter()
            .map(|h| match h {
                HypothesisArg::Templates => HypothesisSource::Templates,
                HypothesisArg::Ppf => HypothesisSource::Ppf,
                HypothesisArg::PpfProposals => HypothesisSource::PpfProposals,
                HypothesisArg::Flat => HypothesisSource::Flat,
            })
            .collect();
    }
    Ok(p)
}

/// Resolves `--split-dir`: a name (or relative path) under the dataset root when that
/// exists, else the path as given.
fn split_dir(a: &Args) -> PathBuf {
    let under = a.dataset.join(&a.split_dir);
    if under.is_dir() {
        under
    } else {
        a.split_dir.clone()
    }
}

/// Writes the results CSV `out`, creating its folder.
fn write_csv(out: &Path, rows: &[ResultRow]) -> anyhow::Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_results(out, rows)?;
    Ok(())
}

/// Runs `dcspose estimate`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let split = split_dir(&a);
    anyhow::ensure!(
        split.is_dir(),
        "split folder {} does not exist",
        split.display()
    );
    let p = pipeline(&a)?;
    let (mut targets, _) = read_targets(&a.dataset, &split, 0.1)
        .with_context(|| format!("reading the targets of {}", a.dataset.display()))?;
    if let Some(spec) = &a.obj_ids {
        let ids = super::synth::parse_ids(spec)?;
        targets.retain(|t| ids.contains(&t.obj_id));
    }
    if let Some(l) = a.limit.filter(|_| a.boxes != Boxes::Detect) {
        targets.truncate(l);
    }
    let extractor = load_extractor(&a.model, &a.ort_lib, a.threads, !a.no_spin)?;
    // Without --config, the vision library's segmentation (as measured in
    // docs/estimate.md); with it, the daemon's.
    let segment = if a.config.is_some() {
        policy::segment_params(&p)
    } else {
        SegmentParams::default()
    };
    let mut est = Engine::new(extractor, segment, Background::FittedPlane);
    let detect = a.boxes == Boxes::Detect;
    let need_mesh = p.refine || a.overlay.is_some() || a.verify || detect;
    let mut obj_ids: Vec<u32> = if detect && a.proposals_only {
        Vec::new()
    } else if detect {
        bank_ids(&a.banks)?
    } else {
        targets.iter().map(|t| t.obj_id).collect()
    };
    if let (true, Some(spec)) = (detect, &a.obj_ids) {
        let ids = super::synth::parse_ids(spec)?;
        obj_ids.retain(|id| ids.contains(id));
    }
    obj_ids.sort_unstable();
    obj_ids.dedup();
    est.set_ppf_params(ppf_params(&a, &p));
    est.set_near_symmetry_params(dcspose_vision::ppf::NearSymmetryParams {
        min_share: a.near_min_share,
        ..Default::default()
    });
    est.set_render_cell(a.render_cell_mm);
    est.set_coarse_cell(a.coarse_cell_mm);
    let meshes = load_banks(&a, &mut est, &obj_ids, need_mesh)?;
    let opts = estimate_options(&a, &p);
    let dopts = detect_options(&a, &p, opts);
    let accept = p.accept_score.value() as f32;
    if detect {
        return detect::run_detect(&a, &split, &mut est, &meshes, &dopts, accept);
    }
    targets::run_targets(
        &a, &split, &targets, &mut est, &meshes, &obj_ids, &opts, &dopts,
    )
}

/// Adds the bank of every object of `obj_ids` to `est` (with its mesh when `need_mesh`);
/// returns the meshes loaded.
fn load_banks(
    a: &Args,
    est: &mut Engine,
    obj_ids: &[u32],
    need_mesh: bool,
) -> anyhow::Result<BTreeMap<u32, Mesh>> {
    let missing: Vec<String> = obj_ids
        .iter()
        .map(|id| a.banks.join(format!("obj_{id:06}.bank")))
        .filter(|p| !p.is_file())
        .map(|p| p.display().to_string())
        .collect();
    if !missing.is_empty() {
        bail!(
            "no bank for {} target object(s): {}",
            missing.len(),
            missing.join(", ")
        );
    }
    let mut meshes: BTreeMap<u32, Mesh> = BTreeMap::new();
    for &id in obj_ids {
        let mesh = if need_mesh {
            let dir = a.models.clone().unwrap_or_else(|| a.dataset.join("models"));
            let p = dir.join(format!("obj_{id:06}.ply"));
            let m = load_mesh(&p, Units::Millimetre)
                .with_context(|| format!("loading model {}", p.display()))?;
            meshes.insert(id, m.clone());
            Some(m)
        } else {
            None
        };
        let bank = a.banks.join(format!("obj_{id:06}.bank"));
        let got = est
            .add_bank(&bank, mesh)
            .with_context(|| format!("loading bank {}", bank.display()))?;
        anyhow::ensure!(
            got == id,
            "bank {} is for object {got}, not {id}",
            bank.display()
        );
        if let (Some(m), Some(r)) = (meshes.get(&id), est.mesh(id)) {
            if r.faces.len() != m.faces.len() {
                println!(
                    "part {id}: verification and ICP render {} of its {} faces \
                     (vertex clustering, --render-cell-mm)",
                    r.faces.len(),
                    m.faces.len()
                );
            }
            if let Some(c) = est
                .coarse_mesh(id)
                .filter(|c| c.faces.len() != r.faces.len())
            {
                println!(
                    "part {id}: the coarse verification renders {} of its {} faces \
                     (the coarse mesh, --coarse-cell-mm)",
                    c.faces.len(),
                    r.faces.len()
                );
            }
        }
        let near = est.near_symmetries(id);
        if a.alternatives > 0 && !near.is_empty() {
            let list: Vec<String> = near
                .iter()
                .map(|s| {
                    let turn = dcspose_vision::geometry::rotation_angle_deg(
                        &glam::DMat3::IDENTITY,
                        &s.turn.r,
                    );
                    format!("{turn:.0} deg (share {:.2})", s.share)
                })
                .collect();
            println!("part {id}: near symmetries {}", list.join(", "));
        }
        let cal = dcspose_engine::calibration::path_beside(&bank);
        if !a.raw_scores && cal.exists() {
            est.load_calibration(id, &cal)?;
        }
        if let Some(m) = est.ppf_model(id) {
            println!(
                "part {id}: point-pair model of {} points, {} pairs{}",
                m.points().len(),
                m.pairs(),
                if m.params().visible_only {
                    " (the samples seen from outside)"
                } else {
                    ""
                }
            );
        }
    }
    let raw: Vec<String> = obj_ids
        .iter()
        .filter(|&&id| est.calibration(id).is_none())
        .map(u32::to_string)
        .collect();
    if !obj_ids.is_empty() {
        println!(
            "acceptance calibrations: {} of {} parts{}",
            obj_ids.len() - raw.len(),
            obj_ids.len(),
            if raw.is_empty() {
                String::new()
            } else {
                format!(" (raw scores: {})", raw.join(", "))
            }
        );
    }
    Ok(meshes)
}

/// `--accept`: `calibrated` or a number in 0..=1.
fn parse_accept(s: &str) -> Result<AcceptScore, String> {
    if s == "calibrated" {
        return Ok(AcceptScore::Calibrated);
    }
    match s.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(AcceptScore::Score(v)),
        _ => Err(format!("{s:?}: expected `calibrated` or a number in 0..=1")),
    }
}

/// The object ids of the banks `obj_XXXXXX.bank` in `dir`, ascending.
fn bank_ids(dir: &Path) -> anyhow::Result<Vec<u32>> {
    let mut ids = Vec::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let name = e?.file_name().to_string_lossy().into_owned();
        if let Some(id) = name
            .strip_prefix("obj_")
            .and_then(|n| n.strip_suffix(".bank"))
            .and_then(|n| n.parse::<u32>().ok())
        {
            ids.push(id);
        }
    }
    ids.sort_unstable();
    anyhow::ensure!(!ids.is_empty(), "no obj_XXXXXX.bank in {}", dir.display());
    Ok(ids)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn parse(extra: &[&str]) -> Args {
        let base = [
            "dcspose",
            "--dataset",
            "d",
            "--banks",
            "b",
            "--out",
            "o.csv",
        ];
        Cli::parse_from(base.iter().chain(extra)).args
    }

    /// The defaults are the config crate's `[pipeline]` (auto search, its screen-n,
    /// k-coarse, top-k and accept score), not numbers of this command's own.
    #[test]
    fn the_defaults_are_the_configs_pipeline() {
        let d = PipelineConfig::default();
        let p = pipeline(&parse(&[])).unwrap();
        assert_eq!(p, d);
        assert_eq!(policy::search(&p), policy::search(&d));
        assert!(matches!(
            policy::search(&p),
            dcspose_engine::estimate::Search::Auto { .. }
        ));
        let p = pipeline(&parse(&[
            "--search",
            "c2f",
            "--k-coarse",
            "3",
            "--screen-n",
            "40",
            "--accept",
            "0.25",
            "--top-k",
            "7",
            "--refine",
            "icp",
            "--hypotheses",
            "ppf",
        ]))
        .unwrap();
        assert_eq!(p.search, SearchMethod::CoarseToFine);
        assert_eq!((p.k_coarse, p.screen_n, p.top_k), (3, 40, 7));
        assert_eq!((p.accept_score, p.refine), (AcceptScore::Score(0.25), true));
        assert_eq!(p.hypotheses, [HypothesisSource::Ppf]);
        let p = pipeline(&parse(&["--accept", "calibrated"])).unwrap();
        assert_eq!(p.accept_score, AcceptScore::Calibrated);
        assert!(parse_accept("calibrate")
            .unwrap_err()
            .contains("calibrated"));
        assert!(parse_accept("1.5").is_err());
        assert_eq!(parse_accept("0.6"), Ok(AcceptScore::Score(0.6)));
    }

    /// `--config` takes the daemon's `[pipeline]`; a flag still overrides its key.
    #[test]
    fn a_config_gives_the_daemons_pipeline() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dcsposed.toml");
        std::fs::write(
            &path,
            "[pipeline]\nsearch = \"screen\"\nscreen-n = 64\naccept-score = 0.4\n\
             [pipeline.segmentation]\nmin-area-px = 77\n",
        )
        .unwrap();
        let cfg = path.to_str().unwrap();
        let a = parse(&["--config", cfg]);
        let p = pipeline(&a).unwrap();
        assert_eq!((p.search, p.screen_n), (SearchMethod::Screen, 64));
        assert_eq!(p.accept_score, AcceptScore::Score(0.4));
        assert_eq!(policy::segment_params(&p).min_area_px, 77);
        let d = detect_options(&a, &p, estimate_options(&a, &p));
        assert_eq!(d.proposals.segment.min_area_px, 77);
        let p = pipeline(&parse(&["--config", cfg, "--search", "auto"])).unwrap();
        assert_eq!((p.search, p.screen_n), (SearchMethod::Auto, 64));
    }
}
