//! The ocirl world: Rapier physics, town colliders, sensors, rewards, `Env` and `VecEnv`.
#![warn(missing_docs)]
