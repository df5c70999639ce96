//! The bridge over real Modbus/TCP (tokio-modbus's client on loopback) against an
//! in-process fake daemon behind the [`Daemon`] trait: a trigger through registers gives
//! the fake's result in the base frame, the heartbeat moves, a daemon outage shows
//! `fault` and recovers, bad requests get exception codes, and a client outside the
//! allow-list is refused.

use dcspose_bridge::config::Net;
use dcspose_bridge::convert::Converter;
use dcspose_bridge::link::{
    Daemon, DaemonConn, DaemonResult, Health, Instance, LinkError, Trigger,
};
use dcspose_bridge::registers::{self as reg, Registers, WordOrder};
use dcspose_bridge::server::{Bridge, Timing};
use dcspose_robot::{Pose, RobotConfig, RobotPoseConfig};
use glam::{DMat3, DVec3};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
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
        Ok(Health { fault: false })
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
            }],
        })
    }
}

/// Camera 1 m above the base looking down (eye-to-hand), KUKA ZYX degrees, mm.
fn robot() -> RobotConfig {
    RobotConfig {
        transform: RobotPoseConfig {
            position: [100.0, 200.0, 1000.0],
            orientation: vec![0.0, 0.0, 180.0],
        },
        ..RobotConfig::default()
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
        converter: Converter::new(parts, Some(&robot())).unwrap(),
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

async fn vision(ctx: &mut client::Context) -> Vec<u16> {
    ctx.read_holding_registers(reg::ACK, reg::SLOTS + 2 * reg::SLOT_LEN - reg::ACK)
        .await
        .unwrap()
        .unwrap()
}

fn at(v: &[u16], a: u16) -> u16 {
    v[(a - reg::ACK) as usize]
}

fn f32_at(v: &[u16], a: u16, order: WordOrder) -> f32 {
    let i = (a - reg::ACK) as usize;
    f32::from_bits(order.join([v[i], v[i + 1]]))
}

async fn wait_for(ctx: &mut client::Context, what: &str, f: impl Fn(&[u16]) -> bool) -> Vec<u16> {
    let t0 = Instant::now();
    loop {
        let v = vision(ctx).await;
        if f(&v) {
            return v;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "timed out waiting for {what}: {v:?}"
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trigger_through_registers_gives_the_base_frame_pose() {
    for order in [WordOrder::HighFirst, WordOrder::LowFirst] {
        let r = start(order, "127.0.0.1").await;
        let mut ctx = tcp::connect(r.addr).await.unwrap();
        wait_for(&mut ctx, "idle", |v| {
            at(v, reg::STATE) == reg::State::Idle as u16
        })
        .await;
        // Part 2 ("nut") in a box, then the counter.
        ctx.write_multiple_registers(reg::PART, &[2, 1, 10, 20, 30, 40])
            .await
            .unwrap()
            .unwrap();
        ctx.write_single_register(reg::CMD, 1)
            .await
            .unwrap()
            .unwrap();
        let v = wait_for(&mut ctx, "data ready", |v| at(v, reg::DATA_READY) == 1).await;
        assert_eq!(at(&v, reg::ACK), 1);
        assert_eq!(at(&v, reg::RESULT_CMD), 1);
        assert_eq!(at(&v, reg::STATUS), reg::Status::Ok as u16);
        assert_eq!(at(&v, reg::COUNT), 1);
        assert_eq!(at(&v, reg::FRAME), 1);
        assert_eq!(order.join([at(&v, reg::SEQ), at(&v, reg::SEQ + 1)]), 1);
        assert_eq!(at(&v, reg::SLOTS + reg::SLOT_PART), 2);
        assert_eq!(f32_at(&v, reg::SLOTS + reg::SLOT_SCORE, order), 0.75);
        // base = Rx(180) at (100, 200, 1000): camera (50, 0, 600) is base (150, 200, 400);
        // the rotation Rx(180) Rz(0.3 rad) is ZYX (A, B, C) = (-17.19, 0, 180).
        let want = [150.0, 200.0, 400.0, -0.3f32.to_degrees(), 0.0, 180.0];
        for (i, w) in want.iter().enumerate() {
            let got = f32_at(&v, reg::SLOTS + 2 * i as u16, order);
            assert!((got.abs() - w.abs()).abs() < 1e-3, "{i}: {got} vs {w}");
        }
        let t = r.fake.triggers.lock().unwrap().clone();
        assert_eq!(
            t,
            vec![Trigger {
                part: Some("nut".into()),
                roi: Some([10, 20, 30, 40])
            }]
        );
        // Part number 9 is not in the list: answered at once, nothing sent to the daemon.
        ctx.write_multiple_registers(reg::CMD, &[2, 9])
            .await
            .unwrap()
            .unwrap();
        let v = wait_for(&mut ctx, "second result", |v| at(v, reg::RESULT_CMD) == 2).await;
        assert_eq!(at(&v, reg::STATUS), reg::Status::Failed as u16);
        assert_eq!(at(&v, reg::REASON), reg::Reason::BadPartNumber as u16);
        assert_eq!(at(&v, reg::DATA_READY), 2);
        assert_eq!(r.fake.triggers.lock().unwrap().len(), 1);
        r.stop.cancel();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heartbeat_moves_and_an_outage_shows_fault_then_recovers() {
    let r = start(WordOrder::HighFirst, "127.0.0.0/8").await;
    let mut ctx = tcp::connect(r.addr).await.unwrap();
    let v = wait_for(&mut ctx, "idle", |v| {
        at(v, reg::STATE) == reg::State::Idle as u16
    })
    .await;
    let h = at(&v, reg::HEARTBEAT);
    wait_for(&mut ctx, "heartbeat", |v| at(v, reg::HEARTBEAT) != h).await;
    r.fake.down.store(true, Ordering::SeqCst);
    let v = wait_for(&mut ctx, "fault", |v| {
        at(v, reg::STATE) == reg::State::Fault as u16
    })
    .await;
    assert_eq!(at(&v, reg::FAULT), reg::Fault::DaemonUnreachable as u16);
    // A command now is answered at once with the reason.
    ctx.write_single_register(reg::CMD, 5)
        .await
        .unwrap()
        .unwrap();
    let v = wait_for(&mut ctx, "failed result", |v| at(v, reg::RESULT_CMD) == 5).await;
    assert_eq!(at(&v, reg::REASON), reg::Reason::DaemonUnreachable as u16);
    r.fake.down.store(false, Ordering::SeqCst);
    let v = wait_for(&mut ctx, "recovery", |v| {
        at(v, reg::STATE) == reg::State::Idle as u16
    })
    .await;
    assert_eq!(at(&v, reg::FAULT), 0);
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
