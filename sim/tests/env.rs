//! The Env contract: Gymnasium's checks, determinism, episode ends, measurements, sensors.

use ocirl_sim::{
    Action, EndReason, Env, EnvConfig, EpisodeKind, OBS_LAYOUT_VERSION, RasterChannel,
    RasterConfig, SimError, check_env,
};

fn config(town: &str) -> EnvConfig {
    EnvConfig {
        town: town.into(),
        ..EnvConfig::default()
    }
}

#[test]
fn check_env_passes_on_presets_and_generated_towns() {
    for town in ["town1", "town2", "seed:3", "seed:11"] {
        let report = check_env(&config(town), 5, 400).unwrap_or_else(|e| panic!("{town}: {e}"));
        assert_eq!(report.steps, 400);
    }
    let mut raster = config("town2");
    raster.sensors.raster = Some(RasterConfig::default());
    check_env(&raster, 9, 150).unwrap();
    // Curved roads (circular arcs) and a single X junction.
    let mut figure8 = config("figure8");
    figure8.episode.route_kind = ocirl_towns::RouteKind::OneTurn;
    figure8.episode.min_route_length = 100.0;
    check_env(&figure8, 2, 300).unwrap();
}

/// A fixed action schedule: accelerate, weave, brake.
fn schedule(i: usize) -> Action {
    let t = i as f32 * 0.05;
    Action::new(
        0.4 * (0.7 * t).sin(),
        if i % 200 < 150 { 0.6 } else { -0.5 },
    )
}

fn trajectory(env: &mut Env, seed: u64, n: usize) -> Vec<u32> {
    let obs = env.reset(seed);
    let mut bits: Vec<u32> = obs.vector.iter().map(|v| v.to_bits()).collect();
    for i in 0..n {
        let s = env.step(schedule(i)).unwrap();
        bits.extend(s.obs.vector.iter().map(|v| v.to_bits()));
        bits.push((s.reward as f32).to_bits());
        if s.terminated || s.truncated {
            break;
        }
    }
    bits
}

#[test]
fn same_seed_and_actions_give_bit_identical_trajectories() {
    let mut a = Env::new(config("town1")).unwrap();
    let mut b = Env::new(config("town1")).unwrap();
    let ta = trajectory(&mut a, 42, 300);
    let tb = trajectory(&mut b, 42, 300);
    assert_eq!(ta, tb);
    // After a long, unrelated history, a reset env repeats the fresh one exactly.
    trajectory(&mut a, 7, 500);
    let again = trajectory(&mut a, 42, 300);
    assert_eq!(ta, again);
    // Another seed, another trajectory.
    assert_ne!(trajectory(&mut b, 43, 300), ta);
}

#[test]
fn nan_action_is_an_error_and_changes_nothing() {
    let mut a = Env::new(config("town2")).unwrap();
    let mut b = Env::with_assets(a.assets().clone()).unwrap();
    a.reset(3);
    b.reset(3);
    for i in 0..20 {
        a.step(schedule(i)).unwrap();
        b.step(schedule(i)).unwrap();
    }
    let before = a.obs();
    let e = a.step(Action::new(0.1, f32::INFINITY)).unwrap_err();
    assert!(
        matches!(
            e,
            SimError::NonFiniteAction {
                component: "throttle_brake",
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(a.obs(), before);
    assert_eq!(a.info().steps, 20);
    let sa = a.step(schedule(20)).unwrap();
    let sb = b.step(schedule(20)).unwrap();
    assert_eq!(sa, sb);
    // Out of range is clipped, not an error.
    let sa = a.step(Action::new(5.0, 9.0)).unwrap();
    let sb = b.step(Action::new(1.0, 1.0)).unwrap();
    assert_eq!(sa.obs, sb.obs);
    assert_eq!(sa.info.measurements.steer, 1.0);
}

#[test]
fn step_before_reset_and_after_the_end_are_errors() {
    let mut env = Env::new(EnvConfig {
        episode: ocirl_sim::EpisodeConfig {
            time_limit_s: Some(0.5),
            ..Default::default()
        },
        ..config("town2")
    })
    .unwrap();
    assert!(matches!(
        env.step(Action::default()),
        Err(SimError::NotReset)
    ));
    env.reset(1);
    let mut last = None;
    for _ in 0..10 {
        let s = env.step(Action::default()).unwrap();
        if s.terminated || s.truncated {
            last = Some(s);
            break;
        }
    }
    let last = last.expect("the 0.5 s limit ends it");
    // The time limit truncates, it does not terminate; a route not driven is no success.
    assert!(last.truncated && !last.terminated);
    assert_eq!(last.info.end, Some(EndReason::TimeLimit));
    assert!(!last.info.success);
    assert_eq!(last.info.steps, 10);
    assert!(matches!(
        env.step(Action::default()),
        Err(SimError::EpisodeOver(_))
    ));
}

#[test]
fn a_fixed_duration_episode_ends_truncated_and_successful() {
    let mut cfg = config("town1");
    cfg.episode.kind = EpisodeKind::Duration;
    cfg.episode.duration_s = 3.0;
    let mut env = Env::new(cfg).unwrap();
    env.reset(2);
    let mut n = 0;
    loop {
        let s = env.step(Action::new(0.0, 0.2)).unwrap();
        n += 1;
        if s.terminated || s.truncated {
            assert!(s.truncated, "{:?}", s.info.end);
            assert!(s.info.success);
            break;
        }
    }
    assert_eq!(n, 60);
    // The route is long enough for the duration at the speed cap.
    assert!(env.route().length() >= 3.0 * 30.0 / 3.6);
}

#[test]
fn in_duration_mode_the_end_of_the_route_is_a_truncation_not_a_goal() {
    // A route sized for a 2 km/h cap is used up long before the 20 s are over: the route's
    // end is the simulator's artefact, so the drive is truncated (bootstrapped), and a success.
    let mut cfg = config("town1");
    cfg.episode.kind = EpisodeKind::Duration;
    cfg.episode.duration_s = 20.0;
    cfg.episode.route_kind = ocirl_towns::RouteKind::Straight;
    cfg.episode.min_route_length = 0.0;
    cfg.reward.carla.speed_cap_kmh = 2.0;
    let mut env = Env::new(cfg).unwrap();
    env.reset(4);
    let last = loop {
        // Keep to the lane: steer against the heading error and the lateral offset.
        let m = env.measurements();
        let steer = (-1.5 * m.heading_error - 0.3 * m.lateral_offset).clamp(-1.0, 1.0);
        let s = env.step(Action::new(steer as f32, 0.5)).unwrap();
        if s.terminated || s.truncated {
            break s;
        }
    };
    assert_eq!(
        last.info.end,
        Some(EndReason::RouteExhausted),
        "{:?}",
        last.info
    );
    assert!(last.truncated && !last.terminated);
    assert!(last.info.success);
    assert!(last.info.time < 20.0, "{}", last.info.time);
}

#[test]
fn non_finite_reward_weights_are_config_errors() {
    let mut cfg = config("town1");
    cfg.reward.carla.alpha_steer = f64::NAN;
    let err = Env::new(cfg).unwrap_err().to_string();
    assert!(err.contains("reward.carla.alpha_steer"), "{err}");
    let mut cfg = config("town1");
    cfg.reward.car_racing.lambda = f64::INFINITY;
    let err = Env::new(cfg).unwrap_err().to_string();
    assert!(err.contains("reward.car_racing.lambda"), "{err}");
}

#[test]
fn driving_into_the_curb_is_a_blocking_collision() {
    let mut env = Env::new(config("town1")).unwrap();
    env.reset(11);
    let mut end = None;
    let mut touched = false;
    for _ in 0..400 {
        let s = env.step(Action::new(-1.0, 1.0)).unwrap();
        touched |= s.info.measurements.collision;
        if s.terminated || s.truncated {
            end = Some(s.info);
            break;
        }
    }
    let info = end.expect("the episode ends");
    assert!(touched);
    assert_eq!(info.end, Some(EndReason::Collision), "{info:?}");
    assert!(info.blocking_collision && !info.success);
    assert!(
        info.terms.collision < 0.0,
        "collision term {:?}",
        info.terms
    );
}

#[test]
fn reset_measurements_and_sensors_are_sensible() {
    let mut env = Env::new(config("town1")).unwrap();
    let obs = env.reset(4);
    let m = *env.measurements();
    assert!(m.lateral_offset.abs() < 1e-3, "{m:?}");
    assert!(m.heading_error.abs() < 0.01);
    assert_eq!(m.half_lane_width, 1.75);
    assert_eq!((m.other_lane_fraction, m.off_road_fraction), (0.0, 0.0));
    assert!(m.distance_to_goal > 100.0 && m.route_progress < 0.1);
    assert!(m.speed.abs() < 1e-6);
    // In the middle of the right lane of a two-lane road: the rightmost lane ray meets the
    // curb and the leftmost the centre line, both 1.75 m away (20 m range).
    let layout = env.obs_layout();
    let lane = &layout[0];
    assert_eq!((lane.name, lane.len), ("lane_rays", 16));
    let right = obs.vector[0];
    let left = obs.vector[15];
    assert!((right - 1.75 / 20.0).abs() < 0.01, "right ray {right}");
    assert!((left - 1.75 / 20.0).abs() < 0.01, "left ray {left}");
    assert_eq!(OBS_LAYOUT_VERSION, 1);
    // Previous action and steering angle are 0 after reset.
    let pa = layout.iter().find(|f| f.name == "previous_action").unwrap();
    assert_eq!(&obs.vector[pa.offset..pa.offset + 2], &[0.0, 0.0]);
}

#[test]
fn raster_shows_road_route_and_ego() {
    let mut cfg = config("town1");
    cfg.sensors.raster = Some(RasterConfig::default());
    let mut env = Env::new(cfg).unwrap();
    let obs = env.reset(4);
    let raster = obs.raster.expect("enabled");
    let [c, h, w] = env.raster_shape().unwrap();
    assert_eq!((c, h, w), (4, 64, 64));
    let channels = &env.config().sensors.raster.as_ref().unwrap().channels;
    assert_eq!(channels[0], RasterChannel::Drivable);
    let px = |ch: usize, row: usize, col: usize| raster[ch * h * w + row * w + col];
    // The car sits on the road at (row 48, col 32): drivable, ego; the route runs ahead.
    assert_eq!(px(0, 48, 32), 1.0);
    assert_eq!(px(3, 48, 32), 1.0);
    assert_eq!(px(3, 10, 32), 0.0);
    assert_eq!(px(2, 40, 32), 1.0);
    // Some of the window is off the road, some on it, and a painted line is visible.
    let drivable: f32 = raster[..h * w].iter().sum();
    assert!(
        drivable > 100.0 && drivable < (h * w) as f32 - 100.0,
        "{drivable}"
    );
    let markings: f32 = raster[h * w..2 * h * w].iter().sum();
    assert!(markings > 10.0, "{markings}");
}

#[test]
fn config_round_trips_through_toml_and_rejects_unknown_keys() {
    let cfg = EnvConfig {
        vehicle: "van".into(),
        ..config("seed:5")
    };
    let text = cfg.to_toml();
    assert_eq!(EnvConfig::from_toml_str(&text, "x.toml").unwrap(), cfg);
    let e = EnvConfig::from_toml_str("town = \"town2\"\nspeed = 3\n", "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("bad.toml:") && e.contains("speed"), "{e}");
    let e = EnvConfig::from_toml_str("[episode]\nblocking_impulse = -1.0\n", "neg.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("episode.blocking_impulse"), "{e}");
    let raster = EnvConfig::from_toml_str("[sensors.raster]\nsize = 32\n", "r.toml").unwrap();
    assert_eq!(raster.sensors.raster.unwrap().size, 32);
    // A partial table keeps its section's defaults for the keys it omits (each fan its own),
    // and still refuses an unknown key.
    let lane = EnvConfig::from_toml_str("[sensors.lane]\ncount = 8\n", "l.toml").unwrap();
    let d = ocirl_sim::SensorConfig::default();
    assert_eq!(lane.sensors.lane.count, 8);
    assert_eq!(lane.sensors.lane.fov_deg, d.lane.fov_deg);
    assert_eq!(lane.sensors.lane.range, d.lane.range);
    assert_eq!(lane.sensors.obstacle, d.obstacle);
    let obstacle =
        EnvConfig::from_toml_str("[sensors.obstacle]\nrange = 10.0\n", "o.toml").unwrap();
    assert_eq!(obstacle.sensors.obstacle.range, 10.0);
    assert_eq!(obstacle.sensors.obstacle.fov_deg, d.obstacle.fov_deg);
    let e = EnvConfig::from_toml_str("[sensors.lane]\ncuont = 8\n", "typo.toml")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("typo.toml:") && e.contains("cuont"), "{e}");
    let e = Env::new(EnvConfig {
        vehicle: "tank".into(),
        ..EnvConfig::default()
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("unknown vehicle `tank`"), "{e}");
}

#[test]
fn a_fast_crash_into_a_town_curb_does_not_pass_through_it() {
    let mut env = Env::new(config("town1")).unwrap();
    // Several episodes: full throttle straight, then hard right into the curb at speed.
    let mut crashes = 0;
    for seed in 0..6 {
        env.reset(seed);
        let mut max_off: f64 = 0.0;
        let mut speed_at_turn = 0.0;
        for i in 0..400 {
            let steer = if i < 80 { 0.0 } else { -0.25 };
            if i == 80 {
                speed_at_turn = env.speed();
            }
            let s = env.step(Action::new(steer, 1.0)).unwrap();
            max_off = max_off.max(s.info.measurements.off_road_fraction);
            if s.terminated || s.truncated {
                eprintln!(
                    "seed {seed}: {:?} at step {i}, {speed_at_turn:.1} m/s at the turn, max off-road {max_off:.2}",
                    s.info.end
                );
                if s.info.end == Some(EndReason::Collision) && speed_at_turn > 8.0 {
                    crashes += 1;
                    assert!(
                        max_off < 0.35,
                        "seed {seed}: {max_off} of the footprint got past the curb"
                    );
                }
                break;
            }
        }
    }
    assert!(crashes >= 2, "only {crashes} fast crashes");
}

#[test]
fn without_curbs_the_car_can_leave_the_road_and_the_episode_ends_off_road() {
    let mut cfg = config("town1");
    cfg.world.curbs = false;
    let mut env = Env::new(cfg).unwrap();
    let mut off_road_ends = 0;
    for seed in 0..6 {
        env.reset(seed);
        let mut max_off: f64 = 0.0;
        let mut penalised = false;
        for i in 0..400 {
            let steer = if i < 40 { 0.0 } else { -0.3 };
            let s = env.step(Action::new(steer, 0.4)).unwrap();
            let m = s.info.measurements;
            max_off = max_off.max(m.off_road_fraction);
            penalised |= s.info.terms.off_road < 0.0;
            if s.terminated || s.truncated {
                if s.info.end == Some(EndReason::OffRoad) {
                    off_road_ends += 1;
                    assert!(m.off_road_fraction >= 0.5 && penalised && !s.info.success);
                    assert!(m.off_track);
                    assert_eq!(s.info.terms.off_track, -2.0);
                }
                break;
            }
        }
        assert!(max_off > 0.0, "seed {seed}: never left the road");
    }
    assert!(off_road_ends >= 2, "{off_road_ends} off-road ends");
}

#[test]
fn the_town_raster_agrees_with_town_area() {
    use ocirl_sim::TownRaster;
    for name in ["town1", "figure8", "seed:3"] {
        let town = ocirl_towns::Town::from_spec(name).unwrap();
        let map = TownRaster::new(&town, 0.25, 0.5);
        let (lo, hi) = town.bounds();
        let (mut agree, mut n) = (0, 0);
        // A deterministic low-discrepancy scatter over the town.
        for i in 0..20_000u32 {
            let u = (f64::from(i) * 0.618_033_988_75).fract();
            let v = (f64::from(i) * 0.754_877_666_2).fract();
            let p = [lo[0] + u * (hi[0] - lo[0]), lo[1] + v * (hi[1] - lo[1])];
            n += 1;
            agree += usize::from(map.drivable_at(p) == town.area(p).is_drivable());
        }
        let rate = agree as f64 / n as f64;
        eprintln!(
            "{name}: raster and Town::area agree on {:.2}% of {n} points",
            100.0 * rate
        );
        assert!(rate > 0.985, "{name}: raster and area agree on {rate}");
    }
}

#[test]
fn turning_around_ends_the_episode_as_driving_backwards() {
    let mut cfg = config("town1");
    cfg.world.curbs = false;
    cfg.episode.off_road_grace_s = 100.0;
    cfg.reward.kind = ocirl_sim::RewardKind::CarRacing;
    let mut env = Env::new(cfg).unwrap();
    let mut backwards = 0;
    for seed in 0..6 {
        env.reset(seed);
        for _ in 0..600 {
            let v = env.speed();
            let s = env
                .step(Action::new(1.0, (0.5 * (3.0 - v)) as f32))
                .unwrap();
            if s.terminated || s.truncated {
                if s.info.end == Some(EndReason::Backwards) {
                    backwards += 1;
                    assert!(
                        s.terminated
                            && s.info.measurements.backwards
                            && s.info.measurements.off_track
                    );
                    assert_eq!(s.reward, -2.0);
                }
                break;
            }
        }
    }
    assert!(
        backwards >= 3,
        "{backwards} of 6 U-turns ended as backwards"
    );
}

#[test]
fn step_into_with_a_wrong_buffer_length_is_an_error_and_steps_nothing() {
    let mut cfg = config("town2");
    cfg.sensors.raster = Some(RasterConfig::default());
    let mut env = Env::new(cfg).unwrap();
    env.reset(4);
    let (d, rl) = (env.obs_dim(), env.raster().len());
    let before = env.obs_vector().to_vec();
    let a = Action::new(0.1, 0.5);
    for (obs_len, raster_len, buffer) in [(d - 1, rl, "obs"), (d + 1, rl, "obs"), (d, 0, "raster")]
    {
        let (mut obs, mut raster) = (vec![0.0; obs_len], vec![0.0; raster_len]);
        match env.step_into(a, &mut obs, &mut raster) {
            Err(SimError::BufferLength { buffer: b, got, .. }) => {
                assert_eq!(b, buffer);
                assert_eq!(got, if buffer == "obs" { obs_len } else { raster_len });
            }
            other => panic!("{obs_len}/{raster_len}: {other:?}"),
        }
        assert_eq!(env.info().steps, 0);
        assert_eq!(env.obs_vector(), before.as_slice());
    }
    let (mut obs, mut raster) = (vec![0.0; d], vec![0.0; rl]);
    env.step_into(a, &mut obs, &mut raster).unwrap();
    assert_eq!(env.info().steps, 1);
    assert_eq!(obs.as_slice(), env.obs_vector());
    assert_eq!(raster.as_slice(), env.raster());
    // Without a raster the raster buffer is ignored.
    let mut env = Env::new(config("town2")).unwrap();
    env.reset(4);
    let mut obs = vec![0.0; env.obs_dim()];
    env.step_into(a, &mut obs, &mut []).unwrap();
}

#[test]
fn try_reset_succeeds_like_reset() {
    let mut a = Env::new(config("town1")).unwrap();
    let mut b = Env::new(config("town1")).unwrap();
    assert_eq!(a.try_reset(17).unwrap().vector, b.reset(17).vector);
    assert_eq!(a.info().seed, 17);
}

/// A blown-up physics state is named as such (`SimError::Diverged`), at the step it happens
/// and never as a bad action; the episode then needs a reset, after which it drives again.
#[test]
fn a_diverged_simulation_is_named_and_needs_a_reset() {
    let mut env = Env::new(config("town1")).unwrap();
    env.reset(3);
    env.step(Action::new(0.0, 0.5)).unwrap();
    env.world_mut()
        .set_chassis_translation([f32::NAN, 0.0, 0.5]);
    let e = env.step(Action::new(0.0, 0.5)).unwrap_err();
    match &e {
        SimError::Diverged {
            step,
            body,
            quantity,
            ..
        } => {
            assert_eq!((*step, *body), (2, "chassis"), "{e}");
            assert!(quantity.contains("position"), "{e}");
        }
        other => panic!("expected Diverged, got {other}"),
    }
    assert!(e.to_string().contains("diverged at step 2"), "{e}");
    let again = env.step(Action::new(0.0, 0.5)).unwrap_err().to_string();
    assert!(
        again.contains("diverged") && again.contains("reset"),
        "{again}"
    );
    env.reset(3);
    for _ in 0..20 {
        env.step(Action::new(0.0, 0.5)).unwrap();
    }
    // Exploding, though finite, is divergence too.
    env.world_mut().set_chassis_translation([2.0e6, 0.0, 0.5]);
    assert!(matches!(
        env.step(Action::new(0.0, 0.0)),
        Err(SimError::Diverged { .. })
    ));
}

/// A vehicle file with a NaN joint origin never gets as far as blaming an action: the first
/// step or reset reports the divergence (or the vehicle loader the bad number).
#[test]
fn a_nan_vehicle_is_not_reported_as_a_bad_action() {
    let dir = tempfile::tempdir().unwrap();
    let assets = concat!(env!("CARGO_MANIFEST_DIR"), "/../vehicles/assets");
    let urdf = std::fs::read_to_string(format!("{assets}/sedan.urdf")).unwrap();
    let bad = urdf.replacen("1.45 0.78 -0.42", "NaN 0.78 -0.42", 1);
    assert_ne!(bad, urdf);
    std::fs::write(dir.path().join("nan.urdf"), bad).unwrap();
    std::fs::copy(format!("{assets}/sedan.toml"), dir.path().join("nan.toml")).unwrap();
    let cfg = EnvConfig {
        vehicle: dir.path().join("nan.urdf").display().to_string(),
        ..config("town1")
    };
    let result = Env::new(cfg).and_then(|mut env| {
        env.try_reset(3)?;
        for _ in 0..50 {
            env.step(Action::new(0.2, 1.0))?;
        }
        Ok(())
    });
    match result {
        Err(SimError::Diverged { .. } | SimError::Vehicle(_)) => {}
        Err(e) => panic!("the NaN vehicle was blamed on something else: {e}"),
        Ok(()) => panic!("a NaN joint origin drove 50 steps"),
    }
}
