//! Owns the daemon's view of the GPIO lines: the trigger input and the busy / ok / ng /
//! fault outputs, as two small traits, plus simulated implementations for tests and for
//! running without hardware. The `hal` GPIO backends are adapted to these traits.

use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::Duration;

/// An output line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Line {
    /// High from trigger accepted until the result lines are back to rest.
    Busy,
    /// Pulsed for a pose with `score >= min_score`.
    Ok,
    /// Pulsed for a pose below `min_score`, no part found, unknown part, bad box.
    Ng,
    /// Held while the camera or estimator fails; cleared by the next good capture.
    Fault,
}

impl Line {
    /// All lines.
    pub const ALL: [Line; 4] = [Line::Busy, Line::Ok, Line::Ng, Line::Fault];

    fn index(self) -> usize {
        self as usize
    }
}

/// The output lines (logical levels; active-low is the backend's business).
pub trait OutputLines: Send + 'static {
    /// Drives `line` active or inactive. Must not allocate on success.
    fn set(&mut self, line: Line, active: bool) -> Result<(), String>;
}

/// The trigger input.
pub trait TriggerInput: Send + 'static {
    /// Waits up to `timeout` for a (debounced) trigger edge; `Ok(true)` on an edge.
    fn wait(&mut self, timeout: Duration) -> Result<bool, String>;
}

/// Simulated outputs: current levels and activation counts, readable from other threads.
#[derive(Clone, Debug, Default)]
pub struct SimLines {
    state: Arc<[AtomicU32; 8]>,
}

impl SimLines {
    /// All inactive.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether `line` is active now.
    pub fn is_active(&self, line: Line) -> bool {
        self.state[line.index()].load(Ordering::SeqCst) != 0
    }

    /// How many times `line` went active.
    pub fn activations(&self, line: Line) -> u32 {
        self.state[4 + line.index()].load(Ordering::SeqCst)
    }
}

impl OutputLines for SimLines {
    fn set(&mut self, line: Line, active: bool) -> Result<(), String> {
        let was = self.state[line.index()].swap(active as u32, Ordering::SeqCst);
        if active && was == 0 {
            self.state[4 + line.index()].fetch_add(1, Ordering::SeqCst);
        }
        Ok(())
    }
}

/// Simulated trigger input: one edge per `()` received on a channel (make it with
/// `sync_channel`, whose sends do not allocate).
#[derive(Debug)]
pub struct SimTrigger(pub Receiver<()>);

impl TriggerInput for SimTrigger {
    fn wait(&mut self, timeout: Duration) -> Result<bool, String> {
        match self.0.recv_timeout(timeout) {
            Ok(()) => Ok(true),
            Err(RecvTimeoutError::Timeout) => Ok(false),
            Err(RecvTimeoutError::Disconnected) => {
                // The simulator is gone: behave like a quiet line.
                std::thread::sleep(timeout);
                Ok(false)
            }
        }
    }
}

/// No trigger input (socket triggers only).
#[derive(Debug, Default)]
pub struct NoTrigger;

impl TriggerInput for NoTrigger {
    fn wait(&mut self, timeout: Duration) -> Result<bool, String> {
        std::thread::sleep(timeout);
        Ok(false)
    }
}
