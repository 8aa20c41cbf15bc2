//! Layout files: every validation error with its message and position, round trips.

mod common;

use common::{THETA, line_of, theta_with};
use ocirl_towns::layout::{self, Layout};
use ocirl_towns::{ErrorKind, GenParams, LayoutError, Town, TownError};

/// Parses and builds; returns the layout error (panics if the text is valid).
fn errors(text: &str) -> LayoutError {
    let r = layout::parse(text, "test.toml")
        .map_err(TownError::from)
        .and_then(|l| Town::from_layout(&l));
    match r {
        Err(TownError::Layout(e)) => e,
        Err(e) => panic!("expected a layout error, got {e}"),
        Ok(_) => panic!("expected a layout error, the layout is valid"),
    }
}

/// The one diagnostic matching `pred`, its message and line.
fn find(e: &LayoutError, pred: impl Fn(&ErrorKind) -> bool) -> (String, Option<usize>) {
    let d = e
        .diagnostics
        .iter()
        .find(|d| pred(&d.kind))
        .unwrap_or_else(|| panic!("no such diagnostic in:\n{e}"));
    (d.to_string(), d.loc.map(|l| l.line))
}

#[test]
fn theta_is_valid() {
    let l = layout::parse(THETA, "theta.toml").unwrap();
    let t = Town::from_layout(&l).unwrap();
    assert_eq!(t.junctions().len(), 2);
    assert_eq!(t.roads().len(), 3);
    assert!(t.is_strongly_connected());
}

#[test]
fn syntax_errors_name_file_line_and_column() {
    let text = THETA.replace(
        "to = \"b\"\n\n[[roads]]\nid = \"north\"",
        "to = \"b\"\nlenght = 3\n\n[[roads]]\nid = \"north\"",
    );
    let e = errors(&text);
    let d = &e.diagnostics[0];
    assert!(matches!(d.kind, ErrorKind::Syntax(_)));
    let loc = d.loc.expect("a position");
    assert_eq!(loc.line, line_of(&text, "lenght"));
    assert_eq!(loc.column, 1);
    let msg = d.to_string();
    assert!(
        msg.starts_with(&format!("test.toml:{}:1: ", loc.line)),
        "{msg}"
    );
    assert!(msg.contains("lenght"), "{msg}");

    let e = errors("format = 1\nname = \"x\"\n[[junctions]]\nid = \"a\"\npos = [0.0, \"zero\"]\n");
    assert_eq!(e.diagnostics[0].loc.map(|l| l.line), Some(5));
}

#[test]
fn unknown_junction_id() {
    let text = theta_with("[[roads]]\nid = \"spur\"\nfrom = \"a\"\nto = \"nowhere\"\n");
    let e = errors(&text);
    let (msg, line) = find(&e, |k| matches!(k, ErrorKind::UnknownJunction { .. }));
    assert!(
        msg.contains("road `spur`: unknown junction id `nowhere`"),
        "{msg}"
    );
    assert_eq!(line, Some(line_of(&text, "\"nowhere\"")));
}

#[test]
fn duplicate_ids() {
    let text = theta_with("[[junctions]]\nid = \"a\"\npos = [50.0, 50.0]\n");
    let e = errors(&text);
    let (msg, line) = find(&e, |k| {
        matches!(
            k,
            ErrorKind::DuplicateId {
                what: "junction",
                ..
            }
        )
    });
    assert!(msg.contains("duplicate junction id `a`"), "{msg}");
    assert_eq!(line, Some(line_of(&text, "[50.0, 50.0]") - 2));

    let text = THETA.replace("id = \"south\"", "id = \"north\"");
    let (msg, _) = find(&errors(&text), |k| {
        matches!(k, ErrorKind::DuplicateId { what: "road", .. })
    });
    assert!(msg.contains("duplicate road id `north`"), "{msg}");
}

#[test]
fn zero_length_road() {
    let text = theta_with("[[roads]]\nid = \"nothing\"\nfrom = \"a\"\nto = \"a\"\n");
    let (msg, line) = find(&errors(&text), |k| {
        matches!(k, ErrorKind::ZeroLengthRoad { .. })
    });
    assert!(msg.contains("road `nothing` has zero length"), "{msg}");
    assert_eq!(line, Some(line_of(&text, "\"nothing\"") - 1));

    let text = THETA.replace(
        "via = [[0.0, 100.0], [200.0, 100.0]]",
        "via = [[0.0, 100.0], [0.0, 100.0]]",
    );
    let (msg, _) = find(&errors(&text), |k| {
        matches!(k, ErrorKind::ZeroLengthRoad { .. })
    });
    assert!(msg.contains("shape points 1 and 2 coincide"), "{msg}");
}

#[test]
fn roads_crossing_outside_a_junction() {
    let text = theta_with(
        "[[roads]]\nid = \"diagonal\"\nfrom = \"a\"\nto = \"b\"\nvia = [[100.0, 80.0], [100.0, -80.0]]\ncurve_radius = 20.0\n",
    );
    let (msg, line) = find(&errors(&text), |k| {
        matches!(k, ErrorKind::RoadsCross { .. })
    });
    assert!(
        msg.contains("roads `straight` and `diagonal` cross at (100.0, 0.0) outside a junction"),
        "{msg}"
    );
    assert_eq!(line, Some(line_of(&text, "\"diagonal\"") - 1));

    // Parallel roads too close: overlap.
    let text = THETA.replace(
        "[[0.0, 100.0], [200.0, 100.0]]",
        "[[0.0, 60.0], [60.0, 60.0], [60.0, 5.0], [140.0, 5.0], [140.0, 60.0], [200.0, 60.0]]",
    );
    let text = text.replace("curve_radius = 30.0", "curve_radius = 12.0");
    let (msg, _) = find(&errors(&text), |k| {
        matches!(k, ErrorKind::RoadsCross { how: "overlap", .. })
    });
    assert!(
        msg.contains("roads `straight` and `north` overlap"),
        "{msg}"
    );
}

#[test]
fn junction_with_fewer_than_two_roads() {
    let text = theta_with("[[junctions]]\nid = \"lonely\"\npos = [500.0, 500.0]\n");
    let (msg, line) = find(&errors(&text), |k| {
        matches!(k, ErrorKind::TooFewRoads { .. })
    });
    assert!(
        msg.contains("junction `lonely` has 0 road end(s); a junction needs at least 2"),
        "{msg}"
    );
    assert_eq!(line, Some(line_of(&text, "\"lonely\"") - 1));

    // A dead end: one road end.
    let text = theta_with(
        "[[junctions]]\nid = \"end\"\npos = [100.0, 40.0]\n[[roads]]\nid = \"spur\"\nfrom = \"end\"\nto = \"a\"\nvia = [[50.0, 40.0]]\n",
    );
    let (msg, _) = find(&errors(&text), |k| {
        matches!(k, ErrorKind::TooFewRoads { .. })
    });
    assert!(msg.contains("junction `end` has 1 road end(s)"), "{msg}");
}

#[test]
fn disconnected_network() {
    // A ring of 2-way junctions: the two directions never meet.
    let text = r#"
format = 1
name = "ring"
[[junctions]]
id = "a"
pos = [0.0, 0.0]
[[junctions]]
id = "b"
pos = [100.0, 0.0]
[[roads]]
id = "top"
from = "a"
to = "b"
via = [[0.0, 60.0], [100.0, 60.0]]
[[roads]]
id = "bottom"
from = "b"
to = "a"
via = [[100.0, -60.0], [0.0, -60.0]]
"#;
    let (msg, _) = find(&errors(text), |k| {
        matches!(k, ErrorKind::Disconnected { .. })
    });
    assert!(msg.contains("disconnected network"), "{msg}");
    assert!(
        msg.contains("lanes cannot be reached from every lane"),
        "{msg}"
    );

    // Two separate towns in one file.
    let far = THETA
        .replace("format = 1\nname = \"theta\"", "")
        .replace("[defaults]\nlane_width = 3.5\nsidewalk_width = 2.0\ncurve_radius = 30.0\ncorner_radius = 6.0\n", "")
        .replace("\"a\"", "\"a2\"")
        .replace("\"b\"", "\"b2\"")
        .replace("id = \"straight\"", "id = \"straight2\"")
        .replace("id = \"north\"", "id = \"north2\"")
        .replace("id = \"south\"", "id = \"south2\"")
        .replace("[0.0, ", "[1000.0, ")
        .replace("[200.0, ", "[1200.0, ");
    let text = theta_with(&far);
    let (msg, _) = find(&errors(&text), |k| {
        matches!(k, ErrorKind::Disconnected { .. })
    });
    assert!(
        msg.contains("disconnected network: 18 of 36 lanes"),
        "{msg}"
    );
}

#[test]
fn lane_width_out_of_range() {
    let text = THETA.replace("id = \"south\"", "id = \"south\"\nlane_width = 9.0");
    let (msg, line) = find(&errors(&text), |k| matches!(k, ErrorKind::LaneWidth { .. }));
    assert!(
        msg.contains("road `south`: lane width 9 m is out of range (2.5 to 5 m)"),
        "{msg}"
    );
    assert_eq!(line, Some(line_of(&text, "lane_width = 9.0")));

    let text = THETA.replace("lane_width = 3.5", "lane_width = 1.0");
    let (msg, _) = find(&errors(&text), |k| matches!(k, ErrorKind::LaneWidth { .. }));
    assert!(
        msg.contains("defaults: lane width 1 m is out of range"),
        "{msg}"
    );
}

#[test]
fn props_on_the_road() {
    let text = theta_with(
        "[[props]]\nkind = \"building\"\ncenter = [100.0, 60.0]\nsize = [20.0, 20.0]\nheight = 10.0\n\n[[props]]\nkind = \"pole\"\ncenter = [100.0, 1.0]\nsize = [0.3, 0.3]\nheight = 6.0\n",
    );
    let e = errors(&text);
    assert_eq!(e.diagnostics.len(), 1, "{e}");
    let (msg, line) = find(&e, |k| matches!(k, ErrorKind::PropOnRoad { .. }));
    assert!(
        msg.contains("prop #1 (pole) at (100.0, 1.0) stands on the road"),
        "{msg}"
    );
    assert_eq!(line, Some(line_of(&text, "kind = \"pole\"") - 1));

    // A building whose footprint straddles a road although its centre does not.
    let text = theta_with(
        "[[props]]\nkind = \"building\"\ncenter = [100.0, 10.0]\nsize = [20.0, 16.0]\nheight = 10.0\n",
    );
    let (msg, _) = find(&errors(&text), |k| {
        matches!(k, ErrorKind::PropOnRoad { .. })
    });
    assert!(msg.contains("prop #0 (building)"), "{msg}");
}

#[test]
fn shapes_that_do_not_fit() {
    let text = THETA.replace("curve_radius = 30.0", "curve_radius = 95.0");
    let (msg, _) = find(&errors(&text), |k| {
        matches!(k, ErrorKind::DoesNotFit { .. })
    });
    assert!(msg.contains("road `north`: straight"), "{msg}");
    let text = THETA.replace("pos = [200.0, 0.0]", "pos = [10.0, 0.0]");
    assert!(errors(&text).has(|k| matches!(k, ErrorKind::DoesNotFit { .. })));
}

#[test]
fn every_problem_is_reported() {
    let text = THETA
        .replace("id = \"south\"", "id = \"south\"\nlane_width = 9.0")
        .replace(
            "to = \"b\"\n\n[[roads]]\nid = \"north\"",
            "to = \"c\"\n\n[[roads]]\nid = \"north\"",
        );
    let e = errors(&text);
    assert_eq!(e.diagnostics.len(), 2, "{e}");
    assert_eq!(e.to_string().lines().count(), 2);
}

#[test]
fn round_trip_generate_save_load() {
    for seed in [0u64, 1, 17, 123_456_789] {
        let town = Town::generate(&GenParams::default(), seed).unwrap();
        let text = town.layout().unwrap().to_toml();
        let back = layout::parse(&text, "generated.toml").unwrap();
        assert_eq!(Some(&back), town.layout());
        let again = Town::from_layout(&back).unwrap();
        assert_eq!(again.fingerprint(), town.fingerprint(), "seed {seed}");
    }
    for name in ocirl_towns::presets::NAMES {
        let town = Town::preset(name).unwrap();
        let text = town.layout().unwrap().to_toml();
        let again = Town::from_layout(&layout::parse(&text, "x.toml").unwrap()).unwrap();
        assert_eq!(again.fingerprint(), town.fingerprint(), "{name}");
    }
}

#[test]
fn load_reads_files_and_names_them() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, THETA.replace("lane_width = 3.5", "lane_width = 7.0")).unwrap();
    let err = Town::from_file(&path).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains(&format!("{}:", path.display())), "{msg}");
    let missing = Town::from_file(&dir.path().join("missing.toml")).unwrap_err();
    assert!(matches!(missing, TownError::Io { .. }));
    let spec = Town::from_spec("no-such-town").unwrap_err();
    assert!(
        spec.to_string().contains("bad town spec `no-such-town`"),
        "{spec}"
    );
    assert!(Town::from_spec("seed:x").is_err());
}

#[test]
fn layouts_built_in_code_validate_too() {
    let mut l: Layout = layout::parse(THETA, "theta.toml").unwrap();
    l.roads[0].lane_width = Some(0.5);
    let e = Town::from_layout(&l).unwrap_err();
    assert!(
        e.to_string().contains("lane width 0.5 m is out of range"),
        "{e}"
    );
}

/// Random edits of a real layout: any number replaced by a random value, or lines dropped.
/// Whatever the result, parsing and building answer with a town or an error, never a panic.
#[test]
fn mangled_layouts_never_panic() {
    use rand::{RngExt, SeedableRng};
    let base = ocirl_towns::presets::text("town2").unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let values = [
        "0.0", "-1.0", "1e9", "nan", "inf", "0.001", "3.5", "100.0", "-250.0", "7", "0", "300",
    ];
    for _ in 0..300 {
        let mut lines: Vec<String> = base.lines().map(str::to_string).collect();
        for _ in 0..rng.random_range(1..4) {
            let i = rng.random_range(0..lines.len());
            if rng.random_bool(0.2) {
                lines.remove(i);
                continue;
            }
            let l = &lines[i];
            if let Some(pos) = l.find(|c: char| c.is_ascii_digit()) {
                let end = l[pos..]
                    .find(|c: char| !(c.is_ascii_digit() || c == '.'))
                    .map_or(l.len(), |e| pos + e);
                let v = values[rng.random_range(0..values.len())];
                lines[i] = format!("{}{}{}", &l[..pos], v, &l[end..]);
            }
        }
        let text = lines.join("\n");
        let result = std::panic::catch_unwind(|| {
            layout::parse(&text, "mangled.toml")
                .map_err(TownError::from)
                .and_then(|l| Town::from_layout(&l))
                .map(|t| t.area([10.0, 10.0]))
        });
        assert!(result.is_ok(), "panicked on:\n{text}");
    }
}
