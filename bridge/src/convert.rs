//! Owns the translation between register contents and daemon requests and results: a
//! PLC command becomes a daemon trigger (part number to name, box, and the flange pose
//! registers as the trigger's `flange`), and a daemon result becomes the registers'
//! slots. The base-frame pose and the grasps are the daemon's own (its `[robot]`
//! section; docs/robot.md): the bridge copies them, so registers and socket agree by
//! construction. Without a `[robot]` section the slots carry the camera-frame pose as
//! ZYX degrees and millimetres.

use crate::link::{DaemonResult, Trigger};
use crate::registers::{Command, Published, Reason, Slot, Status};
use dcspose_protocol::{BaseError, Flange, RobotFrame, RobotInfo};
use dcspose_robot::convention::{from_mm, orientation_of};
use dcspose_robot::{AngleUnit, Convention, LengthUnit};

/// The bridge's view of the cell: the part numbering.
#[derive(Clone, Debug, Default)]
pub struct Converter {
    /// Part number n is `parts[n - 1]`.
    pub parts: Vec<String>,
}

impl Converter {
    /// From the part list.
    pub fn new(parts: Vec<String>) -> Self {
        Self { parts }
    }

    /// The daemon trigger for a command, or the reason it is answered at once. `robot`
    /// is the daemon's cell as its last `status` said: it tells how many orientation
    /// numbers of the flange registers count (without one the flange is not sent).
    pub fn prepare(&self, cmd: &Command, robot: Option<&RobotInfo>) -> Result<Trigger, Reason> {
        let part = match cmd.part {
            0 => None,
            n => Some(
                self.parts
                    .get(n as usize - 1)
                    .cloned()
                    .ok_or(Reason::BadPartNumber)?,
            ),
        };
        if let Some([_, _, w, h]) = cmd.roi {
            if w == 0 || h == 0 {
                return Err(Reason::BadBox);
            }
        }
        let flange = match (&cmd.flange, robot) {
            (Some(f), Some(info)) => {
                let n = (info.orientation_numbers as usize).clamp(3, 4);
                let pos = [f[0], f[1], f[2]].map(f64::from);
                let o: [f64; 4] = [f[3], f[4], f[5], f[6]].map(f64::from);
                Some(Flange::new(pos, &o[..n]).ok_or(Reason::BadFlangePose)?)
            }
            _ => None,
        };
        Ok(Trigger {
            part,
            roi: cmd.roi.map(|b| b.map(u32::from)),
            flange,
        })
    }

    /// The registers' view of a daemon result: each slot the first grasp's tool pose
    /// (grasp number = its id) or, without grasps, the object's base pose; a result
    /// whose base pose the daemon could not give fails (`no_flange`, `bad_flange`), so
    /// the PLC never reads a camera-frame pose as a base-frame one.
    pub fn publish(&self, r: &DaemonResult) -> Published {
        let status = match r.status.as_str() {
            "ok" => Status::Ok,
            "ng" => Status::Ng,
            _ => Status::Failed,
        };
        let mut reason = (status == Status::Failed)
            .then(|| Reason::from_daemon(r.reason.as_deref().unwrap_or("")));
        let mut base_frame = false;
        let mut slots = Vec::with_capacity(r.instances.len());
        for inst in &r.instances {
            let (pose, grasp) = match &inst.robot {
                None => (camera_numbers(&inst.pose), 0),
                Some(RobotFrame::Located { base, grasps }) => {
                    base_frame = true;
                    match grasps.first() {
                        Some(g) => (g.robot.slot(), g.id),
                        None => (base.robot.slot(), 0),
                    }
                }
                Some(RobotFrame::Unavailable(e)) => {
                    reason = Some(match e {
                        BaseError::NoFlange => Reason::NoFlangePose,
                        BaseError::BadFlange => Reason::BadFlangePose,
                    });
                    slots.clear();
                    break;
                }
            };
            slots.push(Slot {
                pose,
                score: inst.score as f32,
                part: inst
                    .part
                    .as_ref()
                    .and_then(|n| self.parts.iter().position(|p| p == n))
                    .map_or(0, |i| i as u16 + 1),
                grasp,
                pickable: inst.pickable,
                visible: inst.visible,
            });
        }
        let status = if reason.is_some() {
            Status::Failed
        } else {
            status
        };
        Published {
            seq: Some(r.seq as u32),
            status: Some(status),
            reason,
            base_frame: base_frame && !slots.is_empty(),
            slots,
        }
    }
}

/// A camera-frame pose as slot numbers: mm and ZYX degrees (docs/modbus.md).
pub fn camera_numbers(p: &dcspose_robot::Pose) -> [f32; 7] {
    let t = from_mm(p.t, LengthUnit::Mm);
    let o = orientation_of(&p.r, Convention::Zyx, AngleUnit::Deg);
    [t[0], t[1], t[2], o[0], o[1], o[2], 0.0].map(|v| v as f32)
}
