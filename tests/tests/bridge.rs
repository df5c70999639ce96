//! dcspose-bridge end to end: a real Modbus/TCP client (tokio-modbus) against the real
//! bridge (in-process, speaking the real socket protocol) and the real `dcsposed`
//! process on a recorded frame. A trigger through registers gives the socket's result
//! in the robot base frame (ZYX degrees, both word orders); the heartbeat moves; a
//! daemon restart shows `fault` and then recovers. Needs the ONNX Runtime library
//! (skips without it, fails with `DCSPOSE_REQUIRE_ORT=1`).

use dcspose_bridge::client::{wait_until, Vision};
use dcspose_bridge::config::Net;
use dcspose_bridge::convert::Converter;
use dcspose_bridge::link::UnixDaemon;
use dcspose_bridge::registers::{self as reg, Registers, WordOrder};
use dcspose_bridge::server::{Bridge, Timing};
use dcspose_robot::{Cell, RobotConfig, RobotPoseConfig};
use dcspose_tests::{connect_blocking, pose_of, wait_idle_blocking, Fixture, Process, PART};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::task::JoinHandle;
use tokio_modbus::prelude::*;
use tokio_util::sync::CancellationToken;

fn robot() -> RobotConfig {
    RobotConfig {
        transform: RobotPoseConfig {
            position: [400.0, -100.0, 1200.0],
            orientation: vec![90.0, 0.0, 180.0],
        },
        ..RobotConfig::default()
    }
}

/// Waits (60 s at most) until `f` holds on the vision block of a 1-slot bridge.
async fn wait_for(
    ctx: &mut client::Context,
    order: WordOrder,
    what: &str,
    f: impl Fn(&Vision) -> bool,
) -> Vision {
    let (limit, poll) = (Duration::from_secs(60), Duration::from_millis(10));
    wait_until(ctx, 1, order, what, limit, poll, f)
        .await
        .unwrap()
}

/// Starts the bridge (one slot, part 1 = the fixture's part) on a free loopback port.
async fn start_bridge(
    socket: &Path,
    order: WordOrder,
) -> (
    SocketAddr,
    CancellationToken,
    JoinHandle<std::io::Result<()>>,
) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let stop = CancellationToken::new();
    let bridge = Bridge {
        daemon: UnixDaemon {
            path: socket.to_path_buf(),
            reply_timeout: Duration::from_secs(10),
        },
        converter: Converter::new(vec![PART.into()], Some(&robot())).unwrap(),
        regs: Arc::new(Mutex::new(Registers::new(1, order))),
        allow: vec![Net::parse("127.0.0.1").unwrap()],
        max_clients: 2,
        timing: Timing {
            status_interval: Duration::from_millis(50),
            result_timeout: Duration::from_secs(30),
            reconnect_max: Duration::from_millis(200),
            heartbeat: Duration::from_millis(100),
        },
    };
    (addr, stop.clone(), tokio::spawn(bridge.run(listener, stop)))
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

/// Not a test: the latency table of docs/benchmarks.md ("dcspose-bridge"). Run with
/// `cargo test --release -p dcspose-tests --test bridge -- --ignored --nocapture`.
#[test]
#[ignore]
fn bench_command_to_data_ready() {
    let Some(fx) = Fixture::new("") else { return };
    let dir = fx.dir.path();
    let _daemon = Process::spawn(&fx.config_path, dir, &dir.join("dcsposed.log"));
    let socket = fx.config.socket.path.clone();
    wait_idle_blocking(&socket);
    runtime().block_on(async {
        let (addr, stop, task) = start_bridge(&socket, WordOrder::HighFirst).await;
        let mut ctx = tcp::connect(addr).await.unwrap();
        let order = WordOrder::HighFirst;
        wait_for(&mut ctx, order, "idle", |v| {
            v.at(reg::STATE) == reg::State::Idle as u16
        })
        .await;
        let b = dcspose_bridge::client::bench(&mut ctx, 100, 1)
            .await
            .unwrap();
        println!("{}", b.table());
        stop.cancel();
        task.await.unwrap().unwrap();
    });
}

#[test]
fn modbus_trigger_result_heartbeat_and_daemon_restart() {
    let Some(fx) = Fixture::new("") else { return };
    let dir = fx.dir.path();
    let log = dir.join("dcsposed.log");
    let mut daemon = Some(Process::spawn(&fx.config_path, dir, &log));
    let socket = fx.config.socket.path.clone();
    wait_idle_blocking(&socket);
    runtime().block_on(async {
        for (round, order) in [WordOrder::HighFirst, WordOrder::LowFirst]
            .into_iter()
            .enumerate()
        {
            let (addr, stop, task) = start_bridge(&socket, order).await;
            let mut ctx = tcp::connect(addr).await.unwrap();
            let v = wait_for(&mut ctx, order, "idle", |v| {
                v.at(reg::STATE) == reg::State::Idle as u16
            })
            .await;
            let h = v.at(reg::HEARTBEAT);
            let b = fx.bbox;
            let (x, y, w, bh) = (b.x as u16, b.y as u16, b.w as u16, b.h as u16);
            ctx.write_multiple_registers(reg::CMD, &[1, 1, 1, x, y, w, bh])
                .await
                .unwrap()
                .unwrap();
            let v = wait_for(&mut ctx, order, "data ready", |v| {
                v.at(reg::DATA_READY) == 1
            })
            .await;
            assert_eq!(v.at(reg::STATUS), reg::Status::Ok as u16, "{v:?}");
            assert_eq!(
                (v.at(reg::ACK), v.at(reg::RESULT_CMD), v.at(reg::COUNT)),
                (1, 1, 1)
            );
            // The socket's result for that sequence number, converted here.
            let seq = v.u32_at(reg::SEQ);
            let got = tokio::task::block_in_place(|| connect_blocking(&socket).get(seq as u64));
            let result = &serde_json::to_value(got.unwrap().expect("the result is kept")).unwrap();
            fx.assert_truth(result, "via Modbus");
            let cell = Cell::from_config(&robot()).unwrap();
            let base = cell
                .base_from_camera(None)
                .unwrap()
                .compose(&pose_of(result));
            let want = cell.to_robot(&base);
            for (i, w) in want
                .position
                .iter()
                .chain(&want.orientation[..3])
                .enumerate()
            {
                let got = v.pose_value(0, i as u16) as f64;
                assert!(
                    (got - w).abs() < 1e-3 * w.abs().max(1.0),
                    "{i}: {got} vs {w}"
                );
            }
            wait_for(&mut ctx, order, "heartbeat", |v| v.at(reg::HEARTBEAT) != h).await;
            if round == 1 {
                // Daemon restart: fault while it is gone, idle again once it is back.
                daemon.take().unwrap().kill();
                let v = wait_for(&mut ctx, order, "fault", |v| {
                    v.at(reg::STATE) == reg::State::Fault as u16
                })
                .await;
                assert_eq!(v.at(reg::FAULT), reg::Fault::DaemonUnreachable as u16);
                daemon = Some(Process::spawn(&fx.config_path, dir, &log));
                wait_for(&mut ctx, order, "recovery", |v| {
                    v.at(reg::STATE) == reg::State::Idle as u16
                })
                .await;
                ctx.write_single_register(reg::CMD, 2)
                    .await
                    .unwrap()
                    .unwrap();
                let v = wait_for(&mut ctx, order, "result after restart", |v| {
                    v.at(reg::RESULT_CMD) == 2
                })
                .await;
                assert_eq!(v.at(reg::STATUS), reg::Status::Ok as u16, "{v:?}");
            }
            stop.cancel();
            task.await.unwrap().unwrap();
        }
    });
}
