//! The facade package links libtorch through `ocirl-agents` and runs without LD_LIBRARY_PATH
//! (the rpath from agents/build.rs), and re-exports the workspace crates.

use ocirl::agents::torch_check;

#[test]
fn facade_links_libtorch_and_it_learns() {
    let losses = torch_check::train_probe_mlp(tch::Device::Cpu, 20).unwrap();
    assert!(losses.last().unwrap() < &losses[0]);
}
