//! Presets (lengths, junctions, fingerprints) and the generator (validity for 200 seeds,
//! determinism).

use ocirl_towns::{Area, GenParams, JunctionKind, LaneKind, PropKind, Town, TownError, Turn};

/// Checks everything a valid town promises.
fn assert_valid(t: &Town, what: &str) {
    assert!(t.is_strongly_connected(), "{what}: not strongly connected");
    for l in t.lanes() {
        assert!(
            !l.successors.is_empty() && !l.predecessors.is_empty(),
            "{what}: {:?}",
            l.id
        );
        assert!(l.length() > 0.5, "{what}: {:?} is {} m", l.id, l.length());
    }
    for (i, p) in t.props().iter().enumerate() {
        let mut probes = p.corners().to_vec();
        probes.push(p.center);
        for q in probes {
            assert!(
                !t.area(q).is_drivable(),
                "{what}: prop {i} ({:?}) on the road at {q:?}",
                p.kind
            );
        }
        if p.kind == PropKind::Building {
            assert_eq!(t.area(p.center), Area::Offroad, "{what}: building {i}");
        }
    }
    assert!(t.junctions().iter().all(|j| j.roads.len() >= 3), "{what}");
}

#[test]
fn town1_matches_carla_town01() {
    let t = Town::preset("town1").unwrap();
    let km = t.drivable_length() / 1000.0;
    assert!((2.8..=3.0).contains(&km), "{km} km");
    assert_eq!(t.junctions().len(), 13);
    assert_eq!(t.junction_count(JunctionKind::T), 12);
    assert_eq!(t.junction_count(JunctionKind::X), 1);
    assert_eq!(t.roads().len(), 20);
    assert!(
        t.props()
            .iter()
            .filter(|p| p.kind == PropKind::Building)
            .count()
            > 100
    );
    assert!(t.props().iter().any(|p| p.kind == PropKind::Pole));
    assert_eq!(
        t.props()
            .iter()
            .filter(|p| p.kind == PropKind::Wall)
            .count(),
        4
    );
    assert_valid(&t, "town1");
}

#[test]
fn town2_matches_carla_town02() {
    let t = Town::preset("town2").unwrap();
    let km = t.drivable_length() / 1000.0;
    assert!((1.35..=1.45).contains(&km), "{km} km");
    assert_eq!(t.junctions().len(), 8);
    assert_eq!(t.junction_count(JunctionKind::T), 8);
    assert_valid(&t, "town2");
}

#[test]
fn figure_eight_has_one_x_junction() {
    let t = Town::preset("figure8").unwrap();
    assert_eq!(t.junctions().len(), 1);
    assert_eq!(t.junction_count(JunctionKind::X), 1);
    assert!(t.is_strongly_connected());
    assert_eq!(t.props().len(), 3);
}

/// The presets may never change silently: a change here must be deliberate (and noted in
/// the changelog), since trained agents and results depend on these towns.
#[test]
fn preset_fingerprints_are_pinned() {
    let pinned = [
        ("town1", "bfb80c38976f3b9f"),
        ("town2", "0e7c405cefb40c15"),
        ("figure8", "15ef529ffb9697d5"),
    ];
    for (name, fp) in pinned {
        assert_eq!(Town::preset(name).unwrap().fingerprint(), fp, "{name}");
    }
}

#[test]
fn generated_towns_are_valid_for_200_seeds() {
    let params = GenParams::default();
    let target = params.target_km * 1000.0;
    let (mut t_count, mut x_count) = (0, 0);
    for seed in 0..200u64 {
        let t = Town::generate(&params, seed).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert_valid(&t, &format!("seed {seed}"));
        let len = t.drivable_length();
        assert!(
            len > 0.7 * target && len < 1.3 * target,
            "seed {seed}: {len} m"
        );
        assert!(t.junctions().len() >= 2, "seed {seed}");
        t_count += t.junction_count(JunctionKind::T);
        x_count += t.junction_count(JunctionKind::X);
    }
    // Mostly T-junctions, some crossroads.
    assert!(
        t_count > 3 * x_count && x_count > 0,
        "{t_count} T, {x_count} X"
    );
}

#[test]
fn generator_sizes_and_settings() {
    for (km, seed) in [(0.8, 1u64), (1.4, 2), (2.9, 3), (6.0, 4)] {
        let p = GenParams {
            target_km: km,
            ..GenParams::default()
        };
        let t = Town::generate(&p, seed).unwrap();
        let got = t.drivable_length() / 1000.0;
        assert!(got > 0.7 * km && got < 1.3 * km, "{km}: {got}");
        assert_valid(&t, &format!("{km} km"));
    }
    let p = GenParams {
        lanes: 2,
        lane_width: 3.0,
        sidewalk_width: 3.0,
        scenery: false,
        ..GenParams::default()
    };
    let t = Town::generate(&p, 9).unwrap();
    assert!(t.props().is_empty());
    assert!(
        t.roads()
            .iter()
            .all(|r| r.lanes_per_direction == 2 && r.lane_width == 3.0)
    );
    assert_valid(&t, "two lanes");
}

#[test]
fn generation_is_deterministic() {
    let p = GenParams::default();
    let a = Town::generate(&p, 42).unwrap();
    let b = Town::generate(&p, 42).unwrap();
    assert_eq!(a.fingerprint(), b.fingerprint());
    assert_eq!(a.layout(), b.layout());
    let c = Town::generate(&p, 43).unwrap();
    assert_ne!(a.fingerprint(), c.fingerprint());
    assert_eq!(
        Town::from_spec("seed:42").unwrap().fingerprint(),
        a.fingerprint()
    );
}

#[test]
fn bad_generator_parameters() {
    for p in [
        GenParams {
            target_km: 0.0,
            ..GenParams::default()
        },
        GenParams {
            min_block: 200.0,
            max_block: 100.0,
            ..GenParams::default()
        },
        GenParams {
            target_km: f64::NAN,
            ..GenParams::default()
        },
        GenParams {
            curve_radius: 2.0,
            ..GenParams::default()
        },
        GenParams {
            corner_radius: [8.0, 5.0],
            ..GenParams::default()
        },
        GenParams {
            corner_radius: [0.2, 5.0],
            ..GenParams::default()
        },
        GenParams {
            corner_radius: [5.0, 20.0],
            ..GenParams::default()
        },
        GenParams {
            jitter: -1.0,
            ..GenParams::default()
        },
        GenParams {
            jitter: 10.0,
            ..GenParams::default()
        },
    ] {
        assert!(
            matches!(Town::generate(&p, 1), Err(TownError::BadParams(_))),
            "{p:?}"
        );
    }
}

/// Mean radius of each left and right turn through the town's junctions: arc length over the
/// heading change of the connection's centreline.
fn turn_radii(t: &Town) -> (Vec<f64>, Vec<f64>) {
    let (mut left, mut right) = (Vec::new(), Vec::new());
    for l in t.lanes() {
        if let LaneKind::Connection { turn, .. } = l.kind {
            let c = &l.centerline;
            let mut dh = c.heading_at(c.length()) - c.heading_at(0.0);
            dh = (dh + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            match turn {
                Turn::Left => left.push(c.length() / dh.abs()),
                Turn::Right => right.push(c.length() / dh.abs()),
                Turn::Straight => {}
            }
        }
    }
    (left, right)
}

/// Degrees off the nearest multiple of 90 of each road's heading where it leaves a junction.
fn arm_skews(t: &Town) -> Vec<f64> {
    t.lanes()
        .iter()
        .filter(|l| {
            matches!(
                l.kind,
                LaneKind::Connection {
                    turn: Turn::Straight,
                    ..
                }
            )
        })
        .map(|l| {
            let h = l.centerline.heading_at(0.0).to_degrees();
            let off = h.rem_euclid(90.0);
            off.min(90.0 - off)
        })
        .collect()
}

fn spread(v: &[f64]) -> f64 {
    let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = v.iter().copied().fold(f64::INFINITY, f64::min);
    max - min
}

#[test]
fn generated_junction_geometry_varies_within_and_across_towns() {
    let (mut all_left, mut all_right, mut all_skews) = (Vec::new(), Vec::new(), Vec::new());
    for seed in 2000..2012u64 {
        let t = Town::from_spec(&format!("seed:{seed}")).unwrap();
        let (left, right) = turn_radii(&t);
        assert!(!left.is_empty() && !right.is_empty(), "seed {seed}");
        // Within one town the junctions differ.
        assert!(spread(&right) > 1.0, "seed {seed}: right radii {right:?}");
        // Drivable: no turn tighter than a car's ~5 m kerb-to-kerb radius.
        for &r in left.iter().chain(&right) {
            assert!(r > 5.5, "seed {seed}: a {r:.2} m turn");
        }
        all_left.extend(left);
        all_right.extend(right);
        all_skews.extend(arm_skews(&t));
    }
    // Across towns: radii spread over several metres (they were all ~8.0 m right and
    // ~11.65 m left), and streets meet off the right angle.
    assert!(
        spread(&all_right) > 4.0,
        "right radii spread {}",
        spread(&all_right)
    );
    assert!(
        spread(&all_left) > 4.0,
        "left radii spread {}",
        spread(&all_left)
    );
    let skewed = all_skews.iter().filter(|&&d| d > 3.0).count();
    assert!(
        skewed * 4 > all_skews.len(),
        "{skewed} of {} arms more than 3 degrees off the grid",
        all_skews.len()
    );
    // With no jitter and a fixed corner radius the generator is back to one geometry.
    let fixed = GenParams {
        corner_radius: [6.0, 6.0],
        jitter: 0.0,
        ..GenParams::default()
    };
    let (mut left, mut right) = (Vec::new(), Vec::new());
    for seed in 2000..2004u64 {
        let t = Town::generate(&fixed, seed).unwrap();
        assert!(arm_skews(&t).iter().all(|&d| d < 1e-6), "seed {seed}");
        let (l, r) = turn_radii(&t);
        left.extend(l);
        right.extend(r);
    }
    assert!(
        spread(&right) < 0.05 && spread(&left) < 0.05,
        "{right:?} {left:?}"
    );
}

#[test]
fn a_generated_layout_round_trips_through_toml_with_its_corner_radii() {
    let t = Town::from_spec("seed:2003").unwrap();
    let text = t.layout().unwrap().to_toml();
    assert!(text.contains("corner_radius"), "{text}");
    let back =
        Town::from_layout(&ocirl_towns::layout::parse(&text, "seed-2003.toml").unwrap()).unwrap();
    assert_eq!(back.fingerprint(), t.fingerprint());
}
