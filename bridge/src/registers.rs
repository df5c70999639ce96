//! Owns the register map (docs/modbus.md) and its state machine: what a read returns,
//! what a write does (the command counter's edge), and how acknowledgements, answers,
//! heartbeat and faults appear in the registers. The server holds one [`Registers`]
//! under a lock, so every Modbus request sees one consistent state and an answer is
//! replaced whole before the data-ready counter moves.
//!
//! Command semantics (docs/modbus.md "Commands"): every command taken gets exactly one
//! final answer, answers are published in command order, and the acknowledge counter
//! only ever moves to a newer command. A command written while another is measured is
//! answered `busy` (final: it never runs), but only after the running command's answer,
//! and only in the answer log (500-563), so the result block keeps the measured
//! command's poses. Answers the bridge made itself carry sequence number
//! [`BRIDGE_SEQ`] and origin [`Origin::Bridge`]. The only impure step is the wall-clock
//! time stamped on each kept answer (for the status page).

use tokio_modbus::ExceptionCode;

/// PLC to vision: the first writable address.
pub const CMD: u16 = 0;
/// Part number (0: any part).
pub const PART: u16 = 1;
/// 1 when the box registers hold a box.
pub const BOX_VALID: u16 = 2;
/// Box x, y, w, h (pixels), 4 registers.
pub const BOX: u16 = 3;
/// 1 when the flange pose registers hold the robot's current flange pose.
pub const FLANGE_VALID: u16 = 7;
/// Flange x, y, z, o1..o4 as 7 f32 (14 registers).
pub const FLANGE: u16 = 8;
/// One past the last writable address.
pub const PLC_END: u16 = 22;

/// Vision to PLC: the first read-only address (acknowledge counter).
pub const ACK: u16 = 100;
/// Heartbeat counter, about 1 Hz.
pub const HEARTBEAT: u16 = 101;
/// [`State`].
pub const STATE: u16 = 102;
/// [`Fault`].
pub const FAULT: u16 = 103;
/// Data-ready counter: changes once a whole new result is in place.
pub const DATA_READY: u16 = 104;
/// Result sequence number (u32, 2 registers).
pub const SEQ: u16 = 105;
/// [`Status`] of the result.
pub const STATUS: u16 = 107;
/// [`Reason`] of a failed result.
pub const REASON: u16 = 108;
/// Instances in the result.
pub const COUNT: u16 = 109;
/// The command counter this result answers.
pub const RESULT_CMD: u16 = 110;
/// 0: poses in the camera frame; 1: in the robot base frame.
pub const FRAME: u16 = 111;
/// [`Origin`] of the answer in the result block.
pub const ORIGIN: u16 = 112;
/// The answer log: the last [`LOG_LEN`] answers, newest first, [`LOG_ENTRY`] registers
/// each (command, data-ready, seq u32, status, reason, count, origin).
pub const LOG: u16 = 500;
/// Entries in the answer log.
pub const LOG_LEN: u16 = 8;
/// Registers per answer log entry.
pub const LOG_ENTRY: u16 = 8;
/// One past the answer log.
pub const LOG_END: u16 = LOG + LOG_LEN * LOG_ENTRY;
/// The sequence number of answers the bridge made itself (the daemon's numbers start
/// at 0, so 0 cannot mark them).
pub const BRIDGE_SEQ: u32 = u32::MAX;
/// Answers kept for the status page (the newest [`LOG_LEN`] are also in the log).
pub const KEPT_ANSWERS: usize = 100;
/// The first instance slot.
pub const SLOTS: u16 = 120;
/// Registers per slot: x, y, z, o1..o4 (f32), score (f32), part, grasp, flags, visible.
pub const SLOT_LEN: u16 = 20;
/// Offset of the score in a slot.
pub const SLOT_SCORE: u16 = 14;
/// Offset of the part number in a slot.
pub const SLOT_PART: u16 = 16;
/// Offset of the grasp number in a slot (0: the object pose; n: grasp n).
pub const SLOT_GRASP: u16 = 17;
/// Offset of the flags in a slot (a bit field: [`FLAG_PICKABLE`]; the other bits are
/// reserved and 0).
pub const SLOT_FLAGS: u16 = 18;
/// Offset of the visible share in a slot, per mille (0..1000; 0 when the daemon gives
/// none).
pub const SLOT_VISIBLE: u16 = 19;
/// Flags bit 0: the daemon's `pickable` (accepted, mostly visible, nothing measured on
/// top of it). A PLC picks the first slot with this bit set.
pub const FLAG_PICKABLE: u16 = 1;
/// The most slots a bridge may have (the vision block stays one 125-register read).
pub const MAX_SLOTS: u16 = 16;

/// The bridge's state register.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u16)]
pub enum State {
    /// Ready for a command.
    Idle = 0,
    /// A command is being measured.
    Busy = 1,
    /// The daemon cannot be reached or reports a fault ([`Fault`] says which).
    Fault = 2,
}

/// The fault register.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u16)]
pub enum Fault {
    /// No fault.
    None = 0,
    /// The daemon's socket cannot be reached (the bridge keeps reconnecting).
    DaemonUnreachable = 1,
    /// The daemon reports a fault (camera or pipeline down).
    DaemonFault = 2,
}

/// Who made an answer (register 112, and each log entry's last register).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u16)]
pub enum Origin {
    /// No answer yet.
    None = 0,
    /// The daemon's result (its sequence number is real).
    Daemon = 1,
    /// The bridge answered itself: busy, unreachable, bad part number, timeout
    /// (sequence number [`BRIDGE_SEQ`]).
    Bridge = 2,
}

/// The status register of a result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u16)]
pub enum Status {
    /// No result yet.
    None = 0,
    /// Found, score at least the daemon's `min-score`.
    Ok = 1,
    /// Found, score below it.
    Ng = 2,
    /// Not measured; [`Reason`] says why.
    Failed = 3,
}

/// The reason register of a failed result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u16)]
pub enum Reason {
    /// Not failed.
    None = 0,
    /// A command came while the last was still running.
    Busy = 1,
    /// The camera gave no frame.
    Camera = 2,
    /// The daemon does not know the part.
    UnknownPart = 3,
    /// The box is empty or outside the image.
    BadBox = 4,
    /// No part found.
    NotFound = 5,
    /// The estimator failed.
    Estimator = 6,
    /// The daemon is stopping.
    ShuttingDown = 7,
    /// The daemon's pipeline is down.
    PipelineDown = 8,
    /// The daemon's trigger queue is full.
    Overloaded = 9,
    /// Eye-in-hand cell and the command carried no flange pose.
    NoFlangePose = 10,
    /// The part number is not in the bridge's `parts` list.
    BadPartNumber = 11,
    /// The daemon cannot be reached.
    DaemonUnreachable = 12,
    /// No result within `result-timeout-ms`.
    Timeout = 13,
    /// The daemon died after numbering the trigger and before its result.
    Interrupted = 14,
    /// A reason this bridge does not know.
    Other = 15,
    /// The flange pose registers do not fit the daemon's convention (not finite, or a
    /// quaternion not of unit length).
    BadFlangePose = 16,
    /// Detect mode: nothing in the region of interest (no part there at all).
    Empty = 17,
}

impl Reason {
    /// A short name (the daemon's reason string where there is one).
    pub fn name(self) -> &'static str {
        match self {
            Reason::None => "none",
            Reason::Busy => "busy",
            Reason::Camera => "camera",
            Reason::UnknownPart => "unknown_part",
            Reason::BadBox => "bad_box",
            Reason::NotFound => "not_found",
            Reason::Estimator => "estimator",
            Reason::ShuttingDown => "shutting_down",
            Reason::PipelineDown => "pipeline_down",
            Reason::Overloaded => "overloaded",
            Reason::NoFlangePose => "no_flange",
            Reason::BadPartNumber => "part number not in `parts`",
            Reason::DaemonUnreachable => "daemon unreachable",
            Reason::Timeout => "no result within result-timeout-ms",
            Reason::Interrupted => "interrupted",
            Reason::Other => "other (see the bridge's log)",
            Reason::BadFlangePose => "bad_flange",
            Reason::Empty => "empty",
        }
    }

    /// From the daemon's reason string.
    pub fn from_daemon(s: &str) -> Self {
        match s {
            "busy" => Reason::Busy,
            "camera" => Reason::Camera,
            "unknown_part" => Reason::UnknownPart,
            "bad_box" => Reason::BadBox,
            "not_found" => Reason::NotFound,
            "estimator" => Reason::Estimator,
            "shutting_down" => Reason::ShuttingDown,
            "pipeline_down" => Reason::PipelineDown,
            "overloaded" => Reason::Overloaded,
            "interrupted" => Reason::Interrupted,
            "empty" => Reason::Empty,
            _ => Reason::Other,
        }
    }
}

/// How a 32-bit value is split over two registers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WordOrder {
    /// The high word in the lower address ("ABCD", Modbus's usual big-endian).
    #[default]
    HighFirst,
    /// The low word in the lower address ("CDAB", some PLCs' native order).
    LowFirst,
}

impl WordOrder {
    /// The two registers of `v`.
    pub fn split(self, v: u32) -> [u16; 2] {
        let (hi, lo) = ((v >> 16) as u16, v as u16);
        match self {
            WordOrder::HighFirst => [hi, lo],
            WordOrder::LowFirst => [lo, hi],
        }
    }

    /// The value of two registers.
    pub fn join(self, w: [u16; 2]) -> u32 {
        let (hi, lo) = match self {
            WordOrder::HighFirst => (w[0], w[1]),
            WordOrder::LowFirst => (w[1], w[0]),
        };
        ((hi as u32) << 16) | lo as u32
    }
}

/// What the PLC asked for with one command.
#[derive(Clone, Debug, PartialEq)]
pub struct Command {
    /// The command counter's new value.
    pub counter: u16,
    /// Part number (0: any).
    pub part: u16,
    /// `[x, y, w, h]` pixels, if given.
    pub roi: Option<[u16; 4]>,
    /// Flange x, y, z, o1..o4 in the robot's numbers, if given.
    pub flange: Option<[f32; 7]>,
}

/// One instance of a result as the registers carry it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Slot {
    /// x, y, z, o1..o4 in the robot's (or the camera's) numbers.
    pub pose: [f32; 7],
    /// Match score.
    pub score: f32,
    /// Part number (0: not in the `parts` list).
    pub part: u16,
    /// 0: `pose` is the object's; n: it is the tool pose of the part's grasp n.
    pub grasp: u16,
    /// The daemon's `pickable` (flags bit 0).
    pub pickable: bool,
    /// The daemon's `visible` share, 0..1 (0 when it gives none).
    pub visible: f32,
}

impl Slot {
    /// The flags register: [`FLAG_PICKABLE`] when pickable, the other bits 0.
    pub fn flags(&self) -> u16 {
        if self.pickable {
            FLAG_PICKABLE
        } else {
            0
        }
    }

    /// The visible share in per mille, rounded, 0..1000 (0 for a value that is not a
    /// number).
    pub fn visible_per_mille(&self) -> u16 {
        if self.visible.is_nan() {
            return 0;
        }
        (self.visible.clamp(0.0, 1.0) * 1000.0).round() as u16
    }
}

/// A complete result to publish.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Published {
    /// The daemon's sequence number; `None` for answers the bridge made itself
    /// (published as [`BRIDGE_SEQ`], origin [`Origin::Bridge`]).
    pub seq: Option<u32>,
    /// Status.
    pub status: Option<Status>,
    /// Reason when failed.
    pub reason: Option<Reason>,
    /// Poses in the robot base frame (else the camera frame).
    pub base_frame: bool,
    /// Instances, at most the slot count (the rest are dropped).
    pub slots: Vec<Slot>,
}

/// One published answer, as the answer log and the status page show it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Answer {
    /// The command counter it answers.
    pub counter: u16,
    /// The data-ready counter's value once it was published.
    pub data_ready: u16,
    /// The daemon's sequence number; `None`: made by the bridge.
    pub seq: Option<u32>,
    /// Status.
    pub status: Status,
    /// Reason when failed.
    pub reason: Reason,
    /// Instances.
    pub count: u16,
    /// Unix milliseconds when it was published.
    pub time_ms: u64,
}

impl Answer {
    /// Who made it.
    pub fn origin(&self) -> Origin {
        if self.seq.is_some() {
            Origin::Daemon
        } else {
            Origin::Bridge
        }
    }
}

/// The register table and its state.
#[derive(Clone, Debug)]
pub struct Registers {
    plc: [u16; PLC_END as usize],
    vision: Vec<u16>,
    log: [u16; (LOG_LEN * LOG_ENTRY) as usize],
    order: WordOrder,
    slots: u16,
    last_cmd: u16,
    state: State,
    fault: Fault,
    /// The command being measured (taken, not yet answered).
    running: Option<u16>,
    /// Commands refused busy while `running` was measured, answered after it.
    held: std::collections::VecDeque<u16>,
    /// The newest answers, oldest first (at most [`KEPT_ANSWERS`]).
    answers: std::collections::VecDeque<Answer>,
}

fn now_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

fn idx(addr: u16) -> usize {
    addr as usize
}

impl Registers {
    /// A table with `slots` instance slots (1..=[`MAX_SLOTS`]), state `fault`
    /// (unreachable) until the daemon is connected.
    pub fn new(slots: u16, order: WordOrder) -> Self {
        let slots = slots.clamp(1, MAX_SLOTS);
        let mut r = Self {
            plc: [0; PLC_END as usize],
            vision: vec![0; idx(SLOTS - ACK + slots * SLOT_LEN)],
            log: [0; (LOG_LEN * LOG_ENTRY) as usize],
            order,
            slots,
            last_cmd: 0,
            state: State::Fault,
            fault: Fault::DaemonUnreachable,
            running: None,
            held: std::collections::VecDeque::new(),
            answers: std::collections::VecDeque::new(),
        };
        r.sync_state();
        r
    }

    /// One past the last readable address.
    pub fn end(&self) -> u16 {
        SLOTS + self.slots * SLOT_LEN
    }

    /// The state register.
    pub fn state(&self) -> State {
        self.state
    }

    /// The kept answers, oldest first (the status page lists them).
    pub fn answers(&self) -> impl DoubleEndedIterator<Item = &Answer> {
        self.answers.iter()
    }

    /// Reads `count` registers from `addr` (FC 3 and FC 4 alike). The three blocks
    /// (commands, results, answer log) can be read, each within itself; anything else
    /// is `IllegalDataAddress`.
    pub fn read(&self, addr: u16, count: u16) -> Result<Vec<u16>, ExceptionCode> {
        let end = addr as u32 + count as u32;
        if count == 0 || count > 125 {
            return Err(ExceptionCode::IllegalDataValue);
        }
        if end <= PLC_END as u32 {
            Ok(self.plc[idx(addr)..end as usize].to_vec())
        } else if addr >= ACK && end <= self.end() as u32 {
            Ok(self.vision[idx(addr - ACK)..(end - ACK as u32) as usize].to_vec())
        } else if addr >= LOG && end <= LOG_END as u32 {
            Ok(self.log[idx(addr - LOG)..(end - LOG as u32) as usize].to_vec())
        } else {
            Err(ExceptionCode::IllegalDataAddress)
        }
    }

    /// Writes `values` at `addr` (FC 6 and FC 16). Only the PLC block is writable
    /// (`IllegalDataAddress`); the flags take 0 or 1 (`IllegalDataValue`, nothing
    /// written). The whole write lands first, then the command counter is looked at:
    /// a new value is a [`Command`], which the caller must pass to [`Self::begin`].
    pub fn write(&mut self, addr: u16, values: &[u16]) -> Result<Option<Command>, ExceptionCode> {
        let end = addr as usize + values.len();
        if values.is_empty() || values.len() > 123 {
            return Err(ExceptionCode::IllegalDataValue);
        }
        if end > PLC_END as usize {
            return Err(ExceptionCode::IllegalDataAddress);
        }
        for (i, v) in values.iter().enumerate() {
            let a = addr + i as u16;
            if (a == BOX_VALID || a == FLANGE_VALID) && *v > 1 {
                return Err(ExceptionCode::IllegalDataValue);
            }
        }
        self.plc[idx(addr)..end].copy_from_slice(values);
        let counter = self.plc[idx(CMD)];
        if counter == self.last_cmd {
            return Ok(None);
        }
        self.last_cmd = counter;
        let p = &self.plc;
        let roi = (p[idx(BOX_VALID)] == 1).then(|| {
            let b = idx(BOX);
            [p[b], p[b + 1], p[b + 2], p[b + 3]]
        });
        let flange = (p[idx(FLANGE_VALID)] == 1).then(|| {
            std::array::from_fn(|k| {
                let a = idx(FLANGE) + 2 * k;
                f32::from_bits(self.order.join([p[a], p[a + 1]]))
            })
        });
        Ok(Some(Command {
            counter,
            part: p[idx(PART)],
            roi,
            flange,
        }))
    }

    /// Takes a new command: the acknowledge counter moves to it. `Ok` when idle (the
    /// state turns busy and the caller sends it to the daemon), else the reason it is
    /// answered at once. A daemon fault or an unreachable daemon is answered in the
    /// result block now; `busy` (another command is running, or its result is out but
    /// the daemon still signals it) goes to the answer log only, after the running
    /// command's answer.
    pub fn begin(&mut self, cmd: &Command) -> Result<(), Reason> {
        self.set(ACK, cmd.counter);
        let reason = match self.state {
            State::Idle => {
                self.state = State::Busy;
                self.running = Some(cmd.counter);
                self.sync_state();
                return Ok(());
            }
            State::Busy => Reason::Busy,
            State::Fault if self.fault == Fault::DaemonFault => Reason::PipelineDown,
            State::Fault => Reason::DaemonUnreachable,
        };
        if reason != Reason::Busy {
            self.publish_for(cmd.counter, &failed(reason), true);
        } else if self.running.is_some() {
            // Answered after the running command; more than the log holds would only
            // push each other out of it, so the oldest goes unlogged.
            if self.held.len() == LOG_LEN as usize {
                self.held.pop_front();
            }
            self.held.push_back(cmd.counter);
        } else {
            self.publish_for(cmd.counter, &failed(Reason::Busy), false);
        }
        Err(reason)
    }

    /// The running command's answer: the slots, header, log, then the data-ready
    /// counter; the state returns to idle (or fault).
    pub fn finish(&mut self, counter: u16, result: &Published) {
        self.publish(counter, result);
        self.release();
    }

    /// As [`Self::finish`] but the state stays busy (the daemon is still signalling
    /// the result on its lines and would refuse a trigger): [`Self::release`] ends it.
    /// Commands refused while it ran are answered `busy` right after it.
    pub fn publish(&mut self, counter: u16, result: &Published) {
        self.publish_for(counter, result, true);
        if self.running == Some(counter) {
            self.running = None;
        }
        while let Some(c) = self.held.pop_front() {
            self.publish_for(c, &failed(Reason::Busy), false);
        }
    }

    /// The running command is over: idle (or fault).
    pub fn release(&mut self) {
        if self.state == State::Busy {
            self.state = if self.fault == Fault::None {
                State::Idle
            } else {
                State::Fault
            };
        }
        self.sync_state();
    }

    /// Publishes one answer: into the result block when `block` (else the block keeps
    /// the last measured command's poses), always into the log, then data-ready steps.
    fn publish_for(&mut self, counter: u16, r: &Published, block: bool) {
        let order = self.order;
        let seq = r.seq.unwrap_or(BRIDGE_SEQ);
        let [s0, s1] = order.split(seq);
        let n = r.slots.len().min(self.slots as usize) as u16;
        let ready = self.get(DATA_READY).wrapping_add(1);
        let answer = Answer {
            counter,
            data_ready: ready,
            seq: r.seq,
            status: r.status.unwrap_or(Status::None),
            reason: r.reason.unwrap_or(Reason::None),
            count: n,
            time_ms: now_ms(),
        };
        if block {
            self.set(SEQ, s0);
            self.set(SEQ + 1, s1);
            self.set(STATUS, answer.status as u16);
            self.set(REASON, answer.reason as u16);
            self.set(COUNT, n);
            self.set(RESULT_CMD, counter);
            self.set(FRAME, r.base_frame as u16);
            self.set(ORIGIN, answer.origin() as u16);
            for k in 0..self.slots {
                let s = r.slots.get(k as usize).copied().unwrap_or_default();
                let base = SLOTS + k * SLOT_LEN;
                let floats = s.pose.iter().chain(std::iter::once(&s.score));
                for (i, f) in floats.enumerate() {
                    let [a, b] = order.split(f.to_bits());
                    self.set(base + 2 * i as u16, a);
                    self.set(base + 2 * i as u16 + 1, b);
                }
                self.set(base + SLOT_PART, s.part);
                self.set(base + SLOT_GRASP, s.grasp);
                self.set(base + SLOT_FLAGS, s.flags());
                self.set(base + SLOT_VISIBLE, s.visible_per_mille());
            }
        }
        let e = LOG_ENTRY as usize;
        let len = self.log.len();
        self.log.copy_within(..len - e, e);
        self.log[..e].copy_from_slice(&[
            counter,
            ready,
            s0,
            s1,
            answer.status as u16,
            answer.reason as u16,
            n,
            answer.origin() as u16,
        ]);
        if self.answers.len() == KEPT_ANSWERS {
            self.answers.pop_front();
        }
        self.answers.push_back(answer);
        self.set(DATA_READY, ready);
    }

    /// The daemon's reachability and health; a running command keeps the state busy.
    pub fn set_fault(&mut self, fault: Fault) {
        self.fault = fault;
        if self.state != State::Busy {
            self.state = if fault == Fault::None {
                State::Idle
            } else {
                State::Fault
            };
        }
        self.sync_state();
    }

    /// One heartbeat step.
    pub fn beat(&mut self) {
        let v = self.get(HEARTBEAT).wrapping_add(1);
        self.set(HEARTBEAT, v);
    }

    fn sync_state(&mut self) {
        self.set(STATE, self.state as u16);
        self.set(FAULT, self.fault as u16);
    }

    fn get(&self, addr: u16) -> u16 {
        self.vision[idx(addr - ACK)]
    }

    fn set(&mut self, addr: u16, v: u16) {
        self.vision[idx(addr - ACK)] = v;
    }
}

/// A failed result with no instances.
pub fn failed(reason: Reason) -> Published {
    Published {
        status: Some(Status::Failed),
        reason: Some(reason),
        ..Published::default()
    }
}
