//! Firmware-style check: after start-up, grabbing allocates nothing. A counting global
//! allocator (this test binary only) counts allocations on this thread while frames are
//! grabbed from the replay camera (directly and through the reconnecting wrapper) into
//! pool frames, and while simulated GPIO events and outputs are exercised.

use dcspose_bop::images::{write_depth, write_rgb};
use dcspose_bop::scene::{write_json, CameraEntry, SceneCamera, SceneDir};
use dcspose_hal::camera::reconnect::{Backoff, Reconnecting};
use dcspose_hal::camera::replay::{ReplayCamera, ReplaySettings};
use dcspose_hal::gpio::pulse::{PulseWidths, Pulser};
use dcspose_hal::gpio::sim::{SimGpio, SimSettings};
use dcspose_hal::gpio::Edge;
use dcspose_hal::{Camera, Clock, FramePool, ManualClock, Signal, TriggerInput};
use dcspose_vision::{DepthImage, RgbImage};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

struct Counting;

thread_local! {
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; only counts calls.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        COUNT.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        COUNT.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations<R>(f: impl FnOnce() -> R) -> (u64, R) {
    let before = COUNT.with(Cell::get);
    let r = f();
    (COUNT.with(Cell::get) - before, r)
}

#[test]
fn grabbing_and_signalling_allocate_nothing_after_start_up() {
    let root = std::env::temp_dir().join(format!("dcspose-hal-alloc-{}", std::process::id()));
    let scene = SceneDir::new(&root);
    let mut cams = SceneCamera::new();
    for i in 0..2u32 {
        cams.insert(
            i,
            CameraEntry {
                cam_k: [570.0, 0.0, 31.5, 0.0, 570.0, 23.5, 0.0, 0.0, 1.0],
                depth_scale: 1.0,
                cam_r_w2c: None,
                cam_t_w2c: None,
            },
        );
        write_depth(&scene.depth(i), &DepthImage::filled(64, 48, 700.0), 1.0).unwrap();
        write_rgb(&scene.rgb(i), &RgbImage::filled(64, 48, [1, 2, 3])).unwrap();
    }
    write_json(&root.join("scene_camera.json"), &cams).unwrap();

    let clock = ManualClock::new();
    let settings = ReplaySettings {
        rate_hz: Some(30.0),
        looping: true,
        fault: None,
    };
    let (path, c2) = (root.clone(), clock.clone());
    let mut cam = Reconnecting::open(
        move || ReplayCamera::open_with_clock(&path, settings.clone(), c2.clone()),
        clock.clone(),
        Backoff::default(),
    )
    .unwrap();
    let pool = FramePool::new(2, &cam.format());
    let (trigger_sim, outputs, handle) = SimGpio::open(clock.clone(), SimSettings::default());
    let mut trigger = trigger_sim;
    let mut pulser = Pulser::new(
        outputs,
        PulseWidths {
            ok: Duration::from_millis(100),
            ..PulseWidths::default()
        },
    );
    // Warm up once (first-use lazies, if any).
    {
        let mut f = pool.try_take().unwrap();
        cam.grab_into(&mut f).unwrap();
    }

    let (n, ()) = allocations(|| {
        for _ in 0..10 {
            handle.inject_edge(Edge::Rising);
            let ev = trigger.wait_event(Duration::ZERO).unwrap().unwrap();
            assert_eq!(ev.edge, Edge::Rising);
            pulser.set(Signal::Busy, true).unwrap();
            let mut f = pool.try_take().unwrap();
            cam.grab_into(&mut f).unwrap();
            assert_eq!(f.depth.data[0], 700.0);
            drop(f);
            pulser.set(Signal::Busy, false).unwrap();
            pulser.pulse(Signal::Ok, clock.now()).unwrap();
            clock.advance(Duration::from_millis(100));
            pulser.service(clock.now()).unwrap();
        }
    });
    assert_eq!(n, 0, "allocations on the trigger-to-result path");
    std::fs::remove_dir_all(&root).ok();
}
