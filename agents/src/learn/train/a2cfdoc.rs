//! A2CfDoC, Algorithm 1 of the paper: A2CfD with an Explorer and an Expert-critic network
//! and the Expert's trust region (§4.2, eq. 1-3), configured by
//! [`DocConfig`](crate::train::DocConfig). The file follows the algorithm's lines; the driver
//! ([`crate::train::driver`]) runs them: pre-training, then interaction segments, logging,
//! evaluation (the Expert's) and checkpoints.
//!
//! - **Line 1, inputs** (`A2cfdoc::new`, `Learner::start`): the replay `D^PER` holds the
//!   demonstrations; the Explorer is A2CfD's learner (envs, network, optimiser, episode
//!   window, replay), the Expert a network built from the same generator state (so equal).
//! - **Lines 2-7, pre-training**: exactly A2CfD's (`A2cfd::update`) on the
//!   Explorer's network and optimiser. The Expert equals the trained network throughout
//!   (line 6: each pre-training checkpoint stores it under both names) and takes its weights
//!   when the interaction starts (§5.4: "both explorer and expert critic networks are
//!   instantiated by the expert's driving skills").
//! - **Lines 9-12, acting**: per update, the Explorer plays `a2c.n_steps` steps in each of its
//!   `a2c.num_envs` envs, sampling its actions; the Expert does the same in its own envs, which
//!   are reset with the same seeds at every segment start (it samples too, line 11, unless
//!   `doc.expert_stochastic = false`; with `doc.common_noise` from the Explorer's noise).
//! - **Lines 14-17, the Explorer's update**: its transitions go into the replay (line 14;
//!   demonstrations stay, self-generated ones are replaced per `per.replacement`; the Expert's
//!   only with `doc.store_expert_transitions`); one gradient step on A2CfD's loss
//!   (`fd.onpolicy_coef` times the on-policy n-step loss plus the loss of a replayed
//!   mini-batch, `lambda_E` on demonstrations only), its gradients **value-clipped** at
//!   `eps = alpha / beta` (eq. 2; [`clip_grad_value`](crate::train::optim::Optimizer::clip_grad_value))
//!   instead of A2C's norm clip
//!   (the fraction of components it changed is logged as `clip_fraction`). The Expert never
//!   learns.
//! - **Lines 13 and 18, the trust region**: every env step of the update, in time-major order
//!   (step `t` of env 0, env 1, ...), goes to [`TrustRegion::record`] with both agents'
//!   per-step rewards (env units) and whether each one's episode ended; a segment's last step
//!   counts as an episode end for both, since every episode is truncated there. A window that
//!   ends within the update's steps is decided after the gradient step: on accept the Expert
//!   takes the Explorer's weights ([`copy_weights`], batch-norm statistics included); on
//!   reject the Expert keeps its own, and with `doc.trust.rollback_on_reject` the Explorer is
//!   reset to the Expert's weights **and its RMSprop state is zeroed** (the moments describe
//!   the discarded trajectory's gradients). Every check is appended to `checks.csv` and to
//!   [`TrainSummary::trust_checks`](crate::train::TrainSummary); its `step` is the Explorer's
//!   env steps in the interaction phase at the window's end.
//!
//! `env_steps` counts the Explorer's steps; the Expert plays as many again. Metrics rows come
//! in pairs, series `explorer` (with the loss terms) then `expert`; the periodic evaluation is
//! the Expert's (on the `expert` row), and the final policy is the Expert network. A
//! checkpoint holds both networks, the Explorer's optimiser, the replay, both episode windows,
//! the trust region's state (mid-window sums included) and every check, so `--resume`
//! continues bit-identically.

use std::path::{Path, PathBuf};

use crate::dataset::Dataset;
use crate::eval::{EpisodeObserver, evaluate_observed};
use crate::nets::copy_weights;
use crate::train::a2c::rmsprop;
use crate::train::a2cfd::{self, A2cfd};
use crate::train::checkpoint::{CHECKS_FILE, EXPERT_FILE, Loader, NET_FILE, Saver, State};
use crate::train::driver::{
    Counters, Eval, Labelled, Learner, Losses, Net, Plan, Step, Terms, Update, row, run_eval_config,
};
use crate::train::metrics::{EpisodeWindow, MetricsRow, write_atomic};
use crate::train::policy::{BorrowedPolicy, obs_shape};
use crate::train::rollout::{Rollouts, Segment, draw_noise};
use crate::train::{Phase, TrainConfig, TrainError, TrustCheckRow};
use crate::trust::{TrustCheck, TrustDecision, TrustRegion};

/// A2CfDoC's learner.
pub(crate) struct A2cfdoc<'a> {
    config: &'a TrainConfig,
    /// The run directory (for `checks.csv`).
    run_dir: PathBuf,
    /// The Explorer: A2CfD's learner (envs, network, optimiser, episode window, replay); the
    /// Expert has no optimiser.
    explorer: A2cfd<'a>,
    expert_envs: Rollouts,
    expert: Net,
    expert_window: EpisodeWindow,
    trust: TrustRegion,
    checks: Vec<TrustCheckRow>,
    /// Whether the interaction has started (the Expert is its own network).
    interacting: bool,
}

impl<'a> A2cfdoc<'a> {
    /// Line 1: the inputs of a run writing into `run_dir`.
    pub fn new(
        config: &'a TrainConfig,
        demos: &'a Dataset,
        run_dir: PathBuf,
    ) -> Result<Self, TrainError> {
        let explorer = A2cfd::new(config, demos)?;
        let expert_envs = Rollouts::of(config)?;
        let expert = Net::seeded(obs_shape(expert_envs.env()), config)?;
        let trust = TrustRegion::new(config.doc.trust.clone())
            .map_err(|e| TrainError::Config(format!("doc.{e}")))?;
        Ok(A2cfdoc {
            config,
            run_dir,
            explorer,
            expert_envs,
            expert,
            expert_window: EpisodeWindow::new(config.log.window_episodes),
            trust,
            checks: Vec::new(),
            interacting: false,
        })
    }
}

impl Learner for A2cfdoc<'_> {
    /// Line 2: `k` pre-training updates; line 8: the interaction updates of the budget.
    fn plan(&self) -> Plan {
        self.explorer.plan()
    }

    /// A2CfD's learning rates; line 8: both agents start the interaction from the pre-trained
    /// network.
    fn begin_stage(&mut self, phase: Phase) -> Result<(), TrainError> {
        self.explorer.begin_stage(phase)?;
        if phase == Phase::Train && !self.interacting {
            copy_weights(&mut self.expert.vs, &self.explorer.a2c.net.vs)?;
            self.interacting = true;
        }
        Ok(())
    }

    /// Both agents' envs start the segment's episodes from the same seeds.
    fn begin_segment(&mut self, env_seed: u64) -> Result<(), TrainError> {
        self.explorer.a2c.envs.reset(env_seed)?;
        self.expert_envs.reset(env_seed)
    }

    fn update(&mut self, mut u: Update<'_>) -> Result<Step, TrainError> {
        if u.phase == Phase::Pretrain {
            // Lines 2-7: A2CfD's pre-training update.
            return self.explorer.update(u);
        }
        // Lines 9-18.
        let (seg, expert_seg, mut terms) = self.interact(&mut u)?;
        let expert_reward = expert_seg.reward_per_step();
        terms.push(("expert_reward_per_step".into(), expert_reward));
        let observer = u.observer.take();
        let (accepted, rejected) =
            self.trust_region(&seg, &expert_seg, u.ends_segment, observer)?;
        terms.push(("trust_accepted".into(), accepted as f64));
        terms.push(("trust_rejected".into(), rejected as f64));
        Ok(Step::played(&seg, terms))
    }

    /// In pre-training the trained network's row; then the `explorer` row (with the loss
    /// means) and the `expert` row.
    fn rows(
        &self,
        c: &Counters,
        mut losses: Losses,
        eval: Eval,
    ) -> Result<Vec<MetricsRow>, TrainError> {
        if !self.interacting {
            return self.explorer.rows(c, losses, eval);
        }
        losses.insert("clip_value".into(), self.trust.clip_value());
        let explorer = row(
            c,
            "explorer",
            &self.explorer.a2c.window,
            &self.explorer.a2c.net,
            losses,
        );
        let (accepted, rejected) = (self.trust.accepted() as f64, self.trust.rejected() as f64);
        let totals = Losses::from([
            ("trust_accepted_total".into(), accepted),
            ("trust_rejected_total".into(), rejected),
        ]);
        let expert = row(c, "expert", &self.expert_window, &self.expert, totals);
        Ok(vec![explorer, expert])
    }

    fn evaluated(&self) -> &Net {
        if self.interacting {
            &self.expert
        } else {
            &self.explorer.a2c.net
        }
    }

    fn curve_series(&self) -> &'static str {
        if self.interacting { "expert" } else { "policy" }
    }

    fn trust_checks(&self) -> Vec<TrustCheckRow> {
        self.checks.clone()
    }

    fn env(&self) -> &ocirl_sim::Env {
        self.explorer.a2c.envs.env()
    }

    fn start(&mut self) -> Result<Option<(State, PathBuf)>, TrainError> {
        let (config, demos) = (self.config, self.explorer.demos);
        let start = a2cfd::start(self, |l| &mut l.explorer.replay, config, demos)?;
        if start.is_none() {
            write_checks(&self.run_dir, &self.checks)?;
        }
        Ok(start)
    }

    /// Takes over a checkpoint of this run, or of A2CfD's pre-training (`fd.pretrained`: no
    /// Expert, no trust region, no checks).
    fn load(&mut self, ck: &Loader<'_>) -> Result<(), TrainError> {
        ck.net(NET_FILE, &mut self.explorer.a2c.net)?;
        if ck.has(EXPERT_FILE) {
            ck.net(EXPERT_FILE, &mut self.expert)?;
        }
        ck.optim(&mut self.explorer.a2c.opt)?;
        ck.window("explorer", &mut self.explorer.a2c.window);
        ck.window("expert", &mut self.expert_window);
        if let Some(v) = &ck.state.trust {
            self.trust = serde_json::from_value(v.clone())
                .map_err(|e| ck.corrupt(format!("trust region state: {e}")))?;
            if self.trust.config() != &self.config.doc.trust {
                let why = "the trust region's config is not the run's doc.trust";
                return Err(ck.corrupt(why.into()));
            }
            self.interacting = true;
        }
        self.checks = ck.state.checks.clone();
        self.explorer.replay = ck.replay(self.config, self.explorer.a2c.envs.dim())?;
        self.explorer.replay.label_demos(self.explorer.demos)?;
        write_checks(&self.run_dir, &self.checks)
    }

    fn save(&self, ck: &mut Saver<'_>) -> Result<(), TrainError> {
        ck.net(NET_FILE, &self.explorer.a2c.net)?;
        // Line 6: in pre-training the Expert is the trained network.
        ck.net(EXPERT_FILE, self.evaluated())?;
        ck.optim(&self.explorer.a2c.opt)?;
        ck.replay(&self.explorer.replay)?;
        if self.interacting {
            ck.window("explorer", &self.explorer.a2c.window);
            ck.window("expert", &self.expert_window);
            ck.state.trust =
                Some(serde_json::to_value(&self.trust).expect("a trust region serialises"));
            ck.state.checks = self.checks.clone();
        }
        Ok(())
    }
}

impl A2cfdoc<'_> {
    /// Lines 9-12: the Explorer and the Expert act, each in its own envs, at the same time on
    /// two threads (they share nothing). Their action noise is drawn first, the Explorer's then
    /// the Expert's (or the Explorer's again with `doc.common_noise`), as one thread acting in
    /// turn would draw it, so the segments do not depend on the threads.
    fn act(&mut self, u: &mut Update<'_>) -> Result<(Segment, Segment), TrainError> {
        let config = self.config;
        let explorer_noise = self.explorer.a2c.noise(u.rng);
        let (t, b) = (config.a2c.n_steps, config.a2c.num_envs);
        let doc = &config.doc;
        let expert_noise = match (doc.expert_stochastic, doc.common_noise) {
            (false, _) => None,
            (true, true) => explorer_noise.clone(),
            (true, false) => Some(draw_noise(u.rng, t, b)),
        };
        let explorer = &mut self.explorer.a2c;
        let (expert, expert_envs) = (&mut self.expert, &mut self.expert_envs);
        let expert_window = &mut self.expert_window;
        std::thread::scope(|scope| {
            let expert_run = scope.spawn(move || {
                // libtorch's intra-op thread count is per thread under OpenMP: a new thread
                // would use every core (and contend with the Explorer's thread).
                tch::set_num_threads(config.torch_threads as i32);
                expert_envs.play(&expert.net, expert_noise.as_deref(), config, expert_window)
            });
            let seg = explorer.play_with(explorer_noise.as_deref());
            let expert_seg = expert_run
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
            Ok((seg?, expert_seg?))
        })
    }

    /// Lines 9-17: both agents act (`act`), the Explorer learns.
    fn interact(&mut self, u: &mut Update<'_>) -> Result<(Segment, Segment, Terms), TrainError> {
        let config = self.config;
        let (seg, expert_seg) = self.act(u)?;
        // Lines 14-16: the Explorer's transitions go into the replay (the Expert's too with
        // `doc.store_expert_transitions`), a mini-batch is sampled, and the loss is A2CfD's.
        let stored: &[&Segment] = if config.doc.store_expert_transitions {
            &[&seg, &expert_seg]
        } else {
            &[&seg]
        };
        let (total, mut terms) = self.explorer.loss(&seg, stored, u, "the Explorer's loss")?;
        // Line 17: a gradient step with value-clipped gradients (eq. 2).
        let ex = &mut self.explorer.a2c;
        ex.opt.zero_grad();
        crate::train::optim::backward(&total);
        let norm = ex.opt.grad_norm();
        let eps = self.trust.clip_value();
        crate::trust::check_clip_value(eps)
            .map_err(|e| TrainError::Config(format!("doc.trust: {e}")))?;
        let clipped = ex.opt.clip_grad_value(eps);
        terms.push(("grad_norm".into(), norm));
        terms.push(("grad_norm_clipped".into(), ex.opt.grad_norm()));
        // How often eq. 2's clip binds: the fraction of gradient components it changed.
        terms.push(("clip_fraction".into(), clipped));
        ex.set_interaction_lr(u.env_steps);
        ex.opt.step();
        self.explorer.replay.commit_priorities()?;
        Ok((seg, expert_seg, terms))
    }

    /// Lines 13 and 18: feeds the update's steps to the trust region and acts on every
    /// decision; returns the numbers of accepted and rejected checks.
    fn trust_region(
        &mut self,
        seg: &Segment,
        expert_seg: &Segment,
        segment_ends: bool,
        mut observer: Option<&mut dyn EpisodeObserver>,
    ) -> Result<(u64, u64), TrainError> {
        let (mut accepted, mut rejected) = (0, 0);
        for t in 0..seg.t {
            let cut = segment_ends && t + 1 == seg.t;
            for b in 0..seg.b {
                let i = t * seg.b + b;
                let decision = self.trust.record(
                    f64::from(seg.raw_rewards[i]),
                    f64::from(expert_seg.raw_rewards[i]),
                    cut || seg.ended(t, b),
                    cut || expert_seg.ended(t, b),
                );
                // Before the weights move: the observer sees the two networks the check
                // compared drive the same episode.
                if let (
                    Some(obs),
                    TrustDecision::Accept(c) | TrustDecision::Reject { check: c, .. },
                ) = (observer.as_deref_mut(), &decision)
                {
                    self.twin_drives(obs, &check_row(c))?;
                }
                match decision {
                    TrustDecision::Continue => continue,
                    TrustDecision::Accept(c) => {
                        copy_weights(&mut self.expert.vs, &self.explorer.a2c.net.vs)?;
                        self.checks.push(check_row(&c));
                        accepted += 1;
                    }
                    TrustDecision::Reject { check, rollback } => {
                        if rollback {
                            copy_weights(&mut self.explorer.a2c.net.vs, &self.expert.vs)?;
                            self.explorer.a2c.opt = rmsprop(&self.explorer.a2c.net, self.config);
                        }
                        self.checks.push(check_row(&check));
                        rejected += 1;
                    }
                }
            }
        }
        if accepted + rejected > 0 {
            write_checks(&self.run_dir, &self.checks)?;
        }
        Ok((accepted, rejected))
    }

    /// The Explorer and the Expert each drive the same episode (the run's evaluation town,
    /// `log.eval_seed`, a navigation route: the same one at every check, so that checks
    /// compare), shown to `observer` as `trust_NNNN_explorer_...` and `trust_NNNN_expert_...`,
    /// then the check itself. Evaluation envs and no training randomness: the run's results do
    /// not change.
    fn twin_drives(
        &self,
        observer: &mut dyn EpisodeObserver,
        check: &TrustCheckRow,
    ) -> Result<(), TrainError> {
        let mut eval = run_eval_config(self.config, 1);
        eval.tasks = vec![ocirl_towns::RouteKind::Navigation];
        let spec = crate::train::env_spec(self.explorer.a2c.envs.env());
        let n = self.checks.len();
        for (agent, net) in [
            ("explorer", &self.explorer.a2c.net),
            ("expert", &self.expert),
        ] {
            let mut policy = BorrowedPolicy {
                net: &net.net,
                spec: &spec,
            };
            let mut labelled = Labelled {
                inner: &mut *observer,
                prefix: format!("trust_{n:04}_{agent}"),
            };
            evaluate_observed(&eval, &mut policy, |_| {}, &mut labelled)?;
        }
        observer.trust_check(check);
        Ok(())
    }
}

/// `checks.csv`: header `step,r_explorer,r_expert,threshold,accepted`, one line per check.
pub fn checks_csv(checks: &[TrustCheckRow]) -> String {
    use crate::csvio::Plain;
    /// A line: the fields of [`TrustCheckRow`] (destructured whole below, so that a new field
    /// cannot be missed), floats printed as `{}`.
    #[derive(serde::Serialize)]
    struct Line {
        step: u64,
        r_explorer: Plain,
        r_expert: Plain,
        threshold: Plain,
        accepted: bool,
    }
    let line = |c: &TrustCheckRow| {
        let TrustCheckRow {
            step,
            r_explorer,
            r_expert,
            threshold,
            accepted,
        } = *c;
        Line {
            step,
            r_explorer: Plain(Some(r_explorer)),
            r_expert: Plain(Some(r_expert)),
            threshold: Plain(Some(threshold)),
            accepted,
        }
    };
    let lines: Vec<Line> = checks.iter().map(line).collect();
    crate::csvio::table(&line(&TrustCheckRow::default()), &lines)
}

/// Rewrites `checks.csv` of `dir` atomically (checks come every tau steps: rewriting is cheap,
/// and a resumed run's file is exactly its checkpoint's checks).
fn write_checks(dir: &Path, checks: &[TrustCheckRow]) -> Result<(), TrainError> {
    write_atomic(&dir.join(CHECKS_FILE), checks_csv(checks).as_bytes())
}

fn check_row(c: &TrustCheck) -> TrustCheckRow {
    TrustCheckRow {
        step: c.step,
        r_explorer: c.r_explorer,
        r_expert: c.r_expert,
        threshold: c.threshold,
        accepted: c.accepted,
    }
}
