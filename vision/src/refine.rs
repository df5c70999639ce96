//! Pose refinement beyond the template grid: point-to-plane ICP of the model's visible
//! surface against the measured depth, with projective data association.
//!
//! The model is rendered once at the initial pose inside a window around the part; its
//! visible surface points and normals (taken into the model frame) are then moved by the
//! current estimate, projected into the depth image, and paired with the measured point
//! at that pixel (KinectFusion-style association). Each iteration solves the linearised
//! point-to-plane problem for a small camera-frame motion, with a shrinking rejection
//! distance. See docs/pose.md.

use crate::geometry::{Intrinsics, Pose};
use crate::image::{BBox, DepthImage, MaskImage};
use crate::mesh::Mesh;
use crate::render::{Light, RenderObject, RenderOutput, Renderer};
use glam::{DMat3, DQuat, DVec3};
use std::cell::RefCell;

/// ICP settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IcpParams {
    /// Iterations.
    pub iterations: usize,
    /// Pairs farther apart than this (mm, along the normal) are rejected at the start.
    pub max_distance_mm: f64,
    /// The rejection distance shrinks to this (mm) by the last iteration.
    pub min_distance_mm: f64,
    /// At most this many model points are used.
    pub max_points: usize,
    /// Fewer pairs than this stop the refinement (the pose is kept).
    pub min_pairs: usize,
    /// Pixels added around the part's box for the model render window.
    pub margin_px: i32,
}

impl Default for IcpParams {
    fn default() -> Self {
        Self {
            iterations: 12,
            max_distance_mm: 30.0,
            min_distance_mm: 5.0,
            max_points: 3000,
            min_pairs: 60,
            margin_px: 24,
        }
    }
}

/// What a refinement did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct IcpStats {
    /// Iterations run.
    pub iterations: usize,
    /// Pairs used in the last iteration.
    pub pairs: usize,
    /// RMS point-to-plane residual of the last iteration's inliers (mm).
    pub rms_mm: f64,
}

/// Refines `pose` of `mesh` against the measured `depth` (mm) seen by `k`, using only
/// measured pixels inside `mask` when one is given.
pub fn refine_icp(
    mesh: &Mesh,
    pose: &Pose,
    depth: &DepthImage,
    mask: Option<&MaskImage>,
    k: &Intrinsics,
    bbox: &BBox,
    params: &IcpParams,
) -> (Pose, IcpStats) {
    // Render the model in a window around the box (a shifted principal point).
    let x0 = (bbox.x - params.margin_px).max(0);
    let y0 = (bbox.y - params.margin_px).max(0);
    let x1 = (bbox.x + bbox.w + params.margin_px).min(k.width as i32 - 1);
    let y1 = (bbox.y + bbox.h + params.margin_px).min(k.height as i32 - 1);
    if x1 <= x0 || y1 <= y0 {
        return (*pose, IcpStats::default());
    }
    let kw = Intrinsics::new(
        k.fx,
        k.fy,
        k.cx - x0 as f64,
        k.cy - y0 as f64,
        (x1 - x0 + 1) as u32,
        (y1 - y0 + 1) as u32,
    );
    let model = SCRATCH.with(|scratch| {
        let (renderer, out) = &mut *scratch.borrow_mut();
        let object = RenderObject {
            mesh,
            pose: *pose,
            albedo: 1.0,
        };
        renderer.render_into(&[object], &kw, &Light::default(), out);
        visible_points(out, &kw, pose, params.max_points)
    });

    let mut cur = *pose;
    let mut stats = IcpStats::default();
    for it in 0..params.iterations {
        let frac = if params.iterations > 1 {
            it as f64 / (params.iterations - 1) as f64
        } else {
            1.0
        };
        let reject =
            params.max_distance_mm + (params.min_distance_mm - params.max_distance_mm) * frac;
        let mut ata = [[0.0f64; 6]; 6];
        let mut atb = [0.0f64; 6];
        let (mut pairs, mut sq) = (0usize, 0.0f64);
        for (pm, nm) in &model {
            let p = cur.transform(*pm);
            let n = cur.r * *nm;
            if p.z <= 0.0 {
                continue;
            }
            let uv = k.project(p);
            let (u, v) = (uv.x.round(), uv.y.round());
            if u < 0.0 || v < 0.0 || u >= k.width as f64 || v >= k.height as f64 {
                continue;
            }
            let idx = v as usize * k.width as usize + u as usize;
            if mask.is_some_and(|m| m.data[idx] == 0) {
                continue;
            }
            let d = depth.data[idx];
            if d <= 0.0 {
                continue;
            }
            let q = k.unproject(u, v, d as f64);
            let r = (q - p).dot(n);
            if r.abs() > reject {
                continue;
            }
            let row = {
                let c = p.cross(n);
                [c.x, c.y, c.z, n.x, n.y, n.z]
            };
            // The upper triangle only (the lower is mirrored before the solve): each
            // element is the same sum of the same products.
            for a in 0..6 {
                for b in a..6 {
                    ata[a][b] += row[a] * row[b];
                }
                atb[a] += row[a] * r;
            }
            pairs += 1;
            sq += r * r;
        }
        stats = IcpStats {
            iterations: it + 1,
            pairs,
            rms_mm: if pairs > 0 {
                (sq / pairs as f64).sqrt()
            } else {
                0.0
            },
        };
        if pairs < params.min_pairs {
            break;
        }
        mirror_lower(&mut ata);
        let Some(x) = solve6(ata, atb) else { break };
        let (next, angle, moved) = step(&cur, &x);
        cur = next;
        if angle < 1e-6 && moved < 1e-3 {
            break;
        }
    }
    (cur, stats)
}

thread_local! {
    /// Each thread's renderer and render buffers for the model's visible surface: a
    /// frame's many refinements allocate nothing once the largest window was seen. The
    /// render overwrites every pixel, so what a previous refinement left is never read.
    static SCRATCH: RefCell<(Renderer, RenderOutput)> =
        RefCell::new((Renderer::new(), RenderOutput::new(0, 0)));
}

/// The rendered visible surface of `out` (rendered at `pose` with the window's
/// intrinsics `kw`), every `n / max_points`-th pixel, as model-frame points and normals.
fn visible_points(
    out: &RenderOutput,
    kw: &Intrinsics,
    pose: &Pose,
    max_points: usize,
) -> Vec<(DVec3, DVec3)> {
    let inv = pose.inverse();
    let n_vis = out.depth.data.iter().filter(|&&d| d > 0.0).count();
    let stride = n_vis.div_ceil(max_points.max(1)).max(1);
    let mut model: Vec<(DVec3, DVec3)> = Vec::with_capacity(n_vis / stride + 1);
    let mut seen = 0usize;
    for (i, &d) in out.depth.data.iter().enumerate() {
        if d <= 0.0 {
            continue;
        }
        seen += 1;
        if !seen.is_multiple_of(stride) {
            continue;
        }
        let (u, v) = ((i as u32 % kw.width) as f64, (i as u32 / kw.width) as f64);
        let p = kw.unproject(u, v, d as f64);
        let n = out.normals.data[i].as_dvec3();
        model.push((inv.transform(p), inv.r * n));
    }
    model
}

/// `pose` moved by the small motion `x` of a point-to-plane step (rotation vector, then
/// translation, applied after `pose`), its rotation orthonormalised; with the step's angle
/// (radians) and length (mm).
pub(crate) fn step(pose: &Pose, x: &[f64; 6]) -> (Pose, f64, f64) {
    let omega = DVec3::new(x[0], x[1], x[2]);
    let tau = DVec3::new(x[3], x[4], x[5]);
    let angle = omega.length();
    let dr = if angle > 1e-12 {
        DMat3::from_quat(DQuat::from_axis_angle(omega / angle, angle))
    } else {
        DMat3::IDENTITY
    };
    let mut next = Pose::new(dr, tau).compose(pose);
    next.r = orthonormalise(next.r);
    (next, angle, tau.length())
}

/// Fills the lower triangle of `a` from its upper one.
fn mirror_lower(a: &mut [[f64; 6]; 6]) {
    let upper = *a;
    for (r, row) in a.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate().take(r) {
            *v = upper[c][r];
        }
    }
}

/// Solves the symmetric 6x6 system by Gaussian elimination with partial pivoting.
#[expect(
    clippy::needless_range_loop,
    reason = "index form mirrors the elimination algebra"
)]
pub(crate) fn solve6(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> Option<[f64; 6]> {
    for col in 0..6 {
        let piv = (col..6).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-9 {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for row in col + 1..6 {
            let f = a[row][col] / a[col][col];
            for c in col..6 {
                a[row][c] -= f * a[col][c];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 6];
    for row in (0..6).rev() {
        let s: f64 = (row + 1..6).map(|c| a[row][c] * x[c]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

fn orthonormalise(r: DMat3) -> DMat3 {
    DMat3::from_quat(DQuat::from_mat3(&r).normalize())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{look_at, rotation_angle_deg};
    use crate::mesh::primitives::cuboid;
    use crate::render::render;

    #[test]
    fn icp_pulls_a_perturbed_pose_back_to_the_truth() {
        let k = Intrinsics::primesense_vga();
        let mesh = cuboid(glam::Vec3::new(80.0, 50.0, 35.0));
        let r = look_at(DVec3::new(300.0, -250.0, 400.0), DVec3::ZERO, DVec3::Z);
        let truth = Pose::new(r, DVec3::new(40.0, -20.0, 650.0));
        let out = render(
            &[RenderObject {
                mesh: &mesh,
                pose: truth,
                albedo: 1.0,
            }],
            &k,
            &Light::default(),
        );
        let mask = out.mask_of(0);
        let bbox = BBox::of_mask(&mask).unwrap();
        let tilt = DMat3::from_quat(DQuat::from_axis_angle(
            DVec3::new(1.0, 1.0, 0.0).normalize(),
            4f64.to_radians(),
        ));
        let start = Pose::new(tilt * truth.r, truth.t + DVec3::new(4.0, -3.0, 8.0));
        let (refined, stats) = refine_icp(
            &mesh,
            &start,
            &out.depth,
            Some(&mask),
            &k,
            &bbox,
            &IcpParams::default(),
        );
        let rot_err = rotation_angle_deg(&refined.r, &truth.r);
        let t_err = (refined.t - truth.t).length();
        assert!(
            rot_err < 0.5 && t_err < 1.0,
            "rot {rot_err} deg, t {t_err} mm, {stats:?}"
        );
        assert!(stats.pairs >= 60);
    }

    #[test]
    fn reused_buffers_give_the_same_refinement_as_fresh_ones() {
        // The thread's render buffers are reused: a refinement after one in a larger
        // window must be the one a fresh thread computes.
        let k = Intrinsics::primesense_vga();
        let mesh = cuboid(glam::Vec3::new(60.0, 40.0, 30.0));
        let r = look_at(DVec3::new(250.0, -200.0, 400.0), DVec3::ZERO, DVec3::Z);
        let truth = Pose::new(r, DVec3::new(-30.0, 10.0, 700.0));
        let obj = RenderObject {
            mesh: &mesh,
            pose: truth,
            albedo: 1.0,
        };
        let out = render(&[obj], &k, &Light::default());
        let bbox = BBox::of_mask(&out.mask_of(0)).unwrap();
        let start = Pose::new(truth.r, truth.t + DVec3::new(3.0, -2.0, 6.0));
        let params = IcpParams::default();
        let run = move |big_first: bool| {
            let (mesh, depth) = (mesh.clone(), out.depth.clone());
            std::thread::spawn(move || {
                if big_first {
                    let all = BBox {
                        x: 0,
                        y: 0,
                        w: 639,
                        h: 479,
                    };
                    refine_icp(&mesh, &start, &depth, None, &k, &all, &params);
                }
                refine_icp(&mesh, &start, &depth, None, &k, &bbox, &params)
            })
            .join()
            .unwrap()
        };
        assert_eq!(run(true), run(false));
    }

    #[test]
    fn mirroring_copies_the_upper_triangle() {
        let mut a = [[0.0; 6]; 6];
        for (r, row) in a.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate().skip(r) {
                *v = (r * 6 + c) as f64;
            }
        }
        mirror_lower(&mut a);
        let t = a;
        for (r, row) in a.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                assert_eq!(*v, t[c][r], "({r}, {c})");
            }
        }
        assert_eq!(a[5][0], 5.0);
    }

    #[test]
    fn too_little_depth_keeps_the_pose() {
        let k = Intrinsics::primesense_vga();
        let mesh = cuboid(glam::Vec3::splat(50.0));
        let pose = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 600.0));
        let empty = DepthImage::new(640, 480);
        let bbox = BBox {
            x: 280,
            y: 200,
            w: 80,
            h: 80,
        };
        let (p, stats) = refine_icp(&mesh, &pose, &empty, None, &k, &bbox, &IcpParams::default());
        assert_eq!(p, pose);
        assert_eq!(stats.pairs, 0);
    }
}
