//! ocirl: a physics-based 3D driving research platform reproducing Fenjiro & Benbrahim (2019),
//! "Optimal Combination of Imitation and Reinforcement Learning for Self-driving Cars".
//!
//! This facade re-exports the workspace crates under short names and owns the cross-crate
//! integration tests in `tests/`.
#![warn(missing_docs)]

pub use ocirl_agents as agents;
pub use ocirl_sim as sim;
pub use ocirl_towns as towns;
pub use ocirl_vehicles as vehicles;
