//! Owns the result types every trigger ends in: [`PoseResult`] (sequence number, time,
//! part, box, outcome, per-stage timings), the failure reasons, and their JSON form
//! (docs/protocol.md "Result object"), both ways: the daemon writes it, clients read it.
//!
//! Every type here is fixed-size (`heapless` strings, arrays): results are built, journalled
//! and broadcast on the trigger-to-result path without allocating.

use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::robot::{serialize_frame, Flange, RobotFrame, WireFrame};

/// Longest part name, in bytes.
pub const PART_NAME_MAX: usize = 32;

/// A part (object) name, fixed capacity.
pub type PartName = heapless::String<PART_NAME_MAX>;

/// Makes a [`PartName`]; `None` if `s` is empty or longer than [`PART_NAME_MAX`] bytes.
pub fn part_name(s: &str) -> Option<PartName> {
    if s.is_empty() {
        return None;
    }
    PartName::try_from(s).ok()
}

/// A region of interest in pixels: `[x, y, w, h]`, top-left corner and size.
pub type RoiBox = [i32; 4];

/// Where a trigger came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The GPIO trigger input.
    Gpio,
    /// A `trigger` request on the PLC socket.
    Socket,
}

impl Source {
    /// Journal code.
    pub fn code(self) -> u8 {
        match self {
            Source::Gpio => 0,
            Source::Socket => 1,
        }
    }

    /// From a journal code.
    pub fn from_code(c: u8) -> Option<Self> {
        match c {
            0 => Some(Source::Gpio),
            1 => Some(Source::Socket),
            _ => None,
        }
    }
}

/// What one trigger asks for.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct TriggerRequest {
    /// The part to look for; `None`: the estimator's default (or all parts it knows).
    pub part: Option<PartName>,
    /// Where to look, in pixels; `None`: the estimator locates the part itself.
    pub roi: Option<RoiBox>,
    /// The robot's flange pose at the trigger (eye-in-hand cells need it for a base
    /// pose); `None` from GPIO and from triggers without one.
    pub flange: Option<Flange>,
}

/// Why a trigger produced no pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Failure {
    /// Rejected: the pipeline was busy and the one queue slot was taken.
    Busy,
    /// The camera gave no frame (timeout, device error).
    Camera,
    /// The requested part is not in the loaded banks.
    UnknownPart,
    /// The box lies outside the frame or is empty.
    BadBox,
    /// No part was found in the frame.
    NotFound,
    /// The estimator failed (model or bank error).
    Estimator,
    /// The daemon stopped before this trigger was processed.
    ShuttingDown,
    /// The estimator thread is gone (it panicked or was never started).
    PipelineDown,
    /// The daemon died (crash, `kill -9`, power loss) after numbering this trigger and
    /// before its result: found in the journal at the next start.
    Interrupted,
    /// Detect mode: nothing in the region of interest (no instance proposal at all);
    /// parts there, none acceptable, is `ng` with the instances listed.
    Empty,
}

impl Failure {
    /// All reasons, in journal-code order.
    pub const ALL: [Failure; 10] = [
        Failure::Busy,
        Failure::Camera,
        Failure::UnknownPart,
        Failure::BadBox,
        Failure::NotFound,
        Failure::Estimator,
        Failure::ShuttingDown,
        Failure::PipelineDown,
        Failure::Interrupted,
        Failure::Empty,
    ];

    /// Journal code (index in [`Failure::ALL`]).
    pub fn code(self) -> u8 {
        Self::ALL.iter().position(|f| *f == self).unwrap_or(0) as u8
    }

    /// From a journal code.
    pub fn from_code(c: u8) -> Option<Self> {
        Self::ALL.get(c as usize).copied()
    }
}

/// A pose estimate: `X_c = R X_m + t`, R row-major, t in millimetres.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Rotation, row-major.
    #[serde(rename = "R", serialize_with = "short_floats")]
    pub r: [f32; 9],
    /// Translation in millimetres.
    #[serde(serialize_with = "short_floats")]
    pub t: [f32; 3],
}

/// An `f32` as the `f64` with the same shortest decimal form (`0.9`, not
/// `0.8999999761581421`). Formats a string: socket side only, never on the pipeline.
pub fn short_float(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(x as f64)
}

fn short_floats<S: Serializer>(xs: &[f32], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(xs.iter().map(|x| short_float(*x)))
}

/// The most instances a result carries (`[pipeline] max-instances` is at most this).
pub const MAX_INSTANCES: usize = 8;

/// The instances of a result, ranked (best first).
pub type Instances = heapless::Vec<Instance, MAX_INSTANCES>;

/// One instance found by detect mode (JSON: `{part, pose {R, t}, score, match_score,
/// box, visible, pickable}`, with a `[robot]` section then `base, grasps, base_error` as
/// the result's own).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Instance {
    /// The part.
    pub part: PartName,
    /// Model-to-camera pose, as the top-level pose.
    pub pose: Pose,
    /// Confidence (render-and-compare, 0..1; calibrated where the part is): compared
    /// with `accept-score`.
    pub score: f32,
    /// The matched template's similarity (mean cosine).
    pub match_score: f32,
    /// The instance's box in pixels.
    pub bbox: RoiBox,
    /// Share of the part's surface facing the camera that the measurement shows (0..1;
    /// the rest is hidden behind something nearer or unmeasured).
    pub visible: f32,
    /// Accepted, mostly visible, and nothing measured above it along the camera's line of
    /// sight (docs/daemon.md "Picks"). Results of older daemons read as `false`.
    pub pickable: bool,
    /// With a `[robot]` section: this instance's pose in the robot base frame and its
    /// grasps, or why there is none (the first instance's is the result's `robot`).
    /// `None` without a `[robot]` section and in results of daemons older than it.
    pub robot: Option<RobotFrame>,
}

impl Serialize for Instance {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("part", self.part.as_str())?;
        m.serialize_entry("pose", &self.pose)?;
        m.serialize_entry("score", &short_float(self.score))?;
        m.serialize_entry("match_score", &short_float(self.match_score))?;
        m.serialize_entry("box", &self.bbox)?;
        m.serialize_entry("visible", &short_float(self.visible))?;
        m.serialize_entry("pickable", &self.pickable)?;
        serialize_frame(&mut m, self.robot.as_ref())?;
        m.end()
    }
}

#[derive(Deserialize)]
struct WireInstance {
    part: String,
    pose: Pose,
    score: f32,
    match_score: f32,
    #[serde(rename = "box")]
    bbox: RoiBox,
    #[serde(default)]
    visible: f32,
    #[serde(default)]
    pickable: bool,
    #[serde(flatten)]
    robot: WireFrame,
}

impl<'de> Deserialize<'de> for Instance {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let w = WireInstance::deserialize(d)?;
        Ok(Self {
            robot: w
                .robot
                .frame()
                .map_err(|e| D::Error::custom(format!("instance {:?}: {e}", w.part)))?,
            part: part_name(&w.part).ok_or_else(|| {
                D::Error::custom(format!(
                    "instance part {:?}: 1 to {PART_NAME_MAX} bytes",
                    w.part
                ))
            })?,
            pose: w.pose,
            score: w.score,
            match_score: w.match_score,
            bbox: w.bbox,
            visible: w.visible,
            pickable: w.pickable,
        })
    }
}

/// How a trigger ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outcome {
    /// A pose; `accepted` is `score >= min_score` (detect mode: the best instance's
    /// verification score `>= accept-score`); GPIO result-ok, else result-ng.
    Pose {
        /// The pose.
        pose: Pose,
        /// Match score.
        score: f32,
        /// Whether the score reached the acceptance threshold.
        accepted: bool,
    },
    /// No pose, and why.
    Failed(Failure),
}

impl Outcome {
    /// `"ok"`, `"ng"` or `"failed"`.
    pub fn status(&self) -> &'static str {
        match self {
            Outcome::Pose { accepted: true, .. } => "ok",
            Outcome::Pose {
                accepted: false, ..
            } => "ng",
            Outcome::Failed(_) => "failed",
        }
    }
}

/// Per-stage wall-clock timings in microseconds (JSON: `timings_us: {queued, capture,
/// estimate, total}`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Timings {
    /// Trigger accepted to capture start (time spent queued).
    #[serde(rename = "queued")]
    pub queued_us: u32,
    /// Frame grab.
    #[serde(rename = "capture")]
    pub capture_us: u32,
    /// Estimation (locate, crop, extract, match, pose).
    #[serde(rename = "estimate")]
    pub estimate_us: u32,
    /// Trigger accepted to result published.
    #[serde(rename = "total")]
    pub total_us: u32,
}

/// The one result every trigger gets.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseResult {
    /// Sequence number: strictly increasing, continues across restarts.
    pub seq: u64,
    /// When the trigger was accepted, Unix time in milliseconds.
    pub time_ms: u64,
    /// Where the trigger came from.
    pub source: Source,
    /// The part: found (on a pose), else requested.
    pub part: Option<PartName>,
    /// The requested box.
    pub roi: Option<RoiBox>,
    /// Pose or failure.
    pub outcome: Outcome,
    /// On a pose, with a `[robot]` section: the pose in the robot base frame and the
    /// grasps, or why there is none. `None` without a `[robot]` section, on failures, and
    /// for results read back from the journal (base poses are not journalled).
    pub robot: Option<RobotFrame>,
    /// Detect mode, on a pose: every instance found (at most `max-instances`), ranked;
    /// the first is the top-level pose, score and part. Empty in segment mode, on
    /// failures, and for results read back from the journal (instances are not
    /// journalled).
    pub instances: Instances,
    /// Timings.
    pub timings: Timings,
}

impl PoseResult {
    /// A failed result.
    pub fn failed(
        seq: u64,
        time_ms: u64,
        source: Source,
        req: &TriggerRequest,
        f: Failure,
    ) -> Self {
        Self {
            seq,
            time_ms,
            source,
            part: req.part.clone(),
            roi: req.roi,
            outcome: Outcome::Failed(f),
            robot: None,
            instances: Instances::new(),
            timings: Timings::default(),
        }
    }
}

/// JSON form (docs/protocol.md "Result object"): `seq, time_ms, source, part, box,
/// status, reason, pose {R, t}, score`, on a pose with a `[robot]` section `base,
/// grasps, base_error` (docs/protocol.md "Robot frame"), in detect mode `instances`, then
/// `timings_us`.
impl Serialize for PoseResult {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("seq", &self.seq)?;
        m.serialize_entry("time_ms", &self.time_ms)?;
        m.serialize_entry("source", &self.source)?;
        m.serialize_entry("part", &self.part.as_deref())?;
        m.serialize_entry("box", &self.roi)?;
        m.serialize_entry("status", self.outcome.status())?;
        match self.outcome {
            Outcome::Pose { pose, score, .. } => {
                m.serialize_entry("reason", &None::<Failure>)?;
                m.serialize_entry("pose", &pose)?;
                m.serialize_entry("score", &short_float(score))?;
                serialize_frame(&mut m, self.robot.as_ref())?;
                if !self.instances.is_empty() {
                    m.serialize_entry("instances", self.instances.as_slice())?;
                }
            }
            Outcome::Failed(f) => {
                m.serialize_entry("reason", &f)?;
                m.serialize_entry("pose", &None::<Pose>)?;
                m.serialize_entry("score", &None::<f32>)?;
            }
        }
        m.serialize_entry("timings_us", &self.timings)?;
        m.end()
    }
}

/// The JSON form as read back (clients): checked against itself on the way in.
#[derive(Deserialize)]
struct WireResult {
    seq: u64,
    time_ms: u64,
    source: Source,
    part: Option<String>,
    #[serde(rename = "box")]
    roi: Option<RoiBox>,
    status: String,
    reason: Option<Failure>,
    pose: Option<Pose>,
    score: Option<f32>,
    #[serde(flatten)]
    robot: WireFrame,
    #[serde(default)]
    instances: Vec<Instance>,
    #[serde(rename = "timings_us")]
    timings: Timings,
}

impl<'de> Deserialize<'de> for PoseResult {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let w = WireResult::deserialize(d)?;
        let part = match w.part {
            None => None,
            Some(p) => Some(part_name(&p).ok_or_else(|| {
                D::Error::custom(format!("part {p:?}: 1 to {PART_NAME_MAX} bytes"))
            })?),
        };
        let outcome = match (w.status.as_str(), w.reason, w.pose, w.score) {
            ("ok" | "ng", None, Some(pose), Some(score)) => Outcome::Pose {
                pose,
                score,
                accepted: w.status == "ok",
            },
            ("failed", Some(f), None, None) => Outcome::Failed(f),
            (s, ..) => {
                return Err(D::Error::custom(format!(
                    "result {}: status {s:?} does not match its reason, pose and score",
                    w.seq
                )))
            }
        };
        let robot = w
            .robot
            .frame()
            .map_err(|e| D::Error::custom(format!("result {}: {e}", w.seq)))?;
        if matches!(robot, Some(RobotFrame::Located { .. }))
            && !matches!(outcome, Outcome::Pose { .. })
        {
            return Err(D::Error::custom(format!(
                "result {}: a base pose on a failed result",
                w.seq
            )));
        }
        if w.instances.len() > MAX_INSTANCES
            || (!w.instances.is_empty() && !matches!(outcome, Outcome::Pose { .. }))
        {
            return Err(D::Error::custom(format!(
                "result {}: {} instances; at most {MAX_INSTANCES}, and only on a pose",
                w.seq,
                w.instances.len()
            )));
        }
        Ok(Self {
            seq: w.seq,
            time_ms: w.time_ms,
            source: w.source,
            part,
            roi: w.roi,
            outcome,
            robot,
            instances: w.instances.into_iter().collect(),
            timings: w.timings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{BaseError, BasePose, GraspPose, MAX_GRASPS};

    #[test]
    fn failure_codes_round_trip() {
        for f in Failure::ALL {
            assert_eq!(Failure::from_code(f.code()), Some(f));
        }
        assert_eq!(Failure::from_code(200), None);
    }

    #[test]
    fn part_name_rejects_empty_and_long() {
        assert!(part_name("").is_none());
        assert!(part_name(&"x".repeat(33)).is_none());
        assert_eq!(part_name("obj_05").unwrap().as_str(), "obj_05");
    }

    #[test]
    fn json_of_failed_result() {
        let req = TriggerRequest {
            part: part_name("a"),
            roi: Some([1, 2, 3, 4]),
            ..Default::default()
        };
        let r = PoseResult::failed(7, 99, Source::Socket, &req, Failure::Busy);
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["seq"], 7);
        assert_eq!(v["status"], "failed");
        assert_eq!(v["reason"], "busy");
        assert_eq!(v["box"], serde_json::json!([1, 2, 3, 4]));
        assert!(v["pose"].is_null());
        assert_eq!(
            v["timings_us"],
            serde_json::json!({"queued":0,"capture":0,"estimate":0,"total":0})
        );
    }

    #[test]
    fn floats_keep_their_short_form() {
        let pose = Pose {
            r: [0.9, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            t: [0.1, -2.5, 700.3],
        };
        let v = serde_json::to_value(pose).unwrap();
        assert_eq!(v["R"][0].as_f64(), Some(0.9));
        assert_eq!(v["t"], serde_json::json!([0.1, -2.5, 700.3]));
    }

    #[test]
    fn json_round_trips_and_inconsistent_results_are_refused() {
        let req = TriggerRequest {
            part: part_name("obj_05"),
            ..Default::default()
        };
        let mut r = PoseResult::failed(3, 99, Source::Gpio, &req, Failure::Camera);
        let back: PoseResult = serde_json::from_value(serde_json::to_value(&r).unwrap()).unwrap();
        assert_eq!(back, r);
        r.outcome = Outcome::Pose {
            pose: Pose {
                r: [1., 0., 0., 0., 1., 0., 0., 0., 1.],
                t: [0.5, 1.0, 600.0],
            },
            score: 0.75,
            accepted: false,
        };
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(serde_json::from_value::<PoseResult>(v.clone()).unwrap(), r);
        let mut bad = v;
        bad["status"] = "failed".into();
        let e = serde_json::from_value::<PoseResult>(bad).unwrap_err();
        assert!(e.to_string().contains("status"), "{e}");
    }

    #[test]
    fn instances_appear_on_poses_only_round_trip_and_are_bounded() {
        let req = TriggerRequest::default();
        let mut r = PoseResult::failed(5, 1, Source::Socket, &req, Failure::Empty);
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["reason"], "empty");
        assert!(v.get("instances").is_none(), "{v}");
        let inst = |part: &str, z: f32, score: f32| Instance {
            part: part_name(part).unwrap(),
            pose: Pose {
                r: [1., 0., 0., 0., 1., 0., 0., 0., 1.],
                t: [0.0, 0.0, z],
            },
            score,
            match_score: 0.7,
            bbox: [10, 20, 30, 40],
            visible: 0.9,
            pickable: z < 620.0,
            robot: None,
        };
        r.outcome = Outcome::Pose {
            pose: inst("a", 600.0, 0.4).pose,
            score: 0.4,
            accepted: false,
        };
        r.instances = [inst("a", 600.0, 0.4), inst("b", 650.0, 0.3)]
            .into_iter()
            .collect();
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["status"], "ng");
        assert_eq!(v["instances"][1]["part"], "b");
        assert_eq!(v["instances"][1]["score"].as_f64(), Some(0.3));
        assert_eq!(v["instances"][0]["match_score"].as_f64(), Some(0.7));
        assert_eq!(
            v["instances"][0]["box"],
            serde_json::json!([10, 20, 30, 40])
        );
        assert_eq!(
            v["instances"][1]["pose"]["t"],
            serde_json::json!([0.0, 0.0, 650.0])
        );
        assert_eq!(v["instances"][0]["pickable"], true);
        assert_eq!(v["instances"][1]["pickable"], false);
        assert_eq!(serde_json::from_value::<PoseResult>(v.clone()).unwrap(), r);
        // An older daemon's instance (no visible, no pickable) reads as not pickable.
        let mut older = v.clone();
        for i in older["instances"].as_array_mut().unwrap() {
            let o = i.as_object_mut().unwrap();
            o.remove("visible");
            o.remove("pickable");
        }
        let back = serde_json::from_value::<PoseResult>(older).unwrap();
        assert!(back
            .instances
            .iter()
            .all(|i| !i.pickable && i.visible == 0.0));
        // An older result (no instances) reads as none.
        let mut old = v.clone();
        old.as_object_mut().unwrap().remove("instances");
        assert!(serde_json::from_value::<PoseResult>(old)
            .unwrap()
            .instances
            .is_empty());
        // More than MAX_INSTANCES, or instances on a failure, are refused.
        let mut many = v.clone();
        many["instances"] = serde_json::Value::Array(vec![v["instances"][0].clone(); 9]);
        let e = serde_json::from_value::<PoseResult>(many).unwrap_err();
        assert!(e.to_string().contains("9 instances"), "{e}");
        let mut failed = serde_json::to_value(PoseResult::failed(
            6,
            1,
            Source::Socket,
            &req,
            Failure::NotFound,
        ))
        .unwrap();
        failed["instances"] = v["instances"].clone();
        assert!(serde_json::from_value::<PoseResult>(failed).is_err());
    }

    #[test]
    fn robot_fields_appear_on_poses_only_and_round_trip() {
        use crate::robot::Numbers;
        let req = TriggerRequest::default();
        let mut r = PoseResult::failed(4, 1, Source::Socket, &req, Failure::NotFound);
        // A failed result has no robot fields, whatever is set.
        r.robot = Some(RobotFrame::Unavailable(BaseError::NoFlange));
        let v = serde_json::to_value(&r).unwrap();
        assert!(
            v.get("base").is_none() && v.get("base_error").is_none(),
            "{v}"
        );
        r.outcome = Outcome::Pose {
            pose: Pose::default(),
            score: 0.9,
            accepted: true,
        };
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["base_error"], "no_flange");
        assert!(v["base"].is_null());
        assert_eq!(v["grasps"], serde_json::json!([]));
        assert_eq!(serde_json::from_value::<PoseResult>(v).unwrap(), r);
        let grasp = GraspPose {
            id: 1,
            robot: Numbers::new([1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]),
            approach: [0.0, 0.0, -1.0],
            ..GraspPose::default()
        };
        r.robot = Some(RobotFrame::Located {
            base: BasePose {
                pose: Pose::default(),
                robot: Numbers::new([4.0, 5.0, 6.0], &[1.0, 2.0, 3.0]),
            },
            grasps: [grasp].into_iter().collect(),
        });
        let v = serde_json::to_value(&r).unwrap();
        assert!(v["base_error"].is_null());
        assert_eq!(v["base"]["position"], serde_json::json!([4.0, 5.0, 6.0]));
        assert_eq!(v["grasps"][0]["id"], 1);
        assert_eq!(serde_json::from_value::<PoseResult>(v.clone()).unwrap(), r);
        // Without the new fields (an older daemon, or the journal): no robot frame.
        let mut old = v.clone();
        for k in ["base", "grasps", "base_error"] {
            old.as_object_mut().unwrap().remove(k);
        }
        assert_eq!(
            serde_json::from_value::<PoseResult>(old).unwrap().robot,
            None
        );
        // Contradictions are refused.
        let mut both = v;
        both["base_error"] = "no_flange".into();
        let e = serde_json::from_value::<PoseResult>(both).unwrap_err();
        assert!(e.to_string().contains("base_error"), "{e}");
    }

    #[test]
    fn instance_robot_frames_round_trip_and_older_instances_have_none() {
        use crate::robot::Numbers;
        let located = |x: f32| RobotFrame::Located {
            base: BasePose {
                pose: Pose {
                    r: [1., 0., 0., 0., 1., 0., 0., 0., 1.],
                    t: [x, 20.0, 30.0],
                },
                robot: Numbers::new([x, 20.0, 30.0], &[0.0, 0.0, 180.0]),
            },
            grasps: [GraspPose {
                id: 2,
                priority: 1,
                robot: Numbers::new([x, 20.0, 18.0], &[0.0, 0.0, 90.0]),
                approach: [0.0, 0.0, -1.0],
                ..GraspPose::default()
            }]
            .into_iter()
            .collect(),
        };
        let inst = |x: f32, robot| Instance {
            part: part_name("bracket").unwrap(),
            pose: Pose {
                r: [1., 0., 0., 0., 1., 0., 0., 0., 1.],
                t: [x, 0.0, 600.0],
            },
            score: 0.9,
            match_score: 0.7,
            bbox: [1, 2, 3, 4],
            visible: 0.95,
            pickable: true,
            robot,
        };
        let mut r = PoseResult::failed(
            8,
            1,
            Source::Socket,
            &TriggerRequest::default(),
            Failure::Empty,
        );
        r.outcome = Outcome::Pose {
            pose: inst(10.0, None).pose,
            score: 0.9,
            accepted: true,
        };
        r.robot = Some(located(110.0));
        r.instances = [
            inst(10.0, Some(located(110.0))),
            inst(-40.0, Some(located(60.0))),
            inst(5.0, Some(RobotFrame::Unavailable(BaseError::BadFlange))),
        ]
        .into_iter()
        .collect();
        let v = serde_json::to_value(&r).unwrap();
        let i = &v["instances"];
        assert_eq!(
            i[1]["base"]["t"],
            serde_json::json!([60.0, 20.0, 30.0]),
            "{v}"
        );
        assert_eq!(i[1]["base"]["position"][0].as_f64(), Some(60.0));
        assert_eq!(i[1]["grasps"][0]["id"], 2);
        assert!(i[1]["base_error"].is_null());
        assert_eq!(i[2]["base_error"], "bad_flange");
        assert!(i[2]["base"].is_null());
        assert_eq!(i[2]["grasps"], serde_json::json!([]));
        assert_eq!(serde_json::from_value::<PoseResult>(v.clone()).unwrap(), r);
        // Without an instance's fields (an older daemon): no robot frame there; the
        // result's own stays.
        let mut older = v.clone();
        for i in older["instances"].as_array_mut().unwrap() {
            for k in ["base", "grasps", "base_error"] {
                i.as_object_mut().unwrap().remove(k);
            }
        }
        let back = serde_json::from_value::<PoseResult>(older).unwrap();
        assert!(back.instances.iter().all(|i| i.robot.is_none()));
        assert_eq!(back.robot, r.robot);
        assert_eq!(back.instances[1].pose, r.instances[1].pose);
        // Without a [robot] section nothing is written per instance.
        r.instances[0].robot = None;
        let v0 = serde_json::to_value(&r.instances[0]).unwrap();
        assert!(
            v0.get("base").is_none() && v0.get("grasps").is_none(),
            "{v0}"
        );
        // Contradictions in an instance are refused, as in the result.
        let mut both = v.clone();
        both["instances"][1]["base_error"] = "no_flange".into();
        let e = serde_json::from_value::<PoseResult>(both).unwrap_err();
        assert!(e.to_string().contains("base_error"), "{e}");
        let mut many = v;
        let g = many["instances"][1]["grasps"][0].clone();
        many["instances"][1]["grasps"] = serde_json::Value::Array(vec![g; MAX_GRASPS + 1]);
        let e = serde_json::from_value::<PoseResult>(many).unwrap_err();
        assert!(e.to_string().contains("5 grasps"), "{e}");
    }
}
