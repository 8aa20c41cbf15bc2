//! The ocirl world: Rapier physics, town colliders, sensors, rewards, `Env` and `VecEnv`.
//!
//! - [`World`]: the Rapier physics of one env (ground, curbs, props, the car).
//! - [`Env`]: one env with a Gymnasium-like contract (`reset(seed) -> Obs`,
//!   `step(Action) -> Step`), built from an [`EnvConfig`] (serde, TOML).
//! - [`VecEnv`]: N envs with auto-reset, stepped in parallel with rayon, filling contiguous
//!   `f32` buffers.
//! - [`reward()`]: the paper's eq. (10) and eq. (9) as one pure function.
//! - [`check_env`]: a port of Gymnasium's env checker.
//! - [`Autopilot`]: the rule-based expert that drives an episode's route from privileged state.
//! - [`harness`]: test and measurement harnesses beside the simulator (the benchmark, the
//!   soak, the vehicle probe), built on the public API above.
//!
//! Conventions: ROS REP 103 (x forward, y left, z up; metres, seconds, radians).
#![warn(missing_docs)]

mod action;
pub mod autopilot;
mod check;
mod config;
mod env;
mod error;
pub mod harness;
mod measure;
mod obs;
pub mod raster;
pub mod render;
pub mod reward;
pub mod seed;
pub mod sensors;
mod vec_env;
pub mod world;

pub use action::Action;
pub use autopilot::{Autopilot, AutopilotConfig, AutopilotError, AutopilotOutput, SteerNoise};
pub use check::{CheckReport, check_env};

pub use config::{EnvConfig, EpisodeConfig, EpisodeKind, SensorConfig};
pub use env::{
    EndReason, Env, EnvAssets, Info, Obs, START_YAW_TILT, Step, StepOutcome, StepTimes,
    static_scene,
};
pub use error::SimError;
pub use measure::Measurements;
pub use obs::{OBS_LAYOUT_VERSION, ObsField, obs_dim, obs_layout};
pub use raster::{RasterChannel, RasterConfig, TownRaster};
pub use render::TopDown;
pub use reward::{RewardConfig, RewardKind, RewardTerms, reward};
pub use sensors::{RayBackend, RayFan, RayScene, RaySensor};
pub use vec_env::{VecEnv, episode_seed};

pub use world::{ContactReport, Pose2, PropBox, StaticScene, StaticWorld, World, WorldConfig};
