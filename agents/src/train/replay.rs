//! The replay memory `D^PER` of A2CfD and A2CfDoC: demonstrations first (never overwritten),
//! then self-generated transitions, sampled in prioritized mini-batches; the mini-batch loss
//! (A2C on one-step TD targets plus `lambda_E * L_E` on demonstrations, eq. 6-8); and its
//! checkpoint file.
//!
//! # The loss of a replayed mini-batch
//!
//! For sampled transitions `(s, a, r, s', terminated)` with importance weights `w`:
//! `y = r + gamma V(s')` (`y = r` when terminated; `V(s')` without gradient), `A = y - V(s)`
//! (detached), and `L = a2c_loss(log pi(a|s), H, V(s), y, A, w) + lambda_E L_E`, where
//! `L_E` is applied only to demonstrations (`lambda_E = 0` on self-generated data, §5.1):
//!
//! - always the continuous adaptation `-log pi(a_E|s)` ([`crate::losses::nll_imitation`]),
//!   with the optional Q-filter (`fd.imitation.q_filter`) comparing the demonstration's
//!   discounted return-to-go in its episode (computed when loading; a truncated demonstration
//!   episode is treated as ending there) with `V(s)`;
//! - plus, when the network has a discrete head (`net.action_grid`), DQfD's large margin on its
//!   scores with margin `fd.imitation.margin` (0.8) against the grid action nearest the
//!   demonstration's `a`. The margin alone would train only the discrete head and the trunk,
//!   never the Gaussian actor that drives, so it comes on top of the NLL term rather than
//!   replacing it.
//!
//! A demonstration's `a` is the action the env was stepped with when it was recorded
//! ([`crate::dataset::Dataset::applied_actions`]: the expert's plus the collector's steering
//! noise), not the expert's noise-free label: `r` and `s'` are that action's outcome, so the
//! TD target, the advantage and the policy gradient credit the right action only with it. The
//! imitation terms (`a_E` above, and the margin's grid action) take the expert's label
//! ([`crate::dataset::Dataset::actions`]), as behaviour cloning does: under CARLA/CoIL's
//! steering noise it is the expert's correction in the perturbed state, and imitating the
//! applied action would imitate the noise. Without noise the two are the same rows.
//!
//! Every forward pass is in evaluation mode, as acting is (`agent::onpolicy_terms`): the TD
//! target and the value it regresses must be one function (with batch norm in training mode
//! `V(s)` used the mini-batch's statistics, `V(s')` the running ones, and A2CfD pre-training
//! diverged), and the policy gradient needs the acting policy's log-probability.
//!
//! New priorities `|y - V(s)|` are written after the optimiser step
//! ([`Replay::set_priorities`] with [`ReplayedLoss::td`]). The importance-sampling exponent
//! `beta` anneals with the interaction's env steps ([`crate::per::PerConfig::beta_at`];
//! `beta0` through pre-training).

use std::collections::BTreeMap;
use std::path::Path;

use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

use crate::dataset::Dataset;
use crate::losses::{a2c_loss, margin_imitation, nll_imitation};
use crate::nets::{ActionGrid, ActorCritic};
use crate::per::{PerSnapshot, PrioritizedReplay, Sample};
use crate::returns::td_targets;
use crate::train::rollout::Segment;
use crate::train::timing::{Part, span};
use crate::train::{TrainConfig, TrainError};

/// One stored transition. Rewards are in env units (scaled when used).
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// Network input row of `s`.
    pub obs: Vec<f32>,
    /// The action the env was stepped with (for demonstrations the applied one, expert plus
    /// noise), in `[-1, 1]`.
    pub action: [f32; 2],
    /// Reward, env units.
    pub reward: f32,
    /// Network input row of the real `s'`.
    pub next_obs: Vec<f32>,
    /// The MDP ended after this transition.
    pub terminated: bool,
    /// Discounted return-to-go in env units (demonstrations; 0 for self-generated).
    pub mc_return: f32,
}

/// A mini-batch as tensors.
#[derive(Debug)]
pub struct Batch {
    /// `[B, D]`.
    pub obs: Tensor,
    /// `[B, D]`.
    pub next_obs: Tensor,
    /// `[B, 2]` the actions taken (the applied ones for demonstrations): the A2C and TD terms'.
    pub actions: Tensor,
    /// `[B, 2]` what the imitation terms imitate where it differs from `actions`: the expert's
    /// label of each demonstration (its action before the steering noise), the action itself
    /// for self-generated rows. `None` when every row's label is its action.
    pub labels: Option<Tensor>,
    /// `[B]` scaled rewards.
    pub rewards: Vec<f32>,
    /// `[B]`.
    pub terminated: Vec<bool>,
    /// `[B]` scaled returns-to-go.
    pub mc_return: Tensor,
    /// `[B]` importance weights.
    pub weights: Tensor,
    /// `[B]` demonstration flags.
    pub is_demo: Tensor,
    /// `[B]` nearest grid action of each action (with a discrete head).
    pub grid_actions: Option<Tensor>,
}

/// Turns a PER sample into tensors (rows in sample order). `demo_labels[i]` is the expert's
/// label of demonstration slot `i` (empty: the labels are the actions).
pub fn assemble(
    per: &PrioritizedReplay<Transition>,
    sample: &Sample,
    dim: usize,
    reward_scale: f64,
    grid: Option<&ActionGrid>,
    demo_labels: &[[f32; 2]],
) -> Result<Batch, TrainError> {
    let n = sample.indices.len();
    let mut obs = Vec::with_capacity(n * dim);
    let mut next = Vec::with_capacity(n * dim);
    let mut actions = Vec::with_capacity(2 * n);
    let mut labels = Vec::with_capacity(2 * n);
    let mut rewards = Vec::with_capacity(n);
    let mut terminated = Vec::with_capacity(n);
    let mut mc = Vec::with_capacity(n);
    let mut grid_idx = Vec::with_capacity(n);
    for &i in &sample.indices {
        let t = per.get(i).ok_or(crate::per::PerError::Index {
            index: i,
            len: per.len(),
        })?;
        if t.obs.len() != dim || t.next_obs.len() != dim {
            return Err(TrainError::Demos(format!(
                "replay slot {i} holds a {}-wide observation, the network takes {dim}",
                t.obs.len()
            )));
        }
        let label = match demo_labels.get(i) {
            Some(l) if per.is_demo(i) => *l,
            _ => t.action,
        };
        obs.extend_from_slice(&t.obs);
        next.extend_from_slice(&t.next_obs);
        actions.extend_from_slice(&t.action);
        labels.extend_from_slice(&label);
        rewards.push((f64::from(t.reward) * reward_scale) as f32);
        terminated.push(t.terminated);
        mc.push((f64::from(t.mc_return) * reward_scale) as f32);
        if let Some(g) = grid {
            grid_idx.push(g.nearest(label) as i64);
        }
    }
    let same = labels
        .iter()
        .zip(&actions)
        .all(|(a, b)| a.to_bits() == b.to_bits());
    let (n, d) = (n as i64, dim as i64);
    Ok(Batch {
        obs: Tensor::from_slice(&obs).reshape([n, d]),
        next_obs: Tensor::from_slice(&next).reshape([n, d]),
        actions: Tensor::from_slice(&actions).reshape([n, 2]),
        labels: (!same).then(|| Tensor::from_slice(&labels).reshape([n, 2])),
        rewards,
        terminated,
        mc_return: Tensor::from_slice(&mc),
        weights: Tensor::from_slice(&sample.weights),
        is_demo: Tensor::from_slice(&sample.is_demo),
        grid_actions: grid.map(|_| Tensor::from_slice(&grid_idx)),
    })
}

/// The replay memory with its mini-batch loss (see the [module documentation](self)).
pub struct Replay {
    per: PrioritizedReplay<Transition>,
    dim: usize,
    /// The expert's label of each demonstration slot (slot `i` holds demonstration `i`): what
    /// the imitation terms imitate. Not saved with the replay: [`Replay::label_demos`] takes
    /// it from the dataset again after a load.
    demo_labels: Vec<[f32; 2]>,
}

impl Replay {
    /// An empty replay of `config.per` for `dim`-wide network inputs.
    pub fn new(config: &TrainConfig, dim: usize) -> Result<Self, TrainError> {
        Ok(Replay {
            per: PrioritizedReplay::new(config.per.clone())?,
            dim,
            demo_labels: Vec::new(),
        })
    }

    /// The prioritized buffer.
    pub fn per(&self) -> &PrioritizedReplay<Transition> {
        &self.per
    }

    /// Loads every demonstration (with its discounted return-to-go) into the protected part.
    /// The buffer must keep room for self-generated data. Each transition takes the
    /// demonstration's *applied* action ([`TransitionRef::applied_action`]), the one its reward
    /// and next state came from (the A2C and TD terms); the expert's label goes to
    /// [`Replay::demo_labels`] for the imitation terms (module docs).
    ///
    /// [`TransitionRef::applied_action`]: crate::dataset::TransitionRef::applied_action
    pub fn push_demos(&mut self, demos: &Dataset, gamma: f64) -> Result<(), TrainError> {
        let cap = self.per.config().capacity;
        if demos.len() >= cap {
            return Err(TrainError::Demos(format!(
                "{} demonstration transitions do not leave room in a replay of capacity {cap} \
                 (raise per.capacity or use fewer episodes)",
                demos.len()
            )));
        }
        let mc = returns_to_go(demos, gamma);
        for (i, &mc_i) in mc.iter().enumerate() {
            let t = demos.get(i).expect("index in range");
            let row = |v: &[f32], r: Option<&[u8]>| {
                let mut out = Vec::with_capacity(self.dim);
                if let Some(r) = r {
                    out.extend(r.iter().map(|&b| f32::from(b) / 255.0));
                }
                out.extend_from_slice(v);
                out
            };
            let obs = row(t.obs, t.raster);
            if obs.len() != self.dim {
                return Err(TrainError::Demos(format!(
                    "demonstration rows are {} wide, the network takes {}",
                    obs.len(),
                    self.dim
                )));
            }
            self.demo_labels.push(t.action);
            self.per.push_demo(Transition {
                obs,
                action: t.applied_action,
                reward: t.reward,
                next_obs: row(t.next_obs, t.next_raster),
                terminated: t.terminated,
                mc_return: mc_i,
            })?;
        }
        Ok(())
    }

    /// The expert's label of each demonstration slot.
    pub fn demo_labels(&self) -> &[[f32; 2]] {
        &self.demo_labels
    }

    /// Takes the expert's labels of the demonstration slots from `demos`, the dataset the
    /// replay was filled from (after [`Replay::load`], which does not store them). A dataset
    /// of another length leaves the replay unlabelled (the imitation terms then see the applied
    /// actions) for the caller to refuse, as a start from `fd.pretrained` does; one of the same
    /// length whose transitions are not the replay's is an error.
    pub fn label_demos(&mut self, demos: &Dataset) -> Result<(), TrainError> {
        let n = self.per.n_demo();
        self.demo_labels.clear();
        if demos.len() != n {
            return Ok(());
        }
        let (labels, applied) = (demos.actions(), demos.applied_actions());
        for i in 0..n {
            let t = self.per.get(i).expect("demonstration slots come first");
            let row = [applied[2 * i], applied[2 * i + 1]];
            if t.action != row || t.reward != demos.rewards()[i] {
                return Err(TrainError::Demos(format!(
                    "replay slot {i} is not demonstration {i} of the dataset: the replay was \
                     filled from other demonstrations"
                )));
            }
        }
        self.demo_labels = (0..n).map(|i| [labels[2 * i], labels[2 * i + 1]]).collect();
        Ok(())
    }

    /// Stores every transition of a segment (time-major order).
    pub fn push_segment(&mut self, seg: &Segment) -> Result<(), TrainError> {
        let _s = span(Part::Replay);
        let d = seg.dim;
        for t in 0..seg.t {
            for b in 0..seg.b {
                let i = t * seg.b + b;
                self.per.push(Transition {
                    obs: seg.obs[i * d..(i + 1) * d].to_vec(),
                    action: [seg.env_actions[2 * i], seg.env_actions[2 * i + 1]],
                    reward: seg.raw_rewards[i],
                    next_obs: seg.next_obs[i * d..(i + 1) * d].to_vec(),
                    terminated: seg.terminated[i],
                    mc_return: 0.0,
                })?;
            }
        }
        Ok(())
    }

    /// Samples a prioritized mini-batch of `fd.batch_size` for `net` (the grid actions of its
    /// discrete head, if any). The importance-sampling exponent is
    /// [`PerConfig::beta_at`](crate::per::PerConfig::beta_at) the run's interaction env steps
    /// so far (`beta0` through pre-training, 1 at `per.beta_anneal_steps`).
    pub fn sample(
        &self,
        net: &ActorCritic,
        config: &TrainConfig,
        rng: &mut ChaCha8Rng,
        env_steps: u64,
    ) -> Result<Sampled, TrainError> {
        let _s = span(Part::Replay);
        let beta = self.per.config().beta_at(env_steps);
        let sample = self.per.sample(config.fd.batch_size, beta, rng)?;
        let grid = net.action_grid().cloned();
        let batch = assemble(
            &self.per,
            &sample,
            self.dim,
            config.reward_scale,
            grid.as_ref(),
            &self.demo_labels,
        )?;
        Ok(Sampled {
            batch,
            beta,
            slots: sample.indices,
        })
    }

    /// Writes the new priorities of a mini-batch's slots from its TD errors
    /// ([`ReplayedLoss::td`]), after the optimiser step.
    pub fn set_priorities(&mut self, slots: &[usize], td: &[f32]) -> Result<(), TrainError> {
        let _s = span(Part::Replay);
        self.per.update_priorities(slots, td)?;
        Ok(())
    }

    /// Writes the buffer (items, priorities, cursor) to `path` (`.safetensors`).
    pub fn save(&self, path: &Path) -> Result<(), TrainError> {
        let s = self.per.snapshot();
        let n = s.items.len() as i64;
        let d = self.dim as i64;
        let flat = |f: &dyn Fn(&Transition) -> &[f32]| -> Vec<f32> {
            s.items.iter().flat_map(|t| f(t).iter().copied()).collect()
        };
        let obs = flat(&|t| &t.obs);
        let next = flat(&|t| &t.next_obs);
        let actions = flat(&|t| &t.action);
        let rewards: Vec<f32> = s.items.iter().map(|t| t.reward).collect();
        let term: Vec<u8> = s.items.iter().map(|t| u8::from(t.terminated)).collect();
        let mc: Vec<f32> = s.items.iter().map(|t| t.mc_return).collect();
        let meta = [s.n_demo as i64, s.ring as i64, d];
        let tensors: Vec<(&str, Tensor)> = vec![
            ("obs", Tensor::from_slice(&obs).reshape([n, d])),
            ("next_obs", Tensor::from_slice(&next).reshape([n, d])),
            ("actions", Tensor::from_slice(&actions).reshape([n, 2])),
            ("rewards", Tensor::from_slice(&rewards)),
            ("terminated", Tensor::from_slice(&term)),
            ("mc_return", Tensor::from_slice(&mc)),
            ("priorities", Tensor::from_slice(&s.priorities)),
            ("max_priority", Tensor::from_slice(&[s.max_priority])),
            ("meta", Tensor::from_slice(&meta)),
        ];
        let refs: Vec<(&str, &Tensor)> = tensors.iter().map(|(k, t)| (*k, t)).collect();
        Tensor::write_safetensors(&refs, path).map_err(|e| TrainError::io(path, e))
    }

    /// Reads a buffer written by [`Replay::save`] for the run's `config`.
    pub fn load(path: &Path, config: &TrainConfig, dim: usize) -> Result<Self, TrainError> {
        let corrupt = |message: String| TrainError::checkpoint(path, message);
        let file: BTreeMap<String, Tensor> = Tensor::read_safetensors(path)
            .map_err(|e| corrupt(e.to_string()))?
            .into_iter()
            .collect();
        let f32s = |k: &str| column::<f32>(&file, k).map_err(corrupt);
        let meta = column::<i64>(&file, "meta").map_err(corrupt)?;
        if meta.len() != 3 || meta[2] != dim as i64 {
            return Err(corrupt(format!(
                "replay meta {meta:?} does not fit a {dim}-wide network input"
            )));
        }
        let (obs, next, actions) = (f32s("obs")?, f32s("next_obs")?, f32s("actions")?);
        let rewards = f32s("rewards")?;
        let mc = f32s("mc_return")?;
        let term = column::<u8>(&file, "terminated").map_err(corrupt)?;
        let priorities = column::<f64>(&file, "priorities").map_err(corrupt)?;
        let max_p = column::<f64>(&file, "max_priority").map_err(corrupt)?;
        let n = rewards.len();
        if obs.len() != n * dim
            || next.len() != n * dim
            || actions.len() != 2 * n
            || term.len() != n
            || mc.len() != n
            || priorities.len() != n
            || max_p.len() != 1
        {
            return Err(corrupt("replay columns have inconsistent lengths".into()));
        }
        let items = (0..n)
            .map(|i| Transition {
                obs: obs[i * dim..(i + 1) * dim].to_vec(),
                action: [actions[2 * i], actions[2 * i + 1]],
                reward: rewards[i],
                next_obs: next[i * dim..(i + 1) * dim].to_vec(),
                terminated: term[i] != 0,
                mc_return: mc[i],
            })
            .collect();
        let snapshot = PerSnapshot {
            config: config.per.clone(),
            items,
            n_demo: usize::try_from(meta[0]).map_err(|e| corrupt(e.to_string()))?,
            priorities,
            ring: usize::try_from(meta[1]).map_err(|e| corrupt(e.to_string()))?,
            max_priority: max_p[0],
        };
        let per = PrioritizedReplay::from_snapshot(snapshot).map_err(|e| corrupt(e.to_string()))?;
        Ok(Replay {
            per,
            dim,
            demo_labels: Vec::new(),
        })
    }
}

/// A mini-batch sampled from the replay ([`Replay::sample`]).
pub struct Sampled {
    /// Its tensors.
    pub batch: Batch,
    /// The importance-sampling exponent it was drawn with.
    pub beta: f64,
    /// The replay slots it came from, in row order (for [`Replay::set_priorities`]).
    pub slots: Vec<usize>,
}

/// The loss of a replayed mini-batch ([`replayed_loss`]).
pub struct ReplayedLoss {
    /// The loss, with gradient.
    pub total: Tensor,
    /// Every term of it, for logging.
    pub terms: Vec<(String, f64)>,
    /// `y - V(s)` of each row: its new priority.
    pub td: Vec<f32>,
}

/// The loss of a replayed mini-batch (eq. 6-8, see the [module documentation](self)): A2C on
/// one-step TD targets with the importance weights, plus `imitation_scale * lambda_E` times
/// the imitation terms on its demonstrations (`imitation_scale` is 1 but for DAPG's decay,
/// [`crate::train::finetune::imitation_scale`]); with every term of it for logging and the TD
/// errors.
pub fn replayed_loss(
    net: &ActorCritic,
    sampled: &Sampled,
    config: &TrainConfig,
    imitation_scale: f64,
) -> Result<ReplayedLoss, TrainError> {
    let (b, beta) = (&sampled.batch, sampled.beta);
    let _s = span(Part::LossBackward);
    // Evaluation mode, like the TD target's `V(s')` below (see the module docs).
    let e = net.evaluate_actions(&b.obs, &b.actions, false)?;
    // The imitation term imitates the expert's labels (the A2C term below credits the
    // actions that were taken); without noise they are the same rows and the same tensor.
    let label_log_prob = match &b.labels {
        Some(labels) => Some(e.dist.log_prob(labels)),
        None => None,
    };
    let next_v: Vec<f32> = {
        let _g = tch::no_grad_guard();
        Vec::try_from(&net.value(&b.next_obs, false)?)?
    };
    let y = td_targets(&b.rewards, &next_v, &b.terminated, config.a2c.gamma as f32)?;
    let y = Tensor::from_slice(&y);
    let adv = &y - e.value.detach();
    let a2c = a2c_loss(
        &e.log_prob,
        &e.entropy,
        &e.value,
        &y,
        &adv,
        Some(&b.weights),
        &config.a2c.loss,
    )?;
    let imit = &config.fd.imitation;
    let nll = nll_imitation(
        label_log_prob.as_ref().unwrap_or(&e.log_prob),
        &b.is_demo,
        imit.q_filter.then_some((&b.mc_return, &e.value)),
        Some(&b.weights),
        imit,
    )?;
    let imitation = |weighted: &Tensor| {
        if imitation_scale == 1.0 {
            weighted.shallow_clone()
        } else {
            weighted * imitation_scale
        }
    };
    let mut total = &a2c.total + imitation(&nll.weighted);
    let mut values: Vec<(String, f64)> = a2c
        .values()
        .into_iter()
        .map(|(k, v)| (if k == "total" { "a2c_total" } else { k }.to_string(), v))
        .collect();
    values.extend(nll.values().into_iter().map(|(k, v)| (k.to_string(), v)));
    if let (Some(logits), Some(idx)) = (&e.logits, &b.grid_actions) {
        let m = margin_imitation(logits, idx, &b.is_demo, Some(&b.weights), imit)?;
        total += imitation(&m.weighted);
        values.push(("margin_loss".into(), m.loss.double_value(&[])));
    }
    values.push(("per_beta".into(), beta));
    values.push((
        "demo_fraction".into(),
        b.is_demo
            .to_kind(Kind::Float)
            .mean(Kind::Float)
            .double_value(&[]),
    ));
    let td: Vec<f32> = Vec::try_from(&a2c.td_error)?;
    Ok(ReplayedLoss {
        total,
        terms: values,
        td,
    })
}

/// Column `k` of a replay file, flattened; the error names it.
fn column<T: tch::kind::Element + Copy>(
    file: &BTreeMap<String, Tensor>,
    k: &str,
) -> Result<Vec<T>, String> {
    let t = file
        .get(k)
        .ok_or_else(|| format!("replay file lacks `{k}`"))?;
    Vec::try_from(&t.flatten(0, -1)).map_err(|e| format!("`{k}`: {e}"))
}

/// Discounted return-to-go of every demonstration row within its episode (env units).
pub fn returns_to_go(demos: &Dataset, gamma: f64) -> Vec<f32> {
    let mut by_episode: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, &e) in demos.episode().iter().enumerate() {
        by_episode.entry(e).or_default().push(i);
    }
    let mut out = vec![0.0f32; demos.len()];
    let rewards = demos.rewards();
    for rows in by_episode.values() {
        let mut g = 0.0f64;
        for &i in rows.iter().rev() {
            g = f64::from(rewards[i]) + gamma * g;
            out[i] = g as f32;
        }
    }
    out
}
