//! Learning for ocirl: the autopilot expert, demonstration datasets, networks on tch (libtorch),
//! BC, A2C, prioritized replay, A2CfD and A2CfDoC, and evaluation.
#![warn(missing_docs)]

// Each module's path is its file or folder. The expert and its data: `autopilot` (the
// simulator's rule-based expert, re-exported) driven as a `Policy` (`autopilot_policy`),
// `collect` and `dataset`. The learning blocks: `nets`, `losses`, `returns`, `per`, `trust`,
// `torch_check`, and `train` with its four learners; `train_bench` measures a training run.
// Evaluation: `eval`. Beside them the file and config helpers every part uses (atomic writes,
// CSV, dotted `--set` overrides).
pub use ocirl_sim::autopilot;
mod autopilot_policy;
pub mod collect;
pub mod dataset;

pub mod losses;
pub mod nets;
pub mod per;
pub mod returns;
pub mod torch_check;
pub mod train;
pub mod train_bench;
pub mod trust;

pub mod eval;

pub mod csvio;
pub mod dirlock;
pub mod fsio;
pub mod overrides;

pub use autopilot::{Autopilot, AutopilotConfig, AutopilotOutput, SteerNoise};
pub use eval::{EvalConfig, EvalError, EvalReport, Policy, PolicyError, evaluate};
