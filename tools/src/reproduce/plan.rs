//! Which stages a profile makes, where each writes, and the evaluation stage's work.
//!
//! Folder layout of a reproduction `DIR`:
//!
//! ```text
//! state.json, profile.toml          the runner's records; the profile in effect
//! demos/                            autopilot demonstrations on the training town
//! runs/ALGO-sSEED/                  one training run (the learners' run folder) + curve.json
//! runs/sweep-KIND-BETA-sSEED/       Fig. 7's A2CfDoC runs
//! eval/POLICY/TOWN.MODE.json        one evaluation (an EvalReport with its episode rows)
//! table1.md/.csv/.json, fig7_beta_sweep.png, fig8_training_curves.png,
//! generalization.png, report.md     the results, rebuilt at the end of every invocation
//! ```
//!
//! Each (policy, town, mode) evaluation is its own stage, so a resumed study redoes at most
//! the evaluations that were running when it was killed.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use ocirl_agents::autopilot::{Autopilot, AutopilotConfig};
use ocirl_agents::eval::{EvalConfig, EvalReport, Policy, evaluate_with};
use ocirl_sim::EpisodeKind;
use ocirl_towns::RouteKind;

use super::learn::{self, TrainJob};
use super::profile::Profile;
use super::stages::{Stage, StageCtx, write_atomic};

/// How an evaluation drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The paper's test (§6.3): a fixed-duration drive; success = no blocking collision (nor
    /// leaving the road or the route) before the time is up.
    Duration,
    /// CoRL2017-style navigation: straight, one-turn and navigation routes in turn; success =
    /// the goal reached within the time limit.
    Navigation,
}

impl Mode {
    /// "duration" or "navigation".
    pub fn name(self) -> &'static str {
        match self {
            Mode::Duration => "duration",
            Mode::Navigation => "navigation",
        }
    }
}

/// The policy id of a training run: "bc-s0".
pub fn run_id(algo: &str, seed: u64) -> String {
    format!("{algo}-s{seed}")
}

/// The id of the reference policy.
pub const AUTOPILOT: &str = "autopilot";

/// A town spec as a file-name part: `seed:5000` -> `seed-5000`.
pub fn town_slug(town: &str) -> String {
    town.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect()
}

/// Where the evaluation of `policy` on `town` in `mode` is stored, relative to `DIR`.
pub fn eval_path(policy: &str, town: &str, mode: Mode) -> PathBuf {
    PathBuf::from("eval")
        .join(policy)
        .join(format!("{}.{}.json", town_slug(town), mode.name()))
}

/// The evaluation config of one (town, mode) of the profile.
pub fn eval_config(profile: &Profile, town: &str, mode: Mode, episodes: usize) -> EvalConfig {
    let mut c = EvalConfig::new(town, episodes, profile.eval.seed);
    match mode {
        Mode::Duration => {
            c.env.episode.kind = EpisodeKind::Duration;
            c.env.episode.duration_s = profile.eval.duration_s;
            // The drive follows a long sampled route with turns (the route only steers the
            // car's way; success is about the time).
            c.tasks = vec![RouteKind::Navigation];
        }
        Mode::Navigation => c.env.episode.kind = EpisodeKind::Route,
    }
    c
}

/// Every (town, episodes) pair an evaluated policy is driven on.
pub fn eval_towns(profile: &Profile) -> Vec<(String, usize)> {
    let mut v: Vec<(String, usize)> = profile
        .eval
        .towns
        .iter()
        .map(|t| (t.clone(), profile.eval.episodes))
        .collect();
    v.extend(
        profile
            .generated_towns()
            .into_iter()
            .map(|t| (t, profile.eval.generated_episodes)),
    );
    v
}

/// The evaluation modes of the profile.
pub fn modes(profile: &Profile) -> Vec<Mode> {
    if profile.eval.navigation {
        vec![Mode::Duration, Mode::Navigation]
    } else {
        vec![Mode::Duration]
    }
}

/// The policies Table 1 evaluates: the autopilot, then every training run.
pub fn policies(profile: &Profile) -> Vec<String> {
    let mut v = vec![AUTOPILOT.to_string()];
    if learn::AVAILABLE {
        for a in &profile.algos {
            for &s in &profile.seeds {
                v.push(run_id(a, s));
            }
        }
    }
    v
}

/// How a sweep margin is scaled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BetaKind {
    /// In the env's reward units.
    Absolute,
    /// A fraction of the Expert's return over the trust window.
    Fraction,
}

/// The sweep's two scales with their margins.
pub fn sweep_kinds(profile: &Profile) -> [(BetaKind, Vec<f64>); 2] {
    [
        (BetaKind::Absolute, profile.sweep.absolute.clone()),
        (BetaKind::Fraction, profile.sweep.fraction.clone()),
    ]
}

/// The run id of one sweep run: "sweep-abs300-s0", "sweep-frac0.03-s0".
pub fn sweep_id(kind: BetaKind, beta: f64, seed: u64) -> String {
    match kind {
        BetaKind::Absolute => format!("sweep-abs{beta}-s{seed}"),
        BetaKind::Fraction => format!("sweep-frac{beta}-s{seed}"),
    }
}

/// The legend label of a margin.
pub fn beta_label(kind: BetaKind, beta: f64) -> String {
    match kind {
        BetaKind::Absolute => format!("beta = {beta}"),
        BetaKind::Fraction => format!("beta = {beta} x |R_Expert|"),
    }
}

/// The learners' overrides that set a trust margin.
fn beta_overrides(kind: BetaKind, beta: f64) -> Vec<String> {
    let scale = match kind {
        BetaKind::Absolute => "absolute",
        BetaKind::Fraction => "fraction_of_expert",
    };
    vec![
        format!("doc.trust.beta={beta}"),
        format!("doc.trust.scale={scale}"),
    ]
}

/// The training job of `algo` with `seed` (the profile's overrides, common first).
pub fn train_job(dir: &Path, profile: &Profile, algo: &str, seed: u64, id: &str) -> TrainJob {
    let mut overrides = profile.train.common.clone();
    if let Some(more) = profile.train.per_algo.get(algo) {
        overrides.extend(more.iter().cloned());
    }
    TrainJob {
        algo: algo.to_owned(),
        seed,
        town: profile.train_town.clone(),
        overrides,
        run_dir: dir.join("runs").join(id),
        demos_dir: dir.join("demos"),
    }
}

/// Estimated seconds of one evaluation (release build, one core): the sim with the autopilot
/// or a small network runs at roughly 10k steps/s, 20 steps per simulated second.
fn eval_cost(profile: &Profile, mode: Mode, episodes: usize) -> f64 {
    let sim_s = match mode {
        Mode::Duration => profile.eval.duration_s,
        Mode::Navigation => 45.0,
    };
    episodes as f64 * sim_s * 20.0 / 10_000.0
}

/// The stages of a whole study: collection, training, evaluation.
pub fn stages<'s>(dir: &'s Path, profile: &'s Profile) -> Vec<Stage<'s>> {
    let mut out = Vec::new();
    let needs_demos = profile.algos.iter().any(|a| a != "a2c");
    if learn::AVAILABLE && !profile.algos.is_empty() {
        if needs_demos {
            out.push(Stage {
                id: "collect".into(),
                after: vec![],
                cost: profile.collect.episodes as f64 * 0.3,
                work: Box::new(move |ctx: &StageCtx<'_>| {
                    learn::collect(
                        &profile.train_town,
                        &profile.collect,
                        &ctx.dir.join("demos"),
                        &|f| ctx.set_fraction(f),
                    )
                }),
            });
        }
        for a in &profile.algos {
            for &s in &profile.seeds {
                let id = run_id(a, s);
                let job = train_job(dir, profile, a, s, &id);
                let after = if a == "a2c" || !needs_demos {
                    vec![]
                } else {
                    vec!["collect".to_string()]
                };
                out.push(Stage {
                    id: format!("train/{id}"),
                    after,
                    cost: learn::estimated_cost(&job),
                    work: Box::new(move |ctx: &StageCtx<'_>| {
                        let run = learn::train(&job, &|f| ctx.set_fraction(f))?;
                        let json = serde_json::to_string_pretty(&run)?;
                        write_atomic(&job.run_dir.join("curve.json"), json.as_bytes())?;
                        Ok(format!(
                            "{} env steps, {} updates in {:.0} s",
                            run.env_steps, run.updates, run.wall_s
                        ))
                    }),
                });
            }
        }
    }
    // Fig. 7's sweep trains A2CfDoC: only when the study trains it at all.
    if learn::AVAILABLE && profile.algos.iter().any(|a| a == "a2cfdoc") {
        for (kind, betas) in sweep_kinds(profile) {
            for beta in betas {
                for &s in &profile.sweep.seeds {
                    let id = sweep_id(kind, beta, s);
                    let mut job = train_job(dir, profile, "a2cfdoc", s, &id);
                    job.overrides.extend(beta_overrides(kind, beta));
                    out.push(Stage {
                        id: format!("train/{id}"),
                        after: vec!["collect".to_string()],
                        cost: learn::estimated_cost(&job),
                        work: Box::new(move |ctx: &StageCtx<'_>| {
                            let run = learn::train(&job, &|f| ctx.set_fraction(f))?;
                            let json = serde_json::to_string_pretty(&run)?;
                            write_atomic(&job.run_dir.join("curve.json"), json.as_bytes())?;
                            Ok(format!(
                                "{} env steps in {:.0} s",
                                run.env_steps, run.wall_s
                            ))
                        }),
                    });
                }
            }
        }
    }
    for policy in policies(profile) {
        for (town, duration_episodes) in eval_towns(profile) {
            for mode in modes(profile) {
                let episodes = match mode {
                    Mode::Navigation if profile.eval.towns.contains(&town) => {
                        profile.eval.navigation_episodes
                    }
                    _ => duration_episodes,
                };
                let after = if policy == AUTOPILOT {
                    vec![]
                } else {
                    vec![format!("train/{policy}")]
                };
                let policy = policy.clone();
                let town = town.clone();
                out.push(Stage {
                    id: format!("eval/{policy}/{town}/{}", mode.name()),
                    after,
                    cost: eval_cost(profile, mode, episodes),
                    work: Box::new(move |ctx: &StageCtx<'_>| {
                        let mut p = make_policy(ctx.dir, &policy)?;
                        let config = eval_config(profile, &town, mode, episodes);
                        let report = run_eval(ctx, &config, p.as_mut())?;
                        let path = ctx.dir.join(eval_path(&policy, &town, mode));
                        write_atomic(&path, report.to_json().as_bytes())?;
                        let ok = report
                            .rows
                            .iter()
                            .filter(|e| success(profile, mode, e))
                            .count();
                        Ok(format!(
                            "{ok}/{} {} successes",
                            report.episodes,
                            mode.name()
                        ))
                    }),
                });
            }
        }
    }
    out
}

/// Whether an episode is a success of `mode`: navigation, the sim's (goal reached in time);
/// fixed duration, the sim's (no blocking collision, road and route kept until the time is
/// up) and a mean speed of at least `eval.min_speed_kmh`.
pub fn success(profile: &Profile, mode: Mode, e: &ocirl_agents::eval::EpisodeRow) -> bool {
    match mode {
        Mode::Navigation => e.success,
        Mode::Duration => e.success && e.mean_speed_kmh >= profile.eval.min_speed_kmh,
    }
}

/// The policy `id`: the autopilot, or a training run's final policy.
fn make_policy(dir: &Path, id: &str) -> Result<Box<dyn Policy>> {
    if id == AUTOPILOT {
        let p = Autopilot::new(AutopilotConfig::default()).context("building the autopilot")?;
        Ok(Box::new(p))
    } else {
        learn::load_policy(&dir.join("runs").join(id))
    }
}

/// Evaluates with per-episode progress.
fn run_eval(
    ctx: &StageCtx<'_>,
    config: &EvalConfig,
    policy: &mut dyn Policy,
) -> Result<EvalReport> {
    let mut done = 0usize;
    let n = config.episodes.max(1);
    let report = evaluate_with(config, policy, |_| {
        done += 1;
        ctx.set_fraction(done as f64 / n as f64);
    })
    .with_context(|| format!("evaluating on {}", config.env.town))?;
    Ok(report)
}

/// Reads a stored evaluation.
pub fn read_eval(dir: &Path, policy: &str, town: &str, mode: Mode) -> Result<Option<EvalReport>> {
    let path = dir.join(eval_path(policy, town, mode));
    if !path.exists() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let report: EvalReport =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    Ok(Some(report))
}
