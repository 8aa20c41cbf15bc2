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
