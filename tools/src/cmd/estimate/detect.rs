//! `dcspose estimate --boxes detect`: every image of the split and every loaded part
//! through the engine's detection (proposals, hypotheses, verification, joint
//! selection), every instance written with its verification score; the proposal recall
//! against the ground truth's visible masks, the share of images `ok` at the accept
//! score, `--details` rows and the stage times.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Context;
use dcspose_bop::images::{read_depth, read_mask, read_rgb, write_rgb};
use dcspose_bop::results::ResultRow;
use dcspose_bop::scene::{GtInfoEntry, SceneDir, SceneGt};
use dcspose_engine::detect::{DetectOptions, DetectTimings, Instance};
use dcspose_engine::estimate::Engine;
use dcspose_protocol::percentile::median_p99;
use dcspose_vision::image::{DepthImage, MaskImage};
use dcspose_vision::overlay::{draw_contour, GREEN};
use dcspose_vision::proposals::{mask_iou, ProposalParams, Proposer};
use dcspose_vision::segment::Background;
use dcspose_vision::{Intrinsics, Mesh};

use super::super::synth::EMPTY_DEPTH_DIR;
use super::{write_csv, Args};

type DetectStage = (&'static str, fn(&DetectTimings) -> Duration);
const DETECT_STAGES: [DetectStage; 10] = [
    ("propose", |t| t.propose),
    ("preprocess", |t| t.preprocess),
    ("extract", |t| t.extract),
    ("match", |t| t.matching),
    ("ppf", |t| t.ppf),
    ("pose", |t| t.pose),
    ("verify", |t| t.verify),
    ("refine", |t| t.refine),
    ("rank", |t| t.rank),
    ("total", |t| t.total),
];

/// Prints the median and p99 of each detection stage over `tm`.
pub(super) fn print_detect_stages(tm: &[DetectTimings], what: &str) {
    if tm.is_empty() {
        return;
    }
    println!("stage        median ms    p99 ms   ({} {what})", tm.len());
    for (name, get) in &DETECT_STAGES {
        let mut v: Vec<f64> = tm.iter().map(|t| get(t).as_secs_f64() * 1e3).collect();
        let (m, p) = median_p99(&mut v);
        println!("  {name:<10} {m:>9.2} {p:>9.2}");
    }
    // The voting's work as a count (scene points voted on): comparable across runs where
    // the times drift with the machine.
    let mut v: Vec<f64> = tm.iter().map(|t| t.ppf_points as f64).collect();
    let (m, p) = median_p99(&mut v);
    println!(
        "  {:<10} {m:>9.0} {p:>9.0}   (scene points voted on)",
        "ppf points"
    );
}

/// `--boxes detect`: every image of the split (not only the targets' images), every
/// loaded part; all instances written, with the verification score.
pub(super) fn run_detect(
    a: &Args,
    split: &Path,
    est: &mut Engine,
    meshes: &BTreeMap<u32, Mesh>,
    opts: &DetectOptions,
    accept: f32,
) -> anyhow::Result<()> {
    let mut scene_ids: Vec<u32> = Vec::new();
    for e in std::fs::read_dir(split).with_context(|| format!("reading {}", split.display()))? {
        let e = e?;
        if let Ok(id) = e.file_name().to_string_lossy().parse::<u32>() {
            if e.path().join("scene_camera.json").is_file() {
                scene_ids.push(id);
            }
        }
    }
    scene_ids.sort_unstable();
    if let Some(d) = &a.overlay {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let start = Instant::now();
    let (mut results, mut timings) = (Vec::new(), Vec::new());
    let (mut images, mut ok_images) = (0usize, 0usize);
    let mut failures: BTreeMap<String, usize> = BTreeMap::new();
    let mut recall = Recall::new(opts);
    let (mut gt_valid, mut gt_found) = (0usize, 0usize);
    let mut details = String::from(DETAILS_HEADER);
    'scenes: for scene_id in scene_ids {
        let dir = SceneDir::new(split.join(format!("{scene_id:06}")));
        let cams = dir.read_camera()?;
        let infos = dir.read_gt_info()?;
        // `--parts-present`: each image searches only the banks of the parts its ground
        // truth holds (the timing condition), not every bank given.
        let present = if a.parts_present {
            parts_present(&dir.read_gt()?, |id| meshes.contains_key(&id))
        } else {
            BTreeMap::new()
        };
        for (&im_id, cam) in &cams {
            if a.limit.is_some_and(|l| images >= l) {
                break 'scenes;
            }
            images += 1;
            let rgb = read_rgb(&dir.rgb_existing(im_id))?;
            let depth = read_depth(&dir.depth(im_id), cam.depth_scale)?;
            let k = cam.intrinsics(depth.width, depth.height);
            let background = if a.background == "reference" {
                let path = dir
                    .root
                    .join(EMPTY_DEPTH_DIR)
                    .join(format!("{im_id:06}.png"));
                let empty = read_depth(&path, cam.depth_scale).with_context(|| {
                    format!(
                        "--background reference: the empty work area {}",
                        path.display()
                    )
                })?;
                est.set_background(Background::Reference(empty.clone()));
                Background::Reference(empty)
            } else {
                Background::FittedPlane
            };
            // Proposal recall against the ground truth's visible masks.
            let gts = infos.get(&im_id).map(Vec::as_slice).unwrap_or(&[]);
            let (counted, found) = recall.image(&dir, im_id, &depth, &k, gts, &background)?;
            gt_valid += counted;
            gt_found += found;
            if a.proposals_only {
                continue;
            }
            let t0 = Instant::now();
            let parts = match present.get(&im_id) {
                // No configured part in the image: nothing to search.
                Some(ids) if ids.is_empty() => continue,
                Some(ids) => ids.as_slice(),
                None => &[],
            };
            let det = match est.detect(&rgb, &depth, &k, None, parts, opts) {
                Ok(d) => d,
                Err(err) => {
                    *failures.entry(err.to_string()).or_default() += 1;
                    eprintln!("scene {scene_id} image {im_id}: {err}");
                    continue;
                }
            };
            let secs = t0.elapsed().as_secs_f64();
            timings.push(det.timings);
            ok_images += usize::from(det.instances.first().is_some_and(|i| i.score >= accept));
            if let Some(d) = &a.overlay {
                let mut canvas = rgb.clone();
                for i in det.instances.iter().filter(|i| i.score >= accept) {
                    if let Some(m) = meshes.get(&i.obj_id) {
                        draw_contour(&mut canvas, m, &i.pose, &k, GREEN);
                    }
                }
                write_rgb(&d.join(format!("{scene_id:06}_{im_id:06}.png")), &canvas)?;
            }
            for (rank, i) in det.instances.iter().enumerate() {
                details_row(&mut details, (scene_id, im_id, rank), i, accept);
            }
            results.extend(det.instances.iter().map(|i| ResultRow {
                scene_id,
                im_id,
                obj_id: i.obj_id,
                score: i.score as f64,
                pose: i.pose,
                time: secs,
            }));
        }
    }
    write_csv(&a.out, &results)?;
    if let Some(p) = &a.details {
        std::fs::write(p, &details).with_context(|| format!("writing {}", p.display()))?;
    }
    let (pm, _) = median_p99(&mut recall.proposals);
    println!(
        "{} instances in {images} images written to {} in {:.1} s; median {pm} proposals per image",
        results.len(),
        a.out.display(),
        start.elapsed().as_secs_f64()
    );
    println!(
        "images whose best instance scores >= {} (ok): {ok_images} of {images} ({:.1} %)",
        accept,
        100.0 * ok_images as f64 / images.max(1) as f64
    );
    println!(
        "proposal recall (IoU >= 0.5 with mask_visib, visib >= 0.1): {gt_found} of {gt_valid} ({:.3})",
        gt_found as f64 / gt_valid.max(1) as f64
    );
    for (why, n) in &failures {
        println!("  failed {n}: {why}");
    }
    print_detect_stages(&timings, "images");
    Ok(())
}

/// Columns of `--details`.
const DETAILS_HEADER: &str = "scene_id,im_id,rank,obj_id,score,match_score,template,inliers,\
in_front,occluded,unexplained,rendered,edge_supported,edge_unsupported,refined,x,y,w,h,decision\n";

/// One `--details` row.
/// `decision` is the daemon's for this instance: `ok` when its score reaches `accept`
/// (the summary's and the daemon's one threshold), else `ng`.
fn details_row(
    out: &mut String,
    (scene_id, im_id, rank): (u32, u32, usize),
    i: &Instance,
    accept: f32,
) {
    use std::fmt::Write as _;
    let v = &i.verification;
    let b = &i.bbox;
    let _ = writeln!(
        out,
        "{scene_id},{im_id},{rank},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        i.obj_id,
        i.score as f64,
        i.match_score,
        i.template,
        v.inliers,
        v.in_front,
        v.occluded,
        v.unexplained,
        v.rendered,
        v.edge_supported,
        v.edge_unsupported,
        u8::from(i.refined),
        b.x,
        b.y,
        b.w,
        b.h,
        if i.score >= accept { "ok" } else { "ng" }
    );
}

/// The proposal recall of a run: each image's proposals against its ground-truth
/// instances' visible masks (IoU >= 0.5, instances with visib_fract >= 0.1).
struct Recall {
    params: ProposalParams,
    proposer: Option<Proposer>,
    mask: MaskImage,
    /// Proposals per image.
    proposals: Vec<f64>,
}

impl Recall {
    fn new(opts: &DetectOptions) -> Self {
        Self {
            params: opts.proposals.clone(),
            proposer: None,
            mask: MaskImage::new(0, 0),
            proposals: Vec::new(),
        }
    }

    /// Proposes on one image against `background`; returns the instances counted and
    /// those found. An image whose proposal fails counts nothing.
    fn image(
        &mut self,
        dir: &SceneDir,
        im_id: u32,
        depth: &DepthImage,
        k: &Intrinsics,
        gts: &[GtInfoEntry],
        background: &Background,
    ) -> anyhow::Result<(usize, usize)> {
        let (w, h) = (depth.width, depth.height);
        let params = &self.params;
        // A reference is per image: the proposer is rebuilt with it.
        let reuse = matches!(background, Background::FittedPlane);
        let p = self
            .proposer
            .take()
            .filter(|p| reuse && p.size() == (w, h))
            .unwrap_or_else(|| Proposer::new(w, h, params.clone(), background.clone()));
        let p = self.proposer.insert(p);
        let mut props = Vec::new();
        if p.propose(depth, k, &mut props).is_err() {
            return Ok((0, 0));
        }
        let pmask = &mut self.mask;
        let masks: Vec<MaskImage> = props
            .iter()
            .map(|q| {
                p.mask_into(q, pmask);
                pmask.clone()
            })
            .collect();
        let (mut counted, mut found) = (0, 0);
        for (gi, info) in gts.iter().enumerate() {
            if info.visib_fract < 0.1 {
                continue;
            }
            counted += 1;
            let gt = read_mask(&dir.mask_visib(im_id, gi))?;
            if masks.iter().any(|m| mask_iou(&m.data, &gt.data) >= 0.5) {
                found += 1;
            }
        }
        self.proposals.push(props.len() as f64);
        Ok((counted, found))
    }
}

/// Per image of a scene's ground truth, the configured parts it holds (each once, in id
/// order): what `--parts-present` searches.
fn parts_present(gt: &SceneGt, configured: impl Fn(u32) -> bool) -> BTreeMap<u32, Vec<u32>> {
    gt.iter()
        .map(|(&im, es)| {
            let mut ids: Vec<u32> = es
                .iter()
                .map(|e| e.obj_id)
                .filter(|&id| configured(id))
                .collect();
            ids.sort_unstable();
            ids.dedup();
            (im, ids)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcspose_bop::scene::GtEntry;

    #[test]
    fn an_image_searches_the_configured_parts_it_holds_once_each() {
        let e = |obj_id| GtEntry {
            cam_r_m2c: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            cam_t_m2c: [0.0, 0.0, 500.0],
            obj_id,
        };
        let gt: SceneGt = [(0, vec![e(7), e(3), e(7), e(9)]), (1, vec![e(9)])].into();
        let present = parts_present(&gt, |id| id != 9);
        assert_eq!(present[&0], vec![3, 7]);
        assert!(
            present[&1].is_empty(),
            "an image of unconfigured parts only"
        );
    }
}
