//! The GPIO character device backend (feature `gpio-cdev`), through `gpiocdev` speaking
//! the uAPI v2: the trigger is one input line request with in-kernel edge detection and
//! debounce and kernel event timestamps (`CLOCK_MONOTONIC`); the outputs are one output
//! line request with per-line active-low. Chip path and offsets come from the config.
//!
//! Lifetime: each value owns its request. [`CdevOutputs`] drives every output inactive
//! when dropped and then releases the request; after that gpiocdev's "Output Lifetime"
//! applies (the value is indeterminate). See [`crate::gpio`] for the wiring advice.
//! Event timestamps: [`EdgeEvent::timestamp`] is when the event was read, on the
//! backend's [`Clock`]; [`EdgeEvent::kernel_timestamp`] is the kernel's edge time.

use super::{
    Edge, EdgeDetect, EdgeEvent, ErrorKind, ErrorType, Signal, SignalOutputs, TriggerInput,
    TriggerSettings,
};
use crate::{Clock, MonotonicClock};
use gpiocdev::line::{EdgeDetection, EdgeKind, Value};
use gpiocdev::Request;
use std::path::{Path, PathBuf};
use std::time::Duration;

const CONSUMER: &str = "dcsposed";

/// A failed GPIO character device operation.
#[derive(Debug, thiserror::Error)]
pub enum CdevError {
    /// gpiocdev reported an error.
    #[error("{chip}: {what}: {source}")]
    Gpio {
        /// The chip.
        chip: PathBuf,
        /// What was being done (names the line offsets).
        what: String,
        /// gpiocdev's error.
        #[source]
        source: gpiocdev::Error,
    },
    /// The configuration asks for something impossible.
    #[error("{chip}: {message}")]
    Config {
        /// The chip.
        chip: PathBuf,
        /// What is wrong.
        message: String,
    },
}

const EPERM: i32 = 1;
const ENOENT: i32 = 2;
const EACCES: i32 = 13;
const EBUSY: i32 = 16;
const ENODEV: i32 = 19;
const EINVAL: i32 = 22;

/// The errno behind a gpiocdev error, where there is one. gpiocdev does not re-export
/// its uAPI error type, so a uAPI error is matched by its (OS-provided) message.
fn errno(e: &gpiocdev::Error) -> Option<i32> {
    match e {
        gpiocdev::Error::Os(n) => Some(n.0),
        gpiocdev::Error::Uapi(_, inner) => {
            let text = inner.to_string();
            [EPERM, ENOENT, EACCES, EBUSY, ENODEV, EINVAL]
                .into_iter()
                .find(|&n| text.contains(&std::io::Error::from_raw_os_error(n).to_string()))
        }
        _ => None,
    }
}

impl super::Error for CdevError {
    fn kind(&self) -> ErrorKind {
        match self {
            CdevError::Config { .. } => ErrorKind::InvalidConfig,
            CdevError::Gpio { source, .. } => match source {
                gpiocdev::Error::GpioChip(..) | gpiocdev::Error::NoGpioChips() => {
                    ErrorKind::NotFound
                }
                gpiocdev::Error::InvalidArgument(_) => ErrorKind::InvalidConfig,
                e => match errno(e) {
                    Some(EBUSY) => ErrorKind::Busy,
                    Some(ENOENT | ENODEV | EPERM | EACCES) => ErrorKind::NotFound,
                    Some(EINVAL) => ErrorKind::InvalidConfig,
                    Some(_) => ErrorKind::Io,
                    None => ErrorKind::Other,
                },
            },
        }
    }
}

fn gpio_err(chip: &Path, what: String) -> impl FnOnce(gpiocdev::Error) -> CdevError {
    let chip = chip.to_path_buf();
    move |source| CdevError::Gpio { chip, what, source }
}

/// The trigger input on a GPIO character device.
#[derive(Debug)]
pub struct CdevTrigger<C: Clock = MonotonicClock> {
    request: Request,
    chip: PathBuf,
    offset: u32,
    edge: EdgeDetect,
    clock: C,
}

impl CdevTrigger<MonotonicClock> {
    /// Requests line `offset` of `chip` as the trigger input.
    pub fn request(chip: &Path, offset: u32, settings: TriggerSettings) -> Result<Self, CdevError> {
        Self::request_with_clock(chip, offset, settings, MonotonicClock)
    }
}

impl<C: Clock> CdevTrigger<C> {
    /// As [`CdevTrigger::request`], stamping events on `clock`.
    pub fn request_with_clock(
        chip: &Path,
        offset: u32,
        settings: TriggerSettings,
        clock: C,
    ) -> Result<Self, CdevError> {
        let mut b = Request::builder();
        b.on_chip(chip)
            .with_consumer(CONSUMER)
            .with_line(offset)
            .as_input()
            .with_edge_detection(match settings.edge {
                EdgeDetect::Rising => EdgeDetection::RisingEdge,
                EdgeDetect::Falling => EdgeDetection::FallingEdge,
                EdgeDetect::Both => EdgeDetection::BothEdges,
            });
        if !settings.debounce.is_zero() {
            b.with_debounce_period(settings.debounce);
        }
        if settings.active_low {
            b.as_active_low();
        }
        let request = b
            .request()
            .map_err(gpio_err(chip, format!("request trigger line {offset}")))?;
        Ok(Self {
            request,
            chip: chip.into(),
            offset,
            edge: settings.edge,
            clock,
        })
    }
}

impl<C: Clock> ErrorType for CdevTrigger<C> {
    type Error = CdevError;
}

impl<C: Clock> TriggerInput for CdevTrigger<C> {
    fn wait_event(&mut self, timeout: Duration) -> Result<Option<EdgeEvent>, CdevError> {
        let what = || format!("wait for trigger line {}", self.offset);
        if !self
            .request
            .wait_edge_event(timeout)
            .map_err(gpio_err(&self.chip, what()))?
        {
            return Ok(None);
        }
        let ev = self
            .request
            .read_edge_event()
            .map_err(gpio_err(&self.chip, what()))?;
        let edge = match ev.kind {
            EdgeKind::Rising => Edge::Rising,
            EdgeKind::Falling => Edge::Falling,
        };
        debug_assert!(self.edge.accepts(edge), "kernel filters edges");
        Ok(Some(EdgeEvent {
            edge,
            timestamp: self.clock.now(),
            kernel_timestamp: Some(Duration::from_nanos(ev.timestamp_ns)),
            seq: u64::from(ev.line_seqno),
        }))
    }

    fn is_active(&mut self) -> Result<bool, CdevError> {
        let v = self.request.value(self.offset).map_err(gpio_err(
            &self.chip,
            format!("read trigger line {}", self.offset),
        ))?;
        Ok(v == Value::Active)
    }
}

/// Where the four outputs are: offsets (`None`: not wired) and polarity, in
/// [`Signal::ALL`] order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct OutputLines {
    /// Line offset per signal.
    pub offsets: [Option<u32>; 4],
    /// Active when electrically low, per signal.
    pub active_low: [bool; 4],
}

/// The busy / ok / ng / fault outputs on a GPIO character device.
#[derive(Debug)]
pub struct CdevOutputs {
    request: Option<Request>,
    chip: PathBuf,
    lines: OutputLines,
    levels: [bool; 4],
}

impl CdevOutputs {
    /// Requests the wired output lines of `chip`, all driven inactive.
    pub fn request(chip: &Path, lines: OutputLines) -> Result<Self, CdevError> {
        let wired: Vec<u32> = lines.offsets.iter().flatten().copied().collect();
        for (i, a) in wired.iter().enumerate() {
            if wired[..i].contains(a) {
                return Err(CdevError::Config {
                    chip: chip.into(),
                    message: format!("output line {a} is used for two signals"),
                });
            }
        }
        let request = if wired.is_empty() {
            None
        } else {
            let mut b = Request::builder();
            b.on_chip(chip).with_consumer(CONSUMER);
            for (s, off) in Signal::ALL.iter().zip(lines.offsets) {
                if let Some(off) = off {
                    b.with_line(off).as_output(Value::Inactive);
                    if lines.active_low[s.index()] {
                        b.as_active_low();
                    } else {
                        b.as_active_high();
                    }
                }
            }
            Some(
                b.request()
                    .map_err(gpio_err(chip, format!("request output lines {wired:?}")))?,
            )
        };
        Ok(Self {
            request,
            chip: chip.into(),
            lines,
            levels: [false; 4],
        })
    }
}

impl ErrorType for CdevOutputs {
    type Error = CdevError;
}

impl SignalOutputs for CdevOutputs {
    fn set(&mut self, signal: Signal, active: bool) -> Result<(), CdevError> {
        if let (Some(req), Some(off)) = (&self.request, self.lines.offsets[signal.index()]) {
            let value = if active {
                Value::Active
            } else {
                Value::Inactive
            };
            req.set_value(off, value)
                .map_err(gpio_err(&self.chip, format!("set {signal} line {off}")))?;
        }
        self.levels[signal.index()] = active;
        Ok(())
    }

    fn get(&self, signal: Signal) -> bool {
        self.levels[signal.index()]
    }
}

impl Drop for CdevOutputs {
    fn drop(&mut self) {
        for s in Signal::ALL {
            // Best effort: a failing line must not stop the others being released.
            let _ = self.set(s, false);
        }
        self.request.take();
    }
}
