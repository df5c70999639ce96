//! Every instance of every configured part, without a box (docs/pose.md, "Detection"):
//! [`Engine::detect`] proposes instances in the ROI ([`Proposer`]), extracts one query
//! per proposal, searches each part's bank for the top-k templates, turns each into a pose
//! (template rotation, measured-depth translation), scores it by render-and-compare
//! ([`Verifier`]; a quarter-resolution pass over every hypothesis, then the best
//! `fine_k` again at full resolution), refines each part's best (guarded ICP) and
//! re-scores it and keeps one hypothesis per proposal. The point-pair source
//! (`crate::pool`) adds its candidates, voted over the work area and within each
//! proposal's blob; the joint selection (or, without it, the box and distance
//! suppression) keeps one per instance, and the survivors are ranked
//! ([`dcspose_vision::rank`]). [`Engine::estimate_verified`] does the same
//! for one given box and mask (the ground-truth-box mode): the verification picks among
//! the top-k and is the confidence.
//!
//! The result is a fixed-capacity list ([`MAX_INSTANCES`]); scratch buffers live in the
//! estimator ([`DetectScratch`]) and are sized on the first frame of a size.

use std::sync::Arc;
use std::time::{Duration, Instant};

use dcspose_vision::edges::{rgb_edges, EdgeScratch};
use dcspose_vision::flat::{FlatProposer, RegionFit};
use dcspose_vision::geometry::{Intrinsics, Pose};
use dcspose_vision::image::{BBox, DepthImage, MaskImage, RgbImage};
use dcspose_vision::matching::TopK;
use dcspose_vision::mesh::Mesh;
use dcspose_vision::proposals::{drop_small_components, Proposal, ProposalParams, Proposer};
use dcspose_vision::rank::{rank, suppress, Candidate, Strategy};
use dcspose_vision::verify::{RenderCache, Verification, Verifier, VerifyParams};
use glam::DVec3;

use crate::estimate::{guarded_icp, Engine, EstimateError, EstimateOptions, Refine};
use crate::pool::{best_matched, PoolOptions};

/// The most instances one detection returns.
pub const MAX_INSTANCES: usize = 32;

/// Settings of a detection.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectOptions {
    /// Variant, search, translation, refinement (as for one estimate).
    pub estimate: EstimateOptions,
    /// Templates verified per proposal and part.
    pub top_k: usize,
    /// Two-stage verification: every hypothesis is first scored at twice the sampling
    /// step (a quarter of the pixels), and only the best `fine_k` of a proposal (over all
    /// parts) are scored again at the full step and refined; 0 scores every hypothesis at
    /// the full step.
    pub fine_k: usize,
    /// At most this many hypotheses per proposal over all parts, the best by match score
    /// (each part's top-k searched first); 0: every part's top-k.
    pub max_hypotheses: usize,
    /// Render-and-compare settings.
    pub verify: VerifyParams,
    /// Proposal settings (the ROI is the `roi` argument of [`Engine::detect`]).
    pub proposals: ProposalParams,
    /// Hypotheses scoring below this are dropped (not even reported).
    pub min_score: f32,
    /// Suppression: boxes overlapping by more than this IoU are one instance...
    pub nms_iou: f64,
    /// ...and so are positions closer than this (mm).
    pub nms_dist_mm: f64,
    /// Order of the instances.
    pub strategy: Strategy,
    /// At most this many instances (clamped to [`MAX_INSTANCES`]).
    pub max_instances: usize,
    /// The hypothesis pool: sources, point-pair voting, joint selection.
    pub pool: PoolOptions,
}

impl Default for DetectOptions {
    fn default() -> Self {
        Self {
            estimate: EstimateOptions::default(),
            top_k: 20,
            fine_k: 4,
            max_hypotheses: 40,
            verify: VerifyParams::default(),
            proposals: ProposalParams::default(),
            min_score: 0.05,
            nms_iou: 0.5,
            nms_dist_mm: 15.0,
            strategy: Strategy::Score,
            max_instances: MAX_INSTANCES,
            pool: PoolOptions::default(),
        }
    }
}

/// One found instance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Instance {
    /// The part.
    pub obj_id: u32,
    /// Model-to-camera pose (mm).
    pub pose: Pose,
    /// The verification score (0..1), reported as the part's calibrated confidence when
    /// it has a calibration (`crate::calibration`): the result's confidence.
    pub score: f32,
    /// The matched template's similarity (mean cosine).
    pub match_score: f32,
    /// The template the pose came from.
    pub template: u32,
    /// The proposal's (or given) box.
    pub bbox: BBox,
    /// The verification's counts.
    pub verification: Verification,
    /// Whether the refined pose was kept.
    pub refined: bool,
    /// Found in a flat region by the flat parts' source ([`crate::flat`]): the joint
    /// selection judges its outline by the colour frame's intensity edges.
    pub flat: bool,
}

impl Candidate for Instance {
    fn score(&self) -> f32 {
        self.score
    }
    fn bbox(&self) -> BBox {
        self.bbox
    }
    fn position(&self) -> DVec3 {
        self.pose.t
    }
}

/// Wall-clock time of each stage of a detection (summed over proposals), and the
/// voting's work.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DetectTimings {
    /// Proposals (plane, edges, components).
    pub propose: Duration,
    /// Crops and normalisation.
    pub preprocess: Duration,
    /// ONNX runs.
    pub extract: Duration,
    /// Bank searches.
    pub matching: Duration,
    /// Scene cloud and point-pair voting.
    pub ppf: Duration,
    /// Template poses.
    pub pose: Duration,
    /// Render-and-compare.
    pub verify: Duration,
    /// ICP.
    pub refine: Duration,
    /// Suppression and ranking.
    pub rank: Duration,
    /// The whole call.
    pub total: Duration,
    /// Scene points the point-pair votes ran over (each part's cloud, summed over every
    /// vote of every round): the voting's work as a count, which unlike its time does
    /// not drift with the machine's load.
    pub ppf_points: u64,
}

/// The result of a detection.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// The instances, ranked by the strategy.
    pub instances: heapless::Vec<Instance, MAX_INSTANCES>,
    /// Proposals found.
    pub proposals: usize,
    /// Per-stage times.
    pub timings: DetectTimings,
}

/// Detection scratch space owned by the [`Engine`].
#[derive(Debug, Default)]
pub struct DetectScratch {
    proposer: Option<Proposer>,
    /// One verifier per thread of rayon's pool (hypotheses are verified in parallel).
    pub(crate) verifiers: Vec<Verifier>,
    /// The renders of one [`Engine::detect`] call, shared by its verifiers (kept nothing
    /// between calls).
    renders: Arc<RenderCache>,
    proposals: Vec<Proposal>,
    mask: Option<MaskImage>,
    pub(crate) found: Vec<Instance>,
    pub(crate) hypotheses: Vec<Instance>,
    /// Every proposal's network inputs (RGB planes, depth planes), back to back.
    pub(crate) rgb_in: Vec<f32>,
    pub(crate) depth_in: Vec<f32>,
    /// Their features (channel-major, as the extractor writes them).
    pub(crate) features: Vec<f32>,
    /// Every proposal's quantised query, back to back.
    pub(crate) queries: Vec<i8>,
    /// Every proposal's median depth under its mask.
    pub(crate) measured: Vec<Option<f64>>,
    /// The frame's foreground (the whole-frame voting's scene, the joint selection's
    /// outline evidence).
    pub(crate) fg: Option<MaskImage>,
    /// The colour frame's intensity edges (the joint selection's outline evidence).
    pub(crate) edges: Option<MaskImage>,
    pub(crate) edge_scratch: EdgeScratch,
    /// Joint selection's claimed pixels.
    pub(crate) claimed: Vec<u8>,
    /// The foreground a further voting round sees (`PoolOptions::rounds`).
    pub(crate) rest: Option<MaskImage>,
    /// The foreground's blob filter's scratch (pixels of one blob, its search stack).
    blob: Vec<u32>,
    blob_stack: Vec<u32>,
    /// `tops[j][i]`: part `j`'s best templates for proposal `i`.
    tops: Vec<Vec<TopK>>,
    /// The flat parts' regions ([`crate::flat`]) and `flat_tops[j][i]`: flat part `j`'s
    /// best templates for region `i`.
    pub(crate) flat: FlatProposer,
    pub(crate) flat_tops: Vec<Vec<TopK>>,
    pub(crate) fit: RegionFit,
}

impl DetectScratch {
    /// Forgets the proposer (it is rebuilt with the estimator's background next frame).
    pub(crate) fn drop_proposer(&mut self) {
        self.proposer = None;
    }
}

impl Engine {
    /// Finds every instance of the parts `parts` (all loaded parts when empty) inside `roi`
    /// (`None`: the whole frame) of one RGB-D frame. Every part needs its mesh.
    pub fn detect(
        &mut self,
        rgb: &RgbImage,
        depth: &DepthImage,
        k: &Intrinsics,
        roi: Option<BBox>,
        parts: &[u32],
        opts: &DetectOptions,
    ) -> Result<Detection, EstimateError> {
        let t_start = Instant::now();
        let mut tm = DetectTimings::default();
        self.check_parts(parts)?;
        let (w, h) = (depth.width, depth.height);
        let mut sc = std::mem::take(&mut self.detect);
        // This frame's renders at the full step, for the joint selection's second look.
        sc.renders.reset(opts.verify.step.max(1));
        for v in verifiers(&mut sc.verifiers, opts.verify) {
            v.set_cache(Some(Arc::clone(&sc.renders)));
        }
        let t0 = Instant::now();
        let rebuild = sc
            .proposer
            .as_ref()
            .is_none_or(|p| p.size() != (w, h) || p.params() != &opts.proposals);
        if rebuild {
            sc.proposer = Some(Proposer::new(
                w,
                h,
                opts.proposals.clone(),
                self.background().clone(),
            ));
        }
        let proposer = sc.proposer.as_mut().expect("built above");
        proposer.set_roi(roi);
        let res = proposer.propose(depth, k, &mut sc.proposals);
        tm.propose = t0.elapsed();
        let mut mask = sc.mask.take().unwrap_or_else(|| MaskImage::new(w, h));
        sc.found.clear();
        let out = res.map_err(EstimateError::from).and_then(|()| {
            let ids = self.ids_or_all(parts);
            let eo = &opts.estimate;
            let proposer = sc.proposer.as_ref().expect("built above");
            // Every proposal's query first (one batched extraction), so that each bank is
            // then read once for all of them.
            sc.rgb_in.clear();
            sc.depth_in.clear();
            sc.measured.clear();
            // Without the templates' source the proposals still count (an empty ROI is
            // `empty`), but nothing is cropped, extracted or matched on them.
            // The finer cut's proposals (after the coarse ones) only vote: crop-match-pose on
            // them found nothing more on the development sets (docs/pose.md "Proposals").
            let templates = opts.pool.sources.templates;
            let n_coarse = sc.proposals.iter().take_while(|p| !p.fine).count();
            let n_templated = if templates { n_coarse } else { 0 };
            for p in sc.proposals.iter().take(n_templated) {
                proposer.mask_into(p, &mut mask);
                tm.preprocess += self.prepare_crop(rgb, depth, p.bbox, Some(&mask), eo.variant)?;
                let (r, d) = self.crop_inputs();
                sc.rgb_in.extend_from_slice(r);
                sc.depth_in.extend_from_slice(d);
                let t0 = Instant::now();
                sc.measured.push(self.masked_median_depth(eo.min_depth_px));
                tm.pose += t0.elapsed();
            }
            sc.tops.resize_with(ids.len(), Vec::new);
            if n_templated > 0 {
                tm.extract += self.extract_queries(
                    n_templated,
                    &sc.rgb_in,
                    &sc.depth_in,
                    &mut sc.features,
                    &mut sc.queries,
                )?;
                for (&id, tops) in ids.iter().zip(sc.tops.iter_mut()) {
                    let t0 = Instant::now();
                    self.search_part_many(id, &sc.queries, eo, opts.top_k.clamp(1, 64), tops)?;
                    tm.matching += t0.elapsed();
                }
            }
            let v = verifiers(&mut sc.verifiers, opts.verify);
            for (i, p) in sc.proposals.iter().take(n_templated).enumerate() {
                proposer.mask_into(p, &mut mask);
                let tops = ids.iter().zip(&sc.tops).map(|(&id, t)| (id, &t[i]));
                let hyp = &mut sc.hypotheses;
                let found = self.hypothesise(
                    v,
                    hyp,
                    depth,
                    k,
                    tops,
                    sc.measured[i],
                    p.bbox,
                    &mask,
                    opts,
                    &mut tm,
                )?;
                if let Some(inst) = found {
                    if inst.score >= opts.min_score {
                        sc.found.push(inst);
                    }
                }
            }
            if opts.pool.sources.ppf_proposals {
                // Each blob's own votes: its clusters do not compete with a larger or
                // busier neighbour's.
                let blob_opts = opts.for_blobs();
                let only = opts.pool.proposal_parts;
                let pick = templates && only > 0 && only < ids.len();
                let mut blob_ids: Vec<u32> = Vec::new();
                for (i, p) in sc.proposals.iter().enumerate() {
                    proposer.mask_into(p, &mut mask);
                    // A finer cut's piece has no template matches to pick parts by.
                    let pick = pick && i < n_templated;
                    if pick {
                        let best = sc.tops.iter().map(|t| t[i].best().map(|m| m.score));
                        best_matched(&ids, best, only, &mut blob_ids);
                    }
                    self.ppf_candidates(
                        v,
                        depth,
                        k,
                        &mask,
                        Some(p.bbox),
                        if pick { &blob_ids } else { &ids },
                        None,
                        &blob_opts,
                        &mut tm,
                        &mut sc.found,
                    )?;
                }
            }
            // The work area's foreground: the whole-frame voting's scene and the joint
            // selection's outline evidence, whichever sources fill the pool (so that a
            // pool without the whole-frame voting is scored on the same scale).
            // The flat parts (thinner than the foreground's least height), when their
            // source runs and the colour frame is the depth's size.
            let flat: Vec<u32> = if opts.pool.sources.flat && rgb.width == w && rgb.height == h {
                ids.iter()
                    .copied()
                    .filter(|&id| self.is_flat(id, opts))
                    .collect()
            } else {
                Vec::new()
            };
            if opts.pool.sources.ppf || opts.pool.joint || !flat.is_empty() {
                let fg = sc.fg.get_or_insert_with(|| MaskImage::new(w, h));
                fg.width = w;
                fg.height = h;
                fg.data.clear();
                fg.data
                    .extend(proposer.foreground().iter().map(|&f| u8::from(f != 0)));
                // Specks of sensor noise above the plane or the reference are no part:
                // the cloud keeps the foreground's blobs of a proposal's least area.
                drop_small_components(
                    &mut fg.data,
                    w as usize,
                    opts.proposals.segment.min_area_px,
                    &mut sc.blob,
                    &mut sc.blob_stack,
                );
            }
            // The flat source leaves its edge map for the joint selection, unless the
            // `rgb_edges` option wants its own for every part.
            let edges_ready = !flat.is_empty() && !opts.pool.rgb_edges;
            let v = if !flat.is_empty() {
                let fg = sc.fg.take().expect("computed above");
                let r = self.flat_candidates(
                    &mut sc, rgb, depth, k, &fg.data, roi, &flat, &mut mask, opts, &mut tm,
                );
                sc.fg = Some(fg);
                r?;
                verifiers(&mut sc.verifiers, opts.verify)
            } else {
                v
            };
            if opts.pool.sources.ppf && !opts.pool.defers_whole_area() {
                let fg = sc.fg.take().expect("computed above");
                let r = self.ppf_candidates(
                    v,
                    depth,
                    k,
                    &fg,
                    roi,
                    &ids,
                    None,
                    opts,
                    &mut tm,
                    &mut sc.found,
                );
                sc.fg = Some(fg);
                r?;
            }
            if opts.pool.joint {
                let t0 = Instant::now();
                let edges = if edges_ready {
                    sc.edges.as_ref()
                } else if opts.pool.rgb_edges && rgb.width == w && rgb.height == h {
                    let e = sc.edges.get_or_insert_with(|| MaskImage::new(w, h));
                    rgb_edges(rgb, &opts.pool.edges, e, &mut sc.edge_scratch);
                    Some(&*e)
                } else {
                    None
                };
                let edges_used = edges.is_some();
                tm.verify += t0.elapsed();
                let po = &opts.pool;
                let rounds = if po.sources.ppf { po.rounds.max(1) } else { 1 };
                let explain = (rounds > 1).then_some(po.explain_score);
                self.select_found(&mut sc, depth, k, edges_used, opts, explain, &[], &mut tm)?;
                if rounds > 1 {
                    self.further_rounds(&mut sc, depth, k, roi, &ids, edges_used, opts, &mut tm)?;
                }
                let alts = self.alternatives_of(&sc.found, depth, k, sc.fg.as_ref(), opts, &mut tm);
                if !alts.is_empty() {
                    // The instances and their turned poses, on the same scale once more.
                    let n = sc.found.len();
                    let turned: Vec<(usize, usize)> = (alts.iter().enumerate())
                        .map(|(j, (i, _))| (n + j, *i))
                        .collect();
                    sc.found.extend(alts.into_iter().map(|(_, a)| a));
                    self.select_found(&mut sc, depth, k, edges_used, opts, None, &turned, &mut tm)?;
                }
            }
            Ok(())
        });
        let n_props = sc.proposals.len();
        let t0 = Instant::now();
        if !opts.pool.joint {
            suppress(&mut sc.found, opts.nms_iou, opts.nms_dist_mm);
        }
        // One scale for every part before ranking: calibrated parts report confidences.
        for i in sc.found.iter_mut() {
            i.score = self.confidence(i.obj_id, i.score);
        }
        rank(&mut sc.found, opts.strategy);
        let mut instances = heapless::Vec::new();
        for i in sc.found.iter().take(opts.max_instances.min(MAX_INSTANCES)) {
            let _ = instances.push(*i);
        }
        tm.rank = t0.elapsed();
        sc.mask = Some(mask);
        sc.renders.reset(0);
        self.detect = sc;
        out?;
        tm.total = t_start.elapsed();
        Ok(Detection {
            instances,
            proposals: n_props,
            timings: tm,
        })
    }

    /// The best verified hypothesis of the parts `parts` (all when empty) for a given box
    /// and mask (the part's visible pixels): the ground-truth-box mode of the verification.
    #[expect(
        clippy::too_many_arguments,
        reason = "one frame's inputs, flat as the daemon passes them"
    )]
    pub fn estimate_verified(
        &mut self,
        rgb: &RgbImage,
        depth: &DepthImage,
        k: &Intrinsics,
        parts: &[u32],
        bbox: BBox,
        mask: &MaskImage,
        opts: &DetectOptions,
    ) -> Result<Option<(Instance, DetectTimings)>, EstimateError> {
        let t_start = Instant::now();
        self.check_parts(parts)?;
        let mut tm = DetectTimings::default();
        let mut sc = std::mem::take(&mut self.detect);
        let v = verifiers(&mut sc.verifiers, opts.verify);
        let ids = self.ids_or_all(parts);
        let eo = &opts.estimate;
        let r = self
            .prepare_query(rgb, depth, bbox, Some(mask), eo.variant)
            .and_then(|(tp, te)| {
                tm.preprocess += tp;
                tm.extract += te;
                let t0 = Instant::now();
                let measured = self.masked_median_depth(eo.min_depth_px);
                tm.pose += t0.elapsed();
                let mut tops = Vec::with_capacity(ids.len());
                for &id in &ids {
                    let t0 = Instant::now();
                    tops.push((id, self.search_part(id, eo, opts.top_k.clamp(1, 64))?));
                    tm.matching += t0.elapsed();
                }
                let tops = tops.iter().map(|(id, t)| (*id, t));
                let hyp = &mut sc.hypotheses;
                let mut best = if opts.pool.sources.templates {
                    self.hypothesise(v, hyp, depth, k, tops, measured, bbox, mask, opts, &mut tm)?
                } else {
                    None
                };
                if opts.pool.sources.ppf {
                    // Point pairs on the given mask's pixels: the box's part alone.
                    let mut found = std::mem::take(&mut sc.found);
                    found.clear();
                    let roi = Some(bbox);
                    let r = self.ppf_candidates(
                        v,
                        depth,
                        k,
                        mask,
                        roi,
                        &ids,
                        Some(mask),
                        opts,
                        &mut tm,
                        &mut found,
                    );
                    for c in &found {
                        if best.is_none_or(|b| c.score > b.score) {
                            best = Some(*c);
                        }
                    }
                    sc.found = found;
                    r?;
                }
                if let Some(b) = best.filter(|b| b.score >= opts.pool.alternative_min_score) {
                    // The best hypothesis turned by its part's near symmetries, judged
                    // within the box as it was.
                    let alts = self.alternatives_of(&[b], depth, k, Some(mask), opts, &mut tm);
                    let t0 = Instant::now();
                    v[0].params = opts.verify;
                    let lead = b.score + opts.pool.alternative_margin;
                    for (_, mut a) in alts {
                        let mesh = self.mesh(a.obj_id).ok_or(EstimateError::NoMesh(a.obj_id))?;
                        a.bbox = bbox;
                        a.verification = v[0].verify(mesh, &a.pose, depth, k, &bbox, Some(mask));
                        a.score = a.verification.score;
                        if a.score > lead && best.is_none_or(|b| a.score > b.score) {
                            best = Some(a);
                        }
                    }
                    tm.verify += t0.elapsed();
                }
                Ok(best)
            });
        self.detect = sc;
        tm.total = t_start.elapsed();
        // Raw: this verification counts the given mask's unexplained pixels and has no
        // work-area outline, another scale than the joint selection's that a calibration
        // is measured on (docs/calibration.md).
        Ok(r?.map(|i| (i, tm)))
    }

    /// The verification score of one pose of part `obj_id` (segment mode's pose), on the
    /// scale of the detection's final scores: `params` in a window around `bbox`, without a
    /// foreground mask, as the joint selection re-verifies every candidate.
    pub fn verify_pose(
        &mut self,
        depth: &DepthImage,
        k: &Intrinsics,
        obj_id: u32,
        pose: &Pose,
        bbox: BBox,
        params: VerifyParams,
    ) -> Result<Verification, EstimateError> {
        let mut sc = std::mem::take(&mut self.detect);
        let r = match self.mesh(obj_id) {
            Some(mesh) => {
                let v = &mut verifiers(&mut sc.verifiers, params)[0];
                Ok(v.verify(mesh, pose, depth, k, &bbox, None))
            }
            None => Err(EstimateError::NoMesh(obj_id)),
        };
        self.detect = sc;
        r
    }

    /// Each hypothesis' part mesh, in order.
    fn meshes_of(&self, hyp: &[Instance]) -> Result<Vec<&Mesh>, EstimateError> {
        self.each_mesh(hyp, Self::mesh)
    }

    /// Each hypothesis' part coarse mesh ([`Engine::coarse_mesh`]), in order.
    fn coarse_meshes_of(&self, hyp: &[Instance]) -> Result<Vec<&Mesh>, EstimateError> {
        self.each_mesh(hyp, Self::coarse_mesh)
    }

    /// `mesh` of each hypothesis' part, in order; a part without one is an error.
    fn each_mesh<'a>(
        &'a self,
        hyp: &[Instance],
        mesh: fn(&'a Self, u32) -> Option<&'a Mesh>,
    ) -> Result<Vec<&'a Mesh>, EstimateError> {
        hyp.iter()
            .map(|h| mesh(self, h.obj_id).ok_or(EstimateError::NoMesh(h.obj_id)))
            .collect()
    }

    fn ids_or_all(&self, parts: &[u32]) -> Vec<u32> {
        if parts.is_empty() {
            self.part_ids()
        } else {
            parts.to_vec()
        }
    }

    fn check_parts(&self, parts: &[u32]) -> Result<(), EstimateError> {
        for id in self.ids_or_all(parts) {
            if self.bank(id).is_none() {
                return Err(EstimateError::UnknownPart {
                    obj_id: id,
                    loaded: self.part_ids(),
                });
            }
            self.mesh(id).ok_or(EstimateError::NoMesh(id))?;
        }
        Ok(())
    }

    /// One proposal (box + mask) with each part's top-k templates (`tops`) and the median
    /// depth under its mask: each template posed and verified (at twice the step when
    /// `fine_k > 0`); the best `fine_k` of all parts are verified again at the full step,
    /// the best of each part among them is refined and re-verified. Returns the best of all.
    #[expect(
        clippy::too_many_arguments,
        reason = "one proposal's inputs and the shared scratch"
    )]
    pub(crate) fn hypothesise<'t>(
        &mut self,
        verifiers: &mut [Verifier],
        hyp: &mut Vec<Instance>,
        depth: &DepthImage,
        k: &Intrinsics,
        tops: impl Iterator<Item = (u32, &'t TopK)>,
        measured: Option<f64>,
        bbox: BBox,
        mask: &MaskImage,
        opts: &DetectOptions,
        tm: &mut DetectTimings,
    ) -> Result<Option<Instance>, EstimateError> {
        let eo = &opts.estimate;
        let fine = opts.verify;
        let two_stage = opts.fine_k > 0;
        let coarse = VerifyParams {
            step: fine.step.max(1) * if two_stage { 2 } else { 1 },
            ..fine
        };
        hyp.clear();
        // Every part's top-k by match score, then the best `max_hypotheses` of them all;
        // each is posed and verified in place.
        for (id, top) in tops {
            hyp.extend(top.as_slice().iter().map(|m| Instance {
                obj_id: id,
                pose: Pose::IDENTITY,
                score: 0.0,
                match_score: m.score,
                template: m.template,
                bbox,
                verification: Verification::default(),
                refined: false,
                flat: false,
            }));
        }
        if opts.max_hypotheses > 0 && hyp.len() > opts.max_hypotheses {
            hyp.sort_by(|a, b| b.match_score.total_cmp(&a.match_score));
            hyp.truncate(opts.max_hypotheses);
        }
        let t0 = Instant::now();
        for h in hyp.iter_mut() {
            h.pose = self
                .pose_with_depth(h.obj_id, h.template, bbox, k, measured, eo)
                .0;
        }
        tm.pose += t0.elapsed();
        let t0 = Instant::now();
        let frame = Frame {
            depth,
            k,
            bbox: &bbox,
            mask,
        };
        // Two stages: the coarse one renders each part's coarse mesh.
        let meshes = if two_stage {
            self.coarse_meshes_of(hyp)?
        } else {
            self.meshes_of(hyp)?
        };
        verify_all(verifiers, coarse, hyp, &meshes, &frame);
        // Best first; among equal scores the earlier (better matched) hypothesis.
        hyp.sort_by(|a, b| b.score.total_cmp(&a.score));
        if two_stage {
            hyp.truncate(opts.fine_k);
            let meshes = self.meshes_of(hyp)?;
            verify_all(verifiers, fine, hyp, &meshes, &frame);
            hyp.sort_by(|a, b| b.score.total_cmp(&a.score));
        }
        tm.verify += t0.elapsed();
        let verifier = &mut verifiers[0];
        verifier.params = fine;
        let mut best: Option<Instance> = None;
        for (i, h) in hyp.iter().enumerate() {
            // Only each part's best hypothesis is refined.
            if hyp[..i].iter().any(|e| e.obj_id == h.obj_id) {
                continue;
            }
            let mut pb = *h;
            if let Refine::Icp(p) = eo.refine {
                let t0 = Instant::now();
                let mesh = self
                    .mesh(pb.obj_id)
                    .ok_or(EstimateError::NoMesh(pb.obj_id))?;
                let (refined, outcome) =
                    guarded_icp(mesh, &pb.pose, depth, Some(mask), k, &bbox, &p);
                tm.refine += t0.elapsed();
                if outcome.accepted {
                    let t0 = Instant::now();
                    let v = verifier.verify(mesh, &refined, depth, k, &bbox, Some(mask));
                    tm.verify += t0.elapsed();
                    if v.score >= pb.score {
                        pb.pose = refined;
                        pb.score = v.score;
                        pb.verification = v;
                        pb.refined = true;
                    }
                }
            }
            if best.is_none_or(|b| pb.score > b.score) {
                best = Some(pb);
            }
        }
        Ok(best)
    }
}

/// What a verification compares against: the measured depth, its camera, the proposal's
/// box and mask.
struct Frame<'a> {
    depth: &'a DepthImage,
    k: &'a Intrinsics,
    bbox: &'a BBox,
    mask: &'a MaskImage,
}

/// The verifiers of `pool`, one per thread of rayon's current pool (made on first use),
/// each set to `params`.
pub(crate) fn verifiers(pool: &mut Vec<Verifier>, params: VerifyParams) -> &mut [Verifier] {
    let n = rayon::current_num_threads().max(1);
    pool.truncate(n);
    while pool.len() < n {
        pool.push(Verifier::new(params));
    }
    for v in pool.iter_mut() {
        v.params = params;
    }
    pool
}

/// Verifies each hypothesis (`meshes[i]` is hypothesis `i`'s part) at its pose with
/// `params`, the hypotheses split into one contiguous share per verifier and the shares
/// run in parallel. Each verification depends only on its own inputs, so the scores are
/// those of one verifier scoring them all in turn.
fn verify_all(
    verifiers: &mut [Verifier],
    params: VerifyParams,
    hyp: &mut [Instance],
    meshes: &[&Mesh],
    f: &Frame<'_>,
) {
    use rayon::prelude::*;
    if hyp.is_empty() {
        return;
    }
    let share = hyp.len().div_ceil(verifiers.len().max(1));
    hyp.par_chunks_mut(share)
        .zip(meshes.par_chunks(share))
        .zip(verifiers.par_iter_mut())
        .for_each(|((hs, ms), v)| {
            v.params = params;
            for (h, m) in hs.iter_mut().zip(ms) {
                h.verification = v.verify(m, &h.pose, f.depth, f.k, f.bbox, Some(f.mask));
                h.score = h.verification.score;
            }
        });
}
