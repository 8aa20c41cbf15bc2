//! [`TrainConfig`]: every hyperparameter of a training run in one documented, serde (TOML)
//! struct, with dotted `--set a.b=v` overrides and validation.
//!
//! Defaults are the paper's where it gives a value (PER buffer 5e4 §5.3, pre-training 150k
//! updates and training 450k steps for CARLA §5.4, tau = 10,000 and beta = 300 §6) and
//! Stable-Baselines3's A2C defaults for the optimiser (lr 7e-4, 5 steps, gamma 0.99, value
//! coefficient 0.5, gradient-norm clip 0.5, RMSprop alpha 0.99, eps 1e-5). Unknown keys are
//! errors everywhere (`deny_unknown_fields`), in files and in `--set`.
//!
//! # Reward scale
//!
//! The paper's reward (eq. 10) is about the speed in km/h, capped at 30, per step: an autopilot
//! episode returns ~18-21k and discounted returns reach ~3000 at gamma 0.99. Regressing V on
//! targets of that size makes the value loss dominate and explode under a 0.5 gradient-norm
//! clip, so every learner multiplies the env's reward by [`TrainConfig::reward_scale`] (default
//! 0.01: per-step rewards at most ~0.3, values at most ~30) before computing returns, TD
//! targets and losses. Logged episode returns and the trust-region sums of A2CfDoC stay in the
//! env's own units (the paper's beta = 300 is in those units).
//!
//! # Observations
//!
//! The sim's observation vector is already normalised: every field is scaled to a documented
//! range within [-3, 3] and clipped (`ocirl_sim::obs`), so no running normalisation is applied.

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use ocirl_sim::EnvConfig;
use serde::{Deserialize, Serialize};

use crate::losses::{A2cLossConfig, ImitationConfig};
use crate::nets::{NetConfig, TrunkConfig};
use crate::per::PerConfig;
use crate::train::TrainError;
use crate::train::finetune::FinetuneConfig;
use crate::trust::TrustConfig;

/// The four learners of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Algo {
    /// Behaviour cloning of the demonstrations.
    Bc,
    /// Synchronous n-step advantage actor-critic.
    #[default]
    A2c,
    /// A2C from demonstrations: pre-training on PER demonstrations, then PER-mixed training.
    A2cfd,
    /// A2CfD with an Explorer and an Expert network and a trust region (Algorithm 1).
    A2cfdoc,
}

impl Algo {
    /// Lowercase name: "bc", "a2c", "a2cfd", "a2cfdoc".
    pub fn name(self) -> &'static str {
        match self {
            Algo::Bc => "bc",
            Algo::A2c => "a2c",
            Algo::A2cfd => "a2cfd",
            Algo::A2cfdoc => "a2cfdoc",
        }
    }

    /// Whether the algorithm needs demonstrations.
    pub fn needs_demos(self) -> bool {
        !matches!(self, Algo::A2c)
    }

    /// Every algorithm.
    pub const ALL: [Algo; 4] = [Algo::Bc, Algo::A2c, Algo::A2cfd, Algo::A2cfdoc];
}

impl fmt::Display for Algo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Algo {
    type Err = TrainError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Algo::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| {
                TrainError::Config(format!(
                    "unknown algorithm `{s}`: expected one of bc, a2c, a2cfd, a2cfdoc"
                ))
            })
    }
}

/// How BC scores the expert's action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BcLoss {
    /// Negative log-likelihood of the expert action under the Gaussian policy (learns the
    /// mean and the log-std).
    #[default]
    Nll,
    /// Squared error between the policy mean and the expert action.
    Mse,
}

/// Interaction and optimisation of A2C (also the interaction of A2CfD and A2CfDoC).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct A2cConfig {
    /// Parallel environments of the `VecEnv` (each segment resets them with seeds derived from
    /// the run seed, the segment and the env index: `Rollouts::reset`). Default 8.
    pub num_envs: usize,
    /// Threads stepping the envs; 0 (default) = automatic: one below
    /// [`AUTO_PARALLEL_ENVS`] envs, else one per core. On one thread the envs are stepped on the
    /// training thread itself (A2CfDoC's Expert on its own), which at 8 envs is faster than
    /// handing each step to a pool: the hand-off and wake-up cost more than a second thread
    /// gains (`ocirl bench train`); at 32 envs two threads win. Results do not depend on it.
    pub env_threads: usize,
    /// Steps per env per update (SB3 `n_steps`). Default 5 (SB3's; 20 was no better).
    pub n_steps: usize,
    /// Discount. Default 0.99.
    pub gamma: f64,
    /// GAE lambda; 1.0 gives plain n-step returns (SB3's A2C default). Default 1.0.
    pub gae_lambda: f64,
    /// RMSprop learning rate. Default 7e-4.
    pub lr: f64,
    /// How the interaction's learning rate moves over the env-step budget: `constant`
    /// (default, SB3's A2C) or `linear` from `lr` down to 0 at `env_steps` (SB3's
    /// `linear_schedule`, CleanRL's `anneal_lr`), so that the late updates stop moving a
    /// policy that has found the road. Pre-training keeps `fd.pretrain_lr`.
    pub lr_schedule: LrSchedule,
    /// RMSprop smoothing constant. Default 0.99.
    pub rms_alpha: f64,
    /// RMSprop epsilon. Default 1e-5.
    pub rms_eps: f64,
    /// Global gradient-norm clip (A2C, A2CfD; A2CfDoC's Explorer uses value clipping instead).
    /// Default 0.5.
    pub max_grad_norm: f64,
    /// Loss coefficients: value 0.5, entropy 0.0.
    pub loss: A2cLossConfig,
    /// Sample training actions (true) or act with the mean (false). Default true.
    pub stochastic: bool,
}

/// A learning rate's course over a budget (`a2c.lr_schedule` over the env steps,
/// `bc.lr_schedule` and `fd.pretrain_lr_schedule` over the updates).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// The configured rate throughout.
    #[default]
    Constant,
    /// `lr * (1 - done / budget)`: 0 when the budget is spent.
    Linear,
}

impl LrSchedule {
    /// The rate for a step that starts after `done` of `budget` (a function of the count
    /// alone, so a resumed run continues the same course).
    pub fn at(self, lr: f64, done: u64, budget: u64) -> f64 {
        match self {
            LrSchedule::Constant => lr,
            LrSchedule::Linear => {
                let remaining = 1.0 - done as f64 / budget.max(1) as f64;
                lr * remaining.clamp(0.0, 1.0)
            }
        }
    }
}

/// From this many envs, `a2c.env_threads = 0` steps them on one thread per core.
pub const AUTO_PARALLEL_ENVS: usize = 16;

impl A2cConfig {
    /// The interaction's learning rate for an update that starts after `done` of the run's
    /// `budget` env steps (a function of the env steps alone, so a resumed run continues
    /// the same course).
    pub fn lr_at(&self, done: u64, budget: u64) -> f64 {
        self.lr_schedule.at(self.lr, done, budget)
    }

    /// The env-stepping threads `env_threads` stands for (see there); 0 = one per core.
    pub fn env_stepping_threads(&self) -> usize {
        match self.env_threads {
            0 if self.num_envs < AUTO_PARALLEL_ENVS => 1,
            n => n,
        }
    }
}

impl Default for A2cConfig {
    fn default() -> Self {
        A2cConfig {
            num_envs: 8,
            env_threads: 0,
            n_steps: 5,
            gamma: 0.99,
            gae_lambda: 1.0,
            lr: 7e-4,
            lr_schedule: LrSchedule::Constant,
            rms_alpha: 0.99,
            rms_eps: 1e-5,
            max_grad_norm: 0.5,
            loss: A2cLossConfig::default(),
            stochastic: true,
        }
    }
}

/// Behaviour cloning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BcConfig {
    /// Gradient updates. Default 20,000.
    pub updates: u64,
    /// Mini-batch size. Default 256.
    pub batch_size: usize,
    /// Adam learning rate. Default 1e-3.
    pub lr: f64,
    /// How the learning rate moves over the updates: `linear` (default) from `lr` down to 0
    /// at `updates`, or `constant`. At a constant 1e-3 the final network is one noisy step of
    /// many and closed-loop driving is sensitive to it: over training seeds 0-3 BC drove 54% /
    /// 50% (town1 / town2; per seed 14-86%), falling linearly 96% / 96% (92-100%); on seeds
    /// 4-7, which the choice did not use, falling linearly 4-100% (60% / 62%): it removes the
    /// noise between checkpoints, not the spread between seeds (README, "Imitation at a learning
    /// rate that falls to zero").
    pub lr_schedule: LrSchedule,
    /// The loss. Default NLL.
    pub loss: BcLoss,
    /// Fraction of the demonstration episodes held out for the validation loss (split by
    /// whole episodes with the run's seed). Default 0.1.
    pub validation_fraction: f64,
}

impl Default for BcConfig {
    fn default() -> Self {
        BcConfig {
            updates: 20_000,
            batch_size: 256,
            lr: 1e-3,
            lr_schedule: LrSchedule::Linear,
            loss: BcLoss::Nll,
            validation_fraction: 0.1,
        }
    }
}

/// Learning from demonstrations (A2CfD and A2CfDoC). With these defaults the interaction
/// phase keeps the pre-trained behaviour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FdConfig {
    /// `k`, pre-training gradient updates on demonstrations only. Default 150,000 (the paper's
    /// 150k pre-training steps for CARLA, §5.4).
    pub pretrain_updates: u64,
    /// PER mini-batch size. Default 64.
    pub batch_size: usize,
    /// RMSprop learning rate of the pre-training phase. Default 7e-4.
    pub pretrain_lr: f64,
    /// How the pre-training's learning rate moves over its `pretrain_updates`: `linear`
    /// (default) from `pretrain_lr` down to 0, or `constant` (the paper says nothing). Over
    /// training seeds 0-3 at 20k updates the pre-trained network drove 68% / 67% at a
    /// constant rate (one seed 0%), 98% / 98% (90-100%) falling linearly.
    pub pretrain_lr_schedule: LrSchedule,
    /// `lambda_E`, margin (0.8) and the optional Q-filter of the imitation term. Default
    /// lambda_E 1.0, margin 0.8, no Q-filter.
    pub imitation: ImitationConfig,
    /// Weight of the on-policy n-step A2C loss of the latest rollout added to the PER loss in
    /// the interaction phase. The paper's Algorithm 1 learns from PER mini-batches only (0.0);
    /// a replayed transition's policy gradient has no importance correction, so adding the
    /// on-policy term keeps the actor's gradient unbiased. Default 1.0.
    pub onpolicy_coef: f64,
    /// Start from a finished pre-training instead of pre-training: the run directory of an
    /// A2CfD run with `env_steps = 0` (`ocirl train --algo a2cfd --set env_steps=0`) whose
    /// pre-training settings ([`TrainConfig::pretraining_view`]) and demonstrations equal
    /// this run's. The run continues from that run's final checkpoint (network, optimiser,
    /// replay, generator and pre-training metrics), which is bit-identical to pre-training
    /// inline, so one pre-training can serve A2CfD, A2CfDoC and a whole beta sweep of a seed.
    /// Default none (pre-train in this run).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pretrained: Option<PathBuf>,
    /// The RL phase's recipe (critic and actor warm-ups, the log-std at its start, DAPG's
    /// decaying imitation term): [`FinetuneConfig`]. Default all off (the literal
    /// interaction), and then left out of the TOML, so earlier configs keep their files.
    #[serde(skip_serializing_if = "FinetuneConfig::is_default")]
    pub finetune: FinetuneConfig,
}

impl Default for FdConfig {
    fn default() -> Self {
        FdConfig {
            pretrain_updates: 150_000,
            batch_size: 64,
            pretrain_lr: 7e-4,
            pretrain_lr_schedule: LrSchedule::Linear,
            imitation: ImitationConfig::default(),
            onpolicy_coef: 1.0,
            pretrained: None,
            finetune: FinetuneConfig::default(),
        }
    }
}

/// A2CfDoC (Algorithm 1): the Expert's trust region and how the two agents act.
///
/// TOML section `[doc]`, the trust region under `[doc.trust]` ([`TrustConfig`]: `beta`
/// (default 300, the paper's), `kind` (`"two_sided"`, the literal eq. 1, or `"one_sided"`),
/// `window` (`{ steps = 10000 }`, the paper's tau, or `{ episodes = N }`), `scale`
/// (`"absolute"` or `"fraction_of_expert"`), `rollback_on_reject` (default false) and `alpha`
/// (eq. 2, default 30: the Explorer's gradients are value-clipped at `alpha / beta`)). With
/// `--set`: `doc.trust.beta=100`, `doc.trust.window={ episodes = 5 }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DocConfig {
    /// The Expert's trust region and the gradient clip `eps = alpha / beta`.
    pub trust: TrustConfig,
    /// The Expert samples its actions from its Gaussian policy (Algorithm 1, line 11: "Sample
    /// action from the Expert critic Network's behavior policy"); false: it drives with the
    /// mean action, as the final policy is evaluated, so that the check compares the
    /// Explorer against the policy that is actually kept (a sampling Expert's window sums
    /// swing far more). Default true (the literal reading).
    pub expert_stochastic: bool,
    /// The sampling Expert draws the same standard-normal noise as the Explorer, step for step
    /// and env for env (common random numbers), instead of its own. Each agent still samples
    /// from its own policy, so either one's actions have the distribution Algorithm 1 gives
    /// them; only their coupling changes. The trust check compares two drives of the same
    /// seeds, and with independent noise two *identical* networks differ by 5k-170k over a
    /// 10,000-step window (seed 0, town1, the paper's beta being 300), so the check measures
    /// the noise; with common noise identical networks give identical windows and the
    /// difference is the networks'. Default false (the paper says nothing of the coupling).
    /// Without Explorer noise (`a2c.stochastic = false`) the Expert then drives its mean too.
    pub common_noise: bool,
    /// Also store the Expert's transitions in the replay. Default false: Algorithm 1, line 14
    /// stores the Explorer's `(s, a, r, s')` only; the Expert's are on-policy data of a network
    /// that does not learn, and would double the rate at which self-generated data turns over.
    pub store_expert_transitions: bool,
}

impl Default for DocConfig {
    fn default() -> Self {
        DocConfig {
            trust: TrustConfig::default(),
            expert_stochastic: true,
            common_noise: false,
            store_expert_transitions: false,
        }
    }
}

/// Logging, evaluation and checkpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LogConfig {
    /// A metrics row every this many updates. Default 100.
    pub every_updates: u64,
    /// A checkpoint every this many updates (a *segment*). In the interaction phases every
    /// episode is ended (truncated, bootstrapped from V) at a segment's end and the envs are
    /// reset with the next segment's seeds, so that a resumed run sees exactly the episodes
    /// of an uninterrupted one (mid-episode physics state cannot be saved). Keep it long
    /// against episodes: default 1000 updates (5000 steps per env at n_steps 5, about 4 min of
    /// sim time).
    pub checkpoint_every_updates: u64,
    /// Evaluation episodes at each evaluation (0 = none). Default 6.
    pub eval_episodes: usize,
    /// An evaluation every this many checkpoints (0 = only at the end). Default 1.
    pub eval_every_checkpoints: u64,
    /// Evaluation seed (fixed held-out episodes). Default 0.
    pub eval_seed: u64,
    /// Training episodes over which the logged return and success rate are averaged.
    /// Default 20.
    pub window_episodes: usize,
}

impl Default for LogConfig {
    fn default() -> Self {
        LogConfig {
            every_updates: 100,
            checkpoint_every_updates: 1000,
            eval_episodes: 6,
            eval_every_checkpoints: 1,
            eval_seed: 0,
            window_episodes: 20,
        }
    }
}

/// Everything a training run depends on (see the [module documentation](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// The algorithm.
    pub algo: Algo,
    /// The training town (overrides `env.town`). Default "town1".
    pub town: String,
    /// The run's seed: network initialisation (`tch::manual_seed`), action noise and replay
    /// sampling (`ChaCha8Rng`), the demonstration split and the env seeds all derive from it.
    /// Must be below 2^31 so every env seed stays in the training half of the seed space.
    pub seed: u64,
    /// libtorch intra-op threads. Default 1: results are then bit-reproducible on CPU.
    pub torch_threads: usize,
    /// Interaction-phase env steps (summed over envs). Default 450,000 (the paper's CARLA
    /// training steps, §5.4). Unused by BC.
    pub env_steps: u64,
    /// Multiplier of the env's reward inside the learners (see the module docs). Default 0.01.
    pub reward_scale: f64,
    /// The environment (its `town` is replaced by [`TrainConfig::town`]).
    pub env: EnvConfig,
    /// The network. Default: an MLP trunk of two 256-wide layers for the vector observation,
    /// heads of 256, batch norm at the end of the trunk, dropout 0.1 (§5), and an initial
    /// log-std of -1.0 (std 0.37) rather than the net's -0.5 (std 0.61): eq. 10 charges
    /// 10·|steer| per step, about -4.8 per step under std 0.61 around a zero mean against
    /// -2.9 under 0.37 (A2C learns faster with it).
    pub net: NetConfig,
    /// A2C interaction and optimisation.
    pub a2c: A2cConfig,
    /// Behaviour cloning.
    pub bc: BcConfig,
    /// Learning from demonstrations (A2CfD, A2CfDoC).
    pub fd: FdConfig,
    /// Prioritized replay (A2CfD, A2CfDoC). Default capacity 50,000 (§5.3).
    pub per: PerConfig,
    /// A2CfDoC's Explorer/Expert pair and trust region. Default: tau = 10,000 steps,
    /// beta = 300, two-sided, no rollback (the paper's, §6).
    pub doc: DocConfig,
    /// Logging, evaluation and checkpoints.
    pub log: LogConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig::defaults(Algo::A2c)
    }
}

/// The default network for the vector observation.
fn default_net() -> NetConfig {
    NetConfig {
        trunk: TrunkConfig::Mlp {
            hidden: vec![256, 256],
        },
        actor_hidden: vec![256],
        critic_hidden: vec![256],
        dropout: 0.1,
        init_log_std: -1.0,
        ..NetConfig::default()
    }
}

impl TrainConfig {
    /// The defaults of `algo`.
    pub fn defaults(algo: Algo) -> Self {
        TrainConfig {
            algo,
            town: "town1".into(),
            seed: 0,
            torch_threads: 1,
            env_steps: 450_000,
            reward_scale: 0.01,
            env: EnvConfig::default(),
            net: default_net(),
            a2c: A2cConfig::default(),
            bc: BcConfig::default(),
            fd: FdConfig::default(),
            per: PerConfig::default(),
            doc: DocConfig::default(),
            log: LogConfig::default(),
        }
    }

    /// Parses TOML text (`file` names it in errors) and validates it.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, TrainError> {
        let c: TrainConfig = toml::from_str(text).map_err(|e| TrainError::ConfigFile {
            file: file.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        c.validate()?;
        Ok(c)
    }

    /// The config as TOML (what `config.toml` of a run holds).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a TrainConfig serialises to TOML")
    }

    /// Applies one `key=value` override with a dotted key (`a2c.lr=3e-4`,
    /// `net.trunk.hidden=[64,64]`, `per.replacement=lowest_priority`). The value is read as a
    /// TOML value, or as a string when it does not parse as one. An unknown key or a value of
    /// the wrong type is an error naming the key; `self` is unchanged on error.
    pub fn set(&mut self, key_eq_value: &str) -> Result<(), TrainError> {
        *self = crate::overrides::set_dotted(self, key_eq_value).map_err(|e| TrainError::Set {
            input: key_eq_value.to_owned(),
            message: e.to_string(),
        })?;
        Ok(())
    }

    /// What pre-training depends on: this config with every key that only the interaction
    /// phase, BC or logging reads set to its default (and `algo` = A2CfD, `env_steps` = 0).
    /// Two runs with equal views pre-train to bit-identical networks from equal
    /// demonstrations, which is what [`FdConfig::pretrained`] checks.
    pub fn pretraining_view(&self) -> TrainConfig {
        let d = TrainConfig::defaults(Algo::A2cfd);
        TrainConfig {
            algo: Algo::A2cfd,
            env_steps: 0,
            a2c: A2cConfig {
                gamma: self.a2c.gamma,
                rms_alpha: self.a2c.rms_alpha,
                rms_eps: self.a2c.rms_eps,
                max_grad_norm: self.a2c.max_grad_norm,
                loss: self.a2c.loss.clone(),
                ..d.a2c
            },
            bc: d.bc,
            fd: FdConfig {
                onpolicy_coef: d.fd.onpolicy_coef,
                pretrained: None,
                finetune: FinetuneConfig::default(),
                ..self.fd.clone()
            },
            doc: d.doc,
            log: d.log,
            ..self.clone()
        }
    }

    /// Where `self` and `other` differ, for an error message: up to five TOML lines as
    /// "`{mine}` `a = 1`, `{theirs}` `a = 2`", or "sections differ" when the texts do not
    /// line up.
    pub fn differences(&self, other: &TrainConfig, mine: &str, theirs: &str) -> String {
        let (a, b) = (self.to_toml(), other.to_toml());
        let diff: Vec<String> = a
            .lines()
            .zip(b.lines())
            .filter(|(x, y)| x != y)
            .map(|(x, y)| format!("{mine} `{x}`, {theirs} `{y}`"))
            .take(5)
            .collect();
        if diff.is_empty() {
            "sections differ".to_string()
        } else {
            diff.join("; ")
        }
    }

    /// The env config actually trained on: [`TrainConfig::env`] with [`TrainConfig::town`].
    pub fn env_config(&self) -> EnvConfig {
        let mut env = self.env.clone();
        env.town = self.town.clone();
        env
    }

    /// Checks ranges and cross-field rules; the error names the key.
    pub fn validate(&self) -> Result<(), TrainError> {
        let err = |key: &str, why: &str| Err(TrainError::Config(format!("`{key}` {why}")));
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if self.town.trim().is_empty() {
            return err("town", "is empty");
        }
        if self.seed >= 1 << 31 {
            return err("seed", "must be below 2^31");
        }
        if self.torch_threads == 0 {
            return err("torch_threads", "must be at least 1");
        }
        if !pos(self.reward_scale) {
            return err("reward_scale", "must be finite and > 0");
        }
        let a = &self.a2c;
        for (k, v) in [("a2c.num_envs", a.num_envs), ("a2c.n_steps", a.n_steps)] {
            if v == 0 {
                return err(k, "must be at least 1");
            }
        }
        if a.num_envs * a.n_steps < 2 && self.net.batch_norm {
            return err(
                "a2c.num_envs",
                "times a2c.n_steps must be at least 2 with batch norm (net.batch_norm)",
            );
        }
        for (k, v) in [("a2c.gamma", a.gamma), ("a2c.gae_lambda", a.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return err(k, "must lie in [0, 1]");
            }
        }
        for (k, v) in [
            ("a2c.lr", a.lr),
            ("a2c.rms_eps", a.rms_eps),
            ("a2c.max_grad_norm", a.max_grad_norm),
            ("bc.lr", self.bc.lr),
            ("fd.pretrain_lr", self.fd.pretrain_lr),
        ] {
            if !pos(v) {
                return err(k, "must be finite and > 0");
            }
        }
        if !(0.0..1.0).contains(&a.rms_alpha) {
            return err("a2c.rms_alpha", "must lie in [0, 1)");
        }
        for (k, v) in [
            ("a2c.loss.value_coef", a.loss.value_coef),
            ("a2c.loss.entropy_coef", a.loss.entropy_coef),
            ("fd.imitation.lambda_e", self.fd.imitation.lambda_e),
            ("fd.imitation.margin", self.fd.imitation.margin),
            ("fd.onpolicy_coef", self.fd.onpolicy_coef),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return err(k, "must be finite and >= 0");
            }
        }
        if self.bc.batch_size < 2 {
            return err("bc.batch_size", "must be at least 2");
        }
        if !(0.0..1.0).contains(&self.bc.validation_fraction) {
            return err("bc.validation_fraction", "must lie in [0, 1)");
        }
        if self.fd.batch_size < 2 {
            return err("fd.batch_size", "must be at least 2");
        }
        let l = &self.log;
        for (k, v) in [
            ("log.every_updates", l.every_updates),
            ("log.checkpoint_every_updates", l.checkpoint_every_updates),
            ("log.window_episodes", l.window_episodes as u64),
        ] {
            if v == 0 {
                return err(k, "must be at least 1");
            }
        }
        if l.eval_seed > crate::eval::MAX_EVAL_SEED {
            return err("log.eval_seed", "must be at most 2^31 - 1");
        }
        if matches!(self.algo, Algo::A2cfd | Algo::A2cfdoc) && self.per.capacity < 2 {
            return err("per.capacity", "must be at least 2");
        }
        self.fd.finetune.validate(self.algo, self.env_steps)?;
        self.doc
            .trust
            .validate()
            .map_err(|e| TrainError::Config(format!("doc.{e}")))?;
        self.env_config()
            .validate()
            .map_err(|e| TrainError::Config(format!("env: {e}")))?;
        // The network config is checked where the network is built (it needs the obs shape).
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip() {
        for algo in Algo::ALL {
            let c = TrainConfig::defaults(algo);
            let back = TrainConfig::from_toml_str(&c.to_toml(), "x.toml").unwrap();
            assert_eq!(back, c);
        }
    }

    #[test]
    fn set_dotted_keys() {
        let mut c = TrainConfig::defaults(Algo::A2c);
        c.set("a2c.lr=3e-4").unwrap();
        assert_eq!(c.a2c.lr, 3e-4);
        c.set("net.trunk.hidden=[64, 64]").unwrap();
        let hidden = vec![64, 64];
        assert_eq!(c.net.trunk, TrunkConfig::Mlp { hidden });
        c.set("per.replacement=lowest_priority").unwrap();
        assert_eq!(c.per.replacement, crate::per::Replacement::LowestPriority);
        c.set("town=town2").unwrap();
        assert_eq!(c.town, "town2");
        c.set("env.episode.route_kind=Straight").unwrap();
        c.set("algo=bc").unwrap();
        assert_eq!(c.algo, Algo::Bc);
        c.set("a2c.lr = 1e-3").unwrap();
        assert_eq!(c.a2c.lr, 1e-3);
    }

    #[test]
    fn a_linear_learning_rate_falls_to_zero_over_the_budget() {
        let mut c = TrainConfig::defaults(Algo::A2c);
        assert_eq!(c.a2c.lr_at(900, 1000), c.a2c.lr, "constant by default");
        c.set("a2c.lr_schedule=linear").unwrap();
        assert_eq!(c.a2c.lr_at(0, 1000), c.a2c.lr);
        assert!((c.a2c.lr_at(250, 1000) - 0.75 * c.a2c.lr).abs() < 1e-15);
        assert_eq!(c.a2c.lr_at(1000, 1000), 0.0);
        assert_eq!(
            c.a2c.lr_at(1200, 1000),
            0.0,
            "never negative past the budget"
        );
        assert!(c.set("a2c.lr_schedule=cosine").is_err());
        assert_eq!(c.bc.lr_schedule, LrSchedule::Linear, "BC falls by default");
        assert_eq!(c.fd.pretrain_lr_schedule, LrSchedule::Linear);
        for key in ["bc.lr_schedule", "fd.pretrain_lr_schedule"] {
            c.set(&format!("{key}=constant")).unwrap();
            assert!(c.set(&format!("{key}=cosine")).is_err(), "{key}");
        }
        assert_eq!(c.bc.lr_schedule, LrSchedule::Constant);
        assert_eq!(c.fd.pretrain_lr_schedule, LrSchedule::Constant);
        assert_eq!(LrSchedule::Linear.at(2.0, 1, 4), 1.5);
    }

    #[test]
    fn set_errors_name_the_key_and_change_nothing() {
        let mut c = TrainConfig::defaults(Algo::A2c);
        let before = c.clone();
        for (input, needle) in [
            ("a2c.lrr=1", "a2c.lrr"),
            ("a2c.lr=fast", "a2c.lr"),
            ("nope=1", "nope"),
            ("a2c.lr", "KEY=VALUE"),
            ("a2c..lr=1", "dotted"),
            ("a2c.lr.x=1", "a2c.lr"),
        ] {
            let e = c.set(input).unwrap_err().to_string();
            assert!(e.contains(needle), "{input}: {e}");
        }
        assert_eq!(c, before);
    }

    #[test]
    fn file_errors_name_the_file_and_key() {
        let err = |t: &str| {
            TrainConfig::from_toml_str(t, "my.toml")
                .unwrap_err()
                .to_string()
        };
        let e = err("[a2c]\nlrr = 1\n");
        assert!(e.contains("my.toml") && e.contains("lrr"), "{e}");
        let e = err("[a2c]\ngamma = 2.0\n");
        assert!(e.contains("a2c.gamma"), "{e}");
    }

    #[test]
    fn doc_section_sets_and_validates() {
        let mut c = TrainConfig::defaults(Algo::A2cfdoc);
        assert_eq!(c.doc.trust.beta, 300.0);
        assert_eq!(c.doc.trust.window, crate::trust::TrustWindow::Steps(10_000));
        c.set("doc.trust.window={ episodes = 5 }").unwrap();
        assert_eq!(c.doc.trust.window, crate::trust::TrustWindow::Episodes(5));
        c.set("doc.trust.kind=one_sided").unwrap();
        c.set("doc.trust.rollback_on_reject=true").unwrap();
        c.set("doc.expert_stochastic=false").unwrap();
        c.set("doc.common_noise=true").unwrap();
        let back = TrainConfig::from_toml_str(&c.to_toml(), "x.toml").unwrap();
        assert_eq!(back, c);
        c.set("doc.trust.beta=-1").unwrap();
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("doc.trust.beta"), "{e}");
    }

    #[test]
    fn algo_parses() {
        assert_eq!("a2cfdoc".parse::<Algo>().unwrap(), Algo::A2cfdoc);
        let e = "ppo".parse::<Algo>().unwrap_err().to_string();
        assert!(e.contains("ppo"), "{e}");
        assert_eq!(Algo::Bc.to_string(), "bc");
    }
}
