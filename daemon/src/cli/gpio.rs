//! Owns setting up the GPIO lines of `[gpio]`: the simulated lines (`SIGUSR1` is a trigger
//! edge), the character device (feature `gpio-cdev`), and no lines at all for the fake
//! estimator.

use std::time::Duration;

#[cfg(feature = "gpio-cdev")]
use anyhow::Context;
use dcspose_config::{EdgeConfig, GpioConfig, OutputsConfig, TriggerConfig};
use dcspose_hal::gpio::sim::{SimGpio, SimHandle, SimOutputs, SimSettings, SimTrigger};
use dcspose_hal::gpio::{EdgeDetect, TriggerSettings};
use dcspose_hal::MonotonicClock;

/// The GPIO lines the daemon drives and reads, and for the simulated backend the handle
/// that `SIGUSR1` drives (one simulated trigger edge per signal).
pub struct Gpio<L, T> {
    /// The output lines.
    pub lines: L,
    /// The trigger input.
    pub trigger: T,
    /// The simulated trigger, if the lines are simulated.
    pub sim: Option<SimHandle<MonotonicClock>>,
}

fn trigger_settings(t: &TriggerConfig) -> TriggerSettings {
    TriggerSettings {
        edge: match t.edge {
            EdgeConfig::Rising => EdgeDetect::Rising,
            EdgeConfig::Falling => EdgeDetect::Falling,
            EdgeConfig::Both => EdgeDetect::Both,
        },
        debounce: Duration::from_millis(t.debounce_ms),
        active_low: t.active_low,
    }
}

/// The outputs' polarity in `Signal::ALL` order (busy, ok, ng, fault).
fn outputs_active_low(o: &OutputsConfig) -> [bool; 4] {
    [&o.busy, &o.ok, &o.ng, &o.fault].map(|l| l.as_ref().is_some_and(|l| l.active_low))
}

/// hal's simulated lines on the process's monotonic clock.
pub type SimLines = Gpio<SimOutputs<MonotonicClock>, SimTrigger<MonotonicClock>>;

/// Simulated lines (`[gpio] backend = "sim"`): triggers come from `SIGUSR1` and the socket.
pub fn sim_gpio(g: &GpioConfig) -> SimLines {
    let settings = SimSettings {
        trigger: trigger_settings(&g.trigger),
        outputs_active_low: outputs_active_low(&g.outputs),
    };
    let (trigger, outputs, handle) = SimGpio::open(MonotonicClock, settings);
    tracing::info!("gpio: simulated lines (SIGUSR1 = one trigger edge)");
    Gpio {
        lines: outputs,
        trigger,
        sim: Some(handle),
    }
}

/// The GPIO character device (`[gpio] backend = "cdev"`).
#[cfg(feature = "gpio-cdev")]
pub fn cdev_gpio(
    g: &GpioConfig,
) -> anyhow::Result<Gpio<dcspose_hal::gpio::cdev::CdevOutputs, dcspose_hal::gpio::cdev::CdevTrigger>>
{
    use dcspose_hal::gpio::cdev::{CdevOutputs, CdevTrigger, OutputLines};
    let o = &g.outputs;
    let lines = OutputLines {
        offsets: [&o.busy, &o.ok, &o.ng, &o.fault].map(|l| l.as_ref().map(|l| l.offset)),
        active_low: outputs_active_low(o),
    };
    let trigger = CdevTrigger::request(&g.chip, g.trigger.offset, trigger_settings(&g.trigger))
        .with_context(|| {
            format!(
                "gpio: trigger line {} on {}",
                g.trigger.offset,
                g.chip.display()
            )
        })?;
    let outputs = CdevOutputs::request(&g.chip, lines)
        .with_context(|| format!("gpio: output lines on {}", g.chip.display()))?;
    tracing::info!(
        "gpio: {} (trigger line {})",
        g.chip.display(),
        g.trigger.offset
    );
    Ok(Gpio {
        lines: outputs,
        trigger,
        sim: None,
    })
}

/// Without the `gpio-cdev` feature the character device cannot be opened (validation
/// refuses such a config before this is reached).
#[cfg(not(feature = "gpio-cdev"))]
pub fn cdev_gpio(_: &GpioConfig) -> anyhow::Result<SimLines> {
    anyhow::bail!("[gpio] backend \"cdev\": this dcsposed was built without the gpio-cdev feature")
}

/// The fake estimator runs without GPIO (socket triggers only): hal's simulated lines
/// with nothing driving the input.
pub fn no_gpio() -> SimLines {
    let (trigger, lines, _handle) = SimGpio::open(MonotonicClock, SimSettings::default());
    Gpio {
        lines,
        trigger,
        sim: None,
    }
}
