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
//! [`losses::expert_gradient_clip`](crate::losses::expert_gradient_clip)): call
//! [`clip_grad_value`] between `backward` and the optimizer step.

use std::collections::VecDeque;
use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use tch::nn;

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
    /// A gradient clipping threshold that is not a finite positive number.
    #[error("gradient clip value {eps}: must be finite and > 0")]
    ClipValue {
        /// The rejected value.
        eps: f64,
    },
    /// A string that names no option (from `FromStr`).
    #[error("{what} = {got:?}: expected {expected}")]
    Parse {
        /// Which option.
        what: &'static str,
        /// What was given.
        got: String,
        /// What is accepted.
        expected: &'static str,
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

impl FromStr for TrustCheckKind {
    type Err = TrustError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "two_sided" => Ok(TrustCheckKind::TwoSided),
            "one_sided" => Ok(TrustCheckKind::OneSided),
            _ => Err(TrustError::Parse {
                what: "trust.kind",
                got: s.to_owned(),
                expected: "\"two_sided\" or \"one_sided\"",
            }),
        }
    }
}

/// Over what the cumulative rewards `R_Explorer` and `R_Expert` are taken.
///
/// Serde (TOML): `window = { steps = 10000 }` or `window = { episodes = 5 }`; `FromStr` and
/// `Display`: `"steps:10000"` or `"episodes:5"`.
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

impl FromStr for TrustWindow {
    type Err = TrustError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || TrustError::Parse {
            what: "trust.window",
            got: s.to_owned(),
            expected: "\"steps:N\" or \"episodes:N\" with N a positive integer",
        };
        let (unit, n) = s.split_once(':').ok_or_else(bad)?;
        let n: u64 = n.trim().parse().map_err(|_| bad())?;
        match unit.trim() {
            "steps" => Ok(TrustWindow::Steps(n)),
            "episodes" => Ok(TrustWindow::Episodes(n)),
            _ => Err(bad()),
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

impl FromStr for BetaScale {
    type Err = TrustError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "absolute" => Ok(BetaScale::Absolute),
            "fraction_of_expert" => Ok(BetaScale::FractionOfExpert),
            _ => Err(TrustError::Parse {
                what: "trust.scale",
                got: s.to_owned(),
                expected: "\"absolute\" or \"fraction_of_expert\"",
            }),
        }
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
        match self.window {
            TrustWindow::Steps(0) | TrustWindow::Episodes(0) => Err(TrustError::EmptyWindow {
                window: self.window,
            }),
            _ => Ok(()),
        }
    }

    /// `eps = alpha / beta` (eq. 2), via [`expert_gradient_clip`].
    pub fn clip_value(&self) -> f64 {
        expert_gradient_clip(self.alpha, self.beta)
    }
}

/// One trust-region check, as logged (`checks.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrustCheck {
    /// Env steps recorded by this [`TrustRegion`] up to and including the window's last step.
    pub step: u64,
    /// The Explorer's cumulative reward over the window (NaN if it had a non-finite reward).
    pub r_explorer: f64,
    /// The Expert's cumulative reward over the window (NaN if it had a non-finite reward).
    pub r_expert: f64,
    /// The threshold the difference was held to (`beta` or `beta * |R_Expert|`).
    pub threshold: f64,
    /// Whether the Expert takes the Explorer's weights.
    pub accepted: bool,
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

    /// `eps = alpha / beta` (eq. 2), via [`expert_gradient_clip`]: the bound for
    /// [`clip_grad_value`] on the Explorer's gradients.
    pub fn clip_value(&self) -> f64 {
        self.config.clip_value()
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

/// A usable value-clip bound: finite and positive ([`TrustError::ClipValue`] otherwise).
pub fn check_clip_value(eps: f64) -> Result<(), TrustError> {
    if eps.is_finite() && eps > 0.0 {
        Ok(())
    } else {
        Err(TrustError::ClipValue { eps })
    }
}

/// Clamps every defined gradient of `vs`'s trainable variables elementwise to `[-eps, eps]`
/// (gradient *value* clipping, eq. 2-3, not norm scaling), in place. Call it after `backward`
/// and before the optimizer step. Variables without a gradient are left alone.
pub fn clip_grad_value(vs: &nn::VarStore, eps: f64) -> Result<(), TrustError> {
    check_clip_value(eps)?;
    tch::no_grad(|| {
        for var in vs.trainable_variables() {
            let mut grad = var.grad();
            if grad.defined() {
                let _ = grad.clamp_(-eps, eps);
            }
        }
    });
    Ok(())
}
