//! A CPU rasteriser: depth (mm), object labels, normals and shaded grey images.
//!
//! Triangles are rasterised with edge functions sampled at pixel centres (integer
//! coordinates, OpenCV convention); a pixel is covered when its centre lies inside the
//! projected triangle (top-left fill rule). Depth is the camera-frame z of the surface,
//! interpolated perspective-correctly (1/z is affine in screen space). Several objects
//! share one z-buffer, so they occlude each other.

use crate::geometry::{Intrinsics, Pose};
use crate::image::{DepthImage, GreyImage, Image, MaskImage};
use crate::mesh::Mesh;
use glam::{DVec3, Vec3};

/// One object to draw: a mesh at a pose with a grey albedo.
#[derive(Clone, Copy, Debug)]
pub struct RenderObject<'a> {
    /// The mesh (mm).
    pub mesh: &'a Mesh,
    /// Model-to-camera pose.
    pub pose: Pose,
    /// Diffuse reflectance in 0..1.
    pub albedo: f32,
}

/// Phong lighting in the camera frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// Unit vector from the surface towards the light, camera frame.
    pub direction: Vec3,
    /// Ambient term (0..1).
    pub ambient: f32,
    /// Diffuse (Lambert) weight.
    pub diffuse: f32,
    /// Specular weight.
    pub specular: f32,
    /// Phong exponent.
    pub shininess: f32,
}

impl Default for Light {
    fn default() -> Self {
        Self {
            direction: Vec3::new(0.3, -0.5, -1.0).normalize(),
            ambient: 0.25,
            diffuse: 0.65,
            specular: 0.15,
            shininess: 20.0,
        }
    }
}

/// Everything one render produces, all at the size of the intrinsics.
#[derive(Clone, Debug)]
pub struct RenderOutput {
    /// Camera-frame z in mm, 0 where no object is seen.
    pub depth: DepthImage,
    /// 0 where empty, `i + 1` where object `i` of the input is the nearest surface.
    pub labels: Image<u16>,
    /// Camera-frame unit normals facing the camera, zero where empty.
    pub normals: Image<Vec3>,
    /// Shaded grey level, 0 where empty.
    pub grey: GreyImage,
}

impl RenderOutput {
    /// The visible mask of object `i` (its label is `i + 1`).
    pub fn mask_of(&self, i: usize) -> MaskImage {
        let label = (i + 1) as u16;
        Image {
            width: self.labels.width,
            height: self.labels.height,
            data: self
                .labels
                .data
                .iter()
                .map(|&l| u8::from(l == label))
                .collect(),
        }
    }
}

/// Nearest depth (mm) a triangle may reach before it is discarded.
const NEAR_MM: f64 = 1.0;

/// Renders `objects` with mutual occlusion.
pub fn render(objects: &[RenderObject<'_>], k: &Intrinsics, light: &Light) -> RenderOutput {
    let (w, h) = (k.width, k.height);
    let mut depth = DepthImage::new(w, h);
    let mut labels = Image::<u16>::new(w, h);
    let mut normals = Image::<Vec3>::filled(w, h, Vec3::ZERO);
    for (i, obj) in objects.iter().enumerate() {
        raster_object(
            obj,
            k,
            (i + 1) as u16,
            &mut depth,
            &mut labels,
            &mut normals,
        );
    }
    let grey = shade(&depth, &normals, &labels, objects, k, light);
    RenderOutput {
        depth,
        labels,
        normals,
        grey,
    }
}

/// Renders the depth image of one mesh (mm, 0 where empty).
pub fn render_depth(mesh: &Mesh, pose: &Pose, k: &Intrinsics) -> DepthImage {
    let obj = RenderObject {
        mesh,
        pose: *pose,
        albedo: 1.0,
    };
    render(&[obj], k, &Light::default()).depth
}

fn raster_object(
    obj: &RenderObject<'_>,
    k: &Intrinsics,
    label: u16,
    depth: &mut DepthImage,
    labels: &mut Image<u16>,
    normals: &mut Image<Vec3>,
) {
    let cam: Vec<DVec3> = obj
        .mesh
        .vertices
        .iter()
        .map(|v| obj.pose.transform(v.as_dvec3()))
        .collect();
    let (w, h) = (k.width as i64, k.height as i64);
    for f in &obj.mesh.faces {
        let p = [cam[f[0] as usize], cam[f[1] as usize], cam[f[2] as usize]];
        if p.iter().any(|q| q.z < NEAR_MM) {
            continue;
        }
        let n = (p[1] - p[0]).cross(p[2] - p[0]);
        if n.length_squared() == 0.0 {
            continue;
        }
        let mut n = n.normalize();
        // Face the camera (meshes are not trusted to be consistently oriented).
        if n.dot(p[0]) > 0.0 {
            n = -n;
        }
        let s = [k.project(p[0]), k.project(p[1]), k.project(p[2])];
        let area = (s[1] - s[0]).perp_dot(s[2] - s[0]);
        if area.abs() < 1e-12 {
            continue;
        }
        let min_x = s
            .iter()
            .map(|q| q.x)
            .fold(f64::INFINITY, f64::min)
            .ceil()
            .max(0.0) as i64;
        let max_x = s
            .iter()
            .map(|q| q.x)
            .fold(f64::NEG_INFINITY, f64::max)
            .floor()
            .min((w - 1) as f64) as i64;
        let min_y = s
            .iter()
            .map(|q| q.y)
            .fold(f64::INFINITY, f64::min)
            .ceil()
            .max(0.0) as i64;
        let max_y = s
            .iter()
            .map(|q| q.y)
            .fold(f64::NEG_INFINITY, f64::max)
            .floor()
            .min((h - 1) as f64) as i64;
        if min_x > max_x || min_y > max_y {
            continue;
        }
        let inv_z = [1.0 / p[0].z, 1.0 / p[1].z, 1.0 / p[2].z];
        let nf = n.as_vec3();
        for y in min_y..=max_y {
            for x in min_x..=max_x {
                let q = glam::DVec2::new(x as f64, y as f64);
                let mut b = [
                    (s[2] - s[1]).perp_dot(q - s[1]) / area,
                    (s[0] - s[2]).perp_dot(q - s[2]) / area,
                    (s[1] - s[0]).perp_dot(q - s[0]) / area,
                ];
                if b.iter().any(|&v| v < 0.0) {
                    continue;
                }
                // Top-left rule approximation: a centre exactly on an edge belongs to the
                // triangle; shared edges are resolved by the z-test with equal depths.
                let sum: f64 = b.iter().sum();
                for v in &mut b {
                    *v /= sum;
                }
                let z = 1.0 / (b[0] * inv_z[0] + b[1] * inv_z[1] + b[2] * inv_z[2]);
                let idx = (y * w + x) as usize;
                let cur = depth.data[idx];
                if cur == 0.0 || (z as f32) < cur {
                    depth.data[idx] = z as f32;
                    labels.data[idx] = label;
                    normals.data[idx] = nf;
                }
            }
        }
    }
}

fn shade(
    depth: &DepthImage,
    normals: &Image<Vec3>,
    labels: &Image<u16>,
    objects: &[RenderObject<'_>],
    k: &Intrinsics,
    light: &Light,
) -> GreyImage {
    let mut grey = GreyImage::new(depth.width, depth.height);
    let l = light.direction.normalize();
    for y in 0..depth.height {
        for x in 0..depth.width {
            let idx = (y * depth.width + x) as usize;
            let label = labels.data[idx];
            if label == 0 {
                continue;
            }
            let n = normals.data[idx];
            let view = -k
                .unproject(x as f64, y as f64, depth.data[idx] as f64)
                .normalize()
                .as_vec3();
            let diff = n.dot(l).max(0.0);
            let refl = (2.0 * n.dot(l) * n - l).normalize_or_zero();
            let spec = if diff > 0.0 {
                refl.dot(view).max(0.0).powf(light.shininess)
            } else {
                0.0
            };
            let albedo = objects[label as usize - 1].albedo;
            let v = albedo * (light.ambient + light.diffuse * diff) + light.specular * spec;
            grey.data[idx] = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
        }
    }
    grey
}
