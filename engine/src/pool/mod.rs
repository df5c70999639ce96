//! One hypothesis pool for detection (docs/ppf.md): the point-pair source beside the
//! templates' crop-match-pose, and the joint selection that turns the pool into instances.
//!
//! - [`Sources`]: which sources fill the pool (`[pipeline] hypotheses`).
//! - Point pairs ([`Engine::ppf_candidates`]): the scene cloud of the ROI's foreground
//!   (support plane or reference removed), and with [`Sources::ppf_proposals`] that of
//!   each proposal's blob too, is voted on by every part's [`PpfModel`]; each part's
//!   clusters are verified coarsely, the best refined by the guarded ICP and verified at
//!   the full step.
//! - Joint selection ([`joint_select`]): every candidate of every source is verified once
//!   more on one scale (no proposal mask: surface agreement, free space, outline) while
//!   recording the measured pixels it explains; best first, a candidate that explains
//!   mostly pixels a better one took is dropped, and the others lose the share they
//!   share (Aldoma et al. 2012's global verification, greedy).
//! - Further rounds (`rounds.rs`, [`PoolOptions::rounds`]): the kept instances' pixels
//!   are explained away and the point pairs vote again on the pieces that border them.

use std::time::Instant;

use dcspose_vision::edges::EdgeParams;
use dcspose_vision::geometry::{rotation_angle_deg, Intrinsics, Pose};
use dcspose_vision::image::{BBox, DepthImage, MaskImage};
use dcspose_vision::mesh::Mesh;
use dcspose_vision::ppf::{
    scene_boundary, scene_cloud, BoundaryParams, Oriented, PpfModel, PpfParams, SceneCloudParams,
};
use dcspose_vision::verify::{
    behind_background, OutlineEvidence, Verification, Verifier, VerifyParams,
};
use glam::DVec3;
use rayon::prelude::*;

use crate::detect::{DetectOptions, DetectTimings, Instance};
use crate::estimate::{Engine, EstimateError, Refine};

/// The template a point-pair hypothesis names (it has none).
pub const NO_TEMPLATE: u32 = u32::MAX;

/// Which sources fill the hypothesis pool.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sources {
    /// Crop-match-pose on the proposals' boxes (the paper's method).
    pub templates: bool,
    /// Point-pair voting on the depth of the whole work area's foreground.
    pub ppf: bool,
    /// Point-pair voting within each proposal's blob (its mask and box) as well: the
    /// votes of a blob compete only among themselves, so each blob keeps its own best
    /// clusters of every part (docs/ppf.md "Session 11").
    pub ppf_proposals: bool,
    /// Crop-match-pose on the colour frame's closed regions on the table or the tray, for
    /// the parts too thin for the depth to see (`crate::flat`; docs/ppf.md "Session
    /// 15").
    pub flat: bool,
}

impl Default for Sources {
    fn default() -> Self {
        Self {
            templates: true,
            ppf: true,
            ppf_proposals: true,
            flat: true,
        }
    }
}

/// Settings of the point-pair source and the joint selection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoolOptions {
    /// The sources.
    pub sources: Sources,
    /// Voting settings (a part's model is built with them when its bank is added).
    pub ppf: PpfParams,
    /// Scene normals (the voxel step is each part's sampling step).
    pub scene: SceneCloudParams,
    /// A point-pair hypothesis goes on to ICP when its coarse score reaches this...
    pub coarse_keep: f32,
    /// ...and it is among the best this many of its part.
    pub refine_per_part: usize,
    /// Joint selection (off: the older box and distance suppression).
    pub joint: bool,
    /// A candidate sharing more than this share of its explained pixels with better
    /// ones is dropped.
    pub max_shared: f32,
    /// The joint selection's outline counts the work area's edge (foreground next to
    /// background) as support ([`Verifier::verify_claiming`])...
    pub foreground_outline: bool,
    /// ...and then weighs the outline by this (the verification's `edge_weight`): with
    /// the resting line supported, an outline that runs on into measured surface is the
    /// mark of a part fitted into something else (a stranger, a neighbour).
    pub joint_edge_weight: f32,
    /// The joint selection's outline also counts the colour frame's intensity edges as
    /// support (thin parts, whose outline barely steps the depth)... Off by default: on
    /// the development sets it found more correct poses but let a disc on a stranger
    /// cylinder's top pass its calibrated threshold (docs/ppf.md "RGB edges").
    pub rgb_edges: bool,
    /// ...found with these settings.
    pub edges: EdgeParams,
    /// Point-pair voting within each proposal's blob ([`Sources::ppf_proposals`]):
    /// clusters kept per part and blob...
    pub proposal_hypotheses: usize,
    /// ...and of them refined per part and blob.
    pub proposal_refine: usize,
    /// A blob votes only for this many parts, those whose templates matched its crop
    /// best (0: every part; the templates' source must run, else every part votes).
    pub proposal_parts: usize,
    /// A point-pair hypothesis within the voting's own cluster distance and angle of a
    /// candidate of the same part already in the pool (an earlier blob's, the templates',
    /// a voting that found it too) is dropped before ICP: the pool holds that pose
    /// already, refined and verified. Off by default: ICP from the second start reaches a
    /// better pose often enough that it cost 2-3 points of development tabletop recall
    /// (docs/ppf.md "Session 12").
    pub skip_known: bool,
    /// The joint selection verifies each candidate in the box of its part at its pose
    /// (with the box it came with), not only in the box it came with (a template
    /// hypothesis': its proposal's, which may be smaller than the part there, so that its
    /// outline lies outside the window and a shifted pose loses nothing). On by default
    /// since session 20 (docs/ppf.md "Session 20"): with the support check and the
    /// stranger-like negatives, the development sets gain correct `ok` and no stranger,
    /// and test part 7's calibration no longer meets a negative at 0.992. Session 12 had
    /// left it off: a stranger passed then.
    pub joint_own_box: bool,
    /// The joint selection drops a candidate with more than this share of its surface
    /// points behind the measured background by more than [`Self::behind_tol_mm`] (a
    /// part sunk into the table or the tray: docs/ppf.md "Session 13"; 1: off).
    pub max_behind: f32,
    /// ...the tolerance (mm): sensor noise, the plane's fit and a pose's last degrees.
    pub behind_tol_mm: f64,
    /// The joint selection lets the work area's edge support a plate's lower rim
    /// (`VerifyParams::fg_inward` this many pixels) for plate-like parts only (thinner
    /// than [`PLATE_THIN`] of the diameter, wider than [`PLATE_WIDE`]: a plate lying on
    /// its face has its whole near outline below the foreground's least height); 0: the
    /// verification's own setting for every part (docs/ppf.md "Session 14").
    pub plate_fg_inward: u32,
    /// A plate-like part's outline is edge-supported where the measured depth steps away
    /// by this share of its thickness (at least [`PLATE_MIN_EDGE_JUMP_MM`], at most
    /// `VerifyParams::edge_jump_mm`): a plate lying on the table steps down by its
    /// thickness only, under the 10 mm step a thick part is judged by, so its whole
    /// outline went unsupported while a thick slab of its size was supported (0, the
    /// default: the verification's own step for every part; docs/ppf.md "Session 23").
    pub plate_edge_jump_rel: f32,
    /// Rounds of the whole-area voting (1: one). Each further round explains away the
    /// pixels that the instances kept so far explain (those scoring at least
    /// [`Self::explain_score`]), votes again on the pieces of the foreground left that
    /// border them and runs the joint selection over the old and the new candidates: in a
    /// pile the found parts' points no longer pair with a hidden neighbour's (docs/ppf.md
    /// "Session 18").
    pub rounds: u32,
    /// ...the raw score (the joint selection's, before any calibration) from which a kept
    /// instance's pixels are explained away...
    pub explain_score: f32,
    /// ...and how far (pixels) around each explained pixel the foreground is cleared.
    pub explain_grow_px: u32,
    /// A further round also votes within each of those pieces on its own, as
    /// [`Sources::ppf_proposals`] does within a proposal's blob.
    pub round_blobs: bool,
    /// The whole-area vote ([`Sources::ppf`]) waits for the first joint selection and
    /// votes only on what its instances leave, in the second round: on a tabletop whose
    /// parts the blobs and templates found the area left is small, and a reference no
    /// longer pairs with points of parts already explained (docs/ppf.md "Session 21").
    /// Applies with the joint selection and two rounds or more
    /// ([`Self::defers_whole_area`]); else the whole area votes in the first round. Off
    /// by default: 19-48 % fewer scene points voted on, but on two fresh test sets 5 of
    /// 176 tabletop instances fewer.
    pub defer_whole_area: bool,
    /// After the last joint selection, each instance scoring at least
    /// [`Self::alternative_min_score`] gets at most this many near-symmetric alternatives
    /// (its part's near symmetries, `alternatives.rs`), refined, and the joint selection
    /// runs once more over the instances and their alternatives (0: off), keeping of each
    /// instance and its alternatives one ([`one_of_each_turn`]). With a box and its mask
    /// (`Engine::estimate_verified`) the best hypothesis' alternatives are verified within
    /// the box, and one replaces it when it scores more than
    /// [`Self::alternative_margin`] above it.
    pub alternatives: usize,
    /// ...the least raw score of an instance whose alternatives are tried...
    pub alternative_min_score: f32,
    /// ...and how far (raw score) the best alternative must score above its instance to
    /// take its place.
    pub alternative_margin: f32,
}

impl PoolOptions {
    /// Whether the whole-area vote waits for the second round
    /// ([`Self::defer_whole_area`], with the whole-area source, the joint selection and
    /// at least two rounds).
    pub fn defers_whole_area(&self) -> bool {
        self.defer_whole_area && self.sources.ppf && self.joint && self.rounds >= 2
    }
}

impl DetectOptions {
    /// These options with the point-pair source's cluster and refinement counts set to
    /// those of the voting within one proposal's blob.
    pub fn for_blobs(&self) -> DetectOptions {
        let mut o = self.clone();
        o.pool.ppf.max_hypotheses = self.pool.proposal_hypotheses;
        o.pool.refine_per_part = self.pool.proposal_refine;
        o
    }
}

impl Default for PoolOptions {
    fn default() -> Self {
        Self {
            sources: Sources::default(),
            ppf: PpfParams::default(),
            scene: SceneCloudParams::default(),
            coarse_keep: 0.3,
            refine_per_part: 16,
            joint: true,
            max_shared: 0.3,
            // Chosen on the development sets (docs/ppf.md "Verification").
            foreground_outline: true,
            joint_edge_weight: 0.9,
            rgb_edges: false,
            edges: EdgeParams::default(),
            // Chosen on the development sets (docs/ppf.md "Session 11").
            proposal_hypotheses: 12,
            proposal_refine: 16,
            proposal_parts: 0,
            // Off: it cost recall on the development sets (docs/ppf.md "Session 12").
            skip_known: false,
            // On: docs/ppf.md "Session 20" (off in sessions 12-19).
            joint_own_box: true,
            max_behind: 0.1,
            behind_tol_mm: 10.0,
            plate_fg_inward: 4,
            // Off: 0.5 lifted part 7's correct calibration poses, but on the development
            // sets it cost an instance and two correct `ok` and raised the counter's
            // threshold 0.55 -> 0.69 (docs/ppf.md "Session 23").
            plate_edge_jump_rel: 0.0,
            rounds: 2,
            explain_score: 0.5,
            explain_grow_px: 3,
            round_blobs: true,
            // Off: on the fresh sets t29 and t30 it lost tabletop instances and correct
            // `ok` for 8 % less voting time there (docs/ppf.md "Session 21").
            defer_whole_area: false,
            // Chosen on the development sets (docs/ppf.md "Session 22").
            alternatives: 3,
            alternative_min_score: 0.1,
            alternative_margin: 0.03,
        }
    }
}

/// Builds a part's point-pair model from its mesh, whose diameter is `diameter` (mm).
pub fn build_model(
    mesh: &Mesh,
    diameter: f64,
    params: PpfParams,
) -> Result<PpfModel, EstimateError> {
    PpfModel::build(mesh, diameter, params).map_err(EstimateError::Ppf)
}

/// The box (BOP rule) of `points` (model frame) seen at `pose` by `k`, clamped to the
/// frame; `None` when nothing lies in front of the camera inside it.
pub fn projected_box(points: &[Oriented], pose: &Pose, k: &Intrinsics) -> Option<BBox> {
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for q in points {
        let c = pose.transform(q.p);
        if c.z <= 1.0 {
            continue;
        }
        let u = k.project(c);
        x0 = x0.min(u.x);
        y0 = y0.min(u.y);
        x1 = x1.max(u.x);
        y1 = y1.max(u.y);
    }
    let (w, h) = (k.width as f64 - 1.0, k.height as f64 - 1.0);
    let (x0, y0, x1, y1) = (
        x0.max(0.0).round(),
        y0.max(0.0).round(),
        x1.min(w).round(),
        y1.min(h).round(),
    );
    (x1 > x0 && y1 > y0).then_some(BBox {
        x: x0 as i32,
        y: y0 as i32,
        w: (x1 - x0) as i32,
        h: (y1 - y0) as i32,
    })
}

impl Engine {
    /// The surface points of part `id` the support check projects (model frame, mm): the
    /// point-pair model's samples, else at most about 1,000 of its mesh's vertices.
    fn surface_points(&self, id: u32) -> Vec<DVec3> {
        if let Some(m) = self.ppf_model(id) {
            return m.points().iter().map(|q| q.p).collect();
        }
        let Some(mesh) = self.mesh(id) else {
            return Vec::new();
        };
        let stride = mesh.vertices.len().div_ceil(1000).max(1);
        mesh.vertices
            .iter()
            .step_by(stride)
            .map(|v| v.as_dvec3())
            .collect()
    }

    /// Point-pair candidates of the parts `ids` in the foreground `fg` (row-major,
    /// non-zero = foreground) of `roi`, appended to `out`: each part's clusters verified
    /// at twice the step, the best `refine_per_part` above `coarse_keep` refined (guarded
    /// ICP, when the options refine) and verified at the full step. `known` is the part's
    /// mask when a box and mask were given (verification then counts the mask's pixels
    /// the hypothesis leaves unexplained, as for the templates' hypotheses).
    #[expect(
        clippy::too_many_arguments,
        reason = "one frame's inputs and the shared scratch"
    )]
    pub(crate) fn ppf_candidates(
        &self,
        verifiers: &mut [Verifier],
        depth: &DepthImage,
        k: &Intrinsics,
        fg: &MaskImage,
        roi: Option<BBox>,
        ids: &[u32],
        known: Option<&MaskImage>,
        opts: &DetectOptions,
        tm: &mut DetectTimings,
        out: &mut Vec<Instance>,
    ) -> Result<(), EstimateError> {
        let po = &opts.pool;
        let mut clouds: Vec<(f64, Vec<Oriented>)> = Vec::new();
        // The foreground's outline points, per sampling step (boundary pairs only).
        let mut outlines: Vec<(f64, Vec<Oriented>)> = Vec::new();
        let fine = opts.verify;
        let coarse = VerifyParams {
            step: fine.step.max(1) * 2,
            ..fine
        };
        for &id in ids {
            let Some(model) = self.ppf_model(id) else {
                continue;
            };
            let mesh = self.mesh(id).ok_or(EstimateError::NoMesh(id))?;
            let coarse_mesh = self.coarse_mesh(id).unwrap_or(mesh);
            let t0 = Instant::now();
            let step = model.sample_step();
            let at = match clouds.iter().position(|(s, _)| (s - step).abs() < 0.05) {
                Some(i) => i,
                None => {
                    let params = SceneCloudParams { step, ..po.scene };
                    clouds.push((step, scene_cloud(depth, k, &fg.data, roi, &params).0));
                    clouds.len() - 1
                }
            };
            let edges: &[Oriented] = if model.edges().is_empty() {
                &[]
            } else {
                let at = match outlines.iter().position(|(s, _)| (s - step).abs() < 0.05) {
                    Some(i) => i,
                    None => {
                        let b = BoundaryParams::default();
                        outlines.push((step, scene_boundary(depth, k, &fg.data, roi, step, &b)));
                        outlines.len() - 1
                    }
                };
                &outlines[at].1
            };
            let votes = model.vote_with_edges(&clouds[at].1, edges, &po.ppf);
            tm.ppf += t0.elapsed();
            tm.ppf_points += clouds[at].1.len() as u64;
            let mut hyp: Vec<Instance> = votes
                .iter()
                .filter_map(|h| {
                    let bbox = projected_box(model.points(), &h.pose, k)?;
                    Some(Instance {
                        obj_id: id,
                        pose: h.pose,
                        score: 0.0,
                        match_score: h.strength,
                        template: NO_TEMPLATE,
                        bbox,
                        verification: Verification::default(),
                        refined: false,
                        flat: false,
                    })
                })
                .collect();
            let t0 = Instant::now();
            verify_each(verifiers, coarse, &mut hyp, coarse_mesh, depth, k, known);
            tm.verify += t0.elapsed();
            hyp.retain(|h| h.score >= po.coarse_keep);
            if po.skip_known {
                let (near, turn) = (
                    po.ppf.cluster_dist_rel * model.diameter(),
                    po.ppf.cluster_angle_deg,
                );
                hyp.retain(|h| {
                    !out.iter()
                        .any(|o| o.obj_id == id && same_pose(&o.pose, &h.pose, near, turn))
                });
            }
            hyp.sort_by(|a, b| b.score.total_cmp(&a.score));
            hyp.truncate(po.refine_per_part);
            if let Refine::Icp(p) = opts.estimate.refine {
                let t0 = Instant::now();
                let parts = vec![(Some(mesh), Some(model.points())); hyp.len()];
                alternatives::refine_all(&mut hyp, &parts, depth, Some(fg), k, &p);
                tm.refine += t0.elapsed();
            }
            let t0 = Instant::now();
            verify_each(verifiers, fine, &mut hyp, mesh, depth, k, known);
            tm.verify += t0.elapsed();
            out.extend(hyp.into_iter().filter(|h| h.score >= opts.min_score));
        }
        Ok(())
    }

    /// Joint selection over `cands` (see the module header), in place: the survivors,
    /// best first, with their scores on the common scale. With `explain`, `claimed` is
    /// left holding the pixels of the survivors scoring at least that (else all of
    /// theirs). Each `(a, i)` of `turned` says that candidate `a` is a near-symmetric
    /// alternative of candidate `i` (`alternatives.rs`): of `i` and its alternatives only
    /// one stays in the selection, `i` unless an alternative scores more than
    /// [`PoolOptions::alternative_margin`] above it (then the best such).
    #[expect(
        clippy::too_many_arguments,
        reason = "one frame's inputs and the shared scratch"
    )]
    pub(crate) fn joint_select(
        &self,
        verifiers: &mut [Verifier],
        cands: &mut Vec<Instance>,
        depth: &DepthImage,
        k: &Intrinsics,
        evidence: OutlineEvidence<'_>,
        opts: &DetectOptions,
        claimed: &mut Vec<u8>,
        explain: Option<f32>,
        turned: &[(usize, usize)],
    ) -> Result<(), EstimateError> {
        // What the physical support check measures against (every candidate's part's
        // surface points: the point-pair model's, else the mesh's vertices).
        // (Taken before the outline's own filter of the foreground, below.)
        let background = evidence.foreground.filter(|_| opts.pool.max_behind < 1.0);
        let mut surfaces: Vec<(u32, Vec<DVec3>)> = Vec::new();
        if background.is_some() {
            for c in cands.iter() {
                if !surfaces.iter().any(|(id, _)| *id == c.obj_id) {
                    surfaces.push((c.obj_id, self.surface_points(c.obj_id)));
                }
            }
        }
        let surface_of = |id: u32| -> &[DVec3] {
            surfaces
                .iter()
                .find(|(i, _)| *i == id)
                .map_or(&[], |(_, p)| p.as_slice())
        };
        // The intensity edges count for every part with `rgb_edges`, else for the flat
        // parts only (their outline does not step the depth: `crate::flat`).
        let all_edges = evidence.edges.filter(|_| opts.pool.rgb_edges);
        let flat_edges = evidence.edges.filter(|_| opts.pool.sources.flat);
        let evidence = OutlineEvidence {
            foreground: evidence.foreground.filter(|_| opts.pool.foreground_outline),
            edges: all_edges,
        };
        // The flat source's candidates (a flat part in a region on the background); a
        // flat part's pose from another source (fitted onto a part's face, into a ring)
        // is judged by the depth alone.
        let on_flat = |c: &Instance| c.flat && flat_edges.is_some();
        let evidence_of = |c: &Instance| OutlineEvidence {
            edges: if on_flat(c) {
                flat_edges
            } else {
                evidence.edges
            },
            ..evidence
        };
        let meshes: Vec<&Mesh> = cands
            .iter()
            .map(|c| self.mesh(c.obj_id).ok_or(EstimateError::NoMesh(c.obj_id)))
            .collect::<Result<_, _>>()?;
        // With `joint_own_box`, each candidate is judged in a window around the part at
        // its pose, not only around the box it came with: a template hypothesis carries
        // its proposal's box, and a part larger than that box fills the whole window, so
        // that it has no outline to check (docs/ppf.md "Session 12").
        let windows: Vec<BBox> = cands
            .iter()
            .map(|c| {
                let own = self.ppf_model(c.obj_id).filter(|_| opts.pool.joint_own_box);
                judging_window(&c.bbox, own.map(|m| m.points()), &c.pose, k)
            })
            .collect();
        let params = if evidence.foreground.is_some()
            || evidence.edges.is_some()
            || cands.iter().any(on_flat)
        {
            VerifyParams {
                edge_weight: opts.pool.joint_edge_weight,
                ..opts.verify
            }
        } else {
            opts.verify
        };
        let po = &opts.pool;
        // Plate-like parts' lower rim and outline step (`PoolOptions::plate_fg_inward`,
        // `PoolOptions::plate_edge_jump_rel`): (part, fg_inward, edge_jump_mm).
        let mut plates: Vec<(u32, u32, f32)> = Vec::new();
        for c in cands.iter() {
            if !plates.iter().any(|p| p.0 == c.obj_id) {
                let thickness = self
                    .ppf_model(c.obj_id)
                    .filter(|m| plate_like(m.extents(), m.diameter()))
                    .map(|m| m.extents()[0] as f32);
                let inward = match thickness {
                    Some(_) if po.plate_fg_inward > 0 => po.plate_fg_inward,
                    _ => params.fg_inward,
                };
                plates.push((
                    c.obj_id,
                    inward,
                    plate_edge_jump(thickness, po.plate_edge_jump_rel, params.edge_jump_mm),
                ));
            }
        }
        let plate_of = |id: u32| {
            plates
                .iter()
                .find(|p| p.0 == id)
                .map_or((params.fg_inward, params.edge_jump_mm), |p| (p.1, p.2))
        };
        let share = cands.len().div_ceil(verifiers.len().max(1)).max(1);
        let mut claims: Vec<Vec<u32>> = vec![Vec::new(); cands.len()];
        cands
            .par_chunks_mut(share)
            .zip(claims.par_chunks_mut(share))
            .zip(meshes.par_chunks(share))
            .zip(windows.par_chunks(share))
            .zip(verifiers.par_iter_mut())
            .for_each(|((((cs, cl), ms), ws), v)| {
                for (((c, list), m), w) in cs.iter_mut().zip(cl.iter_mut()).zip(ms).zip(ws) {
                    // A flat part on the background: any intensity edge is its outline
                    // (the parallel-surface rule is for creases of parts the depth sees).
                    let (fg_inward, edge_jump_mm) = plate_of(c.obj_id);
                    v.params = VerifyParams {
                        fg_inward,
                        edge_jump_mm,
                        edge_slope_tol: if on_flat(c) {
                            crate::flat::FLAT_EDGE_SLOPE_TOL
                        } else {
                            params.edge_slope_tol
                        },
                        ..params
                    };
                    c.verification = v.verify_claiming(
                        m,
                        &c.pose,
                        depth,
                        k,
                        w,
                        None,
                        evidence_of(c),
                        Some(list),
                    );
                    c.score = c.verification.score;
                    let surface = surface_of(c.obj_id);
                    if background.is_some_and(|bg| sunk(surface, &c.pose, depth, bg, k, po)) {
                        // Sunk into the table or the tray: no part can be there.
                        c.score = 0.0;
                        c.verification.plausible = false;
                        list.clear();
                    }
                }
            });
        let mut scores: Vec<f32> = cands.iter().map(|c| c.score).collect();
        one_of_each_turn(&mut scores, turned, opts.pool.alternative_margin);
        let n_px = (k.width * k.height) as usize;
        let chosen = select(
            &scores,
            &claims,
            n_px,
            opts.pool.max_shared,
            opts.min_score,
            claimed,
        );
        if let Some(least) = explain {
            // What the next round leaves out: the pixels of the instances kept with at
            // least `least`.
            claimed.iter_mut().for_each(|c| *c = 0);
            for &(i, score) in &chosen {
                if score >= least {
                    for &p in &claims[i] {
                        claimed[p as usize] = 1;
                    }
                }
            }
        }
        *cands = chosen
            .into_iter()
            .map(|(i, score)| Instance { score, ..cands[i] })
            .collect();
        Ok(())
    }
}

/// Of each candidate and its near-symmetric alternatives (`turned`: `(alternative,
/// candidate)` index pairs into `scores`) only one keeps its score, the others get 0: the
/// candidate, unless an alternative scores more than `margin` above it (then the best
/// such). A turned pose that verifies about as well is a coin's toss, not evidence.
pub fn one_of_each_turn(scores: &mut [f32], turned: &[(usize, usize)], margin: f32) {
    let mut best: Vec<(usize, usize, f32)> = Vec::new();
    for &(a, i) in turned {
        let lead = match best.iter_mut().find(|b| b.0 == i) {
            Some(b) => b,
            None => {
                best.push((i, i, scores[i] + margin));
                best.last_mut().expect("pushed")
            }
        };
        if scores[a] > lead.2 {
            (lead.1, lead.2) = (a, scores[a]);
        }
    }
    for &(a, i) in turned {
        let winner = best.iter().find(|b| b.0 == i).map_or(i, |b| b.1);
        if winner != a {
            scores[a] = 0.0;
        }
        if winner != i {
            scores[i] = 0.0;
        }
    }
}

/// Whether the part whose surface points are `surface` (model frame) would, at `pose`,
/// lie with more than [`PoolOptions::max_behind`] of them behind the measured background
/// (`depth` where `fg` is zero) by more than [`PoolOptions::behind_tol_mm`]: sunk into
/// the table or the tray. Never with the check off (`max_behind` >= 1).
pub fn sunk(
    surface: &[DVec3],
    pose: &Pose,
    depth: &DepthImage,
    fg: &MaskImage,
    k: &Intrinsics,
    po: &PoolOptions,
) -> bool {
    po.max_behind < 1.0
        && behind_background(
            surface.iter().copied(),
            pose,
            depth,
            fg,
            k,
            po.behind_tol_mm,
        )
        .behind_share()
            > po.max_behind
}

/// The window the joint selection judges a candidate in: the box it came with
/// (`came_with`), grown to hold its part's projection at `pose` when `points` (the part's
/// model points) are given ([`PoolOptions::joint_own_box`]).
pub fn judging_window(
    came_with: &BBox,
    points: Option<&[Oriented]>,
    pose: &Pose,
    k: &Intrinsics,
) -> BBox {
    points
        .and_then(|p| projected_box(p, pose, k))
        .map_or(*came_with, |b| union(&b, came_with))
}

/// The smallest box holding `a` and `b`.
pub fn union(a: &BBox, b: &BBox) -> BBox {
    let (x0, y0) = (a.x.min(b.x), a.y.min(b.y));
    let (x1, y1) = ((a.x + a.w).max(b.x + b.w), (a.y + a.h).max(b.y + b.h));
    BBox {
        x: x0,
        y: y0,
        w: x1 - x0,
        h: y1 - y0,
    }
}

/// Whether `a` and `b` are one pose to the voting's clustering: centres within `near`
/// (mm) and rotations within `turn` degrees.
pub fn same_pose(a: &Pose, b: &Pose, near: f64, turn: f64) -> bool {
    a.t.distance(b.t) <= near && rotation_angle_deg(&a.r, &b.r) <= turn
}

/// The `n` parts of `ids` whose best template match (`best[j]` for `ids[j]`; `None`: no
/// match) is highest, best first (ties keep `ids`' order), into `out`: the parts one
/// blob votes for when [`PoolOptions::proposal_parts`] limits them.
pub fn best_matched(
    ids: &[u32],
    best: impl Iterator<Item = Option<f32>>,
    n: usize,
    out: &mut Vec<u32>,
) {
    let mut ranked: Vec<(f32, u32)> = ids
        .iter()
        .zip(best)
        .map(|(&id, s)| (s.unwrap_or(f32::NEG_INFINITY), id))
        .collect();
    ranked.sort_by(|a, b| b.0.total_cmp(&a.0));
    out.clear();
    out.extend(ranked.iter().take(n).map(|r| r.1));
}

/// The greedy joint selection: candidates `scores[i]` explaining the pixels `claims[i]`
/// (indices below `n_px`), best first; one sharing more than `max_shared` of its pixels
/// with those already chosen is dropped, the others keep `score x (1 - shared)` when that
/// reaches `min_score`. Returns `(index, score)` in the order chosen. `claimed` is scratch.
pub fn select(
    scores: &[f32],
    claims: &[Vec<u32>],
    n_px: usize,
    max_shared: f32,
    min_score: f32,
    claimed: &mut Vec<u8>,
) -> Vec<(usize, f32)> {
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    claimed.clear();
    claimed.resize(n_px, 0);
    let mut kept = Vec::with_capacity(scores.len());
    for i in order {
        let list = &claims[i];
        if list.is_empty() {
            continue;
        }
        let taken = list.iter().filter(|&&p| claimed[p as usize] != 0).count();
        let shared = taken as f32 / list.len() as f32;
        if shared > max_shared {
            continue;
        }
        let score = scores[i] * (1.0 - shared);
        if score < min_score {
            continue;
        }
        for &p in list {
            claimed[p as usize] = 1;
        }
        kept.push((i, score));
    }
    kept
}

/// Verifies each hypothesis of one part (`mesh`) with `params` (and the part's mask when
/// known), in parallel (one verifier per share).
fn verify_each(
    verifiers: &mut [Verifier],
    params: VerifyParams,
    hyp: &mut [Instance],
    mesh: &Mesh,
    depth: &DepthImage,
    k: &Intrinsics,
    known: Option<&MaskImage>,
) {
    if hyp.is_empty() {
        return;
    }
    let share = hyp.len().div_ceil(verifiers.len().max(1)).max(1);
    hyp.par_chunks_mut(share)
        .zip(verifiers.par_iter_mut())
        .for_each(|(hs, v)| {
            v.params = params;
            for h in hs {
                h.verification = v.verify(mesh, &h.pose, depth, k, &h.bbox, known);
                h.score = h.verification.score;
            }
        });
}

mod alternatives;
mod plate;
mod rounds;

pub use plate::{plate_edge_jump, plate_like, PLATE_MIN_EDGE_JUMP_MM, PLATE_THIN, PLATE_WIDE};
pub use rounds::{components, explain_away, touched_pieces};

#[cfg(test)]
mod tests;
