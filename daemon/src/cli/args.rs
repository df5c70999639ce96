//! Owns the `dcsposed` command line: its flags and their help.

use std::path::PathBuf;

use clap::Parser;

/// dcsposed: 6D pose daemon for textureless parts (DCSPose).
#[derive(Debug, Parser)]
#[command(name = "dcsposed", version, about)]
pub struct Args {
    /// Configuration file (TOML).
    #[arg(long, short = 'c', value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Check a configuration file as the start would and exit (0 if valid, 78 if not).
    #[arg(long, value_name = "FILE")]
    pub check_config: Option<PathBuf>,
    /// With --check-config: skip the checks of files, banks, users and groups (for
    /// configs written for another machine, such as the shipped example).
    #[arg(long)]
    pub no_file_checks: bool,
    /// Socket path (overrides the configuration).
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// State directory for the journal and the captures (`DIR/journal.bin`,
    /// `DIR/captures`; overrides the configuration).
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
    /// Run with the fake camera and estimator (tests and integration trials; no model).
    #[arg(long)]
    pub fake_estimator: bool,
    /// With --fake-estimator: time per estimate in milliseconds.
    #[arg(long, default_value_t = 20, value_name = "MS")]
    pub fake_delay_ms: u64,
}
