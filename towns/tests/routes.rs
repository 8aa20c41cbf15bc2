//! Routes: A* against a plain Dijkstra, the sampler's determinism and kinds, route queries.

use std::collections::BinaryHeap;

use ocirl_towns::{Command, LaneId, LanePos, RouteKind, Town, Turn};

/// Shortest drive from the end of `from` to the start of `to` by a plain Dijkstra.
fn dijkstra(town: &Town, from: LaneId, to: LaneId) -> f64 {
    #[derive(PartialEq)]
    struct N(f64, u32);
    impl Eq for N {}
    impl Ord for N {
        fn cmp(&self, o: &Self) -> std::cmp::Ordering {
            o.0.total_cmp(&self.0)
        }
    }
    impl PartialOrd for N {
        fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
            Some(self.cmp(o))
        }
    }
    let mut best = vec![f64::INFINITY; town.lanes().len()];
    let mut heap = BinaryHeap::new();
    for s in &town.lane(from).successors {
        best[s.0 as usize] = 0.0;
        heap.push(N(0.0, s.0));
    }
    while let Some(N(d, l)) = heap.pop() {
        if d > best[l as usize] {
            continue;
        }
        if l == to.0 {
            return d;
        }
        let lane = town.lane(LaneId(l));
        for s in &lane.successors {
            let nd = d + lane.length();
            if nd < best[s.0 as usize] {
                best[s.0 as usize] = nd;
                heap.push(N(nd, s.0));
            }
        }
    }
    f64::INFINITY
}

#[test]
fn a_star_finds_shortest_routes() {
    let town = Town::preset("town2").unwrap();
    let n = town.lanes().len() as u32;
    for k in 0..60u32 {
        let a = LaneId((k * 7) % n);
        let b = LaneId((k * 13 + 5) % n);
        let from = LanePos { lane: a, s: 1.0 };
        let to = LanePos { lane: b, s: 1.0 };
        let r = town.route(from, to).unwrap();
        assert_eq!(r.lanes[0], a);
        assert_eq!(*r.lanes.last().unwrap(), b);
        for w in r.lanes.windows(2) {
            assert!(town.lane(w[0]).successors.contains(&w[1]));
        }
        if a != b || to.s < from.s {
            let expect = town.lane(a).length() - 1.0 + dijkstra(&town, a, b) + 1.0;
            if a != b {
                assert!(
                    (r.length() - expect).abs() < 1e-6,
                    "{a:?}->{b:?}: {} vs {expect}",
                    r.length()
                );
            }
        }
    }
    // Behind on the same lane: the route loops round.
    let lane = town.lanes()[0].id;
    let r = town
        .route(LanePos { lane, s: 20.0 }, LanePos { lane, s: 10.0 })
        .unwrap();
    assert!(r.lanes.len() > 2 && r.lanes[0] == lane && *r.lanes.last().unwrap() == lane);
    // Ahead on the same lane: one lane.
    let r = town
        .route(LanePos { lane, s: 10.0 }, LanePos { lane, s: 20.0 })
        .unwrap();
    assert_eq!(r.lanes, vec![lane]);
    assert!((r.length() - 10.0).abs() < 1e-9);
    assert!(
        town.route(
            LanePos {
                lane: LaneId(9999),
                s: 0.0
            },
            LanePos { lane, s: 0.0 }
        )
        .is_none()
    );
}

#[test]
fn sampled_routes_are_deterministic_and_of_their_kind() {
    for name in ["town1", "town2"] {
        let town = Town::preset(name).unwrap();
        for kind in [
            RouteKind::Straight,
            RouteKind::OneTurn,
            RouteKind::Navigation,
        ] {
            let mut distinct = std::collections::HashSet::new();
            for seed in 0..25u64 {
                let min = if kind == RouteKind::Straight {
                    120.0
                } else {
                    250.0
                };
                let r = town.sample_route(kind, min, seed).unwrap();
                let again = town.sample_route(kind, min, seed).unwrap();
                assert_eq!(r, again, "{name} {kind:?} {seed}");
                assert!(r.length() >= min, "{name} {kind:?} {seed}: {}", r.length());
                assert_eq!(r.kind, kind);
                match kind {
                    RouteKind::Straight => assert_eq!(r.turns(), 0),
                    RouteKind::OneTurn => assert_eq!(r.turns(), 1),
                    RouteKind::Navigation => assert!(r.turns() >= 2),
                }
                assert!(!town.lane(r.goal.lane).is_connection());
                assert!(!town.lane(r.start.lane).is_connection());
                for w in r.lanes.windows(2) {
                    assert!(town.lane(w[0]).successors.contains(&w[1]));
                }
                // The path is continuous.
                for w in r.path().points().windows(2) {
                    assert!(ocirl_towns::geom::dist(w[0], w[1]) < 5.01);
                }
                distinct.insert(format!("{:?}", r.lanes));
            }
            assert!(
                distinct.len() > 5,
                "{name} {kind:?}: only {} distinct routes",
                distinct.len()
            );
        }
    }
}

#[test]
fn route_projection_and_commands() {
    let town = Town::preset("town1").unwrap();
    let r = town.sample_route(RouteKind::Navigation, 400.0, 3).unwrap();
    let path = r.path();
    let mut hint = None;
    let mut s = 0.0;
    while s < r.length() {
        let p = path.point_at(s);
        let q = r.project(p, hint);
        assert!(q.distance < 1e-6, "{s}: {q:?}");
        assert!((q.s - s).abs() < 1e-6, "{s}: {q:?}");
        assert_eq!(q.lane, r.lane_at(s));
        hint = Some(q.s);
        s += 2.5;
    }
    // A point 1 m left of the path.
    let s = r.length() / 2.0;
    let h = path.heading_at(s);
    let p = path.point_at(s);
    let q = r.project([p[0] - h.sin(), p[1] + h.cos()], Some(s - 3.0));
    assert!(
        (q.lateral - 1.0).abs() < 1e-6 && (q.s - s).abs() < 1e-6,
        "{q:?}"
    );

    // Commands: the next junction's turn and the distance to it, FollowLane at the end.
    let js = r.junctions().to_vec();
    assert!(!js.is_empty());
    let (c, d) = r.next_command(0.0);
    assert_eq!(c, Command::from(js[0].turn));
    assert!((d - js[0].entry).abs() < 1e-9);
    let mid = (js[0].entry + js[0].exit) / 2.0;
    assert_eq!(r.next_command(mid), (Command::from(js[0].turn), 0.0));
    let last = js.last().unwrap();
    let (c, d) = r.next_command(last.exit + 0.1);
    assert_eq!(c, Command::FollowLane);
    assert!((d - (r.length() - last.exit - 0.1)).abs() < 1e-9);
    assert_eq!(
        r.turns(),
        js.iter().filter(|j| j.turn != Turn::Straight).count()
    );
}

#[test]
fn bad_requests_are_errors() {
    let town = Town::preset("figure8").unwrap();
    assert!(
        town.sample_route(RouteKind::Navigation, f64::NAN, 1)
            .is_err()
    );
    let e = town
        .sample_route(RouteKind::Straight, 1.0e6, 1)
        .unwrap_err();
    assert!(e.to_string().contains("no straight route"), "{e}");
}

#[test]
fn figure_eight_routes() {
    let town = Town::preset("figure8").unwrap();
    let r = town.sample_route(RouteKind::Straight, 400.0, 2).unwrap();
    // Straight on through the X-junction from one loop into the other.
    assert!(r.junctions().iter().all(|j| j.turn == Turn::Straight) && !r.junctions().is_empty());
    let r = town.sample_route(RouteKind::OneTurn, 200.0, 2).unwrap();
    assert_eq!(r.turns(), 1);
}
