//! A CPU rasteriser: depth (mm), object labels, normals and shaded grey images.
//!
//! # Conventions
//! - Pixel centres sit at integer coordinates (OpenCV); a pixel is covered when its
//!   centre lies inside the projected triangle. Centres exactly on an edge follow the
//!   top-left rule (they belong to the triangle to the right of the edge, or below a
//!   horizontal edge), evaluated so that shared edges are covered exactly once (see
//!   [`raster`](self) internals and `docs/rendering.md`).
//! - Depth is the camera-frame `z` (mm) of the surface seen through the pixel centre,
//!   computed exactly from the triangle's plane (perspective-correct); `0` where empty.
//! - Several objects share one z-buffer (on `1/z`), so they occlude each other; object `i`
//!   of the input gets label `i + 1`.
//! - Normals are camera-frame unit vectors facing the camera: interpolated
//!   perspective-correctly from vertex normals when the mesh has them, else the face normal.
//! - Triangles crossing the near plane (`z = near_mm`) are clipped, not dropped.
//!
//! # Structure
//! Rendering is deferred: the raster pass ([`raster`]) writes only `1/z` and the id of
//! the winning triangle per pixel; a resolve pass then computes depth, label, normal and
//! grey once per visible pixel. [`Renderer`] keeps all scratch buffers between calls
//! ([`Renderer::render_into`] reuses a [`RenderOutput`] too) and [`render_batch`] renders
//! many jobs in parallel on rayon's pool.

mod raster;

use crate::geometry::{Intrinsics, Pose};
use crate::image::{DepthImage, GreyImage, Image, MaskImage};
use crate::mesh::Mesh;
use glam::{DVec2, DVec3, Vec3};
use raster::{ceil_i, clip_near, floor_i, raster_spans, ScreenTri};
use rayon::prelude::*;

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

impl Light {
    /// The grey value in `0..=1` of a surface with unit normal `n` and albedo `albedo`
    /// seen along the unit direction `view` (from the surface towards the camera).
    ///
    /// `albedo * (ambient + diffuse * max(n.l, 0)) + specular * max(r.v, 0)^shininess`,
    /// with `r` the reflection of the light direction `l` about `n`, clamped to `0..=1`.
    pub fn shade(&self, n: Vec3, view: Vec3, albedo: f32) -> f32 {
        let l = self.direction.normalize_or_zero();
        let nl = n.dot(l);
        let diff = nl.max(0.0);
        let spec = if nl > 0.0 && self.specular != 0.0 {
            let r = 2.0 * nl * n - l;
            r.dot(view).max(0.0).powf(self.shininess)
        } else {
            0.0
        };
        (albedo * (self.ambient + self.diffuse * diff) + self.specular * spec).clamp(0.0, 1.0)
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
    /// An empty (all-zero) output of the given size.
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            depth: DepthImage::new(width, height),
            labels: Image::new(width, height),
            normals: Image::filled(width, height, Vec3::ZERO),
            grey: GreyImage::new(width, height),
        }
    }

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

    /// Resizes every channel to `width x height` (contents unspecified until rendered).
    fn ensure_size(&mut self, width: u32, height: u32) {
        fn fit<T: Clone>(img: &mut Image<T>, w: u32, h: u32, v: T) {
            if img.width != w || img.height != h {
                img.width = w;
                img.height = h;
                img.data.clear();
                img.data.resize(w as usize * h as usize, v);
            }
        }
        fit(&mut self.depth, width, height, 0.0);
        fit(&mut self.labels, width, height, 0);
        fit(&mut self.normals, width, height, Vec3::ZERO);
        fit(&mut self.grey, width, height, 0);
    }
}

/// Which triangles the rasteriser may skip as facing away from the camera.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Culling {
    /// Cull back faces only where the outward side of a face is known: from the mesh's
    /// vertex normals when it has them (works with inconsistent winding); meshes without
    /// normals are drawn two-sided. The default.
    #[default]
    Auto,
    /// Draw every triangle (two-sided); always correct for closed and open meshes.
    None,
    /// Trust counter-clockwise-from-outside winding and cull faces seen from behind.
    Back,
}

/// Settings of a [`Renderer`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// Near clipping plane (camera-frame z, mm); geometry in front of it is clipped away.
    pub near_mm: f64,
    /// Back-face culling policy.
    pub culling: Culling,
    /// Compute normals and grey (when false, those channels are left all zero).
    pub shading: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            near_mm: 1.0,
            culling: Culling::Auto,
            shading: true,
        }
    }
}

/// Per-triangle data the resolve pass needs (only for triangles that won a pixel).
#[derive(Clone, Copy, Debug)]
struct TriData {
    /// `1/z = a x + b y + c` at pixel `(x, y)`.
    plane: [f64; 3],
    /// First vertex (camera frame) and the dual basis giving barycentrics of a point.
    p0: DVec3,
    g1: DVec3,
    g2: DVec3,
    /// Vertex normals (camera frame, oriented towards the camera side of the face);
    /// all three equal the face normal for flat shading.
    n: [Vec3; 3],
    /// Object index.
    object: u32,
}

/// A projected vertex's neighbouring pixel centres, `ceil` and `floor` of its `x` and
/// `y`, clamped to one beyond the image (`-1..=width`, `-1..=height`): a face covers a
/// centre only if its box `[min ceil x, max floor x] x [min ceil y, max floor y]` holds
/// one inside the image; the clamp keeps every box it rejects rejected. Computed once per
/// vertex, so a face is rejected from three small loads.
#[derive(Clone, Copy, Debug, PartialEq)]
struct VertexCentres {
    ceil_x: i16,
    floor_x: i16,
    ceil_y: i16,
    floor_y: i16,
}

impl VertexCentres {
    /// A vertex behind the near plane or not finite: its faces take the full path.
    const UNKNOWN: Self = Self {
        ceil_x: i16::MIN,
        floor_x: i16::MIN,
        ceil_y: i16::MIN,
        floor_y: i16::MIN,
    };

    fn new(s: DVec2, width: u32, height: u32) -> Option<Self> {
        if !(s.x.is_finite() && s.y.is_finite()) || width >= 32_000 || height >= 32_000 {
            return None;
        }
        let cx = |v: i64| v.clamp(-1, i64::from(width)) as i16;
        let cy = |v: i64| v.clamp(-1, i64::from(height)) as i16;
        Some(Self {
            ceil_x: cx(ceil_i(s.x)),
            floor_x: cx(floor_i(s.x)),
            ceil_y: cy(ceil_i(s.y)),
            floor_y: cy(floor_i(s.y)),
        })
    }

    /// Whether the face of these three vertices surely covers no pixel centre.
    #[inline(always)]
    fn covers_none(v: [Self; 3]) -> bool {
        if v.contains(&Self::UNKNOWN) {
            return false;
        }
        let x_lo = v[0].ceil_x.min(v[1].ceil_x).min(v[2].ceil_x).max(0);
        let x_hi = v[0].floor_x.max(v[1].floor_x).max(v[2].floor_x);
        let y_lo = v[0].ceil_y.min(v[1].ceil_y).min(v[2].ceil_y).max(0);
        let y_hi = v[0].floor_y.max(v[1].floor_y).max(v[2].floor_y);
        // Only a rejection must be exact: a box clamped at the far side (`size`) is
        // never rejected here and goes on to the full test.
        x_lo > x_hi || y_lo > y_hi
    }
}

/// A reusable renderer: owns its scratch buffers so repeated renders allocate nothing.
#[derive(Clone, Debug, Default)]
pub struct Renderer {
    /// Settings used by every render.
    pub options: RenderOptions,
    inv_z: Vec<f32>,
    ids: Vec<u32>,
    tris: Vec<TriData>,
    cam: Vec<DVec3>,
    screen: Vec<DVec2>,
    /// Per vertex: the pixel centres its projection may share a face's box with.
    centres: Vec<VertexCentres>,
}

impl Renderer {
    /// A renderer with default options.
    pub fn new() -> Self {
        Self::default()
    }

    /// A renderer with the given options.
    pub fn with_options(options: RenderOptions) -> Self {
        Self {
            options,
            ..Self::default()
        }
    }

    /// Renders `objects` into a fresh [`RenderOutput`].
    pub fn render(
        &mut self,
        objects: &[RenderObject<'_>],
        k: &Intrinsics,
        light: &Light,
    ) -> RenderOutput {
        let mut out = RenderOutput::new(k.width, k.height);
        self.render_into(objects, k, light, &mut out);
        out
    }

    /// Renders `objects` into `out`, resizing it to the intrinsics' image size if needed
    /// and overwriting every pixel.
    pub fn render_into(
        &mut self,
        objects: &[RenderObject<'_>],
        k: &Intrinsics,
        light: &Light,
        out: &mut RenderOutput,
    ) {
        self.rasterise(objects, k);
        out.ensure_size(k.width, k.height);
        self.resolve(objects, k, light, out);
    }

    /// Renders only the depth (mm, 0 where empty) of `objects` into `depth`.
    pub fn render_depth_into(
        &mut self,
        objects: &[RenderObject<'_>],
        k: &Intrinsics,
        depth: &mut DepthImage,
    ) {
        self.rasterise(objects, k);
        let n = k.width as usize * k.height as usize;
        depth.width = k.width;
        depth.height = k.height;
        depth.data.resize(n, 0.0);
        let w = k.width as usize;
        for (i, d) in depth.data.iter_mut().enumerate() {
            let id = self.ids[i];
            *d = if id == u32::MAX {
                0.0
            } else {
                let t = &self.tris[id as usize];
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                (1.0 / (t.plane[0] * x + t.plane[1] * y + t.plane[2])) as f32
            };
        }
    }

    /// The raster pass: fills `inv_z` and `ids` for all objects.
    fn rasterise(&mut self, objects: &[RenderObject<'_>], k: &Intrinsics) {
        let (w, h) = (k.width, k.height);
        let n = w as usize * h as usize;
        self.inv_z.clear();
        self.inv_z.resize(n, 0.0);
        self.ids.clear();
        self.ids.resize(n, u32::MAX);
        self.tris.clear();
        for (oi, obj) in objects.iter().enumerate() {
            self.raster_object(oi as u32, obj, k);
        }
    }

    fn raster_object(&mut self, object: u32, obj: &RenderObject<'_>, k: &Intrinsics) {
        let mesh = obj.mesh;
        let near = self.options.near_mm;
        let shading = self.options.shading;
        let vnormals = mesh
            .normals
            .as_ref()
            .filter(|v| v.len() == mesh.vertices.len());
        self.cam.clear();
        self.cam.extend(
            mesh.vertices
                .iter()
                .map(|v| obj.pose.transform(v.as_dvec3())),
        );
        self.screen.clear();
        self.screen.extend(self.cam.iter().map(|p| {
            if p.z >= near {
                k.project(*p)
            } else {
                DVec2::splat(f64::NAN)
            }
        }));
        let (w, h) = (k.width, k.height);
        self.centres.clear();
        self.centres.extend(
            self.screen
                .iter()
                .map(|s| VertexCentres::new(*s, w, h).unwrap_or(VertexCentres::UNKNOWN)),
        );
        let r32 = obj.pose.r.as_mat3();
        let nv = mesh.vertices.len();
        let ux = 1.0 / k.fx;
        let uy = 1.0 / k.fy;
        for f in &mesh.faces {
            let idx = [f[0] as usize, f[1] as usize, f[2] as usize];
            if idx.iter().any(|&i| i >= nv) {
                continue;
            }
            // Most faces of a fine mesh cover no pixel centre (and then draw nothing):
            // reject them from their vertices' centre ranges before anything else.
            if VertexCentres::covers_none([
                self.centres[idx[0]],
                self.centres[idx[1]],
                self.centres[idx[2]],
            ]) {
                continue;
            }
            let p = [self.cam[idx[0]], self.cam[idx[1]], self.cam[idx[2]]];
            let in_front = [p[0].z >= near, p[1].z >= near, p[2].z >= near];
            if !(in_front[0] || in_front[1] || in_front[2]) {
                continue;
            }
            let all_in_front = in_front[0] && in_front[1] && in_front[2];
            // Camera-frame vertex normals, only for the faces that get this far.
            let vn = vnormals.map(|vn| idx.map(|i| (r32 * vn[i]).normalize_or_zero()));
            // Geometric normal (winding order) and the plane through the triangle.
            let ng = (p[1] - p[0]).cross(p[2] - p[0]);
            let d = ng.dot(p[0]);
            // d < 0: the camera is on the side ng points to (front side by winding).
            if d == 0.0 || !d.is_finite() {
                continue; // edge-on
            }
            let cull = match self.options.culling {
                Culling::None => false,
                Culling::Back => d > 0.0,
                Culling::Auto => match vn {
                    Some(n) => {
                        let out = (n[0] + n[1] + n[2]).as_dvec3().dot(ng);
                        // Outward side known from the normals; cull when the camera
                        // is behind it.
                        out != 0.0 && (out > 0.0) == (d > 0.0)
                    }
                    None => false,
                },
            };
            if cull {
                continue;
            }
            // 1/z plane: ng . (z r) = d with r = ((x - cx)/fx, (y - cy)/fy, 1).
            let inv_d = 1.0 / d;
            let a = ng.x * ux * inv_d;
            let b = ng.y * uy * inv_d;
            let c = (ng.z - ng.x * k.cx * ux - ng.y * k.cy * uy) * inv_d;
            let plane = [a, b, c];
            let id = self.tris.len() as u32;
            let mut won = false;
            let inv_z = &mut self.inv_z;
            let ids = &mut self.ids;
            let wu = w as usize;
            let mut draw = |s: [DVec2; 3]| {
                raster_spans(&ScreenTri { s }, w, h, |y, x0, x1| {
                    let row = y * wu;
                    let base = b * y as f64 + c;
                    let zs = &mut inv_z[row + x0..=row + x1];
                    let is = &mut ids[row + x0..=row + x1];
                    let mut xf = x0 as f64;
                    for (z, i) in zs.iter_mut().zip(is.iter_mut()) {
                        let iz = (a * xf + base) as f32;
                        if iz > *z {
                            *z = iz;
                            *i = id;
                            won = true;
                        }
                        xf += 1.0;
                    }
                });
            };
            if all_in_front {
                draw(idx.map(|i| self.screen[i]));
            } else {
                let mut poly = [DVec3::ZERO; 4];
                let cnt = clip_near(p, [f[0], f[1], f[2]], near, &mut poly);
                if cnt >= 3 {
                    // Reuse the exact projected vertex where a vertex was kept unclipped,
                    // so edges shared with unclipped neighbours stay bitwise identical.
                    let proj = |q: DVec3| {
                        for (j, pj) in p.iter().enumerate() {
                            if *pj == q && in_front[j] {
                                return self.screen[idx[j]];
                            }
                        }
                        k.project(q)
                    };
                    let s = poly.map(proj);
                    draw([s[0], s[1], s[2]]);
                    if cnt == 4 {
                        draw([s[0], s[2], s[3]]);
                    }
                }
            }
            if won {
                let e1 = p[1] - p[0];
                let e2 = p[2] - p[0];
                let n2 = ng.length_squared();
                // Face normal towards the camera (the camera is at the origin).
                let mut nf = ng / n2.sqrt();
                if d > 0.0 {
                    nf = -nf;
                }
                let nf32 = nf.as_vec3();
                let n = match vn {
                    Some(vn) if shading => vn.map(|v| if v.dot(nf32) < 0.0 { -v } else { v }),
                    _ => [nf32; 3],
                };
                self.tris.push(TriData {
                    plane,
                    p0: p[0],
                    g1: e2.cross(ng) / n2,
                    g2: ng.cross(e1) / n2,
                    n,
                    object,
                });
            }
        }
    }

    /// The resolve pass: one evaluation per pixel from the winning triangle.
    fn resolve(
        &self,
        objects: &[RenderObject<'_>],
        k: &Intrinsics,
        light: &Light,
        out: &mut RenderOutput,
    ) {
        let w = k.width as usize;
        let shading = self.options.shading;
        let (ux, uy) = (1.0 / k.fx, 1.0 / k.fy);
        for (i, &id) in self.ids.iter().enumerate() {
            if id == u32::MAX {
                out.depth.data[i] = 0.0;
                out.labels.data[i] = 0;
                out.normals.data[i] = Vec3::ZERO;
                out.grey.data[i] = 0;
                continue;
            }
            let t = &self.tris[id as usize];
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let z = 1.0 / (t.plane[0] * x + t.plane[1] * y + t.plane[2]);
            out.depth.data[i] = z as f32;
            out.labels.data[i] = (t.object + 1) as u16;
            if !shading {
                out.normals.data[i] = Vec3::ZERO;
                out.grey.data[i] = 0;
                continue;
            }
            let ray = DVec3::new((x - k.cx) * ux, (y - k.cy) * uy, 1.0);
            let q = ray * z - t.p0;
            let b1 = q.dot(t.g1) as f32;
            let b2 = q.dot(t.g2) as f32;
            let n = (t.n[0] + b1 * (t.n[1] - t.n[0]) + b2 * (t.n[2] - t.n[0])).normalize_or_zero();
            let view = -ray.normalize().as_vec3();
            out.normals.data[i] = n;
            let albedo = objects[t.object as usize].albedo;
            out.grey.data[i] = (light.shade(n, view, albedo) * 255.0).round() as u8;
        }
    }
}

/// Whether `mesh` is closed with consistent, outward (counter-clockwise from outside)
/// winding, so that [`Culling::Back`] is safe for it: after welding vertices with equal
/// positions, every undirected edge is used exactly once in each direction, and the signed
/// volume is positive. Check once per mesh; triangle soups (e.g. from STL) are welded.
pub fn can_cull_back_faces(mesh: &Mesh) -> bool {
    use std::collections::HashMap;
    let mut weld: HashMap<[u32; 3], u32> = HashMap::with_capacity(mesh.vertices.len());
    let ids: Vec<u32> = mesh
        .vertices
        .iter()
        .map(|v| {
            let key = v.to_array().map(|c| (c + 0.0).to_bits()); // +0.0 folds -0.0
            let next = weld.len() as u32;
            *weld.entry(key).or_insert(next)
        })
        .collect();
    let nv = mesh.vertices.len();
    // Per undirected edge: uses in the (low, high) direction and in the other one.
    let mut edges: HashMap<(u32, u32), (u32, u32)> = HashMap::with_capacity(mesh.faces.len() * 3);
    let mut volume = 0.0f64;
    for f in &mesh.faces {
        if f.iter().any(|&i| i as usize >= nv) {
            return false;
        }
        let w = f.map(|i| ids[i as usize]);
        if w[0] == w[1] || w[1] == w[2] || w[0] == w[2] {
            continue; // degenerate after welding
        }
        for e in 0..3 {
            let (a, b) = (w[e], w[(e + 1) % 3]);
            let c = edges.entry((a.min(b), a.max(b))).or_insert((0, 0));
            if a < b {
                c.0 += 1;
            } else {
                c.1 += 1;
            }
        }
        let [p, q, r] = f.map(|i| mesh.vertices[i as usize].as_dvec3());
        volume += p.dot(q.cross(r));
    }
    volume > 0.0 && edges.values().all(|&c| c == (1, 1))
}

/// Renders `objects` with mutual occlusion.
pub fn render(objects: &[RenderObject<'_>], k: &Intrinsics, light: &Light) -> RenderOutput {
    Renderer::new().render(objects, k, light)
}

/// Renders the depth image of one mesh (mm, 0 where empty).
pub fn render_depth(mesh: &Mesh, pose: &Pose, k: &Intrinsics) -> DepthImage {
    let obj = RenderObject {
        mesh,
        pose: *pose,
        albedo: 1.0,
    };
    let mut depth = DepthImage::new(0, 0);
    Renderer::with_options(RenderOptions {
        shading: false,
        ..RenderOptions::default()
    })
    .render_depth_into(&[obj], k, &mut depth);
    depth
}

/// One image to render in a batch.
#[derive(Clone, Copy, Debug)]
pub struct RenderJob<'a> {
    /// The objects of this image (object `i` gets label `i + 1`).
    pub objects: &'a [RenderObject<'a>],
    /// The camera (and image size).
    pub k: Intrinsics,
    /// The light.
    pub light: Light,
}

/// Renders many jobs in parallel on rayon's pool (one [`Renderer`] per worker).
pub fn render_batch(jobs: &[RenderJob<'_>], options: &RenderOptions) -> Vec<RenderOutput> {
    jobs.par_iter()
        .map_init(
            || Renderer::with_options(*options),
            |r, job| r.render(job.objects, &job.k, &job.light),
        )
        .collect()
}

/// Renders `jobs[i]` into `outputs[i]` in parallel, reusing the output buffers.
///
/// Extra outputs beyond `jobs.len()` are left untouched; missing ones are not rendered
/// (pass equally long slices).
pub fn render_batch_into(
    jobs: &[RenderJob<'_>],
    options: &RenderOptions,
    outputs: &mut [RenderOutput],
) {
    jobs.par_iter().zip(outputs.par_iter_mut()).for_each_init(
        || Renderer::with_options(*options),
        |r, (job, out)| r.render_into(job.objects, &job.k, &job.light, out),
    );
}

#[cfg(test)]
mod tests {
    use super::raster::centre_range;
    use super::*;

    #[test]
    fn a_face_rejected_from_its_vertices_covers_no_centre() {
        // Deterministic pseudo-random triangles around and beyond a 16 x 12 image, many
        // of them sub-pixel: the per-vertex test may only reject what the exact box test
        // rejects, and it must reject most sub-pixel ones.
        let (w, h) = (16u32, 12u32);
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut rejected, mut small_none) = (0, 0);
        for i in 0..20_000 {
            let size = if i % 2 == 0 { 0.8 } else { 6.0 };
            let (cx, cy) = (next() * 24.0 - 4.0, next() * 20.0 - 4.0);
            let s = [0, 1, 2].map(|_| DVec2::new(cx + next() * size, cy + next() * size));
            let v = s.map(|p| VertexCentres::new(p, w, h).expect("finite"));
            let exact_none = centre_range(&s, w, h).is_none();
            let fast_none = VertexCentres::covers_none(v);
            assert!(
                !fast_none || exact_none,
                "rejected a face covering a centre: {s:?}"
            );
            rejected += usize::from(fast_none);
            small_none += usize::from(exact_none && i % 2 == 0);
        }
        assert!(
            rejected * 10 >= small_none * 9,
            "{rejected} of {small_none}"
        );
        // A vertex that cannot be projected sends the face to the full path.
        let far = VertexCentres::new(DVec2::new(3.2, 3.2), w, h).expect("finite");
        assert!(VertexCentres::new(DVec2::splat(f64::NAN), w, h).is_none());
        assert!(!VertexCentres::covers_none([
            far,
            far,
            VertexCentres::UNKNOWN
        ]));
        assert!(VertexCentres::covers_none([far, far, far]));
    }
}
