//! The estimator's line in `status`: each estimator-side `[pipeline]` key as the engine
//! got it (it follows `SIGHUP` with the estimator; tests/tests/pipeline_reload.rs holds
//! every key to it).

use dcspose_config::{BackgroundMethod, Config, SegmentationMethod};
use dcspose_engine::detect::DetectOptions;
use dcspose_engine::estimate::EstimateOptions;

/// What the estimator was built with, for `status` (it follows `SIGHUP` with the
/// estimator): each estimator-side `[pipeline]` key as the engine got it.
pub(crate) fn in_force(
    config: &Config,
    seg: &dcspose_vision::segment::SegmentParams,
    opts: &EstimateOptions,
    detect: Option<&DetectOptions>,
) -> String {
    let p = &config.pipeline;
    let refine = match opts.refine {
        dcspose_engine::estimate::Refine::None => "none",
        dcspose_engine::estimate::Refine::Icp(_) => "icp",
    };
    let method = match p.segmentation.method {
        SegmentationMethod::Depth => "depth",
        SegmentationMethod::Roi => "roi",
    };
    let background = format!(
        "{} (reference {}, x{} mm)",
        match p.segmentation.background {
            BackgroundMethod::Plane => "plane",
            BackgroundMethod::Reference => "reference",
        },
        p.segmentation
            .reference
            .as_ref()
            .map_or("none".into(), |r| r.display().to_string()),
        p.segmentation.reference_depth_scale
    );
    let mut out = format!(
        "[pipeline] locate {}, search {}, k-coarse {}, refine {refine}, segmentation {method} \
         (table margin {} mm, max depth {} mm, min area {} px, background {background})",
        if detect.is_some() {
            "detect"
        } else {
            "segment"
        },
        opts.search.describe(),
        p.k_coarse,
        seg.min_height_mm,
        seg.max_depth_mm,
        seg.min_area_px,
    );
    let d = &p.rank_direction;
    let frame = match p.rank_frame {
        dcspose_config::RankFrame::Camera => "camera",
        dcspose_config::RankFrame::Base => "base",
    };
    let rank = match p.rank {
        dcspose_config::RankMethod::Score => "score".to_string(),
        dcspose_config::RankMethod::Nearest => "nearest".to_string(),
        dcspose_config::RankMethod::Highest => {
            format!(
                "highest along [{}, {}, {}] ({frame} frame)",
                d[0], d[1], d[2]
            )
        }
    };
    let hypotheses: Vec<&str> = p
        .hypotheses
        .iter()
        .map(|h| match h {
            dcspose_config::HypothesisSource::Templates => "templates",
            dcspose_config::HypothesisSource::Ppf => "ppf",
            dcspose_config::HypothesisSource::PpfProposals => "ppf-proposals",
            dcspose_config::HypothesisSource::Flat => "flat",
        })
        .collect();
    if let Some(o) = detect {
        let pr = &o.proposals.segment;
        out += &format!(
            "; detect: accept {}, top-k {}, max {} instances, hypotheses {}, {} poses, proposals \
             (max depth {} mm, min area {} px, finer cut {}), rank {rank}, support check {}, \
             point-pair cap {}, {} voting rounds, {} near-symmetric turns per instance",
            p.accept_score,
            o.top_k,
            o.max_instances,
            hypotheses.join("+"),
            match o.estimate.refine {
                dcspose_engine::estimate::Refine::None => "unrefined",
                dcspose_engine::estimate::Refine::Icp(_) => "ICP-refined",
            },
            pr.max_depth_mm,
            pr.min_area_px,
            match o.proposals.fine_edge_mm {
                f if f > 0.0 => format!("{f} mm"),
                _ => "off".to_string(),
            },
            if o.pool.max_behind < 1.0 { "on" } else { "off" },
            match p.ppf_max_points {
                0 => "none".to_string(),
                n => format!("{n} points"),
            },
            o.pool.rounds,
            o.pool.alternatives,
        );
    }
    out
}
