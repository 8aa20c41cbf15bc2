//! The `ocirl` command-line program. `main` only runs [`run`] and reports its error chain.

mod bench;
mod cli;
mod collect;
mod doctor;
mod eval;
mod plot;
mod render_map;
mod reproduce;
mod rerun_blueprint;
mod rerun_columns;
mod rerun_log;
mod rerun_town;
mod soak;
mod town;
mod train;
mod vehicle;

/// The input mutator of the fuzzing tests (shared with the integration tests).
#[cfg(test)]
#[path = "../tests/common/mutate.rs"]
mod mutate;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err}");
            for cause in err.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::FAILURE
        }
    }
}

fn run(args: cli::Cli) -> anyhow::Result<()> {
    match args.command {
        cli::Command::Doctor(doctor_args) => doctor::run(&doctor_args),
        cli::Command::Town(town_args) => town::run(&town_args),
        cli::Command::Bench(bench_args) => bench::run(&bench_args),
        cli::Command::Collect(collect_args) => collect::run(&collect_args),
        cli::Command::Eval(eval_args) => eval::run(&eval_args),
        cli::Command::Train(train_args) => train::run(&train_args),
        cli::Command::Reproduce(args) => reproduce::run(&args),
        cli::Command::Vehicle(args) => vehicle::run(&args),
        cli::Command::Soak(args) => soak::run(&args),
    }
}
