//! Owns the picture of one result over its frame, as `dcspose inspect` and the daemon's
//! captures both draw it (docs/inspect.md "What a picture shows"): each estimate's
//! shaded silhouette and contour in its status colour, its box with the score above it,
//! its axes, and a title strip.

use super::font::draw_label;
use super::{draw_axes, draw_model, draw_rect, Colour, ModelStyle, BLACK};
use crate::geometry::{Intrinsics, Pose};
use crate::image::{BBox, RgbImage};
use crate::mesh::Mesh;

/// The font scale of labels on `img` (2 from 960 pixels wide, else 1).
pub fn label_scale(img: &RgbImage) -> u32 {
    if img.width >= 960 {
        2
    } else {
        1
    }
}

/// Paints `mesh` at `pose` in `colour` (shaded silhouette and contour), the silhouette's
/// box with `score` above it, and the axes (35% of the model's box diagonal).
pub fn draw_estimate(
    img: &mut RgbImage,
    mesh: &Mesh,
    pose: &Pose,
    k: &Intrinsics,
    colour: Colour,
    score: Option<f64>,
) {
    let scale = label_scale(img);
    let style = ModelStyle {
        colour,
        ..ModelStyle::default()
    };
    let mask = draw_model(img, mesh, pose, k, &style);
    let axis_mm = mesh
        .bounds()
        .map_or(30.0, |(lo, hi)| (hi - lo).length() as f64 * 0.35);
    if let Some(b) = BBox::of_mask(&mask) {
        draw_rect(img, b.to_array(), colour, 1);
        if let Some(s) = score {
            let h = 10 * scale as i32;
            let text = format!("{s:.3}");
            draw_label(img, b.x, (b.y - h).max(0), &text, scale, BLACK, colour);
        }
    }
    draw_axes(img, pose, k, axis_mm, scale + 1);
}

/// The title strip: `text` in `colour` on black, at the top left.
pub fn draw_title(img: &mut RgbImage, text: &str, colour: Colour) {
    let scale = label_scale(img) + 1;
    draw_label(img, 0, 0, text, scale, colour, BLACK);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives;

    #[test]
    fn an_estimate_is_painted_around_its_projected_origin_and_the_title_at_the_top() {
        let k = Intrinsics::new(300.0, 300.0, 79.5, 59.5, 160, 120);
        let mut img = RgbImage::new(160, 120);
        let mesh = primitives::cuboid(glam::Vec3::splat(40.0));
        let pose = Pose::from_bop(
            &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            &[0.0, 0.0, 400.0],
        );
        draw_estimate(&mut img, &mesh, &pose, &k, super::super::GREEN, Some(0.9));
        // The origin marker at the image centre, paint near it, none in the far corner.
        assert_eq!(*img.get(80, 60), super::super::ORIGIN);
        assert_ne!(*img.get(80 - 10, 60 + 10), [0, 0, 0]);
        assert_eq!(*img.get(159, 119), [0, 0, 0]);
        draw_title(&mut img, "OK", super::super::GREEN);
        assert!((0..20).any(|x| *img.get(x, 3) == super::super::GREEN));
    }
}
