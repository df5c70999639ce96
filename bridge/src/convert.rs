//! Owns the translation between register contents and daemon requests and results: a
//! PLC command becomes a daemon trigger (part number to name, box, flange pose), and a
//! daemon result becomes the registers' slots, with poses in the robot base frame, in
//! the robot's convention and units, and the grasp chosen for symmetric parts
//! (dcspose-robot does the geometry).

use crate::link::{DaemonResult, Trigger};
use crate::registers::{Command, Published, Reason, Slot, Status};
use dcspose_robot::{Cell, Pose, RobotConfig};

/// The bridge's view of the cell: part numbering and, if configured, the robot.
#[derive(Clone, Debug)]
pub struct Converter {
    /// Part number n is `parts[n - 1]`.
    pub parts: Vec<String>,
    /// The robot cell; `None`: poses stay in the camera frame.
    pub cell: Option<Cell>,
    /// Used for the numbers when there is no cell (ZYX degrees, mm).
    plain: Cell,
}

/// A command ready for the daemon.
#[derive(Clone, Debug, PartialEq)]
pub struct Prepared {
    /// The daemon trigger.
    pub trigger: Trigger,
    /// `base_from_camera` for this command (`None`: no robot cell).
    pub base_from_camera: Option<Pose>,
}

impl Converter {
    /// From the part list and an optional `[robot]` section.
    pub fn new(
        parts: Vec<String>,
        robot: Option<&RobotConfig>,
    ) -> Result<Self, dcspose_robot::RobotError> {
        let cell = robot.map(Cell::from_config).transpose()?;
        let plain = Cell::from_config(&RobotConfig {
            transform: dcspose_robot::RobotPoseConfig {
                position: [0.0; 3],
                orientation: vec![0.0; 3],
            },
            ..RobotConfig::default()
        })?;
        Ok(Self { parts, cell, plain })
    }

    /// The daemon trigger for a command, or the reason it is answered at once.
    pub fn prepare(&self, cmd: &Command) -> Result<Prepared, Reason> {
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
        let base_from_camera = match &self.cell {
            None => None,
            Some(cell) => {
                let flange = match &cmd.flange {
                    Some(f) => {
                        let n = cell.convention.len();
                        let pos = [f[0] as f64, f[1] as f64, f[2] as f64];
                        let o: Vec<f64> = f[3..3 + n].iter().map(|v| *v as f64).collect();
                        Some(cell.from_robot(pos, &o).map_err(|_| Reason::NoFlangePose)?)
                    }
                    None => None,
                };
                Some(
                    cell.base_from_camera(flange.as_ref())
                        .map_err(|_| Reason::NoFlangePose)?,
                )
            }
        };
        Ok(Prepared {
            trigger: Trigger {
                part,
                roi: cmd.roi.map(|b| b.map(u32::from)),
            },
            base_from_camera,
        })
    }

    /// The registers' view of a daemon result.
    pub fn publish(&self, r: &DaemonResult, base_from_camera: Option<&Pose>) -> Published {
        let status = match r.status.as_str() {
            "ok" => Status::Ok,
            "ng" => Status::Ng,
            _ => Status::Failed,
        };
        let reason = (status == Status::Failed)
            .then(|| Reason::from_daemon(r.reason.as_deref().unwrap_or("")));
        let numbers = self.cell.as_ref().unwrap_or(&self.plain);
        let slots = r
            .instances
            .iter()
            .map(|inst| {
                let mut pose = match base_from_camera {
                    Some(b) => b.compose(&inst.pose),
                    None => inst.pose,
                };
                let mut grasp = 0;
                if let (Some(cell), Some(part), Some(_)) =
                    (&self.cell, &inst.part, base_from_camera)
                {
                    if let Some(g) = cell.choose_grasp(part, &pose) {
                        pose = g.base_from_tool;
                        grasp = g.grasp as u16 + 1;
                    }
                }
                let p = numbers.to_robot(&pose);
                let mut v = [0f32; 7];
                for (d, s) in v.iter_mut().zip(p.position.iter().chain(&p.orientation)) {
                    *d = *s as f32;
                }
                Slot {
                    pose: v,
                    score: inst.score as f32,
                    part: inst
                        .part
                        .as_ref()
                        .and_then(|n| self.parts.iter().position(|p| p == n))
                        .map_or(0, |i| i as u16 + 1),
                    grasp,
                }
            })
            .collect();
        Published {
            seq: r.seq as u32,
            status: Some(status),
            reason,
            base_frame: base_from_camera.is_some(),
            slots,
        }
    }
}
