//! The Expert's trust region of A2CfDoC (§4.2, eq. 1-3, Algorithm 1 line 18) and Expert
//! gradient clipping.
//!
//! # The check
//!
//! The Explorer and the Expert-critic network act in two environments reset with the same
//! seeds. Each env step [`TrustRegion::record`] is handed both agents' per-step rewards; at the
//! end of each window it compares the Explorer's cumulative reward `R_Explorer` with the
//! Expert's `R_Expert` and decides whether the Expert takes the Explorer's weights:
//!
//! - [`TrustCheckKind::TwoSided`] (default, the literal eq. 1): accept iff
//!   `|R_Explorer - R_Expert| < threshold`. Read literally this also rejects an Explorer that is
//!   *much better* than the Expert.
//! - [`TrustCheckKind::OneSided`]: accept iff `R_Explorer > R_Expert - threshold`, i.e. reject
//!   only a drop of at least `threshold` (the reading that matches the paper's stated goal, "to
//!   avoid any performance drop").
//!
//! `threshold` is `beta` ([`BetaScale::Absolute`], the paper's beta_Expert = 300 in reward units)
//! or `beta * |R_Expert|` over the same window ([`BetaScale::FractionOfExpert`], scale free, so
//! a Fig. 7 sweep does not depend on the reward's units or the window's length).
//!
//! The window is `tau` env steps ([`TrustWindow::Steps`], Algorithm 1's `t mod tau = 0`, default
//! tau = 10,000, the paper's) or `N` whole episodes ([`TrustWindow::Episodes`]); see there for
//! what `R` means in each.
//!
//! A window with a non-finite reward (NaN or infinite, on either side) is always rejected: a
//! diverged Explorer must not reach the Expert, and a broken Expert reward cannot vouch for
//! anything. Sums are kept finite in the state (non-finite rewards only raise a flag) so that
//! the state always round-trips through JSON.
//!
//! After a rejection the paper keeps training the Explorer from where it is (the literal
//! reading); [`TrustConfig::rollback_on_reject`] instead asks the caller to reset the Explorer to
//! the Expert's weights (`nets::copy_weights`). This module only decides: the caller owns the
//! networks and performs the copy.
//!
//! # Gradient clipping (eq. 2-3)
//!
//! Eq. (3) clips the objective's ratio in a PPO-like form, which has no ratio in A2C; the issue
//! and Algorithm 1's text ("Gradient Value Clipping instead of Gradient Norm Scaling") make it
//! value clipping of the Explorer's gradients at `eps = alpha / beta` (eq. 2,
//! [`losses::expert_gradient_clip`](crate::losses::expert_gradient_clip)), validated with the
//! config ([`TrustConfig::validate`]) and read once ([`TrustConfig::clip_value`]); the clip
//! itself is [`Optimizer::clip_grad_value`](crate::train::optim::Optimizer::clip_grad_value),
//! between `backward` and the optimizer step.

use std::collections::VecDeque;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::losses::expert_gradient_clip;

/// Errors of the trust region: bad configurations and bad clipping thresholds.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrustError {
    /// `beta` is not a finite positive number.
    #[error("trust.beta = {beta}: the Expert's trust margin must be finite and > 0")]
    Beta {
        /// The rejected value.
        beta: f64,
    },
    /// `beta` with [`BetaScale::FractionOfExpert`] is not a fraction.
    #[error(
        "trust.beta = {beta} with trust.scale = \"fraction_of_expert\": beta is then a fraction \
         of |R_Expert| and must lie in (0, 1]; did you mean scale = \"absolute\"?"
    )]
    Fraction {
        /// The rejected value.
        beta: f64,
    },
    /// `alpha` is not a finite positive number.
    #[error(
        "trust.alpha = {alpha}: the gradient clipping factor of eq. (2) must be finite and > 0"
    )]
    Alpha {
        /// The rejected value.
        alpha: f64,
    },
    /// A window of zero steps or episodes.
    #[error("trust.window = {window}: a window must hold at least one step or episode")]
    EmptyWindow {
        /// The rejected window.
        window: TrustWindow,
    },
    /// `alpha / beta`, the gradient clip of eq. (2), is not a finite positive number (each
    /// being finite and positive, their ratio can still overflow or underflow).
    #[error("trust.alpha / beta = {eps}: the gradient clip of eq. (2) must be finite and > 0")]
    ClipValue {
        /// The rejected value.
        eps: f64,
    },
}

/// Which inequality decides the check. Serde: `"two_sided"` | `"one_sided"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrustCheckKind {
    /// `|R_Explorer - R_Expert| < threshold`: the literal eq. (1) and Algorithm 1 line 18.
    /// The default.
    #[default]
    TwoSided,
    /// `R_Explorer > R_Expert - threshold`: reject only a drop of at least `threshold`; an
    /// Explorer better than the Expert by any amount is accepted.
    OneSided,
}

impl fmt::Display for TrustCheckKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            TrustCheckKind::TwoSided => "two_sided",
            TrustCheckKind::OneSided => "one_sided",
        })
    }
}

/// Over what the cumulative rewards `R_Explorer` and `R_Expert` are taken.
///
/// Serde (TOML): `window = { steps = 10000 }` or `window = { episodes = 5 }`; `Display`:
/// `"steps:10000"` or `"episodes:5"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrustWindow {
    /// Every `tau` env steps (Algorithm 1: `t mod tau = 0`; the paper's tau is 10,000, the
    /// default). `R` is the sum of each agent's per-step rewards over the window's `tau` steps,
    /// whatever episodes they belong to (episodes are not aligned with the window, and the two
    /// agents' episodes end at different steps).
    Steps(u64),
    /// Every `N` whole episodes of each agent. `R` is the *mean* return of each agent's next
    /// `N` completed episodes (with `N = 1`, the episode's cumulative reward), so an absolute
    /// `beta` keeps its meaning whatever `N` is. The `k`-th completed episode of the Explorer
    /// is paired with the `k`-th of the Expert (the two envs are reset with the same seeds);
    /// the window ends at the step where the slower agent completes its `N`-th episode, and
    /// episodes the faster agent completes beyond `N` count towards the next window.
    Episodes(u64),
}

impl Default for TrustWindow {
    fn default() -> Self {
        TrustWindow::Steps(10_000)
    }
}

impl fmt::Display for TrustWindow {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrustWindow::Steps(n) => write!(f, "steps:{n}"),
            TrustWindow::Episodes(n) => write!(f, "episodes:{n}"),
        }
    }
}

/// How `beta` becomes the check's threshold. Serde: `"absolute"` | `"fraction_of_expert"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BetaScale {
    /// `threshold = beta`, in reward units (the paper's reading; default).
    #[default]
    Absolute,
    /// `threshold = beta * |R_Expert|` over the window, `beta` in `(0, 1]`. Scale free, for
    /// Fig. 7's beta sweep on a reward whose units differ from CARLA's. A window where
    /// `R_Expert = 0` has threshold 0: the two-sided check then always rejects (`< 0` is never
    /// true) and the one-sided one accepts only `R_Explorer > 0`.
    FractionOfExpert,
}

impl fmt::Display for BetaScale {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BetaScale::Absolute => "absolute",
            BetaScale::FractionOfExpert => "fraction_of_expert",
        })
    }
}

/// Every option of the Expert's trust region. `Default` is the paper's literal reading:
/// two-sided eq. (1), tau = 10,000 steps, beta = 300 absolute, no rollback.
///
/// TOML (every key optional, unknown keys are errors):
/// ```toml
/// beta = 300.0
/// kind = "two_sided"          # or "one_sided"
/// window = { steps = 10000 }  # or { episodes = 5 }
/// scale = "absolute"          # or "fraction_of_expert"
/// rollback_on_reject = false
/// alpha = 30.0
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrustConfig {
    /// The Expert's trust margin beta_Expert of eq. (1)-(2). With [`BetaScale::Absolute`] it is
    /// in reward units: default 300, the paper's best CARLA value (§6.1; its sweep is 100, 300,
    /// 1000). With [`BetaScale::FractionOfExpert`] it is a fraction of `|R_Expert|` in `(0, 1]`.
    /// Must be finite and > 0. Wider lets more Explorer updates through and clips gradients
    /// tighter.
    pub beta: f64,
    /// Which inequality decides. Default [`TrustCheckKind::TwoSided`], the literal eq. (1).
    pub kind: TrustCheckKind,
    /// The window over which `R` is taken. Default `Steps(10_000)`, the paper's tau.
    pub window: TrustWindow,
    /// How `beta` becomes the threshold. Default [`BetaScale::Absolute`], the paper's.
    pub scale: BetaScale,
    /// After a rejected check, ask the caller to reset the Explorer to the Expert's weights.
    /// Default false: the literal Algorithm 1 keeps training the Explorer from where it is (it
    /// may come back within the margin later).
    pub rollback_on_reject: bool,
    /// The factor alpha of eq. (2): the Explorer's gradients are value-clipped at
    /// `eps = alpha / beta`. The paper gives no value; the default 30 makes eps = 0.1 at the
    /// paper's beta = 300 (0.3 at 100, 0.03 at 1000). `beta` is the configured number whatever
    /// the scale, so with [`BetaScale::FractionOfExpert`] choose alpha on the fraction's scale
    /// (e.g. alpha = 0.0015 gives eps = 0.1 at beta = 0.015). Must be finite and > 0.
    pub alpha: f64,
}

impl Default for TrustConfig {
    fn default() -> Self {
        TrustConfig {
            beta: 300.0,
            kind: TrustCheckKind::TwoSided,
            window: TrustWindow::Steps(10_000),
            scale: BetaScale::Absolute,
            rollback_on_reject: false,
            alpha: 30.0,
        }
    }
}

impl TrustConfig {
    /// Checks every field; the error names the field and the value.
    pub fn validate(&self) -> Result<(), TrustError> {
        if !(self.beta.is_finite() && self.beta > 0.0) {
            return Err(TrustError::Beta { beta: self.beta });
        }
        if self.scale == BetaScale::FractionOfExpert && self.beta > 1.0 {
            return Err(TrustError::Fraction { beta: self.beta });
        }
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return Err(TrustError::Alpha { alpha: self.alpha });
        }
        let eps = self.clip_value();
        if !(eps.is_finite() && eps > 0.0) {
            return Err(TrustError::ClipValue { eps });
        }
        match self.window {
            TrustWindow::Steps(0) | TrustWindow::Episodes(0) => Err(TrustError::EmptyWindow {
                window: self.window,
            }),
            _ => Ok(()),
        }
    }

    /// `eps = alpha / beta` (eq. 2, [`expert_gradient_clip`]): the bound of the Explorer's
    /// gradient components. Finite and positive in a validated config.
    pub fn clip_value(&self) -> f64 {
        expert_gradient_clip(self.alpha, self.beta)
    }
}

/// One trust-region check, as logged (`checks.csv`, the checkpoint's state, the training
/// summary). A non-finite value (a window with a non-finite reward, always rejected) is
/// written to JSON as `null` and read back as NaN, so such a check never makes a checkpoint
/// unreadable.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TrustCheck {
    /// Env steps recorded by this [`TrustRegion`] up to and including the window's last step
    /// (in a training run: the Explorer's env steps in the interaction phase).
    pub step: u64,
    /// The Explorer's cumulative reward over the window (NaN if it had a non-finite reward).
    #[serde(deserialize_with = "nan_if_null")]
    pub r_explorer: f64,
    /// The Expert's cumulative reward over the window (NaN if it had a non-finite reward).
    #[serde(deserialize_with = "nan_if_null")]
    pub r_expert: f64,
    /// The threshold the difference was held to (`beta` or `beta * |R_Expert|`).
    #[serde(deserialize_with = "nan_if_null")]
    pub threshold: f64,
    /// Whether the Expert takes the Explorer's weights.
    pub accepted: bool,
}

/// An `f64` that serde_json wrote as `null` (it writes non-finite numbers so) is NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// What the caller does after [`TrustRegion::record`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrustDecision {
    /// The window has not ended.
    Continue,
    /// The window ended and the check passed: copy the Explorer's weights into the Expert.
    Accept(TrustCheck),
    /// The window ended and the check failed: keep the Expert; when `rollback`, also copy the
    /// Expert's weights into the Explorer.
    Reject {
        /// The check, as logged.
        check: TrustCheck,
        /// Whether to reset the Explorer to the Expert ([`TrustConfig::rollback_on_reject`]).
        rollback: bool,
    },
}

impl TrustDecision {
    /// The check, if the window ended.
    pub fn check(&self) -> Option<&TrustCheck> {
        match self {
            TrustDecision::Continue => None,
            TrustDecision::Accept(check) | TrustDecision::Reject { check, .. } => Some(check),
        }
    }
}

/// A running sum that stays finite: a non-finite term (or an overflowing sum) raises `broken`
/// instead of entering `sum`, so the state always serialises to JSON.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
struct Tally {
    sum: f64,
    broken: bool,
}

impl Tally {
    fn add(&mut self, r: f64) {
        let next = self.sum + r;
        if next.is_finite() {
            self.sum = next;
        } else {
            self.broken = true;
        }
    }

    fn merge(&mut self, other: Tally) {
        self.add(other.sum);
        self.broken |= other.broken;
    }

    /// The value reported in a [`TrustCheck`]: NaN when broken.
    fn value(self, scale: f64) -> f64 {
        if self.broken {
            f64::NAN
        } else {
            self.sum / scale
        }
    }
}

/// One agent's bookkeeping for an episode window.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct EpisodeSide {
    /// The episode in progress.
    current: Tally,
    /// Returns of completed episodes not yet used by a check, oldest first.
    completed: VecDeque<Tally>,
}

impl EpisodeSide {
    fn record(&mut self, r: f64, done: bool) {
        self.current.add(r);
        if done {
            self.completed.push_back(std::mem::take(&mut self.current));
        }
    }

    /// The sum of the oldest `n` completed returns, removed.
    fn take(&mut self, n: u64) -> Tally {
        let mut total = Tally::default();
        for _ in 0..n {
            if let Some(t) = self.completed.pop_front() {
                total.merge(t);
            }
        }
        total
    }
}

/// The state of the current window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum WindowState {
    Steps {
        /// The window's length (the config's tau).
        tau: u64,
        /// Steps recorded in this window.
        steps: u64,
        explorer: Tally,
        expert: Tally,
    },
    Episodes {
        /// The window's length in episodes (the config's N).
        n: u64,
        explorer: EpisodeSide,
        expert: EpisodeSide,
    },
}

/// The Expert's trust region: the config, the current window's sums and counters. Serialisable
/// (serde) so that a checkpoint resumes mid-window with the same decisions as an uninterrupted
/// run. Deserialising validates the config and that the window state matches it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "TrustRegionState")]
pub struct TrustRegion {
    config: TrustConfig,
    /// Env steps recorded since construction.
    steps: u64,
    window: WindowState,
    accepted: u64,
    rejected: u64,
}

/// [`TrustRegion`] as stored, before validation.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TrustRegionState {
    config: TrustConfig,
    steps: u64,
    window: WindowState,
    accepted: u64,
    rejected: u64,
}

impl TryFrom<TrustRegionState> for TrustRegion {
    type Error = String;
    fn try_from(state: TrustRegionState) -> Result<Self, Self::Error> {
        state.config.validate().map_err(|e| e.to_string())?;
        let matches = match (&state.window, state.config.window) {
            (WindowState::Steps { tau, steps, .. }, TrustWindow::Steps(t)) => {
                *tau == t && steps < tau
            }
            (WindowState::Episodes { n, .. }, TrustWindow::Episodes(m)) => *n == m,
            _ => false,
        };
        if !matches {
            return Err(format!(
                "trust region state does not match its config (window {})",
                state.config.window
            ));
        }
        Ok(TrustRegion {
            config: state.config,
            steps: state.steps,
            window: state.window,
            accepted: state.accepted,
            rejected: state.rejected,
        })
    }
}

impl TrustRegion {
    /// A trust region with an empty first window; the config is validated.
    pub fn new(config: TrustConfig) -> Result<Self, TrustError> {
        config.validate()?;
        let window = match config.window {
            TrustWindow::Steps(tau) => WindowState::Steps {
                tau,
                steps: 0,
                explorer: Tally::default(),
                expert: Tally::default(),
            },
            TrustWindow::Episodes(n) => WindowState::Episodes {
                n,
                explorer: EpisodeSide::default(),
                expert: EpisodeSide::default(),
            },
        };
        Ok(TrustRegion {
            config,
            steps: 0,
            window,
            accepted: 0,
            rejected: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TrustConfig {
        &self.config
    }

    /// Env steps recorded since construction.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Checks passed so far.
    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    /// Checks failed so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// One env step of both agents: their per-step rewards and whether each one's episode
    /// ended at this step (terminated or truncated). Returns the decision when this step ends
    /// a window, [`TrustDecision::Continue`] otherwise. `*_done` only matter for an episode
    /// window.
    pub fn record(
        &mut self,
        r_explorer: f64,
        r_expert: f64,
        explorer_done: bool,
        expert_done: bool,
    ) -> TrustDecision {
        self.steps += 1;
        let (explorer, expert) = match &mut self.window {
            WindowState::Steps {
                tau,
                steps,
                explorer,
                expert,
            } => {
                explorer.add(r_explorer);
                expert.add(r_expert);
                *steps += 1;
                if *steps < *tau {
                    return TrustDecision::Continue;
                }
                *steps = 0;
                (
                    std::mem::take(explorer).value(1.0),
                    std::mem::take(expert).value(1.0),
                )
            }
            WindowState::Episodes {
                n,
                explorer,
                expert,
            } => {
                explorer.record(r_explorer, explorer_done);
                expert.record(r_expert, expert_done);
                let n = *n;
                if (explorer.completed.len() as u64) < n || (expert.completed.len() as u64) < n {
                    return TrustDecision::Continue;
                }
                let scale = n as f64;
                (explorer.take(n).value(scale), expert.take(n).value(scale))
            }
        };
        let check = self.decide(explorer, expert);
        if check.accepted {
            self.accepted += 1;
            TrustDecision::Accept(check)
        } else {
            self.rejected += 1;
            TrustDecision::Reject {
                check,
                rollback: self.config.rollback_on_reject,
            }
        }
    }

    /// Eq. (1) (or its one-sided reading) on a finished window.
    fn decide(&self, r_explorer: f64, r_expert: f64) -> TrustCheck {
        let threshold = match self.config.scale {
            BetaScale::Absolute => self.config.beta,
            BetaScale::FractionOfExpert => self.config.beta * r_expert.abs(),
        };
        let finite = r_explorer.is_finite() && r_expert.is_finite() && threshold.is_finite();
        let passes = match self.config.kind {
            TrustCheckKind::TwoSided => (r_explorer - r_expert).abs() < threshold,
            TrustCheckKind::OneSided => r_explorer > r_expert - threshold,
        };
        TrustCheck {
            step: self.steps,
            r_explorer,
            r_expert,
            threshold,
            accepted: finite && passes,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_with_non_finite_values_round_trip() {
        let row = TrustCheck {
            step: 7,
            r_explorer: f64::NAN,
            r_expert: 1.25,
            threshold: f64::INFINITY,
            accepted: false,
        };
        let json = serde_json::to_string(&row).unwrap();
        let back: TrustCheck = serde_json::from_str(&json).unwrap();
        assert!(back.r_explorer.is_nan() && back.threshold.is_nan());
        assert_eq!((back.step, back.r_expert, back.accepted), (7, 1.25, false));
    }
}
