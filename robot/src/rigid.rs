//! Owns the arithmetic on rigid transforms that the robot side adds to the vision
//! core's [`Pose`] (rotation plus translation in mm, `compose`, `inverse`): the angle and
//! distance between two transforms, re-orthonormalisation, and a rotation check.
//!
//! Frames are named the way the project names them: `a_from_b` maps points of frame `b`
//! into frame `a` (a pose `X_c = R X_m + t` is `camera_from_model`), so
//! `a_from_b.compose(&b_from_c)` is `a_from_c`.

pub use dcspose_vision::Pose;
use glam::{DMat3, DQuat, DVec3};

/// The rotation angle of `a⁻¹ b`, in degrees (0..=180), precise near 0 (unlike the
/// trace's arccos alone).
pub fn angle_deg(a: &Pose, b: &Pose) -> f64 {
    rotation_angle(a.r.transpose() * b.r).to_degrees()
}

/// The distance between the translations, in mm.
pub fn distance_mm(a: &Pose, b: &Pose) -> f64 {
    a.t.distance(b.t)
}

/// The nearest rotation to `p.r` (re-orthonormalised through a quaternion), keeping the
/// translation: for composing many transforms without drift.
pub fn orthonormalized(p: &Pose) -> Pose {
    Pose::new(DMat3::from_quat(DQuat::from_mat3(&p.r).normalize()), p.t)
}

/// The angle of a rotation matrix in radians (0..=π), robust near 0 and π.
pub fn rotation_angle(r: DMat3) -> f64 {
    let cos = ((r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0) / 2.0).clamp(-1.0, 1.0);
    // Near 0 the trace loses precision; the antisymmetric part carries sin(angle).
    let s = DVec3::new(
        r.y_axis.z - r.z_axis.y,
        r.z_axis.x - r.x_axis.z,
        r.x_axis.y - r.y_axis.x,
    )
    .length()
        / 2.0;
    s.atan2(cos)
}

/// Whether `r` is a rotation: orthonormal within `tol` and determinant +1.
pub fn is_rotation(r: DMat3, tol: f64) -> bool {
    let e = r.transpose() * r - DMat3::IDENTITY;
    let err = e.to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    err <= tol && (r.determinant() - 1.0).abs() <= tol
}
