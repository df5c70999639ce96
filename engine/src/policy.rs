//! Owns what the `[pipeline]` keys of the daemon's configuration (`dcspose-config`) mean
//! for the engine: the bank search of each part (`search`, `k-coarse`, `screen-n`; the
//! rule of `auto` is [`Search::for_bank`]), the segmentation of segment mode
//! (`[pipeline.segmentation]`), refinement (`refine`) and the detection of detect mode
//! (`top-k`, `max-instances`, `hypotheses`, the proposals' depth range and area). The
//! daemon (`daemon/src/engine.rs`) and `dcspose estimate --config` both build their
//! engine calls here, so the offline evaluation runs what the daemon runs.
//!
//! Not every key reaches the engine: `table-margin-mm` is the foreground height of the
//! segmentation only; the detection's proposals keep their own
//! ([`ProposalParams::default`], 3 mm, chosen on the development sets: docs/pose.md).
//! `min-score`, `accept-score`, `trigger-while-busy`, `queue-depth` and the ranking keys
//! are the daemon's.

use dcspose_config::{HypothesisSource, PipelineConfig, SearchMethod};
use dcspose_vision::proposals::ProposalParams;
use dcspose_vision::segment::SegmentParams;
use dcspose_vision::verify::VerifyParams;

use crate::detect::DetectOptions;
use crate::estimate::{plan_for, EstimateOptions, Refine, Search};
use crate::pool::{PoolOptions, Sources};

/// A `[pipeline]` search that a part's bank cannot run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PolicyError {
    /// Coarse-to-fine asked for a bank without a coarser grid level.
    #[error(
        "[pipeline] search = \"coarse-to-fine\" needs a bank on a grid of level >= 1 (this \
         bank: level {level}, {steps} in-plane steps); use \"auto\" or \"exact\""
    )]
    NoCoarseLevel {
        /// The bank's grid level (0 when it is no grid).
        level: u32,
        /// Its in-plane steps (0 when it is no grid).
        steps: u32,
    },
}

/// The search `[pipeline] search` names (`auto` unresolved: the engine applies its rule
/// per bank, [`Search::for_bank`]).
pub fn search(p: &PipelineConfig) -> Search {
    let n = p.screen_n as usize;
    match p.search {
        SearchMethod::Auto => Search::Auto { n },
        SearchMethod::Exact => Search::Exact,
        SearchMethod::Screen => Search::Screen { n },
        SearchMethod::CoarseToFine => Search::CoarseToFine {
            k_coarse: p.k_coarse as usize,
        },
    }
}

/// The search one part's bank gets (`templates` templates on grid `grid`, `(level,
/// in-plane steps)`, `None` when it is no grid): [`search`] resolved for the bank, or why
/// the bank cannot run it (coarse-to-fine without a coarser level).
pub fn part_search(
    p: &PipelineConfig,
    grid: Option<(u32, u32)>,
    templates: usize,
) -> Result<Search, PolicyError> {
    let s = search(p).for_bank(templates);
    if matches!(s, Search::CoarseToFine { .. }) && grid.and_then(|(l, n)| plan_for(l, n)).is_none()
    {
        let (level, steps) = grid.unwrap_or((0, 0));
        return Err(PolicyError::NoCoarseLevel { level, steps });
    }
    Ok(s)
}

/// The point-pair settings of the `[pipeline]` keys (`ppf-max-points`); the rest are the
/// engine's defaults. Set on the engine before its parts are added
/// ([`crate::estimate::Engine::set_ppf_params`]).
pub fn ppf_params(p: &PipelineConfig) -> dcspose_vision::ppf::PpfParams {
    dcspose_vision::ppf::PpfParams {
        max_points: p.ppf_max_points as usize,
        ..Default::default()
    }
}

/// The segmentation of segment mode (`[pipeline.segmentation]`: `table-margin-mm` is the
/// foreground height above the fitted plane); no region (a part's roi is given per call).
pub fn segment_params(p: &PipelineConfig) -> SegmentParams {
    let seg = &p.segmentation;
    SegmentParams {
        roi: None,
        min_height_mm: seg.table_margin_mm as f32,
        max_depth_mm: seg.max_depth_mm as f32,
        min_area_px: seg.min_area_px as usize,
        ..SegmentParams::default()
    }
}

/// The options of one estimate: the configured search ([`search`]) and refinement
/// (`refine = true`: ICP with its default parameters); the rest the engine's defaults.
pub fn estimate_options(p: &PipelineConfig) -> EstimateOptions {
    EstimateOptions {
        search: search(p),
        refine: if p.refine {
            Refine::Icp(Default::default())
        } else {
            Refine::None
        },
        ..EstimateOptions::default()
    }
}

/// The detection of detect mode: [`estimate_options`], `top-k`, `max-instances`, the
/// proposals' depth range and minimum area from `[pipeline.segmentation]` (their
/// foreground height stays the proposals' own), the hypothesis sources. The minimum area
/// is also the verification's least rendered area ([`verify_params`]). The ranking is
/// set per trigger by the caller.
///
/// Detect mode always refines by ICP, whatever `refine` says (every part has its mesh):
/// point-pair poses are coarse (12-degree bins), and the acceptance calibration and every
/// detect figure of docs/results.md are measured on refined poses, so an unrefined
/// detection would be judged on another scale than its threshold's.
pub fn detect_options(p: &PipelineConfig) -> DetectOptions {
    let base = ProposalParams::default();
    DetectOptions {
        estimate: EstimateOptions {
            refine: Refine::Icp(Default::default()),
            ..estimate_options(p)
        },
        top_k: p.top_k as usize,
        max_instances: p.max_instances as usize,
        proposals: ProposalParams {
            segment: SegmentParams {
                max_depth_mm: p.segmentation.max_depth_mm as f32,
                min_area_px: p.segmentation.min_area_px as usize,
                ..base.segment
            },
            fine_edge_mm: p.segmentation.fine_edge_mm as f32,
            ..base
        },
        pool: PoolOptions {
            sources: sources(p),
            max_behind: if p.support_check {
                PoolOptions::default().max_behind
            } else {
                1.0
            },
            rounds: p.ppf_rounds,
            ..Default::default()
        },
        verify: verify_params(p),
        ..DetectOptions::default()
    }
}

/// The hypothesis sources of `[pipeline] hypotheses`.
pub fn sources(p: &PipelineConfig) -> Sources {
    Sources {
        templates: p.hypotheses.contains(&HypothesisSource::Templates),
        ppf: p.hypotheses.contains(&HypothesisSource::Ppf),
        ppf_proposals: p.hypotheses.contains(&HypothesisSource::PpfProposals),
        flat: p.hypotheses.contains(&HypothesisSource::Flat),
    }
}

/// The verification's settings (detect mode's, and segment mode's for parts with a mesh):
/// the vision library's defaults, with `[pipeline.segmentation] min-area-px` as the least
/// area a hypothesis must cover to be scored, the cell's one least part area.
pub fn verify_params(p: &PipelineConfig) -> VerifyParams {
    VerifyParams {
        min_rendered_px: p.segmentation.min_area_px,
        ..VerifyParams::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pipeline(search: SearchMethod) -> PipelineConfig {
        PipelineConfig {
            search,
            k_coarse: 5,
            ..PipelineConfig::default()
        }
    }

    #[test]
    fn the_point_pair_cap_follows_its_key_and_is_off_by_default() {
        let mut p = PipelineConfig::default();
        assert_eq!(ppf_params(&p).max_points, 0);
        assert_eq!(ppf_params(&p), dcspose_vision::ppf::PpfParams::default());
        p.ppf_max_points = 1000;
        assert_eq!(ppf_params(&p).max_points, 1000);
    }

    #[test]
    fn detect_mode_refines_whatever_refine_says() {
        for refine in [false, true] {
            let p = PipelineConfig {
                refine,
                ..PipelineConfig::default()
            };
            assert!(matches!(detect_options(&p).estimate.refine, Refine::Icp(_)));
            assert_eq!(
                matches!(estimate_options(&p).refine, Refine::Icp(_)),
                refine,
                "segment and box queries follow `refine`"
            );
        }
    }

    #[test]
    fn the_support_check_follows_the_config() {
        let on = detect_options(&PipelineConfig::default());
        assert_eq!(on.pool.max_behind, PoolOptions::default().max_behind);
        assert!(on.pool.max_behind < 1.0);
        let p = PipelineConfig {
            support_check: false,
            ..PipelineConfig::default()
        };
        assert_eq!(detect_options(&p).pool.max_behind, 1.0);
    }

    #[test]
    fn search_follows_the_config_and_the_banks_grid() {
        let c2f = Search::CoarseToFine { k_coarse: 5 };
        let auto = pipeline(SearchMethod::Auto);
        assert_eq!(search(&auto), Search::Auto { n: 512 });
        // Auto: screened on a bank larger than screen-n (512), exact otherwise; never
        // coarse-to-fine.
        let screened = Search::Screen { n: 512 };
        assert_eq!(part_search(&auto, Some((2, 36)), 21_672), Ok(screened));
        assert_eq!(part_search(&auto, None, 513), Ok(screened));
        assert_eq!(part_search(&auto, Some((1, 4)), 568), Ok(screened));
        assert_eq!(part_search(&auto, Some((0, 12)), 384), Ok(Search::Exact));
        assert_eq!(part_search(&auto, None, 512), Ok(Search::Exact));
        let exact = pipeline(SearchMethod::Exact);
        assert_eq!(
            part_search(&exact, Some((2, 36)), 21_672),
            Ok(Search::Exact)
        );
        let forced = pipeline(SearchMethod::CoarseToFine);
        assert_eq!(part_search(&forced, Some((2, 36)), 21_672), Ok(c2f));
        let mut screen = pipeline(SearchMethod::Screen);
        screen.screen_n = 300;
        for grid in [Some((2, 36)), Some((0, 6)), None] {
            assert_eq!(
                part_search(&screen, grid, 100),
                Ok(Search::Screen { n: 300 })
            );
        }
        let err = part_search(&forced, Some((0, 6)), 72).unwrap_err();
        assert_eq!(err, PolicyError::NoCoarseLevel { level: 0, steps: 6 });
        assert!(err.to_string().contains("level 0, 6 in-plane"), "{err}");
        assert!(part_search(&forced, None, 72).is_err());
    }

    #[test]
    fn segmentation_refine_and_detection_follow_the_keys() {
        let mut p = PipelineConfig::default();
        p.segmentation.table_margin_mm = 7.0;
        p.segmentation.max_depth_mm = 900.0;
        p.segmentation.min_area_px = 321;
        p.refine = true;
        p.top_k = 9;
        p.max_instances = 3;
        p.hypotheses = vec![HypothesisSource::Ppf];
        let s = segment_params(&p);
        assert_eq!(
            (s.min_height_mm, s.max_depth_mm, s.min_area_px, s.roi),
            (7.0, 900.0, 321, None)
        );
        assert!(matches!(estimate_options(&p).refine, Refine::Icp(_)));
        let d = detect_options(&p);
        assert_eq!((d.top_k, d.max_instances), (9, 3));
        assert_eq!(
            (
                d.proposals.segment.max_depth_mm,
                d.proposals.segment.min_area_px
            ),
            (900.0, 321)
        );
        // The proposals' foreground height is theirs, not table-margin-mm.
        assert_eq!(
            d.proposals.segment.min_height_mm,
            ProposalParams::default().segment.min_height_mm
        );
        assert!(d.pool.sources.ppf && !d.pool.sources.templates);
        assert_eq!(d.verify.min_rendered_px, 321);
        assert_eq!(verify_params(&p), d.verify);
        assert_eq!(d.estimate.search, Search::Auto { n: 512 });
        p.refine = false;
        assert_eq!(estimate_options(&p).refine, Refine::None);
    }
}
