//! `ocirl bench sim [--json]`: simulator speed (see `ocirl_sim::bench` for what is measured
//! and how). Build with `--release`.

use anyhow::Context;
use clap::{Args, ValueEnum};
use ocirl_sim::EnvConfig;
use ocirl_sim::bench::{BenchConfig, run_bench};

/// What to benchmark.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum BenchTarget {
    /// The simulator: Env and VecEnv steps per second.
    Sim,
}

/// Flags of `ocirl bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// What to benchmark.
    #[arg(value_enum)]
    pub target: BenchTarget,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Env steps of the one-env ray-sensor measurement (the raster and sub-step runs use a
    /// fifth of it; the VecEnv runs as many env steps).
    #[arg(long, default_value_t = 40_000, value_parser = clap::value_parser!(u64).range(100..=10_000_000))]
    pub steps: u64,
    /// The town spec: town1, town2, seed:N or a layout file.
    #[arg(long, default_value = "town1")]
    pub town: String,
    /// The vehicle: sedan, van or a .urdf file.
    #[arg(long, default_value = "sedan")]
    pub vehicle: String,
    /// Envs in the VecEnv.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub envs: u64,
    /// Threads of the parallel VecEnv run (0 = all cores).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
}

pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let BenchTarget::Sim = args.target;
    let config = BenchConfig {
        env: EnvConfig {
            town: args.town.clone(),
            vehicle: args.vehicle.clone(),
            ..EnvConfig::default()
        },
        steps: args.steps,
        envs: args.envs as usize,
        threads: args.threads,
        ..BenchConfig::default()
    };
    let r = run_bench(&config).context("running the simulator benchmark")?;
    if args.json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    println!(
        "ocirl bench sim: {} ({} cores), {}, {} lane + {} obstacle rays, {} Hz control, {} physics sub-steps",
        r.town, r.cores, r.vehicle, r.lane_rays, r.obstacle_rays, r.control_hz, r.substeps
    );
    let row = |what: String, value: String| println!("  {what:<40} {value}");
    row(
        "one env, one thread, ray sensors".into(),
        format!("{:>9.0} steps/s", r.rays_steps_per_sec),
    );
    row(
        "one env, one thread, + raster".into(),
        format!("{:>9.0} steps/s", r.raster_steps_per_sec),
    );
    row(
        format!("VecEnv of {}, 1 thread", r.vec_envs),
        format!("{:>9.0} steps/s", r.vec_single_thread_steps_per_sec),
    );
    row(
        format!("VecEnv of {}, {} threads", r.vec_envs, r.vec_threads),
        format!(
            "{:>9.0} steps/s ({:.2}x)",
            r.vec_steps_per_sec, r.vec_speedup
        ),
    );
    let c = r.cost_split_us_per_step;
    row(
        "cost per step, us".into(),
        format!(
            "physics {:.1}, sensors {:.1}, measurements {:.1}, reward {:.2}; raster {:.1}",
            c.physics, c.sensors, c.measurements, c.reward, c.raster
        ),
    );
    for p in &r.substep_tradeoff {
        row(
            format!("ray sensors, {} physics sub-step(s)", p.substeps),
            format!("{:>9.0} steps/s", p.rays_steps_per_sec),
        );
    }
    Ok(())
}
