//! A2CfD: A2C from demonstrations (§5.1, eq. 6-8).
//!
//! 1. **Pre-training** (`fd.pretrain_updates` = k updates): the replay holds only the
//!    demonstrations; each update samples a prioritized mini-batch and minimises the A2C loss
//!    on one-step TD targets plus `lambda_E * L_E` ([`crate::train::replay`]), with RMSprop at
//!    `fd.pretrain_lr` and the gradient-norm clip.
//! 2. **Training while interacting**: the A2C loop of [`crate::train::a2c`], where every update
//!    also stores the segment's transitions in the replay (replacing the oldest, or the
//!    lowest-priority, self-generated ones; demonstrations stay) and adds the loss of a
//!    replayed mini-batch of demonstrations and self-generated transitions (`lambda_E` only on
//!    demonstrations) to `fd.onpolicy_coef` times the on-policy loss.
//!
//! Checkpoints in pre-training fall at multiples of `log.checkpoint_every_updates` as well.

use rand_chacha::ChaCha8Rng;

use crate::dataset::{Dataset, EnvSpec};
use crate::train::a2c::{Interaction, rmsprop};
use crate::train::checkpoint::read_state;
use crate::train::common::{
    Counters, Net, Rates, finite, fresh_rng, load_net, log_row, restore, row, save_net, state,
};
use crate::train::metrics::{EpisodeWindow, LossMeans, MetricsFiles};
use crate::train::optim::Optimizer;
use crate::train::policy::{env_spec, obs_shape};
use crate::train::replay::Replay;
use crate::train::rollout::Rollouts;
use crate::train::{Algo, Context, Outcome, Phase, TrainConfig, TrainError};

/// Runs A2CfD.
pub(crate) fn run(ctx: &mut Context<'_, '_>, demos: &Dataset) -> Result<Outcome, TrainError> {
    let config = ctx.config;
    let mut rollouts = Rollouts::of(config)?;
    let spec = env_spec(rollouts.env());
    demos.check_compatible(&spec)?;
    let shape = obs_shape(rollouts.env());
    let [mut net] = Net::seeded(shape, config)?;
    let mut opt = rmsprop(&net, config);
    let mut rng = fresh_rng(config);
    let mut counters = Counters {
        phase: Phase::Pretrain,
        ..Counters::default()
    };
    let mut window = EpisodeWindow::new(config.log.window_episodes);
    let mut replay = match ctx.run.resume_from.take() {
        Some((st, dir)) => {
            (counters, rng) = restore(&st, &dir)?;
            load_net(&mut net, &dir.join("net.safetensors"))?;
            opt.load(&dir.join("optim.safetensors"))?;
            window = st.windows.get("policy").cloned().unwrap_or(window);
            Replay::load(&dir.join("per.safetensors"), config, rollouts.dim())?
        }
        None => match start_pretrained(ctx, demos, &mut net, &mut opt, rollouts.dim())? {
            Some(started) => {
                (counters, rng) = (started.counters, started.rng);
                started.replay
            }
            None => {
                let mut r = Replay::new(config, rollouts.dim())?;
                r.push_demos(demos, config.a2c.gamma)?;
                r
            }
        },
    };
    if let Some(stopped) = pretrain(
        ctx,
        &mut Pretrain {
            net: &mut net,
            opt: &mut opt,
            rng: &mut rng,
            counters: &mut counters,
            replay: &mut replay,
            spec: &spec,
            extra_nets: &[],
        },
    )? {
        return Ok(stopped);
    }
    let mut run = Interaction {
        net: &mut net,
        opt: &mut opt,
        rng: &mut rng,
        counters: &mut counters,
        window: &mut window,
        replay: Some(&mut replay),
        spec: &spec,
        shape,
        update_offset: config.fd.pretrain_updates,
    };
    run.interact(ctx, &mut rollouts)
}

/// Where a finished pre-training left a run ([`start_pretrained`]).
pub(crate) struct Pretrained {
    pub counters: Counters,
    pub rng: ChaCha8Rng,
    pub replay: Replay,
}

/// With `fd.pretrained`, starts this run where that run's pre-training ended: checks that it
/// is a finished pre-training (an A2CfD run with `env_steps = 0`, its checkpoint at update
/// `fd.pretrain_updates`) with this run's pre-training settings and as many demonstration
/// transitions, loads its network into `net` and its optimiser into `opt`, takes over its
/// pre-training metrics rows, and returns its counters, generator and replay. `None` without
/// `fd.pretrained`.
pub(crate) fn start_pretrained(
    ctx: &mut Context<'_, '_>,
    demos: &Dataset,
    net: &mut Net,
    opt: &mut Optimizer,
    dim: usize,
) -> Result<Option<Pretrained>, TrainError> {
    let config = ctx.config;
    let Some(src) = &config.fd.pretrained else {
        return Ok(None);
    };
    let bad = |message: String| TrainError::Pretrained {
        path: src.clone(),
        message,
    };
    let cfg_path = src.join("config.toml");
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
    let dir = src.join("checkpoint");
    let st = read_state(&dir, Algo::A2cfd)?;
    let k = config.fd.pretrain_updates;
    if st.phase != Phase::Pretrain || st.updates != k {
        return Err(bad(format!(
            "its pre-training has not finished: the checkpoint is at update {} of {k}",
            st.updates
        )));
    }
    let (counters, rng) = restore(&st, &dir)?;
    load_net(net, &dir.join("net.safetensors"))?;
    opt.load(&dir.join("optim.safetensors"))?;
    let replay = Replay::load(&dir.join("per.safetensors"), config, dim)?;
    let n_demo = replay.per().n_demo();
    if n_demo != demos.len() {
        return Err(bad(format!(
            "it pre-trained on {n_demo} demonstration transitions, this run has {}",
            demos.len()
        )));
    }
    ctx.run.metrics = MetricsFiles::create(&ctx.run.path, st.rows.clone())?;
    Ok(Some(Pretrained {
        counters,
        rng,
        replay,
    }))
}

/// What pre-training works on.
pub(crate) struct Pretrain<'a> {
    pub net: &'a mut Net,
    pub opt: &'a mut Optimizer,
    pub rng: &'a mut ChaCha8Rng,
    pub counters: &'a mut Counters,
    pub replay: &'a mut Replay,
    pub spec: &'a EnvSpec,
    /// Further networks saved with each checkpoint under these names (A2CfDoC's Expert,
    /// equal to the trained one during pre-training).
    pub extra_nets: &'a [&'a str],
}

/// Pre-trains to `fd.pretrain_updates` (continuing a resumed run). Returns `Some` when
/// stopped early by `stop_after_updates`.
pub(crate) fn pretrain(
    ctx: &mut Context<'_, '_>,
    p: &mut Pretrain<'_>,
) -> Result<Option<Outcome>, TrainError> {
    let config = ctx.config;
    let k = config.fd.pretrain_updates;
    if p.counters.updates >= k {
        return Ok(None);
    }
    let total = k + crate::train::a2c::interaction_updates(config);
    let totals = (config.env_steps, total);
    p.counters.phase = Phase::Pretrain;
    p.opt.set_lr(config.fd.pretrain_lr);
    let per_segment = config.log.checkpoint_every_updates;
    let mut losses = LossMeans::default();
    let mut rates = Rates::new(p.counters);
    let empty = EpisodeWindow::new(1);
    while p.counters.updates < k {
        let u = p.counters.updates;
        let loss = p.replay.step_loss(&p.net.net, config, p.rng, u)?;
        let t = finite(u, "the pre-training loss", &loss.total)?;
        p.opt.zero_grad();
        loss.total.backward();
        let norm = p.opt.clip_grad_norm(config.a2c.max_grad_norm);
        p.opt.step();
        p.replay.commit_priorities()?;
        let mut terms: Vec<(&str, f64)> =
            loss.values.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        terms.push(("total", t));
        terms.push(("grad_norm", norm));
        losses.add(&terms);
        p.counters.updates += 1;
        let u = p.counters.updates;
        let checkpoint = u.is_multiple_of(per_segment) || u == k;
        if u.is_multiple_of(config.log.every_updates) || checkpoint {
            let mut r = row(p.counters, "policy", &empty);
            r.losses = losses.take();
            r.losses.insert("log_std".into(), p.net.log_std());
            rates.fill(p.counters, &mut r);
            if checkpoint
                && u == k
                && let Some((sr, ret)) = ctx.evaluate(&p.net.net, p.spec, u)?
            {
                r.eval_success_rate = Some(sr);
                r.eval_return = Some(ret);
            }
            log_row(ctx, r, totals)?;
        }
        if checkpoint {
            let mut files = vec!["net.safetensors", "optim.safetensors", "per.safetensors"];
            files.extend_from_slice(p.extra_nets);
            let st = state(config, p.counters, p.rng, &files);
            let (net, opt, replay, extra) = (&*p.net, &*p.opt, &*p.replay, p.extra_nets);
            ctx.run.save_checkpoint(st, |dir| {
                save_net(net, &dir.join("net.safetensors"))?;
                for name in extra {
                    save_net(net, &dir.join(name))?;
                }
                opt.save(&dir.join("optim.safetensors"))?;
                replay.save(&dir.join("per.safetensors"))
            })?;
            if u < total && ctx.should_stop(u) {
                return Ok(Some(Outcome {
                    finished: false,
                    curve: ctx.run.metrics.curve("policy"),
                    trust_checks: Vec::new(),
                    env_steps: p.counters.env_steps,
                    updates: u,
                }));
            }
        }
    }
    Ok(None)
}
