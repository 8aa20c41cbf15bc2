//! What A2C, A2CfD and A2CfDoC's Explorer have in common: an `Agent` (its envs, network,
//! optimiser and episode window), and the pure pieces of their updates: the run's stages
//! (`schedule`), the learning rates (`stage_lr`, `interaction_lr`, `pretrain_lr`), the action
//! noise (`noise`) and the on-policy loss terms (`onpolicy_terms`, eq. 4-5).
//!
//! Each learner holds its own parts and calls these; none reaches into another learner. A2C
//! and A2CfD act and learn through exactly one agent: they are `OneAgent`s, whose
//! `Learner` plumbing (the env, the stage's learning rate, the segment resets, the metrics
//! row, the evaluated network) is written once, here.

use std::path::PathBuf;

use rand_chacha::ChaCha8Rng;
use tch::Tensor;

use crate::dataset::Dataset;
use crate::losses::{A2cTerms, a2c_loss};
use crate::returns::gae;
use crate::train::checkpoint::{Loader, NET_FILE, Saver, State};
use crate::train::driver::{
    Counters, Eval, Learner, Losses, Net, Schedule, Step, Terms, Update, finite, row,
};
use crate::train::finetune;
use crate::train::metrics::{EpisodeWindow, MetricsRow};
use crate::train::optim::{OptimKind, Optimizer};
use crate::train::policy::obs_shape;
use crate::train::replay::{Replay, ReplayedLoss, replayed_loss};
use crate::train::rollout::{Rollouts, Segment, draw_noise};
use crate::train::timing::{Part, span};
use crate::train::{Phase, TrainConfig, TrainError};

/// An agent that acts and learns: its envs, its network with A2C's RMSprop, and the window of
/// its finished training episodes.
pub(crate) struct Agent {
    pub envs: Rollouts,
    pub net: Net,
    pub opt: Optimizer,
    pub window: EpisodeWindow,
}

impl Agent {
    /// The envs, network and optimiser of `config`; `demos`, when given, must fit the envs.
    pub fn new(config: &TrainConfig, demos: Option<&Dataset>) -> Result<Self, TrainError> {
        let envs = Rollouts::of(config)?;
        if let Some(demos) = demos {
            demos.check_compatible(&crate::train::env_spec(envs.env()))?;
        }
        let net = Net::seeded(obs_shape(envs.env()), config)?;
        let opt = rmsprop(&net, config);
        Ok(Agent {
            envs,
            net,
            opt,
            window: EpisodeWindow::new(config.log.window_episodes),
        })
    }

    /// Plays a segment with the given noise ([`Rollouts::play`]).
    pub fn play(
        &mut self,
        noise: Option<&[f32]>,
        config: &TrainConfig,
    ) -> Result<Segment, TrainError> {
        self.envs
            .play(&self.net.net, noise, config, &mut self.window)
    }

    /// An interaction update's gradient step on `loss`: the learning rate of an update after
    /// `env_steps` of the budget ([`interaction_lr`]), then a step with the gradient norm
    /// clipped at `a2c.max_grad_norm`; returns the norm before clipping.
    pub fn interaction_step(&mut self, loss: &Tensor, config: &TrainConfig, env_steps: u64) -> f64 {
        self.set_interaction_lr(config, env_steps);
        self.opt.descend(loss, config.a2c.max_grad_norm)
    }

    /// The learning rates of an interaction update after `env_steps` of the budget:
    /// [`interaction_lr`] for the critic's own variables, times the actor's warm-up factor
    /// ([`finetune::actor_lr_factor`], 1 by default) for the rest.
    pub fn set_interaction_lr(&mut self, config: &TrainConfig, env_steps: u64) {
        self.opt.set_lr(interaction_lr(config, env_steps));
        let actor = finetune::actor_lr_factor(&config.fd.finetune, env_steps);
        let factor = |name: &str| {
            if finetune::is_critic(name) {
                1.0
            } else {
                actor
            }
        };
        self.opt.set_lr_factors(factor);
    }

    /// A pre-training update on `replay` (Algorithm 1's lines 2-7, A2CfD's and the
    /// A2CfDoC Explorer's alike): the loss of a prioritized mini-batch of demonstrations
    /// ([`replayed_loss`], DQfD's eq. 6-8), a norm-clipped gradient step at
    /// `fd.pretrain_lr`'s schedule ([`pretrain_lr`]), the mini-batch's new priorities.
    pub fn pretrain(
        &mut self,
        replay: &mut Replay,
        config: &TrainConfig,
        u: Update<'_>,
    ) -> Result<Step, TrainError> {
        let sampled = replay.sample(&self.net.net, config, u.rng, u.env_steps)?;
        let ReplayedLoss {
            total: loss,
            mut terms,
            td,
        } = replayed_loss(&self.net.net, &sampled, config, 1.0)?;
        let total = finite(u.number, "the pre-training loss", &loss)?;
        self.opt.set_lr(pretrain_lr(config, u.number));
        let norm = self.opt.descend(&loss, config.a2c.max_grad_norm);
        replay.set_priorities(&sampled.slots, &td)?;
        terms.push(("total".into(), total));
        terms.push(("grad_norm".into(), norm));
        Ok(Step::offline(terms))
    }

    /// The agent's metrics row at `c` as a run's one series, `policy`, with `losses`.
    pub fn policy_row(&self, c: &Counters, losses: Losses) -> MetricsRow {
        row(c, "policy", &self.window, &self.net, losses)
    }

    /// Takes over the network, the optimiser and the episode window of `series` from `ck`.
    pub fn load(&mut self, ck: &Loader<'_>, series: &str) -> Result<(), TrainError> {
        ck.net(NET_FILE, &mut self.net)?;
        ck.optim(&mut self.opt)?;
        ck.window(series, &mut self.window);
        Ok(())
    }

    /// Saves the network, the optimiser and the episode window (as `series`) into `ck`: what
    /// [`Agent::load`] takes over.
    pub fn save(&self, ck: &mut Saver<'_>, series: &str) -> Result<(), TrainError> {
        ck.net(NET_FILE, &self.net)?;
        ck.optim(&self.opt)?;
        ck.window(series, &self.window);
        Ok(())
    }
}

/// A learner that acts and learns through exactly one [`Agent`] (A2C, A2CfD). It brings what
/// is its own: its parts, its pre-training length, its start, the checkpoint files beyond the
/// agent's, and its update; the rest of [`Learner`] is the impl below, over its agent.
pub(crate) trait OneAgent {
    /// The agent and the run's config.
    fn parts(&self) -> (&Agent, &TrainConfig);

    /// The agent, mutably, and the run's config.
    fn parts_mut(&mut self) -> (&mut Agent, &TrainConfig);

    /// The pre-training updates before the interaction (none by default).
    fn pretrain_updates(&self) -> Option<u64> {
        None
    }

    /// [`Learner::start`] (by default a fresh run, prepared from scratch).
    fn start_run(&mut self) -> Result<Option<(State, PathBuf)>, TrainError> {
        Ok(None)
    }

    /// What a checkpoint holds besides the agent's network, optimiser and window (nothing by
    /// default); [`OneAgent::save_more`] writes it.
    fn load_more(&mut self, ck: &Loader<'_>) -> Result<(), TrainError> {
        let _ = ck;
        Ok(())
    }

    /// Saves what [`OneAgent::load_more`] takes over.
    fn save_more(&self, ck: &mut Saver<'_>) -> Result<(), TrainError> {
        let _ = ck;
        Ok(())
    }

    /// One update ([`Learner::update`]).
    fn learn(&mut self, u: Update<'_>) -> Result<Step, TrainError>;
}

/// A one-agent learner's run: one series, `policy`; its agent's envs, stage learning rate
/// ([`stage_lr`]), segment resets, metrics row and network.
impl<T: OneAgent> Learner for T {
    fn schedule(&self) -> Schedule {
        schedule(self.parts().1, self.pretrain_updates())
    }

    fn env(&self) -> &ocirl_sim::Env {
        self.parts().0.envs.env()
    }

    fn start(&mut self) -> Result<Option<(State, PathBuf)>, TrainError> {
        self.start_run()
    }

    fn load(&mut self, ck: &Loader<'_>) -> Result<(), TrainError> {
        self.parts_mut().0.load(ck, "policy")?;
        self.load_more(ck)
    }

    fn save(&self, ck: &mut Saver<'_>) -> Result<(), TrainError> {
        self.parts().0.save(ck, "policy")?;
        self.save_more(ck)
    }

    fn begin_stage(&mut self, phase: Phase) -> Result<(), TrainError> {
        let (agent, config) = self.parts_mut();
        agent.opt.set_lr(stage_lr(config, phase));
        Ok(())
    }

    fn begin_segment(&mut self, env_seed: u64) -> Result<(), TrainError> {
        self.parts_mut().0.envs.reset(env_seed)
    }

    fn update(&mut self, u: Update<'_>) -> Result<Step, TrainError> {
        self.learn(u)
    }

    fn rows(&self, c: &Counters, losses: Losses, _: Eval) -> Result<Vec<MetricsRow>, TrainError> {
        Ok(vec![self.parts().0.policy_row(c, losses)])
    }

    fn evaluated(&self) -> &Net {
        &self.parts().0.net
    }
}

/// The RMSprop of A2C (`a2c.lr`, `a2c.rms_alpha`, `a2c.rms_eps`) over `net`, with zeroed
/// moments.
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

/// The run of A2C, A2CfD and A2CfDoC: `pretrain_updates` of pre-training (none for A2C), then
/// the interaction updates of the env-step budget.
pub(crate) fn schedule(config: &TrainConfig, pretrain_updates: Option<u64>) -> Schedule {
    let per = (config.a2c.num_envs * config.a2c.n_steps) as u64;
    let interaction = (Phase::Train, config.env_steps.div_ceil(per));
    Schedule {
        stages: match pretrain_updates {
            None => vec![interaction],
            Some(k) => vec![(Phase::Pretrain, k), interaction],
        },
        env_steps: config.env_steps,
    }
}

/// The learning rate a stage starts with: `fd.pretrain_lr` in pre-training, `a2c.lr` in the
/// interaction.
pub(crate) fn stage_lr(config: &TrainConfig, phase: Phase) -> f64 {
    match phase {
        Phase::Pretrain => config.fd.pretrain_lr,
        Phase::Train => config.a2c.lr,
    }
}

/// The interaction's learning rate for an update after `env_steps` of the budget
/// (`a2c.lr_schedule`).
pub(crate) fn interaction_lr(config: &TrainConfig, env_steps: u64) -> f64 {
    config.a2c.lr_at(env_steps, config.env_steps)
}

/// Pre-training's learning rate at update `update` of its `fd.pretrain_updates`
/// (`fd.pretrain_lr_schedule`).
pub(crate) fn pretrain_lr(config: &TrainConfig, update: u64) -> f64 {
    let fd = &config.fd;
    fd.pretrain_lr_schedule
        .at(fd.pretrain_lr, update, fd.pretrain_updates)
}

/// The action noise of a segment ([`draw_noise`]) when `a2c.stochastic`, else `None` (the
/// agent takes its mean action).
pub(crate) fn noise(config: &TrainConfig, rng: &mut ChaCha8Rng) -> Option<Vec<f32>> {
    let a = &config.a2c;
    a.stochastic.then(|| draw_noise(rng, a.n_steps, a.num_envs))
}

/// The on-policy A2C loss of a segment (eq. 4-5), from one forward pass in evaluation mode.
///
/// Evaluation mode (dropout off, batch norm on its running statistics) is the mode the
/// actions were sampled in ([`Rollouts::play`]), so `log pi(a|s)` is the log-probability
/// under the policy that acted, as the policy gradient requires, and `V(s)` is the function
/// that bootstrapped the returns (in training mode, batch norm's statistics of the segment
/// and a fresh dropout mask moved the mean far enough for A2C not to learn: see
/// `agents/README.md`). Dropout and batch norm stay active in BC only.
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
    let _s = span(Part::LossBackward);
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

/// The logged values of on-policy terms, each name with `prefix` before it.
pub(crate) fn named(onpolicy: &A2cTerms, prefix: &str) -> Terms {
    onpolicy
        .values()
        .into_iter()
        .map(|(k, v)| (format!("{prefix}{k}"), v))
        .collect()
}
