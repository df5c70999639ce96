//! dcspose: the offline tool (scene synthesis, evaluation, parts, ...).
use std::process::ExitCode;

fn main() -> ExitCode {
    eprintln!("dcspose: no subcommands yet");
    ExitCode::from(64)
}
