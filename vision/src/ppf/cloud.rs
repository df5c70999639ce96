//! Oriented point clouds for point-pair voting: a part's surface sampled from its mesh,
//! and the scene's surface taken from the organised depth image.
//!
//! Both are thinned on a voxel grid of the same step (a fraction of the part's diameter):
//! one point per voxel, except that a point whose normal differs by more than
//! [`SAME_NORMAL_DEG`] from every point kept in its voxel is kept too, so that the two
//! faces meeting at an edge both stay represented (Vidal et al. 2018).

use std::collections::HashMap;

use glam::{DMat3, DVec3};

use crate::geometry::Intrinsics;
use crate::image::{BBox, DepthImage};
use crate::mesh::Mesh;

/// Points of one voxel whose normals are closer than this share one sample.
pub const SAME_NORMAL_DEG: f64 = 30.0;

/// A point with a unit normal (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Oriented {
    /// Position (mm).
    pub p: DVec3,
    /// Unit normal (outward on a model, towards the camera in a scene).
    pub n: DVec3,
}

/// Thins `points` on a voxel grid of `step` mm (see the module header), in input order.
pub fn voxel_thin(points: &[Oriented], step: f64) -> Vec<Oriented> {
    let cos_same = SAME_NORMAL_DEG.to_radians().cos();
    let mut cells: HashMap<(i32, i32, i32), Vec<usize>> = HashMap::new();
    let mut out: Vec<Oriented> = Vec::new();
    for q in points {
        let key = (
            (q.p.x / step).floor() as i32,
            (q.p.y / step).floor() as i32,
            (q.p.z / step).floor() as i32,
        );
        let kept = cells.entry(key).or_default();
        if kept.iter().all(|&i| out[i].n.dot(q.n) < cos_same) {
            kept.push(out.len());
            out.push(*q);
        }
    }
    out
}

/// A mesh with more than this share of its edges open ([`open_share`]) is sampled with
/// both normals of every face: its faces' winding says nothing of which side is out. (The
/// development parts reach 0.25, two bodies meeting along part of an edge; a triangle
/// soup 1.)
pub const TWO_SIDED_SHARE: f64 = 0.5;

/// The share of `mesh`'s directed edges not matched by as many running the other way (a
/// boundary, a face wound against its neighbour): 0 for a closed, consistently wound
/// mesh, 1 for a triangle soup.
pub fn open_share(mesh: &Mesh) -> f64 {
    let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
    for f in &mesh.faces {
        for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])] {
            *edges.entry((a, b)).or_default() += 1;
        }
    }
    if edges.is_empty() {
        return 0.0;
    }
    let total: u32 = edges.values().sum();
    let open: u32 = edges
        .iter()
        .filter(|(&(a, b), &n)| edges.get(&(b, a)) != Some(&n))
        .map(|(_, &n)| n)
        .sum();
    f64::from(open) / f64::from(total)
}

/// Samples the surface of `mesh` densely, about `density` samples per `step` x `step` mm,
/// then thins them to `step`. Deterministic. Normals point out by the faces' winding; a
/// mesh that is not closed ([`open_share`] above [`TWO_SIDED_SHARE`]: a triangle soup,
/// a sheet) gets both normals at every sample, as either side of a face can be in view.
pub fn sample_mesh(mesh: &Mesh, step: f64) -> Vec<Oriented> {
    let two_sided = open_share(mesh) > TWO_SIDED_SHARE;
    // Dense samples: about 4 per voxel face, so that thinning keeps one per voxel.
    let per_mm2 = 4.0 / (step * step);
    let mut dense = Vec::new();
    let mut carry = 0.0f64;
    // A fixed low-discrepancy sequence inside each triangle (R2, Roberts 2018).
    let (a1, a2) = (0.754_877_666_246_692_7, 0.569_840_290_998_053_3);
    let mut seq = 0.5f64;
    let mut seq2 = 0.5f64;
    for f in &mesh.faces {
        let v = |i: u32| mesh.vertices[i as usize].as_dvec3();
        let (p0, p1, p2) = (v(f[0]), v(f[1]), v(f[2]));
        let cross = (p1 - p0).cross(p2 - p0);
        let area = 0.5 * cross.length();
        if area <= 1e-12 {
            continue;
        }
        let n = cross / (2.0 * area);
        carry += area * per_mm2;
        // Every triangle gets its centroid at least when it is large enough to matter.
        let count = carry.floor() as usize;
        carry -= count as f64;
        for _ in 0..count {
            seq = (seq + a1).fract();
            seq2 = (seq2 + a2).fract();
            let (mut r1, mut r2) = (seq, seq2);
            if r1 + r2 > 1.0 {
                r1 = 1.0 - r1;
                r2 = 1.0 - r2;
            }
            let p = p0 + (p1 - p0) * r1 + (p2 - p0) * r2;
            dense.push(Oriented { p, n });
            if two_sided {
                dense.push(Oriented { p, n: -n });
            }
        }
    }
    voxel_thin(&dense, step)
}

/// Settings of the scene cloud.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneCloudParams {
    /// Voxel step (mm): the part's sampling step.
    pub step: f64,
    /// Half-size (px) of the window whose points give a pixel's normal (principal axes).
    pub normal_radius_px: i32,
    /// Neighbours deeper or nearer than this (mm) are left out of the normal's window.
    pub normal_max_jump_mm: f64,
}

impl Default for SceneCloudParams {
    fn default() -> Self {
        Self {
            step: 5.0,
            normal_radius_px: 3,
            normal_max_jump_mm: 8.0,
        }
    }
}

/// The scene's oriented points: each foreground pixel (`fg[i] != 0`, row-major over the
/// frame) inside `roi` with a valid depth, thinned to `params.step`, each with the normal
/// of its neighbourhood (the least principal axis of the points within
/// `normal_radius_px`, oriented towards the camera). Pixels whose neighbourhood is too
/// small or degenerate are left out. Also returns each point's pixel index.
pub fn scene_cloud(
    depth: &DepthImage,
    k: &Intrinsics,
    fg: &[u8],
    roi: Option<BBox>,
    params: &SceneCloudParams,
) -> (Vec<Oriented>, Vec<u32>) {
    let (w, h) = (depth.width as i32, depth.height as i32);
    let (x0, y0, x1, y1) = match roi {
        Some(b) => (
            b.x.max(0),
            b.y.max(0),
            (b.x + b.w + 1).min(w),
            (b.y + b.h + 1).min(h),
        ),
        None => (0, 0, w, h),
    };
    let step = params.step;
    let cos_same = SAME_NORMAL_DEG.to_radians().cos();
    // Per voxel: how many samples it has, and the first one's index.
    let mut taken: HashMap<(i32, i32, i32), (u8, usize)> = HashMap::new();
    let mut pts: Vec<Oriented> = Vec::new();
    let mut pix = Vec::new();
    // Visit every other pixel: at 0.5-1 m a pixel is 1-2 mm, far below the voxel step.
    for y in (y0..y1).step_by(2) {
        for x in (x0..x1).step_by(2) {
            let i = (y * w + x) as usize;
            let d = depth.data[i];
            if fg[i] == 0 || d <= 0.0 {
                continue;
            }
            let p = k.unproject(x as f64, y as f64, d as f64);
            let key = voxel_of(p, step);
            let seen = taken.get(&key).copied();
            // At most two samples a voxel (two faces at an edge); the normal decides.
            if seen.is_some_and(|(c, _)| c >= 2) {
                continue;
            }
            let Some(n) = pixel_normal(depth, k, x, y, d as f64, params) else {
                continue;
            };
            match seen {
                None => {
                    taken.insert(key, (1, pts.len()));
                }
                Some((_, first)) => {
                    if pts[first].n.dot(n) >= cos_same {
                        continue;
                    }
                    taken.insert(key, (2, first));
                }
            }
            pts.push(Oriented { p, n });
            pix.push(i as u32);
        }
    }
    (pts, pix)
}

fn voxel_of(p: DVec3, step: f64) -> (i32, i32, i32) {
    (
        (p.x / step).floor() as i32,
        (p.y / step).floor() as i32,
        (p.z / step).floor() as i32,
    )
}

/// The normal at pixel `(x, y)` (depth `d`) from the principal axes of its window's points.
fn pixel_normal(
    depth: &DepthImage,
    k: &Intrinsics,
    x: i32,
    y: i32,
    d: f64,
    params: &SceneCloudParams,
) -> Option<DVec3> {
    let (w, h) = (depth.width as i32, depth.height as i32);
    let r = params.normal_radius_px;
    let mut sum = DVec3::ZERO;
    let mut pts = [DVec3::ZERO; 64];
    let mut n = 0usize;
    // A sparse window: every other pixel of a (2r+1)^2 square, at most 64 points.
    let mut yy = y - r;
    while yy <= y + r {
        let mut xx = x - r;
        while xx <= x + r {
            if xx >= 0 && yy >= 0 && xx < w && yy < h && n < pts.len() {
                let dd = depth.data[(yy * w + xx) as usize] as f64;
                if dd > 0.0 && (dd - d).abs() <= params.normal_max_jump_mm {
                    let p = k.unproject(xx as f64, yy as f64, dd);
                    pts[n] = p;
                    sum += p;
                    n += 1;
                }
            }
            xx += 2.max(r / 2);
        }
        yy += 2.max(r / 2);
    }
    if n < 6 {
        return None;
    }
    let c = sum / n as f64;
    let mut cov = [[0.0f64; 3]; 3];
    for p in &pts[..n] {
        let q = *p - c;
        let a = [q.x, q.y, q.z];
        for (i, row) in cov.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v += a[i] * a[j];
            }
        }
    }
    let m = DMat3::from_cols(
        DVec3::new(cov[0][0], cov[1][0], cov[2][0]),
        DVec3::new(cov[0][1], cov[1][1], cov[2][1]),
        DVec3::new(cov[0][2], cov[1][2], cov[2][2]),
    );
    let normal = least_axis(&m)?;
    let view = k.unproject(x as f64, y as f64, d);
    Some(if normal.dot(view) > 0.0 {
        -normal
    } else {
        normal
    })
}

/// The unit eigenvector of the smallest eigenvalue of the symmetric matrix `m`.
pub fn least_axis(m: &DMat3) -> Option<DVec3> {
    let (a, b, c) = (m.x_axis.x, m.y_axis.y, m.z_axis.z);
    let (d, e, f) = (m.y_axis.x, m.z_axis.y, m.z_axis.x);
    let p1 = d * d + e * e + f * f;
    let q = (a + b + c) / 3.0;
    let p2 = (a - q).powi(2) + (b - q).powi(2) + (c - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p < 1e-12 {
        return None;
    }
    let bm = (*m - DMat3::from_diagonal(DVec3::splat(q))) * (1.0 / p);
    let r = (bm.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    // The smallest of the three eigenvalues.
    let lambda = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    let s = *m - DMat3::from_diagonal(DVec3::splat(lambda));
    let (r0, r1, r2) = (s.row(0), s.row(1), s.row(2));
    let cands = [r0.cross(r1), r0.cross(r2), r1.cross(r2)];
    let best = cands
        .into_iter()
        .max_by(|u, v| u.length_squared().total_cmp(&v.length_squared()))?;
    let len = best.length();
    (len > 1e-12).then(|| best / len)
}

/// The extents of `points` along their principal axes (mm), smallest first: a plate's
/// thickness, width and length. Zeros for fewer than two points or a degenerate spread.
pub fn principal_extents(points: &[DVec3]) -> [f64; 3] {
    if points.len() < 2 {
        return [0.0; 3];
    }
    let m = covariance(points);
    let (Some(least), Some(most)) = (least_axis(&m), largest_axis(&m)) else {
        return [0.0; 3];
    };
    let mid = least.cross(most).normalize_or_zero();
    let extent = |axis: DVec3| {
        let (lo, hi) = points.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
            let s = axis.dot(*p);
            (lo.min(s), hi.max(s))
        });
        hi - lo
    };
    let mut e = [extent(least), extent(mid), extent(most)];
    e.sort_by(f64::total_cmp);
    e
}

/// The covariance of `points` about their mean (`points` not empty).
pub fn covariance(points: &[DVec3]) -> DMat3 {
    let n = points.len() as f64;
    let mean = points.iter().copied().sum::<DVec3>() / n;
    let mut m = DMat3::ZERO;
    for p in points {
        let a = *p - mean;
        m += DMat3::from_cols(a * a.x, a * a.y, a * a.z);
    }
    m * (1.0 / n)
}

/// The unit eigenvector of the largest eigenvalue of the symmetric matrix `m` (the least
/// of `trace(m) I - m`).
pub fn largest_axis(m: &DMat3) -> Option<DVec3> {
    let trace = m.x_axis.x + m.y_axis.y + m.z_axis.z;
    least_axis(&(DMat3::from_diagonal(DVec3::splat(trace)) - *m))
}
