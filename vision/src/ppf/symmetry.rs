//! Near symmetries of a part (docs/ppf.md "Session 22"): the turns about the centre of its
//! surface samples that map most of its surface onto itself, as a flat bracket turned
//! over, a plate with a tab at one corner, a rod with one end chamfered. A pose and the
//! same pose so turned explain almost the same measured pixels; the point pairs, the
//! templates and ICP find either, and a wrong one is seldom far below the right one in
//! the verification. Detection tries each hypothesis' near-symmetric alternatives and
//! lets the verification choose.
//!
//! The candidates are turns about the principal axes of the samples by the angles of
//! 2- to 8-fold symmetry, and half turns about the axes in each principal plane every
//! [`HALF_TURN_STEP_DEG`] (a square plate's principal axes within its plane are
//! arbitrary). Each candidate is first aligned with the surface by a point-to-plane ICP
//! of the turned samples onto the samples ([`ALIGN_ITERATIONS`], pairs within
//! `align_rel` x the diameter): a near-symmetric part's turn is seldom about the centre
//! of its samples or about a principal axis exactly. A candidate's *share* is then the
//! share of the turned samples that land within
//! `tol_rel` x the diameter of a sample of the model with a normal within
//! `normal_deg`. Those with a share of at least `min_share` and below `same_share` (an
//! exact symmetry: the turned pose is the same pose for the evaluation and for the
//! verification) are kept, best first, each at least `distinct_deg` from the others.
//! Pure: no I/O.

use glam::{DMat3, DQuat, DVec3};
use rayon::prelude::*;

use super::{covariance, largest_axis, least_axis, Oriented};
use crate::geometry::{rotation_angle_deg, Pose};

/// The step (degrees) of the half-turn axes in each principal plane.
pub const HALF_TURN_STEP_DEG: f64 = 15.0;

/// The iterations of the alignment of each candidate turn.
pub const ALIGN_ITERATIONS: usize = 10;

/// The angles (degrees) of the turns about each principal axis: those of 2- to 8-fold
/// symmetry.
const AXIS_TURNS_DEG: [f64; 15] = [
    45.0, 60.0, 72.0, 90.0, 120.0, 135.0, 144.0, 180.0, 216.0, 225.0, 240.0, 270.0, 288.0, 300.0,
    315.0,
];

/// Settings of [`near_symmetries`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NearSymmetryParams {
    /// A turned sample is matched within this fraction of the diameter...
    pub tol_rel: f64,
    /// ...after the alignment, which pairs samples within this fraction (0: no alignment).
    pub align_rel: f64,
    /// ...by a sample whose normal is within this angle (degrees).
    pub normal_deg: f64,
    /// A turn is a near symmetry from this share of matched samples...
    pub min_share: f64,
    /// ...and an exact one (not kept) from this share.
    pub same_share: f64,
    /// Kept turns differ from each other (and from no turn) by at least this (degrees).
    pub distinct_deg: f64,
    /// At most this many are kept (0: none).
    pub max_count: usize,
}

impl Default for NearSymmetryParams {
    fn default() -> Self {
        Self {
            tol_rel: 0.04,
            align_rel: 0.1,
            normal_deg: 30.0,
            // Chosen on the development sets (docs/ppf.md "Session 22"): 0.7 left out
            // test parts whose wrong poses were half turns (a plate with pockets on one face).
            min_share: 0.4,
            same_share: 0.98,
            distinct_deg: 20.0,
            max_count: 3,
        }
    }
}

/// A near symmetry: `turn` (model to model) maps `share` of the surface onto itself.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NearSymmetry {
    /// The turn about the samples' centre, as a model-to-model transform.
    pub turn: Pose,
    /// The share of the turned samples that match the surface.
    pub share: f64,
}

impl NearSymmetry {
    /// `pose` turned by this symmetry: the pose of the part at the same place, turned
    /// (`pose ∘ turn`).
    pub fn apply(&self, pose: &Pose) -> Pose {
        pose.compose(&self.turn)
    }
}

/// The near symmetries of the surface `samples` (model frame, mm, outward normals) of a
/// part of diameter `diameter` (mm), best first. Empty for fewer than 10 samples.
pub fn near_symmetries(
    samples: &[Oriented],
    diameter: f64,
    params: &NearSymmetryParams,
) -> Vec<NearSymmetry> {
    if samples.len() < 10 || diameter <= 0.0 || params.max_count == 0 {
        return Vec::new();
    }
    let pts: Vec<DVec3> = samples.iter().map(|s| s.p).collect();
    let centre = pts.iter().copied().sum::<DVec3>() / pts.len() as f64;
    let m = covariance(&pts);
    let (Some(least), Some(most)) = (least_axis(&m), largest_axis(&m)) else {
        return Vec::new();
    };
    let mid = least.cross(most).normalize_or_zero();
    if mid == DVec3::ZERO {
        return Vec::new();
    }
    let axes = [most, mid, least];
    let mut turns: Vec<DQuat> = Vec::new();
    for a in axes {
        turns.extend(
            AXIS_TURNS_DEG
                .iter()
                .map(|&deg| DQuat::from_axis_angle(a, deg.to_radians())),
        );
    }
    let steps = (180.0 / HALF_TURN_STEP_DEG).round() as usize;
    for (i, j) in [(0, 1), (1, 2), (2, 0)] {
        // Axis i itself is among the turns about the principal axes.
        for s in 1..steps {
            let phi = (s as f64 * HALF_TURN_STEP_DEG).to_radians();
            let a = axes[i] * phi.cos() + axes[j] * phi.sin();
            turns.push(DQuat::from_axis_angle(a, std::f64::consts::PI));
        }
    }
    let tol = params.tol_rel * diameter;
    let reach = params.align_rel * diameter;
    let grid = Grid::new(samples, tol.max(reach));
    let least_cos = params.normal_deg.to_radians().cos();
    // Every fourth sample aligns (the share counts them all).
    let sparse: Vec<Oriented> = samples.iter().step_by(4).copied().collect();
    // In parallel: each turn's alignment and share depend on it alone (the same list in
    // the same order as one thread's).
    let mut found: Vec<NearSymmetry> = turns
        .into_par_iter()
        .map(|q| {
            let r = DMat3::from_quat(q);
            // About the centre: x -> R (x - c) + c.
            let mut turn = Pose::new(r, centre - r * centre);
            if reach > 0.0 {
                turn = align(&grid, &sparse, turn, reach, least_cos);
            }
            let matched = samples
                .iter()
                .filter(|s| {
                    grid.nearest(turn.transform(s.p), turn.r * s.n, least_cos, tol)
                        .is_some()
                })
                .count();
            NearSymmetry {
                turn,
                share: matched as f64 / samples.len() as f64,
            }
        })
        .filter(|c| c.share >= params.min_share && c.share < params.same_share)
        .collect();
    found.sort_by(|a, b| b.share.total_cmp(&a.share));
    let mut kept: Vec<NearSymmetry> = Vec::new();
    for c in found {
        let distinct = rotation_angle_deg(&DMat3::IDENTITY, &c.turn.r) >= params.distinct_deg
            && kept
                .iter()
                .all(|k| rotation_angle_deg(&k.turn.r, &c.turn.r) >= params.distinct_deg);
        if distinct {
            kept.push(c);
            if kept.len() == params.max_count {
                break;
            }
        }
    }
    kept
}

/// The samples binned in a dense grid of cubic cells (a cell's samples in their order).
struct Grid<'a> {
    samples: &'a [Oriented],
    cell: f64,
    /// The least cell key of the samples.
    origin: (i64, i64, i64),
    /// Cells along x, y, z.
    dims: (i64, i64, i64),
    /// Cell `c`'s samples are `items[start[c]..start[c + 1]]`.
    start: Vec<u32>,
    items: Vec<u32>,
}

impl<'a> Grid<'a> {
    fn new(samples: &'a [Oriented], cell: f64) -> Self {
        let cell = cell.max(1e-6);
        let keys: Vec<(i64, i64, i64)> = samples.iter().map(|s| key(s.p, cell)).collect();
        let lo = keys.iter().fold((i64::MAX, i64::MAX, i64::MAX), |a, k| {
            (a.0.min(k.0), a.1.min(k.1), a.2.min(k.2))
        });
        let hi = keys.iter().fold((i64::MIN, i64::MIN, i64::MIN), |a, k| {
            (a.0.max(k.0), a.1.max(k.1), a.2.max(k.2))
        });
        let (origin, dims) = if keys.is_empty() {
            ((0, 0, 0), (0, 0, 0))
        } else {
            (lo, (hi.0 - lo.0 + 1, hi.1 - lo.1 + 1, hi.2 - lo.2 + 1))
        };
        let mut grid = Self {
            samples,
            cell,
            origin,
            dims,
            start: Vec::new(),
            items: Vec::new(),
        };
        let n = (dims.0 * dims.1 * dims.2) as usize;
        // Counting sort by cell, stable: each cell keeps its samples' order.
        let mut count = vec![0u32; n + 1];
        let cells: Vec<usize> = keys
            .iter()
            .map(|&k| grid.index(k).expect("inside its own bounds"))
            .collect();
        for &c in &cells {
            count[c + 1] += 1;
        }
        for c in 0..n {
            count[c + 1] += count[c];
        }
        let mut next = count.clone();
        let mut items = vec![0u32; samples.len()];
        for (i, &c) in cells.iter().enumerate() {
            items[next[c] as usize] = i as u32;
            next[c] += 1;
        }
        grid.start = count;
        grid.items = items;
        grid
    }

    /// The dense index of the cell with key `k`, `None` outside the grid.
    fn index(&self, k: (i64, i64, i64)) -> Option<usize> {
        let (x, y, z) = (
            k.0 - self.origin.0,
            k.1 - self.origin.1,
            k.2 - self.origin.2,
        );
        let (w, h, d) = self.dims;
        ((0..w).contains(&x) && (0..h).contains(&y) && (0..d).contains(&z))
            .then(|| ((z * h + y) * w + x) as usize)
    }

    /// The samples of the cell with key `k`, in their order (none outside the grid).
    fn cell_items(&self, k: (i64, i64, i64)) -> &[u32] {
        self.index(k).map_or(&[], |c| {
            &self.items[self.start[c] as usize..self.start[c + 1] as usize]
        })
    }

    /// The sample nearest `p` within `radius` (at most the cell size) whose normal's
    /// cosine to `n` is at least `least_cos`.
    fn nearest(&self, p: DVec3, n: DVec3, least_cos: f64, radius: f64) -> Option<&Oriented> {
        let (x, y, z) = key(p, self.cell);
        let mut best: Option<(f64, &Oriented)> = None;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    for &i in self.cell_items((x + dx, y + dy, z + dz)) {
                        let s = &self.samples[i as usize];
                        let d2 = s.p.distance_squared(p);
                        if d2 <= radius * radius
                            && s.n.dot(n) >= least_cos
                            && best.is_none_or(|(b, _)| d2 < b)
                        {
                            best = Some((d2, s));
                        }
                    }
                }
            }
        }
        best.map(|(_, s)| s)
    }
}

/// `turn` aligned so that the turned `samples` lie on the surface of `grid`: point-to-plane
/// ICP over the pairs within `reach` with agreeing normals; `turn` as it was when too few
/// pairs remain.
fn align(
    grid: &Grid<'_>,
    samples: &[Oriented],
    mut turn: Pose,
    reach: f64,
    least_cos: f64,
) -> Pose {
    for _ in 0..ALIGN_ITERATIONS {
        let (mut ata, mut atb) = ([[0.0f64; 6]; 6], [0.0f64; 6]);
        let mut pairs = 0usize;
        for s in samples {
            let p = turn.transform(s.p);
            let Some(q) = grid.nearest(p, turn.r * s.n, least_cos, reach) else {
                continue;
            };
            let c = p.cross(q.n);
            let row = [c.x, c.y, c.z, q.n.x, q.n.y, q.n.z];
            let r = (q.p - p).dot(q.n);
            for a in 0..6 {
                for b in 0..6 {
                    ata[a][b] += row[a] * row[b];
                }
                atb[a] += row[a] * r;
            }
            pairs += 1;
        }
        if pairs < 12 {
            break;
        }
        let Some(x) = crate::refine::solve6(ata, atb) else {
            break;
        };
        let (next, angle, moved) = crate::refine::step(&turn, &x);
        turn = next;
        if angle < 1e-5 && moved < 1e-3 {
            break;
        }
    }
    turn
}

fn key(p: DVec3, cell: f64) -> (i64, i64, i64) {
    (
        (p.x / cell).floor() as i64,
        (p.y / cell).floor() as i64,
        (p.z / cell).floor() as i64,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Mesh;
    use crate::ppf::sample_mesh;

    /// A box mesh from corner `min` to corner `max` (mm) with outward faces.
    fn cuboid(min: DVec3, max: DVec3) -> Mesh {
        let mut m = crate::mesh::primitives::cuboid((max - min).as_vec3());
        let centre = ((min + max) * 0.5).as_vec3();
        m.vertices.iter_mut().for_each(|v| *v += centre);
        m
    }

    fn samples_of(meshes: &[Mesh], step: f64) -> Vec<Oriented> {
        meshes.iter().flat_map(|m| sample_mesh(m, step)).collect()
    }

    #[test]
    fn a_plate_with_a_tab_at_one_corner_has_its_turn_over() {
        // A 100 x 60 x 6 plate with a 20 x 20 tab beyond one short side, off its centre:
        // turned over about its long axis the plate maps onto itself and the tab does not.
        let plate = cuboid(DVec3::ZERO, DVec3::new(100.0, 60.0, 6.0));
        let tab = cuboid(DVec3::new(100.0, 0.0, 0.0), DVec3::new(120.0, 20.0, 6.0));
        let s = samples_of(&[plate, tab], 3.0);
        let d = 126.0;
        let found = near_symmetries(&s, d, &NearSymmetryParams::default());
        assert!(!found.is_empty(), "no near symmetry found");
        for f in &found {
            assert!(f.share >= 0.7 && f.share < 0.98, "share {}", f.share);
            // The turn keeps the samples' centre within a tenth of the diameter (the
            // alignment moves it off the centre, which the tab pulls aside).
            let c = s.iter().map(|q| q.p).sum::<DVec3>() / s.len() as f64;
            assert!(f.turn.transform(c).distance(c) < 0.1 * d);
        }
        // Among them a half turn about an axis in the plate's plane (the turn over).
        let over = found.iter().any(|f| {
            let turned_normal = f.turn.r * DVec3::Z;
            turned_normal.z < -0.9
        });
        assert!(over, "no turn over among {found:?}");
    }

    #[test]
    fn exact_symmetries_are_left_out_and_an_asymmetric_part_has_none_of_high_share() {
        // A cuboid's half turns about its axes are exact (share 1): none is kept. What the
        // default's low least share keeps are other turns, each mapping under half of it.
        let b = cuboid(DVec3::ZERO, DVec3::new(80.0, 50.0, 30.0));
        let s = samples_of(&[b], 3.0);
        let found = near_symmetries(&s, 100.0, &NearSymmetryParams::default());
        for f in &found {
            assert!(f.share < 0.5, "{f:?}");
            let half_turn_about_an_axis = [DVec3::X, DVec3::Y, DVec3::Z].iter().any(|&a| {
                (f.turn.r * a).dot(a) > 0.99
                    && rotation_angle_deg(&DMat3::IDENTITY, &f.turn.r) > 170.0
            });
            assert!(
                !half_turn_about_an_axis,
                "an exact symmetry was kept: {f:?}"
            );
        }
        let strict = NearSymmetryParams {
            min_share: 0.7,
            ..NearSymmetryParams::default()
        };
        assert!(near_symmetries(&s, 100.0, &strict).is_empty());
        // A flat bar with a post up at one end and a fin sideways at the other: no turn
        // maps most of it onto itself (the bar is half the surface).
        let l = [
            cuboid(DVec3::ZERO, DVec3::new(80.0, 20.0, 10.0)),
            cuboid(DVec3::new(0.0, 0.0, 10.0), DVec3::new(10.0, 10.0, 60.0)),
            cuboid(DVec3::new(70.0, 20.0, 0.0), DVec3::new(80.0, 80.0, 10.0)),
        ];
        let s = samples_of(&l, 3.0);
        let found = near_symmetries(&s, 120.0, &strict);
        assert!(found.is_empty(), "{found:?}");
    }

    #[test]
    fn the_alternative_pose_lies_at_the_same_place() {
        let plate = cuboid(DVec3::ZERO, DVec3::new(100.0, 60.0, 6.0));
        let tab = cuboid(DVec3::new(100.0, 0.0, 0.0), DVec3::new(120.0, 20.0, 6.0));
        let s = samples_of(&[plate, tab], 3.0);
        let found = near_symmetries(&s, 126.0, &NearSymmetryParams::default());
        let pose = Pose::new(
            DMat3::from_quat(DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -0.2, 1.1)),
            DVec3::new(10.0, -20.0, 700.0),
        );
        let c = s.iter().map(|q| q.p).sum::<DVec3>() / s.len() as f64;
        assert!(!found.is_empty());
        for f in &found {
            let alt = f.apply(&pose);
            assert!(alt.transform(c).distance(pose.transform(c)) < 12.6);
            assert!(rotation_angle_deg(&alt.r, &pose.r) >= 20.0);
            // The plate's own samples, turned, lie on the plate (the tab's do not).
            let on = s
                .iter()
                .filter(|q| q.p.x <= 100.0)
                .filter(|q| {
                    let t = f.turn.transform(q.p);
                    (-1.0..=121.0).contains(&t.x)
                        && (-1.0..=61.0).contains(&t.y)
                        && (-1.0..=7.0).contains(&t.z)
                })
                .count();
            let plate = s.iter().filter(|q| q.p.x <= 100.0).count();
            assert!(on as f64 >= 0.9 * plate as f64, "{on} of {plate}");
        }
    }
}
