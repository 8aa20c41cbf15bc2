//! BC: supervised imitation of the demonstrations.
//!
//! The demonstration episodes are split into training and validation sets by whole episodes
//! (`bc.validation_fraction`, shuffled with a seed derived from the run's). Each of `bc.updates`
//! Adam updates draws a uniform mini-batch of training rows with the run's generator and
//! minimises either the negative log-likelihood of the expert action under the Gaussian policy
//! (mean and log-std both learn) or the squared error of the mean (`bc.loss`), in training mode
//! (dropout, batch statistics). The validation loss (same loss, evaluation mode, all held-out
//! rows) is logged with every metrics row. BC has no env steps: its learning curve is the mean
//! return of the periodic evaluation episodes.

use rand::RngExt;
use tch::{Kind, Tensor};

use crate::dataset::Dataset;
use crate::nets::ActorCritic;
use crate::train::common::{
    Counters, Net, Rates, finite, fresh_rng, load_net, log_row, restore, row, save_net, state,
    write_policy,
};
use crate::train::config::BcLoss;
use crate::train::metrics::{EpisodeWindow, LossMeans};
use crate::train::optim::{OptimKind, Optimizer};
use crate::train::policy::{env_spec, obs_shape};
use crate::train::{
    Context, Outcome, Phase, TrainError, derive_seed, seed_torch_for_update, torch_generator,
};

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
    let chunk = 4096;
    let mut start = 0;
    while start < n {
        let end = (start + chunk).min(n);
        let idx: Vec<usize> = (start..end).collect();
        let (o, a) = rows.batch(&idx);
        sum += bc_loss(net, &o, &a, loss, false)?.double_value(&[]) * (end - start) as f64;
        start = end;
    }
    Ok(Some(sum / n as f64))
}

/// Runs BC.
pub(crate) fn run(ctx: &mut Context<'_, '_>, demos: &Dataset) -> Result<Outcome, TrainError> {
    let config = ctx.config;
    let bc = &config.bc;
    let env = ocirl_sim::Env::new(config.env_config())?;
    let spec = env_spec(&env);
    demos.check_compatible(&spec)?;
    let shape = obs_shape(&env);
    let dim = shape.flat_dim() as usize;
    let (train_set, val_set) = if bc.validation_fraction > 0.0 && demos.episodes() >= 2 {
        demos.split_episodes(bc.validation_fraction, derive_seed(config.seed, 3, 0))?
    } else {
        (demos.clone(), demos.select_episodes(&[])?)
    };
    if train_set.is_empty() {
        return Err(TrainError::Demos("no training transitions".into()));
    }
    let train_rows = Rows::of(&train_set, dim)?;
    let val_rows = Rows::of(&val_set, dim)?;
    let [mut net] = Net::seeded(shape, config)?;
    let mut opt = Optimizer::new(&net.vs, OptimKind::Adam, bc.lr);
    let mut rng = fresh_rng(config);
    let mut counters = Counters::default();
    if let Some((st, dir)) = ctx.run.resume_from.take() {
        (counters, rng) = restore(&st, &dir)?;
        load_net(&mut net, &dir.join("net.safetensors"))?;
        opt.load(&dir.join("optim.safetensors"))?;
    }
    counters.phase = Phase::Train;
    let totals = (0, bc.updates);
    let per_segment = config.log.checkpoint_every_updates;
    let mut losses = LossMeans::default();
    let mut rates = Rates::new(&counters);
    let no_episodes = EpisodeWindow::new(1);
    let n = train_rows.len();
    let batch = bc.batch_size.min(n.max(2));
    while counters.updates < bc.updates {
        let u = counters.updates;
        let idx: Vec<usize> = (0..batch).map(|_| rng.random_range(0..n)).collect();
        let (o, a) = train_rows.batch(&idx);
        let loss = {
            let _generator = torch_generator();
            seed_torch_for_update(config.seed, u);
            bc_loss(&net.net, &o, &a, bc.loss, true)?
        };
        let l = finite(u, "the BC loss", &loss)?;
        opt.zero_grad();
        loss.backward();
        opt.step();
        losses.add(&[("bc_loss", l)]);
        counters.updates += 1;
        let u = counters.updates;
        let checkpoint = u.is_multiple_of(per_segment) || u == bc.updates;
        if u.is_multiple_of(config.log.every_updates) || checkpoint {
            let mut r = row(&counters, "policy", &no_episodes);
            r.losses = losses.take();
            r.losses.insert("log_std".into(), net.log_std());
            if let Some(v) = validation_loss(&net.net, &val_rows, bc.loss)? {
                r.losses.insert("val_loss".into(), v);
            }
            rates.fill(&counters, &mut r);
            if checkpoint {
                counters.segment += 1;
                let every = config.log.eval_every_checkpoints;
                if (u == bc.updates || (every > 0 && counters.segment.is_multiple_of(every)))
                    && let Some((sr, ret)) = ctx.evaluate(&net.net, &spec, u)?
                {
                    r.eval_success_rate = Some(sr);
                    r.eval_return = Some(ret);
                    // BC's curve is its evaluation.
                    r.episode_return = Some(ret);
                    r.success_rate = Some(sr);
                    r.episodes = config.log.eval_episodes as u64;
                }
            }
            log_row(ctx, r, totals)?;
        }
        if checkpoint {
            let st = state(
                config,
                &counters,
                &rng,
                &["net.safetensors", "optim.safetensors"],
            );
            let (netr, optr) = (&net, &opt);
            ctx.run.save_checkpoint(st, |dir| {
                save_net(netr, &dir.join("net.safetensors"))?;
                optr.save(&dir.join("optim.safetensors"))
            })?;
            if u < bc.updates && ctx.should_stop(u) {
                return Ok(Outcome {
                    finished: false,
                    curve: ctx.run.metrics.curve("policy"),
                    trust_checks: Vec::new(),
                    env_steps: 0,
                    updates: u,
                });
            }
        }
    }
    write_policy(ctx, &net, shape, &spec, &counters)?;
    Ok(Outcome {
        finished: true,
        curve: ctx.run.metrics.curve("policy"),
        trust_checks: Vec::new(),
        env_steps: 0,
        updates: counters.updates,
    })
}
