//! The RL phase's recipe (`fd.finetune`): how A2CfD's and A2CfDoC's interaction starts from a
//! pre-trained network without unlearning it. Every part is off by default (the paper's
//! literal interaction); each is a switch a named variant turns on.
//!
//! What the field reports (sources in `docs/rl-phase.md`):
//!
//! - **Critic warm-up** (PIRLNav, Ramrakhya et al. 2023; WSRL, Zhou et al. 2024): a critic that
//!   does not yet know the pre-trained policy's values gives the actor noise for advantages, and
//!   the first RL updates unlearn the policy. For `critic_warmup_steps` env steps only the
//!   critic's own layers (`critic.*`) move: the actor, its log-std and the shared trunk have
//!   learning rate 0 (their gradients still reach the optimiser's moments, so RMSprop knows
//!   their scale when they start). `reinit_critic` first replaces the critic's layers with fresh
//!   ones (PIRLNav re-initialises its critic).
//! - **Actor learning-rate warm-up** (PIRLNav): after the critic's warm-up the actor's learning
//!   rate rises linearly from 0 over `actor_warmup_steps` env steps to the interaction's
//!   schedule (`a2c.lr_schedule`), which it follows from then on.
//! - **Exploration for the RL phase**: pre-training drives the log-std to the imitation's
//!   noise level (about e^-4.4 = 0.012), so the RL phase explores almost nothing; `log_std` sets
//!   it (`{ set = -1.0 }`) or raises it to a floor (`{ floor = -2.0 }`) when the interaction
//!   starts.
//! - **A decaying imitation term** (DAPG, Rajeswaran et al. 2018: `lambda_0 * lambda_1^k`):
//!   with `imitation_decay` = lambda_1 the replayed imitation term's weight is
//!   `fd.imitation.lambda_e * lambda_1^k` at interaction update `k` (pre-training keeps
//!   `lambda_e`).
//!
//! The pure pieces (`actor_lr_factor`, `imitation_scale`) are what an update reads;
//! `begin_rl` is the one-time start of the interaction (the first interaction update calls it,
//! so a run resumed later does not repeat it).

use serde::{Deserialize, Serialize};
use tch::Tensor;

use crate::train::agent::{Agent, rmsprop};
use crate::train::driver::Net;
use crate::train::policy::obs_shape;
use crate::train::{Algo, TrainConfig, TrainError};

/// The prefix of the critic's own variables (`critic.*`: its hidden layers and value head).
const CRITIC_PREFIX: &str = "critic.";

/// The seed purpose of a re-initialised critic: its weights are drawn from libtorch's
/// generator seeded with the run seed plus this (so they differ from the pre-trained
/// network's initial critic).
const REINIT_CRITIC_SEED_OFFSET: u64 = 0x5eed_c71c;

/// The log-std at the start of the RL phase. TOML: `{ set = -1.0 }` or `{ floor = -2.0 }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LogStdStart {
    /// Every component becomes this value.
    Set(f64),
    /// Every component below this value is raised to it.
    Floor(f64),
}

/// `fd.finetune`: the RL phase's recipe (see the [module documentation](self)). Default: all
/// off, the literal interaction.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FinetuneConfig {
    /// Env steps at the start of the interaction during which only the critic learns. Default 0.
    pub critic_warmup_steps: u64,
    /// Replace the critic's layers with fresh ones when the interaction starts. Default false.
    pub reinit_critic: bool,
    /// Env steps after the critic's warm-up over which the actor's learning rate rises
    /// linearly from 0 to the schedule's. Default 0 (at once).
    pub actor_warmup_steps: u64,
    /// The log-std when the interaction starts. Default none (what pre-training left).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log_std: Option<LogStdStart>,
    /// DAPG's `lambda_1`: the replayed imitation term's weight is multiplied by
    /// `imitation_decay^k` at interaction update `k`. Default none (constant, the paper's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub imitation_decay: Option<f64>,
}

impl FinetuneConfig {
    /// Whether this is the default (the literal interaction): configs that keep it serialise
    /// without the section, so their files and fingerprints are those of before it existed.
    pub fn is_default(&self) -> bool {
        *self == FinetuneConfig::default()
    }

    /// Checks the recipe against the run: only A2CfD and A2CfDoC have an RL phase after
    /// imitation; the warm-ups must end within the env-step budget; the log-std and the decay
    /// must be finite (the decay in (0, 1]).
    pub fn validate(&self, algo: Algo, env_steps: u64) -> Result<(), TrainError> {
        let err = |why: String| Err(TrainError::Config(format!("fd.finetune.{why}")));
        if self.is_default() {
            return Ok(());
        }
        if !matches!(algo, Algo::A2cfd | Algo::A2cfdoc) {
            return Err(TrainError::Config(format!(
                "fd.finetune applies to the RL phase of a2cfd and a2cfdoc, not to {algo}"
            )));
        }
        let warmup = self
            .critic_warmup_steps
            .saturating_add(self.actor_warmup_steps);
        if warmup > env_steps {
            return err(format!(
                "critic_warmup_steps + actor_warmup_steps = {warmup} is longer than the run \
                 (env_steps = {env_steps})"
            ));
        }
        if let Some(LogStdStart::Set(v) | LogStdStart::Floor(v)) = self.log_std
            && !v.is_finite()
        {
            return err(format!("log_std = {v} must be finite"));
        }
        let fraction = |d: f64| d > 0.0 && d <= 1.0;
        if let Some(d) = self.imitation_decay
            && !fraction(d)
        {
            return err(format!("imitation_decay = {d} must lie in (0, 1]"));
        }
        Ok(())
    }
}

/// The actor's learning-rate factor in an update after `env_steps` of the interaction: 0 in
/// the critic's warm-up, then rising linearly to 1 over the actor's warm-up, then 1.
pub fn actor_lr_factor(f: &FinetuneConfig, env_steps: u64) -> f64 {
    let Some(since) = env_steps.checked_sub(f.critic_warmup_steps) else {
        return 0.0;
    };
    if since >= f.actor_warmup_steps {
        return 1.0;
    }
    since as f64 / f.actor_warmup_steps as f64
}

/// The replayed imitation term's weight factor in an update after `env_steps` of the
/// interaction: `imitation_decay^k` at interaction update `k` (env steps over
/// `a2c.num_envs * a2c.n_steps`); 1 without a decay.
pub fn imitation_scale(config: &TrainConfig, env_steps: u64) -> f64 {
    match config.fd.finetune.imitation_decay {
        None => 1.0,
        Some(d) => {
            let k = env_steps / (config.a2c.num_envs * config.a2c.n_steps) as u64;
            d.powf(k as f64)
        }
    }
}

/// Whether a variable is the critic's own (learns in the critic's warm-up).
pub fn is_critic(name: &str) -> bool {
    name.starts_with(CRITIC_PREFIX)
}

/// The start of the interaction for `agent` (`fd.finetune.reinit_critic` and `log_std`);
/// nothing with the defaults. A re-initialised critic also zeroes the optimiser's state (its
/// moments describe the discarded layers).
pub(crate) fn begin_rl(agent: &mut Agent, config: &TrainConfig) -> Result<(), TrainError> {
    let f = &config.fd.finetune;
    if f.reinit_critic {
        let fresh_config = TrainConfig {
            seed: config.seed.wrapping_add(REINIT_CRITIC_SEED_OFFSET) % (1 << 31),
            ..config.clone()
        };
        let fresh = Net::seeded(obs_shape(agent.envs.env()), &fresh_config)?;
        copy_where(&mut agent.net, &fresh, is_critic);
        agent.opt = rmsprop(&agent.net, config);
    }
    if let Some(start) = f.log_std {
        let vars = agent.net.vs.variables();
        let log_std = &vars["actor.log_std"];
        let target = match start {
            LogStdStart::Set(v) => log_std.full_like(v),
            LogStdStart::Floor(v) => log_std.clamp_min(v),
        };
        tch::no_grad(|| log_std.shallow_clone().copy_(&target));
    }
    Ok(())
}

/// Copies the variables of `from` whose names satisfy `pick` into `to` (same architecture).
fn copy_where(to: &mut Net, from: &Net, pick: fn(&str) -> bool) {
    let theirs = from.vs.variables();
    tch::no_grad(|| {
        for (name, mine) in to.vs.variables() {
            if pick(&name) {
                let src: &Tensor = &theirs[&name];
                mine.shallow_clone().copy_(src);
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn warmups(critic: u64, actor: u64) -> FinetuneConfig {
        FinetuneConfig {
            critic_warmup_steps: critic,
            actor_warmup_steps: actor,
            ..FinetuneConfig::default()
        }
    }

    #[test]
    fn the_actor_is_frozen_then_ramps_linearly() {
        let f = warmups(100, 50);
        assert_eq!(actor_lr_factor(&f, 0), 0.0);
        assert_eq!(actor_lr_factor(&f, 99), 0.0);
        assert_eq!(actor_lr_factor(&f, 100), 0.0);
        assert_eq!(actor_lr_factor(&f, 125), 0.5);
        assert_eq!(actor_lr_factor(&f, 150), 1.0);
        assert_eq!(actor_lr_factor(&f, 10_000), 1.0);
    }

    #[test]
    fn the_defaults_leave_the_actor_alone() {
        let f = FinetuneConfig::default();
        for s in [0, 1, 1000] {
            assert_eq!(actor_lr_factor(&f, s), 1.0);
        }
        assert_eq!(
            imitation_scale(&TrainConfig::defaults(Algo::A2cfd), 1000),
            1.0
        );
        assert!(f.is_default());
        // A ramp without a critic warm-up starts at 0 too.
        assert_eq!(actor_lr_factor(&warmups(0, 10), 0), 0.0);
        assert_eq!(actor_lr_factor(&warmups(0, 10), 5), 0.5);
    }

    #[test]
    fn dapg_decay_is_geometric_in_interaction_updates() {
        let mut c = TrainConfig::defaults(Algo::A2cfd);
        c.fd.finetune.imitation_decay = Some(0.5);
        let per = (c.a2c.num_envs * c.a2c.n_steps) as u64;
        assert_eq!(imitation_scale(&c, 0), 1.0);
        assert_eq!(imitation_scale(&c, per - 1), 1.0);
        assert_eq!(imitation_scale(&c, 3 * per), 0.125);
    }

    #[test]
    fn bad_recipes_are_refused_with_the_field() {
        let msg = |f: FinetuneConfig, algo: Algo, steps: u64| {
            f.validate(algo, steps).unwrap_err().to_string()
        };
        let m = msg(warmups(600, 500), Algo::A2cfd, 1000);
        assert!(
            m.contains("longer than the run") && m.contains("1100"),
            "{m}"
        );
        assert!(msg(warmups(1, 0), Algo::A2c, 1000).contains("not to a2c"));
        let decay = |d| FinetuneConfig {
            imitation_decay: Some(d),
            ..FinetuneConfig::default()
        };
        for d in [0.0, 1.5, f64::NAN] {
            assert!(msg(decay(d), Algo::A2cfdoc, 10).contains("imitation_decay"));
        }
        let nan = FinetuneConfig {
            log_std: Some(LogStdStart::Floor(f64::NAN)),
            ..FinetuneConfig::default()
        };
        assert!(msg(nan, Algo::A2cfd, 10).contains("log_std"));
        assert!(warmups(500, 500).validate(Algo::A2cfd, 1000).is_ok());
    }

    #[test]
    fn the_critic_is_the_critic_prefix() {
        assert!(is_critic("critic.value.weight"));
        assert!(is_critic("critic.layer_0.bias"));
        assert!(!is_critic("actor.log_std"));
        assert!(!is_critic("trunk.layer_0.weight"));
    }

    #[test]
    fn toml_reads_the_log_std_start() {
        let f: FinetuneConfig =
            toml::from_str("log_std = { floor = -2.0 }\ncritic_warmup_steps = 5").unwrap();
        assert_eq!(f.log_std, Some(LogStdStart::Floor(-2.0)));
        assert_eq!(f.critic_warmup_steps, 5);
        assert!(toml::from_str::<FinetuneConfig>("warmup = 1").is_err());
    }
}
