//! The error type of vehicle loading.

use thiserror::Error;

/// Why a vehicle description could not be loaded. Every message names the file and, where it
/// applies, the link or joint and what is missing or wrong.
#[derive(Debug, Error)]
pub enum VehicleError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The URDF is not well-formed XML or not URDF.
    #[error("{file}: not a valid URDF: {message}")]
    Urdf {
        /// The file.
        file: String,
        /// What urdf-rs reported.
        message: String,
    },
    /// The extension TOML is malformed, incomplete or has unknown keys.
    #[error("{file}: {message}")]
    Extension {
        /// The TOML file.
        file: String,
        /// What the TOML parser reported (with line and column).
        message: String,
    },
    /// A link is missing something the vehicle needs, or has an unusable value.
    #[error("{file}: link `{link}`: {what}")]
    Link {
        /// The URDF file.
        file: String,
        /// The link's name.
        link: String,
        /// What is missing or wrong.
        what: String,
    },
    /// A joint is missing something the vehicle needs, or has an unusable value.
    #[error("{file}: joint `{joint}`: {what}")]
    Joint {
        /// The URDF file.
        file: String,
        /// The joint's name.
        joint: String,
        /// What is missing or wrong.
        what: String,
    },
    /// The robot as a whole does not describe a vehicle (no chassis, wrong wheel count, ...).
    #[error("{file}: {what}")]
    Robot {
        /// The URDF file.
        file: String,
        /// What is missing or wrong.
        what: String,
    },
    /// More than one problem, each a [`VehicleError`] of its own, in file order: a vehicle file
    /// is checked as a whole, so that one load reports everything to fix.
    #[error("{} problems:{}", .0.len(), .0.iter().map(|e| format!("\n  - {e}")).collect::<String>())]
    Several(Vec<VehicleError>),
    /// A vehicle name that is neither built in nor a path to a `.urdf` file.
    #[error("unknown vehicle `{0}`: expected one of {builtins} or a path to a .urdf file", builtins = crate::BUILTIN_VEHICLES.join(", "))]
    Unknown(String),
}
