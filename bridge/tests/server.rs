//! The bridge over real Modbus/TCP (tokio-modbus's client on loopback) against an
//! in-process fake daemon behind the [`Daemon`] trait: a trigger through registers (with
//! the flange pose) gives the fake's base-frame grasp and its picks (flags, visible) in
//! the slot, the heartbeat moves, a daemon outage shows
//! `fault` and recovers, bad requests get exception codes, and a client outside the
//! allow-list is refused.

use dcspose_bridge::client::{wait_until, Vision};
use dcspose_bridge::config::Net;
use dcspose_bridge::convert::Converter;
use dcspose_bridge::link::{
    Daemon, DaemonConn, DaemonResult, Health, Instance, LinkError, Trigger,
};
use dcspose_bridge::registers::{self as reg, Registers, WordOrder};
use dcspose_bridge::server::{Bridge, Timing};
use dcspose_protocol::robot::Numbers;
use dcspose_protocol::{BasePose, Flange, GraspPose, RobotFrame, RobotInfo};
use dcspose_robot::Pose;
use glam::{DMat3, DVec3};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio_modbus::prelude::*;
use tokio_util::sync::CancellationToken;

#[derive(Clone, Default)]
struct Fake {
    down: Arc<AtomicBool>,
    seq: Arc<AtomicU64>,
    triggers: Arc<Mutex<Vec<Trigger>>>,
}

struct FakeConn(Fake);

impl Daemon for Fake {
    type Conn = FakeConn;
    async fn connect(&self) -> Result<FakeConn, LinkError> {
        if self.down.load(Ordering::SeqCst) {
            return Err(LinkError::Closed);
        }
        Ok(FakeConn(self.clone()))
    }
}

/// The fake's one answer: the part 50 mm right of and 600 mm in front of the camera.
fn camera_pose() -> Pose {
    Pose::new(DMat3::from_rotation_z(0.3), DVec3::new(50.0, 0.0, 600.0))
}

impl DaemonConn for FakeConn {
    async fn status(&mut self) -> Result<Health, LinkError> {
        if self.0.down.load(Ordering::SeqCst) {
            return Err(LinkError::Closed);
        }
        Ok(Health {
            fault: false,
            idle: true,
            robot: Some(RobotInfo {
                mode: "eye-in-hand".into(),
                convention: "zyx".into(),
                length_unit: "mm".into(),
                angle_unit: "deg".into(),
                orientation_numbers: 3,
                transform: None,
            }),
        })
    }
    async fn trigger(&mut self, t: &Trigger) -> Result<u64, LinkError> {
        self.0.triggers.lock().unwrap().push(t.clone());
        Ok(self.0.seq.fetch_add(1, Ordering::SeqCst) + 1)
    }
    async fn result(&mut self, seq: u64) -> Result<DaemonResult, LinkError> {
        tokio::time::sleep(Duration::from_millis(20)).await;
        Ok(DaemonResult {
            seq,
            status: "ok".into(),
            reason: None,
            instances: vec![Instance {
                part: Some("nut".into()),
                pose: camera_pose(),
                score: 0.75,
                robot: Some(RobotFrame::Located {
                    base: BasePose::default(),
                    grasps: [grasp()].into_iter().collect(),
                }),
                visible: PICK_VISIBLE,
                pickable: true,
            }],
        })
    }
}

/// The fake daemon's instance's visible share (it is pickable).
const PICK_VISIBLE: f32 = 0.873;

/// The fake daemon's grasp (its robot frame is the daemon's: the bridge copies it).
fn grasp() -> GraspPose {
    GraspPose {
        id: 1,
        priority: 0,
        symmetry: 0,
        robot: Numbers::new([150.0, 200.0, 400.0], &[-17.19, 0.0, 180.0]),
        approach: [0.0, 0.0, -1.0],
    }
}

struct Running {
    addr: SocketAddr,
    fake: Fake,
    stop: CancellationToken,
}

async fn start(order: WordOrder, allow: &str) -> Running {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let fake = Fake::default();
    let stop = CancellationToken::new();
    let parts = vec!["bolt".to_string(), "nut".to_string()];
    let bridge = Bridge {
        daemon: fake.clone(),
        converter: Converter::new(parts),
        regs: Arc::new(Mutex::new(Registers::new(2, order))),
        allow: vec![Net::parse(allow).unwrap()],
        max_clients: 2,
        timing: Timing {
            status_interval: Duration::from_millis(20),
            result_timeout: Duration::from_secs(5),
            reconnect_max: Duration::from_millis(50),
            heartbeat: Duration::from_millis(30),
        },
    };
    tokio::spawn(bridge.run(listener, stop.clone()));
    Running { addr, fake, stop }
}

/// Waits (5 s at most) until `f` holds on the vision block of a 2-slot bridge.
async fn wait_for(
    ctx: &mut client::Context,
    order: WordOrder,
    what: &str,
    f: impl Fn(&Vision) -> bool,
) -> Vision {
    let (limit, poll) = (Duration::from_secs(5), Duration::from_millis(5));
    wait_until(ctx, 2, order, what, limit, poll, f)
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trigger_through_registers_gives_the_daemons_base_frame_grasp() {
    for order in [WordOrder::HighFirst, WordOrder::LowFirst] {
        let r = start(order, "127.0.0.1").await;
        let mut ctx = tcp::connect(r.addr).await.unwrap();
        wait_for(&mut ctx, order, "idle", |v| {
            v.at(reg::STATE) == reg::State::Idle as u16
        })
        .await;
        // Part 2 ("nut") in a box and the flange pose, then the counter.
        ctx.write_multiple_registers(reg::PART, &[2, 1, 10, 20, 30, 40, 1])
            .await
            .unwrap()
            .unwrap();
        let flange: Vec<u16> = [500.0f32, -1.5, 300.0, 0.0, 90.0, 180.0, 0.0]
            .iter()
            .flat_map(|v| order.split(v.to_bits()))
            .collect();
        ctx.write_multiple_registers(reg::FLANGE, &flange)
            .await
            .unwrap()
            .unwrap();
        ctx.write_single_register(reg::CMD, 1)
            .await
            .unwrap()
            .unwrap();
        let v = wait_for(&mut ctx, order, "data ready", |v| {
            v.at(reg::DATA_READY) == 1
        })
        .await;
        assert_eq!(v.at(reg::ACK), 1);
        assert_eq!(v.at(reg::RESULT_CMD), 1);
        assert_eq!(v.at(reg::STATUS), reg::Status::Ok as u16);
        assert_eq!(v.at(reg::COUNT), 1);
        assert_eq!(v.at(reg::FRAME), 1);
        assert_eq!(v.u32_at(reg::SEQ), 1);
        assert_eq!(v.at(reg::SLOTS + reg::SLOT_PART), 2);
        assert_eq!(v.f32_at(reg::SLOTS + reg::SLOT_SCORE), 0.75);
        // The daemon's grasp, number for number.
        assert_eq!(v.at(reg::SLOTS + reg::SLOT_GRASP), 1);
        for (i, w) in grasp().robot.slot().iter().enumerate() {
            assert_eq!(v.pose_value(0, i as u16), *w, "{i}");
        }
        // Its picks: flags bit 0 set, the visible share per mille; the second slot empty.
        assert_eq!(v.at(reg::SLOTS + reg::SLOT_FLAGS), reg::FLAG_PICKABLE);
        assert_eq!(v.at(reg::SLOTS + reg::SLOT_VISIBLE), 873, "{PICK_VISIBLE}");
        let second = reg::SLOTS + reg::SLOT_LEN;
        assert_eq!(v.at(second + reg::SLOT_FLAGS), 0);
        assert_eq!(v.at(second + reg::SLOT_VISIBLE), 0);
        let t = r.fake.triggers.lock().unwrap().clone();
        assert_eq!(
            t,
            vec![Trigger {
                part: Some("nut".into()),
                roi: Some([10, 20, 30, 40]),
                flange: Flange::new([500.0, -1.5, 300.0], &[0.0, 90.0, 180.0]),
            }]
        );
        // Part number 9 is not in the list: answered at once, nothing sent to the daemon.
        ctx.write_multiple_registers(reg::CMD, &[2, 9])
            .await
            .unwrap()
            .unwrap();
        let v = wait_for(&mut ctx, order, "second result", |v| {
            v.at(reg::RESULT_CMD) == 2
        })
        .await;
        assert_eq!(v.at(reg::STATUS), reg::Status::Failed as u16);
        assert_eq!(v.at(reg::REASON), reg::Reason::BadPartNumber as u16);
        assert_eq!(v.at(reg::DATA_READY), 2);
        assert_eq!(r.fake.triggers.lock().unwrap().len(), 1);
        r.stop.cancel();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heartbeat_moves_and_an_outage_shows_fault_then_recovers() {
    let r = start(WordOrder::HighFirst, "127.0.0.0/8").await;
    let mut ctx = tcp::connect(r.addr).await.unwrap();
    let v = wait_for(&mut ctx, WordOrder::HighFirst, "idle", |v| {
        v.at(reg::STATE) == reg::State::Idle as u16
    })
    .await;
    let h = v.at(reg::HEARTBEAT);
    wait_for(&mut ctx, WordOrder::HighFirst, "heartbeat", |v| {
        v.at(reg::HEARTBEAT) != h
    })
    .await;
    r.fake.down.store(true, Ordering::SeqCst);
    let v = wait_for(&mut ctx, WordOrder::HighFirst, "fault", |v| {
        v.at(reg::STATE) == reg::State::Fault as u16
    })
    .await;
    assert_eq!(v.at(reg::FAULT), reg::Fault::DaemonUnreachable as u16);
    // A command now is answered at once with the reason.
    ctx.write_single_register(reg::CMD, 5)
        .await
        .unwrap()
        .unwrap();
    let v = wait_for(&mut ctx, WordOrder::HighFirst, "failed result", |v| {
        v.at(reg::RESULT_CMD) == 5
    })
    .await;
    assert_eq!(v.at(reg::REASON), reg::Reason::DaemonUnreachable as u16);
    r.fake.down.store(false, Ordering::SeqCst);
    let v = wait_for(&mut ctx, WordOrder::HighFirst, "recovery", |v| {
        v.at(reg::STATE) == reg::State::Idle as u16
    })
    .await;
    assert_eq!(v.at(reg::FAULT), 0);
    r.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_requests_get_exception_codes() {
    let r = start(WordOrder::HighFirst, "127.0.0.1").await;
    let mut ctx = tcp::connect(r.addr).await.unwrap();
    let e = ctx.read_holding_registers(50, 2).await.unwrap();
    assert_eq!(e, Err(ExceptionCode::IllegalDataAddress));
    let e = ctx.write_single_register(reg::ACK, 1).await.unwrap();
    assert_eq!(e, Err(ExceptionCode::IllegalDataAddress));
    let e = ctx.write_single_register(reg::BOX_VALID, 7).await.unwrap();
    assert_eq!(e, Err(ExceptionCode::IllegalDataValue));
    let e = ctx.read_coils(0, 1).await.unwrap();
    assert_eq!(e, Err(ExceptionCode::IllegalFunction));
    // Input registers read the same map.
    let a = ctx
        .read_input_registers(reg::STATE, 1)
        .await
        .unwrap()
        .unwrap();
    let b = ctx
        .read_holding_registers(reg::STATE, 1)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(a, b);
    r.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_outside_the_allow_list_is_refused() {
    let r = start(WordOrder::HighFirst, "127.0.0.1").await;
    let sock = tokio::net::TcpSocket::new_v4().unwrap();
    sock.bind("127.0.0.2:0".parse().unwrap()).unwrap();
    let stream = sock.connect(r.addr).await.unwrap();
    let mut ctx = tcp::attach(stream);
    let got = tokio::time::timeout(
        Duration::from_secs(5),
        ctx.read_holding_registers(reg::ACK, 1),
    )
    .await
    .expect("the bridge closes the connection at once");
    assert!(got.is_err(), "{got:?}");
    // The allowed address still works.
    let mut ok = tcp::connect(r.addr).await.unwrap();
    assert!(ok
        .read_holding_registers(reg::ACK, 1)
        .await
        .unwrap()
        .is_ok());
    r.stop.cancel();
}
