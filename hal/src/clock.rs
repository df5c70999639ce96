//! Monotonic time as the HAL sees it: a small [`Clock`] trait so that pacing, back-off
//! and event timestamps can be driven by a [`ManualClock`] in tests instead of the wall.
//!
//! Times are [`Duration`]s since an arbitrary fixed origin (the first use of
//! [`MonotonicClock`] in the process); only differences between them mean anything.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

/// A monotonic clock that can also wait.
pub trait Clock: Clone + Send + 'static {
    /// The current time since the clock's origin.
    fn now(&self) -> Duration;
    /// Blocks the calling thread for `d` (a [`ManualClock`] advances instead).
    fn sleep(&self, d: Duration);
}

/// The process's monotonic clock (`std::time::Instant`, `CLOCK_MONOTONIC` on Linux).
#[derive(Clone, Copy, Debug, Default)]
pub struct MonotonicClock;

fn origin() -> Instant {
    static ORIGIN: OnceLock<Instant> = OnceLock::new();
    *ORIGIN.get_or_init(Instant::now)
}

impl Clock for MonotonicClock {
    fn now(&self) -> Duration {
        origin().elapsed()
    }

    fn sleep(&self, d: Duration) {
        if !d.is_zero() {
            std::thread::sleep(d);
        }
    }
}

/// A clock that only moves when told to: [`ManualClock::advance`], or `sleep`, which
/// advances it by the requested amount and returns at once. Clones share one time.
#[derive(Clone, Debug, Default)]
pub struct ManualClock {
    nanos: Arc<AtomicU64>,
}

impl ManualClock {
    /// A clock standing at zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves the clock forward by `d`.
    pub fn advance(&self, d: Duration) {
        self.nanos.fetch_add(
            u64::try_from(d.as_nanos()).unwrap_or(u64::MAX),
            Ordering::SeqCst,
        );
    }

    /// Sets the clock to `t` (it may go backwards; tests only).
    pub fn set(&self, t: Duration) {
        self.nanos.store(
            u64::try_from(t.as_nanos()).unwrap_or(u64::MAX),
            Ordering::SeqCst,
        );
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Duration {
        Duration::from_nanos(self.nanos.load(Ordering::SeqCst))
    }

    fn sleep(&self, d: Duration) {
        self.advance(d);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manual_clock_moves_only_when_told_and_clones_share_time() {
        let c = ManualClock::new();
        let c2 = c.clone();
        assert_eq!(c.now(), Duration::ZERO);
        c.advance(Duration::from_millis(5));
        c2.sleep(Duration::from_millis(7));
        assert_eq!(c.now(), Duration::from_millis(12));
        assert_eq!(c2.now(), Duration::from_millis(12));
    }

    #[test]
    fn monotonic_clock_does_not_go_backwards() {
        let c = MonotonicClock;
        let a = c.now();
        let b = c.now();
        assert!(b >= a);
    }
}
