//! Owns [`Rigid`], a rotation plus a translation in millimetres, and the arithmetic on
//! it: composition, inverse, the angle and distance between two poses.
//!
//! Frames are named the way the project names them: `a_from_b` maps points of frame `b`
//! into frame `a` (a pose `X_c = R X_m + t` is `camera_from_model`), so
//! `a_from_b * b_from_c == a_from_c`.

use glam::{DMat3, DQuat, DVec3};
use std::ops::Mul;

/// A rigid transform: `p_a = rotation * p_b + translation` (millimetres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid {
    /// The rotation (orthonormal, determinant +1).
    pub rotation: DMat3,
    /// The translation in millimetres.
    pub translation: DVec3,
}

impl Default for Rigid {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Rigid {
    /// No rotation, no translation.
    pub const IDENTITY: Rigid = Rigid {
        rotation: DMat3::IDENTITY,
        translation: DVec3::ZERO,
    };

    /// From a rotation and a translation (mm).
    pub fn new(rotation: DMat3, translation: DVec3) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// From a row-major 3x3 rotation (the socket's `R`) and a translation in mm.
    pub fn from_row_major(r: &[f64; 9], t: [f64; 3]) -> Self {
        Self::new(DMat3::from_cols_array(r).transpose(), DVec3::from(t))
    }

    /// The rotation as 9 row-major numbers.
    pub fn row_major(&self) -> [f64; 9] {
        self.rotation.transpose().to_cols_array()
    }

    /// The inverse transform (`b_from_a` of an `a_from_b`).
    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        Self::new(rt, -(rt * self.translation))
    }

    /// Maps a point.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    /// The rotation angle of `self⁻¹ * other`, in degrees (0..=180).
    pub fn angle_deg_to(&self, other: &Rigid) -> f64 {
        rotation_angle(self.rotation.transpose() * other.rotation).to_degrees()
    }

    /// The distance between the translations, in mm.
    pub fn distance_mm_to(&self, other: &Rigid) -> f64 {
        self.translation.distance(other.translation)
    }

    /// The nearest rotation to `rotation` (re-orthonormalised through a quaternion),
    /// keeping the translation: for composing many transforms without drift.
    pub fn orthonormalized(&self) -> Self {
        Self::new(
            DMat3::from_quat(DQuat::from_mat3(&self.rotation).normalize()),
            self.translation,
        )
    }
}

impl Mul for Rigid {
    type Output = Rigid;
    fn mul(self, rhs: Rigid) -> Rigid {
        Rigid::new(
            self.rotation * rhs.rotation,
            self.rotation * rhs.translation + self.translation,
        )
    }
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
