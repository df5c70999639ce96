//! `dcspose synth`: not built yet (foundation issue).

/// Arguments of `dcspose synth`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `dcspose synth`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("dcspose synth is not implemented yet")
}
