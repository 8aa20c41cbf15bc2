//! `ocirl town ...` (issue 3: being written).

use clap::Args;

/// Flags of `ocirl town`.
#[derive(Debug, Args)]
pub struct TownArgs {}

pub fn run(_args: &TownArgs) -> anyhow::Result<()> {
    anyhow::bail!("`ocirl town` is not implemented yet")
}
