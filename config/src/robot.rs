//! Owns the `[robot]` section of `dcsposed.toml` (docs/robot.md): where the camera is
//! relative to the robot (eye-to-hand or eye-in-hand, with the transform), the robot's
//! units and angle convention, and per part the grasp points and symmetries. The
//! geometry itself (conversions, grasp choice) is in the `dcspose-robot` crate; this
//! module holds the values and their validation.

use crate::error::Issue;
use serde::{Deserialize, Serialize};

/// Where the camera is mounted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HandEyeMode {
    /// Fixed camera: `transform` is the camera's pose in the robot base frame
    /// (`base_from_camera`).
    #[default]
    EyeToHand,
    /// Camera on the flange: `transform` is the camera's pose in the flange frame
    /// (`flange_from_camera`); each trigger must carry the flange pose.
    EyeInHand,
}

/// How the robot writes an orientation (docs/robot.md has each definition).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Convention {
    /// ABB (RobotStudio Euler), KUKA A, B, C: `R = Rz(A) Ry(B) Rx(C)` (intrinsic Z, Y', X'').
    #[default]
    Zyx,
    /// FANUC, Yaskawa W, P, R: rotations about the fixed X (W), Y (P), Z (R) axes:
    /// `R = Rz(R) Ry(P) Rx(W)`.
    XyzFixed,
    /// `R = Rz(a) Ry(b) Rz(c)` (intrinsic Z, Y', Z'').
    Zyz,
    /// Universal Robots: the rotation vector (axis times angle) rx, ry, rz.
    RotationVector,
    /// ABB `orient` q1..q4 = w, x, y, z (unit quaternion).
    Quaternion,
}

impl Convention {
    /// How many numbers an orientation has (4 for a quaternion, else 3).
    pub fn len(self) -> usize {
        if self == Convention::Quaternion {
            4
        } else {
            3
        }
    }

    /// Never empty (for clippy's `len` rule).
    pub fn is_empty(self) -> bool {
        false
    }
}

/// Length unit of robot positions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LengthUnit {
    /// Millimetres.
    #[default]
    Mm,
    /// Metres (UR).
    M,
}

/// Angle unit of robot orientations (not used by `quaternion`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AngleUnit {
    /// Degrees.
    #[default]
    Deg,
    /// Radians (UR).
    Rad,
}

/// A pose written the robot's way: position in `length-unit`, orientation in
/// `convention` and `angle-unit`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct RobotPoseConfig {
    /// x, y, z.
    pub position: [f64; 3],
    /// 3 angles, a rotation vector, or 4 quaternion numbers.
    pub orientation: Vec<f64>,
}

/// One `[[robot.grasps]]` entry: a grasp point in a part's model frame (mm).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct GraspConfig {
    /// The part (a `[[parts]]` name).
    pub part: String,
    /// A label for logs and results.
    #[serde(default)]
    pub name: String,
    /// Lower is tried first.
    #[serde(default)]
    pub priority: u32,
    /// The tool centre point at the grasp, model frame, mm.
    pub position: [f64; 3],
    /// The direction the tool moves to reach the grasp (the tool's z axis), model frame.
    pub approach: [f64; 3],
    /// The fingers' closing direction (the tool's x axis, made orthogonal to `approach`).
    #[serde(default = "default_closing")]
    pub closing: [f64; 3],
}

fn default_closing() -> [f64; 3] {
    [1.0, 0.0, 0.0]
}

/// One `[[robot.symmetries]]` entry: a rotation symmetry of a part.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct SymmetryConfig {
    /// The part (a `[[parts]]` name).
    pub part: String,
    /// The symmetry axis, model frame.
    pub axis: [f64; 3],
    /// A point on the axis, model frame, mm.
    #[serde(default)]
    pub point: [f64; 3],
    /// n-fold symmetry (2..=360); `0` for a continuous one (sampled every degree).
    pub fold: u32,
}

/// `[robot]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct RobotConfig {
    /// `eye-to-hand` or `eye-in-hand`.
    #[serde(default)]
    pub mode: HandEyeMode,
    /// The robot's orientation convention.
    #[serde(default)]
    pub convention: Convention,
    /// `mm` or `m`.
    #[serde(default)]
    pub length_unit: LengthUnit,
    /// `deg` or `rad`.
    #[serde(default)]
    pub angle_unit: AngleUnit,
    /// `base_from_camera` (eye-to-hand) or `flange_from_camera` (eye-in-hand).
    pub transform: RobotPoseConfig,
    /// The base-frame tool orientation grasps are chosen closest to (the convention's
    /// numbers); absent: the tool pointing down the base's -z.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_orientation: Option<Vec<f64>>,
    /// Grasps whose approach is further than this from the reference's are skipped.
    #[serde(default = "default_tilt")]
    pub max_approach_tilt_deg: f64,
    /// Grasp points, per part.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub grasps: Vec<GraspConfig>,
    /// Symmetries, per part.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub symmetries: Vec<SymmetryConfig>,
}

fn default_tilt() -> f64 {
    90.0
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

impl RobotConfig {
    /// Every problem, keyed `robot.*` (lines are filled in by the caller). `parts` are
    /// the known part names (empty: any name is accepted).
    pub fn check(&self, parts: &[&str]) -> Vec<Issue> {
        let mut out = Vec::new();
        check_pose(
            "robot.transform",
            &self.transform,
            self.convention,
            &mut out,
        );
        if let Some(r) = &self.reference_orientation {
            check_orientation("robot.reference-orientation", r, self.convention, &mut out);
        }
        if !(0.0..=180.0).contains(&self.max_approach_tilt_deg) {
            out.push(Issue::new(
                "robot.max-approach-tilt-deg",
                format!("{} is out of range 0..=180", self.max_approach_tilt_deg),
            ));
        }
        let known = |name: &str| parts.is_empty() || parts.contains(&name);
        for (i, g) in self.grasps.iter().enumerate() {
            let k = |f: &str| format!("robot.grasps[{i}].{f}");
            if !known(&g.part) {
                out.push(Issue::new(
                    k("part"),
                    format!("`{}` is not a [[parts]] name", g.part),
                ));
            }
            if !finite(&g.position) {
                out.push(Issue::new(k("position"), "must be finite numbers"));
            }
            let a = norm(&g.approach);
            if !finite(&g.approach) || a < 1e-9 {
                out.push(Issue::new(k("approach"), "must be a non-zero direction"));
            } else {
                let c = norm(&g.closing);
                let dot: f64 = g.approach.iter().zip(&g.closing).map(|(x, y)| x * y).sum();
                if !finite(&g.closing) || c < 1e-9 || (dot / (a * c)).abs() > 0.999 {
                    out.push(Issue::new(
                        k("closing"),
                        "must be a non-zero direction not parallel to `approach`",
                    ));
                }
            }
        }
        for (i, s) in self.symmetries.iter().enumerate() {
            let k = |f: &str| format!("robot.symmetries[{i}].{f}");
            if !known(&s.part) {
                out.push(Issue::new(
                    k("part"),
                    format!("`{}` is not a [[parts]] name", s.part),
                ));
            }
            if !finite(&s.axis) || norm(&s.axis) < 1e-9 {
                out.push(Issue::new(k("axis"), "must be a non-zero direction"));
            }
            if !finite(&s.point) {
                out.push(Issue::new(k("point"), "must be finite numbers"));
            }
            if s.fold == 1 || s.fold > 360 {
                out.push(Issue::new(
                    k("fold"),
                    format!("{} is not 0 (continuous) or 2..=360", s.fold),
                ));
            }
        }
        out
    }
}

/// Checks a pose's numbers for `convention` (used for `[robot]` and by tools).
pub fn check_pose(key: &str, p: &RobotPoseConfig, convention: Convention, out: &mut Vec<Issue>) {
    if !finite(&p.position) {
        out.push(Issue::new(
            format!("{key}.position"),
            "must be finite numbers",
        ));
    }
    check_orientation(
        &format!("{key}.orientation"),
        &p.orientation,
        convention,
        out,
    );
}

fn check_orientation(key: &str, o: &[f64], convention: Convention, out: &mut Vec<Issue>) {
    let n = convention.len();
    if o.len() != n {
        out.push(Issue::new(
            key,
            format!(
                "has {} numbers; convention `{}` takes {n}",
                o.len(),
                convention_name(convention)
            ),
        ));
    } else if !finite(o) {
        out.push(Issue::new(key, "must be finite numbers"));
    } else if convention == Convention::Quaternion && (norm(o) - 1.0).abs() > 1e-3 {
        out.push(Issue::new(
            key,
            format!("quaternion norm {:.6} is not 1 (within 0.001)", norm(o)),
        ));
    }
}

/// The config spelling of a convention.
pub fn convention_name(c: Convention) -> &'static str {
    match c {
        Convention::Zyx => "zyx",
        Convention::XyzFixed => "xyz-fixed",
        Convention::Zyz => "zyz",
        Convention::RotationVector => "rotation-vector",
        Convention::Quaternion => "quaternion",
    }
}
