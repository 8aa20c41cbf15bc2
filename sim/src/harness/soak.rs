//! Soak: a long, hostile drive of the simulator that counts what must never happen.
//!
//! [`soak`] steps [`VecEnv`]s across many generated towns and every vehicle asked for, with
//! four drivers side by side (env `i` gets `Driver::ALL[i % 4]`): uniform random actions, full
//! lock with full throttle, bang-bang (steering and throttle switching between their extremes),
//! and the autopilot. It counts panics, simulator errors, non-finite observations and rewards,
//! and *tunnelling*: a car whose whole footprint is off the drivable area although its chassis
//! touched nothing in the episode (every road edge is a curb taller than the chassis's ground
//! clearance, so leaving the road without a contact means passing through one). It samples
//! the process's resident memory after every million env steps, to show whether memory grows
//! over a long run.
//!
//! The towns and vehicles cycle in *blocks*: block `k` builds town `seed:(first_town + (k /
//! vehicles) % towns)` with vehicle `vehicles[k % vehicles]`, steps its `VecEnv` for
//! `block_steps` steps and drops it, so towns, worlds and buffers are built and freed over and
//! over (a leak there shows as growth). Everything but the wall time and the memory figures is
//! a function of the config.

use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::seed::keyed;
use crate::{Autopilot, AutopilotConfig, EnvAssets, EnvConfig, SimError, VecEnv};

/// What to soak and for how long.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SoakConfig {
    /// Env steps in all (summed over envs), rounded up to whole `VecEnv` steps.
    pub steps: u64,
    /// Envs per `VecEnv`.
    pub envs: usize,
    /// Threads stepping each `VecEnv`.
    pub threads: usize,
    /// Generated towns `seed:first_town ..` cycled through.
    pub towns: u64,
    /// The first generated town's seed.
    pub first_town: u64,
    /// Vehicles cycled through: "sedan", "van" or `.urdf` files.
    pub vehicles: Vec<String>,
    /// `VecEnv` steps per block (one town and vehicle).
    pub block_steps: u64,
    /// Seed of the episodes and of the random drivers.
    pub seed: u64,
}

impl Default for SoakConfig {
    fn default() -> Self {
        Self {
            steps: 1_000_000,
            envs: 16,
            threads: 2,
            towns: 20,
            first_town: 7000,
            vehicles: ocirl_vehicles::BUILTIN_VEHICLES
                .iter()
                .map(|v| v.to_string())
                .collect(),
            block_steps: 2000,
            seed: 0,
        }
    }
}

/// How one env of the soak is driven.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Driver {
    /// `[steer, throttle_brake]` uniform in [-1, 1]² every step.
    Random,
    /// Full lock (left or right, per episode) and full throttle.
    FullLockFullThrottle,
    /// Steering between -1 and 1 every 0.5 s and throttle between full and full brake every
    /// 1 s.
    BangBang,
    /// The rule-based expert.
    Autopilot,
}

impl Driver {
    /// The four drivers, in the order envs get them.
    pub const ALL: [Driver; 4] = [
        Driver::Random,
        Driver::FullLockFullThrottle,
        Driver::BangBang,
        Driver::Autopilot,
    ];

    fn name(self) -> &'static str {
        match self {
            Driver::Random => "random",
            Driver::FullLockFullThrottle => "full_lock_full_throttle",
            Driver::BangBang => "bang_bang",
            Driver::Autopilot => "autopilot",
        }
    }
}

/// A tunnelling event: where a car was found off the road without a contact.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Tunnel {
    /// The town spec.
    pub town: String,
    /// The vehicle.
    pub vehicle: String,
    /// The episode's reset seed.
    pub seed: u64,
    /// The step of the episode.
    pub step: u32,
    /// The car's speed, km/h.
    pub speed_kmh: f64,
}

/// Episodes of one driver.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct DriverTally {
    /// Episodes ended.
    pub episodes: u64,
    /// Of them, successes (the sim's own: route or duration done without a blocking collision).
    pub successes: u64,
    /// Episodes by end reason.
    pub ends: BTreeMap<String, u64>,
}

/// What a soak found. Zero panics, errors, non-finite values and tunnelling events is a pass
/// ([`SoakReport::passed`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SoakReport {
    /// The config it ran.
    pub config: SoakConfig,
    /// Env steps done.
    pub steps: u64,
    /// Episodes ended.
    pub episodes: u64,
    /// Blocks (town and vehicle pairs) driven.
    pub blocks: u64,
    /// Panics caught (each ends its block).
    pub panics: u64,
    /// Simulator errors (each ends its block), e.g. a diverged body.
    pub sim_errors: u64,
    /// The first few panic and error messages, naming the block.
    pub messages: Vec<String>,
    /// Steps with a non-finite observation value (any env).
    pub non_finite_obs: u64,
    /// Steps with a non-finite reward (any env).
    pub non_finite_rewards: u64,
    /// Tunnelling events.
    pub tunnelling: u64,
    /// The first few tunnelling events.
    pub tunnels: Vec<Tunnel>,
    /// Episodes in which the chassis touched the ground (rolled over or bottomed out).
    pub ground_contacts: u64,
    /// Episodes per driver.
    pub drivers: BTreeMap<String, DriverTally>,
    /// `(env steps, resident memory MiB)` after each million env steps (Linux; empty elsewhere).
    pub rss_mib: Vec<(u64, f64)>,
    /// Peak resident memory, MiB (Linux).
    pub peak_rss_mib: Option<f64>,
    /// Resident memory at the end, MiB (Linux).
    pub final_rss_mib: Option<f64>,
    /// Growth of resident memory from the first million-step sample to the last one, as a
    /// fraction (needs at least two samples).
    pub rss_growth: Option<f64>,
    /// Wall time, s.
    pub wall_s: f64,
    /// Env steps per second of wall time.
    pub steps_per_s: f64,
}

impl SoakReport {
    /// No panic, no simulator error, no non-finite value, no tunnelling.
    pub fn passed(&self) -> bool {
        self.panics == 0
            && self.sim_errors == 0
            && self.non_finite_obs == 0
            && self.non_finite_rewards == 0
            && self.tunnelling == 0
    }
}

/// Kept per report: this many messages and tunnelling events.
const KEEP: usize = 10;

/// One million env steps between memory samples.
const RSS_EVERY: u64 = 1_000_000;

/// Runs the soak; `progress(steps_done)` is called after every block. Errors only for a
/// config that cannot run (no vehicles, zero envs, a vehicle or town that does not load);
/// what goes wrong while driving is counted in the report.
pub fn soak(config: &SoakConfig, mut progress: impl FnMut(u64)) -> Result<SoakReport, SimError> {
    if config.vehicles.is_empty() || config.envs == 0 || config.towns == 0 {
        return Err(SimError::Config(
            "soak: needs at least one vehicle, one env and one town".into(),
        ));
    }
    if config.block_steps == 0 || config.threads == 0 {
        return Err(SimError::Config(
            "soak: block_steps and threads must be at least 1".into(),
        ));
    }
    let start = Instant::now();
    let mut report = SoakReport {
        config: config.clone(),
        ..SoakReport::default()
    };
    let per_step = config.envs as u64;
    let mut next_rss = RSS_EVERY;
    let mut block = 0u64;
    while report.steps < config.steps {
        let nv = config.vehicles.len() as u64;
        let vehicle = config.vehicles[(block % nv) as usize].clone();
        let town = format!("seed:{}", config.first_town + (block / nv) % config.towns);
        let env_config = EnvConfig {
            town: town.clone(),
            vehicle: vehicle.clone(),
            ..EnvConfig::default()
        };
        let assets = Arc::new(EnvAssets::new(&env_config)?);
        let remaining = (config.steps - report.steps).div_ceil(per_step);
        let steps = remaining.min(config.block_steps);
        let seed = keyed(config.seed, block);
        let label = format!("block {block} ({town}, {vehicle}, seed {seed})");
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            drive_block(&assets, config, seed, steps, &mut report)
        }));
        match outcome {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                report.sim_errors += 1;
                keep(&mut report.messages, format!("{label}: {e}"));
            }
            Err(payload) => {
                report.panics += 1;
                let what = payload
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "a panic".into());
                keep(&mut report.messages, format!("{label}: panic: {what}"));
            }
        }
        drop(assets);
        block += 1;
        report.blocks = block;
        while report.steps >= next_rss {
            if let Some(rss) = memory_mib("VmRSS:") {
                report.rss_mib.push((report.steps, rss));
            }
            next_rss += RSS_EVERY;
        }
        progress(report.steps);
    }
    if let [(_, first), .., (_, last)] = report.rss_mib[..] {
        report.rss_growth = Some(last / first - 1.0);
    }
    report.peak_rss_mib = memory_mib("VmHWM:");
    report.final_rss_mib = memory_mib("VmRSS:");
    report.wall_s = start.elapsed().as_secs_f64();
    report.steps_per_s = report.steps as f64 / report.wall_s.max(1e-9);
    Ok(report)
}

fn keep<T>(list: &mut Vec<T>, item: T) {
    if list.len() < KEEP {
        list.push(item);
    }
}

/// Per env state of a block.
struct Seat {
    driver: Driver,
    autopilot: Option<Autopilot>,
    rng: ChaCha8Rng,
    /// Full lock to the left (1) or right (-1) this episode.
    lock_side: f32,
    /// The chassis touched a curb or a prop this episode.
    touched: bool,
    /// The chassis touched the ground this episode.
    grounded: bool,
    /// A tunnelling event was counted this episode.
    tunnelled: bool,
}

fn drive_block(
    assets: &Arc<EnvAssets>,
    config: &SoakConfig,
    seed: u64,
    steps: u64,
    report: &mut SoakReport,
) -> Result<(), SimError> {
    let n = config.envs;
    let mut vec = VecEnv::with_assets(assets.clone(), n, config.threads)?;
    vec.try_reset(seed)?;
    let mut seats: Vec<Seat> = (0..n)
        .map(|i| {
            let driver = Driver::ALL[i % Driver::ALL.len()];
            Seat {
                driver,
                autopilot: (driver == Driver::Autopilot)
                    .then(|| Autopilot::new(AutopilotConfig::default()).expect("default config")),
                rng: ChaCha8Rng::seed_from_u64(keyed(seed, i as u64)),
                lock_side: 1.0,
                touched: false,
                grounded: false,
                tunnelled: false,
            }
        })
        .collect();
    let mut actions = vec![0.0f32; 2 * n];
    for _ in 0..steps {
        for (i, seat) in seats.iter_mut().enumerate() {
            let env = &vec.envs()[i];
            let t = env.info().steps;
            let [steer, throttle] = match seat.driver {
                Driver::Random => [
                    seat.rng.random_range(-1.0f32..=1.0),
                    seat.rng.random_range(-1.0f32..=1.0),
                ],
                Driver::FullLockFullThrottle => [seat.lock_side, 1.0],
                Driver::BangBang => [
                    if (t / 10) % 2 == 0 { 1.0 } else { -1.0 },
                    if (t / 20) % 2 == 0 { 1.0 } else { -1.0 },
                ],
                Driver::Autopilot => {
                    let pilot = seat.autopilot.as_mut().expect("the autopilot's seat");
                    let a = pilot.control(env).applied;
                    [a.steer, a.throttle_brake]
                }
            };
            actions[2 * i] = steer;
            actions[2 * i + 1] = throttle;
        }
        vec.step(&actions)?;
        report.steps += n as u64;
        if vec.obs().iter().any(|v| !v.is_finite()) {
            report.non_finite_obs += 1;
        }
        if vec.rewards().iter().any(|v| !v.is_finite()) {
            report.non_finite_rewards += 1;
        }
        for (i, seat) in seats.iter_mut().enumerate() {
            let info = &vec.infos()[i];
            seat.touched |= info.contact.any();
            seat.grounded |= info.contact.ground;
            if info.measurements.off_road_fraction >= 1.0 && !seat.touched && !seat.tunnelled {
                seat.tunnelled = true;
                report.tunnelling += 1;
                keep(
                    &mut report.tunnels,
                    Tunnel {
                        town: assets.config().town.clone(),
                        vehicle: assets.config().vehicle.clone(),
                        seed: info.seed,
                        step: info.steps,
                        speed_kmh: info.measurements.speed * 3.6,
                    },
                );
            }
            if vec.terminated()[i] || vec.truncated()[i] {
                if vec.final_obs()[i * vec.obs_dim()..(i + 1) * vec.obs_dim()]
                    .iter()
                    .any(|v| !v.is_finite())
                {
                    report.non_finite_obs += 1;
                }
                let tally = report
                    .drivers
                    .entry(seat.driver.name().to_owned())
                    .or_default();
                tally.episodes += 1;
                tally.successes += u64::from(info.success);
                let end = info.end.map_or("none", |e| e.name());
                *tally.ends.entry(end.to_owned()).or_default() += 1;
                report.episodes += 1;
                report.ground_contacts += u64::from(seat.grounded);
                seat.touched = false;
                seat.grounded = false;
                seat.tunnelled = false;
                seat.lock_side = -seat.lock_side;
            }
        }
    }
    Ok(())
}

/// A `/proc/self/status` memory line (`VmRSS:`, `VmHWM:`) in MiB; None off Linux.
fn memory_mib(key: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(key))?;
    let kib: f64 = line[key.len()..]
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kib / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_soak_finds_nothing_and_repeats() {
        // Two blocks (one per vehicle) of 1,600 steps (80 s): long enough for an autopilot route
        // to end.
        let config = SoakConfig {
            steps: 2 * 8 * 1600,
            envs: 8,
            threads: 1,
            towns: 2,
            block_steps: 1600,
            ..SoakConfig::default()
        };
        let a = soak(&config, |_| {}).unwrap();
        assert!(a.passed(), "{a:#?}");
        assert_eq!(a.steps, 2 * 8 * 1600);
        assert_eq!(a.blocks, 2);
        let pilot = &a.drivers["autopilot"];
        assert!(
            pilot.episodes >= 1 && pilot.successes == pilot.episodes,
            "{a:#?}"
        );
        assert!(a.drivers["full_lock_full_throttle"].episodes > 10, "{a:#?}");
        let b = soak(&config, |_| {}).unwrap();
        assert_eq!(
            (a.episodes, &a.drivers, a.ground_contacts),
            (b.episodes, &b.drivers, b.ground_contacts)
        );
    }

    #[test]
    fn a_config_that_cannot_run_is_refused() {
        let config = SoakConfig {
            vehicles: vec![],
            ..SoakConfig::default()
        };
        assert!(soak(&config, |_| {}).is_err());
    }
}
