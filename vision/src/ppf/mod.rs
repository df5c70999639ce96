//! Point-pair-feature voting (Drost et al., CVPR 2010, with Hinterstoisser et al. 2016's
//! and Vidal et al. 2018's refinements): pose hypotheses for a part straight from the
//! scene's depth, with no segmentation (docs/ppf.md).
//!
//! - The *model description* ([`PpfModel`]) is the part's surface sampled every
//!   `sample_step` (a fraction of its diameter) with outward normals, and a table from
//!   each quantised point pair feature `F = (|d|, ∠(n1, d), ∠(n2, d), ∠(n1, n2))` to the
//!   model pairs that have it and their angle `α_m` about the first point's normal.
//! - *Voting* ([`PpfModel::vote`]): every `ref_stride`-th scene point is a reference; it
//!   pairs with every scene point within the diameter, looks the pair's feature up (and,
//!   with `spread`, the neighbouring feature bins a noisy measurement may have fallen
//!   into), and each model pair found votes for (model point, `α = α_s - α_m`) in the
//!   reference's accumulator; one scene pair votes at most once per accumulator cell.
//!   The peak is a pose: the reference lies on that model point, turned by `α`.
//! - *Clustering*: the references' poses, best first, are grouped when within
//!   `cluster_dist` and `cluster_angle_deg`; a cluster's votes are its members' sum and its
//!   pose its best member's. The best `max_hypotheses` clusters are the hypotheses.
//!
//! Coplanar pairs (parallel normals, both perpendicular to the pair's direction) are the
//! most common pairs of a flat part and say little about where it is: only one in
//! `planar_keep` is stored. Symmetric parts give several equal peaks: they stay as
//! separate hypotheses, and verification chooses.

mod cloud;
#[cfg(test)]
mod tests;

mod accumulator;
mod boundary;
mod symmetry;
mod visible;
use accumulator::{Accumulator, Seen};
pub use boundary::{sample_creases, scene_boundary, BoundaryParams};
pub use cloud::{
    covariance, largest_axis, least_axis, open_share, principal_extents, sample_mesh, scene_cloud,
    voxel_thin, Oriented, SceneCloudParams, TWO_SIDED_SHARE,
};
pub use symmetry::{near_symmetries, NearSymmetry, NearSymmetryParams, HALF_TURN_STEP_DEG};
pub use visible::{seen_from_outside, visible_sides, VisibleParams};

use glam::{DMat3, DQuat, DVec3};
use rayon::prelude::*;

use crate::geometry::Pose;
use crate::mesh::Mesh;

/// Point-pair-feature settings (fractions of the part's diameter where relative).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PpfParams {
    /// Surface sampling step, a fraction of the diameter.
    pub sample_step_rel: f64,
    /// Distance quantisation step, a fraction of the diameter.
    pub dist_step_rel: f64,
    /// Angle bins over a full turn (feature angles span half a turn: half as many bins).
    pub angle_bins: u32,
    /// Keep one coplanar model pair in this many.
    pub planar_keep: u32,
    /// Every this-many-th scene point is a reference point.
    pub ref_stride: usize,
    /// Look up the neighbouring feature bins too.
    pub spread: bool,
    /// Poses within this fraction of the diameter...
    pub cluster_dist_rel: f64,
    /// ...and this angle (degrees) are one cluster.
    pub cluster_angle_deg: f64,
    /// Hypotheses returned (the best clusters).
    pub max_hypotheses: usize,
    /// At most this many reference points (the stride grows on large clouds).
    pub max_refs: usize,
    /// At most this many scene points a reference pairs with (every n-th on larger
    /// clouds).
    pub max_partners: usize,
    /// At most this many model pairs per feature key (0: no cap): a key that many
    /// pairs share (a part's flat faces, its long parallel edges) says little about
    /// where a scene pair lies on the part, and each of its scene pairs would cast that
    /// many votes; an evenly spaced subset is kept (the voting's cost is bounded by
    /// `max_partners x max_per_key` per reference).
    pub max_per_key: u32,
    /// A reference casts a (feature key, scene angle bin) only once (Vidal et al. 2018):
    /// the many scene pairs of a flat face that fall on one key with one angle would each
    /// cast that key's votes again; voting is cheaper and flat faces do not outvote the
    /// part's shape.
    pub skip_repeats: bool,
    /// Surface-to-boundary pairs as well ([`boundary`]): the model holds its creases'
    /// points and their table, and a reference votes with the scene's outline points too
    /// (docs/ppf.md "Session 14").
    pub boundary: bool,
    /// At most this many model points (0: no cap): a part whose surface at
    /// `sample_step_rel` gives more (much surface for its diameter: fine teeth, inner
    /// faces, a triangle soup) is sampled coarser until it fits, and its scene cloud with
    /// it ([`PpfModel::sample_step`]). The table grows with the square of the points and
    /// the votes of a scene pair with it (docs/ppf.md "Session 15").
    pub max_points: usize,
    /// Poses a reference point gives: its accumulator's best cells, each with at least
    /// `peak_ratio` of the best one's votes (Drost et al. keep every peak within 90 %).
    /// On a part's face many (model point, angle) cells are nearly as good, and in a
    /// pile the best of one reference is often a neighbour's or a turned pose; the
    /// right one then still gets its vote and its cluster grows (docs/ppf.md "Session
    /// 16").
    pub peaks_per_ref: usize,
    /// See [`Self::peaks_per_ref`].
    pub peak_ratio: f32,
    /// Keep only the model samples that a camera outside the part can see
    /// ([`seen_from_outside`]): inner faces and a triangle soup's inward copies are
    /// left out of the table, and faces wound the wrong way get their outward normal (docs/ppf.md "Session 23").
    pub visible_only: bool,
}

impl Default for PpfParams {
    fn default() -> Self {
        Self {
            sample_step_rel: 0.07,
            dist_step_rel: 0.05,
            angle_bins: 30,
            planar_keep: 4,
            ref_stride: 5,
            spread: true,
            cluster_dist_rel: 0.1,
            cluster_angle_deg: 30.0,
            max_hypotheses: 12,
            max_refs: 400,
            max_partners: 2500,
            max_per_key: 0,
            // Off: on the session-10 test set it let more strangers pass (docs/ppf.md).
            skip_repeats: false,
            // Off: measured in session 14 (docs/ppf.md).
            boundary: false,
            // Off (docs/ppf.md "Session 15"): 1,000 cost one development instance of
            // 112 for 1.8 x faster voting on heavy parts, but on two fresh test sets the
            // triangle soup lost most of its instances.
            max_points: 0,
            // One (docs/ppf.md "Session 16"): 5 within 0.8 gained 8 development instances
            // of 200, then lost 4 of 201 on fresh test sets and gave an empty tray an `ok`.
            peaks_per_ref: 1,
            peak_ratio: 0.8,
            visible_only: true,
        }
    }
}

/// A model pair in the feature table: its first point and its angle about that point's
/// normal.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Entry {
    point: u16,
    /// `α_m` in turns, fixed point (65536 = a full turn).
    alpha: u16,
}

/// An angle in `[-π, π]` as a fixed-point fraction of a turn (65536 = a full turn).
fn turn16(a: f64) -> u16 {
    (a.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU * 65536.0) as i64 as u16
}

/// One pose hypothesis from the votes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PpfHypothesis {
    /// Model-to-camera pose (mm).
    pub pose: Pose,
    /// The cluster's votes.
    pub votes: f32,
    /// The cluster's votes over the most a reference could get (its scene pairs): a
    /// rough 0..1 strength, comparable between parts.
    pub strength: f32,
}

/// A part's point-pair model description.
#[derive(Clone, Debug, PartialEq)]
pub struct PpfModel {
    params: PpfParams,
    diameter: f64,
    points: Vec<Oriented>,
    /// Each model point's rotation taking its normal onto +x.
    frames: Vec<DMat3>,
    /// CSR table: the entries of feature key `f` are `entries[offsets[f]..offsets[f + 1]]`.
    offsets: Vec<u32>,
    entries: Vec<Entry>,
    /// The points' extents along their principal axes, smallest first
    /// ([`principal_extents`]).
    extents: [f64; 3],
    /// The points' mean and their least-variance axis (unit): a plate's centre and
    /// thickness direction.
    centre: DVec3,
    thin_axis: DVec3,
    /// Boundary points (creases; the direction in `n`) and the surface-to-boundary table
    /// (empty without [`PpfParams::boundary`]).
    edges: Vec<Oriented>,
    s2b_offsets: Vec<u32>,
    s2b_entries: Vec<Entry>,
}

/// Why a model description could not be made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PpfError {
    /// The mesh has no surface.
    #[error("the mesh has no surface to sample")]
    Empty,
    /// Too many model points for the table's indices.
    #[error("{0} model points: more than the 65536 a model may have (raise sample_step_rel)")]
    TooManyPoints(usize),
    /// Settings out of range.
    #[error("point-pair settings out of range: {0}")]
    Params(&'static str),
}

impl PpfModel {
    /// Builds the description of `mesh` (mm) whose diameter is `diameter` (mm).
    pub fn build(mesh: &Mesh, diameter: f64, params: PpfParams) -> Result<Self, PpfError> {
        check(&params, diameter)?;
        let mut params = params;
        let mut step = params.sample_step_rel * diameter;
        let visible_only = params.visible_only;
        let sample = |step: f64| {
            let all = sample_mesh(mesh, step);
            if !visible_only {
                return all;
            }
            seen_from_outside(mesh, &all, step, &VisibleParams::default())
        };
        let mut points = sample(step);
        // Too much surface for the diameter: coarser, by the square root of the excess
        // (the count goes with the area), until it fits.
        while params.max_points > 0 && points.len() > params.max_points {
            let grow = (points.len() as f64 / params.max_points as f64).sqrt() * 1.02;
            step *= grow;
            params.sample_step_rel = step / diameter;
            check(&params, diameter)?;
            points = sample(step);
        }
        let mut model = Self::from_points(points, diameter, params)?;
        if params.boundary {
            let crease = BoundaryParams::default().crease_deg;
            model.edges = sample_creases(mesh, step, crease);
            let q = Quant::new(&params, diameter);
            (model.s2b_offsets, model.s2b_entries) =
                boundary::s2b_table(&model.points, &model.frames, &model.edges, &q, diameter);
        }
        Ok(model)
    }

    /// The sampled surface's extents along its principal axes (mm), smallest first: a
    /// plate's thickness, width and length.
    pub fn extents(&self) -> [f64; 3] {
        self.extents
    }

    /// The sampled points' mean (mm, model frame).
    pub fn centre(&self) -> DVec3 {
        self.centre
    }

    /// The sampled points' least-variance axis (unit, model frame): a plate's thickness
    /// direction.
    pub fn thin_axis(&self) -> DVec3 {
        self.thin_axis
    }

    /// The boundary points (creases; direction in `n`), empty without
    /// [`PpfParams::boundary`].
    pub fn edges(&self) -> &[Oriented] {
        &self.edges
    }

    /// Builds the description from sampled oriented points (what a model file stores).
    pub fn from_points(
        points: Vec<Oriented>,
        diameter: f64,
        params: PpfParams,
    ) -> Result<Self, PpfError> {
        check(&params, diameter)?;
        if points.len() < 2 {
            return Err(PpfError::Empty);
        }
        if points.len() > 65_536 {
            return Err(PpfError::TooManyPoints(points.len()));
        }
        let frames: Vec<DMat3> = points.iter().map(|q| to_x(q.n)).collect();
        let q = Quant::new(&params, diameter);
        let n_keys = q.n_keys();
        let planar_cos = (q.angle_step * 0.5).cos();
        let mut pairs: Vec<(u32, Entry)> = Vec::new();
        for (i, a) in points.iter().enumerate() {
            for (j, b) in points.iter().enumerate() {
                if i == j {
                    continue;
                }
                let Some(f) = feature(a, b) else { continue };
                if f.0 > diameter {
                    continue;
                }
                let planar = a.n.dot(b.n) > planar_cos
                    && f.1.cos().abs() < (q.angle_step * 0.5).sin()
                    && f.2.cos().abs() < (q.angle_step * 0.5).sin();
                if planar && (i + j) % params.planar_keep.max(1) as usize != 0 {
                    continue;
                }
                let key = q.key(q.bins(&f));
                let alpha = turn16(angle_about_x(&frames[i], b.p - a.p));
                pairs.push((
                    key as u32,
                    Entry {
                        point: i as u16,
                        alpha,
                    },
                ));
            }
        }
        let (offsets, entries) = csr(n_keys, pairs);
        let (offsets, entries) = cap_per_key(offsets, entries, params.max_per_key);
        let positions: Vec<DVec3> = points.iter().map(|q| q.p).collect();
        let extents = principal_extents(&positions);
        let centre = positions.iter().copied().sum::<DVec3>() / positions.len() as f64;
        let thin_axis = least_axis(&covariance(&positions)).unwrap_or(DVec3::Z);
        Ok(Self {
            params,
            diameter,
            points,
            frames,
            offsets,
            entries,
            extents,
            centre,
            thin_axis,
            edges: Vec::new(),
            s2b_offsets: Vec::new(),
            s2b_entries: Vec::new(),
        })
    }

    /// The settings.
    pub fn params(&self) -> &PpfParams {
        &self.params
    }

    /// The part's diameter (mm).
    pub fn diameter(&self) -> f64 {
        self.diameter
    }

    /// The sampling step (mm): the scene cloud must be thinned to the same.
    pub fn sample_step(&self) -> f64 {
        self.params.sample_step_rel * self.diameter
    }

    /// The sampled model points.
    pub fn points(&self) -> &[Oriented] {
        &self.points
    }

    /// Model pairs in the table.
    pub fn pairs(&self) -> usize {
        self.entries.len()
    }

    /// Votes for poses of the part in the scene cloud `scene` (thinned to
    /// [`Self::sample_step`]) and returns the best clusters, strongest first.
    pub fn vote(&self, scene: &[Oriented]) -> Vec<PpfHypothesis> {
        self.vote_with(scene, &self.params)
    }

    /// [`Self::vote`] with the voting settings of `voting` (`ref_stride`, `spread`, the
    /// clustering and `max_hypotheses`); the quantisation stays the model's own.
    pub fn vote_with(&self, scene: &[Oriented], voting: &PpfParams) -> Vec<PpfHypothesis> {
        self.vote_with_edges(scene, &[], voting)
    }

    /// [`Self::vote_with`], each reference pairing with the scene's outline points `edges`
    /// (direction in `n`: [`scene_boundary`]) too when the model has its boundary table.
    pub fn vote_with_edges(
        &self,
        scene: &[Oriented],
        edges: &[Oriented],
        voting: &PpfParams,
    ) -> Vec<PpfHypothesis> {
        let p = &PpfParams {
            ref_stride: voting.ref_stride,
            spread: voting.spread,
            cluster_dist_rel: voting.cluster_dist_rel,
            cluster_angle_deg: voting.cluster_angle_deg,
            max_hypotheses: voting.max_hypotheses,
            max_refs: voting.max_refs,
            max_partners: voting.max_partners,
            skip_repeats: voting.skip_repeats,
            peaks_per_ref: voting.peaks_per_ref,
            peak_ratio: voting.peak_ratio,
            ..self.params
        };
        let q = Quant::new(p, self.diameter);
        let n_alpha = p.angle_bins.max(1) as usize;
        let cells = self.points.len() * n_alpha;
        let d2 = self.diameter * self.diameter;
        // Large clouds (a close camera, a full bin): fewer references and partners, so
        // that one part's voting stays bounded.
        let ref_stride = p
            .ref_stride
            .max(1)
            .max(scene.len().div_ceil(p.max_refs.max(1)));
        let partner_stride = scene.len().div_ceil(p.max_partners.max(1)).max(1);
        let refs: Vec<usize> = (0..scene.len()).step_by(ref_stride).collect();
        let peaks: Vec<Vec<(Pose, f32, u32)>> = refs
            .par_iter()
            .map_init(
                || {
                    let seen = Seen::new(if p.skip_repeats { q.n_keys() } else { 0 });
                    (Accumulator::new(cells), seen)
                },
                |(acc, seen), &r| {
                    acc.next_reference();
                    seen.next_reference();
                    let s = &scene[r];
                    let rs = to_x(s.n);
                    let mut n_pairs = 0u32;
                    for (j, t) in scene.iter().enumerate().step_by(partner_stride) {
                        if j == r || (t.p - s.p).length_squared() > d2 {
                            continue;
                        }
                        let Some(f) = feature(s, t) else { continue };
                        n_pairs += 1;
                        acc.next_pair();
                        let alpha_s = turn16(angle_about_x(&rs, t.p - s.p));
                        let alpha_bin = (alpha_s as usize * n_alpha) >> 16;
                        let bins = q.bins(&f);
                        let entries = |key: usize| keyed(&self.offsets, &self.entries, key);
                        if p.spread {
                            // Neighbouring bins may hold the same model pair's cell: one
                            // vote per scene pair and cell.
                            q.spread(&f, bins, &mut |key| {
                                if p.skip_repeats && !seen.first(key, alpha_bin) {
                                    return;
                                }
                                acc.cast_once(entries(key), alpha_s, n_alpha);
                            });
                        } else {
                            let key = q.key(bins);
                            if p.skip_repeats && !seen.first(key, alpha_bin) {
                                continue;
                            }
                            acc.cast(entries(key), alpha_s, n_alpha);
                        }
                    }
                    if !self.s2b_entries.is_empty() {
                        for t in edges {
                            if (t.p - s.p).length_squared() > d2 {
                                continue;
                            }
                            let Some(f) = boundary::s2b_feature(s, t) else {
                                continue;
                            };
                            n_pairs += 1;
                            acc.next_pair();
                            let alpha_s = turn16(angle_about_x(&rs, t.p - s.p));
                            let bins = q.bins(&f);
                            let mut cast = |key: usize| {
                                let list = keyed(&self.s2b_offsets, &self.s2b_entries, key);
                                acc.cast_once(list, alpha_s, n_alpha);
                            };
                            if p.spread {
                                q.spread(&f, bins, &mut cast);
                            } else {
                                cast(q.key(bins));
                            }
                        }
                    }
                    acc.peaks(p.peaks_per_ref.max(1), p.peak_ratio, 3)
                        .into_iter()
                        .map(|(best, votes)| {
                            let (mi, bin) = (best / n_alpha, best % n_alpha);
                            let alpha = (bin as f64 + 0.5) * q.angle_step;
                            let m = &self.points[mi];
                            let rot =
                                rs.transpose() * DMat3::from_rotation_x(alpha) * self.frames[mi];
                            let t = s.p - rot * m.p;
                            (Pose::new(rot, t), votes as f32, n_pairs)
                        })
                        .collect()
                },
            )
            .collect();
        self.cluster(peaks.into_iter().flatten().collect(), p)
    }

    fn cluster(&self, mut poses: Vec<(Pose, f32, u32)>, p: &PpfParams) -> Vec<PpfHypothesis> {
        poses.sort_by(|a, b| b.1.total_cmp(&a.1));
        let max_d = p.cluster_dist_rel * self.diameter;
        let cos_half = (p.cluster_angle_deg.to_radians() * 0.5).cos();
        let mut clusters: Vec<(Pose, f32, f32)> = Vec::new();
        for (pose, votes, n_pairs) in poses {
            let q = DQuat::from_mat3(&pose.r);
            let hit = clusters.iter_mut().find(|(c, _, _)| {
                (c.t - pose.t).length() <= max_d && DQuat::from_mat3(&c.r).dot(q).abs() >= cos_half
            });
            let strength = votes / n_pairs.max(1) as f32;
            match hit {
                Some(c) => {
                    c.1 += votes;
                    c.2 += strength;
                }
                None => clusters.push((pose, votes, strength)),
            }
        }
        clusters.sort_by(|a, b| b.1.total_cmp(&a.1));
        clusters.truncate(p.max_hypotheses);
        clusters
            .into_iter()
            .map(|(pose, votes, strength)| PpfHypothesis {
                pose,
                votes,
                strength,
            })
            .collect()
    }
}

/// The CSR table with at most `cap` entries per key (0: unchanged): an evenly spaced
/// subset of a longer key's entries, in their order.
fn cap_per_key(offsets: Vec<u32>, entries: Vec<Entry>, cap: u32) -> (Vec<u32>, Vec<Entry>) {
    if cap == 0 || offsets.windows(2).all(|w| w[1] - w[0] <= cap) {
        return (offsets, entries);
    }
    let mut out_off = Vec::with_capacity(offsets.len());
    let mut out = Vec::with_capacity(entries.len());
    out_off.push(0u32);
    for w in offsets.windows(2) {
        let list = &entries[w[0] as usize..w[1] as usize];
        let n = list.len();
        if n <= cap as usize {
            out.extend_from_slice(list);
        } else {
            let c = cap as usize;
            out.extend((0..c).map(|i| list[i * n / c]));
        }
        out_off.push(out.len() as u32);
    }
    (out_off, out)
}

fn check(p: &PpfParams, diameter: f64) -> Result<(), PpfError> {
    if !(diameter.is_finite() && diameter > 0.0) {
        return Err(PpfError::Params("the diameter must be positive"));
    }
    if !(0.005..=0.5).contains(&p.sample_step_rel) || !(0.005..=0.5).contains(&p.dist_step_rel) {
        return Err(PpfError::Params(
            "sample and distance steps must lie in 0.005..=0.5 of the diameter",
        ));
    }
    if !(4..=120).contains(&p.angle_bins) {
        return Err(PpfError::Params("angle bins must lie in 4..=120"));
    }
    Ok(())
}

/// The entries of feature key `key` in the CSR table `(offsets, entries)`.
#[inline]
fn keyed<'a>(offsets: &[u32], entries: &'a [Entry], key: usize) -> &'a [Entry] {
    &entries[offsets[key] as usize..offsets[key + 1] as usize]
}

/// The CSR table of `(key, entry)` pairs over `n_keys` keys: offsets (`n_keys + 1`) and
/// the entries grouped by key, each key's in the pairs' order (deterministic).
fn csr(n_keys: usize, pairs: Vec<(u32, Entry)>) -> (Vec<u32>, Vec<Entry>) {
    let mut offsets = vec![0u32; n_keys + 1];
    for (key, _) in &pairs {
        offsets[*key as usize + 1] += 1;
    }
    for k in 0..n_keys {
        offsets[k + 1] += offsets[k];
    }
    let mut fill = offsets.clone();
    let mut entries = vec![Entry { point: 0, alpha: 0 }; pairs.len()];
    for (key, e) in pairs {
        let at = &mut fill[key as usize];
        entries[*at as usize] = e;
        *at += 1;
    }
    (offsets, entries)
}

/// `(|d|, ∠(n1, d), ∠(n2, d), ∠(n1, n2))` of the pair `(a, b)`, `d = b - a`.
fn feature(a: &Oriented, b: &Oriented) -> Option<(f64, f64, f64, f64)> {
    let d = b.p - a.p;
    let len = d.length();
    if len < 1e-9 {
        return None;
    }
    let u = d / len;
    let ang = |x: DVec3, y: DVec3| x.dot(y).clamp(-1.0, 1.0).acos();
    Some((len, ang(a.n, u), ang(b.n, u), ang(a.n, b.n)))
}

/// The rotation taking unit `n` onto +x.
fn to_x(n: DVec3) -> DMat3 {
    DMat3::from_quat(DQuat::from_rotation_arc(n.normalize(), DVec3::X))
}

/// The angle of `frame * v` about the x axis, in `[-π, π]`, from +y towards +z.
fn angle_about_x(frame: &DMat3, v: DVec3) -> f64 {
    let w = *frame * v;
    w.z.atan2(w.y)
}

/// Quantisation of features into table keys.
struct Quant {
    dist_step: f64,
    /// One bin of every angle (feature angles and `alpha`): a turn / `angle_bins`.
    angle_step: f64,
    n_dist: u32,
    n_ang: u32,
}

impl Quant {
    fn new(p: &PpfParams, diameter: f64) -> Self {
        let angle_step = std::f64::consts::TAU / p.angle_bins as f64;
        let n_dist = (1.0 / p.dist_step_rel).ceil() as u32 + 1;
        Self {
            dist_step: p.dist_step_rel * diameter,
            angle_step,
            n_dist,
            n_ang: p.angle_bins.div_ceil(2),
        }
    }

    fn n_keys(&self) -> usize {
        (self.n_dist * self.n_ang * self.n_ang * self.n_ang) as usize
    }

    fn bins(&self, f: &(f64, f64, f64, f64)) -> [u32; 4] {
        let a = |x: f64| ((x / self.angle_step) as u32).min(self.n_ang - 1);
        [
            ((f.0 / self.dist_step) as u32).min(self.n_dist - 1),
            a(f.1),
            a(f.2),
            a(f.3),
        ]
    }

    fn key(&self, b: [u32; 4]) -> usize {
        (((b[0] * self.n_ang + b[1]) * self.n_ang + b[2]) * self.n_ang + b[3]) as usize
    }

    /// Visits the key of `bins` and, in each dimension where the value lies within a
    /// quarter bin of a boundary, the neighbouring bin across it (every combination).
    fn spread(&self, f: &(f64, f64, f64, f64), bins: [u32; 4], visit: &mut impl FnMut(usize)) {
        let vals = [
            f.0 / self.dist_step,
            f.1 / self.angle_step,
            f.2 / self.angle_step,
            f.3 / self.angle_step,
        ];
        let lim = [self.n_dist, self.n_ang, self.n_ang, self.n_ang];
        let mut alt = [None; 4];
        for d in 0..4 {
            let frac = vals[d] - vals[d].floor();
            let b = bins[d] as i64;
            // Only a value within a quarter bin of the boundary may have been measured
            // across it (about 5 keys a pair on average instead of 16).
            if (0.25..=0.75).contains(&frac) {
                continue;
            }
            let n = if frac < 0.5 { b - 1 } else { b + 1 };
            if n >= 0 && n < lim[d] as i64 && (vals[d] as i64) == b {
                alt[d] = Some(n as u32);
            }
        }
        // Every combination of the dimensions with a neighbour: the subsets of `avail`,
        // in increasing order (the order of the masks 0..16 that name only those).
        let avail = (0..4)
            .filter(|&d| alt[d].is_some())
            .fold(0u32, |m, d| m | 1 << d);
        let mut mask = 0u32;
        loop {
            let mut k = bins;
            for (d, slot) in k.iter_mut().enumerate() {
                if let (true, Some(n)) = (mask & (1 << d) != 0, alt[d]) {
                    *slot = n;
                }
            }
            visit(self.key(k));
            if mask == avail {
                break;
            }
            mask = ((mask | !avail) + 1) & avail;
        }
    }
}
