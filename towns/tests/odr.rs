//! OpenDRIVE import: CARLA's towns against their published figures, errors with positions,
//! and mangled files that must give errors, never panics.

use ocirl_towns::{ErrorKind, JunctionKind, Town, TownError};

const RING: &str = include_str!("data/ring.xodr");

fn import(text: &str) -> Result<Town, TownError> {
    ocirl_towns::odr::parse(text, "test.xodr", "test")
}

/// The error lines of an import that must fail.
fn errors(text: &str) -> Vec<String> {
    match import(text) {
        Ok(_) => panic!("import succeeded"),
        Err(TownError::OpenDrive(e)) => e.diagnostics.iter().map(|d| d.to_string()).collect(),
        Err(e) => panic!("not an OpenDRIVE error: {e}"),
    }
}

#[test]
fn carla_towns_match_their_published_figures() {
    // CARLA's documentation: Town01 2.9 km of road, Town02 1.4 km; the .xodr files hold 12
    // and 8 junctions, all T-junctions.
    for (spec, km, junctions, road_lanes) in
        [("carla:Town01", 2.9, 12, 36), ("carla:Town02", 1.4, 8, 24)]
    {
        let t0 = std::time::Instant::now();
        let town = Town::from_spec(spec).unwrap();
        let took = t0.elapsed().as_secs_f64();
        assert!(took < 1.0, "{spec}: import took {took:.2} s");
        assert!(town.is_strongly_connected(), "{spec}");
        let d = town.drivable_length() / 1000.0;
        assert!((d - km).abs() / km < 0.10, "{spec}: {d:.3} km vs {km} km");
        assert_eq!(town.junctions().len(), junctions, "{spec}");
        assert_eq!(town.junction_count(JunctionKind::T), junctions, "{spec}");
        let roads = town.lanes().iter().filter(|l| !l.is_connection()).count();
        assert_eq!(roads, road_lanes, "{spec}");
        // Every T-junction: 6 movements, one lane each.
        for j in town.junctions() {
            assert_eq!(j.connections.len(), 6, "{spec} junction {}", j.name);
            assert!(j.boundary.len() >= 6, "{spec} junction {}", j.name);
        }
        assert!(town.layout().is_none());
        // CARLA's roads: one lane each way, from one junction to another.
        for r in town.roads() {
            assert_eq!(
                (r.forward_lanes.len(), r.backward_lanes.len()),
                (1, 1),
                "{}",
                r.name
            );
            assert_eq!(r.lanes_per_direction, 1);
            let f = town.lane(r.forward_lanes[0]);
            let start = f.centerline.points()[0];
            let from =
                town.junctions()[r.from.expect("a town road has junctions").0 as usize].center;
            let to = town.junctions()[r.to.expect("a town road has junctions").0 as usize].center;
            let end = *f.centerline.points().last().unwrap();
            assert!(
                ocirl_towns::geom::dist(start, from) < ocirl_towns::geom::dist(start, to)
                    || ocirl_towns::geom::dist(end, to) < ocirl_towns::geom::dist(end, from),
                "{}: forward lanes drive from `from` to `to`",
                r.name
            );
        }
        // Lanes are about CARLA's 4 m wide; sidewalks, curbs and lines exist.
        for l in town.lanes() {
            assert!(
                (l.width - 4.0).abs() < 0.5,
                "{spec}: lane width {}",
                l.width
            );
        }
        assert!(!town.road_edges().is_empty() && !town.sidewalk_edges().is_empty());
        assert!(!town.lane_boundaries().is_empty());
        // The automatic scenery: buildings, poles and walls, none on the drivable surface.
        assert!(
            town.props().len() > 50,
            "{spec}: {} props",
            town.props().len()
        );
        for p in town.props() {
            for c in p.corners().iter().chain([&p.center]) {
                assert!(!town.area(*c).is_drivable(), "{spec}: {p:?} on the road");
            }
        }
        // Deterministic.
        assert_eq!(
            Town::from_spec(spec).unwrap().fingerprint(),
            town.fingerprint()
        );
    }
}

/// CARLA's towns as imported may never change silently (trained agents and results depend
/// on them): a change here must be deliberate.
#[test]
fn carla_fingerprints_are_pinned() {
    for (spec, fp) in [
        ("carla:Town01", "f9c2ac1212f36f08"),
        ("carla:Town02", "804336b1feb32f84"),
    ] {
        assert_eq!(Town::from_spec(spec).unwrap().fingerprint(), fp, "{spec}");
    }
}

#[test]
fn carla_town_areas_and_routes() {
    let town = Town::from_spec("carla:Town01").unwrap();
    // Lane centres are on their lane, junction connection midpoints in their junction.
    for l in town.lanes() {
        let mid = l.centerline.point_at(l.length() / 2.0);
        match l.kind {
            ocirl_towns::LaneKind::Road { .. } => match town.area(mid) {
                ocirl_towns::Area::Lane { lane, heading } => {
                    assert_eq!(lane, l.id);
                    let h = l.centerline.heading_at(l.length() / 2.0);
                    assert!(ocirl_towns::geom::wrap_angle(heading - h).abs() < 0.2);
                }
                other => panic!("lane {} centre is {other:?}", l.id.0),
            },
            ocirl_towns::LaneKind::Connection { junction, .. } => {
                assert_eq!(town.area(mid), ocirl_towns::Area::Junction(junction));
            }
        }
    }
    for kind in [
        ocirl_towns::RouteKind::Straight,
        ocirl_towns::RouteKind::OneTurn,
        ocirl_towns::RouteKind::Navigation,
    ] {
        for seed in 0..5 {
            let r = town.sample_route(kind, 200.0, seed).unwrap();
            assert!(r.length() >= 200.0);
        }
    }
}

#[test]
fn a_file_imports_through_from_spec_and_from_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ring.xodr");
    std::fs::write(&path, RING).unwrap();
    let a = Town::from_spec(path.to_str().unwrap()).unwrap();
    let b = Town::from_file(&path).unwrap();
    assert_eq!(a.fingerprint(), b.fingerprint());
    assert_eq!(a.name(), "ring");
    assert_eq!(a.junctions().len(), 1);
    assert_eq!(a.lanes().len(), 2);
    assert!(a.is_strongly_connected());
    // The ring of radius 50 m: the road plus its junction, about 2 pi 50 m.
    assert!(
        (a.drivable_length() - 314.16).abs() < 10.0,
        "{}",
        a.drivable_length()
    );
}

#[test]
fn malformed_files_name_file_line_and_column() {
    let cases: Vec<(String, &str, &str)> = vec![
        (
            "<OpenDRIVE><road".to_string(),
            "test.xodr:1:",
            "not well-formed XML",
        ),
        ("just text".to_string(), "test.xodr:1:", "XML"),
        (
            "<OpenDRIVE></OpenDRIVE>".to_string(),
            "test.xodr:1:1:",
            "no <road>",
        ),
        ("<Other/>".to_string(), "test.xodr:1:1:", "not <OpenDRIVE>"),
        (
            RING.replace(" length=\"100\">", ">"),
            "test.xodr:12:13:",
            "<geometry> has no `length` attribute",
        ),
        (
            RING.replace(
                "curvature=\"0.02\"/>\n            </geometry>\n            <geometry s=\"100\"",
                "curvature=\"NaN\"/>\n            </geometry>\n            <geometry s=\"100\"",
            ),
            "test.xodr:13:22:",
            "`curvature` = NaN is not a finite number",
        ),
        (
            RING.replace("hdg=\"0\" length=\"100\"", "hdg=\"0\" length=\"0\""),
            "test.xodr:12:13:",
            "zero length",
        ),
        (
            RING.replace(
                "elementId=\"1\" contactPoint=\"end\"",
                "elementId=\"7\" contactPoint=\"end\"",
            ),
            "test.xodr:39:13:",
            "links to unknown road `7`",
        ),
        (
            RING.replace("x=\"0\" y=\"0\"", "x=\"1e300\" y=\"0\""),
            "test.xodr:12:29:",
            "out of range",
        ),
        (
            RING.replace(
                "<predecessor elementType=\"junction\" elementId=\"100\"/>",
                "",
            ),
            "test.xodr:6:5:",
            "leads to no junction",
        ),
        (
            RING.replace("<successor id=\"-1\"/>", ""),
            "test.xodr:37:5:",
            "needs exactly one incoming and one outgoing lane",
        ),
    ];
    for (text, at, what) in cases {
        let errs = errors(&text);
        assert!(
            errs.iter().any(|e| e.starts_with(at) && e.contains(what)),
            "wanted `{at} ... {what}`, got {errs:#?}"
        );
    }
    // A connecting lane without its lane link back to the incoming road is fed by the
    // junction's <connection> lane link; without both it has no incoming lane.
    let no_pred = RING.replace("<predecessor id=\"-1\"/>", "");
    assert!(import(&no_pred).is_ok());
    let neither = no_pred.replace("<laneLink from=\"-1\" to=\"-1\"/>", "");
    let errs = errors(&neither);
    assert!(
        errs.iter().any(|e| e.contains("found 0 and 1")),
        "{errs:#?}"
    );
    // An unknown CARLA town names the ones there are.
    let err = Town::from_spec("carla:Town03").unwrap_err().to_string();
    assert!(
        err.contains("carla:Town03") && err.contains("carla:Town01"),
        "{err}"
    );
    // A missing file names the path.
    let err = Town::from_spec("/nonexistent/dir/map.xodr").unwrap_err();
    assert!(matches!(err, TownError::BadSpec { .. }), "{err}");
    let err = Town::from_file(std::path::Path::new("/nonexistent/map.xodr")).unwrap_err();
    assert!(err.to_string().contains("/nonexistent/map.xodr"), "{err}");
}

/// A deterministic stream of numbers for the mangler.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self, n: usize) -> usize {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 33) as usize) % n.max(1)
    }
}

/// Byte ranges of every attribute value (between the quotes) in `text`.
fn value_spans(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i + 1 < b.len() {
        if b[i] == b'='
            && b[i + 1] == b'"'
            && let Some(end) = text[i + 2..].find('"')
        {
            out.push((i + 2, i + 2 + end));
            i += 2 + end;
        }
        i += 1;
    }
    out
}

/// Byte ranges of every whole attribute (` key="value"`).
fn attr_spans(text: &str) -> Vec<(usize, usize)> {
    value_spans(text)
        .into_iter()
        .filter_map(|(s, e)| {
            let key_start = text[..s - 2].rfind(' ')?;
            Some((key_start, e + 1))
        })
        .collect()
}

fn mangles(base: &str, seed: u64, n_each: usize) -> Vec<(String, String)> {
    let mut rng = Lcg(seed);
    let mut out = Vec::new();
    let len = base.len();
    for k in 0..n_each {
        let mut cut =
            (len as u128 * (k as u128 * 7919 % n_each as u128 + 1) / (n_each as u128 + 1)) as usize;
        while !base.is_char_boundary(cut) {
            cut -= 1;
        }
        out.push((format!("truncated at byte {cut}"), base[..cut].to_string()));
    }
    let attrs = attr_spans(base);
    for _ in 0..n_each {
        let (s, e) = attrs[rng.next(attrs.len())];
        out.push((
            format!("attribute `{}` removed", &base[s..e].trim()),
            format!("{}{}", &base[..s], &base[e..]),
        ));
    }
    let values = value_spans(base);
    let bad = [
        "NaN",
        "inf",
        "-inf",
        "1e308",
        "-1e308",
        "1e30",
        "-1e30",
        "0",
        "-0",
        "-1",
        "abc",
        "",
        "99999",
        "3.4e38",
        "1e-320",
        "-2147483649",
        "2147483648",
        "0x10",
        "1,5",
        "+",
        "nan(1)",
    ];
    for _ in 0..n_each {
        let (s, e) = values[rng.next(values.len())];
        let v = bad[rng.next(bad.len())];
        out.push((
            format!("value `{}` at byte {s} set to `{v}`", &base[s..e]),
            format!("{}{v}{}", &base[..s], &base[e..]),
        ));
    }
    // Whole lines dropped (elements lost, tags unbalanced or links gone).
    let lines: Vec<&str> = base.lines().collect();
    for _ in 0..n_each / 2 {
        let k = rng.next(lines.len());
        let mut v = lines.clone();
        v.remove(k);
        out.push((format!("line {} removed", k + 1), v.join("\n")));
    }
    out
}

#[test]
fn mangled_files_give_errors_with_positions_never_panics() {
    let town2 = ocirl_towns::odr::carla_text("carla:Town02").unwrap();
    let mut cases = mangles(RING, 1, 80);
    cases.extend(mangles(include_str!("data/ring_features.xodr"), 3, 40));
    cases.extend(mangles(town2, 2, 30));
    assert!(cases.len() >= 300, "{}", cases.len());
    let mut failed = 0;
    for (what, text) in &cases {
        let result = std::panic::catch_unwind(|| import(text));
        match result {
            Err(_) => panic!("panic on a mangled file: {what}"),
            Ok(Ok(_)) => {}
            Ok(Err(TownError::OpenDrive(e))) => {
                failed += 1;
                for d in &e.diagnostics {
                    assert!(d.loc.is_some(), "{what}: no position in `{d}`");
                    assert!(matches!(d.kind, ErrorKind::OpenDrive(_)), "{what}: {d}");
                }
            }
            Ok(Err(e)) => panic!("{what}: unexpected error kind {e}"),
        }
    }
    // Most mangles break the file; the rest (a removed optional attribute) still import.
    assert!(failed * 2 > cases.len(), "{failed} of {}", cases.len());
}

#[test]
fn export_then_import_keeps_the_topology() {
    let mut specs: Vec<String> = ["town1", "town2", "figure8", "carla:Town01", "carla:Town02"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    specs.extend((0..20).map(|s| format!("seed:{s}")));
    for spec in &specs {
        let a = Town::from_spec(spec).unwrap();
        let text = ocirl_towns::odr::to_xodr(&a);
        let b = match ocirl_towns::odr::parse(&text, "export.xodr", "back") {
            Ok(b) => b,
            Err(e) => panic!("{spec}: the export does not import:\n{e}"),
        };
        assert_eq!(a.junctions().len(), b.junctions().len(), "{spec}");
        for k in [
            JunctionKind::Two,
            JunctionKind::T,
            JunctionKind::X,
            JunctionKind::Multi,
        ] {
            assert_eq!(a.junction_count(k), b.junction_count(k), "{spec} {k:?}");
        }
        let road_lanes = |t: &Town| t.lanes().iter().filter(|l| !l.is_connection()).count();
        assert_eq!(road_lanes(&a), road_lanes(&b), "{spec}");
        assert_eq!(a.lanes().len(), b.lanes().len(), "{spec}");
        let (da, db) = (a.drivable_length(), b.drivable_length());
        assert!(
            (da - db).abs() / da < 0.01,
            "{spec}: {da:.1} m -> {db:.1} m"
        );
        assert!(b.is_strongly_connected(), "{spec}");
        // Exporting the import again changes nothing that counts.
        let c = ocirl_towns::odr::parse(&ocirl_towns::odr::to_xodr(&b), "again.xodr", "c").unwrap();
        assert_eq!(b.lanes().len(), c.lanes().len(), "{spec}");
        let dc = c.drivable_length();
        assert!((db - dc).abs() < 1e-6 * db, "{spec}: {db} m -> {dc} m");
        eprintln!(
            "{spec}: {da:.1} m -> {db:.1} m ({:+.3}%)",
            100.0 * (db - da) / da
        );
    }
}

#[test]
fn road_links_lane_sections_poly3_and_param_poly3_import() {
    let town = import(include_str!("data/ring_features.xodr")).unwrap();
    assert_eq!(town.name(), "ring-features");
    // Roads 1 and 3, linked road to road, are one ocirl road; its lane runs through both
    // and both of road 1's lane sections.
    assert_eq!(town.roads().len(), 1);
    assert_eq!(town.roads()[0].name, "1+3");
    assert_eq!(town.lanes().len(), 2);
    assert!(town.is_strongly_connected());
    let road_lane = &town.lanes()[0];
    let conn = &town.lanes()[1];
    assert!(!road_lane.is_connection() && conn.is_connection());
    for l in [road_lane, conn] {
        let pts = l.centerline.points();
        for w in pts.windows(2) {
            let d = ocirl_towns::geom::dist(w[0], w[1]);
            assert!(d < 2.1, "lane {}: a {d:.2} m gap at {:?}", l.id.0, w[0]);
        }
    }
    // The paramPoly3 and the poly3 follow the radius-50 circle they approximate; the right
    // lane's centre is outside it by half its width (1.75 to 1.9 m) less the lane offset.
    for l in [road_lane, conn] {
        for p in l.centerline.points() {
            let r = ocirl_towns::geom::dist(*p, [0.0, 50.0]);
            assert!(
                (r - 51.8).abs() < 0.4,
                "lane {}: radius {r:.2} at {p:?}",
                l.id.0
            );
        }
    }
    // The connection ends where the road lane begins and begins where it ends.
    let gap_in = ocirl_towns::geom::dist(
        *road_lane.centerline.points().last().unwrap(),
        conn.centerline.points()[0],
    );
    let gap_out = ocirl_towns::geom::dist(
        *conn.centerline.points().last().unwrap(),
        road_lane.centerline.points()[0],
    );
    assert!(gap_in < 0.3 && gap_out < 0.3, "{gap_in} {gap_out}");
    // The lane widens in road 1's second section (3.5 -> 3.8 m) and is 3.8 m on road 3.
    assert!(
        road_lane.width > 3.55 && road_lane.width < 3.8,
        "{}",
        road_lane.width
    );
    // Road 1's first section (s < 60 m) has a shoulder (off-road, radius 53.5 to 54 m) and a
    // sidewalk (54 to 56 m) outside its lane; its second section has neither.
    let at = |s: f64, r: f64| {
        let th = s / 50.0;
        town.area([r * th.sin(), 50.0 - r * th.cos()])
    };
    assert_eq!(at(30.0, 55.0), ocirl_towns::Area::Sidewalk);
    assert_eq!(at(30.0, 53.75), ocirl_towns::Area::Offroad);
    assert_eq!(at(90.0, 55.0), ocirl_towns::Area::Offroad);
    assert!(matches!(at(90.0, 51.8), ocirl_towns::Area::Lane { .. }));
    assert!(matches!(at(30.0, 51.75), ocirl_towns::Area::Lane { .. }));
}
