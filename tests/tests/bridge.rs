//! dcspose-bridge end to end: a real Modbus/TCP client (tokio-modbus) against the real
//! bridge (in-process, speaking the real socket protocol) and the real `dcsposed`
//! process on a recorded frame (a replay camera), loopback only.
//!
//! The estimator: the real one (the tiny fixture model through ONNX Runtime) where the
//! library is present, else the daemon's `--fake-estimator` (identity rotation, the
//! box's centre, on the same recording); every test here runs with either, and says on
//! stderr which. `DCSPOSE_REQUIRE_ORT=1` (scripts/test.sh) makes a missing library a
//! failure, so CI always runs the real one.
//!
//! What they show: a trigger through registers gives, in the slot, exactly the numbers of
//! the socket's result for the same sequence number (the daemon's base pose or first
//! grasp), for every convention (ZYX, xyz-fixed, ZYZ, rotation vector in m and rad,
//! quaternion) and both word orders, eye-to-hand and eye-in-hand (the flange registers as
//! the trigger's `flange`; without them the command fails `no_flange` and the socket
//! says why); the heartbeat moves; a daemon restart shows `fault` then recovers by
//! itself; bad writes and addresses get exception codes; a client outside the allow-list
//! is refused.

use dcspose_bridge::client::{wait_until, Vision};
use dcspose_bridge::config::Net;
use dcspose_bridge::convert::Converter;
use dcspose_bridge::link::UnixDaemon;
use dcspose_bridge::registers::{self as reg, Registers, WordOrder};
use dcspose_bridge::server::{Bridge, Timing};
use dcspose_config::robot::{convention_name, Convention, HandEyeMode, RobotConfig};
use dcspose_protocol::{BaseError, PoseResult, RobotFrame};
use dcspose_robot::{angle_deg, distance_mm, pose_to_config, Cell, Pose};
use dcspose_robot::{AngleUnit, LengthUnit};
use dcspose_tests::{Setup, PART};
use dcspose_vision::image::BBox;
use glam::{DMat3, DVec3};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::task::JoinHandle;
use tokio_modbus::prelude::*;
use tokio_util::sync::CancellationToken;

/// The camera in the base frame (eye-to-hand) or on the flange (eye-in-hand): a generic
/// rotation (no gimbal lock), so that every convention has all its numbers in play.
fn camera_transform() -> Pose {
    let r = DMat3::from_rotation_z(1.4) * DMat3::from_rotation_y(0.1) * DMat3::from_rotation_x(3.1);
    Pose::new(r, DVec3::new(400.0, -100.0, 1200.0))
}

/// A `[robot]` section: `transform` written in the section's own convention and units.
fn robot(c: &RobotConfig, transform: &Pose, extra: &str) -> String {
    let t = pose_to_config(transform, c);
    let unit = |u: LengthUnit| if u == LengthUnit::M { "m" } else { "mm" };
    let angle = |u: AngleUnit| if u == AngleUnit::Rad { "rad" } else { "deg" };
    let mode = match c.mode {
        HandEyeMode::EyeToHand => "eye-to-hand",
        HandEyeMode::EyeInHand => "eye-in-hand",
    };
    format!(
        "[robot]\nmode = \"{mode}\"\nconvention = \"{}\"\nlength-unit = \"{}\"\n\
         angle-unit = \"{}\"\ntransform = {{ position = {:?}, orientation = {:?} }}\n{extra}",
        convention_name(c.convention),
        unit(c.length_unit),
        angle(c.angle_unit),
        t.position,
        t.orientation,
    )
}

/// Two grasps of the part (the top one first) and a 2-fold symmetry about its z.
const GRASPS: &str = "[[robot.grasps]]\npart = \"bracket\"\nname = \"top\"\npriority = 0\n\
    position = [0.0, 0.0, 10.0]\napproach = [0.0, 0.0, 1.0]\n\
    [[robot.grasps]]\npart = \"bracket\"\nname = \"side\"\npriority = 1\n\
    position = [20.0, 0.0, 0.0]\napproach = [-1.0, 0.0, 0.0]\nclosing = [0.0, 1.0, 0.0]\n\
    [[robot.symmetries]]\npart = \"bracket\"\naxis = [0.0, 0.0, 1.0]\nfold = 2\n";

/// Waits (60 s at most: a hang guard) until `f` holds on the vision block of a 1-slot
/// bridge.
async fn wait_for(
    ctx: &mut client::Context,
    order: WordOrder,
    what: &str,
    f: impl Fn(&Vision) -> bool,
) -> Vision {
    let (limit, poll) = (Duration::from_secs(60), Duration::from_millis(5));
    wait_until(ctx, 1, order, what, limit, poll, f)
        .await
        .unwrap()
}

struct BridgeTask {
    addr: SocketAddr,
    stop: CancellationToken,
    task: JoinHandle<std::io::Result<()>>,
}

impl BridgeTask {
    async fn stop(self) {
        self.stop.cancel();
        self.task.await.unwrap().unwrap();
    }
}

/// Starts the bridge (one slot, part 1 = the recording's part) on a free loopback port,
/// allowing `allow`.
async fn start_bridge(socket: &Path, order: WordOrder, allow: &str) -> BridgeTask {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let stop = CancellationToken::new();
    let bridge = Bridge {
        daemon: UnixDaemon {
            path: socket.to_path_buf(),
            reply_timeout: Duration::from_secs(10),
        },
        converter: Converter::new(vec![PART.into()]),
        regs: Arc::new(Mutex::new(Registers::new(1, order))),
        allow: vec![Net::parse(allow).unwrap()],
        max_clients: 2,
        timing: Timing {
            status_interval: Duration::from_millis(50),
            result_timeout: Duration::from_secs(30),
            reconnect_max: Duration::from_millis(200),
            heartbeat: Duration::from_millis(100),
        },
    };
    BridgeTask {
        addr,
        stop: stop.clone(),
        task: tokio::spawn(bridge.run(listener, stop)),
    }
}

/// Connects and waits until the bridge is idle (connected to the daemon).
async fn plc(b: &BridgeTask, order: WordOrder) -> client::Context {
    let mut ctx = tcp::connect(b.addr).await.unwrap();
    wait_for(&mut ctx, order, "idle", |v| {
        v.at(reg::STATE) == reg::State::Idle as u16
    })
    .await;
    ctx
}

/// One command in one write (counter, part 1, the box, the flange if given) and its
/// result's registers, once the bridge is no longer busy.
async fn command(
    ctx: &mut client::Context,
    order: WordOrder,
    counter: u16,
    b: BBox,
    flange: Option<[f32; 7]>,
) -> Vision {
    let mut w = vec![
        counter, 1, 1, b.x as u16, b.y as u16, b.w as u16, b.h as u16,
    ];
    w.push(flange.is_some() as u16);
    for v in flange.unwrap_or_default() {
        w.extend(order.split(v.to_bits()));
    }
    ctx.write_multiple_registers(reg::CMD, &w)
        .await
        .unwrap()
        .unwrap();
    // The result, then (as a PLC must before its next command) the end of the bridge's
    // busy state: it stays busy after publishing until the daemon has signalled the
    // result and takes triggers again, and a command before that is answered `busy`.
    let v = wait_for(ctx, order, "the result", |v| {
        v.at(reg::RESULT_CMD) == counter
    })
    .await;
    wait_for(ctx, order, "not busy", |v| {
        v.at(reg::STATE) != reg::State::Busy as u16
    })
    .await;
    v
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

/// The result's camera-frame pose.
fn camera_pose(r: &PoseResult) -> Pose {
    let dcspose_protocol::Outcome::Pose { pose, .. } = r.outcome else {
        panic!("no pose: {r:?}")
    };
    Pose::from_bop(&pose.r.map(f64::from), &pose.t.map(f64::from))
}

/// The slot equals the socket's result: status, sequence number, score, frame flag, the
/// first grasp's (else the base pose's) numbers bit for bit, and the first instance's
/// picks. Returns the base pose.
fn assert_slot_is_the_socket_result(v: &Vision, r: &PoseResult, what: &str) -> Pose {
    let dcspose_protocol::Outcome::Pose { score, .. } = r.outcome else {
        panic!("{what}: no pose: {r:?}")
    };
    assert_eq!(v.at(reg::STATUS), reg::Status::Ok as u16, "{what}: {r:?}");
    assert_eq!((v.u32_at(reg::SEQ) as u64, v.at(reg::COUNT)), (r.seq, 1));
    assert_eq!(v.f32_at(reg::SLOTS + reg::SLOT_SCORE), score, "{what}");
    let Some(RobotFrame::Located { base, grasps }) = &r.robot else {
        panic!("{what}: no base pose on the socket: {r:?}")
    };
    assert_eq!(v.at(reg::FRAME), 1, "{what}");
    let (want, id) = match grasps.first() {
        Some(g) => (g.robot.slot(), g.id),
        None => (base.robot.slot(), 0),
    };
    assert_eq!(v.at(reg::SLOTS + reg::SLOT_GRASP), id, "{what}");
    let got: Vec<f32> = (0..7).map(|i| v.pose_value(0, i)).collect();
    assert_eq!(got, want, "{what}: registers vs socket");
    // The picks of the daemon's first instance (none in segment mode: flags and visible 0).
    let first = r.instances.first();
    let flags = first.is_some_and(|i| i.pickable) as u16 * reg::FLAG_PICKABLE;
    let visible = first.map_or(0, |i| (i.visible * 1000.0).round() as u16);
    assert_eq!(
        (
            v.at(reg::SLOTS + reg::SLOT_FLAGS),
            v.at(reg::SLOTS + reg::SLOT_VISIBLE)
        ),
        (flags, visible),
        "{what}: picks"
    );
    Pose::from_bop(&base.pose.r.map(f64::from), &base.pose.t.map(f64::from))
}

/// `a` and `b` agree (f32 results: 0.01 mm, 0.01 degrees).
fn assert_near(a: &Pose, b: &Pose, what: &str) {
    let (d, r) = (distance_mm(a, b), angle_deg(a, b));
    assert!(d < 1e-2 && r < 1e-2, "{what}: {d} mm, {r} deg apart");
}

#[test]
fn registers_equal_the_socket_result_in_every_convention_and_word_order() {
    let s = Setup::new("registers_equal_the_socket_result");
    let orders = [WordOrder::HighFirst, WordOrder::LowFirst];
    let cases = [
        (Convention::Zyx, LengthUnit::Mm, AngleUnit::Deg, GRASPS),
        (Convention::XyzFixed, LengthUnit::Mm, AngleUnit::Deg, ""),
        (Convention::Zyz, LengthUnit::Mm, AngleUnit::Deg, ""),
        (
            Convention::RotationVector,
            LengthUnit::M,
            AngleUnit::Rad,
            "",
        ),
        (Convention::Quaternion, LengthUnit::Mm, AngleUnit::Deg, ""),
    ];
    let t0 = camera_transform();
    runtime().block_on(async {
        for (convention, length_unit, angle_unit, extra) in cases {
            let c = RobotConfig {
                convention,
                length_unit,
                angle_unit,
                ..RobotConfig::default()
            };
            let daemon = s.daemon(&robot(&c, &t0, extra));
            for (k, order) in orders.into_iter().enumerate() {
                let what = format!("{convention:?} {order:?}");
                let b = start_bridge(&s.socket, order, "127.0.0.1").await;
                let mut ctx = plc(&b, order).await;
                let v = command(&mut ctx, order, k as u16 + 1, s.bbox, None).await;
                let r = s.get(v.u32_at(reg::SEQ));
                let base = assert_slot_is_the_socket_result(&v, &r, &what);
                // The daemon's base pose is the transform times the camera pose.
                assert_near(&base, &t0.compose(&camera_pose(&r)), &what);
                // Its numbers read back, in this convention and these units, to it.
                let Some(RobotFrame::Located { base: wire, grasps }) = &r.robot else {
                    unreachable!()
                };
                let cell = Cell::from_config(&RobotConfig {
                    transform: pose_to_config(&t0, &c),
                    ..c.clone()
                })
                .unwrap();
                let o: Vec<f64> = wire.robot.orientation().iter().map(|x| *x as f64).collect();
                let back = cell
                    .from_robot(wire.robot.position.map(f64::from), &o)
                    .unwrap();
                assert_near(&back, &base, &format!("{what}: numbers"));
                assert_eq!(grasps.is_empty(), extra.is_empty(), "{what}: {grasps:?}");
                b.stop().await;
            }
            daemon.kill();
        }
    });
}

#[test]
fn eye_in_hand_takes_the_flange_registers_and_fails_without_them() {
    let s = Setup::new("eye_in_hand");
    let c = RobotConfig {
        mode: HandEyeMode::EyeInHand,
        convention: Convention::Zyz,
        ..RobotConfig::default()
    };
    // The camera 80 mm along the flange's z, turned; the flange where the PLC says.
    let flange_from_camera = Pose::new(DMat3::from_rotation_z(0.5), DVec3::new(0.0, 20.0, 80.0));
    let flange = [350.0f32, -120.5, 640.0, 30.0, 170.0, -45.0, 0.0];
    let _daemon = s.daemon(&robot(&c, &flange_from_camera, ""));
    runtime().block_on(async {
        for (k, order) in [WordOrder::LowFirst, WordOrder::HighFirst]
            .into_iter()
            .enumerate()
        {
            let what = format!("eye-in-hand {order:?}");
            let b = start_bridge(&s.socket, order, "127.0.0.1").await;
            let mut ctx = plc(&b, order).await;
            let v = command(&mut ctx, order, 2 * k as u16 + 1, s.bbox, Some(flange)).await;
            let r = s.get(v.u32_at(reg::SEQ));
            let base = assert_slot_is_the_socket_result(&v, &r, &what);
            let cell = Cell::from_config(&RobotConfig {
                transform: pose_to_config(&flange_from_camera, &c),
                ..c.clone()
            })
            .unwrap();
            let o = [flange[3], flange[4], flange[5]].map(f64::from);
            let base_from_flange = cell
                .from_robot([flange[0], flange[1], flange[2]].map(f64::from), &o)
                .unwrap();
            let want = base_from_flange
                .compose(&flange_from_camera)
                .compose(&camera_pose(&r));
            assert_near(&base, &want, &what);
            // Without the flange registers: failed no_flange in the registers; on the
            // socket the camera pose and the reason, never a base pose.
            let v = command(&mut ctx, order, 2 * k as u16 + 2, s.bbox, None).await;
            assert_eq!(
                (v.at(reg::STATUS), v.at(reg::REASON), v.at(reg::COUNT)),
                (
                    reg::Status::Failed as u16,
                    reg::Reason::NoFlangePose as u16,
                    0
                ),
                "{what}"
            );
            let r = s.get(v.u32_at(reg::SEQ));
            assert_eq!(r.outcome.status(), "ok", "{r:?}");
            assert_eq!(r.robot, Some(RobotFrame::Unavailable(BaseError::NoFlange)));
            b.stop().await;
        }
    });
}

#[test]
fn heartbeat_moves_and_a_daemon_restart_shows_fault_then_recovers() {
    let s = Setup::new("heartbeat_and_restart");
    let c = RobotConfig::default();
    let section = robot(&c, &camera_transform(), GRASPS);
    let mut daemon = Some(s.daemon(&section));
    runtime().block_on(async {
        let order = WordOrder::HighFirst;
        let b = start_bridge(&s.socket, order, "127.0.0.1").await;
        let mut ctx = plc(&b, order).await;
        let h = wait_for(&mut ctx, order, "idle", |_| true)
            .await
            .at(reg::HEARTBEAT);
        wait_for(&mut ctx, order, "heartbeat", |v| v.at(reg::HEARTBEAT) != h).await;
        // Kill the daemon: fault (unreachable) while it is gone, a command is answered
        // at once with the reason.
        daemon.take().unwrap().kill();
        let v = wait_for(&mut ctx, order, "fault", |v| {
            v.at(reg::STATE) == reg::State::Fault as u16
        })
        .await;
        assert_eq!(v.at(reg::FAULT), reg::Fault::DaemonUnreachable as u16);
        let v = command(&mut ctx, order, 1, s.bbox, None).await;
        assert_eq!(v.at(reg::REASON), reg::Reason::DaemonUnreachable as u16);
        // Start it again on the same socket: idle by itself, and it serves a trigger.
        daemon = Some(tokio::task::block_in_place(|| s.daemon(&section)));
        wait_for(&mut ctx, order, "recovery", |v| {
            v.at(reg::STATE) == reg::State::Idle as u16
        })
        .await;
        let v = command(&mut ctx, order, 2, s.bbox, None).await;
        let r = s.get(v.u32_at(reg::SEQ));
        assert_slot_is_the_socket_result(&v, &r, "after the restart");
        b.stop().await;
    });
    drop(daemon);
}

#[test]
fn bad_writes_and_addresses_get_exceptions_and_strangers_are_refused() {
    let s = Setup::new("exceptions_and_allow_list");
    let _daemon = s.daemon(&robot(&RobotConfig::default(), &camera_transform(), ""));
    runtime().block_on(async {
        let order = WordOrder::HighFirst;
        let b = start_bridge(&s.socket, order, "127.0.0.1").await;
        let mut ctx = plc(&b, order).await;
        let end = reg::SLOTS + reg::SLOT_LEN;
        for (addr, n) in [(reg::PLC_END, 1), (50, 2), (reg::ACK - 1, 2), (end - 1, 2)] {
            let e = ctx.read_holding_registers(addr, n).await.unwrap();
            assert_eq!(e, Err(ExceptionCode::IllegalDataAddress), "read {addr}+{n}");
        }
        let e = ctx.read_holding_registers(reg::ACK, 126).await.unwrap();
        assert_eq!(
            e,
            Err(ExceptionCode::IllegalDataValue),
            "read 126 registers"
        );
        for (addr, n) in [(reg::ACK, 1), (reg::PLC_END - 1, 2), (reg::STATE, 1)] {
            let e = ctx
                .write_multiple_registers(addr, &vec![1; n])
                .await
                .unwrap();
            assert_eq!(
                e,
                Err(ExceptionCode::IllegalDataAddress),
                "write {addr}+{n}"
            );
        }
        for (addr, v) in [(reg::BOX_VALID, 7), (reg::FLANGE_VALID, 2)] {
            let e = ctx.write_single_register(addr, v).await.unwrap();
            assert_eq!(e, Err(ExceptionCode::IllegalDataValue), "{addr} = {v}");
        }
        let e = ctx.read_coils(0, 1).await.unwrap();
        assert_eq!(e, Err(ExceptionCode::IllegalFunction));
        let e = ctx.write_single_coil(0, true).await.unwrap();
        assert_eq!(e, Err(ExceptionCode::IllegalFunction));
        // A refused write changed nothing: no command started, the box flag still 0.
        let plc_block = ctx
            .read_holding_registers(0, reg::PLC_END)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(plc_block, vec![0; reg::PLC_END as usize]);
        // A client from 127.0.0.2 (not in the allow-list) is closed at once.
        let sock = tokio::net::TcpSocket::new_v4().unwrap();
        sock.bind("127.0.0.2:0".parse().unwrap()).unwrap();
        let mut stranger = tcp::attach(sock.connect(b.addr).await.unwrap());
        let got = tokio::time::timeout(
            Duration::from_secs(10),
            stranger.read_holding_registers(reg::ACK, 1),
        )
        .await
        .expect("the bridge closes the connection at once");
        assert!(got.is_err(), "{got:?}");
        // The allowed client still measures.
        let v = command(&mut ctx, order, 1, s.bbox, None).await;
        let r = s.get(v.u32_at(reg::SEQ));
        assert_slot_is_the_socket_result(&v, &r, "after the bad requests");
        b.stop().await;
    });
}

/// Not a test: the latency table of docs/benchmarks.md ("dcspose-bridge"): the command
/// counter write to the data-ready change, through the real daemon with a `[robot]`
/// section (base pose and two grasps over a 2-fold symmetry). Run with
/// `cargo test --release -p dcspose-tests --test bridge -- --ignored --nocapture`.
#[test]
#[ignore]
fn bench_command_to_data_ready() {
    let s = Setup::new("bench");
    let _daemon = s.daemon(&robot(&RobotConfig::default(), &camera_transform(), GRASPS));
    runtime().block_on(async {
        let order = WordOrder::HighFirst;
        let b = start_bridge(&s.socket, order, "127.0.0.1").await;
        let mut ctx = plc(&b, order).await;
        let bench = dcspose_bridge::client::bench(&mut ctx, 200, 1, None)
            .await
            .unwrap();
        println!("{}", bench.table());
        b.stop().await;
    });
}
