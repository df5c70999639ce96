//! Owns `dcspose client fuzz` and `dcspose client load`: bounded probes of a running
//! daemon over its Unix socket (nothing else is reached; both stop by themselves), for the
//! figures of issue 10 in docs/benchmarks.md.
//!
//! - fuzz: malformed inputs of many kinds on one connection, each line answered by exactly
//!   one reply, while a second connection times `status`; then checks the daemon still
//!   answers.
//! - load: `clients` connections triggering at `rate` per second in all, mixed `wait` and
//!   not, with `get` of each result as soon as it is seen; a subscriber checks order; at
//!   the end every acknowledged number is fetched again. Counts seq gaps, duplicates,
//!   out-of-order events and `get` misses (all must be 0), busy results and status latency.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use dcspose_protocol::{Client, Event, Failure, Message, Outcome, TriggerRequest};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Times `status` on its own connection every 5 ms until stopped; returns the latencies
/// in ms.
fn status_prober(sock: &Path, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Vec<f64>> {
    let sock = sock.to_path_buf();
    std::thread::spawn(move || {
        let mut out = Vec::new();
        let Ok(mut c) = Client::connect(&sock, Some(Duration::from_secs(30))) else {
            return out;
        };
        while !stop.load(Ordering::Relaxed) {
            let t0 = Instant::now();
            if c.status().is_err() {
                out.push(f64::INFINITY);
                return out;
            }
            out.push(t0.elapsed().as_secs_f64() * 1e3);
            std::thread::sleep(Duration::from_millis(5));
        }
        out
    })
}

fn worst_median(v: &mut [f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    (v[v.len() - 1], v[v.len() / 2])
}

/// The malformed-input kinds.
const KINDS: [&str; 13] = [
    "truncated JSON",
    "huge line",
    "wrong types",
    "binary",
    "deep nesting",
    "unknown command",
    "bad version",
    "not an object",
    "invalid UTF-8",
    "huge numbers and boxes",
    "long strings",
    "mutated valid request",
    "large request under the limit",
];

const VALID: [&str; 5] = [
    r#"{"v":1,"id":1,"cmd":"status"}"#,
    r#"{"v":1,"id":2,"cmd":"get","seq":0}"#,
    r#"{"v":1,"id":3,"cmd":"last"}"#,
    r#"{"v":1,"id":4,"cmd":"parts"}"#,
    r#"{"v":1,"id":5,"cmd":"trigger","part":"x","box":[1,2,3,4]}"#,
];

/// One malformed (or, for the last kind, merely large) line of `kind`, within `max_line`
/// bytes with its newline unless it is meant to be too long.
fn malformed(kind: usize, rng: &mut ChaCha8Rng, max_line: usize) -> Vec<u8> {
    let valid = VALID[rng.random_range(0..VALID.len())].as_bytes();
    let mut line = match kind {
        0 => valid[..rng.random_range(1..valid.len())].to_vec(),
        1 => {
            let mut l = br#"{"v":1,"cmd":"status","pad":""#.to_vec();
            l.resize(max_line + rng.random_range(1..4096), b'a');
            l
        }
        2 => {
            let bad = [
                r#"{"v":1,"cmd":5}"#,
                r#"{"v":"1","cmd":"status"}"#,
                r#"{"v":1,"cmd":"get","seq":-1}"#,
                r#"{"v":1,"cmd":"get","seq":"x"}"#,
                r#"{"v":1,"cmd":"get","seq":1.5}"#,
                r#"{"v":1,"cmd":"trigger","box":["a",2,3,4]}"#,
                r#"{"v":1,"cmd":"trigger","wait":"yes"}"#,
                r#"{"v":1,"cmd":"trigger","part":123}"#,
                r#"{"v":1,"cmd":"trigger","box":{"x":1}}"#,
                r#"{"v":null,"cmd":null}"#,
            ];
            bad[rng.random_range(0..bad.len())].as_bytes().to_vec()
        }
        3 => (0..rng.random_range(1..512))
            .map(|_| rng.random::<u8>())
            .collect(),
        4 => {
            let depth = rng.random_range(100..20_000);
            let open = if rng.random_bool(0.5) { b'[' } else { b'{' };
            let mut l = vec![open; depth];
            if open == b'{' {
                l = br#"{"a":"#.repeat(depth);
            }
            l
        }
        5 => format!(r#"{{"v":1,"cmd":"x{}"}}"#, rng.random::<u32>()).into_bytes(),
        6 => format!(r#"{{"v":{},"cmd":"status"}}"#, rng.random_range(2..1000)).into_bytes(),
        7 => [&b"[1,2,3]"[..], b"\"status\"", b"42", b"null", b"true"][rng.random_range(0..5)]
            .to_vec(),
        8 => {
            let mut l = br#"{"v":1,"cmd":"status","x":""#.to_vec();
            l.extend([0xff, 0xfe, 0xc3, 0x28]);
            l.extend(br#""}"#);
            l
        }
        9 => {
            let n = [
                "2147483647",
                "-2147483648",
                "9223372036854775807",
                "18446744073709551615",
                "1e400",
                "-0",
            ];
            let a = n[rng.random_range(0..n.len())];
            format!(r#"{{"v":1,"cmd":"trigger","part":"x","box":[{a},0,1,{a}]}}"#).into_bytes()
        }
        10 => format!(
            r#"{{"v":1,"id":"{}","cmd":"trigger","part":"{}"}}"#,
            "i".repeat(rng.random_range(0..8000)),
            "p".repeat(rng.random_range(33..4000))
        )
        .into_bytes(),
        12 => {
            // Slow to parse: an array of numbers filling the line limit.
            let mut l = br#"{"v":1,"cmd":"status","pad":["#.to_vec();
            while l.len() + 8 < max_line {
                l.extend_from_slice(b"1,");
            }
            l.extend_from_slice(b"1]}");
            l
        }
        _ => {
            let mut l = valid.to_vec();
            for _ in 0..rng.random_range(1..4) {
                let i = rng.random_range(0..l.len());
                l[i] = rng.random();
            }
            l
        }
    };
    for b in line.iter_mut() {
        if *b == b'\n' {
            *b = b' ';
        }
    }
    line.push(b'\n');
    line
}

/// `dcspose client fuzz`.
pub fn fuzz(sock: &Path, count: usize, seed: u64, max_line: usize) -> anyhow::Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    let prober = status_prober(sock, stop.clone());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut c = Client::connect(sock, Some(Duration::from_secs(30)))?;
    let mut by_kind = [0usize; KINDS.len()];
    let mut codes: BTreeMap<String, usize> = BTreeMap::new();
    let (mut connections, mut results) = (1, 0);
    let t0 = Instant::now();
    for i in 0..count {
        let kind = i % KINDS.len();
        let line = malformed(kind, &mut rng, max_line);
        by_kind[kind] += 1;
        let blank = line.iter().all(u8::is_ascii_whitespace);
        c.send_raw(&line)?;
        if blank {
            continue;
        }
        // Exactly one reply per line (pushed results, if a mutation triggered, skipped).
        let reply = loop {
            match c.recv() {
                Ok(Message::Reply(r)) => break Ok(r),
                Ok(Message::Event(_)) => results += 1,
                Err(e) => break Err(e),
            }
        };
        match reply {
            Ok(r) => {
                let code = r.code().map_or("ok".to_string(), |c| c.to_string());
                *codes.entry(code).or_default() += 1;
            }
            Err(e) => {
                // The daemon closed this connection: count why, open a new one.
                *codes.entry(format!("closed ({e})")).or_default() += 1;
                c = Client::connect(sock, Some(Duration::from_secs(30)))?;
                connections += 1;
            }
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    let mut lat = prober.join().unwrap_or_default();
    let st = Client::connect(sock, Some(Duration::from_secs(5)))?
        .status()
        .context("the daemon does not answer status after the fuzzing")?;
    let (worst, median) = worst_median(&mut lat);
    println!("{count} malformed inputs in {secs:.1} s on {connections} connection(s), seed {seed}");
    for (k, n) in KINDS.iter().zip(by_kind) {
        println!("  {k:<26} {n:>8}");
    }
    println!("replies by code:");
    for (code, n) in &codes {
        println!("  {code:<26} {n:>8}");
    }
    println!("result events seen (mutations that triggered): {results}");
    println!(
        "status during the run: {} probes, median {median:.2} ms, worst {worst:.2} ms",
        lat.len()
    );
    println!(
        "after: daemon answers status (uptime {} s, next seq {})",
        st.uptime_s, st.next_seq
    );
    Ok(())
}

/// What one load client saw.
#[derive(Default)]
struct Tally {
    acked: Vec<u64>,
    busy: usize,
    get_misses: usize,
    overloaded: usize,
}

/// `dcspose client load`.
pub fn load(sock: &Path, clients: usize, rate: f64, seconds: f64) -> anyhow::Result<()> {
    anyhow::ensure!(
        clients > 0 && rate > 0.0 && seconds > 0.0,
        "--clients, --rate and --seconds must be positive"
    );
    anyhow::ensure!(seconds <= 600.0, "--seconds is at most 600");
    let stop = Arc::new(AtomicBool::new(false));
    let prober = status_prober(sock, stop.clone());
    let mut sub = Client::connect(sock, Some(Duration::from_secs(30)))?;
    let first = sub.subscribe()?;
    let seen = Arc::new(Mutex::new((Vec::<u64>::new(), 0usize)));
    let sub_thread = {
        let (stop, seen) = (stop.clone(), seen.clone());
        sub.set_timeout(Some(Duration::from_millis(200)))?;
        std::thread::spawn(move || loop {
            match sub.next_event() {
                Ok(Event::Result(r)) => seen.lock().unwrap().0.push(r.seq),
                Ok(Event::Lagged(n)) => seen.lock().unwrap().1 += n as usize,
                Ok(Event::Other(_)) => {}
                Err(e) if e.is_timeout() && !stop.load(Ordering::Relaxed) => {}
                Err(_) => return,
            }
        })
    };
    let period = Duration::from_secs_f64(clients as f64 / rate);
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let tally = Arc::new(Mutex::new(Tally::default()));
    let workers: Vec<_> = (0..clients)
        .map(|i| {
            let (sock, tally) = (sock.to_path_buf(), tally.clone());
            std::thread::spawn(move || -> anyhow::Result<()> {
                let mut c = Client::connect(&sock, Some(Duration::from_secs(30)))?;
                let mut next = Instant::now() + period.mul_f64(i as f64 / clients as f64);
                let mut n = 0u64;
                while Instant::now() < end {
                    std::thread::sleep(next.saturating_duration_since(Instant::now()));
                    next += period;
                    n += 1;
                    let wait = (n + i as u64).is_multiple_of(2);
                    let r = c.trigger(TriggerRequest::default(), wait);
                    let mut t = tally.lock().unwrap();
                    match r {
                        Ok((seq, res)) => {
                            t.acked.push(seq);
                            if let Some(res) = res {
                                t.busy +=
                                    usize::from(res.outcome == Outcome::Failed(Failure::Busy));
                                drop(t);
                                // The result is published: get must find it now.
                                let found = c.get(seq)?.is_some();
                                tally.lock().unwrap().get_misses += usize::from(!found);
                            }
                        }
                        Err(dcspose_protocol::ClientError::Daemon(e))
                            if e.code == dcspose_protocol::ErrorCode::Overloaded =>
                        {
                            t.overloaded += 1
                        }
                        Err(e) => return Err(e.into()),
                    }
                }
                Ok(())
            })
        })
        .collect();
    for w in workers {
        w.join()
            .map_err(|_| anyhow::anyhow!("a load client panicked"))??;
    }
    // Let the last results arrive, then fetch every acknowledged number once more.
    let mut c = Client::connect(sock, Some(Duration::from_secs(30)))?;
    let deadline = Instant::now() + Duration::from_secs(30);
    while c.status()?.phase != dcspose_protocol::Phase::Idle && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    stop.store(true, Ordering::Relaxed);
    let _ = sub_thread.join();
    let mut lat = prober.join().unwrap_or_default();
    let t = std::mem::take(&mut *tally.lock().unwrap());
    let mut end_misses = 0;
    for &seq in &t.acked {
        end_misses += usize::from(c.get(seq)?.is_none());
    }
    let acked: BTreeSet<u64> = t.acked.iter().copied().collect();
    let duplicates = t.acked.len() - acked.len();
    let (lo, hi) = (
        acked.first().copied().unwrap_or(0),
        acked.last().copied().unwrap_or(0),
    );
    let gaps = (hi - lo + 1) as usize - acked.len();
    let (events, lagged) = std::mem::take(&mut *seen.lock().unwrap());
    let out_of_order = events.windows(2).filter(|w| w[1] <= w[0]).count();
    let missing_events = acked
        .iter()
        .filter(|s| **s >= first && !events.contains(s))
        .count();
    let (worst, median) = worst_median(&mut lat);
    println!(
        "{clients} clients, {rate} triggers/s in all, {seconds} s: {} acknowledged ({} .. {}), {} overloaded",
        t.acked.len(),
        lo,
        hi,
        t.overloaded
    );
    println!("{:<44} {:>8}", "seq gaps", gaps);
    println!("{:<44} {:>8}", "seq duplicates", duplicates);
    println!(
        "{:<44} {:>8}",
        "get misses right after a result", t.get_misses
    );
    println!("{:<44} {:>8}", "get misses at the end", end_misses);
    println!(
        "{:<44} {:>8}",
        "subscriber: events out of order", out_of_order
    );
    println!(
        "{:<44} {:>8}",
        "subscriber: numbers never pushed", missing_events
    );
    println!("{:<44} {:>8}", "subscriber: lagged (skipped)", lagged);
    println!(
        "{:<44} {:>8}",
        "busy results (of wait: true triggers)", t.busy
    );
    println!(
        "status during the run: {} probes, median {median:.2} ms, worst {worst:.2} ms",
        lat.len()
    );
    anyhow::ensure!(
        gaps + duplicates + t.get_misses + end_misses + out_of_order == 0,
        "numbering or get failed the checks above"
    );
    Ok(())
}
