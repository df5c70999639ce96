//! `dcspose validate -c FILE`: checks a dcsposed configuration with the daemon's own
//! validation (`dcspose_daemon::check::validate_file`, which `dcsposed --check-config`
//! and the daemon's start run too), prints every problem with its key and line, and exits
//! 78 (`EX_CONFIG`) when the file is not valid. CI runs it on every shipped config.

use std::path::PathBuf;
use std::process::ExitCode;

use dcspose_config::{CheckOptions, ConfigError};

/// sysexits `EX_CONFIG`: what `dcsposed` exits with for a bad config.
const EXIT_CONFIG: u8 = 78;

/// `dcspose validate` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The configuration file (TOML).
    #[arg(long, short = 'c', value_name = "FILE")]
    pub config: PathBuf,
    /// Skip the checks of files, banks, users and groups (a config written for another
    /// machine, such as config/dcsposed.example.toml).
    #[arg(long)]
    pub no_file_checks: bool,
}

/// Validates the file; an invalid one is a [`ConfigError`] (exit 78, [`exit_code`]).
pub fn run(a: Args) -> anyhow::Result<()> {
    let opts = CheckOptions {
        check_files: !a.no_file_checks,
    };
    let loaded = dcspose_daemon::check::validate_file(&a.config, opts)?;
    for w in &loaded.warnings {
        eprintln!("dcspose: warning: {w}");
    }
    println!("{}: ok", a.config.display());
    Ok(())
}

/// The exit code of a failed command: 78 for a config error, else 1.
pub fn exit_code(err: &anyhow::Error) -> ExitCode {
    if err.is::<ConfigError>() {
        ExitCode::from(EXIT_CONFIG)
    } else {
        ExitCode::FAILURE
    }
}
