//! Near-symmetric alternatives (docs/ppf.md "Session 22", [`PoolOptions::alternatives`]):
//! each kept instance's pose turned by its part's near symmetries
//! ([`dcspose_vision::ppf::near_symmetries`]: a plate turned over, a tab at the other
//! corner, a rod end for end), refined by the guarded ICP and put beside it. The joint
//! selection then keeps one of them: the instance, unless a turned pose scores more than
//! `PoolOptions::alternative_margin` above it ([`super::one_of_each_turn`]).
//!
//! On session 21's fresh sets (t29, t30, with true boxes) most wrong poses of visible
//! parts lay at the right place, the largest share of them turned by about a half turn:
//! the point pairs and the templates had found the turned pose, and the right one was not
//! in the pool.

use std::time::Instant;

use dcspose_vision::geometry::Intrinsics;
use dcspose_vision::image::{DepthImage, MaskImage};
use dcspose_vision::mesh::Mesh;
use dcspose_vision::ppf::{NearSymmetry, Oriented};
use dcspose_vision::refine::IcpParams;
use rayon::prelude::*;

use super::{projected_box, PoolOptions};
use crate::detect::{DetectOptions, DetectTimings, Instance};
use crate::estimate::{guarded_icp, Engine, Refine};

impl Engine {
    /// The near-symmetric alternatives of the instances of `found` scoring at least
    /// [`PoolOptions::alternative_min_score`] (raw), at most
    /// [`PoolOptions::alternatives`] each ([`turned`]), refined against `depth` (within
    /// `mask`, when given) when the options refine ([`refine_all`]); unverified, each
    /// with the index in `found` of the instance it turns.
    pub(crate) fn alternatives_of(
        &self,
        found: &[Instance],
        depth: &DepthImage,
        k: &Intrinsics,
        mask: Option<&MaskImage>,
        opts: &DetectOptions,
        tm: &mut DetectTimings,
    ) -> Vec<(usize, Instance)> {
        let po: &PoolOptions = &opts.pool;
        if po.alternatives == 0 {
            return Vec::new();
        }
        let samples = |id: u32| self.ppf_model(id).map(|m| m.points());
        let mut out: Vec<Instance> = Vec::new();
        let mut of: Vec<usize> = Vec::new();
        for (i, inst) in found.iter().enumerate() {
            if inst.score < po.alternative_min_score {
                continue;
            }
            let near = self.near_symmetries(inst.obj_id);
            out.extend(turned(inst, near, samples(inst.obj_id), k, po.alternatives));
            of.resize(out.len(), i);
        }
        if let Refine::Icp(p) = opts.estimate.refine {
            let t0 = Instant::now();
            // Each alternative's mesh and samples (the engine itself stays on this thread).
            let parts: Vec<_> = out
                .iter()
                .map(|h| (self.mesh(h.obj_id), samples(h.obj_id)))
                .collect();
            refine_all(&mut out, &parts, depth, mask, k, &p);
            tm.refine += t0.elapsed();
        }
        of.into_iter().zip(out).collect()
    }
}

/// `inst` turned by the first `max` of its part's near symmetries `near`: unverified
/// (score 0, not refined), each with the box of the part's `samples` at its pose (else
/// the instance's box).
pub fn turned<'a>(
    inst: &'a Instance,
    near: &'a [NearSymmetry],
    samples: Option<&'a [Oriented]>,
    k: &'a Intrinsics,
    max: usize,
) -> impl Iterator<Item = Instance> + 'a {
    near.iter().take(max).map(move |s| {
        let pose = s.apply(&inst.pose);
        Instance {
            pose,
            bbox: samples
                .and_then(|p| projected_box(p, &pose, k))
                .unwrap_or(inst.bbox),
            score: 0.0,
            verification: Default::default(),
            refined: false,
            ..*inst
        }
    })
}

/// Refines each hypothesis `hyp[i]` with the guarded ICP on its part's mesh
/// (`parts[i].0`; none: left as it is) against `depth` (within `mask`, when given), in
/// parallel; an accepted refinement moves the pose and the box (of `parts[i].1`, the
/// part's samples, when given). The point-pair candidates are refined with it too
/// ([`Engine::ppf_candidates`]).
pub fn refine_all(
    hyp: &mut [Instance],
    parts: &[(Option<&Mesh>, Option<&[Oriented]>)],
    depth: &DepthImage,
    mask: Option<&MaskImage>,
    k: &Intrinsics,
    p: &IcpParams,
) {
    hyp.par_iter_mut()
        .zip(parts)
        .for_each(|(h, &(mesh, samples))| {
            let Some(mesh) = mesh else {
                return;
            };
            let (refined, outcome) = guarded_icp(mesh, &h.pose, depth, mask, k, &h.bbox, p);
            if outcome.accepted {
                h.pose = refined;
                h.refined = true;
                if let Some(b) = samples.and_then(|s| projected_box(s, &refined, k)) {
                    h.bbox = b;
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcspose_vision::geometry::{rotation_angle_deg, Pose};
    use dcspose_vision::mesh::primitives::cuboid;
    use dcspose_vision::ppf::{near_symmetries, sample_mesh, NearSymmetryParams};
    use dcspose_vision::verify::{Verifier, VerifyParams};
    use glam::{DMat3, DQuat, DVec3, Vec3};

    /// A box from corner `min` to corner `max` (mm).
    fn block(min: Vec3, max: Vec3) -> Mesh {
        let mut m = cuboid(max - min);
        m.vertices.iter_mut().for_each(|v| *v += (min + max) * 0.5);
        m
    }

    /// A 100 x 60 x 20 mm block with a 20 mm tab beyond one end, off its axis.
    fn tabbed() -> Mesh {
        let a = block(Vec3::ZERO, Vec3::new(100.0, 60.0, 20.0));
        let b = block(Vec3::new(100.0, 0.0, 0.0), Vec3::new(120.0, 20.0, 20.0));
        let n = a.vertices.len() as u32;
        let vertices = a.vertices.iter().chain(&b.vertices).copied().collect();
        let faces = (a.faces.iter().copied())
            .chain(b.faces.iter().map(|f| f.map(|i| i + n)))
            .collect();
        Mesh::from_faces(vertices, faces)
    }

    #[test]
    fn a_pose_turned_the_wrong_way_gets_back_the_right_one_which_verifies_better() {
        let k = Intrinsics::primesense_vga();
        let part = tabbed();
        // Lying on a table whose top is at 800 mm, turned 20 degrees about the view.
        let r = DMat3::from_quat(DQuat::from_rotation_z(20f64.to_radians()));
        let truth = Pose::new(r, DVec3::new(-50.0, -30.0, 780.0));
        let out = super::super::tests::on_table(&part, truth, &k);
        let samples = sample_mesh(&part, 5.0);
        let near = near_symmetries(&samples, 125.0, &NearSymmetryParams::default());
        assert!(!near.is_empty(), "the tabbed block has near symmetries");
        // The found pose: the right place, turned the wrong way (its tab at the other
        // end or side, floating 20 mm above the table).
        let wrong_pose = near[0].apply(&truth);
        assert!(rotation_angle_deg(&wrong_pose.r, &truth.r) > 90.0);
        let wrong = Instance {
            obj_id: 1,
            pose: wrong_pose,
            score: 0.8,
            match_score: 0.0,
            template: super::super::NO_TEMPLATE,
            bbox: projected_box(&samples, &wrong_pose, &k).unwrap(),
            verification: Default::default(),
            refined: false,
            flat: false,
        };
        let mut alts: Vec<Instance> = turned(&wrong, &near, Some(&samples), &k, 3).collect();
        assert_eq!(alts.len(), near.len().min(3));
        assert!(alts.iter().all(|a| a.score == 0.0 && !a.refined));
        let parts = vec![(Some(&part), Some(samples.as_slice())); alts.len()];
        refine_all(
            &mut alts,
            &parts,
            &out.depth,
            None,
            &k,
            &IcpParams::default(),
        );
        let mut v = Verifier::new(VerifyParams::default());
        let mut score = |p: &Pose| {
            let b = projected_box(&samples, p, &k).unwrap();
            v.verify(&part, p, &out.depth, &k, &b, None).score
        };
        let s_wrong = score(&wrong.pose);
        let best = alts
            .iter()
            .map(|a| (score(&a.pose), a))
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap();
        // The best-verified alternative is the truth, and it verifies better.
        let (dr, dt) = (
            rotation_angle_deg(&best.1.pose.r, &truth.r),
            (best.1.pose.t - truth.t).length(),
        );
        assert!(dr < 2.0 && dt < 3.0, "{dr} deg, {dt} mm: {:?}", best.1);
        assert!(best.0 > s_wrong + 0.05, "{} against {s_wrong}", best.0);
    }
}
