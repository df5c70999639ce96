//! Owns the daemon's runtime settings: what the socket server, the controller and the
//! journal need, with defaults. They are filled from the typed config (the `config` crate)
//! and the command line; tests build them directly.

use std::path::PathBuf;
use std::time::Duration;

/// PLC socket settings.
#[derive(Clone, Debug, PartialEq)]
pub struct SocketSettings {
    /// Socket path.
    pub path: PathBuf,
    /// File mode of the socket (e.g. `0o660`).
    pub mode: u32,
    /// Owner user (name or number); `None`: the daemon's user.
    pub owner: Option<String>,
    /// Owner group (name or number); `None`: the daemon's group.
    pub group: Option<String>,
    /// Most clients at once; more get a `too_many_clients` error and are closed.
    pub max_clients: usize,
    /// Longest request line in bytes, newline excluded.
    pub max_line: usize,
    /// A connection that sends no complete request for this long is closed (subscribers
    /// are exempt while they are subscribed).
    pub idle_timeout: Duration,
    /// A reply or pushed result that cannot be written within this time drops the client.
    pub write_timeout: Duration,
    /// Results buffered per subscriber; a subscriber further behind skips (gets `lagged`).
    pub subscriber_queue: usize,
}

/// Trigger pipeline settings.
#[derive(Clone, Debug, PartialEq)]
pub struct PipelineSettings {
    /// Poses with a score at least this are `ok`, below it `ng`.
    pub min_score: f32,
    /// How long the ok / ng line is held active.
    pub pulse: Duration,
    /// Frame buffers allocated at start-up.
    pub frame_pool: usize,
    /// On stop, how long to wait for the running job before failing it `shutting_down`.
    pub shutdown_grace: Duration,
}

/// Journal settings.
#[derive(Clone, Debug, PartialEq)]
pub struct JournalSettings {
    /// State directory holding the journal files.
    pub dir: PathBuf,
    /// Most results kept (at least 2).
    pub capacity: usize,
    /// `fdatasync` each record (survives power loss, not only a process kill).
    pub fsync: bool,
}

/// Everything the daemon core needs.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// The PLC socket.
    pub socket: SocketSettings,
    /// The trigger pipeline.
    pub pipeline: PipelineSettings,
    /// The journal.
    pub journal: JournalSettings,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            socket: SocketSettings {
                path: PathBuf::from("/run/dcspose/dcspose.sock"),
                mode: 0o660,
                owner: None,
                group: None,
                max_clients: 8,
                max_line: 4096,
                idle_timeout: Duration::from_secs(300),
                write_timeout: Duration::from_secs(2),
                subscriber_queue: 64,
            },
            pipeline: PipelineSettings {
                min_score: 0.5,
                pulse: Duration::from_millis(100),
                frame_pool: 2,
                shutdown_grace: Duration::from_millis(500),
            },
            journal: JournalSettings {
                dir: PathBuf::from("/var/lib/dcspose"),
                capacity: 10_000,
                fsync: false,
            },
        }
    }
}
