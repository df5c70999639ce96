//! `dcspose parts`: not built yet (foundation issue).

/// Arguments of `dcspose parts`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `dcspose parts`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("dcspose parts is not implemented yet")
}
