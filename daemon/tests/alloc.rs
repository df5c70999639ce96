//! Counts heap allocations on the trigger-to-result path (GPIO trigger edge -> controller
//! -> estimator thread -> journal -> result broadcast -> GPIO lines) with the fake camera
//! and estimator, after a warm-up. Its own test binary: the counting global allocator sees
//! every thread of the process, so nothing else may run while it counts.

#![allow(unsafe_code, reason = "a GlobalAlloc impl is unsafe by definition")]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use dcspose_daemon::machine::Phase;

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Fires one GPIO trigger and waits (without allocating) for its result and for idle.
async fn one_cycle(
    h: &common::Harness,
    rx: &mut tokio::sync::broadcast::Receiver<dcspose_daemon::result::PoseResult>,
    seq: u64,
) {
    h.gpio.send(()).unwrap();
    let r = tokio::time::timeout(common::HANG, rx.recv())
        .await
        .expect("result in time")
        .expect("result");
    assert_eq!(r.seq, seq);
    assert_eq!(r.outcome.status(), "ok");
    let mut st = h.running.shared.status.subscribe();
    tokio::time::timeout(common::HANG, st.wait_for(|s| s.phase == Phase::Idle))
        .await
        .expect("idle in time")
        .unwrap();
}

#[tokio::test]
async fn trigger_to_result_path_allocates_nothing_after_warm_up() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = common::settings(dir.path());
    s.journal.capacity = 64; // 32 per file: journal generations turn over while counting
    s.pipeline.pulse = Duration::from_millis(1);
    let h = common::start(&s, Duration::ZERO).await;
    let mut rx = h.running.shared.results.subscribe();
    // Warm-up: thread-locals, channel blocks, timer wheel levels, journal generations.
    for seq in 0..100 {
        one_cycle(&h, &mut rx, seq).await;
    }
    let cycles = 200;
    let mut per_cycle = Vec::with_capacity(cycles);
    for seq in 100..100 + cycles as u64 {
        ALLOCS.store(0, Ordering::SeqCst);
        COUNTING.store(true, Ordering::SeqCst);
        one_cycle(&h, &mut rx, seq).await;
        COUNTING.store(false, Ordering::SeqCst);
        per_cycle.push(ALLOCS.load(Ordering::SeqCst));
    }
    // The counter itself works.
    ALLOCS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    drop(std::hint::black_box(Vec::<u8>::with_capacity(16)));
    COUNTING.store(false, Ordering::SeqCst);
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst),
        1,
        "counting allocator counts"
    );
    let bad: Vec<(usize, u64)> = per_cycle
        .iter()
        .enumerate()
        .filter(|(_, n)| **n > 0)
        .map(|(i, n)| (i, *n))
        .collect();
    assert!(
        bad.is_empty(),
        "allocations on the trigger-to-result path (cycle, count): {bad:?}"
    );
    h.running.stop().await;
}
