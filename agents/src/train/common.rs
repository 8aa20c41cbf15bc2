//! Pieces every training loop shares: the network and its store, periodic evaluation,
//! metric rows and progress, checkpoint tensor files, and the final policy.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

use crate::dataset::EnvSpec;
use crate::eval::{EpisodeObserver, EvalConfig, evaluate, evaluate_observed};
use crate::nets::{ActorCritic, ObsShape, load_weights, save_weights};
use crate::train::checkpoint::{RngState, STATE_FORMAT, State};
use crate::train::metrics::{EpisodeWindow, MetricsRow};
use crate::train::policy::{BorrowedPolicy, POLICY_FORMAT, PolicyFile, save_policy};
use crate::train::{
    Context, Phase, TrainConfig, TrainError, TrainProgress, derive_seed, torch_generator,
};

/// A network with its variable store.
pub(crate) struct Net {
    pub vs: VarStore,
    pub net: ActorCritic,
}

impl Net {
    /// Builds the network of `config` for `shape` (weights from libtorch's generator in
    /// whatever state it is: see [`Net::seeded`]).
    fn new(shape: ObsShape, config: &TrainConfig) -> Result<Self, TrainError> {
        let vs = VarStore::new(Device::Cpu);
        let net = ActorCritic::new(&vs.root(), shape, &config.net)?;
        Ok(Net { vs, net })
    }

    /// Builds `N` networks, the first from libtorch's generator seeded with the run seed and
    /// each next one from where the previous left it, while holding the generator
    /// ([`torch_generator`]), so that concurrent trainings initialise deterministically.
    pub fn seeded<const N: usize>(
        shape: ObsShape,
        config: &TrainConfig,
    ) -> Result<[Self; N], TrainError> {
        let _generator = torch_generator();
        tch::manual_seed(config.seed as i64);
        let nets = (0..N)
            .map(|_| Net::new(shape, config))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(nets
            .try_into()
            .unwrap_or_else(|_| unreachable!("N networks were built")))
    }

    /// The mean of the state-independent log-std (logged).
    pub fn log_std(&self) -> f64 {
        self.vs.variables()["actor.log_std"]
            .mean(Kind::Double)
            .double_value(&[])
    }
}

/// Counters of a run.
#[derive(Debug, Clone, Default)]
pub(crate) struct Counters {
    pub phase: Phase,
    pub updates: u64,
    pub env_steps: u64,
    pub segment: u64,
}

/// The run's generator, fresh from its seed.
pub(crate) fn fresh_rng(config: &TrainConfig) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive_seed(config.seed, 1, 0))
}

/// Runs the periodic evaluation: `(success rate, mean return)`, or `None` when disabled,
/// showing every episode to `observer` (labelled with the update count) when there is one.
pub(crate) fn evaluate_net_observed(
    config: &TrainConfig,
    net: &ActorCritic,
    spec: &EnvSpec,
    observer: Option<&mut dyn EpisodeObserver>,
    updates: u64,
) -> Result<Option<(f64, f64)>, TrainError> {
    if config.log.eval_episodes == 0 {
        return Ok(None);
    }
    let mut eval = EvalConfig::new(&config.town, config.log.eval_episodes, config.log.eval_seed);
    eval.env = config.env_config();
    let mut policy = BorrowedPolicy { net, spec };
    let report = match observer {
        None => evaluate(&eval, &mut policy)?,
        Some(inner) => {
            let mut labelled = Labelled { inner, updates };
            evaluate_observed(&eval, &mut policy, |_| {}, &mut labelled)?
        }
    };
    Ok(Some((report.success_rate, report.mean_reward)))
}

/// Prefixes episode labels with the update count: every periodic evaluation drives the same
/// held-out episodes, whose own labels would repeat within a run.
struct Labelled<'a> {
    inner: &'a mut dyn EpisodeObserver,
    updates: u64,
}

impl EpisodeObserver for Labelled<'_> {
    fn begin_episode(&mut self, label: &str, env: &ocirl_sim::Env) {
        self.inner
            .begin_episode(&format!("u{:08}_{label}", self.updates), env);
    }

    fn step(&mut self, env: &ocirl_sim::Env, action: &ocirl_sim::Action, step: &ocirl_sim::Step) {
        self.inner.step(env, action, step);
    }

    fn end_episode(&mut self, row: &crate::eval::EpisodeRow) {
        self.inner.end_episode(row);
    }
}

/// Fills a metrics row's episode columns from `window`.
pub(crate) fn row(c: &Counters, series: &str, window: &EpisodeWindow) -> MetricsRow {
    MetricsRow {
        env_steps: c.env_steps,
        updates: c.updates,
        phase: c.phase,
        series: series.to_owned(),
        episodes: window.total,
        episode_return: window.mean_return(),
        success_rate: window.success_rate(),
        ..MetricsRow::default()
    }
}

/// Throughput since the last row.
pub(crate) struct Rates {
    at: std::time::Instant,
    steps: u64,
    updates: u64,
}

impl Rates {
    pub fn new(c: &Counters) -> Self {
        Rates {
            at: std::time::Instant::now(),
            steps: c.env_steps,
            updates: c.updates,
        }
    }

    /// Fills the rate columns and restarts.
    pub fn fill(&mut self, c: &Counters, row: &mut MetricsRow) {
        let dt = self.at.elapsed().as_secs_f64().max(1e-9);
        if c.env_steps > self.steps {
            row.env_steps_per_s = Some((c.env_steps - self.steps) as f64 / dt);
        }
        if c.updates > self.updates {
            row.updates_per_s = Some((c.updates - self.updates) as f64 / dt);
        }
        *self = Rates::new(c);
    }
}

/// Pushes a row and reports progress.
pub(crate) fn log_row(
    ctx: &mut Context<'_, '_>,
    row: MetricsRow,
    totals: (u64, u64),
) -> Result<(), TrainError> {
    let p = TrainProgress {
        phase: row.phase,
        env_steps: row.env_steps,
        total_env_steps: totals.0,
        updates: row.updates,
        total_updates: totals.1,
        mean_return: row.episode_return.or(row.eval_return),
        success_rate: row.success_rate.or(row.eval_success_rate),
    };
    ctx.run.metrics.push(row)?;
    ctx.report(p);
    Ok(())
}

/// A checkpoint state with the counters and generator filled in.
pub(crate) fn state(config: &TrainConfig, c: &Counters, rng: &ChaCha8Rng, files: &[&str]) -> State {
    State {
        format: STATE_FORMAT.into(),
        algo: config.algo,
        phase: c.phase,
        updates: c.updates,
        env_steps: c.env_steps,
        segment: c.segment,
        rng: RngState::of(rng),
        windows: Default::default(),
        rows: Vec::new(),
        trust: None,
        checks: Vec::new(),
        files: files.iter().map(|s| s.to_string()).collect(),
    }
}

/// Restores counters and the generator from a checkpoint state.
pub(crate) fn restore(state: &State, dir: &Path) -> Result<(Counters, ChaCha8Rng), TrainError> {
    let rng = state
        .rng
        .restore()
        .map_err(|message| TrainError::Checkpoint {
            path: dir.join("state.json"),
            message,
        })?;
    Ok((
        Counters {
            phase: state.phase,
            updates: state.updates,
            env_steps: state.env_steps,
            segment: state.segment,
        },
        rng,
    ))
}

/// Loads a checkpoint's weights into `net`, naming the file on error.
pub(crate) fn load_net(net: &mut Net, path: &Path) -> Result<(), TrainError> {
    load_weights(&mut net.vs, path).map_err(|e| TrainError::Checkpoint {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Saves a network into a checkpoint directory.
pub(crate) fn save_net(net: &Net, path: &Path) -> Result<(), TrainError> {
    Ok(save_weights(&net.vs, path)?)
}

/// Writes the final policy into the run directory.
pub(crate) fn write_policy(
    ctx: &Context<'_, '_>,
    net: &Net,
    shape: ObsShape,
    spec: &EnvSpec,
    c: &Counters,
) -> Result<(), TrainError> {
    let file = PolicyFile {
        format: POLICY_FORMAT.into(),
        format_version: 1,
        ocirl_version: env!("CARGO_PKG_VERSION").into(),
        algo: ctx.config.algo,
        town: ctx.config.town.clone(),
        net: ctx.config.net.clone(),
        obs_shape: shape,
        env_spec: spec.clone(),
        updates: c.updates,
        env_steps: c.env_steps,
    };
    save_policy(&ctx.run.path, &net.vs, &file)?;
    Ok(())
}

/// Checks that a loss value is finite.
pub(crate) fn finite(update: u64, what: &str, t: &Tensor) -> Result<f64, TrainError> {
    let v = t.double_value(&[]);
    if v.is_finite() {
        Ok(v)
    } else {
        Err(TrainError::Diverged {
            update,
            what: what.into(),
        })
    }
}
