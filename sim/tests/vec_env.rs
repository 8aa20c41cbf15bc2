//! VecEnv: seeds, auto-reset with final observations, parallel = serial, contiguous buffers.

use std::collections::HashSet;

use ocirl_sim::{Action, Env, EnvConfig, EpisodeConfig, VecEnv, episode_seed};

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
fn env_i_is_seeded_by_episode_seed_and_auto_resets_with_its_final_obs_kept() {
    let n = 3;
    let mut v = VecEnv::new(config(), n, 1).unwrap();
    let obs = v.reset(100).to_vec();
    let d = v.obs_dim();
    assert_eq!(obs.len(), n * d);
    // Twins of each env, stepped alone.
    let mut twins: Vec<Env> = (0..n).map(|_| Env::new(config()).unwrap()).collect();
    for (k, t) in twins.iter_mut().enumerate() {
        assert_eq!(
            t.reset(episode_seed(100, k, 0)).vector,
            &obs[k * d..(k + 1) * d]
        );
    }
    // 1 s limit at 20 Hz: the 20th step truncates every env.
    for i in 0..20 {
        let acts = actions(n, i);
        v.step(&acts).unwrap();
        for (k, t) in twins.iter_mut().enumerate() {
            let s = t.step(Action::new(acts[2 * k], acts[2 * k + 1])).unwrap();
            assert_eq!(v.rewards()[k], s.reward as f32);
            assert_eq!(v.truncated()[k], s.truncated);
            assert!(!v.terminated()[k]);
            if s.truncated {
                assert_eq!(i, 19);
                // The final obs is kept; obs holds the next episode's first (episode 1).
                assert_eq!(&v.final_obs()[k * d..(k + 1) * d], s.obs.vector.as_slice());
                let next = t.reset(episode_seed(100, k, 1));
                assert_eq!(v.envs()[k].info().seed, episode_seed(100, k, 1));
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

#[test]
fn episode_seeds_of_adjacent_run_seeds_share_nothing_and_stay_out_of_eval_seeds() {
    let (n, k) = (16usize, 500u64);
    let run = |seed: u64| -> HashSet<u64> {
        (0..n)
            .flat_map(|i| (0..k).map(move |e| episode_seed(seed, i, e)))
            .collect()
    };
    let runs: Vec<HashSet<u64>> = (0..4).map(run).collect();
    for (a, ra) in runs.iter().enumerate() {
        // No two episodes of one run share a seed.
        assert_eq!(ra.len(), n * k as usize, "run seed {a}");
        assert!(
            ra.iter().all(|s| s >> 63 == 0),
            "run seed {a} reaches bit 63"
        );
        for (b, rb) in runs.iter().enumerate().skip(a + 1) {
            assert!(ra.is_disjoint(rb), "run seeds {a} and {b} share episodes");
        }
    }
    // Deterministic, and a function of all three inputs.
    assert_eq!(episode_seed(7, 3, 2), episode_seed(7, 3, 2));
    assert_ne!(episode_seed(7, 3, 2), episode_seed(7, 2, 3));
    assert_ne!(
        episode_seed(u64::MAX, 0, 0),
        episode_seed(u64::MAX - 1, 0, 0)
    );
}

#[test]
fn vec_envs_with_seeds_0_and_1_play_different_episodes() {
    // Every env ends after 5 steps (0.25 s at 20 Hz): 4 episodes each in 20 steps.
    let mut cfg = config();
    cfg.episode.time_limit_s = Some(0.25);
    let seeds_of = |seed: u64| -> Vec<u64> {
        let mut v = VecEnv::new(cfg.clone(), 3, 1).unwrap();
        v.reset(seed);
        let mut seen: Vec<u64> = v.envs().iter().map(|e| e.info().seed).collect();
        for i in 0..20 {
            v.step(&actions(3, i)).unwrap();
            for (j, t) in v.truncated().iter().enumerate() {
                if *t {
                    seen.push(v.envs()[j].info().seed);
                }
            }
        }
        seen
    };
    let (a, b) = (seeds_of(0), seeds_of(1));
    assert_eq!(a.len(), 3 * 5);
    let expected: HashSet<u64> = (0..3)
        .flat_map(|i| (0..5).map(move |e| episode_seed(0, i, e)))
        .collect();
    assert_eq!(a.iter().copied().collect::<HashSet<u64>>(), expected);
    assert!(
        a.iter().all(|s| !b.contains(s)),
        "seed 0 {a:?} and seed 1 {b:?} share episodes"
    );
}
