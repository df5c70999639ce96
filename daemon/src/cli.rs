//! Owns the `dcsposed` command line and process life: parsing arguments, logging set-up,
//! the runtime, `READY=1`, and the signal loop (`SIGTERM`/`SIGINT` stop, `SIGHUP` reloads).
//! Exit codes follow sysexits: 78 for configuration errors, 70 for internal ones.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use tokio::signal::unix::{signal, SignalKind};

use crate::daemon::{self, Hardware};
use crate::fake::{FakeCamera, FakeEstimator};
use crate::io::{NoTrigger, SimLines};
use crate::notify::{self, Watchdog};
use crate::settings::Settings;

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

fn load_settings(args: &Args) -> Result<Settings, Fail> {
    let mut s = Settings::default();
    if let Some(path) = &args.config {
        return Err(Fail::Config(config_unavailable(path)));
    }
    if let Some(p) = &args.socket {
        s.socket.path = p.clone();
    }
    if let Some(d) = &args.state_dir {
        s.journal.dir = d.clone();
    }
    Ok(s)
}

fn config_unavailable(path: &std::path::Path) -> anyhow::Error {
    anyhow::anyhow!(
        "{}: configuration files are not supported yet (the typed config crate has not landed); \
         run with the built-in defaults and --socket/--state-dir",
        path.display()
    )
}

/// The daemon's entry point.
pub fn main() -> ExitCode {
    let args = Args::parse();
    init_logging();
    if let Some(path) = &args.check_config {
        eprintln!("dcsposed: error: {:#}", config_unavailable(path));
        return ExitCode::from(EXIT_CONFIG);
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
    let settings = load_settings(&args)?;
    if !args.fake_estimator {
        return Err(Fail::Config(anyhow::anyhow!(
            "no estimator backend is available yet (the crop-match-pose engine has not landed); \
             --fake-estimator runs the daemon with a fake camera and estimator"
        )));
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| Fail::Other(e.into()))?;
    rt.block_on(serve(settings, args.fake_delay_ms))
        .map_err(Fail::Other)
}

async fn serve(settings: Settings, delay_ms: u64) -> anyhow::Result<()> {
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    let mut hup = signal(SignalKind::hangup())?;
    let delay = Duration::from_millis(delay_ms);
    let hw = Hardware {
        camera: FakeCamera::default(),
        factory: Box::new(
            move || Ok(Box::new(FakeEstimator::new(&["fake_part"], delay, 0.9)) as _),
        ),
        lines: SimLines::new(),
        trigger: NoTrigger,
    };
    notify::status("loading model and banks");
    let running = daemon::start(&settings, hw, Watchdog::from_env()).await?;
    let parts = running.shared.info.borrow().parts.len();
    notify::ready(&format!(
        "ready: {parts} parts, socket {}",
        settings.socket.path.display()
    ));
    tracing::info!("ready");
    loop {
        tokio::select! {
            _ = term.recv() => { tracing::info!("SIGTERM: stopping"); break; }
            _ = int.recv() => { tracing::info!("SIGINT: stopping"); break; }
            _ = hup.recv() => {
                tracing::info!("SIGHUP: reloading model and banks");
                notify::reloading();
                match running.reload().await {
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
