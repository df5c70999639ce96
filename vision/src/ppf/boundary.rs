//! Surface-to-boundary point pairs (Choi, Taguchi, Tuzel, Liu and Ramalingam, "Voting-based
//! pose estimation for robotic assembly using a 3D sensor", ICRA 2012): a flat part's
//! visible face gives coplanar surface pairs, which say nothing about where on the face a
//! point lies; its outline does. A boundary point carries the direction of the outline
//! through it (no sign) instead of a normal, and a surface reference pairs with it as with
//! a surface partner: the feature is `(|d|, ∠(n_r, d), ∠(e_b, d), ∠(n_r, e_b))`, the last
//! two folded into `[0, π/2]`.
//!
//! - Model: points along the mesh's creases (edges whose faces' normals differ by more than
//!   [`BoundaryParams::crease_deg`]), and along its open edges, every half step, thinned to
//!   one per voxel and direction.
//! - Scene: the foreground's occluding outline in the organised depth (a pixel whose
//!   4-neighbour two pixels out has no depth or lies more than [`BoundaryParams::jump_mm`]
//!   farther), each point's direction the principal axis of the outline points near it.
//!
//! Pure: no I/O.

use std::collections::HashMap;

use glam::{DMat3, DVec3};

use super::{angle_about_x, csr, feature, turn16, Entry, Quant};
use crate::geometry::Intrinsics;
use crate::image::{BBox, DepthImage};
use crate::mesh::Mesh;
use crate::ppf::{covariance, largest_axis, voxel_thin, Oriented};

/// Settings of the boundary points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundaryParams {
    /// A mesh edge is a crease when its two faces' normals differ by more than this.
    pub crease_deg: f64,
    /// A scene pixel is on the outline when its neighbour lies this much farther (mm).
    pub jump_mm: f32,
    /// Pixels out to the neighbour compared.
    pub reach_px: i32,
}

impl Default for BoundaryParams {
    fn default() -> Self {
        Self {
            crease_deg: 60.0,
            jump_mm: 5.0,
            reach_px: 2,
        }
    }
}

/// A direction's canonical sign (its largest component positive), so that an outline's
/// two directions are one.
fn canonical(e: DVec3) -> DVec3 {
    let a = e.abs();
    let c = if a.x >= a.y && a.x >= a.z {
        e.x
    } else if a.y >= a.z {
        e.y
    } else {
        e.z
    };
    if c < 0.0 {
        -e
    } else {
        e
    }
}

/// Points along `mesh`'s creases and open edges every `step / 2` mm, thinned to `step`
/// (the direction stands in [`Oriented::n`]).
pub fn sample_creases(mesh: &Mesh, step: f64, crease_deg: f64) -> Vec<Oriented> {
    let v = |i: u32| mesh.vertices[i as usize].as_dvec3();
    let mut normals: HashMap<(u32, u32), Vec<DVec3>> = HashMap::new();
    for f in &mesh.faces {
        let n = (v(f[1]) - v(f[0])).cross(v(f[2]) - v(f[0]));
        if n.length_squared() < 1e-18 {
            continue;
        }
        let n = n.normalize();
        for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])] {
            normals.entry((a.min(b), a.max(b))).or_default().push(n);
        }
    }
    let cos_crease = crease_deg.to_radians().cos();
    let mut edges: Vec<(&(u32, u32), &Vec<DVec3>)> = normals.iter().collect();
    edges.sort_by_key(|(k, _)| **k);
    let mut dense = Vec::new();
    for (&(a, b), ns) in edges {
        // Open (one face), or two faces that meet at a crease; an edge of more faces
        // is taken when any two of them do.
        let crease = ns.len() == 1
            || ns
                .iter()
                .enumerate()
                .any(|(i, x)| ns[i + 1..].iter().any(|y| x.dot(*y).abs() < cos_crease));
        if !crease {
            continue;
        }
        let (p, q) = (v(a), v(b));
        let len = p.distance(q);
        if len < 1e-9 {
            continue;
        }
        let e = canonical((q - p) / len);
        let n = (len / (0.5 * step)).ceil().max(1.0) as usize;
        for i in 0..=n {
            dense.push(Oriented {
                p: p + (q - p) * (i as f64 / n as f64),
                n: e,
            });
        }
    }
    voxel_thin(&dense, step)
}

/// The occluding outline of the foreground `fg` (row-major, non-zero = foreground) inside
/// `roi`, thinned to `step` mm (the direction stands in [`Oriented::n`]).
pub fn scene_boundary(
    depth: &DepthImage,
    k: &Intrinsics,
    fg: &[u8],
    roi: Option<BBox>,
    step: f64,
    p: &BoundaryParams,
) -> Vec<Oriented> {
    let (w, h) = (depth.width as i32, depth.height as i32);
    let (x0, y0, x1, y1) = match roi {
        Some(b) => (
            b.x.max(0),
            b.y.max(0),
            (b.x + b.w).min(w),
            (b.y + b.h).min(h),
        ),
        None => (0, 0, w, h),
    };
    let at = |x: i32, y: i32| (y * w + x) as usize;
    let r = p.reach_px.max(1);
    let mut pixels: Vec<(i32, i32, DVec3)> = Vec::new();
    let mut index: HashMap<(i32, i32), usize> = HashMap::new();
    for y in y0..y1 {
        for x in x0..x1 {
            let i = at(x, y);
            let d = depth.data[i];
            if fg[i] == 0 || d <= 0.0 {
                continue;
            }
            let outline = [(r, 0), (-r, 0), (0, r), (0, -r)].iter().any(|&(dx, dy)| {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w || ny >= h {
                    return false;
                }
                let n = depth.data[at(nx, ny)];
                n <= 0.0 || n > d + p.jump_mm
            });
            if outline {
                index.insert((x, y), pixels.len());
                pixels.push((x, y, k.unproject(x as f64, y as f64, d as f64)));
            }
        }
    }
    // Each outline point's direction: the principal axis of the outline points within
    // a step of it, in a window of the image.
    let win = 4;
    let mut out = Vec::new();
    for &(x, y, c) in &pixels {
        let mut near = Vec::new();
        for dy in -win..=win {
            for dx in -win..=win {
                if let Some(&j) = index.get(&(x + dx, y + dy)) {
                    let q = pixels[j].2;
                    if q.distance(c) <= step {
                        near.push(q);
                    }
                }
            }
        }
        if near.len() < 4 {
            continue;
        }
        let Some(e) = largest_axis(&covariance(&near)) else {
            continue;
        };
        out.push(Oriented {
            p: c,
            n: canonical(e),
        });
    }
    voxel_thin(&out, step)
}

/// `(|d|, ∠(n_r, d), ∠(e_b, d), ∠(n_r, e_b))` of a surface reference `a` and a boundary
/// point `b` (direction in `b.n`), the last two folded into `[0, π/2]`.
pub(super) fn s2b_feature(a: &Oriented, b: &Oriented) -> Option<(f64, f64, f64, f64)> {
    let fold = |t: f64| t.min(std::f64::consts::PI - t);
    feature(a, b).map(|f| (f.0, f.1, fold(f.2), fold(f.3)))
}

/// The surface-to-boundary table of the model points `points` (frames `frames`) and
/// boundary points `edges`: CSR offsets over `q`'s keys and entries.
pub(super) fn s2b_table(
    points: &[Oriented],
    frames: &[DMat3],
    edges: &[Oriented],
    q: &Quant,
    diameter: f64,
) -> (Vec<u32>, Vec<Entry>) {
    let mut pairs: Vec<(u32, Entry)> = Vec::new();
    for (i, a) in points.iter().enumerate() {
        for b in edges {
            let Some(f) = s2b_feature(a, b) else { continue };
            if f.0 > diameter {
                continue;
            }
            let alpha = turn16(angle_about_x(&frames[i], b.p - a.p));
            let e = Entry {
                point: i as u16,
                alpha,
            };
            pairs.push((q.key(q.bins(&f)) as u32, e));
        }
    }
    csr(q.n_keys(), pairs)
}
