//! The error type of the simulator.

use thiserror::Error;

/// Why a simulator call failed. A failed call changes nothing in the world.
#[derive(Debug, Error)]
pub enum SimError {
    /// An action with a NaN or infinite component. Nothing was stepped.
    #[error(
        "action component `{component}` is {value}: actions must be finite (out-of-range values are clipped, NaN and infinity are errors)"
    )]
    NonFiniteAction {
        /// `steer` or `throttle_brake`.
        component: &'static str,
        /// The offending value.
        value: f32,
    },
    /// The physics blew up: the chassis's state is non-finite or beyond any car's (see
    /// `World::divergence`). Not the action's fault: a bad vehicle file (a NaN or absurd
    /// number) or a physics setting is the usual cause. Reset the env before stepping again.
    #[error(
        "the simulation diverged at step {step}: the {body}'s {quantity} is {value:.3e}; \
         check the vehicle file and the physics settings"
    )]
    Diverged {
        /// The env step (0 = at the reset).
        step: u32,
        /// The body (`chassis`).
        body: &'static str,
        /// What went out of bounds.
        quantity: &'static str,
        /// Its value.
        value: f64,
    },
    /// An action slice of the wrong length.
    #[error("an action has 2 components [steer, throttle_brake], got {0}")]
    ActionLength(usize),
    /// An output buffer of the wrong length (`Env::step_into`). Nothing was stepped.
    #[error("the {buffer} buffer has {got} values, expected {expected}")]
    BufferLength {
        /// `obs` or `raster`.
        buffer: &'static str,
        /// Its length.
        got: usize,
        /// The observation's length.
        expected: usize,
    },
    /// `step` was called on an episode that has ended (call `reset` first).
    #[error("step after the episode ended ({0}); call reset first")]
    EpisodeOver(String),
    /// `step` was called before the first `reset`.
    #[error("step before the first reset")]
    NotReset,
    /// A configuration value is out of range or inconsistent.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A check of [`crate::check_env`] failed.
    #[error("check_env: {0}")]
    Check(String),
    /// The vehicle could not be loaded.
    #[error(transparent)]
    Vehicle(#[from] ocirl_vehicles::VehicleError),
    /// The town could not be built or has no usable route.
    #[error("town: {0}")]
    Town(String),
    /// A configuration file could not be read or parsed.
    #[error("{file}: {message}")]
    ConfigFile {
        /// The file.
        file: String,
        /// What went wrong (with line and column for TOML errors).
        message: String,
    },
}
