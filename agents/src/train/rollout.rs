//! Batched acting on a [`VecEnv`]: one policy forward over all envs per step, n-step segments
//! in the time-major layout of [`crate::returns`], and the episode bookkeeping.
//!
//! An ending step's "next observation" is the real final one ([`VecEnv::final_obs`]), never
//! the reset observation, both for bootstrapping (`final_values`: `V(s_final)` of truncated
//! episodes) and for the transitions given to the replay.

use ocirl_sim::VecEnv;
use rand_chacha::ChaCha8Rng;
use tch::Tensor;

use crate::nets::{ActorCritic, standard_normal};
use crate::returns::Rollout;
use crate::train::metrics::EpisodeWindow;
use crate::train::timing::{Part, span};
use crate::train::{TrainConfig, TrainError};

/// The standard-normal action noise of a segment of `steps` steps in `envs` envs, drawn from
/// `rng` step by step exactly as [`ActorCritic::act`] would draw it (so a segment played with
/// it is the segment `act` would sample).
pub fn draw_noise(rng: &mut ChaCha8Rng, steps: usize, envs: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(steps * envs * ACTION_DIM);
    for _ in 0..steps {
        out.extend(standard_normal(rng, envs * ACTION_DIM));
    }
    out
}

/// Action dimensions.
const ACTION_DIM: usize = crate::nets::ACTION_DIM as usize;
/// Width of an acting row copied out of libtorch: the action, the env action, the value.
const PACKED: usize = 2 * ACTION_DIM + 1;

/// One n-step segment of `t` steps from `b` envs, time-major (`[T, B]` at `t * B + b`).
#[derive(Debug, Clone, Default)]
pub struct Segment {
    /// Steps `T`.
    pub t: usize,
    /// Envs `B`.
    pub b: usize,
    /// Network input width `D`.
    pub dim: usize,
    /// `[T, B, D]` observations the actions were taken in.
    pub obs: Vec<f32>,
    /// `[T, B, 2]` actions as sampled (unclipped: what `log pi` refers to).
    pub actions: Vec<f32>,
    /// `[T, B, 2]` actions as sent to the env (clipped to `[-1, 1]`).
    pub env_actions: Vec<f32>,
    /// `[T, B]` rewards times the reward scale.
    pub rewards: Vec<f32>,
    /// `[T, B]` rewards in env units.
    pub raw_rewards: Vec<f32>,
    /// `[T, B]` `V(s_t)` at acting time.
    pub values: Vec<f32>,
    /// `[T, B]` the MDP ended after the step.
    pub terminated: Vec<bool>,
    /// `[T, B]` the episode was cut after the step (time limit).
    pub truncated: Vec<bool>,
    /// `[T, B]` `V(s_final)` where truncated.
    pub final_values: Vec<f32>,
    /// `[T, B, D]` the real next observations (final ones where an episode ended).
    pub next_obs: Vec<f32>,
    /// `[B]` `V(s_T)` after the segment.
    pub bootstrap: Vec<f32>,
}

impl Segment {
    /// The segment as a [`Rollout`] for the return computations.
    pub fn rollout(&self) -> Rollout<'_> {
        Rollout {
            t: self.t,
            b: self.b,
            rewards: &self.rewards,
            values: &self.values,
            terminated: &self.terminated,
            truncated: &self.truncated,
            final_values: &self.final_values,
            bootstrap_values: &self.bootstrap,
        }
    }

    /// Env steps of the segment (`T * B`).
    pub fn steps(&self) -> u64 {
        (self.t * self.b) as u64
    }

    /// The mean env reward per step (env units).
    pub fn reward_per_step(&self) -> f64 {
        self.raw_rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / self.raw_rewards.len() as f64
    }

    /// Whether env `b` ended (terminated or truncated) at step `t`.
    pub fn ended(&self, t: usize, b: usize) -> bool {
        let i = t * self.b + b;
        self.terminated[i] || self.truncated[i]
    }
}

/// A [`VecEnv`] with its network-input buffer and running episode returns.
pub struct Rollouts {
    venv: VecEnv,
    dim: usize,
    /// `[B, D]` the current network inputs.
    current: Vec<f32>,
    /// Running return (env units) of each env's episode.
    returns: Vec<f64>,
}

impl Rollouts {
    /// The training envs of `config`: `a2c.num_envs` envs of its env config on
    /// the threads of `a2c.env_threads` ([`A2cConfig::env_stepping_threads`](crate::train::A2cConfig::env_stepping_threads)).
    pub fn of(config: &TrainConfig) -> Result<Self, TrainError> {
        let n = config.a2c.num_envs;
        let venv = VecEnv::new(config.env_config(), n, config.a2c.env_stepping_threads())?;
        let dim = venv.obs_dim() + venv.raster_len();
        Ok(Rollouts {
            venv,
            dim,
            current: Vec::new(),
            returns: vec![0.0; n],
        })
    }

    /// The env (for its spec and shape).
    pub fn env(&self) -> &ocirl_sim::Env {
        &self.venv.envs()[0]
    }

    /// Network input width.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Resets every env, dropping its running episode: env `i` starts with
    /// [`ocirl_sim::episode_seed`]`(seed, i, 0)` and continues with episode `k`'s.
    pub fn reset(&mut self, seed: u64) -> Result<(), TrainError> {
        self.venv.try_reset(seed)?;
        self.returns.fill(0.0);
        self.current = self.rows(false);
        Ok(())
    }

    /// Network input rows of the current (or final) observations.
    fn rows(&self, final_obs: bool) -> Vec<f32> {
        let (obs, raster) = if final_obs {
            (self.venv.final_obs(), self.venv.final_raster())
        } else {
            (self.venv.obs(), self.venv.raster())
        };
        let (od, rl) = (self.venv.obs_dim(), self.venv.raster_len());
        let mut out = Vec::with_capacity(self.venv.num_envs() * self.dim);
        for i in 0..self.venv.num_envs() {
            let r = (rl > 0).then(|| &raster[i * rl..(i + 1) * rl]);
            crate::train::policy::flat_obs_row(&obs[i * od..(i + 1) * od], r, &mut out);
        }
        out
    }

    fn tensor(&self, rows: &[f32]) -> Tensor {
        Tensor::from_slice(rows).reshape([(rows.len() / self.dim) as i64, self.dim as i64])
    }

    /// Plays `config.a2c.n_steps` steps with `net` (one batched forward per step, in
    /// evaluation mode, without gradient), sampling with `noise` (from [`draw_noise`]) or
    /// taking the mean for `None`, rewards times `config.reward_scale`. Finished episodes go
    /// into `window`.
    pub fn play(
        &mut self,
        net: &ActorCritic,
        noise: Option<&[f32]>,
        config: &TrainConfig,
        window: &mut EpisodeWindow,
    ) -> Result<Segment, TrainError> {
        let (t, reward_scale) = (config.a2c.n_steps, config.reward_scale);
        let b = self.venv.num_envs();
        let d = self.dim;
        let mut s = Segment {
            t,
            b,
            dim: d,
            obs: Vec::with_capacity(t * b * d),
            next_obs: Vec::with_capacity(t * b * d),
            ..Segment::default()
        };
        let per_step = b * ACTION_DIM;
        if let Some(noise) = noise
            && noise.len() != t * per_step
        {
            return Err(TrainError::Config(format!(
                "a segment of {t} steps in {b} envs needs {} noise values, got {}",
                t * per_step,
                noise.len()
            )));
        }
        for step in 0..t {
            let acting = span(Part::Act);
            let x = self.tensor(&self.current);
            let step_noise = noise.map(|z| &z[step * per_step..(step + 1) * per_step]);
            let out = net.act_with_noise(&x, step_noise)?;
            // One copy out of libtorch: `[B, PACKED]` rows of action, env action, value.
            let packed = Tensor::cat(&[&out.action, &out.env_action, &out.value.unsqueeze(1)], 1);
            let packed: Vec<f32> = Vec::try_from(&packed.flatten(0, -1))?;
            let env_actions: Vec<f32> = packed
                .chunks_exact(PACKED)
                .flat_map(|r| [r[2], r[3]])
                .collect();
            drop(acting);
            let stepping = span(Part::Env);
            self.venv.step(&env_actions)?;
            s.obs.extend_from_slice(&self.current);
            s.env_actions.extend_from_slice(&env_actions);
            for row in packed.chunks_exact(PACKED) {
                s.actions.extend_from_slice(&row[0..2]);
                s.values.push(row[4]);
            }
            let finals = self.rows(true);
            let next = self.rows(false);
            drop(stepping);
            let mut fin_vals = vec![0.0f32; b];
            let truncated_any = self.venv.truncated().iter().any(|&x| x);
            if truncated_any {
                let _s = span(Part::Act);
                let _g = tch::no_grad_guard();
                let v = net.value(&self.tensor(&finals), false)?;
                fin_vals = Vec::try_from(&v)?;
            }
            for i in 0..b {
                let raw = self.venv.rewards()[i];
                let term = self.venv.terminated()[i];
                let trunc = self.venv.truncated()[i];
                s.raw_rewards.push(raw);
                s.rewards.push((f64::from(raw) * reward_scale) as f32);
                s.terminated.push(term);
                s.truncated.push(trunc);
                s.final_values.push(if trunc { fin_vals[i] } else { 0.0 });
                self.returns[i] += f64::from(raw);
                if term || trunc {
                    s.next_obs.extend_from_slice(&finals[i * d..(i + 1) * d]);
                    window.push(self.returns[i], self.venv.infos()[i].success);
                    self.returns[i] = 0.0;
                } else {
                    s.next_obs.extend_from_slice(&next[i * d..(i + 1) * d]);
                }
            }
            self.current = next;
        }
        let _s = span(Part::Act);
        let _g = tch::no_grad_guard();
        let v = net.value(&self.tensor(&self.current), false)?;
        s.bootstrap = Vec::try_from(&v)?;
        Ok(s)
    }
}
