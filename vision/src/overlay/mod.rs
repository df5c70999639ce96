//! Owns drawing on RGB images for people to look at: an estimated pose over its frame
//! (the model's shaded silhouette and contour from [`crate::render`], its axes, boxes,
//! text in the built-in [`font`]), [`plot`]s of scores and cycle times, and contact
//! sheets. Pure: images in, images out; `dcspose inspect` writes them (docs/inspect.md).
//!
//! Conventions: pixel centres at integer coordinates (as the renderer); everything
//! outside the image is clipped; colours are RGB `[u8; 3]`.

pub mod font;
pub mod plot;
pub mod result;

use crate::geometry::{Intrinsics, Pose};
use crate::image::{MaskImage, RgbImage};
use crate::mesh::Mesh;
use crate::render::{render_depth, Light, RenderObject, Renderer};
use glam::{DVec2, DVec3};

/// An RGB colour.
pub type Colour = [u8; 3];

/// Accepted results (`ok`).
pub const GREEN: Colour = [40, 220, 60];
/// Results below the acceptance score (`ng`).
pub const AMBER: Colour = [255, 170, 0];
/// Failed triggers.
pub const RED: Colour = [235, 40, 40];
/// Requested boxes (regions of interest).
pub const CYAN: Colour = [0, 210, 230];
/// White.
pub const WHITE: Colour = [255, 255, 255];
/// Black.
pub const BLACK: Colour = [0, 0, 0];
/// The model's x axis.
pub const AXIS_X: Colour = [255, 0, 0];
/// The model's y axis.
pub const AXIS_Y: Colour = [0, 255, 0];
/// The model's z axis.
pub const AXIS_Z: Colour = [40, 90, 255];
/// The model origin (the projected translation), drawn over the axes.
pub const ORIGIN: Colour = [255, 0, 255];

/// Sets pixel `(x, y)` if it lies in the image.
#[inline]
pub fn put(img: &mut RgbImage, x: i32, y: i32, c: Colour) {
    if x >= 0 && y >= 0 && (x as u32) < img.width && (y as u32) < img.height {
        *img.get_mut(x as u32, y as u32) = c;
    }
}

/// Mixes `c` into pixel `(x, y)` with weight `alpha` (0: unchanged, 1: `c`), if inside.
#[inline]
pub fn blend(img: &mut RgbImage, x: i32, y: i32, c: Colour, alpha: f32) {
    if x >= 0 && y >= 0 && (x as u32) < img.width && (y as u32) < img.height {
        let p = img.get_mut(x as u32, y as u32);
        for (v, t) in p.iter_mut().zip(c) {
            *v = (*v as f32 * (1.0 - alpha) + t as f32 * alpha).round() as u8;
        }
    }
}

/// Fills the rectangle with top-left `(x, y)` and size `w x h`, clipped to the image.
pub fn fill_rect(img: &mut RgbImage, x: i32, y: i32, w: i32, h: i32, c: Colour) {
    let x0 = x.max(0);
    let y0 = y.max(0);
    let x1 = (x + w).min(img.width as i32);
    let y1 = (y + h).min(img.height as i32);
    for yy in y0..y1 {
        for xx in x0..x1 {
            *img.get_mut(xx as u32, yy as u32) = c;
        }
    }
}

/// Draws the outline of a BOP box `[x, y, w, h]` (covering columns `x..=x+w` and rows
/// `y..=y+h`), `thickness` pixels wide, growing inwards.
pub fn draw_rect(img: &mut RgbImage, bbox: [i32; 4], c: Colour, thickness: u32) {
    let [x, y, w, h] = bbox;
    let t = thickness.max(1) as i32;
    fill_rect(img, x, y, w + 1, t, c);
    fill_rect(img, x, y + h + 1 - t, w + 1, t, c);
    fill_rect(img, x, y, t, h + 1, c);
    fill_rect(img, x + w + 1 - t, y, t, h + 1, c);
}

/// Draws a straight line from `a` to `b` (pixel coordinates), `thickness` pixels wide.
pub fn draw_line(img: &mut RgbImage, a: DVec2, b: DVec2, c: Colour, thickness: u32) {
    let d = b - a;
    let steps = d.x.abs().max(d.y.abs()).ceil().max(1.0);
    // Lines far outside the image are clipped by `put`; bound the work anyway.
    let steps = steps.min(4.0 * (img.width + img.height) as f64) as usize;
    let t = thickness.max(1) as i32;
    let off = (t - 1) / 2;
    for i in 0..=steps {
        let p = a + d * (i as f64 / steps as f64);
        let (x, y) = (p.x.round() as i32 - off, p.y.round() as i32 - off);
        fill_rect(img, x, y, t, t, c);
    }
}

/// Fills a disc of `radius` pixels around `centre`.
pub fn fill_disc(img: &mut RgbImage, centre: DVec2, radius: f64, c: Colour) {
    let r = radius.ceil() as i32;
    let (cx, cy) = (centre.x.round() as i32, centre.y.round() as i32);
    for dy in -r..=r {
        for dx in -r..=r {
            if ((dx * dx + dy * dy) as f64) <= radius * radius {
                put(img, cx + dx, cy + dy, c);
            }
        }
    }
}

/// How [`draw_model`] paints a model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelStyle {
    /// Tint of the shaded silhouette and colour of the contour.
    pub colour: Colour,
    /// Weight of the shaded silhouette over the frame (0: contour only).
    pub alpha: f32,
    /// Draw the contour (two pixels: the silhouette's edge and the ring just outside).
    pub contour: bool,
}

impl Default for ModelStyle {
    fn default() -> Self {
        Self {
            colour: GREEN,
            alpha: 0.45,
            contour: true,
        }
    }
}

/// The silhouette of `mesh` at `pose` seen through `k` (1 inside), with its shading
/// (0..=255, the renderer's default light, albedo 1).
pub fn silhouette(mesh: &Mesh, pose: &Pose, k: &Intrinsics) -> (MaskImage, Vec<u8>) {
    let obj = RenderObject {
        mesh,
        pose: *pose,
        albedo: 1.0,
    };
    let out = Renderer::new().render(&[obj], k, &Light::default());
    (out.mask_of(0), out.grey.data)
}

/// Whether pixel `(x, y)` lies in `mask` and is set.
fn on(mask: &MaskImage, x: i64, y: i64) -> bool {
    x >= 0
        && y >= 0
        && x < mask.width as i64
        && y < mask.height as i64
        && mask.data[(y * mask.width as i64 + x) as usize] != 0
}

/// Paints the contour of `mask` in `c`: mask pixels with a 4-neighbour outside it and,
/// with `outer`, the outside pixels next to it.
pub fn draw_mask_contour(img: &mut RgbImage, mask: &MaskImage, c: Colour, outer: bool) {
    let (w, h) = (
        mask.width.min(img.width) as i64,
        mask.height.min(img.height) as i64,
    );
    for y in 0..h {
        for x in 0..w {
            let inside = on(mask, x, y);
            let n = [(x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)];
            let edge = if inside {
                n.iter().any(|&(a, b)| !on(mask, a, b))
            } else {
                outer && n.iter().any(|&(a, b)| on(mask, a, b))
            };
            if edge {
                *img.get_mut(x as u32, y as u32) = c;
            }
        }
    }
}

/// Paints `mesh` at `pose` over `img` (the frame seen through `k`, same size): the
/// shaded silhouette blended in `style.colour`, then the contour. Returns the
/// silhouette's mask.
pub fn draw_model(
    img: &mut RgbImage,
    mesh: &Mesh,
    pose: &Pose,
    k: &Intrinsics,
    style: &ModelStyle,
) -> MaskImage {
    let (mask, grey) = silhouette(mesh, pose, k);
    if style.alpha > 0.0 {
        for (i, (&m, &g)) in mask.data.iter().zip(&grey).enumerate() {
            if m == 0 || i >= img.data.len() {
                continue;
            }
            // Shade the tint: dark faces darker, lit faces towards the tint itself.
            let s = 0.35 + 0.65 * g as f32 / 255.0;
            let tint = style.colour.map(|v| (v as f32 * s) as u8);
            let (x, y) = (
                (i as u32 % mask.width) as i32,
                (i as u32 / mask.width) as i32,
            );
            blend(img, x, y, tint, style.alpha);
        }
    }
    if style.contour {
        draw_mask_contour(img, &mask, style.colour, true);
    }
    mask
}

/// Paints only the contour of `mesh` at `pose` (one pixel, the silhouette's own edge).
pub fn draw_contour(img: &mut RgbImage, mesh: &Mesh, pose: &Pose, k: &Intrinsics, c: Colour) {
    let depth = render_depth(mesh, pose, k);
    let mask = MaskImage {
        width: depth.width,
        height: depth.height,
        data: depth.data.iter().map(|&z| u8::from(z > 0.0)).collect(),
    };
    draw_mask_contour(img, &mask, c, false);
}

/// Draws the model's axes at `pose`, `length_mm` long (x red, y green, z blue), and a
/// disc at the origin. Returns the origin's pixel (the projected translation), or `None`
/// when the origin is not in front of the camera (nothing is drawn then). Axis ends
/// behind the camera are cut at 1 mm in front of it.
pub fn draw_axes(
    img: &mut RgbImage,
    pose: &Pose,
    k: &Intrinsics,
    length_mm: f64,
    thickness: u32,
) -> Option<DVec2> {
    let o = pose.t;
    if o.z <= 1.0 {
        return None;
    }
    let po = k.project(o);
    for (axis, c) in [(DVec3::X, AXIS_X), (DVec3::Y, AXIS_Y), (DVec3::Z, AXIS_Z)] {
        let mut e = o + pose.r * axis * length_mm;
        if e.z < 1.0 {
            // Move the end along the axis to z = 1 mm.
            let s = (o.z - 1.0) / (o.z - e.z);
            e = o + (e - o) * s;
        }
        draw_line(img, po, k.project(e), c, thickness);
    }
    fill_disc(img, po, thickness as f64 + 1.5, ORIGIN);
    Some(po)
}

/// `img` scaled to `width` pixels wide (height in proportion), each output pixel the mean
/// of the input pixels it covers (nearest pixel when enlarging).
pub fn resize_to_width(img: &RgbImage, width: u32) -> RgbImage {
    let width = width.max(1);
    let height = ((img.height as u64 * width as u64) / img.width.max(1) as u64).max(1) as u32;
    let mut out = RgbImage::new(width, height);
    let sx = img.width as f64 / width as f64;
    let sy = img.height as f64 / height as f64;
    for y in 0..height {
        let y0 = (y as f64 * sy) as u32;
        let y1 = (((y + 1) as f64 * sy) as u32).clamp(y0 + 1, img.height);
        for x in 0..width {
            let x0 = (x as f64 * sx) as u32;
            let x1 = (((x + 1) as f64 * sx) as u32).clamp(x0 + 1, img.width);
            let mut sum = [0u32; 3];
            for yy in y0..y1 {
                for xx in x0..x1 {
                    for (s, v) in sum.iter_mut().zip(img.get(xx, yy)) {
                        *s += *v as u32;
                    }
                }
            }
            let n = (y1 - y0) * (x1 - x0);
            *out.get_mut(x, y) = sum.map(|s| ((s + n / 2) / n) as u8);
        }
    }
    out
}

/// A grid of `tiles` (each scaled to `tile_width`), `cols` per row, with each tile's
/// caption drawn under it; tiles of other aspect ratios are top-aligned in their cell.
pub fn contact_sheet(tiles: &[(RgbImage, String)], cols: u32, tile_width: u32) -> RgbImage {
    const GAP: u32 = 4;
    let cols = cols.clamp(1, tiles.len().max(1) as u32);
    let scaled: Vec<RgbImage> = tiles
        .iter()
        .map(|(t, _)| resize_to_width(t, tile_width))
        .collect();
    let caption_h = font::LINE_H + 4;
    let cell_h = scaled.iter().map(|t| t.height).max().unwrap_or(1) + caption_h;
    let rows = (tiles.len() as u32).div_ceil(cols).max(1);
    let w = cols * (tile_width + GAP) + GAP;
    let h = rows * (cell_h + GAP) + GAP;
    let mut sheet = RgbImage::filled(w, h, [32, 32, 32]);
    for (i, (t, (_, caption))) in scaled.iter().zip(tiles).enumerate() {
        let (c, r) = (i as u32 % cols, i as u32 / cols);
        let (x0, y0) = (GAP + c * (tile_width + GAP), GAP + r * (cell_h + GAP));
        for y in 0..t.height {
            let src = &t.data[(y * t.width) as usize..((y + 1) * t.width) as usize];
            let at = ((y0 + y) * w + x0) as usize;
            sheet.data[at..at + src.len()].copy_from_slice(src);
        }
        // Captions longer than the tile are cut.
        let max_chars = (tile_width / font::ADVANCE) as usize;
        let text: String = caption.chars().take(max_chars).collect();
        font::draw_text(
            &mut sheet,
            x0 as i32,
            (y0 + t.height + 2) as i32,
            &text,
            1,
            WHITE,
        );
    }
    sheet
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives::cuboid;
    use glam::{DMat3, Vec3};

    fn k() -> Intrinsics {
        Intrinsics::new(300.0, 300.0, 79.5, 59.5, 160, 120)
    }

    fn pose() -> Pose {
        Pose::new(
            DMat3::from_euler(glam::EulerRot::XYZ, 0.4, -0.3, 0.2),
            DVec3::new(8.0, -5.0, 600.0),
        )
    }

    #[test]
    fn silhouette_matches_the_rendered_mask_and_keeps_the_frame_elsewhere() {
        let mesh = cuboid(Vec3::new(60.0, 40.0, 30.0));
        let k = k();
        // The ground-truth mask: the depth renderer's covered pixels.
        let depth = crate::render::render_depth(&mesh, &pose(), &k);
        let frame = RgbImage::filled(k.width, k.height, [10, 20, 30]);
        let mut img = frame.clone();
        let style = ModelStyle {
            contour: false,
            ..ModelStyle::default()
        };
        let mask = draw_model(&mut img, &mesh, &pose(), &k, &style);
        let (mut inter, mut union) = (0, 0);
        for i in 0..mask.data.len() {
            let a = mask.data[i] != 0;
            let b = depth.data[i] > 0.0;
            inter += u32::from(a && b);
            union += u32::from(a || b);
            // Painted exactly where the silhouette is.
            assert_eq!(img.data[i] != frame.data[i], a, "pixel {i}");
        }
        assert!(union > 500);
        assert_eq!(inter, union);
    }

    #[test]
    fn axes_start_at_the_projected_translation() {
        let k = k();
        let mut img = RgbImage::new(k.width, k.height);
        let p = pose();
        let o = draw_axes(&mut img, &p, &k, 30.0, 1).unwrap();
        let want = k.project(p.t);
        assert!((o - want).length() < 1e-9);
        assert_eq!(
            *img.get(want.x.round() as u32, want.y.round() as u32),
            ORIGIN
        );
        // The x axis' end is red.
        let e = k.project(p.t + p.r * DVec3::X * 30.0);
        assert_eq!(*img.get(e.x.round() as u32, e.y.round() as u32), AXIS_X);
        // Behind the camera: nothing drawn.
        let mut blank = RgbImage::new(k.width, k.height);
        let behind = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, -5.0));
        assert!(draw_axes(&mut blank, &behind, &k, 30.0, 1).is_none());
        assert!(blank.data.iter().all(|p| *p == BLACK));
    }

    #[test]
    fn rect_outline_covers_the_bop_box_edges() {
        let mut img = RgbImage::new(20, 20);
        draw_rect(&mut img, [2, 3, 10, 5], RED, 1);
        assert_eq!(*img.get(2, 3), RED);
        assert_eq!(*img.get(12, 8), RED);
        assert_eq!(*img.get(7, 5), BLACK);
        assert_eq!(*img.get(13, 8), BLACK);
        // Clipped, not panicking.
        draw_rect(&mut img, [-5, -5, 100, 100], CYAN, 2);
    }

    #[test]
    fn resize_averages_and_contact_sheet_places_tiles() {
        let mut img = RgbImage::filled(4, 2, [0, 0, 0]);
        *img.get_mut(0, 0) = [200, 200, 200];
        let small = resize_to_width(&img, 2);
        assert_eq!((small.width, small.height), (2, 1));
        assert_eq!(*small.get(0, 0), [50, 50, 50]);
        let a = RgbImage::filled(40, 30, [255, 0, 0]);
        let b = RgbImage::filled(40, 30, [0, 0, 255]);
        let sheet = contact_sheet(&[(a, "A".into()), (b, "B".into())], 2, 20);
        // Two 20-pixel tiles with 4-pixel gaps.
        assert_eq!(sheet.width, 2 * 24 + 4);
        assert_eq!(*sheet.get(4, 4), [255, 0, 0]);
        assert_eq!(*sheet.get(28, 4), [0, 0, 255]);
    }
}
