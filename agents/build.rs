//! Build script shared by every package that links libtorch (`ocirl-agents`, `ocirl-tools`
//! and the `ocirl` facade; the latter two point their `build` key here).
//!
//! It does two things, both so that a plain `cargo run` / `cargo test` works in a checkout
//! without `LD_LIBRARY_PATH` or an activated virtual environment:
//!
//! 1. torch-sys declares `links = "tch"` and publishes the libtorch library folder it linked
//!    against as `cargo:libtorch_lib`, which reaches the build script of a package that depends
//!    on torch-sys *directly* as `DEP_TCH_LIBTORCH_LIB`. We add that folder as an rpath to this
//!    package's binaries, tests, examples and benches (`rustc-link-arg` does not propagate to
//!    dependents, hence one build script per linking package).
//! 2. It records the rustc version and the libtorch folder for `ocirl doctor`.

use std::path::PathBuf;
use std::process::Command;

fn main() {
    // No `rerun-if-changed=build.rs`: this script is shared through `build = "../agents/build.rs"`,
    // and a relative path names a file that does not exist in the other packages, which makes
    // cargo rerun the script (and relink the package) on every build. Cargo reruns a build
    // script whose source changed anyway; `rerun-if-env-changed` keeps it from scanning the
    // whole package.
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    match std::env::var("DEP_TCH_LIBTORCH_LIB") {
        Ok(lib) => {
            // Resolve the `.venv/libtorch` link so the rpath names the real folder: libtorch's
            // own `$ORIGIN`-relative rpaths to the CUDA wheels then resolve as in Python.
            let lib = PathBuf::from(&lib)
                .canonicalize()
                .unwrap_or_else(|_| PathBuf::from(lib));
            println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
            println!("cargo:rustc-env=OCIRL_LIBTORCH_LIB={}", lib.display());
        }
        Err(_) => {
            println!(
                "cargo:warning=DEP_TCH_LIBTORCH_LIB is not set: does this package depend on torch-sys directly?"
            );
            println!("cargo:rustc-env=OCIRL_LIBTORCH_LIB=");
        }
    }
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".to_owned());
    let version = Command::new(rustc)
        .arg("--version")
        .output()
        .ok()
        .and_then(|out| String::from_utf8(out.stdout).ok())
        .map(|s| s.trim().to_owned())
        .unwrap_or_else(|| "unknown".to_owned());
    println!("cargo:rustc-env=OCIRL_RUSTC_VERSION={version}");
}
