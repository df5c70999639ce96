//! Owns the controller task: it runs the [`Machine`], hands jobs to the estimator thread,
//! drives the output lines, journals and broadcasts every result, and publishes the
//! `status` snapshot. It is the only writer of results; socket handlers only read.
//!
//! Nothing on its path from a trigger to a published result allocates: jobs and results are
//! fixed-size, the channels are bounded and preallocated, the pulse timer is one pinned
//! `Sleep` that is reset, and the journal writes one stack buffer.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tokio_util::sync::CancellationToken;

use crate::io::{Line, OutputLines};
use crate::journal::Journal;
use crate::machine::{Job, Machine, Phase, TriggerAction};
use crate::pipeline::{EstimatorInfo, WorkerEvent, WorkerHandle, WorkerJob};
use crate::result::{Failure, Outcome, PoseResult, Source, TriggerRequest};
use crate::settings::PipelineSettings;

/// A trigger for the controller.
#[derive(Debug)]
pub struct TriggerMsg {
    /// Where it came from.
    pub source: Source,
    /// What it asks for.
    pub request: TriggerRequest,
    /// Gets the sequence number once accepted (socket triggers).
    pub reply: Option<oneshot::Sender<u64>>,
}

pub use dcspose_protocol::Counters;

/// The `status` snapshot, updated by the controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Status {
    /// Where the trigger state machine is.
    pub phase: Phase,
    /// The running job.
    pub running_seq: Option<u64>,
    /// The queued job.
    pub pending_seq: Option<u64>,
    /// The number the next trigger gets.
    pub next_seq: u64,
    /// The newest result.
    pub last_seq: Option<u64>,
    /// Whether the fault line is active.
    pub fault: bool,
    /// Counters.
    pub counters: Counters,
}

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
            triggers,
            dropped_triggers: AtomicU64::new(0),
            clients: AtomicUsize::new(0),
            started: Instant::now(),
        };
        (Arc::new(shared), inbox)
    }

    /// Hands a trigger to the controller without waiting; counts it dropped if the inbox
    /// is full (the controller never blocks, so that means a trigger storm).
    pub fn trigger(&self, msg: TriggerMsg) -> bool {
        match self.triggers.try_send(msg) {
            Ok(()) => true,
            Err(_) => {
                self.dropped_triggers.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }
}

fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

/// The controller.
pub struct Controller<L: OutputLines> {
    machine: Machine,
    shared: Arc<Shared>,
    worker: WorkerHandle,
    lines: L,
    settings: PipelineSettings,
    fault: bool,
}

impl<L: OutputLines> Controller<L> {
    /// A controller numbering from the journal's next sequence number.
    pub fn new(
        shared: Arc<Shared>,
        worker: WorkerHandle,
        lines: L,
        settings: PipelineSettings,
    ) -> Self {
        let next = shared.journal.lock().map(|j| j.next_seq()).unwrap_or(0);
        Self {
            machine: Machine::new(next, settings.queue_depth),
            shared,
            worker,
            lines,
            settings,
            fault: false,
        }
    }

    fn set(&mut self, line: Line, active: bool) {
        if let Err(e) = self.lines.set(line, active) {
            tracing::error!("gpio {line:?} -> {active}: {e}");
        }
    }

    /// Runs until `cancel`, then fails what is left (`shutting_down`) and rests the lines.
    pub async fn run(
        mut self,
        mut inbox: mpsc::Receiver<TriggerMsg>,
        mut events: mpsc::Receiver<WorkerEvent>,
        cancel: CancellationToken,
    ) {
        for line in Line::ALL {
            self.set(line, false);
        }
        let pulse = tokio::time::sleep(Duration::ZERO);
        tokio::pin!(pulse);
        loop {
            let signalling = self.machine.phase() == Phase::Signal;
            tokio::select! {
                biased;
                () = cancel.cancelled() => break,
                Some(ev) = events.recv() => {
                    if self.on_worker(ev) {
                        pulse.as_mut().reset(tokio::time::Instant::now() + self.settings.pulse);
                    }
                }
                () = &mut pulse, if signalling => self.on_pulse_end(),
                Some(msg) = inbox.recv() => self.on_trigger(msg),
            }
        }
        self.shutdown(&mut events).await;
    }

    fn on_trigger(&mut self, msg: TriggerMsg) {
        let action = self
            .machine
            .on_trigger(msg.source, msg.request, Instant::now(), unix_ms());
        let seq = match &action {
            TriggerAction::Start(j) | TriggerAction::Rejected(j) => j.seq,
            TriggerAction::Queued(s) => *s,
        };
        if let Some(reply) = msg.reply {
            let _ = reply.send(seq);
        }
        self.shared.status.send_modify(|s| s.counters.triggers += 1);
        match action {
            TriggerAction::Start(job) => {
                self.set(Line::Busy, true);
                self.start(job);
            }
            TriggerAction::Queued(seq) => tracing::debug!(seq, "trigger queued (busy)"),
            TriggerAction::Rejected(job) => {
                tracing::warn!(
                    seq = job.seq,
                    "trigger rejected: busy and one already queued"
                );
                let r = PoseResult::failed(
                    job.seq,
                    job.time_ms,
                    job.source,
                    &job.request,
                    Failure::Busy,
                );
                self.publish(r);
            }
        }
        self.update_status();
    }

    fn start(&mut self, job: Job) {
        let wj = WorkerJob {
            seq: job.seq,
            request: job.request.clone(),
            accepted: job.accepted,
        };
        if let Err(f) = self.worker.submit(wj) {
            tracing::error!(seq = job.seq, "estimator thread is gone");
            if self.finish(job.seq, Err(f), Default::default()) {
                // No pulse timer from here: finish the signal phase at once.
                self.on_pulse_end();
            }
        }
    }

    /// Returns whether a pulse started.
    fn on_worker(&mut self, ev: WorkerEvent) -> bool {
        match ev {
            WorkerEvent::Captured(seq) => {
                if let Err(e) = self.machine.on_captured(seq) {
                    tracing::error!("{e}");
                }
                if self.fault {
                    self.fault = false;
                    self.set(Line::Fault, false);
                }
                self.update_status();
                false
            }
            WorkerEvent::Finished {
                seq,
                result,
                timings,
            } => {
                let r = self.finish(seq, result, timings);
                self.update_status();
                r
            }
        }
    }

    fn finish(
        &mut self,
        seq: u64,
        result: Result<crate::result::Estimate, Failure>,
        mut timings: crate::result::Timings,
    ) -> bool {
        let job = match self.machine.on_finished(seq) {
            Ok(j) => j,
            Err(e) => {
                tracing::error!("{e}");
                return false;
            }
        };
        timings.total_us = job.accepted.elapsed().as_micros().min(u32::MAX as u128) as u32;
        let (part, outcome) = match result {
            Ok(est) => {
                let accepted = est.score >= self.settings.min_score;
                (
                    Some(est.part),
                    Outcome::Pose {
                        pose: est.pose,
                        score: est.score,
                        accepted,
                    },
                )
            }
            Err(f) => (job.request.part.clone(), Outcome::Failed(f)),
        };
        let line = match outcome {
            Outcome::Pose { accepted: true, .. } => Line::Ok,
            Outcome::Failed(Failure::Camera | Failure::Estimator | Failure::PipelineDown) => {
                self.fault = true;
                self.set(Line::Fault, true);
                Line::Ng
            }
            _ => Line::Ng,
        };
        self.set(line, true);
        let r = PoseResult {
            seq,
            time_ms: job.time_ms,
            source: job.source,
            part,
            roi: job.request.roi,
            outcome,
            timings,
        };
        self.publish(r);
        true
    }

    fn on_pulse_end(&mut self) {
        self.set(Line::Ok, false);
        self.set(Line::Ng, false);
        let seq = self.machine.running().map(|j| j.seq).unwrap_or(u64::MAX);
        match self.machine.on_signalled(seq) {
            Ok(Some(next)) => self.start(next),
            Ok(None) => self.set(Line::Busy, false),
            Err(e) => tracing::error!("{e}"),
        }
        self.update_status();
    }

    fn publish(&mut self, r: PoseResult) {
        match self.shared.journal.lock() {
            Ok(mut j) => {
                if let Err(e) = j.append(&r) {
                    tracing::error!(seq = r.seq, "{e}");
                    self.shared
                        .status
                        .send_modify(|s| s.counters.journal_errors += 1);
                }
            }
            Err(_) => tracing::error!(seq = r.seq, "journal lock poisoned"),
        }
        let status = r.outcome.status();
        tracing::debug!(seq = r.seq, status, "result");
        let busy = r.outcome == Outcome::Failed(Failure::Busy);
        self.shared.status.send_modify(|s| {
            s.last_seq = Some(r.seq);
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
        for job in running.into_iter().chain(pending) {
            let r = PoseResult::failed(
                job.seq,
                job.time_ms,
                job.source,
                &job.request,
                Failure::ShuttingDown,
            );
            self.publish(r);
        }
        for line in Line::ALL {
            self.set(line, false);
        }
        self.update_status();
    }
}
