//! dcspose: the offline tool. Thin `main`: parse the command line, run one subcommand,
//! print the error chain and map it to an exit code.
use std::process::ExitCode;

use clap::Parser;

mod cmd;

fn main() -> ExitCode {
    let cli = cmd::Cli::parse();
    match cmd::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("dcspose: error: {err:#}");
            cmd::validate::exit_code(&err)
        }
    }
}
