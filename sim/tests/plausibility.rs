//! Does the car drive like a car? Flat ground, no town: the world alone.
//!
//! `OCIRL_TEST_SUBSTEPS=N` runs them with N physics sub-steps instead of the default (all
//! pass with 1, 2 and 4; `--nocapture` prints the measured figures).

use ocirl_sim::{Pose2, PropBox, StaticScene, World, WorldConfig};
use ocirl_vehicles::VehicleSpec;

const DT: f64 = 0.05;

fn open_ground() -> StaticScene {
    StaticScene {
        bounds: ([-1000.0, -1000.0], [1000.0, 1000.0]),
        ..StaticScene::default()
    }
}

/// A start pose that is deliberately not axis-aligned (`START_YAW_TILT`; `sim/README.md`,
/// "Episodes").
fn start() -> Pose2 {
    Pose2 {
        x: 0.013,
        y: 0.007,
        yaw: 0.0021,
    }
}

fn world_config() -> WorldConfig {
    let mut c = WorldConfig::default();
    if let Ok(n) = std::env::var("OCIRL_TEST_SUBSTEPS") {
        c.substeps = n.parse().expect("OCIRL_TEST_SUBSTEPS is a number");
    }
    c
}

fn world(spec: &VehicleSpec, scene: &StaticScene) -> World {
    World::new(spec, scene, &world_config(), start()).unwrap()
}

fn settle(w: &mut World) {
    for _ in 0..20 {
        w.step(0.0, 0.0);
    }
}

fn time_to(w: &mut World, kmh: f64) -> f64 {
    let mut t = 0.0;
    while w.forward_speed() * 3.6 < kmh {
        w.step(0.0, 1.0);
        t += DT;
        assert!(t < 60.0, "never reached {kmh} km/h");
    }
    t
}

#[test]
fn at_rest_the_car_stays_put() {
    let mut w = world(&VehicleSpec::default(), &open_ground());
    settle(&mut w);
    let p0 = w.pose();
    let z0 = w.pose3().translation.z;
    for _ in 0..200 {
        w.step(0.0, 0.0);
    }
    let p1 = w.pose();
    let moved = ((p1.x - p0.x).powi(2) + (p1.y - p0.y).powi(2)).sqrt();
    assert!(moved < 0.01, "drifted {moved} m in 10 s");
    assert!((p1.yaw - p0.yaw).abs() < 1e-3);
    let z1 = w.pose3().translation.z;
    assert!((z1 - z0).abs() < 0.01, "still bouncing: {z0} -> {z1}");
    // Settled on its suspension: the chassis box's bottom clears the ground.
    let spec = VehicleSpec::default();
    let bottom = f64::from(z1) + spec.chassis.box_center[2] - spec.chassis.half_extents[2];
    assert!(bottom > 0.05 && bottom < 0.3, "ground clearance {bottom} m");
}

#[test]
fn full_throttle_reaches_50_kmh_like_a_real_sedan() {
    let mut w = world(&VehicleSpec::default(), &open_ground());
    settle(&mut w);
    let t = time_to(&mut w, 50.0);
    // A mid-size sedan does 0-50 km/h in about 4 s; within a factor of two.
    eprintln!("sedan 0-50 km/h: {t:.2} s");
    assert!((2.0..=8.0).contains(&t), "0-50 km/h in {t} s");
    // And it keeps a straight line.
    assert!(w.pose().y.abs() < 0.5 && w.pose().yaw.abs() < 0.02);
}

#[test]
fn full_brake_stops_it_and_coasting_slows_it() {
    let mut w = world(&VehicleSpec::default(), &open_ground());
    settle(&mut w);
    time_to(&mut w, 50.0);
    let x0 = w.pose().x;
    let mut t = 0.0;
    while w.forward_speed() > 0.05 {
        w.step(0.0, -1.0);
        t += DT;
        assert!(t < 10.0, "still moving at {} m/s", w.forward_speed());
    }
    let distance = w.pose().x - x0;
    eprintln!("sedan 50-0 km/h: {t:.2} s, {distance:.1} m");
    // Real cars: about 12-15 m from 50 km/h.
    assert!(
        (7.0..=30.0).contains(&distance),
        "braking distance {distance} m"
    );
    for _ in 0..40 {
        w.step(0.0, -1.0);
    }
    assert!(w.forward_speed().abs() < 0.05, "does not stay stopped");

    // Coasting: drag and rolling resistance slow the car down.
    let mut w = world(&VehicleSpec::default(), &open_ground());
    settle(&mut w);
    time_to(&mut w, 50.0);
    let v0 = w.forward_speed();
    for _ in 0..200 {
        w.step(0.0, 0.0);
    }
    let v1 = w.forward_speed();
    eprintln!("sedan coasting 10 s: {v0:.2} -> {v1:.2} m/s");
    assert!(v1 < v0 - 1.0 && v1 > 0.0, "coasting {v0} -> {v1}");
}

/// Drives at full lock at a low, steady speed and fits a circle to the centre-of-mass path.
fn turning_radius(spec: &VehicleSpec) -> f64 {
    let mut w = world(spec, &open_ground());
    settle(&mut w);
    let target = 3.0; // m/s
    let mut pts = Vec::new();
    for i in 0..600 {
        let v = w.forward_speed();
        let throttle = (0.5 * (target - v)).clamp(-1.0, 1.0);
        w.step(1.0, throttle);
        if i >= 300 {
            let p = w.pose3();
            let com = p.transform_point(rapier3d::prelude::Vector::new(
                spec.chassis.center_of_mass[0] as f32,
                0.0,
                0.0,
            ));
            pts.push([f64::from(com.x), f64::from(com.y)]);
        }
    }
    // Circle through the centroid: radius = mean distance to the centroid of a full circle's
    // worth of points (at 3 m/s a ~5 m circle takes ~10 s, we sample 15 s).
    let n = pts.len() as f64;
    let cx = pts.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = pts.iter().map(|p| p[1]).sum::<f64>() / n;
    pts.iter()
        .map(|p| ((p[0] - cx).powi(2) + (p[1] - cy).powi(2)).sqrt())
        .sum::<f64>()
        / n
}

#[test]
fn full_lock_circle_matches_the_steering_limit() {
    for name in ["sedan", "van"] {
        let spec = VehicleSpec::builtin(name).unwrap();
        let r = turning_radius(&spec);
        let expect = spec.min_turning_radius();
        eprintln!("{name}: full-lock radius {r:.2} m, bicycle model {expect:.2} m");
        assert!(
            (r / expect - 1.0).abs() < 0.2,
            "{name}: radius {r} vs {expect}"
        );
    }
}

#[test]
fn the_van_is_slower_and_turns_wider() {
    let sedan = VehicleSpec::default();
    let van = VehicleSpec::builtin("van").unwrap();
    let mut ws = world(&sedan, &open_ground());
    let mut wv = world(&van, &open_ground());
    settle(&mut ws);
    settle(&mut wv);
    let ts = time_to(&mut ws, 50.0);
    let tv = time_to(&mut wv, 50.0);
    eprintln!("0-50 km/h: sedan {ts:.2} s, van {tv:.2} s");
    assert!(tv > 1.3 * ts);
}

/// Drives at full throttle from `x = -runway` towards a wall whose near face is at `x = 0`
/// (a curb or a building of height `wall_height`) and returns the largest x any corner of the
/// chassis box reached below the wall's top (a car flying over a curb after a crash is not
/// passing through it), and the speed at impact. It watches until half a second after the
/// impact: an episode ends at such a (blocking) collision, and what matters is that the
/// chassis does not tunnel through the wall.
fn crash(scene: &StaticScene, wall_height: f64, runway: f64, yaw: f64) -> (f64, f64) {
    let spec = VehicleSpec::default();
    let start = Pose2 {
        x: -runway,
        y: 0.011 - runway * yaw.tan(),
        yaw,
    };
    let mut w = World::new(&spec, scene, &world_config(), start).unwrap();
    let c = &spec.chassis;
    let mut deepest = f64::MIN;
    let mut impact_speed = 0.0;
    let mut after_impact = 0;
    for _ in 0..2000 {
        let before = w.forward_speed();
        let report = w.step(0.0, 1.0);
        if report.any() && impact_speed == 0.0 {
            impact_speed = before;
        }
        let pose = w.pose3();
        for corner in 0..8 {
            let sign = |bit: u32| if corner & (1 << bit) == 0 { -1.0 } else { 1.0 };
            let local = rapier3d::prelude::Vector::new(
                (c.box_center[0] + sign(0) * c.half_extents[0]) as f32,
                (c.box_center[1] + sign(1) * c.half_extents[1]) as f32,
                (c.box_center[2] + sign(2) * c.half_extents[2]) as f32,
            );
            let p = pose.transform_point(local);
            if f64::from(p.z) < wall_height {
                deepest = deepest.max(f64::from(p.x));
            }
        }
        if impact_speed != 0.0 {
            after_impact += 1;
            if after_impact == 10 {
                break;
            }
        }
    }
    (deepest, impact_speed)
}

#[test]
fn the_car_cannot_pass_through_a_curb_or_a_building() {
    let curb_wall = StaticScene {
        curbs: vec![[[0.0, -50.0], [0.0, 50.0]]],
        bounds: ([-1500.0, -300.0], [100.0, 100.0]),
        ..StaticScene::default()
    };
    // The curb's near face is at x = -0.1.
    let building = StaticScene {
        props: vec![PropBox {
            center: [5.0, 0.0],
            half_extents: [5.0, 20.0],
            yaw: 0.0,
            height: 10.0,
        }],
        bounds: ([-1500.0, -300.0], [100.0, 100.0]),
        ..StaticScene::default()
    };
    // Head-on from a long runway (close to top speed), and at a shallow angle.
    let curb_height = WorldConfig::default().curb_height;
    for (what, scene, height) in [
        ("curb", &curb_wall, curb_height),
        ("building", &building, 10.0),
    ] {
        for (runway, yaw) in [(1200.0, 0.0013), (400.0, 0.5), (60.0, 0.0)] {
            let (front, v) = crash(scene, height, runway, yaw);
            eprintln!(
                "{what}: runway {runway} m, yaw {yaw}: impact at {v:.1} m/s, front reached x = {front:.2}"
            );
            assert!(v > 5.0, "{what}: no impact recorded");
            // The curb is 0.2 m thick, centred on x = 0; the building starts at x = 0.
            assert!(front < 0.5, "{what}: passed to x = {front} at {v} m/s");
        }
    }
}
