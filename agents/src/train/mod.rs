//! Training: BC, A2C, A2CfD and A2CfDoC (§4-§6, Algorithm 1) on the building blocks of this
//! crate (`nets`, `losses`, `per`, `returns`, `dataset`, `eval`), into a run directory.
//!
//! # Code
//!
//! [`driver`] is the one training loop; each algorithm is a learner it runs: [`bc`], [`a2c`],
//! [`a2cfd`] and [`a2cfdoc`] (the paper's Algorithm 1). No learner holds another: each holds
//! its own parts and calls the pure pieces they share. Their blocks: [`agent`] (what A2C,
//! A2CfD and A2CfDoC's Explorer share: envs, network, optimiser, episode window, the on-policy
//! loss, the learning rates), [`rollout`] (batched acting), [`replay`] (`D^PER` and its loss),
//! [`optim`] (with its CPU steps, [`optim_steps`]), [`metrics`], [`checkpoint`] (the run
//! directory and every file name in it), [`policy`] (the final policy), [`config`], and
//! [`timing`] (where a run's time goes, for `ocirl bench train`).
//!
//! # Run directory
//!
//! - `config.toml`: the [`TrainConfig`] of the run (a resumed run must have the same).
//! - `metrics.jsonl`, `metrics.csv`: one row every `log.every_updates` updates (env steps,
//!   updates, phase, mean training episode return and success rate over the last
//!   `log.window_episodes` episodes, every loss term, evaluation results, throughput). For
//!   A2CfDoC each row carries a `series` (`expert` or `explorer`).
//! - `checks.csv` (A2CfDoC): every trust-region check.
//! - `checkpoint/`: the latest checkpoint ([`checkpoint`]).
//! - `policy.safetensors` + `policy.json`: the final policy ([`policy`]).
//!
//! # Determinism and resume
//!
//! With `torch_threads = 1` (default) a run is a function of its config on CPU, also when other
//! runs train on other threads of the process: network initialisation follows
//! `tch::manual_seed(seed)`, BC's dropout masks `tch::manual_seed` of a value derived from the
//! seed and the update number (so no libtorch generator state needs saving; both hold the
//! process-wide generator while they draw, `torch_generator`), action noise and replay
//! sampling one `ChaCha8Rng`, and env seeds the seed and the segment number. Checkpoints are
//! taken at segment ends, where every episode ends ([`LogConfig::checkpoint_every_updates`]),
//! so `--resume` continues bit-identically.

pub mod a2c;
pub mod a2cfd;
pub mod a2cfdoc;
pub mod agent;
pub mod bc;
pub mod checkpoint;
pub mod config;
pub mod driver;
pub mod finetune;
pub mod metrics;
pub mod optim;
pub mod optim_steps;
pub mod policy;
pub mod replay;
pub mod rollout;
pub mod timing;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use checkpoint::CHECKS_FILE;
pub use config::{
    A2cConfig, Algo, BcConfig, BcLoss, DocConfig, FdConfig, LogConfig, LrSchedule, TrainConfig,
};
pub use policy::{NetPolicy, PolicyFile, env_spec, load_policy};

use crate::dataset::{Dataset, DatasetError};
use crate::train::a2c::A2c;
use crate::train::a2cfd::A2cfd;
use crate::train::a2cfdoc::A2cfdoc;
use crate::train::bc::Bc;
use crate::train::driver::Context;
use crate::trust::TrustCheck;

/// Errors of training and of trained policies.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// An invalid configuration value.
    #[error("invalid training config: {0}")]
    Config(String),
    /// A config file that does not parse.
    #[error("config file {file}: {message}")]
    ConfigFile {
        /// The file.
        file: String,
        /// What is wrong (with line and column).
        message: String,
    },
    /// A bad `--set` override.
    #[error("--set `{input}`: {message}")]
    Set {
        /// The override as given.
        input: String,
        /// What is wrong.
        message: String,
    },
    /// The run directory cannot be used (exists without resume, or resume without a
    /// checkpoint, or a different config).
    #[error("run directory {path}: {message}")]
    RunDir {
        /// The directory.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A checkpoint or policy file that cannot be read or does not fit.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// `fd.pretrained` names no finished pre-training this run can start from.
    #[error("fd.pretrained {path}: {message}")]
    Pretrained {
        /// The pre-training run directory.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Another process is writing the run directory.
    #[error(transparent)]
    Locked(#[from] crate::dirlock::LockError),
    /// Demonstrations missing, unusable or incompatible.
    #[error("demonstrations: {0}")]
    Demos(String),
    /// A dataset error.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] ocirl_sim::SimError),
    /// The network failed.
    #[error(transparent)]
    Net(#[from] crate::nets::NetError),
    /// A loss got inconsistent inputs.
    #[error(transparent)]
    Loss(#[from] crate::losses::LossError),
    /// The replay failed.
    #[error(transparent)]
    Per(#[from] crate::per::PerError),
    /// Return computations failed.
    #[error(transparent)]
    Returns(#[from] crate::returns::ReturnsError),
    /// Periodic evaluation failed.
    #[error("evaluation: {0}")]
    Eval(#[from] crate::eval::EvalError),
    /// libtorch failed.
    #[error(transparent)]
    Torch(#[from] tch::TchError),
    /// Training diverged (a NaN loss).
    #[error("training diverged at update {update}: {what} is not finite")]
    Diverged {
        /// The update.
        update: u64,
        /// Which value.
        what: String,
    },
}

impl TrainError {
    /// [`TrainError::Io`] on `path`.
    pub(crate) fn io(path: &Path, e: impl std::fmt::Display) -> Self {
        TrainError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }

    /// [`TrainError::Checkpoint`] on `path`.
    pub(crate) fn checkpoint(path: &Path, message: impl std::fmt::Display) -> Self {
        TrainError::Checkpoint {
            path: path.to_path_buf(),
            message: message.to_string(),
        }
    }
}

/// Phase of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Pre-training on demonstrations only (A2CfD, A2CfDoC).
    Pretrain,
    /// Training (interaction, or BC's supervised updates).
    #[default]
    Train,
}

impl Phase {
    /// "pretrain" or "train".
    pub fn name(self) -> &'static str {
        match self {
            Phase::Pretrain => "pretrain",
            Phase::Train => "train",
        }
    }
}

/// What the progress callback receives (after each logged row and each checkpoint).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainProgress {
    /// Current phase.
    pub phase: Phase,
    /// Env steps so far (summed over envs).
    pub env_steps: u64,
    /// The run's env-step budget.
    pub total_env_steps: u64,
    /// Gradient updates so far (all phases).
    pub updates: u64,
    /// The run's update budget (all phases).
    pub total_updates: u64,
    /// Mean training-episode return over the logging window (env units), if any ended.
    pub mean_return: Option<f64>,
    /// Success rate over the logging window (or the last evaluation for BC).
    pub success_rate: Option<f64>,
    /// The rows just logged to `metrics.csv` (one per series: A2CfDoC's Explorer, then its
    /// Expert), for a live view of every column (`ocirl train --rerun`).
    pub rows: Vec<metrics::MetricsRow>,
}

/// Options of [`train`] that are not part of the experiment.
#[derive(Default)]
pub struct TrainOptions<'a> {
    /// Continue from `out/checkpoint` (the config must be the run's).
    pub resume: bool,
    /// Called with progress after each logged row.
    pub progress: Option<&'a mut dyn FnMut(&TrainProgress)>,
    /// Stop cleanly after the first checkpoint at or past this many updates, without writing
    /// the final policy (for time-sliced runs and the resume tests). `None`: run to the end.
    pub stop_after_updates: Option<u64>,
    /// Shown every episode of the periodic evaluations (e.g. a Rerun recorder), labelled
    /// `u00001234_eval_0000_straight` (the update count, then the evaluation episode's label)
    /// so that labels stay unique within a run. Observing changes no result.
    pub observer: Option<&'a mut dyn crate::eval::EpisodeObserver>,
}

/// One point of the learning curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Env steps at this point.
    pub env_steps: u64,
    /// Updates at this point.
    pub updates: u64,
    /// Phase.
    pub phase: Phase,
    /// Mean episode return over the last logging window (env units). For A2CfDoC: the
    /// Expert's. For BC: the mean return of the evaluation episodes.
    pub episode_return: f64,
    /// Episodes finished so far (for BC: evaluation episodes of this point).
    pub episodes: u64,
    /// Success rate over the window, if known.
    pub success_rate: Option<f64>,
}

/// The result of [`train`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    /// `out/policy.safetensors` (absent when stopped early by `stop_after_updates`).
    pub policy_path: PathBuf,
    /// Whether the run finished (false when stopped by `stop_after_updates`).
    pub finished: bool,
    /// The learning curve.
    pub curve: Vec<CurvePoint>,
    /// A2CfDoC's trust-region checks (empty otherwise).
    pub trust_checks: Vec<TrustCheck>,
    /// Env steps.
    pub env_steps: u64,
    /// Gradient updates.
    pub updates: u64,
    /// Wall time of this call, s.
    pub wall_s: f64,
}

/// Trains `config` into the run directory `out` (see the [module documentation](self)).
/// `demos` is required by BC, A2CfD and A2CfDoC and is checked against the env. Refuses an
/// existing non-empty `out` unless `options.resume`. Several calls may run at once on
/// different threads (each stays deterministic: `torch_generator`); libtorch's thread count
/// is process-wide, so give concurrent runs the same `torch_threads`.
pub fn train(
    config: &TrainConfig,
    demos: Option<&Dataset>,
    out: &Path,
    options: TrainOptions<'_>,
) -> Result<TrainSummary, TrainError> {
    config.validate()?;
    if config.algo.needs_demos() && demos.is_none() {
        return Err(TrainError::Demos(format!(
            "{} needs demonstrations (pass a dataset directory, e.g. from `ocirl collect`)",
            config.algo
        )));
    }
    tch::set_num_threads(config.torch_threads as i32);
    let mut run = checkpoint::RunDir::open(out, config, options.resume)?;
    let started = std::time::Instant::now();
    let mut ctx = Context {
        config,
        run: &mut run,
        options,
    };
    let demos = || demos.expect("checked above");
    let summary = match config.algo {
        Algo::Bc => driver::run(&mut ctx, &mut Bc::new(config, demos())?)?,
        Algo::A2c => driver::run(&mut ctx, &mut A2c::new(config, None)?)?,
        Algo::A2cfd => driver::run(&mut ctx, &mut A2cfd::new(config, demos())?)?,
        Algo::A2cfdoc => {
            let path = ctx.run.path.clone();
            driver::run(&mut ctx, &mut A2cfdoc::new(config, demos(), path)?)?
        }
    };
    Ok(TrainSummary {
        wall_s: started.elapsed().as_secs_f64(),
        ..summary
    })
}

/// libtorch's generator is process-wide. What draws from it in training (`driver::Net::seeded`
/// and BC's dropout masks, [`seed_torch_for_update`]; a policy loaded from disk, whose network is
/// built with throw-away initial weights, `policy::load_policy`) holds this lock from its `manual_seed` to
/// its last draw, so concurrent trainings stay deterministic (see the module docs); nothing
/// else draws from it.
static TORCH_GENERATOR: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Holds libtorch's generator (see [`TORCH_GENERATOR`]).
pub(crate) fn torch_generator() -> std::sync::MutexGuard<'static, ()> {
    TORCH_GENERATOR
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Seeds libtorch's generator for the dropout masks of update `update` (see the module docs);
/// the caller holds [`torch_generator`] until the update's forward pass is done.
pub(crate) fn seed_torch_for_update(seed: u64, update: u64) {
    tch::manual_seed(
        (ocirl_sim::seed::derive(seed, ocirl_sim::seed::Purpose::Dropout, update) >> 1) as i64,
    );
}
