//! Which of a part's surface samples a camera can see from outside the part.
//!
//! A model sample that no camera can see (a face inside the part, the hidden half of
//! two bodies that overlap, the inward copy of a triangle soup's two-sided sample) never
//! has a scene point to pair with: it only adds pairs to the table, and each scene pair
//! that falls on their keys votes for cells where the part cannot be. A sample is kept
//! when, from at least one of the views around the part, it faces the camera and lies on
//! the nearest surface the camera sees there (docs/ppf.md "Session 23"). An inward copy
//! within a fraction of a millimetre of an edge lies on the neighbouring face for the
//! depth test too, and stays.

use std::collections::HashMap;

use glam::DVec3;
use rayon::prelude::*;

use super::Oriented;
use crate::geometry::{look_at, Intrinsics, Pose};
use crate::mesh::Mesh;
use crate::render::render_depth;
use crate::viewpoints::icosphere;

/// How the views are laid out and what counts as seen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VisibleParams {
    /// Icosphere subdivisions of the view directions (2: 162 views, about 17 degrees
    /// apart).
    pub subdivisions: u32,
    /// The cameras' distance from the part's centre, in bounding radii.
    pub distance_radii: f64,
    /// Pixels per sampling step at the part.
    pub pixels_per_step: f64,
    /// A sample is on the seen surface when its depth is at most the rendered one plus
    /// this many pixels at the part.
    pub depth_tol_px: f64,
    /// A sample faces the camera when the cosine between its normal and the direction to
    /// the camera is at least this.
    pub min_facing: f64,
    /// A sample is turned round when more than this many times as many views see it from
    /// behind its normal as from its front. A sample near an edge is seen from inside too,
    /// in a few grazing views, on the neighbouring face's depth; a sheet of no thickness
    /// is seen from both sides about equally.
    pub turn_ratio: u32,
}

impl Default for VisibleParams {
    fn default() -> Self {
        Self {
            subdivisions: 2,
            distance_radii: 5.0,
            pixels_per_step: 8.0,
            depth_tol_px: 0.5,
            min_facing: 0.2,
            turn_ratio: 2,
        }
    }
}

/// The samples of `points` (of `mesh`, taken every `step` mm) that a camera outside the
/// part sees, each with its normal turned to the side it is mostly seen from
/// ([`VisibleParams::turn_ratio`]): a face wound the wrong way round (a careless CAD
/// export) gets its outward normal, and a triangle soup's inward copy, once turned, is the
/// outward one again and is left out. A sample seen from both sides about equally (a
/// sheet of no thickness) keeps its normal. Input order; every sample when no view sees
/// any (an empty or degenerate mesh).
pub fn seen_from_outside(
    mesh: &Mesh,
    points: &[Oriented],
    step: f64,
    params: &VisibleParams,
) -> Vec<Oriented> {
    let sides = visible_sides(mesh, points, step, params);
    let mut at: HashMap<[u64; 3], Vec<DVec3>> = HashMap::new();
    let mut kept = Vec::with_capacity(points.len());
    let ratio = params.turn_ratio.max(1);
    for (q, [front, back]) in points.iter().zip(sides) {
        let n = if front == 0 && back == 0 {
            continue;
        } else if back > ratio * front {
            -q.n
        } else {
            q.n
        };
        let normals = at.entry(q.p.to_array().map(f64::to_bits)).or_default();
        if normals.iter().any(|m| m.dot(n) > 0.999) {
            continue;
        }
        normals.push(n);
        kept.push(Oriented { p: q.p, n });
    }
    if kept.len() < 2 {
        return points.to_vec();
    }
    kept
}

/// For each of `points` (samples of `mesh`, taken every `step` mm), how many of the views
/// around the part see the side its normal points to and how many the other side (see
/// the module header). All 0 for an empty mesh.
pub fn visible_sides(
    mesh: &Mesh,
    points: &[Oriented],
    step: f64,
    params: &VisibleParams,
) -> Vec<[u32; 2]> {
    let Some((lo, hi)) = mesh.bounds().filter(|_| !points.is_empty() && step > 0.0) else {
        return vec![[0; 2]; points.len()];
    };
    let centre = (lo.as_dvec3() + hi.as_dvec3()) * 0.5;
    let radius = mesh
        .vertices
        .iter()
        .map(|v| v.as_dvec3().distance(centre))
        .fold(0.0f64, f64::max)
        .max(step);
    let distance = params.distance_radii.max(1.5) * radius;
    // The part's bounding sphere fills the image: its angular radius sets the focal
    // length so that a pixel at the part is `step / pixels_per_step`.
    let pixel = step / params.pixels_per_step.max(0.5);
    let f = distance / pixel;
    let half = (radius / distance).asin().tan() * f;
    let size = ((2.0 * half).ceil() as u32 + 2).clamp(8, 2048);
    let k = Intrinsics::new(
        f,
        f,
        f64::from(size) * 0.5,
        f64::from(size) * 0.5,
        size,
        size,
    );
    let tol = params.depth_tol_px * pixel;
    let views = icosphere(params.subdivisions).vertices;
    views
        .par_iter()
        .map(|dir| {
            let eye = centre + *dir * distance;
            let up = if dir.z.abs() > 0.9 {
                DVec3::Y
            } else {
                DVec3::Z
            };
            let r = look_at(eye, centre, up);
            let pose = Pose::new(r, -(r * eye));
            let depth = render_depth(mesh, &pose, &k);
            points
                .iter()
                .map(|q| {
                    let facing = q.n.dot((eye - q.p).normalize_or_zero());
                    if facing.abs() < params.min_facing {
                        return [0; 2];
                    }
                    let c = pose.transform(q.p);
                    let uv = k.project(c);
                    let (x, y) = (uv.x.floor(), uv.y.floor());
                    if c.z <= 0.0
                        || x < 0.0
                        || y < 0.0
                        || x >= f64::from(size)
                        || y >= f64::from(size)
                    {
                        return [0; 2];
                    }
                    let seen = f64::from(*depth.get(x as u32, y as u32));
                    let on = seen > 0.0 && c.z <= seen + tol;
                    [u32::from(on && facing > 0.0), u32::from(on && facing < 0.0)]
                })
                .collect::<Vec<[u32; 2]>>()
        })
        .reduce(
            || vec![[0; 2]; points.len()],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(x, y)| {
                    x[0] += y[0];
                    x[1] += y[1];
                });
                a
            },
        )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives::cuboid;
    use crate::ppf::sample_mesh;
    use glam::Vec3;

    /// How many faces of the box of half sizes `half` (centred at the origin) `p` lies
    /// within `tol` of.
    fn on_faces(p: DVec3, half: DVec3, tol: f64) -> usize {
        (0..3).filter(|&i| p[i].abs() > half[i] - tol).count()
    }

    fn merged(a: &Mesh, b: &Mesh) -> Mesh {
        let mut m = a.clone();
        let base = m.vertices.len() as u32;
        m.vertices.extend_from_slice(&b.vertices);
        m.faces.extend(
            b.faces
                .iter()
                .map(|f| [f[0] + base, f[1] + base, f[2] + base]),
        );
        m
    }

    #[test]
    fn a_closed_box_is_seen_all_round() {
        let m = cuboid(Vec3::new(60.0, 40.0, 20.0));
        let step = 5.0;
        let pts = sample_mesh(&m, step);
        let seen = visible_sides(&m, &pts, step, &VisibleParams::default());
        // Seen from inside too: only samples on an edge.
        let off_edge = pts
            .iter()
            .zip(&seen)
            .filter(|(q, s)| s[1] > 0 && on_faces(q.p, DVec3::new(30.0, 20.0, 10.0), 1.0) < 2)
            .count();
        assert_eq!(off_edge, 0);
        let share = seen.iter().filter(|s| s[0] > s[1]).count() as f64 / pts.len() as f64;
        assert!(share > 0.97, "{share}");
    }

    #[test]
    fn a_box_inside_a_box_is_hidden() {
        let outer = cuboid(Vec3::new(80.0, 80.0, 80.0));
        let inner = cuboid(Vec3::new(30.0, 30.0, 30.0));
        let m = merged(&outer, &inner);
        let step = 5.0;
        let pts = sample_mesh(&m, step);
        let seen: Vec<bool> = visible_sides(&m, &pts, step, &VisibleParams::default())
            .iter()
            .map(|s| s[0] + s[1] > 0)
            .collect();
        let (mut inner_seen, mut inner_n, mut outer_seen, mut outer_n) = (0, 0, 0, 0);
        for (q, s) in pts.iter().zip(&seen) {
            if q.p.abs().max_element() < 20.0 {
                inner_n += 1;
                inner_seen += usize::from(*s);
            } else {
                outer_n += 1;
                outer_seen += usize::from(*s);
            }
        }
        assert!(inner_n > 50 && inner_seen == 0, "{inner_seen} of {inner_n}");
        assert!(
            outer_seen as f64 > 0.97 * outer_n as f64,
            "{outer_seen} of {outer_n}"
        );
    }

    #[test]
    fn a_two_sided_surface_keeps_one_outward_copy() {
        let m = cuboid(Vec3::new(50.0, 50.0, 50.0));
        let step = 5.0;
        let out = sample_mesh(&m, step);
        let both: Vec<Oriented> = out
            .iter()
            .flat_map(|q| [*q, Oriented { p: q.p, n: -q.n }])
            .collect();
        let kept = seen_from_outside(&m, &both, step, &VisibleParams::default());
        let inward = kept.iter().filter(|q| q.n.dot(q.p) < 0.0).count();
        // Only samples on an edge (within a fifth of a step of a neighbouring face) may
        // be seen from inside as well.
        let off_edge = kept
            .iter()
            .filter(|q| q.n.dot(q.p) < 0.0)
            .filter(|q| on_faces(q.p, DVec3::splat(25.0), 1.0) < 2)
            .count();
        assert_eq!(off_edge, 0, "{inward} inward kept");
        assert!(inward < out.len() / 20, "{inward}");
        assert!(kept.len() >= out.len() && kept.len() < out.len() + out.len() / 20);
    }

    #[test]
    fn faces_wound_the_wrong_way_get_their_outward_normal() {
        let mut m = cuboid(Vec3::new(60.0, 40.0, 20.0));
        // The top face (+z, two triangles) wound backwards, as careless exports do.
        for f in m.faces.iter_mut() {
            let z = |i: u32| m.vertices[i as usize].z;
            if z(f[0]) > 0.0 && z(f[1]) > 0.0 && z(f[2]) > 0.0 {
                f.swap(1, 2);
            }
        }
        let step = 5.0;
        let pts = sample_mesh(&m, step);
        let flipped = pts.iter().filter(|q| q.p.z > 9.99 && q.n.z < -0.99).count();
        assert!(flipped > 20, "{flipped}");
        let kept = seen_from_outside(&m, &pts, step, &VisibleParams::default());
        assert!(kept.len() as f64 > 0.97 * pts.len() as f64);
        let outward = |q: &Oriented| {
            let a = q.p / DVec3::new(30.0, 20.0, 10.0);
            let axis = a.abs().max_element();
            q.n.dot(a) > 0.9 * axis
        };
        let wrong = kept.iter().filter(|q| !outward(q)).count();
        assert!(wrong <= kept.len() / 50, "{wrong} of {}", kept.len());
    }
}
