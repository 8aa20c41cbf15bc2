//! Test and measurement harnesses, beside the simulator rather than part of it: they drive
//! [`crate::Env`]s and [`crate::VecEnv`]s from outside, through the same public API a learner
//! uses, and nothing in the simulator depends on them.
//!
//! - [`mod@bench`]: the simulator benchmark behind `ocirl bench sim` (env steps per second, the
//!   cost split of a step) and the trajectory fingerprint `ocirl doctor` compares.
//! - [`soak`]: a long, hostile drive across many towns and vehicles that counts what must
//!   never happen (`ocirl soak`).
//! - [`probe`]: a vehicle's driving figures measured on an empty ground plane
//!   (`ocirl vehicle check`).

pub mod bench;
pub mod probe;
pub mod soak;
