//! Env steps per second (one env, ray sensors; a 64-env `VecEnv` on one and on two threads)
//! and the trajectory fingerprint, as JSON: the simulator half of `ocirl bench sim` without
//! libtorch, so that a build with other features (`--features enhanced-determinism`) is quick
//! to compare.
//!
//! `cargo run -p ocirl-sim --example sim_speed [--features enhanced-determinism]`

use ocirl_sim::harness::bench::{BenchConfig, run_bench, trajectory_fingerprint};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let config = BenchConfig {
        substeps: vec![],
        ..BenchConfig::default()
    };
    let report = run_bench(&config)?;
    let json = serde_json::json!({
        "enhanced_determinism": cfg!(feature = "enhanced-determinism"),
        "report": report,
        "fingerprint": trajectory_fingerprint(2_000)?,
    });
    println!("{}", serde_json::to_string_pretty(&json)?);
    Ok(())
}
