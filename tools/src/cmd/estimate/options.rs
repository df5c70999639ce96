//! `dcspose estimate`'s command line turned into the engine's options: the point-pair,
//! estimate and detect settings over the `[pipeline]` defaults (or `--config`'s).

use dcspose_config::PipelineConfig;
use dcspose_engine::detect::DetectOptions;
use dcspose_engine::estimate::EstimateOptions;
use dcspose_engine::policy;
use dcspose_engine::pool::PoolOptions;
use dcspose_vision::edges::EdgeParams;
use dcspose_vision::pose::TranslationMode;
use dcspose_vision::ppf::PpfParams;
use dcspose_vision::proposals::ProposalParams;
use dcspose_vision::segment::SegmentParams;
use dcspose_vision::verify::VerifyParams;

use super::{Args, TranslationArg};

/// The point-pair settings of the command line.
pub(super) fn ppf_params(a: &Args, p: &PipelineConfig) -> PpfParams {
    PpfParams {
        ref_stride: a.ppf_ref_stride,
        max_hypotheses: a.ppf_max_hypotheses,
        spread: !a.ppf_no_spread,
        sample_step_rel: a.ppf_sample_step,
        max_per_key: a.ppf_max_per_key,
        skip_repeats: a.ppf_skip_repeats,
        max_refs: a.ppf_max_refs,
        max_partners: a.ppf_max_partners,
        boundary: a.ppf_boundary,
        max_points: a.ppf_max_points.unwrap_or(p.ppf_max_points) as usize,
        peaks_per_ref: a.ppf_peaks,
        peak_ratio: a.ppf_peak_ratio,
        visible_only: a.ppf_visible_only,
        ..PpfParams::default()
    }
}

/// The options of one estimate: the policy's search and refinement for `p`, the
/// command line's variant, occlusion threshold and translation.
pub(super) fn estimate_options(a: &Args, p: &PipelineConfig) -> EstimateOptions {
    EstimateOptions {
        variant: a.variant,
        occlusion_threshold: a.occlusion_threshold,
        translation: match a.translation {
            TranslationArg::Depth => TranslationMode::Depth,
            TranslationArg::Projective => TranslationMode::ProjectiveDistance,
        },
        ..policy::estimate_options(p)
    }
}

/// The detection's options: with `--config` the policy's for `p` (the daemon's), else
/// the engine's defaults (the proposals' own depth range and area); then `p`'s top-k and
/// hypothesis sources and the command line's verification, proposal and point-pair
/// settings.
pub(super) fn detect_options(
    a: &Args,
    p: &PipelineConfig,
    estimate: EstimateOptions,
) -> DetectOptions {
    let base = if a.config.is_some() {
        policy::detect_options(p)
    } else {
        DetectOptions::default()
    };
    DetectOptions {
        estimate,
        top_k: p.top_k as usize,
        fine_k: a.fine_k,
        max_hypotheses: a.max_hypotheses,
        verify: VerifyParams {
            tol_mm: a.verify_tol,
            step: a.verify_step,
            edge_weight: a.verify_edge_weight,
            implausible_factor: a.implausible_factor,
            coverage_exp: a.verify_coverage_exp,
            edge_slope_tol: a.edge_slope_tol,
            fg_inward: a.fg_inward,
            edge_reach: a.verify_edge_reach,
            outline_prior: a.verify_outline_prior,
            crease_mm: a.verify_crease_mm,
            normal_weight: a.verify_normal_weight,
            normal_deg: a.verify_normal_deg,
            normal_baseline: a.verify_normal_baseline,
            min_rendered_px: a
                .verify_min_area
                .unwrap_or(policy::verify_params(p).min_rendered_px),
            ..VerifyParams::default()
        },
        proposals: ProposalParams {
            concave_mm: a.crease_mm,
            edge_rel: a.edge_rel,
            fine_edge_mm: a.fine_edge_mm,
            fine_max: a.fine_max,
            segment: SegmentParams {
                min_height_mm: a.min_height_mm,
                ..base.proposals.segment.clone()
            },
            ..base.proposals.clone()
        },
        pool: PoolOptions {
            sources: policy::sources(p),
            ppf: ppf_params(a, p),
            refine_per_part: a.ppf_refine,
            proposal_hypotheses: a.ppf_blob_hypotheses,
            proposal_refine: a.ppf_blob_refine,
            proposal_parts: a.ppf_blob_parts,
            skip_known: a.ppf_skip_known,
            joint_own_box: a.joint_own_box,
            max_behind: a.max_behind,
            behind_tol_mm: a.behind_tol_mm,
            plate_fg_inward: a.plate_fg_inward,
            plate_edge_jump_rel: a.plate_edge_jump,
            max_shared: a.joint_max_shared,
            rounds: a.ppf_rounds.unwrap_or(p.ppf_rounds),
            explain_score: a.explain_score,
            round_blobs: !a.no_round_blobs,
            defer_whole_area: a.defer_whole_area,
            alternatives: a.alternatives,
            alternative_min_score: a.alternative_min_score,
            alternative_margin: a.alternative_margin,
            joint: !a.no_joint,
            foreground_outline: !a.no_foreground_outline,
            joint_edge_weight: a.joint_edge_weight,
            rgb_edges: a.rgb_edges,
            edges: EdgeParams {
                min_gradient: a.edge_gradient,
                grow: a.edge_grow,
            },
            ..base.pool
        },
        ..base
    }
}
