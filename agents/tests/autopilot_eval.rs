//! The autopilot expert and the evaluation harness: the Wilson interval against published
//! values, the seed-space split, determinism of a report, the autopilot driving short routes
//! on town1 and figure8, steering noise, and a `VecEnv` auto-reset. Episodes are kept short
//! (routes of 60 m) so the suite stays fast; the full bar is `examples/autopilot_bar.rs`.

use ocirl_agents::autopilot::{Autopilot, AutopilotConfig, SteerNoise};
use ocirl_agents::eval::{
    EVAL_SEED_BIT, EvalConfig, EvalError, MAX_EVAL_SEED, Policy, PolicyError, check_training_seeds,
    eval_episode_seed, evaluate, is_eval_seed, wilson_interval,
};
use ocirl_sim::{Action, Env, EnvConfig, Obs, VecEnv};
use ocirl_towns::RouteKind;

/// A short evaluation: `episodes` episodes of 60 m routes on `town`.
fn short(town: &str, episodes: usize, seed: u64) -> EvalConfig {
    let mut c = EvalConfig::new(town, episodes, seed);
    c.env.episode.min_route_length = 60.0;
    c
}

fn autopilot() -> Autopilot {
    Autopilot::new(AutopilotConfig::default()).unwrap()
}

#[test]
fn wilson_interval_matches_published_values() {
    // Newcombe (1998), Statistics in Medicine 17:857, Table I, method 3 (Wilson score).
    let cases = [
        ((81, 263), [0.2553, 0.3662]),
        ((15, 148), [0.0624, 0.1605]),
        ((0, 20), [0.0, 0.1611]),
        // Wikipedia / common reference values.
        ((0, 10), [0.0, 0.2775]),
        ((5, 10), [0.2366, 0.7634]),
        ((98, 100), [0.9300, 0.9945]),
    ];
    for ((k, n), [lo, hi]) in cases {
        let [a, b] = wilson_interval(k, n);
        assert!(
            (a - lo).abs() < 1e-4 && (b - hi).abs() < 1e-4,
            "{k}/{n}: [{a}, {b}] vs [{lo}, {hi}]"
        );
    }
    assert_eq!(wilson_interval(100, 100)[1], 1.0);
    assert_eq!(wilson_interval(0, 0), [0.0, 1.0]);
}

#[test]
fn eval_and_training_seeds_are_disjoint_by_construction() {
    // Every evaluation seed has bit 63; distinct (seed, episode) give distinct reset seeds.
    let mut seen = std::collections::HashSet::new();
    for s in [0, 1, 2, 12345, MAX_EVAL_SEED] {
        for i in [0usize, 1, 2, 99, 100, 1 << 20] {
            let e = eval_episode_seed(s, i).unwrap();
            assert!(is_eval_seed(e) && e & EVAL_SEED_BIT != 0);
            assert!(seen.insert(e), "{s} {i}");
        }
    }
    assert!(matches!(
        eval_episode_seed(MAX_EVAL_SEED + 1, 0),
        Err(EvalError::Seed(_))
    ));
    assert!(matches!(
        eval_episode_seed(0, 1 << 32),
        Err(EvalError::Seed(_))
    ));
    // Any training range below 2^63 passes; one that reaches the evaluation half fails.
    check_training_seeds(0, 1_000_000).unwrap();
    check_training_seeds(u64::MAX / 4, 1 << 40).unwrap();
    check_training_seeds(EVAL_SEED_BIT - 10, 10).unwrap();
    assert!(check_training_seeds(EVAL_SEED_BIT - 10, 11).is_err());
    assert!(check_training_seeds(EVAL_SEED_BIT, 1).is_err());
    assert!(check_training_seeds(u64::MAX, 2).is_err());
    // And so a training seed is never an evaluation seed.
    for t in [0u64, 1, 42, 1 << 62, EVAL_SEED_BIT - 1] {
        check_training_seeds(t, 1).unwrap();
        assert!(!is_eval_seed(t));
    }
}

#[test]
fn same_seed_same_report_other_seed_other_episodes() {
    let a = evaluate(&short("town1", 3, 7), &mut autopilot()).unwrap();
    let b = evaluate(&short("town1", 3, 7), &mut autopilot()).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.to_json(), b.to_json());
    let c = evaluate(&short("town1", 3, 8), &mut autopilot()).unwrap();
    assert_ne!(a.rows[0].seed, c.rows[0].seed);
    assert_ne!(a.rows[0].route_length_m, c.rows[0].route_length_m);
    // The JSON object carries the documented keys.
    let v: serde_json::Value = serde_json::from_str(&a.to_json()).unwrap();
    for key in [
        "episodes",
        "success_rate",
        "success_ci95",
        "route_completion",
        "collisions_per_km",
        "opposite_lane_fraction",
        "offroad_fraction",
        "mean_reward",
        "mean_speed_kmh",
        "rows",
    ] {
        assert!(v.get(key).is_some(), "missing `{key}`");
    }
    assert_eq!(a.to_csv().lines().count(), 4);
}

#[test]
fn autopilot_completes_short_routes_on_town1_and_figure8() {
    for town in ["town1", "figure8"] {
        let r = evaluate(&short(town, 3, 0), &mut autopilot()).unwrap();
        let kinds: Vec<&str> = r.rows.iter().map(|x| x.kind.as_str()).collect();
        assert_eq!(kinds, ["straight", "one_turn", "navigation"]);
        for row in &r.rows {
            assert!(row.success, "{town}: {row:?}");
            assert_eq!(row.end_reason, "goal_reached");
            assert_eq!(row.collisions, 0, "{town}: {row:?}");
            assert_eq!(row.route_completion, 1.0);
            assert!(row.mean_speed_kmh > 12.0, "{town}: {row:?}");
        }
        assert_eq!(r.success_rate, 1.0);
        assert!(r.opposite_lane_fraction < 0.01 && r.offroad_fraction < 0.01);
        assert_eq!(r.by_task.len(), 3);
    }
}

/// A stand-in for a learned policy: reads only the observation and brakes.
struct Brake;

impl Policy for Brake {
    fn name(&self) -> String {
        "brake".into()
    }

    fn act(&mut self, obs: &Obs, _env: &Env) -> Result<Action, PolicyError> {
        assert!(!obs.vector.is_empty());
        Ok(Action::new(0.0, -1.0))
    }
}

#[test]
fn a_policy_that_never_drives_runs_out_of_time() {
    let mut c = short("town1", 2, 0);
    c.env.episode.min_route_length = 30.0;
    let r = evaluate(&c, &mut Brake).unwrap();
    assert_eq!(r.policy, "brake");
    assert_eq!(r.success_rate, 0.0);
    assert_eq!(r.success_ci95, wilson_interval(0, 2));
    for row in &r.rows {
        assert_eq!(row.end_reason, "time_limit");
        // The sim's budget: the route at 10 km/h plus 10 s.
        let budget = row.route_length_m / (10.0 / 3.6) + 10.0;
        assert!((row.time_s - budget).abs() <= 0.05 + 1e-9, "{row:?}");
        assert!(row.distance_m < 0.1 && row.route_completion < 0.01);
    }
    assert!(matches!(
        evaluate(
            &EvalConfig {
                tasks: vec![],
                ..short("town1", 1, 0)
            },
            &mut Brake
        ),
        Err(EvalError::Config(_))
    ));
}

#[test]
fn steering_noise_is_seeded_and_the_expert_action_is_the_corrective_one() {
    let run = |noise_seed: u64| {
        let mut cfg = EnvConfig::default();
        cfg.episode.min_route_length = 120.0;
        cfg.episode.route_kind = RouteKind::Straight;
        let mut env = Env::new(cfg).unwrap();
        env.reset(eval_episode_seed(0, 3).unwrap());
        let mut pilot = Autopilot::new(AutopilotConfig {
            noise: Some(SteerNoise {
                rate_hz: 1.0,
                seed: noise_seed,
                ..SteerNoise::default()
            }),
            ..AutopilotConfig::default()
        })
        .unwrap();
        let mut outs = Vec::new();
        loop {
            let o = pilot.control(&env);
            let s = env.step(o.applied).unwrap();
            outs.push(o);
            if s.terminated || s.truncated {
                return (outs, s.info.success);
            }
        }
    };
    let (a, ok) = run(1);
    assert!(ok, "the expert recovers from its noise");
    let noisy = a.iter().filter(|o| o.noise != 0.0).count();
    assert!(noisy > 20, "{noisy} noisy steps");
    for o in &a {
        let sum = (o.expert.steer + o.noise).clamp(-1.0, 1.0);
        assert!((o.applied.steer - sum).abs() < 1e-6);
        assert_eq!(o.applied.throttle_brake, o.expert.throttle_brake);
        assert!(o.noise.abs() <= 0.15 + 1e-6);
    }
    // The expert corrects: while the noise pushes one way, the expert steers the other way
    // more often than not.
    let against = a
        .iter()
        .filter(|o| o.noise.abs() > 0.05)
        .filter(|o| o.noise * o.expert.steer < 0.0)
        .count();
    let pushed = a.iter().filter(|o| o.noise.abs() > 0.05).count();
    assert!(2 * against > pushed, "{against} of {pushed}");
    let (b, _) = run(1);
    assert_eq!(a, b);
    let (c, _) = run(2);
    assert_ne!(a, c);
}

#[test]
fn autopilot_replans_after_a_vec_env_auto_reset() {
    let mut cfg = EnvConfig::default();
    cfg.episode.min_route_length = 40.0;
    cfg.episode.route_kind = RouteKind::Straight;
    let mut vec = VecEnv::new(cfg, 2, 1).unwrap();
    vec.reset(11);
    let mut pilots = [autopilot(), autopilot()];
    let mut ends = Vec::new();
    let mut actions = vec![0.0f32; 4];
    while ends.len() < 6 {
        for (i, p) in pilots.iter_mut().enumerate() {
            let a = p.control(&vec.envs()[i]).applied;
            actions[2 * i..2 * i + 2].copy_from_slice(&a.to_array());
        }
        vec.step(&actions).unwrap();
        for (i, info) in vec.infos().iter().enumerate() {
            if let Some(end) = info.end {
                ends.push((i, end, info.success));
            }
        }
    }
    assert!(ends.iter().all(|e| e.2), "{ends:?}");
}

/// A non-finite autopilot action is the autopilot's error, named before anything applies it
/// (here from a state no step reaches: the car teleported to NaN between steps).
#[test]
fn a_non_finite_autopilot_action_is_named_before_it_is_applied() {
    let mut env = Env::new(EnvConfig::default()).unwrap();
    env.reset(4);
    let mut pilot = autopilot();
    Policy::reset(&mut pilot, &env).unwrap();
    assert!(pilot.checked_control(&env).is_ok());
    env.world_mut()
        .set_chassis_translation([f32::NAN, 0.0, 0.5]);
    let e = pilot.checked_control(&env).unwrap_err().to_string();
    assert!(e.contains("autopilot computed a non-finite"), "{e}");
    let obs = env.obs();
    assert!(pilot.act(&obs, &env).is_err());
}

#[test]
fn on_race_tracks_the_autopilot_drives_laps_reported_as_one_task() {
    for track in ["track:1000", "track:1001"] {
        let mut c = EvalConfig::new(track, 2, 0);
        c.env.episode.kind = ocirl_sim::EpisodeKind::Lap;
        let report = evaluate(&c, &mut autopilot()).unwrap();
        assert_eq!(report.successes, 2, "{report}");
        assert!(report.rows.iter().all(|r| r.kind == "lap"));
        assert!(report.rows.iter().all(|r| r.route_completion == 1.0));
        // A lap is the circuit's length, from a start each seed draws.
        let lap = ocirl_towns::Town::from_spec(track)
            .unwrap()
            .drivable_length();
        assert!(
            report
                .rows
                .iter()
                .all(|r| (r.route_length_m - lap).abs() < 1e-6)
        );
        assert_ne!(report.rows[0].seed, report.rows[1].seed);
    }
}

#[test]
fn an_evaluation_over_a_set_of_tracks_drives_them_in_turn() {
    let mut c = EvalConfig::new("track:1000..1003", 6, 0);
    c.env.episode.kind = ocirl_sim::EpisodeKind::Lap;
    let report = evaluate(&c, &mut autopilot()).unwrap();
    assert_eq!(report.successes, 6, "{report}");
    let laps: Vec<f64> = (1000..1003)
        .map(|s| {
            ocirl_towns::Town::from_spec(&format!("track:{s}"))
                .unwrap()
                .drivable_length()
        })
        .collect();
    // Episode i drives track i mod 3 (evaluation seeds count up from a multiple of 3).
    for r in &report.rows {
        let k = (r.seed % 3) as usize;
        assert!((r.route_length_m - laps[k]).abs() < 1e-6, "{r:?}");
    }
    let lengths: std::collections::HashSet<u64> = report
        .rows
        .iter()
        .map(|r| r.route_length_m.round() as u64)
        .collect();
    assert_eq!(lengths.len(), 3);
    let one = evaluate(&EvalConfig::new("track:1000", 1, 0), &mut autopilot()).unwrap();
    assert_ne!(report.town_fingerprint, one.town_fingerprint);
}
