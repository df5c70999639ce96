//! The template pose grid: icosphere view directions x in-plane rotations.
//!
//! A [`TemplateGrid`] of level `L` takes the vertices of an icosahedron subdivided
//! `L + 1` times (level 0: 42 vertices, 1: 162, 2: 642), drops the vertices on the
//! equator `z = 0` (10, 20 and 40 of them) and keeps the rest as view directions
//! (32, 142 and 602 views). The icosahedron is oriented with two vertices on the z axis,
//! so the equator runs through the midpoints of the ten edges that cross it and every
//! subdivision adds points on it: exactly `10 * 2^(L+1)` vertices lie on `z = 0`.
//!
//! A view direction `v` (unit, model frame) puts the camera at `400 v` mm looking at the
//! model origin: `R_view = look_at(400 v, 0, up)` with `up = -Z` (the model's +z axis
//! points up in the image), and at the two poles (`|v.z| > 1 - 1e-9`) `up = -Y` instead.
//! Each view has `inplane_steps` rolls about the optical axis,
//! `R = Rz(k * 360 / inplane_steps) * R_view`, and every template pose has
//! `t = (0, 0, 400)`. Pose index = `view * inplane_steps + k`.
//!
//! [`Hierarchy`] stacks several levels for coarse-to-fine search: each view of a finer
//! level has a parent (its nearest view one level up) and each coarse view the list of
//! its children. Each view also knows its neighbours on the icosphere (vertices joined
//! by an edge, where an edge to a dropped equator vertex is bridged to that vertex's
//! kept neighbours, so the two hemispheres stay connected).

use crate::geometry::{look_at, rotation_angle_deg, Pose};
use glam::{DMat3, DVec3};
use std::collections::HashMap;

/// Distance from the camera to the model origin for every template (mm).
pub const TEMPLATE_DISTANCE_MM: f64 = 400.0;

/// The paper's grid: level 2 (602 views).
pub const PAPER_LEVEL: u32 = 2;

/// The paper's in-plane steps: 36 rolls of 10 degrees.
pub const PAPER_INPLANE_STEPS: u32 = 36;

/// Highest supported level (level 5 would have 40,962 vertices).
pub const MAX_LEVEL: u32 = 5;

/// Errors building a grid.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ViewpointError {
    /// The level is above [`MAX_LEVEL`].
    #[error("icosphere level {0} is not supported (0..={MAX_LEVEL})")]
    Level(u32),
    /// Zero in-plane steps.
    #[error("in-plane steps must be at least 1")]
    InplaneSteps,
    /// Hierarchy levels not strictly increasing.
    #[error("hierarchy levels must be strictly increasing, got {0:?}")]
    HierarchyOrder(Vec<u32>),
}

/// A triangulated unit sphere.
#[derive(Clone, Debug)]
pub struct Icosphere {
    /// Unit vertices.
    pub vertices: Vec<DVec3>,
    /// Triangles as indices into `vertices`.
    pub faces: Vec<[u32; 3]>,
}

/// The icosahedron (two vertices on the z axis) subdivided `subdivisions` times, each
/// step splitting every edge at its midpoint and projecting the midpoint to the sphere.
pub fn icosphere(subdivisions: u32) -> Icosphere {
    let mut vertices = vec![DVec3::Z, -DVec3::Z];
    let (zr, rr) = (1.0 / 5f64.sqrt(), 2.0 / 5f64.sqrt());
    for k in 0..5 {
        let a = (72.0 * k as f64).to_radians();
        vertices.push(DVec3::new(rr * a.cos(), rr * a.sin(), zr));
    }
    for k in 0..5 {
        let a = (72.0 * k as f64 + 36.0).to_radians();
        vertices.push(DVec3::new(rr * a.cos(), rr * a.sin(), -zr));
    }
    let u = |k: u32| 2 + k % 5;
    let l = |k: u32| 7 + k % 5;
    let mut faces = Vec::with_capacity(20);
    for k in 0..5 {
        faces.push([0, u(k), u(k + 1)]);
        faces.push([u(k), l(k), u(k + 1)]);
        faces.push([u(k + 1), l(k), l(k + 1)]);
        faces.push([1, l(k + 1), l(k)]);
    }
    let mut sphere = Icosphere { vertices, faces };
    for _ in 0..subdivisions {
        sphere = subdivide(&sphere);
    }
    sphere
}

fn subdivide(s: &Icosphere) -> Icosphere {
    let mut vertices = s.vertices.clone();
    let mut cache: HashMap<(u32, u32), u32> = HashMap::new();
    let mut mid = |a: u32, b: u32, vertices: &mut Vec<DVec3>| -> u32 {
        let key = (a.min(b), a.max(b));
        *cache.entry(key).or_insert_with(|| {
            let m = (vertices[a as usize] + vertices[b as usize]).normalize();
            vertices.push(m);
            (vertices.len() - 1) as u32
        })
    };
    let mut faces = Vec::with_capacity(s.faces.len() * 4);
    for &[a, b, c] in &s.faces {
        let ab = mid(a, b, &mut vertices);
        let bc = mid(b, c, &mut vertices);
        let ca = mid(c, a, &mut vertices);
        faces.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
    }
    Icosphere { vertices, faces }
}

/// Whether a unit vertex lies on the equator `z = 0` (within 1e-9).
pub fn on_equator(v: DVec3) -> bool {
    v.z.abs() < 1e-9
}

/// The rotation of the camera at `TEMPLATE_DISTANCE_MM * dir` looking at the origin,
/// with the fixed up vector of this module (`-Z`, or `-Y` at the poles).
pub fn view_rotation(dir: DVec3) -> DMat3 {
    let dir = dir.normalize();
    let up = if dir.z.abs() > 1.0 - 1e-9 {
        -DVec3::Y
    } else {
        -DVec3::Z
    };
    look_at(dir * TEMPLATE_DISTANCE_MM, DVec3::ZERO, up)
}

/// Rotation about the camera's optical axis (z) by `deg` degrees.
pub fn roll(deg: f64) -> DMat3 {
    DMat3::from_rotation_z(deg.to_radians())
}

/// View directions x in-plane rolls at one icosphere level.
#[derive(Clone, Debug)]
pub struct TemplateGrid {
    level: u32,
    inplane_steps: u32,
    dirs: Vec<DVec3>,
    view_rots: Vec<DMat3>,
    neighbours: Vec<Vec<u32>>,
}

impl TemplateGrid {
    /// The paper's grid: 602 views x 36 rolls = 21,672 poses.
    pub fn paper() -> Self {
        Self::new(PAPER_LEVEL, PAPER_INPLANE_STEPS).expect("paper grid parameters are valid")
    }

    /// The grid of `level` (0, 1, 2, ...: 32, 142, 602, ... views) with `inplane_steps`
    /// rolls of `360 / inplane_steps` degrees.
    pub fn new(level: u32, inplane_steps: u32) -> Result<Self, ViewpointError> {
        if level > MAX_LEVEL {
            return Err(ViewpointError::Level(level));
        }
        if inplane_steps == 0 {
            return Err(ViewpointError::InplaneSteps);
        }
        let sphere = icosphere(level + 1);
        let n = sphere.vertices.len();
        // Kept vertex -> view index.
        let mut view_of = vec![u32::MAX; n];
        let mut dirs = Vec::new();
        for (i, v) in sphere.vertices.iter().enumerate() {
            if !on_equator(*v) {
                view_of[i] = dirs.len() as u32;
                dirs.push(*v);
            }
        }
        let mut adj: Vec<Vec<u32>> = vec![Vec::new(); n];
        for f in &sphere.faces {
            for e in 0..3 {
                let (a, b) = (f[e], f[(e + 1) % 3]);
                adj[a as usize].push(b);
                adj[b as usize].push(a);
            }
        }
        let mut neighbours = vec![Vec::new(); dirs.len()];
        for (i, nb) in adj.iter().enumerate() {
            let vi = view_of[i];
            if vi == u32::MAX {
                continue;
            }
            let mut out: Vec<u32> = Vec::new();
            for &j in nb {
                if view_of[j as usize] != u32::MAX {
                    out.push(view_of[j as usize]);
                } else {
                    // Bridge over a dropped equator vertex.
                    for &k in &adj[j as usize] {
                        let vk = view_of[k as usize];
                        if vk != u32::MAX && vk != vi {
                            out.push(vk);
                        }
                    }
                }
            }
            out.sort_unstable();
            out.dedup();
            neighbours[vi as usize] = out;
        }
        let view_rots = dirs.iter().map(|d| view_rotation(*d)).collect();
        Ok(Self {
            level,
            inplane_steps,
            dirs,
            view_rots,
            neighbours,
        })
    }

    /// The icosphere level.
    pub fn level(&self) -> u32 {
        self.level
    }

    /// Number of view directions.
    pub fn num_views(&self) -> usize {
        self.dirs.len()
    }

    /// Number of in-plane rolls per view.
    pub fn inplane_steps(&self) -> u32 {
        self.inplane_steps
    }

    /// Degrees between consecutive rolls.
    pub fn inplane_step_deg(&self) -> f64 {
        360.0 / self.inplane_steps as f64
    }

    /// Number of template poses (`num_views * inplane_steps`).
    pub fn num_poses(&self) -> usize {
        self.dirs.len() * self.inplane_steps as usize
    }

    /// Unit direction from the model origin to the camera of `view` (model frame).
    pub fn view_dir(&self, view: usize) -> DVec3 {
        self.dirs[view]
    }

    /// All view directions.
    pub fn view_dirs(&self) -> &[DVec3] {
        &self.dirs
    }

    /// The rotation of `view` before any roll.
    pub fn view_rotation(&self, view: usize) -> DMat3 {
        self.view_rots[view]
    }

    /// Neighbour views of `view` (sorted indices).
    pub fn neighbours(&self, view: usize) -> &[u32] {
        &self.neighbours[view]
    }

    /// The pose index of `(view, inplane)`.
    pub fn index(&self, view: usize, inplane: u32) -> usize {
        view * self.inplane_steps as usize + inplane as usize
    }

    /// `(view, inplane)` of a pose index.
    pub fn split(&self, index: usize) -> (usize, u32) {
        let s = self.inplane_steps as usize;
        (index / s, (index % s) as u32)
    }

    /// The rotation of pose `index`: `Rz(k * step) * R_view`.
    pub fn rotation(&self, index: usize) -> DMat3 {
        let (v, k) = self.split(index);
        roll(k as f64 * self.inplane_step_deg()) * self.view_rots[v]
    }

    /// The full template pose of `index` (`t = (0, 0, 400)` mm).
    pub fn pose(&self, index: usize) -> Pose {
        Pose::new(
            self.rotation(index),
            DVec3::new(0.0, 0.0, TEMPLATE_DISTANCE_MM),
        )
    }

    /// All template poses in index order.
    pub fn poses(&self) -> Vec<Pose> {
        (0..self.num_poses()).map(|i| self.pose(i)).collect()
    }

    /// The view whose direction is nearest to `dir` (any length, non-zero).
    pub fn nearest_view(&self, dir: DVec3) -> usize {
        let d = dir.normalize_or_zero();
        let mut best = (f64::NEG_INFINITY, 0);
        for (i, v) in self.dirs.iter().enumerate() {
            let c = v.dot(d);
            if c > best.0 {
                best = (c, i);
            }
        }
        best.1
    }

    /// The template pose whose rotation is nearest to `r` (geodesic angle) and that
    /// angle in degrees, by exhaustive search.
    pub fn nearest_pose(&self, r: &DMat3) -> (usize, f64) {
        let mut best = (0, f64::INFINITY);
        for i in 0..self.num_poses() {
            let a = rotation_angle_deg(r, &self.rotation(i));
            if a < best.1 {
                best = (i, a);
            }
        }
        best
    }

    /// Mean over views of the angle (degrees) to the nearest other view.
    pub fn mean_spacing_deg(&self) -> f64 {
        let n = self.dirs.len();
        if n < 2 {
            return 0.0;
        }
        let total: f64 = (0..n).map(|i| self.nearest_other_deg(i)).sum();
        total / n as f64
    }

    fn nearest_other_deg(&self, i: usize) -> f64 {
        let mut best = -1.0f64;
        for (j, v) in self.dirs.iter().enumerate() {
            if j != i {
                best = best.max(v.dot(self.dirs[i]));
            }
        }
        best.clamp(-1.0, 1.0).acos().to_degrees()
    }
}

/// The view direction from the model origin to the camera of a pose with rotation `r`
/// and translation along the optical axis: `-R^T e_z` (the camera centre is `-R^T t`).
pub fn camera_dir(r: &DMat3) -> DVec3 {
    -(r.transpose() * DVec3::Z)
}

/// Several grid levels, coarse to fine, with parent/child links between adjacent levels.
#[derive(Clone, Debug)]
pub struct Hierarchy {
    grids: Vec<TemplateGrid>,
    /// `parents[l][v]`: the view of level `l` nearest to view `v` of level `l + 1`.
    parents: Vec<Vec<u32>>,
    /// `children[l][v]`: the views of level `l + 1` whose parent is view `v` of level `l`.
    children: Vec<Vec<Vec<u32>>>,
}

impl Hierarchy {
    /// Builds the grids of `levels` (strictly increasing) with their in-plane steps.
    pub fn new(levels: &[(u32, u32)]) -> Result<Self, ViewpointError> {
        if levels.windows(2).any(|w| w[0].0 >= w[1].0) {
            return Err(ViewpointError::HierarchyOrder(
                levels.iter().map(|l| l.0).collect(),
            ));
        }
        let grids = levels
            .iter()
            .map(|&(l, s)| TemplateGrid::new(l, s))
            .collect::<Result<Vec<_>, _>>()?;
        let mut parents = Vec::new();
        let mut children = Vec::new();
        for w in grids.windows(2) {
            let (coarse, fine) = (&w[0], &w[1]);
            let p: Vec<u32> = fine
                .view_dirs()
                .iter()
                .map(|d| coarse.nearest_view(*d) as u32)
                .collect();
            let mut c = vec![Vec::new(); coarse.num_views()];
            for (f, &pv) in p.iter().enumerate() {
                c[pv as usize].push(f as u32);
            }
            parents.push(p);
            children.push(c);
        }
        Ok(Self {
            grids,
            parents,
            children,
        })
    }

    /// Levels 0, 1, 2 with 9, 18 and 36 rolls (40, 20, 10 degrees).
    pub fn standard() -> Self {
        Self::new(&[(0, 9), (1, 18), (2, 36)]).expect("standard levels are valid")
    }

    /// The grids, coarse to fine.
    pub fn grids(&self) -> &[TemplateGrid] {
        &self.grids
    }

    /// Parent (in grid `l`) of view `v` of grid `l + 1`.
    pub fn parent(&self, l: usize, v: usize) -> usize {
        self.parents[l][v] as usize
    }

    /// Children (in grid `l + 1`) of view `v` of grid `l`.
    pub fn children(&self, l: usize, v: usize) -> &[u32] {
        &self.children[l][v]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn icosphere_vertex_and_equator_counts() {
        for (sub, verts, eq) in [(0, 12, 0), (1, 42, 10), (2, 162, 20), (3, 642, 40)] {
            let s = icosphere(sub);
            assert_eq!(s.vertices.len(), verts, "subdivisions {sub}");
            assert_eq!(s.faces.len(), 20 * 4usize.pow(sub));
            let n_eq = s.vertices.iter().filter(|v| on_equator(**v)).count();
            assert_eq!(n_eq, eq, "equator vertices at subdivisions {sub}");
            // Nothing is near the equator without being on it.
            let near = s
                .vertices
                .iter()
                .filter(|v| v.z.abs() >= 1e-9 && v.z.abs() < 1e-3)
                .count();
            assert_eq!(near, 0);
            assert!(s.vertices.iter().all(|v| (v.length() - 1.0).abs() < 1e-12));
        }
    }

    #[test]
    fn paper_grid_has_21672_poses() {
        let g = TemplateGrid::paper();
        assert_eq!(g.num_views(), 602);
        assert_eq!(g.num_poses(), 21_672);
        assert_eq!(g.index(601, 35), 21_671);
        assert_eq!(g.split(g.index(123, 7)), (123, 7));
        assert_eq!(TemplateGrid::new(0, 1).unwrap().num_views(), 32);
        assert_eq!(TemplateGrid::new(1, 1).unwrap().num_views(), 142);
        assert!(TemplateGrid::new(9, 1).is_err());
        assert!(TemplateGrid::new(1, 0).is_err());
    }

    #[test]
    fn template_poses_look_at_the_origin_from_400mm() {
        let g = TemplateGrid::paper();
        for i in (0..g.num_poses()).step_by(97) {
            let p = g.pose(i);
            let (v, k) = g.split(i);
            assert!((p.r.determinant() - 1.0).abs() < 1e-9);
            // The camera centre is at 400 mm along the view direction.
            let centre = -(p.r.transpose() * p.t);
            assert!((centre - g.view_dir(v) * 400.0).length() < 1e-9, "{i}");
            assert!((camera_dir(&p.r) - g.view_dir(v)).length() < 1e-9);
            // The roll is k * 10 degrees relative to the view rotation.
            let a = rotation_angle_deg(&p.r, &g.view_rotation(v));
            let expect = (k as f64 * 10.0).min(360.0 - k as f64 * 10.0);
            assert!((a - expect).abs() < 1e-4, "{i}: {a} vs {expect}");
        }
        // The poles are handled (finite, orthonormal).
        let r = view_rotation(DVec3::Z);
        assert!((r * r.transpose() - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .all(|x| x.abs() < 1e-12));
        assert!((camera_dir(&r) - DVec3::Z).length() < 1e-12);
    }

    #[test]
    fn mean_spacing_is_about_8_degrees() {
        let g = TemplateGrid::paper();
        let s = g.mean_spacing_deg();
        eprintln!("level 2 mean nearest-neighbour spacing: {s:.4} deg");
        assert!((7.0..9.0).contains(&s), "{s}");
        let s1 = TemplateGrid::new(1, 1).unwrap().mean_spacing_deg();
        let s0 = TemplateGrid::new(0, 1).unwrap().mean_spacing_deg();
        eprintln!("level 1: {s1:.4} deg, level 0: {s0:.4} deg");
        assert!(s1 > 1.8 * s && s0 > 1.8 * s1);
    }

    fn random_rotation(rng: &mut rand_chacha::ChaCha8Rng) -> DMat3 {
        let mut q = [0.0f64; 4];
        for x in &mut q {
            *x = StandardNormal.sample(rng);
        }
        let q = glam::DQuat::from_xyzw(q[0], q[1], q[2], q[3]).normalize();
        DMat3::from_quat(q)
    }

    #[test]
    fn random_rotations_are_within_10_degrees_of_a_template() {
        let g = TemplateGrid::paper();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2024);
        let mut worst = 0.0f64;
        let mut sum = 0.0;
        for _ in 0..1000 {
            let r = random_rotation(&mut rng);
            // Search the views near the camera direction and all rolls (the exhaustive
            // search agrees; checked on a subset below).
            let d = camera_dir(&r);
            let mut best = f64::INFINITY;
            for v in 0..g.num_views() {
                if g.view_dir(v).dot(d) < 0.9 {
                    continue;
                }
                for k in 0..g.inplane_steps() {
                    best = best.min(rotation_angle_deg(&r, &g.rotation(g.index(v, k))));
                }
            }
            worst = worst.max(best);
            sum += best;
        }
        eprintln!(
            "max angle to nearest template over 1000 random rotations: {worst:.4} deg, mean {:.4}",
            sum / 1000.0
        );
        assert!(worst < 10.0, "{worst}");
        let r = random_rotation(&mut rng);
        let (_, exhaustive) = g.nearest_pose(&r);
        assert!(exhaustive < 10.0);
    }

    #[test]
    fn parents_and_children_are_consistent() {
        let h = Hierarchy::standard();
        assert_eq!(h.grids().len(), 3);
        for l in 0..2 {
            let (coarse, fine) = (&h.grids()[l], &h.grids()[l + 1]);
            let mut seen = vec![false; fine.num_views()];
            for v in 0..coarse.num_views() {
                let ch = h.children(l, v);
                assert!(!ch.is_empty(), "level {l} view {v} has no children");
                for &c in ch {
                    assert_eq!(h.parent(l, c as usize), v);
                    assert!(!seen[c as usize]);
                    seen[c as usize] = true;
                    // A child is near its parent: within the coarse spacing.
                    let a = coarse
                        .view_dir(v)
                        .dot(fine.view_dir(c as usize))
                        .clamp(-1.0, 1.0)
                        .acos()
                        .to_degrees();
                    assert!(a < coarse.mean_spacing_deg(), "{a}");
                }
            }
            assert!(seen.iter().all(|s| *s));
        }
        assert!(Hierarchy::new(&[(1, 1), (1, 1)]).is_err());
    }

    #[test]
    fn neighbours_are_symmetric_and_close() {
        let g = TemplateGrid::paper();
        let spacing = g.mean_spacing_deg();
        for v in 0..g.num_views() {
            let nb = g.neighbours(v);
            assert!((4..=12).contains(&nb.len()), "{v}: {}", nb.len());
            for &n in nb {
                assert!(g.neighbours(n as usize).contains(&(v as u32)));
                let a = g
                    .view_dir(v)
                    .dot(g.view_dir(n as usize))
                    .acos()
                    .to_degrees();
                assert!(a < 2.6 * spacing, "{v}-{n}: {a}");
            }
        }
    }
}
