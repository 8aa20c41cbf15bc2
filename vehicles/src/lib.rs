//! URDF vehicle descriptions and their conversion to Rapier ray-cast vehicles.
#![warn(missing_docs)]
