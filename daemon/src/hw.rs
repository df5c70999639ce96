//! Owns the adapters from the `dcspose-hal` traits to the daemon's own seams: a hal
//! [`Camera`] as a [`FrameSource`] (frames are [`RgbdFrame`]s allocated once from the
//! camera's format), hal [`TriggerInput`] / [`SignalOutputs`] as the daemon's
//! [`crate::io::TriggerInput`] / [`OutputLines`]. Errors are logged with their detail and
//! mapped to the result's failure reason; nothing here allocates on success.

use dcspose_hal::{Camera, RgbdFrame, Signal, SignalOutputs, TriggerInput};

use crate::io::{Line, OutputLines};
use crate::pipeline::FrameSource;
use crate::result::Failure;

/// A hal camera as the pipeline's frame source.
#[derive(Debug)]
pub struct HalCamera<C>(pub C);

impl<C: Camera + Send + 'static> FrameSource for HalCamera<C> {
    type Frame = RgbdFrame;

    fn alloc_frame(&self) -> RgbdFrame {
        RgbdFrame::for_format(&self.0.format())
    }

    fn grab_into(&mut self, frame: &mut RgbdFrame) -> Result<(), Failure> {
        self.0.grab_into(frame).map_err(|e| {
            tracing::error!("camera: {e}");
            Failure::Camera
        })
    }
}

/// A hal trigger input as the daemon's trigger input.
#[derive(Debug)]
pub struct HalTrigger<T>(pub T);

impl<T: TriggerInput + Send + 'static> crate::io::TriggerInput for HalTrigger<T> {
    fn wait(&mut self, timeout: std::time::Duration) -> Result<bool, String> {
        self.0
            .wait_event(timeout)
            .map(|e| e.is_some())
            .map_err(|e| e.to_string())
    }
}

/// hal signal outputs as the daemon's output lines.
#[derive(Debug)]
pub struct HalOutputs<O>(pub O);

fn signal(line: Line) -> Signal {
    match line {
        Line::Busy => Signal::Busy,
        Line::Ok => Signal::Ok,
        Line::Ng => Signal::Ng,
        Line::Fault => Signal::Fault,
    }
}

impl<O: SignalOutputs + Send + 'static> OutputLines for HalOutputs<O> {
    fn set(&mut self, line: Line, active: bool) -> Result<(), String> {
        self.0.set(signal(line), active).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::TriggerInput as _;
    use dcspose_hal::gpio::sim::{SimGpio, SimSettings};
    use dcspose_hal::MonotonicClock;
    use std::time::Duration;

    #[test]
    fn hal_sim_gpio_drives_the_daemon_traits() {
        let (trig, outs, handle) = SimGpio::open(MonotonicClock, SimSettings::default());
        let mut t = HalTrigger(trig);
        let mut o = HalOutputs(outs);
        assert!(!t.wait(Duration::from_millis(1)).unwrap());
        handle.trigger();
        assert!(t.wait(Duration::from_millis(100)).unwrap());
        o.set(Line::Ng, true).unwrap();
        assert!(handle.output(Signal::Ng));
        assert!(!handle.output(Signal::Ok));
    }
}
