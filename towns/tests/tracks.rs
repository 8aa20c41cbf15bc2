//! Race tracks (`track:N`, `[track]` layouts): generation, geometry, checks, routes, files.

use ocirl_towns::layout;
use ocirl_towns::track::{self, TrackParams};
use ocirl_towns::{Area, ErrorKind, LanePos, RouteKind, Town, TownError};

/// A hand-written circle of radius `r` through `n` points, in driving (CCW) order.
fn circle(n: usize, r: f64) -> String {
    let pts: Vec<String> = (0..n)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / n as f64;
            format!("[{:.3}, {:.3}]", r * a.cos(), r * a.sin())
        })
        .collect();
    format!(
        "format = 1\nname = \"ring\"\n\n[track]\npoints = [{}]\n",
        pts.join(", ")
    )
}

fn build(text: &str) -> Result<Town, TownError> {
    let l = layout::parse(text, "track.toml")?;
    Town::from_layout(&l)
}

fn track_error(text: &str) -> String {
    match build(text) {
        Err(TownError::Layout(e)) => {
            assert!(
                e.has(|k| matches!(k, ErrorKind::Track(_) | ErrorKind::OutOfRange { .. })),
                "{e}"
            );
            e.to_string()
        }
        Err(e) => panic!("expected a layout error, got {e}"),
        Ok(_) => panic!("expected a layout error, the track is valid"),
    }
}

#[test]
fn generated_tracks_are_deterministic_closed_one_lane_circuits() {
    let mut prints = std::collections::HashSet::new();
    for seed in 0..12u64 {
        let t = Town::from_spec(&format!("track:{seed}")).unwrap();
        let again = Town::track(&TrackParams::default(), seed).unwrap();
        assert_eq!(t.fingerprint(), again.fingerprint(), "seed {seed}");
        assert!(
            prints.insert(t.fingerprint()),
            "seed {seed} repeats a track"
        );
        assert!(t.is_circuit());
        assert!(t.junctions().is_empty());
        assert_eq!((t.roads().len(), t.lanes().len()), (1, 1));
        assert!(t.is_strongly_connected());
        assert!(t.road_edges().is_empty(), "no curbs by default");
        assert!(t.props().is_empty());
        let lane = &t.lanes()[0];
        let pts = lane.centerline.points();
        assert_eq!(pts[0], pts[pts.len() - 1], "the centreline is closed");
        let len = t.drivable_length();
        assert!((500.0..1500.0).contains(&len), "seed {seed}: {len} m");
        assert!((lane.length() - len).abs() < 1e-9);
        let shape = track::shape(&t).unwrap();
        assert!(shape.tightest_bend >= 15.0, "seed {seed}: {shape:?}");
        assert!((shape.width - 40.0 / 3.0).abs() < 1e-12);
        assert!((t.roads()[0].width() - shape.width).abs() < 1e-12);
    }
}

#[test]
fn the_track_is_the_band_between_its_edges_and_grass_beyond() {
    let t = Town::from_spec("track:3").unwrap();
    let lane = &t.lanes()[0];
    let half = 0.5 * lane.width;
    let len = lane.length();
    for k in 0..200 {
        let s = len * (k as f64 + 0.5) / 200.0;
        let p = lane.centerline.point_at(s);
        let h = lane.centerline.heading_at(s);
        let n = [-h.sin(), h.cos()];
        let at = |d: f64| [p[0] + n[0] * d, p[1] + n[1] * d];
        for d in [0.0, half - 0.2, -(half - 0.2)] {
            match t.area(at(d)) {
                Area::Lane { heading, .. } => {
                    assert!((heading - h).cos() > 0.9, "s {s}: heading {heading} vs {h}")
                }
                a => panic!("s {s}, offset {d}: {a:?}"),
            }
        }
        for d in [half + 0.5, -(half + 0.5)] {
            assert_eq!(t.area(at(d)), Area::Offroad, "s {s}, offset {d}");
        }
    }
    // The painted edges are what the lane sensor sees: two closed lines.
    let edge: f64 = t.lane_boundaries().iter().map(|s| s.length()).sum();
    assert!(edge > 1.9 * len && edge < 2.1 * len, "{edge} vs {len}");
    let (lo, hi) = t.bounds();
    assert!(hi[0] - lo[0] > 50.0 && hi[1] - lo[1] > 50.0);
}

#[test]
fn a_generated_track_written_as_a_layout_reads_back_as_the_same_town() {
    let l = track::generate_layout(&TrackParams::default(), 9).unwrap();
    let text = l.to_toml();
    assert!(text.contains("[track]"), "{text}");
    assert!(
        !text.contains("[[roads]]") && !text.contains("[defaults]"),
        "{text}"
    );
    let back = build(&text).unwrap();
    assert_eq!(
        back.fingerprint(),
        Town::from_spec("track:9").unwrap().fingerprint()
    );
    assert_eq!(back.name(), "track:9");
}

#[test]
fn curbs_on_request_are_colliders_and_lines() {
    let text = circle(24, 60.0).replace("[track]\n", "[track]\ncurbs = true\n");
    let t = build(&text).unwrap();
    assert!(!t.road_edges().is_empty());
    assert_eq!(t.road_edges().len(), t.lane_boundaries().len());
    let shape = track::shape(&t).unwrap();
    assert!(shape.curbs);
    // A Catmull-Rom spline is only tangent-continuous: its curvature jumps a little at the
    // control points, so a spline "circle" of 60 m bends at 58 to 62 m.
    assert!((shape.tightest_bend - 60.0).abs() < 3.0, "{shape:?}");
}

#[test]
fn bad_tracks_are_errors_that_say_what_and_where() {
    // A narrow notch in a rectangle: its bottom is far tighter than 15 m.
    let notch = "format = 1\nname = \"notch\"\n[track]\npoints = [[0, 0], [200, 0], [200, 100], \
                 [110, 100], [100, 20], [90, 100], [0, 100]]\n";
    let e = track_error(notch);
    assert!(
        e.contains("track.toml:3:1") && e.contains("tighter than min_curve_radius"),
        "{e}"
    );
    assert!(e.contains("(99.8, 20.1)"), "names where: {e}");
    // A stadium whose straights run 17 m apart: 13.3 m of track each leaves too little grass.
    let mut pts = Vec::new();
    for k in 0..=8 {
        let a = -std::f64::consts::FRAC_PI_2 + k as f64 * std::f64::consts::PI / 8.0;
        pts.push(format!(
            "[{:.3}, {:.3}]",
            200.0 + 8.5 * a.cos(),
            8.5 * a.sin()
        ));
    }
    for k in 0..=8 {
        let a = std::f64::consts::FRAC_PI_2 + k as f64 * std::f64::consts::PI / 8.0;
        pts.push(format!("[{:.3}, {:.3}]", 8.5 * a.cos(), 8.5 * a.sin()));
    }
    let e = track_error(&format!(
        "format = 1\nname = \"stadium\"\n[track]\nmin_curve_radius = 8\npoints = [{}]\n",
        pts.join(", ")
    ));
    assert!(
        e.contains("passes itself") && e.contains("17.1 m apart"),
        "{e}"
    );
    // The width sets the floor of the bend limit.
    let e = track_error(&notch.replace("[track]\n", "[track]\nmin_curve_radius = 3\n"));
    assert!(e.contains("min_curve_radius") && e.contains("7.66"), "{e}");
    // Too few points, coincident points.
    let e = track_error("format = 1\nname = \"x\"\n[track]\npoints = [[0, 0], [100, 0]]\n");
    assert!(e.contains("at least 3"), "{e}");
    let e = track_error(&circle(24, 60.0).replace("points = [[", "points = [[60.000, 0.000], ["));
    assert!(e.contains("less than 1 m"), "{e}");
    // A figure of eight crosses itself.
    let eight: Vec<String> = (0..32)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 32.0;
            format!("[{:.2}, {:.2}]", 150.0 * a.sin(), 80.0 * (2.0 * a).sin())
        })
        .collect();
    let e = track_error(&format!(
        "format = 1\nname = \"eight\"\n[track]\nmin_curve_radius = 8\npoints = [{}]\n",
        eight.join(", ")
    ));
    assert!(e.contains("overlaps itself"), "{e}");
    // Width out of range; a track with roads; scenery on a track.
    let e = track_error(&circle(24, 60.0).replace("[track]\n", "[track]\nwidth = 60\n"));
    assert!(e.contains("width"), "{e}");
    let with_road = format!(
        "{}\n[[junctions]]\nid = \"a\"\npos = [0, 0]\n",
        circle(24, 60.0)
    );
    let e = track_error(&with_road);
    assert!(e.contains("no junctions or roads"), "{e}");
    let e = track_error(&format!("{}\n[scenery]\nseed = 1\n", circle(24, 60.0)));
    assert!(e.contains("[scenery]"), "{e}");
    // An unknown field.
    match build(&circle(24, 60.0).replace("[track]\n", "[track]\nwidht = 9\n")) {
        Err(TownError::Layout(e)) => assert!(e.to_string().contains("widht"), "{e}"),
        r => panic!("{r:?}"),
    }
}

#[test]
fn laps_and_circuit_routes_go_round_from_any_start() {
    let t = Town::from_spec("track:5").unwrap();
    let lap_len = t.lanes()[0].length();
    for s0 in [0.0, 17.5, lap_len - 1.0, lap_len + 3.0] {
        let lap = t.lap(s0);
        assert!(
            (lap.length() - lap_len).abs() < 1e-6,
            "{s0}: {}",
            lap.length()
        );
        let start = lap.path().points()[0];
        let end = *lap.path().points().last().unwrap();
        assert!(ocirl_towns::geom::dist(start, end) < 1e-6);
        assert!(lap.junctions().is_empty());
    }
    let long = t.circuit_route(100.0, 2.5 * lap_len);
    assert!((long.length() - 2.5 * lap_len).abs() < 1e-6);
    assert_eq!(long.lanes.len(), 3);
    // The sampler works on a circuit: any kind, deterministic in the seed.
    let a = t.sample_route(RouteKind::Navigation, 300.0, 4).unwrap();
    let b = t.sample_route(RouteKind::Navigation, 300.0, 4).unwrap();
    assert_eq!(a, b);
    assert!((a.length() - 300.0).abs() < 1e-6);
    assert_ne!(
        a.start,
        t.sample_route(RouteKind::Navigation, 300.0, 5)
            .unwrap()
            .start
    );
    // A* from just past the start round to just before it.
    let lane = t.lanes()[0].id;
    let r = t
        .route(LanePos { lane, s: 50.0 }, LanePos { lane, s: 40.0 })
        .unwrap();
    assert!(
        (r.length() - (lap_len - 10.0)).abs() < 1e-6,
        "{}",
        r.length()
    );
}

#[test]
fn a_track_exports_to_opendrive_as_a_road_linked_to_itself() {
    let t = Town::from_spec("track:2").unwrap();
    let x = ocirl_towns::odr::to_xodr(&t);
    assert!(x.contains("elementType=\"road\" elementId=\"0\""), "{x}");
}

#[test]
fn bad_track_specs_and_params_are_errors() {
    let e = Town::from_spec("track:seven").unwrap_err().to_string();
    assert!(e.contains("track:7"), "{e}");
    let p = TrackParams {
        checkpoints: 2,
        ..TrackParams::default()
    };
    assert!(
        Town::track(&p, 1)
            .unwrap_err()
            .to_string()
            .contains("checkpoints")
    );
    let p = TrackParams {
        radius: f64::NAN,
        ..TrackParams::default()
    };
    assert!(
        Town::track(&p, 1)
            .unwrap_err()
            .to_string()
            .contains("radius")
    );
}

#[test]
fn sets_of_towns_expand_ranges_and_lists() {
    assert_eq!(
        Town::expand_spec("track:3..6").unwrap(),
        ["track:3", "track:4", "track:5"]
    );
    assert_eq!(
        Town::expand_spec("town1, seed:7..9,track:2").unwrap(),
        ["town1", "seed:7", "seed:8", "track:2"]
    );
    assert_eq!(Town::expand_spec("town2").unwrap(), ["town2"]);
    for bad in [
        "track:5..5",
        "track:9..2",
        "seed:1..x",
        "town1,,town2",
        "track:0..5000",
    ] {
        let e = Town::expand_spec(bad).unwrap_err().to_string();
        assert!(e.contains(bad.split(',').next().unwrap()), "{bad}: {e}");
    }
    let set = Town::set_from_spec("track:0..3").unwrap();
    assert_eq!(set.len(), 3);
    assert_eq!(
        set[1].fingerprint(),
        Town::from_spec("track:1").unwrap().fingerprint()
    );
    // Where one town is wanted, a set is an error that says so.
    let e = Town::from_spec("track:0..3").unwrap_err().to_string();
    assert!(e.contains("names several towns"), "{e}");
}
