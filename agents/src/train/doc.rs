//! A2CfDoC (Algorithm 1): written once `crate::trust` is available.

use crate::dataset::Dataset;
use crate::train::{Context, Outcome, TrainError};

/// Runs A2CfDoC.
pub(crate) fn run(_ctx: &mut Context<'_, '_>, _demos: &Dataset) -> Result<Outcome, TrainError> {
    Err(TrainError::Config(
        "a2cfdoc is not available in this build yet".into(),
    ))
}
