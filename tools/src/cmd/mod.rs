//! The subcommands of `dcspose`, one module each.

use clap::{Parser, Subcommand};

pub mod bank;
pub mod calibrate;
pub mod calibrate_accept;
pub mod client;
pub mod estimate;
pub mod eval;
pub mod gt_results;
pub mod inspect;
pub mod models;
pub mod oni;
pub mod parts;
pub mod stats;
pub mod synth;
pub mod train_data;
pub mod train_sources;
pub mod validate;

/// dcspose: offline tools for the DCSPose pose estimator.
#[derive(Debug, Parser)]
#[command(name = "dcspose", version, about)]
pub struct Cli {
    /// The subcommand.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Synthesise a BOP-format dataset of PrimeSense-like RGB-D scenes.
    Synth(synth::Args),
    /// Score BOP CSV results against a dataset's ground truth (VSD and more).
    Eval(eval::Args),
    /// Template banks: `dcspose bank build`.
    Bank(bank::Args),
    /// Crop-match-pose on every target of a BOP dataset, written as BOP CSV.
    Estimate(Box<estimate::Args>),
    /// Write a dataset's ground truth as BOP CSV results (checks the evaluator).
    GtResults(gt_results::Args),
    /// Generate the project's procedural demo parts as PLY meshes.
    Parts(parts::Args),
    /// Statistics of RGB-D frames (missing depth, holes, flat-surface noise, grey levels).
    FrameStats(stats::Args),
    /// Talk to a running dcsposed over its PLC socket.
    Client(client::Args),
    /// Record a BOP scene folder as an OpenNI2 `.oni` file.
    Oni(oni::Args),
    /// Write a training-pair folder (queries from synthetic scenes, positive templates).
    TrainData(train_data::Args),
    /// Check a dcsposed configuration file as the daemon's start does (exit 78 if invalid).
    Validate(validate::Args),
    /// Overlays of estimated poses on their frames, a contact sheet, score and cycle plots.
    Inspect(inspect::Args),
    /// Calibrations: `dcspose calibrate hand-eye` writes the `[robot]` section,
    /// `dcspose calibrate accept` a part's accept threshold.
    Calibrate(calibrate::Args),
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Synth(a) => synth::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Bank(a) => bank::run(a),
        Command::Estimate(a) => estimate::run(*a),
        Command::GtResults(a) => gt_results::run(a),
        Command::Parts(a) => parts::run(a),
        Command::FrameStats(a) => stats::run(a),
        Command::Client(a) => client::run(a),
        Command::Oni(a) => oni::run(a),
        Command::TrainData(a) => train_data::run(a),
        Command::Validate(a) => validate::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Calibrate(a) => calibrate::run(a),
    }
}
