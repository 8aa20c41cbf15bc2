//! [`check_env`]: a port of Gymnasium's env checker (`gymnasium/utils/env_checker.py`:
//! `check_reset_seed_determinism`, `check_step_determinism`, the observation-space and reward
//! checks) for [`Env`].

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::seed::GOLDEN_GAMMA;
use crate::{Action, EndReason, Env, EnvConfig, Obs, RewardKind, SimError};

/// What [`check_env`] ran.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CheckReport {
    /// Steps taken in each of the twin envs.
    pub steps: usize,
    /// Episodes that ended (and were reset) during them.
    pub episodes: usize,
    /// How the episodes ended.
    pub ends: Vec<EndReason>,
    /// Length of the observation vector.
    pub obs_dim: usize,
}

fn fail<T>(msg: String) -> Result<T, SimError> {
    Err(SimError::Check(msg))
}

/// Checks that `obs` lies in the env's observation space.
fn check_obs(env: &Env, obs: &Obs, at: &str) -> Result<(), String> {
    if obs.vector.len() != env.obs_dim() {
        return Err(format!(
            "{at}: obs has {} elements, obs_dim is {}",
            obs.vector.len(),
            env.obs_dim()
        ));
    }
    for f in env.obs_layout() {
        for (k, &v) in obs.vector[f.offset..f.offset + f.len].iter().enumerate() {
            if !v.is_finite() || v < f.low || v > f.high {
                return Err(format!(
                    "{at}: obs field `{}`[{k}] = {v} is outside [{}, {}]",
                    f.name, f.low, f.high
                ));
            }
        }
    }
    match (&obs.raster, env.raster_shape()) {
        (None, None) => {}
        (Some(r), Some([c, h, w])) => {
            if r.len() != c * h * w {
                return Err(format!(
                    "{at}: raster has {} values, shape is {c}x{h}x{w}",
                    r.len()
                ));
            }
            if let Some(v) = r.iter().find(|v| !(0.0..=1.0).contains(*v)) {
                return Err(format!("{at}: raster value {v} outside [0, 1]"));
            }
        }
        _ => return Err(format!("{at}: raster presence does not match the config")),
    }
    Ok(())
}

fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn same_obs(a: &Obs, b: &Obs) -> bool {
    same_bits(&a.vector, &b.vector)
        && match (&a.raster, &b.raster) {
            (Some(x), Some(y)) => same_bits(x, y),
            (None, None) => true,
            _ => false,
        }
}

/// Runs Gymnasium's checks on two envs built from `config`, for `steps` steps of seeded
/// pseudo-random (smoothly varying) actions from `seed`:
///
/// - reset with the same seed gives bit-identical observations (on one env, and across two);
/// - every observation lies in its layout's ranges (and the raster in [0, 1]);
/// - rewards are finite and equal `info.terms.total`; `terminated` and `truncated` are never
///   both set and match `info.end`; the reward terms sum to their totals;
/// - the two envs fed the same actions stay bit-identical, step after step, across resets;
/// - a NaN action is an error and changes nothing; stepping an ended episode is an error;
/// - another seed gives another trajectory.
pub fn check_env(config: &EnvConfig, seed: u64, steps: usize) -> Result<CheckReport, SimError> {
    let (mut a, mut b, oa) = check_reset_determinism(config, seed)?;
    let (episodes, ends, first_rewards) = check_step_determinism(&mut a, &mut b, seed, steps)?;
    check_other_seed(&a, seed, &oa, &first_rewards)?;
    Ok(CheckReport {
        steps,
        episodes,
        ends,
        obs_dim: a.obs_dim(),
    })
}

/// `check_reset_seed_determinism`: two envs (and a third built afresh) reset with the same
/// seed give bit-identical observations, in the space, also after a step; stepping before
/// reset is an error. Returns the twin envs, reset with `seed`, and their first observation.
fn check_reset_determinism(config: &EnvConfig, seed: u64) -> Result<(Env, Env, Obs), SimError> {
    let mut a = Env::new(config.clone())?;
    let mut b = Env::with_assets(a.assets().clone())?;
    let mut fresh = Env::new(config.clone())?;

    // check_reset_seed_determinism.
    let oa = a.try_reset(seed)?;
    let ob = b.try_reset(seed)?;
    let of = fresh.try_reset(seed)?;
    if !same_obs(&oa, &ob) || !same_obs(&oa, &of) {
        return fail(format!(
            "reset({seed}) gives different observations in two envs"
        ));
    }
    if let Err(e) = check_obs(&a, &oa, "reset") {
        return fail(e);
    }
    if a.step(Action::default()).is_err() {
        return fail("step after reset failed".into());
    }
    let again = a.try_reset(seed)?;
    if !same_obs(&oa, &again) {
        return fail(format!(
            "reset({seed}) after a step differs from the first reset({seed})"
        ));
    }
    b.try_reset(seed)?;

    // Stepping before reset is an error.
    let mut unreset = Env::with_assets(a.assets().clone())?;
    if !matches!(unreset.step(Action::default()), Err(SimError::NotReset)) {
        return fail("step before reset did not fail with NotReset".into());
    }
    Ok((a, b, oa))
}

/// `check_step_determinism`, with the space and reward checks on the way: the twin envs fed
/// the same seeded actions stay bit-identical across resets, every step's observation,
/// reward and end flags are as Gymnasium requires. Returns the episodes that ended, how, and
/// the rewards of the first episode.
fn check_step_determinism(
    a: &mut Env,
    b: &mut Env,
    seed: u64,
    steps: usize,
) -> Result<(usize, Vec<EndReason>, Vec<f64>), SimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut steer, mut throttle) = (0.0f32, 0.5f32);
    let mut episodes = 0;
    let mut ends = Vec::new();
    let mut episode_seed = seed;
    let mut first_rewards = Vec::new();
    for i in 0..steps {
        steer = (steer + rng.random_range(-0.3f32..0.3)).clamp(-1.2, 1.2);
        throttle = (throttle + rng.random_range(-0.3f32..0.3)).clamp(-1.2, 1.2);
        let action = Action::new(steer, throttle);
        if i == steps / 2 {
            // A NaN action is an error and changes nothing.
            if a.step(Action::new(f32::NAN, 0.0)).is_ok() {
                return fail("a NaN action did not fail".into());
            }
        }
        let sa = a.step(action)?;
        let sb = b.step(action)?;
        let at = format!("step {i}");
        if !same_obs(&sa.obs, &sb.obs)
            || sa.reward.to_bits() != sb.reward.to_bits()
            || sa.info.terms != sb.info.terms
        {
            return fail(format!(
                "{at}: two envs with the same seed and actions diverged"
            ));
        }
        if let Err(e) = check_obs(a, &sa.obs, &at) {
            return fail(e);
        }
        if !sa.reward.is_finite() || sa.reward != sa.info.terms.total {
            return fail(format!(
                "{at}: reward {} is not finite or differs from info.terms.total",
                sa.reward
            ));
        }
        let t = &sa.info.terms;
        for kind in RewardKind::ALL {
            let sum: f64 = t.term_values(kind).iter().sum();
            if (sum - t.total_of(kind)).abs() > 1e-9 {
                return fail(format!(
                    "{at}: the {kind:?} reward terms do not sum to their total"
                ));
            }
        }
        if sa.terminated && sa.truncated {
            return fail(format!("{at}: both terminated and truncated"));
        }
        let flagged = sa.terminated || sa.truncated;
        if flagged != sa.info.end.is_some()
            || sa
                .info
                .end
                .is_some_and(|e| e.is_termination() != sa.terminated)
        {
            return fail(format!(
                "{at}: terminated/truncated do not match info.end = {:?}",
                sa.info.end
            ));
        }
        if episode_seed == seed {
            first_rewards.push(sa.reward);
        }
        if flagged {
            if !matches!(a.step(action), Err(SimError::EpisodeOver(_))) {
                return fail(format!("{at}: stepping an ended episode did not fail"));
            }
            episodes += 1;
            ends.push(sa.info.end.expect("flagged"));
            episode_seed = seed.wrapping_add(episodes as u64);
            let ra = a.try_reset(episode_seed)?;
            let rb = b.try_reset(episode_seed)?;
            if !same_obs(&ra, &rb) {
                return fail(format!("{at}: resets with the same seed differ"));
            }
        }
    }
    Ok((episodes, ends, first_rewards))
}

/// Another seed gives another trajectory: an env reset with a seed far from `seed` and
/// its resets, fed the same actions, differs from the first episode (`oa`, `first_rewards`).
fn check_other_seed(a: &Env, seed: u64, oa: &Obs, first_rewards: &[f64]) -> Result<(), SimError> {
    // The top half of the golden gamma (0x9E37_79B9): far from `seed` and its resets.
    let other = seed.wrapping_add(GOLDEN_GAMMA >> 32);
    let mut c = Env::with_assets(a.assets().clone())?;
    let oc = c.try_reset(other)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut steer, mut throttle) = (0.0f32, 0.5f32);
    let mut differs = !same_obs(&oc, oa);
    for r in first_rewards {
        steer = (steer + rng.random_range(-0.3f32..0.3)).clamp(-1.2, 1.2);
        throttle = (throttle + rng.random_range(-0.3f32..0.3)).clamp(-1.2, 1.2);
        match c.step(Action::new(steer, throttle)) {
            Ok(s) => {
                if s.reward.to_bits() != r.to_bits() {
                    differs = true;
                }
                if s.terminated || s.truncated {
                    break;
                }
            }
            Err(_) => break,
        }
    }
    if !differs {
        return fail(format!("seeds {seed} and {other} gave the same trajectory"));
    }
    Ok(())
}
