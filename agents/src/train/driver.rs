//! The training loop every learner runs in: stages and segments, seeding, the logging and
//! evaluation cadence, checkpoints, resume and stopping. A learner (`Learner`: BC, A2C,
//! A2CfD, A2CfDoC) brings only its algorithm: its update, its state to save and load, and its
//! metric rows.
//!
//! # The loop
//!
//! A run is a list of stages (`Schedule`): A2CfD's and A2CfDoC's pre-training
//! ([`Phase::Pretrain`], `fd.pretrain_updates` updates), then training ([`Phase::Train`]: the
//! interaction updates of the env-step budget, or BC's `bc.updates`). A stage runs in segments
//! of `log.checkpoint_every_updates` updates counted from its start (its last one may be
//! shorter):
//!
//! - a training segment starts with `Learner::begin_segment`: every env is reset with the
//!   seeds of the segment number (so every episode of the run is a function of the seed and the
//!   segment, also after a resume);
//! - each update is `Learner::update`; every `log.every_updates` updates (counted over the
//!   run) the learner's rows (`Learner::rows`) are logged with the loss terms averaged since
//!   the previous rows, the throughput on the first and the progress callback given the last;
//! - a segment ends with the rows, carrying on the last one the evaluation of
//!   `Learner::evaluated` every `log.eval_every_checkpoints` training segments and at the end
//!   of each stage, then a checkpoint; with `stop_after_updates` the run stops there once past
//!   it.
//!
//! Pre-training's segments are checkpoint intervals only: they are not counted (the first
//! interaction segment is segment 0) and pre-training is evaluated once, at its end. A run
//! starts from a resumed checkpoint, from the checkpoint a learner starts from
//! (`Learner::start`, A2CfD's `fd.pretrained`), or fresh: networks from libtorch's
//! generator seeded with the run seed (`Net::seeded`), the run's `ChaCha8Rng` from the seed.
//! The final policy is `Learner::evaluated` at the end of the last stage.

use std::collections::BTreeMap;
use std::path::PathBuf;

use ocirl_sim::seed::{self, Purpose};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

use crate::dataset::EnvSpec;
use crate::eval::{EpisodeObserver, EvalConfig, evaluate, evaluate_observed};
use crate::nets::{ActorCritic, ObsShape};
use crate::train::checkpoint::{Loader, RunDir, STATE_FORMAT, Saver, State};
use crate::train::metrics::{EpisodeWindow, LossMeans, MetricsFiles, MetricsRow};
use crate::train::policy::{
    BorrowedPolicy, POLICY_FILE, POLICY_FORMAT, PolicyFile, env_spec, obs_shape,
};
use crate::train::rollout::Segment;
use crate::train::{
    Phase, TrainConfig, TrainError, TrainOptions, TrainProgress, TrainSummary, torch_generator,
};
use crate::trust::TrustCheck;

/// A network with its variable store.
pub(crate) struct Net {
    pub vs: VarStore,
    pub net: ActorCritic,
}

impl Net {
    /// Builds the network of `config` for `shape` from libtorch's generator seeded with the
    /// run seed, while holding the generator ([`torch_generator`]), so that concurrent
    /// trainings initialise deterministically.
    pub fn seeded(shape: ObsShape, config: &TrainConfig) -> Result<Self, TrainError> {
        let _generator = torch_generator();
        tch::manual_seed(config.seed as i64);
        let vs = VarStore::new(Device::Cpu);
        let net = ActorCritic::new(&vs.root(), shape, &config.net)?;
        Ok(Net { vs, net })
    }

    /// The mean of the state-independent log-std (logged).
    pub fn log_std(&self) -> f64 {
        self.vs.variables()["actor.log_std"]
            .mean(Kind::Double)
            .double_value(&[])
    }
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

/// Counters of a run.
#[derive(Debug, Clone, Default)]
pub(crate) struct Counters {
    pub phase: Phase,
    pub updates: u64,
    pub env_steps: u64,
    /// Training segments finished.
    pub segment: u64,
}

/// A learner's run: its stages (phase and number of updates) in order, and the env-step
/// budget reported with progress (0 for BC).
pub(crate) struct Schedule {
    pub stages: Vec<(Phase, u64)>,
    pub env_steps: u64,
}

/// One update's loss terms, by name.
pub(crate) type Terms = Vec<(String, f64)>;

/// Loss terms averaged over the updates since the previous rows.
pub(crate) type Losses = BTreeMap<String, f64>;

/// A periodic evaluation: success rate and mean return.
pub(crate) type Eval = Option<(f64, f64)>;

/// An update the driver asks a learner for.
pub(crate) struct Update<'r> {
    pub phase: Phase,
    /// Its number, counted from 0 over the run.
    pub number: u64,
    /// Env steps of the run before it (the interaction's; pre-training takes none).
    pub env_steps: u64,
    /// Whether it is its segment's last.
    pub ends_segment: bool,
    /// The run's generator.
    pub rng: &'r mut ChaCha8Rng,
    /// The run's observer, if any (A2CfDoC shows it its agents' drives at a trust check).
    pub observer: Option<&'r mut dyn EpisodeObserver>,
}

/// What one update did: its loss terms (averaged into the next rows) and its env steps.
pub(crate) struct Step {
    pub terms: Terms,
    pub env_steps: u64,
}

impl Step {
    /// An update without env steps (pre-training, BC).
    pub fn offline(terms: Terms) -> Self {
        Step {
            terms,
            env_steps: 0,
        }
    }

    /// An update that played `seg`: its env steps, and its mean reward per step as the term
    /// `reward_per_step`.
    pub fn played(seg: &Segment, mut terms: Terms) -> Self {
        terms.push(("reward_per_step".into(), seg.reward_per_step()));
        Step {
            terms,
            env_steps: seg.steps(),
        }
    }
}

/// One algorithm, as the driver runs it (see the [module documentation](self)).
pub(crate) trait Learner {
    /// The run's stages.
    fn schedule(&self) -> Schedule;

    /// The training env (for the run's env spec and observation shape).
    fn env(&self) -> &ocirl_sim::Env;

    /// A fresh run's start: prepares it from scratch (`None`), or loads the checkpoint of
    /// another run it starts from and hands it back (its counters, generator and rows go on).
    fn start(&mut self) -> Result<Option<(State, PathBuf)>, TrainError> {
        Ok(None)
    }

    /// Takes over a checkpoint.
    fn load(&mut self, ck: &Loader<'_>) -> Result<(), TrainError>;

    /// Saves into a checkpoint.
    fn save(&self, ck: &mut Saver<'_>) -> Result<(), TrainError>;

    /// A stage starts (or continues after a resume); the last stage always starts, also when
    /// it has no updates left. By default nothing changes (a one-agent learner sets its
    /// stage's learning rate: [`OneAgent`](crate::train::agent::OneAgent)).
    fn begin_stage(&mut self, phase: Phase) -> Result<(), TrainError> {
        let _ = phase;
        Ok(())
    }

    /// A training segment starts: env `i` is reset with
    /// [`ocirl_sim::episode_seed`]`(env_seed, i, 0)`. By default nothing is played (BC).
    fn begin_segment(&mut self, env_seed: u64) -> Result<(), TrainError> {
        let _ = env_seed;
        Ok(())
    }

    /// One update.
    fn update(&mut self, u: Update<'_>) -> Result<Step, TrainError>;

    /// The metrics rows at the counters `c`: `losses` go on the first; `eval` (the periodic
    /// evaluation, when made at these rows) is set on the last by the driver.
    fn rows(&self, c: &Counters, losses: Losses, eval: Eval)
    -> Result<Vec<MetricsRow>, TrainError>;

    /// The network that is evaluated and, at the end, written as the final policy.
    fn evaluated(&self) -> &Net;

    /// The series of the learning curve.
    fn curve_series(&self) -> &'static str {
        "policy"
    }

    /// A2CfDoC's trust-region checks.
    fn trust_checks(&self) -> Vec<TrustCheck> {
        Vec::new()
    }
}

/// A metrics row of `series` at `c`, with `window`'s episode columns, `losses` and `net`'s
/// log-std.
pub(crate) fn row(
    c: &Counters,
    series: &str,
    window: &EpisodeWindow,
    net: &Net,
    mut losses: Losses,
) -> MetricsRow {
    losses.insert("log_std".into(), net.log_std());
    MetricsRow {
        env_steps: c.env_steps,
        updates: c.updates,
        phase: c.phase,
        series: series.to_owned(),
        episodes: window.total,
        episode_return: window.mean_return(),
        success_rate: window.success_rate(),
        losses,
        ..MetricsRow::default()
    }
}

/// What the driver needs from [`train`](crate::train::train).
pub(crate) struct Context<'a, 'b> {
    pub config: &'a TrainConfig,
    pub run: &'a mut RunDir,
    pub options: TrainOptions<'b>,
}

/// Runs (or continues) `learner` in `ctx`'s run directory (see the
/// [module documentation](self)); the summary's `wall_s` is left to the caller.
pub(crate) fn run(
    ctx: &mut Context<'_, '_>,
    learner: &mut impl Learner,
) -> Result<TrainSummary, TrainError> {
    let config = ctx.config;
    let schedule = learner.schedule();
    let mut driver = Driver {
        spec: env_spec(learner.env()),
        shape: obs_shape(learner.env()),
        c: Counters {
            phase: schedule.stages[0].0,
            ..Counters::default()
        },
        rng: ChaCha8Rng::seed_from_u64(seed::derive(config.seed, Purpose::RunRng, 0)),
        totals: (
            schedule.env_steps,
            schedule.stages.iter().map(|s| s.1).sum(),
        ),
        ctx,
        learner,
    };
    if let Some((st, dir)) = driver.ctx.run.resume_from.take() {
        let ck = Loader::new(&dir, &st);
        driver.restore(&ck)?;
        driver.learner.load(&ck)?;
    } else if let Some((st, dir)) = driver.learner.start()? {
        driver.restore(&Loader::new(&dir, &st))?;
        driver.ctx.run.metrics = MetricsFiles::create(&driver.ctx.run.path, st.rows)?;
    }
    let mut start = 0;
    for (i, &(phase, updates)) in schedule.stages.iter().enumerate() {
        let end = start + updates;
        if (driver.c.updates < end || i + 1 == schedule.stages.len())
            && driver.stage(phase, start, end)?
        {
            return Ok(driver.summary(false));
        }
        start = end;
    }
    driver.write_policy()?;
    Ok(driver.summary(true))
}

/// A run in progress.
struct Driver<'r, 'a, 'b, L> {
    ctx: &'r mut Context<'a, 'b>,
    learner: &'r mut L,
    spec: EnvSpec,
    shape: ObsShape,
    c: Counters,
    rng: ChaCha8Rng,
    /// The env-step budget and the run's updates, for progress.
    totals: (u64, u64),
}

impl<L: Learner> Driver<'_, '_, '_, L> {
    /// Counters and generator from a checkpoint.
    fn restore(&mut self, ck: &Loader<'_>) -> Result<(), TrainError> {
        self.rng = ck.rng()?;
        self.c = Counters {
            phase: ck.state.phase,
            updates: ck.state.updates,
            env_steps: ck.state.env_steps,
            segment: ck.state.segment,
        };
        Ok(())
    }

    /// Runs (or continues) the stage of updates `start..end`; `true` when stopped by
    /// `stop_after_updates`.
    fn stage(&mut self, phase: Phase, start: u64, end: u64) -> Result<bool, TrainError> {
        let config = self.ctx.config;
        let per_segment = config.log.checkpoint_every_updates;
        let training = phase == Phase::Train;
        self.c.phase = phase;
        self.learner.begin_stage(phase)?;
        let mut losses = LossMeans::default();
        let mut rates = Rates::new(&self.c);
        while self.c.updates < end {
            if training {
                let seed = seed::derive(config.seed, Purpose::Segment, self.c.segment);
                self.learner.begin_segment(seed)?;
            }
            let segment_end =
                (start + ((self.c.updates - start) / per_segment + 1) * per_segment).min(end);
            while self.c.updates < segment_end {
                let ends_segment = self.c.updates + 1 == segment_end;
                let step = self.learner.update(Update {
                    phase,
                    number: self.c.updates,
                    env_steps: self.c.env_steps,
                    ends_segment,
                    rng: &mut self.rng,
                    observer: self
                        .ctx
                        .options
                        .observer
                        .as_deref_mut()
                        .map(|o| o as &mut dyn EpisodeObserver),
                })?;
                losses.add(&step.terms);
                self.c.updates += 1;
                self.c.env_steps += step.env_steps;
                if self.c.updates.is_multiple_of(config.log.every_updates) && !ends_segment {
                    self.log(&mut losses, &mut rates, None)?;
                }
            }
            if training {
                self.c.segment += 1;
            }
            let every = config.log.eval_every_checkpoints;
            let eval = if self.c.updates == end
                || (training && every > 0 && self.c.segment.is_multiple_of(every))
            {
                self.evaluate()?
            } else {
                None
            };
            self.log(&mut losses, &mut rates, eval)?;
            self.checkpoint()?;
            if self.c.updates < self.totals.1
                && self
                    .ctx
                    .options
                    .stop_after_updates
                    .is_some_and(|s| self.c.updates >= s)
            {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Logs the learner's rows and reports progress.
    fn log(
        &mut self,
        losses: &mut LossMeans,
        rates: &mut Rates,
        eval: Eval,
    ) -> Result<(), TrainError> {
        let mut rows = self.learner.rows(&self.c, losses.take(), eval)?;
        rates.fill(&self.c, &mut rows);
        let last = rows.last_mut().expect("a learner logs a row");
        if let Some((sr, ret)) = eval {
            last.eval_success_rate = Some(sr);
            last.eval_return = Some(ret);
        }
        let p = TrainProgress {
            phase: last.phase,
            env_steps: last.env_steps,
            total_env_steps: self.totals.0,
            updates: last.updates,
            total_updates: self.totals.1,
            mean_return: last.episode_return.or(last.eval_return),
            success_rate: last.success_rate.or(last.eval_success_rate),
            rows: rows.clone(),
        };
        for r in rows {
            self.ctx.run.metrics.push(r)?;
        }
        if let Some(f) = self.ctx.options.progress.as_mut() {
            f(&p);
        }
        Ok(())
    }

    /// The periodic evaluation of [`Learner::evaluated`]: `(success rate, mean return)`, or
    /// `None` when disabled, showing every episode to the observer (labelled with the update
    /// count) when there is one.
    fn evaluate(&mut self) -> Result<Eval, TrainError> {
        let config = self.ctx.config;
        if config.log.eval_episodes == 0 {
            return Ok(None);
        }
        let eval = run_eval_config(config, config.log.eval_episodes);
        let mut policy = BorrowedPolicy {
            net: &self.learner.evaluated().net,
            spec: &self.spec,
        };
        let report = match self.ctx.options.observer.as_mut() {
            None => evaluate(&eval, &mut policy)?,
            Some(inner) => {
                let mut labelled = Labelled {
                    inner: &mut **inner,
                    prefix: format!("u{:08}", self.c.updates),
                };
                evaluate_observed(&eval, &mut policy, |_| {}, &mut labelled)?
            }
        };
        Ok(Some((report.success_rate, report.mean_reward)))
    }

    /// Writes a checkpoint at the counters.
    fn checkpoint(&mut self) -> Result<(), TrainError> {
        let state = State {
            format: STATE_FORMAT.into(),
            algo: self.ctx.config.algo,
            phase: self.c.phase,
            updates: self.c.updates,
            env_steps: self.c.env_steps,
            segment: self.c.segment,
            rng: crate::train::checkpoint::RngState::of(&self.rng),
            ..State::default()
        };
        let learner = &*self.learner;
        self.ctx.run.save_checkpoint(state, |ck| learner.save(ck))
    }

    /// Writes the final policy into the run directory.
    fn write_policy(&self) -> Result<(), TrainError> {
        let config = self.ctx.config;
        let file = PolicyFile {
            format: POLICY_FORMAT.into(),
            format_version: 1,
            ocirl_version: env!("CARGO_PKG_VERSION").into(),
            algo: config.algo,
            town: config.town.clone(),
            net: config.net.clone(),
            obs_shape: self.shape,
            env_spec: self.spec.clone(),
            updates: self.c.updates,
            env_steps: self.c.env_steps,
        };
        crate::train::policy::save_policy(&self.ctx.run.path, &self.learner.evaluated().vs, &file)
    }

    fn summary(&self, finished: bool) -> TrainSummary {
        TrainSummary {
            policy_path: self.ctx.run.path.join(POLICY_FILE),
            finished,
            curve: self.ctx.run.metrics.curve(self.learner.curve_series()),
            trust_checks: self.learner.trust_checks(),
            env_steps: self.c.env_steps,
            updates: self.c.updates,
            wall_s: 0.0,
        }
    }
}

/// The evaluation a run makes of its own networks: `episodes` on its town from `log.eval_seed`,
/// in its env (the periodic evaluations; A2CfDoC's twin drives).
pub(crate) fn run_eval_config(config: &TrainConfig, episodes: usize) -> EvalConfig {
    let mut eval = EvalConfig::new(&config.town, episodes, config.log.eval_seed);
    eval.env = config.env_config();
    eval
}

/// Prefixes episode labels (with the update count: every periodic evaluation drives the same
/// held-out episodes, whose own labels would repeat within a run; with the trust check and
/// the agent for A2CfDoC's twin drives).
pub(crate) struct Labelled<'a> {
    pub inner: &'a mut dyn EpisodeObserver,
    /// Put before each episode's label, with a `_`.
    pub prefix: String,
}

impl EpisodeObserver for Labelled<'_> {
    fn begin_episode(&mut self, label: &str, env: &ocirl_sim::Env) {
        self.inner
            .begin_episode(&format!("{}_{label}", self.prefix), env);
    }

    fn step(&mut self, env: &ocirl_sim::Env, action: &ocirl_sim::Action, step: &ocirl_sim::Step) {
        self.inner.step(env, action, step);
    }

    fn end_episode(&mut self, row: &crate::eval::EpisodeRow) {
        self.inner.end_episode(row);
    }

    fn trust_check(&mut self, check: &TrustCheck) {
        self.inner.trust_check(check);
    }
}

/// Throughput since the last row.
struct Rates {
    at: std::time::Instant,
    steps: u64,
    updates: u64,
}

impl Rates {
    fn new(c: &Counters) -> Self {
        Rates {
            at: std::time::Instant::now(),
            steps: c.env_steps,
            updates: c.updates,
        }
    }

    /// Fills the rate columns of `rows` and restarts.
    fn fill(&mut self, c: &Counters, rows: &mut [MetricsRow]) {
        let dt = self.at.elapsed().as_secs_f64().max(1e-9);
        let env_steps_per_s =
            (c.env_steps > self.steps).then(|| (c.env_steps - self.steps) as f64 / dt);
        let updates_per_s =
            (c.updates > self.updates).then(|| (c.updates - self.updates) as f64 / dt);
        for r in rows {
            (r.env_steps_per_s, r.updates_per_s) = (env_steps_per_s, updates_per_s);
        }
        *self = Rates::new(c);
    }
}
