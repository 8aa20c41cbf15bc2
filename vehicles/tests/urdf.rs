//! Parsing the shipped vehicles and rejecting broken descriptions with exact messages.

use ocirl_vehicles::{BUILTIN_VEHICLES, VehicleError, VehicleSpec};

const SEDAN_URDF: &str = include_str!("../assets/sedan.urdf");
const SEDAN_TOML: &str = include_str!("../assets/sedan.toml");

fn parse(urdf: &str, toml: &str) -> Result<VehicleSpec, VehicleError> {
    VehicleSpec::parse(urdf, "car.urdf", toml, "car.toml")
}

fn err(urdf: &str, toml: &str) -> String {
    parse(urdf, toml).expect_err("must be rejected").to_string()
}

#[test]
fn builtins_parse_with_the_documented_dimensions() {
    for name in BUILTIN_VEHICLES {
        let spec = VehicleSpec::builtin(name).unwrap();
        assert_eq!(spec.wheels.len(), 4, "{name}");
        assert_eq!(
            spec.wheels.iter().filter(|w| w.steered).count(),
            2,
            "{name}"
        );
        assert!(
            spec.wheels
                .iter()
                .filter(|w| w.steered)
                .all(|w| w.position[0] > 0.0)
        );
        assert!(spec.max_drive_force() > 0.0);
    }
    let sedan = VehicleSpec::builtin("sedan").unwrap();
    assert_eq!(sedan, VehicleSpec::default());
    let [hx, hy, _] = sedan.chassis.half_extents;
    assert!((2.0 * hx - 4.7).abs() < 1e-9 && (2.0 * hy - 1.8).abs() < 1e-9);
    assert_eq!(sedan.chassis.mass, 1500.0);
    assert!((sedan.max_steer - 0.61).abs() < 1e-12);
    assert!((sedan.wheelbase() - 2.8).abs() < 1e-9);
    // Front-wheel drive: 2 x 800 N m / 0.33 m.
    assert!((sedan.max_drive_force() - 1600.0 / 0.33).abs() < 1e-6);
    let fl = sedan.wheels.iter().find(|w| w.link == "wheel_fl").unwrap();
    assert_eq!(fl.position, [1.45, 0.78, -0.42]);
    assert!(fl.steered && fl.drive_torque == 800.0);

    let van = VehicleSpec::builtin("van").unwrap();
    assert!(van.chassis.mass > 2.0 * sedan.chassis.mass);
    assert!(van.min_turning_radius() > 1.3 * sedan.min_turning_radius());
    assert!(
        van.wheels
            .iter()
            .filter(|w| w.drive_torque > 0.0)
            .all(|w| !w.steered)
    );
}

#[test]
fn from_spec_and_from_file_read_the_sibling_toml() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = dir.path().join("mycar.urdf");
    std::fs::write(&urdf, SEDAN_URDF).unwrap();
    let missing = VehicleSpec::from_spec(urdf.to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        missing.contains("mycar.toml") && missing.contains("cannot read"),
        "{missing}"
    );
    std::fs::write(dir.path().join("mycar.toml"), SEDAN_TOML).unwrap();
    let spec = VehicleSpec::from_spec(urdf.to_str().unwrap()).unwrap();
    assert_eq!(spec, VehicleSpec::default());
    let unknown = VehicleSpec::from_spec("tank").unwrap_err().to_string();
    assert!(
        unknown.contains("unknown vehicle `tank`") && unknown.contains("sedan"),
        "{unknown}"
    );
}

#[test]
fn missing_mass_names_the_chassis_link() {
    let urdf = SEDAN_URDF.replace(r#"<mass value="1500"/>"#, r#"<mass value="0"/>"#);
    let e = err(&urdf, SEDAN_TOML);
    assert!(
        e.starts_with("car.urdf: link `chassis`:") && e.contains("mass"),
        "{e}"
    );
}

#[test]
fn missing_wheel_cylinder_names_the_wheel_link() {
    let urdf = SEDAN_URDF.replacen(
        r#"<cylinder radius="0.33" length="0.225"/>"#,
        r#"<sphere radius="0.33"/>"#,
        1,
    );
    let e = err(&urdf, SEDAN_TOML);
    assert!(
        e.starts_with("car.urdf: link `wheel_fl`:") && e.contains("cylinder"),
        "{e}"
    );
}

#[test]
fn missing_steering_limit_names_the_joint() {
    let urdf = SEDAN_URDF.replacen(
        r#"<limit lower="-0.61" upper="0.61" effort="1000" velocity="1.2"/>"#,
        r#"<limit effort="1000" velocity="1.2"/>"#,
        1,
    );
    let e = err(&urdf, SEDAN_TOML);
    assert!(
        e.starts_with("car.urdf: joint `steer_fl`:") && e.contains("limit"),
        "{e}"
    );
}

#[test]
fn wrong_axis_names_the_joint() {
    let urdf = SEDAN_URDF.replacen(r#"<axis xyz="0 1 0"/>"#, "", 1);
    let e = err(&urdf, SEDAN_TOML);
    assert!(
        e.starts_with("car.urdf: joint `spin_fl`:") && e.contains("axis"),
        "{e}"
    );
}

#[test]
fn no_driven_wheel_is_an_error() {
    let urdf = SEDAN_URDF.replace(r#"effort="800""#, r#"effort="0""#);
    let e = err(&urdf, SEDAN_TOML);
    assert!(e.contains("no driven wheel"), "{e}");
}

#[test]
fn wrong_wheel_count_is_an_error() {
    let start = SEDAN_URDF.find(r#"<joint name="spin_rr""#).unwrap();
    let end = start + SEDAN_URDF[start..].find("</joint>").unwrap() + "</joint>".len();
    let mut urdf = SEDAN_URDF.to_owned();
    urdf.replace_range(start..end, "");
    let e = err(&urdf, SEDAN_TOML);
    // wheel_rr is now a second root link.
    assert!(e.contains("root links") && e.contains("wheel_rr"), "{e}");
}

#[test]
fn dangling_joint_is_an_error() {
    let urdf = SEDAN_URDF.replace(r#"<child link="wheel_rr"/>"#, r#"<child link="wheel_xx"/>"#);
    let e = err(&urdf, SEDAN_TOML);
    assert!(
        e.contains("joint `spin_rr`") && e.contains("wheel_xx"),
        "{e}"
    );
}

#[test]
fn malformed_xml_names_the_file() {
    let e = err("<robot name=\"x\"><link name=", SEDAN_TOML);
    assert!(e.starts_with("car.urdf: not a valid URDF"), "{e}");
}

#[test]
fn extension_missing_key_unknown_key_and_bad_value_are_errors() {
    let missing = SEDAN_TOML.replace("top_speed = 55.0", "");
    let e = err(SEDAN_URDF, &missing);
    assert!(e.starts_with("car.toml:") && e.contains("top_speed"), "{e}");

    let unknown = SEDAN_TOML.replace("top_speed = 55.0", "top_speed = 55.0\nturbo = true");
    let e = err(SEDAN_URDF, &unknown);
    assert!(e.starts_with("car.toml:") && e.contains("turbo"), "{e}");

    let negative = SEDAN_TOML.replace("brake_force = 14000.0", "brake_force = -1.0");
    let e = err(SEDAN_URDF, &negative);
    assert!(
        e.starts_with("car.toml:") && e.contains("drive.brake_force"),
        "{e}"
    );
}

#[test]
fn spec_round_trips_through_urdf_rs_writer() {
    let robot = urdf_rs::read_from_string(SEDAN_URDF).unwrap();
    let text = urdf_rs::write_to_string(&robot).unwrap();
    let again = parse(&text, SEDAN_TOML).unwrap();
    assert_eq!(again, VehicleSpec::default());
}

#[test]
fn a_wheel_joint_without_origin_is_an_error() {
    let urdf = SEDAN_URDF.replacen(r#"<origin xyz="-1.35 0.78 -0.42" rpy="0 0 0"/>"#, "", 1);
    let e = err(&urdf, SEDAN_TOML);
    assert!(
        e.starts_with("car.urdf: link `wheel_rl`:") && e.contains("origin"),
        "{e}"
    );
    let urdf = SEDAN_URDF.replacen(
        r#"<origin xyz="1.45 0.78 -0.42" rpy="0 0 0"/>"#,
        r#"<origin xyz="-1.35 0.78 -0.42"/>"#,
        1,
    );
    let e = err(&urdf, SEDAN_TOML);
    assert!(
        e.contains("steered wheels must be at least 0.5 m ahead"),
        "{e}"
    );
}

/// issue 17's four doors: a NaN joint origin, a negative inertia, a zero wheel radius and a
/// steering limit of 10 rad are each refused at load, naming the element.
#[test]
fn absurd_numbers_are_refused_at_load_naming_the_element() {
    let nan = SEDAN_URDF.replacen("1.45 0.78 -0.42", "NaN 0.78 -0.42", 1);
    let e = err(&nan, SEDAN_TOML);
    assert!(
        e.contains("joint `steer_fl`") && e.contains("<origin>"),
        "{e}"
    );
    let far = SEDAN_URDF.replacen("1.45 0.78 -0.42", "1e9 0.78 -0.42", 1);
    assert!(err(&far, SEDAN_TOML).contains("within 50 m"));
    let negative = SEDAN_URDF.replacen(r#"ixx=""#, r#"ixx="-"#, 1);
    assert_ne!(negative, SEDAN_URDF);
    assert!(err(&negative, SEDAN_TOML).contains("ixx, iyy, izz > 0"));
    let flat = SEDAN_URDF.replacen(r#"radius="0.33""#, r#"radius="0""#, 1);
    assert_ne!(flat, SEDAN_URDF);
    assert!(err(&flat, SEDAN_TOML).contains("radius and length must be > 0"));
    let lock = SEDAN_URDF.replacen(
        r#"lower="-0.61" upper="0.61""#,
        r#"lower="-10" upper="10""#,
        2,
    );
    assert_ne!(lock, SEDAN_URDF);
    let e = err(&lock, SEDAN_TOML);
    assert!(
        e.contains("must be below pi/2") && e.contains("joint `steer_f"),
        "{e}"
    );
}
