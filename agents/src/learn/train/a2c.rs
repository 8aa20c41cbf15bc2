//! A2C: synchronous n-step advantage actor-critic on a `VecEnv` (eq. 4-5), Stable-Baselines3's
//! defaults (RMSprop lr 7e-4 alpha 0.99 eps 1e-5, 5 steps, gamma 0.99, value coefficient 0.5,
//! gradient-norm clip 0.5).
//!
//! Each update: act for `a2c.n_steps` in every env with one batched forward per step; compute
//! n-step returns and advantages (truncated episodes bootstrap from `V` of their real final
//! observation); evaluate the actions again, with gradient, in the evaluation mode they were
//! sampled in (`onpolicy_terms`); minimise the A2C loss; clip the gradient norm; step.
//!
//! A2CfD's interaction phase is this update with a replayed mini-batch added
//! ([`crate::train::a2cfd`]).

use tch::Tensor;

use crate::dataset::Dataset;

use crate::losses::{A2cTerms, a2c_loss};
use crate::returns::gae;
use crate::train::checkpoint::{Loader, NET_FILE, Saver};
use crate::train::driver::{
    Counters, Eval, Learner, Losses, Net, Plan, Step, Terms, Update, finite, row,
};
use crate::train::metrics::{EpisodeWindow, MetricsRow};
use crate::train::optim::{OptimKind, Optimizer};
use crate::train::policy::obs_shape;
use crate::train::profile::{Part, span};
use crate::train::rollout::{Rollouts, Segment, draw_noise};
use crate::train::{Phase, TrainConfig, TrainError};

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

/// The run of A2C, A2CfD and A2CfDoC: `pretrain_updates` of pre-training (none for A2C), then
/// the interaction updates of the env-step budget.
pub(crate) fn plan(config: &TrainConfig, pretrain_updates: Option<u64>) -> Plan {
    let per = (config.a2c.num_envs * config.a2c.n_steps) as u64;
    let interaction = (Phase::Train, config.env_steps.div_ceil(per));
    Plan {
        stages: match pretrain_updates {
            None => vec![interaction],
            Some(k) => vec![(Phase::Pretrain, k), interaction],
        },
        env_steps: config.env_steps,
    }
}

/// The on-policy A2C loss of a segment (eq. 4-5), from one forward pass in evaluation mode.
///
/// Evaluation mode (dropout off, batch norm on its running statistics) is the mode the
/// actions were sampled in ([`Rollouts::play`]), so `log pi(a|s)` is the log-probability
/// under the policy that acted, as the policy gradient requires, and `V(s)` is the function
/// that bootstrapped the returns (in training mode, batch norm's statistics of the segment
/// and a fresh dropout mask moved the mean far enough for A2C not to learn: see the README).
/// Dropout and batch norm stay active in BC only.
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

/// A2C's learner (also A2CfD's, which adds its replay: [`crate::train::a2cfd`]).
pub(crate) struct A2c<'a> {
    pub config: &'a TrainConfig,
    pub envs: Rollouts,
    pub net: Net,
    pub opt: Optimizer,
    pub window: EpisodeWindow,
}

impl<'a> A2c<'a> {
    /// The envs, network and optimiser of `config`; `demos`, when given, must fit the envs.
    pub fn new(config: &'a TrainConfig, demos: Option<&Dataset>) -> Result<Self, TrainError> {
        let envs = Rollouts::of(config)?;
        if let Some(demos) = demos {
            demos.check_compatible(&crate::train::env_spec(envs.env()))?;
        }
        let net = Net::seeded(obs_shape(envs.env()), config)?;
        let opt = rmsprop(&net, config);
        Ok(A2c {
            config,
            envs,
            net,
            opt,
            window: EpisodeWindow::new(config.log.window_episodes),
        })
    }

    /// Plays a segment (sampling with `a2c.stochastic`, noise from `rng`).
    pub fn play(&mut self, rng: &mut rand_chacha::ChaCha8Rng) -> Result<Segment, TrainError> {
        let noise = self.noise(rng);
        self.play_with(noise.as_deref())
    }

    /// The noise of a segment ([`draw_noise`]) when `a2c.stochastic`, else `None`.
    pub fn noise(&self, rng: &mut rand_chacha::ChaCha8Rng) -> Option<Vec<f32>> {
        let a = &self.config.a2c;
        a.stochastic.then(|| draw_noise(rng, a.n_steps, a.num_envs))
    }

    /// Plays a segment with the given noise ([`Rollouts::play`]).
    pub fn play_with(&mut self, noise: Option<&[f32]>) -> Result<Segment, TrainError> {
        let (net, config) = (&self.net.net, self.config);
        self.envs.play(net, noise, config, &mut self.window)
    }

    /// The interaction's learning rate for an update after `env_steps` of the budget
    /// (`a2c.lr_schedule`).
    pub fn set_interaction_lr(&mut self, env_steps: u64) {
        let config = self.config;
        self.opt
            .set_lr(config.a2c.lr_at(env_steps, config.env_steps));
    }
}

impl Learner for A2c<'_> {
    fn plan(&self) -> Plan {
        plan(self.config, None)
    }

    fn env(&self) -> &ocirl_sim::Env {
        self.envs.env()
    }

    fn load(&mut self, ck: &Loader<'_>) -> Result<(), TrainError> {
        ck.net(NET_FILE, &mut self.net)?;
        ck.optim(&mut self.opt)?;
        ck.window("policy", &mut self.window);
        Ok(())
    }

    fn save(&self, ck: &mut Saver<'_>) -> Result<(), TrainError> {
        ck.net(NET_FILE, &self.net)?;
        ck.optim(&self.opt)?;
        ck.window("policy", &self.window);
        Ok(())
    }

    /// `a2c.lr`; A2CfD's pre-training (A2C has none) `fd.pretrain_lr`.
    fn begin_stage(&mut self, phase: Phase) -> Result<(), TrainError> {
        self.opt.set_lr(match phase {
            Phase::Pretrain => self.config.fd.pretrain_lr,
            Phase::Train => self.config.a2c.lr,
        });
        Ok(())
    }

    fn begin_segment(&mut self, env_seed: u64) -> Result<(), TrainError> {
        self.envs.reset(env_seed)
    }

    fn update(&mut self, u: Update<'_>) -> Result<Step, TrainError> {
        let config = self.config;
        let seg = self.play(u.rng)?;
        let onpolicy = onpolicy_terms(&self.net, &seg, config)?;
        let mut terms: Terms = onpolicy
            .values()
            .into_iter()
            .map(|(k, v)| (k.into(), v))
            .collect();
        let total = finite(u.number, "the loss", &onpolicy.total)?;
        terms.push(("total".into(), total));
        self.set_interaction_lr(u.env_steps);
        let norm = self.opt.descend(&onpolicy.total, config.a2c.max_grad_norm);
        terms.push(("grad_norm".into(), norm));
        Ok(Step::played(&seg, terms))
    }

    fn rows(&self, c: &Counters, losses: Losses, _: Eval) -> Result<Vec<MetricsRow>, TrainError> {
        Ok(vec![row(c, "policy", &self.window, &self.net, losses)])
    }

    fn evaluated(&self) -> &Net {
        &self.net
    }
}
