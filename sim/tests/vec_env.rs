//! VecEnv: seeds, auto-reset with final observations, parallel = serial, contiguous buffers.

use ocirl_sim::{Action, Env, EnvConfig, EpisodeConfig, VecEnv};

fn config() -> EnvConfig {
    EnvConfig {
        town: "town2".into(),
        episode: EpisodeConfig {
            time_limit_s: Some(1.0),
            ..Default::default()
        },
        ..EnvConfig::default()
    }
}

fn actions(n: usize, i: usize) -> Vec<f32> {
    (0..n)
        .flat_map(|k| [0.3 * ((i + k) as f32 * 0.1).sin(), 0.5 + 0.1 * k as f32])
        .collect()
}

#[test]
fn env_i_is_seeded_seed_plus_i_and_auto_resets_with_its_final_obs_kept() {
    let n = 3;
    let mut v = VecEnv::new(config(), n, 1).unwrap();
    let obs = v.reset(100).to_vec();
    let d = v.obs_dim();
    assert_eq!(obs.len(), n * d);
    // Twins of each env, stepped alone.
    let mut twins: Vec<Env> = (0..n).map(|_| Env::new(config()).unwrap()).collect();
    for (k, t) in twins.iter_mut().enumerate() {
        assert_eq!(t.reset(100 + k as u64).vector, &obs[k * d..(k + 1) * d]);
    }
    // 1 s limit at 20 Hz: the 20th step truncates every env.
    for i in 0..20 {
        let acts = actions(n, i);
        v.step(&acts).unwrap();
        for (k, t) in twins.iter_mut().enumerate() {
            let s = t.step(Action::new(acts[2 * k], acts[2 * k + 1])).unwrap();
            assert_eq!(v.rewards()[k], s.reward as f32);
            assert_eq!(v.truncated()[k], f32::from(u8::from(s.truncated)));
            assert_eq!(v.terminated()[k], 0.0);
            if s.truncated {
                assert_eq!(i, 19);
                // The final obs is kept; obs holds the next episode's first (seed + i + N).
                assert_eq!(&v.final_obs()[k * d..(k + 1) * d], s.obs.vector.as_slice());
                let next = t.reset(100 + k as u64 + n as u64);
                assert_eq!(&v.obs()[k * d..(k + 1) * d], next.vector.as_slice());
                assert_eq!(v.infos()[k].end, s.info.end);
            } else {
                assert_eq!(&v.obs()[k * d..(k + 1) * d], s.obs.vector.as_slice());
            }
        }
    }
}

#[test]
fn two_threads_give_the_same_buffers_as_one() {
    let mut one = VecEnv::new(config(), 8, 1).unwrap();
    let mut two = VecEnv::new(config(), 8, 2).unwrap();
    assert_eq!(two.threads(), 2);
    assert_eq!(one.reset(5), two.reset(5));
    for i in 0..45 {
        let acts = actions(8, i);
        one.step(&acts).unwrap();
        two.step(&acts).unwrap();
        assert_eq!(one.obs(), two.obs());
        assert_eq!(one.rewards(), two.rewards());
        assert_eq!(one.truncated(), two.truncated());
    }
}

#[test]
fn a_bad_action_steps_no_env() {
    let mut v = VecEnv::new(config(), 2, 1).unwrap();
    v.reset(0);
    let before = v.obs().to_vec();
    assert!(v.step(&[0.0, 0.5, f32::NAN, 0.0]).is_err());
    assert!(v.step(&[0.0, 0.5]).is_err());
    assert_eq!(v.obs(), before.as_slice());
    assert!(v.envs().iter().all(|e| e.info().steps == 0));
}

#[test]
fn raster_buffers_are_contiguous() {
    let mut cfg = config();
    cfg.sensors.raster = Some(ocirl_sim::RasterConfig::default());
    let mut v = VecEnv::new(cfg, 2, 2).unwrap();
    v.reset(1);
    assert_eq!(v.raster_len(), 4 * 64 * 64);
    assert_eq!(v.raster().len(), 2 * 4 * 64 * 64);
    v.step(&actions(2, 0)).unwrap();
    let r = v.raster();
    assert_eq!(&r[..v.raster_len()], v.envs()[0].raster());
    assert_eq!(&r[v.raster_len()..], v.envs()[1].raster());
}
