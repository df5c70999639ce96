//! BOP pose-error functions: VSD, MSSD, MSPD, rotation and translation error.
//!
//! VSD follows the BOP toolkit (`bop_toolkit_lib/pose_error.py` `vsd`,
//! `visibility.py` with `visib_mode = 'bop19'`, `misc.depth_im_to_dist_im_fast`):
//! depth images are turned into *distance* images (distance from the camera centre,
//! not z), the visible masks of the model in the ground-truth and the estimated pose are
//! estimated against the test distance image with tolerance `delta`, and with the step
//! cost the error is `(#{inter: |d_gt - d_est| >= tau} + #(union \ inter)) / #union`
//! (1 when the union is empty). MSSD and MSPD take the maximum vertex displacement (3D,
//! or projected in pixels) minimised over the model's symmetry transforms.
//! The greedy estimate-to-ground-truth matching lives in [`matching`].
//!
//! Everything here is pure: depth images of the model come from [`crate::render`].

pub mod matching;

use crate::geometry::{rotation_angle_deg, Intrinsics, Pose};
use crate::image::{DepthImage, Image};
use crate::mesh::Mesh;
use crate::render::render_depth;
use glam::{DMat3, DVec3};

/// BOP19's VSD misalignment tolerances, as fractions of the object diameter
/// (0.05, 0.10, ..., 0.50).
pub const BOP19_VSD_TAUS_REL: [f64; 10] = [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5];
/// BOP19's correctness thresholds for VSD (0.05 .. 0.5) and for MSSD (fractions of the
/// diameter).
pub const BOP19_THRESHOLDS: [f64; 10] = [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5];
/// BOP19's MSPD thresholds in pixels for a 640-pixel-wide image (scaled by width / 640).
pub const BOP19_MSPD_PX: [f64; 10] = [5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0];
/// The VSD visibility tolerance used for T-LESS (mm).
pub const VSD_DELTA_MM: f64 = 15.0;
/// The paper's VSD misalignment tolerance (mm).
pub const VSD_TAU_MM: f64 = 20.0;
/// The paper's VSD correctness threshold (correct when `error < 0.3`).
pub const VSD_THRESHOLD: f64 = 0.3;
/// Continuous symmetries are discretised with this maximum step, as a fraction of the
/// diameter along the circumference (BOP's `max_sym_disc_step = 0.01`).
pub const MAX_SYM_DISC_STEP: f64 = 0.01;

/// Converts a depth image (z, mm) to a distance image: the distance of each pixel's 3D
/// point from the camera centre, `sqrt(X^2 + Y^2 + z^2)` with `X = (u - cx) z / fx` and
/// `Y = (v - cy) z / fy` (0 stays 0).
pub fn distance_image(depth: &DepthImage, k: &Intrinsics) -> Image<f32> {
    let (w, h) = (depth.width as usize, depth.height as usize);
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        let fy = (y as f64 - k.cy) / k.fy;
        for x in 0..w {
            let z = depth.data[y * w + x] as f64;
            let fx = (x as f64 - k.cx) / k.fx;
            out.push((z * (fx * fx + fy * fy + 1.0).sqrt()) as f32);
        }
    }
    Image {
        width: depth.width,
        height: depth.height,
        data: out,
    }
}

/// VSD errors, one per `taus` entry (mm), from three distance images of one size
/// (test, estimated model, ground-truth model), with visibility tolerance `delta` (mm)
/// and the step cost. Pixel rules (BOP19):
/// `visib_gt = d_gt > 0 && (d_gt - d_test <= delta || d_test == 0)`,
/// `visib_est = (d_est > 0 && (d_est - d_test <= delta || d_test == 0)) || (visib_gt && d_est > 0)`.
pub fn vsd_from_distances(
    dist_test: &[f32],
    dist_est: &[f32],
    dist_gt: &[f32],
    delta: f64,
    taus: &[f64],
) -> Vec<f64> {
    let n = dist_test.len().min(dist_est.len()).min(dist_gt.len());
    let delta = delta as f32;
    let mut union = 0u64;
    let mut inter = 0u64;
    let mut costs = vec![0u64; taus.len()];
    for i in 0..n {
        let (dt, de, dg) = (dist_test[i], dist_est[i], dist_gt[i]);
        let visib_gt = dg > 0.0 && (dg - dt <= delta || dt == 0.0);
        // BOP: (de > 0 && (de - dt <= delta || dt == 0)) || (visib_gt && de > 0).
        let visib_est = de > 0.0 && (de - dt <= delta || dt == 0.0 || visib_gt);
        if visib_gt || visib_est {
            union += 1;
        }
        if visib_gt && visib_est {
            inter += 1;
            let d = (dg - de).abs() as f64;
            for (c, &tau) in costs.iter_mut().zip(taus) {
                if d >= tau {
                    *c += 1;
                }
            }
        }
    }
    if union == 0 {
        return vec![1.0; taus.len()];
    }
    let comp = (union - inter) as f64;
    costs
        .iter()
        .map(|&c| (c as f64 + comp) / union as f64)
        .collect()
}

/// VSD errors of `est` against `gt` for one test depth image (mm, 0 = no measurement)
/// seen through `k`; renders the model in both poses at the size of `k`.
pub fn vsd(
    mesh: &Mesh,
    est: &Pose,
    gt: &Pose,
    depth_test: &DepthImage,
    k: &Intrinsics,
    delta: f64,
    taus: &[f64],
) -> Vec<f64> {
    let dist_test = distance_image(depth_test, k);
    let dist_gt = distance_image(&render_depth(mesh, gt, k), k);
    vsd_against(mesh, est, &dist_test.data, &dist_gt.data, k, delta, taus)
}

/// VSD errors with the test and ground-truth distance images already computed (so that
/// several estimates can share them); renders the model at `est`.
pub fn vsd_against(
    mesh: &Mesh,
    est: &Pose,
    dist_test: &[f32],
    dist_gt: &[f32],
    k: &Intrinsics,
    delta: f64,
    taus: &[f64],
) -> Vec<f64> {
    let dist_est = distance_image(&render_depth(mesh, est, k), k);
    vsd_from_distances(dist_test, &dist_est.data, dist_gt, delta, taus)
}

/// The symmetry transforms of a model as poses (model to model, mm), identity first:
/// the discrete ones (row-major 4x4, as `models_info.json` stores them) and the
/// continuous ones (axis, offset) discretised into `ceil(pi / MAX_SYM_DISC_STEP)` steps,
/// each discrete transform combined with each continuous step (BOP
/// `misc.get_symmetry_transformations`).
pub fn symmetry_transforms(
    discrete: &[[f64; 16]],
    continuous: &[([f64; 3], [f64; 3])],
) -> Vec<Pose> {
    let mut disc = vec![Pose::IDENTITY];
    for m in discrete {
        let r = [m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]];
        disc.push(Pose::from_bop(&r, &[m[3], m[7], m[11]]));
    }
    let mut cont = vec![Pose::IDENTITY];
    for (axis, offset) in continuous {
        let axis = DVec3::from_array(*axis);
        if axis.length_squared() == 0.0 {
            continue;
        }
        let offset = DVec3::from_array(*offset);
        let steps = (std::f64::consts::PI / MAX_SYM_DISC_STEP).ceil() as usize;
        for i in 1..steps {
            let r = DMat3::from_axis_angle(
                axis.normalize(),
                i as f64 * std::f64::consts::TAU / steps as f64,
            );
            cont.push(Pose::new(r, offset - r * offset));
        }
    }
    let mut out = Vec::with_capacity(disc.len() * cont.len());
    for d in &disc {
        for c in &cont {
            out.push(c.compose(d));
        }
    }
    out
}

/// Maximum Symmetry-aware Surface Distance (mm): `min over S of max over vertices x of
/// |est(x) - gt(S x)|`. With no symmetries pass `&[Pose::IDENTITY]`.
pub fn mssd(est: &Pose, gt: &Pose, points: &[DVec3], syms: &[Pose]) -> f64 {
    min_over_syms(gt, syms, |gs| {
        points
            .iter()
            .map(|p| (est.transform(*p) - gs.transform(*p)).length())
            .fold(0.0, f64::max)
    })
}

/// Maximum Symmetry-aware Projection Distance (pixels): like [`mssd`] with the points
/// projected through `k`.
pub fn mspd(est: &Pose, gt: &Pose, points: &[DVec3], syms: &[Pose], k: &Intrinsics) -> f64 {
    min_over_syms(gt, syms, |gs| {
        points
            .iter()
            .map(|p| (k.project(est.transform(*p)) - k.project(gs.transform(*p))).length())
            .fold(0.0, f64::max)
    })
}

fn min_over_syms(gt: &Pose, syms: &[Pose], f: impl Fn(&Pose) -> f64) -> f64 {
    if syms.is_empty() {
        return f(gt);
    }
    syms.iter()
        .map(|s| f(&gt.compose(s)))
        .fold(f64::INFINITY, f64::min)
}

/// Rotation error in degrees: `acos((tr(R_est^T R_gt) - 1) / 2)` (BOP `re`).
pub fn rotation_error_deg(est: &DMat3, gt: &DMat3) -> f64 {
    rotation_angle_deg(est, gt)
}

/// Rotation error minimised over symmetry transforms (`R_gt S_R`).
pub fn rotation_error_sym_deg(est: &DMat3, gt: &DMat3, syms: &[Pose]) -> f64 {
    if syms.is_empty() {
        return rotation_angle_deg(est, gt);
    }
    syms.iter()
        .map(|s| rotation_angle_deg(est, &(*gt * s.r)))
        .fold(f64::INFINITY, f64::min)
}

/// Translation error in mm: `|t_est - t_gt|` (BOP `te`).
pub fn translation_error_mm(est: &DVec3, gt: &DVec3) -> f64 {
    (*est - *gt).length()
}

/// The vertices of a mesh as `f64` points (what MSSD and MSPD iterate over).
pub fn mesh_points(mesh: &Mesh) -> Vec<DVec3> {
    mesh.vertices.iter().map(|v| v.as_dvec3()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives;
    use glam::Vec3;

    fn k_small() -> Intrinsics {
        Intrinsics::new(300.0, 300.0, 79.5, 59.5, 160, 120)
    }

    fn pose_at(z: f64) -> Pose {
        let r = DMat3::from_rotation_x(0.4) * DMat3::from_rotation_y(0.3);
        Pose::new(r, DVec3::new(5.0, -3.0, z))
    }

    #[test]
    fn distance_image_matches_the_3d_point_norm() {
        let k = k_small();
        let mut d = DepthImage::new(160, 120);
        *d.get_mut(10, 100) = 500.0;
        let dist = distance_image(&d, &k);
        let p = k.unproject(10.0, 100.0, 500.0);
        assert!((*dist.get(10, 100) as f64 - p.length()).abs() < 1e-3);
        assert_eq!(*dist.get(0, 0), 0.0);
    }

    #[test]
    fn vsd_of_ground_truth_is_zero_and_shift_fails() {
        let mesh = primitives::cuboid(Vec3::new(60.0, 40.0, 30.0));
        let k = k_small();
        let gt = pose_at(500.0);
        let depth = render_depth(&mesh, &gt, &k);
        let e = vsd(&mesh, &gt, &gt, &depth, &k, 15.0, &[20.0]);
        assert!(e[0] < 1e-9, "{e:?}");
        // 25 mm further along the view axis (through the object centre).
        let dir = gt.t.normalize();
        let shifted = Pose::new(gt.r, gt.t + dir * 25.0);
        let e = vsd(&mesh, &shifted, &gt, &depth, &k, 15.0, &[20.0, 30.0]);
        assert!(
            e[0] >= VSD_THRESHOLD,
            "shifted by 25 mm must fail at tau 20: {e:?}"
        );
        // With tau 30 mm, the intersection counts as matched; only the silhouette change costs.
        assert!(e[1] < e[0], "{e:?}");
    }

    #[test]
    fn vsd_empty_union_is_one() {
        let e = vsd_from_distances(&[0.0; 4], &[0.0; 4], &[0.0; 4], 15.0, &[20.0]);
        assert_eq!(e, vec![1.0]);
    }

    #[test]
    fn vsd_hand_made_pixels() {
        // Pixel 0: both visible, equal -> matched. Pixel 1: both visible, differ 30 ->
        // cost 1 at tau 20. Pixel 2: only gt visible. Pixel 3: est hidden behind the
        // test surface by more than delta and gt absent -> not in the union.
        let test = [500.0, 500.0, 500.0, 400.0];
        let est = [500.0, 530.0, 0.0, 450.0];
        let gt = [500.0, 500.0, 500.0, 0.0];
        let e = vsd_from_distances(&test, &est, &gt, 15.0, &[20.0, 40.0]);
        // union = 3 (pixels 0,1,2), inter = 2; at tau 20: (1 + 1) / 3; at tau 40: 1 / 3.
        assert!(
            (e[0] - 2.0 / 3.0).abs() < 1e-12 && (e[1] - 1.0 / 3.0).abs() < 1e-12,
            "{e:?}"
        );
    }

    #[test]
    fn symmetric_turn_passes_vsd_and_mssd() {
        // A box is symmetric under 180 degrees about each of its axes.
        let mesh = primitives::cuboid(Vec3::new(60.0, 40.0, 30.0));
        let k = k_small();
        let gt = pose_at(500.0);
        let depth = render_depth(&mesh, &gt, &k);
        let turn = Pose::new(DMat3::from_rotation_z(std::f64::consts::PI), DVec3::ZERO);
        let est = gt.compose(&turn);
        let e = vsd(&mesh, &est, &gt, &depth, &k, 15.0, &[20.0]);
        assert!(e[0] < 0.05, "{e:?}");
        assert!((rotation_error_deg(&est.r, &gt.r) - 180.0).abs() < 1e-6);
        let pts = mesh_points(&mesh);
        let no_sym = mssd(&est, &gt, &pts, &[Pose::IDENTITY]);
        // Corner (30, 20, z) goes to (-30, -20, z): |(60, 40, 0)| = 72.11 mm.
        assert!((no_sym - (60f64.hypot(40.0))).abs() < 1e-6, "{no_sym}");
        let rz: [f64; 16] = [
            -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        ];
        let syms = symmetry_transforms(&[rz], &[]);
        assert_eq!(syms.len(), 2);
        assert!(mssd(&est, &gt, &pts, &syms) < 1e-9);
        assert!(mspd(&est, &gt, &pts, &syms, &k) < 1e-6);
        assert!(mspd(&est, &gt, &pts, &[Pose::IDENTITY], &k) > 10.0);
        assert!(rotation_error_sym_deg(&est.r, &gt.r, &syms) < 1e-6);
    }

    #[test]
    fn cylinder_turn_about_axis_passes_vsd_with_continuous_symmetry() {
        let mesh = primitives::cylinder(25.0, 60.0, 64);
        let k = k_small();
        let gt = pose_at(450.0);
        let depth = render_depth(&mesh, &gt, &k);
        let turn = Pose::new(DMat3::from_rotation_z(std::f64::consts::PI), DVec3::ZERO);
        let est = gt.compose(&turn);
        let e = vsd(&mesh, &est, &gt, &depth, &k, 15.0, &[20.0]);
        assert!(e[0] < 0.05, "{e:?}");
        let syms = symmetry_transforms(&[], &[([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])]);
        assert_eq!(syms.len(), 315);
        let pts = mesh_points(&mesh);
        // 64 segments: the 180-degree turn maps vertices onto vertices; the 315-step
        // discretisation hits it within half a step (0.57 deg at 25 mm radius: < 0.3 mm).
        assert!(mssd(&est, &gt, &pts, &syms) < 0.3);
    }

    #[test]
    fn mssd_and_te_of_a_translation_are_its_length() {
        let pts = vec![DVec3::new(10.0, 0.0, 0.0), DVec3::new(0.0, 20.0, 0.0)];
        let gt = pose_at(500.0);
        let est = Pose::new(gt.r, gt.t + DVec3::new(3.0, 4.0, 0.0));
        assert!((mssd(&est, &gt, &pts, &[]) - 5.0).abs() < 1e-9);
        assert!((translation_error_mm(&est.t, &gt.t) - 5.0).abs() < 1e-9);
    }
}
