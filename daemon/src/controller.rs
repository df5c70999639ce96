//! Owns the controller task: it runs the [`Machine`], hands jobs to the estimator thread,
//! drives the output lines, journals and broadcasts every result, and publishes the
//! `status` snapshot. It is the only writer of results; socket handlers only read.
//!
//! It holds the robot cell in force (`[robot]`) and the busy policy and `min-score` in
//! force ([`TriggerPolicy`]): each pose result is judged and located in the base frame
//! (each of its detect-mode instances too) with them when its job finishes. A reload
//! swaps them through the estimator thread's events ([`WorkerEvent::Reloaded`]), in
//! order with the jobs' results, so a job that runs during a reload finishes with the old
//! ones and the next one gets the new ones.
//!
//! Every number is journalled (an accepted record) before it is given out, and results
//! are published strictly in sequence order: a `busy` rejection waits behind the lower
//! numbers still running or queued, so the history, `last` and subscribers see numbers
//! in order. The ok / ng pulse does not hold the machine: the next job starts as soon as a
//! result is published, while the line still pulses.
//!
//! Nothing on its path from a trigger to a published result allocates: jobs and results are
//! fixed-size, the channels are bounded and preallocated, the pulse timer is one pinned
//! `Sleep` that is reset, the deferred rejections have a preallocated queue, and the
//! journal writes one stack buffer.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tokio_util::sync::CancellationToken;

use dcspose_hal::gpio::pulse::{PulseWidths, Pulser};
use dcspose_hal::{Signal, SignalOutputs};

use crate::capture::Capturer;
use crate::journal::Journal;
use crate::machine::{Job, Machine, Phase, TriggerAction};
use crate::result::{Failure, Outcome, PoseResult, Source, TriggerRequest};
use crate::settings::{PipelineSettings, TriggerPolicy};
use crate::worker::{EstimatorInfo, RobotCell, WorkerEvent, WorkerHandle, WorkerJob};

/// A trigger for the controller.
#[derive(Debug)]
pub struct TriggerMsg {
    /// Where it came from.
    pub source: Source,
    /// What it asks for.
    pub request: TriggerRequest,
    /// Gets the sequence number once accepted (socket triggers).
    pub reply: Option<oneshot::Sender<u64>>,
    /// When the trigger happened, Unix milliseconds, if it is known better than by its
    /// handling (a GPIO edge's time); otherwise the controller stamps it on arrival.
    pub time_ms: Option<u64>,
}

pub use dcspose_protocol::Counters;

/// The `status` snapshot, updated by the controller: the protocol's own
/// [`dcspose_protocol::MachineStatus`], which the `status` reply carries as it is.
pub type Status = dcspose_protocol::MachineStatus;

/// State shared between the controller, the socket server and the signal handlers.
#[derive(Debug)]
pub struct Shared {
    /// The journal and history (the controller appends, handlers read).
    pub journal: Mutex<Journal>,
    /// Every result, as published.
    pub results: broadcast::Sender<PoseResult>,
    /// The status snapshot.
    pub status: watch::Sender<Status>,
    /// Parts and model, replaced on reload.
    pub info: watch::Sender<Arc<EstimatorInfo>>,
    /// The robot cell in force (`status`), replaced on reload by the controller.
    pub robot: watch::Sender<RobotCell>,
    /// Where triggers go.
    pub triggers: mpsc::Sender<TriggerMsg>,
    /// Triggers lost because the controller's inbox was full.
    pub dropped_triggers: AtomicU64,
    /// Connected socket clients.
    pub clients: AtomicUsize,
    /// When the daemon started.
    pub started: Instant,
}

impl Shared {
    /// Builds the shared state around an opened journal; returns the controller's inbox.
    pub fn new(
        journal: Journal,
        info: EstimatorInfo,
        subscriber_queue: usize,
    ) -> (Arc<Self>, mpsc::Receiver<TriggerMsg>) {
        let (triggers, inbox) = mpsc::channel(dcspose_protocol::TRIGGER_INBOX);
        let status = Status {
            phase: Phase::Idle,
            running_seq: None,
            pending_seq: None,
            next_seq: journal.next_seq(),
            last_seq: journal.last().map(|r| r.seq),
            fault: false,
            counters: Counters::default(),
        };
        let shared = Self {
            journal: Mutex::new(journal),
            results: broadcast::channel(subscriber_queue.max(1)).0,
            status: watch::channel(status).0,
            info: watch::channel(Arc::new(info)).0,
            robot: watch::channel(None).0,
            triggers,
            dropped_triggers: AtomicU64::new(0),
            clients: AtomicUsize::new(0),
            started: Instant::now(),
        };
        (Arc::new(shared), inbox)
    }

    /// Hands a trigger to the controller without waiting. If the inbox is full (the
    /// controller never blocks, so that means a trigger storm) a GPIO edge is counted in
    /// `dropped_triggers`; a socket trigger is not (its client gets `overloaded`).
    pub fn trigger(&self, msg: TriggerMsg) -> bool {
        let gpio = msg.source == Source::Gpio;
        match self.triggers.try_send(msg) {
            Ok(()) => true,
            Err(_) => {
                if gpio {
                    self.dropped_triggers.fetch_add(1, Ordering::Relaxed);
                }
                false
            }
        }
    }
}

/// Now, Unix milliseconds.
pub fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

/// Busy rejections that may wait behind lower numbers (more allocate, and still work).
const DEFERRED: usize = 64;

/// At most one busy WARN per this interval; the others are counted into the next.
const BUSY_WARN_EVERY: Duration = Duration::from_secs(1);

/// A rate limit for one repeated WARN: at most one per `every`, carrying the count of
/// the occurrences it stood for (so a 30 Hz busy stream logs one line a second).
#[derive(Debug)]
pub(crate) struct WarnLimit {
    every: Duration,
    last: Option<Instant>,
    unwarned: u64,
}

impl WarnLimit {
    pub(crate) const fn new(every: Duration) -> Self {
        Self {
            every,
            last: None,
            unwarned: 0,
        }
    }

    /// One more occurrence at `now`: `Some(n)` if a WARN is due now, standing for the
    /// `n` occurrences since the last one (this one included).
    pub(crate) fn on_reject(&mut self, now: Instant) -> Option<u64> {
        self.unwarned += 1;
        if self
            .last
            .is_some_and(|t| now.saturating_duration_since(t) < self.every)
        {
            return None;
        }
        self.last = Some(now);
        Some(std::mem::take(&mut self.unwarned))
    }
}

/// The controller.
pub struct Controller<O: SignalOutputs> {
    machine: Machine,
    shared: Arc<Shared>,
    worker: WorkerHandle,
    /// The lines, with the ok / ng pulse timing (hal's `Pulser`, timed from `origin`).
    lines: Pulser<O>,
    origin: tokio::time::Instant,
    settings: PipelineSettings,
    fault: bool,
    /// Busy rejections waiting for the lower numbers before them.
    deferred: VecDeque<PoseResult>,
    /// Rate limit of the busy WARN.
    busy_warn: WarnLimit,
    /// Hands the frames of failed (and some good) results to the capture writer.
    capture: Capturer,
    /// The robot cell pose results are located with: the settings' at start, then each
    /// reload's ([`WorkerEvent::Reloaded`]).
    cell: RobotCell,
    /// The result line to pulse once result `seq` is journalled.
    line_after: Option<(u64, Signal)>,
}

impl<O: SignalOutputs> Controller<O> {
    /// A controller numbering from the journal's next sequence number.
    pub fn new(
        shared: Arc<Shared>,
        worker: WorkerHandle,
        lines: O,
        settings: PipelineSettings,
    ) -> Self {
        let next = shared.journal.lock().map(|j| j.next_seq()).unwrap_or(0);
        let cell = settings.robot.clone();
        shared.robot.send_replace(cell.clone());
        Self {
            machine: Machine::new(next, settings.policy.queue_depth),
            shared,
            worker,
            lines: Pulser::new(
                lines,
                PulseWidths {
                    ok: settings.pulse.ok,
                    ng: settings.pulse.ng,
                    ..PulseWidths::default()
                },
            ),
            origin: tokio::time::Instant::now(),
            settings,
            fault: false,
            deferred: VecDeque::with_capacity(DEFERRED),
            busy_warn: WarnLimit::new(BUSY_WARN_EVERY),
            capture: Capturer::disabled(),
            cell,
            line_after: None,
        }
    }

    /// Captures results' frames through `capture` (docs/captures.md).
    pub fn with_capture(mut self, capture: Capturer) -> Self {
        self.capture = capture;
        self
    }

    fn set(&mut self, line: Signal, active: bool) {
        if let Err(e) = self.lines.set(line, active) {
            tracing::error!("gpio {line} -> {active}: {e}");
        }
    }

    /// The pulse clock: time since the controller was made (tokio's, so paused test
    /// time moves it too).
    fn now(&self) -> Duration {
        tokio::time::Instant::now() - self.origin
    }

    /// Asserts a result line; it is released after the pulse width (zero: held).
    fn pulse(&mut self, line: Signal) {
        let now = self.now();
        if let Err(e) = self.lines.pulse(line, now) {
            tracing::error!("gpio {line} pulse: {e}");
        }
    }

    /// Runs until `cancel`, then fails what is left (`shutting_down`) and rests the lines.
    pub async fn run(
        mut self,
        mut inbox: mpsc::Receiver<TriggerMsg>,
        mut events: mpsc::Receiver<WorkerEvent>,
        cancel: CancellationToken,
    ) {
        tracing::info!("[pipeline] in force: {}", self.settings.policy.describe());
        for line in Signal::ALL {
            self.set(line, false);
        }
        let pulse = tokio::time::sleep(Duration::ZERO);
        tokio::pin!(pulse);
        loop {
            // The next release of an ok / ng pulse, if one is pending.
            let release = self.lines.next_deadline();
            if let Some(at) = release {
                let at = self.origin + at;
                if pulse.deadline() != at {
                    pulse.as_mut().reset(at);
                }
            }
            tokio::select! {
                biased;
                () = cancel.cancelled() => break,
                Some(ev) = events.recv() => {
                    self.on_worker(ev);
                }
                () = &mut pulse, if release.is_some() => {
                    let now = self.now();
                    if let Err(e) = self.lines.service(now) {
                        tracing::error!("gpio pulse release: {e}");
                    }
                }
                Some(msg) = inbox.recv() => self.on_trigger(msg),
            }
        }
        self.shutdown(&mut events).await;
    }

    fn on_trigger(&mut self, msg: TriggerMsg) {
        let time_ms = msg.time_ms.unwrap_or_else(unix_ms);
        let request = msg.request.clone();
        let action = self
            .machine
            .on_trigger(msg.source, msg.request, Instant::now(), time_ms);
        let seq = match &action {
            TriggerAction::Start(j) | TriggerAction::Rejected(j) => j.seq,
            TriggerAction::Queued(s) => *s,
        };
        // Journalled before the number is given out: after a crash it is never reused,
        // and it answers `get` (as `interrupted`) if its result never came.
        if let Err(e) = self.journal(|j| j.accept(seq, time_ms, msg.source, &request)) {
            tracing::error!(seq, "journal: {e}");
            self.shared
                .status
                .send_modify(|s| s.counters.journal_errors += 1);
        }
        if let Some(reply) = msg.reply {
            let _ = reply.send(seq);
        }
        self.shared.status.send_modify(|s| s.counters.triggers += 1);
        match action {
            TriggerAction::Start(job) => {
                self.set(Signal::Busy, true);
                self.start(job);
            }
            TriggerAction::Queued(seq) => tracing::debug!(seq, "trigger queued (busy)"),
            TriggerAction::Rejected(job) => {
                self.warn_busy(job.seq);
                let r = PoseResult::failed(
                    job.seq,
                    job.time_ms,
                    job.source,
                    &job.request,
                    Failure::Busy,
                );
                self.publish_in_order(r);
            }
        }
        self.update_status();
    }

    /// One WARN per [`BUSY_WARN_EVERY`] at most, with the count since the last one.
    fn warn_busy(&mut self, seq: u64) {
        let Some(n) = self.busy_warn.on_reject(Instant::now()) else {
            return;
        };
        match self.settings.policy.queue_depth {
            0 => tracing::warn!(
                seq,
                rejected = n,
                "trigger rejected: busy (trigger-while-busy = reject)"
            ),
            depth => tracing::warn!(
                seq,
                rejected = n,
                depth,
                "trigger rejected: busy and the queue is full"
            ),
        }
    }

    fn journal<T>(
        &self,
        f: impl FnOnce(&mut Journal) -> Result<T, crate::journal::JournalError>,
    ) -> Result<T, String> {
        match self.shared.journal.lock() {
            Ok(mut j) => f(&mut j).map_err(|e| e.to_string()),
            Err(_) => Err("journal lock poisoned".into()),
        }
    }

    fn start(&mut self, job: Job) {
        let wj = WorkerJob {
            seq: job.seq,
            request: job.request.clone(),
            accepted: job.accepted,
        };
        if let Err(f) = self.worker.submit(wj) {
            tracing::error!(seq = job.seq, "estimator thread is gone");
            self.finish(job.seq, Err(f), Default::default(), None);
        }
    }

    /// Returns whether a result line went active (a pulse starts).
    fn on_worker(&mut self, ev: WorkerEvent) -> bool {
        match ev {
            WorkerEvent::Captured(seq) => {
                if let Err(e) = self.machine.on_captured(seq) {
                    tracing::error!("{e}");
                }
                if self.fault {
                    self.fault = false;
                    self.set(Signal::Fault, false);
                }
                self.update_status();
                false
            }
            WorkerEvent::Finished {
                seq,
                result,
                timings,
                frame,
            } => {
                let r = self.finish(seq, result, timings, frame);
                self.update_status();
                r
            }
            WorkerEvent::Reloaded(r) => {
                if let Some(cell) = r.robot {
                    match cell.as_deref() {
                        Some(c) => tracing::info!(
                            "robot cell in force: {}",
                            crate::robot_frame::describe(c)
                        ),
                        None => tracing::info!("robot cell in force: none (no [robot] section)"),
                    }
                    self.shared.robot.send_replace(cell.clone());
                    self.cell = cell;
                }
                if let Some(p) = r.policy {
                    self.set_policy(p);
                }
                false
            }
        }
    }

    /// The busy policy and `min-score` from the next trigger and result on (a reload).
    fn set_policy(&mut self, p: TriggerPolicy) {
        self.machine.set_queue_depth(p.queue_depth);
        self.settings.policy = p;
        tracing::info!("[pipeline] in force: {}", p.describe());
    }

    /// Publishes job `seq`'s result, drives its line, and moves on at once: the next
    /// queued job starts (or the machine goes idle) while the line still pulses.
    fn finish(
        &mut self,
        seq: u64,
        result: Result<crate::result::PartPose, Failure>,
        mut timings: crate::result::Timings,
        frame: Option<dcspose_hal::PooledFrame>,
    ) -> bool {
        let job = match self.machine.on_finished(seq) {
            Ok(j) => j,
            Err(e) => {
                tracing::error!("{e}");
                return false;
            }
        };
        timings.total_us = job.accepted.elapsed().as_micros().min(u32::MAX as u128) as u32;
        let (part, outcome, robot, instances) = match result {
            Ok(mut est) => {
                let accepted = est.score >= est.threshold.unwrap_or(self.settings.policy.min_score);
                let flange = job.request.flange.as_ref();
                let robot = self.cell.as_deref().map(|cell| {
                    crate::robot_frame::locate_instances(cell, &mut est.instances, flange);
                    crate::robot_frame::locate(cell, &est.part, &est.pose, flange)
                });
                (
                    Some(est.part),
                    Outcome::Pose {
                        pose: est.pose,
                        score: est.score,
                        accepted,
                    },
                    robot,
                    est.instances,
                )
            }
            Err(f) => (
                job.request.part.clone(),
                Outcome::Failed(f),
                None,
                Default::default(),
            ),
        };
        let (line, other) = match outcome {
            Outcome::Pose { accepted: true, .. } => (Signal::Ok, Signal::Ng),
            Outcome::Failed(Failure::Camera | Failure::Estimator | Failure::PipelineDown) => {
                self.fault = true;
                self.set(Signal::Fault, true);
                (Signal::Ng, Signal::Ok)
            }
            _ => (Signal::Ng, Signal::Ok),
        };
        self.set(other, false);
        // The result line goes active once the result is journalled (in `publish`): with
        // `journal.fsync = "results"` a result the lines acknowledged survives a power loss.
        self.line_after = Some((seq, line));
        let r = PoseResult {
            seq,
            time_ms: job.time_ms,
            source: job.source,
            part,
            roi: job.request.roi,
            outcome,
            robot,
            instances,
            timings,
        };
        // The capture gets the result as published (a copy: no allocation).
        let kept = frame.map(|f| (r.clone(), f));
        match self.machine.on_signalled(seq) {
            Ok(next) => {
                // Published after the machine moved on, so that busy rejections behind
                // this number (and before the next) go out with it.
                self.publish_in_order(r);
                match next {
                    Some(next) => self.start(next),
                    None => self.set(Signal::Busy, false),
                }
            }
            Err(e) => {
                tracing::error!("{e}");
                self.publish_in_order(r);
            }
        }
        // After the result is out, never before: the writer thread takes it from here.
        if let Some((r, f)) = kept {
            self.capture.offer(&r, Some(f));
        }
        true
    }

    /// The lowest number given out whose result is not published yet (running or
    /// queued; deferred rejections excluded).
    fn lowest_unpublished(&self) -> Option<u64> {
        let running = self.machine.running().map(|j| j.seq);
        match (running, self.machine.pending_seq()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Publishes `r` unless a lower number is still unpublished (then it waits, for a
    /// busy rejection), and any deferred rejections that are now next.
    fn publish_in_order(&mut self, r: PoseResult) {
        if self.lowest_unpublished().is_some_and(|low| low < r.seq) {
            self.deferred.push_back(r);
            return;
        }
        // Deferred rejections below r first (they were numbered before it).
        while self.deferred.front().is_some_and(|d| d.seq < r.seq) {
            let d = self.deferred.pop_front().expect("checked");
            self.publish(d);
        }
        self.publish(r);
        while let Some(d) = self.deferred.front() {
            if self.lowest_unpublished().is_some_and(|low| low < d.seq) {
                break;
            }
            let d = self.deferred.pop_front().expect("checked");
            self.publish(d);
        }
    }

    fn publish(&mut self, r: PoseResult) {
        if let Err(e) = self.journal(|j| j.append(&r)) {
            tracing::error!(seq = r.seq, "{e}");
            self.shared
                .status
                .send_modify(|s| s.counters.journal_errors += 1);
        }
        if let Some((seq, line)) = self.line_after {
            if seq <= r.seq {
                self.line_after = None;
                self.pulse(line);
            }
        }
        let status = r.outcome.status();
        tracing::debug!(seq = r.seq, status, "result");
        let busy = r.outcome == Outcome::Failed(Failure::Busy);
        self.shared.status.send_modify(|s| {
            s.last_seq = Some(s.last_seq.map_or(r.seq, |l| l.max(r.seq)));
            match (status, busy) {
                ("ok", _) => s.counters.ok += 1,
                ("ng", _) => s.counters.ng += 1,
                (_, true) => s.counters.busy += 1,
                _ => s.counters.failed += 1,
            }
        });
        // No subscribers is fine.
        let _ = self.shared.results.send(r);
    }

    fn update_status(&mut self) {
        let m = &self.machine;
        let (phase, running, pending, next, fault) = (
            m.phase(),
            m.running().map(|j| j.seq),
            m.pending_seq(),
            m.next_seq(),
            self.fault,
        );
        self.shared.status.send_modify(|s| {
            s.phase = phase;
            s.running_seq = running;
            s.pending_seq = pending;
            s.next_seq = next;
            s.fault = fault;
        });
    }

    async fn shutdown(&mut self, events: &mut mpsc::Receiver<WorkerEvent>) {
        // Give the running job a chance to finish normally.
        if matches!(self.machine.phase(), Phase::Capture | Phase::Estimate) {
            let deadline = tokio::time::Instant::now() + self.settings.shutdown_grace;
            while matches!(self.machine.phase(), Phase::Capture | Phase::Estimate) {
                match tokio::time::timeout_at(deadline, events.recv()).await {
                    Ok(Some(ev)) => {
                        self.on_worker(ev);
                    }
                    _ => break,
                }
            }
        }
        let (running, pending) = self.machine.on_shutdown();
        let mut left: Vec<PoseResult> = running
            .into_iter()
            .chain(pending)
            .map(|job| {
                PoseResult::failed(
                    job.seq,
                    job.time_ms,
                    job.source,
                    &job.request,
                    Failure::ShuttingDown,
                )
            })
            .chain(self.deferred.drain(..))
            .collect();
        left.sort_by_key(|r| r.seq);
        for r in left {
            self.publish(r);
        }
        for line in Signal::ALL {
            self.set(line, false);
        }
        // A clean stop: the next start continues at the exact number, reboot or not.
        if let Err(e) = self.journal(Journal::close) {
            tracing::error!("journal: {e}");
        }
        self.update_status();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_busy_warn_goes_out_once_per_interval_with_the_count() {
        let mut w = WarnLimit::new(BUSY_WARN_EVERY);
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        // The first rejection warns at once.
        assert_eq!(w.on_reject(at(0)), Some(1));
        // A 30 Hz stream for the rest of the second: silent.
        let quiet: Vec<_> = (1..30).map(|i| w.on_reject(at(i * 33))).collect();
        assert!(quiet.iter().all(Option::is_none), "{quiet:?}");
        // One second after the first WARN: one WARN for the 29 silent ones and this one.
        assert_eq!(w.on_reject(at(1000)), Some(30));
        assert_eq!(w.on_reject(at(1500)), None);
        assert_eq!(w.on_reject(at(2100)), Some(2));
    }
}
