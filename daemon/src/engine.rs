//! Owns the adapter from the crop-match-pose engine (`dcspose_engine::estimate`) to the
//! daemon's [`Estimator`] seam: builds the extractor and loads one bank per configured
//! part (start-up and `SIGHUP`), maps a trigger's part name and box (or the part's
//! configured region of interest) to the engine's call, and maps the engine's errors to a result's failure reason (logged with their detail).
//! With `[pipeline] locate = "detect"` a trigger runs the engine's detection instead
//! ([`dcspose_engine::detect`]): every instance of the requested part (or of every part)
//! in the region, verified and ranked, the best first; nothing proposed fails `empty`.
//! The ranking's frame per trigger ([`crate::rank`]: camera, or the robot base through
//! the `[robot]` cell and the trigger's flange) is chosen here. What the `[pipeline]` keys
//! mean for the engine (each part's bank search, `auto` included, the segmentation, the
//! detection's settings) is the engine's policy ([`dcspose_engine::policy`]), which
//! `dcspose estimate --config` runs too.

use std::path::PathBuf;

use anyhow::Context;
use dcspose_bop::mesh_file::load_mesh;
use dcspose_config::{
    BackgroundMethod, Config, LocateMethod, SegmentationConfig, SegmentationMethod,
};
use dcspose_engine::detect::{DetectOptions, Detection};
use dcspose_engine::estimate::{Engine, EstimateError, EstimateOptions, Refine, Search};
use dcspose_engine::extractor::{Extractor, ExtractorConfig, ModelContract};
use dcspose_engine::policy;
use dcspose_hal::RgbdFrame;
use dcspose_vision::image::BBox;
use dcspose_vision::mesh::Units;
use dcspose_vision::preprocess::check_box_inside;
use dcspose_vision::rank::Strategy;
use dcspose_vision::segment::{Background, SegmentError};

use crate::rank::{FallbackLog, Ranking};
use crate::result::{
    part_name, Failure, Instance, Instances, PartName, PartPose, Pose, TriggerRequest,
};
use crate::worker::Estimator;

/// One configured part: its name, object id, region of interest and bank search.
#[derive(Debug, Clone)]
struct PartEntry {
    name: PartName,
    obj_id: u32,
    /// `[[parts]] roi`: where the segmentation looks (or, with `segmentation.method =
    /// "roi"`, the part's box itself).
    roi: Option<BBox>,
    search: Search,
}

/// The engine behind the daemon's estimator seam.
pub struct EngineEstimator {
    engine: Engine,
    parts: Vec<PartEntry>,
    names: Vec<PartName>,
    opts: EstimateOptions,
    /// `segmentation.method = "roi"`: the part's roi is its box (no segmentation).
    roi_is_box: bool,
    /// `locate = "detect"`: the detection's settings (`None`: segment mode).
    detect: Option<DetectOptions>,
    /// Detect mode: the object ids of every part (a trigger without a part looks for all).
    ids: Vec<u32>,
    /// `[pipeline] accept-score`: detect mode's, and segment mode's for parts with a mesh.
    accept_score: f32,
    /// The verification's settings (the detection's): segment mode's parts with a mesh.
    verify: dcspose_vision::verify::VerifyParams,
    /// Detect mode: the order of the instances and its frame (`rank`, `rank-direction`,
    /// `rank-frame`).
    ranking: Ranking,
    /// Detect mode: the eye-in-hand base-frame ranking's fallback, logged.
    fallbacks: FallbackLog,
    describe: String,
}

impl std::fmt::Debug for EngineEstimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EngineEstimator")
            .field("describe", &self.describe)
            .finish_non_exhaustive()
    }
}

/// The ONNX Runtime library: `[model] onnxruntime` (with `ORT_DYLIB_PATH` as override,
/// applied by the extractor).
fn library(config: &Config) -> anyhow::Result<PathBuf> {
    config.model.onnxruntime_path().context(
        "[model] onnxruntime is not set and ORT_DYLIB_PATH is empty: \
         name the libonnxruntime.so of the onnxruntime wheel",
    )
}

impl EngineEstimator {
    /// Loads the model and every part's bank (and mesh, when refinement is on).
    pub fn load(config: &Config) -> anyhow::Result<Self> {
        anyhow::ensure!(
            !config.parts.is_empty(),
            "no [[parts]] configured: the daemon needs at least one part with a bank"
        );
        let extractor = Extractor::load(&ExtractorConfig {
            library: library(config)?,
            model: config.model.path.clone(),
            intra_threads: config.model.threads as usize,
            spinning: config.model.spin,
            contract: ModelContract::default(),
        })
        .with_context(|| format!("loading the model {}", config.model.path.display()))?;
        let seg = &config.pipeline.segmentation;
        let params = policy::segment_params(&config.pipeline);
        let mut engine = Engine::new(extractor, params.clone(), background(seg)?);
        engine.set_ppf_params(policy::ppf_params(&config.pipeline));
        let mut parts = Vec::new();
        let locate =
            (config.pipeline.locate).resolve(config.parts.iter().map(|p| p.mesh.is_some()));
        let detecting = locate == LocateMethod::Detect;
        let unverified: Vec<&str> = config
            .parts
            .iter()
            .filter(|p| p.mesh.is_none())
            .map(|p| p.name.as_str())
            .collect();
        if !detecting && !unverified.is_empty() {
            tracing::warn!(
                "segment mode: parts without a mesh ({}) are judged by their raw match score \
                 (min-score), not verified; give each its mesh for verified results",
                unverified.join(", ")
            );
        }
        let mut uncalibrated = Vec::new();
        for p in &config.parts {
            // A configured mesh is always loaded: detect mode needs it, and segment mode
            // verifies (and refines) the pose of every part that has one.
            let mesh = match (&p.mesh, config.pipeline.refine || detecting) {
                (Some(m), _) => Some(
                    load_mesh(m, Units::Millimetre)
                        .with_context(|| format!("part {}: loading its mesh", p.name))?,
                ),
                (None, true) if detecting => anyhow::bail!(
                    "part {}: [pipeline] locate = \"detect\" needs the part's mesh",
                    p.name
                ),
                (None, true) => {
                    anyhow::bail!("part {}: [pipeline] refine needs the part's mesh", p.name)
                }
                (None, false) => None,
            };
            let id = engine
                .add_bank(&p.bank, mesh)
                .with_context(|| format!("part {}: loading its bank", p.name))?;
            anyhow::ensure!(
                id == p.obj_id,
                "part {}: the bank {} is for object {id}, the config says obj-id {}",
                p.name,
                p.bank.display(),
                p.obj_id
            );
            let calibration = dcspose_engine::calibration::path_beside(&p.bank);
            if calibration.exists() {
                engine.load_calibration(id, &calibration).with_context(|| {
                    format!("part {}: loading its acceptance calibration", p.name)
                })?;
            } else {
                uncalibrated.push(p.name.as_str());
            }
            let name = part_name(&p.name)
                .with_context(|| format!("part name {:?} is longer than 32 bytes", p.name))?;
            let templates = engine.bank(id).map_or(0, |b| b.len());
            let search = search_for(config, &p.name, engine.grid(id), templates)?;
            let roi = p.roi.map(|[x, y, w, h]| BBox {
                x: x as i32,
                y: y as i32,
                w: w as i32,
                h: h as i32,
            });
            parts.push(PartEntry {
                name,
                obj_id: id,
                roi,
                search,
            });
        }
        if !uncalibrated.is_empty() {
            tracing::warn!(
                "parts without an acceptance calibration ({}) report their raw verification \
                 score against accept-score {}; `dcspose calibrate accept` writes one beside \
                 each bank (docs/calibration.md)",
                uncalibrated.join(", "),
                config.pipeline.accept_score
            );
        }
        let opts = policy::estimate_options(&config.pipeline);
        // Detect mode searches every bank with the configured search (`auto` resolved
        // per bank by the engine).
        let detect = detecting.then(|| policy::detect_options(&config.pipeline));
        let ranking = if detecting {
            Ranking::from_config(config).map_err(anyhow::Error::msg)?
        } else {
            Ranking::Fixed(Strategy::Score)
        };
        let describe = format!(
            "model {}, {} ({} parts: {}); {}",
            config.model.path.display(),
            if detecting {
                format!("detect, {}", ranking.describe())
            } else {
                "segment".into()
            },
            parts.len(),
            parts
                .iter()
                .map(|p| {
                    let accept = engine.calibration(p.obj_id).map_or_else(
                        || "raw scores".to_string(),
                        |c| format!("calibrated threshold {:.3}", c.threshold),
                    );
                    format!(
                        "{}=obj {} ({}, {accept})",
                        p.name,
                        p.obj_id,
                        p.search.describe()
                    )
                })
                .collect::<Vec<_>>()
                .join(", "),
            crate::describe::in_force(config, &params, &opts, detect.as_ref())
        );
        let names = parts.iter().map(|p| p.name.clone()).collect();
        let ids = parts.iter().map(|p| p.obj_id).collect();
        Ok(Self {
            engine,
            parts,
            names,
            opts,
            roi_is_box: config.pipeline.segmentation.method == SegmentationMethod::Roi,
            detect,
            ids,
            accept_score: config.pipeline.accept_score.value() as f32,
            verify: policy::verify_params(&config.pipeline),
            ranking,
            fallbacks: FallbackLog::default(),
            describe,
        })
    }

    /// Detect mode: every instance of the requested part (or of all parts) in the
    /// request's box, else the part's roi (all parts: the union of their rois when every
    /// part has one), else the frame; the best first. No proposal fails `empty`; proposals
    /// without an instance of a configured part fail `not_found`.
    fn detect(
        &mut self,
        frame: &RgbdFrame,
        req: &TriggerRequest,
        opts: &DetectOptions,
    ) -> Result<PartPose, Failure> {
        let depth = &frame.depth;
        let (ids, roi) = match &req.part {
            Some(name) => {
                let part = self
                    .parts
                    .iter()
                    .find(|p| &p.name == name)
                    .ok_or(Failure::UnknownPart)?;
                (std::slice::from_ref(&part.obj_id), part.roi)
            }
            None => (self.ids.as_slice(), union_roi(&self.parts)),
        };
        let roi = match req.roi {
            Some([x, y, w, h]) => Some(BBox { x, y, w, h }),
            None => roi,
        };
        if let Some(b) = roi {
            check_box_inside(b, depth.width, depth.height).map_err(|e| {
                warn_trigger(format_args!("detect: region {b:?}: {e}"));
                Failure::BadBox
            })?;
        }
        for p in self.parts.iter().filter(|p| ids.contains(&p.obj_id)) {
            if let Some(bank) = self.engine.bank(p.obj_id) {
                bank.check_unchanged().map_err(|e| {
                    tracing::error!("part {}: {e}", p.name);
                    Failure::Estimator
                })?;
            }
        }
        let det = self
            .engine
            .detect(&frame.rgb, depth, &frame.intrinsics, roi, ids, opts)
            .map_err(|e| {
                warn_trigger(format_args!("detect: {e:#}"));
                Self::failure(&e)
            })?;
        instances_of(&det, &self.parts, opts.max_instances, self.accept_score)
    }

    fn failure(e: &EstimateError) -> Failure {
        match e {
            EstimateError::UnknownPart { .. } => Failure::UnknownPart,
            // A taught background of another camera mode is the setup's fault, not the scene's.
            EstimateError::NoPart(SegmentError::ReferenceSize { .. }) => Failure::Estimator,
            EstimateError::NoPart(_) | EstimateError::NoValidDepth { .. } => Failure::NotFound,
            EstimateError::BadFrame(_) => Failure::Camera,
            EstimateError::Preprocess(_) => Failure::BadBox,
            _ => Failure::Estimator,
        }
    }
}

/// What the foreground is measured against: the plane fitted to each frame, or the taught
/// depth image of the empty work area (`[pipeline.segmentation] background`, `reference`).
fn background(seg: &SegmentationConfig) -> anyhow::Result<Background> {
    match (seg.background, &seg.reference) {
        (BackgroundMethod::Plane, _) => Ok(Background::FittedPlane),
        (BackgroundMethod::Reference, None) => anyhow::bail!(
            "[pipeline.segmentation] background = \"reference\" needs `reference` (a depth PNG)"
        ),
        (BackgroundMethod::Reference, Some(path)) => {
            let depth = read_reference(path, seg.reference_depth_scale)
                .map_err(|e| anyhow::anyhow!("[pipeline.segmentation] reference: {e}"))?;
            Ok(Background::Reference(depth))
        }
    }
}

/// Reads the taught empty work area `path` (a 16-bit depth PNG, `scale` mm a count): an
/// error names the file and what is wrong, a reference with depth at fewer than half its
/// pixels included (a wrong file or a wrong scale).
pub(crate) fn read_reference(
    path: &std::path::Path,
    scale: f64,
) -> Result<dcspose_vision::image::DepthImage, String> {
    let depth = dcspose_bop::images::read_depth(path, scale)
        .map_err(|e| format!("reading the depth image {}: {e:#}", path.display()))?;
    let valid = depth.data.iter().filter(|&&d| d > 0.0).count();
    if valid * 2 < depth.data.len() {
        return Err(format!(
            "{}: only {valid} of {} pixels have depth; teach the empty work area again \
             (or check reference-depth-scale)",
            path.display(),
            depth.data.len()
        ));
    }
    Ok(depth)
}

/// The union of every part's roi; `None` (the whole frame) if a part has none.
fn union_roi(parts: &[PartEntry]) -> Option<BBox> {
    parts.iter().try_fold(None::<BBox>, |acc, p| {
        let b = p.roi?;
        Some(Some(match acc {
            None => b,
            Some(a) => {
                let (x0, y0) = (a.x.min(b.x), a.y.min(b.y));
                let x1 = (a.x as i64 + a.w as i64).max(b.x as i64 + b.w as i64);
                let y1 = (a.y as i64 + a.h as i64).max(b.y as i64 + b.h as i64);
                BBox {
                    x: x0,
                    y: y0,
                    w: (x1 - x0 as i64).min(i32::MAX as i64) as i32,
                    h: (y1 - y0 as i64).min(i32::MAX as i64) as i32,
                }
            }
        }))
    })?
}

/// The result of a detection: the first `max` instances (the best first) and the best as
/// the top-level pose, judged against `accept`; no proposal is `empty`, no instance
/// `not_found`.
fn instances_of(
    det: &Detection,
    parts: &[PartEntry],
    max: usize,
    accept: f32,
) -> Result<PartPose, Failure> {
    if det.proposals == 0 {
        return Err(Failure::Empty);
    }
    let mut out = Instances::new();
    let max = max.min(out.capacity());
    for i in &det.instances {
        if out.len() == max {
            break;
        }
        let Some(p) = parts.iter().find(|p| p.obj_id == i.obj_id) else {
            continue;
        };
        let (visible, pickable) = crate::rank::pick(&i.verification, i.score >= accept);
        // Never full here (checked above). The robot frames are the controller's.
        let _ = out.push(Instance {
            part: p.name.clone(),
            pose: pose_of(&i.pose),
            score: i.score,
            match_score: i.match_score,
            bbox: [i.bbox.x, i.bbox.y, i.bbox.w, i.bbox.h],
            visible,
            pickable,
            robot: None,
        });
    }
    let best = out.first().ok_or(Failure::NotFound)?;
    Ok(PartPose {
        part: best.part.clone(),
        pose: best.pose,
        score: best.score,
        instances: out,
        threshold: Some(accept),
    })
}

fn pose_of(p: &dcspose_vision::geometry::Pose) -> Pose {
    Pose {
        r: p.r_row_major().map(|v| v as f32),
        t: p.t_array().map(|v| v as f32),
    }
}

/// The bank search of part `name` (`[pipeline] search`, `k-coarse`, `screen-n`, by the
/// engine's policy) for a bank of `templates` templates on grid `grid` (`(level, in-plane
/// steps)`, `None` when the bank is not a grid).
pub(crate) fn search_for(
    config: &Config,
    name: &str,
    grid: Option<(u32, u32)>,
    templates: usize,
) -> anyhow::Result<Search> {
    policy::part_search(&config.pipeline, grid, templates)
        .map_err(|e| anyhow::anyhow!("part {name}: {e}"))
}

/// At most one trigger-driven WARN (a bad box, a failed estimate) per this interval.
const TRIGGER_WARN_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

thread_local! {
    /// The estimator thread's limit of trigger-driven WARNs (one client sending bad
    /// boxes at full speed wrote 425 KB/s of log).
    static TRIGGER_WARN: std::cell::RefCell<crate::controller::WarnLimit> =
        const { std::cell::RefCell::new(crate::controller::WarnLimit::new(TRIGGER_WARN_EVERY)) };
}

/// WARNs `msg` unless one went out less than [`TRIGGER_WARN_EVERY`] ago; the one that
/// goes out carries the count of those it stands for. Allocates nothing when silent.
fn warn_trigger(msg: std::fmt::Arguments<'_>) {
    let due = TRIGGER_WARN.with(|w| w.borrow_mut().on_reject(std::time::Instant::now()));
    if let Some(n) = due {
        tracing::warn!(count = n, "{msg}");
    }
}

/// The box to estimate in: the request's, else (method "roi") the part's region, else
/// none (segmentation). A box that is empty or not wholly inside the frame fails the
/// trigger `bad_box` (checked in `i64`: no box overflows into an `ok` pose).
fn given_box(
    req: &TriggerRequest,
    part: &PartEntry,
    roi_is_box: bool,
    depth: &dcspose_vision::image::DepthImage,
) -> Result<Option<BBox>, Failure> {
    let given = match (req.roi, part.roi) {
        (Some([x, y, w, h]), _) => Some(BBox { x, y, w, h }),
        (None, Some(roi)) if roi_is_box => Some(roi),
        _ => None,
    };
    if let Some(b) = given {
        check_box_inside(b, depth.width, depth.height).map_err(|e| {
            warn_trigger(format_args!("part {}: {e}", part.name));
            Failure::BadBox
        })?;
    }
    Ok(given)
}

impl Estimator<RgbdFrame> for EngineEstimator {
    fn parts(&self) -> &[PartName] {
        &self.names
    }

    fn describe(&self) -> String {
        self.describe.clone()
    }

    fn estimate(&mut self, frame: &RgbdFrame, req: &TriggerRequest) -> Result<PartPose, Failure> {
        if let Some(mut opts) = self.detect.take() {
            let (strategy, fallback) = self.ranking.strategy(req.flange.as_ref());
            if let Some(f) = fallback {
                self.fallbacks.note(f);
            }
            opts.strategy = strategy;
            let r = self.detect(frame, req, &opts);
            self.detect = Some(opts);
            return r;
        }
        let part = match &req.part {
            Some(name) => self.parts.iter().find(|p| &p.name == name),
            None => self.parts.first(),
        }
        .ok_or(Failure::UnknownPart)?;
        let bbox = given_box(req, part, self.roi_is_box, &frame.depth)?;
        // A bank file changed on disk since it was read is not used (the loaded copy no
        // longer matches what the config names; SIGHUP reloads it).
        if let Some(bank) = self.engine.bank(part.obj_id) {
            bank.check_unchanged().map_err(|e| {
                tracing::error!("part {}: {e}", part.name);
                Failure::Estimator
            })?;
        }
        // A given box is the part's box (no mask: the basic depth variant); without one
        // the engine segments the part's region (or the frame) and uses the segment's mask.
        let opts = EstimateOptions {
            search: part.search,
            roi: part.roi,
            variant: if bbox.is_some() {
                dcspose_engine::bank::DepthVariant::Basic
            } else {
                self.opts.variant
            },
            ..self.opts
        };
        // A part with a mesh is verified: its pose refined by ICP first (what is judged is
        // the pose the robot gets), then scored by the detection's verification and judged
        // against `accept-score`; one without is judged by its match score (`min-score`).
        let verified = self.engine.mesh(part.obj_id).is_some();
        let opts = EstimateOptions {
            refine: match opts.refine {
                Refine::None if verified => Refine::Icp(Default::default()),
                r => r,
            },
            ..opts
        };
        let est = self
            .engine
            .estimate(
                &frame.rgb,
                &frame.depth,
                &frame.intrinsics,
                part.obj_id,
                bbox,
                None,
                &opts,
            )
            .map_err(|e| {
                warn_trigger(format_args!("estimate for part {}: {e:#}", part.name));
                Self::failure(&e)
            })?;
        let (score, threshold) = if verified {
            let v = self
                .engine
                .verify_pose(
                    &frame.depth,
                    &frame.intrinsics,
                    part.obj_id,
                    &est.pose,
                    est.bbox,
                    self.verify,
                )
                .map_err(|e| {
                    warn_trigger(format_args!("verifying part {}: {e:#}", part.name));
                    Self::failure(&e)
                })?;
            // Raw: a calibration is measured on detect mode's joint scale, which segment
            // mode's single-pose verification is not (docs/calibration.md).
            (v.score, Some(self.accept_score))
        } else {
            (est.score, None)
        };
        Ok(PartPose {
            part: part.name.clone(),
            pose: pose_of(&est.pose),
            score,
            instances: Default::default(),
            threshold,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcspose_config::SearchMethod;
    use glam::DVec3;

    fn config(search: SearchMethod) -> Config {
        let mut c = Config::default();
        c.pipeline.search = search;
        c.pipeline.k_coarse = 5;
        c
    }

    /// Issue 19 (8): the `bad_box` WARN was not rate-limited (425 KB/s of log from one
    /// client). 200 bad boxes in a row log one WARN.
    #[test]
    fn bad_box_warnings_are_rate_limited() {
        use std::sync::{Arc, Mutex};
        #[derive(Clone, Default)]
        struct Lines(Arc<Mutex<Vec<u8>>>);
        impl std::io::Write for Lines {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let out = Lines::default();
        let sink = out.clone();
        let sub = tracing_subscriber::fmt()
            .with_writer(move || sink.clone())
            .with_ansi(false)
            .finish();
        let depth = dcspose_vision::image::DepthImage::new(64, 48);
        let part = PartEntry {
            name: part_name("p").unwrap(),
            obj_id: 1,
            roi: None,
            search: Search::Exact,
        };
        let req = TriggerRequest {
            roi: Some([60, 0, 50, 10]),
            ..Default::default()
        };
        tracing::subscriber::with_default(sub, || {
            for _ in 0..200 {
                assert_eq!(given_box(&req, &part, false, &depth), Err(Failure::BadBox));
            }
        });
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        assert_eq!(text.lines().count(), 1, "{text}");
        assert!(
            text.contains("part p") && text.contains("count=1"),
            "{text}"
        );
    }

    /// Issue 10, defect 3: `box [2147483647, 0, 1, 1]` gave an `ok` pose at t = 7e10 mm.
    #[test]
    fn boxes_not_inside_the_frame_fail_bad_box() {
        let depth = dcspose_vision::image::DepthImage::new(640, 480);
        let part = PartEntry {
            name: part_name("p").unwrap(),
            obj_id: 1,
            roi: Some(BBox {
                x: 630,
                y: 0,
                w: 20,
                h: 10,
            }),
            search: Search::Exact,
        };
        let req = |roi| TriggerRequest {
            roi,
            ..Default::default()
        };
        for b in [
            [i32::MAX, 0, 1, 1],
            [0, i32::MAX, 1, 1],
            [-1, 0, 10, 10],
            [0, -1, 10, 10],
            [10, 10, 0, 5],
            [10, 10, 5, 0],
            [600, 100, 50, 50],
            [100, 450, 50, 50],
            [1, 1, i32::MAX, i32::MAX],
        ] {
            assert_eq!(
                given_box(&req(Some(b)), &part, false, &depth),
                Err(Failure::BadBox),
                "{b:?}"
            );
        }
        let inside = given_box(&req(Some([600, 100, 39, 50])), &part, false, &depth).unwrap();
        assert_eq!(inside.map(|b| (b.x, b.w)), Some((600, 39)));
        // The part's roi used as its box is checked the same way.
        assert_eq!(
            given_box(&req(None), &part, true, &depth),
            Err(Failure::BadBox)
        );
        assert_eq!(given_box(&req(None), &part, false, &depth), Ok(None));
    }

    fn entry(name: &str, obj_id: u32, roi: Option<BBox>) -> PartEntry {
        PartEntry {
            name: part_name(name).unwrap(),
            obj_id,
            roi,
            search: Search::Exact,
        }
    }

    #[test]
    fn a_detection_maps_to_ranked_instances_empty_or_not_found() {
        let inst = |obj_id, z: f64, score| dcspose_engine::detect::Instance {
            obj_id,
            pose: dcspose_vision::geometry::Pose::new(
                glam::DMat3::IDENTITY,
                DVec3::new(0.0, 0.0, z),
            ),
            score,
            match_score: 0.5,
            template: 0,
            bbox: BBox {
                x: 1,
                y: 2,
                w: 3,
                h: 4,
            },
            verification: Default::default(),
            refined: false,
            flat: false,
        };
        let parts = [entry("a", 1, None), entry("b", 2, None)];
        let mut det = Detection {
            instances: heapless::Vec::new(),
            proposals: 0,
            timings: Default::default(),
        };
        assert_eq!(instances_of(&det, &parts, 8, 0.6), Err(Failure::Empty));
        det.proposals = 3;
        assert_eq!(instances_of(&det, &parts, 8, 0.6), Err(Failure::NotFound));
        for i in [
            inst(2, 700.0, 0.9),
            inst(9, 710.0, 0.8),
            inst(1, 650.0, 0.4),
            inst(2, 800.0, 0.3),
        ] {
            det.instances.push(i).unwrap();
        }
        // The engine's order is kept; a part that is not configured is skipped; at most `max`.
        let est = instances_of(&det, &parts, 2, 0.6).unwrap();
        let got: Vec<(&str, f32)> = est
            .instances
            .iter()
            .map(|i| (i.part.as_str(), i.pose.t[2]))
            .collect();
        assert_eq!(got, [("b", 700.0), ("a", 650.0)]);
        assert_eq!(
            (est.part.as_str(), est.score, est.pose.t[2]),
            ("b", 0.9, 700.0)
        );
        assert_eq!(est.instances[0].bbox, [1, 2, 3, 4]);
        assert_eq!(est.threshold, Some(0.6));
        assert_eq!(
            instances_of(&det, &parts, 8, 0.6).unwrap().instances.len(),
            3
        );
    }

    #[test]
    fn all_parts_search_the_union_of_their_rois_or_the_frame() {
        let b = |x, y, w, h| Some(BBox { x, y, w, h });
        let both = [
            entry("a", 1, b(10, 20, 30, 40)),
            entry("b", 2, b(100, 5, 10, 10)),
        ];
        assert_eq!(union_roi(&both), b(10, 5, 100, 55));
        let one = [entry("a", 1, b(10, 20, 30, 40)), entry("b", 2, None)];
        assert_eq!(union_roi(&one), None);
    }

    /// The rule itself is the engine's (`dcspose_engine::policy`, tested there); the
    /// daemon's refusal names the part.
    #[test]
    fn a_search_the_bank_cannot_run_names_the_part() {
        let forced = config(SearchMethod::CoarseToFine);
        assert_eq!(
            search_for(&forced, "a", Some((2, 36)), 21_672).unwrap(),
            Search::CoarseToFine { k_coarse: 5 }
        );
        let auto = config(SearchMethod::Auto);
        assert_eq!(
            search_for(&auto, "a", Some((2, 36)), 21_672).unwrap(),
            Search::Screen { n: 512 }
        );
        let err = search_for(&forced, "flange", Some((0, 6)), 72)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("part flange") && err.contains("level 0, 6 in-plane"),
            "{err}"
        );
    }
}
