//! `dcspose client`: talks to a running `dcsposed` over its PLC socket (docs/protocol.md),
//! one request per invocation, printing each reply or pushed event as one JSON line.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context};
use serde_json::{json, Value};

/// Arguments of `dcspose client`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The daemon's socket.
    #[arg(
        long,
        default_value = "/run/dcspose/dcsposed.sock",
        value_name = "PATH"
    )]
    pub socket: PathBuf,
    /// Seconds to wait for a reply (0: forever).
    #[arg(long, default_value_t = 30)]
    pub timeout: u64,
    /// The request.
    #[command(subcommand)]
    pub request: Request,
}

/// One request.
#[derive(Debug, clap::Subcommand)]
pub enum Request {
    /// Daemon and pipeline status.
    Status,
    /// Trigger a measurement and wait for its result.
    Trigger {
        /// Part to look for.
        #[arg(long)]
        part: Option<String>,
        /// Region of interest in pixels: x,y,w,h.
        #[arg(long = "box", value_name = "X,Y,W,H")]
        roi: Option<String>,
        /// Return at once with the sequence number instead of waiting for the result.
        #[arg(long)]
        no_wait: bool,
    },
    /// The newest result.
    Last,
    /// The result with sequence number N.
    Get {
        /// Sequence number.
        seq: u64,
    },
    /// Print every new result until interrupted.
    Subscribe,
    /// The parts whose banks are loaded.
    Parts,
    /// Trigger-to-result latency: COUNT triggers one after another on one connection,
    /// then a table of the client's round trip and the daemon's own timings.
    Bench {
        /// Triggers to send.
        #[arg(long, default_value_t = 50)]
        count: usize,
        /// Part to look for.
        #[arg(long)]
        part: Option<String>,
        /// Region of interest in pixels: x,y,w,h.
        #[arg(long = "box", value_name = "X,Y,W,H")]
        roi: Option<String>,
    },
}

fn parse_box(s: &str) -> anyhow::Result<[i32; 4]> {
    let v: Vec<i32> = s
        .split(',')
        .map(|p| p.trim().parse::<i32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--box {s:?}: expected four integers x,y,w,h"))?;
    match v.as_slice() {
        [x, y, w, h] if *w > 0 && *h > 0 => Ok([*x, *y, *w, *h]),
        _ => bail!("--box {s:?}: expected x,y,w,h with w and h > 0"),
    }
}

fn request_json(r: &Request) -> anyhow::Result<Value> {
    Ok(match r {
        Request::Status => json!({"v": 1, "id": 1, "cmd": "status"}),
        Request::Last => json!({"v": 1, "id": 1, "cmd": "last"}),
        Request::Parts => json!({"v": 1, "id": 1, "cmd": "parts"}),
        Request::Subscribe => json!({"v": 1, "id": 1, "cmd": "subscribe"}),
        Request::Get { seq } => json!({"v": 1, "id": 1, "cmd": "get", "seq": seq}),
        Request::Bench { part, roi, .. } => {
            let roi = roi.as_deref().map(parse_box).transpose()?;
            json!({"v": 1, "id": 1, "cmd": "trigger", "part": part, "box": roi, "wait": true})
        }
        Request::Trigger { part, roi, no_wait } => {
            let roi = roi.as_deref().map(parse_box).transpose()?;
            json!({"v": 1, "id": 1, "cmd": "trigger", "part": part, "box": roi, "wait": !no_wait})
        }
    })
}

/// Median and 99th percentile (nearest rank) of `v`, in the unit given.
fn median_p99(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    (at(0.5), at(0.99))
}

/// `dcspose client bench`: sequential triggers with `wait`, timed here and by the daemon.
fn bench(args: &Args, req: &Value, count: usize) -> anyhow::Result<()> {
    let stream = UnixStream::connect(&args.socket).with_context(|| {
        format!(
            "connecting to {} (is dcsposed running?)",
            args.socket.display()
        )
    })?;
    stream.set_read_timeout(Some(Duration::from_secs(args.timeout.max(1))))?;
    let mut w = stream.try_clone()?;
    let mut lines = BufReader::new(stream).lines();
    let (mut rtt, mut total, mut estimate, mut ok) = (Vec::new(), Vec::new(), Vec::new(), 0);
    for _ in 0..count {
        let t0 = std::time::Instant::now();
        writeln!(w, "{req}")?;
        let v: Value = loop {
            let line = lines.next().context("the daemon closed the connection")??;
            let v: Value = serde_json::from_str(&line)?;
            if v.get("event").is_none() {
                break v;
            }
        };
        rtt.push(t0.elapsed().as_secs_f64() * 1e3);
        if v["ok"] != true {
            bail!("{}: {}", v["error"]["code"], v["error"]["message"]);
        }
        let r = &v["result"];
        ok += usize::from(r["status"] == "ok");
        total.push(r["timings_us"]["total"].as_f64().unwrap_or(0.0) / 1e3);
        estimate.push(r["timings_us"]["estimate"].as_f64().unwrap_or(0.0) / 1e3);
        // Let the ok/ng pulse end, so the next trigger is not rejected as busy.
        std::thread::sleep(Duration::from_millis(250));
    }
    println!("{count} triggers, {ok} ok");
    println!("{:<44} {:>10} {:>10}", "latency (ms)", "median", "p99");
    for (name, v) in [
        ("client round trip (request to result line)", &mut rtt),
        ("daemon: trigger accepted to result", &mut total),
        ("daemon: estimate (crop-match-pose)", &mut estimate),
    ] {
        let (m, p) = median_p99(v);
        println!("{name:<44} {m:>10.1} {p:>10.1}");
    }
    Ok(())
}

/// Runs `dcspose client`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let req = request_json(&args.request)?;
    if let Request::Bench { count, .. } = args.request {
        anyhow::ensure!(count > 0, "--count must be at least 1");
        return bench(&args, &req, count);
    }
    let stream = UnixStream::connect(&args.socket).with_context(|| {
        format!(
            "connecting to {} (is dcsposed running?)",
            args.socket.display()
        )
    })?;
    let subscribe = matches!(args.request, Request::Subscribe);
    let timeout = (args.timeout > 0 && !subscribe).then(|| Duration::from_secs(args.timeout));
    stream.set_read_timeout(timeout)?;
    let mut w = stream.try_clone()?;
    writeln!(w, "{req}")?;
    let mut lines = BufReader::new(stream).lines();
    loop {
        let line = match lines.next() {
            Some(l) => l.with_context(|| format!("reading from {}", args.socket.display()))?,
            None => bail!(
                "{}: the daemon closed the connection",
                args.socket.display()
            ),
        };
        println!("{line}");
        let v: Value =
            serde_json::from_str(&line).with_context(|| format!("reply is not JSON: {line}"))?;
        if v.get("event").is_some() {
            continue; // a pushed result
        }
        if v["ok"] != true {
            bail!("{}: {}", v["error"]["code"], v["error"]["message"]);
        }
        if !subscribe {
            return Ok(());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_parsing() {
        assert_eq!(parse_box("1, 2,30,40").unwrap(), [1, 2, 30, 40]);
        assert!(parse_box("1,2,3")
            .unwrap_err()
            .to_string()
            .contains("x,y,w,h"));
        assert!(parse_box("1,2,0,4").is_err());
        assert!(parse_box("a,b,c,d")
            .unwrap_err()
            .to_string()
            .contains("integers"));
    }

    #[test]
    fn trigger_request() {
        let r = Request::Trigger {
            part: Some("obj_05".into()),
            roi: Some("1,2,3,4".into()),
            no_wait: false,
        };
        let v = request_json(&r).unwrap();
        assert_eq!(
            v,
            json!({"v":1,"id":1,"cmd":"trigger","part":"obj_05","box":[1,2,3,4],"wait":true})
        );
    }
}
