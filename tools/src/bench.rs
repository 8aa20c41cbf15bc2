//! `ocirl bench ...` (issue 4: being written).

use clap::Args;

/// Flags of `ocirl bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {}

pub fn run(_args: &BenchArgs) -> anyhow::Result<()> {
    anyhow::bail!("`ocirl bench` is not implemented yet")
}
