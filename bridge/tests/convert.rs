//! Commands to daemon triggers and daemon results to slots: part numbers, boxes, the
//! flange pose registers as the trigger's `flange` (counted by the daemon's convention),
//! and the daemon's own base pose and grasps copied into the slot.

use dcspose_bridge::convert::{camera_numbers, Converter};
use dcspose_bridge::link::{from_wire, DaemonResult, Instance, Trigger};
use dcspose_bridge::registers::{Command, Reason, Status};
use dcspose_protocol::result::{part_name, Instance as WireInstance, Pose as WirePose};
use dcspose_protocol::robot::Numbers;
use dcspose_protocol::{
    BaseError, BasePose, Flange, GraspPose, Outcome, PoseResult, RobotFrame, RobotInfo, Source,
    TriggerRequest,
};
use dcspose_robot::Pose;
use glam::{DMat3, DVec3};

fn cmd(part: u16, roi: Option<[u16; 4]>, flange: Option<[f32; 7]>) -> Command {
    Command {
        counter: 1,
        part,
        roi,
        flange,
    }
}

fn info(convention: &str, n: u8) -> RobotInfo {
    RobotInfo {
        mode: "eye-in-hand".into(),
        convention: convention.into(),
        length_unit: "mm".into(),
        angle_unit: "deg".into(),
        orientation_numbers: n,
        transform: None,
    }
}

fn conv() -> Converter {
    Converter::new(vec!["bolt".into(), "nut".into()])
}

#[test]
fn part_numbers_boxes_and_the_flange_pose() {
    let c = conv();
    let zyx = info("zyx", 3);
    let flange = [500.0, 0.0, 400.0, 0.0, 0.0, 180.0, 0.0];
    let t = c
        .prepare(&cmd(2, Some([1, 2, 3, 4]), Some(flange)), Some(&zyx))
        .unwrap();
    assert_eq!(
        t,
        Trigger {
            part: Some("nut".into()),
            roi: Some([1, 2, 3, 4]),
            flange: Flange::new([500.0, 0.0, 400.0], &[0.0, 0.0, 180.0]),
        }
    );
    // A quaternion cell takes all four orientation registers.
    let q = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    let t = c
        .prepare(&cmd(0, None, Some(q)), Some(&info("quaternion", 4)))
        .unwrap();
    assert_eq!(t.flange.unwrap().orientation(), &[1.0, 0.0, 0.0, 0.0]);
    // A daemon without [robot] gets no flange (it would ignore it).
    assert_eq!(
        c.prepare(&cmd(0, None, Some(flange)), None).unwrap().flange,
        None
    );
    assert_eq!(
        c.prepare(&cmd(3, None, Some(flange)), Some(&zyx)),
        Err(Reason::BadPartNumber)
    );
    assert_eq!(
        c.prepare(&cmd(0, Some([1, 2, 0, 4]), Some(flange)), Some(&zyx)),
        Err(Reason::BadBox)
    );
    let nan = [f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        c.prepare(&cmd(0, None, Some(nan)), Some(&zyx)),
        Err(Reason::BadFlangePose)
    );
}

fn result(robot: Option<RobotFrame>) -> DaemonResult {
    DaemonResult {
        seq: 9,
        status: "ok".into(),
        reason: None,
        instances: vec![Instance {
            part: Some("nut".into()),
            pose: Pose::new(
                DMat3::from_rotation_z(50f64.to_radians()),
                DVec3::new(1.0, 2.0, 300.0),
            ),
            score: 0.9,
            robot,
            visible: 0.93,
            pickable: true,
        }],
    }
}

#[test]
fn slots_carry_the_daemons_grasp_or_base_pose_or_the_camera_pose() {
    let c = conv();
    let base = BasePose {
        pose: WirePose::default(),
        robot: Numbers::new([500.0, 10.0, 95.0], &[-10.0, 0.0, 180.0]),
    };
    let grasp = GraspPose {
        id: 2,
        priority: 0,
        symmetry: 5,
        robot: Numbers::new([500.0, 10.0, 100.0], &[-10.0, 0.0, 180.0]),
        approach: [0.0, 0.0, -1.0],
    };
    let located = |grasps: &[GraspPose]| RobotFrame::Located {
        base,
        grasps: grasps.iter().copied().collect(),
    };
    let out = c.publish(&result(Some(located(&[grasp]))));
    assert_eq!(
        (out.seq, out.status, out.base_frame),
        (Some(9), Some(Status::Ok), true)
    );
    let s = out.slots[0];
    assert_eq!((s.part, s.grasp, s.score), (2, 2, 0.9));
    assert_eq!((s.pickable, s.visible), (true, 0.93), "the daemon's picks");
    assert_eq!(s.pose, [500.0, 10.0, 100.0, -10.0, 0.0, 180.0, 0.0]);
    // No grasp: the object's base pose, grasp number 0.
    let s = c.publish(&result(Some(located(&[])))).slots[0];
    assert_eq!((s.grasp, s.pose), (0, base.robot.slot()));
    // No [robot] on the daemon: the camera pose, mm and ZYX degrees, frame 0.
    let out = c.publish(&result(None));
    assert!(!out.base_frame);
    let [x, y, z, a, b, cc, _] = out.slots[0].pose;
    assert_eq!((x, y, z), (1.0, 2.0, 300.0));
    assert!(
        (a - 50.0).abs() < 1e-4 && b.abs() < 1e-4 && cc.abs() < 1e-4,
        "{a} {b} {cc}"
    );
    assert_eq!(
        out.slots[0].pose,
        camera_numbers(&result(None).instances[0].pose)
    );
    // No base pose: the command fails, with the daemon's reason, and no slot.
    for (e, want) in [
        (BaseError::NoFlange, Reason::NoFlangePose),
        (BaseError::BadFlange, Reason::BadFlangePose),
    ] {
        let out = c.publish(&result(Some(RobotFrame::Unavailable(e))));
        assert_eq!(
            (out.status, out.reason, out.slots.len(), out.base_frame),
            (Some(Status::Failed), Some(want), 0, false)
        );
    }
    // A failed result: no slots, the daemon's reason.
    let f = DaemonResult {
        seq: 10,
        status: "failed".into(),
        reason: Some("not_found".into()),
        instances: vec![],
    };
    let out = c.publish(&f);
    assert_eq!(
        (out.status, out.reason, out.slots.len()),
        (Some(Status::Failed), Some(Reason::NotFound), 0)
    );
}

/// A detect-mode result on the wire: instances at x = 10, 20, 30 mm (identity rotation),
/// the daemon's order, with the given picks; the top level is the first instance's.
fn detect_result(picks: &[(bool, f32)], robot: Option<RobotFrame>) -> PoseResult {
    let mut r = PoseResult::failed(
        4,
        0,
        Source::Socket,
        &TriggerRequest::default(),
        dcspose_protocol::Failure::NotFound,
    );
    let pose_at = |x: f32| WirePose {
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        t: [x, 5.0, 600.0],
    };
    for (k, &(pickable, visible)) in picks.iter().enumerate() {
        let inst = WireInstance {
            part: part_name(if k == 1 { "bolt" } else { "nut" }).unwrap(),
            pose: pose_at(10.0 * (k + 1) as f32),
            score: 0.9 - 0.1 * k as f32,
            match_score: 0.8,
            bbox: [0, 0, 10, 10],
            visible,
            pickable,
            robot: None,
        };
        r.instances.push(inst).unwrap();
    }
    let first = r.instances[0].clone();
    r.part = Some(first.part);
    r.outcome = Outcome::Pose {
        pose: first.pose,
        score: first.score,
        accepted: true,
    };
    r.robot = robot;
    r
}

#[test]
fn slots_follow_the_daemons_instance_order_with_their_picks() {
    let c = conv();
    let picks = [(false, 0.71), (true, 0.96), (true, 0.85)];
    // Camera frame (no [robot]): every instance, slot k = the daemon's instance k.
    let wire = detect_result(&picks, None);
    let out = c.publish(&from_wire(&wire));
    assert_eq!((out.status, out.base_frame), (Some(Status::Ok), false));
    assert_eq!(out.slots.len(), 3);
    for (k, (s, w)) in out.slots.iter().zip(&wire.instances).enumerate() {
        assert_eq!((s.pickable, s.visible), picks[k], "slot {k}");
        assert_eq!(s.pose[..3], w.pose.t, "slot {k}");
        assert_eq!(s.score, w.score, "slot {k}");
        let part = c.parts.iter().position(|p| p == w.part.as_str()).unwrap();
        assert_eq!(s.part as usize, part + 1, "slot {k}");
    }
    // The PLC's pick: the first pickable slot is the daemon's first pickable instance.
    assert_eq!(out.slots.iter().position(|s| s.pickable), Some(1));

    // Base frame, a daemon that locates every instance: slot k is instance k's own base
    // pose (or its first grasp's tool pose), with its picks.
    let frame_at = |x: f32, grasp: Option<u16>| RobotFrame::Located {
        base: BasePose {
            pose: WirePose::default(),
            robot: Numbers::new([x, 10.0, 95.0], &[-10.0, 0.0, 180.0]),
        },
        grasps: grasp
            .map(|id| GraspPose {
                id,
                robot: Numbers::new([x, 10.0, 80.0], &[90.0, 0.0, 180.0]),
                approach: [0.0, 0.0, -1.0],
                ..GraspPose::default()
            })
            .into_iter()
            .collect(),
    };
    let frames = [
        frame_at(500.0, None),
        frame_at(620.0, Some(2)),
        frame_at(710.0, None),
    ];
    let mut wire = detect_result(&picks, Some(frames[0].clone()));
    for (i, f) in wire.instances.iter_mut().zip(&frames) {
        i.robot = Some(f.clone());
    }
    let out = c.publish(&from_wire(&wire));
    assert_eq!((out.status, out.base_frame), (Some(Status::Ok), true));
    assert_eq!(out.slots.len(), 3);
    for (k, (s, f)) in out.slots.iter().zip(&frames).enumerate() {
        let RobotFrame::Located { base, grasps } = f else {
            unreachable!()
        };
        let (pose, grasp) = grasps
            .first()
            .map_or((base.robot.slot(), 0), |g| (g.robot.slot(), g.id));
        assert_eq!((s.pose, s.grasp), (pose, grasp), "slot {k}");
        assert_ne!(s.pose, camera_numbers(&from_wire(&wire).instances[k].pose));
        assert_eq!((s.pickable, s.visible), picks[k], "slot {k}");
        assert_eq!(s.score, wire.instances[k].score, "slot {k}");
    }
    // The PLC's pick: slot 1, the tool pose of instance 1's grasp 2.
    let pick = out.slots.iter().position(|s| s.pickable).unwrap();
    assert_eq!((pick, out.slots[pick].grasp), (1, 2));
    assert_eq!(out.slots[pick].pose[..3], [620.0, 10.0, 80.0]);
    // An eye-in-hand trigger without a flange: no instance has a base pose, so the
    // result fails with the reason and no slot holds a camera-frame pose.
    let mut no_flange = wire.clone();
    no_flange.robot = Some(RobotFrame::Unavailable(BaseError::NoFlange));
    for i in no_flange.instances.iter_mut() {
        i.robot = no_flange.robot.clone();
    }
    let out = c.publish(&from_wire(&no_flange));
    assert_eq!(
        (out.status, out.reason, out.slots.len()),
        (Some(Status::Failed), Some(Reason::NoFlangePose), 0)
    );

    // Base frame, an older daemon (a base pose for its first instance only, none per
    // instance): one slot, with that instance's picks (never a camera-frame pose under
    // frame 1).
    let base = BasePose {
        pose: WirePose::default(),
        robot: Numbers::new([500.0, 10.0, 95.0], &[-10.0, 0.0, 180.0]),
    };
    let located = RobotFrame::Located {
        base,
        grasps: Default::default(),
    };
    let out = c.publish(&from_wire(&detect_result(&picks, Some(located))));
    assert!(out.base_frame);
    assert_eq!(out.slots.len(), 1);
    let s = out.slots[0];
    assert_eq!(
        (s.pose, s.pickable, s.visible),
        (base.robot.slot(), false, 0.71)
    );

    // Segment mode (no instances): the top-level pose, not pickable, visible 0.
    let mut seg = detect_result(&picks, None);
    seg.instances.clear();
    let out = c.publish(&from_wire(&seg));
    assert_eq!(out.slots.len(), 1);
    assert_eq!((out.slots[0].pickable, out.slots[0].visible), (false, 0.0));
}
