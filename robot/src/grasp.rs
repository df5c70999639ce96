//! Owns grasp points and the choice of grasp: a part's grasps in its model frame (with
//! priorities and an approach direction), its symmetry group, and the rule that picks,
//! among the grasps of the best priority and every pose equivalent under the symmetries,
//! the tool pose closest to a reference orientation (so that the wrist never turns 180
//! degrees between two picks of a symmetric part).

use crate::rigid::{angle_deg, distance_mm};
use crate::{Pose, RobotError};
use dcspose_config::robot::{GraspConfig, SymmetryConfig};
use glam::{DMat3, DQuat, DVec3};

/// A grasp in the model frame: the tool frame's z is the approach direction, x the
/// closing direction.
#[derive(Clone, Debug, PartialEq)]
pub struct Grasp {
    /// Label.
    pub name: String,
    /// Lower is tried first.
    pub priority: u32,
    /// `model_from_tool`.
    pub model_from_tool: Pose,
}

impl Grasp {
    /// From a config entry (the directions need not be unit or exactly orthogonal).
    pub fn from_config(g: &GraspConfig) -> Result<Self, RobotError> {
        let z = DVec3::from(g.approach);
        let x = DVec3::from(g.closing);
        let rotation = tool_frame(z, x).ok_or(RobotError::BadGrasp(g.name.clone()))?;
        Ok(Self {
            name: g.name.clone(),
            priority: g.priority,
            model_from_tool: Pose::new(rotation, DVec3::from(g.position)),
        })
    }
}

/// The frame with z along `approach` and x along `closing` made orthogonal to it.
pub fn tool_frame(approach: DVec3, closing: DVec3) -> Option<DMat3> {
    let z = approach.try_normalize()?;
    let x = (closing - closing.dot(z) * z).try_normalize()?;
    Some(DMat3::from_cols(x, z.cross(x), z))
}

/// The tool pointing down the base's -z, closing along the base's x: the default
/// reference orientation (a rotation of 180 degrees about x).
pub const TOOL_DOWN: DMat3 = DMat3::from_cols(DVec3::X, DVec3::NEG_Y, DVec3::NEG_Z);

/// The most elements a part's symmetry set may have.
pub const MAX_SYMMETRIES: usize = 4096;

/// A part's symmetry set: model-frame transforms `S` with `pose * S` equivalent to `pose`
/// (always contains the identity first).
#[derive(Clone, Debug, PartialEq)]
pub struct Symmetries(pub Vec<Pose>);

impl Default for Symmetries {
    fn default() -> Self {
        Self(vec![Pose::IDENTITY])
    }
}

impl Symmetries {
    /// The products of the configured generators' elements (for a dihedral part, an
    /// n-fold axis and a 2-fold one give all 2n elements), duplicates removed.
    pub fn from_config<'a>(
        part: &str,
        entries: impl IntoIterator<Item = &'a SymmetryConfig>,
    ) -> Result<Self, RobotError> {
        let mut set = vec![Pose::IDENTITY];
        for e in entries {
            let axis = DVec3::from(e.axis)
                .try_normalize()
                .ok_or_else(|| RobotError::BadSymmetry(part.into()))?;
            let n = if e.fold == 0 { 360 } else { e.fold };
            let p = DVec3::from(e.point);
            let gen: Vec<Pose> = (0..n)
                .map(|k| {
                    let r = DMat3::from_quat(DQuat::from_axis_angle(
                        axis,
                        std::f64::consts::TAU * k as f64 / n as f64,
                    ));
                    Pose::new(r, p - r * p)
                })
                .collect();
            let mut next: Vec<Pose> = Vec::with_capacity(set.len() * gen.len());
            for s in &set {
                for g in &gen {
                    let c = s.compose(g);
                    if !next
                        .iter()
                        .any(|o| angle_deg(o, &c) < 1e-6 && distance_mm(o, &c) < 1e-6)
                    {
                        next.push(c);
                    }
                }
                if next.len() > MAX_SYMMETRIES {
                    return Err(RobotError::TooManySymmetries {
                        part: part.into(),
                        max: MAX_SYMMETRIES,
                    });
                }
            }
            set = next;
        }
        Ok(Self(set))
    }
}

/// The grasp chosen for one detected instance.
#[derive(Clone, Debug, PartialEq)]
pub struct ChosenGrasp {
    /// Index into the part's grasps.
    pub grasp: usize,
    /// Index into the part's symmetries (0: the pose as estimated).
    pub symmetry: usize,
    /// `base_from_object * S`: the equivalent object pose the grasp belongs to.
    pub base_from_object: Pose,
    /// The tool pose, `base_from_tool`.
    pub base_from_tool: Pose,
    /// Rotation from the reference orientation to the tool's, degrees.
    pub angle_to_reference_deg: f64,
}

/// Each grasp's best candidate, in config order: among the poses equivalent under the
/// symmetries, the tool pose whose approach is within `max_tilt_deg` of the reference's
/// and closest in rotation to `reference` (first one on ties); grasps with no candidate
/// within the tilt are skipped. Allocates nothing.
pub fn best_per_grasp<'a>(
    grasps: &'a [Grasp],
    symmetries: &'a Symmetries,
    base_from_object: &'a Pose,
    reference: DMat3,
    max_tilt_deg: f64,
) -> impl Iterator<Item = ChosenGrasp> + 'a {
    let ref_z = reference.z_axis;
    grasps.iter().enumerate().filter_map(move |(gi, g)| {
        let mut best: Option<ChosenGrasp> = None;
        for (si, s) in symmetries.0.iter().enumerate() {
            let obj = base_from_object.compose(s);
            let tool = obj.compose(&g.model_from_tool);
            let tilt = tool.r.z_axis.dot(ref_z).clamp(-1.0, 1.0).acos();
            if tilt.to_degrees() > max_tilt_deg + 1e-9 {
                continue;
            }
            let angle = crate::rotation_angle(reference.transpose() * tool.r).to_degrees();
            if best
                .as_ref()
                .is_none_or(|b| angle < b.angle_to_reference_deg - 1e-9)
            {
                best = Some(ChosenGrasp {
                    grasp: gi,
                    symmetry: si,
                    base_from_object: obj,
                    base_from_tool: tool,
                    angle_to_reference_deg: angle,
                });
            }
        }
        best
    })
}

/// Picks the grasp (see the module docs): the lowest priority that has a candidate whose
/// approach is within `max_tilt_deg` of the reference's, and among those candidates the
/// one closest in rotation to `reference`. `None` when no grasp is within the tilt.
pub fn choose(
    grasps: &[Grasp],
    symmetries: &Symmetries,
    base_from_object: &Pose,
    reference: DMat3,
    max_tilt_deg: f64,
) -> Option<ChosenGrasp> {
    let mut best: Option<ChosenGrasp> = None;
    for c in best_per_grasp(
        grasps,
        symmetries,
        base_from_object,
        reference,
        max_tilt_deg,
    ) {
        let better = best.as_ref().is_none_or(|b| {
            let (p, q) = (grasps[c.grasp].priority, grasps[b.grasp].priority);
            p < q || (p == q && c.angle_to_reference_deg < b.angle_to_reference_deg - 1e-9)
        });
        if better {
            best = Some(c);
        }
    }
    best
}
