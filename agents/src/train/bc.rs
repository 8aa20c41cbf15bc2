//! BC: supervised imitation of the demonstrations.
//!
//! The demonstration episodes are split into training and validation sets by whole episodes
//! (`bc.validation_fraction`, shuffled with a seed derived from the run's). Each of `bc.updates`
//! Adam updates (at `bc.lr`, by default falling linearly to 0 over the updates:
//! `bc.lr_schedule`) draws a uniform mini-batch of training rows with the run's generator and
//! minimises either the negative log-likelihood of the expert action under the Gaussian policy
//! (mean and log-std both learn) or the squared error of the mean (`bc.loss`), in training mode
//! (dropout, batch statistics). The validation loss (same loss, evaluation mode, all held-out
//! rows) is logged with every metrics row. BC has no env steps: its learning curve is the mean
//! return of the periodic evaluation episodes.

use ocirl_sim::seed::{self, Purpose};
use rand::RngExt;
use tch::{Kind, Tensor};

use crate::dataset::Dataset;
use crate::nets::ActorCritic;
use crate::train::checkpoint::{Loader, NET_FILE, Saver};
use crate::train::config::BcLoss;
use crate::train::driver::{
    Counters, Eval, Learner, Losses, Net, Schedule, Step, Update, finite, row,
};
use crate::train::metrics::{EpisodeWindow, MetricsRow};
use crate::train::optim::{OptimKind, Optimizer};
use crate::train::policy::{env_spec, obs_shape};
use crate::train::{Phase, TrainConfig, TrainError, seed_torch_for_update, torch_generator};

/// Network input rows and expert actions of a dataset.
struct Rows {
    obs: Vec<f32>,
    actions: Vec<f32>,
    dim: usize,
}

impl Rows {
    fn of(d: &Dataset, dim: usize) -> Result<Self, TrainError> {
        let mut obs = Vec::with_capacity(d.len() * dim);
        let mut actions = Vec::with_capacity(2 * d.len());
        for i in 0..d.len() {
            let t = d.get(i).expect("index in range");
            if let Some(r) = t.raster {
                obs.extend(r.iter().map(|&b| f32::from(b) / 255.0));
            }
            obs.extend_from_slice(t.obs);
            actions.extend_from_slice(&t.action);
        }
        if obs.len() != d.len() * dim {
            return Err(TrainError::Demos(format!(
                "demonstration rows do not match the network input width {dim}"
            )));
        }
        Ok(Rows { obs, actions, dim })
    }

    fn len(&self) -> usize {
        self.actions.len() / 2
    }

    fn batch(&self, idx: &[usize]) -> (Tensor, Tensor) {
        let mut o = Vec::with_capacity(idx.len() * self.dim);
        let mut a = Vec::with_capacity(idx.len() * 2);
        for &i in idx {
            o.extend_from_slice(&self.obs[i * self.dim..(i + 1) * self.dim]);
            a.extend_from_slice(&self.actions[2 * i..2 * i + 2]);
        }
        let n = idx.len() as i64;
        (
            Tensor::from_slice(&o).reshape([n, self.dim as i64]),
            Tensor::from_slice(&a).reshape([n, 2]),
        )
    }
}

/// The BC loss of a batch (a scalar with gradient when `train`).
fn bc_loss(
    net: &ActorCritic,
    obs: &Tensor,
    actions: &Tensor,
    loss: BcLoss,
    train: bool,
) -> Result<Tensor, TrainError> {
    let out = net.forward_t(obs, train)?;
    Ok(match loss {
        BcLoss::Nll => -out.dist.log_prob(actions).mean(Kind::Float),
        BcLoss::Mse => (&out.dist.mean - actions).square().mean(Kind::Float),
    })
}

/// Mean validation loss over all held-out rows (evaluation mode), or `None` without any.
fn validation_loss(
    net: &ActorCritic,
    rows: &Rows,
    loss: BcLoss,
) -> Result<Option<f64>, TrainError> {
    let n = rows.len();
    if n == 0 {
        return Ok(None);
    }
    let _g = tch::no_grad_guard();
    let mut sum = 0.0;
    for start in (0..n).step_by(4096) {
        let idx: Vec<usize> = (start..(start + 4096).min(n)).collect();
        let (o, a) = rows.batch(&idx);
        sum += bc_loss(net, &o, &a, loss, false)?.double_value(&[]) * idx.len() as f64;
    }
    Ok(Some(sum / n as f64))
}

/// BC's learner.
pub(crate) struct Bc<'a> {
    config: &'a TrainConfig,
    env: ocirl_sim::Env,
    net: Net,
    opt: Optimizer,
    train_rows: Rows,
    val_rows: Rows,
}

impl<'a> Bc<'a> {
    /// Splits `demos` and builds the network and its Adam.
    pub fn new(config: &'a TrainConfig, demos: &Dataset) -> Result<Self, TrainError> {
        let bc = &config.bc;
        let env = ocirl_sim::Env::new(config.env_config())?;
        demos.check_compatible(&env_spec(&env))?;
        let shape = obs_shape(&env);
        let dim = shape.flat_dim() as usize;
        let (train_set, val_set) = if bc.validation_fraction > 0.0 && demos.episodes() >= 2 {
            let seed = seed::derive(config.seed, Purpose::ValidationSplit, 0);
            demos.split_episodes(bc.validation_fraction, seed)?
        } else {
            (demos.clone(), demos.select_episodes(&[])?)
        };
        if train_set.is_empty() {
            return Err(TrainError::Demos("no training transitions".into()));
        }
        let train_rows = Rows::of(&train_set, dim)?;
        let val_rows = Rows::of(&val_set, dim)?;
        let net = Net::seeded(shape, config)?;
        let opt = Optimizer::new(&net.vs, OptimKind::Adam, bc.lr);
        Ok(Bc {
            config,
            env,
            net,
            opt,
            train_rows,
            val_rows,
        })
    }
}

impl Learner for Bc<'_> {
    fn schedule(&self) -> Schedule {
        Schedule {
            stages: vec![(Phase::Train, self.config.bc.updates)],
            env_steps: 0,
        }
    }

    fn env(&self) -> &ocirl_sim::Env {
        &self.env
    }

    fn load(&mut self, ck: &Loader<'_>) -> Result<(), TrainError> {
        ck.net(NET_FILE, &mut self.net)?;
        ck.optim(&mut self.opt)
    }

    fn save(&self, ck: &mut Saver<'_>) -> Result<(), TrainError> {
        ck.net(NET_FILE, &self.net)?;
        ck.optim(&self.opt)
    }

    /// Dropout masks from the seed and the update number ([`seed_torch_for_update`]).
    fn update(&mut self, u: Update<'_>) -> Result<Step, TrainError> {
        let bc = &self.config.bc;
        let n = self.train_rows.len();
        let batch = bc.batch_size.min(n.max(2));
        let idx: Vec<usize> = (0..batch).map(|_| u.rng.random_range(0..n)).collect();
        let (o, a) = self.train_rows.batch(&idx);
        self.opt
            .set_lr(bc.lr_schedule.at(bc.lr, u.number, bc.updates));
        let loss = {
            let _s = crate::train::timing::span(crate::train::timing::Part::LossBackward);
            let _generator = torch_generator();
            seed_torch_for_update(self.config.seed, u.number);
            bc_loss(&self.net.net, &o, &a, bc.loss, true)?
        };
        let l = finite(u.number, "the BC loss", &loss)?;
        self.opt.zero_grad();
        crate::train::optim::backward(&loss);
        self.opt.step();
        Ok(Step::offline(vec![("bc_loss".into(), l)]))
    }

    /// The row with the validation loss; with an evaluation, its episode columns are the
    /// evaluation's (BC's curve is its evaluation).
    fn rows(
        &self,
        c: &Counters,
        losses: Losses,
        eval: Eval,
    ) -> Result<Vec<MetricsRow>, TrainError> {
        let mut r = row(c, "policy", &EpisodeWindow::new(1), &self.net, losses);
        if let Some(v) = validation_loss(&self.net.net, &self.val_rows, self.config.bc.loss)? {
            r.losses.insert("val_loss".into(), v);
        }
        if let Some((sr, ret)) = eval {
            r.episode_return = Some(ret);
            r.success_rate = Some(sr);
            r.episodes = self.config.log.eval_episodes as u64;
        }
        Ok(vec![r])
    }

    fn evaluated(&self) -> &Net {
        &self.net
    }
}
