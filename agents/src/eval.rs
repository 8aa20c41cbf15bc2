//! Evaluation: a [`Policy`] drives N episodes of a town on fixed seeds, and an
//! [`EvalReport`] holds one row per episode and the aggregates.
//!
//! **Episodes (CoRL2017 style).** Episode `i` is of task `tasks[i % tasks.len()]` (default
//! straight, one turn, navigation in turn, so 100 episodes are 34 + 33 + 33): the env's
//! [`ocirl_sim::EpisodeConfig::route_kind`] is set to it and everything else of the
//! [`EnvConfig`] is used as given. Its seed is [`eval_episode_seed`]`(seed, i)`; the sim
//! samples the route and start from it, so the same config and seed give the same episodes
//! on every machine and the same policy gives the same report.
//!
//! **Time budget.** The sim's own rule, used as is: with `episode.time_limit_s` absent
//! (default), the route length at `episode.time_limit_speed_kmh` (default 10 km/h) plus 10 s
//! ([`ocirl_sim::Env::time_limit`]); running out of time ends the episode as `time_limit`, a
//! failure in route mode.
//!
//! **Seed-space split.** Evaluation seeds have bit 63 set ([`EVAL_SEED_BIT`]): episode `i` of
//! evaluation seed `S` (`S < 2^31`, `i < 2^32`) is reset with `2^63 | S << 32 | i`. Training
//! and collection seeds must stay below `2^63` ([`check_training_seeds`]), so no evaluation
//! episode is ever a training episode, whatever seeds a study picks.
//!
//! **Metrics.** Per episode, from the env's `info` after every step:
//!
//! - `distance_m`: the car's path length (planar displacement summed over steps).
//! - `opposite_lane_m`, `offroad_m`: each step's displacement times the footprint fraction
//!   in an opposite-direction lane / off the drivable area after the step (CARLA's
//!   `intersection_otherlane` / `intersection_offroad`, integrated over distance). Junction
//!   area counts as neither.
//! - `collisions`: collision *events*, steps with chassis contact after a step without
//!   (scraping a curb for a second is one event); `blocking_collision`: the episode ended on
//!   one.
//! - `route_completion`: route progress at the end, 0..1; 1 when the goal was reached (the
//!   sim ends the episode within `episode.goal_tolerance` of it). `reward`: the episode's
//!   return.
//!   `mean_speed_kmh`: distance / time.
//!
//! Aggregates: `success_rate` with its 95% Wilson interval `success_ci95`
//! ([`wilson_interval`]); `route_completion` and `mean_reward` are means over episodes;
//! `collisions_per_km`, `opposite_lane_fraction`, `offroad_fraction` and `mean_speed_kmh` are
//! totals over all episodes divided by the total distance (or time).
//!
//! **Observing.** [`evaluate_observed`] shows every episode to an [`EpisodeObserver`]
//! (begin, each step, end): how `ocirl eval --rerun` records episodes without this crate
//! depending on a recorder. Episode `i` is labelled [`eval_episode_label`]`(i, kind)`.

use std::fmt;
use std::sync::Arc;

use ocirl_sim::{Action, EndReason, Env, EnvAssets, EnvConfig, EpisodeKind, Obs, SimError, Step};
use ocirl_towns::{RouteKind, Town, TownError};
use serde::{Deserialize, Serialize};

use crate::nets::NetError;

/// Bit 63: set in every evaluation seed, never in a training or collection seed (defined
/// with the other seed constants in [`ocirl_sim::seed`]).
pub const EVAL_SEED_BIT: u64 = ocirl_sim::seed::EVAL_SEED_BIT;

/// The largest evaluation seed `S` ([`eval_episode_seed`]): `2^31 - 1`.
pub const MAX_EVAL_SEED: u64 = (1 << 31) - 1;

/// z for a two-sided 95% interval.
const Z95: f64 = 1.959_963_984_540_054;

/// Errors of a policy.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// A bad parameter.
    #[error("policy config: {0}")]
    Config(String),
    /// A network failed.
    #[error(transparent)]
    Net(#[from] NetError),
    /// Anything else, described.
    #[error("policy: {0}")]
    Other(String),
}

/// Errors of an evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The env failed (config, town, vehicle, an action).
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The town failed to load.
    #[error(transparent)]
    Town(#[from] TownError),
    /// The policy failed.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// A seed outside its half of the seed space.
    #[error("seed: {0}")]
    Seed(String),
    /// A bad evaluation setting.
    #[error("eval config: {0}")]
    Config(String),
}

/// Something that drives: the autopilot, or a learned network.
///
/// `env` is a shared borrow of the env being driven: a policy can read everything (the
/// route, the car's pose, the town: what the [`crate::autopilot::Autopilot`] needs), but
/// cannot step, reset or change it. A learned policy reads only `obs`, as a learner must.
pub trait Policy {
    /// A short name for reports ("autopilot", a checkpoint's name).
    fn name(&self) -> String;

    /// Called after each reset, before the episode's first action (default: nothing).
    fn reset(&mut self, env: &Env) -> Result<(), PolicyError> {
        let _ = env;
        Ok(())
    }

    /// The action for observation `obs` of `env`.
    fn act(&mut self, obs: &Obs, env: &Env) -> Result<Action, PolicyError>;

    /// Facts about this policy in `env` that do not stop it from driving there but belong in
    /// a report (a trained policy: the reward it was trained under, when not `env`'s). Default:
    /// none.
    fn notes(&self, env: &Env) -> Vec<String> {
        let _ = env;
        Vec::new()
    }
}

/// The reset seed of evaluation episode `episode` of evaluation seed `seed`:
/// `2^63 | seed << 32 | episode` (module docs). `seed` must be at most [`MAX_EVAL_SEED`] and
/// `episode` below 2^32.
pub fn eval_episode_seed(seed: u64, episode: usize) -> Result<u64, EvalError> {
    if seed > MAX_EVAL_SEED {
        return Err(EvalError::Seed(format!(
            "evaluation seed {seed} is above {MAX_EVAL_SEED}"
        )));
    }
    let i = u64::try_from(episode)
        .ok()
        .filter(|&i| i < 1 << 32)
        .ok_or_else(|| EvalError::Seed(format!("episode index {episode} is not below 2^32")))?;
    Ok(EVAL_SEED_BIT | seed << 32 | i)
}

/// Whether `seed` lies in the evaluation half of the seed space (bit 63 set).
pub fn is_eval_seed(seed: u64) -> bool {
    seed & EVAL_SEED_BIT != 0
}

/// Checks that the `count` training or collection seeds `first, first + 1, ...` all lie in
/// the training half of the seed space (below 2^63). Call it for the seeds a training or
/// collection run will reset with (a `VecEnv` of N envs and K auto-resets each uses
/// `first .. first + N·(K + 1)`).
pub fn check_training_seeds(first: u64, count: u64) -> Result<(), EvalError> {
    let last = first.checked_add(count.saturating_sub(1));
    match last {
        Some(last) if !is_eval_seed(first) && !is_eval_seed(last) => Ok(()),
        _ => Err(EvalError::Seed(format!(
            "training seeds {first} + {count} reach the evaluation half of the seed space \
             (bit 63 set); training and collection seeds must stay below 2^63"
        ))),
    }
}

/// The 95% Wilson score interval of `successes` out of `n`, `[low, high]`; `[0, 1]` for
/// `n = 0`.
pub fn wilson_interval(successes: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let n_f = n as f64;
    let p = successes.min(n) as f64 / n_f;
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n_f;
    let center = (p + z2 / (2.0 * n_f)) / denom;
    let half = Z95 * (p * (1.0 - p) / n_f + z2 / (4.0 * n_f * n_f)).sqrt() / denom;
    [(center - half).max(0.0), (center + half).min(1.0)]
}

/// What to evaluate on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// The env: town, vehicle, sensors, reward and episode rules. `episode.route_kind` is
    /// replaced per episode by `tasks`.
    pub env: EnvConfig,
    /// Number of episodes (default 100).
    pub episodes: usize,
    /// Evaluation seed, 0 to [`MAX_EVAL_SEED`] (default 0).
    pub seed: u64,
    /// The tasks, taken in turn (default straight, one turn, navigation).
    pub tasks: Vec<RouteKind>,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            env: EnvConfig::default(),
            episodes: 100,
            seed: 0,
            tasks: vec![
                RouteKind::Straight,
                RouteKind::OneTurn,
                RouteKind::Navigation,
            ],
        }
    }
}

impl EvalConfig {
    /// The default evaluation of `town` ("town1", "seed:N", a layout path): `episodes`
    /// episodes from evaluation seed `seed`.
    pub fn new(town: &str, episodes: usize, seed: u64) -> Self {
        let mut c = Self {
            episodes,
            seed,
            ..Self::default()
        };
        c.env.town = town.to_owned();
        c
    }
}

/// One evaluation episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// Index in the evaluation, from 0.
    pub episode: usize,
    /// The reset seed ([`eval_episode_seed`]).
    pub seed: u64,
    /// The task: "straight", "one_turn", "navigation", or "lap" (a lap of a race track).
    pub kind: String,
    /// Paper §6.3: the route (or duration) done without a blocking collision.
    pub success: bool,
    /// Why it ended ([`ocirl_sim::EndReason::name`]).
    pub end_reason: String,
    /// Route length, m.
    pub route_length_m: f64,
    /// Route progress at the end, 0..1 (1 when the goal was reached).
    pub route_completion: f64,
    /// Distance driven, m.
    pub distance_m: f64,
    /// Episode time, s.
    pub time_s: f64,
    /// Control steps.
    pub steps: u32,
    /// Collision events (contact after a step without).
    pub collisions: u32,
    /// Ended on a blocking collision.
    pub blocking_collision: bool,
    /// Distance driven in opposite-direction lanes, footprint-weighted, m.
    pub opposite_lane_m: f64,
    /// Distance driven off the drivable area, footprint-weighted, m.
    pub offroad_m: f64,
    /// The episode's return (sum of the env's rewards).
    pub reward: f64,
    /// Distance / time, km/h.
    pub mean_speed_kmh: f64,
}

impl EpisodeRow {
    /// Whether the episode succeeded at a mean speed of at least `min_kmh`: Table 1's success
    /// of a fixed-duration drive (`ocirl reproduce`'s `eval.min_speed_kmh`, `ocirl eval
    /// --min-speed-kmh`), where a car that stands still would never collide.
    pub fn succeeded_at_speed(&self, min_kmh: f64) -> bool {
        self.success && self.mean_speed_kmh >= min_kmh
    }
}

/// Aggregates of one task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskSummary {
    /// The task.
    pub kind: String,
    /// Its episodes.
    pub episodes: usize,
    /// Successful ones.
    pub successes: usize,
    /// successes / episodes.
    pub success_rate: f64,
    /// 95% Wilson interval of the success rate.
    pub success_ci95: [f64; 2],
    /// Mean route completion.
    pub route_completion: f64,
}

/// The result of [`evaluate`] (module docs for every metric).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// The policy's name.
    pub policy: String,
    /// The town's spec (`EnvConfig::town`).
    pub town: String,
    /// The town's geometry fingerprint (of a set of towns: the digest of their fingerprints).
    pub town_fingerprint: String,
    /// The evaluation seed.
    pub seed: u64,
    /// Number of episodes.
    pub episodes: usize,
    /// Successful episodes.
    pub successes: usize,
    /// successes / episodes, 0..1.
    pub success_rate: f64,
    /// 95% Wilson interval of the success rate, `[low, high]`.
    pub success_ci95: [f64; 2],
    /// Mean route completion, 0..1.
    pub route_completion: f64,
    /// Total distance, km.
    pub distance_km: f64,
    /// Collision events per km driven.
    pub collisions_per_km: f64,
    /// Episodes that ended on a blocking collision.
    pub blocking_collisions: usize,
    /// Opposite-lane distance / distance, 0..1.
    pub opposite_lane_fraction: f64,
    /// Off-road distance / distance, 0..1.
    pub offroad_fraction: f64,
    /// Mean episode return.
    pub mean_reward: f64,
    /// Total distance / total time, km/h.
    pub mean_speed_kmh: f64,
    /// Per task.
    pub by_task: Vec<TaskSummary>,
    /// Per episode.
    pub rows: Vec<EpisodeRow>,
    /// What a reader should know about the policy in this env ([`Policy::notes`]), e.g. that
    /// it was trained under another reward (its returns are in this env's reward).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
}

/// Watches episodes as they are driven: a recorder (Rerun, in `ocirl-tools`), a live view,
/// a debugger. Every method has an empty default, so an observer implements only what it
/// needs. It borrows the env read-only: it can look at everything (pose, route, rays, town)
/// and change nothing, so an observed run gives the same results as an unobserved one.
///
/// Call order per episode: [`begin_episode`](Self::begin_episode) once after the reset,
/// [`step`](Self::step) after every env step (the last one included), then
/// [`end_episode`](Self::end_episode) with the episode's row. An episode that fails midway
/// (an env or policy error) gets no `end_episode`.
pub trait EpisodeObserver {
    /// A new episode was reset. `label` names it uniquely within one run (e.g.
    /// `eval_0003_navigation`): a recorder uses it as the episode's path.
    fn begin_episode(&mut self, label: &str, env: &Env) {
        let _ = (label, env);
    }

    /// `env` was just stepped with `action` (the action applied to the env) and returned
    /// `step`.
    fn step(&mut self, env: &Env, action: &Action, step: &Step) {
        let _ = (env, action, step);
    }

    /// The episode ended; `row` holds its metrics.
    fn end_episode(&mut self, row: &EpisodeRow) {
        let _ = row;
    }

    /// A2CfDoC checked its trust region: `check` is the decision, made after its two agents
    /// drove the same episode for this observer (the Explorer's drive, then the Expert's,
    /// labelled `trust_NNNN_explorer_...` and `trust_NNNN_expert_...`), with the weights the
    /// check compared. By default nothing.
    fn trust_check(&mut self, check: &crate::trust::TrustCheck) {
        let _ = check;
    }
}

/// The observer that watches nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoObserver;

impl EpisodeObserver for NoObserver {}

/// The label of evaluation episode `episode` of task `kind`: `eval_0003_navigation`.
pub fn eval_episode_label(episode: usize, kind: RouteKind) -> String {
    format!("eval_{episode:04}_{}", kind.name())
}

/// Runs `config.episodes` episodes of `policy` (module docs).
pub fn evaluate(config: &EvalConfig, policy: &mut dyn Policy) -> Result<EvalReport, EvalError> {
    evaluate_with(config, policy, |_| {})
}

/// [`evaluate`] that calls `on_episode` with each finished row (for progress output).
pub fn evaluate_with(
    config: &EvalConfig,
    policy: &mut dyn Policy,
    on_episode: impl FnMut(&EpisodeRow),
) -> Result<EvalReport, EvalError> {
    evaluate_observed(config, policy, on_episode, &mut NoObserver)
}

/// [`evaluate_with`] that also shows every episode to `observer` (labels from
/// [`eval_episode_label`]). The report is the same as without an observer.
pub fn evaluate_observed(
    config: &EvalConfig,
    policy: &mut dyn Policy,
    mut on_episode: impl FnMut(&EpisodeRow),
    observer: &mut dyn EpisodeObserver,
) -> Result<EvalReport, EvalError> {
    if config.tasks.is_empty() {
        return Err(EvalError::Config("`tasks` is empty".into()));
    }
    // Check every seed before driving.
    eval_episode_seed(config.seed, config.episodes.saturating_sub(1))?;
    config.env.validate()?;
    let towns = load_towns(&config.env.town)?;
    // A lap is one task whatever the route kinds: the circuit has no junctions to turn at.
    let tasks = if config.env.episode.kind == EpisodeKind::Lap {
        &config.tasks[..1]
    } else {
        &config.tasks[..]
    };
    let mut envs = TaskEnvs::new(&config.env, tasks, &towns)?;
    let notes = policy.notes(envs.get(tasks[0]));
    let mut rows = Vec::with_capacity(config.episodes);
    for i in 0..config.episodes {
        let kind = tasks[i % tasks.len()];
        let seed = eval_episode_seed(config.seed, i)?;
        let env = envs.get(kind);
        let row = run_episode(env, policy, i, seed, kind, observer)?;
        on_episode(&row);
        rows.push(row);
    }
    let mut report = EvalReport::from_rows(
        policy.name(),
        config.env.town.clone(),
        set_fingerprint(&towns),
        config.seed,
        rows,
    );
    report.notes = notes;
    Ok(report)
}

/// The towns of a spec (one, or a set such as `track:1000..1100`), shared.
pub(crate) fn load_towns(spec: &str) -> Result<Vec<Arc<Town>>, ocirl_towns::TownError> {
    Ok(Town::set_from_spec(spec)?
        .into_iter()
        .map(Arc::new)
        .collect())
}

/// The fingerprint of a town, or of a set of towns: the fingerprints' SHA-256 digest, short
/// (equal for the same towns in the same order).
pub(crate) fn set_fingerprint(towns: &[Arc<Town>]) -> String {
    use sha2::{Digest, Sha256};
    if let [one] = towns {
        return one.fingerprint();
    }
    let mut h = Sha256::new();
    for t in towns {
        h.update(t.fingerprint().as_bytes());
        h.update(b";");
    }
    h.finalize()
        .iter()
        .take(8)
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// One env per distinct task, all on the same towns (the towns and their geometry are built
/// once).
pub(crate) struct TaskEnvs {
    kinds: Vec<RouteKind>,
    envs: Vec<Env>,
}

impl TaskEnvs {
    /// Envs of `env` with `episode.route_kind` set to each distinct kind of `tasks`.
    pub(crate) fn new(
        env: &EnvConfig,
        tasks: &[RouteKind],
        towns: &[Arc<Town>],
    ) -> Result<Self, SimError> {
        let mut kinds: Vec<RouteKind> = Vec::new();
        for &k in tasks {
            if !kinds.contains(&k) {
                kinds.push(k);
            }
        }
        let mut envs = Vec::with_capacity(kinds.len());
        for &k in &kinds {
            let mut c = env.clone();
            c.episode.route_kind = k;
            let assets = EnvAssets::with_towns(&c, towns.to_vec())?;
            envs.push(Env::with_assets(Arc::new(assets))?);
        }
        Ok(Self { kinds, envs })
    }

    /// The env of task `kind` (one of the tasks it was built with).
    pub(crate) fn get(&mut self, kind: RouteKind) -> &mut Env {
        let k = self
            .kinds
            .iter()
            .position(|&x| x == kind)
            .expect("a task the envs were built for");
        &mut self.envs[k]
    }
}

/// Accumulates one episode's metrics step by step (module docs), shared by evaluation and
/// collection so both report episodes the same way.
#[derive(Clone, Debug)]
pub(crate) struct EpisodeTracker {
    episode: usize,
    seed: u64,
    kind: RouteKind,
    route_length_m: f64,
    distance: f64,
    opposite: f64,
    offroad: f64,
    ret: f64,
    collisions: u32,
    in_contact: bool,
    pose: ocirl_sim::Pose2,
}

impl EpisodeTracker {
    /// Starts tracking episode `episode` right after `env` was reset with `seed`.
    pub(crate) fn new(env: &Env, episode: usize, seed: u64, kind: RouteKind) -> Self {
        Self {
            episode,
            seed,
            kind,
            route_length_m: env.route().length(),
            distance: 0.0,
            opposite: 0.0,
            offroad: 0.0,
            ret: 0.0,
            collisions: 0,
            in_contact: false,
            pose: env.pose(),
        }
    }

    /// Records the step `env` just took; the row when it ended the episode.
    pub(crate) fn record(&mut self, env: &Env, step: &Step) -> Option<EpisodeRow> {
        let now = env.pose();
        let d = (now.x - self.pose.x).hypot(now.y - self.pose.y);
        self.pose = now;
        let m = &step.info.measurements;
        self.distance += d;
        self.opposite += d * m.other_lane_fraction;
        self.offroad += d * m.off_road_fraction;
        self.ret += step.reward;
        if m.collision && !self.in_contact {
            self.collisions += 1;
        }
        self.in_contact = m.collision;
        if !(step.terminated || step.truncated) {
            return None;
        }
        let info = &step.info;
        let end = info.end.expect("a finished episode has an end reason");
        Some(EpisodeRow {
            episode: self.episode,
            seed: self.seed,
            kind: if env.config().episode.kind == EpisodeKind::Lap {
                "lap".to_owned()
            } else {
                self.kind.name().to_owned()
            },
            success: info.success,
            end_reason: end.name().to_owned(),
            route_length_m: self.route_length_m,
            // Reaching the goal (within the sim's tolerance) completes the route.
            route_completion: if end == EndReason::GoalReached {
                1.0
            } else {
                m.route_progress
            },
            distance_m: self.distance,
            time_s: info.time,
            steps: info.steps,
            collisions: self.collisions,
            blocking_collision: info.blocking_collision,
            opposite_lane_m: self.opposite,
            offroad_m: self.offroad,
            reward: self.ret,
            mean_speed_kmh: if info.time > 0.0 {
                self.distance / info.time * 3.6
            } else {
                0.0
            },
        })
    }
}

/// Drives one episode.
fn run_episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    episode: usize,
    seed: u64,
    kind: RouteKind,
    observer: &mut dyn EpisodeObserver,
) -> Result<EpisodeRow, EvalError> {
    let mut obs = env.try_reset(seed)?;
    policy.reset(env)?;
    observer.begin_episode(&eval_episode_label(episode, kind), env);
    let mut tracker = EpisodeTracker::new(env, episode, seed, kind);
    loop {
        let action = policy.act(&obs, env)?;
        let step = env.step(action)?;
        observer.step(env, &action, &step);
        if let Some(row) = tracker.record(env, &step) {
            observer.end_episode(&row);
            return Ok(row);
        }
        obs = step.obs;
    }
}

fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 { a / b } else { 0.0 }
}

impl EvalReport {
    /// The aggregates of these rows.
    pub fn from_rows(
        policy: String,
        town: String,
        town_fingerprint: String,
        seed: u64,
        rows: Vec<EpisodeRow>,
    ) -> Self {
        let n = rows.len();
        let successes = rows.iter().filter(|r| r.success).count();
        let distance: f64 = rows.iter().map(|r| r.distance_m).sum();
        let time: f64 = rows.iter().map(|r| r.time_s).sum();
        let collisions: f64 = rows.iter().map(|r| f64::from(r.collisions)).sum();
        let opposite: f64 = rows.iter().map(|r| r.opposite_lane_m).sum();
        let offroad: f64 = rows.iter().map(|r| r.offroad_m).sum();
        let mean = |f: fn(&EpisodeRow) -> f64| ratio(rows.iter().map(f).sum(), n as f64);
        let mut by_task: Vec<TaskSummary> = Vec::new();
        for r in &rows {
            if !by_task.iter().any(|t| t.kind == r.kind) {
                let of: Vec<&EpisodeRow> = rows.iter().filter(|x| x.kind == r.kind).collect();
                let k = of.iter().filter(|x| x.success).count();
                by_task.push(TaskSummary {
                    kind: r.kind.clone(),
                    episodes: of.len(),
                    successes: k,
                    success_rate: ratio(k as f64, of.len() as f64),
                    success_ci95: wilson_interval(k, of.len()),
                    route_completion: ratio(
                        of.iter().map(|x| x.route_completion).sum(),
                        of.len() as f64,
                    ),
                });
            }
        }
        Self {
            policy,
            town,
            town_fingerprint,
            seed,
            episodes: n,
            successes,
            success_rate: ratio(successes as f64, n as f64),
            success_ci95: wilson_interval(successes, n),
            route_completion: mean(|r| r.route_completion),
            distance_km: distance / 1000.0,
            collisions_per_km: ratio(collisions, distance / 1000.0),
            blocking_collisions: rows.iter().filter(|r| r.blocking_collision).count(),
            opposite_lane_fraction: ratio(opposite, distance),
            offroad_fraction: ratio(offroad, distance),
            mean_reward: mean(|r| r.reward),
            mean_speed_kmh: ratio(distance, time) * 3.6,
            by_task,
            rows,
            notes: Vec::new(),
        }
    }

    /// The rows as CSV (a header line, then one line per episode; the columns are the
    /// fields of [`EpisodeRow`] in order).
    pub fn to_csv(&self) -> String {
        // The header comes from the struct: a blank row gives it when there are no rows.
        let blank = EpisodeRow {
            episode: 0,
            seed: 0,
            kind: String::new(),
            success: false,
            end_reason: String::new(),
            route_length_m: 0.0,
            route_completion: 0.0,
            distance_m: 0.0,
            time_s: 0.0,
            steps: 0,
            collisions: 0,
            blocking_collision: false,
            opposite_lane_m: 0.0,
            offroad_m: 0.0,
            reward: 0.0,
            mean_speed_kmh: 0.0,
        };
        crate::csvio::table(&blank, &self.rows)
    }

    /// The report as one JSON object.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("an EvalReport serialises")
    }
}

impl fmt::Display for EvalReport {
    /// A short terminal table: the aggregates and one line per task.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let pct = |x: f64| 100.0 * x;
        writeln!(
            f,
            "{} on {} (seed {}): {} episodes, success {:.1}% [{:.1}, {:.1}] (95% Wilson)",
            self.policy,
            self.town,
            self.seed,
            self.episodes,
            pct(self.success_rate),
            pct(self.success_ci95[0]),
            pct(self.success_ci95[1])
        )?;
        writeln!(
            f,
            "  route completion {:.1}%, {:.2} km, {:.2} collisions/km ({} blocking), opposite \
             lane {:.3}%, off road {:.3}%, mean reward {:.1}, mean speed {:.1} km/h",
            pct(self.route_completion),
            self.distance_km,
            self.collisions_per_km,
            self.blocking_collisions,
            pct(self.opposite_lane_fraction),
            pct(self.offroad_fraction),
            self.mean_reward,
            self.mean_speed_kmh
        )?;
        for t in &self.by_task {
            writeln!(
                f,
                "  {:<11} {:>3} episodes, success {:.1}% [{:.1}, {:.1}], completion {:.1}%",
                t.kind,
                t.episodes,
                pct(t.success_rate),
                pct(t.success_ci95[0]),
                pct(t.success_ci95[1]),
                pct(t.route_completion)
            )?;
        }
        for note in &self.notes {
            writeln!(f, "  note: {note}")?;
        }
        Ok(())
    }
}
