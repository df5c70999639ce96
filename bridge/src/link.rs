//! Owns the bridge's side of the daemon's socket: the [`Daemon`] trait (connect, status,
//! trigger, wait for a result) that the server drives, the result as the bridge needs
//! it, and [`UnixDaemon`], the implementation over the daemon's newline-delimited JSON
//! protocol, version 1 (docs/protocol.md). Tests put an in-process fake behind the same
//! trait.

use dcspose_robot::Pose;
use serde_json::{json, Value};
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
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Health {
    /// The daemon reports a fault.
    pub fault: bool,
}

/// What one trigger asks for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Trigger {
    /// Part name, if one.
    pub part: Option<String>,
    /// `[x, y, w, h]` pixels, if given.
    pub roi: Option<[u32; 4]>,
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

/// Reads a result object (docs/protocol.md "Result object"): `instances` when the
/// daemon sends them, else its single `pose`/`score`.
pub fn parse_result(v: &Value) -> Result<DaemonResult, LinkError> {
    let bad = |what: &str| LinkError::Protocol(format!("result: {what}"));
    let seq = v
        .get("seq")
        .and_then(Value::as_u64)
        .ok_or_else(|| bad("no seq"))?;
    let status = v
        .get("status")
        .and_then(Value::as_str)
        .ok_or_else(|| bad("no status"))?
        .to_owned();
    let reason = v.get("reason").and_then(Value::as_str).map(str::to_owned);
    let part = v.get("part").and_then(Value::as_str).map(str::to_owned);
    let instance = |o: &Value, part: Option<String>| -> Result<Option<Instance>, LinkError> {
        let Some(p) = o.get("pose").filter(|p| !p.is_null()) else {
            return Ok(None);
        };
        let nums = |k: &str, n: usize| -> Result<Vec<f64>, LinkError> {
            let a = p
                .get(k)
                .and_then(Value::as_array)
                .ok_or_else(|| bad("pose without R/t"))?;
            let v: Vec<f64> = a.iter().filter_map(Value::as_f64).collect();
            if v.len() == n {
                Ok(v)
            } else {
                Err(bad("pose R/t of the wrong length"))
            }
        };
        let (r, t) = (nums("R", 9)?, nums("t", 3)?);
        Ok(Some(Instance {
            part: o
                .get("part")
                .and_then(Value::as_str)
                .map(str::to_owned)
                .or(part),
            pose: Pose::from_bop(
                &r.try_into().unwrap_or([0.0; 9]),
                &t.try_into().unwrap_or([0.0; 3]),
            ),
            score: o.get("score").and_then(Value::as_f64).unwrap_or(0.0),
        }))
    };
    let mut instances = Vec::new();
    match v.get("instances").and_then(Value::as_array) {
        Some(list) => {
            for o in list {
                instances.extend(instance(o, part.clone())?);
            }
        }
        None => instances.extend(instance(v, part)?),
    }
    Ok(DaemonResult {
        seq,
        status,
        reason,
        instances,
    })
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
        c.request(json!({"cmd": "subscribe"})).await?;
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

    /// Reads one JSON line; pushed results go to `pending` and are returned as `None`.
    async fn read_line(&mut self) -> Result<Option<Value>, LinkError> {
        self.line.clear();
        let n = self
            .reader
            .read_line(&mut self.line)
            .await
            .map_err(|e| self.io(e))?;
        if n == 0 {
            return Err(LinkError::Closed);
        }
        let v: Value = serde_json::from_str(&self.line)
            .map_err(|e| LinkError::Protocol(format!("not JSON: {e}")))?;
        if v.get("event").and_then(Value::as_str) == Some("result") {
            let r = parse_result(v.get("result").unwrap_or(&Value::Null))?;
            if self.pending.len() == PENDING_MAX {
                self.pending.pop_front();
            }
            self.pending.push_back(r);
            return Ok(None);
        }
        if v.get("event").is_some() {
            return Ok(None);
        }
        Ok(Some(v))
    }

    /// Sends a request and waits for its reply (the `ok: true` object).
    async fn request(&mut self, mut req: Value) -> Result<Value, LinkError> {
        let id = self.next_id;
        self.next_id += 1;
        req["v"] = json!(1);
        req["id"] = json!(id);
        let mut text = req.to_string();
        text.push('\n');
        let timeout = self.timeout;
        let work = async {
            self.writer
                .write_all(text.as_bytes())
                .await
                .map_err(|e| self.io(e))?;
            loop {
                let Some(v) = self.read_line().await? else {
                    continue;
                };
                if v.get("id").and_then(Value::as_u64) != Some(id) {
                    continue;
                }
                if v.get("ok").and_then(Value::as_bool) == Some(true) {
                    return Ok(v);
                }
                let e = v.get("error").cloned().unwrap_or(Value::Null);
                let s = |k: &str| e.get(k).and_then(Value::as_str).unwrap_or("").to_owned();
                return Err(LinkError::Refused {
                    code: s("code"),
                    message: s("message"),
                });
            }
        };
        tokio::time::timeout(timeout, work)
            .await
            .map_err(|_| LinkError::Timeout(timeout))?
    }
}

impl DaemonConn for UnixConn {
    async fn status(&mut self) -> Result<Health, LinkError> {
        let v = self.request(json!({"cmd": "status"})).await?;
        let fault = v
            .get("status")
            .and_then(|s| s.get("fault"))
            .and_then(Value::as_bool)
            .ok_or_else(|| LinkError::Protocol("status without fault".into()))?;
        Ok(Health { fault })
    }

    async fn trigger(&mut self, t: &Trigger) -> Result<u64, LinkError> {
        let mut req = json!({"cmd": "trigger"});
        if let Some(p) = &t.part {
            req["part"] = json!(p);
        }
        if let Some(b) = t.roi {
            req["box"] = json!(b);
        }
        let v = self.request(req).await?;
        v.get("seq")
            .and_then(Value::as_u64)
            .ok_or_else(|| LinkError::Protocol("trigger reply without seq".into()))
    }

    async fn result(&mut self, seq: u64) -> Result<DaemonResult, LinkError> {
        loop {
            if let Some(i) = self.pending.iter().position(|r| r.seq == seq) {
                return self.pending.remove(i).ok_or(LinkError::Closed);
            }
            self.read_line().await?;
        }
    }
}
