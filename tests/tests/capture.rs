//! Failure captures end to end with the real engine (docs/captures.md): the harness's
//! recording (a catalogue part on a black board) and bank, the crop-match-pose engine
//! behind the daemon, hal's replay camera and simulated GPIO. With `min-score = 0.99` the
//! recording's pose is `ng`; its capture, replayed by a second daemon through the replay
//! camera, gives the same result. Skips (with a note) without an ONNX Runtime library.

use std::time::Duration;

use dcspose_hal::camera::replay::{ReplayCamera, ReplaySettings};
use dcspose_tests::{pose_of, start, Client, Fixture};
use dcspose_vision::geometry::rotation_angle_deg;

/// The status counters once `captures_written` reaches `n` (hang guard only).
async fn written(c: &mut Client, n: u64) -> serde_json::Value {
    for _ in 0..2000 {
        let st = c.call(r#"{"v":1,"cmd":"status"}"#).await;
        let k = st["status"]["counters"].clone();
        if k["captures_written"].as_u64() >= Some(n) {
            return k;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    panic!("no capture written");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_ng_pose_is_captured_and_its_capture_replays_through_the_engine_to_the_same_result() {
    let extra = "[capture]\nenabled = true\ndir = \"captures\"\n[pipeline]\nmin-score = 0.99";
    let Some(fx) = Fixture::new(extra) else {
        return;
    };
    let h = start(&fx.settings(), fx.replay(), &fx.config).await;
    let mut sub = Client::subscriber(&h.socket).await;
    h.gpio.trigger();
    let first = sub.next_result().await;
    assert_eq!(first["status"], "ng", "{first}");
    // The pose is the recording's (only the score is below the bar).
    let est = pose_of(&first);
    assert!(rotation_angle_deg(&est.r, &fx.truth.r) < 3.0, "{first}");
    assert!((est.t - fx.truth.t).length() < 10.0, "{first}");
    let mut c = Client::connect(&h.socket).await;
    let k = written(&mut c, 1).await;
    assert_eq!(k["capture_errors"], 0, "{k}");
    h.running.stop().await;

    let scene = fx.dir.path().join("captures/000001");
    let est_csv = dcspose_bop::results::read_results(&scene.join("estimates.csv")).unwrap();
    assert_eq!((est_csv.len(), est_csv[0].im_id), (1, 0));
    assert!(scene.join("overlay/000000.png").is_file());

    // A second daemon on the capture folder as its recording: the same result.
    let mut cfg = fx.config.clone();
    cfg.camera.path = Some(scene.clone());
    cfg.capture.enabled = false;
    let mut s = dcspose_tests::fast_settings(&cfg);
    s.socket.path = fx.dir.path().join("replay.sock");
    s.journal.path = fx.dir.path().join("state/replay.bin");
    let camera = ReplayCamera::open(&scene, ReplaySettings::default()).unwrap();
    let h = start(&s, camera, &cfg).await;
    let mut sub = Client::subscriber(&h.socket).await;
    h.gpio.trigger();
    let again = sub.next_result().await;
    h.running.stop().await;
    for key in ["status", "part", "pose", "score", "box"] {
        assert_eq!(again[key], first[key], "{key}: {again} vs {first}");
    }
}
