//! A2CfD: A2C from demonstrations (§5.1, eq. 6-8).
//!
//! 1. **Pre-training** (`fd.pretrain_updates` = k updates, `A2cfd::update`): the replay
//!    holds only the demonstrations; each update samples a prioritized mini-batch and minimises
//!    the A2C loss on one-step TD targets plus `lambda_E * L_E` ([`crate::train::replay`]), with
//!    RMSprop at `fd.pretrain_lr` (by default falling linearly to 0 over the k updates:
//!    `fd.pretrain_lr_schedule`) and the gradient-norm clip.
//! 2. **Training while interacting**: A2C's update ([`crate::train::a2c`]), where every update
//!    also stores the segment's transitions in the replay (replacing the oldest, or the
//!    lowest-priority, self-generated ones; demonstrations stay) and adds the loss of a
//!    replayed mini-batch of demonstrations and self-generated transitions (`lambda_E` only on
//!    demonstrations) to `fd.onpolicy_coef` times the on-policy loss.
//!
//! With `fd.pretrained` a run starts where another run's pre-training ended (`start`).

use std::path::PathBuf;

use tch::Tensor;

use crate::dataset::Dataset;
use crate::train::a2c::{A2c, onpolicy_terms, plan};
use crate::train::checkpoint::{CHECKPOINT_DIR, CONFIG_FILE, Loader, Saver, State, read_state};
use crate::train::driver::{
    Counters, Eval, Learner, Losses, Net, Plan, Step, Terms, Update, finite,
};
use crate::train::metrics::MetricsRow;
use crate::train::replay::Replay;
use crate::train::rollout::Segment;
use crate::train::{Algo, Phase, TrainConfig, TrainError};

/// A fresh A2CfD or A2CfDoC run's start ([`Learner::start`]): without `fd.pretrained` the
/// demonstrations go into the replay `replay(learner)`; with it, `learner` loads that run's
/// finished pre-training (an A2CfD run with `env_steps = 0`, its checkpoint at update
/// `fd.pretrain_updates`, this run's pre-training settings, as many demonstration
/// transitions), whose checkpoint is returned.
pub(crate) fn start<L: Learner>(
    learner: &mut L,
    replay: fn(&mut L) -> &mut Replay,
    config: &TrainConfig,
    demos: &Dataset,
) -> Result<Option<(State, PathBuf)>, TrainError> {
    let Some(src) = &config.fd.pretrained else {
        replay(learner).push_demos(demos, config.a2c.gamma)?;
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
    learner.load(&Loader::new(&dir, &st))?;
    let n_demo = replay(learner).per().n_demo();
    if n_demo != demos.len() {
        return Err(bad(format!(
            "it pre-trained on {n_demo} demonstration transitions, this run has {}",
            demos.len()
        )));
    }
    Ok(Some((st, dir)))
}

/// A2CfD's learner: A2C's with the replay.
pub(crate) struct A2cfd<'a> {
    pub a2c: A2c<'a>,
    pub demos: &'a Dataset,
    pub replay: Replay,
}

impl<'a> A2cfd<'a> {
    /// A2C's envs, network and optimiser, and the (empty) replay of `config`.
    pub fn new(config: &'a TrainConfig, demos: &'a Dataset) -> Result<Self, TrainError> {
        let a2c = A2c::new(config, Some(demos))?;
        let replay = Replay::new(config, a2c.envs.dim())?;
        Ok(A2cfd { a2c, demos, replay })
    }

    /// The loss of an interaction update (eq. 6-8): `fd.onpolicy_coef` times the on-policy
    /// loss of `seg` plus the loss of a replayed mini-batch sampled after `stored` went into
    /// the replay; with its terms (`total` checked finite, naming the loss `what`).
    pub fn loss(
        &mut self,
        seg: &Segment,
        stored: &[&Segment],
        u: &mut Update<'_>,
        what: &str,
    ) -> Result<(Tensor, Terms), TrainError> {
        let (net, config, replay) = (&self.a2c.net, self.a2c.config, &mut self.replay);
        let onpolicy = onpolicy_terms(net, seg, config)?;
        for s in stored {
            replay.push_segment(s)?;
        }
        let (replayed, replayed_terms) = replay.step_loss(&net.net, config, u.rng, u.env_steps)?;
        let mut terms: Terms = onpolicy
            .values()
            .into_iter()
            .map(|(k, v)| (format!("onpolicy_{k}"), v))
            .collect();
        terms.extend(replayed_terms);
        let total = &onpolicy.total * config.fd.onpolicy_coef + &replayed;
        terms.push(("total".into(), finite(u.number, what, &total)?));
        Ok((total, terms))
    }
}

impl Learner for A2cfd<'_> {
    fn plan(&self) -> Plan {
        plan(self.a2c.config, Some(self.a2c.config.fd.pretrain_updates))
    }

    fn env(&self) -> &ocirl_sim::Env {
        self.a2c.env()
    }

    fn start(&mut self) -> Result<Option<(State, PathBuf)>, TrainError> {
        let (config, demos) = (self.a2c.config, self.demos);
        start(self, |l| &mut l.replay, config, demos)
    }

    fn load(&mut self, ck: &Loader<'_>) -> Result<(), TrainError> {
        self.a2c.load(ck)?;
        self.replay = ck.replay(self.a2c.config, self.a2c.envs.dim())?;
        self.replay.label_demos(self.demos)
    }

    /// A2C's files and the replay.
    fn save(&self, ck: &mut Saver<'_>) -> Result<(), TrainError> {
        self.a2c.save(ck)?;
        ck.replay(&self.replay)
    }

    fn begin_stage(&mut self, phase: Phase) -> Result<(), TrainError> {
        self.a2c.begin_stage(phase)
    }

    fn begin_segment(&mut self, env_seed: u64) -> Result<(), TrainError> {
        self.a2c.begin_segment(env_seed)
    }

    fn update(&mut self, mut u: Update<'_>) -> Result<Step, TrainError> {
        let config = self.a2c.config;
        let replay = &mut self.replay;
        if u.phase == Phase::Pretrain {
            // The loss of a replayed mini-batch, a norm-clipped gradient step, new priorities.
            let (loss, mut terms) =
                replay.step_loss(&self.a2c.net.net, config, u.rng, u.env_steps)?;
            let total = finite(u.number, "the pre-training loss", &loss)?;
            let fd = &config.fd;
            let lr = fd
                .pretrain_lr_schedule
                .at(fd.pretrain_lr, u.number, fd.pretrain_updates);
            self.a2c.opt.set_lr(lr);
            let norm = self.a2c.opt.descend(&loss, config.a2c.max_grad_norm);
            replay.commit_priorities()?;
            terms.push(("total".into(), total));
            terms.push(("grad_norm".into(), norm));
            return Ok(Step::offline(terms));
        }
        let seg = self.a2c.play(u.rng)?;
        let (total, mut terms) = self.loss(&seg, &[&seg], &mut u, "the loss")?;
        self.a2c.set_interaction_lr(u.env_steps);
        let norm = self.a2c.opt.descend(&total, config.a2c.max_grad_norm);
        self.replay.commit_priorities()?;
        terms.push(("grad_norm".into(), norm));
        Ok(Step::played(&seg, terms))
    }

    fn rows(
        &self,
        c: &Counters,
        losses: Losses,
        eval: Eval,
    ) -> Result<Vec<MetricsRow>, TrainError> {
        self.a2c.rows(c, losses, eval)
    }

    fn evaluated(&self) -> &Net {
        &self.a2c.net
    }
}
