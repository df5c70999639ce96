//! BOP `models_info` numbers for a mesh: exact diameter and axis-aligned box.
//!
//! The diameter is the largest distance between two vertices, computed exactly with a
//! pruned all-pairs search: a greedy farthest-point walk gives a lower bound `d`, every
//! vertex whose distance `r` from the box centre satisfies `r + r_max <= d` cannot be in
//! a longer pair and is dropped, and the rest are compared pairwise in order of falling
//! `r`, stopping each row once `r_i + r_j` cannot beat the best so far.

use super::Mesh;
use glam::DVec3;
use rayon::prelude::*;

/// The BOP `models_info.json` numbers of one mesh (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshInfo {
    /// Largest distance between two vertices.
    pub diameter: f64,
    /// Bounding box minimum `[x, y, z]`.
    pub min: [f64; 3],
    /// Bounding box size `[x, y, z]`.
    pub size: [f64; 3],
}

/// `models_info` numbers of `mesh`; `None` when it has no vertices.
pub fn mesh_info(mesh: &Mesh) -> Option<MeshInfo> {
    let (lo, hi) = mesh.bounds()?;
    let (lo, hi) = (lo.as_dvec3(), hi.as_dvec3());
    let pts: Vec<DVec3> = mesh.vertices.iter().map(|v| v.as_dvec3()).collect();
    Some(MeshInfo {
        diameter: diameter(&pts),
        min: lo.to_array(),
        size: (hi - lo).to_array(),
    })
}

/// The exact largest pairwise distance among `pts` (0 for fewer than two points).
pub fn diameter(pts: &[DVec3]) -> f64 {
    if pts.len() < 2 {
        return 0.0;
    }
    // Lower bound: a few farthest-point hops.
    let farthest = |p: DVec3| {
        pts.iter()
            .copied()
            .map(|q| (q.distance_squared(p), q))
            .fold((-1.0, p), |a, b| if b.0 > a.0 { b } else { a })
    };
    let mut best2 = 0.0f64;
    let mut p = pts[0];
    for _ in 0..4 {
        let (d2, q) = farthest(p);
        if d2 <= best2 {
            break;
        }
        best2 = d2;
        p = q;
    }
    let (lo, hi) = pts
        .iter()
        .fold((pts[0], pts[0]), |(l, h), p| (l.min(*p), h.max(*p)));
    let c = (lo + hi) * 0.5;
    let mut cand: Vec<(f64, DVec3)> = pts.iter().map(|&p| (p.distance(c), p)).collect();
    let r_max = cand.iter().map(|x| x.0).fold(0.0, f64::max);
    let bound = best2.sqrt();
    // Small slack so that rounding never drops a vertex of the true farthest pair.
    let slack = 1e-9 * (1.0 + r_max);
    cand.retain(|(r, _)| r + r_max >= bound - slack);
    cand.sort_by(|a, b| b.0.total_cmp(&a.0));
    let row_best = |i: usize| {
        let (ri, pi) = cand[i];
        let mut best = best2;
        for &(rj, pj) in &cand[i + 1..] {
            let s = ri + rj + slack;
            if s * s < best {
                break;
            }
            best = best.max(pi.distance_squared(pj));
        }
        best
    };
    let best = (0..cand.len())
        .into_par_iter()
        .map(row_best)
        .reduce(|| best2, f64::max);
    best.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives::{cuboid, uv_sphere};
    use glam::Vec3;

    fn brute(pts: &[DVec3]) -> f64 {
        let mut best = 0.0f64;
        for (i, a) in pts.iter().enumerate() {
            for b in &pts[i + 1..] {
                best = best.max(a.distance(*b));
            }
        }
        best
    }

    #[test]
    fn box_diagonal_and_bounds() {
        let m = cuboid(Vec3::new(10.0, 20.0, 40.0));
        let info = mesh_info(&m).unwrap();
        assert!((info.diameter - (100.0f64 + 400.0 + 1600.0).sqrt()).abs() < 1e-9);
        assert_eq!(info.min, [-5.0, -10.0, -20.0]);
        assert_eq!(info.size, [10.0, 20.0, 40.0]);
    }

    #[test]
    fn pruned_search_equals_brute_force() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for n in [2usize, 3, 17, 400] {
            let pts: Vec<DVec3> = (0..n)
                .map(|_| DVec3::new(rng.random(), rng.random::<f64>() * 3.0, rng.random()))
                .collect();
            assert_eq!(diameter(&pts), brute(&pts), "n = {n}");
        }
        // A sphere is the worst case for pruning; still exact.
        let s = uv_sphere(30.0, 20, 40);
        let pts: Vec<DVec3> = s.vertices.iter().map(|v| v.as_dvec3()).collect();
        assert_eq!(diameter(&pts), brute(&pts));
    }
}
