//! `ocirl bench sim [--json]`: simulator speed (see `ocirl_sim::harness::bench` for what is measured
//! and how); `ocirl bench train [--algo ...] [--json]`: each learner's training speed and
//! where its time goes (see `ocirl_agents::train_bench`).

use anyhow::Context;
use clap::{Args, ValueEnum};
use ocirl_agents::train::Algo;
use ocirl_agents::train_bench::{TrainBench, TrainBenchConfig, run_train_bench};
use ocirl_sim::EnvConfig;
use ocirl_sim::harness::bench::{BenchConfig, run_bench};

/// What to benchmark.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum BenchTarget {
    /// The simulator: Env and VecEnv steps per second.
    Sim,
    /// The learners: env steps and updates per second at their default configs, the time
    /// split, and the update's GFLOP/s against the machine's matrix multiply.
    Train,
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
    /// sim: env steps of the one-env ray-sensor measurement (the raster and sub-step runs use
    /// a fifth of it; the VecEnv runs as many env steps). train: interaction env steps per
    /// learner (the Explorer's for A2CfDoC).
    #[arg(long, default_value_t = 40_000, value_parser = clap::value_parser!(u64).range(100..=10_000_000))]
    pub steps: u64,
    /// train: the learners (repeatable; default all four).
    #[arg(long)]
    pub algo: Vec<Algo>,
    /// train: updates of the offline learners (BC, A2CfD's pre-training).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub updates: u64,
    /// train: override a key of every learner's default config, e.g. `--set a2c.num_envs=32`
    /// (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// The town spec: town1, town2, seed:N, track:N or a layout file.
    #[arg(long, default_value = "town1")]
    pub town: String,
    /// The vehicle: sedan, van or a .urdf file.
    #[arg(long, default_value = "sedan")]
    pub vehicle: String,
    /// sim: envs in the VecEnv.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub envs: u64,
    /// sim: threads of the parallel VecEnv run (0 = all cores).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
}

/// Runs `ocirl bench`.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    match args.target {
        BenchTarget::Sim => sim(args),
        BenchTarget::Train => train(args),
    }
}

fn train(args: &BenchArgs) -> anyhow::Result<()> {
    let mut config = TrainBenchConfig {
        env_steps: args.steps,
        offline_updates: args.updates,
        town: args.town.clone(),
        overrides: args.overrides.clone(),
        ..TrainBenchConfig::default()
    };
    if !args.algo.is_empty() {
        config.algos = args.algo.clone();
    }
    let quiet = args.json;
    let r = run_train_bench(&config, |what| {
        if !quiet {
            eprintln!("ocirl bench train: {what} ...");
        }
    })
    .context("running the training benchmark")?;
    if args.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        print_train(&r);
    }
    Ok(())
}

fn print_train(r: &TrainBench) {
    let m = &r.matmul;
    println!(
        "ocirl bench train: libtorch on {} thread(s): mm 1024^3 {:.1} GFLOP/s, mm {}x256x256 {:.1} GFLOP/s",
        m.threads, m.square_gflops, m.update_rows, m.update_shape_gflops
    );
    println!(
        "  {:<8} {:<12} {:>10} {:>10} {:>7} {:>8}   time split (% of wall)",
        "learner", "phase", "steps/s", "updates/s", "sim %", "GFLOP/s"
    );
    for l in &r.learners {
        let wall = l.split.wall_s.max(1e-9);
        let split: Vec<String> = l
            .split
            .parts()
            .iter()
            .map(|(name, s)| format!("{name} {:.0}", 100.0 * s / wall))
            .collect();
        println!(
            "  {:<8} {:<12} {:>10.0} {:>10.1} {:>7.1} {:>8.2}   {}",
            l.algo.to_string(),
            l.phase,
            l.env_steps_per_s,
            l.updates_per_s,
            100.0 * l.sim_share,
            l.update_gflops,
            split.join(", ")
        );
    }
}

fn sim(args: &BenchArgs) -> anyhow::Result<()> {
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
