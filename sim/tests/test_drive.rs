//! A keyboard-free test drive on town1: constant throttle and a steering schedule. The car
//! must behave like a car: speed up, hold a lane-ish line when straight, turn the way it is
//! steered at a plausible radius, and brake to a stop.

use ocirl_sim::{Action, Env, EnvConfig};

#[test]
fn test_drive_on_town1() {
    let mut cfg = EnvConfig::default();
    cfg.episode.time_limit_s = Some(60.0);
    let mut env = Env::new(cfg).unwrap();
    env.reset(3);
    let spec = env.vehicle_spec().clone();
    let dt = env.control_dt();
    let start = env.pose();

    // 1. Constant half throttle, straight, for 4 s.
    let mut speeds = Vec::new();
    for _ in 0..80 {
        let s = env.step(Action::new(0.0, 0.5)).unwrap();
        assert!(!s.terminated, "{:?}", s.info.end);
        speeds.push(s.info.measurements.speed);
    }
    assert!(
        speeds.windows(2).all(|w| w[1] >= w[0] - 1e-3),
        "speeds up monotonically"
    );
    let v = env.speed();
    assert!(
        (4.0..12.0).contains(&v),
        "after 4 s at half throttle: {v} m/s"
    );
    let moved = ((env.pose().x - start.x).powi(2) + (env.pose().y - start.y).powi(2)).sqrt();
    assert!(
        (moved - speeds.iter().sum::<f64>() * dt).abs() < 1.0,
        "distance matches speed"
    );
    assert!(
        (env.yaw() - start.yaw).abs() < 0.02,
        "straight means straight"
    );
    assert!(env.measurements().lateral_offset.abs() < 0.3);

    // 2. Slow down, then steer half left at a crawl: the heading turns left.
    while env.speed() > 3.0 {
        env.step(Action::new(0.0, -0.5)).unwrap();
    }
    let yaw0 = env.yaw();
    let mut path = Vec::new();
    for _ in 0..20 {
        let v = env.speed();
        let s = env
            .step(Action::new(0.5, (0.5 * (3.0 - v)) as f32))
            .unwrap();
        if s.terminated {
            break;
        }
        path.push((env.speed(), env.yaw_rate()));
    }
    let turned = env.yaw() - yaw0;
    assert!(turned > 0.2, "steering left turns left ({turned} rad)");
    // Kinematic check: yaw rate ≈ v tan(δ) / L once the steering has slewed in.
    let (v, r) = *path.last().unwrap();
    let delta = env.steering_angle();
    let expect = v * delta.tan() / spec.wheelbase();
    assert!(
        (r / expect - 1.0).abs() < 0.3,
        "yaw rate {r} vs bicycle {expect}"
    );

    // 3. Full brake: it stops and stays stopped.
    for _ in 0..60 {
        env.step(Action::new(0.0, -1.0)).unwrap();
    }
    assert!(env.speed().abs() < 0.05);
    let m = env.measurements();
    assert!(m.speed.abs() < 0.05 && !m.collision);
}
