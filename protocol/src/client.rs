//! Owns the blocking client: one Unix-socket connection to `dcsposed`, requests written as
//! [`Request`] lines, every line read back as a typed [`Message`], with a read timeout.
//! Events pushed between replies are kept, in order, for [`Client::next_event`].
//!
//! Used by `dcspose client`, the tests and the Modbus bridge; blocking on purpose (a client
//! of one daemon needs no runtime). Reads are bounded by `max_line` so that a broken peer
//! cannot grow the buffer without limit.

use std::collections::VecDeque;
use std::io::{self, BufRead, BufReader, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;

use crate::reply::{DecodeError, Event, Message, Reply, WireError};
use crate::request::{Command, Request};
use crate::result::{PoseResult, TriggerRequest};
use crate::status::StatusReport;

/// Longest line this client reads (a result line is under 1 KiB; `parts` may be longer).
const MAX_REPLY_LINE: u64 = 4 << 20;

/// A client failure, naming the socket.
#[derive(Debug)]
pub enum ClientError {
    /// Could not connect.
    Connect {
        /// The socket.
        path: PathBuf,
        /// The error.
        source: io::Error,
    },
    /// Reading or writing failed (a read timeout is `TimedOut` or `WouldBlock`).
    Io {
        /// The socket.
        path: PathBuf,
        /// The error.
        source: io::Error,
    },
    /// The daemon closed the connection.
    Closed(PathBuf),
    /// The daemon sent a line that is not protocol v1.
    Decode(DecodeError),
    /// The daemon answered with an error.
    Daemon(WireError),
}

impl std::fmt::Display for ClientError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClientError::Connect { path, source } => write!(
                f,
                "connecting to {} (is dcsposed running?): {source}",
                path.display()
            ),
            ClientError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            ClientError::Closed(p) => {
                write!(f, "{}: the daemon closed the connection", p.display())
            }
            ClientError::Decode(e) => write!(f, "bad line from the daemon: {e}"),
            ClientError::Daemon(e) => write!(f, "the daemon answered {e}"),
        }
    }
}

impl std::error::Error for ClientError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ClientError::Connect { source, .. } | ClientError::Io { source, .. } => Some(source),
            ClientError::Decode(e) => Some(e),
            _ => None,
        }
    }
}

impl ClientError {
    /// Whether this is a read timeout.
    pub fn is_timeout(&self) -> bool {
        matches!(self, ClientError::Io { source, .. }
            if matches!(source.kind(), io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock))
    }
}

impl From<DecodeError> for ClientError {
    fn from(e: DecodeError) -> Self {
        ClientError::Decode(e)
    }
}

/// One connection to the daemon.
#[derive(Debug)]
pub struct Client {
    path: PathBuf,
    reader: BufReader<UnixStream>,
    writer: UnixStream,
    events: VecDeque<Event>,
    next_id: u64,
    line: Vec<u8>,
}

impl Client {
    /// Connects to `path`; `timeout` bounds every read (`None`: wait forever).
    pub fn connect(path: &Path, timeout: Option<Duration>) -> Result<Self, ClientError> {
        let stream = UnixStream::connect(path).map_err(|source| ClientError::Connect {
            path: path.to_path_buf(),
            source,
        })?;
        let io = |source| ClientError::Io {
            path: path.to_path_buf(),
            source,
        };
        stream.set_read_timeout(timeout).map_err(io)?;
        stream.set_write_timeout(timeout).map_err(io)?;
        let writer = stream.try_clone().map_err(io)?;
        Ok(Self {
            path: path.to_path_buf(),
            reader: BufReader::new(stream),
            writer,
            events: VecDeque::new(),
            next_id: 1,
            line: Vec::new(),
        })
    }

    fn io(&self, source: io::Error) -> ClientError {
        ClientError::Io {
            path: self.path.clone(),
            source,
        }
    }

    /// Changes the read timeout (`None`: wait forever).
    pub fn set_timeout(&self, timeout: Option<Duration>) -> Result<(), ClientError> {
        self.writer
            .set_read_timeout(timeout)
            .map_err(|e| self.io(e))
    }

    /// Writes raw bytes (tests and the fuzzer send malformed lines this way).
    pub fn send_raw(&mut self, bytes: &[u8]) -> Result<(), ClientError> {
        self.writer.write_all(bytes).map_err(|e| self.io(e))
    }

    /// Writes one request; returns its id.
    pub fn send(&mut self, cmd: Command) -> Result<u64, ClientError> {
        let id = self.next_id;
        self.next_id += 1;
        let req = Request {
            id: Value::from(id),
            cmd,
        };
        self.send_raw(&req.to_line())?;
        Ok(id)
    }

    /// Reads the next line the daemon sends, whatever it is.
    pub fn recv(&mut self) -> Result<Message, ClientError> {
        self.line.clear();
        let n = (&mut self.reader)
            .take(MAX_REPLY_LINE)
            .read_until(b'\n', &mut self.line)
            .map_err(|e| ClientError::Io {
                path: self.path.clone(),
                source: e,
            })?;
        if n == 0 {
            return Err(ClientError::Closed(self.path.clone()));
        }
        Ok(Message::decode(&self.line)?)
    }

    /// The raw bytes of the line [`Client::recv`] read last (newline included).
    pub fn last_line(&self) -> &[u8] {
        &self.line
    }

    /// Reads until the next reply, keeping the events read on the way.
    pub fn reply(&mut self) -> Result<Reply, ClientError> {
        loop {
            match self.recv()? {
                Message::Reply(r) => return Ok(r),
                Message::Event(e) => self.events.push_back(e),
            }
        }
    }

    /// Sends `cmd` and returns its reply, an error reply as [`ClientError::Daemon`].
    pub fn call(&mut self, cmd: Command) -> Result<Reply, ClientError> {
        self.send(cmd)?;
        let r = self.reply()?;
        match r.body {
            Ok(_) => Ok(r),
            Err(e) => Err(ClientError::Daemon(e)),
        }
    }

    /// The next pushed event: one kept from before, or the next read.
    pub fn next_event(&mut self) -> Result<Event, ClientError> {
        if let Some(e) = self.events.pop_front() {
            return Ok(e);
        }
        match self.recv()? {
            Message::Event(e) => Ok(e),
            Message::Reply(r) => Err(ClientError::Decode(DecodeError(format!(
                "a reply (id {}) where an event was expected",
                r.id
            )))),
        }
    }

    /// `status`.
    pub fn status(&mut self) -> Result<StatusReport, ClientError> {
        Ok(self.call(Command::Status)?.status()?)
    }

    /// `trigger`: the number, and with `wait` the result.
    pub fn trigger(
        &mut self,
        request: TriggerRequest,
        wait: bool,
    ) -> Result<(u64, Option<PoseResult>), ClientError> {
        let r = self.call(Command::Trigger { request, wait })?;
        Ok((r.seq()?, if wait { r.result()? } else { None }))
    }

    /// `get`: the result with number `seq`, `None` on `not_found`.
    pub fn get(&mut self, seq: u64) -> Result<Option<PoseResult>, ClientError> {
        match self.call(Command::Get(seq)) {
            Ok(r) => Ok(r.result()?),
            Err(ClientError::Daemon(e)) if e.code == crate::ErrorCode::NotFound => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// `last`: the newest result.
    pub fn last(&mut self) -> Result<Option<PoseResult>, ClientError> {
        Ok(self.call(Command::Last)?.result()?)
    }

    /// `subscribe`: returns the number the next result will have.
    pub fn subscribe(&mut self) -> Result<u64, ClientError> {
        Ok(self.call(Command::Subscribe)?.next_seq()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reply::{reply_err, reply_ok, result_event};
    use crate::result::{Failure, Source};
    use crate::ErrorCode;
    use std::os::unix::net::UnixListener;

    /// A scripted peer: answers each request line with the next canned line(s).
    fn peer(dir: &Path, script: Vec<Vec<Value>>) -> (PathBuf, std::thread::JoinHandle<Vec<Value>>) {
        let path = dir.join("s.sock");
        let l = UnixListener::bind(&path).unwrap();
        let h = std::thread::spawn(move || {
            let (s, _) = l.accept().unwrap();
            let mut w = s.try_clone().unwrap();
            let mut seen = Vec::new();
            let mut lines = BufReader::new(s).lines();
            for answer in script {
                let line = lines.next().unwrap().unwrap();
                seen.push(serde_json::from_str(&line).unwrap());
                for a in answer {
                    w.write_all(&crate::frame(&a)).unwrap();
                }
            }
            seen
        });
        (path, h)
    }

    #[test]
    fn calls_keep_events_and_map_errors() {
        let dir = tempfile::tempdir().unwrap();
        let res = PoseResult::failed(
            5,
            1,
            Source::Gpio,
            &TriggerRequest::default(),
            Failure::Camera,
        );
        let (path, h) = peer(
            dir.path(),
            vec![
                vec![
                    result_event(&res),
                    reply_ok(&1.into(), serde_json::json!({"seq": 6})),
                ],
                vec![reply_err(&2.into(), ErrorCode::NotFound, "no 9")],
                vec![reply_err(&3.into(), ErrorCode::BadVersion, "v 1 only")],
            ],
        );
        let mut c = Client::connect(&path, Some(Duration::from_secs(5))).unwrap();
        let (seq, none) = c.trigger(TriggerRequest::default(), false).unwrap();
        assert_eq!((seq, none), (6, None));
        assert_eq!(c.next_event().unwrap(), Event::Result(Box::new(res)));
        assert_eq!(c.get(9).unwrap(), None);
        let e = c.status().unwrap_err();
        assert!(e.to_string().contains("bad_version"), "{e}");
        let seen = h.join().unwrap();
        assert_eq!(seen[0]["cmd"], "trigger");
        assert_eq!(
            seen[1],
            serde_json::json!({"v":1,"id":2,"cmd":"get","seq":9})
        );
        assert!(matches!(c.recv(), Err(ClientError::Closed(_))));
    }

    #[test]
    fn a_silent_daemon_times_out_and_a_missing_one_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("quiet.sock");
        let _l = UnixListener::bind(&path).unwrap();
        let mut c = Client::connect(&path, Some(Duration::from_millis(50))).unwrap();
        let e = c.status().unwrap_err();
        assert!(e.is_timeout(), "{e}");
        let e = Client::connect(&dir.path().join("none.sock"), None).unwrap_err();
        assert!(e.to_string().contains("none.sock"), "{e}");
    }
}
