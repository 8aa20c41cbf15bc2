//! Helpers shared by the integration tests of the `ocirl` program.

#![allow(dead_code)]

pub mod mutate;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `ocirl` binary of this build.
pub fn ocirl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ocirl"))
}

/// `out`, asserting that the command that gave it succeeded (`what` names it).
pub fn succeeded(out: Output, what: &str) -> Output {
    assert!(
        out.status.success(),
        "{what} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Two autopilot episodes on town1 (with steering noise when `noise`) in `dir/demos`.
pub fn demos(dir: &Path, noise: bool) -> PathBuf {
    let d = dir.join("demos");
    let mut c = ocirl();
    c.args(["collect", "--town", "town1", "--episodes", "2", "-o"])
        .arg(&d);
    if noise {
        c.arg("--noise");
    }
    succeeded(c.output().unwrap(), "collect");
    d
}
