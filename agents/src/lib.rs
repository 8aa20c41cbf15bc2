//! Learning for ocirl: the autopilot expert, demonstration datasets, networks on tch (libtorch),
//! BC, A2C, prioritized replay, A2CfD and A2CfDoC, and evaluation.
#![warn(missing_docs)]

pub mod autopilot;
pub mod collect;
pub mod csvio;
pub mod dataset;
pub mod eval;
pub mod fsio;
pub mod losses;
pub mod nets;
pub mod overrides;
pub mod per;
pub mod returns;
pub mod torch_check;
pub mod train;
pub mod trust;

pub use autopilot::{Autopilot, AutopilotConfig, AutopilotOutput, SteerNoise};
pub use eval::{EvalConfig, EvalError, EvalReport, Policy, PolicyError, evaluate};
