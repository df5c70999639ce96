//! Timed pulses on top of any [`SignalOutputs`]: [`Pulser::pulse`] asserts a signal and
//! schedules its release after the configured width; the owner calls
//! [`Pulser::service`] when [`Pulser::next_deadline`] is due (the daemon does it from
//! its loop, with its own timer). Nothing here sleeps, reads a clock or allocates.
//!
//! A width of zero means "level": the signal stays asserted until set otherwise.

use super::{Signal, SignalOutputs};
use std::time::Duration;

/// Pulse widths per signal (zero: held as a level).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct PulseWidths {
    /// Width of the busy pulse (normally zero: busy is a level).
    pub busy: Duration,
    /// Width of the ok pulse.
    pub ok: Duration,
    /// Width of the ng pulse.
    pub ng: Duration,
    /// Width of the fault pulse (normally zero: fault is a level).
    pub fault: Duration,
}

impl PulseWidths {
    /// The width configured for `signal`.
    pub fn of(&self, signal: Signal) -> Duration {
        match signal {
            Signal::Busy => self.busy,
            Signal::Ok => self.ok,
            Signal::Ng => self.ng,
            Signal::Fault => self.fault,
        }
    }
}

/// Signal outputs with timed pulses.
#[derive(Debug)]
pub struct Pulser<O> {
    outputs: O,
    widths: PulseWidths,
    release_at: [Option<Duration>; 4],
}

impl<O: SignalOutputs> Pulser<O> {
    /// Wraps `outputs` with the given widths.
    pub fn new(outputs: O, widths: PulseWidths) -> Self {
        Self {
            outputs,
            widths,
            release_at: [None; 4],
        }
    }

    /// Asserts `signal` at time `now`; it is released at `now + width` by
    /// [`Pulser::service`] (or held, for a zero width). Pulsing an asserted signal
    /// restarts its width.
    pub fn pulse(&mut self, signal: Signal, now: Duration) -> Result<(), O::Error> {
        self.outputs.set(signal, true)?;
        let w = self.widths.of(signal);
        self.release_at[signal.index()] = (!w.is_zero()).then(|| now + w);
        Ok(())
    }

    /// Sets `signal` to a level, cancelling any pending release.
    pub fn set(&mut self, signal: Signal, active: bool) -> Result<(), O::Error> {
        self.release_at[signal.index()] = None;
        self.outputs.set(signal, active)
    }

    /// Releases every pulse due at `now`; returns the next deadline, if any.
    pub fn service(&mut self, now: Duration) -> Result<Option<Duration>, O::Error> {
        for s in Signal::ALL {
            if self.release_at[s.index()].is_some_and(|t| t <= now) {
                self.release_at[s.index()] = None;
                self.outputs.set(s, false)?;
            }
        }
        Ok(self.next_deadline())
    }

    /// The earliest pending release.
    pub fn next_deadline(&self) -> Option<Duration> {
        self.release_at.iter().flatten().min().copied()
    }

    /// The wrapped outputs.
    pub fn outputs(&self) -> &O {
        &self.outputs
    }

    /// Gives the outputs back.
    pub fn into_inner(self) -> O {
        self.outputs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpio::sim::{SimGpio, SimSettings};
    use crate::{Clock, ManualClock};

    #[test]
    fn ok_pulses_for_its_width_and_busy_stays_a_level() {
        let clock = ManualClock::new();
        let (_trigger, outputs, handle) = SimGpio::open(clock.clone(), SimSettings::default());
        let widths = PulseWidths {
            ok: Duration::from_millis(100),
            ..PulseWidths::default()
        };
        let mut p = Pulser::new(outputs, widths);
        p.pulse(Signal::Busy, clock.now()).unwrap();
        p.pulse(Signal::Ok, clock.now()).unwrap();
        assert_eq!(p.next_deadline(), Some(Duration::from_millis(100)));
        clock.advance(Duration::from_millis(99));
        assert_eq!(
            p.service(clock.now()).unwrap(),
            Some(Duration::from_millis(100))
        );
        assert!(handle.output(Signal::Ok));
        clock.advance(Duration::from_millis(1));
        assert_eq!(p.service(clock.now()).unwrap(), None);
        assert!(!handle.output(Signal::Ok));
        assert!(handle.output(Signal::Busy));
        let log = handle.log();
        let ok: Vec<_> = log.iter().filter(|t| t.signal == Signal::Ok).collect();
        assert_eq!(ok.len(), 2);
        assert_eq!(ok[1].at - ok[0].at, Duration::from_millis(100));
        // Setting a level cancels a pending pulse release.
        p.pulse(Signal::Ok, clock.now()).unwrap();
        p.set(Signal::Ok, true).unwrap();
        assert_eq!(p.next_deadline(), None);
    }
}
