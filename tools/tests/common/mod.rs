//! Helpers shared by the integration tests of the `ocirl` program.

pub mod mutate;
