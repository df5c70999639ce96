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
    /// A connection that sends no request (blank lines do not count) for this long is
    /// closed, subscribed or not.
    pub idle_timeout: Duration,
    /// A request line begun must end (newline) within this time, else the connection is
    /// closed (`read_timeout`).
    pub read_timeout: Duration,
    /// A reply or pushed result that cannot be written within this time drops the client.
    pub write_timeout: Duration,
    /// Results buffered per subscriber; a subscriber further behind skips (gets `lagged`).
    pub subscriber_queue: usize,
}

/// Trigger pipeline settings.
#[derive(Clone, Debug, PartialEq)]
pub struct PipelineSettings {
    /// Triggers that may wait while one runs; more are rejected `busy` (0: reject all).
    pub queue_depth: usize,
    /// Poses with a score at least this are `ok`, below it `ng`.
    pub min_score: f32,
    /// How long the ok / ng line is held active; zero: held until the next result.
    pub pulse: Duration,
    /// Frame buffers allocated at start-up.
    pub frame_pool: usize,
    /// On stop, how long to wait for the running job before failing it `shutting_down`.
    pub shutdown_grace: Duration,
}

/// Journal settings.
#[derive(Clone, Debug, PartialEq)]
pub struct JournalSettings {
    /// The journal file; the previous generation is the same path with `.old` appended.
    pub path: PathBuf,
    /// Most results kept (at least 2).
    pub capacity: usize,
    /// `fdatasync` each record (survives power loss, not only a process kill).
    pub fsync: bool,
}

/// Far enough to mean "never" for timers (a config `0`).
const NEVER: Duration = Duration::from_secs(10 * 365 * 24 * 3600);

impl Settings {
    /// From the typed configuration (`dcsposed.toml`). GPIO, camera and model sections are
    /// read by their own builders; this takes what the daemon core needs.
    pub fn from_config(c: &dcspose_config::Config) -> Self {
        let d = Settings::default();
        let ms = Duration::from_millis;
        let pulse_ms = [&c.gpio.outputs.ok, &c.gpio.outputs.ng]
            .iter()
            .filter_map(|l| l.as_ref().map(|l| l.pulse_ms))
            .max();
        Self {
            socket: SocketSettings {
                path: c.socket.path.clone(),
                mode: c.socket.mode,
                owner: c.socket.owner.clone(),
                group: c.socket.group.clone(),
                max_clients: c.socket.max_clients.max(1) as usize,
                // The config counts the newline.
                max_line: (c.socket.max_line_bytes.max(2) - 1) as usize,
                idle_timeout: match c.socket.idle_timeout_ms {
                    0 => NEVER,
                    t => ms(t),
                },
                write_timeout: ms(c.socket.write_timeout_ms.max(1)),
                read_timeout: ms(c.socket.read_timeout_ms.max(1)),
                subscriber_queue: d.socket.subscriber_queue,
            },
            pipeline: PipelineSettings {
                queue_depth: match c.pipeline.trigger_while_busy {
                    dcspose_config::BusyPolicy::Reject => 0,
                    dcspose_config::BusyPolicy::Queue => c.pipeline.queue_depth as usize,
                },
                min_score: c.pipeline.min_score as f32,
                pulse: pulse_ms.map(ms).unwrap_or(d.pipeline.pulse),
                frame_pool: c.camera.pool_frames.max(1) as usize,
                ..d.pipeline
            },
            journal: JournalSettings {
                path: c.journal.path.clone(),
                capacity: c.journal.capacity.max(2) as usize,
                fsync: d.journal.fsync,
            },
        }
    }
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
                path: PathBuf::from("/run/dcspose/dcsposed.sock"),
                mode: 0o660,
                owner: None,
                group: None,
                max_clients: 8,
                max_line: 4096,
                idle_timeout: Duration::from_secs(300),
                write_timeout: Duration::from_secs(2),
                read_timeout: Duration::from_secs(5),
                subscriber_queue: 64,
            },
            pipeline: PipelineSettings {
                queue_depth: 1,
                min_score: 0.5,
                pulse: Duration::from_millis(100),
                frame_pool: 2,
                shutdown_grace: Duration::from_millis(500),
            },
            journal: JournalSettings {
                path: PathBuf::from("/var/lib/dcspose/journal.bin"),
                capacity: 10_000,
                fsync: false,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_config_maps_policy_limits_and_zero_timeouts() {
        let text = r#"
            [socket]
            path = "/tmp/x.sock"
            max-line-bytes = 1025
            idle-timeout-ms = 0
            [journal]
            path = "/tmp/j.bin"
            capacity = 50
            [pipeline]
            trigger-while-busy = "queue"
            queue-depth = 3
            min-score = 0.7
        "#;
        let c = dcspose_config::parse_str(text, std::path::Path::new("t.toml")).unwrap();
        let s = Settings::from_config(&c);
        assert_eq!(s.socket.path, PathBuf::from("/tmp/x.sock"));
        assert_eq!(s.socket.max_line, 1024);
        assert_eq!(s.socket.idle_timeout, NEVER);
        assert_eq!((s.journal.capacity, s.pipeline.queue_depth), (50, 3));
        assert!((s.pipeline.min_score - 0.7).abs() < 1e-6);
        let d = Settings::from_config(&dcspose_config::Config::default());
        assert_eq!(
            d.pipeline.queue_depth, 0,
            "the config's default policy is reject"
        );
    }
}
