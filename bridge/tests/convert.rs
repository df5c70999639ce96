//! Commands to daemon triggers and daemon results to slots: part numbers, boxes, the
//! eye-in-hand flange pose from the registers, and a symmetric part's grasp in the slot.

use dcspose_bridge::convert::Converter;
use dcspose_bridge::link::{DaemonResult, Instance, Trigger};
use dcspose_bridge::registers::{Command, Reason, Status};
use dcspose_config::robot::{GraspConfig, HandEyeMode, SymmetryConfig};
use dcspose_robot::{angle_deg, distance_mm, Pose, RobotConfig, RobotPoseConfig};
use glam::{DMat3, DVec3};

fn cmd(part: u16, roi: Option<[u16; 4]>, flange: Option<[f32; 7]>) -> Command {
    Command {
        counter: 1,
        part,
        roi,
        flange,
    }
}

fn eye_in_hand() -> RobotConfig {
    RobotConfig {
        mode: HandEyeMode::EyeInHand,
        // Camera 100 mm along the flange's z, same orientation.
        transform: RobotPoseConfig {
            position: [0.0, 0.0, 100.0],
            orientation: vec![0.0, 0.0, 0.0],
        },
        grasps: vec![GraspConfig {
            part: "nut".into(),
            name: "top".into(),
            priority: 0,
            position: [0.0, 0.0, 5.0],
            approach: [0.0, 0.0, 1.0],
            closing: [1.0, 0.0, 0.0],
        }],
        symmetries: vec![SymmetryConfig {
            part: "nut".into(),
            axis: [0.0, 0.0, 1.0],
            point: [0.0; 3],
            fold: 6,
        }],
        ..RobotConfig::default()
    }
}

#[test]
fn part_numbers_boxes_and_the_flange_pose() {
    let c = Converter::new(vec!["bolt".into(), "nut".into()], Some(&eye_in_hand())).unwrap();
    let flange = [500.0, 0.0, 400.0, 0.0, 0.0, 180.0, 0.0];
    let p = c
        .prepare(&cmd(2, Some([1, 2, 3, 4]), Some(flange)))
        .unwrap();
    assert_eq!(
        p.trigger,
        Trigger {
            part: Some("nut".into()),
            roi: Some([1, 2, 3, 4])
        }
    );
    // Flange Rx(180) at (500, 0, 400); the camera 100 mm along its z: 100 mm lower.
    let b = p.base_from_camera.unwrap();
    assert!(
        distance_mm(
            &b,
            &Pose::new(DMat3::IDENTITY, DVec3::new(500.0, 0.0, 300.0))
        ) < 1e-4
    );
    assert!(
        angle_deg(
            &b,
            &Pose::new(DMat3::from_rotation_x(std::f64::consts::PI), DVec3::ZERO)
        ) < 1e-4
    );
    assert_eq!(c.prepare(&cmd(0, None, None)), Err(Reason::NoFlangePose));
    assert_eq!(
        c.prepare(&cmd(3, None, Some(flange))),
        Err(Reason::BadPartNumber)
    );
    assert_eq!(
        c.prepare(&cmd(0, Some([1, 2, 0, 4]), Some(flange))),
        Err(Reason::BadBox)
    );
    let nan = [f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        c.prepare(&cmd(0, None, Some(nan))),
        Err(Reason::NoFlangePose)
    );
    // Without a [robot] section the pose stays in the camera frame.
    let plain = Converter::new(vec![], None).unwrap();
    assert_eq!(
        plain.prepare(&cmd(0, None, None)).unwrap().base_from_camera,
        None
    );
}

#[test]
fn a_symmetric_parts_slot_carries_the_grasp_closest_to_the_reference() {
    let c = Converter::new(vec!["bolt".into(), "nut".into()], Some(&eye_in_hand())).unwrap();
    let flange = [500.0, 0.0, 400.0, 0.0, 0.0, 180.0, 0.0];
    let p = c.prepare(&cmd(2, None, Some(flange))).unwrap();
    // The nut 300 mm in front of the camera, turned 50 degrees about its axis.
    let cam_obj = Pose::new(
        DMat3::from_rotation_z(50f64.to_radians()),
        DVec3::new(0.0, 0.0, 300.0),
    );
    let r = DaemonResult {
        seq: 9,
        status: "ok".into(),
        reason: None,
        instances: vec![Instance {
            part: Some("nut".into()),
            pose: cam_obj,
            score: 0.9,
        }],
    };
    let out = c.publish(&r, p.base_from_camera.as_ref());
    assert_eq!(
        (out.seq, out.status, out.base_frame),
        (9, Some(Status::Ok), true)
    );
    let s = out.slots[0];
    assert_eq!((s.part, s.grasp), (2, 1));
    // 6-fold: the wrist turns 50 - 60 = -10 degrees, not 50. Tool down is ZYX (A, 0, 180).
    let [_, _, z, a, b, cc, _] = s.pose;
    assert!((z - (300.0 - 300.0 - 5.0)).abs() < 1e-3, "{:?}", s.pose);
    assert!(
        b.abs() < 1e-3 && (cc.abs() - 180.0).abs() < 1e-3,
        "{:?}",
        s.pose
    );
    assert!(
        a.abs() < 10.0 + 1e-3 && a.abs() > 10.0 - 1e-3,
        "{:?}",
        s.pose
    );
    // A failed result: no slots, the daemon's reason.
    let f = DaemonResult {
        seq: 10,
        status: "failed".into(),
        reason: Some("not_found".into()),
        instances: vec![],
    };
    let out = c.publish(&f, None);
    assert_eq!(
        (out.status, out.reason, out.slots.len()),
        (Some(Status::Failed), Some(Reason::NotFound), 0)
    );
}
