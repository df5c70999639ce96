//! Owns the `status` reply's object (docs/protocol.md "Status object"): the phase of the
//! trigger state machine, the result counters, and the report itself.

use serde::{Deserialize, Serialize};

/// Where the running job is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Nothing running.
    Idle,
    /// Grabbing a frame.
    Capture,
    /// Estimating the pose.
    Estimate,
    /// Driving the result lines (pulse width).
    Signal,
}

/// Result counters since start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    /// Triggers accepted (each has a result).
    pub triggers: u64,
    /// `ok` results.
    pub ok: u64,
    /// `ng` results.
    pub ng: u64,
    /// `failed` results other than `busy`.
    pub failed: u64,
    /// `busy` rejections.
    pub busy: u64,
    /// Journal writes that failed (the result was still published).
    pub journal_errors: u64,
    /// Captures written (docs/captures.md).
    #[serde(default)]
    pub captures_written: u64,
    /// Captures not written: the capture queue was full, or one capture alone is over
    /// `capture.max-bytes`.
    #[serde(default)]
    pub captures_skipped: u64,
    /// Captures that failed to write (disk full, permissions); the result was published.
    #[serde(default)]
    pub capture_errors: u64,
    /// Old captures deleted to stay within `capture.max-count` and `capture.max-bytes`.
    #[serde(default)]
    pub captures_removed: u64,
}

/// The `status` reply's object.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct StatusReport {
    /// The daemon's version.
    pub version: String,
    /// The protocol version (1).
    pub protocol: u64,
    /// Seconds since start.
    pub uptime_s: u64,
    /// Where the trigger state machine is.
    pub phase: Phase,
    /// The running job.
    pub running_seq: Option<u64>,
    /// The next queued job.
    pub pending_seq: Option<u64>,
    /// The number the next trigger gets.
    pub next_seq: u64,
    /// The newest result.
    pub last_seq: Option<u64>,
    /// Whether the fault line is active.
    pub fault: bool,
    /// Counters since start.
    pub counters: Counters,
    /// Triggers lost to a full controller inbox (docs/protocol.md says which).
    pub dropped_triggers: u64,
    /// Connected socket clients.
    pub clients: u64,
    /// The model and banks, one line.
    pub estimator: String,
    /// The loaded parts.
    pub parts: Vec<String>,
    /// The robot cell (`[robot]`): mode, convention and units of the results' base
    /// poses and of a trigger's `flange`; absent (`null`) without one.
    #[serde(default)]
    pub robot: Option<crate::robot::RobotInfo>,
}
