//! A2CfD: A2C from demonstrations (§5.1, eq. 6-8).
//!
//! 1. **Pre-training** (`fd.pretrain_updates` = k updates, `Agent::pretrain`): the replay
//!    holds only the demonstrations; each update samples a prioritized mini-batch and minimises
//!    the A2C loss on one-step TD targets plus `lambda_E * L_E` ([`crate::train::replay`]), with
//!    RMSprop at `fd.pretrain_lr` (by default falling linearly to 0 over the k updates:
//!    `fd.pretrain_lr_schedule`) and the gradient-norm clip.
//! 2. **Training while interacting** (`A2cfd::learn`): A2C's acting and on-policy loss
//!    ([`crate::train::a2c`], through the shared `agent.rs`), where every update
//!    also stores the segment's transitions in the replay (replacing the oldest, or the
//!    lowest-priority, self-generated ones; demonstrations stay) and adds the loss of a
//!    replayed mini-batch of demonstrations and self-generated transitions (`lambda_E` only on
//!    demonstrations) to `fd.onpolicy_coef` times the on-policy loss (`loss`).
//!
//! With `fd.pretrained` a run starts where another run's pre-training ended (`pretrained`).

use std::path::PathBuf;

use tch::Tensor;

use crate::dataset::Dataset;
use crate::losses::A2cTerms;
use crate::train::agent::{self, Agent, OneAgent, onpolicy_terms};
use crate::train::checkpoint::{CHECKPOINT_DIR, CONFIG_FILE, Loader, Saver, State, read_state};
use crate::train::driver::{Learner, Step, Terms, Update, finite};
use crate::train::finetune;
use crate::train::replay::{Replay, ReplayedLoss, replayed_loss};
use crate::train::{Algo, Phase, TrainConfig, TrainError};

/// A2CfD's learner: one [`Agent`] and the replay `D^PER` ([`OneAgent`] gives it the rest of
/// a `Learner`).
pub(crate) struct A2cfd<'a> {
    pub config: &'a TrainConfig,
    pub agent: Agent,
    pub demos: &'a Dataset,
    pub replay: Replay,
}

impl<'a> A2cfd<'a> {
    /// The agent's envs, network and optimiser, and the (empty) replay of `config`.
    pub fn new(config: &'a TrainConfig, demos: &'a Dataset) -> Result<Self, TrainError> {
        let agent = Agent::new(config, Some(demos))?;
        let replay = Replay::new(config, agent.envs.dim())?;
        Ok(A2cfd {
            config,
            agent,
            demos,
            replay,
        })
    }
}

impl OneAgent for A2cfd<'_> {
    fn parts(&self) -> (&Agent, &TrainConfig) {
        (&self.agent, self.config)
    }

    fn parts_mut(&mut self) -> (&mut Agent, &TrainConfig) {
        (&mut self.agent, self.config)
    }

    /// Pre-training, then the interaction; the driver sets `fd.pretrain_lr`, then `a2c.lr`.
    fn pretrain_updates(&self) -> Option<u64> {
        Some(self.config.fd.pretrain_updates)
    }

    /// The demonstrations go into the replay, or the run starts from `fd.pretrained`.
    fn start_run(&mut self) -> Result<Option<(State, PathBuf)>, TrainError> {
        let Some((st, dir)) = pretrained(self.config)? else {
            self.replay.push_demos(self.demos, self.config.a2c.gamma)?;
            return Ok(None);
        };
        self.load(&Loader::new(&dir, &st))?;
        check_pretrained_demos(self.config, &self.replay, self.demos)?;
        Ok(Some((st, dir)))
    }

    /// The replay, its demonstrations labelled.
    fn load_more(&mut self, ck: &Loader<'_>) -> Result<(), TrainError> {
        self.replay = ck.replay(self.config, self.agent.envs.dim())?;
        self.replay.label_demos(self.demos)
    }

    fn save_more(&self, ck: &mut Saver<'_>) -> Result<(), TrainError> {
        ck.replay(&self.replay)
    }

    fn learn(&mut self, u: Update<'_>) -> Result<Step, TrainError> {
        let (config, agent, replay) = (self.config, &mut self.agent, &mut self.replay);
        if u.phase == Phase::Pretrain {
            return agent.pretrain(replay, config, u);
        }
        if u.env_steps == 0 {
            finetune::begin_rl(agent, config)?;
        }
        // Act; store the segment; the on-policy loss plus a replayed mini-batch's; a
        // norm-clipped step at the interaction's learning rates (the recipe's warm-ups, when
        // set: `fd.finetune`); the mini-batch's new priorities.
        let noise = agent::noise(config, u.rng);
        let seg = agent.play(noise.as_deref(), config)?;
        let onpolicy = onpolicy_terms(&agent.net, &seg, config)?;
        replay.push_segment(&seg)?;
        let sampled = replay.sample(&agent.net.net, config, u.rng, u.env_steps)?;
        let imitation = finetune::imitation_scale(config, u.env_steps);
        let replayed = replayed_loss(&agent.net.net, &sampled, config, imitation)?;
        let (total, mut terms) = loss(&onpolicy, &replayed, config, u.number, "the loss")?;
        let norm = agent.interaction_step(&total, config, u.env_steps);
        replay.set_priorities(&sampled.slots, &replayed.td)?;
        terms.push(("grad_norm".into(), norm));
        Ok(Step::played(&seg, terms))
    }
}

/// The loss of an interaction update (eq. 6-8): `fd.onpolicy_coef` times the on-policy loss
/// plus the loss of the `replayed` mini-batch ([`replayed_loss`]); with its terms (the
/// on-policy ones as `onpolicy_*`, the replayed ones, `total` checked finite at update
/// `update`, naming the loss `what`).
pub(crate) fn loss(
    onpolicy: &A2cTerms,
    replayed: &ReplayedLoss,
    config: &TrainConfig,
    update: u64,
    what: &str,
) -> Result<(Tensor, Terms), TrainError> {
    let mut terms = agent::named(onpolicy, "onpolicy_");
    terms.extend(replayed.terms.iter().cloned());
    let total = &onpolicy.total * config.fd.onpolicy_coef + &replayed.total;
    terms.push(("total".into(), finite(update, what, &total)?));
    Ok((total, terms))
}

/// The start of a fresh A2CfD or A2CfDoC run with `fd.pretrained`: that run's finished
/// pre-training (an A2CfD run with `env_steps = 0`, its checkpoint at update
/// `fd.pretrain_updates`, this run's pre-training settings), whose checkpoint the learner
/// loads (then [`check_pretrained_demos`]); `None` without `fd.pretrained`.
pub(crate) fn pretrained(config: &TrainConfig) -> Result<Option<(State, PathBuf)>, TrainError> {
    let Some(src) = &config.fd.pretrained else {
        return Ok(None);
    };
    let bad = |message: String| TrainError::Pretrained {
        path: src.clone(),
        message,
    };
    let cfg_path = src.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&cfg_path).map_err(|e| {
        bad(format!(
            "cannot read {} ({e}); expected the run directory of a pre-training \
             (`ocirl train --algo a2cfd --set env_steps=0`)",
            cfg_path.display()
        ))
    })?;
    let theirs = TrainConfig::from_toml_str(&text, &cfg_path.display().to_string())?;
    if theirs.algo != Algo::A2cfd || theirs.env_steps != 0 {
        return Err(bad(format!(
            "is a {} run with env_steps = {}, not a pre-training (a2cfd with env_steps = 0)",
            theirs.algo, theirs.env_steps
        )));
    }
    let (a, b) = (theirs.pretraining_view(), config.pretraining_view());
    if a != b {
        return Err(bad(format!(
            "its pre-training settings differ from this run's: {}",
            a.differences(&b, "it has", "this run")
        )));
    }
    let dir = src.join(CHECKPOINT_DIR);
    let st = read_state(&dir, Algo::A2cfd)?;
    let k = config.fd.pretrain_updates;
    if st.phase != Phase::Pretrain || st.updates != k {
        return Err(bad(format!(
            "its pre-training has not finished: the checkpoint is at update {} of {k}",
            st.updates
        )));
    }
    Ok(Some((st, dir)))
}

/// After loading `fd.pretrained` ([`pretrained`]): its replay must hold as many demonstration
/// transitions as this run has.
pub(crate) fn check_pretrained_demos(
    config: &TrainConfig,
    replay: &Replay,
    demos: &Dataset,
) -> Result<(), TrainError> {
    let n_demo = replay.per().n_demo();
    if n_demo != demos.len() {
        return Err(TrainError::Pretrained {
            path: config.fd.pretrained.clone().unwrap_or_default(),
            message: format!(
                "it pre-trained on {n_demo} demonstration transitions, this run has {}",
                demos.len()
            ),
        });
    }
    Ok(())
}
