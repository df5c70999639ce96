//! Owns the robot-frame parts of protocol v1 (docs/protocol.md "Robot frame"), added
//! without breaking v1 (old clients ignore the new fields): the trigger's `flange` pose
//! ([`Flange`]), the pose in the robot base frame and the grasps of a result and of each
//! of its detect-mode instances ([`RobotFrame`], and its `base, grasps, base_error`
//! fields), the reason there is no base pose ([`BaseError`]), and what `status` says
//! about the cell ([`RobotInfo`]).
//!
//! Numbers are the robot's own: positions in the configured length unit, orientations in
//! the configured convention and angle unit (3 numbers, or 4 for a quaternion; the
//! daemon's `[robot]` section, docs/robot.md). Every type here is fixed-size: results are
//! built on the trigger-to-result path without allocating.

use serde::ser::SerializeMap;
use serde::{Deserialize, Serialize, Serializer};

use crate::result::{short_float, Pose};

/// The most grasps a result carries (the best by priority, then by closeness to the
/// reference orientation).
pub const MAX_GRASPS: usize = 4;

/// A pose in the robot's numbers, as a trigger gives it (`flange`): position in the
/// robot's length unit, orientation in its convention and angle unit. Only finite numbers
/// (parsing refuses others), so equality is an equivalence.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Flange {
    /// x, y, z.
    pub position: [f64; 3],
    numbers: [f64; 4],
    len: u8,
}

impl Eq for Flange {}

impl Flange {
    /// A flange pose; `None` unless every number is finite and the orientation has 3 or 4
    /// numbers (the daemon checks the count against its convention).
    pub fn new(position: [f64; 3], orientation: &[f64]) -> Option<Self> {
        if !(3..=4).contains(&orientation.len())
            || position.iter().chain(orientation).any(|v| !v.is_finite())
        {
            return None;
        }
        let mut numbers = [0.0; 4];
        numbers[..orientation.len()].copy_from_slice(orientation);
        Some(Self {
            position,
            numbers,
            len: orientation.len() as u8,
        })
    }

    /// The orientation numbers (3 or 4).
    pub fn orientation(&self) -> &[f64] {
        &self.numbers[..self.len as usize]
    }

    /// Its JSON object, `{"position": [..], "orientation": [..]}`.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({ "position": self.position, "orientation": self.orientation() })
    }

    /// From its JSON object; `Err` says what is wrong.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, &'static str> {
        const SHAPE: &str = "\"flange\" must be {\"position\": [x, y, z], \"orientation\": \
                             [3 or 4 numbers]}, finite numbers in the robot's units";
        let nums = |k: &str| -> Option<Vec<f64>> {
            v.get(k)?.as_array()?.iter().map(|x| x.as_f64()).collect()
        };
        let obj = v.as_object().ok_or(SHAPE)?;
        if obj.keys().any(|k| k != "position" && k != "orientation") {
            return Err(SHAPE);
        }
        let p = nums("position").ok_or(SHAPE)?;
        let o = nums("orientation").ok_or(SHAPE)?;
        let p: [f64; 3] = p.try_into().map_err(|_| SHAPE)?;
        Self::new(p, &o).ok_or(SHAPE)
    }
}

/// A pose in the robot's numbers, as a result carries it (single precision, like the
/// camera-frame pose).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Numbers {
    /// x, y, z in the robot's length unit.
    pub position: [f32; 3],
    numbers: [f32; 4],
    len: u8,
}

impl Numbers {
    /// From a position and 3 or 4 orientation numbers (more are cut off at 4).
    pub fn new(position: [f32; 3], orientation: &[f32]) -> Self {
        let len = orientation.len().min(4);
        let mut numbers = [0.0; 4];
        numbers[..len].copy_from_slice(&orientation[..len]);
        Self {
            position,
            numbers,
            len: len as u8,
        }
    }

    /// The orientation numbers (3 or 4).
    pub fn orientation(&self) -> &[f32] {
        &self.numbers[..self.len as usize]
    }

    /// Position then orientation: what a register slot holds (x, y, z, o1..o4; 0 after
    /// the last orientation number).
    pub fn slot(&self) -> [f32; 7] {
        let p = self.position;
        let o = self.numbers;
        [p[0], p[1], p[2], o[0], o[1], o[2], o[3]]
    }
}

/// The object in the robot base frame: `base_from_object` (R row-major, t in mm) and the
/// same pose in the robot's numbers.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BasePose {
    /// `base_from_object`, mm.
    pub pose: Pose,
    /// In the robot's units and convention.
    pub robot: Numbers,
}

/// One grasp of the found part, as the tool pose in the robot base frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GraspPose {
    /// Which grasp: 1-based, in the order of the part's `[[robot.grasps]]` entries.
    pub id: u16,
    /// The grasp's priority (lower first).
    pub priority: u32,
    /// Which equivalent pose of a symmetric part it was chosen on: 0 the pose as
    /// estimated, n the n-th element of the part's symmetry set.
    pub symmetry: u16,
    /// The tool pose `base_from_tool` in the robot's numbers.
    pub robot: Numbers,
    /// The approach direction (the tool's z axis) in the base frame, unit length.
    pub approach: [f32; 3],
}

/// Why a pose result has no base-frame pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaseError {
    /// Eye-in-hand cell and the trigger carried no `flange` (or came from GPIO).
    NoFlange,
    /// The trigger's `flange` does not fit the configured convention (count of numbers,
    /// or a quaternion not of unit length).
    BadFlange,
}

/// A pose result in the robot's frame, when the daemon has a `[robot]` section.
#[derive(Clone, Debug, PartialEq)]
#[expect(
    clippy::large_enum_variant,
    reason = "fixed-size on purpose: a result is built without allocating"
)]
pub enum RobotFrame {
    /// The base pose and the grasps (priority-ordered, at most [`MAX_GRASPS`]; empty
    /// when the part has none, or none within the approach tilt limit).
    Located {
        /// The object in the base frame.
        base: BasePose,
        /// Tool poses.
        grasps: heapless::Vec<GraspPose, MAX_GRASPS>,
    },
    /// No base pose, and why (the camera-frame pose is still in the result).
    Unavailable(BaseError),
}

/// What `status` says about the robot cell (`null` without a `[robot]` section).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RobotInfo {
    /// `eye-to-hand` or `eye-in-hand`.
    pub mode: String,
    /// The orientation convention (`zyx`, `xyz-fixed`, `zyz`, `rotation-vector`,
    /// `quaternion`).
    pub convention: String,
    /// `mm` or `m`.
    pub length_unit: String,
    /// `deg` or `rad`.
    pub angle_unit: String,
    /// How many orientation numbers poses have (3, or 4 for a quaternion).
    pub orientation_numbers: u8,
    /// The hand-eye transform in force (`base_from_camera` eye-to-hand,
    /// `flange_from_camera` eye-in-hand), in the robot's numbers: what a `SIGHUP` with a
    /// new calibration changes. Absent from daemons older than it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transform: Option<Flange>,
}

impl Serialize for Flange {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(2))?;
        m.serialize_entry("position", &self.position)?;
        m.serialize_entry("orientation", self.orientation())?;
        m.end()
    }
}

impl<'de> Deserialize<'de> for Flange {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = serde_json::Value::deserialize(d)?;
        Flange::from_json(&v).map_err(serde::de::Error::custom)
    }
}

fn floats<S: Serializer>(xs: &[f32], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(xs.iter().map(|x| short_float(*x)))
}

struct Short<'a>(&'a [f32]);

impl Serialize for Short<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        floats(self.0, s)
    }
}

impl Serialize for BasePose {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(4))?;
        m.serialize_entry("R", &Short(&self.pose.r))?;
        m.serialize_entry("t", &Short(&self.pose.t))?;
        m.serialize_entry("position", &Short(&self.robot.position))?;
        m.serialize_entry("orientation", &Short(self.robot.orientation()))?;
        m.end()
    }
}

impl Serialize for GraspPose {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(6))?;
        m.serialize_entry("id", &self.id)?;
        m.serialize_entry("priority", &self.priority)?;
        m.serialize_entry("symmetry", &self.symmetry)?;
        m.serialize_entry("position", &Short(&self.robot.position))?;
        m.serialize_entry("orientation", &Short(self.robot.orientation()))?;
        m.serialize_entry("approach", &Short(&self.approach))?;
        m.end()
    }
}

/// Reads `orientation` with 3 or 4 numbers.
fn numbers<E: serde::de::Error>(position: [f32; 3], orientation: &[f32]) -> Result<Numbers, E> {
    if !(3..=4).contains(&orientation.len()) {
        return Err(E::custom(format!(
            "orientation has {} numbers; 3 or 4 expected",
            orientation.len()
        )));
    }
    Ok(Numbers::new(position, orientation))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WireBase {
    #[serde(rename = "R")]
    r: [f32; 9],
    t: [f32; 3],
    position: [f32; 3],
    orientation: Vec<f32>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WireGrasp {
    id: u16,
    priority: u32,
    symmetry: u16,
    position: [f32; 3],
    orientation: Vec<f32>,
    approach: [f32; 3],
}

impl<'de> Deserialize<'de> for BasePose {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let w = WireBase::deserialize(d)?;
        Ok(Self {
            pose: Pose { r: w.r, t: w.t },
            robot: numbers(w.position, &w.orientation)?,
        })
    }
}

impl<'de> Deserialize<'de> for GraspPose {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let w = WireGrasp::deserialize(d)?;
        Ok(Self {
            id: w.id,
            priority: w.priority,
            symmetry: w.symmetry,
            robot: numbers(w.position, &w.orientation)?,
            approach: w.approach,
        })
    }
}

/// The robot frame's fields (`base, grasps, base_error`: docs/protocol.md "Robot
/// frame"), of a result or of one instance; none without a frame.
pub(crate) fn serialize_frame<M: SerializeMap>(
    m: &mut M,
    robot: Option<&RobotFrame>,
) -> Result<(), M::Error> {
    match robot {
        None => {}
        Some(RobotFrame::Located { base, grasps }) => {
            m.serialize_entry("base", base)?;
            m.serialize_entry("grasps", grasps.as_slice())?;
            m.serialize_entry("base_error", &None::<BaseError>)?;
        }
        Some(RobotFrame::Unavailable(e)) => {
            m.serialize_entry("base", &None::<BasePose>)?;
            m.serialize_entry("grasps", &[] as &[GraspPose])?;
            m.serialize_entry("base_error", e)?;
        }
    }
    Ok(())
}

/// The robot frame's fields as read back: absent, a base pose (with at most
/// [`MAX_GRASPS`] grasps, no `base_error`), or a `base_error` (no base, no grasps).
#[derive(Deserialize)]
pub(crate) struct WireFrame {
    #[serde(default)]
    base: Option<BasePose>,
    #[serde(default)]
    grasps: Option<Vec<GraspPose>>,
    #[serde(default)]
    base_error: Option<BaseError>,
}

impl WireFrame {
    /// The frame these fields give; `Err` says what does not agree.
    pub(crate) fn frame(self) -> Result<Option<RobotFrame>, String> {
        match (self.base, self.grasps, self.base_error) {
            (None, None, None) => Ok(None),
            (Some(base), grasps, None) => {
                let grasps = grasps.unwrap_or_default();
                if grasps.len() > MAX_GRASPS {
                    return Err(format!("{} grasps; at most {MAX_GRASPS}", grasps.len()));
                }
                Ok(Some(RobotFrame::Located {
                    base,
                    grasps: grasps.into_iter().collect(),
                }))
            }
            (None, g, Some(e)) if g.as_ref().is_none_or(|g| g.is_empty()) => {
                Ok(Some(RobotFrame::Unavailable(e)))
            }
            _ => Err(
                "base, grasps and base_error do not agree (a base pose needs no \
                      base_error; base_error no base and no grasps)"
                    .into(),
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn flange_reads_three_or_four_finite_numbers_and_nothing_else() {
        let f = Flange::from_json(&json!({"position": [1, 2.5, 3], "orientation": [0, 90, 180]}))
            .unwrap();
        assert_eq!(f.position, [1.0, 2.5, 3.0]);
        assert_eq!(f.orientation(), &[0.0, 90.0, 180.0]);
        assert_eq!(Flange::from_json(&f.to_json()), Ok(f));
        let q = Flange::from_json(&json!({"position": [0, 0, 0], "orientation": [1, 0, 0, 0]}))
            .unwrap();
        assert_eq!(q.orientation().len(), 4);
        for bad in [
            json!({"position": [1, 2], "orientation": [0, 0, 0]}),
            json!({"position": [1, 2, 3], "orientation": [0, 0]}),
            json!({"position": [1, 2, 3], "orientation": [0, 0, 0, 0, 0]}),
            json!({"position": [1, 2, "x"], "orientation": [0, 0, 0]}),
            json!({"position": [1, 2, 3]}),
            json!({"position": [1, 2, 3], "orientation": [0, 0, 0], "speed": 1}),
            json!([1, 2, 3]),
        ] {
            let e = Flange::from_json(&bad).unwrap_err();
            assert!(e.contains("flange"), "{bad}: {e}");
        }
        // serde reads and writes the same object.
        assert_eq!(serde_json::to_value(f).unwrap(), f.to_json());
        assert_eq!(serde_json::from_value::<Flange>(f.to_json()).unwrap(), f);
        assert!(serde_json::from_value::<Flange>(json!({"position": [1, 2]})).is_err());
        assert!(Flange::new([f64::NAN, 0.0, 0.0], &[0.0; 3]).is_none());
        assert!(Flange::new([0.0; 3], &[0.0, f64::INFINITY, 0.0]).is_none());
    }

    #[test]
    fn base_and_grasps_round_trip_in_short_floats() {
        let base = BasePose {
            pose: Pose {
                r: [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
                t: [400.1, -20.0, 55.5],
            },
            robot: Numbers::new([0.4001, -0.02, 0.0555], &[0.0, 0.0, 1.25]),
        };
        let v = serde_json::to_value(base).unwrap();
        assert_eq!(v["t"], json!([400.1, -20.0, 55.5]));
        assert_eq!(v["orientation"], json!([0.0, 0.0, 1.25]));
        assert_eq!(serde_json::from_value::<BasePose>(v).unwrap(), base);
        let g = GraspPose {
            id: 2,
            priority: 1,
            symmetry: 3,
            robot: Numbers::new([1.0, 2.0, 3.0], &[1.0, 0.0, 0.0, 0.0]),
            approach: [0.0, 0.0, -1.0],
        };
        let v = serde_json::to_value(g).unwrap();
        assert_eq!(v["orientation"], json!([1.0, 0.0, 0.0, 0.0]));
        assert_eq!(v["approach"], json!([0.0, 0.0, -1.0]));
        assert_eq!(serde_json::from_value::<GraspPose>(v).unwrap(), g);
        assert_eq!(g.robot.slot(), [1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0]);
        let bad = json!({"R": [0, 0, 0, 0, 0, 0, 0, 0, 0], "t": [0, 0, 0], "position": [0, 0, 0], "orientation": [0, 0]});
        assert!(serde_json::from_value::<BasePose>(bad).is_err());
    }
}
