//! The API the simulator relies on (the queries in `towns/README.md`), on the hand-written
//! presets.

use ocirl_towns::*;

fn assert_send_sync<T: Send + Sync>() {}

#[test]
fn town_is_send_and_sync() {
    assert_send_sync::<Town>();
    assert_send_sync::<Route>();
}

#[test]
fn presets_build_and_answer_queries() {
    for name in presets::NAMES {
        let town = Town::from_spec(name).unwrap();
        assert_eq!(town.name(), *name);
        assert!(town.drivable_length() > 100.0);
        assert!(!town.road_edges().is_empty() && !town.lane_boundaries().is_empty());
        assert!(!town.sidewalk_edges().is_empty());
        // Every lane's own centerline points project onto that lane (or an overlapping one)
        // at distance ~0, and classify as drivable.
        for lane in town.lanes() {
            let mid = lane.centerline.point_at(lane.length() / 2.0);
            let p = town.nearest_lane(mid);
            assert!(p.distance < 1e-6, "{name} {:?}", lane.id);
            assert!(
                town.area(mid).is_drivable(),
                "{name} {:?} {:?}",
                lane.id,
                town.area(mid)
            );
            let own = town.project_on_lane(lane.id, mid);
            assert!(own.distance < 1e-9);
            let h = town
                .nearest_lane_with_heading(mid, lane.centerline.heading_at(lane.length() / 2.0));
            assert!(h.distance < 1e-6);
        }
        let r = town.sample_route(RouteKind::OneTurn, 80.0, 1).unwrap();
        assert!(r.length() >= 80.0);
        assert_eq!(r.turns(), 1);
    }
}
