//! A2CfDoC (Algorithm 1): A2CfD with an Explorer and an Expert-critic network and the Expert's
//! trust region (§4.2, eq. 1-3), configured by [`DocConfig`](crate::train::DocConfig).
//!
//! 1. **Pre-training** (lines 2-7): exactly A2CfD's ([`crate::train::fd::pretrain`]), on the
//!    Explorer's network and optimiser; the Expert equals it throughout (each pre-training
//!    checkpoint stores the trained network under both names), and is set to it when the
//!    interaction phase starts.
//! 2. **Interaction** (lines 8-20), per update: the Explorer plays `a2c.n_steps` steps in each
//!    of its `a2c.num_envs` envs, sampling its actions; the Expert does the same in its own
//!    envs, which are reset with the same seeds at every segment start (it samples too, line
//!    11, unless `doc.expert_stochastic = false`). The Explorer's transitions go into the
//!    replay (line 14; demonstrations stay, self-generated ones are replaced per
//!    `per.replacement`; the Expert's only with `doc.store_expert_transitions`), and the
//!    Explorer takes one gradient step on A2CfD's loss (`fd.onpolicy_coef` times the on-policy
//!    n-step loss plus the loss of a replayed mini-batch, `lambda_E` on demonstrations only),
//!    its gradients **value-clipped** at `eps = alpha / beta` (eq. 2; [`clip_grad_value`])
//!    instead of A2C's norm clip. The Expert never learns.
//! 3. **Trust region** (line 18): every env step of the segment, in time-major order (step `t`
//!    of env 0, env 1, ...), goes to [`TrustRegion::record`] with both agents' per-step rewards
//!    (env units) and whether each one's episode ended; a segment's last step counts as an
//!    episode end for both, since every episode is truncated there. A window that ends within
//!    the update's steps is decided after the update's gradient step (Algorithm 1 checks after
//!    line 17): on accept the Expert takes the Explorer's weights ([`copy_weights`], batch-norm
//!    statistics included); on reject the Expert keeps its own, and with
//!    `doc.trust.rollback_on_reject` the Explorer is reset to the Expert's weights **and its
//!    RMSprop state is zeroed** (the moments describe the discarded trajectory's gradients;
//!    keeping them would scale the first steps from the Expert by another network's history).
//!    Every check is appended to `checks.csv` and to [`TrainSummary::trust_checks`]
//!    (crate::train::TrainSummary); its `step` is the Explorer's env steps in the interaction
//!    phase at the window's end.
//!
//! `env_steps` counts the Explorer's steps; the Expert plays as many again. Metrics rows come
//! in pairs, series `explorer` (with the loss terms) then `expert`; the periodic evaluation is
//! the Expert's (on the `expert` row), and the final policy is the Expert network.
//!
//! A checkpoint holds both networks (`net.safetensors` = Explorer, `expert.safetensors`), the
//! Explorer's optimiser, the replay, both episode windows, the trust region's state (mid-window
//! sums included) and every check, so `--resume` continues bit-identically.

use std::path::Path;

use rand_chacha::ChaCha8Rng;

use crate::dataset::Dataset;
use crate::nets::copy_weights;
use crate::train::a2c::{interaction_updates, onpolicy_terms, rmsprop};
use crate::train::common::{
    Counters, Net, Rates, finite, fresh_rng, load_net, log_row, restore, row, save_net, state,
    write_policy,
};
use crate::train::fd::{Pretrain, pretrain, start_pretrained};
use crate::train::metrics::{EpisodeWindow, LossMeans, write_atomic};
use crate::train::optim::Optimizer;
use crate::train::policy::{env_spec, obs_shape};
use crate::train::replay::Replay;
use crate::train::rollout::{Rollouts, Segment};
use crate::train::{Context, Outcome, Phase, TrainConfig, TrainError, TrustCheckRow, derive_seed};
use crate::trust::{TrustCheck, TrustDecision, TrustRegion, clip_grad_value};

/// File name of the trust-region checks in a run directory.
pub const CHECKS_FILE: &str = "checks.csv";
/// The Expert's weights in a checkpoint directory.
const EXPERT_FILE: &str = "expert.safetensors";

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
    let blank = TrustCheckRow {
        step: 0,
        r_explorer: 0.0,
        r_expert: 0.0,
        threshold: 0.0,
        accepted: false,
    };
    let lines: Vec<Line> = checks.iter().map(line).collect();
    crate::csvio::table(&line(&blank), &lines)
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

/// Runs A2CfDoC.
pub(crate) fn run(ctx: &mut Context<'_, '_>, demos: &Dataset) -> Result<Outcome, TrainError> {
    let config = ctx.config;
    let mut explorer_envs = Rollouts::of(config)?;
    let mut expert_envs = Rollouts::of(config)?;
    let spec = env_spec(explorer_envs.env());
    demos.check_compatible(&spec)?;
    let shape = obs_shape(explorer_envs.env());
    // The Explorer is built first, from the same generator state as A2CfD's network.
    let [mut explorer, mut expert] = Net::seeded(shape, config)?;
    copy_weights(&mut expert.vs, &explorer.vs)?;
    let mut opt = rmsprop(&explorer, config);
    let mut rng = fresh_rng(config);
    let mut counters = Counters {
        phase: Phase::Pretrain,
        ..Counters::default()
    };
    let w = config.log.window_episodes;
    let (mut explorer_window, mut expert_window) = (EpisodeWindow::new(w), EpisodeWindow::new(w));
    let mut trust = TrustRegion::new(config.doc.trust.clone())
        .map_err(|e| TrainError::Config(format!("doc.{e}")))?;
    let mut checks: Vec<TrustCheckRow> = Vec::new();
    let mut interacting = false;
    let mut replay = match ctx.run.resume_from.take() {
        Some((st, dir)) => {
            (counters, rng) = restore(&st, &dir)?;
            load_net(&mut explorer, &dir.join("net.safetensors"))?;
            load_net(&mut expert, &dir.join(EXPERT_FILE))?;
            opt.load(&dir.join("optim.safetensors"))?;
            explorer_window = st
                .windows
                .get("explorer")
                .cloned()
                .unwrap_or(explorer_window);
            expert_window = st.windows.get("expert").cloned().unwrap_or(expert_window);
            if let Some(v) = &st.trust {
                let corrupt = |message: String| TrainError::Checkpoint {
                    path: dir.join("state.json"),
                    message,
                };
                trust = serde_json::from_value(v.clone())
                    .map_err(|e| corrupt(format!("trust region state: {e}")))?;
                if trust.config() != &config.doc.trust {
                    return Err(corrupt(
                        "the trust region's config is not the run's doc.trust".into(),
                    ));
                }
                interacting = true;
            }
            checks = st.checks.clone();
            Replay::load(&dir.join("per.safetensors"), config, explorer_envs.dim())?
        }
        None => {
            let dim = explorer_envs.dim();
            match start_pretrained(ctx, demos, &mut explorer, &mut opt, dim)? {
                Some(started) => {
                    (counters, rng) = (started.counters, started.rng);
                    started.replay
                }
                None => {
                    let mut r = Replay::new(config, dim)?;
                    r.push_demos(demos, config.a2c.gamma)?;
                    r
                }
            }
        }
    };
    write_checks(&ctx.run.path, &checks)?;
    if let Some(stopped) = pretrain(
        ctx,
        &mut Pretrain {
            net: &mut explorer,
            opt: &mut opt,
            rng: &mut rng,
            counters: &mut counters,
            replay: &mut replay,
            spec: &spec,
            extra_nets: &[EXPERT_FILE],
        },
    )? {
        return Ok(stopped);
    }
    if !interacting {
        // Both agents start from the pre-trained network (§5.4: "both explorer and expert
        // critic networks are instantiated by the expert's driving skills").
        copy_weights(&mut expert.vs, &explorer.vs)?;
    }
    let mut doc = Doc {
        explorer: &mut explorer,
        expert: &mut expert,
        opt: &mut opt,
        rng: &mut rng,
        counters: &mut counters,
        explorer_window: &mut explorer_window,
        expert_window: &mut expert_window,
        replay: &mut replay,
        trust: &mut trust,
        checks: &mut checks,
    };
    let finished = doc.interact(ctx, &mut explorer_envs, &mut expert_envs, &spec)?;
    if finished {
        write_policy(ctx, doc.expert, shape, &spec, doc.counters)?;
    }
    Ok(Outcome {
        finished,
        curve: ctx.run.metrics.curve("expert"),
        trust_checks: doc.checks.clone(),
        env_steps: doc.counters.env_steps,
        updates: doc.counters.updates,
    })
}

/// The interaction phase's state.
struct Doc<'a> {
    explorer: &'a mut Net,
    expert: &'a mut Net,
    /// The Explorer's optimiser (the Expert has none).
    opt: &'a mut Optimizer,
    rng: &'a mut ChaCha8Rng,
    counters: &'a mut Counters,
    explorer_window: &'a mut EpisodeWindow,
    expert_window: &'a mut EpisodeWindow,
    replay: &'a mut Replay,
    trust: &'a mut TrustRegion,
    checks: &'a mut Vec<TrustCheckRow>,
}

impl Doc<'_> {
    /// Runs (or continues) the interaction phase; `false` when stopped by
    /// `stop_after_updates`.
    fn interact(
        &mut self,
        ctx: &mut Context<'_, '_>,
        explorer_envs: &mut Rollouts,
        expert_envs: &mut Rollouts,
        spec: &crate::dataset::EnvSpec,
    ) -> Result<bool, TrainError> {
        let config = ctx.config;
        let k = config.fd.pretrain_updates;
        let total = k + interaction_updates(config);
        let totals = (config.env_steps, total);
        let per_segment = config.log.checkpoint_every_updates;
        self.counters.phase = Phase::Train;
        self.opt.set_lr(config.a2c.lr);
        let mut losses = LossMeans::default();
        let mut rates = Rates::new(self.counters);
        while self.counters.updates < total {
            let seed = derive_seed(config.seed, 2, self.counters.segment);
            explorer_envs.reset(seed);
            expert_envs.reset(seed);
            let seg_end = (k + (self.counters.segment + 1) * per_segment).min(total);
            while self.counters.updates < seg_end {
                let (t, scale) = (config.a2c.n_steps, config.reward_scale);
                let seg = explorer_envs.collect(
                    &self.explorer.net,
                    self.rng,
                    config.a2c.stochastic,
                    t,
                    scale,
                    self.explorer_window,
                )?;
                let expert_seg = expert_envs.collect(
                    &self.expert.net,
                    self.rng,
                    config.doc.expert_stochastic,
                    t,
                    scale,
                    self.expert_window,
                )?;
                let mut terms = self.update(config, &seg, &expert_seg)?;
                let mean = |s: &Segment| {
                    s.raw_rewards.iter().map(|&r| f64::from(r)).sum::<f64>()
                        / s.raw_rewards.len() as f64
                };
                terms.push(("reward_per_step".into(), mean(&seg)));
                terms.push(("expert_reward_per_step".into(), mean(&expert_seg)));
                self.counters.updates += 1;
                self.counters.env_steps += (seg.t * seg.b) as u64;
                let last_of_segment = self.counters.updates == seg_end;
                let (accepted, rejected) =
                    self.trust_checks(ctx, &seg, &expert_seg, last_of_segment)?;
                terms.push(("trust_accepted".into(), accepted as f64));
                terms.push(("trust_rejected".into(), rejected as f64));
                losses.add(
                    &terms
                        .iter()
                        .map(|(k, v)| (k.as_str(), *v))
                        .collect::<Vec<_>>(),
                );
                let u = self.counters.updates;
                if u.is_multiple_of(config.log.every_updates) && !last_of_segment {
                    self.log_rows(ctx, &mut losses, &mut rates, None, totals)?;
                }
            }
            self.counters.segment += 1;
            // Segment end: the Expert's evaluation when due, the rows, the checkpoint.
            let every = config.log.eval_every_checkpoints;
            let done = self.counters.updates >= total;
            let eval = if done || (every > 0 && self.counters.segment.is_multiple_of(every)) {
                ctx.evaluate(&self.expert.net, spec, self.counters.updates)?
            } else {
                None
            };
            self.log_rows(ctx, &mut losses, &mut rates, eval, totals)?;
            self.checkpoint(ctx)?;
            if !done && ctx.should_stop(self.counters.updates) {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// The Explorer's gradient step: A2CfD's loss, value-clipped gradients (eq. 2).
    fn update(
        &mut self,
        config: &TrainConfig,
        seg: &Segment,
        expert_seg: &Segment,
    ) -> Result<Vec<(String, f64)>, TrainError> {
        let u = self.counters.updates;
        let mut out: Vec<(String, f64)> = Vec::new();
        let onpolicy = onpolicy_terms(self.explorer, seg, config)?;
        self.replay.push_segment(seg)?;
        if config.doc.store_expert_transitions {
            self.replay.push_segment(expert_seg)?;
        }
        let replayed = self
            .replay
            .step_loss(&self.explorer.net, config, self.rng, u)?;
        for (k, v) in onpolicy.values() {
            out.push((format!("onpolicy_{k}"), v));
        }
        out.extend(replayed.values.iter().cloned());
        let total = &onpolicy.total * config.fd.onpolicy_coef + &replayed.total;
        let t = finite(u, "the Explorer's loss", &total)?;
        out.push(("total".into(), t));
        self.opt.zero_grad();
        total.backward();
        let norm = self.opt.grad_norm();
        let eps = self.trust.clip_value();
        clip_grad_value(&self.explorer.vs, eps)
            .map_err(|e| TrainError::Config(format!("doc.trust: {e}")))?;
        out.push(("grad_norm".into(), norm));
        out.push(("grad_norm_clipped".into(), self.opt.grad_norm()));
        self.opt.step();
        self.replay.commit_priorities()?;
        Ok(out)
    }

    /// Feeds the update's steps to the trust region and acts on every decision; returns the
    /// numbers of accepted and rejected checks.
    fn trust_checks(
        &mut self,
        ctx: &mut Context<'_, '_>,
        seg: &Segment,
        expert_seg: &Segment,
        segment_ends: bool,
    ) -> Result<(u64, u64), TrainError> {
        let (mut accepted, mut rejected) = (0, 0);
        let mut any = false;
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
                match decision {
                    TrustDecision::Continue => continue,
                    TrustDecision::Accept(c) => {
                        copy_weights(&mut self.expert.vs, &self.explorer.vs)?;
                        self.checks.push(check_row(&c));
                        accepted += 1;
                    }
                    TrustDecision::Reject { check, rollback } => {
                        if rollback {
                            copy_weights(&mut self.explorer.vs, &self.expert.vs)?;
                            *self.opt = rmsprop(self.explorer, ctx.config);
                        }
                        self.checks.push(check_row(&check));
                        rejected += 1;
                    }
                }
                any = true;
            }
        }
        if any {
            write_checks(&ctx.run.path, self.checks)?;
        }
        Ok((accepted, rejected))
    }

    /// The `explorer` row (with the loss means) and the `expert` row (with `eval`).
    fn log_rows(
        &mut self,
        ctx: &mut Context<'_, '_>,
        losses: &mut LossMeans,
        rates: &mut Rates,
        eval: Option<(f64, f64)>,
        totals: (u64, u64),
    ) -> Result<(), TrainError> {
        let mut r = row(self.counters, "explorer", self.explorer_window);
        r.losses = losses.take();
        r.losses.insert("log_std".into(), self.explorer.log_std());
        r.losses
            .insert("clip_value".into(), self.trust.clip_value());
        rates.fill(self.counters, &mut r);
        let (env_steps_per_s, updates_per_s) = (r.env_steps_per_s, r.updates_per_s);
        ctx.run.metrics.push(r)?;
        let mut r = row(self.counters, "expert", self.expert_window);
        r.losses.insert("log_std".into(), self.expert.log_std());
        r.losses
            .insert("trust_accepted_total".into(), self.trust.accepted() as f64);
        r.losses
            .insert("trust_rejected_total".into(), self.trust.rejected() as f64);
        r.env_steps_per_s = env_steps_per_s;
        r.updates_per_s = updates_per_s;
        if let Some((sr, ret)) = eval {
            r.eval_success_rate = Some(sr);
            r.eval_return = Some(ret);
        }
        log_row(ctx, r, totals)
    }

    /// Writes a checkpoint of the interaction phase.
    fn checkpoint(&mut self, ctx: &mut Context<'_, '_>) -> Result<(), TrainError> {
        let files = [
            "net.safetensors",
            EXPERT_FILE,
            "optim.safetensors",
            "per.safetensors",
        ];
        let mut st = state(ctx.config, self.counters, self.rng, &files);
        st.windows
            .insert("explorer".into(), self.explorer_window.clone());
        st.windows
            .insert("expert".into(), self.expert_window.clone());
        st.trust = Some(serde_json::to_value(&*self.trust).expect("a trust region serialises"));
        st.checks = self.checks.clone();
        let (explorer, expert, opt, replay) =
            (&*self.explorer, &*self.expert, &*self.opt, &*self.replay);
        ctx.run.save_checkpoint(st, |dir| {
            save_net(explorer, &dir.join("net.safetensors"))?;
            save_net(expert, &dir.join(EXPERT_FILE))?;
            opt.save(&dir.join("optim.safetensors"))?;
            replay.save(&dir.join("per.safetensors"))
        })
    }
}
