//! Command-line flags. Raw clap structs live here; each subcommand turns them into library
//! configs before any work starts.

use clap::{Args, Parser, Subcommand};

/// ocirl: a physics-based driving research platform reproducing Fenjiro & Benbrahim (2019).
#[derive(Debug, Parser)]
#[command(name = "ocirl", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Check the installation: versions, libtorch, device, and a tiny training run.
    Doctor(DoctorArgs),
    /// Towns: statistics, PNG maps, generated layouts, layout validation.
    Town(crate::town::TownArgs),
    /// Vehicles: check a URDF vehicle and print its stated and measured figures.
    Vehicle(crate::vehicle::VehicleArgs),
    /// Soak: drive many generated towns and every vehicle with random, extreme and autopilot
    /// actions; count panics, non-finite values, tunnelling and memory growth.
    Soak(crate::soak::SoakArgs),
    /// Benchmarks (simulator speed).
    Bench(crate::benchmarks::BenchArgs),
    /// Record autopilot demonstrations into a dataset directory.
    Collect(crate::collect::CollectArgs),
    /// Evaluate a policy on N episodes of a town (CoRL2017-style metrics).
    Eval(crate::eval::EvalArgs),
    /// Train BC, A2C, A2CfD or A2CfDoC into a run directory.
    Train(crate::train::TrainArgs),
    /// The paper's study end to end: Table 1, Fig. 7, Fig. 8, generalization, report.md.
    Reproduce(crate::reproduce::ReproduceArgs),
}

/// Flags of `ocirl doctor`.
#[derive(Debug, Args)]
pub struct DoctorArgs {
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Adam updates of the probe network.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub steps: u32,
}
