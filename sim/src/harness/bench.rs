//! The simulator benchmark behind `ocirl bench sim`: env steps per second for one env on one
//! thread (ray sensors; with the raster), for a [`VecEnv`] on one and on several threads, the
//! cost split of a step, and the physics sub-step trade-off.
//!
//! The car is driven by [`bench_driver`], a small pure-pursuit controller on the route (not
//! the autopilot), so the episodes look like real driving; ended episodes are reset and the
//! resets count in the time. Each figure is the best of three runs (the machine may be
//! shared), and the VecEnv runs on one and on several threads are interleaved.

use std::time::{Duration, Instant};

use ocirl_towns::Command;
use serde::Serialize;

use crate::{Action, Env, EnvConfig, SimError, VecEnv};

/// What to measure.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchConfig {
    /// The env config (town, vehicle, sensors; the raster setting is overridden).
    pub env: EnvConfig,
    /// Env steps of the one-env ray-sensor measurement; the raster and sub-step runs use a
    /// fifth of it, the VecEnv runs the same number of env steps.
    pub steps: u64,
    /// Envs in the VecEnv.
    pub envs: usize,
    /// Threads of the parallel VecEnv run (0 = all cores).
    pub threads: usize,
    /// Sub-step counts for the trade-off (empty: skip it).
    pub substeps: Vec<u32>,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            env: EnvConfig::default(),
            steps: 40_000,
            envs: 64,
            threads: 2,
            substeps: vec![1, 2, 3, 4],
        }
    }
}

/// Time per step in each part, µs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct CostSplit {
    /// Vehicle controller and Rapier sub-steps.
    pub physics: f64,
    /// Lane and obstacle rays.
    pub sensors: f64,
    /// Route projection, footprint fractions, commands, episode ends.
    pub measurements: f64,
    /// Reward and the observation vector.
    pub reward: f64,
    /// The raster (in the raster run).
    pub raster: f64,
}

/// One point of the sub-step trade-off.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SubstepPoint {
    /// Physics sub-steps per control step.
    pub substeps: u32,
    /// One env, one thread, ray sensors, steps/s.
    pub rays_steps_per_sec: f64,
}

/// The benchmark's figures (`ocirl bench sim --json` prints this object).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BenchReport {
    /// Town spec.
    pub town: String,
    /// Vehicle spec.
    pub vehicle: String,
    /// Control rate, Hz.
    pub control_hz: f64,
    /// Physics sub-steps per control step.
    pub substeps: u32,
    /// Lane-sensor rays.
    pub lane_rays: usize,
    /// Obstacle-sensor rays.
    pub obstacle_rays: usize,
    /// Cores the OS reports.
    pub cores: usize,
    /// One env, one thread, ray sensors, steps/s.
    pub rays_steps_per_sec: f64,
    /// One env, one thread, ray sensors and the raster, steps/s.
    pub raster_steps_per_sec: f64,
    /// Envs in the VecEnv.
    pub vec_envs: usize,
    /// Threads of the parallel VecEnv run.
    pub vec_threads: usize,
    /// VecEnv on `vec_threads` threads, env steps/s.
    pub vec_steps_per_sec: f64,
    /// VecEnv on one thread, env steps/s.
    pub vec_single_thread_steps_per_sec: f64,
    /// `vec_steps_per_sec / vec_single_thread_steps_per_sec`.
    pub vec_speedup: f64,
    /// Time per step in each part, µs (one env, ray sensors; raster from the raster run).
    pub cost_split_us_per_step: CostSplit,
    /// Steps/s at other sub-step counts.
    pub substep_tradeoff: Vec<SubstepPoint>,
}

/// Pure pursuit on the route (look-ahead 3 m + 0.6 s) with a P speed control: 8 m/s, 4 m/s
/// within 20 m of a turn.
pub fn bench_driver(env: &Env) -> Action {
    let m = env.measurements();
    let pose = env.pose();
    let spec = env.vehicle_spec();
    let look = 3.0 + 0.6 * m.speed.max(0.0);
    let q = env.route().path().point_at(m.route_s + look);
    let alpha = (q[1] - pose.y).atan2(q[0] - pose.x) - pose.yaw;
    let delta = (2.0 * spec.wheelbase() * alpha.sin() / look).atan();
    let turning = m.command_distance < 20.0 && matches!(m.command, Command::Left | Command::Right);
    let target = if turning { 4.0 } else { 8.0 };
    Action::new(
        (delta / spec.max_steer) as f32,
        (0.5 * (target - m.speed)).clamp(-1.0, 1.0) as f32,
    )
}

/// A 64-bit fingerprint (FNV-1a, hex) of `steps` steps of [`bench_driver`] on `town1` from
/// episode seed 0 on (ended episodes reset with the next seed): every observation's and
/// reward's bits. Two machines with the same fingerprint step the simulator bit-identically;
/// a different one (another CPU's libm or SIMD paths, another build) means results made there
/// are not bit-identical to this machine's (`ocirl doctor` prints it; the Ray driver compares
/// its nodes).
pub fn trajectory_fingerprint(steps: u64) -> Result<String, SimError> {
    let mut env = Env::new(EnvConfig::default())?;
    let mut seed = 0;
    env.try_reset_in_place(seed)?;
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            h = (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for _ in 0..steps {
        let out = env.step_in_place(bench_driver(&env))?;
        for v in env.obs_vector() {
            eat(&v.to_bits().to_le_bytes());
        }
        eat(&out.reward.to_bits().to_le_bytes());
        if out.terminated || out.truncated {
            seed += 1;
            env.try_reset_in_place(seed)?;
        }
    }
    Ok(format!("{h:016x}"))
}

fn run_env(env: &mut Env, steps: u64, seed: &mut u64) -> Result<f64, SimError> {
    env.try_reset_in_place(*seed)?;
    let t0 = Instant::now();
    for _ in 0..steps {
        let out = env.step_in_place(bench_driver(env))?;
        if out.terminated || out.truncated {
            *seed += 1;
            env.try_reset_in_place(*seed)?;
        }
    }
    Ok(steps as f64 / t0.elapsed().as_secs_f64())
}

fn run_vec(v: &mut VecEnv, vec_steps: u64, actions: &mut [f32]) -> Result<f64, SimError> {
    v.try_reset(0)?;
    let t0 = Instant::now();
    for _ in 0..vec_steps {
        for (a, env) in actions.chunks_exact_mut(2).zip(v.envs()) {
            let act = bench_driver(env);
            a[0] = act.steer;
            a[1] = act.throttle_brake;
        }
        v.step(actions)?;
    }
    Ok((vec_steps * v.num_envs() as u64) as f64 / t0.elapsed().as_secs_f64())
}

fn best_of_3(mut f: impl FnMut() -> Result<f64, SimError>) -> Result<f64, SimError> {
    let mut best = 0.0f64;
    for _ in 0..3 {
        best = best.max(f()?);
    }
    Ok(best)
}

/// Runs the benchmark.
pub fn run_bench(c: &BenchConfig) -> Result<BenchReport, SimError> {
    let mut base = c.env.clone();
    base.sensors.raster = None;
    let steps = c.steps.max(30);
    let mut seed = 0;

    let mut env = Env::new(base.clone())?;
    run_env(&mut env, steps / 10, &mut seed)?;
    let rays = best_of_3(|| run_env(&mut env, steps / 3, &mut seed))?;
    env.set_step_timing(true);
    run_env(&mut env, steps / 4, &mut seed)?;
    let p = env.step_times().expect("step timing is on");
    let per = |d: Duration, n: u64| d.as_secs_f64() * 1e6 / n.max(1) as f64;

    let mut raster_cfg = base.clone();
    raster_cfg.sensors.raster = Some(c.env.sensors.raster.clone().unwrap_or_default());
    let mut renv = Env::new(raster_cfg)?;
    run_env(&mut renv, steps / 50, &mut seed)?;
    let raster = best_of_3(|| run_env(&mut renv, steps / 15, &mut seed))?;
    renv.set_step_timing(true);
    run_env(&mut renv, steps / 20, &mut seed)?;
    let rp = renv.step_times().expect("step timing is on");

    let mut substep_tradeoff = Vec::new();
    for &substeps in &c.substeps {
        let mut cfg = base.clone();
        cfg.world.substeps = substeps;
        let mut e = Env::new(cfg)?;
        run_env(&mut e, steps / 50, &mut seed)?;
        substep_tradeoff.push(SubstepPoint {
            substeps,
            rays_steps_per_sec: run_env(&mut e, steps / 5, &mut seed)?.round(),
        });
    }

    let n = c.envs.max(1);
    let vec_steps = (steps / n as u64).max(20);
    let mut v1 = VecEnv::new(base.clone(), n, 1)?;
    let mut vn = VecEnv::new(base.clone(), n, c.threads)?;
    let mut actions = vec![0.0f32; 2 * n];
    run_vec(&mut v1, vec_steps / 5, &mut actions)?;
    run_vec(&mut vn, vec_steps / 5, &mut actions)?;
    let (mut vec1, mut vecn) = (0.0f64, 0.0f64);
    for _ in 0..3 {
        vec1 = vec1.max(run_vec(&mut v1, vec_steps, &mut actions)?);
        vecn = vecn.max(run_vec(&mut vn, vec_steps, &mut actions)?);
    }

    Ok(BenchReport {
        town: base.town.clone(),
        vehicle: base.vehicle.clone(),
        control_hz: 1.0 / base.world.control_dt,
        substeps: base.world.substeps,
        lane_rays: base.sensors.lane.count,
        obstacle_rays: base.sensors.obstacle.count,
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        rays_steps_per_sec: rays.round(),
        raster_steps_per_sec: raster.round(),
        vec_envs: n,
        vec_threads: vn.threads(),
        vec_steps_per_sec: vecn.round(),
        vec_single_thread_steps_per_sec: vec1.round(),
        vec_speedup: (vecn / vec1 * 100.0).round() / 100.0,
        cost_split_us_per_step: CostSplit {
            physics: per(p.physics, p.steps),
            sensors: per(p.rays, p.steps),
            measurements: per(p.measurements, p.steps),
            reward: per(p.reward, p.steps),
            raster: per(rp.raster, rp.steps),
        },
        substep_tradeoff,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tiny_bench_runs_and_reports_every_figure() {
        let r = run_bench(&BenchConfig {
            env: EnvConfig {
                town: "town2".into(),
                ..EnvConfig::default()
            },
            steps: 200,
            envs: 3,
            threads: 2,
            substeps: vec![1],
        })
        .unwrap();
        let json = serde_json::to_value(&r).unwrap();
        for key in [
            "rays_steps_per_sec",
            "raster_steps_per_sec",
            "vec_envs",
            "vec_threads",
            "vec_steps_per_sec",
            "vec_single_thread_steps_per_sec",
            "cost_split_us_per_step",
        ] {
            assert!(json.get(key).is_some(), "{key}");
        }
        assert!(r.rays_steps_per_sec > 0.0 && r.vec_envs == 3 && r.substep_tradeoff.len() == 1);
    }
}
