//! Determinism across processes: the same town, vehicle, seed and actions give bit-identical
//! observations and rewards run after run (not only within one process, where a
//! process-seeded `HashMap` order or other hidden state could still differ).

use std::process::Command;

use ocirl_sim::{Action, Env, EnvConfig, RasterConfig, VecEnv};

/// FNV-1a over every observation, raster and reward bit of a scripted run on several towns.
fn run_hash() -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bits: u32| {
        for b in bits.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for town in ["town1", "seed:7"] {
        let mut cfg = EnvConfig {
            town: town.into(),
            ..EnvConfig::default()
        };
        cfg.sensors.raster = Some(RasterConfig {
            size: 32,
            ..RasterConfig::default()
        });
        let mut env = Env::new(cfg.clone()).unwrap();
        let obs = env.reset(21);
        obs.vector.iter().for_each(|v| eat(v.to_bits()));
        for i in 0..150 {
            let a = Action::new(0.5 * (i as f32 * 0.07).sin(), 0.7);
            let s = env.step(a).unwrap();
            s.obs.vector.iter().for_each(|v| eat(v.to_bits()));
            s.obs.raster.unwrap().iter().for_each(|v| eat(v.to_bits()));
            eat((s.reward as f32).to_bits());
            if s.terminated || s.truncated {
                env.reset(22 + i);
            }
        }
        cfg.sensors.raster = None;
        let mut v = VecEnv::new(cfg, 4, 2).unwrap();
        v.reset(5);
        for i in 0..60 {
            let acts: Vec<f32> = (0..4)
                .flat_map(|k| [0.2 * k as f32 - 0.3, 0.6 + 0.01 * i as f32])
                .collect();
            v.step(&acts).unwrap();
            v.obs()
                .iter()
                .chain(v.rewards())
                .for_each(|x| eat(x.to_bits()));
        }
    }
    h
}

#[test]
fn trajectories_repeat_across_processes() {
    let hash = run_hash();
    if let Ok(out) = std::env::var("OCIRL_DETERMINISM_OUT") {
        std::fs::write(out, hash.to_string()).unwrap();
        return;
    }
    assert_eq!(hash, run_hash(), "not even repeatable in one process");
    let dir = std::env::temp_dir().join(format!("ocirl-determinism-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("hash");
    let status = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "trajectories_repeat_across_processes",
            "--test-threads",
            "1",
        ])
        .env("OCIRL_DETERMINISM_OUT", &out)
        .status()
        .unwrap();
    assert!(status.success());
    let other: u64 = std::fs::read_to_string(&out).unwrap().parse().unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(hash, other, "another process computed another trajectory");
}
