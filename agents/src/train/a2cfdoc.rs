//! A2CfDoC, Algorithm 1 of the paper: A2CfD with an Explorer and an Expert-critic network
//! and the Expert's trust region (§4.2, eq. 1-3), configured by
//! [`DocConfig`](crate::train::DocConfig). The file follows the algorithm's lines; the driver
//! ([`crate::train::driver`]) runs them: pre-training, then interaction segments, logging,
//! evaluation (the Expert's) and checkpoints.
//!
//! - **Line 1, inputs** (`A2cfdoc::new`, `Learner::start`): the replay `D^PER` holds the
//!   demonstrations; the Explorer is an agent (envs, network, optimiser, episode window) with
//!   the replay, the Expert a network in its own envs with its own episode window and no
//!   optimiser, built from the same generator state (so equal).
//! - **Lines 2-7, pre-training**: exactly A2CfD's (`Agent::pretrain`) on the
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
//!   `eps = alpha / beta` (eq. 2, computed and validated once with the config:
//!   [`TrustConfig::clip_value`](crate::trust::TrustConfig::clip_value); the clip is
//!   [`Optimizer::clip_grad_value`](crate::train::optim::Optimizer::clip_grad_value)) instead
//!   of A2C's norm clip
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
use crate::train::a2cfd;
use crate::train::agent::{self, Agent, onpolicy_terms, stage_lr};
use crate::train::checkpoint::{CHECKS_FILE, EXPERT_FILE, Loader, NET_FILE, Saver, State};
use crate::train::driver::{
    Counters, Eval, Labelled, Learner, Losses, Net, Schedule, Step, Update, row, run_eval_config,
};
use crate::train::finetune;
use crate::train::metrics::{EpisodeWindow, MetricsRow, write_atomic};
use crate::train::optim::backward;
use crate::train::policy::{BorrowedPolicy, obs_shape};
use crate::train::replay::{Replay, replayed_loss};
use crate::train::rollout::{Rollouts, Segment, draw_noise};
use crate::train::{Phase, TrainConfig, TrainError};
use crate::trust::{TrustCheck, TrustDecision, TrustRegion};

/// The Expert-critic network: it acts in its own envs and never learns (no optimiser).
struct Expert {
    envs: Rollouts,
    net: Net,
    window: EpisodeWindow,
}

impl Expert {
    /// Plays a segment with the given noise ([`Rollouts::play`]).
    fn play(&mut self, noise: Option<&[f32]>, config: &TrainConfig) -> Result<Segment, TrainError> {
        self.envs
            .play(&self.net.net, noise, config, &mut self.window)
    }
}

/// A2CfDoC's learner.
pub(crate) struct A2cfdoc<'a> {
    config: &'a TrainConfig,
    /// The run directory (for `checks.csv`).
    run_dir: PathBuf,
    demos: &'a Dataset,
    /// The Explorer: envs, network, optimiser, episode window.
    explorer: Agent,
    /// The Explorer's replay `D^PER`.
    replay: Replay,
    expert: Expert,
    trust: TrustRegion,
    /// Eq. 2's `eps = alpha / beta` of `doc.trust` (validated with the config).
    clip: f64,
    checks: Vec<TrustCheck>,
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
        let explorer = Agent::new(config, Some(demos))?;
        let replay = Replay::new(config, explorer.envs.dim())?;
        let envs = Rollouts::of(config)?;
        let net = Net::seeded(obs_shape(envs.env()), config)?;
        let expert = Expert {
            envs,
            net,
            window: EpisodeWindow::new(config.log.window_episodes),
        };
        let trust = TrustRegion::new(config.doc.trust.clone())
            .map_err(|e| TrainError::Config(format!("doc.{e}")))?;
        Ok(A2cfdoc {
            config,
            run_dir,
            demos,
            explorer,
            replay,
            expert,
            clip: config.doc.trust.clip_value(),
            trust,
            checks: Vec::new(),
            interacting: false,
        })
    }
}

impl Learner for A2cfdoc<'_> {
    /// Line 2: `k` pre-training updates; line 8: the interaction updates of the budget.
    fn schedule(&self) -> Schedule {
        agent::schedule(self.config, Some(self.config.fd.pretrain_updates))
    }

    /// Line 1: the demonstrations go into the replay (or the run starts from `fd.pretrained`).
    fn start(&mut self) -> Result<Option<(State, PathBuf)>, TrainError> {
        let config = self.config;
        let Some((st, dir)) = a2cfd::pretrained(config)? else {
            self.replay.push_demos(self.demos, config.a2c.gamma)?;
            write_checks(&self.run_dir, &self.checks)?;
            return Ok(None);
        };
        self.load(&Loader::new(&dir, &st))?;
        a2cfd::check_pretrained_demos(config, &self.replay, self.demos)?;
        Ok(Some((st, dir)))
    }

    /// A2CfD's learning rates; line 8: both agents start the interaction from the pre-trained
    /// network.
    fn begin_stage(&mut self, phase: Phase) -> Result<(), TrainError> {
        self.explorer.opt.set_lr(stage_lr(self.config, phase));
        if phase == Phase::Train && !self.interacting {
            copy_weights(&mut self.expert.net.vs, &self.explorer.net.vs)?;
            self.interacting = true;
        }
        Ok(())
    }

    /// Both agents' envs start the segment's episodes from the same seeds.
    fn begin_segment(&mut self, env_seed: u64) -> Result<(), TrainError> {
        self.explorer.envs.reset(env_seed)?;
        self.expert.envs.reset(env_seed)
    }

    fn update(&mut self, mut u: Update<'_>) -> Result<Step, TrainError> {
        let config = self.config;
        if u.phase == Phase::Pretrain {
            // Lines 2-7: A2CfD's pre-training update of the Explorer.
            return self.explorer.pretrain(&mut self.replay, config, u);
        }
        if u.env_steps == 0 && !config.fd.finetune.is_default() {
            // The RL phase's start (`fd.finetune`) on the Explorer; the Expert starts from the
            // same network again (line 8).
            finetune::begin_rl(&mut self.explorer, config)?;
            copy_weights(&mut self.expert.net.vs, &self.explorer.net.vs)?;
        }
        // Lines 9-12: the Explorer and the Expert act, each in its own envs.
        let (seg, expert_seg) = self.act(&mut u)?;
        // Lines 14-16: the on-policy loss of the Explorer's segment; its transitions go into
        // the replay (the Expert's too with `doc.store_expert_transitions`); a prioritized
        // mini-batch is sampled and its loss (DQfD's, eq. 6-8) added: A2CfD's loss.
        let onpolicy = onpolicy_terms(&self.explorer.net, &seg, config)?;
        self.replay.push_segment(&seg)?;
        if config.doc.store_expert_transitions {
            self.replay.push_segment(&expert_seg)?;
        }
        let net = &self.explorer.net.net;
        let sampled = self.replay.sample(net, config, u.rng, u.env_steps)?;
        let imitation = finetune::imitation_scale(config, u.env_steps);
        let replayed = replayed_loss(net, &sampled, config, imitation)?;
        let what = "the Explorer's loss";
        let (total, mut terms) = a2cfd::loss(&onpolicy, &replayed, config, u.number, what)?;
        // Line 17: a gradient step with value-clipped gradients (eq. 2), at the interaction's
        // learning rates (with the recipe's warm-ups, when set).
        self.explorer.set_interaction_lr(config, u.env_steps);
        let opt = &mut self.explorer.opt;
        opt.zero_grad();
        backward(&total);
        let norm = opt.grad_norm();
        let clipped = opt.clip_grad_value(self.clip);
        terms.push(("grad_norm".into(), norm));
        terms.push(("grad_norm_clipped".into(), opt.grad_norm()));
        // How often eq. 2's clip binds: the fraction of gradient components it changed.
        terms.push(("clip_fraction".into(), clipped));
        opt.step();
        self.replay.set_priorities(&sampled.slots, &replayed.td)?;
        terms.push((
            "expert_reward_per_step".into(),
            expert_seg.reward_per_step(),
        ));
        // Lines 13 and 18: the trust region's checks on the update's steps.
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
        _: Eval,
    ) -> Result<Vec<MetricsRow>, TrainError> {
        let (explorer, expert) = (&self.explorer, &self.expert);
        if !self.interacting {
            return Ok(vec![explorer.policy_row(c, losses)]);
        }
        losses.insert("clip_value".into(), self.clip);
        let explorer = row(c, "explorer", &explorer.window, &explorer.net, losses);
        let (accepted, rejected) = (self.trust.accepted() as f64, self.trust.rejected() as f64);
        let totals = Losses::from([
            ("trust_accepted_total".into(), accepted),
            ("trust_rejected_total".into(), rejected),
        ]);
        let expert = row(c, "expert", &expert.window, &expert.net, totals);
        Ok(vec![explorer, expert])
    }

    fn evaluated(&self) -> &Net {
        if self.interacting {
            &self.expert.net
        } else {
            &self.explorer.net
        }
    }

    fn curve_series(&self) -> &'static str {
        if self.interacting { "expert" } else { "policy" }
    }

    fn trust_checks(&self) -> Vec<TrustCheck> {
        self.checks.clone()
    }

    fn env(&self) -> &ocirl_sim::Env {
        self.explorer.envs.env()
    }

    /// Takes over a checkpoint of this run, or of A2CfD's pre-training (`fd.pretrained`: no
    /// Expert, no trust region, no checks).
    fn load(&mut self, ck: &Loader<'_>) -> Result<(), TrainError> {
        ck.net(NET_FILE, &mut self.explorer.net)?;
        if ck.has(EXPERT_FILE) {
            ck.net(EXPERT_FILE, &mut self.expert.net)?;
        }
        ck.optim(&mut self.explorer.opt)?;
        ck.window("explorer", &mut self.explorer.window);
        ck.window("expert", &mut self.expert.window);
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
        self.replay = ck.replay(self.config, self.explorer.envs.dim())?;
        self.replay.label_demos(self.demos)?;
        write_checks(&self.run_dir, &self.checks)
    }

    fn save(&self, ck: &mut Saver<'_>) -> Result<(), TrainError> {
        ck.net(NET_FILE, &self.explorer.net)?;
        // Line 6: in pre-training the Expert is the trained network.
        ck.net(EXPERT_FILE, self.evaluated())?;
        ck.optim(&self.explorer.opt)?;
        ck.replay(&self.replay)?;
        if self.interacting {
            ck.window("explorer", &self.explorer.window);
            ck.window("expert", &self.expert.window);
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
        let explorer_noise = agent::noise(config, u.rng);
        let (t, b) = (config.a2c.n_steps, config.a2c.num_envs);
        let doc = &config.doc;
        let expert_noise = match (doc.expert_stochastic, doc.common_noise) {
            (false, _) => None,
            (true, true) => explorer_noise.clone(),
            (true, false) => Some(draw_noise(u.rng, t, b)),
        };
        let (explorer, expert) = (&mut self.explorer, &mut self.expert);
        std::thread::scope(|scope| {
            let expert_run = scope.spawn(move || {
                // libtorch's intra-op thread count is per thread under OpenMP: a new thread
                // would use every core (and contend with the Explorer's thread).
                tch::set_num_threads(config.torch_threads as i32);
                expert.play(expert_noise.as_deref(), config)
            });
            let seg = explorer.play(explorer_noise.as_deref(), config);
            let expert_seg = expert_run
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
            Ok((seg?, expert_seg?))
        })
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
                if let (Some(obs), Some(c)) = (observer.as_deref_mut(), decision.check()) {
                    self.twin_drives(obs, c)?;
                }
                match decision {
                    TrustDecision::Continue => continue,
                    TrustDecision::Accept(check) => {
                        copy_weights(&mut self.expert.net.vs, &self.explorer.net.vs)?;
                        self.checks.push(check);
                        accepted += 1;
                    }
                    TrustDecision::Reject { check, rollback } => {
                        if rollback {
                            copy_weights(&mut self.explorer.net.vs, &self.expert.net.vs)?;
                            self.explorer.opt = agent::rmsprop(&self.explorer.net, self.config);
                        }
                        self.checks.push(check);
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
        check: &TrustCheck,
    ) -> Result<(), TrainError> {
        let mut eval = run_eval_config(self.config, 1);
        eval.tasks = vec![ocirl_towns::RouteKind::Navigation];
        let spec = crate::train::env_spec(self.explorer.envs.env());
        let n = self.checks.len();
        for (agent, net) in [
            ("explorer", &self.explorer.net),
            ("expert", &self.expert.net),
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

/// `checks.csv`: header `step,r_explorer,r_expert,threshold,accepted` (the fields of
/// [`TrustCheck`]), one line per check, floats printed as `{}`.
pub fn checks_csv(checks: &[TrustCheck]) -> String {
    use crate::csvio::{Plain, field_names, lines};
    let line = |c: &TrustCheck| {
        // Destructured whole, so that a new field cannot be missed.
        let TrustCheck {
            step,
            r_explorer,
            r_expert,
            threshold,
            accepted,
        } = *c;
        let plain = |v| Plain(Some(v));
        (
            step,
            plain(r_explorer),
            plain(r_expert),
            plain(threshold),
            accepted,
        )
    };
    let mut text = lines([field_names(&TrustCheck::default())]);
    text.push_str(&lines(checks.iter().map(line)));
    text
}

/// Rewrites `checks.csv` of `dir` atomically (checks come every tau steps: rewriting is cheap,
/// and a resumed run's file is exactly its checkpoint's checks).
fn write_checks(dir: &Path, checks: &[TrustCheck]) -> Result<(), TrainError> {
    write_atomic(&dir.join(CHECKS_FILE), checks_csv(checks).as_bytes())
}
