//! The ocirl world: Rapier physics, town colliders, sensors, rewards, `Env` and `VecEnv`.
#![warn(missing_docs)]

mod action;
mod error;
mod measure;
pub mod reward;
pub mod world;

pub use action::Action;
pub use error::SimError;
pub use measure::Measurements;
pub use reward::{RewardConfig, RewardKind, RewardTerms, reward};
pub use world::{ContactReport, Pose2, PropBox, StaticScene, World, WorldConfig};
