//! `kill -9` at random moments under load, 20 times (issue 10): the real `dcsposed` with
//! the fake estimator (3 ms), one client triggering over the socket as fast as it is
//! answered. Each round's numbers stay within the journal's window (capacity / 2).
//! After each restart no number has been given twice, and every number acknowledged
//! before the kill answers `get` (its result, or `failed` / `interrupted`).

use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dcspose_protocol::{Client, Failure, Outcome, TriggerRequest};
use dcspose_tests::dcsposed_binary;

const ROUNDS: usize = 20;

fn spawn(dir: &Path) -> Child {
    Command::new(dcsposed_binary())
        .args(["--fake-estimator", "--fake-delay-ms", "3", "--socket"])
        .arg(dir.join("d.sock"))
        .arg("--state-dir")
        .arg(dir.join("state"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("dcsposed starts")
}

/// Connects once the socket answers (hang guard only).
fn connect(sock: &Path) -> Client {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Ok(mut c) = Client::connect(sock, Some(Duration::from_secs(20))) {
            if c.status().is_ok() {
                return c;
            }
        }
        assert!(Instant::now() < deadline, "dcsposed never answered");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A tiny deterministic generator for the kill moments (xorshift).
fn next(state: &mut u64) -> u64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    *state
}

#[test]
fn kill_9_under_load_never_reuses_or_loses_a_number() {
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("d.sock");
    let mut every: BTreeSet<u64> = BTreeSet::new();
    let mut rng = 0x9e37_79b9_7f4a_7c15_u64;
    let (mut interrupted, mut total) = (0, 0);
    for round in 0..ROUNDS {
        let mut child = spawn(dir.path());
        let mut c = connect(&sock);
        let acked = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let load = {
            let (acked, stop, sock) = (acked.clone(), stop.clone(), sock.clone());
            std::thread::spawn(move || {
                let Ok(mut c) = Client::connect(&sock, Some(Duration::from_secs(5))) else {
                    return;
                };
                // Alternately without and with `wait`: numbers acknowledged while their
                // job runs, and a pace the journal's window keeps (capacity / 2).
                for wait in [false, true].into_iter().cycle() {
                    if stop.load(Ordering::Relaxed) {
                        return;
                    }
                    match c.trigger(TriggerRequest::default(), wait) {
                        Ok((seq, _)) => acked.lock().unwrap().push(seq),
                        Err(_) => return, // killed
                    }
                }
            })
        };
        std::thread::sleep(Duration::from_millis(20 + next(&mut rng) % 180));
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        stop.store(true, Ordering::Relaxed);
        load.join().unwrap();
        drop(c);
        let acked = std::mem::take(&mut *acked.lock().unwrap());
        for seq in &acked {
            assert!(
                every.insert(*seq),
                "round {round}: number {seq} given twice"
            );
        }
        // Restart on the same journal: every acknowledged number answers get.
        let mut child = spawn(dir.path());
        c = connect(&sock);
        for &seq in &acked {
            let r = c.get(seq).unwrap();
            let r = r.unwrap_or_else(|| panic!("round {round}: acknowledged {seq} not found"));
            interrupted += usize::from(r.outcome == Outcome::Failed(Failure::Interrupted));
            total += 1;
        }
        let st = c.status().unwrap();
        assert!(
            acked.iter().all(|s| *s < st.next_seq),
            "round {round}: numbering went back to {}",
            st.next_seq
        );
        child.kill().unwrap();
        child.wait().unwrap();
    }
    assert!(total > ROUNDS, "the load acknowledged only {total} numbers");
    eprintln!("{ROUNDS} kills: {total} acknowledged numbers, all found; {interrupted} interrupted");
}
