//! Lane and area queries against analytic cases: a straight road and a circular arc.

mod common;

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use ocirl_towns::geom::wrap_angle;
use ocirl_towns::{Area, LaneKind, Town, layout};

fn theta() -> Town {
    Town::from_layout(&layout::parse(common::THETA, "theta.toml").unwrap()).unwrap()
}

fn road_lane(town: &Town, road: &str, forward: bool) -> ocirl_towns::LaneId {
    let r = town.roads().iter().find(|r| r.name == road).unwrap();
    if forward {
        r.forward_lanes[0]
    } else {
        r.backward_lanes[0]
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn straight_road() {
    let t = theta();
    // Junction radius: half width 3.5 + corner radius 6.
    let j = &t.junctions()[0];
    assert!(close(j.radius, 9.5, 1e-9));
    let fwd = road_lane(&t, "straight", true);
    let bwd = road_lane(&t, "straight", false);
    let lane = t.lane(fwd);
    assert_eq!(lane.centerline.points()[0], [9.5, -1.75]);
    assert!(close(lane.length(), 181.0, 1e-9));

    let p = t.nearest_lane([100.0, -1.25]);
    assert_eq!(p.lane, fwd);
    assert!(close(p.s, 90.5, 1e-9) && close(p.lateral, 0.5, 1e-9));
    assert!(close(p.heading, 0.0, 1e-12) && close(p.distance, 0.5, 1e-9));
    assert_eq!(p.point, [100.0, -1.75]);

    let p = t.nearest_lane([120.0, 1.0]);
    assert_eq!(p.lane, bwd);
    assert!(close(p.s, 70.5, 1e-9), "{p:?}");
    // Driving west, the left is south: the point is 0.75 m left of the lane.
    assert!(close(p.lateral, 0.75, 1e-9) && close(p.heading.abs(), PI, 1e-12));

    // Asking for the eastbound lane from the westbound side.
    let p = t.nearest_lane_with_heading([120.0, 1.0], 0.1);
    assert_eq!(p.lane, fwd);
    assert!(close(p.lateral, 2.75, 1e-9));
    let p = t.project_on_lane(bwd, [120.0, -1.75]);
    assert!(close(p.lateral, 3.5, 1e-9));

    // Area: lanes, sidewalks, off-road, junction.
    assert!(
        matches!(t.area([100.0, -1.0]), Area::Lane { lane, heading } if lane == fwd && heading == 0.0)
    );
    assert!(matches!(t.area([100.0, 3.0]), Area::Lane { lane, .. } if lane == bwd));
    assert_eq!(t.area([100.0, -4.5]), Area::Sidewalk);
    assert_eq!(t.area([100.0, 5.0]), Area::Sidewalk);
    assert_eq!(t.area([100.0, -8.0]), Area::Offroad);
    assert_eq!(t.area([100.0, 40.0]), Area::Offroad);
    assert_eq!(t.area([0.0, 0.0]), Area::Junction(t.junctions()[0].id));
    // The T's flat side runs along x = -3.5, its sidewalk to x = -5.5.
    assert_eq!(t.area([-3.0, 2.0]), Area::Junction(t.junctions()[0].id));
    assert_eq!(t.area([-5.0, 0.0]), Area::Sidewalk);
    assert_eq!(t.area([-6.0, 0.0]), Area::Offroad);

    // Curbs along y = +-3.5, a painted centre line along y = 0.
    let on = |y: f64| {
        t.road_edges()
            .iter()
            .any(|s| s.a[1] == y && s.b[1] == y && s.a[0] <= 100.0 && s.b[0] >= 100.0)
    };
    assert!(on(-3.5) && on(3.5));
    assert!(
        t.lane_boundaries()
            .iter()
            .any(|s| s.a[1] == 0.0 && s.b[1] == 0.0 && s.a[0] <= 100.0 && s.b[0] >= 100.0)
    );
    assert!(
        t.sidewalk_edges()
            .iter()
            .any(|s| s.a[1] == -5.5 && s.a[0] <= 100.0 && s.b[0] >= 100.0)
    );
}

#[test]
fn circular_arc() {
    let t = theta();
    // The north road bends right at (0, 100) with a 30 m arc centred on (30, 70): the
    // northbound-then-eastbound lane runs on its inside at radius 28.25.
    let fwd = road_lane(&t, "north", true);
    let bwd = road_lane(&t, "north", false);
    let c = [30.0, 70.0];
    for (deg, r) in [
        (135.0f64, 29.0),
        (160.0, 27.5),
        (100.0, 28.25),
        (170.0, 30.5),
    ] {
        let a = deg.to_radians();
        let p = [c[0] + r * a.cos(), c[1] + r * a.sin()];
        let q = t.nearest_lane(p);
        if r < 30.0 {
            assert_eq!(q.lane, fwd, "{deg} {r}");
            // Clockwise travel: heading is the radial angle minus 90 degrees; left is outward.
            assert!(
                close(wrap_angle(q.heading - (a - FRAC_PI_2)), 0.0, 0.02),
                "{deg}: {q:?}"
            );
            assert!(close(q.lateral, r - 28.25, 0.01), "{deg}: {q:?}");
            // Distance along: 60.5 m of straight from the mouth (y = 9.5 to 70), then the arc.
            let s = 60.5 + (PI - a) * 28.25;
            assert!(close(q.s, s, 0.02), "{deg}: {} vs {s}", q.s);
            assert!(matches!(t.area(p), Area::Lane { lane, .. } if lane == fwd));
        } else {
            assert_eq!(q.lane, bwd, "{deg} {r}");
            assert!(
                close(wrap_angle(q.heading - (a + FRAC_PI_2)), 0.0, 0.02),
                "{deg}: {q:?}"
            );
            // Counter-clockwise at radius 31.75: left is inward.
            assert!(close(q.lateral, 31.75 - r, 0.01), "{deg}: {q:?}");
        }
    }
    // Sidewalk outside the arc (radius 33.5 to 35.5), off-road beyond.
    let a = 3.0 * FRAC_PI_4;
    let at = |r: f64| [c[0] + r * a.cos(), c[1] + r * a.sin()];
    assert_eq!(t.area(at(34.5)), Area::Sidewalk);
    assert_eq!(t.area(at(25.5)), Area::Sidewalk);
    assert_eq!(t.area(at(37.0)), Area::Offroad);
    assert_eq!(t.area(at(20.0)), Area::Offroad);
}

#[test]
fn junction_connections_are_smooth_and_typed() {
    let t = theta();
    for lane in t.lanes() {
        let LaneKind::Connection { .. } = lane.kind else {
            continue;
        };
        let pred = t.lane(lane.predecessors[0]);
        let succ = t.lane(lane.successors[0]);
        // Connections join their neighbours without gaps or kinks.
        let pts = lane.centerline.points();
        assert_eq!(pts[0], *pred.centerline.points().last().unwrap());
        assert_eq!(*pts.last().unwrap(), succ.centerline.points()[0]);
        let h0 = lane.centerline.heading_at(0.0);
        let h1 = pred.centerline.heading_at(pred.length());
        assert!(ocirl_towns::geom::wrap_angle(h0 - h1).abs() < 0.1);
        for w in pts.windows(3) {
            let a = ocirl_towns::geom::heading_of(ocirl_towns::geom::sub(w[1], w[0]));
            let b = ocirl_towns::geom::heading_of(ocirl_towns::geom::sub(w[2], w[1]));
            assert!(
                ocirl_towns::geom::wrap_angle(b - a).abs() < 0.2,
                "kink in {:?}",
                lane.id
            );
        }
    }
    // At a T-junction the stem has a left and a right turn, the through road one turn and
    // one straight: 6 connections.
    for j in t.junctions() {
        assert_eq!(j.connections.len(), 6);
        let straight = j
            .connections
            .iter()
            .filter(|c| {
                matches!(
                    t.lane(**c).kind,
                    LaneKind::Connection {
                        turn: ocirl_towns::Turn::Straight,
                        ..
                    }
                )
            })
            .count();
        assert_eq!(straight, 2);
    }
}

#[test]
fn every_surface_patch_matches_area() {
    let t = Town::preset("town2").unwrap();
    for patch in t.surface() {
        let n = patch.polygon.len() as f64;
        let c = patch
            .polygon
            .iter()
            .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
        let got = t.area(c);
        match patch.area {
            Area::Sidewalk => assert!(got == Area::Sidewalk || got.is_drivable()),
            _ => assert!(got.is_drivable(), "{:?} at {c:?}", patch.area),
        }
    }
}

#[test]
fn multi_lane_roads() {
    let text = common::THETA.replace("id = \"straight\"", "id = \"straight\"\nlanes = 2");
    let t = Town::from_layout(&layout::parse(&text, "x.toml").unwrap()).unwrap();
    assert!(t.is_strongly_connected());
    let r = t.roads().iter().find(|r| r.name == "straight").unwrap();
    assert_eq!((r.forward_lanes.len(), r.backward_lanes.len()), (2, 2));
    // Outer eastbound lane at y = -5.25, inner at -1.75; a dashed line between them.
    let p = t.nearest_lane([100.0, -5.0]);
    assert_eq!(p.lane, r.forward_lanes[1]);
    assert!(close(p.lateral, 0.25, 1e-9));
    assert!(
        t.lane_boundaries()
            .iter()
            .any(|s| s.a[1] == -3.5 && s.a[0] <= 100.0 && s.b[0] >= 100.0)
    );
    assert_eq!(t.area([100.0, -8.0]), Area::Sidewalk);
    for l in t.lanes() {
        assert!(
            !l.successors.is_empty() && !l.predecessors.is_empty(),
            "{:?}",
            l.id
        );
    }
}
