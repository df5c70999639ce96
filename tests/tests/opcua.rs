//! dcspose-opcua end to end with a real client that no one here wrote: Python `asyncua`
//! (PyPI, in the project's venv) runs `tests/opcua/client.py` against the real
//! `dcspose-opcua` process and the real `dcsposed` process on a recorded frame (the real
//! estimator where ONNX Runtime is present, as in `bridge.rs`), loopback only. The
//! script does the OPC UA checks (docs/opcua.md "Tests"); this side makes the
//! certificates with `dcspose-opcua client-cert` / `trust`, starts both services, kills
//! and restarts the daemon when the script asks, and checks that the script finished.
//!
//! Ignored in `cargo test --workspace` (they need the venv's asyncua); scripts/test.sh runs
//! them all (`--ignored`) as its own step. `DCSPOSE_OPCUA_LATENCY_JOBS=n` makes the first's
//! script time n more jobs from `StartSingleJob` to `ResultReady` and print the figures;
//! the soak (`tests/opcua/soak.py`: 8 subscribed clients, 1 job/s for
//! `DCSPOSE_OPCUA_SOAK_S` seconds, default 60; 600 by hand, docs/benchmarks.md) and the
//! same soak with a secure channel renewal every 1.5 s (30 s) follow.

use dcspose_tests::{repo_root, Setup, PART};
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

fn run(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{cmd:?}: {out:?}");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A free loopback TCP port (bound, then released).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

struct Server(Child);

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The recording, the real daemon on it, and a running dcspose-opcua with a trusted
/// client certificate, an untrusted one and a user `plc`.
/// (Fields drop in order: the server, then the daemon, then the recording's folder.)
struct Cell {
    server: Server,
    daemon: Option<dcspose_tests::Process>,
    dir: PathBuf,
    port: u16,
    setup: Setup,
}

const URI: &str = "urn:dcspose:test-client";
const PASSWORD: &str = "correct horse";

impl Cell {
    fn start(max_sessions: u32) -> Cell {
        let nodeset = dcspose_bop::data::shared_data_dir_from(&repo_root())
            .map(|d| d.join("opcua/Opc.Ua.MachineVision.NodeSet2.xml"))
            .filter(|p| p.is_file())
            .expect("../shared/data/opcua/Opc.Ua.MachineVision.NodeSet2.xml");
        let setup = Setup::new("opcua");
        let daemon = Some(setup.daemon(""));
        let dir = setup.dir.join("opcua");
        std::fs::create_dir_all(&dir).unwrap();
        let pw = dir.join("plc.password");
        std::fs::write(&pw, format!("{PASSWORD}\n")).unwrap();
        std::fs::set_permissions(&pw, std::os::unix::fs::PermissionsExt::from_mode(0o600)).unwrap();
        let port = free_port();
        let config = dir.join("opcua.toml");
        std::fs::write(
            &config,
            format!(
                "[server]\nbind = \"127.0.0.1\"\nport = {port}\npki-dir = \"pki\"\n\
                 max-sessions = {max_sessions}\n\n[[users]]\nname = \"plc\"\n\
                 password-file = \"plc.password\"\n\n[[users]]\nname = \"operator\"\n\
                 certificate = \"operator.der\"\n\n[daemon]\nsocket = \"{socket}\"\n\
                 status-interval-ms = 50\nreconnect-max-ms = 200\n\n[model]\nnodeset = \"{nodeset}\"\n",
                socket = setup.socket.display(),
                nodeset = nodeset.display(),
            ),
        )
        .unwrap();
        let opcua = dcspose_tests::built_binary("dcspose-opcua");
        let host = run(&mut Command::new("hostname")).trim().to_owned();
        // The certificate user's certificate first: the config names it.
        for who in ["client", "untrusted", "operator"] {
            run(Command::new(&opcua)
                .arg("client-cert")
                .arg("--cert")
                .arg(dir.join(format!("{who}.der")))
                .arg("--key")
                .arg(dir.join(format!("{who}.pem")))
                .args(["--uri", URI, "--host", &host]));
        }
        run(Command::new(&opcua).args(["check", "-c"]).arg(&config));
        let cert_line = run(Command::new(&opcua).args(["cert", "-c"]).arg(&config));
        assert!(cert_line.starts_with("made: "), "{cert_line}");
        run(Command::new(&opcua)
            .args(["trust", "-c"])
            .arg(&config)
            .arg(dir.join("client.der")));
        let log = std::fs::File::create(dir.join("opcua.log")).unwrap();
        let server = Server(
            Command::new(&opcua)
                .args(["serve", "-c"])
                .arg(&config)
                .env("RUST_LOG", "info")
                .stdout(Stdio::null())
                .stderr(log)
                .spawn()
                .unwrap(),
        );
        Cell {
            server,
            daemon,
            dir,
            port,
            setup,
        }
    }

    /// `script` with the arguments every script takes.
    fn python(&self, script: &str) -> Command {
        let python = repo_root().join(".venv/bin/python");
        assert!(
            python.is_file(),
            "{} is missing (scripts/setup.sh)",
            python.display()
        );
        let b = self.setup.bbox;
        let mut c = Command::new(python);
        c.arg(repo_root().join("tests/opcua").join(script))
            .arg("--url")
            .arg(format!("opc.tcp://127.0.0.1:{}/", self.port))
            .arg("--server-cert")
            .arg(self.dir.join("pki/own/cert.der"))
            .arg("--client-cert")
            .arg(self.dir.join("client.der"))
            .arg("--client-key")
            .arg(self.dir.join("client.pem"))
            .args(["--client-uri", URI, "--user", "plc", "--password", PASSWORD])
            .arg("--user-cert")
            .arg(self.dir.join("operator.der"))
            .arg("--user-key")
            .arg(self.dir.join("operator.pem"))
            .args(["--part", PART])
            .arg("--box")
            .arg(format!("{},{},{},{}", b.x, b.y, b.w, b.h));
        c
    }

    fn server_log(&self) -> String {
        std::fs::read_to_string(self.dir.join("opcua.log")).unwrap_or_default()
    }
}

/// `NAME ms ms ..` (the script's times) as the figures docs/benchmarks.md gives, with the
/// workspace's one percentile definition (nearest rank, `dcspose_protocol::percentile`).
fn latency_line(samples: &str) -> String {
    let mut it = samples.split_whitespace();
    let name = it.next().unwrap_or("?");
    let mut v: Vec<f64> = it.map(|x| x.parse().unwrap()).collect();
    let (median, p99) = dcspose_protocol::percentile::median_p99(&mut v);
    format!(
        "LATENCY {name} jobs={} median_ms={median:.2} p99_ms={p99:.2} min_ms={:.2} max_ms={:.2} \
         (nearest rank)",
        v.len(),
        v.first().copied().unwrap_or(f64::NAN),
        v.last().copied().unwrap_or(f64::NAN),
    )
}

#[test]
#[ignore = "needs Python asyncua in .venv; scripts/test.sh runs it"]
fn a_python_asyncua_client_runs_a_job_through_the_vision_system() {
    let mut cell = Cell::start(4);
    let latency = std::env::var("DCSPOSE_OPCUA_LATENCY_JOBS").unwrap_or_else(|_| "0".into());
    let mut py = cell
        .python("client.py")
        .arg("--untrusted-cert")
        .arg(cell.dir.join("untrusted.der"))
        .arg("--untrusted-key")
        .arg(cell.dir.join("untrusted.pem"))
        .arg("--socket")
        .arg(&cell.setup.socket)
        .args(["--latency-jobs", &latency])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut to_py = py.stdin.take().unwrap();
    let from_py = BufReader::new(py.stdout.take().unwrap());
    let b = cell.setup.bbox;
    let mut done = false;
    for line in from_py.lines() {
        let line = line.unwrap();
        match line.as_str() {
            "KILL" => {
                cell.daemon.take().unwrap().kill();
                writeln!(to_py, "killed").unwrap();
            }
            "START" => {
                cell.daemon = Some(cell.setup.daemon(""));
                // A job numbered at once, maybe before the server's link is back: its
                // result must still reach the OPC UA client.
                let req = dcspose_protocol::TriggerRequest {
                    part: dcspose_protocol::result::part_name(PART),
                    roi: Some([b.x, b.y, b.w, b.h]),
                    flange: None,
                };
                let (seq, _) = dcspose_tests::connect_blocking(&cell.setup.socket)
                    .trigger(req, false)
                    .unwrap();
                writeln!(to_py, "{seq}").unwrap();
            }
            "DONE" => done = true,
            other => match other.strip_prefix("LATENCY ") {
                Some(samples) => println!("{}", latency_line(samples)),
                None => println!("{other}"),
            },
        }
        to_py.flush().unwrap();
    }
    let st = py.wait().unwrap();
    assert!(
        st.success() && done,
        "the asyncua client failed ({st}); dcspose-opcua's log:\n{}",
        cell.server_log()
    );
    // The untrusted client's certificate was refused by the server, which kept it in
    // rejected/ for an administrator to trust or not.
    let rejected: Vec<_> = std::fs::read_dir(cell.dir.join("pki/rejected"))
        .unwrap()
        .collect();
    assert_eq!(rejected.len(), 1, "pki/rejected: {rejected:?}");
}

/// `tests/opcua/soak.py`: 8 subscribed clients, one job a second for `seconds`, with
/// `extra` arguments; fails on a missed event, a memory bound or a failed renewal count.
fn soak(seconds: &str, extra: &[&str]) {
    let cell = Cell::start(10);
    let out = cell
        .python("soak.py")
        .args(["--clients", "8", "--seconds", seconds])
        .args(extra)
        .arg("--server-pid")
        .arg(cell.server.0.id().to_string())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    print!("{text}");
    assert!(
        out.status.success() && text.contains("missed=0"),
        "soak failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        cell.server_log()
    );
}

#[test]
#[ignore = "needs Python asyncua in .venv; scripts/test.sh runs it (60 s; 600 s by hand)"]
fn soak_eight_subscribed_clients_one_job_per_second() {
    let seconds = std::env::var("DCSPOSE_OPCUA_SOAK_S").unwrap_or_else(|_| "60".into());
    soak(&seconds, &[]);
}

/// Regression test for the secure channel renewal that lost a client's channel in the
/// 10-minute soak (docs/opcua.md "Known limits"): a 2 s token lifetime, so every client
/// renews its channel every 1.5 s (at least 12 times in the 30 s of jobs) and must lose
/// no event. Fails without the patched async-opcua-server (vendor/README.md): from the
/// second renewal on, a request the client secured with the previous token while its
/// renewal was in flight found no keys and closed the connection.
#[test]
#[ignore = "needs Python asyncua in .venv; scripts/test.sh runs it"]
fn secure_channel_renewals_every_1_5_s_lose_no_event() {
    soak(
        "30",
        &["--token-lifetime-ms", "2000", "--min-renewals", "12"],
    );
}
