//! A2C: synchronous n-step advantage actor-critic on a `VecEnv` (eq. 4-5), Stable-Baselines3's
//! defaults (RMSprop lr 7e-4 alpha 0.99 eps 1e-5, 5 steps, gamma 0.99, value coefficient 0.5,
//! gradient-norm clip 0.5).
//!
//! The loop, in order, for each update: act for `n_steps` in every env with one batched
//! forward per step; compute n-step returns and advantages (truncated episodes bootstrap from
//! `V` of their real final observation); evaluate the actions again, with gradient, in the
//! evaluation mode they were sampled in (see [`onpolicy_terms`]); minimise the A2C loss; clip the gradient norm; step. Every
//! `log.checkpoint_every_updates` updates the segment ends: every env is reset with the next
//! segment's seeds, the policy is evaluated, and a checkpoint is written.
//!
//! A2CfD's interaction phase is this loop with a replay step added to each update
//! ([`Replay`](crate::train::replay::Replay)); see [`crate::train::fd`].

use rand_chacha::ChaCha8Rng;
use tch::Tensor;

use crate::dataset::EnvSpec;
use crate::losses::{A2cTerms, a2c_loss};
use crate::nets::ObsShape;
use crate::returns::gae;
use crate::train::common::{
    Counters, Net, Rates, finite, fresh_rng, load_net, log_row, restore, row, save_net, state,
    write_policy,
};
use crate::train::metrics::{EpisodeWindow, LossMeans};
use crate::train::optim::{OptimKind, Optimizer};
use crate::train::policy::{env_spec, obs_shape};
use crate::train::replay::Replay;
use crate::train::rollout::{Rollouts, Segment};
use crate::train::{Context, Outcome, Phase, TrainConfig, TrainError, derive_seed};

/// The RMSprop of A2C.
pub(crate) fn rmsprop(net: &Net, config: &TrainConfig) -> Optimizer {
    Optimizer::new(
        &net.vs,
        OptimKind::RmsProp {
            alpha: config.a2c.rms_alpha,
            eps: config.a2c.rms_eps,
        },
        config.a2c.lr,
    )
}

/// Number of interaction updates of the run's env-step budget.
pub(crate) fn interaction_updates(config: &TrainConfig) -> u64 {
    let per = (config.a2c.num_envs * config.a2c.n_steps) as u64;
    config.env_steps.div_ceil(per)
}

/// The on-policy A2C loss of a segment (eq. 4-5), from one forward pass in evaluation mode.
///
/// Evaluation mode (dropout off, batch norm on its running statistics) is the mode the
/// actions were sampled in ([`Rollouts::collect`]), so `log pi(a|s)` is the log-probability
/// under the policy that acted, as the policy gradient requires, and `V(s)` is the function
/// that bootstrapped the returns. Training mode here was a bug: batch norm's statistics of
/// the 40-row segment and a fresh dropout mask moved the mean by many action standard
/// deviations, the `-A log pi` term then rewarded shrinking the log-std (it fell from -0.5 to
/// -3.8, |policy loss| grew to 500 and the gradient norm to 700 within 200k steps) and the
/// reward per step stayed at -5..-9 on town1 straight routes (64-wide test net, 8 envs, seed
/// 0); with evaluation mode it rises from about -4 to about +20 within 30k steps. Batch norm
/// was most of the damage (without it, training mode learns too; without dropout alone, it
/// does not). Dropout and batch norm stay active in BC only.
pub(crate) fn onpolicy_terms(
    net: &Net,
    seg: &Segment,
    config: &TrainConfig,
) -> Result<A2cTerms, TrainError> {
    let adv = gae(
        &seg.rollout(),
        config.a2c.gamma as f32,
        config.a2c.gae_lambda as f32,
    )?;
    let n = (seg.t * seg.b) as i64;
    let obs = Tensor::from_slice(&seg.obs).reshape([n, seg.dim as i64]);
    let actions = Tensor::from_slice(&seg.actions).reshape([n, 2]);
    let e = net.net.evaluate_actions(&obs, &actions, false)?;
    let returns = Tensor::from_slice(&adv.returns);
    let advantages = Tensor::from_slice(&adv.advantages);
    Ok(a2c_loss(
        &e.log_prob,
        &e.entropy,
        &e.value,
        &returns,
        &advantages,
        None,
        &config.a2c.loss,
    )?)
}

/// Runs A2C.
pub(crate) fn run(ctx: &mut Context<'_, '_>) -> Result<Outcome, TrainError> {
    let config = ctx.config;
    let mut rollouts = Rollouts::of(config)?;
    let spec = env_spec(rollouts.env());
    let shape = obs_shape(rollouts.env());
    let [mut net] = Net::seeded(shape, config)?;
    let mut opt = rmsprop(&net, config);
    let mut rng = fresh_rng(config);
    let mut counters = Counters::default();
    let mut window = EpisodeWindow::new(config.log.window_episodes);
    if let Some((st, dir)) = ctx.run.resume_from.take() {
        (counters, rng) = restore(&st, &dir)?;
        load_net(&mut net, &dir.join("net.safetensors"))?;
        opt.load(&dir.join("optim.safetensors"))?;
        window = st.windows.get("policy").cloned().unwrap_or(window);
    }
    let mut run = Interaction {
        net: &mut net,
        opt: &mut opt,
        rng: &mut rng,
        counters: &mut counters,
        window: &mut window,
        replay: None,
        spec: &spec,
        shape,
        update_offset: 0,
    };
    run.interact(ctx, &mut rollouts)
}

/// The interaction phase of A2C and A2CfD (see the [module documentation](self)).
pub(crate) struct Interaction<'a> {
    pub net: &'a mut Net,
    pub opt: &'a mut Optimizer,
    pub rng: &'a mut ChaCha8Rng,
    pub counters: &'a mut Counters,
    pub window: &'a mut EpisodeWindow,
    /// A2CfD's replay; `None` for A2C.
    pub replay: Option<&'a mut Replay>,
    pub spec: &'a EnvSpec,
    pub shape: ObsShape,
    /// Updates done before the interaction phase (A2CfD's pre-training).
    pub update_offset: u64,
}

impl Interaction<'_> {
    /// Runs (or continues) the interaction phase to the end of the budget.
    pub fn interact(
        &mut self,
        ctx: &mut Context<'_, '_>,
        rollouts: &mut Rollouts,
    ) -> Result<Outcome, TrainError> {
        let config = ctx.config;
        let total = self.update_offset + interaction_updates(config);
        let totals = (config.env_steps, total);
        let per_segment = config.log.checkpoint_every_updates;
        self.counters.phase = Phase::Train;
        self.opt.set_lr(config.a2c.lr);
        let mut losses = LossMeans::default();
        let mut rates = Rates::new(self.counters);
        while self.counters.updates < total {
            rollouts.reset(derive_seed(config.seed, 2, self.counters.segment));
            let seg_end =
                (self.update_offset + (self.counters.segment + 1) * per_segment).min(total);
            while self.counters.updates < seg_end {
                let seg = rollouts.collect(
                    &self.net.net,
                    self.rng,
                    config.a2c.stochastic,
                    config.a2c.n_steps,
                    config.reward_scale,
                    self.window,
                )?;
                let mut terms = self.update(config, &seg)?;
                let mean_reward = seg.raw_rewards.iter().map(|&r| f64::from(r)).sum::<f64>()
                    / seg.raw_rewards.len() as f64;
                terms.push(("reward_per_step".into(), mean_reward));
                losses.add(
                    &terms
                        .iter()
                        .map(|(k, v)| (k.as_str(), *v))
                        .collect::<Vec<_>>(),
                );
                self.counters.updates += 1;
                self.counters.env_steps += (seg.t * seg.b) as u64;
                let u = self.counters.updates;
                let last_of_segment = u == seg_end;
                if u.is_multiple_of(config.log.every_updates) && !last_of_segment {
                    let mut r = row(self.counters, "policy", self.window);
                    r.losses = losses.take();
                    r.losses.insert("log_std".into(), self.net.log_std());
                    rates.fill(self.counters, &mut r);
                    log_row(ctx, r, totals)?;
                }
            }
            self.counters.segment += 1;
            // Segment end: log with an evaluation when due, then checkpoint.
            let mut r = row(self.counters, "policy", self.window);
            r.losses = losses.take();
            r.losses.insert("log_std".into(), self.net.log_std());
            rates.fill(self.counters, &mut r);
            let every = config.log.eval_every_checkpoints;
            let done = self.counters.updates >= total;
            if (done || (every > 0 && self.counters.segment.is_multiple_of(every)))
                && let Some((sr, ret)) =
                    ctx.evaluate(&self.net.net, self.spec, self.counters.updates)?
            {
                r.eval_success_rate = Some(sr);
                r.eval_return = Some(ret);
            }
            log_row(ctx, r, totals)?;
            self.checkpoint(ctx)?;
            if !done && ctx.should_stop(self.counters.updates) {
                return Ok(self.outcome(ctx, false));
            }
        }
        write_policy(ctx, self.net, self.shape, self.spec, self.counters)?;
        Ok(self.outcome(ctx, true))
    }

    fn outcome(&self, ctx: &Context<'_, '_>, finished: bool) -> Outcome {
        Outcome {
            finished,
            curve: ctx.run.metrics.curve("policy"),
            trust_checks: Vec::new(),
            env_steps: self.counters.env_steps,
            updates: self.counters.updates,
        }
    }

    /// One gradient update from a segment (plus a replay mini-batch for A2CfD).
    fn update(
        &mut self,
        config: &TrainConfig,
        seg: &Segment,
    ) -> Result<Vec<(String, f64)>, TrainError> {
        let u = self.counters.updates;
        let mut out: Vec<(String, f64)> = Vec::new();
        let onpolicy = onpolicy_terms(self.net, seg, config)?;
        let total = match &mut self.replay {
            None => {
                for (k, v) in onpolicy.values() {
                    out.push((k.into(), v));
                }
                onpolicy.total.shallow_clone()
            }
            Some(replay) => {
                replay.push_segment(seg)?;
                let replayed = replay.step_loss(&self.net.net, config, self.rng, u)?;
                for (k, v) in onpolicy.values() {
                    out.push((format!("onpolicy_{k}"), v));
                }
                for (k, v) in &replayed.values {
                    out.push((k.clone(), *v));
                }
                &onpolicy.total * config.fd.onpolicy_coef + &replayed.total
            }
        };
        let t = finite(u, "the loss", &total)?;
        out.push(("total".into(), t));
        self.opt.zero_grad();
        total.backward();
        let norm = self.opt.clip_grad_norm(config.a2c.max_grad_norm);
        self.opt.step();
        if let Some(replay) = &mut self.replay {
            replay.commit_priorities()?;
        }
        out.push(("grad_norm".into(), norm));
        Ok(out)
    }

    /// Writes a checkpoint of the interaction phase.
    fn checkpoint(&mut self, ctx: &mut Context<'_, '_>) -> Result<(), TrainError> {
        let mut files = vec!["net.safetensors", "optim.safetensors"];
        if self.replay.is_some() {
            files.push("per.safetensors");
        }
        let mut st = state(ctx.config, self.counters, self.rng, &files);
        st.windows.insert("policy".into(), self.window.clone());
        let (net, opt, replay) = (&*self.net, &*self.opt, self.replay.as_deref());
        ctx.run.save_checkpoint(st, |dir| {
            save_net(net, &dir.join("net.safetensors"))?;
            opt.save(&dir.join("optim.safetensors"))?;
            if let Some(r) = replay {
                r.save(&dir.join("per.safetensors"))?;
            }
            Ok(())
        })
    }
}
