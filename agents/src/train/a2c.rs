//! A2C: synchronous n-step advantage actor-critic on a `VecEnv` (eq. 4-5), Stable-Baselines3's
//! defaults (RMSprop lr 7e-4 alpha 0.99 eps 1e-5, 5 steps, gamma 0.99, value coefficient 0.5,
//! gradient-norm clip 0.5).
//!
//! Each update: act for `a2c.n_steps` in every env with one batched forward per step; compute
//! n-step returns and advantages (truncated episodes bootstrap from `V` of their real final
//! observation); evaluate the actions again, with gradient, in the evaluation mode they were
//! sampled in (`agent::onpolicy_terms`); minimise the A2C loss; clip the gradient norm; step. The
//! agent and these pure steps are shared with A2CfD and A2CfDoC ([`crate::train::agent`]).
//!
//! A2CfD's interaction phase is this update with a replayed mini-batch added
//! ([`crate::train::a2cfd`]).

use crate::dataset::Dataset;
use crate::train::agent::{self, Agent, OneAgent, onpolicy_terms};
use crate::train::driver::{Step, Terms, Update, finite};
use crate::train::{TrainConfig, TrainError};

/// A2C's learner: one [`Agent`] ([`OneAgent`] gives it the rest of a `Learner`).
pub(crate) struct A2c<'a> {
    pub config: &'a TrainConfig,
    pub agent: Agent,
}

impl<'a> A2c<'a> {
    /// The envs, network and optimiser of `config`.
    pub fn new(config: &'a TrainConfig, demos: Option<&Dataset>) -> Result<Self, TrainError> {
        Ok(A2c {
            config,
            agent: Agent::new(config, demos)?,
        })
    }
}

impl OneAgent for A2c<'_> {
    /// Act, the on-policy loss, a norm-clipped step.
    fn learn(&mut self, u: Update<'_>) -> Result<Step, TrainError> {
        let (config, agent) = (self.config, &mut self.agent);
        let noise = agent::noise(config, u.rng);
        let seg = agent.play(noise.as_deref(), config)?;
        let onpolicy = onpolicy_terms(&agent.net, &seg, config)?;
        let mut terms: Terms = agent::named(&onpolicy, "");
        let total = finite(u.number, "the loss", &onpolicy.total)?;
        terms.push(("total".into(), total));
        let norm = agent.interaction_step(&onpolicy.total, config, u.env_steps);
        terms.push(("grad_norm".into(), norm));
        Ok(Step::played(&seg, terms))
    }

    fn parts(&self) -> (&Agent, &TrainConfig) {
        (&self.agent, self.config)
    }

    fn parts_mut(&mut self) -> (&mut Agent, &TrainConfig) {
        (&mut self.agent, self.config)
    }
}
