//! Pose from a matched template: rotation from the template, translation from the crop
//! (projective distance) or from the measured depth of the part.
//!
//! Templates are rendered with the camera looking at the object centre from `distance`
//! mm, so the object centre projects to the template camera's principal point. A query
//! part off the optical axis is seen along the ray through its centre, so the template's
//! rotation is applied in a frame whose z axis is that ray (`ray_rotation`); without this
//! correction a part at the image border would be off by up to ~25 degrees on a VGA
//! PrimeSense, three times the template spacing.
//!
//! Box sizes use the pixel count (`w + 1`) of BOP boxes (`w = x_max - x_min`), box centres
//! the midpoint `x + w / 2`; see docs/pose.md.

use crate::geometry::{Intrinsics, Pose};
use crate::image::BBox;
use glam::{DMat3, DQuat, DVec2, DVec3};

/// What the bank knows about one template's geometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TemplateGeometry {
    /// Model-to-camera rotation of the template (viewpoint and in-plane angle).
    pub r: DMat3,
    /// Distance of the template camera from the object centre (mm); `t = (0, 0, distance)`.
    pub distance: f64,
    /// The template's box in the template camera's image (BOP rule).
    pub bbox: BBox,
    /// The template camera.
    pub k: Intrinsics,
    /// Median rendered depth over the template's mask (mm): the visible surface depth.
    pub surface_depth: f64,
}

/// What is measured of the query part.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QueryGeometry {
    /// The part's box in the query image (BOP rule).
    pub bbox: BBox,
    /// The query camera.
    pub k: Intrinsics,
    /// Median valid depth (mm) over the part's pixels, if enough were valid.
    pub measured_depth: Option<f64>,
}

/// How the translation's z is obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TranslationMode {
    /// Projective distance only (Sundermeyer et al. 2018): from box size ratios.
    ProjectiveDistance,
    /// The measured depth of the part where valid, else projective distance.
    #[default]
    Depth,
}

fn centre(b: &BBox) -> DVec2 {
    DVec2::new(b.x as f64 + b.w as f64 * 0.5, b.y as f64 + b.h as f64 * 0.5)
}

fn size(b: &BBox) -> DVec2 {
    DVec2::new(b.w as f64 + 1.0, b.h as f64 + 1.0)
}

/// The minimal rotation taking the optical axis `(0, 0, 1)` onto the unit ray `d`.
pub fn ray_rotation(d: DVec3) -> DMat3 {
    DMat3::from_quat(DQuat::from_rotation_arc(DVec3::Z, d.normalize()))
}

/// The projective-distance estimate of the object centre's z (mm).
pub fn projective_z(tpl: &TemplateGeometry, q: &QueryGeometry) -> f64 {
    let ratio_box = size(&tpl.bbox).length() / size(&q.bbox).length();
    let ratio_f = DVec2::new(q.k.fx, q.k.fy).length() / DVec2::new(tpl.k.fx, tpl.k.fy).length();
    tpl.distance * ratio_box * ratio_f
}

/// Estimates the pose of the query part from its best template.
///
/// The object centre's depth `z` comes from the measured depth (the part's median depth
/// plus the template's centre-behind-surface offset `distance - surface_depth`, scaled by
/// the size ratio) or from the projective distance. The centre's pixel is the query box
/// centre minus the template's box-centre offset scaled to the query, and the rotation is
/// the template's rotation seen along the ray through that pixel.
pub fn estimate_pose(tpl: &TemplateGeometry, q: &QueryGeometry, mode: TranslationMode) -> Pose {
    let z_proj = projective_z(tpl, q);
    let z = match (mode, q.measured_depth) {
        (TranslationMode::Depth, Some(d)) if d > 0.0 => {
            // The centre lies (distance - surface_depth) behind the visible surface in the
            // template; the offset is metric and so does not scale with distance.
            d + (tpl.distance - tpl.surface_depth)
        }
        _ => z_proj,
    };
    // Offset of the template's box centre from the projected object centre (pixels),
    // scaled from the template camera to the query camera at depth z.
    let off_r = centre(&tpl.bbox) - DVec2::new(tpl.k.cx, tpl.k.cy);
    let scale = DVec2::new(q.k.fx / tpl.k.fx, q.k.fy / tpl.k.fy) * (tpl.distance / z);
    let c = centre(&q.bbox) - off_r * scale;
    let ray = q.k.unproject(c.x, c.y, 1.0);
    // `ray` has unit z, so this puts the centre on the ray at depth z.
    let t = ray * z;
    let r = ray_rotation(ray) * tpl.r;
    Pose::new(r, t)
}

/// The median of the valid (non-zero) depth values at the mask's pixels, or `None` when
/// fewer than `min_valid` are valid. `scratch` is reused to avoid allocation.
pub fn median_masked_depth(
    depth: &[f32],
    mask: &[u8],
    min_valid: usize,
    scratch: &mut Vec<f32>,
) -> Option<f64> {
    scratch.clear();
    scratch.extend(
        depth
            .iter()
            .zip(mask)
            .filter(|(&d, &m)| m != 0 && d > 0.0)
            .map(|(&d, _)| d),
    );
    if scratch.len() < min_valid.max(1) {
        return None;
    }
    let mid = scratch.len() / 2;
    let (_, m, _) = scratch.select_nth_unstable_by(mid, f32::total_cmp);
    Some(*m as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{look_at, rotation_angle_deg};
    use crate::image::BBox;
    use crate::mesh::primitives::cuboid;
    use crate::render::{render, Light, RenderObject};

    fn render_box_geometry(pose: &Pose, k: &Intrinsics) -> (BBox, f64) {
        let mesh = cuboid(glam::Vec3::new(60.0, 40.0, 30.0));
        let out = render(
            &[RenderObject {
                mesh: &mesh,
                pose: *pose,
                albedo: 1.0,
            }],
            k,
            &Light::default(),
        );
        let mask = out.mask_of(0);
        let bbox = BBox::of_mask(&mask).unwrap();
        let d = median_masked_depth(&out.depth.data, &mask.data, 10, &mut Vec::new()).unwrap();
        (bbox, d)
    }

    #[test]
    fn recovers_an_off_axis_pose_from_its_template() {
        let k = Intrinsics::primesense_vga();
        // The query: a box 700 mm away, well off the optical axis.
        let view = look_at(DVec3::new(200.0, -300.0, 350.0), DVec3::ZERO, DVec3::Z);
        let t_true = DVec3::new(180.0, 120.0, 700.0);
        let r_true = ray_rotation(t_true) * view;
        let truth = Pose::new(r_true, t_true);
        let (qbox, qdepth) = render_box_geometry(&truth, &k);
        // The template: the same view rendered on axis at 400 mm.
        let tpl_pose = Pose::new(view, DVec3::new(0.0, 0.0, 400.0));
        let (tbox, tdepth) = render_box_geometry(&tpl_pose, &k);
        let tpl = TemplateGeometry {
            r: view,
            distance: 400.0,
            bbox: tbox,
            k,
            surface_depth: tdepth,
        };
        let q = QueryGeometry {
            bbox: qbox,
            k,
            measured_depth: Some(qdepth),
        };
        let est = estimate_pose(&tpl, &q, TranslationMode::Depth);
        assert!(
            rotation_angle_deg(&est.r, &truth.r) < 1.0,
            "{}",
            rotation_angle_deg(&est.r, &truth.r)
        );
        assert!(
            (est.t - truth.t).length() < 5.0,
            "depth-based t off by {}",
            (est.t - truth.t).length()
        );
        let est = estimate_pose(
            &tpl,
            &QueryGeometry {
                measured_depth: None,
                ..q
            },
            TranslationMode::Depth,
        );
        assert!(
            (est.t - truth.t).length() < 25.0,
            "projective t off by {}",
            (est.t - truth.t).length()
        );
    }

    #[test]
    fn median_ignores_holes_and_background() {
        let depth = [0.0, 500.0, 510.0, 900.0, 505.0];
        let mask = [1, 1, 1, 0, 1];
        assert_eq!(
            median_masked_depth(&depth, &mask, 1, &mut Vec::new()),
            Some(505.0)
        );
        assert_eq!(median_masked_depth(&depth, &mask, 4, &mut Vec::new()), None);
    }
}
