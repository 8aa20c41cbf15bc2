//! The learning blocks: networks on tch (libtorch), the paper's losses, n-step returns,
//! prioritized replay, A2CfDoC's trust region, and the training driver with its four learners
//! (BC, A2C, A2CfD, A2CfDoC). `torch_check` tells whether libtorch is installed and usable.

pub mod bench;
pub mod losses;
pub mod nets;
pub mod per;
pub mod returns;
pub mod torch_check;
pub mod train;
pub mod trust;
