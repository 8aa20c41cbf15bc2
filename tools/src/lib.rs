//! The `ocirl` command-line program as a library: every subcommand's flags and work
//! ([`cli`] and one module each), the paper's study ([`reproduce`]), the Rerun recordings
//! ([`rerun_log`] and its helpers) and the PNG charts and maps ([`plot`], [`render_map`]).
//! The binary (`src/main.rs`) only parses the command line, calls [`run`] and prints the error
//! chain.

#![warn(missing_docs)]

pub mod benchmarks;
pub mod cli;
pub mod collect;
pub mod doctor;
pub mod eval;
pub mod plot;
pub mod render_map;
pub mod reproduce;
pub mod rerun_blueprint;
pub mod rerun_columns;
pub mod rerun_log;
pub mod rerun_town;
pub mod soak;
pub mod town;
pub mod train;
pub mod vehicle;

/// The input mutator of the fuzzing tests (shared with the integration tests).
#[cfg(test)]
#[path = "../tests/common/mutate.rs"]
mod mutate;

/// Runs one parsed command line.
pub fn run(args: cli::Cli) -> anyhow::Result<()> {
    match args.command {
        cli::Command::Doctor(doctor_args) => doctor::run(&doctor_args),
        cli::Command::Town(town_args) => town::run(&town_args),
        cli::Command::Bench(bench_args) => benchmarks::run(&bench_args),
        cli::Command::Collect(collect_args) => collect::run(&collect_args),
        cli::Command::Eval(eval_args) => eval::run(&eval_args),
        cli::Command::Train(train_args) => train::run(&train_args),
        cli::Command::Reproduce(args) => reproduce::run(&args),
        cli::Command::Vehicle(args) => vehicle::run(&args),
        cli::Command::Soak(args) => soak::run(&args),
    }
}
