//! Owns the adapter from the crop-match-pose engine (`dcspose_engine::pipeline`) to the
//! daemon's [`Estimator`] seam: builds the extractor and loads one bank per configured
//! part (start-up and `SIGHUP`), maps a trigger's part name and box (or the part's
//! configured region of interest) to the engine's call, picks each part's bank search,
//! and maps the engine's errors to a result's failure reason (logged with their detail).

use std::path::PathBuf;

use anyhow::Context;
use dcspose_bop::mesh_file::load_mesh;
use dcspose_config::{Config, SearchMethod, SegmentationMethod};
use dcspose_engine::extractor::{Extractor, ExtractorConfig, ModelContract};
use dcspose_engine::pipeline::{
    plan_for, EstimateError, EstimateOptions, Estimator as Engine, Refine, Search,
};
use dcspose_hal::RgbdFrame;
use dcspose_vision::image::BBox;
use dcspose_vision::mesh::Units;
use dcspose_vision::preprocess::check_box_inside;
use dcspose_vision::segment::{Background, SegmentParams};

use crate::pipeline::Estimator;
use crate::result::{part_name, Estimate, Failure, PartName, Pose, TriggerRequest};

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
            spinning: true,
            contract: ModelContract::default(),
        })
        .with_context(|| format!("loading the model {}", config.model.path.display()))?;
        let seg = &config.pipeline.segmentation;
        let params = SegmentParams {
            roi: None,
            min_height_mm: seg.table_margin_mm as f32,
            max_depth_mm: seg.max_depth_mm as f32,
            min_area_px: seg.min_area_px as usize,
            ..SegmentParams::default()
        };
        let mut engine = Engine::new(extractor, params, Background::FittedPlane);
        let mut parts = Vec::new();
        for p in &config.parts {
            let mesh = match (&p.mesh, config.pipeline.refine) {
                (Some(m), true) => Some(
                    load_mesh(m, Units::Millimetre)
                        .with_context(|| format!("part {}: loading its mesh", p.name))?,
                ),
                (None, true) => {
                    anyhow::bail!("part {}: [pipeline] refine needs the part's mesh", p.name)
                }
                _ => None,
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
            let name = part_name(&p.name)
                .with_context(|| format!("part name {:?} is longer than 32 bytes", p.name))?;
            let search = search_for(config, &p.name, engine.grid(id))?;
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
        let opts = EstimateOptions {
            refine: if config.pipeline.refine {
                Refine::Icp(Default::default())
            } else {
                Refine::None
            },
            ..EstimateOptions::default()
        };
        let describe = format!(
            "model {} ({} parts: {})",
            config.model.path.display(),
            parts.len(),
            parts
                .iter()
                .map(|p| format!("{}=obj {} ({})", p.name, p.obj_id, search_name(p.search)))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let names = parts.iter().map(|p| p.name.clone()).collect();
        Ok(Self {
            engine,
            parts,
            names,
            opts,
            roi_is_box: config.pipeline.segmentation.method == SegmentationMethod::Roi,
            describe,
        })
    }

    fn failure(e: &EstimateError) -> Failure {
        match e {
            EstimateError::UnknownPart { .. } => Failure::UnknownPart,
            EstimateError::NoPart(_) | EstimateError::NoValidDepth { .. } => Failure::NotFound,
            EstimateError::BadFrame(_) => Failure::Camera,
            EstimateError::Preprocess(_) => Failure::BadBox,
            _ => Failure::Estimator,
        }
    }
}

/// The bank search of part `name` (`[pipeline] search`, `k-coarse`) for a bank on grid
/// `grid` (`(level, in-plane steps)`, `None` when the bank is not a grid).
pub(crate) fn search_for(
    config: &Config,
    name: &str,
    grid: Option<(u32, u32)>,
) -> anyhow::Result<Search> {
    let c2f = Search::CoarseToFine {
        k_coarse: config.pipeline.k_coarse as usize,
    };
    let has_plan = grid.and_then(|(l, s)| plan_for(l, s)).is_some();
    // Auto is the exact search on every bank: coarse-to-fine lost 4 points of VSD recall
    // from level 0 to level 1 and 6.3 points on an independent full-bank set (issue 13);
    // `auto` may choose it again once it keeps recall within 1 point (docs/results.md).
    Ok(match config.pipeline.search {
        SearchMethod::Exact => Search::Exact,
        SearchMethod::Auto => Search::Exact,
        SearchMethod::CoarseToFine if has_plan => c2f,
        SearchMethod::CoarseToFine => {
            let (level, steps) = grid.unwrap_or((0, 0));
            anyhow::bail!(
                "part {name}: [pipeline] search = \"coarse-to-fine\" needs a bank on a grid of \
                 level >= 1 (this bank: level {level}, {steps} in-plane steps); use \"auto\" or \"exact\""
            )
        }
    })
}

fn search_name(s: Search) -> String {
    match s {
        Search::Exact => "exact search".into(),
        Search::CoarseToFine { k_coarse } => format!("coarse-to-fine, k {k_coarse}"),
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
            tracing::warn!("part {}: {e}", part.name);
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

    fn estimate(&mut self, frame: &RgbdFrame, req: &TriggerRequest) -> Result<Estimate, Failure> {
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
                tracing::warn!("estimate for part {}: {e:#}", part.name);
                Self::failure(&e)
            })?;
        let r = est.pose.r_row_major().map(|v| v as f32);
        let t = est.pose.t_array().map(|v| v as f32);
        Ok(Estimate {
            part: part.name.clone(),
            pose: Pose { r, t },
            score: est.score,
            instances: Default::default(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(search: SearchMethod) -> Config {
        let mut c = Config::default();
        c.pipeline.search = search;
        c.pipeline.k_coarse = 5;
        c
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

    #[test]
    fn search_follows_the_config_and_the_banks_grid() {
        let c2f = Search::CoarseToFine { k_coarse: 5 };
        let auto = config(SearchMethod::Auto);
        assert_eq!(
            search_for(&auto, "a", Some((2, 36))).unwrap(),
            Search::Exact
        );
        assert_eq!(search_for(&auto, "a", Some((1, 4))).unwrap(), Search::Exact);
        assert_eq!(search_for(&auto, "a", Some((0, 6))).unwrap(), Search::Exact);
        assert_eq!(search_for(&auto, "a", None).unwrap(), Search::Exact);
        let exact = config(SearchMethod::Exact);
        assert_eq!(
            search_for(&exact, "a", Some((2, 36))).unwrap(),
            Search::Exact
        );
        let forced = config(SearchMethod::CoarseToFine);
        assert_eq!(search_for(&forced, "a", Some((2, 36))).unwrap(), c2f);
        let err = search_for(&forced, "flange", Some((0, 6)))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("part flange") && err.contains("level 0, 6 in-plane"),
            "{err}"
        );
    }
}
