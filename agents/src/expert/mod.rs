//! The expert and its data: the rule-based autopilot that drives routes, the collection loop
//! that records its demonstrations, and the dataset format they are stored in.

pub mod autopilot;
pub mod collect;
pub mod dataset;
