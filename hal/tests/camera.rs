//! Camera tests through the public interface: the replay backend on a small BOP scene
//! written by the test itself (3 frames of 8x6, frame `i` has depth `100 (i + 1)` mm
//! and red channel `10 i`, frame 2 has another K), and the reconnecting wrapper driven
//! by the replay backend's fault plan with a manual clock.

use dcspose_bop::images::{write_depth, write_rgb};
use dcspose_bop::scene::{write_json, CameraEntry, SceneCamera, SceneDir};
use dcspose_hal::camera::reconnect::{Backoff, ReconnectError, Reconnecting};
use dcspose_hal::camera::replay::{FaultPlan, ReplayCamera, ReplayError, ReplaySettings};
use dcspose_hal::camera::{AnyCamera, CameraSpec, Error as _, ErrorKind};
use dcspose_hal::{Camera, Clock, FramePool, ManualClock, RgbdFrame};
use dcspose_vision::{DepthImage, RgbImage};
use std::path::PathBuf;
use std::time::Duration;

struct Scene(PathBuf);

impl Drop for Scene {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

fn write_scene(name: &str) -> Scene {
    let root = std::env::temp_dir().join(format!("dcspose-hal-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&root).ok();
    let scene = SceneDir::new(&root);
    let mut cams = SceneCamera::new();
    for i in 0..3u32 {
        let fx = if i == 2 { 600.0 } else { 570.0 };
        cams.insert(
            i,
            CameraEntry {
                cam_k: [fx, 0.0, 3.5, 0.0, fx, 2.5, 0.0, 0.0, 1.0],
                depth_scale: 0.1,
                cam_r_w2c: None,
                cam_t_w2c: None,
            },
        );
        let mut depth = DepthImage::filled(8, 6, 100.0 * (i + 1) as f32);
        *depth.get_mut(0, 0) = 0.0;
        write_depth(&scene.depth(i), &depth, 0.1).unwrap();
        write_rgb(
            &scene.rgb(i),
            &RgbImage::filled(8, 6, [10 * i as u8, 50, 200]),
        )
        .unwrap();
    }
    write_json(&root.join("scene_camera.json"), &cams).unwrap();
    Scene(root)
}

#[test]
fn replay_plays_frames_in_order_then_ends() {
    let scene = write_scene("order");
    let mut cam = ReplayCamera::open(&scene.0, ReplaySettings::default()).unwrap();
    assert_eq!(cam.len(), 3);
    let fmt = cam.format();
    assert_eq!((fmt.width(), fmt.height(), fmt.depth_scale), (8, 6, 0.1));
    let mut frame = RgbdFrame::for_format(&fmt);
    for i in 0..3u64 {
        cam.grab_into(&mut frame).unwrap();
        assert_eq!(frame.seq, i);
        assert_eq!(frame.depth.data[0], 0.0, "0 stays invalid");
        assert!((frame.depth.data[1] - 100.0 * (i + 1) as f32).abs() < 1e-3);
        assert_eq!(frame.rgb.data[5], [10 * i as u8, 50, 200]);
        let fx = if i == 2 { 600.0 } else { 570.0 };
        assert_eq!(frame.intrinsics.fx, fx, "K is per frame");
    }
    let err = cam.grab_into(&mut frame).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::EndOfStream);
    assert!(err.to_string().contains("after 3 frames"), "{err}");
}

#[test]
fn replay_loops_and_keeps_counting_and_paces_on_its_clock() {
    let scene = write_scene("loop");
    let clock = ManualClock::new();
    let settings = ReplaySettings {
        rate_hz: Some(10.0),
        looping: true,
        fault: None,
    };
    let mut cam = ReplayCamera::open_with_clock(&scene.0, settings, clock.clone()).unwrap();
    let pool = FramePool::new(1, &cam.format());
    let mut frame = pool.try_take().unwrap();
    let mut stamps = Vec::new();
    for i in 0..7u64 {
        cam.grab_into(&mut frame).unwrap();
        assert_eq!(frame.seq, i);
        assert!((frame.depth.data[1] - 100.0 * (i % 3 + 1) as f32).abs() < 1e-3);
        stamps.push(frame.timestamp);
    }
    // The manual clock only moves through the camera's pacing sleeps: 100 ms apart.
    let gaps: Vec<_> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(
        gaps.iter().all(|g| *g == Duration::from_millis(100)),
        "{gaps:?}"
    );
    assert_eq!(frame.source_timestamp, Some(Duration::from_millis(600)));
    // After a stall of several periods, the next frame comes at once (no burst after).
    clock.advance(Duration::from_secs(1));
    let t0 = clock.now();
    cam.grab_into(&mut frame).unwrap();
    assert_eq!(frame.timestamp, t0);
    cam.grab_into(&mut frame).unwrap();
    assert_eq!(frame.timestamp, t0 + Duration::from_millis(100));
}

#[test]
fn replay_grab_does_not_reallocate_pool_frames() {
    let scene = write_scene("noalloc");
    let mut cam = ReplayCamera::open(&scene.0, ReplaySettings::default()).unwrap();
    let mut frame = RgbdFrame::for_format(&cam.format());
    let (rgb_ptr, depth_ptr) = (frame.rgb.data.as_ptr(), frame.depth.data.as_ptr());
    cam.grab_into(&mut frame).unwrap();
    assert_eq!(frame.rgb.data.as_ptr(), rgb_ptr);
    assert_eq!(frame.depth.data.as_ptr(), depth_ptr);
    // A frame of the wrong size is resized rather than rejected.
    let mut small = RgbdFrame::for_format(&dcspose_hal::FrameFormat {
        intrinsics: dcspose_vision::Intrinsics::new(1.0, 1.0, 0.0, 0.0, 2, 2),
        depth_scale: 1.0,
    });
    cam.grab_into(&mut small).unwrap();
    assert_eq!(
        (small.rgb.width, small.depth.height, small.depth.len()),
        (8, 6, 48)
    );
}

#[test]
fn replay_errors_name_the_file() {
    let scene = write_scene("errors");
    std::fs::remove_file(SceneDir::new(&scene.0).depth(1)).unwrap();
    let err = ReplayCamera::open(&scene.0, ReplaySettings::default()).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::NotFound);
    assert!(err.to_string().contains("000001.png"), "{err}");
    write_depth(
        &SceneDir::new(&scene.0).depth(1),
        &DepthImage::new(4, 6),
        0.1,
    )
    .unwrap();
    let err = ReplayCamera::open(&scene.0, ReplaySettings::default()).unwrap_err();
    assert!(matches!(err, ReplayError::Size { .. }));
    assert_eq!(err.kind(), ErrorKind::Format);
    let msg = err.to_string();
    assert!(
        msg.contains("000001.png") && msg.contains("4x6") && msg.contains("8x6"),
        "{msg}"
    );
    let err = AnyCamera::open(&CameraSpec::Replay {
        path: scene.0.join("nope"),
        settings: ReplaySettings::default(),
    })
    .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::NotFound);
    assert!(err.to_string().contains("scene_camera.json"), "{err}");
}

#[test]
fn fault_plan_drops_out_after_n_frames_for_m_attempts() {
    let scene = write_scene("fault");
    let plan = FaultPlan::new(2, 3);
    let settings = ReplaySettings {
        rate_hz: None,
        looping: true,
        fault: Some(plan.clone()),
    };
    let mut cam = ReplayCamera::open(&scene.0, settings).unwrap();
    let mut frame = RgbdFrame::for_format(&cam.format());
    cam.grab_into(&mut frame).unwrap();
    cam.grab_into(&mut frame).unwrap();
    for left in [2, 1, 0] {
        let err = cam.grab_into(&mut frame).unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Disconnected);
        assert!(
            err.to_string().contains(&format!("{left} failing")),
            "{err}"
        );
    }
    cam.grab_into(&mut frame).unwrap();
    assert_eq!(frame.seq, 2);
    assert_eq!(plan.delivered(), 3);
}

#[test]
fn reconnecting_camera_reports_each_failure_backs_off_and_recovers() {
    let scene = write_scene("reconnect");
    let clock = ManualClock::new();
    // Out after 2 frames for 4 attempts: the grab that notices, then 3 failed reopens.
    let plan = FaultPlan::new(2, 4);
    let settings = ReplaySettings {
        rate_hz: None,
        looping: true,
        fault: Some(plan.clone()),
    };
    let (path, c2) = (scene.0.clone(), clock.clone());
    let opens = std::sync::Arc::new(std::sync::atomic::AtomicU32::new(0));
    let counter = opens.clone();
    let open = move || {
        counter.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        ReplayCamera::open_with_clock(&path, settings.clone(), c2.clone())
    };
    let backoff = Backoff {
        initial: Duration::from_millis(100),
        max: Duration::from_millis(250),
    };
    let mut cam = Reconnecting::open(open, clock.clone(), backoff).unwrap();
    let mut frame = RgbdFrame::for_format(&cam.format());
    cam.grab_into(&mut frame).unwrap();
    cam.grab_into(&mut frame).unwrap();
    assert_eq!(frame.seq, 1);

    let err = cam.grab_into(&mut frame).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Disconnected);
    assert!(
        matches!(err, ReconnectError::Lost { retry_in, .. } if retry_in == Duration::from_millis(100))
    );
    assert!(!cam.is_connected());
    // Too early: reported at once, nothing opened.
    let err = cam.grab_into(&mut frame).unwrap_err();
    assert!(
        matches!(err, ReconnectError::Waiting { retry_in } if retry_in == Duration::from_millis(100))
    );
    assert!(err.to_string().contains("next reopen attempt"), "{err}");

    // Three failed reopens, with the delay doubling up to the bound: 200, 250, 250 ms.
    for (attempt, delay) in [(1, 200), (2, 250), (3, 250)] {
        clock.advance(cam.next_attempt_in().unwrap());
        let err = cam.grab_into(&mut frame).unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Disconnected);
        match &err {
            ReconnectError::ReopenFailed {
                attempt: a,
                retry_in,
                ..
            } => {
                assert_eq!((*a, *retry_in), (attempt, Duration::from_millis(delay)));
            }
            other => panic!("expected ReopenFailed, got {other}"),
        }
        assert!(err.to_string().contains("injected fault"), "{err}");
    }
    clock.advance(cam.next_attempt_in().unwrap());
    cam.grab_into(&mut frame).unwrap();
    assert!(cam.is_connected());
    assert_eq!(cam.reconnects(), 1);
    // Sequence numbers continue across the reconnect; the new camera starts its file again.
    assert_eq!(frame.seq, 2);
    assert!((frame.depth.data[1] - 100.0).abs() < 1e-3);
    assert_eq!(plan.attempts_left(), 0);
    // The first open, three failed reopens and the good one.
    assert_eq!(opens.load(std::sync::atomic::Ordering::SeqCst), 5);
}

#[test]
fn reconnecting_passes_other_errors_through_and_zero_backoff_retries_at_once() {
    let scene = write_scene("passthrough");
    let path = scene.0.clone();
    let plan = FaultPlan::new(1, 1);
    let settings = ReplaySettings {
        rate_hz: None,
        looping: false,
        fault: Some(plan),
    };
    let open = move || ReplayCamera::open_with_clock(&path, settings.clone(), ManualClock::new());
    let mut cam = Reconnecting::open(open, ManualClock::new(), Backoff::ZERO).unwrap();
    let mut frame = RgbdFrame::for_format(&cam.format());
    cam.grab_into(&mut frame).unwrap();
    let err = cam.grab_into(&mut frame).unwrap_err();
    assert!(matches!(err, ReconnectError::Lost { retry_in, .. } if retry_in.is_zero()));
    // Zero back-off: the next grab reopens immediately and plays from the start again.
    for seq in 1..4 {
        cam.grab_into(&mut frame).unwrap();
        assert_eq!(frame.seq, seq);
    }
    let err = cam.grab_into(&mut frame).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::EndOfStream);
    assert!(matches!(
        err,
        ReconnectError::Camera(ReplayError::EndOfStream { .. })
    ));
}
