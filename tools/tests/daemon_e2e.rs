//! End to end through the daemon: a recorded sequence (a BOP scene of a project-made part
//! on a dark table) replayed by the hal replay camera, a bank built by `dcspose bank
//! build`, the crop-match-pose engine behind `dcsposed`'s estimator seam, the hal's
//! simulated GPIO, and the real PLC socket. A GPIO trigger and a socket trigger must both
//! give a result whose pose matches the recording's ground truth, on the socket and on the
//! GPIO output lines (busy up then down, ok pulsed).
//!
//! It lives beside the `dcspose` binary (which builds the bank); the extractor is the tiny
//! fixture model (tests/data/models/tiny_extractor.onnx, docs/engine.md): on these
//! clutter-free frames, lit like the templates, it retrieves the grid's own template, so
//! the test checks the plumbing, not a trained network's accuracy (docs/results.md).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use dcspose_bop::images::{write_depth, write_rgb};
use dcspose_bop::mesh_file::write_ply;
use dcspose_bop::scene::{write_json, CameraEntry, GtEntry, SceneCamera, SceneGt};
use dcspose_daemon::daemon::{self, Hardware};
use dcspose_daemon::engine::EngineEstimator;
use dcspose_daemon::hw::{HalCamera, HalOutputs, HalTrigger};
use dcspose_daemon::notify::Watchdog;
use dcspose_daemon::settings::Settings;
use dcspose_hal::camera::replay::{ReplayCamera, ReplaySettings};
use dcspose_hal::gpio::sim::{SimGpio, SimHandle, SimSettings};
use dcspose_hal::{MonotonicClock, Signal};
use dcspose_vision::geometry::rotation_angle_deg;
use dcspose_vision::image::BBox;
use dcspose_vision::mesh::primitives::cuboid;
use dcspose_vision::pose::ray_rotation;
use dcspose_vision::render::{render, RenderObject};
use dcspose_vision::template::TemplateParams;
use dcspose_vision::viewpoints::TemplateGrid;
use dcspose_vision::{Intrinsics, Pose, RgbImage};
use glam::{DMat3, DVec3, Vec3};
use serde_json::Value;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;

const OBJ: u32 = 5;

fn ort_library() -> Option<PathBuf> {
    dcspose_engine::extractor::dev_library(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".."))
}

/// Writes a one-frame BOP scene: the L bracket at grid template 37 seen along the ray
/// through its centre, in front of a black board 1 mm behind its farthest point.
/// Returns the ground truth and the part's box.
fn record_scene(dir: &Path, grid: &TemplateGrid) -> (Pose, BBox) {
    let k = Intrinsics::primesense_vga();
    let mesh = dcspose_vision::parts::catalogue()
        .into_iter()
        .find(|p| p.obj_id == OBJ)
        .unwrap()
        .mesh;
    let t = DVec3::new(40.0, -30.0, 650.0);
    let truth = Pose::new(ray_rotation(t) * grid.rotation(37), t);
    let far = mesh
        .vertices
        .iter()
        .map(|v| truth.transform(v.as_dvec3()).z)
        .fold(0.0, f64::max);
    let board = cuboid(Vec3::new(2000.0, 2000.0, 2.0));
    let board_pose = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, far + 2.0));
    let tp = TemplateParams::default();
    let out = render(
        &[
            RenderObject {
                mesh: &mesh,
                pose: truth,
                albedo: tp.albedo,
            },
            RenderObject {
                mesh: &board,
                pose: board_pose,
                albedo: 0.0,
            },
        ],
        &k,
        &tp.light,
    );
    let scene = dir.join("scene");
    let rgb = RgbImage {
        width: k.width,
        height: k.height,
        data: out
            .grey
            .data
            .iter()
            .zip(&out.labels.data)
            .map(|(&g, &l)| if l == 1 { [g, g, g] } else { [0, 0, 0] })
            .collect(),
    };
    write_rgb(&scene.join("rgb/000000.png"), &rgb).unwrap();
    write_depth(&scene.join("depth/000000.png"), &out.depth, 0.1).unwrap();
    let mut cam = SceneCamera::new();
    cam.insert(
        0,
        CameraEntry {
            cam_k: k.to_cam_k(),
            depth_scale: 0.1,
            cam_r_w2c: None,
            cam_t_w2c: None,
        },
    );
    write_json(&scene.join("scene_camera.json"), &cam).unwrap();
    let mut gt = SceneGt::new();
    gt.insert(0, vec![GtEntry::new(OBJ, &truth)]);
    write_json(&scene.join("scene_gt.json"), &gt).unwrap();
    write_ply(&dir.join("part.ply"), &mesh).unwrap();
    (truth, BBox::of_mask(&out.mask_of(0)).unwrap())
}

fn build_bank(dir: &Path, lib: &Path) -> PathBuf {
    let bank = dir.join("part.bank");
    let model =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/data/models/tiny_extractor.onnx");
    let out = Command::new(env!("CARGO_BIN_EXE_dcspose"))
        .args([
            "bank",
            "build",
            "--quiet",
            "--level",
            "0",
            "--inplane",
            "6",
            "--obj-id",
            "5",
        ])
        .arg("--mesh")
        .arg(dir.join("part.ply"))
        .arg("--out")
        .arg(&bank)
        .arg("--model")
        .arg(&model)
        .arg("--ort-lib")
        .arg(lib)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "bank build failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    bank
}

fn config(dir: &Path, bank: &Path, lib: &Path) -> dcspose_config::Config {
    let model =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/data/models/tiny_extractor.onnx");
    let text = format!(
        "[camera]\nbackend = \"replay\"\npath = \"{scene}\"\n\
         [model]\npath = \"{model}\"\nonnxruntime = \"{lib}\"\nthreads = 1\n\
         [pipeline]\nmin-score = 0.1\n\
         [journal]\npath = \"{journal}\"\n\
         [[parts]]\nname = \"bracket\"\nobj-id = 5\nbank = \"{bank}\"\n",
        scene = dir.join("scene").display(),
        model = model.display(),
        lib = lib.display(),
        journal = dir.join("journal.bin").display(),
        bank = bank.display(),
    );
    let path = dir.join("dcsposed.toml");
    std::fs::write(&path, text).unwrap();
    let loaded = dcspose_config::load(Some(&path)).unwrap();
    loaded
        .validate(dcspose_config::CheckOptions { check_files: true })
        .unwrap();
    loaded.config
}

async fn line(r: &mut BufReader<tokio::net::unix::OwnedReadHalf>) -> Value {
    let mut s = String::new();
    tokio::time::timeout(Duration::from_secs(60), r.read_line(&mut s))
        .await
        .expect("a line in time")
        .unwrap();
    serde_json::from_str(&s).unwrap_or_else(|e| panic!("{s:?}: {e}"))
}

type Reader = BufReader<tokio::net::unix::OwnedReadHalf>;
type Writer = tokio::net::unix::OwnedWriteHalf;

/// Starts the daemon core on `camera` with the engine of `cfg` and simulated GPIO, and
/// connects a subscribed client.
async fn start<C: dcspose_hal::Camera + Send + 'static>(
    settings: &Settings,
    camera: C,
    cfg: &dcspose_config::Config,
) -> (daemon::Running, SimHandle<MonotonicClock>, Reader, Writer) {
    let (trig, outs, gpio) = SimGpio::open(MonotonicClock, SimSettings::default());
    let factory_cfg = cfg.clone();
    let hw = Hardware {
        camera: HalCamera(camera),
        factory: Box::new(move || Ok(Box::new(EngineEstimator::load(&factory_cfg)?) as _)),
        lines: HalOutputs(outs),
        trigger: HalTrigger(trig),
    };
    let running = daemon::start(settings, hw, Watchdog::disabled())
        .await
        .unwrap();
    let (r, mut w) = UnixStream::connect(&settings.socket.path)
        .await
        .unwrap()
        .into_split();
    let mut r = BufReader::new(r);
    w.write_all(b"{\"v\":1,\"id\":100,\"cmd\":\"subscribe\"}\n")
        .await
        .unwrap();
    assert_eq!(line(&mut r).await["ok"], true);
    (running, gpio, r, w)
}

fn pose_of(result: &Value) -> Pose {
    let r: Vec<f64> = result["pose"]["R"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let t: Vec<f64> = result["pose"]["t"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    Pose::from_bop(&r.try_into().unwrap(), &t.try_into().unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gpio_and_socket_triggers_give_the_recorded_pose_on_both_outputs() {
    let Some(lib) = ort_library() else {
        eprintln!("skipped: no ONNX Runtime library (ORT_DYLIB_PATH or .venv)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let grid = TemplateGrid::new(0, 6).unwrap();
    let (truth, b) = record_scene(dir.path(), &grid);
    let bank = build_bank(dir.path(), &lib);
    let cfg = config(dir.path(), &bank, &lib);
    let mut settings = Settings::from_config(&cfg);
    settings.socket.path = dir.path().join("dcsposed.sock");
    let camera = ReplayCamera::open(
        &dir.path().join("scene"),
        ReplaySettings {
            rate_hz: None,
            looping: true,
            fault: None,
        },
    )
    .unwrap();
    let (running, gpio, mut r, mut w) = start(&settings, camera, &cfg).await;

    // A GPIO edge: the part is found by depth segmentation.
    gpio.trigger();
    let ev = line(&mut r).await;
    let res = &ev["result"];
    assert_eq!(res["source"], "gpio", "{ev}");
    assert_eq!(res["status"], "ok", "{ev}");
    let est = pose_of(res);
    let rot = rotation_angle_deg(&est.r, &truth.r);
    let dt = (est.t - truth.t).length();
    assert!(
        rot < 3.0 && dt < 10.0,
        "gpio trigger: rotation off {rot} deg, translation off {dt} mm: {ev}"
    );
    // Busy went up and down, ok was pulsed.
    let log = gpio.log();
    assert!(
        log.iter().any(|t| t.signal == Signal::Busy && t.active),
        "{log:?}"
    );
    assert!(
        log.iter().any(|t| t.signal == Signal::Ok && t.active),
        "{log:?}"
    );
    // The result is published, then busy is released: wait for it (hang guard only).
    for _ in 0..200 {
        if !gpio.output(Signal::Busy) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(
        !gpio.output(Signal::Busy),
        "busy still active: {:?}",
        gpio.log()
    );
    assert!(
        !gpio.output(Signal::Fault),
        "fault active: {:?}",
        gpio.log()
    );

    // A socket trigger with the part's box (its label in the recording).
    let req = format!(
        "{{\"v\":1,\"id\":2,\"cmd\":\"trigger\",\"part\":\"bracket\",\"box\":[{},{},{},{}]}}\n",
        b.x, b.y, b.w, b.h
    );
    w.write_all(req.as_bytes()).await.unwrap();
    let mut got = None;
    for _ in 0..4 {
        let v = line(&mut r).await;
        if v.get("event").is_some() {
            got = Some(v);
            break;
        }
    }
    let ev = got.expect("a pushed result for the socket trigger");
    let res = &ev["result"];
    assert_eq!(res["source"], "socket", "{ev}");
    assert_eq!(res["seq"], 1, "{ev}");
    let est = pose_of(res);
    let rot = rotation_angle_deg(&est.r, &truth.r);
    let dt = (est.t - truth.t).length();
    assert!(
        rot < 3.0 && dt < 10.0,
        "socket trigger: rotation off {rot} deg, translation off {dt} mm: {ev}"
    );
    running.stop().await;
}

/// Sends a socket trigger and returns its pushed result.
async fn trigger(w: &mut Writer, r: &mut Reader, id: u32) -> Value {
    let req = format!("{{\"v\":1,\"id\":{id},\"cmd\":\"trigger\",\"part\":\"bracket\"}}\n");
    w.write_all(req.as_bytes()).await.unwrap();
    for _ in 0..4 {
        let v = line(r).await;
        if v.get("event").is_some() {
            return v["result"].clone();
        }
    }
    panic!("no pushed result for trigger {id}");
}

/// A camera that stops delivering: triggers get `camera` failures with the fault line up,
/// the daemon keeps serving, and once the camera is back (reopened by the reconnecting
/// wrapper) the next trigger gives a pose again and the fault line drops.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_camera_drop_out_gives_fault_results_and_recovers() {
    use dcspose_hal::camera::any::{AnyCamera, CameraSpec};
    use dcspose_hal::camera::reconnect::Backoff;
    use dcspose_hal::camera::replay::FaultPlan;
    let Some(lib) = ort_library() else {
        eprintln!("skipped: no ONNX Runtime library (ORT_DYLIB_PATH or .venv)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let grid = TemplateGrid::new(0, 6).unwrap();
    let (truth, _) = record_scene(dir.path(), &grid);
    let bank = build_bank(dir.path(), &lib);
    let cfg = config(dir.path(), &bank, &lib);
    let mut settings = Settings::from_config(&cfg);
    settings.socket.path = dir.path().join("dcsposed.sock");
    settings.pipeline.pulse = Duration::from_millis(1);
    // One frame, then four failing grab/reopen attempts, then frames again.
    let plan = FaultPlan::new(1, 4);
    let spec = CameraSpec::Replay {
        path: dir.path().join("scene"),
        settings: ReplaySettings {
            rate_hz: None,
            looping: true,
            fault: Some(plan.clone()),
        },
    };
    let backoff = Backoff {
        initial: Duration::ZERO,
        max: Duration::ZERO,
    };
    let camera = AnyCamera::open_reconnecting(spec, backoff).unwrap();
    let (running, gpio, mut r, mut w) = start(&settings, camera, &cfg).await;
    let mut statuses = Vec::new();
    let mut saw_fault_line = false;
    for id in 0..8 {
        let res = trigger(&mut w, &mut r, id).await;
        if res["reason"] == "camera" {
            saw_fault_line |= gpio.output(Signal::Fault);
        }
        statuses.push((
            res["status"].as_str().unwrap_or("").to_string(),
            res["reason"].clone(),
        ));
        if res["status"] == "ok" && id > 0 && plan.attempts_left() == 0 {
            let est = pose_of(&res);
            assert!(
                rotation_angle_deg(&est.r, &truth.r) < 3.0,
                "after recovery: {res}"
            );
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(statuses[0].0, "ok", "{statuses:?}");
    assert!(
        statuses.iter().any(|(_, reason)| reason == "camera"),
        "no camera failure: {statuses:?}"
    );
    assert_eq!(
        statuses.last().unwrap().0,
        "ok",
        "did not recover: {statuses:?}"
    );
    assert!(
        saw_fault_line,
        "the fault line never went up: {:?}",
        gpio.log()
    );
    assert!(
        !gpio.output(Signal::Fault),
        "fault still up after recovery: {:?}",
        gpio.log()
    );
    running.stop().await;
}
