//! `ocirl vehicle check`: the shipped vehicles load and print their figures; broken vehicle
//! files are refused at load, naming the element.

use std::path::Path;
use std::process::{Command, Output};

fn check(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ocirl"))
        .arg("vehicle")
        .arg("check")
        .args(args)
        .output()
        .expect("runs the ocirl binary")
}

const ASSETS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../vehicles/assets");

#[test]
fn the_shipped_vehicles_load_with_plausible_figures() {
    for v in ["sedan", "van"] {
        let o = check(&[v, "--json", "--seconds", "20"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let f: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert!(f["mass_kg"].as_f64().unwrap() > 1000.0, "{f}");
        assert!(f["wheelbase_m"].as_f64().unwrap() > 2.0, "{f}");
        let t = f["measured"]["zero_to_50_kmh_s"].as_f64().unwrap();
        assert!((2.0..15.0).contains(&t), "{v}: 0-50 km/h in {t} s");
    }
    let o = check(&["sedan"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("0-50 km/h") && text.contains("turning radius"),
        "{text}"
    );
}

/// `sedan.urdf` with `from` replaced by `to`, and its extension beside it, in `dir`.
fn broken(dir: &Path, name: &str, from: &str, to: &str) -> String {
    let urdf = std::fs::read_to_string(Path::new(ASSETS).join("sedan.urdf")).unwrap();
    assert!(urdf.contains(from), "sedan.urdf has no `{from}`");
    let path = dir.join(format!("{name}.urdf"));
    std::fs::write(&path, urdf.replacen(from, to, 1)).unwrap();
    std::fs::copy(
        Path::new(ASSETS).join("sedan.toml"),
        dir.join(format!("{name}.toml")),
    )
    .unwrap();
    path.to_str().unwrap().to_owned()
}

#[test]
fn broken_vehicle_files_are_refused_naming_the_element() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let cases = [
        (
            "nan-origin",
            r#"<origin xyz="1.45 0.78 -0.42" rpy="0 0 0"/>"#,
            r#"<origin xyz="NaN 0.78 -0.42" rpy="0 0 0"/>"#,
            "joint `",
        ),
        (
            "negative-inertia",
            r#"ixx="560""#,
            r#"ixx="-560""#,
            "<inertia>",
        ),
        (
            "zero-radius",
            r#"radius="0.33""#,
            r#"radius="0""#,
            "wheel cylinder radius",
        ),
        (
            "ten-radians",
            r#"lower="-0.61" upper="0.61""#,
            r#"lower="-10" upper="10""#,
            "steering limit 10 rad must be below pi/2",
        ),
    ];
    for (name, from, to, expected) in cases {
        let file = broken(d, name, from, to);
        let o = check(&[&file]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{name} loaded");
        assert!(err.contains(expected), "{name}: {err}");
        assert!(err.contains(&file), "{name}: the file is named: {err}");
        assert!(!err.contains("panicked"), "{name}: {err}");
    }
}

/// One check reports every problem of a file at once, the URDF's and its extension's, each
/// naming its element: a user fixes them in one round.
#[test]
fn every_problem_of_a_vehicle_file_is_reported_at_once() {
    let tmp = tempfile::tempdir().unwrap();
    let urdf = std::fs::read_to_string(Path::new(ASSETS).join("sedan.urdf"))
        .unwrap()
        .replacen(
            r#"<origin xyz="1.45 0.78 -0.42" rpy="0 0 0"/>"#,
            r#"<origin xyz="NaN 0.78 -0.42" rpy="0 0 0"/>"#,
            1,
        )
        .replacen(r#"ixx="560""#, r#"ixx="-560""#, 1)
        .replacen(r#"radius="0.33""#, r#"radius="0""#, 1)
        .replacen(
            r#"lower="-0.61" upper="0.61""#,
            r#"lower="-10" upper="10""#,
            1,
        );
    let ext = std::fs::read_to_string(Path::new(ASSETS).join("sedan.toml")).unwrap();
    let key = ext
        .lines()
        .find(|l| l.trim_start().starts_with("max_power"))
        .expect("sedan.toml has drive.max_power");
    let ext = ext.replacen(key, "max_power = -1.0", 1);
    let file = tmp.path().join("many.urdf");
    std::fs::write(&file, urdf).unwrap();
    std::fs::write(tmp.path().join("many.toml"), ext).unwrap();
    let o = check(&[file.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("5 problems"), "{err}");
    assert!(
        !err.contains("disagree"),
        "a consequence is not a problem of its own: {err}"
    );
    for expected in [
        "joint `",
        "<inertia>",
        "wheel cylinder radius",
        "steering limit 10 rad must be below pi/2",
        "drive.max_power",
    ] {
        assert!(err.contains(expected), "`{expected}` missing: {err}");
    }
}
