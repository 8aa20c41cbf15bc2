//! The seam between the study and the learners: collecting demonstrations, training one
//! (algorithm, seed) run, and loading its final policy for evaluation.
//!
//! Collection is `ocirl_agents::collect`, training `ocirl_agents::train` (one learners' run
//! folder per run, resumed from its last checkpoint when the stage was killed), loading
//! `ocirl_agents::train::load_policy`. The study keeps its own copy of each curve
//! (`curve.json`, [`TrainedRun`]) so the figures do not depend on the learners' log format.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use ocirl_agents::autopilot::SteerNoise;
use ocirl_agents::collect::{CollectConfig, collect_demos};
use ocirl_agents::dataset::Dataset;
use ocirl_agents::dataset::SaveOptions;
use ocirl_agents::eval::{EpisodeObserver, Policy};
use ocirl_agents::train::{Algo, Phase, TrainConfig, TrainOptions, TrainProgress};
use ocirl_sim::EnvConfig;
use serde::{Deserialize, Serialize};

use super::profile::CollectProfile;
use crate::rerun_log::RerunRecorder;

/// One training run of the study: its algorithm and seed (the run's identity) and the
/// learners' config, built and validated when the plan is made.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainJob {
    /// The study's algorithm of the run (Table 1's row).
    pub algo: Algo,
    /// The study's seed of the run.
    pub seed: u64,
    /// The learners' config (its `algo`, `seed` and `town` included), validated.
    pub config: TrainConfig,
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

/// Collects `profile.episodes` autopilot demonstrations on `town` into `out`, recorded under
/// `env`'s [`recorded_sections`] (those of the runs that learn from them); `progress` gets the
/// fraction done.
pub fn collect(
    town: &str,
    env: &EnvConfig,
    study_env: &EnvConfig,
    profile: &CollectProfile,
    out: &Path,
    progress: &dyn Fn(f64),
) -> Result<String> {
    let mut config = CollectConfig::new(town, profile.episodes, profile.seed);
    // The dataset is recorded under the runs' vehicle, sensors, reward and world; the
    // episodes are the study's (laps in the CarRacing study).
    config.env = EnvConfig {
        town: config.env.town,
        episode: study_env.episode.clone(),
        ..recorded_sections(env)
    };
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

/// The default env with the sections of `env` a dataset is recorded under (and a policy
/// trained on it acts in): the vehicle, sensors, reward and world. The collection's own
/// episode rules stay the default ones; [`study::demos_name`](super::study::demos_name) names a
/// dataset by these sections.
pub fn recorded_sections(env: &EnvConfig) -> EnvConfig {
    EnvConfig {
        vehicle: env.vehicle.clone(),
        sensors: env.sensors.clone(),
        reward: env.reward,
        world: env.world.clone(),
        ..EnvConfig::default()
    }
}

/// Pre-training updates before the first env step (A2CfD, A2CfDoC), else 0.
fn pretrain_updates(config: &TrainConfig) -> u64 {
    match config.algo {
        Algo::A2cfd | Algo::A2cfdoc => config.fd.pretrain_updates,
        Algo::Bc | Algo::A2c => 0,
    }
}

/// Trains `job`; `progress` gets the fraction done; `recorder`, when given, gets the periodic
/// evaluations' episodes, the learning curves and A2CfDoC's trust checks (`--rerun DIR`).
pub fn train(
    job: &TrainJob,
    progress: &dyn Fn(f64),
    mut recorder: Option<&mut RerunRecorder>,
) -> Result<TrainedRun> {
    let config = &job.config;
    let demos =
        if config.algo.needs_demos() {
            Some(Dataset::load(&job.demos_dir).with_context(|| {
                format!("loading demonstrations from {}", job.demos_dir.display())
            })?)
        } else {
            None
        };
    // A run folder with its config is continued from its last checkpoint; anything else left
    // by a killed stage (no config yet) is the study's own scratch and starts over.
    let resume = job.run_dir.join("config.toml").is_file();
    if !resume && job.run_dir.exists() {
        std::fs::remove_dir_all(&job.run_dir)
            .with_context(|| format!("clearing {}", job.run_dir.display()))?;
    }
    let curves = recorder.as_mut().and_then(|r| r.curves());
    let mut on_progress = |p: &TrainProgress| {
        if let Some(c) = &curves {
            c.log(p);
        }
        if p.total_updates > 0 {
            progress(p.updates as f64 / p.total_updates as f64);
        }
    };
    let summary = ocirl_agents::train::train(
        config,
        demos.as_ref(),
        &job.run_dir,
        TrainOptions {
            resume,
            progress: Some(&mut on_progress),
            observer: recorder.map(|r| r as &mut dyn EpisodeObserver),
            ..TrainOptions::default()
        },
    )
    .with_context(|| {
        format!(
            "training {} seed {} into {}",
            job.algo,
            job.seed,
            job.run_dir.display()
        )
    })?;
    let k = pretrain_updates(config) as f64;
    let curve = summary
        .curve
        .iter()
        .map(|p| CurvePoint {
            step: match p.phase {
                Phase::Pretrain => p.updates as f64,
                Phase::Train => k + p.env_steps as f64,
            },
            pretrain: p.phase == Phase::Pretrain,
            episode_return: p.episode_return,
        })
        .collect();
    Ok(TrainedRun {
        policy_path: summary.policy_path,
        curve,
        pretrain_end: (k > 0.0).then_some(k),
        env_steps: summary.env_steps,
        updates: summary.updates,
        wall_s: summary.wall_s,
    })
}

/// What an A2CfDoC run's trust region decided (`runs/ID/checks.csv`).
#[derive(Debug, Clone, PartialEq)]
pub struct TrustSummary {
    /// The run id.
    pub run: String,
    /// Checks made.
    pub checks: usize,
    /// Checks accepted (the Expert took the Explorer's weights).
    pub accepted: usize,
    /// Env steps (interaction phase) of the first accepted check.
    pub first_accepted: Option<u64>,
}

/// Reads `checks.csv` of the run `id` in `runs_dir`; `None` when the run has none yet.
pub fn trust_summary(runs_dir: &Path, id: &str) -> Result<Option<TrustSummary>> {
    let path = runs_dir.join(id).join(ocirl_agents::train::CHECKS_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut s = TrustSummary {
        run: id.to_owned(),
        checks: 0,
        accepted: 0,
        first_accepted: None,
    };
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (Some(step), Some(accepted)) = (f.first(), f.get(4)) else {
            anyhow::bail!("{} line {}: expected 5 fields", path.display(), i + 1);
        };
        s.checks += 1;
        if *accepted == "true" {
            s.accepted += 1;
            if s.first_accepted.is_none() {
                s.first_accepted = Some(step.parse().with_context(|| {
                    format!("{} line {}: step `{step}`", path.display(), i + 1)
                })?);
            }
        }
    }
    Ok(Some(s))
}

/// The final policy of a run, for evaluation.
pub fn load_policy(run_dir: &Path) -> Result<Box<dyn Policy>> {
    let p = ocirl_agents::train::load_policy(run_dir)
        .with_context(|| format!("loading the policy of {}", run_dir.display()))?;
    Ok(Box::new(p))
}

/// The estimated cost of a run, s (for the progress bar), at the rates measured with the dev
/// build on one core of a 2-core machine while a second stage runs beside it (`ocirl
/// reproduce --profile full`'s stage times): BC ~115 updates/s, pre-training ~150 updates/s,
/// A2C ~5500 env steps/s, A2CfD's interaction ~3500 and A2CfDoC's ~1300 (its Expert plays as
/// many steps again). Rough: the bar's remaining time is re-measured as stages finish.
pub fn estimated_cost(c: &TrainConfig) -> f64 {
    // Rates measured on one core (dev build): the ray MLP of the towns study, and the
    // CarRacing study's CNN on the 32x32 raster (`Profile::carracing_full`).
    let cnn = matches!(c.net.trunk, ocirl_agents::nets::TrunkConfig::Cnn { .. });
    let [pretrain, bc, a2c, a2cfd, a2cfdoc] = if cnn {
        [45.0, 25.0, 2800.0, 950.0, 900.0]
    } else {
        [150.0, 115.0, 5500.0, 3500.0, 1300.0]
    };
    let pretraining = match c.fd.pretrained {
        Some(_) => 0.0,
        None => c.fd.pretrain_updates as f64 / pretrain,
    };
    match c.algo {
        Algo::Bc => c.bc.updates as f64 / bc,
        Algo::A2c => c.env_steps as f64 / a2c,
        Algo::A2cfd => c.env_steps as f64 / a2cfd + pretraining,
        Algo::A2cfdoc => c.env_steps as f64 / a2cfdoc + pretraining,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trust_summary_counts_accepted_checks() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("a2cfdoc-s0");
        std::fs::create_dir_all(&run).unwrap();
        assert_eq!(trust_summary(dir.path(), "a2cfdoc-s0").unwrap(), None);
        std::fs::write(
            run.join("checks.csv"),
            "step,r_explorer,r_expert,threshold,accepted\n\
             10000,1,2,300,false\n20000,5,5,300,true\n30000,5,5,300,true\n",
        )
        .unwrap();
        let s = trust_summary(dir.path(), "a2cfdoc-s0").unwrap().unwrap();
        assert_eq!(
            (s.checks, s.accepted, s.first_accepted),
            (3, 2, Some(20000))
        );
        std::fs::write(run.join("checks.csv"), "step,...\n10000,1\n").unwrap();
        let e = trust_summary(dir.path(), "a2cfdoc-s0").unwrap_err();
        assert!(format!("{e:#}").contains("line 2"), "{e:#}");
    }
}
