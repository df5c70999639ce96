//! Owns the daemon-to-client lines of protocol v1 (docs/protocol.md "Replies", "Events"):
//! the error codes, building reply, error and event lines (the daemon), and reading any
//! line back into a typed [`Message`] (clients).
//!
//! Replies carry `"v"`, `"id"`, `"ok"`, and on error `"error": {"code", "message"}`.
//! Pushed events carry `"event"` and no `"id"`.

use serde::{Deserialize, Serialize};
use serde_json::{json, Map, Value};

use crate::result::PoseResult;
use crate::status::StatusReport;
use crate::VERSION;

/// Error codes (the `error.code` strings).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// Not JSON, or not an object.
    BadJson,
    /// Missing or wrong fields.
    BadRequest,
    /// `v` is not 1.
    BadVersion,
    /// `cmd` unknown.
    UnknownCmd,
    /// Line longer than the limit.
    LineTooLong,
    /// No result with that number (never, or no longer kept).
    NotFound,
    /// The controller could not take the trigger (inbox full).
    Overloaded,
    /// Client limit reached; the connection is closed.
    TooManyClients,
    /// No request for too long; the connection is closed.
    IdleTimeout,
    /// The daemon is stopping.
    ShuttingDown,
}

impl ErrorCode {
    /// The wire string.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorCode::BadJson => "bad_json",
            ErrorCode::BadRequest => "bad_request",
            ErrorCode::BadVersion => "bad_version",
            ErrorCode::UnknownCmd => "unknown_cmd",
            ErrorCode::LineTooLong => "line_too_long",
            ErrorCode::NotFound => "not_found",
            ErrorCode::Overloaded => "overloaded",
            ErrorCode::TooManyClients => "too_many_clients",
            ErrorCode::IdleTimeout => "idle_timeout",
            ErrorCode::ShuttingDown => "shutting_down",
        }
    }
}

impl std::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A success reply with `fields` merged in.
pub fn reply_ok(id: &Value, fields: Value) -> Value {
    let mut m = Map::new();
    m.insert("v".into(), json!(VERSION));
    m.insert("id".into(), id.clone());
    m.insert("ok".into(), json!(true));
    if let Value::Object(f) = fields {
        m.extend(f);
    }
    Value::Object(m)
}

/// An error reply.
pub fn reply_err(id: &Value, code: ErrorCode, message: &str) -> Value {
    json!({"v": VERSION, "id": id, "ok": false, "error": {"code": code, "message": message}})
}

/// A pushed `result` event.
pub fn result_event(r: &PoseResult) -> Value {
    json!({"v": VERSION, "event": "result", "result": r})
}

/// A pushed `lagged` event: `skipped` results this subscriber missed.
pub fn lagged_event(skipped: u64) -> Value {
    json!({"v": VERSION, "event": "lagged", "skipped": skipped})
}

/// An error reply as read: its code and message.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct WireError {
    /// The code.
    pub code: ErrorCode,
    /// Human-readable detail.
    pub message: String,
}

impl std::fmt::Display for WireError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.code, self.message)
    }
}

/// A reply as read: the echoed id, and its fields or its error.
#[derive(Clone, Debug, PartialEq)]
pub struct Reply {
    /// The id the request carried (`null` if none or unreadable).
    pub id: Value,
    /// The reply's fields (without `v`, `id`, `ok`), or the error.
    pub body: Result<Map<String, Value>, WireError>,
}

/// A pushed event as read.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// A new result.
    Result(Box<PoseResult>),
    /// This subscriber missed `skipped` results (fetch them with `get`).
    Lagged(u64),
    /// An event this client does not know (ignored under the versioning rule).
    Other(String),
}

/// Any line the daemon sends.
#[derive(Clone, Debug, PartialEq)]
pub enum Message {
    /// The answer to a request.
    Reply(Reply),
    /// A pushed event.
    Event(Event),
}

/// A line the daemon sent that is not protocol v1, or a reply field that is missing or of
/// the wrong type; the text names what and shows the line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DecodeError(pub String);

impl std::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for DecodeError {}

impl Message {
    /// Reads one line (with or without its newline).
    pub fn decode(line: &[u8]) -> Result<Self, DecodeError> {
        let bad = |what: &str| DecodeError(format!("{what}: {}", String::from_utf8_lossy(line)));
        let v: Value = serde_json::from_slice(line).map_err(|e| bad(&format!("not JSON ({e})")))?;
        let Value::Object(mut m) = v else {
            return Err(bad("not a JSON object"));
        };
        if m.get("v").and_then(Value::as_u64) != Some(VERSION) {
            return Err(bad("not protocol v1"));
        }
        if let Some(ev) = m.get("event") {
            let name = ev
                .as_str()
                .ok_or_else(|| bad("\"event\" is not a string"))?;
            return Ok(Message::Event(match name {
                "result" => {
                    let r = m
                        .remove("result")
                        .ok_or_else(|| bad("result event without result"))?;
                    let r: PoseResult =
                        serde_json::from_value(r).map_err(|e| bad(&format!("result: {e}")))?;
                    Event::Result(Box::new(r))
                }
                "lagged" => Event::Lagged(
                    m.get("skipped")
                        .and_then(Value::as_u64)
                        .ok_or_else(|| bad("lagged event without skipped"))?,
                ),
                other => Event::Other(other.to_string()),
            }));
        }
        let id = m.remove("id").unwrap_or(Value::Null);
        m.remove("v");
        let body = match m.remove("ok") {
            Some(Value::Bool(true)) => Ok(m),
            Some(Value::Bool(false)) => {
                let e = m
                    .remove("error")
                    .ok_or_else(|| bad("error reply without error"))?;
                Err(serde_json::from_value(e).map_err(|e| bad(&format!("error: {e}")))?)
            }
            _ => return Err(bad("reply without \"ok\"")),
        };
        Ok(Message::Reply(Reply { id, body }))
    }
}

impl Reply {
    /// The fields of a success reply, or its error.
    pub fn ok(&self) -> Result<&Map<String, Value>, &WireError> {
        self.body.as_ref()
    }

    /// The error code, if this is an error reply.
    pub fn code(&self) -> Option<ErrorCode> {
        self.body.as_ref().err().map(|e| e.code)
    }

    fn field<T: serde::de::DeserializeOwned>(&self, name: &str) -> Result<T, DecodeError> {
        let f = self.body.as_ref().map_err(|e| DecodeError(e.to_string()))?;
        let v = f.get(name).cloned().unwrap_or(Value::Null);
        serde_json::from_value(v).map_err(|e| DecodeError(format!("reply field {name}: {e}")))
    }

    /// `seq` (trigger).
    pub fn seq(&self) -> Result<u64, DecodeError> {
        self.field("seq")
    }

    /// `result` (trigger with wait, last, get); `None` for `last` before any result.
    pub fn result(&self) -> Result<Option<PoseResult>, DecodeError> {
        self.field("result")
    }

    /// `status` (status).
    pub fn status(&self) -> Result<StatusReport, DecodeError> {
        self.field("status")
    }

    /// `parts` (parts).
    pub fn parts(&self) -> Result<Vec<String>, DecodeError> {
        self.field("parts")
    }

    /// `next_seq` (subscribe).
    pub fn next_seq(&self) -> Result<u64, DecodeError> {
        self.field("next_seq")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::result::{Failure, Source, TriggerRequest};

    #[test]
    fn replies_have_version_id_and_ok() {
        let r = reply_ok(&json!(3), json!({"seq": 9}));
        assert_eq!(r, json!({"v":1,"id":3,"ok":true,"seq":9}));
        let e = reply_err(&Value::Null, ErrorCode::LineTooLong, "too long");
        assert_eq!(e["error"]["code"], "line_too_long");
        assert_eq!(e["ok"], false);
    }

    #[test]
    fn every_line_the_daemon_writes_reads_back() {
        let line = |v: &Value| Message::decode(&crate::frame(v)).unwrap();
        let Message::Reply(r) = line(&reply_ok(&json!("a"), json!({"seq": 9}))) else {
            panic!()
        };
        assert_eq!((r.id.clone(), r.seq().unwrap()), (json!("a"), 9));
        let Message::Reply(r) = line(&reply_err(&json!(1), ErrorCode::NotFound, "no 5")) else {
            panic!()
        };
        assert_eq!(r.code(), Some(ErrorCode::NotFound));
        assert!(r.seq().unwrap_err().0.contains("no 5"));
        let res = PoseResult::failed(
            4,
            1,
            Source::Socket,
            &TriggerRequest::default(),
            Failure::Busy,
        );
        assert_eq!(
            line(&result_event(&res)),
            Message::Event(Event::Result(Box::new(res)))
        );
        assert_eq!(line(&lagged_event(12)), Message::Event(Event::Lagged(12)));
        let Message::Reply(r) = line(&reply_ok(&json!(2), json!({"result": null}))) else {
            panic!()
        };
        assert_eq!(r.result().unwrap(), None);
        for bad in [
            &b"{not json"[..],
            b"[1]",
            br#"{"v":2,"ok":true}"#,
            br#"{"v":1}"#,
        ] {
            assert!(Message::decode(bad).is_err(), "{bad:?}");
        }
    }
}
