//! Discounted n-step returns and generalised advantage estimation (GAE) on time-major rollouts.
//!
//! Pure functions on flat `f32` slices so that A2C, A2CfD and A2CfDoC share one tested
//! implementation and none of them touches tensors for this bookkeeping (the shape of Brax's
//! `compute_gae` and cleanrl's `test_jax_compute_gae`).
//!
//! # Shapes
//!
//! A rollout of `T` steps from `B` environments is stored **time-major**: element `(t, b)` is at
//! index `t * B + b`. Every `[T, B]` slice below has length `T * B`; `bootstrap_values` is `[B]`.
//!
//! # Episode ends: `terminated` versus `truncated`
//!
//! Following Gymnasium, `terminated[t, b]` means the MDP ended at step `t` (collision, goal, off
//! road): the value of what follows is zero, nothing is bootstrapped. `truncated[t, b]` means
//! something outside the MDP stopped the episode (the time limit): the return continues past the
//! cut in expectation, so step `t` bootstraps from `V(s_final)`, the value of the **real final
//! observation** of that episode, which the caller passes in `final_values[t, b]`.
//!
//! The convention for where that value comes from: a `VecEnv` that resets automatically returns
//! the first observation of the next episode as the "next observation" of an ending step, and
//! keeps the real final observation aside (ocirl's `VecEnv::final_obs`, like Gymnasium's and
//! SB3's `terminal_observation`). The caller evaluates the critic on that real final observation and
//! writes the result into `final_values[t, b]`. Entries of `final_values` where `truncated` is
//! false (or where `terminated` is also true) are never read; fill them with anything, zero is
//! customary. When both flags are set, termination wins and nothing is bootstrapped.
//!
//! In either case the recursion does not continue across an episode end: `values[t + 1, b]` then
//! belongs to the next episode. For the last step `t = T - 1` of a rollout that did not end,
//! the return bootstraps from `bootstrap_values[b] = V(s_T)`, the value of the observation after
//! the rollout.

/// Errors of the return computations: inconsistent slice lengths or out-of-range parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReturnsError {
    /// A slice does not have the length its shape requires.
    #[error("`{name}` has length {actual}, expected {expected} (shape [T={t}, B={b}])")]
    Length {
        /// Which argument.
        name: &'static str,
        /// Its length.
        actual: usize,
        /// The length required by `t` and `b`.
        expected: usize,
        /// Number of time steps.
        t: usize,
        /// Number of environments.
        b: usize,
    },
    /// A discount or GAE parameter outside `[0, 1]` (or not finite).
    #[error("`{name}` = {value} must lie in [0, 1]")]
    Parameter {
        /// Which parameter.
        name: &'static str,
        /// Its value.
        value: f32,
    },
}

/// A time-major rollout of `t` steps from `b` environments, borrowed as flat slices.
/// See the [module documentation](self) for the layout and the episode-end convention.
#[derive(Debug, Clone, Copy)]
pub struct Rollout<'a> {
    /// Number of time steps `T`.
    pub t: usize,
    /// Number of environments `B`.
    pub b: usize,
    /// `[T, B]`: reward received for the action at step `t`.
    pub rewards: &'a [f32],
    /// `[T, B]`: critic value `V(s_t)` of the observation the action was taken in.
    pub values: &'a [f32],
    /// `[T, B]`: the MDP ended after step `t` (no bootstrap).
    pub terminated: &'a [bool],
    /// `[T, B]`: the episode was cut after step `t` by something outside the MDP (time limit);
    /// bootstraps from `final_values`.
    pub truncated: &'a [bool],
    /// `[T, B]`: `V(s_final)` of the real final observation, read only where `truncated` is true
    /// and `terminated` is false.
    pub final_values: &'a [f32],
    /// `[B]`: `V(s_T)` of the observation after the last step of the rollout.
    pub bootstrap_values: &'a [f32],
}

/// Advantages and the matching return targets, both `[T, B]` time-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Advantages {
    /// `A_t`, the GAE(lambda) advantage estimate.
    pub advantages: Vec<f32>,
    /// `A_t + V(s_t)`, the regression target of the critic (for lambda = 1, the n-step return).
    pub returns: Vec<f32>,
}

impl Rollout<'_> {
    /// Checks every slice length against `t` and `b`.
    pub fn validate(&self) -> Result<(), ReturnsError> {
        let n = self.t * self.b;
        let check = |name, actual: usize, expected| {
            if actual == expected {
                Ok(())
            } else {
                Err(ReturnsError::Length {
                    name,
                    actual,
                    expected,
                    t: self.t,
                    b: self.b,
                })
            }
        };
        check("rewards", self.rewards.len(), n)?;
        check("values", self.values.len(), n)?;
        check("terminated", self.terminated.len(), n)?;
        check("truncated", self.truncated.len(), n)?;
        check("final_values", self.final_values.len(), n)?;
        check("bootstrap_values", self.bootstrap_values.len(), self.b)
    }

    /// The value that step `i = t * B + b` bootstraps from if the episode goes on (the next
    /// observation's value, or `bootstrap_values` at the last step), and whether it continues.
    /// Returns `(next_value, continues)`; `next_value` already accounts for episode ends.
    fn next(&self, t: usize, b: usize) -> (f32, bool) {
        let i = t * self.b + b;
        if self.terminated[i] {
            (0.0, false)
        } else if self.truncated[i] {
            (self.final_values[i], false)
        } else if t + 1 == self.t {
            (self.bootstrap_values[b], true)
        } else {
            (self.values[i + self.b], true)
        }
    }
}

fn check_unit(name: &'static str, value: f32) -> Result<(), ReturnsError> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(ReturnsError::Parameter { name, value })
    }
}

/// Discounted n-step returns with bootstrap, the critic targets of A2C (eq. 4):
/// `R_t = r_t + gamma * R_{t+1}` within an episode, `R_t = r_t` at a termination,
/// `R_t = r_t + gamma * V(s_final)` at a truncation, and `R_{T-1} = r + gamma * V(s_T)` at the
/// end of a rollout that did not end. Each step looks ahead at most to the rollout's end, so the
/// first step of a `T`-step rollout gets a `T`-step return. Result is `[T, B]`.
pub fn n_step_returns(rollout: &Rollout<'_>, gamma: f32) -> Result<Vec<f32>, ReturnsError> {
    rollout.validate()?;
    check_unit("gamma", gamma)?;
    let (t_len, b_len) = (rollout.t, rollout.b);
    let mut returns = vec![0.0; t_len * b_len];
    for b in 0..b_len {
        // The return of the step after the current one, valid only while the episode continues.
        let mut later = 0.0;
        for t in (0..t_len).rev() {
            let i = t * b_len + b;
            let (next_value, continues) = rollout.next(t, b);
            let tail = if continues && t + 1 < t_len {
                later
            } else {
                next_value
            };
            returns[i] = rollout.rewards[i] + gamma * tail;
            later = returns[i];
        }
    }
    Ok(returns)
}

/// Generalised advantage estimation (Schulman et al. 2016):
/// `delta_t = r_t + gamma * V_next - V(s_t)` with `V_next` as in [`n_step_returns`] (zero at a
/// termination, `V(s_final)` at a truncation), and `A_t = delta_t + gamma * lambda * A_{t+1}`
/// within an episode, `A_t = delta_t` at its end. `lambda = 1` gives `returns` equal to
/// [`n_step_returns`]; `lambda = 0` gives one-step TD errors. Results are `[T, B]`.
pub fn gae(rollout: &Rollout<'_>, gamma: f32, lambda: f32) -> Result<Advantages, ReturnsError> {
    rollout.validate()?;
    check_unit("gamma", gamma)?;
    check_unit("lambda", lambda)?;
    let (t_len, b_len) = (rollout.t, rollout.b);
    let mut advantages = vec![0.0; t_len * b_len];
    for b in 0..b_len {
        let mut later = 0.0;
        for t in (0..t_len).rev() {
            let i = t * b_len + b;
            let (next_value, continues) = rollout.next(t, b);
            let delta = rollout.rewards[i] + gamma * next_value - rollout.values[i];
            let carry = if continues && t + 1 < t_len {
                gamma * lambda * later
            } else {
                0.0
            };
            advantages[i] = delta + carry;
            later = advantages[i];
        }
    }
    let returns = advantages
        .iter()
        .zip(rollout.values)
        .map(|(a, v)| a + v)
        .collect();
    Ok(Advantages {
        advantages,
        returns,
    })
}

/// One-step TD targets for replayed transitions `(s, a, r, s', terminated)`:
/// `y = r + gamma * V(s')` unless the transition terminated, then `y = r`. A truncated
/// transition stores its real final observation as `s'` (as cleanrl's `dqn.py` does), so it
/// bootstraps like any other. All slices have the same length `N`.
pub fn td_targets(
    rewards: &[f32],
    next_values: &[f32],
    terminated: &[bool],
    gamma: f32,
) -> Result<Vec<f32>, ReturnsError> {
    check_unit("gamma", gamma)?;
    let n = rewards.len();
    for (name, len) in [
        ("next_values", next_values.len()),
        ("terminated", terminated.len()),
    ] {
        if len != n {
            return Err(ReturnsError::Length {
                name,
                actual: len,
                expected: n,
                t: 1,
                b: n,
            });
        }
    }
    Ok(rewards
        .iter()
        .zip(next_values)
        .zip(terminated)
        .map(|((r, v), &term)| if term { *r } else { r + gamma * v })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    // An owned rollout for tests: the acting loop's segment, whose other fields stay empty.
    use crate::train::rollout::Segment as Owned;

    /// Random rollouts.
    trait Random {
        fn random(t: usize, b: usize, seed: u64) -> Self;
    }

    impl Random for Owned {
        fn random(t: usize, b: usize, seed: u64) -> Self {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let n = t * b;
            let mut f = |lo: f32, hi: f32| -> Vec<f32> {
                (0..n).map(|_| rng.random_range(lo..hi)).collect()
            };
            let rewards = f(-1.0, 1.0);
            let values = f(-2.0, 2.0);
            let final_values = f(-2.0, 2.0);
            let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
            let terminated = (0..n).map(|_| rng.random::<f32>() < 0.1).collect();
            let truncated = (0..n).map(|_| rng.random::<f32>() < 0.1).collect();
            let bootstrap = (0..b).map(|_| rng.random_range(-2.0..2.0)).collect();
            Owned {
                t,
                b,
                rewards,
                values,
                terminated,
                truncated,
                final_values,
                bootstrap,
                ..Owned::default()
            }
        }
    }

    /// The plain-loop reference, written the way cleanrl writes it (float masks, a
    /// `next_values` array with the truncation bootstrap folded in), independent of `next`.
    fn reference_gae(r: &Owned, gamma: f32, lambda: f32) -> (Vec<f32>, Vec<f32>) {
        let (t_len, b_len) = (r.t, r.b);
        let mut adv = vec![0.0f32; t_len * b_len];
        for b in 0..b_len {
            let mut lastgaelam = 0.0f32;
            for t in (0..t_len).rev() {
                let i = t * b_len + b;
                let done = (r.terminated[i] || r.truncated[i]) as u8 as f32;
                let next_nonterminal = 1.0 - r.terminated[i] as u8 as f32;
                let next_values = if r.terminated[i] {
                    0.0
                } else if r.truncated[i] {
                    r.final_values[i]
                } else if t == t_len - 1 {
                    r.bootstrap[b]
                } else {
                    r.values[i + b_len]
                };
                let delta = r.rewards[i] + gamma * next_values * next_nonterminal - r.values[i];
                let not_last = if t == t_len - 1 { 0.0 } else { 1.0 };
                lastgaelam = delta + gamma * lambda * (1.0 - done) * not_last * lastgaelam;
                adv[i] = lastgaelam;
            }
        }
        let ret = adv.iter().zip(&r.values).map(|(a, v)| a + v).collect();
        (adv, ret)
    }

    /// Direct sum reference for n-step returns: walk forward from each step.
    fn reference_n_step(r: &Owned, gamma: f32) -> Vec<f32> {
        let (t_len, b_len) = (r.t, r.b);
        let mut out = vec![0.0f32; t_len * b_len];
        for b in 0..b_len {
            for t0 in 0..t_len {
                let mut total = 0.0f64;
                let mut discount = 1.0f64;
                let mut t = t0;
                loop {
                    let i = t * b_len + b;
                    total += discount * r.rewards[i] as f64;
                    discount *= gamma as f64;
                    if r.terminated[i] {
                        break;
                    }
                    if r.truncated[i] {
                        total += discount * r.final_values[i] as f64;
                        break;
                    }
                    if t == t_len - 1 {
                        total += discount * r.bootstrap[b] as f64;
                        break;
                    }
                    t += 1;
                }
                out[t0 * b_len + b] = total as f32;
            }
        }
        out
    }

    fn assert_close(a: &[f32], b: &[f32], tol: f32) {
        assert_eq!(a.len(), b.len());
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= tol * (1.0 + y.abs()), "at {i}: {x} vs {y}");
        }
    }

    #[test]
    fn gae_matches_plain_loop_reference() {
        for (seed, gamma, lambda) in [(0, 0.99, 0.95), (1, 0.9, 1.0), (2, 0.5, 0.0), (3, 1.0, 0.7)]
        {
            let r = Owned::random(37, 5, seed);
            let got = gae(&r.rollout(), gamma, lambda).unwrap();
            let (adv, ret) = reference_gae(&r, gamma, lambda);
            assert_close(&got.advantages, &adv, 1e-5);
            assert_close(&got.returns, &ret, 1e-5);
        }
    }

    #[test]
    fn n_step_returns_match_forward_sum_and_gae_lambda_one() {
        for seed in 0..4 {
            let r = Owned::random(23, 3, 10 + seed);
            let got = n_step_returns(&r.rollout(), 0.97).unwrap();
            assert_close(&got, &reference_n_step(&r, 0.97), 1e-5);
            let via_gae = gae(&r.rollout(), 0.97, 1.0).unwrap().returns;
            assert_close(&got, &via_gae, 1e-5);
        }
    }

    /// One environment, four steps, hand-computed with gamma = 0.5.
    fn hand_case(terminated: [bool; 4], truncated: [bool; 4]) -> Owned {
        Owned {
            t: 4,
            b: 1,
            rewards: vec![1.0, 2.0, 3.0, 4.0],
            values: vec![10.0, 20.0, 30.0, 40.0],
            terminated: terminated.to_vec(),
            truncated: truncated.to_vec(),
            final_values: vec![100.0, 200.0, 300.0, 400.0],
            bootstrap: vec![8.0],
            ..Owned::default()
        }
    }

    #[test]
    fn hand_computed_no_episode_end_bootstraps_from_last_value() {
        let r = hand_case([false; 4], [false; 4]);
        let ret = n_step_returns(&r.rollout(), 0.5).unwrap();
        // R3 = 4 + 0.5*8 = 8; R2 = 3 + 4 = 7; R1 = 2 + 3.5 = 5.5; R0 = 1 + 2.75 = 3.75.
        assert_eq!(ret, vec![3.75, 5.5, 7.0, 8.0]);
    }

    #[test]
    fn hand_computed_termination_does_not_bootstrap() {
        let r = hand_case([false, true, false, false], [false; 4]);
        let ret = n_step_returns(&r.rollout(), 0.5).unwrap();
        // Episode ends at t=1: R1 = 2, R0 = 1 + 0.5*2 = 2. New episode: R3 = 8, R2 = 3 + 4 = 7.
        assert_eq!(ret, vec![2.0, 2.0, 7.0, 8.0]);
        // GAE with lambda = 0 gives TD errors: at t=1, delta = 2 - 20 = -18 (V(s2) unused).
        let adv = gae(&r.rollout(), 0.5, 0.0).unwrap().advantages;
        assert_eq!(
            adv,
            vec![
                1.0 + 10.0 - 10.0,
                -18.0,
                3.0 + 20.0 - 30.0,
                4.0 + 4.0 - 40.0
            ]
        );
    }

    #[test]
    fn hand_computed_truncation_bootstraps_from_final_value() {
        let r = hand_case([false, false, false, false], [false, true, false, false]);
        let ret = n_step_returns(&r.rollout(), 0.5).unwrap();
        // Cut at t=1 with V(s_final) = 200: R1 = 2 + 100 = 102, R0 = 1 + 51 = 52.
        assert_eq!(ret, vec![52.0, 102.0, 7.0, 8.0]);
        // GAE lambda = 1: A1 = 102 - 20 = 82, A0 = (1 + 0.5*20 - 10) + 0.5*82 = 42.
        let adv = gae(&r.rollout(), 0.5, 1.0).unwrap().advantages;
        assert_eq!(adv, vec![42.0, 82.0, -23.0, -32.0]);
    }

    #[test]
    fn termination_wins_over_truncation() {
        let r = hand_case([false, true, false, false], [false, true, false, false]);
        let ret = n_step_returns(&r.rollout(), 0.5).unwrap();
        assert_eq!(ret, vec![2.0, 2.0, 7.0, 8.0]);
    }

    #[test]
    fn environments_are_independent_columns() {
        // B = 2, T = 2: column 0 terminates at t = 0, column 1 never ends.
        let r = Owned {
            t: 2,
            b: 2,
            rewards: vec![1.0, 1.0, 1.0, 1.0],
            values: vec![0.0, 0.0, 5.0, 5.0],
            terminated: vec![true, false, false, false],
            truncated: vec![false; 4],
            final_values: vec![0.0; 4],
            bootstrap: vec![2.0, 4.0],
            ..Owned::default()
        };
        let ret = n_step_returns(&r.rollout(), 0.5).unwrap();
        // Layout [t0b0, t0b1, t1b0, t1b1]. b0: R0 = 1, R1 = 1 + 1 = 2. b1: R1 = 1 + 2 = 3,
        // R0 = 1 + 1.5 = 2.5.
        assert_eq!(ret, vec![1.0, 2.5, 2.0, 3.0]);
    }

    #[test]
    fn shape_and_parameter_errors() {
        let r = hand_case([false; 4], [false; 4]);
        let mut v = r.rollout();
        v.bootstrap_values = &[];
        assert!(matches!(
            n_step_returns(&v, 0.9),
            Err(ReturnsError::Length {
                name: "bootstrap_values",
                ..
            })
        ));
        let mut v = r.rollout();
        v.values = &r.values[..3];
        let err = gae(&v, 0.9, 0.9).unwrap_err();
        assert!(err.to_string().contains("`values` has length 3"), "{err}");
        assert!(matches!(
            gae(&r.rollout(), 1.5, 0.9),
            Err(ReturnsError::Parameter { name: "gamma", .. })
        ));
        assert!(matches!(
            gae(&r.rollout(), 0.9, f32::NAN),
            Err(ReturnsError::Parameter { name: "lambda", .. })
        ));
    }

    #[test]
    fn td_targets_bootstrap_unless_terminated() {
        let y = td_targets(&[1.0, 1.0], &[10.0, 10.0], &[false, true], 0.9).unwrap();
        assert_eq!(y, vec![10.0, 1.0]);
        assert!(td_targets(&[1.0], &[], &[false], 0.9).is_err());
    }
}
