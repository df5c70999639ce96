//! Simulated GPIO: a trigger input and signal outputs whose "wires" are a
//! [`SimHandle`] that tests (and the daemon's demo mode) drive: set the raw input level
//! (bouncing included; it goes through the software [`Debouncer`]), inject clean edges,
//! read output levels back and inspect a log of output transitions with timestamps.
//!
//! Both buffers are bounded, like the kernel's: at most [`EVENT_QUEUE`] unread events
//! (the oldest is dropped, and counted, when full) and the last [`LOG_CAPACITY`] output
//! transitions, so a long-running simulation never allocates after start-up.
//!
//! Lifetime: dropping [`SimOutputs`] drives every asserted output inactive (logged like
//! any other transition), as the module rules in [`crate::gpio`] require of every backend.

use super::debounce::Debouncer;
use super::{
    Edge, EdgeEvent, ErrorKind, ErrorType, Signal, SignalOutputs, TriggerInput, TriggerSettings,
};
use crate::Clock;
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

/// An error the simulation was told to produce.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("simulated GPIO fault: {kind}")]
pub struct SimError {
    /// The kind it reports.
    pub kind: ErrorKind,
}

impl super::Error for SimError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

/// How the simulated lines are set up.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct SimSettings {
    /// Trigger edge detection, debounce and polarity.
    pub trigger: TriggerSettings,
    /// Per output (in [`Signal::ALL`] order): active when electrically low.
    pub outputs_active_low: [bool; 4],
}

/// One change of an output line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OutputTransition {
    /// Which output.
    pub signal: Signal,
    /// Its new logical level.
    pub active: bool,
    /// Its new electrical level (after active-low).
    pub high: bool,
    /// When, on the simulation's clock.
    pub at: Duration,
}

#[derive(Debug)]
struct State {
    settings: SimSettings,
    debouncer: Debouncer,
    queue: VecDeque<EdgeEvent>,
    seq: u64,
    outputs: [bool; 4],
    log: VecDeque<OutputTransition>,
    overflows: u64,
    output_fault: Option<ErrorKind>,
    input_fault: Option<ErrorKind>,
}

impl State {
    fn push_edge(&mut self, edge: Edge, at: Duration) {
        if self.settings.trigger.edge.accepts(edge) {
            self.seq += 1;
            if self.queue.len() == EVENT_QUEUE {
                self.queue.pop_front();
                self.overflows += 1;
            }
            self.queue.push_back(EdgeEvent {
                edge,
                timestamp: at,
                kernel_timestamp: None,
                seq: self.seq,
            });
        }
    }

    fn set_output(&mut self, signal: Signal, active: bool, at: Duration) {
        let i = signal.index();
        if self.outputs[i] != active {
            self.outputs[i] = active;
            if self.log.len() == LOG_CAPACITY {
                self.log.pop_front();
            }
            self.log.push_back(OutputTransition {
                signal,
                active,
                high: active != self.settings.outputs_active_low[i],
                at,
            });
        }
    }
}

/// Unread trigger events kept at most.
pub const EVENT_QUEUE: usize = 64;
/// Output transitions kept in the log at most.
pub const LOG_CAPACITY: usize = 1024;

type Shared = Arc<(Mutex<State>, Condvar)>;

fn lock(shared: &Shared) -> MutexGuard<'_, State> {
    shared.0.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Constructor of a simulated GPIO set.
#[derive(Debug)]
pub struct SimGpio;

impl SimGpio {
    /// A trigger input, the outputs and the handle that drives them, sharing `clock`.
    /// The input starts inactive; all outputs start inactive.
    pub fn open<C: Clock>(
        clock: C,
        settings: SimSettings,
    ) -> (SimTrigger<C>, SimOutputs<C>, SimHandle<C>) {
        let shared: Shared = Arc::new((
            Mutex::new(State {
                settings,
                debouncer: Debouncer::new(settings.trigger.debounce, false),
                queue: VecDeque::with_capacity(EVENT_QUEUE),
                seq: 0,
                outputs: [false; 4],
                log: VecDeque::with_capacity(LOG_CAPACITY),
                overflows: 0,
                output_fault: None,
                input_fault: None,
            }),
            Condvar::new(),
        ));
        (
            SimTrigger {
                shared: Arc::clone(&shared),
                clock: clock.clone(),
            },
            SimOutputs {
                shared: Arc::clone(&shared),
                clock: clock.clone(),
            },
            SimHandle { shared, clock },
        )
    }
}

/// The simulated trigger input.
#[derive(Debug)]
pub struct SimTrigger<C> {
    shared: Shared,
    clock: C,
}

impl<C: Clock> ErrorType for SimTrigger<C> {
    type Error = SimError;
}

impl<C: Clock> TriggerInput for SimTrigger<C> {
    fn wait_event(&mut self, timeout: Duration) -> Result<Option<EdgeEvent>, SimError> {
        let give_up = Instant::now() + timeout;
        let mut st = lock(&self.shared);
        loop {
            if let Some(kind) = st.input_fault {
                return Err(SimError { kind });
            }
            if let Some(d) = st.debouncer.poll(self.clock.now()) {
                st.push_edge(d.edge, d.at);
            }
            if let Some(ev) = st.queue.pop_front() {
                return Ok(Some(ev));
            }
            let left = give_up.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            // Wake for a pending debounce deadline too (bounded to what is left).
            let wait = st.debouncer.deadline().map_or(left, |d| {
                d.saturating_sub(self.clock.now())
                    .clamp(Duration::from_millis(1), left)
            });
            st = self
                .shared
                .1
                .wait_timeout(st, wait)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
    }

    fn is_active(&mut self) -> Result<bool, SimError> {
        let mut st = lock(&self.shared);
        if let Some(d) = st.debouncer.poll(self.clock.now()) {
            st.push_edge(d.edge, d.at);
        }
        Ok(st.debouncer.level())
    }
}

/// The simulated busy / ok / ng / fault outputs.
#[derive(Debug)]
pub struct SimOutputs<C: Clock> {
    shared: Shared,
    clock: C,
}

impl<C: Clock> ErrorType for SimOutputs<C> {
    type Error = SimError;
}

impl<C: Clock> SignalOutputs for SimOutputs<C> {
    fn set(&mut self, signal: Signal, active: bool) -> Result<(), SimError> {
        let mut st = lock(&self.shared);
        if let Some(kind) = st.output_fault {
            return Err(SimError { kind });
        }
        st.set_output(signal, active, self.clock.now());
        Ok(())
    }

    fn get(&self, signal: Signal) -> bool {
        lock(&self.shared).outputs[signal.index()]
    }
}

impl<C: Clock> Drop for SimOutputs<C> {
    fn drop(&mut self) {
        let now = self.clock.now();
        let mut st = lock(&self.shared);
        for s in Signal::ALL {
            st.set_output(s, false, now);
        }
    }
}

/// The test side of the simulated lines (clones drive the same lines).
#[derive(Clone, Debug)]
pub struct SimHandle<C> {
    shared: Shared,
    clock: C,
}

impl<C: Clock> SimHandle<C> {
    /// Sets the raw logical input level now (goes through debounce and edge detection).
    pub fn set_input(&self, active: bool) {
        self.set_input_at(active, self.clock.now());
    }

    /// Sets the raw logical input level at time `t` (times must not go backwards).
    pub fn set_input_at(&self, active: bool, t: Duration) {
        let mut st = lock(&self.shared);
        if let Some(d) = st.debouncer.input(active, t) {
            st.push_edge(d.edge, d.at);
        }
        self.shared.1.notify_all();
    }

    /// Queues a clean, already-debounced edge now (as a kernel with debounce reports
    /// it), subject to the configured edge detection.
    pub fn inject_edge(&self, edge: Edge) {
        let now = self.clock.now();
        let mut st = lock(&self.shared);
        let level = edge == Edge::Rising;
        let period = st.settings.trigger.debounce;
        st.debouncer = Debouncer::new(period, level);
        st.push_edge(edge, now);
        self.shared.1.notify_all();
    }

    /// A full trigger pulse: a clean rising and falling edge now.
    pub fn trigger(&self) {
        self.inject_edge(Edge::Rising);
        self.inject_edge(Edge::Falling);
    }

    /// Events waiting to be read.
    pub fn pending_events(&self) -> usize {
        lock(&self.shared).queue.len()
    }

    /// The logical level of `signal`.
    pub fn output(&self, signal: Signal) -> bool {
        lock(&self.shared).outputs[signal.index()]
    }

    /// The electrical level of `signal` (after active-low).
    pub fn output_high(&self, signal: Signal) -> bool {
        let st = lock(&self.shared);
        st.outputs[signal.index()] != st.settings.outputs_active_low[signal.index()]
    }

    /// Events dropped because the queue was full.
    pub fn overflows(&self) -> u64 {
        lock(&self.shared).overflows
    }

    /// The logged output transitions (the last [`LOG_CAPACITY`]), oldest first.
    pub fn log(&self) -> Vec<OutputTransition> {
        lock(&self.shared).log.iter().copied().collect()
    }

    /// As [`SimHandle::log`], clearing the log.
    pub fn take_log(&self) -> Vec<OutputTransition> {
        lock(&self.shared).log.drain(..).collect()
    }

    /// Makes every output `set` fail with `kind` (or work again with `None`).
    pub fn fail_outputs(&self, kind: Option<ErrorKind>) {
        lock(&self.shared).output_fault = kind;
    }

    /// Makes the trigger input fail with `kind` (or work again with `None`).
    pub fn fail_input(&self, kind: Option<ErrorKind>) {
        lock(&self.shared).input_fault = kind;
        self.shared.1.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpio::{EdgeDetect, Error as _};
    use crate::ManualClock;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn settings(edge: EdgeDetect, debounce: Duration) -> SimSettings {
        SimSettings {
            trigger: TriggerSettings {
                edge,
                debounce,
                active_low: false,
            },
            outputs_active_low: [false, false, false, true],
        }
    }

    #[test]
    fn bouncing_input_gives_one_debounced_rising_edge() {
        let clock = ManualClock::new();
        let (mut trig, _out, h) = SimGpio::open(clock.clone(), settings(EdgeDetect::Rising, ms(5)));
        for (lvl, t) in [(true, 10), (false, 11), (true, 12)] {
            h.set_input_at(lvl, ms(t));
        }
        clock.set(ms(16));
        assert_eq!(trig.wait_event(Duration::ZERO).unwrap(), None);
        clock.set(ms(17));
        let ev = trig.wait_event(Duration::ZERO).unwrap().unwrap();
        assert_eq!((ev.edge, ev.timestamp, ev.seq), (Edge::Rising, ms(12), 1));
        assert!(trig.is_active().unwrap());
        // The release is a falling edge, which Rising detection ignores.
        h.set_input_at(false, ms(30));
        clock.set(ms(40));
        assert_eq!(trig.wait_event(Duration::ZERO).unwrap(), None);
        assert!(!trig.is_active().unwrap());
    }

    #[test]
    fn both_edges_queue_in_order_with_increasing_seq() {
        let clock = ManualClock::new();
        let (mut trig, _out, h) =
            SimGpio::open(clock.clone(), settings(EdgeDetect::Both, Duration::ZERO));
        h.trigger();
        h.trigger();
        assert_eq!(h.pending_events(), 4);
        let edges: Vec<_> = std::iter::from_fn(|| trig.wait_event(Duration::ZERO).unwrap())
            .map(|e| (e.edge, e.seq))
            .collect();
        assert_eq!(
            edges,
            [
                (Edge::Rising, 1),
                (Edge::Falling, 2),
                (Edge::Rising, 3),
                (Edge::Falling, 4)
            ]
        );
    }

    #[test]
    fn a_full_event_queue_drops_the_oldest_and_counts_it() {
        let clock = ManualClock::new();
        let (mut trig, _out, h) =
            SimGpio::open(clock, settings(EdgeDetect::Rising, Duration::ZERO));
        for _ in 0..EVENT_QUEUE + 3 {
            h.inject_edge(Edge::Rising);
        }
        assert_eq!((h.pending_events(), h.overflows()), (EVENT_QUEUE, 3));
        assert_eq!(trig.wait_event(Duration::ZERO).unwrap().unwrap().seq, 4);
    }

    #[test]
    fn a_waiting_trigger_wakes_when_another_thread_injects_an_edge() {
        let clock = ManualClock::new();
        let (mut trig, _out, h) =
            SimGpio::open(clock, settings(EdgeDetect::Rising, Duration::ZERO));
        let t = std::thread::spawn(move || trig.wait_event(Duration::from_secs(10)).unwrap());
        std::thread::sleep(ms(20));
        h.inject_edge(Edge::Rising);
        assert_eq!(t.join().unwrap().map(|e| e.edge), Some(Edge::Rising));
    }

    #[test]
    fn outputs_log_transitions_apply_active_low_and_release_on_drop() {
        let clock = ManualClock::new();
        let (_trig, mut out, h) = SimGpio::open(clock.clone(), settings(EdgeDetect::Rising, ms(5)));
        clock.set(ms(3));
        out.set(Signal::Busy, true).unwrap();
        out.set(Signal::Busy, true).unwrap(); // no change, not logged
        out.set(Signal::Fault, true).unwrap();
        assert!(out.get(Signal::Busy) && h.output(Signal::Fault));
        assert!(h.output_high(Signal::Busy));
        assert!(!h.output_high(Signal::Fault), "fault is active-low");
        h.fail_outputs(Some(ErrorKind::Io));
        let err = out.set(Signal::Ok, true).unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Io);
        h.fail_outputs(None);
        clock.set(ms(9));
        drop(out);
        let log = h.take_log();
        let brief: Vec<_> = log
            .iter()
            .map(|t| (t.signal, t.active, t.high, t.at))
            .collect();
        assert_eq!(
            brief,
            [
                (Signal::Busy, true, true, ms(3)),
                (Signal::Fault, true, false, ms(3)),
                (Signal::Busy, false, false, ms(9)),
                (Signal::Fault, false, true, ms(9)),
            ]
        );
        assert!(h.log().is_empty());
    }
}
