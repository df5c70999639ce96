//! Physical support: a part rests on the table or the tray, or on other parts, so no
//! point of it can lie *behind* the measured background (the support plane or the taught
//! empty work area). A hypothesis with much of its surface there is a part sunk into the
//! table (its visible face fitted to the top of a thin stranger or a table patch, the rest
//! of it below the table), which the render-and-compare terms cannot see: the rendered
//! visible surface agrees with the measurement, the hidden rest is never compared.
//!
//! [`behind_background`] counts a part's sampled surface points (the point-pair model's,
//! every 0.07 of the diameter) that project onto a background pixel (valid depth, not
//! foreground) and lie more than a tolerance farther than its measurement. Occlusion by
//! nearer foreground stays neutral, as in the verification.

use crate::geometry::{Intrinsics, Pose};
use crate::image::{DepthImage, MaskImage};
use glam::DVec3;

/// How much of a hypothesis lies behind the background.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Support {
    /// Model points in front of the camera.
    pub points: u32,
    /// Of them, those that project onto a background pixel...
    pub over_background: u32,
    /// ...and lie more than the tolerance behind its measurement.
    pub behind: u32,
}

impl Support {
    /// `behind / points` (0 with no point in front of the camera).
    pub fn behind_share(&self) -> f32 {
        self.behind as f32 / self.points.max(1) as f32
    }
}

/// The model points `points` (model frame, mm) at `pose` against the measured `depth`
/// (mm) and its foreground `fg` (non-zero = foreground, both seen by `k`): see the module
/// header. A frame-size mismatch counts nothing behind.
pub fn behind_background(
    points: impl IntoIterator<Item = DVec3>,
    pose: &Pose,
    depth: &DepthImage,
    fg: &MaskImage,
    k: &Intrinsics,
    tol_mm: f64,
) -> Support {
    let mut s = Support::default();
    let (w, h) = (k.width as usize, k.height as usize);
    let sized = |wd: u32, ht: u32| wd as usize == w && ht as usize == h;
    if !sized(depth.width, depth.height) || !sized(fg.width, fg.height) {
        return s;
    }
    for p in points {
        let c = pose.transform(p);
        if c.z <= 1.0 {
            continue;
        }
        s.points += 1;
        let uv = k.project(c);
        let (u, v) = (uv.x.round(), uv.y.round());
        if !(u >= 0.0 && v >= 0.0 && u < w as f64 && v < h as f64) {
            continue;
        }
        let i = v as usize * w + u as usize;
        let m = depth.data[i];
        if m <= 0.0 || fg.data[i] != 0 {
            continue;
        }
        s.over_background += 1;
        if c.z > f64::from(m) + tol_mm {
            s.behind += 1;
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::look_at;
    use crate::mesh::primitives::cuboid;
    use crate::render::{render, Light, RenderObject};
    use glam::{DMat3, Vec3};

    /// A 60 mm cube on a table (top at world z = 0) seen from 650 mm above and 300 mm in
    /// front, the foreground = the cube; returns the depth, the foreground, the camera, the world-to-camera pose and the
    /// cube's surface points (model frame).
    fn table_scene() -> (DepthImage, MaskImage, Intrinsics, Pose, Vec<DVec3>) {
        let k = Intrinsics::primesense_vga();
        let eye = DVec3::new(0.0, -300.0, 650.0);
        let r = look_at(eye, DVec3::ZERO, DVec3::Y);
        let world = Pose::new(r, -(r * eye));
        let table = cuboid(Vec3::new(2000.0, 2000.0, 10.0));
        let cube = cuboid(Vec3::splat(60.0));
        let objs = [
            RenderObject {
                mesh: &table,
                pose: world.compose(&Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, -5.0))),
                albedo: 1.0,
            },
            RenderObject {
                mesh: &cube,
                pose: world.compose(&Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 30.0))),
                albedo: 1.0,
            },
        ];
        let out = render(&objs, &k, &Light::default());
        let mut fg = MaskImage::new(k.width, k.height);
        for (i, l) in out.labels.data.iter().enumerate() {
            fg.data[i] = u8::from(*l == 2);
        }
        // The cube's surface sampled every 6 mm (its faces' grids).
        let mut pts = Vec::new();
        for a in 0..=10 {
            for b in 0..=10 {
                let (x, y) = (-30.0 + 6.0 * a as f64, -30.0 + 6.0 * b as f64);
                for q in [
                    DVec3::new(x, y, -30.0),
                    DVec3::new(x, y, 30.0),
                    DVec3::new(x, -30.0, y),
                    DVec3::new(x, 30.0, y),
                    DVec3::new(-30.0, x, y),
                    DVec3::new(30.0, x, y),
                ] {
                    pts.push(q);
                }
            }
        }
        (out.depth, fg, k, world, pts)
    }

    #[test]
    fn a_resting_part_has_nothing_behind_the_table_and_a_sunk_one_has() {
        let (depth, fg, k, world, pts) = table_scene();
        let at = |z: f64| world.compose(&Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, z)));
        // Resting on the table (the true pose): nothing behind the background.
        let rest = behind_background(pts.iter().copied(), &at(30.0), &depth, &fg, &k, 10.0);
        assert!(rest.points > 500, "{rest:?}");
        assert_eq!(rest.behind, 0, "{rest:?}");
        // Beside it on the table, resting too: over background, still nothing behind.
        let beside = world.compose(&Pose::new(DMat3::IDENTITY, DVec3::new(150.0, 0.0, 30.0)));
        let b = behind_background(pts.iter().copied(), &beside, &depth, &fg, &k, 10.0);
        assert!(b.over_background > 300 && b.behind == 0, "{b:?}");
        // The same cube sunk into the table beside the part, its top face flush with the
        // table: about half its points lie more than 10 mm below it.
        let sunk = world.compose(&Pose::new(DMat3::IDENTITY, DVec3::new(150.0, 0.0, -30.0)));
        let s = behind_background(pts.iter().copied(), &sunk, &depth, &fg, &k, 10.0);
        assert!(s.behind_share() > 0.3, "{s:?}");
        // A small part hidden behind the cube (a sight line through the cube, below the
        // table top even): the measurement there is foreground, so it stays neutral.
        let eye = DVec3::new(0.0, -300.0, 650.0);
        let centre = DVec3::new(0.0, 0.0, 30.0);
        let spot = centre + (centre - eye).normalize() * 45.0;
        assert!(spot.z < 0.0);
        let small: Vec<DVec3> = pts.iter().map(|p| *p * 0.2).collect();
        let hidden = world.compose(&Pose::new(DMat3::IDENTITY, spot));
        let hid = behind_background(small.iter().copied(), &hidden, &depth, &fg, &k, 10.0);
        assert!(hid.points > 500 && hid.over_background == 0, "{hid:?}");
        // A foreground of another size is ignored.
        let small = MaskImage::new(10, 10);
        let none = behind_background(pts.iter().copied(), &sunk, &depth, &small, &k, 10.0);
        assert_eq!(none, Support::default());
    }
}
