//! Rendering one template: the object at a template pose (camera `distance` mm from the
//! object centre, looking at it), in a window just large enough for the object, then
//! cropped and normalised by the shared preprocessing rule.
//!
//! Used by the bank builder and by the training-data writer, so that templates are the
//! same everywhere. Templates are grey (RGB = grey, three equal channels), shaded by a
//! fixed light, on a black background; their depth is normalised in
//! [`DepthMode::Template`] (background removed).

use crate::geometry::{Intrinsics, Pose};
use crate::image::{BBox, RgbImage};
use crate::mesh::Mesh;
use crate::pose::{median_masked_depth, TemplateGeometry};
use crate::preprocess::{preprocess_into, Crops, DepthMode, PreprocessError};
use crate::render::{render, Light, RenderObject};
use glam::{DMat3, DVec3, Vec3};

/// How templates are rendered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TemplateParams {
    /// Focal length of the template camera (pixels, fx = fy).
    pub focal_px: f64,
    /// Camera distance from the object centre (mm).
    pub distance_mm: f64,
    /// The fixed light.
    pub light: Light,
    /// Grey albedo.
    pub albedo: f32,
}

impl Default for TemplateParams {
    fn default() -> Self {
        Self {
            focal_px: 570.0,
            distance_mm: crate::viewpoints::TEMPLATE_DISTANCE_MM,
            light: Light {
                direction: Vec3::new(0.2, -0.4, -1.0).normalize(),
                ambient: 0.3,
                diffuse: 0.6,
                specular: 0.1,
                shininess: 20.0,
            },
            albedo: 0.85,
        }
    }
}

/// Why a template could not be made.
#[derive(Debug, thiserror::Error)]
pub enum TemplateError {
    /// The mesh has no vertices.
    #[error("the mesh is empty")]
    EmptyMesh,
    /// The object is not visible at this pose (too close, or degenerate).
    #[error("the object renders to no pixel at this pose")]
    NotVisible,
    /// Preprocessing refused the render.
    #[error(transparent)]
    Preprocess(#[from] PreprocessError),
}

/// A rendered and preprocessed template.
#[derive(Clone, Debug)]
pub struct Template {
    /// Geometry for the pose estimate (rotation, box, camera, surface depth).
    pub geometry: TemplateGeometry,
    /// Network-ready crops.
    pub crops: Crops,
}

/// The radius (mm) of the smallest origin-centred sphere holding the mesh.
pub fn bounding_radius(mesh: &Mesh) -> f64 {
    mesh.vertices
        .iter()
        .map(|v| v.length() as f64)
        .fold(0.0, f64::max)
}

/// Renders `mesh` at rotation `r` (the object centre at `(0, 0, distance)`) and crops it
/// to `crops` (whose side sets the crop size).
pub fn render_template(
    mesh: &Mesh,
    r: &DMat3,
    params: &TemplateParams,
    crops: &mut Crops,
) -> Result<TemplateGeometry, TemplateError> {
    let radius = bounding_radius(mesh);
    if mesh.vertices.is_empty() || radius <= 0.0 {
        return Err(TemplateError::EmptyMesh);
    }
    if radius >= params.distance_mm * 0.9 {
        return Err(TemplateError::NotVisible);
    }
    // A window centred on the principal point, large enough for the bounding sphere.
    let half = (params.focal_px * radius / (params.distance_mm - radius)).ceil() + 4.0;
    let side = 2 * half as u32 + 1;
    let k = Intrinsics::new(params.focal_px, params.focal_px, half, half, side, side);
    let pose = Pose::new(*r, DVec3::new(0.0, 0.0, params.distance_mm));
    let out = render(
        &[RenderObject {
            mesh,
            pose,
            albedo: params.albedo,
        }],
        &k,
        &params.light,
    );
    let mask = out.mask_of(0);
    let bbox = BBox::of_mask(&mask).ok_or(TemplateError::NotVisible)?;
    let rgb = RgbImage {
        width: side,
        height: side,
        data: out.grey.data.iter().map(|&g| [g, g, g]).collect(),
    };
    let mut scratch = vec![0.0f32; crops.rgb.data.len()];
    preprocess_into(
        &rgb,
        &out.depth,
        Some(&mask),
        bbox,
        DepthMode::Template,
        crops,
        &mut scratch,
    )?;
    let surface_depth = median_masked_depth(&out.depth.data, &mask.data, 1, &mut Vec::new())
        .ok_or(TemplateError::NotVisible)?;
    Ok(TemplateGeometry {
        r: *r,
        distance: params.distance_mm,
        bbox,
        k,
        surface_depth,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives::cuboid;
    use crate::preprocess::CROP_SIZE;

    #[test]
    fn template_is_centred_and_normalised() {
        let mesh = cuboid(Vec3::new(60.0, 40.0, 20.0));
        let r = crate::geometry::look_at(DVec3::new(1.0, -2.0, 3.0), DVec3::ZERO, DVec3::Z);
        let mut crops = Crops::new(CROP_SIZE);
        let g = render_template(&mesh, &r, &TemplateParams::default(), &mut crops).unwrap();
        // The object centre projects to the principal point, so the box straddles it.
        assert!((g.bbox.x as f64) < g.k.cx && ((g.bbox.x + g.bbox.w) as f64) > g.k.cx);
        assert!(g.surface_depth < 400.0 && g.surface_depth > 400.0 - 40.0);
        // Depth normalised to 1..255 on the object, 0 off it; the box fills the crop side.
        let on: Vec<u8> = crops
            .depth
            .data
            .iter()
            .zip(&crops.mask.data)
            .filter(|(_, &m)| m != 0)
            .map(|(&d, _)| d)
            .collect();
        assert!(on.iter().all(|&d| d >= 1) && on.contains(&255) && on.contains(&1));
        assert!(crops
            .depth
            .data
            .iter()
            .zip(&crops.mask.data)
            .all(|(&d, &m)| m != 0 || d == 0));
        let cols = (0..CROP_SIZE)
            .filter(|&x| (0..CROP_SIZE).any(|y| *crops.mask.get(x, y) != 0))
            .count();
        let rows = (0..CROP_SIZE)
            .filter(|&y| (0..CROP_SIZE).any(|x| *crops.mask.get(x, y) != 0))
            .count();
        assert!(cols.max(rows) >= CROP_SIZE as usize - 2, "{cols} x {rows}");
    }
}
