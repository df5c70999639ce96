//! The GPIO interface: one trigger input with edge events, and the four signal outputs
//! (busy / ok / ng / fault), each as a small trait with an associated error type whose
//! [`Error::kind`] maps to a common [`ErrorKind`].
//!
//! # Levels
//! Every level in these traits is *logical*: `true` means "asserted" (trigger pressed,
//! busy on). Active-low wiring is configured per backend and inverted there, so callers
//! never think about it. [`Edge::Rising`] is the logical edge inactive -> active.
//!
//! # Lifetime (RAII) rules
//! - A backend value owns its lines from construction until it is dropped; nothing else
//!   may request them meanwhile (the kernel refuses a second request: [`ErrorKind::Busy`]).
//! - On drop, outputs are first driven *inactive* (busy, ok, ng and fault all released to
//!   their inactive level), then the lines are given back. After that the kernel decides
//!   what the pin does (gpiocdev "Output Lifetime": the driver may keep the last value or
//!   revert to its default); with `panic = "abort"` or a crash, drop does not run at all.
//!   Wire the PLC side so that "inactive" and "released" both read as "not ok, not busy",
//!   and use the fault line active-low with a pull-up where loss of the daemon must show.
//! - Dropping a trigger input discards queued events; a new request starts with an empty
//!   queue and the current line level as the debounced level.
//!
//! # Backends
//! - [`sim`]: simulated lines driven by tests through a [`sim::SimHandle`].
//! - `cdev` (feature `gpio-cdev`): the Linux GPIO character device through `gpiocdev`
//!   (uAPI v2, in-kernel debounce and edge detection, kernel event timestamps).
//! - [`debounce`]: a pure software debouncer for backends without kernel debounce.
//! - [`pulse`]: timed pulses on the ok / ng lines, on top of any [`SignalOutputs`].

#[cfg(feature = "gpio-cdev")]
pub mod cdev;
pub mod debounce;
pub mod pulse;
pub mod sim;

use std::time::Duration;

/// What a GPIO error means to the caller, whatever the backend.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The chip or a line offset does not exist.
    NotFound,
    /// A line is already requested by someone else.
    Busy,
    /// The device refused the request or went away (I/O error).
    Io,
    /// The requested configuration is invalid (duplicate offsets, unsupported debounce).
    InvalidConfig,
    /// Anything else.
    Other,
}

impl std::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ErrorKind::NotFound => "GPIO chip or line not found",
            ErrorKind::Busy => "GPIO line busy",
            ErrorKind::Io => "GPIO I/O error",
            ErrorKind::InvalidConfig => "invalid GPIO configuration",
            ErrorKind::Other => "GPIO error",
        })
    }
}

/// A GPIO error: any error type that can say which [`ErrorKind`] it is.
pub trait Error: std::error::Error + Send + Sync + 'static {
    /// The kind of this error.
    fn kind(&self) -> ErrorKind;
}

impl Error for std::convert::Infallible {
    fn kind(&self) -> ErrorKind {
        match *self {}
    }
}

/// The error type of a GPIO device (embedded-hal's `ErrorType` pattern).
pub trait ErrorType {
    /// The backend's error.
    type Error: Error;
}

impl<T: ErrorType + ?Sized> ErrorType for &mut T {
    type Error = T::Error;
}

/// A logical edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Edge {
    /// Inactive to active.
    Rising,
    /// Active to inactive.
    Falling,
}

/// Which edges of the trigger input produce events.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum EdgeDetect {
    /// Only inactive -> active.
    #[default]
    Rising,
    /// Only active -> inactive.
    Falling,
    /// Both.
    Both,
}

impl EdgeDetect {
    /// Whether `edge` is one of the detected edges.
    pub fn accepts(self, edge: Edge) -> bool {
        matches!(
            (self, edge),
            (EdgeDetect::Both, _)
                | (EdgeDetect::Rising, Edge::Rising)
                | (EdgeDetect::Falling, Edge::Falling)
        )
    }
}

/// One (debounced) edge of the trigger input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EdgeEvent {
    /// Which edge.
    pub edge: Edge,
    /// When the line changed, on the backend's [`crate::Clock`].
    pub timestamp: Duration,
    /// The kernel's event timestamp (`CLOCK_MONOTONIC`), where the backend has one.
    pub kernel_timestamp: Option<Duration>,
    /// Event sequence number on this input (starts at 1, as the kernel counts).
    pub seq: u64,
}

/// How the trigger input is set up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TriggerSettings {
    /// The edges that produce events.
    pub edge: EdgeDetect,
    /// A level must be stable this long before its edge is reported (zero: no debounce).
    pub debounce: Duration,
    /// The line is active when electrically low.
    pub active_low: bool,
}

impl Default for TriggerSettings {
    fn default() -> Self {
        Self {
            edge: EdgeDetect::Rising,
            debounce: Duration::from_millis(5),
            active_low: false,
        }
    }
}

/// The trigger input.
pub trait TriggerInput: ErrorType {
    /// Waits up to `timeout` for the next detected edge; `Ok(None)` on timeout.
    /// A zero timeout polls. Events queue (in order) while nobody waits.
    fn wait_event(&mut self, timeout: Duration) -> Result<Option<EdgeEvent>, Self::Error>;

    /// The current (debounced, logical) level of the line.
    fn is_active(&mut self) -> Result<bool, Self::Error>;
}

impl<T: TriggerInput + ?Sized> TriggerInput for &mut T {
    fn wait_event(&mut self, timeout: Duration) -> Result<Option<EdgeEvent>, Self::Error> {
        T::wait_event(self, timeout)
    }

    fn is_active(&mut self) -> Result<bool, Self::Error> {
        T::is_active(self)
    }
}

/// The four signal outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Signal {
    /// A trigger is being processed.
    Busy,
    /// The last result was a good pose.
    Ok,
    /// The last result was "no good" (not found, low score, out of tolerance).
    Ng,
    /// The daemon cannot work (camera lost, model missing).
    Fault,
}

impl Signal {
    /// All signals, in a fixed order (also the index order of [`Signal::index`]).
    pub const ALL: [Signal; 4] = [Signal::Busy, Signal::Ok, Signal::Ng, Signal::Fault];

    /// `0..4` in the order of [`Signal::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The lowercase name used in config and logs.
    pub fn name(self) -> &'static str {
        match self {
            Signal::Busy => "busy",
            Signal::Ok => "ok",
            Signal::Ng => "ng",
            Signal::Fault => "fault",
        }
    }
}

impl std::fmt::Display for Signal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The busy / ok / ng / fault output lines.
pub trait SignalOutputs: ErrorType {
    /// Drives `signal` to its logical level `active` (the backend applies active-low).
    fn set(&mut self, signal: Signal, active: bool) -> Result<(), Self::Error>;

    /// The logical level last set on `signal` (`false` before any `set`).
    fn get(&self, signal: Signal) -> bool;
}

impl<T: SignalOutputs + ?Sized> SignalOutputs for &mut T {
    fn set(&mut self, signal: Signal, active: bool) -> Result<(), Self::Error> {
        T::set(self, signal, active)
    }

    fn get(&self, signal: Signal) -> bool {
        T::get(self, signal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_detect_accepts_the_configured_edges() {
        assert!(EdgeDetect::Rising.accepts(Edge::Rising));
        assert!(!EdgeDetect::Rising.accepts(Edge::Falling));
        assert!(EdgeDetect::Falling.accepts(Edge::Falling));
        assert!(!EdgeDetect::Falling.accepts(Edge::Rising));
        assert!(EdgeDetect::Both.accepts(Edge::Rising) && EdgeDetect::Both.accepts(Edge::Falling));
        for (i, s) in Signal::ALL.iter().enumerate() {
            assert_eq!(s.index(), i);
        }
    }
}
