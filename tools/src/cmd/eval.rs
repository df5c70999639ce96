//! `dcspose eval`: not built yet (foundation issue).

/// Arguments of `dcspose eval`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `dcspose eval`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("dcspose eval is not implemented yet")
}
