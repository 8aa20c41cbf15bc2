//! The `ocirl` command-line program. `main` only parses the command line, runs
//! [`ocirl_tools::run`] and reports its error chain.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = ocirl_tools::cli::Cli::parse();
    match ocirl_tools::run(args) {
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
