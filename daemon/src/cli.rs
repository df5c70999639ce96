//! Owns the `dcsposed` command line and process life: parsing arguments, logging set-up,
//! the runtime, `READY=1`, and the signal loop (`SIGTERM`/`SIGINT` stop, `SIGHUP` reloads).
//! Exit codes follow sysexits: 78 for configuration errors, 70 for internal ones.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use clap::Parser;
use tokio::signal::unix::{signal, SignalKind};

use crate::daemon::{self, Hardware};
use anyhow::Context;
use dcspose_hal::camera::any::{AnyCamera, AnyOpener, CameraSpec, V4lSpec};
use dcspose_hal::camera::reconnect::{Backoff, Reconnecting};
use dcspose_hal::camera::replay::{ReplayCamera, ReplaySettings};
use dcspose_hal::gpio::sim::{SimGpio, SimHandle, SimOutputs, SimSettings, SimTrigger};
use dcspose_hal::gpio::{EdgeDetect, TriggerSettings};
use dcspose_hal::MonotonicClock;
use dcspose_hal::RgbdFrame;

use crate::engine::EngineEstimator;
use crate::fake::{FakeCamera, FakeEstimator, FrameCounter};
use crate::hw::{HalCamera, HalOutputs, HalTrigger};
use crate::io::{NoTrigger, OutputLines, SimLines};
use crate::notify::{self, Watchdog};
use crate::pipeline::{EstimatorFactory, FrameSource};
use crate::settings::Settings;

/// The camera the engine runs on.
type ReconnectingCamera = Reconnecting<AnyCamera, AnyOpener, MonotonicClock>;

/// sysexits `EX_CONFIG`.
pub const EXIT_CONFIG: u8 = 78;
/// sysexits `EX_SOFTWARE`.
pub const EXIT_SOFTWARE: u8 = 70;

/// dcsposed: 6D pose daemon for textureless parts (DCSPose).
#[derive(Debug, Parser)]
#[command(name = "dcsposed", version, about)]
pub struct Args {
    /// Configuration file (TOML).
    #[arg(long, short = 'c', value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Check a configuration file and exit (0 if valid).
    #[arg(long, value_name = "FILE")]
    pub check_config: Option<PathBuf>,
    /// With --check-config: skip the checks that files and folders exist (for configs
    /// written for another machine, such as the shipped example).
    #[arg(long)]
    pub no_file_checks: bool,
    /// Socket path (overrides the configuration).
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// State directory for the journal (overrides the configuration).
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
    /// Run with the fake camera and estimator (tests and integration trials; no model).
    #[arg(long)]
    pub fake_estimator: bool,
    /// With --fake-estimator: time per estimate in milliseconds.
    #[arg(long, default_value_t = 20, value_name = "MS")]
    pub fake_delay_ms: u64,
}

/// Why the daemon did not run.
#[derive(Debug)]
enum Fail {
    Config(anyhow::Error),
    Other(anyhow::Error),
}

/// Loads the configuration and validates it; with `strict = false` (the fake estimator,
/// which needs no camera, model or banks) problems are logged as warnings instead.
fn load_config(path: Option<&Path>, strict: bool) -> Result<dcspose_config::Config, Fail> {
    let loaded = dcspose_config::load(path).map_err(|e| Fail::Config(e.into()))?;
    for w in &loaded.warnings {
        tracing::warn!("{w}");
    }
    if let Err(e) = loaded.validate(dcspose_config::CheckOptions {
        check_files: strict,
    }) {
        if strict {
            return Err(Fail::Config(e.into()));
        }
        tracing::warn!(
            "{:#} (ignored with --fake-estimator)",
            anyhow::Error::from(e)
        );
    }
    Ok(loaded.config)
}

fn load_settings(args: &Args, config: &dcspose_config::Config) -> Result<Settings, Fail> {
    let mut s = Settings::from_config(config);
    if let Some(p) = &args.socket {
        s.socket.path = p.clone();
    }
    if let Some(d) = &args.state_dir {
        s.journal.path = d.join("journal.bin");
    }
    Ok(s)
}

/// The daemon's entry point.
pub fn main() -> ExitCode {
    let args = Args::parse();
    init_logging();
    if let Some(path) = &args.check_config {
        return match dcspose_config::validate_file(
            path,
            dcspose_config::CheckOptions {
                check_files: !args.no_file_checks,
            },
        ) {
            Ok(loaded) => {
                for w in &loaded.warnings {
                    eprintln!("dcsposed: warning: {w}");
                }
                println!("{}: ok", path.display());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("dcsposed: error: {:#}", anyhow::Error::from(e));
                ExitCode::from(EXIT_CONFIG)
            }
        };
    }
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Fail::Config(e)) => {
            tracing::error!("{e:#}");
            eprintln!("dcsposed: error: {e:#}");
            ExitCode::from(EXIT_CONFIG)
        }
        Err(Fail::Other(e)) => {
            tracing::error!("{e:#}");
            eprintln!("dcsposed: error: {e:#}");
            ExitCode::from(EXIT_SOFTWARE)
        }
    }
}

/// Plain lines without colour or timestamps when under journald (it adds its own).
fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("DCSPOSE_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let journald = std::env::var_os("JOURNAL_STREAM").is_some();
    let b = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(false)
        .with_writer(std::io::stderr);
    let _ = if journald {
        b.without_time().with_target(false).try_init()
    } else {
        b.try_init()
    };
}

fn run(args: Args) -> Result<(), Fail> {
    let config = load_config(args.config.as_deref(), !args.fake_estimator)?;
    let settings = load_settings(&args, &config)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| Fail::Other(e.into()))?;
    if args.fake_estimator {
        return rt
            .block_on(serve(
                settings,
                config,
                args.config.clone(),
                args.fake_delay_ms,
            ))
            .map_err(Fail::Other);
    }
    let camera = open_camera(&config).map_err(Fail::Config)?;
    // The engine's factory re-reads the configuration file, so SIGHUP picks up new banks
    // and a new model; on failure the worker keeps the old estimator.
    let path = args.config.clone();
    let gpio_cfg = config.gpio.clone();
    let first = Mutex::new(Some(config));
    let factory: EstimatorFactory<RgbdFrame> = Box::new(move || {
        let config = match first.lock().ok().and_then(|mut f| f.take()) {
            Some(c) => c,
            None => match load_config(path.as_deref(), true) {
                Ok(c) => c,
                Err(Fail::Config(e) | Fail::Other(e)) => return Err(e),
            },
        };
        Ok(Box::new(EngineEstimator::load(&config)?) as _)
    });
    let parts = Arc::new(Mutex::new(Vec::new()));
    let camera = HalCamera(camera);
    let path = args.config.clone();
    match gpio_cfg.backend {
        dcspose_config::GpioBackend::Sim => {
            let gpio = sim_gpio(&gpio_cfg);
            rt.block_on(serve_with(settings, camera, factory, parts, path, gpio))
        }
        dcspose_config::GpioBackend::Cdev => {
            let gpio = cdev_gpio(&gpio_cfg).map_err(Fail::Config)?;
            rt.block_on(serve_with(settings, camera, factory, parts, path, gpio))
        }
    }
    .map_err(Fail::Other)
}

/// The hal description of `[camera]`.
fn camera_spec(config: &dcspose_config::Config) -> anyhow::Result<CameraSpec> {
    let cam = &config.camera;
    Ok(match cam.backend {
        dcspose_config::CameraBackend::Replay => CameraSpec::Replay {
            path: cam
                .path
                .clone()
                .context("[camera] backend \"replay\" needs path = a recorded BOP scene folder")?,
            settings: ReplaySettings {
                rate_hz: (cam.rate_hz > 0.0).then_some(cam.rate_hz),
                looping: cam.looping,
                fault: None,
            },
        },
        dcspose_config::CameraBackend::Openni2 => CameraSpec::OpenNi2 {
            uri: cam.uri.clone(),
        },
        dcspose_config::CameraBackend::V4l => CameraSpec::V4l(V4lSpec {
            device: cam
                .device
                .clone()
                .context("[camera] backend \"v4l\" needs device")?,
            depth_device: cam.depth_device.clone(),
            size: cam.size.map(|[w, h]| (w, h)),
            intrinsics: cam.intrinsics,
            depth_scale: cam.depth_scale,
        }),
    })
}

/// The camera of `[camera]`, reopened with back-off when it drops out (grabs fail with a
/// camera fault meanwhile; the daemon keeps serving).
fn open_camera(config: &dcspose_config::Config) -> anyhow::Result<ReconnectingCamera> {
    let spec = camera_spec(config)?;
    tracing::info!("camera: {spec:?}");
    let backoff = Backoff {
        initial: Duration::from_millis(config.camera.reconnect_initial_ms),
        max: Duration::from_millis(config.camera.reconnect_max_ms),
    };
    AnyCamera::open_reconnecting(spec, backoff).context("opening the camera")
}

/// The replay camera of `[camera]` (the fake estimator's frames).
fn open_replay(config: &dcspose_config::Config) -> anyhow::Result<ReplayCamera> {
    match camera_spec(config)? {
        CameraSpec::Replay { path, settings } => ReplayCamera::open(&path, settings)
            .with_context(|| format!("camera: replay of {}", path.display())),
        other => anyhow::bail!("--fake-estimator replays recordings only, not {other:?}"),
    }
}

/// The GPIO lines the daemon drives and reads, and for the simulated backend the handle
/// that `SIGUSR1` drives (one simulated trigger edge per signal).
struct Gpio<L, T> {
    lines: L,
    trigger: T,
    sim: Option<SimHandle<MonotonicClock>>,
}

fn trigger_settings(t: &dcspose_config::TriggerConfig) -> TriggerSettings {
    TriggerSettings {
        edge: match t.edge {
            dcspose_config::EdgeConfig::Rising => EdgeDetect::Rising,
            dcspose_config::EdgeConfig::Falling => EdgeDetect::Falling,
            dcspose_config::EdgeConfig::Both => EdgeDetect::Both,
        },
        debounce: Duration::from_millis(t.debounce_ms),
        active_low: t.active_low,
    }
}

/// The outputs' polarity in [`Signal::ALL`] order (busy, ok, ng, fault).
fn outputs_active_low(o: &dcspose_config::OutputsConfig) -> [bool; 4] {
    [&o.busy, &o.ok, &o.ng, &o.fault].map(|l| l.as_ref().is_some_and(|l| l.active_low))
}

/// Simulated lines (`[gpio] backend = "sim"`): triggers come from `SIGUSR1` and the socket.
fn sim_gpio(
    g: &dcspose_config::GpioConfig,
) -> Gpio<HalOutputs<SimOutputs<MonotonicClock>>, HalTrigger<SimTrigger<MonotonicClock>>> {
    let settings = SimSettings {
        trigger: trigger_settings(&g.trigger),
        outputs_active_low: outputs_active_low(&g.outputs),
    };
    let (trigger, outputs, handle) = SimGpio::open(MonotonicClock, settings);
    tracing::info!("gpio: simulated lines (SIGUSR1 = one trigger edge)");
    Gpio {
        lines: HalOutputs(outputs),
        trigger: HalTrigger(trigger),
        sim: Some(handle),
    }
}

/// The GPIO character device (`[gpio] backend = "cdev"`).
#[cfg(feature = "gpio-cdev")]
fn cdev_gpio(
    g: &dcspose_config::GpioConfig,
) -> anyhow::Result<
    Gpio<
        HalOutputs<dcspose_hal::gpio::cdev::CdevOutputs>,
        HalTrigger<dcspose_hal::gpio::cdev::CdevTrigger>,
    >,
> {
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
        lines: HalOutputs(outputs),
        trigger: HalTrigger(trigger),
        sim: None,
    })
}

/// Without the `gpio-cdev` feature the character device cannot be opened.
#[cfg(not(feature = "gpio-cdev"))]
fn cdev_gpio(_: &dcspose_config::GpioConfig) -> anyhow::Result<Gpio<SimLines, NoTrigger>> {
    anyhow::bail!("[gpio] backend \"cdev\": this dcsposed was built without the gpio-cdev feature")
}

fn part_names(c: &dcspose_config::Config) -> Vec<String> {
    if c.parts.is_empty() {
        vec!["fake_part".to_string()]
    } else {
        c.parts.iter().map(|p| p.name.clone()).collect()
    }
}

/// Picks the camera for the fake estimator: the hal replay backend when `[camera]` names a
/// replay folder, else the fake camera.
async fn serve(
    settings: Settings,
    config: dcspose_config::Config,
    config_path: Option<PathBuf>,
    delay_ms: u64,
) -> anyhow::Result<()> {
    let cam = &config.camera;
    let parts = Arc::new(Mutex::new(part_names(&config)));
    match (cam.backend, &cam.path) {
        (dcspose_config::CameraBackend::Replay, Some(_)) => {
            let camera = open_replay(&config)?;
            let factory = fake_factory(parts.clone(), delay_ms);
            serve_with(
                settings,
                HalCamera(camera),
                factory,
                parts,
                config_path,
                no_gpio(),
            )
            .await
        }
        _ => {
            tracing::info!("camera: fake (no replay folder configured)");
            let factory = fake_factory(parts.clone(), delay_ms);
            serve_with(
                settings,
                FakeCamera::default(),
                factory,
                parts,
                config_path,
                no_gpio(),
            )
            .await
        }
    }
}

/// The fake estimator runs without GPIO (socket triggers only).
fn no_gpio() -> Gpio<SimLines, NoTrigger> {
    Gpio {
        lines: SimLines::new(),
        trigger: NoTrigger,
        sim: None,
    }
}

/// The fake estimator's factory: it reads the part names of the current configuration.
fn fake_factory<F: FrameCounter>(
    parts: Arc<Mutex<Vec<String>>>,
    delay_ms: u64,
) -> EstimatorFactory<F> {
    let delay = Duration::from_millis(delay_ms);
    Box::new(move || {
        let names = parts
            .lock()
            .map_err(|_| anyhow::anyhow!("parts lock poisoned"))?
            .clone();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        Ok(Box::new(FakeEstimator::new(&names, delay, 0.9)) as _)
    })
}

async fn serve_with<S: FrameSource, L: OutputLines, T: crate::io::TriggerInput>(
    settings: Settings,
    camera: S,
    factory: EstimatorFactory<S::Frame>,
    parts: Arc<Mutex<Vec<String>>>,
    config_path: Option<PathBuf>,
    gpio: Gpio<L, T>,
) -> anyhow::Result<()> {
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    let mut hup = signal(SignalKind::hangup())?;
    let mut usr1 = signal(SignalKind::user_defined1())?;
    let sim = gpio.sim;
    let hw = Hardware {
        camera,
        factory,
        lines: gpio.lines,
        trigger: gpio.trigger,
    };
    notify::status("loading model and banks");
    let running = daemon::start(&settings, hw, Watchdog::from_env()).await?;
    let n = running.shared.info.borrow().parts.len();
    notify::ready(&format!(
        "ready: {n} parts, socket {}",
        settings.socket.path.display()
    ));
    tracing::info!("ready");
    loop {
        tokio::select! {
            _ = term.recv() => { tracing::info!("SIGTERM: stopping"); break; }
            _ = int.recv() => { tracing::info!("SIGINT: stopping"); break; }
            _ = usr1.recv() => match &sim {
                Some(h) => { tracing::info!("SIGUSR1: simulated trigger edge"); h.trigger(); }
                None => tracing::warn!("SIGUSR1 ignored: the GPIO lines are not simulated"),
            },
            _ = hup.recv() => {
                tracing::info!("SIGHUP: reloading configuration, model and banks");
                notify::reloading();
                // Socket, journal and GPIO settings apply at the next restart.
                let old = parts.lock().map(|p| p.clone()).unwrap_or_default();
                match load_config(config_path.as_deref(), false) {
                    Ok(c) => {
                        if let Ok(mut p) = parts.lock() {
                            *p = part_names(&c);
                        }
                    }
                    Err(Fail::Config(e) | Fail::Other(e)) => {
                        tracing::error!("reload: {e:#}; keeping the old configuration");
                    }
                }
                let result = running.reload().await;
                if result.is_err() {
                    if let Ok(mut p) = parts.lock() {
                        *p = old;
                    }
                }
                match result {
                    Ok(info) => {
                        tracing::info!("reloaded: {} ({} parts)", info.describe, info.parts.len());
                        notify::ready(&format!("ready: {} parts (reloaded)", info.parts.len()));
                    }
                    Err(e) => {
                        tracing::error!("reload failed, keeping the old model and banks: {e}");
                        notify::ready("ready: reload failed, old model and banks kept");
                    }
                }
            }
        }
    }
    notify::stopping();
    running.stop().await;
    tracing::info!("stopped");
    Ok(())
}
