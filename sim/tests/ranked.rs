//! The ranked reward (`reward.kind = "ranked"`) in a real env: a blocking collision ends the
//! episode (terminated) with the failure cost, a crash at speed returns less than a slow clean
//! drive of the same length, the step limit the failure cost counts in, and its config.

use ocirl_sim::reward::RankedReward;
use ocirl_sim::{Action, EndReason, Env, EnvConfig, EpisodeKind, RewardKind, Step};

fn ranked(town: &str) -> EnvConfig {
    let mut c = EnvConfig {
        town: town.into(),
        ..EnvConfig::default()
    };
    c.reward.kind = RewardKind::Ranked;
    c
}

/// Steps `env` with `policy` until the episode ends or `max` steps; every step.
fn drive(env: &mut Env, max: usize, policy: impl Fn(&Env, usize) -> Action) -> Vec<Step> {
    let mut steps = Vec::new();
    for i in 0..max {
        let s = env.step(policy(env, i)).unwrap();
        let end = s.terminated || s.truncated;
        steps.push(s);
        if end {
            break;
        }
    }
    steps
}

/// Full throttle with the wheel hard right: into the curb (`driving_into_the_curb_is_a_
/// blocking_collision` in `env.rs`).
fn into_the_curb(_: &Env, _: usize) -> Action {
    Action::new(-1.0, 1.0)
}

/// Keeps to the lane (steers against the heading error and the offset) at `throttle`.
fn keep_lane(throttle: f32) -> impl Fn(&Env, usize) -> Action {
    move |env, _| {
        let m = env.measurements();
        let steer = (-1.5 * m.heading_error - 0.3 * m.lateral_offset).clamp(-1.0, 1.0);
        Action::new(steer as f32, throttle)
    }
}

fn total(steps: &[Step]) -> f64 {
    steps.iter().map(|s| s.reward).sum()
}

#[test]
fn a_blocking_collision_terminates_the_episode_and_pays_the_failure_cost() {
    let mut env = Env::new(ranked("town1")).unwrap();
    env.reset(11);
    let steps = drive(&mut env, 400, into_the_curb);
    let last = steps.last().unwrap();
    assert!(last.terminated && !last.truncated, "{:?}", last.info.end);
    assert_eq!(last.info.end, Some(EndReason::Collision));
    assert!(last.info.blocking_collision && !last.info.success);
    let r = RankedReward::default();
    let limit = env.step_limit();
    assert!(limit > 1000, "a route of 200 m or more at 10 km/h: {limit}");
    assert_eq!(
        last.info.terms.ranked_failure,
        -(r.failure_cost + r.speed_reward * f64::from(limit))
    );
    assert!(
        steps[..steps.len() - 1]
            .iter()
            .all(|s| s.info.terms.ranked_failure == 0.0)
    );
    for s in &steps {
        assert_eq!(s.reward, s.info.terms.ranked);
    }
    assert!(total(&steps) <= -r.failure_cost, "{}", total(&steps));

    // The same drive under eq. 10: the same episode and the same eq. 10 terms on every step;
    // choosing the ranked reward changed the reward only.
    let mut eq10 = Env::new(EnvConfig {
        town: "town1".into(),
        ..EnvConfig::default()
    })
    .unwrap();
    eq10.reset(11);
    let other = drive(&mut eq10, 400, into_the_curb);
    assert_eq!(other.len(), steps.len());
    for (a, b) in steps.iter().zip(&other) {
        assert_eq!(a.obs, b.obs);
        assert_eq!(a.info.end, b.info.end);
        assert_eq!(a.info.terms.carla.to_bits(), b.reward.to_bits());
        // Every term alike; only the selected total differs.
        let terms = ocirl_sim::RewardTerms {
            total: b.info.terms.total,
            ..a.info.terms
        };
        assert_eq!(terms, b.info.terms);
    }
}

#[test]
fn a_crash_at_speed_returns_less_than_a_slow_clean_drive_of_the_same_length() {
    // Full throttle along the lane, then hard right into the curb at speed.
    let crash_policy = |env: &Env, i: usize| {
        if i < 80 {
            keep_lane(1.0)(env, i)
        } else {
            Action::new(-1.0, 1.0)
        }
    };
    for kind in [RewardKind::Ranked, RewardKind::Carla] {
        let mut cfg = ranked("town1");
        cfg.reward.kind = kind;
        let mut env = Env::new(cfg).unwrap();
        env.reset(3);
        let crash = drive(&mut env, 400, crash_policy);
        let end = crash.last().unwrap().info;
        assert_eq!(end.end, Some(EndReason::Collision), "{kind:?}: {end:?}");
        assert!(crash[79].info.measurements.speed > 8.0, "fast at the turn");
        env.reset(3);
        let slow = drive(&mut env, crash.len(), keep_lane(0.15));
        assert_eq!(slow.len(), crash.len());
        assert!(
            slow.iter()
                .all(|s| s.info.end.is_none() && !s.info.measurements.collision)
        );
        let mean_kmh =
            slow.iter().map(|s| s.info.measurements.speed).sum::<f64>() * 3.6 / slow.len() as f64;
        assert!(mean_kmh > 3.0, "the slow drive moves: {mean_kmh} km/h");
        let (crashed, clean) = (total(&crash), total(&slow));
        eprintln!(
            "{kind:?}: crash {crashed:.0}, slow clean {clean:.0} over {} steps",
            crash.len()
        );
        match kind {
            RewardKind::Ranked => assert!(crashed < 0.0 && crashed < clean, "{crashed} vs {clean}"),
            // Eq. 10 ranks them the other way: why the ranked reward exists.
            _ => assert!(crashed > clean, "{crashed} vs {clean}"),
        }
    }
}

#[test]
fn with_blocking_impulse_zero_any_contact_ends_the_episode() {
    // The episode's own rule first: the curb is touched some steps before the contact is
    // blocking (the impulse builds up over the window).
    let mut env = Env::new(ranked("town1")).unwrap();
    env.reset(11);
    let default_rule = drive(&mut env, 400, into_the_curb);
    let first_contact = default_rule
        .iter()
        .position(|s| s.info.measurements.collision)
        .expect("the curb is touched");
    assert!(
        first_contact + 1 < default_rule.len(),
        "not blocking at once"
    );

    let mut roach = ranked("town1");
    roach.reward.ranked.blocking_impulse = Some(0.0);
    let mut env = Env::new(roach.clone()).unwrap();
    env.reset(11);
    let steps = drive(&mut env, 400, into_the_curb);
    let last = steps.last().unwrap();
    assert_eq!(steps.len(), first_contact + 1, "ends on the first contact");
    assert!(last.terminated && last.info.blocking_collision);
    assert_eq!(last.info.end, Some(EndReason::Collision));
    assert!(last.info.terms.ranked_failure < 0.0);

    // Under eq. 10 the field is ignored: the episode's own rule.
    roach.reward.kind = RewardKind::Carla;
    let mut env = Env::new(roach).unwrap();
    env.reset(11);
    assert_eq!(
        drive(&mut env, 400, into_the_curb).len(),
        default_rule.len()
    );
}

#[test]
fn the_step_limit_is_the_last_step_the_time_limit_allows() {
    let mut cfg = ranked("town1");
    cfg.episode.kind = EpisodeKind::Duration;
    cfg.episode.duration_s = 3.0;
    let mut env = Env::new(cfg.clone()).unwrap();
    env.reset(2);
    assert_eq!(env.step_limit(), 60);
    let steps = drive(&mut env, 1000, |_, _| Action::new(0.0, -1.0));
    assert_eq!(steps.len(), 60);
    assert_eq!(steps.last().unwrap().info.end, Some(EndReason::TimeLimit));
    // A time-limit end is no failure: no failure cost, and standing still returns (about) 0.
    assert!(steps.iter().all(|s| s.info.terms.ranked_failure == 0.0));
    assert!((0.0..0.5).contains(&total(&steps)), "{}", total(&steps));

    // Route mode: the route's length at 10 km/h plus 10 s, over 0.05 s, rounded up.
    cfg.episode.kind = EpisodeKind::Route;
    let mut env = Env::new(cfg.clone()).unwrap();
    for seed in [0, 7, 19] {
        env.reset(seed);
        let t = env.route().length() / (10.0 / 3.6) + 10.0;
        assert_eq!(
            env.step_limit(),
            (t / 0.05 - 1e-6).ceil() as u32,
            "seed {seed}"
        );
        assert!((env.time_limit() - t).abs() < 1e-9);
    }
    // An odd control period: the episode still ends on the step limit.
    cfg.episode.kind = EpisodeKind::Duration;
    cfg.episode.duration_s = 1.0;
    cfg.world.control_dt = 0.03;
    let mut env = Env::new(cfg).unwrap();
    env.reset(2);
    let steps = drive(&mut env, 1000, |_, _| Action::new(0.0, 0.0));
    assert_eq!((steps.len(), env.step_limit()), (34, 34));
}

#[test]
fn ranked_config_errors_name_the_field_and_unknown_kinds_list_the_valid_ones() {
    let e = EnvConfig::from_toml_str("[reward]\nkind = \"eq10\"\n", "k.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("k.toml:")
            && e.contains("eq10")
            && ["carla", "car_racing", "ranked"]
                .iter()
                .all(|k| e.contains(k)),
        "{e}"
    );
    let e = EnvConfig::from_toml_str("[reward.ranked]\ntarget_kmh = 20.0\n", "u.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("target_kmh"), "{e}");
    for (toml, field) in [
        ("target_speed_kmh = 0.0", "target_speed_kmh"),
        ("target_speed_kmh = -5.0", "target_speed_kmh"),
        ("speed_reward = -1.0", "speed_reward"),
        ("speed_reward = nan", "speed_reward"),
        ("failure_cost = inf", "failure_cost"),
        ("contact_cost = 1.0", "contact_cost"),
        ("blocking_impulse = -3.0", "blocking_impulse"),
    ] {
        let text = format!("[reward]\nkind = \"ranked\"\n[reward.ranked]\n{toml}\n");
        let e = EnvConfig::from_toml_str(&text, "r.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("`reward.ranked.{field}`")),
            "{toml}: {e}"
        );
    }
    // Parameters round-trip; the defaults are left out of a written config, which stays
    // what it was before this reward existed.
    let text = "[reward]\nkind = \"ranked\"\n[reward.ranked]\ntarget_speed_kmh = 20.0\n\
                blocking_impulse = 0.0\n";
    let c = EnvConfig::from_toml_str(text, "r.toml").unwrap();
    assert_eq!(c.reward.ranked.target_speed_kmh, 20.0);
    assert_eq!(c.reward.ranked.blocking_impulse, Some(0.0));
    assert_eq!(
        EnvConfig::from_toml_str(&c.to_toml(), "back.toml").unwrap(),
        c
    );
    assert!(!EnvConfig::default().to_toml().contains("ranked"));
    assert!(ranked("town1").to_toml().contains("kind = \"ranked\""));
}
