//! Drives a `VecEnv` with actions read from a file and writes what it observed, so that other
//! front ends (the Python package's tests) can check that they drive the same trajectories bit
//! for bit.
//!
//! `cargo run -p ocirl-sim --example vec_trajectory -- TOWN ENVS SEED ACTIONS OUT`
//!
//! `ACTIONS`: little-endian f32, steps × ENVS × [steer, throttle_brake]. `OUT`: little-endian
//! f32: the reset's observations (ENVS × D), then per step the observations (ENVS × D, after
//! auto-reset), the rewards (ENVS), terminated and truncated (ENVS each, 0 or 1).

use ocirl_sim::{EnvConfig, VecEnv};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [town, envs, seed, actions, out] = args.as_slice() else {
        return Err("usage: vec_trajectory TOWN ENVS SEED ACTIONS OUT".into());
    };
    let n: usize = envs.parse()?;
    let config = EnvConfig {
        town: town.clone(),
        ..EnvConfig::default()
    };
    let mut venv = VecEnv::new(config, n, 1)?;
    let bytes = std::fs::read(actions)?;
    let actions: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let mut written: Vec<f32> = venv.try_reset(seed.parse()?)?.to_vec();
    for step in actions.chunks_exact(2 * n) {
        venv.step(step)?;
        written.extend_from_slice(venv.obs());
        written.extend_from_slice(venv.rewards());
        written.extend(venv.terminated().iter().map(|&t| f32::from(u8::from(t))));
        written.extend(venv.truncated().iter().map(|&t| f32::from(u8::from(t))));
    }
    let bytes: Vec<u8> = written.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(out, bytes)?;
    Ok(())
}
