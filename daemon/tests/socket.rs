//! PLC socket integration tests: the daemon core over a real Unix socket in a temp dir, with
//! the fake camera and estimator and simulated GPIO.

mod common;

use std::time::Duration;

use common::{settings, start, start_with, Client};
use dcspose_hal::Signal;
use serde_json::{json, Value};

#[tokio::test]
async fn bad_requests_get_errors_while_a_subscriber_keeps_receiving() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = settings(dir.path());
    s.socket.max_line = 256;
    let h = start(&s, Duration::ZERO).await;
    let mut sub = Client::connect(&h.socket).await;
    let r = sub.call(r#"{"v":1,"id":1,"cmd":"subscribe"}"#).await;
    assert_eq!(
        (r["ok"].clone(), r["id"].clone(), r["next_seq"].clone()),
        (json!(true), json!(1), json!(0))
    );

    let mut bad = Client::connect(&h.socket).await;
    let cases: [(&[u8], &str); 5] = [
        (b"{this is not json\n", "bad_json"),
        (
            b"{\"v\":1,\"id\":9,\"cmd\":\"self_destruct\"}\n",
            "unknown_cmd",
        ),
        (b"{\"v\":7,\"cmd\":\"status\"}\n", "bad_version"),
        (b"{\"v\":1,\"cmd\":\"get\",\"seq\":-3}\n", "bad_request"),
        (b"{\"v\":1,\"cmd\":\"get\",\"seq\":12345}\n", "not_found"),
    ];
    for (line, code) in cases {
        bad.send_raw(line).await;
        let r = bad.recv().await;
        assert_eq!(r["ok"], false, "{r}");
        assert_eq!(r["error"]["code"], code, "{r}");
    }
    // An oversized line, sent in pieces: one error, the connection stays usable.
    let long = format!(r#"{{"v":1,"cmd":"status","pad":"{}"}}"#, "x".repeat(3000));
    bad.send_raw(&long.as_bytes()[..1000]).await;
    bad.send_raw(&long.as_bytes()[1000..]).await;
    bad.send_raw(b"\n").await;
    let r = bad.recv().await;
    assert_eq!(r["error"]["code"], "line_too_long", "{r}");
    assert!(
        r["error"]["message"].as_str().unwrap().contains("256"),
        "{r}"
    );
    let r = bad.call(r#"{"v":1,"id":"s","cmd":"status"}"#).await;
    assert_eq!(
        (r["ok"].clone(), r["id"].clone()),
        (json!(true), json!("s")),
        "{r}"
    );
    assert_eq!(r["status"]["phase"], "idle");

    // The subscriber got nothing from all that, and gets the result of a trigger.
    let t = bad
        .call(r#"{"v":1,"id":2,"cmd":"trigger","part":"obj_06","box":[100,200,40,60]}"#)
        .await;
    assert_eq!(t["seq"], 0, "{t}");
    let ev = sub.recv().await;
    assert_eq!(ev["event"], "result", "{ev}");
    let res = &ev["result"];
    assert_eq!(
        (
            res["seq"].clone(),
            res["status"].clone(),
            res["part"].clone()
        ),
        (json!(0), json!("ok"), json!("obj_06"))
    );
    assert_eq!(res["pose"]["t"], json!([120.0, 230.0, 501.0]));
    assert_eq!(res["pose"]["R"].as_array().unwrap().len(), 9);
    assert_eq!(res["box"], json!([100, 200, 40, 60]));
    h.running.stop().await;
}

#[tokio::test]
async fn trigger_wait_last_get_parts_and_failures() {
    let dir = tempfile::tempdir().unwrap();
    let h = start(&settings(dir.path()), Duration::ZERO).await;
    let mut c = Client::connect(&h.socket).await;
    let r = c.call(r#"{"v":1,"cmd":"parts"}"#).await;
    assert_eq!(r["parts"], json!(["obj_05", "obj_06"]));
    let r = c
        .call(r#"{"v":1,"id":1,"cmd":"trigger","wait":true}"#)
        .await;
    assert_eq!(
        (r["seq"].clone(), r["result"]["status"].clone()),
        (json!(0), json!("ok")),
        "{r}"
    );
    assert_eq!(r["result"]["part"], "obj_05");
    let r = c
        .call(r#"{"v":1,"cmd":"trigger","part":"nope","wait":true}"#)
        .await;
    assert_eq!(r["result"]["status"], "failed");
    assert_eq!(r["result"]["reason"], "unknown_part");
    let last = c.call(r#"{"v":1,"cmd":"last"}"#).await;
    assert_eq!(last["result"]["seq"], 1);
    let got = c.call(r#"{"v":1,"cmd":"get","seq":0}"#).await;
    assert_eq!(
        (
            got["result"]["seq"].clone(),
            got["result"]["status"].clone()
        ),
        (json!(0), json!("ok"))
    );
    // GPIO: one ok pulse, one ng pulse; busy is down again. (The second trigger may have
    // arrived during the first one's pulse, queued, so busy rose once or twice.)
    wait_idle(&mut c).await;
    assert_eq!(h.activations(Signal::Ok), 1);
    assert_eq!(h.activations(Signal::Ng), 1);
    assert!((1..=2).contains(&h.activations(Signal::Busy)));
    assert!(!h.active(Signal::Busy) && !h.active(Signal::Fault));
    h.running.stop().await;
}

async fn wait_idle(c: &mut Client) -> Value {
    for _ in 0..2000 {
        let r = c.call(r#"{"v":1,"cmd":"status"}"#).await;
        if r["status"]["phase"] == "idle" {
            return r;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    panic!("daemon never went idle");
}

#[tokio::test]
async fn busy_policy_queues_one_and_rejects_more() {
    let dir = tempfile::tempdir().unwrap();
    let h = start(&settings(dir.path()), Duration::from_millis(300)).await;
    let mut sub = Client::connect(&h.socket).await;
    sub.call(r#"{"v":1,"cmd":"subscribe"}"#).await;
    let mut c = Client::connect(&h.socket).await;
    let mut seqs = Vec::new();
    for _ in 0..4 {
        seqs.push(
            c.call(r#"{"v":1,"cmd":"trigger"}"#).await["seq"]
                .as_u64()
                .unwrap(),
        );
    }
    assert_eq!(seqs, [0, 1, 2, 3]);
    let mut results = Vec::new();
    while results.len() < 4 {
        let ev = sub.recv().await;
        results.push((
            ev["result"]["seq"].as_u64().unwrap(),
            ev["result"]["status"].clone(),
            ev["result"]["reason"].clone(),
        ));
    }
    results.sort_by_key(|r| r.0);
    assert_eq!(results[0].1, "ok");
    assert_eq!(
        results[1].1, "ok",
        "the queued trigger runs after the first"
    );
    assert_eq!(
        (results[2].1.clone(), results[2].2.clone()),
        (json!("failed"), json!("busy"))
    );
    assert_eq!(
        (results[3].1.clone(), results[3].2.clone()),
        (json!("failed"), json!("busy"))
    );
    let st = wait_idle(&mut c).await;
    assert_eq!(st["status"]["counters"]["busy"], 2);
    assert_eq!(st["status"]["counters"]["ok"], 2);
    assert_eq!(st["status"]["counters"]["triggers"], 4);
    h.running.stop().await;
}

#[tokio::test]
async fn gpio_triggers_get_results_too() {
    let dir = tempfile::tempdir().unwrap();
    let h = start(&settings(dir.path()), Duration::ZERO).await;
    let mut sub = Client::connect(&h.socket).await;
    sub.call(r#"{"v":1,"cmd":"subscribe"}"#).await;
    h.gpio.trigger();
    let ev = sub.recv().await;
    assert_eq!(ev["result"]["source"], "gpio");
    assert_eq!(ev["result"]["seq"], 0);
    h.running.stop().await;
}

/// The trigger thread's error branch (`daemon/src/daemon.rs`, `spawn_trigger_thread`): a
/// failing input (a character device gone away) is logged and read again after 500 ms,
/// never the end of the thread; the edge that came while it failed stays queued and is a
/// result once the input works again, and the socket answers meanwhile.
#[tokio::test]
async fn a_failing_trigger_input_is_read_again_and_its_edge_kept() {
    let dir = tempfile::tempdir().unwrap();
    let h = start(&settings(dir.path()), Duration::ZERO).await;
    let mut sub = Client::connect(&h.socket).await;
    sub.call(r#"{"v":1,"cmd":"subscribe"}"#).await;
    h.gpio.fail_input(Some(dcspose_hal::gpio::ErrorKind::Io));
    h.gpio.trigger();
    let queued = h.gpio.pending_events();
    assert!(queued >= 1);
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(
        h.gpio.pending_events(),
        queued,
        "nothing read while the input fails"
    );
    let mut c = Client::connect(&h.socket).await;
    let st = c.call(r#"{"v":1,"cmd":"status"}"#).await;
    assert_eq!(st["status"]["counters"]["triggers"], 0, "{st}");
    h.gpio.fail_input(None);
    let ev = sub.recv().await;
    assert_eq!(ev["result"]["source"], "gpio", "{ev}");
    assert_eq!(ev["result"]["seq"], 0);
    assert_eq!(h.gpio.pending_events(), 0);
    h.running.stop().await;
}

#[tokio::test]
async fn a_slow_subscriber_does_not_stall_others() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = settings(dir.path());
    s.socket.subscriber_queue = 8;
    s.socket.write_timeout = Duration::from_millis(200);
    s.pipeline.pulse = dcspose_daemon::settings::ResultPulse::both(Duration::ZERO);
    let h = start(&s, Duration::ZERO).await;
    // Subscribes, then never reads.
    let mut slow = Client::connect(&h.socket).await;
    slow.call(r#"{"v":1,"cmd":"subscribe"}"#).await;
    let mut fast = Client::connect(&h.socket).await;
    fast.call(r#"{"v":1,"cmd":"subscribe"}"#).await;
    let mut trig = Client::connect(&h.socket).await;
    // Enough results to fill any socket buffer (about 300 bytes each).
    let n = 3000u64;
    let mut next = 0u64;
    for i in 0..n {
        let r = trig.call(r#"{"v":1,"cmd":"trigger"}"#).await;
        assert_eq!(r["seq"], i);
        // Keep up with the fast subscriber as a PLC would.
        while next <= i {
            let ev = fast.recv().await;
            if ev["event"] == "result" {
                assert_eq!(
                    ev["result"]["seq"], next,
                    "fast subscriber sees every result in order"
                );
                next += 1;
            } else {
                panic!("fast subscriber lagged: {ev}");
            }
        }
    }
    // The slow one was skipped or dropped: it never sees all n results in order.
    let mut seen = 0u64;
    let mut skipped_or_dropped = false;
    while let Some(ev) = slow.recv_opt().await {
        if ev["event"] == "lagged" {
            skipped_or_dropped = true;
            break;
        }
        if ev["event"] == "result" {
            assert_eq!(ev["result"]["seq"], seen);
            seen += 1;
            if seen == n {
                break;
            }
        }
    }
    if seen < n {
        skipped_or_dropped = true;
    }
    assert!(
        skipped_or_dropped,
        "slow subscriber got all {n} results in order"
    );
    h.running.stop().await;
}

#[tokio::test]
async fn client_limit_rejects_extra_clients_with_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = settings(dir.path());
    s.socket.max_clients = 2;
    let h = start(&s, Duration::ZERO).await;
    let mut a = Client::connect(&h.socket).await;
    let mut b = Client::connect(&h.socket).await;
    assert_eq!(a.call(r#"{"v":1,"cmd":"status"}"#).await["ok"], true);
    assert_eq!(
        b.call(r#"{"v":1,"cmd":"status"}"#).await["status"]["clients"],
        2
    );
    let mut c = Client::connect(&h.socket).await;
    let r = c.recv().await;
    assert_eq!(r["error"]["code"], "too_many_clients", "{r}");
    assert!(c.recv_opt().await.is_none(), "rejected client is closed");
    drop(a);
    // The permit comes back once the server sees the close.
    let mut ok = false;
    for _ in 0..200 {
        let mut d = Client::connect(&h.socket).await;
        d.send(r#"{"v":1,"cmd":"status"}"#).await;
        if d.recv_opt().await.is_some_and(|r| r["ok"] == true) {
            ok = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(ok, "a slot frees when a client leaves");
    h.running.stop().await;
}

#[tokio::test(start_paused = true)]
async fn idle_connections_are_closed() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = settings(dir.path());
    s.socket.idle_timeout = Duration::from_secs(5); // below the harness's hang guard
    let h = start(&s, Duration::ZERO).await;
    let mut c = Client::connect(&h.socket).await;
    assert_eq!(c.call(r#"{"v":1,"cmd":"status"}"#).await["ok"], true);
    // Paused clock: the runtime jumps to the idle deadline once everything waits.
    let r = c.recv().await;
    assert_eq!(r["error"]["code"], "idle_timeout", "{r}");
    assert!(c.recv_opt().await.is_none());
    // (Subscribers too: regression::defect06. Only the socket is used here: the
    // estimator thread runs on real time.)
    h.running.stop().await;
}

#[tokio::test]
async fn results_survive_a_restart_and_numbering_continues() {
    let dir = tempfile::tempdir().unwrap();
    let s = settings(dir.path());
    let h = start(&s, Duration::ZERO).await;
    let mut c = Client::connect(&h.socket).await;
    for i in 0..3 {
        assert_eq!(
            c.call(r#"{"v":1,"cmd":"trigger","wait":true}"#).await["seq"],
            i
        );
    }
    let before = c.call(r#"{"v":1,"cmd":"get","seq":1}"#).await["result"].clone();
    drop(c);
    h.running.stop().await;
    assert!(!s.socket.path.exists(), "socket file removed on stop");

    let h = start(&s, Duration::ZERO).await;
    let mut c = Client::connect(&h.socket).await;
    let st = c.call(r#"{"v":1,"cmd":"status"}"#).await;
    assert_eq!(
        (
            st["status"]["next_seq"].clone(),
            st["status"]["last_seq"].clone()
        ),
        (json!(3), json!(2))
    );
    assert_eq!(
        c.call(r#"{"v":1,"cmd":"get","seq":1}"#).await["result"],
        before
    );
    assert_eq!(
        c.call(r#"{"v":1,"cmd":"trigger","wait":true}"#).await["seq"],
        3
    );
    h.running.stop().await;
}

#[tokio::test]
async fn stopping_fails_unfinished_triggers_as_shutting_down() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = settings(dir.path());
    s.pipeline.shutdown_grace = Duration::from_millis(100);
    let h = start(&s, Duration::from_millis(1500)).await;
    let mut c = Client::connect(&h.socket).await;
    c.call(r#"{"v":1,"cmd":"trigger"}"#).await; // runs (1.5 s)
    c.call(r#"{"v":1,"cmd":"trigger"}"#).await; // queued
    h.running.stop().await;
    let h = start(&s, Duration::ZERO).await;
    let mut c = Client::connect(&h.socket).await;
    for seq in [0, 1] {
        let r = c
            .call(&format!(r#"{{"v":1,"cmd":"get","seq":{seq}}}"#))
            .await;
        assert_eq!(r["result"]["reason"], "shutting_down", "{r}");
    }
    h.running.stop().await;
}

#[tokio::test]
async fn reload_replaces_banks_or_keeps_the_old_ones() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;
    let dir = tempfile::tempdir().unwrap();
    let calls = Arc::new(AtomicUsize::new(0));
    let c2 = calls.clone();
    let factory: dcspose_daemon::worker::EstimatorFactory<_> = Box::new(move || {
        let parts: &[&str] = match c2.fetch_add(1, Ordering::SeqCst) {
            0 => &["a"],
            1 => anyhow::bail!("bank file /banks/b.bank: bad magic"),
            _ => &["a", "b"],
        };
        Ok(Box::new(dcspose_daemon::fake::FakeEstimator::new(
            parts,
            Duration::ZERO,
            0.9,
        )) as _)
    });
    let h = start_with(&settings(dir.path()), factory).await;
    let mut c = Client::connect(&h.socket).await;
    let e = h.running.reload().await.unwrap_err();
    assert!(e.contains("bad magic"), "{e}");
    assert_eq!(
        c.call(r#"{"v":1,"cmd":"parts"}"#).await["parts"],
        json!(["a"])
    );
    assert_eq!(
        c.call(r#"{"v":1,"cmd":"trigger","part":"a","wait":true}"#)
            .await["result"]["status"],
        "ok"
    );
    h.running.reload().await.unwrap();
    assert_eq!(
        c.call(r#"{"v":1,"cmd":"parts"}"#).await["parts"],
        json!(["a", "b"])
    );
    assert_eq!(
        c.call(r#"{"v":1,"cmd":"trigger","part":"b","wait":true}"#)
            .await["result"]["status"],
        "ok"
    );
    h.running.stop().await;
}

/// An eye-to-hand cell: the camera 1 m above the base, looking down, `x` mm along x.
fn down_cell(x: f64) -> std::sync::Arc<dcspose_robot::Cell> {
    use dcspose_config::robot::{RobotConfig, RobotPoseConfig};
    let c = RobotConfig {
        transform: RobotPoseConfig {
            position: [x, 0.0, 1000.0],
            orientation: vec![0.0, 0.0, 180.0],
        },
        ..RobotConfig::default()
    };
    std::sync::Arc::new(dcspose_robot::Cell::from_config(&c).expect("a cell"))
}

/// A result's base `t` minus what `cell` makes of its camera pose (mm).
fn base_offset(r: &Value, cell: &dcspose_robot::Cell) -> [f64; 3] {
    let nums = |v: &Value| -> Vec<f64> {
        v.as_array()
            .unwrap_or_else(|| panic!("{r}"))
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let camera = dcspose_vision::Pose::from_bop(
        &nums(&r["pose"]["R"]).try_into().unwrap(),
        &nums(&r["pose"]["t"]).try_into().unwrap(),
    );
    let want = cell.transform.compose(&camera).t;
    let got = nums(&r["base"]["t"]);
    [got[0] - want.x, got[1] - want.y, got[2] - want.z]
}

#[tokio::test]
async fn a_reload_swaps_the_robot_cell_between_triggers_or_keeps_it_when_it_fails() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;
    let dir = tempfile::tempdir().unwrap();
    let mut s = settings(dir.path());
    let (old, new) = (down_cell(400.0), down_cell(425.0));
    s.pipeline.robot = Some(old.clone());
    // Estimates take 300 ms; the third build fails (a bank that does not load).
    let calls = Arc::new(AtomicUsize::new(0));
    let c2 = calls.clone();
    let factory: dcspose_daemon::worker::EstimatorFactory<_> = Box::new(move || {
        if c2.fetch_add(1, Ordering::SeqCst) == 2 {
            anyhow::bail!("bank file /banks/b.bank: bad magic");
        }
        Ok(Box::new(dcspose_daemon::fake::FakeEstimator::new(
            &["obj_05"],
            Duration::from_millis(300),
            0.9,
        )) as _)
    });
    let h = start_with(&s, factory).await;
    let mut c = Client::connect(&h.socket).await;
    let mut sub = Client::connect(&h.socket).await;
    assert_eq!(sub.call(r#"{"v":1,"cmd":"subscribe"}"#).await["ok"], true);
    let transform_x = |st: &Value| st["status"]["robot"]["transform"]["position"][0].clone();
    assert_eq!(
        transform_x(&c.call(r#"{"v":1,"cmd":"status"}"#).await),
        400.0
    );
    // Trigger 0 is running (numbered and handed to the estimator thread) when the reload
    // with the new cell comes: it finishes with the old cell, trigger 1 gets the new one.
    assert_eq!(c.call(r#"{"v":1,"cmd":"trigger"}"#).await["seq"], 0);
    h.running
        .reload_with_robot(Some(new.clone()))
        .await
        .unwrap();
    let first = sub.recv().await["result"].clone();
    assert_eq!(first["seq"], 0, "{first}");
    let second = c.call(r#"{"v":1,"cmd":"trigger","wait":true}"#).await["result"].clone();
    let near = |a: [f64; 3], b: [f64; 3]| (0..3).all(|i| (a[i] - b[i]).abs() < 1e-3);
    assert!(near(base_offset(&first, &old), [0.0; 3]), "{first}");
    assert!(
        near(base_offset(&second, &old), [25.0, 0.0, 0.0]),
        "{second}"
    );
    assert!(near(base_offset(&second, &new), [0.0; 3]), "{second}");
    assert_eq!(
        transform_x(&c.call(r#"{"v":1,"cmd":"status"}"#).await),
        425.0
    );
    // A reload whose estimator fails keeps the old estimator and the old cell.
    let e = h
        .running
        .reload_with_robot(Some(down_cell(999.0)))
        .await
        .unwrap_err();
    assert!(e.contains("bad magic"), "{e}");
    let third = c.call(r#"{"v":1,"cmd":"trigger","wait":true}"#).await["result"].clone();
    assert!(near(base_offset(&third, &new), [0.0; 3]), "{third}");
    assert_eq!(
        transform_x(&c.call(r#"{"v":1,"cmd":"status"}"#).await),
        425.0
    );
    // A reload to no [robot] section: results carry no base pose, status no cell.
    h.running.reload_with_robot(None).await.unwrap();
    let none = c.call(r#"{"v":1,"cmd":"trigger","wait":true}"#).await["result"].clone();
    assert_eq!(none["status"], "ok", "{none}");
    assert!(none.get("base").is_none(), "{none}");
    assert!(c.call(r#"{"v":1,"cmd":"status"}"#).await["status"]["robot"].is_null());
    h.running.stop().await;
}

/// A detect-mode stand-in: three instances of `obj_05` at fixed camera poses (the second
/// turned 90 degrees about the camera's z), ranked as listed.
struct Pile;

/// The camera poses [`Pile`] finds.
fn pile_poses() -> [dcspose_daemon::result::Pose; 3] {
    use dcspose_daemon::result::Pose;
    let id = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let turned = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    [
        Pose {
            r: id,
            t: [-80.0, 20.0, 650.0],
        },
        Pose {
            r: turned,
            t: [110.0, 40.0, 720.0],
        },
        Pose {
            r: id,
            t: [5.0, -60.0, 690.0],
        },
    ]
}

impl dcspose_daemon::worker::Estimator<dcspose_hal::RgbdFrame> for Pile {
    fn parts(&self) -> &[dcspose_daemon::result::PartName] {
        &[]
    }

    fn describe(&self) -> String {
        "pile of three".into()
    }

    fn estimate(
        &mut self,
        _: &dcspose_hal::RgbdFrame,
        _: &dcspose_daemon::result::TriggerRequest,
    ) -> Result<dcspose_daemon::result::PartPose, dcspose_daemon::result::Failure> {
        use dcspose_daemon::result::{part_name, Instance, PartPose};
        let part = part_name("obj_05").unwrap();
        let instances = pile_poses()
            .into_iter()
            .enumerate()
            .map(|(k, pose)| Instance {
                part: part.clone(),
                pose,
                score: 0.9 - 0.1 * k as f32,
                pickable: k != 0,
                ..Instance::default()
            })
            .collect();
        Ok(PartPose {
            part,
            pose: pile_poses()[0],
            score: 0.9,
            threshold: Some(0.5),
            instances,
        })
    }
}

/// Issue 18 item 5: with a `[robot]` section every instance of a detect-mode result
/// carries its own base pose (what `locate` gives for its camera pose, and the cell's
/// transform composed with it), the result's own being the first's; an eye-in-hand
/// trigger without a flange says `no_flange` for each.
#[tokio::test]
async fn every_instance_of_a_detect_result_is_located_in_the_base_frame() {
    use dcspose_config::robot::{HandEyeMode, RobotConfig, RobotPoseConfig};
    use dcspose_daemon::result::PoseResult;
    use dcspose_daemon::robot_frame::locate;
    use dcspose_protocol::{Flange, RobotFrame};
    let in_hand = std::sync::Arc::new(
        dcspose_robot::Cell::from_config(&RobotConfig {
            mode: HandEyeMode::EyeInHand,
            transform: RobotPoseConfig {
                position: [0.0, 30.0, 80.0],
                orientation: vec![90.0, 0.0, 0.0],
            },
            ..RobotConfig::default()
        })
        .expect("a cell"),
    );
    let flange = Flange::new([500.0, -100.0, 400.0], &[0.0, 0.0, 180.0]).unwrap();
    let cases = [
        (
            down_cell(400.0),
            r#"{"v":1,"cmd":"trigger","wait":true}"#.to_owned(),
            None,
        ),
        (
            in_hand.clone(),
            format!(
                r#"{{"v":1,"cmd":"trigger","wait":true,"flange":{}}}"#,
                flange.to_json()
            ),
            Some(flange),
        ),
        (
            in_hand,
            r#"{"v":1,"cmd":"trigger","wait":true}"#.to_owned(),
            None,
        ),
    ];
    for (cell, trigger, flange) in cases {
        let dir = tempfile::tempdir().unwrap();
        let mut s = settings(dir.path());
        s.pipeline.robot = Some(cell.clone());
        let factory: dcspose_daemon::worker::EstimatorFactory<_> =
            Box::new(|| Ok(Box::new(Pile) as _));
        let h = start_with(&s, factory).await;
        let mut c = Client::connect(&h.socket).await;
        let v = c.call(&trigger).await["result"].clone();
        let r: PoseResult =
            serde_json::from_value(v.clone()).unwrap_or_else(|e| panic!("{e}: {v}"));
        assert_eq!(r.instances.len(), 3, "{v}");
        let mut located = 0;
        for (k, (inst, camera)) in r.instances.iter().zip(pile_poses()).enumerate() {
            assert_eq!(inst.pose, camera, "{k}");
            let want = locate(&cell, "obj_05", &camera, flange.as_ref());
            assert_eq!(inst.robot.as_ref(), Some(&want), "instance {k}: {v}");
            if let Some(RobotFrame::Located { .. }) = &inst.robot {
                located += 1;
                if flange.is_none() {
                    // Eye-to-hand: the cell's transform composed with the camera pose.
                    let off = base_offset(&v["instances"][k], &cell);
                    assert!(off.iter().all(|d| d.abs() < 1e-3), "instance {k}: {off:?}");
                }
            } else {
                assert_eq!(v["instances"][k]["base_error"], "no_flange", "{v}");
            }
        }
        let in_hand_no_flange = cell.mode == HandEyeMode::EyeInHand && flange.is_none();
        assert_eq!(located, if in_hand_no_flange { 0 } else { 3 }, "{v}");
        if located > 0 {
            // The base poses differ: the result's own is the first instance's.
            assert_ne!(r.instances[0].robot, r.instances[1].robot);
        }
        assert_eq!(r.robot, r.instances[0].robot, "{v}");
        h.running.stop().await;
    }
}
