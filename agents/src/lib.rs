//! Learning for ocirl: the autopilot expert, demonstration datasets, networks on tch (libtorch),
//! BC, A2C, prioritized replay, A2CfD and A2CfDoC, and evaluation.
#![warn(missing_docs)]

// The crate's parts, one folder each: the expert and its data, the learning blocks, and
// evaluation; beside them the file and config helpers every part uses (atomic writes, CSV,
// dotted `--set` overrides). The modules are re-exported at the crate root, so their public
// paths (`ocirl_agents::train`, `ocirl_agents::dataset`, ...) are those of every earlier release.
pub mod eval;
pub mod expert;
pub mod learn;

pub mod csvio;
pub mod dirlock;
pub mod fsio;
pub mod overrides;

pub use expert::{autopilot, collect, dataset};
pub use learn::{bench, losses, nets, per, returns, torch_check, train, trust};

pub use autopilot::{Autopilot, AutopilotConfig, AutopilotOutput, SteerNoise};
pub use eval::{EvalConfig, EvalError, EvalReport, Policy, PolicyError, evaluate};
