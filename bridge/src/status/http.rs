//! Owns the status page's HTTP/1.1 side, as small as a read-only page needs: the accept
//! loop (allow-list, at most [`MAX_CONNECTIONS`] at once), one request per connection
//! (`Connection: close`), its head bounded by [`MAX_HEAD`] bytes and [`READ_TIMEOUT`],
//! routing ([`route`]: GET only, three paths), and the responses.
//!
//! Overlay pictures are found by number ([`super::watch::find_overlay`]): no text of the
//! request is ever joined into a path.

use super::render::{self, Snapshot};
use super::watch::{find_overlay, now_ms, BridgeState, View};
use crate::config::Net;
use crate::server::Shared;
use std::path::PathBuf;
use std::sync::atomic::AtomicU32;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Semaphore;
use tokio_util::sync::CancellationToken;

/// Longest request head (request line and headers), bytes.
pub const MAX_HEAD: usize = 8 * 1024;
/// Longest wait for a whole request head.
pub const READ_TIMEOUT: Duration = Duration::from_secs(5);
/// Longest time to write one response.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(10);
/// Connections served at once (more are closed at once).
pub const MAX_CONNECTIONS: usize = 16;
/// Largest overlay file served, bytes.
pub const MAX_OVERLAY_BYTES: u64 = 16 << 20;

/// What a request asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Route {
    /// `/` (or `/index.html`): the page.
    Page,
    /// `/status.json`.
    Json,
    /// `/overlay/<seq>.png`.
    Overlay(u64),
}

/// A response.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Response {
    /// Status code.
    pub code: u16,
    /// `Content-Type`.
    pub content_type: &'static str,
    /// Body.
    pub body: Vec<u8>,
}

impl Response {
    fn text(code: u16, body: &str) -> Self {
        Self {
            code,
            content_type: "text/plain; charset=utf-8",
            body: format!("{code} {}: {body}\n", reason(code)).into_bytes(),
        }
    }

    /// The bytes on the wire.
    pub fn to_bytes(&self) -> Vec<u8> {
        let allow = if self.code == 405 {
            "Allow: GET\r\n"
        } else {
            ""
        };
        // A result's overlay never changes (numbers are not reused): browsers keep it
        // across the page's reloads instead of fetching it every few seconds.
        let cache = if self.code == 200 && self.content_type == "image/png" {
            "private, max-age=600"
        } else {
            "no-store"
        };
        let mut out = format!(
            "HTTP/1.1 {} {}\r\nContent-Type: {}\r\nContent-Length: {}\r\n{allow}\
             Cache-Control: {cache}\r\nX-Content-Type-Options: nosniff\r\n\
             X-Frame-Options: DENY\r\nContent-Security-Policy: default-src 'none'; \
             style-src 'unsafe-inline'; img-src 'self'\r\nConnection: close\r\n\r\n",
            self.code,
            reason(self.code),
            self.content_type,
            self.body.len(),
        )
        .into_bytes();
        out.extend_from_slice(&self.body);
        out
    }
}

fn reason(code: u16) -> &'static str {
    match code {
        200 => "OK",
        400 => "Bad Request",
        404 => "Not Found",
        405 => "Method Not Allowed",
        408 => "Request Timeout",
        431 => "Request Header Fields Too Large",
        _ => "Internal Server Error",
    }
}

/// Where the head ends (the index after its blank line), if it has ended.
pub fn head_end(buf: &[u8]) -> Option<usize> {
    let crlf = buf.windows(4).position(|w| w == b"\r\n\r\n").map(|i| i + 4);
    let lf = buf.windows(2).position(|w| w == b"\n\n").map(|i| i + 2);
    match (crlf, lf) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// Routes a request head: `Err` is the error response (400 bad request line, 405 not
/// GET, 404 unknown path).
pub fn route(head: &[u8]) -> Result<Route, Response> {
    let line = head.split(|&b| b == b'\n').next().unwrap_or_default();
    let line = std::str::from_utf8(line)
        .map_err(|_| Response::text(400, "the request line is not UTF-8"))?
        .trim_end_matches('\r');
    let mut parts = line.split(' ');
    let (Some(method), Some(target), Some(version), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(Response::text(400, "expected `METHOD /path HTTP/1.1`"));
    };
    if !version.starts_with("HTTP/1.") {
        return Err(Response::text(400, "HTTP/1.x only"));
    }
    if method != "GET" {
        return Err(Response::text(405, "this page is read-only: GET only"));
    }
    let path = target.split(['?', '#']).next().unwrap_or_default();
    match path {
        "/" | "/index.html" => Ok(Route::Page),
        "/status.json" => Ok(Route::Json),
        p => overlay_number(p)
            .map(Route::Overlay)
            .ok_or_else(|| Response::text(404, "no such page")),
    }
}

/// `n` of `/overlay/<n>.png` (decimal digits only).
fn overlay_number(path: &str) -> Option<u64> {
    let n = path.strip_prefix("/overlay/")?.strip_suffix(".png")?;
    if n.is_empty() || n.len() > 19 || !n.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    n.parse().ok()
}

/// What the page's requests read.
pub struct Site {
    /// The page's daemon client's view.
    pub view: View,
    /// The bridge's register table.
    pub regs: Shared,
    /// Open Modbus connections.
    pub modbus_clients: Arc<AtomicU32>,
    /// The capture folder.
    pub captures: Option<PathBuf>,
    /// Results listed.
    pub rows: usize,
    /// Seconds between reloads.
    pub refresh_s: u32,
}

impl Site {
    /// What a request shows now.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            bridge: BridgeState::read(&self.regs, &self.modbus_clients),
            daemon: self.view.snapshot(),
            rows: self.rows,
            refresh_s: self.refresh_s,
            now_ms: now_ms(),
        }
    }

    /// The response to one request head.
    pub async fn respond(&self, head: &[u8]) -> Response {
        match route(head) {
            Err(r) => r,
            Ok(Route::Page) => Response {
                code: 200,
                content_type: "text/html; charset=utf-8",
                body: render::page(&self.snapshot()).into_bytes(),
            },
            Ok(Route::Json) => Response {
                code: 200,
                content_type: "application/json",
                body: render::json(&self.snapshot()).to_string().into_bytes(),
            },
            Ok(Route::Overlay(seq)) => self.overlay(seq).await,
        }
    }

    async fn overlay(&self, seq: u64) -> Response {
        let Some(dir) = self.captures.clone() else {
            return Response::text(404, "no capture folder is configured (status.captures)");
        };
        let file = tokio::task::spawn_blocking(move || {
            let p = find_overlay(&dir, seq)?;
            let len = std::fs::metadata(&p).ok()?.len();
            (len <= MAX_OVERLAY_BYTES)
                .then(|| std::fs::read(&p).ok())
                .flatten()
        })
        .await
        .ok()
        .flatten();
        match file {
            Some(body) => Response {
                code: 200,
                content_type: "image/png",
                body,
            },
            None => Response::text(404, &format!("no overlay of result {seq}")),
        }
    }
}

/// Reads one request head; `Err` is the response to send instead (`None`: just close).
async fn read_head(s: &mut TcpStream) -> Result<Vec<u8>, Option<Response>> {
    let work = async {
        let mut buf = Vec::with_capacity(1024);
        let mut chunk = [0u8; 1024];
        loop {
            let n = s.read(&mut chunk).await.map_err(|_| None)?;
            if n == 0 {
                return Err(None);
            }
            buf.extend_from_slice(&chunk[..n]);
            if let Some(end) = head_end(&buf) {
                if end <= MAX_HEAD {
                    buf.truncate(end);
                    return Ok(buf);
                }
            }
            if buf.len() > MAX_HEAD {
                let msg = format!("the request head is over {MAX_HEAD} bytes");
                return Err(Some(Response::text(431, &msg)));
            }
        }
    };
    match tokio::time::timeout(READ_TIMEOUT, work).await {
        Ok(r) => r,
        Err(_) => Err(Some(Response::text(408, "no whole request in time"))),
    }
}

async fn connection(site: &Site, mut s: TcpStream) {
    let response = match read_head(&mut s).await {
        Ok(head) => site.respond(&head).await,
        Err(Some(r)) => r,
        Err(None) => return,
    };
    let bytes = response.to_bytes();
    let _ = tokio::time::timeout(WRITE_TIMEOUT, async {
        s.write_all(&bytes).await?;
        s.shutdown().await
    })
    .await;
}

/// Accepts browsers on `listener` until `stop`.
pub async fn serve(
    listener: TcpListener,
    allow: Vec<Net>,
    site: Arc<Site>,
    stop: CancellationToken,
) {
    let slots = Arc::new(Semaphore::new(MAX_CONNECTIONS));
    loop {
        let accepted = tokio::select! {
            _ = stop.cancelled() => return,
            a = listener.accept() => a,
        };
        let (stream, peer) = match accepted {
            Ok(a) => a,
            Err(e) => {
                // EMFILE and the like: back off instead of spinning.
                tracing::warn!("status page: accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        if !allow.iter().any(|n| n.contains(peer.ip())) {
            tracing::warn!(%peer, "status page: refused: not in status.allow");
            continue;
        }
        let Ok(permit) = slots.clone().try_acquire_owned() else {
            tracing::warn!(%peer, "status page: refused: {MAX_CONNECTIONS} connections are open");
            continue;
        };
        let site = site.clone();
        tokio::spawn(async move {
            connection(&site, stream).await;
            drop(permit);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registers::{Registers, WordOrder};
    use std::sync::Mutex;

    fn code(head: &str) -> u16 {
        match route(head.as_bytes()) {
            Ok(_) => 200,
            Err(r) => r.code,
        }
    }

    #[test]
    fn routes_get_only_and_three_paths() {
        let r = |h: &str| route(h.as_bytes()).ok();
        assert_eq!(r("GET / HTTP/1.1\r\n\r\n"), Some(Route::Page));
        assert_eq!(r("GET /?x=1 HTTP/1.0\r\n\r\n"), Some(Route::Page));
        assert_eq!(r("GET /status.json HTTP/1.1\r\n\r\n"), Some(Route::Json));
        assert_eq!(
            r("GET /overlay/17.png HTTP/1.1\r\n"),
            Some(Route::Overlay(17))
        );
        assert_eq!(
            r("GET /overlay/000017.png HTTP/1.1\r\n"),
            Some(Route::Overlay(17))
        );
        for m in ["POST", "PUT", "DELETE", "HEAD", "OPTIONS"] {
            assert_eq!(code(&format!("{m} / HTTP/1.1\r\n\r\n")), 405, "{m}");
        }
        for p in [
            "/x",
            "/status.json/",
            "/overlay/.png",
            "/overlay/-1.png",
            "/overlay/1.jpg",
            "/overlay/..%2f..%2fetc%2fpasswd.png",
            "/overlay/../../etc/passwd",
            "/overlay/99999999999999999999.png",
        ] {
            assert_eq!(code(&format!("GET {p} HTTP/1.1\r\n\r\n")), 404, "{p}");
        }
        for bad in [
            "GET /\r\n\r\n",
            "GET / SPDY/3\r\n\r\n",
            "GET  / HTTP/1.1\r\n",
            "\u{ff}\r\n",
        ] {
            assert_eq!(code(bad), 400, "{bad:?}");
        }
        let e = route(b"POST / HTTP/1.1\r\n\r\n").unwrap_err().to_bytes();
        let e = String::from_utf8(e).unwrap();
        assert!(
            e.starts_with("HTTP/1.1 405 Method Not Allowed\r\n")
                && e.contains("\r\nAllow: GET\r\n"),
            "{e}"
        );
    }

    #[test]
    fn head_ends_at_the_first_blank_line() {
        assert_eq!(head_end(b"GET / HTTP/1.1\r\nHost: a\r\n\r\nbody"), Some(27));
        assert_eq!(head_end(b"GET / HTTP/1.1\n\n"), Some(16));
        assert_eq!(head_end(b"GET / HTTP/1.1\r\nHost: a\r\n"), None);
    }

    /// Sends `request` from `from` and returns everything the server wrote back.
    async fn exchange(at: std::net::SocketAddr, from: &str, request: &[u8]) -> Vec<u8> {
        let sock = tokio::net::TcpSocket::new_v4().unwrap();
        sock.bind(format!("{from}:0").parse().unwrap()).unwrap();
        let mut s = sock.connect(at).await.unwrap();
        let _ = s.write_all(request).await;
        let mut out = Vec::new();
        let _ = s.read_to_end(&mut out).await;
        out
    }

    #[tokio::test]
    async fn the_server_keeps_its_allow_list_and_bounds_the_head() {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let at = listener.local_addr().unwrap();
        let stop = CancellationToken::new();
        let allow = vec![Net::parse("127.0.0.2").unwrap()];
        let task = tokio::spawn(serve(listener, allow, Arc::new(site(None)), stop.clone()));
        let get = b"GET /status.json HTTP/1.1\r\nHost: x\r\n\r\n";
        // A client that connects and says nothing holds up no one.
        let silent = tokio::net::TcpSocket::new_v4().unwrap();
        silent.bind("127.0.0.2:0".parse().unwrap()).unwrap();
        let _silent = silent.connect(at).await.unwrap();
        let refused = exchange(at, "127.0.0.1", get).await;
        assert!(refused.is_empty(), "closed without a reply: {refused:?}");
        let ok = String::from_utf8(exchange(at, "127.0.0.2", get).await).unwrap();
        assert!(ok.starts_with("HTTP/1.1 200 OK\r\n"), "{ok}");
        assert!(ok.contains("Content-Type: application/json\r\n"), "{ok}");
        let mut big = b"GET / HTTP/1.1\r\nX: ".to_vec();
        big.resize(MAX_HEAD + 1, b'a'); // all read before the reply: no reset
        let e = String::from_utf8(exchange(at, "127.0.0.2", &big).await).unwrap();
        assert!(e.starts_with("HTTP/1.1 431 "), "{e}");
        stop.cancel();
        task.await.unwrap();
    }

    fn site(captures: Option<PathBuf>) -> Site {
        Site {
            view: View::new(10),
            regs: Arc::new(Mutex::new(Registers::new(1, WordOrder::HighFirst))),
            modbus_clients: Arc::new(AtomicU32::new(3)),
            captures,
            rows: 5,
            refresh_s: 7,
        }
    }

    #[tokio::test]
    async fn responses_of_the_page_json_and_overlays() {
        let dir = tempfile::tempdir().unwrap();
        let s = site(Some(dir.path().to_path_buf()));
        let page = s.respond(b"GET / HTTP/1.1\r\n\r\n").await;
        assert_eq!(
            (page.code, page.content_type),
            (200, "text/html; charset=utf-8")
        );
        let html = String::from_utf8(page.body).unwrap();
        assert!(html.contains("<dd id=\"modbus-clients\">3</dd>"), "{html}");
        assert!(
            html.contains("<dd id=\"bridge-state\">fault</dd>"),
            "a new table is unreachable"
        );
        assert!(html.contains("not connected yet"));
        let j = s.respond(b"GET /status.json HTTP/1.1\r\n\r\n").await;
        let v: serde_json::Value = serde_json::from_slice(&j.body).unwrap();
        assert_eq!(v["bridge"]["fault"], "daemon unreachable");
        assert_eq!(v["link"]["up"], false);
        let missing = s.respond(b"GET /overlay/4.png HTTP/1.1\r\n\r\n").await;
        assert_eq!(missing.code, 404);
        let png = dir.path().join("000003/overlay/000004.png");
        std::fs::create_dir_all(png.parent().unwrap()).unwrap();
        std::fs::write(&png, b"\x89PNG fake").unwrap();
        let found = s.respond(b"GET /overlay/4.png HTTP/1.1\r\n\r\n").await;
        assert_eq!((found.code, found.content_type), (200, "image/png"));
        assert_eq!(found.body, b"\x89PNG fake");
        let wire = String::from_utf8_lossy(&found.to_bytes()).into_owned();
        assert!(
            wire.contains("Cache-Control: private, max-age=600\r\n"),
            "{wire}"
        );
        let wire = String::from_utf8_lossy(&missing.to_bytes()).into_owned();
        assert!(wire.contains("Cache-Control: no-store\r\n"), "{wire}");
        let none = site(None)
            .respond(b"GET /overlay/4.png HTTP/1.1\r\n\r\n")
            .await;
        assert_eq!(none.code, 404);
    }
}
