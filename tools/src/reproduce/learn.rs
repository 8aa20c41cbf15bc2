//! The seam between the study and the learners: collecting demonstrations, training one
//! (algorithm, seed) run, and loading its final policy for evaluation.
//!
//! Collection is `ocirl_agents::collect`. This build has no learners yet (`ocirl_agents::train`
//! lands with issue 6): [`AVAILABLE`] is false, training and loading say so in their error,
//! and the study plans only the autopilot's reference stages. Nothing here pretends to train.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use ocirl_agents::autopilot::SteerNoise;
use ocirl_agents::collect::{CollectConfig, collect_demos};
use ocirl_agents::dataset::SaveOptions;
use ocirl_agents::eval::Policy;
use serde::{Deserialize, Serialize};

use super::profile::CollectProfile;

/// Whether this build can collect demonstrations and train.
pub const AVAILABLE: bool = false;

const MISSING: &str = "this build has no learners (ocirl_agents::train lands with issue 6); \
                       run with `--set algos=[]` for the autopilot's reference rows only";

/// One training run of the study.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainJob {
    /// "bc", "a2c", "a2cfd", "a2cfdoc".
    pub algo: String,
    /// The run's seed.
    pub seed: u64,
    /// The training town.
    pub town: String,
    /// `key=value` overrides of the learners' config, in order.
    pub overrides: Vec<String>,
    /// The run folder (resumed when it holds a checkpoint).
    pub run_dir: PathBuf,
    /// The demonstrations folder.
    pub demos_dir: PathBuf,
}

/// One point of a training curve, in the study's own format (`runs/ID/curve.json`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Training steps: pre-training gradient updates, then pre-training's total plus env
    /// steps (the paper counts both as steps: 150k pre-training + 450k training for CARLA).
    pub step: f64,
    /// Whether the point is in the pre-training phase.
    pub pretrain: bool,
    /// Mean episode return over the learners' logging window, env reward units.
    pub episode_return: f64,
}

/// A finished training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainedRun {
    /// The final policy's file.
    pub policy_path: PathBuf,
    /// The curve (for A2CfDoC: the Expert network's returns).
    pub curve: Vec<CurvePoint>,
    /// Where pre-training ended on the `step` axis (`None` without pre-training).
    pub pretrain_end: Option<f64>,
    /// Env steps and gradient updates done.
    pub env_steps: u64,
    /// Gradient updates done (pre-training included).
    pub updates: u64,
    /// The learners' own wall time, s.
    pub wall_s: f64,
}

/// Collects `profile.episodes` autopilot demonstrations on `town` into `out`; `progress`
/// gets the fraction done.
pub fn collect(
    town: &str,
    profile: &CollectProfile,
    out: &Path,
    progress: &dyn Fn(f64),
) -> Result<String> {
    let mut config = CollectConfig::new(town, profile.episodes, profile.seed);
    config.noise = profile.noise.then(SteerNoise::default);
    let n = profile.episodes.max(1) as f64;
    let data = collect_demos(&config, |done| progress(done as f64 / n), None)
        .with_context(|| format!("collecting demonstrations on {town}"))?;
    // A stage that was killed mid-save left a partial folder: replace it.
    data.save(out, SaveOptions { overwrite: true })
        .with_context(|| format!("saving the demonstrations to {}", out.display()))?;
    Ok(format!(
        "{} episodes, {} transitions",
        data.episodes(),
        data.len()
    ))
}

/// Trains `job`; `progress` gets the fraction done.
pub fn train(job: &TrainJob, progress: &dyn Fn(f64)) -> Result<TrainedRun> {
    let _ = progress;
    bail!("training {} seed {}: {MISSING}", job.algo, job.seed)
}

/// The final policy of a run, for evaluation.
pub fn load_policy(run_dir: &Path) -> Result<Box<dyn Policy>> {
    bail!("loading the policy of {}: {MISSING}", run_dir.display())
}

/// The estimated cost of a run, s (for the progress bar), from its overrides.
pub fn estimated_cost(job: &TrainJob) -> f64 {
    let _ = job;
    60.0
}
