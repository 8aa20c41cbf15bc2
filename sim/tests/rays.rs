//! The grid ray caster agrees with parry's TriMesh ray cast on a real town.

use ocirl_sim::{RayBackend, RayFan, RayScene, RaySensor};
use ocirl_towns::Town;

#[test]
fn grid_and_parry_casters_agree_on_town1() {
    let town = Town::from_spec("town1").unwrap();
    let grid = RayScene::from_town(&town);
    let parry = grid.clone().with_backend(RayBackend::Parry);
    let fan = RayFan {
        count: 16,
        fov_deg: 360.0,
        range: 40.0,
    };
    let angles = fan.angles();
    let (mut a, mut b) = ([0f32; 16], [0f32; 16]);
    let mut hits = 0;
    for i in 0..400 {
        let lane = &town.lanes()[i % town.lanes().len()];
        let p = lane.centerline.point_at((i as f64 * 0.77) % lane.length());
        // Include exactly axis-aligned headings.
        let yaw = if i % 3 == 0 { 0.0 } else { i as f64 * 0.1234 };
        for sensor in [RaySensor::Lane, RaySensor::Obstacle] {
            grid.cast(sensor, p, yaw, &fan, &angles, &mut a);
            parry.cast(sensor, p, yaw, &fan, &angles, &mut b);
            for k in 0..16 {
                assert!(
                    (a[k] - b[k]).abs() < 1e-3,
                    "{sensor:?} at {p:?} yaw {yaw} ray {k}: grid {} parry {}",
                    a[k],
                    b[k]
                );
                hits += usize::from(a[k] < 1.0);
            }
        }
    }
    assert!(hits > 4000, "only {hits} hits");
}
