//! The CarRacing task on race tracks: laps, eq. 9, leaving the track, the raster.

use ocirl_sim::{
    Action, Autopilot, AutopilotConfig, EndReason, Env, EnvConfig, EpisodeKind, RasterChannel,
    RasterConfig, RewardKind, check_env,
};

fn lap_config(town: &str) -> EnvConfig {
    let mut c = EnvConfig {
        town: town.into(),
        ..EnvConfig::default()
    };
    c.episode.kind = EpisodeKind::Lap;
    c.reward.kind = RewardKind::CarRacing;
    c
}

#[test]
fn check_env_passes_on_tracks_with_and_without_the_raster() {
    check_env(&lap_config("track:1"), 3, 300).unwrap();
    let mut raster = lap_config("track:2");
    raster.sensors.raster = Some(RasterConfig::default());
    check_env(&raster, 4, 150).unwrap();
}

#[test]
fn the_autopilot_drives_a_lap_from_where_the_seed_starts_it() {
    let mut env = Env::new(lap_config("track:4")).unwrap();
    let lap = env.town().lanes()[0].length();
    let mut starts = Vec::new();
    for seed in [1u64, 2] {
        env.reset(seed);
        assert!((env.route().length() - lap).abs() < 1e-6);
        starts.push(env.route().start.s);
        let mut pilot = Autopilot::new(AutopilotConfig::default()).unwrap();
        let mut total = 0.0;
        let step = loop {
            let a = pilot.control(&env).applied;
            let step = env.step(a).unwrap();
            total += step.reward;
            // Eq. 9 while on the track: cos θ − λ|sin θ| − |d|/w is at most 1.
            assert!(step.reward <= 1.0 + 1e-12, "{}", step.reward);
            if step.terminated || step.truncated {
                break step;
            }
        };
        assert_eq!(step.info.end, Some(EndReason::GoalReached), "seed {seed}");
        assert!(step.info.success);
        assert!(step.info.measurements.route_progress > 0.99);
        // A flying finish: the expert crosses the line at speed (braking to a stop there
        // taught a BC-initialised A2CfD to stop short of the line).
        assert!(env.speed() > 5.0, "{} m/s at the line", env.speed());
        // Close to the centre line all the way: most steps earn close to 1.
        let steps = f64::from(step.info.steps);
        assert!(total > 0.8 * steps, "{total} over {steps} steps");
    }
    assert_ne!(starts[0], starts[1], "the seed draws the start");
}

#[test]
fn leaving_the_track_ends_the_lap_with_eq_9s_penalty() {
    let mut env = Env::new(lap_config("track:6")).unwrap();
    env.reset(3);
    // Full throttle and full left: off the track onto the grass.
    let mut last = None;
    for _ in 0..2000 {
        let step = env.step(Action::new(1.0, 0.6)).unwrap();
        if step.terminated || step.truncated {
            last = Some(step);
            break;
        }
    }
    let step = last.expect("the episode ends");
    assert!(
        matches!(
            step.info.end,
            Some(EndReason::OffRoad | EndReason::LeftRoute | EndReason::Backwards)
        ),
        "{:?}",
        step.info.end
    );
    assert!(step.terminated && !step.info.success);
    assert_eq!(step.reward, -2.0);
    assert_eq!(step.info.terms.off_track, -2.0);
}

#[test]
fn a_lap_needs_a_track() {
    let err = Env::new(lap_config("town2")).unwrap_err().to_string();
    assert!(
        err.contains("needs a race track") && err.contains("town2"),
        "{err}"
    );
}

#[test]
fn the_raster_shows_the_track_and_grass() {
    let mut c = lap_config("track:8");
    c.sensors.raster = Some(RasterConfig::default());
    let mut env = Env::new(c).unwrap();
    env.reset(0);
    let [_, h, w] = env.raster_shape().unwrap();
    let channels = env
        .config()
        .sensors
        .raster
        .as_ref()
        .unwrap()
        .channels
        .clone();
    let k = channels
        .iter()
        .position(|&c| c == RasterChannel::Drivable)
        .unwrap();
    let road = &env.raster()[k * h * w..(k + 1) * h * w];
    let on: usize = road.iter().filter(|&&v| v > 0.5).count();
    // A 13.3 m track across a 32 m window: some road, some grass.
    assert!(on > h * w / 8 && on < h * w * 7 / 8, "{on} of {}", h * w);
}

/// A set of tracks (CarRacing's new track every episode): each reset drives track
/// `seed mod K`, and an episode does not depend on which track the env drove before.
#[test]
fn a_set_of_tracks_drives_one_per_episode_and_episodes_do_not_depend_on_the_last() {
    let set = lap_config("track:30..33");
    let mut env = Env::new(set.clone()).unwrap();
    assert_eq!(env.assets().towns().len(), 3);
    let run = |env: &mut Env, seed: u64| -> (String, Vec<u32>) {
        env.reset(seed);
        let mut bits = Vec::new();
        for i in 0..120 {
            let a = Action::new(0.2 * (i as f32 * 0.1).sin(), 0.5);
            let s = env.step(a).unwrap();
            bits.push(env.pose().x.to_bits() as u32 ^ s.reward.to_bits() as u32);
            if s.terminated || s.truncated {
                break;
            }
        }
        (env.town().name().to_string(), bits)
    };
    let names: Vec<String> = (0..6).map(|s| run(&mut env, s).0).collect();
    assert_eq!(
        names,
        [
            "track:30", "track:31", "track:32", "track:30", "track:31", "track:32"
        ]
    );
    // Seed 4 after seed 3 (same track) and seed 4 in a fresh env, after seed 2 (another).
    let mut a = Env::new(set.clone()).unwrap();
    run(&mut a, 3);
    let ra = run(&mut a, 4);
    let mut b = Env::new(set).unwrap();
    run(&mut b, 2);
    let rb = run(&mut b, 4);
    assert_eq!(ra, rb);
    // The same episode on that track alone.
    let mut single = Env::new(lap_config("track:31")).unwrap();
    assert_eq!(run(&mut single, 4).1, ra.1);
}
