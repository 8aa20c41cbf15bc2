//! `ocirl collect`: the autopilot drives N episodes and every step is recorded into a
//! [`Dataset`] (observation, the expert's action, reward and its named terms, next
//! observation, terminated, truncated, episode, and the raster when the env config enables
//! it, stored as bytes `round(255 · v)`), saved atomically to a directory.
//!
//! With `--noise` the car is driven by the *applied* (noisy) steering while the recorded
//! action is the expert's correction. Episode `i` is reset with seed `seed + i`; these seeds
//! are checked to lie in the training half of the seed space
//! ([`ocirl_agents::eval::check_training_seeds`]), disjoint from every evaluation seed.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use ocirl_agents::autopilot::{Autopilot, AutopilotConfig, SteerNoise};
use ocirl_agents::dataset::{
    Dataset, EnvSpec, ObsField, ObsLayout, RasterShape, RewardSpec, SaveOptions, Source,
    TransitionRef,
};
use ocirl_agents::eval::check_training_seeds;
use ocirl_sim::{Env, RewardKind, RewardTerms};

use crate::eval::{env_config, print_stdout, progress};

/// Flags of `ocirl collect`.
#[derive(Debug, Args)]
pub struct CollectArgs {
    /// A preset (town1, town2, figure8), `seed:N` for a generated town, or a layout file.
    #[arg(long)]
    pub town: String,
    /// Number of episodes.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub episodes: u32,
    /// First episode seed (episode i uses seed + i); must stay below 2^63.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Perturb the applied steering (CARLA-style); the recorded action stays the expert's.
    #[arg(long)]
    pub noise: bool,
    /// The dataset directory to write.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Replace an existing non-empty output directory.
    #[arg(long)]
    pub overwrite: bool,
    /// The vehicle ("sedan", "van", a `.urdf` path); default the config's.
    #[arg(long)]
    pub vehicle: Option<String>,
    /// An env config (TOML); `--town` and `--vehicle` override its values.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// The reward's kind name and the names of its terms, in the order [`term_values`] gives.
fn reward_spec(kind: RewardKind, params: serde_json::Value) -> RewardSpec {
    let (name, terms): (&str, &[&str]) = match kind {
        RewardKind::Carla => (
            "carla",
            &[
                "capped_speed",
                "other_lane",
                "off_road",
                "collision",
                "steer",
            ],
        ),
        RewardKind::CarRacing => (
            "car_racing",
            &["heading_cos", "heading_sin", "lateral", "off_track"],
        ),
    };
    RewardSpec {
        kind: format!("{name} {params}"),
        terms: terms.iter().map(|s| s.to_string()).collect(),
    }
}

fn term_values(kind: RewardKind, t: &RewardTerms) -> Vec<f32> {
    let v: Vec<f64> = match kind {
        RewardKind::Carla => vec![
            t.capped_speed,
            t.other_lane,
            t.off_road,
            t.collision,
            t.steer,
        ],
        RewardKind::CarRacing => vec![t.heading_cos, t.heading_sin, t.lateral, t.off_track],
    };
    v.into_iter().map(|x| x as f32).collect()
}

/// The raster as bytes: `round(255 · v)` of each value (the sim's raster is 0/1 masks).
fn raster_bytes(r: Option<&Vec<f32>>) -> Option<Vec<u8>> {
    r.map(|r| {
        r.iter()
            .map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect()
    })
}

/// The [`EnvSpec`] of `env` (vehicle, observation layout, reward).
pub fn env_spec(env: &Env) -> Result<EnvSpec> {
    let c = env.config();
    let params = match c.reward.kind {
        RewardKind::Carla => serde_json::to_value(c.reward.carla)?,
        RewardKind::CarRacing => serde_json::to_value(c.reward.car_racing)?,
    };
    Ok(EnvSpec {
        vehicle: c.vehicle.clone(),
        obs_layout: ObsLayout {
            version: ocirl_sim::OBS_LAYOUT_VERSION,
            fields: env
                .obs_layout()
                .into_iter()
                .map(|f| ObsField {
                    name: f.name.to_owned(),
                    offset: f.offset,
                    len: f.len,
                })
                .collect(),
        },
        reward: reward_spec(c.reward.kind, params),
        raster: env
            .raster_shape()
            .map(|[channels, height, width]| RasterShape {
                channels,
                height,
                width,
            }),
    })
}

/// Runs `ocirl collect`.
pub fn run(args: &CollectArgs) -> Result<()> {
    check_training_seeds(args.seed, u64::from(args.episodes))
        .context("collection seeds must lie below 2^63 (the evaluation seeds lie above)")?;
    if !args.overwrite
        && let Ok(mut entries) = std::fs::read_dir(&args.output)
        && entries.next().is_some()
    {
        bail!(
            "output directory {} exists and is not empty (pass --overwrite to replace it)",
            args.output.display()
        );
    }
    let env_cfg = env_config(args.config.as_deref(), &args.town, args.vehicle.as_deref())?;
    let mut env = Env::new(env_cfg.clone()).context("building the environment")?;
    let spec = env_spec(&env)?;
    let seeds: Vec<u64> = (0..u64::from(args.episodes))
        .map(|i| args.seed + i)
        .collect();
    let source = Source {
        town: args.town.clone(),
        env_config: serde_json::to_value(&env_cfg)?,
        seeds: seeds.clone(),
    };
    let mut data = Dataset::new(spec, source)?;
    let mut pilot_cfg = AutopilotConfig::default();
    if args.noise {
        pilot_cfg.noise = Some(SteerNoise::default());
    }
    let mut pilot = Autopilot::new(pilot_cfg)?;
    let kind = env_cfg.reward.kind;
    let bar = progress(u64::from(args.episodes), false, "collect");
    let mut successes = 0usize;
    for (episode, &seed) in seeds.iter().enumerate() {
        let mut obs = env.reset(seed);
        pilot.reset(&env);
        loop {
            let out = pilot.control(&env);
            let step = env.step(out.applied).context("stepping the environment")?;
            let terms = term_values(kind, &step.info.terms);
            let raster = raster_bytes(obs.raster.as_ref());
            let next_raster = raster_bytes(step.obs.raster.as_ref());
            data.push(TransitionRef {
                obs: &obs.vector,
                action: out.expert.to_array(),
                reward: step.reward as f32,
                reward_terms: &terms,
                next_obs: &step.obs.vector,
                terminated: step.terminated,
                truncated: step.truncated,
                episode: episode as u32,
                raster: raster.as_deref(),
                next_raster: next_raster.as_deref(),
            })
            .with_context(|| format!("recording episode {episode}"))?;
            if step.terminated || step.truncated {
                successes += usize::from(step.info.success);
                break;
            }
            obs = step.obs;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    data.save(
        &args.output,
        SaveOptions {
            overwrite: args.overwrite,
        },
    )
    .with_context(|| format!("saving the dataset to {}", args.output.display()))?;
    print_stdout(&format!(
        "collected {} episodes, {} transitions, {successes}/{} successful -> {}\n",
        data.episodes(),
        data.len(),
        args.episodes,
        args.output.display()
    ))
}
