//! dcsposed: the pose daemon. Not built yet (daemon issue); it refuses to start.
use std::process::ExitCode;

fn main() -> ExitCode {
    eprintln!("dcsposed: the daemon is not implemented yet");
    ExitCode::from(70)
}
