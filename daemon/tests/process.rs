//! The `dcsposed` binary as systemd runs it: `READY=1` and watchdog pings on a fake
//! `$NOTIFY_SOCKET`, `SIGHUP` reload, `SIGTERM` clean stop (configuration exit codes:
//! tests/config.rs).

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::{UnixDatagram, UnixStream};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_dcsposed");

/// Collects notify datagrams until one contains `want` (hang guard only).
fn wait_for(sock: &UnixDatagram, want: &str, seen: &mut Vec<String>) {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut buf = [0u8; 4096];
    while Instant::now() < deadline {
        if let Ok(n) = sock.recv(&mut buf) {
            let msg = String::from_utf8_lossy(&buf[..n]).to_string();
            let hit = msg.lines().any(|l| l == want);
            seen.push(msg);
            if hit {
                return;
            }
        }
    }
    panic!("no {want} from dcsposed; got {seen:?}");
}

fn kill(pid: u32, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig} {pid}");
}

#[test]
fn notify_ready_watchdog_reload_and_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let notify_path = dir.path().join("notify");
    let notify = UnixDatagram::bind(&notify_path).unwrap();
    notify
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let sock = dir.path().join("d.sock");
    let mut child = Command::new(BIN)
        .args(["--fake-estimator", "--fake-delay-ms", "1", "--socket"])
        .arg(&sock)
        .arg("--state-dir")
        .arg(dir.path().join("state"))
        .env("NOTIFY_SOCKET", &notify_path)
        .env("WATCHDOG_USEC", "400000")
        .env_remove("WATCHDOG_PID")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut seen = Vec::new();
    wait_for(&notify, "READY=1", &mut seen);
    // READY comes after the socket listens.
    let mut s = UnixStream::connect(&sock).expect("socket is up at READY");
    s.write_all(b"{\"v\":1,\"id\":1,\"cmd\":\"trigger\",\"wait\":true}\n")
        .unwrap();
    let mut line = String::new();
    BufReader::new(s.try_clone().unwrap())
        .read_line(&mut line)
        .unwrap();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(v["result"]["status"], "ok", "{line}");
    wait_for(&notify, "WATCHDOG=1", &mut seen);
    kill(child.id(), "-HUP");
    wait_for(&notify, "RELOADING=1", &mut seen);
    wait_for(&notify, "READY=1", &mut seen);
    kill(child.id(), "-TERM");
    wait_for(&notify, "STOPPING=1", &mut seen);
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        assert!(
            Instant::now() < deadline,
            "dcsposed did not exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(status.success(), "exit {status:?}; stderr:\n{err}");
    assert!(err.contains("SIGHUP") && err.contains("SIGTERM"), "{err}");
    assert!(!sock.exists(), "socket removed on exit");
}

#[test]
fn refuses_to_replace_a_regular_file_at_the_socket_path() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.sock");
    std::fs::write(&path, b"not a socket").unwrap();
    let out = Command::new(BIN)
        .args(["--fake-estimator", "--socket"])
        .arg(&path)
        .arg("--state-dir")
        .arg(dir.path().join("state"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(70));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not a socket") && err.contains("d.sock"),
        "{err}"
    );
    assert_eq!(std::fs::read(&path).unwrap(), b"not a socket");
}
