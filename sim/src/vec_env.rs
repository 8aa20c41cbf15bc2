//! [`VecEnv`]: N environments stepped together (in parallel with rayon), with auto-reset,
//! filling contiguous buffers a learner can hand to a tensor library without per-env copies
//! (`f32` observations and rewards; the episode ends as `bool`s, which a learner turns into
//! whatever masks it needs).
//!
//! **Seeds.** Episode `k` of env `i` (k = 0 at [`VecEnv::reset`], then 1, 2, ... at each
//! automatic reset) is reset with [`episode_seed`]`(seed, i, k)`, a splitmix64 hash of the
//! three with bit 63 cleared ([`crate::seed`]). So every episode of every env has its own seed, the whole run
//! is a function of `seed`, runs with different seeds share no episodes (with `seed + i +
//! k * N`, seed 0's env `i + 1` replayed seed 1's env `i`), and no episode seed lies in the
//! evaluation half of the seed space (`ocirl_agents::eval` sets bit 63 for evaluation seeds).
//!
//! **Auto-reset ("same step", like Gymnasium's `AutoresetMode.SAME_STEP`).** When env `i`
//! ends on a step, it is reset at once within that step: row `i` of [`VecEnv::obs`] (and
//! [`VecEnv::raster`]) holds the first observation of the next episode, and the final
//! observation of the episode that ended is in row `i` of [`VecEnv::final_obs`] (and
//! [`VecEnv::final_raster`]), with [`VecEnv::terminated`] or [`VecEnv::truncated`] true
//! and [`VecEnv::infos`]`[i]` the info of that last step. Rows of envs that did not end
//! hold stale data in the `final_*` buffers.

use std::sync::Arc;

use rayon::prelude::*;

use crate::seed::{EVAL_SEED_BIT, splitmix64};
use crate::{Action, Env, EnvAssets, EnvConfig, Info, SimError};

/// The reset seed of episode `episode` (0 = the one started by [`VecEnv::reset`]) of env
/// `env` in a [`VecEnv`] reset with `seed`:
/// `splitmix64(splitmix64(splitmix64(seed) ^ env) ^ episode)` ([`crate::seed::splitmix64`])
/// with bit 63 cleared.
///
/// Each stage is a bijection, so for one `(seed, env)` the episodes' 64-bit hashes are all
/// distinct, and different `(seed, env, episode)` collide only by chance (about
/// `n^2 / 2^64` for `n` episodes). Bit 63 is cleared so that an episode seed is never an
/// evaluation seed ([`EVAL_SEED_BIT`]).
pub fn episode_seed(seed: u64, env: usize, episode: u64) -> u64 {
    let h = splitmix64(splitmix64(splitmix64(seed) ^ env as u64) ^ episode);
    h & !EVAL_SEED_BIT
}

/// N environments with auto-reset and contiguous buffers (see the module docs).
pub struct VecEnv {
    envs: Vec<Env>,
    pool: rayon::ThreadPool,
    threads: usize,
    seed: u64,
    episodes: Vec<u64>,
    obs_dim: usize,
    raster_len: usize,
    obs: Vec<f32>,
    raster: Vec<f32>,
    final_obs: Vec<f32>,
    final_raster: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    infos: Vec<Info>,
}

impl std::fmt::Debug for VecEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VecEnv")
            .field("num_envs", &self.envs.len())
            .field("threads", &self.threads)
            .finish_non_exhaustive()
    }
}

/// One env's share of a [`VecEnv::step`]: the env, its action, and its rows of every output.
type StepRow<'a> = (
    (
        (
            (
                (
                    (
                        (
                            (((&'a mut Env, &'a Action), &'a mut [f32]), &'a mut [f32]),
                            &'a mut [f32],
                        ),
                        &'a mut [f32],
                    ),
                    &'a mut f32,
                ),
                &'a mut bool,
            ),
            &'a mut bool,
        ),
        &'a mut Info,
    ),
    &'a mut u64,
);

impl VecEnv {
    /// `n` envs of one config, sharing the town and geometry, stepped on `threads` threads
    /// (0 = rayon's default, the number of cores). Call [`VecEnv::reset`] first.
    pub fn new(config: EnvConfig, n: usize, threads: usize) -> Result<Self, SimError> {
        let assets = Arc::new(EnvAssets::new(&config)?);
        Self::with_assets(assets, n, threads)
    }

    /// Like [`VecEnv::new`] on assets already built.
    pub fn with_assets(assets: Arc<EnvAssets>, n: usize, threads: usize) -> Result<Self, SimError> {
        if n == 0 {
            return Err(SimError::Config("a VecEnv needs at least one env".into()));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| SimError::Config(format!("cannot start {threads} threads: {e}")))?;
        let threads = pool.current_num_threads();
        let envs = (0..n)
            .map(|_| Env::with_assets(assets.clone()))
            .collect::<Result<Vec<_>, _>>()?;
        let obs_dim = envs[0].obs_dim();
        let raster_len = envs[0].raster().len();
        Ok(Self {
            envs,
            pool,
            threads,
            seed: 0,
            episodes: vec![0; n],
            obs_dim,
            raster_len,
            obs: vec![0.0; n * obs_dim],
            // One dummy float per env when the raster is off, so the parallel zips below
            // always have N rows.
            raster: vec![0.0; n * raster_len.max(1)],
            final_obs: vec![0.0; n * obs_dim],
            final_raster: vec![0.0; n * raster_len.max(1)],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            infos: vec![Info::default(); n],
        })
    }

    /// Resets env `i` with [`episode_seed`]`(seed, i, 0)` and fills [`VecEnv::obs`].
    ///
    /// # Panics
    /// If the town cannot produce a route for one of these seeds (see [`Env::reset`]);
    /// [`VecEnv::try_reset`] returns the error instead.
    pub fn reset(&mut self, seed: u64) -> &[f32] {
        if let Err(err) = self.try_reset(seed) {
            panic!("{err}");
        }
        &self.obs
    }

    /// [`VecEnv::reset`] that returns an error when the town cannot produce a route for one
    /// of the seeds. The VecEnv must then be reset again before it is stepped.
    pub fn try_reset(&mut self, seed: u64) -> Result<&[f32], SimError> {
        self.seed = seed;
        self.episodes.fill(0);
        let (od, rl) = (self.obs_dim, self.raster_len);
        let envs = &mut self.envs;
        let obs = &mut self.obs;
        let raster = &mut self.raster;
        let infos = &mut self.infos;
        self.pool.install(|| {
            envs.par_iter_mut()
                .zip(obs.par_chunks_mut(od))
                .zip(raster.par_chunks_mut(rl.max(1)))
                .zip(infos.par_iter_mut())
                .enumerate()
                .try_for_each(|(i, (((env, o), r), info))| {
                    env.try_reset_in_place(episode_seed(seed, i, 0))?;
                    o.copy_from_slice(env.obs_vector());
                    if rl > 0 {
                        r.copy_from_slice(env.raster());
                    }
                    *info = *env.info();
                    Ok::<(), SimError>(())
                })
        })?;
        self.rewards.fill(0.0);
        self.terminated.fill(false);
        self.truncated.fill(false);
        Ok(&self.obs)
    }

    /// Steps every env with its action: `actions` holds N × [steer, throttle_brake]. All
    /// actions are validated first; a NaN or infinite one is an error and no env is stepped.
    /// An automatic reset whose seed yields no route (see [`Env::try_reset`]) is an error
    /// after the step; the VecEnv must then be reset before it is stepped again.
    pub fn step(&mut self, actions: &[f32]) -> Result<(), SimError> {
        let n = self.envs.len();
        if actions.len() != 2 * n {
            return Err(SimError::ActionLength(actions.len()));
        }
        let mut valid = Vec::with_capacity(n);
        for a in actions.chunks_exact(2) {
            valid.push(Action::new(a[0], a[1]).validated()?);
        }
        let (od, rl) = (self.obs_dim, self.raster_len);
        let seed = self.seed;
        let envs = &mut self.envs;
        let pool = &self.pool;
        let obs = &mut self.obs;
        let raster = &mut self.raster;
        let final_obs = &mut self.final_obs;
        let final_raster = &mut self.final_raster;
        let rewards = &mut self.rewards;
        let terminated = &mut self.terminated;
        let truncated = &mut self.truncated;
        let infos = &mut self.infos;
        let episodes = &mut self.episodes;
        let body = |(i, ((((((((((env, a), o), r), fo), fr), rew), term), trunc), info), ep)): (
            usize,
            StepRow<'_>,
        )| {
            let out = env.step_in_place(*a)?;
            *rew = out.reward as f32;
            *term = out.terminated;
            *trunc = out.truncated;
            *info = *env.info();
            if out.terminated || out.truncated {
                fo.copy_from_slice(env.obs_vector());
                if rl > 0 {
                    fr.copy_from_slice(env.raster());
                }
                *ep += 1;
                env.try_reset_in_place(episode_seed(seed, i, *ep))?;
            }
            o.copy_from_slice(env.obs_vector());
            if rl > 0 {
                r.copy_from_slice(env.raster());
            }
            Ok::<(), SimError>(())
        };
        if self.threads == 1 {
            // One thread: step on the caller's, without handing every step to the pool and
            // waking it (at 8 envs the hand-off cost more than a second thread gained).
            return envs
                .iter_mut()
                .zip(valid.iter())
                .zip(obs.chunks_mut(od))
                .zip(raster.chunks_mut(rl.max(1)))
                .zip(final_obs.chunks_mut(od))
                .zip(final_raster.chunks_mut(rl.max(1)))
                .zip(rewards.iter_mut())
                .zip(terminated.iter_mut())
                .zip(truncated.iter_mut())
                .zip(infos.iter_mut())
                .zip(episodes.iter_mut())
                .enumerate()
                .try_for_each(body);
        }
        pool.install(|| {
            envs.par_iter_mut()
                .zip(valid.par_iter())
                .zip(obs.par_chunks_mut(od))
                .zip(raster.par_chunks_mut(rl.max(1)))
                .zip(final_obs.par_chunks_mut(od))
                .zip(final_raster.par_chunks_mut(rl.max(1)))
                .zip(rewards.par_iter_mut())
                .zip(terminated.par_iter_mut())
                .zip(truncated.par_iter_mut())
                .zip(infos.par_iter_mut())
                .zip(episodes.par_iter_mut())
                .enumerate()
                .try_for_each(body)
        })
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Worker threads.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Length of one observation vector.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Length of one raster (0 when disabled).
    pub fn raster_len(&self) -> usize {
        self.raster_len
    }

    /// Observations, N × obs_dim, row-major (after auto-reset: the new episodes' first).
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// Rasters, N × C × H × W (empty when disabled).
    pub fn raster(&self) -> &[f32] {
        &self.raster[..self.envs.len() * self.raster_len]
    }

    /// Final observations of the episodes that ended on the last step (rows of those envs).
    pub fn final_obs(&self) -> &[f32] {
        &self.final_obs
    }

    /// Final rasters of the episodes that ended on the last step.
    pub fn final_raster(&self) -> &[f32] {
        &self.final_raster[..self.envs.len() * self.raster_len]
    }

    /// Rewards of the last step, N.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    /// Where the episode terminated on the last step (the MDP ended), N.
    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }

    /// Where the episode was truncated (stopped from outside the MDP: the time limit) on the
    /// last step, N.
    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }

    /// Infos of the last step (of the ended episode, for envs that ended).
    pub fn infos(&self) -> &[Info] {
        &self.infos
    }

    /// The envs, read only (routes, poses, towns).
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::EpisodeConfig;

    fn vec_env(n: usize) -> VecEnv {
        let config = EnvConfig {
            town: "town2".into(),
            episode: EpisodeConfig {
                time_limit_s: Some(0.1),
                ..EpisodeConfig::default()
            },
            ..EnvConfig::default()
        };
        VecEnv::new(config, n, 1).unwrap()
    }

    #[test]
    fn a_reset_without_route_is_an_error_from_try_reset_and_step() {
        let mut v = vec_env(2);
        v.reset(5);
        for env in &mut v.envs {
            env.config_mut().episode.min_route_length = 1.0e6;
        }
        let err = v.try_reset(6).unwrap_err();
        assert!(err.to_string().contains("no route"), "{err}");
        // 0.1 s at 20 Hz: the second step ends both episodes and their auto-resets fail.
        let mut v = vec_env(2);
        v.reset(5);
        for env in &mut v.envs {
            env.config_mut().episode.min_route_length = 1.0e6;
        }
        v.step(&[0.0, 0.3, 0.0, 0.3]).unwrap();
        let err = v.step(&[0.0, 0.3, 0.0, 0.3]).unwrap_err();
        let expected = format!("reset with seed {}", episode_seed(5, 0, 1));
        let other = format!("reset with seed {}", episode_seed(5, 1, 1));
        let text = err.to_string();
        assert!(text.contains(&expected) || text.contains(&other), "{text}");
    }
}
