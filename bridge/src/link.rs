//! Owns the bridge's side of the daemon's socket: the [`Daemon`] trait (connect, status,
//! trigger, wait for a result) that the server drives, the result as the bridge needs
//! it, and [`UnixDaemon`], the implementation over the daemon's socket protocol,
//! version 1 (docs/protocol.md), written and read with the typed wire types of
//! `dcspose-protocol` (async here; that crate's own client is blocking). Tests put an
//! in-process fake behind the same trait.

use dcspose_protocol::reply::DecodeError;
use dcspose_protocol::result::{part_name, Pose as WirePose};
use dcspose_protocol::{
    Command, Event, Flange, Message, Outcome, Phase, PoseResult, Reply, Request, RobotFrame,
    RobotInfo, TriggerRequest,
};
use dcspose_robot::Pose;
use std::collections::VecDeque;
use std::future::Future;
use std::path::PathBuf;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;

/// Why a daemon call failed.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The socket could not be opened, or broke.
    #[error("daemon socket {path}: {source}")]
    Io {
        /// The socket path.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The daemon closed the connection.
    #[error("the daemon closed the connection")]
    Closed,
    /// The daemon answered something this bridge cannot read.
    #[error("unexpected reply from the daemon: {0}")]
    Protocol(String),
    /// The daemon refused the request (its error code, e.g. `overloaded`).
    #[error("the daemon refused: {code}: {message}")]
    Refused {
        /// The error code string.
        code: String,
        /// Its message.
        message: String,
    },
    /// No reply in time.
    #[error("no reply from the daemon within {0:?}")]
    Timeout(Duration),
}

/// The daemon's health, from `status`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Health {
    /// The daemon reports a fault.
    pub fault: bool,
    /// The daemon's phase is `idle` (it would take a trigger now).
    pub idle: bool,
    /// The daemon's robot cell (convention and units of base poses and of the flange),
    /// `None` when it has no `[robot]` section.
    pub robot: Option<RobotInfo>,
}

/// What one trigger asks for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Trigger {
    /// Part name, if one.
    pub part: Option<String>,
    /// `[x, y, w, h]` pixels, if given.
    pub roi: Option<[u32; 4]>,
    /// The robot's flange pose, in the daemon's robot numbers, if given.
    pub flange: Option<Flange>,
}

/// One found instance.
#[derive(Clone, Debug, PartialEq)]
pub struct Instance {
    /// Part name.
    pub part: Option<String>,
    /// `camera_from_object`, mm.
    pub pose: Pose,
    /// Match score.
    pub score: f64,
    /// The daemon's base pose and grasps, or why there are none (`None`: the daemon has
    /// no `[robot]` section).
    pub robot: Option<RobotFrame>,
    /// The daemon's `visible` share, 0..1 (0 when it gives none: segment mode, older
    /// daemons).
    pub visible: f32,
    /// The daemon's `pickable` (false when it gives none).
    pub pickable: bool,
}

/// A result as the bridge needs it.
#[derive(Clone, Debug, PartialEq)]
pub struct DaemonResult {
    /// Sequence number.
    pub seq: u64,
    /// `ok`, `ng` or `failed`.
    pub status: String,
    /// Why it failed.
    pub reason: Option<String>,
    /// Instances, best first.
    pub instances: Vec<Instance>,
}

/// The daemon, as the bridge uses it.
pub trait Daemon: Send + Sync + 'static {
    /// One connection.
    type Conn: DaemonConn;
    /// Opens a connection.
    fn connect(&self) -> impl Future<Output = Result<Self::Conn, LinkError>> + Send;
}

/// One connection to the daemon.
pub trait DaemonConn: Send + 'static {
    /// The daemon's health.
    fn status(&mut self) -> impl Future<Output = Result<Health, LinkError>> + Send;
    /// Sends a trigger; returns its sequence number once the daemon took it.
    fn trigger(&mut self, t: &Trigger) -> impl Future<Output = Result<u64, LinkError>> + Send;
    /// Waits for the result with this sequence number.
    fn result(&mut self, seq: u64) -> impl Future<Output = Result<DaemonResult, LinkError>> + Send;
}

/// The bridge's view of a daemon result, its instances in the daemon's order (slot 0 is
/// the daemon's first). The first is the top-level pose, with the robot frame the
/// daemon computed for it and the first entry of `instances` for its picks; the further
/// entries of `instances` (detect mode) follow, each with its own robot frame, when the
/// daemon has no `[robot]` section (camera frame) or gives every instance its base pose.
/// A daemon older than per-instance base poses gives one for its first instance alone,
/// and the bridge computes none, so its base-frame result has one instance: never a
/// camera-frame pose beside base-frame ones.
pub fn from_wire(r: &PoseResult) -> DaemonResult {
    let (reason, instances) = match r.outcome {
        Outcome::Pose { pose, score, .. } => {
            let first = r.instances.first();
            let mut v = vec![Instance {
                part: r.part.as_ref().map(|p| p.to_string()),
                pose: camera_pose(&pose),
                score: score as f64,
                robot: r.robot.clone(),
                visible: first.map_or(0.0, |i| i.visible),
                pickable: first.is_some_and(|i| i.pickable),
            }];
            let base_frame = r.robot.is_some();
            if !base_frame || r.instances.iter().all(|i| i.robot.is_some()) {
                v.extend(r.instances.iter().skip(1).map(|i| Instance {
                    part: Some(i.part.to_string()),
                    pose: camera_pose(&i.pose),
                    score: i.score as f64,
                    robot: if base_frame { i.robot.clone() } else { None },
                    visible: i.visible,
                    pickable: i.pickable,
                }));
            }
            (None, v)
        }
        Outcome::Failed(f) => {
            let name = serde_json::to_value(f)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned));
            (name, Vec::new())
        }
    };
    DaemonResult {
        seq: r.seq,
        status: r.outcome.status().to_owned(),
        reason,
        instances,
    }
}

/// A wire pose (row-major `R`, `t` in mm) as `camera_from_object`.
fn camera_pose(p: &WirePose) -> Pose {
    let rm: [f64; 9] = p.r.map(f64::from);
    let t: [f64; 3] = p.t.map(f64::from);
    Pose::from_bop(&rm, &t)
}

/// The daemon over its Unix socket.
#[derive(Clone, Debug)]
pub struct UnixDaemon {
    /// The socket path.
    pub path: PathBuf,
    /// Longest wait for one reply (a result may take longer: see [`DaemonConn::result`]).
    pub reply_timeout: Duration,
}

/// A connection of [`UnixDaemon`], subscribed to results.
#[derive(Debug)]
pub struct UnixConn {
    path: PathBuf,
    reader: BufReader<tokio::net::unix::OwnedReadHalf>,
    writer: tokio::net::unix::OwnedWriteHalf,
    next_id: u64,
    timeout: Duration,
    /// Results pushed while waiting for something else (bounded).
    pending: VecDeque<DaemonResult>,
    line: String,
}

/// Results kept while waiting for another reply.
const PENDING_MAX: usize = 64;

impl Daemon for UnixDaemon {
    type Conn = UnixConn;

    async fn connect(&self) -> Result<UnixConn, LinkError> {
        let io = |source| LinkError::Io {
            path: self.path.clone(),
            source,
        };
        let s = UnixStream::connect(&self.path).await.map_err(io)?;
        let (r, w) = s.into_split();
        let mut c = UnixConn {
            path: self.path.clone(),
            reader: BufReader::new(r),
            writer: w,
            next_id: 1,
            timeout: self.reply_timeout,
            pending: VecDeque::new(),
            line: String::new(),
        };
        c.request(Command::Subscribe).await?;
        Ok(c)
    }
}

impl UnixConn {
    fn io(&self, source: std::io::Error) -> LinkError {
        LinkError::Io {
            path: self.path.clone(),
            source,
        }
    }

    /// Reads one line; pushed results go to `pending` and are returned as `None`.
    async fn read_reply(&mut self) -> Result<Option<Reply>, LinkError> {
        self.line.clear();
        let n = self
            .reader
            .read_line(&mut self.line)
            .await
            .map_err(|e| self.io(e))?;
        if n == 0 {
            return Err(LinkError::Closed);
        }
        let m = Message::decode(self.line.as_bytes()).map_err(|e| LinkError::Protocol(e.0))?;
        match m {
            Message::Reply(r) => Ok(Some(r)),
            Message::Event(Event::Result(r)) => {
                if self.pending.len() == PENDING_MAX {
                    self.pending.pop_front();
                }
                self.pending.push_back(from_wire(&r));
                Ok(None)
            }
            Message::Event(_) => Ok(None),
        }
    }

    /// Sends a request and waits for its reply (a success reply, else `Refused`).
    async fn request(&mut self, cmd: Command) -> Result<Reply, LinkError> {
        let id = self.next_id;
        self.next_id += 1;
        let line = Request {
            id: serde_json::json!(id),
            cmd,
        }
        .to_line();
        let timeout = self.timeout;
        let work = async {
            self.writer.write_all(&line).await.map_err(|e| self.io(e))?;
            loop {
                let Some(r) = self.read_reply().await? else {
                    continue;
                };
                if r.id.as_u64() != Some(id) {
                    continue;
                }
                return match &r.body {
                    Ok(_) => Ok(r),
                    Err(e) => Err(LinkError::Refused {
                        code: e.code.as_str().to_owned(),
                        message: e.message.clone(),
                    }),
                };
            }
        };
        tokio::time::timeout(timeout, work)
            .await
            .map_err(|_| LinkError::Timeout(timeout))?
    }
}

fn decode(e: DecodeError) -> LinkError {
    LinkError::Protocol(e.0)
}

impl DaemonConn for UnixConn {
    async fn status(&mut self) -> Result<Health, LinkError> {
        let s = self
            .request(Command::Status)
            .await?
            .status()
            .map_err(decode)?;
        Ok(Health {
            fault: s.fault,
            idle: s.phase == Phase::Idle,
            robot: s.robot,
        })
    }

    async fn trigger(&mut self, t: &Trigger) -> Result<u64, LinkError> {
        let request = TriggerRequest {
            part: match &t.part {
                Some(p) => Some(part_name(p).ok_or_else(|| {
                    LinkError::Protocol(format!("part name `{p}` is empty or too long"))
                })?),
                None => None,
            },
            roi: t.roi.map(|b| b.map(|v| v as i32)),
            flange: t.flange,
        };
        let cmd = Command::Trigger {
            request,
            wait: false,
        };
        self.request(cmd).await?.seq().map_err(decode)
    }

    async fn result(&mut self, seq: u64) -> Result<DaemonResult, LinkError> {
        loop {
            if let Some(i) = self.pending.iter().position(|r| r.seq == seq) {
                return self.pending.remove(i).ok_or(LinkError::Closed);
            }
            self.read_reply().await?;
        }
    }
}
