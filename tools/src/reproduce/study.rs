//! Which stages a profile makes, where each writes, and the evaluation stage's work.
//!
//! Folder layout of a reproduction `DIR`:
//!
//! ```text
//! state.json, profile.toml          the runner's records; the profile in effect
//! demos/                            autopilot demonstrations on the training town
//! demos-KEY/                        the same, recorded under a variant's vehicle, sensors,
//!                                   reward or world ([`demos_name`]: a dataset fits one env
//!                                   spec)
//! runs/ALGO-sSEED/                  one training run (the learners' run folder) + curve.json
//! runs/sweep-KIND-BETA-sSEED/       Fig. 7's A2CfDoC runs
//! eval/POLICY/TOWN.MODE.json        one evaluation (an EvalReport with its episode rows)
//! table1.md/.csv/.json, fig7_beta_sweep.png, fig8_training_curves.png,
//! generalization.png, report.md     the results, rebuilt at the end of every invocation
//! ```
//!
//! Each (policy, town, mode) evaluation is its own stage, so a resumed study redoes at most
//! the evaluations that were running when it was killed.
//!
//! The CarRacing study (`profile.study = carracing`) has the same layout: its towns are sets
//! of race tracks (`track:A..B`), its one mode is the lap (`eval/POLICY/track-2000--2030.lap.json`),
//! and its figures are named in [`super::figures`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, ensure};
use ocirl_agents::autopilot::{Autopilot, AutopilotConfig};
use ocirl_agents::eval::{EvalConfig, EvalReport, Policy, evaluate_observed, evaluate_with};
use ocirl_agents::overrides::set_dotted;
use ocirl_agents::train::{Algo, TrainConfig};
use ocirl_agents::trust::BetaScale;
use ocirl_sim::{EnvConfig, EpisodeKind, WorldConfig};
use ocirl_towns::RouteKind;

use super::learners::{self, TrainJob};
use super::profile::{Override, Profile, Study};
use super::run_id::{PRETRAINED, RunId};
use super::stages::{Stage, StageCtx, StageKind, write_atomic};
use super::table1;
use crate::rerun_log::RerunRecorder;

/// How an evaluation drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The paper's test (§6.3): a fixed-duration drive; success = no blocking collision (nor
    /// leaving the road or the route) before the time is up.
    Duration,
    /// CoRL2017-style navigation: straight, one-turn and navigation routes in turn; success =
    /// the goal reached within the time limit.
    Navigation,
    /// The CarRacing study's test: one lap of a race track from a seeded start; success = back
    /// at the start within the time limit without leaving the track.
    Lap,
}

impl Mode {
    /// "duration", "navigation" or "lap".
    pub fn name(self) -> &'static str {
        match self {
            Mode::Duration => "duration",
            Mode::Navigation => "navigation",
            Mode::Lap => "lap",
        }
    }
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

/// The evaluation config of one (town, mode) of the profile: the study's env
/// ([`Profile::study_env`]) on `town`, with the mode's episode kind.
pub fn eval_config(
    profile: &Profile,
    town: &str,
    mode: Mode,
    episodes: usize,
) -> Result<EvalConfig> {
    let mut c = EvalConfig::new(town, episodes, profile.eval.seed);
    c.env = EnvConfig {
        town: town.to_owned(),
        ..profile.study_env()?
    };
    match mode {
        Mode::Duration => {
            c.env.episode.kind = EpisodeKind::Duration;
            c.env.episode.duration_s = profile.eval.duration_s;
            // The drive follows a long sampled route with turns (the route only steers the
            // car's way; success is about the time).
            c.tasks = vec![RouteKind::Navigation];
        }
        Mode::Navigation => c.env.episode.kind = EpisodeKind::Route,
        Mode::Lap => c.env.episode.kind = EpisodeKind::Lap,
    }
    Ok(c)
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

/// The evaluation modes of the profile: laps in the CarRacing study; the fixed-duration drive
/// and, with `eval.navigation`, navigation routes in the towns study.
pub fn modes(profile: &Profile) -> Vec<Mode> {
    let mut v = vec![primary_mode(profile)];
    if profile.study == Study::Towns && profile.eval.navigation {
        v.push(Mode::Navigation);
    }
    v
}

/// The mode of Table 1's success column: the lap in the CarRacing study, the fixed-duration
/// drive (the paper's §6.3) in the towns study.
pub fn primary_mode(profile: &Profile) -> Mode {
    match profile.study {
        Study::Carracing => Mode::Lap,
        Study::Towns => Mode::Duration,
    }
}

/// The policies Table 1 evaluates: the autopilot, then every training run, then the
/// pre-trained networks when the study has them ([`table_rows`]).
pub fn policies(profile: &Profile) -> Vec<String> {
    let mut v = vec![AUTOPILOT.to_string()];
    for a in table_rows(profile).iter().filter(|a| *a != AUTOPILOT) {
        for &s in &profile.seeds {
            v.push(RunId::of_row(a, s).to_string());
        }
    }
    v
}

/// Table 1's rows in order: the autopilot, the profile's `algos`, and [`PRETRAINED`] just
/// before the first A2CfD or A2CfDoC entry when every seed has a shared pre-training
/// `pretrain-sSEED` (the pre-training of that first entry; runs with `fd.pretrained` set or no
/// pre-training updates have none).
pub fn table_rows(profile: &Profile) -> Vec<String> {
    let mut v = vec![AUTOPILOT.to_string()];
    v.extend(profile.algos.iter().cloned());
    let ids: Vec<RunId> = training_runs(Path::new(""), profile)
        .map(|runs| runs.into_iter().map(|r| r.id).collect())
        .unwrap_or_default();
    let shared = !profile.seeds.is_empty()
        && profile
            .seeds
            .iter()
            .all(|&s| ids.contains(&RunId::of_row(PRETRAINED, s)));
    let first_fd = v
        .iter()
        .position(|a| matches!(profile.base_algo(a), Ok(Algo::A2cfd | Algo::A2cfdoc)));
    if let (true, Some(i)) = (shared, first_fd) {
        v.insert(i, PRETRAINED.to_string());
    }
    v
}

/// The sweep's two scales with their margins: `sweep.absolute` in the env's reward units,
/// `sweep.fraction` as fractions of the Expert's return over the trust window.
pub fn sweep_kinds(profile: &Profile) -> [(BetaScale, Vec<f64>); 2] {
    [
        (BetaScale::Absolute, profile.sweep.absolute.clone()),
        (BetaScale::FractionOfExpert, profile.sweep.fraction.clone()),
    ]
}

/// The legend label of a margin.
pub fn beta_label(kind: BetaScale, beta: f64) -> String {
    match kind {
        BetaScale::Absolute => format!("beta = {beta}"),
        BetaScale::FractionOfExpert => format!("beta = {beta} x |R_Expert|"),
    }
}

/// `config` with the trust margin `beta` of `kind` (and, for a fraction, the profile's
/// `sweep.fraction_alpha` as `doc.trust.alpha`, so that the gradient clip `alpha / beta`
/// stays on the absolute sweep's scale), validated.
fn with_beta(
    config: &TrainConfig,
    profile: &Profile,
    kind: BetaScale,
    beta: f64,
) -> Result<TrainConfig> {
    let mut c = config.clone();
    c.doc.trust.beta = beta;
    c.doc.trust.scale = kind;
    if kind == BetaScale::FractionOfExpert {
        c.doc.trust.alpha = profile.sweep.fraction_alpha;
    }
    c.validate().with_context(|| {
        format!(
            "profile `{}`: the sweep's {}",
            profile.name,
            beta_label(kind, beta)
        )
    })?;
    Ok(c)
}

/// The learners' config of `algo` with `seed` in the study: the algorithm's defaults, the
/// training town and the seed, then the profile's overrides (`train.common`, then
/// `train.per_algo.ALGO`) in order, validated. A bad override is an error naming the
/// profile, the list and the key.
pub fn train_config(profile: &Profile, label: &str, seed: u64) -> Result<TrainConfig> {
    let algo = profile.base_algo(label)?;
    let mut config = TrainConfig::defaults(algo);
    config.town = profile.train_town.clone();
    config.seed = seed;
    let name = &profile.name;
    let per_algo = profile.train.per_algo.get(algo.name());
    let variant = profile.variants.get(label);
    let study_env: Vec<Override> = profile.env.iter().map(|o| o.under("env")).collect();
    let lists = [
        ("env".to_string(), study_env.as_slice()),
        ("train.common".to_string(), profile.train.common.as_slice()),
        (
            format!("train.per_algo.{algo}"),
            per_algo.map_or(&[][..], Vec::as_slice),
        ),
        (
            format!("variants.{label}.set"),
            variant.map_or(&[][..], |v| v.set.as_slice()),
        ),
    ];
    for (list, overrides) in &lists {
        for o in overrides.iter() {
            config = set_dotted(&config, o.as_str())
                .with_context(|| format!("profile `{name}`: `{list}` override `{o}`"))?;
        }
    }
    ensure!(
        config.algo == algo,
        "profile `{name}`: the overrides of {algo} set `algo` to {}; the study trains each \
         of `algos` under its own name",
        config.algo
    );
    config
        .validate()
        .with_context(|| format!("profile `{name}`: the training config of {label} seed {seed}"))?;
    Ok(config)
}

/// The demonstrations folder (under the study's folder) a run trained in `env` learns from:
/// `demos` when `env` records what the default env records (vehicle, sensors, reward and
/// world, [`learners::recorded_sections`], decide a dataset's spec, and a dataset is refused by
/// an env of another spec), else `demos-KEY`, `KEY` a hash of those sections, so a variant
/// that changes the reward (e.g. charging collisions by impulse) or the control period gets
/// demonstrations recorded under its settings. The name depends on the settings alone, never
/// on the order of the runs.
pub fn demos_name(env: &EnvConfig) -> String {
    let recorded = |e: &EnvConfig| {
        let e = learners::recorded_sections(e);
        // The world joined the key later: with the default world the key is what it was, so
        // the folders of earlier studies keep their names.
        if e.world == WorldConfig::default() {
            serde_json::to_string(&(&e.vehicle, &e.sensors, &e.reward))
        } else {
            serde_json::to_string(&(&e.vehicle, &e.sensors, &e.reward, &e.world))
        }
        .expect("env sections serialise to JSON")
    };
    let ours = recorded(env);
    if ours == recorded(&EnvConfig::default()) {
        "demos".to_string()
    } else {
        format!("demos-{:08x}", table1::fnv1a(&ours) as u32)
    }
}

/// The collection stage that writes the demonstrations folder `demos`: `collect`, or
/// `collect-KEY` for `demos-KEY`.
fn collect_stage_id(demos: &str) -> String {
    demos.replacen("demos", "collect", 1)
}

/// The training job of `label` (an algorithm or a variant) with `seed` in the run folder
/// `runs/ID`.
fn train_job(
    dir: &Path,
    profile: &Profile,
    label: &str,
    seed: u64,
    id: &RunId,
) -> Result<TrainJob> {
    let config = train_config(profile, label, seed)?;
    Ok(TrainJob {
        algo: config.algo,
        seed,
        demos_dir: dir.join(demos_name(&config.env)),
        config,
        run_dir: dir.join("runs").join(id.to_string()),
    })
}

/// One training stage: its run id (the folder under `runs/`), job, and the training stages it
/// waits for.
pub struct TrainingRun {
    /// `a2c-s0`, `sweep-frac0.03-s0`, `pretrain-s0`.
    pub id: RunId,
    /// What to train.
    pub job: TrainJob,
    /// Training stages (`train/ID`) that must finish first.
    pub after: Vec<String>,
}

/// Every training run of the study, in stage order: each algorithm per seed, then Fig. 7's
/// sweep runs (one whose config is a main run's is left out: it *is* that run,
/// [`sweep_run_id`]), then the shared pre-trainings (`share_pretraining`). Every run's
/// config is built and validated here: a bad override is an error before any stage runs.
pub fn training_runs(dir: &Path, profile: &Profile) -> Result<Vec<TrainingRun>> {
    let mut runs = Vec::new();
    for label in &profile.algos {
        for &s in &profile.seeds {
            let id = RunId::of_row(label, s);
            let job = train_job(dir, profile, label, s, &id)?;
            runs.push(TrainingRun {
                id,
                job,
                after: vec![],
            });
        }
    }
    // Fig. 7's sweep trains A2CfDoC: only when the study trains it at all.
    if profile.algos.iter().any(|a| a == Algo::A2cfdoc.name()) {
        for (kind, betas) in sweep_kinds(profile) {
            for beta in betas {
                for &s in &profile.sweep.seeds {
                    let id = RunId::Sweep {
                        scale: kind,
                        beta,
                        seed: s,
                    };
                    if sweep_run_id(profile, kind, beta, s)? != id {
                        continue;
                    }
                    let mut job = train_job(dir, profile, Algo::A2cfdoc.name(), s, &id)?;
                    job.config = with_beta(&job.config, profile, kind, beta)?;
                    runs.push(TrainingRun {
                        id,
                        job,
                        after: vec![],
                    });
                }
            }
        }
    }
    let pretrainings = share_pretraining(dir, &mut runs);
    runs.extend(pretrainings);
    Ok(runs)
}

/// The run whose curve is Fig. 7's `(kind, beta)` line for `seed`: the sweep run, or the main
/// A2CfDoC run of that seed when the sweep run would train exactly its config (the paper's
/// beta = 300 is the default).
pub fn sweep_run_id(profile: &Profile, kind: BetaScale, beta: f64, seed: u64) -> Result<RunId> {
    let main_trained =
        profile.algos.iter().any(|a| a == Algo::A2cfdoc.name()) && profile.seeds.contains(&seed);
    if main_trained {
        let main = train_config(profile, Algo::A2cfdoc.name(), seed)?;
        if with_beta(&main, profile, kind, beta)? == main {
            return Ok(RunId::of_row(Algo::A2cfdoc.name(), seed));
        }
    }
    Ok(RunId::Sweep {
        scale: kind,
        beta,
        seed,
    })
}

/// Every A2CfDoC run id (the main runs per seed, then Fig. 7's sweep runs that are not main
/// runs), for the report's trust-region section.
pub fn a2cfdoc_runs(profile: &Profile) -> Result<Vec<RunId>> {
    Ok(training_runs(Path::new(""), profile)?
        .into_iter()
        .filter(|r| r.job.algo == Algo::A2cfdoc)
        .map(|r| r.id)
        .collect())
}

/// Gives the A2CfD and A2CfDoC runs of `runs` one pre-training per seed and pre-training
/// settings (`TrainConfig::pretraining_view`): a run `pretrain-sSEED` (A2CfD with 0 env
/// steps; `pretrain-sSEED-2`, ... for further settings of the same seed) that the others start
/// from (`fd.pretrained`), which the learners make bit-identical to pre-training in each run.
/// Returns the pre-training runs. Runs that set `fd.pretrained` themselves are left alone.
fn share_pretraining(dir: &Path, runs: &mut [TrainingRun]) -> Vec<TrainingRun> {
    let mut shared: Vec<(TrainingRun, TrainConfig)> = Vec::new();
    for run in runs.iter_mut() {
        let config = &run.job.config;
        let pretrains = matches!(config.algo, Algo::A2cfd | Algo::A2cfdoc)
            && config.fd.pretrain_updates > 0
            && config.fd.pretrained.is_none();
        if !pretrains {
            continue;
        }
        let view = config.pretraining_view();
        let seed = run.job.seed;
        let i = match shared.iter().position(|(_, v)| *v == view) {
            Some(i) => i,
            None => {
                let n = shared.iter().filter(|(p, _)| p.job.seed == seed).count();
                let id = RunId::Pretrain { seed, n: n + 1 };
                let mut job = run.job.clone();
                job.algo = Algo::A2cfd;
                job.config.algo = Algo::A2cfd;
                job.config.env_steps = 0;
                // The RL phase's recipe is not part of pre-training (nor of its view).
                job.config.fd.finetune = Default::default();
                job.run_dir = dir.join("runs").join(id.to_string());
                shared.push((
                    TrainingRun {
                        id,
                        job,
                        after: vec![],
                    },
                    view,
                ));
                shared.len() - 1
            }
        };
        let pre = &shared[i].0;
        run.job.config.fd.pretrained = Some(pre.job.run_dir.clone());
        run.after.push(pre.id.stage());
    }
    shared.into_iter().map(|(run, _)| run).collect()
}

/// Estimated seconds of one evaluation (dev build, one core): the sim with a trained policy
/// runs at roughly 10k steps/s (measured 9.4k: 50 drives of 60 s in 6.4 s), 20 steps per
/// simulated second.
fn eval_cost(profile: &Profile, mode: Mode, episodes: usize) -> f64 {
    let sim_s = match mode {
        Mode::Duration => profile.eval.duration_s,
        Mode::Navigation => 45.0,
        // A race track's lap (about 900 m) at the autopilot's pace; the CNN on the raster
        // runs at about a tenth of the rays' speed.
        Mode::Lap => 100.0 * 10.0,
    };
    episodes as f64 * sim_s * 20.0 / 10_000.0
}

/// The stages of a whole study: collection, training, evaluation. Every training run's
/// config is built here ([`training_runs`]), so a bad profile is an error before any stage
/// runs.
pub fn stages<'s>(dir: &'s Path, profile: &'s Profile) -> Result<Vec<Stage<'s>>> {
    stages_recorded(dir, profile, None)
}

/// [`stages`] whose training and evaluation stages each write a Rerun recording into
/// `rerun` (`ocirl reproduce --rerun DIR`: [`recording_path`]); recording changes no result.
pub fn stages_recorded<'s>(
    dir: &'s Path,
    profile: &'s Profile,
    rerun: Option<&'s Path>,
) -> Result<Vec<Stage<'s>>> {
    let runs = training_runs(dir, profile)?;
    // A policy is evaluated in the world it was trained in (its control period is part of
    // how it acts); the autopilot in the default one.
    let worlds: BTreeMap<String, WorldConfig> = runs
        .iter()
        .map(|r| (r.id.to_string(), r.job.config.env.world.clone()))
        .collect();
    let mut out = collect_stages(profile, &runs)?;
    // Runs that other runs start from (the shared pre-trainings) keep their checkpoints.
    let started_from: Vec<String> = runs.iter().flat_map(|r| r.after.clone()).collect();
    for run in runs {
        let keep_checkpoint = started_from.contains(&run.id.stage());
        out.push(train_stage(run, keep_checkpoint, rerun));
    }
    out.extend(eval_stages(profile, &worlds, rerun));
    Ok(out)
}

/// The collection stages of `runs`: one per demonstrations folder they learn from.
fn collect_stages<'s>(profile: &'s Profile, runs: &[TrainingRun]) -> Result<Vec<Stage<'s>>> {
    let mut out = Vec::new();
    // One collection per demonstrations folder the runs learn from (`demos` first, then the
    // variants' in the order of their first run).
    let mut collections: Vec<(String, EnvConfig)> = Vec::new();
    for run in runs.iter().filter(|r| r.job.algo.needs_demos()) {
        let name = demos_name(&run.job.config.env);
        if !collections.iter().any(|(n, _)| *n == name) {
            collections.push((name, run.job.config.env.clone()));
        }
    }
    collections.sort_by_key(|(n, _)| n != "demos");
    for (name, env) in collections {
        let folder = PathBuf::from(&name);
        let study_env = profile.study_env()?;
        out.push(Stage {
            id: collect_stage_id(&name),
            kind: StageKind::Collect,
            after: vec![],
            outputs: vec![folder.clone()],
            cost: profile.collect.episodes as f64 * 0.3,
            work: Box::new(move |ctx: &StageCtx<'_>| {
                learners::collect(
                    &profile.train_town,
                    &env,
                    &study_env,
                    &profile.collect,
                    &ctx.dir.join(&folder),
                    &|f| ctx.set_fraction(f),
                )
            }),
        });
    }
    Ok(out)
}

/// The stage that trains `run` (and removes its checkpoints after, unless `keep_checkpoint`:
/// other runs start from it), recording it into `rerun` if given.
fn train_stage<'s>(run: TrainingRun, keep_checkpoint: bool, rerun: Option<&'s Path>) -> Stage<'s> {
    let TrainingRun { id, job, mut after } = run;
    if job.algo.needs_demos() {
        after.insert(0, collect_stage_id(&demos_name(&job.config.env)));
    }
    let stage_id = id.stage();
    Stage {
        kind: StageKind::Train,
        outputs: vec![PathBuf::from("runs").join(id.to_string())],
        id: stage_id.clone(),
        after,
        cost: learners::estimated_cost(&job.config),
        work: Box::new(move |ctx: &StageCtx<'_>| {
            let mut recorder = recorder(rerun, &stage_id)?;
            let run = learners::train(&job, &|f| ctx.set_fraction(f), recorder.as_mut());
            // Closed on every path, so a failed stage leaves a whole recording.
            let closed = recorder.map(RerunRecorder::finish).transpose();
            let run = run?;
            closed?;
            let json = serde_json::to_string_pretty(&run)?;
            write_atomic(&job.run_dir.join("curve.json"), json.as_bytes())?;
            // Only resuming the run needed its checkpoints, which in the CarRacing study
            // hold 2 GB of rasters a run (its full profile filled a disk with them). A
            // study killed before this stage's record redoes the run from its start: the
            // same seed gives the same policy.
            if !keep_checkpoint {
                ocirl_agents::train::checkpoint::remove_checkpoints(&job.run_dir).with_context(
                    || format!("removing the checkpoints of {}", job.run_dir.display()),
                )?;
            }
            Ok(format!(
                "{} env steps, {} updates in {:.0} s",
                run.env_steps, run.updates, run.wall_s
            ))
        }),
    }
}

/// The evaluation stages: every policy on every town in every mode, each in the world it was
/// trained in (`worlds`, by policy id), recording into `rerun` if given.
fn eval_stages<'s>(
    profile: &'s Profile,
    worlds: &BTreeMap<String, WorldConfig>,
    rerun: Option<&'s Path>,
) -> Vec<Stage<'s>> {
    let mut out = Vec::new();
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
                let world = worlds.get(&policy).cloned().unwrap_or_default();
                let policy = policy.clone();
                let town = town.clone();
                let stage_id = format!("eval/{policy}/{town}/{}", mode.name());
                out.push(Stage {
                    id: stage_id.clone(),
                    kind: StageKind::Eval,
                    after,
                    outputs: vec![eval_path(&policy, &town, mode)],
                    cost: eval_cost(profile, mode, episodes),
                    work: Box::new(move |ctx: &StageCtx<'_>| {
                        let mut p = make_policy(ctx.dir, &policy)?;
                        let mut config = eval_config(profile, &town, mode, episodes)?;
                        config.env.world = world.clone();
                        let mut recorder = recorder(rerun, &stage_id)?;
                        let report = run_eval(ctx, &config, p.as_mut(), recorder.as_mut());
                        let closed = recorder.map(RerunRecorder::finish).transpose();
                        let report = report?;
                        closed?;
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
        Mode::Navigation | Mode::Lap => e.success,
        Mode::Duration => e.succeeded_at_speed(profile.eval.min_speed_kmh),
    }
}

/// The policy `id`: the autopilot, or a training run's final policy.
fn make_policy(dir: &Path, id: &str) -> Result<Box<dyn Policy>> {
    if id == AUTOPILOT {
        let p = Autopilot::new(AutopilotConfig::default()).context("building the autopilot")?;
        Ok(Box::new(p))
    } else {
        learners::load_policy(&dir.join("runs").join(id))
    }
}

/// Evaluates with per-episode progress, showing the episodes to `recorder` if any.
fn run_eval(
    ctx: &StageCtx<'_>,
    config: &EvalConfig,
    policy: &mut dyn Policy,
    recorder: Option<&mut RerunRecorder>,
) -> Result<EvalReport> {
    let mut done = 0usize;
    let n = config.episodes.max(1);
    let on_episode = |_: &ocirl_agents::eval::EpisodeRow| {
        done += 1;
        ctx.set_fraction(done as f64 / n as f64);
    };
    let report = match recorder {
        Some(r) => evaluate_observed(config, policy, on_episode, r),
        None => evaluate_with(config, policy, on_episode),
    }
    .with_context(|| format!("evaluating on {}", config.env.town))?;
    Ok(report)
}

/// Where stage `id`'s recording goes in `dir`: `train/a2c-s0` -> `DIR/train_a2c-s0.rrd`,
/// `eval/bc-s0/seed:5000/duration` -> `DIR/eval_bc-s0_seed_5000_duration.rrd` (a file name
/// of letters, digits, `-` and `_` only).
pub fn recording_path(dir: &Path, id: &str) -> PathBuf {
    dir.join(format!("{}.rrd", crate::rerun_log::slug(id)))
}

/// The recorder of stage `id` when the study records (`rerun`), else `None`.
fn recorder(rerun: Option<&Path>, id: &str) -> Result<Option<RerunRecorder>> {
    rerun
        .map(|d| RerunRecorder::to_file(&recording_path(d, id), &format!("ocirl reproduce {id}")))
        .transpose()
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

#[cfg(test)]
mod tests {
    use super::*;

    fn runs(profile: &Profile) -> Vec<TrainingRun> {
        training_runs(Path::new("out"), profile).unwrap()
    }

    #[test]
    fn runs_share_one_pretraining_per_seed_and_the_sweep_reuses_the_main_run() {
        let p = Profile::quick();
        let runs = runs(&p);
        let ids: Vec<String> = runs.iter().map(|r| r.id.to_string()).collect();
        let ids: Vec<&str> = ids.iter().map(String::as_str).collect();
        // 4 algorithms x 2 seeds, the sweep's 6 margins on seed 0 less beta = 300 (the main
        // run's default), 2 pre-trainings.
        assert_eq!(ids.len(), 8 + 5 + 2, "{ids:?}");
        assert!(!ids.contains(&"sweep-abs300-s0"), "{ids:?}");
        assert_eq!(
            sweep_run_id(&p, BetaScale::Absolute, 300.0, 0).unwrap(),
            "a2cfdoc-s0".parse().unwrap()
        );
        assert_eq!(
            sweep_run_id(&p, BetaScale::Absolute, 100.0, 0).unwrap(),
            "sweep-abs100-s0".parse().unwrap()
        );
        for r in &runs {
            let c = &r.job.config;
            let warm = c.fd.pretrained.as_ref().map(|d| d.display().to_string());
            match r.id.to_string().as_str() {
                "bc-s0" | "bc-s1" | "a2c-s0" | "a2c-s1" => {
                    assert!(warm.is_none() && r.after.is_empty(), "{}", r.id)
                }
                "pretrain-s0" | "pretrain-s1" => {
                    assert_eq!((c.algo, c.env_steps), (Algo::A2cfd, 0));
                    assert!(warm.is_none() && r.after.is_empty());
                }
                id => {
                    let seed = r.job.seed;
                    assert_eq!(r.after, vec![format!("train/pretrain-s{seed}")], "{id}");
                    assert_eq!(warm, Some(format!("out/runs/pretrain-s{seed}")), "{id}");
                    // The pre-training run has the same pre-training settings.
                    let pre = runs
                        .iter()
                        .find(|q| q.id == RunId::of_row(PRETRAINED, seed));
                    let pre = &pre.unwrap().job.config;
                    assert_eq!(pre.pretraining_view(), c.pretraining_view(), "{id}");
                }
            }
            if let RunId::Sweep {
                scale: BetaScale::FractionOfExpert,
                ..
            } = r.id
            {
                assert_eq!(c.doc.trust.alpha, p.sweep.fraction_alpha, "{}", r.id);
            }
        }
        // Other pre-training settings for one algorithm: a pre-training of its own.
        let mut q = p.clone();
        q.train
            .per_algo
            .get_mut("a2cfd")
            .unwrap()
            .push("fd.pretrain_lr=1e-4".parse().unwrap());
        let ids: Vec<String> = super::tests::runs(&q)
            .into_iter()
            .map(|r| r.id.to_string())
            .collect();
        assert!(ids.contains(&"pretrain-s0-2".to_string()), "{ids:?}");
    }

    /// A dataset fits one env spec, so a variant that changes the reward learns from
    /// demonstrations recorded under that reward (`collect-KEY` into `demos-KEY`), and its
    /// pre-training is its own; the other runs keep `collect` and `demos`.
    #[test]
    fn a_variant_with_another_reward_gets_its_own_demonstrations() {
        let dir = Path::new("out");
        let mut p = Profile::quick();
        p.variants.insert(
            "bc-crash".into(),
            super::super::profile::Variant {
                algo: Algo::Bc,
                set: vec!["env.reward.carla.collision_unit=intensity".parse().unwrap()],
                note: String::new(),
            },
        );
        p.algos.push("bc-crash".into());
        let stages = stages(dir, &p).unwrap();
        let collects: Vec<&Stage<'_>> = stages
            .iter()
            .filter(|s| s.kind == StageKind::Collect)
            .collect();
        assert_eq!(collects.len(), 2);
        assert_eq!(collects[0].id, "collect");
        assert_eq!(collects[0].outputs, [PathBuf::from("demos")]);
        let key = collects[1]
            .id
            .strip_prefix("collect-")
            .expect("collect-KEY");
        assert_eq!(key.len(), 8, "{key}");
        assert_eq!(collects[1].outputs, [PathBuf::from(format!("demos-{key}"))]);
        let after = |id: &str| &stages.iter().find(|s| s.id == id).unwrap().after;
        assert_eq!(after("train/bc-s0"), &["collect"]);
        assert_eq!(after("train/bc-crash-s1"), &[collects[1].id.clone()]);
        assert!(after("train/a2c-s0").is_empty());
        let runs = runs(&p);
        let job = |id: &str| {
            &runs
                .iter()
                .find(|r| r.id == id.parse().unwrap())
                .unwrap()
                .job
        };
        assert_eq!(job("bc-s0").demos_dir, dir.join("demos"));
        assert_eq!(
            job("bc-crash-s0").demos_dir,
            dir.join(format!("demos-{key}"))
        );
        // The key names the settings, not the order of the runs.
        let mut q = p.clone();
        q.algos.rotate_right(1);
        let ids: Vec<String> = super::stages(dir, &q)
            .unwrap()
            .into_iter()
            .filter(|s| s.kind == StageKind::Collect)
            .map(|s| s.id)
            .collect();
        assert_eq!(ids, ["collect".to_string(), collects[1].id.clone()]);
        // A profile without such a variant plans one collection, as before.
        let quick = Profile::quick();
        let plain = super::stages(dir, &quick).unwrap();
        let n = plain
            .iter()
            .filter(|s| s.kind == StageKind::Collect)
            .count();
        assert_eq!(n, 1);
    }

    /// Another control period is another dataset (a transition lasts as long as an action is
    /// held); the key of a variant that keeps the default world is what it was before the
    /// world joined it, so earlier studies' folders keep their names.
    #[test]
    fn the_control_period_names_its_own_demonstrations_and_old_keys_stay() {
        let mut env = EnvConfig::default();
        assert_eq!(demos_name(&env), "demos");
        env.reward.carla.collision_unit = ocirl_sim::reward::CollisionUnit::Intensity;
        let old_key = serde_json::to_string(&(&env.vehicle, &env.sensors, &env.reward)).unwrap();
        let crash = demos_name(&env);
        assert_eq!(
            crash,
            format!("demos-{:08x}", table1::fnv1a(&old_key) as u32)
        );
        env.world.control_dt = 0.2;
        let slow = demos_name(&env);
        assert!(
            slow.starts_with("demos-") && slow != crash,
            "{slow} vs {crash}"
        );
        let mut only_world = EnvConfig::default();
        only_world.world.control_dt = 0.2;
        assert_ne!(demos_name(&only_world), "demos");
        // The episode rules are not recorded: the collection keeps its own.
        let mut long = EnvConfig::default();
        long.episode.duration_s *= 2.0;
        assert_eq!(demos_name(&long), "demos");
        let recorded = learners::recorded_sections(&only_world);
        assert_eq!(recorded.world.control_dt, 0.2);
        assert_eq!(recorded.episode, EnvConfig::default().episode);
    }

    /// A variant trains its algorithm's config plus its own overrides, under its own run ids
    /// and table row; the pre-trained networks get a row before the first A2CfD/A2CfDoC entry.
    #[test]
    fn variants_train_their_algorithm_with_their_overrides() {
        let p = Profile::ablate();
        p.validate().unwrap();
        let rows = table_rows(&p);
        let at = |name: &str| rows.iter().position(|r| r == name).unwrap();
        assert_eq!(rows[0], AUTOPILOT);
        assert_eq!(at(PRETRAINED) + 1, at("a2cfdoc"), "{rows:?}");
        let runs = runs(&p);
        let config = |id: &str| {
            let id: RunId = id.parse().unwrap();
            &runs.iter().find(|r| r.id == id).unwrap().job.config
        };
        let (plain, varied) = (config("a2c-s1"), config("a2c-all-s1"));
        assert_eq!(varied.algo, Algo::A2c);
        assert_eq!(varied.env.episode.kind, EpisodeKind::Duration);
        assert_eq!(varied.a2c.gamma, 0.995);
        assert_eq!(
            varied.env_steps, plain.env_steps,
            "train.common still applies"
        );
        let doc = config("a2cfdoc-episodes-mean-s0");
        assert_eq!(doc.algo, Algo::A2cfdoc);
        assert!(!doc.doc.expert_stochastic);
        assert_eq!(
            doc.fd.pretrain_updates, 20_000,
            "train.per_algo.a2cfdoc still applies"
        );
        assert!(policies(&p).contains(&"pretrain-s1".to_string()));
        // Bad variants are refused, naming them.
        let mut q = Profile::quick();
        let fast = "[variants.fast]\nalgo = \"ppo\"\nset = []\n";
        let e = format!("{:#}", q.overlay_toml(fast, "fast.toml").unwrap_err());
        assert!(e.contains("variants.fast.algo"), "{e}");
        q.variants.insert(
            "fast".into(),
            super::super::profile::Variant {
                algo: Algo::A2c,
                set: vec![],
                note: String::new(),
            },
        );
        q.variants.get_mut("fast").unwrap().set = vec!["a2c.gama=1".parse().unwrap()];
        q.algos.push("fast".into());
        let e = format!("{:#}", training_runs(Path::new("out"), &q).err().unwrap());
        assert!(e.contains("variants.fast.set") && e.contains("gama"), "{e}");
        let mut r = Profile::quick();
        r.algos.push("nobody".into());
        assert!(format!("{:#}", r.validate().unwrap_err()).contains("nobody"));
    }

    /// The configs the plan builds are those the earlier string overrides made: the profile's
    /// lists replayed through `TrainConfig::set`, then a sweep run's `doc.trust.*` and a
    /// pre-training's `env_steps=0` (so stage folders and their results stay as they were).
    #[test]
    fn typed_configs_equal_the_replayed_overrides() {
        for p in [Profile::quick(), Profile::full()] {
            let replay = |algo: &str, seed: u64, more: &[String]| {
                let mut c = TrainConfig::defaults(algo.parse().unwrap());
                c.town = p.train_town.clone();
                c.seed = seed;
                let per_algo = p.train.per_algo.get(algo).cloned().unwrap_or_default();
                let lists = p.train.common.iter().chain(&per_algo).map(Override::as_str);
                for o in lists.chain(more.iter().map(String::as_str)) {
                    c.set(o).unwrap();
                }
                c.validate().unwrap();
                c
            };
            for r in runs(&p) {
                let mut c = r.job.config.clone();
                c.fd.pretrained = None;
                let (algo, seed) = (r.job.algo.name(), r.job.seed);
                let more: Vec<String> = match r.id {
                    RunId::Sweep {
                        scale: BetaScale::Absolute,
                        beta,
                        ..
                    } => vec![
                        format!("doc.trust.beta={beta}"),
                        "doc.trust.scale=absolute".into(),
                    ],
                    RunId::Sweep {
                        scale: BetaScale::FractionOfExpert,
                        beta,
                        ..
                    } => vec![
                        format!("doc.trust.beta={beta}"),
                        "doc.trust.scale=fraction_of_expert".into(),
                        format!("doc.trust.alpha={}", p.sweep.fraction_alpha),
                    ],
                    RunId::Pretrain { .. } => vec!["env_steps=0".into()],
                    RunId::Row { .. } => vec![],
                };
                assert_eq!(c, replay(algo, seed, &more), "{} {}", p.name, r.id);
            }
        }
    }

    /// The CarRacing study drives laps in its env everywhere: the demonstrations, every run
    /// (under the CNN) and every evaluation; the towns study's configs do not change.
    #[test]
    fn the_carracing_study_drives_laps_on_the_raster_everywhere() {
        let p = Profile::carracing_full();
        assert_eq!(modes(&p), [Mode::Lap]);
        assert_eq!(primary_mode(&p), Mode::Lap);
        let runs = runs(&p);
        for r in &runs {
            let c = &r.job.config;
            assert_eq!(c.env.episode.kind, EpisodeKind::Lap, "{}", r.id);
            assert_eq!(c.env.sensors.raster.as_ref().unwrap().size, 32, "{}", r.id);
            assert_eq!(c.town, "track:0..8");
            assert!(
                matches!(c.net.trunk, ocirl_agents::nets::TrunkConfig::Cnn { .. }),
                "{}",
                r.id
            );
            if r.job.algo != Algo::Bc {
                assert_eq!(
                    c.env_steps,
                    if matches!(r.id, RunId::Pretrain { .. }) {
                        0
                    } else {
                        200_000
                    }
                );
            }
        }
        let ids: Vec<String> = runs.iter().map(|r| r.id.to_string()).collect();
        let ids: Vec<&str> = ids.iter().map(String::as_str).collect();
        assert!(ids.contains(&"sweep-abs100-s0") && ids.contains(&"sweep-abs1000-s0"));
        assert!(
            !ids.contains(&"sweep-abs300-s0"),
            "beta = 300 is the main run"
        );
        let e = eval_config(&p, "track:2000..2030", Mode::Lap, 30).unwrap();
        assert_eq!(e.env.episode.kind, EpisodeKind::Lap);
        assert_eq!(e.env.town, "track:2000..2030");
        assert_eq!(e.env.sensors, runs[0].job.config.env.sensors);
        assert_eq!(e.env.reward, runs[0].job.config.env.reward);
        // The towns study's evaluation env is the sim's default with the mode's episode.
        let q = Profile::quick();
        let d = eval_config(&q, "town2", Mode::Duration, 5).unwrap();
        let mut want = EnvConfig {
            town: "town2".into(),
            ..EnvConfig::default()
        };
        want.episode.kind = EpisodeKind::Duration;
        want.episode.duration_s = q.eval.duration_s;
        assert_eq!(d.env, want);
    }

    #[test]
    fn a_bad_override_is_an_error_when_the_plan_is_made() {
        for (list, bad, needle) in [
            ("a2cfd", "fd.pretrain_updatez=5", "fd.pretrain_updatez"),
            ("a2cfd", "fd.pretrain_updates=many", "fd.pretrain_updates"),
            ("a2cfdoc", "a2c.gamma=2", "a2c.gamma"),
            ("bc", "algo=a2c", "algo"),
        ] {
            let mut p = Profile::quick();
            p.name = "mine".into();
            p.train
                .per_algo
                .get_mut(list)
                .unwrap()
                .push(bad.parse().unwrap());
            let e = format!("{:#}", stages(Path::new("out"), &p).err().unwrap());
            assert!(e.contains("profile `mine`"), "{bad}: {e}");
            assert!(e.contains(needle), "{bad}: {e}");
            assert!(training_runs(Path::new("out"), &p).is_err(), "{bad}");
        }
        let mut p = Profile::quick();
        p.train.common.push("a2c.lrr=1".parse().unwrap());
        let e = format!("{:#}", stages(Path::new("out"), &p).err().unwrap());
        assert!(
            e.contains("profile `quick`") && e.contains("`train.common`") && e.contains("a2c.lrr"),
            "{e}"
        );
    }
}
