//! Crop-match-pose end to end: the [`Engine`] owns the extractor session, the loaded banks
//! (each read whole into memory by [`crate::bank`]; no memory map), a [`Segmenter`] and
//! every buffer a query needs, and turns one RGB-D frame plus a part id into a 6D pose
//! ([`MatchedPose`]).
//!
//! Stages of [`Engine::estimate`] (docs/estimate.md): locate the part (a given box and
//! mask, or depth segmentation) -> crop and normalise (docs/preprocessing.md, variant basic
//! or masked) -> extract features (one ONNX run) -> match against the part's bank
//! ([`Search`]: exact, screened, coarse-to-fine, or `auto`, whose rule lives here,
//! optional occlusion threshold) -> pose from the best template ([`estimate_pose`],
//! translation from measured depth or projective distance) -> optional ICP refinement
//! against the depth (needs the part's mesh). Each stage is timed.
//!
//! # Layout
//! - this file: the [`Engine`], its parts and buffers, and [`Engine::estimate`];
//! - `types.rs`: the options, the result, the timings and the errors of one estimate;
//! - `search.rs`: the bank searches ([`Search`] and its `auto` rule, the template grid
//!   and the coarse-to-fine plan of a bank);
//! - `pose.rs`: the pose from a matched template and the guarded ICP.
//!
//! Buffers are allocated when the engine is built (or when a frame of a new size
//! arrives, for the segmenter); a query allocates only the error message when it fails.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use dcspose_vision::geometry::Intrinsics;
use dcspose_vision::image::{BBox, DepthImage, MaskImage, RgbImage};
use dcspose_vision::matching::{
    channel_major_to_cell_major, quantize_cells, BatchScratch, MatchError, Screen, ScreenScratch,
    SearchPlan,
};
use dcspose_vision::mesh::simplify::cluster_vertices;
use dcspose_vision::mesh::Mesh;
#[cfg(doc)]
use dcspose_vision::pose::estimate_pose;
use dcspose_vision::preprocess::{preprocess_into, to_input_planes, Crops, DepthMode};
use dcspose_vision::segment::{Background, SegmentParams, Segmenter};

use crate::bank::{Bank, BankError, DepthVariant};
use crate::extractor::{Extractor, ModelShape};

mod pose;
mod search;
mod types;

pub(crate) use pose::guarded_icp;
pub use pose::template_geometry;
pub use search::{grid_views, infer_grid, plan_for, Search};
pub use types::{
    EstimateError, EstimateOptions, IcpOutcome, MatchedPose, Refine, StageTimings,
    ICP_MAX_TURN_DEG, TOP_K,
};

/// The cell (mm) of the vertex clustering that gives a part's rendering mesh by default:
/// 0, the mesh as loaded. 1 mm renders a finely modelled part several times faster, but
/// moved enough scores to cost correct `ok` on the development sets (docs/ppf.md
/// "Session 12"), so it is an option (`dcspose estimate --render-cell-mm`).
pub const RENDER_CELL_MM: f32 = 0.0;

/// The mesh a part is rendered with for verification and ICP: `mesh` with its vertices
/// clustered ([`cluster_vertices`]) in cells of `cell_mm`, at most 1/100 of the part's
/// diameter (a small part keeps its detail), when that removes faces; else `mesh`. At
/// 1 mm a part modelled finely (84,000 faces) renders at the verifier's resolution with
/// 4,900, and no surface point moves by more than the cell's diagonal (under 2 mm, within
/// the verification's 8 mm tolerance and under a pixel at working distance). Its
/// point-pair model is built from the mesh as loaded. 0: the mesh as loaded. `diameter`
/// is the part's (mm).
pub fn render_mesh(mesh: Mesh, cell_mm: f32, diameter: f64) -> Mesh {
    let cell = cell_mm.min(diameter as f32 / 100.0);
    if cell.is_nan() || cell <= 0.0 {
        return mesh;
    }
    let coarse = cluster_vertices(&mesh, cell);
    if coarse.faces.len() < mesh.faces.len() && !coarse.faces.is_empty() {
        coarse
    } else {
        mesh
    }
}

/// The cell (mm) of the vertex clustering that gives a part's *coarse* mesh: the mesh
/// the coarse verification (twice the step: every template and point-pair hypothesis,
/// before the best go on to ICP and the full-step verification) renders with. At most
/// [`COARSE_CELL_REL`] of the part's diameter. The final scores, and so the acceptance
/// calibration, come from the rendering mesh ([`render_mesh`]); the coarse mesh only decides
/// which hypotheses reach them. 0: the coarse stage renders the rendering mesh.
pub const COARSE_CELL_MM: f32 = 2.0;

/// The coarse cell's bound, a fraction of the part's diameter (a small part keeps its
/// detail).
pub const COARSE_CELL_REL: f32 = 1.0 / 50.0;

/// The coarse mesh of a part whose rendering mesh is `mesh` and diameter `diameter`
/// (mm): `mesh` clustered in cells of `cell_mm` (at most [`COARSE_CELL_REL`] of the
/// diameter) when that leaves at most three quarters of its faces, else `None` (the
/// coarse stage renders `mesh` itself). At the coarse step (4 frame pixels, 4-7 mm at 0.6-1 m
/// on a VGA camera) no vertex moves by more than the cell's diagonal (3.5 mm at 2 mm),
/// under one coarse pixel and within the verification's 8 mm depth tolerance.
pub fn coarse_render_mesh(mesh: &Mesh, cell_mm: f32, diameter: f64) -> Option<Mesh> {
    let cell = cell_mm.min(diameter as f32 * COARSE_CELL_REL);
    if cell.is_nan() || cell <= 0.0 {
        return None;
    }
    let coarse = cluster_vertices(mesh, cell);
    (!coarse.faces.is_empty() && coarse.faces.len() * 4 <= mesh.faces.len() * 3).then_some(coarse)
}

/// One part: its bank, search plan and (optionally) mesh.
#[derive(Debug)]
struct Part {
    bank: Bank,
    grid: Option<(u32, u32)>,
    plan: Option<SearchPlan>,
    screen: Screen,
    mesh: Option<Mesh>,
    /// The coarse verification's mesh, where it differs from `mesh` ([`coarse_render_mesh`]).
    coarse_mesh: Option<Mesh>,
    /// The point-pair model (built from the mesh when the bank is added with one).
    ppf: Option<dcspose_vision::ppf::PpfModel>,
    /// The part's near symmetries, from the point-pair model's samples
    /// ([`dcspose_vision::ppf::near_symmetries`]).
    near: Vec<dcspose_vision::ppf::NearSymmetry>,
    /// The acceptance calibration (the reported scores are its confidences).
    calibration: Option<crate::calibration::Calibration>,
}

/// Part `obj_id` of `parts` (a field borrow, so that the estimator's scratch buffers stay
/// free to borrow mutably), or the error naming the loaded ones.
fn part_of(parts: &BTreeMap<u32, Part>, obj_id: u32) -> Result<&Part, EstimateError> {
    parts
        .get(&obj_id)
        .ok_or_else(|| EstimateError::UnknownPart {
            obj_id,
            loaded: parts.keys().copied().collect(),
        })
}

/// One extracted map (channel-major, as the model writes it) as a quantised query
/// (cell-major INT8 unit vectors) in `out`; `cell_major` is scratch.
fn to_query(
    sh: &ModelShape,
    features: &[f32],
    cell_major: &mut [f32],
    out: &mut [i8],
) -> Result<(), MatchError> {
    let cells = sh.grid * sh.grid;
    channel_major_to_cell_major(features, cells, sh.channels, cell_major);
    quantize_cells(cell_major, None, cells, sh.channels, out).map(|_| ())
}

/// The estimator: extractor, banks, segmenter and preallocated buffers. One owner thread
/// (the extractor session needs `&mut`).
#[derive(Debug)]
pub struct Engine {
    extractor: Extractor,
    parts: BTreeMap<u32, Part>,
    segment_params: SegmentParams,
    background: Background,
    segmenter: Option<Segmenter>,
    seg_mask: MaskImage,
    crops: Crops,
    crop_mm: Vec<f32>,
    rgb_in: Vec<f32>,
    depth_in: Vec<f32>,
    features: Vec<f32>,
    cell_major: Vec<f32>,
    query: Vec<i8>,
    depth_scratch: Vec<f32>,
    cell_pixels: Vec<u8>,
    c2f_scratch: Vec<u32>,
    screen_scratch: ScreenScratch,
    batch_scratch: BatchScratch,
    pub(crate) detect: crate::detect::DetectScratch,
    ppf_params: dcspose_vision::ppf::PpfParams,
    /// How the near symmetries of the parts added from now on are found.
    near_params: dcspose_vision::ppf::NearSymmetryParams,
    /// The cell (mm) of the vertex clustering that gives a part's rendering mesh
    /// ([`Self::set_render_cell`]).
    render_cell_mm: f32,
    /// The cell (mm) of the coarse mesh ([`Self::set_coarse_cell`]).
    coarse_cell_mm: f32,
}

impl Engine {
    /// An estimator around a loaded extractor; `segment` and `background` configure the
    /// segmentation used when no box is given.
    pub fn new(extractor: Extractor, segment: SegmentParams, background: Background) -> Self {
        let s = extractor.shape().input_size;
        let (g, c) = (extractor.shape().grid, extractor.shape().channels);
        let px = s * s;
        Self {
            crops: Crops::new(s as u32),
            crop_mm: vec![0.0; px],
            rgb_in: vec![0.0; extractor.rgb_len()],
            depth_in: vec![0.0; extractor.depth_len()],
            features: vec![0.0; extractor.output_len()],
            cell_major: vec![0.0; g * g * c],
            query: vec![0; g * g * c],
            depth_scratch: Vec::with_capacity(px),
            cell_pixels: vec![0; px],
            c2f_scratch: Vec::new(),
            screen_scratch: ScreenScratch::default(),
            batch_scratch: BatchScratch::default(),
            detect: crate::detect::DetectScratch::default(),
            ppf_params: dcspose_vision::ppf::PpfParams::default(),
            near_params: dcspose_vision::ppf::NearSymmetryParams::default(),
            render_cell_mm: RENDER_CELL_MM,
            coarse_cell_mm: COARSE_CELL_MM,
            extractor,
            parts: BTreeMap::new(),
            segment_params: segment,
            background,
            segmenter: None,
            seg_mask: MaskImage::new(0, 0),
        }
    }

    /// The extractor.
    pub fn extractor(&self) -> &Extractor {
        &self.extractor
    }

    /// Opens the bank at `path` (checked against the loaded model's hash, crop size, grid
    /// and channels) for the part it names, with the part's mesh when ICP will be used.
    /// Returns the part id. A second bank for the same id replaces the first.
    pub fn add_bank(&mut self, path: &Path, mesh: Option<Mesh>) -> Result<u32, EstimateError> {
        let bank = Bank::open(path, Some(self.extractor.sha256()))?;
        let info = *bank.info();
        let sh = self.extractor.shape();
        if info.preprocessing.crop_size as usize != sh.input_size
            || info.grid as usize != sh.grid
            || info.channels as usize != sh.channels
        {
            return Err(BankError::Invalid {
                path: path.to_path_buf(),
                what: format!(
                    "crop {} / grid {} / channels {} do not match the model's {} / {} / {}",
                    info.preprocessing.crop_size,
                    info.grid,
                    info.channels,
                    sh.input_size,
                    sh.grid,
                    sh.channels
                ),
            }
            .into());
        }
        let grid = infer_grid(&bank);
        let plan = grid.and_then(|(l, s)| plan_for(l, s));
        if let Some(p) = &plan {
            // Reserve once so that searching allocates nothing.
            let need = p.max_fine(64);
            if self.c2f_scratch.capacity() < need {
                self.c2f_scratch.reserve(need - self.c2f_scratch.len());
            }
        }
        let screen = Screen::build(&bank.templates()?, info.grid as usize)?;
        let (ppf, mesh, coarse_mesh) = match mesh {
            Some(m) => {
                let d = dcspose_vision::mesh::info::mesh_info(&m).map_or(0.0, |i| i.diameter);
                let model = crate::pool::build_model(&m, d, self.ppf_params)?;
                let m = render_mesh(m, self.render_cell_mm, d);
                let coarse = coarse_render_mesh(&m, self.coarse_cell_mm, d);
                (Some(model), Some(m), coarse)
            }
            None => (None, None, None),
        };
        let near = ppf.as_ref().map_or_else(Vec::new, |m| {
            dcspose_vision::ppf::near_symmetries(m.points(), m.diameter(), &self.near_params)
        });
        let id = info.object_id;
        self.parts.insert(
            id,
            Part {
                bank,
                grid,
                plan,
                screen,
                mesh,
                coarse_mesh,
                ppf,
                near,
                calibration: None,
            },
        );
        Ok(id)
    }

    /// Reads the acceptance calibration of part `obj_id` from `path` (docs/calibration.md)
    /// and checks that it belongs to the part's bank; from then on the part's reported
    /// scores are confidences ([`crate::calibration::confidence`]). A calibration measured
    /// with a point-pair model cap of its own rebuilds the part's model with that cap, from
    /// the part's rendering mesh: the loaded mesh itself unless [`Self::set_render_cell`]
    /// clusters it (an experiment switch of `dcspose estimate`; the daemon never does).
    pub fn load_calibration(
        &mut self,
        obj_id: u32,
        path: &Path,
    ) -> Result<(), crate::calibration::CalibrationError> {
        let c = crate::calibration::Calibration::read(path)?;
        let params = self.ppf_params;
        let Some(part) = self.parts.get_mut(&obj_id) else {
            return Err(crate::calibration::CalibrationError::Invalid {
                path: path.to_path_buf(),
                what: format!("part {obj_id} has no bank loaded"),
            });
        };
        c.check_bank(path, &part.bank)?;
        // The threshold was measured with this model cap: build the part's model with it.
        if let Some(cap) = c.ppf_max_points.map(|n| n as usize) {
            // Another model only where a cap bites: the loaded one was sampled coarser to
            // fit its cap, or it has more points than this one.
            let stale = part.ppf.as_ref().is_some_and(|m| {
                m.params().sample_step_rel != params.sample_step_rel
                    || (cap > 0 && m.points().len() > cap)
            });
            if let (true, Some(mesh)) = (stale, &part.mesh) {
                let d = dcspose_vision::mesh::info::mesh_info(mesh).map_or(0.0, |i| i.diameter);
                let params = dcspose_vision::ppf::PpfParams {
                    max_points: cap,
                    ..params
                };
                let model = crate::pool::build_model(mesh, d, params).map_err(|e| {
                    crate::calibration::CalibrationError::Invalid {
                        path: path.to_path_buf(),
                        what: format!("its point-pair model cap {cap}: {e}"),
                    }
                })?;
                part.ppf = Some(model);
            }
        }
        part.calibration = Some(c);
        Ok(())
    }

    /// The calibration of a loaded part, when it has one.
    pub fn calibration(&self, obj_id: u32) -> Option<&crate::calibration::Calibration> {
        self.parts.get(&obj_id).and_then(|p| p.calibration.as_ref())
    }

    /// The reported score of a raw verification score of part `obj_id`: its confidence
    /// when the part is calibrated, else the raw score.
    pub fn confidence(&self, obj_id: u32, raw: f32) -> f32 {
        match self.calibration(obj_id) {
            Some(c) => c.confidence(raw),
            None => raw,
        }
    }

    /// The loaded part ids.
    pub fn part_ids(&self) -> Vec<u32> {
        self.parts.keys().copied().collect()
    }

    /// The bank of a loaded part.
    pub fn bank(&self, obj_id: u32) -> Option<&Bank> {
        self.parts.get(&obj_id).map(|p| &p.bank)
    }

    /// The template grid `(level, inplane steps)` of a loaded part's bank, when it is one.
    pub fn grid(&self, obj_id: u32) -> Option<(u32, u32)> {
        self.parts.get(&obj_id).and_then(|p| p.grid)
    }

    /// Estimates the pose of part `obj_id` in one frame. With `bbox` (and optionally
    /// `mask`, the part's visible pixels) the part is not searched for; without, the frame
    /// is segmented (the segmenter's mask is then used).
    #[expect(
        clippy::too_many_arguments,
        reason = "one frame's inputs, flat as the daemon passes them"
    )]
    pub fn estimate(
        &mut self,
        rgb: &RgbImage,
        depth: &DepthImage,
        k: &Intrinsics,
        obj_id: u32,
        bbox: Option<BBox>,
        mask: Option<&MaskImage>,
        opts: &EstimateOptions,
    ) -> Result<MatchedPose, EstimateError> {
        let mut seg_mask = std::mem::replace(&mut self.seg_mask, MaskImage::new(0, 0));
        let r = self.estimate_with(&mut seg_mask, rgb, depth, k, obj_id, bbox, mask, opts);
        self.seg_mask = seg_mask;
        r
    }

    /// [`Engine::estimate`] with the segmentation mask buffer taken out of `self`.
    #[expect(
        clippy::too_many_arguments,
        reason = "one frame's inputs, flat as the daemon passes them"
    )]
    fn estimate_with(
        &mut self,
        seg_mask: &mut MaskImage,
        rgb: &RgbImage,
        depth: &DepthImage,
        k: &Intrinsics,
        obj_id: u32,
        bbox: Option<BBox>,
        mask: Option<&MaskImage>,
        opts: &EstimateOptions,
    ) -> Result<MatchedPose, EstimateError> {
        let t_start = Instant::now();
        let mut tm = StageTimings::default();
        if !self.parts.contains_key(&obj_id) {
            return Err(EstimateError::UnknownPart {
                obj_id,
                loaded: self.part_ids(),
            });
        }
        if (rgb.width, rgb.height) != (depth.width, depth.height)
            || (k.width, k.height) != (depth.width, depth.height)
        {
            return Err(EstimateError::BadFrame(format!(
                "rgb {}x{}, depth {}x{}, camera {}x{}",
                rgb.width, rgb.height, depth.width, depth.height, k.width, k.height
            )));
        }
        // 1. Locate the part.
        let t0 = Instant::now();
        let (bbox, mask) = match bbox {
            Some(b) => (b, mask),
            None => {
                let (w, h) = (depth.width, depth.height);
                if (seg_mask.width, seg_mask.height) != (w, h) {
                    // A new frame size: the only allocation after construction.
                    self.segmenter = None;
                    *seg_mask = MaskImage::new(w, h);
                }
                let (params, background) = (&self.segment_params, &self.background);
                let segmenter = self.segmenter.get_or_insert_with(|| {
                    Segmenter::new(w, h, params.clone(), background.clone())
                });
                let roi = opts.roi.or(params.roi);
                if segmenter.roi_box() != roi {
                    segmenter.set_roi(roi);
                }
                let seg = segmenter.segment(depth, k, seg_mask)?;
                (seg.bbox, Some(&*seg_mask))
            }
        };
        tm.segment = t0.elapsed();
        // 2-3. Crop, normalise, extract.
        let (t_pre, t_ext) = self.prepare_query(rgb, depth, bbox, mask, opts.variant)?;
        tm.preprocess = t_pre;
        tm.extract = t_ext;
        // 4. Match.
        let t0 = Instant::now();
        let top = self.search_part(obj_id, opts, TOP_K)?;
        // Lazily: an eager `ok_or` built this error's String on every estimate.
        let mut best = top
            .best()
            .ok_or_else(|| MatchError::Dims("empty bank".into()))?;
        if let Some(t) = opts.forced_template {
            best = self.score_template(obj_id, t, opts)?;
        }
        tm.matching = t0.elapsed();
        // 5. Pose.
        let t0 = Instant::now();
        let (mut pose, measured, used_depth) =
            self.template_pose(obj_id, best.template, bbox, k, mask.is_some(), opts);
        tm.pose = t0.elapsed();
        // 6. Refine.
        let t0 = Instant::now();
        let mut icp = None;
        if let Refine::Icp(p) = opts.refine {
            let part = self.part(obj_id)?;
            let mesh = part.mesh.as_ref().ok_or(EstimateError::NoMesh(obj_id))?;
            if measured.is_none() {
                return Err(EstimateError::NoValidDepth {
                    valid: self.depth_scratch.len(),
                    min: opts.min_depth_px,
                });
            }
            let (refined, outcome) = guarded_icp(mesh, &pose, depth, mask, k, &bbox, &p);
            pose = refined;
            icp = Some(outcome);
        }
        tm.refine = t0.elapsed();
        tm.total = t_start.elapsed();
        Ok(MatchedPose {
            obj_id,
            pose,
            score: best.score,
            template: best.template,
            top: top
                .as_slice()
                .iter()
                .map(|m| (m.template, m.score))
                .collect(),
            bbox,
            used_depth,
            icp,
            timings: tm,
        })
    }

    fn part(&self, obj_id: u32) -> Result<&Part, EstimateError> {
        part_of(&self.parts, obj_id)
    }

    /// What the segmentation and the proposals measure the foreground against.
    pub(crate) fn background(&self) -> &Background {
        &self.background
    }

    /// Measures the foreground against `background` from the next frame on (a taught
    /// reference of another work area, or per image in an evaluation).
    pub fn set_background(&mut self, background: Background) {
        self.background = background;
        self.segmenter = None;
        self.detect.drop_proposer();
    }

    /// The point-pair model of a loaded part, when it was loaded with its mesh.
    pub fn ppf_model(&self, obj_id: u32) -> Option<&dcspose_vision::ppf::PpfModel> {
        self.parts.get(&obj_id).and_then(|p| p.ppf.as_ref())
    }

    /// The near symmetries of a loaded part (empty without its mesh): the turns that map
    /// most, not all, of its surface onto itself, best first.
    pub fn near_symmetries(&self, obj_id: u32) -> &[dcspose_vision::ppf::NearSymmetry] {
        self.parts.get(&obj_id).map_or(&[], |p| p.near.as_slice())
    }

    /// How the near symmetries of the parts added from now on are found.
    pub fn set_near_symmetry_params(&mut self, params: dcspose_vision::ppf::NearSymmetryParams) {
        self.near_params = params;
    }

    /// The point-pair settings the models of banks added from now on are built with.
    pub fn set_ppf_params(&mut self, params: dcspose_vision::ppf::PpfParams) {
        self.ppf_params = params;
    }

    /// The cell (mm) of the vertex clustering that gives the rendering mesh of the parts
    /// added from now on (0: the mesh as loaded). See [`render_mesh`].
    pub fn set_render_cell(&mut self, cell_mm: f32) {
        self.render_cell_mm = cell_mm;
    }

    /// The mesh a loaded part is rendered with (verification, ICP), when it was loaded
    /// with one: [`render_mesh`] of the loaded mesh.
    pub fn mesh(&self, obj_id: u32) -> Option<&Mesh> {
        self.parts.get(&obj_id).and_then(|p| p.mesh.as_ref())
    }

    /// The cell (mm) of the coarse mesh of the parts added from now on (0: the coarse stage
    /// renders the rendering mesh). See [`coarse_render_mesh`].
    pub fn set_coarse_cell(&mut self, cell_mm: f32) {
        self.coarse_cell_mm = cell_mm;
    }

    /// The mesh a loaded part's coarse verification renders ([`coarse_render_mesh`], else
    /// [`Self::mesh`]).
    pub fn coarse_mesh(&self, obj_id: u32) -> Option<&Mesh> {
        let p = self.parts.get(&obj_id)?;
        p.coarse_mesh.as_ref().or(p.mesh.as_ref())
    }

    /// Crops `bbox` (and `mask`) of the frame, normalises it by `variant` and extracts the
    /// query features (quantised, cell-major) into the estimator's query buffer; returns
    /// the preprocess and extract times. Every part's search then uses that query.
    pub(crate) fn prepare_query(
        &mut self,
        rgb: &RgbImage,
        depth: &DepthImage,
        bbox: BBox,
        mask: Option<&MaskImage>,
        variant: DepthVariant,
    ) -> Result<(Duration, Duration), EstimateError> {
        let t_pre = self.prepare_crop(rgb, depth, bbox, mask, variant)?;
        let t0 = Instant::now();
        self.extractor
            .extract(&self.rgb_in, &self.depth_in, &mut self.features)?;
        let sh = self.extractor.shape();
        to_query(sh, &self.features, &mut self.cell_major, &mut self.query)?;
        Ok((t_pre, t0.elapsed()))
    }

    /// The first half of [`Engine::prepare_query`]: the crop (kept for the measured
    /// depth) and the network's input planes ([`Engine::crop_inputs`]); returns its time.
    pub(crate) fn prepare_crop(
        &mut self,
        rgb: &RgbImage,
        depth: &DepthImage,
        bbox: BBox,
        mask: Option<&MaskImage>,
        variant: DepthVariant,
    ) -> Result<Duration, EstimateError> {
        let t0 = Instant::now();
        let mode = match variant {
            DepthVariant::Basic => DepthMode::Basic,
            DepthVariant::Masked => {
                if mask.is_none() {
                    return Err(EstimateError::MaskRequired);
                }
                DepthMode::Masked
            }
        };
        preprocess_into(
            rgb,
            depth,
            mask,
            bbox,
            mode,
            &mut self.crops,
            &mut self.crop_mm,
        )?;
        to_input_planes(&self.crops, &mut self.rgb_in, &mut self.depth_in)?;
        Ok(t0.elapsed())
    }

    /// The network inputs (RGB planes, depth planes) of the last [`Engine::prepare_crop`].
    pub(crate) fn crop_inputs(&self) -> (&[f32], &[f32]) {
        (&self.rgb_in, &self.depth_in)
    }

    /// The second half of [`Engine::prepare_query`] for `n` crops at once (`rgb` and
    /// `depth`: their [`Engine::crop_inputs`] back to back), in one batched run of the
    /// extractor: writes the `n` quantised queries back to back into `queries` (`features`
    /// is scratch). Returns the extraction time.
    pub(crate) fn extract_queries(
        &mut self,
        n: usize,
        rgb: &[f32],
        depth: &[f32],
        features: &mut Vec<f32>,
        queries: &mut Vec<i8>,
    ) -> Result<Duration, EstimateError> {
        let t0 = Instant::now();
        let ol = self.extractor.output_len();
        features.resize(n * ol, 0.0);
        self.extractor.extract_batch(n, rgb, depth, features)?;
        let sh = self.extractor.shape();
        let ql = sh.grid * sh.grid * sh.channels;
        queries.resize(n * ql, 0);
        for (f, q) in features.chunks_exact(ol).zip(queries.chunks_exact_mut(ql)) {
            to_query(sh, f, &mut self.cell_major, q)?;
        }
        Ok(t0.elapsed())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcspose_vision::viewpoints::TemplateGrid;

    #[test]
    fn grid_view_counts_match_the_viewpoint_grid() {
        for l in 0..=3 {
            assert_eq!(
                grid_views(l),
                TemplateGrid::new(l, 1).unwrap().num_views(),
                "level {l}"
            );
        }
        assert!(plan_for(0, 36).is_none());
        let p = plan_for(1, 4).unwrap();
        // Level 0 has 32 views, every roll is coarse with 4 steps.
        assert_eq!(p.coarse().len(), 32 * 4);
    }

    /// The rule of `auto`, in the one place it is decided: screened above `n`
    /// templates, exact at or below; never coarse-to-fine; other searches unchanged.
    #[test]
    fn auto_screens_banks_larger_than_n_and_searches_the_rest_exactly() {
        let auto = Search::Auto { n: 512 };
        let screened = Search::Screen { n: 512 };
        for (templates, want) in [
            (21_672, screened),
            (568, screened),
            (513, screened),
            (512, Search::Exact),
            (384, Search::Exact),
            (0, Search::Exact),
        ] {
            assert_eq!(auto.for_bank(templates), want, "{templates} templates");
        }
        assert_eq!(
            Search::Auto { n: 300 }.for_bank(301),
            Search::Screen { n: 300 }
        );
        let c2f = Search::CoarseToFine { k_coarse: 8 };
        for s in [Search::Exact, c2f, Search::Screen { n: 7 }] {
            assert_eq!(s.for_bank(21_672), s);
            assert_eq!(s.for_bank(3), s);
        }
    }

    /// The coarse mesh: a fine part renders the coarse stage with a small share of its
    /// faces and scores as its rendering mesh does at the coarse step; a small part's cell
    /// is bounded by its diameter; a coarse part and cell 0 have none.
    #[test]
    fn a_fine_part_renders_the_coarse_stage_with_few_faces_and_the_same_score() {
        use dcspose_vision::geometry::{Intrinsics, Pose};
        use dcspose_vision::image::BBox;
        use dcspose_vision::mesh::primitives::{cuboid, uv_sphere};
        use dcspose_vision::render::render_depth;
        use dcspose_vision::verify::{Verifier, VerifyParams};
        use glam::{DMat3, DVec3};
        // 100 mm across, rings 0.5 mm apart: about 180,000 faces; 2 mm cells.
        let fine = uv_sphere(50.0, 300, 300);
        let coarse = coarse_render_mesh(&fine, COARSE_CELL_MM, 100.0).expect("a coarse mesh");
        assert!(
            coarse.faces.len() * 5 < fine.faces.len(),
            "{} of {} faces",
            coarse.faces.len(),
            fine.faces.len()
        );
        assert_eq!(coarse_render_mesh(&fine, 0.0, 100.0), None);
        let boxed = cuboid(glam::Vec3::new(80.0, 50.0, 35.0));
        assert_eq!(coarse_render_mesh(&boxed, COARSE_CELL_MM, 102.0), None);
        // 20 mm across: cells of 0.4 mm, not 2 mm (a small part keeps its detail).
        let small = uv_sphere(10.0, 100, 100);
        let kept =
            coarse_render_mesh(&small, 2.0, 20.0).map_or(small.faces.len(), |m| m.faces.len());
        assert!(
            kept > 4 * cluster_vertices(&small, 2.0).faces.len(),
            "{kept}"
        );
        // The measurement is the fine mesh's own depth; the true pose and one 6 mm off
        // (under the 8 mm tolerance: a partial score) score alike with either mesh.
        let k = Intrinsics::primesense_vga();
        let truth = Pose::new(DMat3::IDENTITY, DVec3::new(20.0, -10.0, 700.0));
        let depth = render_depth(&fine, &truth, &k);
        let bbox = BBox {
            x: 250,
            y: 170,
            w: 120,
            h: 120,
        };
        let mut v = Verifier::new(VerifyParams {
            step: 4,
            ..VerifyParams::default()
        });
        for off in [0.0, 6.0, 12.0] {
            let pose = Pose::new(DMat3::IDENTITY, truth.t + DVec3::new(off, 0.0, off));
            let a = v.verify(&fine, &pose, &depth, &k, &bbox, None);
            let b = v.verify(&coarse, &pose, &depth, &k, &bbox, None);
            assert!(a.rendered > 100, "{a:?}");
            assert!(
                (a.score - b.score).abs() < 0.03,
                "offset {off} mm: {} against {}",
                a.score,
                b.score
            );
        }
    }

    /// At 1 mm a finely modelled part renders with far fewer faces, a small part keeps its
    /// detail (the cell is at most 1/100 of its diameter), a coarse one and cell 0 (the
    /// default) are unchanged.
    #[test]
    fn a_fine_mesh_renders_coarser_and_a_coarse_or_small_one_as_loaded() {
        use dcspose_vision::mesh::primitives::{cuboid, uv_sphere};
        // 100 mm across (1 mm cells), rings 0.5 mm apart: about 180,000 faces.
        let fine = uv_sphere(50.0, 300, 300);
        let coarse = render_mesh(fine.clone(), 1.0, 100.0);
        assert!(
            coarse.faces.len() * 2 < fine.faces.len(),
            "{}",
            coarse.faces.len()
        );
        assert_eq!(render_mesh(fine.clone(), RENDER_CELL_MM, 100.0), fine);
        let boxed = cuboid(glam::Vec3::new(80.0, 50.0, 35.0));
        assert_eq!(render_mesh(boxed.clone(), 1.0, 102.0), boxed);
        // A 10 mm sphere: cells of 0.1 mm, finer than its 0.16 mm rings, so it keeps
        // most of its faces.
        let small = uv_sphere(5.0, 100, 100);
        let kept = render_mesh(small.clone(), 1.0, 10.0);
        assert!(
            kept.faces.len() * 2 > small.faces.len(),
            "{}",
            kept.faces.len()
        );
    }
}
