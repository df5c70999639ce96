//! Owns a result's robot frame: from the camera-frame pose of a found part, the
//! `[robot]` cell (dcspose-robot's [`Cell`]) and the trigger's flange pose, the object in
//! the robot base frame and its grasps as tool poses, in the robot's convention and
//! units (docs/robot.md); or the reason there is none (`no_flange`, `bad_flange`). The
//! controller calls [`locate`] once per pose result, and [`locate_instances`] for each
//! of its detect-mode instances, so the socket, the journal's in-memory history and the
//! Modbus bridge all see the same numbers.
//!
//! Nothing here allocates: the grasps are chosen over the part's symmetry set in place
//! and the best [`MAX_GRASPS`] kept in a fixed-capacity list.

use dcspose_config::robot::{convention_name, AngleUnit, HandEyeMode, LengthUnit};
use dcspose_protocol::robot::{
    BaseError, BasePose, Flange, GraspPose, Numbers, RobotFrame, RobotInfo, MAX_GRASPS,
};
use dcspose_robot::{Cell, Pose as Rigid};

use crate::result::{Instances, Pose};

/// The robot frame of a pose of `part` (`camera_from_object`) for a trigger with
/// `flange` (eye-in-hand cells need it; eye-to-hand cells ignore it).
pub fn locate(cell: &Cell, part: &str, camera: &Pose, flange: Option<&Flange>) -> RobotFrame {
    let base_from_flange = match (cell.mode, flange) {
        (HandEyeMode::EyeInHand, Some(f)) => match cell.from_robot(f.position, f.orientation()) {
            Ok(p) => Some(p),
            Err(_) => return RobotFrame::Unavailable(BaseError::BadFlange),
        },
        _ => None,
    };
    let Ok(base_from_camera) = cell.base_from_camera(base_from_flange.as_ref()) else {
        return RobotFrame::Unavailable(BaseError::NoFlange);
    };
    let camera = Rigid::from_bop(&camera.r.map(f64::from), &camera.t.map(f64::from));
    let base = base_from_camera.compose(&camera);
    // A flange far out of range (`[1e308, 1e308, 1e308]`) composes to a pose that is not
    // finite in single precision: no base pose (it would go out as `null`s), but why.
    let finite = |v: &[f64]| v.iter().all(|x| (*x as f32).is_finite());
    if !finite(&base.r_row_major()) || !finite(&base.t_array()) {
        return RobotFrame::Unavailable(BaseError::BadFlange);
    }
    // Best first: priority, then closeness to the reference (config order on ties).
    let mut best: heapless::Vec<(u32, f64, GraspPose), MAX_GRASPS> = heapless::Vec::new();
    for (priority, c) in cell.grasps(part, &base) {
        let angle = c.angle_to_reference_deg;
        let at = best
            .iter()
            .position(|(p, a, _)| (priority, angle) < (*p, *a))
            .unwrap_or(best.len());
        if at == MAX_GRASPS {
            continue;
        }
        if best.is_full() {
            best.pop();
        }
        let g = GraspPose {
            id: c.grasp as u16 + 1,
            priority,
            symmetry: c.symmetry as u16,
            robot: numbers(cell, &c.base_from_tool),
            approach: c.base_from_tool.r.z_axis.as_vec3().to_array(),
        };
        // Cannot fail: one place was made free above.
        let _ = best.insert(at, (priority, angle, g));
    }
    RobotFrame::Located {
        base: BasePose {
            pose: Pose {
                r: base.r_row_major().map(|v| v as f32),
                t: base.t_array().map(|v| v as f32),
            },
            robot: numbers(cell, &base),
        },
        grasps: best.into_iter().map(|(_, _, g)| g).collect(),
    }
}

/// Locates every instance of a detect-mode result (its own part and camera pose, the
/// same cell and `flange`) into its `robot`: cheap arithmetic per instance, no vision,
/// no allocation.
pub fn locate_instances(cell: &Cell, instances: &mut Instances, flange: Option<&Flange>) {
    for i in instances.iter_mut() {
        i.robot = Some(locate(cell, &i.part, &i.pose, flange));
    }
}

/// `p` in the robot's units and convention, single precision.
fn numbers(cell: &Cell, p: &Rigid) -> Numbers {
    let r = cell.to_robot(p);
    let o = r.orientation.map(|v| v as f32);
    Numbers::new(r.position.map(|v| v as f32), &o[..cell.convention.len()])
}

/// The cell's transform in the robot's numbers (what `status` shows of it).
fn transform(cell: &Cell) -> Option<Flange> {
    let t = cell.to_robot(&cell.transform);
    Flange::new(t.position, &t.orientation[..cell.convention.len()])
}

/// One line about the cell for the log: mode, convention, units and the transform.
pub fn describe(cell: &Cell) -> String {
    let i = info(cell);
    let t = match &i.transform {
        Some(t) => format!("{:?} {:?}", t.position, t.orientation()),
        None => "(not finite)".into(),
    };
    format!(
        "{} {}, {} {}, transform {t}, grasps for {} parts",
        i.mode,
        i.convention,
        i.length_unit,
        i.angle_unit,
        cell.parts.values().filter(|p| !p.grasps.is_empty()).count()
    )
}

/// What `status` reports about the cell.
pub fn info(cell: &Cell) -> RobotInfo {
    RobotInfo {
        mode: match cell.mode {
            HandEyeMode::EyeToHand => "eye-to-hand",
            HandEyeMode::EyeInHand => "eye-in-hand",
        }
        .into(),
        convention: convention_name(cell.convention).into(),
        length_unit: match cell.length_unit {
            LengthUnit::Mm => "mm",
            LengthUnit::M => "m",
        }
        .into(),
        angle_unit: match cell.angle_unit {
            AngleUnit::Deg => "deg",
            AngleUnit::Rad => "rad",
        }
        .into(),
        orientation_numbers: cell.convention.len() as u8,
        transform: transform(cell),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcspose_config::robot::{
        Convention, GraspConfig, RobotConfig, RobotPoseConfig, SymmetryConfig,
    };

    fn grasp(name: &str, priority: u32, x: f64) -> GraspConfig {
        GraspConfig {
            part: "p".into(),
            name: name.into(),
            priority,
            position: [x, 0.0, 10.0],
            approach: [0.0, 0.0, -1.0],
            closing: [1.0, 0.0, 0.0],
        }
    }

    /// Camera 1 m above the base origin looking down (x along the base's x, so the
    /// camera's y and z are the base's -y and -z); a part 800 mm in front of the camera.
    fn cell(mode: HandEyeMode, convention: Convention, grasps: Vec<GraspConfig>) -> Cell {
        let c = RobotConfig {
            mode,
            convention,
            transform: RobotPoseConfig {
                position: [0.0, 0.0, 1000.0],
                orientation: match convention {
                    Convention::Quaternion => vec![0.0, 1.0, 0.0, 0.0],
                    Convention::RotationVector | Convention::XyzFixed => vec![180.0, 0.0, 0.0],
                    Convention::Zyz => vec![0.0, 180.0, 180.0],
                    _ => vec![0.0, 0.0, 180.0],
                },
            },
            grasps,
            symmetries: vec![SymmetryConfig {
                part: "p".into(),
                axis: [0.0, 0.0, 1.0],
                point: [0.0; 3],
                fold: 2,
            }],
            ..RobotConfig::default()
        };
        Cell::from_config(&c).unwrap()
    }

    /// The part lying upside down under the camera (model z along the camera's z, i.e.
    /// down in the base), 800 mm away: its top grasps approach from below and are out of
    /// the 90-degree tilt, so the test part faces the camera with model z = camera -z.
    fn camera_pose(yaw_deg: f32) -> Pose {
        let (s, c) = yaw_deg.to_radians().sin_cos();
        // Rx(180) * Rz(yaw): model z -> camera -z (up in the base).
        Pose {
            r: [c, -s, 0.0, -s, -c, 0.0, 0.0, 0.0, -1.0],
            t: [100.0, 50.0, 800.0],
        }
    }

    #[test]
    fn eye_to_hand_gives_the_base_pose_in_each_convention() {
        for conv in [
            Convention::Zyx,
            Convention::XyzFixed,
            Convention::Zyz,
            Convention::RotationVector,
            Convention::Quaternion,
        ] {
            let cell = cell(HandEyeMode::EyeToHand, conv, vec![]);
            let RobotFrame::Located { base, grasps } = locate(&cell, "p", &camera_pose(30.0), None)
            else {
                panic!("{conv:?}: no base pose")
            };
            // Camera (100, 50, 800) is base (100, -50, 200).
            let t = base.pose.t;
            let near = |a: f32, b: f32| (a - b).abs() < 1e-3;
            assert!(near(t[0], 100.0) && near(t[1], -50.0), "{conv:?}: {t:?}");
            assert!((t[2] - 200.0).abs() < 1e-3, "{conv:?}: {t:?}");
            assert_eq!(base.robot.position, t, "mm: position is t");
            assert_eq!(base.robot.orientation().len(), conv.len());
            // The numbers read back to the same rotation.
            let back = cell
                .from_robot(
                    base.robot.position.map(f64::from),
                    &base
                        .robot
                        .orientation()
                        .iter()
                        .map(|v| *v as f64)
                        .collect::<Vec<_>>(),
                )
                .unwrap();
            let want = Rigid::from_bop(&base.pose.r.map(f64::from), &[0.0; 3]);
            assert!(dcspose_robot::angle_deg(&back, &want) < 1e-3, "{conv:?}");
            assert!(grasps.is_empty());
        }
    }

    #[test]
    fn grasps_are_priority_ordered_capped_and_take_the_closer_symmetry() {
        let many: Vec<GraspConfig> = (0..6)
            .map(|i| grasp(&format!("g{i}"), 5 - i as u32, i as f64))
            .collect();
        let cell = cell(HandEyeMode::EyeToHand, Convention::Zyx, many);
        // Yaw 170 in the camera is yaw 170 in the base: the 2-fold flip (350 = -10)
        // brings the tool within 10 degrees of the reference.
        let RobotFrame::Located { grasps, base } = locate(&cell, "p", &camera_pose(170.0), None)
        else {
            panic!("no base pose")
        };
        assert_eq!(grasps.len(), MAX_GRASPS);
        let ids: Vec<u16> = grasps.iter().map(|g| g.id).collect();
        // Priorities 5..0 for ids 1..6: the lowest four are ids 6, 5, 4, 3.
        assert_eq!(ids, [6, 5, 4, 3]);
        for g in &grasps {
            assert_eq!(g.symmetry, 1, "{g:?}");
            let a = g.approach;
            assert!((a[2] + 1.0).abs() < 1e-5, "approach down: {a:?}");
            // Grasp points are 10 mm above the part along its (upward) z.
            assert!((g.robot.position[2] - base.pose.t[2] - 10.0).abs() < 1e-3);
            // ZYX: C = 180 (tool down), A within 10 degrees of 0.
            let o = g.robot.orientation();
            assert!(
                o[0].abs() < 10.0 + 1e-3 && (o[2].abs() - 180.0).abs() < 1e-3,
                "{o:?}"
            );
        }
        // An unknown part has no grasps, and still a base pose.
        let RobotFrame::Located { grasps, .. } = locate(&cell, "q", &camera_pose(0.0), None) else {
            panic!()
        };
        assert!(grasps.is_empty());
    }

    #[test]
    fn eye_in_hand_needs_a_fitting_flange() {
        let cell = cell(HandEyeMode::EyeInHand, Convention::Zyx, vec![]);
        let pose = camera_pose(0.0);
        assert_eq!(
            locate(&cell, "p", &pose, None),
            RobotFrame::Unavailable(BaseError::NoFlange)
        );
        let four = Flange::new([0.0; 3], &[1.0, 0.0, 0.0, 0.0]).unwrap();
        assert_eq!(
            locate(&cell, "p", &pose, Some(&four)),
            RobotFrame::Unavailable(BaseError::BadFlange)
        );
        // Flange 300 mm up x: base_from_camera is the flange's pose times the transform.
        let f = Flange::new([300.0, 0.0, 0.0], &[0.0, 0.0, 0.0]).unwrap();
        let RobotFrame::Located { base, .. } = locate(&cell, "p", &pose, Some(&f)) else {
            panic!()
        };
        assert!((base.pose.t[0] - 400.0).abs() < 1e-3, "{:?}", base.pose.t);
        // Issue 19 (8): a flange of [1e308, 1e308, 1e308] gave `ok` with a base position
        // of nulls and no `base_error`.
        let far = Flange::new([1e308; 3], &[0.0, 0.0, 0.0]).unwrap();
        assert_eq!(
            locate(&cell, "p", &pose, Some(&far)),
            RobotFrame::Unavailable(BaseError::BadFlange)
        );
        let far32 = Flange::new([1e39, 0.0, 0.0], &[0.0, 0.0, 0.0]).unwrap();
        assert_eq!(
            locate(&cell, "p", &pose, Some(&far32)),
            RobotFrame::Unavailable(BaseError::BadFlange)
        );
        // A quaternion flange of the wrong norm for a quaternion cell.
        let q = cell_q();
        let bad = Flange::new([0.0; 3], &[2.0, 0.0, 0.0, 0.0]).unwrap();
        assert_eq!(
            locate(&q, "p", &pose, Some(&bad)),
            RobotFrame::Unavailable(BaseError::BadFlange)
        );
        assert_eq!(info(&q).orientation_numbers, 4);
        assert_eq!(info(&q).mode, "eye-in-hand");
        // status shows the transform in the robot's numbers (the quaternion of "down").
        let t = info(&q).transform.unwrap();
        assert_eq!(t.position, [0.0, 0.0, 1000.0]);
        let o = t.orientation();
        assert!(o.len() == 4 && (o[1].abs() - 1.0).abs() < 1e-9, "{o:?}");
        assert!(
            describe(&q).contains("eye-in-hand quaternion"),
            "{}",
            describe(&q)
        );
    }

    fn cell_q() -> Cell {
        cell(HandEyeMode::EyeInHand, Convention::Quaternion, vec![])
    }
}
