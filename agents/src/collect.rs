//! Demonstration collection: the [`Autopilot`] drives N episodes and every step is recorded
//! into a [`Dataset`]. `ocirl collect` and `ocirl reproduce` both call [`collect_demos`].
//!
//! **What is recorded.** Per step: the observation, the *expert's* action (`action`), the
//! *applied* action the env was stepped with (`applied_action`), the reward and its named terms
//! ([`reward_spec`]), the next observation, terminated, truncated, the episode number and, when
//! the env config enables it, the raster as bytes `round(255 · v)` (the sim's raster is 0/1
//! masks). With [`CollectConfig::noise`] the car is driven by the applied (noisy) steering
//! while `action` is the expert's correction (CARLA style), so a cloned policy sees how to
//! recover from a perturbed state; the reward and next observation are the outcome of the
//! applied action, which is why it is recorded too (the replay of A2CfD/A2CfDoC learns from
//! it). Without noise the two are equal.
//!
//! **Tasks.** Episode `i` is of task `tasks[i % tasks.len()]` (default straight, one turn,
//! navigation, as in evaluation): the env's `episode.route_kind` is replaced by it and
//! everything else of [`CollectConfig::env`] is used as given. The dataset's [`Source`]
//! stores that env config as given (its `route_kind` is therefore not the per-episode one).
//!
//! **Seeds.** Episode `i` is reset with `seed + i` ([`collect_episode_seed`]). Every one of
//! them is checked, before anything is driven, to lie in the training half of the seed space
//! ([`crate::eval::check_training_seeds`]): evaluation seeds have bit 63 set, so no demonstration episode
//! is ever an evaluation episode.
//!
//! **Observing.** An [`EpisodeObserver`] sees every episode (labels
//! [`collect_episode_label`]) with the *applied* action, the one the env was stepped with.
//!
//! Deterministic: the same config gives the same transitions, so the same dataset bytes.

use ocirl_sim::{Env, EnvConfig, RewardKind, RewardTerms};
use ocirl_towns::RouteKind;
use serde::{Deserialize, Serialize};

use crate::autopilot::{Autopilot, AutopilotConfig, SteerNoise};
use crate::dataset::{
    Dataset, DatasetError, EnvSpec, ObsField, ObsLayout, RasterShape, RewardSpec, Source,
    TransitionRef,
};
use crate::eval::{EpisodeObserver, EpisodeTracker, EvalError, PolicyError, TaskEnvs};

/// Errors of a collection run.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// A bad collection setting.
    #[error("collect config: {0}")]
    Config(String),
    /// Seeds that reach the evaluation half of the seed space.
    #[error("collection seeds: {0}")]
    Seed(String),
    /// Driving failed as an evaluation's drive can: the env (config, town, vehicle, a step),
    /// the town's loading, or the autopilot (an invalid config, a non-finite action).
    #[error(transparent)]
    Drive(#[from] EvalError),
    /// The env's spec makes no valid dataset (boxed: a `DatasetError` is large).
    #[error("dataset spec: {0}")]
    Spec(Box<DatasetError>),
    /// A transition was refused.
    #[error("recording episode {episode}: {source}")]
    Record {
        /// The episode being recorded.
        episode: usize,
        /// What the dataset said (boxed: the error stays small on the happy path).
        source: Box<DatasetError>,
    },
}

/// What to collect.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CollectConfig {
    /// The env: town, vehicle, sensors, reward and episode rules. `episode.route_kind` is
    /// replaced per episode by `tasks`.
    pub env: EnvConfig,
    /// Number of episodes (default 10).
    pub episodes: usize,
    /// First episode seed: episode `i` is reset with `seed + i`, all below 2^63 (default 0).
    pub seed: u64,
    /// The tasks, taken in turn (default straight, one turn, navigation).
    pub tasks: Vec<RouteKind>,
    /// Steering noise (default none). Replaces `autopilot.noise`.
    pub noise: Option<SteerNoise>,
    /// The expert (default: the tuned autopilot).
    pub autopilot: AutopilotConfig,
}

impl Default for CollectConfig {
    fn default() -> Self {
        Self {
            env: EnvConfig::default(),
            episodes: 10,
            seed: 0,
            tasks: default_tasks(),
            noise: None,
            autopilot: AutopilotConfig::default(),
        }
    }
}

/// Straight, one turn, navigation: the CoRL2017 tasks, in evaluation's order.
pub fn default_tasks() -> Vec<RouteKind> {
    vec![
        RouteKind::Straight,
        RouteKind::OneTurn,
        RouteKind::Navigation,
    ]
}

impl CollectConfig {
    /// The default collection of `episodes` episodes on `town` from seed `seed`.
    pub fn new(town: &str, episodes: usize, seed: u64) -> Self {
        let mut c = Self::default();
        (c.env.town, c.episodes, c.seed) = (town.to_owned(), episodes, seed);
        c
    }

    /// Checks the settings and the seeds (nothing is built).
    pub fn validate(&self) -> Result<(), CollectError> {
        if self.episodes == 0 {
            return Err(CollectError::Config("`episodes` must be at least 1".into()));
        }
        if self.tasks.is_empty() {
            return Err(CollectError::Config("`tasks` is empty".into()));
        }
        if u32::try_from(self.episodes).is_err() {
            return Err(CollectError::Config(format!(
                "`episodes` = {} does not fit the dataset's u32 episode numbers",
                self.episodes
            )));
        }
        crate::eval::check_training_seeds(self.seed, self.episodes as u64).map_err(
            |e| match e {
                EvalError::Seed(m) => CollectError::Seed(m),
                other => CollectError::Seed(other.to_string()),
            },
        )?;
        self.env.validate().map_err(EvalError::from)?;
        Ok(())
    }

    /// The autopilot config actually used: `autopilot` with `noise` in place of its own.
    pub fn expert(&self) -> AutopilotConfig {
        AutopilotConfig {
            noise: self.noise.clone(),
            ..self.autopilot.clone()
        }
    }
}

/// The reset seed of collection episode `episode` of first seed `seed`: `seed + episode`.
/// [`CollectConfig::validate`] checks that it stays below 2^63.
pub fn collect_episode_seed(seed: u64, episode: usize) -> u64 {
    seed.wrapping_add(episode as u64)
}

/// The label of collection episode `episode` of task `kind`: `collect_0003_navigation`.
pub fn collect_episode_label(episode: usize, kind: RouteKind) -> String {
    format!("collect_{episode:04}_{}", kind.name())
}

/// Parses a task name as [`RouteKind::name`] prints it: `straight`, `one_turn`,
/// `navigation` (also `one-turn`).
pub fn parse_task(name: &str) -> Result<RouteKind, CollectError> {
    match name.trim() {
        "straight" => Ok(RouteKind::Straight),
        "one_turn" | "one-turn" => Ok(RouteKind::OneTurn),
        "navigation" => Ok(RouteKind::Navigation),
        other => Err(CollectError::Config(format!(
            "unknown task `{other}`: use straight, one_turn or navigation"
        ))),
    }
}

/// Parses a comma-separated task list (`straight,one_turn,navigation`), in order.
pub fn parse_tasks(list: &str) -> Result<Vec<RouteKind>, CollectError> {
    let tasks = list
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(parse_task)
        .collect::<Result<Vec<_>, _>>()?;
    if tasks.is_empty() {
        return Err(CollectError::Config(format!(
            "task list `{list}` names no task"
        )));
    }
    Ok(tasks)
}

/// The reward's kind (with its parameters) and the names of its terms
/// ([`RewardTerms::term_names`]), in the order [`reward_term_values`] gives them.
pub fn reward_spec(kind: RewardKind, params: serde_json::Value) -> RewardSpec {
    RewardSpec {
        kind: format!("{} {params}", kind.name()),
        terms: RewardTerms::term_names(kind)
            .iter()
            .map(|s| s.to_string())
            .collect(),
    }
}

/// The values of the reward terms of `kind`, in [`reward_spec`]'s order
/// ([`RewardTerms::term_values`]).
pub fn reward_term_values(kind: RewardKind, t: &RewardTerms) -> Vec<f32> {
    t.term_values(kind).into_iter().map(|x| x as f32).collect()
}

/// The raster as bytes: `round(255 · v)` of each value.
fn raster_bytes(r: Option<&Vec<f32>>) -> Option<Vec<u8>> {
    r.map(|r| {
        r.iter()
            .map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect()
    })
}

/// The [`EnvSpec`] of `env` (vehicle, control period, observation layout, reward, raster
/// shape): what a dataset recorded on it carries and what [`Dataset::load_for`] checks
/// against.
pub fn env_spec(env: &Env) -> EnvSpec {
    let c = env.config();
    let params = match c.reward.kind {
        RewardKind::Carla => serde_json::to_value(c.reward.carla),
        RewardKind::CarRacing => serde_json::to_value(c.reward.car_racing),
        RewardKind::Ranked => serde_json::to_value(c.reward.ranked),
    }
    .expect("reward parameters serialise");
    EnvSpec {
        vehicle: c.vehicle.clone(),
        control_dt: c.world.control_dt,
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
    }
}

/// The autopilot's failure as a drive's ([`CollectError::Drive`]).
fn drive_error(e: ocirl_sim::AutopilotError) -> EvalError {
    EvalError::Policy(PolicyError::from(e))
}

/// Drives `config.episodes` autopilot episodes and records them (module docs). Calls
/// `on_episode` with the number of episodes done after each one, and shows every episode to
/// `observer`. Seeds and settings are checked before anything is driven.
pub fn collect_demos(
    config: &CollectConfig,
    mut on_episode: impl FnMut(usize),
    mut observer: Option<&mut dyn EpisodeObserver>,
) -> Result<Dataset, CollectError> {
    config.validate()?;
    let mut pilot = Autopilot::new(config.expert()).map_err(drive_error)?;
    let towns = crate::eval::load_towns(&config.env.town).map_err(EvalError::from)?;
    let mut envs = TaskEnvs::new(&config.env, &config.tasks, &towns).map_err(EvalError::from)?;
    let spec = env_spec(envs.get(config.tasks[0]));
    let seeds: Vec<u64> = (0..config.episodes)
        .map(|i| collect_episode_seed(config.seed, i))
        .collect();
    let source = Source {
        town: config.env.town.clone(),
        env_config: serde_json::to_value(&config.env).expect("an EnvConfig serialises"),
        seeds: seeds.clone(),
    };
    let mut data = Dataset::new(spec, source).map_err(|e| CollectError::Spec(Box::new(e)))?;
    let reward_kind = config.env.reward.kind;
    for (episode, &seed) in seeds.iter().enumerate() {
        let kind = config.tasks[episode % config.tasks.len()];
        let env = envs.get(kind);
        let mut obs = env.try_reset(seed).map_err(EvalError::from)?;
        pilot.reset(env);
        if let Some(o) = observer.as_deref_mut() {
            o.begin_episode(&collect_episode_label(episode, kind), env);
        }
        let mut tracker = EpisodeTracker::new(env, episode, seed, kind);
        loop {
            let out = pilot.checked_control(env).map_err(drive_error)?;
            let step = env.step(out.applied).map_err(EvalError::from)?;
            if let Some(o) = observer.as_deref_mut() {
                o.step(env, &out.applied, &step);
            }
            let terms = reward_term_values(reward_kind, &step.info.terms);
            let raster = raster_bytes(obs.raster.as_ref());
            let next_raster = raster_bytes(step.obs.raster.as_ref());
            data.push(TransitionRef {
                obs: &obs.vector,
                action: out.expert.to_array(),
                applied_action: out.applied.to_array(),
                reward: step.reward as f32,
                reward_terms: &terms,
                next_obs: &step.obs.vector,
                terminated: step.terminated,
                truncated: step.truncated,
                episode: episode as u32,
                raster: raster.as_deref(),
                next_raster: next_raster.as_deref(),
            })
            .map_err(|source| CollectError::Record {
                episode,
                source: Box::new(source),
            })?;
            if let Some(row) = tracker.record(env, &step) {
                if let Some(o) = observer.as_deref_mut() {
                    o.end_episode(&row);
                }
                break;
            }
            obs = step.obs;
        }
        on_episode(episode + 1);
    }
    Ok(data)
}
