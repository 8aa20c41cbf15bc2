//! `ocirl bench sim [--json]`: simulator speed — env steps per second for one env on one
//! thread (ray sensors; raster), for a `VecEnv` on one and on several threads, the cost
//! split of a step, and the sub-step trade-off.
//!
//! The car is driven by a small pure-pursuit controller on the route (not the autopilot), so
//! the episodes look like real driving; ended episodes are reset and the resets count in the
//! time. Each figure is the best of three runs (the machine may be shared).

use std::time::Instant;

use anyhow::Context;
use clap::{Args, ValueEnum};
use ocirl_sim::{Action, Env, EnvConfig, RasterConfig, VecEnv};
use serde_json::json;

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
    /// Env steps for the one-env ray-sensor measurement (the raster and sub-step runs use a
    /// fifth of it).
    #[arg(long, default_value_t = 40_000, value_parser = clap::value_parser!(u64).range(100..=10_000_000))]
    pub steps: u64,
    /// The town spec.
    #[arg(long, default_value = "town1")]
    pub town: String,
    /// Envs in the VecEnv.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub envs: u64,
    /// Threads for the parallel VecEnv run (0 = all cores).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
}

/// Pure pursuit on the route with a speed target (8 m/s, 4 m/s before turns).
fn drive(env: &Env) -> Action {
    let m = env.measurements();
    let pose = env.pose();
    let spec = env.vehicle_spec();
    let look = 3.0 + 0.6 * m.speed.max(0.0);
    let q = env.route().path().point_at(m.route_s + look);
    let alpha = (q[1] - pose.y).atan2(q[0] - pose.x) - pose.yaw;
    let delta = (2.0 * spec.wheelbase() * alpha.sin() / look).atan();
    let turning = m.command_distance < 20.0
        && matches!(
            m.command,
            ocirl_towns::Command::Left | ocirl_towns::Command::Right
        );
    let target = if turning { 4.0 } else { 8.0 };
    Action::new(
        (delta / spec.max_steer) as f32,
        (0.5 * (target - m.speed)).clamp(-1.0, 1.0) as f32,
    )
}

/// Steps one env `steps` times (resetting ended episodes); returns steps per second.
fn run_env(env: &mut Env, steps: u64) -> anyhow::Result<f64> {
    let mut seed = 0;
    env.reset_in_place(seed);
    let t0 = Instant::now();
    for _ in 0..steps {
        let out = env.step_in_place(drive(env))?;
        if out.terminated || out.truncated {
            seed += 1;
            env.reset_in_place(seed);
        }
    }
    Ok(steps as f64 / t0.elapsed().as_secs_f64())
}

/// Steps a VecEnv `vec_steps` times; returns env steps per second.
fn run_vec(v: &mut VecEnv, vec_steps: u64) -> anyhow::Result<f64> {
    v.reset(0);
    let n = v.num_envs();
    let mut actions = vec![0.0f32; 2 * n];
    let t0 = Instant::now();
    for _ in 0..vec_steps {
        for (a, env) in actions.chunks_exact_mut(2).zip(v.envs()) {
            let act = drive(env);
            a[0] = act.steer;
            a[1] = act.throttle_brake;
        }
        v.step(&actions)?;
    }
    Ok((vec_steps * n as u64) as f64 / t0.elapsed().as_secs_f64())
}

pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let BenchTarget::Sim = args.target;
    let base = EnvConfig {
        town: args.town.clone(),
        ..EnvConfig::default()
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());

    // One env, one thread, ray sensors.
    let mut env = Env::new(base.clone()).context("building the env")?;
    run_env(&mut env, args.steps / 10)?; // warm-up
    let mut rays = 0.0f64;
    for _ in 0..3 {
        rays = rays.max(run_env(&mut env, args.steps / 3)?);
    }
    env.set_profiling(true);
    run_env(&mut env, args.steps / 4)?;
    let p = env.profile().expect("profiling on");
    let us = |d: std::time::Duration| d.as_secs_f64() * 1e6 / p.steps as f64;

    // With the raster.
    let mut raster_cfg = base.clone();
    raster_cfg.sensors.raster = Some(RasterConfig::default());
    let mut renv = Env::new(raster_cfg).context("building the raster env")?;
    run_env(&mut renv, args.steps / 50)?;
    let mut raster = 0.0f64;
    for _ in 0..3 {
        raster = raster.max(run_env(&mut renv, args.steps / 15)?);
    }
    renv.set_profiling(true);
    run_env(&mut renv, args.steps / 20)?;
    let rp = renv.profile().expect("profiling on");
    let raster_us = rp.raster.as_secs_f64() * 1e6 / rp.steps as f64;

    // Sub-step trade-off.
    let mut tradeoff = Vec::new();
    for substeps in [1u32, 2, 3, 4] {
        let mut cfg = base.clone();
        cfg.world.substeps = substeps;
        let mut e = Env::new(cfg)?;
        run_env(&mut e, args.steps / 50)?;
        tradeoff.push((substeps, run_env(&mut e, args.steps / 5)?));
    }

    // VecEnv on one thread and on `threads`, interleaved three times (best of each), so a
    // burst of load from elsewhere on the machine does not favour one side.
    let n = args.envs as usize;
    let vec_steps = (args.steps / args.envs).max(20);
    let mut v1 = VecEnv::new(base.clone(), n, 1)?;
    let mut vn = VecEnv::new(base.clone(), n, args.threads)?;
    run_vec(&mut v1, vec_steps / 5)?;
    run_vec(&mut vn, vec_steps / 5)?;
    let (mut vec1, mut vecn) = (0.0f64, 0.0f64);
    for _ in 0..3 {
        vec1 = vec1.max(run_vec(&mut v1, vec_steps)?);
        vecn = vecn.max(run_vec(&mut vn, vec_steps)?);
    }

    let sensors = &base.sensors;
    let report = json!({
        "town": args.town,
        "vehicle": base.vehicle,
        "control_hz": 1.0 / base.world.control_dt,
        "substeps": base.world.substeps,
        "lane_rays": sensors.lane.count,
        "obstacle_rays": sensors.obstacle.count,
        "cores": cores,
        "rays_steps_per_sec": rays.round(),
        "raster_steps_per_sec": raster.round(),
        "vec_envs": n,
        "vec_threads": vn.threads(),
        "vec_steps_per_sec": vecn.round(),
        "vec_single_thread_steps_per_sec": vec1.round(),
        "vec_speedup": (vecn / vec1 * 100.0).round() / 100.0,
        "cost_split_us_per_step": {
            "physics": us(p.physics),
            "sensors": us(p.rays),
            "measurements": us(p.measurements),
            "reward": us(p.reward),
            "raster": raster_us,
        },
        "substep_tradeoff": tradeoff.iter().map(|(s, r)| json!({"substeps": s, "rays_steps_per_sec": r.round()})).collect::<Vec<_>>(),
    });
    if args.json {
        println!("{report}");
    } else {
        println!(
            "ocirl bench sim: {} ({} cores), {} lane + {} obstacle rays, {} Hz control, {} physics sub-steps",
            args.town,
            cores,
            sensors.lane.count,
            sensors.obstacle.count,
            1.0 / base.world.control_dt,
            base.world.substeps
        );
        let row = |what: String, value: String| println!("  {what:<40} {value}");
        row(
            "one env, one thread, ray sensors".into(),
            format!("{rays:>9.0} steps/s"),
        );
        row(
            "one env, one thread, + raster".into(),
            format!("{raster:>9.0} steps/s"),
        );
        row(
            format!("VecEnv of {n}, 1 thread"),
            format!("{vec1:>9.0} steps/s"),
        );
        row(
            format!("VecEnv of {n}, {} threads", vn.threads()),
            format!("{vecn:>9.0} steps/s ({:.2}x)", vecn / vec1),
        );
        row(
            "cost per step, us".into(),
            format!(
                "physics {:.1}, sensors {:.1}, measurements {:.1}, reward {:.2}; raster {:.1}",
                us(p.physics),
                us(p.rays),
                us(p.measurements),
                us(p.reward),
                raster_us
            ),
        );
        for (s, r) in &tradeoff {
            row(
                format!("ray sensors, {s} physics sub-step(s)"),
                format!("{r:>9.0} steps/s"),
            );
        }
    }
    Ok(())
}
