//! Camera intrinsics and rigid poses in the BOP convention.
//!
//! A pose `(R, t)` maps model points to camera points: `X_c = R X_m + t`, millimetres.
//! The camera frame has x right, y down, z forward; pixel centres sit at integer
//! coordinates (OpenCV): a camera point projects to `u = fx x/z + cx`, `v = fy y/z + cy`.

use glam::{DMat3, DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics together with the image size they belong to.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length in pixels along x.
    pub fx: f64,
    /// Focal length in pixels along y.
    pub fy: f64,
    /// Principal point x (pixels).
    pub cx: f64,
    /// Principal point y (pixels).
    pub cy: f64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

impl Intrinsics {
    /// Builds intrinsics from the four pinhole parameters and an image size.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Self {
        Self {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
        }
    }

    /// A PrimeSense Carmine-like VGA camera (fx = fy = 570, centred principal point).
    pub fn primesense_vga() -> Self {
        Self::new(570.0, 570.0, 319.5, 239.5, 640, 480)
    }

    /// The row-major 3x3 K matrix as BOP's `cam_K` stores it.
    pub fn to_cam_k(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }

    /// Builds intrinsics from BOP's row-major `cam_K` and an image size.
    pub fn from_cam_k(k: &[f64; 9], width: u32, height: u32) -> Self {
        Self::new(k[0], k[4], k[2], k[5], width, height)
    }

    /// Projects a camera-frame point (z > 0) to pixel coordinates.
    pub fn project(&self, p: DVec3) -> DVec2 {
        DVec2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }

    /// Back-projects pixel `(u, v)` at depth `z` (mm along the optical axis) to a camera point.
    pub fn unproject(&self, u: f64, v: f64, z: f64) -> DVec3 {
        DVec3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }
}

/// A rigid transform from model to camera coordinates, millimetres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Rotation (model to camera).
    pub r: DMat3,
    /// Translation in millimetres.
    pub t: DVec3,
}

impl Pose {
    /// The identity pose.
    pub const IDENTITY: Pose = Pose {
        r: DMat3::IDENTITY,
        t: DVec3::ZERO,
    };

    /// Builds a pose from a rotation and a translation (mm).
    pub fn new(r: DMat3, t: DVec3) -> Self {
        Self { r, t }
    }

    /// Builds a pose from BOP's row-major `cam_R_m2c` and `cam_t_m2c` (mm).
    pub fn from_bop(r_row_major: &[f64; 9], t: &[f64; 3]) -> Self {
        let r = r_row_major;
        Self {
            r: DMat3::from_cols(
                DVec3::new(r[0], r[3], r[6]),
                DVec3::new(r[1], r[4], r[7]),
                DVec3::new(r[2], r[5], r[8]),
            ),
            t: DVec3::new(t[0], t[1], t[2]),
        }
    }

    /// The rotation as BOP's row-major 9 numbers.
    pub fn r_row_major(&self) -> [f64; 9] {
        let m = self.r.transpose().to_cols_array();
        // transpose's columns are the original rows
        [m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]]
    }

    /// The translation as an array (mm).
    pub fn t_array(&self) -> [f64; 3] {
        self.t.to_array()
    }

    /// Maps a model point to the camera frame.
    pub fn transform(&self, p: DVec3) -> DVec3 {
        self.r * p + self.t
    }

    /// The inverse transform (camera to model).
    pub fn inverse(&self) -> Pose {
        let rt = self.r.transpose();
        Pose {
            r: rt,
            t: -(rt * self.t),
        }
    }

    /// Composition `self ∘ other` (apply `other` first).
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            r: self.r * other.r,
            t: self.r * other.t + self.t,
        }
    }
}

/// Angle in degrees of the relative rotation between two rotation matrices.
pub fn rotation_angle_deg(a: &DMat3, b: &DMat3) -> f64 {
    let rel = a.transpose() * *b;
    let tr = rel.x_axis.x + rel.y_axis.y + rel.z_axis.z;
    ((tr - 1.0) * 0.5).clamp(-1.0, 1.0).acos().to_degrees()
}

/// A rotation that makes the camera at `eye` look at `target` with image-up close to `-up`.
///
/// Returns the model-to-camera rotation R such that the camera's z axis points from `eye`
/// to `target`; with `t = -R eye` this is the full pose of a camera at `eye`.
pub fn look_at(eye: DVec3, target: DVec3, up: DVec3) -> DMat3 {
    let z = (target - eye).normalize();
    let mut x = up.cross(z);
    if x.length_squared() < 1e-12 {
        // up parallel to the view direction: pick any perpendicular axis
        x = if z.x.abs() < 0.9 {
            DVec3::X.cross(z)
        } else {
            DVec3::Y.cross(z)
        };
    }
    let x = x.normalize();
    let y = z.cross(x);
    // Rows of R are the camera axes expressed in model coordinates.
    DMat3::from_cols(x, y, z).transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bop_round_trip_is_row_major() {
        let r = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        let p = Pose::from_bop(&r, &[1.0, 2.0, 3.0]);
        assert_eq!(p.r_row_major(), r);
        // First row of R is (0, -1, 0): x_c = -y_m
        let pc = p.transform(DVec3::new(0.0, 1.0, 0.0));
        assert!((pc - DVec3::new(0.0 - 1.0 + 1.0, 2.0, 3.0)).length() < 1e-12);
    }

    #[test]
    fn look_at_puts_target_on_axis() {
        let eye = DVec3::new(100.0, -50.0, 300.0);
        let r = look_at(eye, DVec3::ZERO, DVec3::Z);
        let pose = Pose::new(r, -(r * eye));
        let c = pose.transform(DVec3::ZERO);
        assert!(c.x.abs() < 1e-9 && c.y.abs() < 1e-9);
        assert!((c.z - eye.length()).abs() < 1e-9);
        assert!((r.determinant() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn project_unproject_round_trip() {
        let k = Intrinsics::primesense_vga();
        let p = DVec3::new(12.0, -7.0, 800.0);
        let uv = k.project(p);
        let back = k.unproject(uv.x, uv.y, p.z);
        assert!((back - p).length() < 1e-9);
    }
}
