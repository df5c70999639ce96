//! Owns the conversions between rotation matrices and each vendor's orientation numbers
//! ([`Convention`]), and between millimetres/degrees and the robot's units.
//!
//! Definitions (docs/robot.md "Conventions"):
//! - `zyx` (ABB Euler, KUKA A, B, C): `R = Rz(A) Ry(B) Rx(C)`, B in [-90, 90] degrees.
//! - `xyz-fixed` (FANUC, Yaskawa W, P, R): W about the fixed X, then P about the fixed
//!   Y, then R about the fixed Z: `R = Rz(R) Ry(P) Rx(W)`, P in [-90, 90].
//! - `zyz`: `R = Rz(a) Ry(b) Rz(c)`, b in [0, 180].
//! - `rotation-vector` (UR rx, ry, rz): axis times angle, angle in [0, 180].
//! - `quaternion` (ABB q1..q4): w, x, y, z with w >= 0.
//!
//! Gimbal lock (B = ±90 for `zyx`/`xyz-fixed`, b = 0 or 180 for `zyz`): only the sum or
//! difference of the outer angles is defined; the branch taken puts the whole rotation
//! into the first angle (A, R or a) and returns 0 for the last one (C, W or c). The
//! threshold is [`GIMBAL_EPS`] on the cosine (or sine) of the middle angle.

use crate::RobotError;
use dcspose_config::robot::{AngleUnit, Convention, LengthUnit};
use glam::{DMat3, DQuat, DVec3};

/// Below this |cos B| (`zyx`, `xyz-fixed`) or |sin b| (`zyz`), the gimbal-lock branch.
pub const GIMBAL_EPS: f64 = 1e-9;

/// Rotation about x by `a` radians.
pub fn rx(a: f64) -> DMat3 {
    DMat3::from_rotation_x(a)
}

/// Rotation about y by `a` radians.
pub fn ry(a: f64) -> DMat3 {
    DMat3::from_rotation_y(a)
}

/// Rotation about z by `a` radians.
pub fn rz(a: f64) -> DMat3 {
    DMat3::from_rotation_z(a)
}

/// Element (row, col) of a glam matrix (glam is column-major).
fn at(r: &DMat3, row: usize, col: usize) -> f64 {
    r.col(col)[row]
}

/// `[A, B, C]` in radians with `R = Rz(A) Ry(B) Rx(C)`.
pub fn to_zyx(r: &DMat3) -> [f64; 3] {
    let cb = at(r, 0, 0).hypot(at(r, 1, 0));
    let b = (-at(r, 2, 0)).atan2(cb);
    if cb > GIMBAL_EPS {
        [
            at(r, 1, 0).atan2(at(r, 0, 0)),
            b,
            at(r, 2, 1).atan2(at(r, 2, 2)),
        ]
    } else {
        // r01 = -sin(A ∓ C), r11 = cos(A ∓ C) at B = ±90: C = 0 takes it all.
        [(-at(r, 0, 1)).atan2(at(r, 1, 1)), b, 0.0]
    }
}

/// `[a, b, c]` in radians with `R = Rz(a) Ry(b) Rz(c)`.
pub fn to_zyz(r: &DMat3) -> [f64; 3] {
    let sb = at(r, 0, 2).hypot(at(r, 1, 2));
    let b = sb.atan2(at(r, 2, 2));
    if sb > GIMBAL_EPS {
        [
            at(r, 1, 2).atan2(at(r, 0, 2)),
            b,
            at(r, 2, 1).atan2(-at(r, 2, 0)),
        ]
    } else if at(r, 2, 2) > 0.0 {
        // b = 0: R = Rz(a + c).
        [at(r, 1, 0).atan2(at(r, 0, 0)), b, 0.0]
    } else {
        // b = 180: r00 = -cos(a - c), r10 = -sin(a - c).
        [(-at(r, 1, 0)).atan2(-at(r, 0, 0)), b, 0.0]
    }
}

fn angle_factor(unit: AngleUnit) -> f64 {
    match unit {
        AngleUnit::Deg => 180.0 / std::f64::consts::PI,
        AngleUnit::Rad => 1.0,
    }
}

fn length_factor(unit: LengthUnit) -> f64 {
    match unit {
        LengthUnit::Mm => 1.0,
        LengthUnit::M => 1e-3,
    }
}

/// Millimetres in `unit`.
pub fn from_mm(v: DVec3, unit: LengthUnit) -> [f64; 3] {
    (v * length_factor(unit)).to_array()
}

/// `unit` in millimetres.
pub fn to_mm(v: [f64; 3], unit: LengthUnit) -> DVec3 {
    DVec3::from(v) / length_factor(unit)
}

/// The orientation numbers of `r` (the first [`Convention::len`] entries are used; the
/// rest are 0).
pub fn orientation_of(r: &DMat3, convention: Convention, unit: AngleUnit) -> [f64; 4] {
    let k = angle_factor(unit);
    match convention {
        Convention::Zyx => {
            let [a, b, c] = to_zyx(r);
            [a * k, b * k, c * k, 0.0]
        }
        Convention::XyzFixed => {
            let [a, b, c] = to_zyx(r);
            [c * k, b * k, a * k, 0.0]
        }
        Convention::Zyz => {
            let [a, b, c] = to_zyz(r);
            [a * k, b * k, c * k, 0.0]
        }
        Convention::RotationVector => {
            let v = quat_of(r).to_scaled_axis() * k;
            [v.x, v.y, v.z, 0.0]
        }
        Convention::Quaternion => {
            let q = quat_of(r);
            [q.w, q.x, q.y, q.z]
        }
    }
}

/// The unit quaternion of `r`, with w >= 0.
fn quat_of(r: &DMat3) -> DQuat {
    let q = DQuat::from_mat3(r).normalize();
    if q.w < 0.0 {
        -q
    } else {
        q
    }
}

/// The rotation given by orientation numbers; `values` must have [`Convention::len`]
/// entries (a quaternion must have norm 1 within 1e-3; it is then normalised).
pub fn rotation_from(
    values: &[f64],
    convention: Convention,
    unit: AngleUnit,
) -> Result<DMat3, RobotError> {
    let n = convention.len();
    if values.len() != n {
        return Err(RobotError::OrientationLength {
            convention,
            got: values.len(),
            want: n,
        });
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(RobotError::NotFinite("orientation"));
    }
    let k = 1.0 / angle_factor(unit);
    let v = |i: usize| values[i] * k;
    Ok(match convention {
        Convention::Zyx => rz(v(0)) * ry(v(1)) * rx(v(2)),
        Convention::XyzFixed => rz(v(2)) * ry(v(1)) * rx(v(0)),
        Convention::Zyz => rz(v(0)) * ry(v(1)) * rz(v(2)),
        Convention::RotationVector => {
            DMat3::from_quat(DQuat::from_scaled_axis(DVec3::new(v(0), v(1), v(2))))
        }
        Convention::Quaternion => {
            let q = DQuat::from_xyzw(values[1], values[2], values[3], values[0]);
            let norm = q.length();
            if (norm - 1.0).abs() > 1e-3 {
                return Err(RobotError::QuaternionNorm(norm));
            }
            DMat3::from_quat(q / norm)
        }
    })
}
