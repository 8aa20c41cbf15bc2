//! URDF vehicle descriptions and their conversion to Rapier ray-cast vehicles.
//!
//! A vehicle is a URDF file (read with urdf-rs) plus a sibling extension TOML for the physics
//! URDF has no place for; see `vehicles/README.md` for the format. [`VehicleSpec`] is the
//! parsed, validated description; [`Vehicle`] spawns it into a Rapier world as a chassis
//! body driven by rapier's `DynamicRayCastVehicleController`.
//!
//! Axes are ROS REP 103 throughout: x forward, y left, z up; SI units.
//!
//! ```
//! let sedan = ocirl_vehicles::VehicleSpec::builtin("sedan").unwrap();
//! assert_eq!(sedan.wheels.len(), 4);
//! assert!((sedan.chassis.mass - 1500.0).abs() < 1e-9);
//! ```
#![warn(missing_docs)]

mod error;
mod spec;
mod vehicle;

pub use error::VehicleError;
pub use spec::{
    BUILTIN_VEHICLES, ChassisSpec, DriveSpec, GRAVITY, ResistanceSpec, SuspensionSpec, TireSpec,
    VehicleSpec, WheelSpec,
};
pub use vehicle::Vehicle;
