//! Triangle setup, near-plane clipping and exact span rasterisation.
//!
//! Coverage is decided per pixel centre with edge functions in `f64`, evaluated in a
//! canonical form: each edge is always computed from its lexicographically smaller
//! endpoint (by `(y, x)`) to the larger one, so the two triangles sharing an edge evaluate
//! bitwise the same value with opposite signs and every centre is claimed by exactly one
//! of them. A centre lying exactly on an edge belongs to the triangle to its right, or
//! below a horizontal edge (the top-left rule). Each row is reduced to one span
//! `[x0, x1]` by solving the three edge inequalities and then verifying the span ends
//! with the exact predicate (which is monotone in `x`), so the inner loop does no edge
//! tests at all: it evaluates the affine `1/z` plane and depth-tests.

use glam::{DVec2, DVec3};

/// One canonical edge of a projected triangle.
#[derive(Clone, Copy, Debug)]
struct Edge {
    /// Canonical start point (smaller by `(y, x)`).
    a: DVec2,
    /// `b - a` for the canonical end `b`: `dy > 0`, or `dy == 0` and `dx > 0`.
    d: DVec2,
    /// `+1.0` or `-1.0`: the side of the edge the triangle lies on.
    side: f64,
    /// Whether centres exactly on the edge belong to this triangle.
    owns_ties: bool,
    /// `dx / dy` (only an estimate of the crossing is needed; the span ends are then
    /// verified exactly).
    slope: f64,
}

impl Edge {
    fn new(p: DVec2, q: DVec2, third: DVec2) -> Option<Edge> {
        let (a, b) = if (p.y, p.x) <= (q.y, q.x) {
            (p, q)
        } else {
            (q, p)
        };
        let mut e = Edge {
            a,
            d: b - a,
            side: 0.0,
            owns_ties: false,
            slope: 0.0,
        };
        e.slope = e.d.x / e.d.y;
        let s = e.eval(third.x, third.y);
        if s == 0.0 || !s.is_finite() {
            return None;
        }
        e.side = s.signum();
        // E decreases to the right of a non-horizontal canonical edge and increases
        // below a horizontal one: ties go to the right / lower triangle.
        let tie_side = if e.d.y == 0.0 { 1.0 } else { -1.0 };
        e.owns_ties = e.side == tie_side;
        Some(e)
    }

    /// The canonical edge function at `(x, y)`: positive left of `a -> b` (y down).
    #[inline(always)]
    fn eval(&self, x: f64, y: f64) -> f64 {
        self.d.x * (y - self.a.y) - self.d.y * (x - self.a.x)
    }

    /// Exact inside test of this edge's half-plane with the fill rule.
    #[inline(always)]
    fn inside(&self, x: f64, y: f64) -> bool {
        let e = self.eval(x, y) * self.side;
        e > 0.0 || (e == 0.0 && self.owns_ties)
    }
}

/// A triangle ready to rasterise: its screen vertices and its `1/z` plane.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ScreenTri {
    /// Screen positions (pixels, centres at integers).
    pub s: [DVec2; 3],
}

/// Calls `frag(x, y, row_index)` for every pixel centre inside `tri` within the
/// `width x height` image, row by row, each row left to right. Returns nothing; the
/// caller's closure does the depth test.
#[inline]
pub(crate) fn raster_spans(
    tri: &ScreenTri,
    width: u32,
    height: u32,
    mut span: impl FnMut(usize, usize, usize),
) {
    let [s0, s1, s2] = tri.s;
    // Cheap rejection first: most triangles of a fine mesh cover no pixel centre.
    let Some([x_lo, x_hi, y_lo, y_hi]) = centre_range(&tri.s, width, height) else {
        return;
    };
    let (Some(e0), Some(e1), Some(e2)) = (
        Edge::new(s1, s2, s0),
        Edge::new(s2, s0, s1),
        Edge::new(s0, s1, s2),
    ) else {
        return;
    };
    let edges = [e0, e1, e2];
    for y in y_lo..=y_hi {
        let yf = y as f64;
        let mut l = x_lo;
        let mut r = x_hi;
        for e in &edges {
            if e.d.y == 0.0 {
                if !e.inside(0.0, yf) {
                    l = r + 1;
                    break;
                }
                continue;
            }
            // Solve E(x) = 0 for x; the inside half-line is x > x* when E * side
            // increases with x, that is when -dy * side > 0.
            let xs = e.a.x + e.slope * (yf - e.a.y);
            if e.side * e.d.y < 0.0 {
                // Lower bound: smallest x >= l with inside(x).
                let mut x = clamp_i(ceil_i(xs), l, r + 1);
                while x > l && e.inside((x - 1) as f64, yf) {
                    x -= 1;
                }
                while x <= r && !e.inside(x as f64, yf) {
                    x += 1;
                }
                l = x;
            } else {
                // Upper bound: largest x <= r with inside(x).
                let mut x = clamp_i(floor_i(xs), l - 1, r);
                while x < r && e.inside((x + 1) as f64, yf) {
                    x += 1;
                }
                while x >= l && !e.inside(x as f64, yf) {
                    x -= 1;
                }
                r = x;
            }
            if l > r {
                break;
            }
        }
        if l <= r {
            span(y as usize, l as usize, r as usize);
        }
    }
}

/// The pixel centres `[x_lo, x_hi, y_lo, y_hi]` (inclusive, inside the image) that the
/// bounding box of `s` holds, or `None` when it holds none: a triangle that covers no
/// centre needs no further setup (the caller may test this before anything else).
#[inline(always)]
pub(crate) fn centre_range(s: &[DVec2; 3], width: u32, height: u32) -> Option<[i64; 4]> {
    let [s0, s1, s2] = *s;
    if [s0, s1, s2].iter().any(|p| p.x.is_nan() || p.y.is_nan()) {
        return None;
    }
    let lo = s0.min(s1).min(s2);
    let hi = s0.max(s1).max(s2);
    let x_lo = ceil_i(lo.x).max(0);
    let x_hi = floor_i(hi.x).min(i64::from(width) - 1);
    let y_lo = ceil_i(lo.y).max(0);
    let y_hi = floor_i(hi.y).min(i64::from(height) - 1);
    (x_lo <= x_hi && y_lo <= y_hi).then_some([x_lo, x_hi, y_lo, y_hi])
}

/// `floor(v)` as an integer without a libm call (the portable x86-64 baseline has no
/// rounding instruction): exact for every finite `v`, saturating beyond `i64`; NaN gives 0.
#[inline(always)]
pub(crate) fn floor_i(v: f64) -> i64 {
    let t = v as i64;
    t.saturating_sub(i64::from((t as f64) > v))
}

/// `ceil(v)` as an integer, like [`floor_i`].
#[inline(always)]
pub(crate) fn ceil_i(v: f64) -> i64 {
    let t = v as i64;
    t.saturating_add(i64::from((t as f64) < v))
}

#[inline(always)]
fn clamp_i(v: i64, lo: i64, hi: i64) -> i64 {
    // The clamp keeps the fix-up loops short.
    v.clamp(lo, hi)
}

/// Clips the camera-frame triangle `p` (with per-vertex attributes `a`) against the plane
/// `z = near`, keeping `z >= near`. Returns the number of output vertices (0, 3 or 4).
///
/// Intersection points are computed from each edge's endpoints in a fixed order (by the
/// caller-provided vertex keys), so two triangles sharing a clipped edge get bitwise the
/// same new vertex.
pub(crate) fn clip_near(p: [DVec3; 3], keys: [u32; 3], near: f64, out: &mut [DVec3; 4]) -> usize {
    let mut n = 0;
    for i in 0..3 {
        let j = (i + 1) % 3;
        let (pi, pj) = (p[i], p[j]);
        let in_i = pi.z >= near;
        let in_j = pj.z >= near;
        if in_i {
            out[n] = pi;
            n += 1;
        }
        if in_i != in_j {
            // Canonical order of the endpoints for a reproducible intersection.
            let (u, v) = if keys[i] <= keys[j] {
                (pi, pj)
            } else {
                (pj, pi)
            };
            let t = (near - u.z) / (v.z - u.z);
            let mut q = u + (v - u) * t;
            q.z = near;
            out[n] = q;
            n += 1;
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    fn coverage(tris: &[[DVec2; 3]], w: u32, h: u32) -> Vec<u32> {
        let mut c = vec![0u32; (w * h) as usize];
        for t in tris {
            raster_spans(&ScreenTri { s: *t }, w, h, |y, x0, x1| {
                for x in x0..=x1 {
                    c[y * w as usize + x] += 1;
                }
            });
        }
        c
    }

    fn inside_closed(t: &[DVec2; 3], p: DVec2) -> Option<bool> {
        let e = |a: DVec2, b: DVec2| (b - a).perp_dot(p - a);
        let v = [e(t[0], t[1]), e(t[1], t[2]), e(t[2], t[0])];
        let area = (t[1] - t[0]).perp_dot(t[2] - t[0]);
        if v.iter().any(|x| x.abs() < 1e-9) {
            return None;
        }
        Some(v.iter().all(|x| x * area > 0.0))
    }

    #[test]
    fn grid_of_triangles_covers_every_centre_once() {
        // A 12x9 grid of quads with vertices exactly on pixel centres, each split into two
        // triangles along alternating diagonals (many centres lie exactly on edges), with
        // mixed winding.
        let (w, h) = (64u32, 48u32);
        let mut tris = Vec::new();
        let xs: Vec<f64> = (0..=12).map(|i| 2.0 + i as f64 * 5.0).collect();
        let ys: Vec<f64> = (0..=9).map(|j| 1.0 + j as f64 * 5.0).collect();
        for j in 0..9 {
            for i in 0..12 {
                let a = DVec2::new(xs[i], ys[j]);
                let b = DVec2::new(xs[i + 1], ys[j]);
                let c = DVec2::new(xs[i + 1], ys[j + 1]);
                let d = DVec2::new(xs[i], ys[j + 1]);
                if (i + j) % 2 == 0 {
                    tris.push([a, b, c]);
                    tris.push([a, d, c]); // opposite winding
                } else {
                    tris.push([a, b, d]);
                    tris.push([b, c, d]);
                }
            }
        }
        let c = coverage(&tris, w, h);
        for y in 0..h {
            for x in 0..w {
                let inside = (2..=62).contains(&x) && (1..=46).contains(&y);
                let n = c[(y * w + x) as usize];
                // The outer boundary follows the top-left rule: the right column and the
                // bottom row lie on right/bottom edges and are not covered.
                let expect = inside && x < 62 && y < 46;
                assert_eq!(n, u32::from(expect), "pixel ({x}, {y}) covered {n} times");
            }
        }
    }

    #[test]
    fn fan_with_irrational_vertices_covers_once_and_matches_geometry() {
        // A fan around a centre that is itself a pixel centre, with spokes at generic
        // angles: centres on the spokes and the hub must be covered exactly once.
        let (w, h) = (80u32, 80u32);
        let hub = DVec2::new(40.0, 40.0);
        let n = 17;
        let rim: Vec<DVec2> = (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU + 0.1;
                hub + DVec2::new(a.cos(), a.sin()) * 33.3
            })
            .collect();
        let tris: Vec<[DVec2; 3]> = (0..n).map(|i| [hub, rim[i], rim[(i + 1) % n]]).collect();
        let c = coverage(&tris, w, h);
        assert_eq!(c[(40 * w + 40) as usize], 1, "hub covered once");
        for y in 0..h {
            for x in 0..w {
                let p = DVec2::new(x as f64, y as f64);
                let cnt = c[(y * w + x) as usize];
                assert!(cnt <= 1, "({x}, {y}) covered {cnt} times");
                // Compare against the rim polygon (away from its outer edges).
                let mut inside_any = false;
                let mut on_spoke = false;
                for t in &tris {
                    match inside_closed(t, p) {
                        Some(v) => inside_any |= v,
                        None => on_spoke = true,
                    }
                }
                let outer_dist = (0..n)
                    .map(|i| {
                        let (a, b) = (rim[i], rim[(i + 1) % n]);
                        ((b - a).perp_dot(p - a) / (b - a).length()).abs()
                    })
                    .fold(f64::INFINITY, f64::min);
                if outer_dist > 1e-6 {
                    // A centre on an interior spoke lies inside the rim polygon.
                    let truth = inside_any || (on_spoke && (p - hub).length() < 33.3);
                    assert_eq!(cnt == 1, truth, "({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn integer_floor_and_ceil_match_the_float_ones() {
        let vals = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            1.5,
            -1.5,
            2.0 - 1e-12,
            -2.0 + 1e-12,
            639.0,
            639.75,
            -1e-300,
            1e15 + 0.5,
            -1e15 - 0.5,
        ];
        for v in vals {
            assert_eq!(floor_i(v), v.floor() as i64, "floor {v}");
            assert_eq!(ceil_i(v), v.ceil() as i64, "ceil {v}");
        }
        // Saturating, like `as`; NaN is 0.
        assert_eq!(ceil_i(f64::INFINITY), i64::MAX);
        assert_eq!(floor_i(f64::NEG_INFINITY), i64::MIN);
        assert_eq!((floor_i(f64::NAN), ceil_i(f64::NAN)), (0, 0));
    }

    #[test]
    fn centre_range_is_the_box_of_centres_inside_the_image() {
        let t = |a: (f64, f64), b: (f64, f64), c: (f64, f64)| {
            [
                DVec2::new(a.0, a.1),
                DVec2::new(b.0, b.1),
                DVec2::new(c.0, c.1),
            ]
        };
        // A sub-pixel triangle between centres holds none.
        assert_eq!(
            centre_range(&t((3.1, 4.1), (3.9, 4.2), (3.5, 4.9)), 10, 10),
            None
        );
        // One holding (4, 5) exactly.
        assert_eq!(
            centre_range(&t((3.5, 4.5), (4.5, 4.5), (4.0, 5.5)), 10, 10),
            Some([4, 4, 5, 5])
        );
        // Clipped to the image; past its right edge holds none.
        assert_eq!(
            centre_range(&t((-3.0, -3.0), (20.0, 1.5), (2.0, 30.0)), 10, 8),
            Some([0, 9, 0, 7])
        );
        assert_eq!(
            centre_range(&t((10.2, 1.0), (12.0, 2.0), (11.0, 3.0)), 10, 8),
            None
        );
        assert_eq!(
            centre_range(&t((f64::NAN, 1.0), (2.0, 2.0), (1.0, 3.0)), 10, 8),
            None
        );
    }

    #[test]
    fn clipping_keeps_the_front_part() {
        let p = [
            DVec3::new(0.0, 0.0, 10.0),
            DVec3::new(10.0, 0.0, -10.0),
            DVec3::new(0.0, 10.0, 10.0),
        ];
        let mut out = [DVec3::ZERO; 4];
        let n = clip_near(p, [0, 1, 2], 1.0, &mut out);
        assert_eq!(n, 4);
        assert!(out[..n].iter().all(|q| q.z >= 1.0 - 1e-12));
        // The new vertex on edge 0-1 is at z = 1: x = 10 * 9/20.
        assert!((out[1] - DVec3::new(4.5, 0.0, 1.0)).length() < 1e-12);
        let behind = p.map(|q| DVec3::new(q.x, q.y, -5.0));
        assert_eq!(clip_near(behind, [0, 1, 2], 1.0, &mut out), 0);
    }
}
