//! `ocirl town ...` end to end: stats, render, generate, validate.

use std::path::Path;
use std::process::{Command, Output};

fn ocirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ocirl"))
        .args(args)
        .output()
        .expect("run ocirl")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn stats_json_has_the_promised_keys() {
    for town in ["town1", "town2", "figure8", "seed:3"] {
        let o = ocirl(&["town", "stats", "--town", town, "--json"]);
        let (out, err) = text(&o);
        assert!(o.status.success(), "{town}: {err}");
        let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
        for key in [
            "drivable_km",
            "junctions",
            "roads",
            "lanes",
            "strongly_connected",
        ] {
            assert!(v.get(key).is_some(), "{town}: no `{key}` in {out}");
        }
        assert_eq!(v["strongly_connected"], serde_json::Value::Bool(true));
    }
    let o = ocirl(&["town", "stats", "--town", "town1", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let km = v["drivable_km"].as_f64().unwrap();
    assert!((2.8..=3.0).contains(&km));
    assert_eq!(v["junctions"], 13);
    assert_eq!(v["junctions_by_kind"]["X"], 1);

    let o = ocirl(&["town", "stats", "--town", "town2"]);
    let (out, _) = text(&o);
    assert!(o.status.success());
    assert!(out.contains("junctions          8 (8 T)"), "{out}");
    assert!(out.contains("strongly connected yes"), "{out}");
}

#[test]
fn render_writes_a_png() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("map.png");
    let o = ocirl(&[
        "town",
        "render",
        "--town",
        "figure8",
        "-o",
        png.to_str().unwrap(),
        "--route",
        "1",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("route navigation"), "{out}");
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // Nothing but the map is left in the folder (the temporary file was renamed).
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);

    let o = ocirl(&[
        "town",
        "render",
        "--town",
        "town2",
        "-o",
        png.to_str().unwrap(),
        "--scale",
        "0",
    ]);
    assert!(!o.status.success());
    assert!(text(&o).1.contains("--scale"), "{}", text(&o).1);
}

#[test]
fn generate_then_validate_then_load() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("gen.toml");
    let f = file.to_str().unwrap();
    let o = ocirl(&[
        "town",
        "generate",
        "--seed",
        "11",
        "--target-km",
        "1.5",
        "-o",
        f,
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    let fp = out
        .rsplit("fingerprint ")
        .next()
        .unwrap()
        .trim()
        .to_string();

    let o = ocirl(&["town", "validate", f]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert_eq!(out.lines().count(), 1, "{out}");
    assert!(out.contains(": ok, town `generated-11`"), "{out}");
    assert!(out.trim().ends_with(&fp), "{out} vs {fp}");

    // The file works wherever a town is asked for, with the same fingerprint.
    let o = ocirl(&["town", "stats", "--town", f, "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["fingerprint"], fp.as_str());
}

#[test]
fn validate_reports_errors_with_positions() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bad.toml");
    let layout = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../towns/layouts/figure8.toml"),
    )
    .unwrap()
    .replace("lane_width = 3.5", "lane_width = 12.0")
    .replace("to = \"x\"\nvia = [[-60.0", "to = \"y\"\nvia = [[-60.0");
    std::fs::write(&file, &layout).unwrap();
    let f = file.to_str().unwrap();
    let o = ocirl(&["town", "validate", f]);
    let (_, err) = text(&o);
    assert!(!o.status.success());
    assert!(err.contains("2 problems"), "{err}");
    let width_line = layout
        .lines()
        .position(|l| l.starts_with("lane_width"))
        .unwrap()
        + 1;
    assert!(err.contains(&format!("{f}:{width_line}:")), "{err}");
    assert!(err.contains("lane width 12 m is out of range"), "{err}");
    assert!(err.contains("unknown junction id `y`"), "{err}");

    let o = ocirl(&[
        "town",
        "validate",
        dir.path().join("missing.toml").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).1.contains("cannot read layout file"));

    let o = ocirl(&["town", "stats", "--town", "nowhere"]);
    assert!(!o.status.success());
    assert!(
        text(&o).1.contains("bad town spec `nowhere`"),
        "{}",
        text(&o).1
    );
}

#[test]
fn carla_presets_have_the_published_shape() {
    for (town, km, junctions) in [("carla:Town01", 2.9, 12), ("carla:Town02", 1.4, 8)] {
        let o = ocirl(&["town", "stats", "--town", town, "--json"]);
        let (out, err) = text(&o);
        assert!(o.status.success(), "{town}: {err}");
        let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
        assert_eq!(
            v["strongly_connected"],
            serde_json::Value::Bool(true),
            "{town}"
        );
        let d = v["drivable_km"].as_f64().unwrap();
        assert!((d - km).abs() / km < 0.10, "{town}: {d} km");
        assert_eq!(v["junctions"], junctions, "{town}");
        assert_eq!(v["junctions_by_kind"]["T"], junctions, "{town}");
    }
}

#[test]
fn export_writes_opendrive_that_validates_and_reimports() {
    let dir = tempfile::tempdir().unwrap();
    for town in ["town2", "seed:4", "carla:Town02"] {
        let path = dir.path().join(format!("{}.xodr", town.replace(':', "_")));
        let p = path.to_str().unwrap();
        let o = ocirl(&["town", "export", "--town", town, "-o", p]);
        let (out, err) = text(&o);
        assert!(o.status.success(), "{town}: {err}");
        assert!(out.contains("OpenDRIVE 1.4"), "{out}");
        let xml = std::fs::read_to_string(&path).unwrap();
        assert!(xml.contains("<header revMajor=\"1\" revMinor=\"4\""));
        let o = ocirl(&["town", "validate", p]);
        let (out, err) = text(&o);
        assert!(o.status.success(), "{town}: {err}");
        assert!(out.contains(": ok, town"), "{out}");
        let a = ocirl(&["town", "stats", "--town", town, "--json"]);
        let b = ocirl(&["town", "stats", "--town", p, "--json"]);
        let a: serde_json::Value = serde_json::from_slice(&a.stdout).unwrap();
        let b: serde_json::Value = serde_json::from_slice(&b.stdout).unwrap();
        for key in ["junctions", "road_lanes", "connections", "roads"] {
            assert_eq!(a[key], b[key], "{town}: {key}");
        }
    }
    // A broken OpenDRIVE file: every problem with file:line:column, exit status non-zero.
    let bad = dir.path().join("bad.xodr");
    std::fs::write(
        &bad,
        "<OpenDRIVE>\n  <road id=\"1\" length=\"NaN\" junction=\"-1\"/>\n</OpenDRIVE>\n",
    )
    .unwrap();
    let b = bad.to_str().unwrap();
    let o = ocirl(&["town", "validate", b]);
    let (_, err) = text(&o);
    assert!(!o.status.success());
    assert!(err.contains(&format!("{b}:2:")), "{err}");
    assert!(err.contains("not a finite number"), "{err}");
    let o = ocirl(&["town", "stats", "--town", b]);
    assert!(!o.status.success());
    assert!(text(&o).1.contains("not a finite number"));
}

#[test]
fn a_race_track_generates_validates_renders_and_reports_its_shape() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("track.toml");
    let f = file.to_str().unwrap();
    let o = ocirl(&["town", "generate", "--track", "--seed", "11", "-o", f]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        out.contains("track `track:11`") && out.contains("km circuit"),
        "{out}"
    );
    let layout = std::fs::read_to_string(&file).unwrap();
    assert!(layout.contains("[track]"), "{layout}");

    let o = ocirl(&["town", "validate", f]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains(": ok, track `track:11`"), "{out}");

    // The file and the spec are the same town.
    let fp = |town: &str| {
        let o = ocirl(&["town", "stats", "--town", town, "--json"]);
        assert!(o.status.success(), "{}", text(&o).1);
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let (a, b) = (fp(f), fp("track:11"));
    assert_eq!(a["fingerprint"], b["fingerprint"]);
    assert_eq!(b["junctions"], 0);
    assert_eq!(b["lanes"], 1);
    let bend = b["track"]["tightest_bend"].as_f64().unwrap();
    assert!(bend >= 15.0, "{b}");
    let o = ocirl(&["town", "stats", "--town", "track:11"]);
    assert!(
        text(&o)
            .0
            .contains("track              circuit, 13.3 m wide"),
        "{}",
        text(&o).0
    );

    let png = dir.path().join("track.png");
    let o = ocirl(&[
        "town",
        "render",
        "--town",
        "track:11",
        "--route",
        "2",
        "-o",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);

    // A broken track file names the problem and its line.
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "format = 1\nname = \"bad\"\n\n[track]\npoints = [[0, 0], [1, 0], [0, 1]]\n",
    )
    .unwrap();
    let o = ocirl(&["town", "validate", bad.to_str().unwrap()]);
    let (_, err) = text(&o);
    assert!(!o.status.success());
    assert!(err.contains("bad.toml:4:1: track:"), "{err}");
}
