//! [`VehicleSpec`]: a vehicle's physics, read from a URDF file and its sibling extension TOML.
//!
//! Parsing is kept apart from I/O: [`VehicleSpec::parse`] takes both texts, and
//! [`VehicleSpec::from_file`] reads them first.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{DQuat, DVec3, EulerRot};
use serde::{Deserialize, Serialize};

use crate::VehicleError;

/// Gravity used to express rolling resistance as a force, m/s².
pub const GRAVITY: f64 = 9.81;

/// A vehicle's whole physical description: geometry, mass, wheels, steering, drive, brakes,
/// suspension, tires and resistances. Axes are ROS REP 103 (x forward, y left, z up) in the
/// chassis link's frame; units are SI (m, kg, s, N, rad).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VehicleSpec {
    /// The URDF robot name.
    pub name: String,
    /// The chassis body.
    pub chassis: ChassisSpec,
    /// The wheels, in URDF order of their wheel links.
    pub wheels: Vec<WheelSpec>,
    /// Steering limit at the steered wheels, rad (from the steering joints' `<limit>`).
    pub max_steer: f64,
    /// Steering rate limit, rad/s (from the steering joints' `<limit velocity>`).
    pub steer_rate: f64,
    /// Suspension (extension TOML `[suspension]`).
    pub suspension: SuspensionSpec,
    /// Tires (extension TOML `[tire]`).
    pub tire: TireSpec,
    /// Drive and brakes (extension TOML `[drive]`).
    pub drive: DriveSpec,
    /// Aerodynamic drag and rolling resistance (extension TOML `[resistance]`).
    pub resistance: ResistanceSpec,
}

/// The chassis: one box collider and the body's mass properties.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChassisSpec {
    /// The chassis link's name.
    pub link: String,
    /// Half extents of the collision box (x, y, z), m.
    pub half_extents: [f64; 3],
    /// Centre of the collision box in the chassis frame, m.
    pub box_center: [f64; 3],
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the chassis frame, m.
    pub center_of_mass: [f64; 3],
    /// Principal moments of inertia about the centre of mass (ixx, iyy, izz), kg·m².
    pub inertia: [f64; 3],
}

/// One wheel.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WheelSpec {
    /// The wheel link's name.
    pub link: String,
    /// Wheel centre in the chassis frame with the suspension at its rest length, m.
    pub position: [f64; 3],
    /// Radius, m.
    pub radius: f64,
    /// Width, m.
    pub width: f64,
    /// Whether a steering joint turns this wheel.
    pub steered: bool,
    /// Peak drive torque at this wheel, N·m (its spin joint's `<limit effort>`; 0 = not driven).
    pub drive_torque: f64,
}

/// Suspension tuning (rapier's `WheelTuning` conventions), shared by all wheels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuspensionSpec {
    /// Spring stiffness per unit chassis mass, 1/s² (rapier multiplies by the chassis mass).
    /// Static sag is about g / (wheels · stiffness). Raise it for a stiffer, higher car.
    pub stiffness: f64,
    /// Damping while compressing, per unit mass, 1/s.
    pub compression: f64,
    /// Damping while extending, per unit mass, 1/s. Raise it if the body bounces.
    pub relaxation: f64,
    /// Rest length of the spring, m.
    pub rest_length: f64,
    /// Travel either side of the rest length, m.
    pub max_travel: f64,
    /// Largest force one suspension applies, N.
    pub max_force: f64,
}

/// Tire tuning.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TireSpec {
    /// Traction budget per wheel as a multiple of its normal force (rapier's `friction_slip`):
    /// lateral impulse ≤ normal · dt · this, longitudinal ≤ twice that (rapier halves the
    /// longitudinal share). Lower it for a car that slides sooner.
    pub friction_slip: f64,
    /// Multiplier of the lateral tire impulse (rapier's `side_friction_stiffness`), 1 = full.
    pub side_friction_stiffness: f64,
}

/// Drive and brakes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveSpec {
    /// Peak power at the wheels, W. Drive force = min(Σ torque / radius, power / speed).
    pub max_power: f64,
    /// Top speed, m/s: the drive force fades linearly to zero over the last 2 m/s below it.
    pub top_speed: f64,
    /// Brake force of all wheels together at full brake, N (shared equally by the wheels).
    pub brake_force: f64,
}

/// Resistances. Without them a coasting car would keep its speed (rapier has neither).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResistanceSpec {
    /// Aerodynamic drag coefficient Cd; drag force = ½ ρ Cd A v².
    pub drag_coefficient: f64,
    /// Frontal area A, m².
    pub frontal_area: f64,
    /// Air density ρ, kg/m³.
    pub air_density: f64,
    /// Rolling resistance coefficient Crr; rolling force = Crr · m · g.
    pub rolling_coefficient: f64,
}

/// The extension TOML's contents.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Extension {
    suspension: SuspensionSpec,
    tire: TireSpec,
    drive: DriveSpec,
    resistance: ResistanceSpec,
}

/// Names of the vehicles shipped in `vehicles/assets/`; the first is the default.
pub const BUILTIN_VEHICLES: [&str; 2] = ["sedan", "van"];

const SEDAN_URDF: &str = include_str!("../assets/sedan.urdf");
const SEDAN_TOML: &str = include_str!("../assets/sedan.toml");
const VAN_URDF: &str = include_str!("../assets/van.urdf");
const VAN_TOML: &str = include_str!("../assets/van.toml");

impl Default for VehicleSpec {
    /// The default vehicle, the built-in sedan.
    fn default() -> Self {
        Self::builtin("sedan").expect("the shipped sedan parses (tested)")
    }
}

impl VehicleSpec {
    /// A shipped vehicle by name (see [`BUILTIN_VEHICLES`]).
    pub fn builtin(name: &str) -> Result<Self, VehicleError> {
        let (urdf, ext) = match name {
            "sedan" => (SEDAN_URDF, SEDAN_TOML),
            "van" => (VAN_URDF, VAN_TOML),
            _ => return Err(VehicleError::Unknown(name.to_owned())),
        };
        Self::parse(urdf, &format!("{name}.urdf"), ext, &format!("{name}.toml"))
    }

    /// A shipped vehicle's name, or a path to a `.urdf` file (its extension is the `.toml`
    /// file of the same stem beside it).
    pub fn from_spec(spec: &str) -> Result<Self, VehicleError> {
        if BUILTIN_VEHICLES.contains(&spec) {
            Self::builtin(spec)
        } else if spec.ends_with(".urdf") {
            Self::from_file(spec)
        } else {
            Err(VehicleError::Unknown(spec.to_owned()))
        }
    }

    /// The extension file that belongs to a URDF file: same folder and stem, `.toml`.
    pub fn extension_path(urdf: &Path) -> PathBuf {
        urdf.with_extension("toml")
    }

    /// Reads a URDF file and its sibling extension TOML ([`Self::extension_path`]).
    pub fn from_file(urdf: impl AsRef<Path>) -> Result<Self, VehicleError> {
        let urdf = urdf.as_ref();
        let ext = Self::extension_path(urdf);
        let read = |p: &Path| {
            std::fs::read_to_string(p).map_err(|source| VehicleError::Io {
                file: p.display().to_string(),
                source,
            })
        };
        let urdf_text = read(urdf)?;
        let ext_text = read(&ext)?;
        Self::parse(
            &urdf_text,
            &urdf.display().to_string(),
            &ext_text,
            &ext.display().to_string(),
        )
    }

    /// Parses a URDF text and its extension TOML text. `urdf_file` and `ext_file` only name
    /// the sources in error messages.
    pub fn parse(
        urdf: &str,
        urdf_file: &str,
        ext: &str,
        ext_file: &str,
    ) -> Result<Self, VehicleError> {
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| VehicleError::Urdf {
            file: urdf_file.to_owned(),
            message: e.to_string(),
        })?;
        let ext: Extension = toml::from_str(ext).map_err(|e| VehicleError::Extension {
            file: ext_file.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        // Both files checked whole: every problem reported at once, the URDF's first.
        let mut ext_problems = Problems::default();
        validate_extension(&ext, ext_file, &mut ext_problems);
        let mut problems = Problems::default();
        let spec = from_robot(&robot, urdf_file, ext, &mut problems);
        problems.0.extend(ext_problems.0);
        problems.into_result()?;
        // No problem recorded means `from_robot` built the vehicle.
        Ok(spec.expect("a vehicle without problems"))
    }

    /// Sum of the peak drive torques divided by each wheel's radius: the largest drive force, N.
    pub fn max_drive_force(&self) -> f64 {
        self.wheels.iter().map(|w| w.drive_torque / w.radius).sum()
    }

    /// Distance between the front and rear axles, m.
    pub fn wheelbase(&self) -> f64 {
        let xs = self.wheels.iter().map(|w| w.position[0]);
        let max = xs.clone().fold(f64::MIN, f64::max);
        let min = xs.fold(f64::MAX, f64::min);
        max - min
    }

    /// The bicycle-model turning radius at full lock, measured at the centre of mass, m:
    /// `sqrt(R² + b²)` with `R = wheelbase / tan(max_steer)` at the rear axle and `b` the
    /// centre of mass's distance ahead of the rear axle (steered front wheels).
    pub fn min_turning_radius(&self) -> f64 {
        let rear = self
            .wheels
            .iter()
            .filter(|w| !w.steered)
            .map(|w| w.position[0])
            .fold(f64::MAX, f64::min);
        let r = self.wheelbase() / self.max_steer.tan();
        let b = self.chassis.center_of_mass[0] - rear;
        (r * r + b * b).sqrt()
    }
}

/// Every number of the extension TOML in range; each bad key is a problem of its own.
fn validate_extension(ext: &Extension, file: &str, problems: &mut Problems) {
    let s = &ext.suspension;
    let t = &ext.tire;
    let d = &ext.drive;
    let r = &ext.resistance;
    let checks: [(&str, f64, bool); 16] = [
        ("suspension.stiffness", s.stiffness, s.stiffness > 0.0),
        (
            "suspension.compression",
            s.compression,
            s.compression >= 0.0,
        ),
        ("suspension.relaxation", s.relaxation, s.relaxation >= 0.0),
        ("suspension.rest_length", s.rest_length, s.rest_length > 0.0),
        ("suspension.max_travel", s.max_travel, s.max_travel > 0.0),
        ("suspension.max_force", s.max_force, s.max_force > 0.0),
        ("tire.friction_slip", t.friction_slip, t.friction_slip > 0.0),
        (
            "tire.side_friction_stiffness",
            t.side_friction_stiffness,
            t.side_friction_stiffness > 0.0,
        ),
        ("drive.max_power", d.max_power, d.max_power > 0.0),
        ("drive.top_speed", d.top_speed, d.top_speed > 2.0),
        ("drive.brake_force", d.brake_force, d.brake_force > 0.0),
        (
            "resistance.drag_coefficient",
            r.drag_coefficient,
            r.drag_coefficient >= 0.0,
        ),
        (
            "resistance.frontal_area",
            r.frontal_area,
            r.frontal_area >= 0.0,
        ),
        (
            "resistance.air_density",
            r.air_density,
            r.air_density >= 0.0,
        ),
        (
            "resistance.rolling_coefficient",
            r.rolling_coefficient,
            r.rolling_coefficient >= 0.0,
        ),
        (
            "suspension.max_travel",
            s.max_travel,
            s.max_travel <= s.rest_length,
        ),
    ];
    for (key, value, ok) in checks {
        if !value.is_finite() || !ok {
            problems.push(VehicleError::Extension {
                file: file.to_owned(),
                message: format!(
                    "`{key}` = {value} is out of range (stiffness, lengths, forces, power and \
                         friction must be > 0, top speed > 2 m/s, resistances >= 0, \
                         max_travel <= rest_length)"
                ),
            });
        }
    }
}

/// Records `e` and gives up on building the vehicle (a problem later checks depend on).
fn fail<T>(problems: &mut Problems, e: VehicleError) -> Option<T> {
    problems.push(e);
    None
}

/// Problems found in a vehicle file, in the order they were found.
#[derive(Default)]
struct Problems(Vec<VehicleError>);

impl Problems {
    fn push(&mut self, e: VehicleError) {
        self.0.push(e);
    }

    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// None: `Ok`; one: that error; more: [`VehicleError::Several`].
    fn into_result(self) -> Result<(), VehicleError> {
        let mut v = self.0;
        match v.len() {
            0 => Ok(()),
            1 => Err(v.remove(0)),
            _ => Err(VehicleError::Several(v)),
        }
    }
}

/// A pose in the chassis frame.
#[derive(Clone, Copy)]
struct Frame {
    t: DVec3,
    r: DQuat,
}

impl Frame {
    fn from_urdf(p: &urdf_rs::Pose) -> Self {
        let [x, y, z] = p.xyz.0;
        let [roll, pitch, yaw] = p.rpy.0;
        Self {
            t: DVec3::new(x, y, z),
            // URDF rpy: fixed-axis roll, then pitch, then yaw: R = Rz(yaw) Ry(pitch) Rx(roll).
            r: DQuat::from_euler(EulerRot::ZYX, yaw, pitch, roll),
        }
    }
    fn then(self, child: Self) -> Self {
        Self {
            t: self.t + self.r * child.t,
            r: self.r * child.r,
        }
    }
}

/// The largest origin offset a vehicle file may give, m (a car is a few metres long).
const MAX_OFFSET_M: f64 = 50.0;

fn finite3(v: [f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Builds the [`VehicleError`]s of one URDF file: a link's, a joint's or the robot's.
#[derive(Clone, Copy)]
struct Errs<'a> {
    file: &'a str,
}

impl Errs<'_> {
    fn link(self, link: &str, what: String) -> VehicleError {
        VehicleError::Link {
            file: self.file.to_owned(),
            link: link.to_owned(),
            what,
        }
    }
    fn joint(self, joint: &str, what: String) -> VehicleError {
        VehicleError::Joint {
            file: self.file.to_owned(),
            joint: joint.to_owned(),
            what,
        }
    }
    fn robot(self, what: String) -> VehicleError {
        VehicleError::Robot {
            file: self.file.to_owned(),
            what,
        }
    }
}

/// A steering joint's name and `<limit lower upper velocity>`.
type SteerLimit = (String, f64, f64, f64);

/// Builds the vehicle a URDF robot describes, stage by stage: the joint tree, the origins,
/// the chassis (the one root link), the wheels below it and their layout, the steering
/// limits. Every problem found is recorded in `problems`, in that order; a stage whose
/// problem later stages depend on stops the build there (`None`).
fn from_robot(
    robot: &urdf_rs::Robot,
    file: &str,
    ext: Extension,
    problems: &mut Problems,
) -> Option<VehicleSpec> {
    let errs = Errs { file };
    let links: HashMap<&str, &urdf_rs::Link> =
        robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    let parent_joint = joint_tree(robot, &links, errs, problems)?;
    check_origins(robot, errs, problems);
    let chassis_name = find_chassis(robot, &parent_joint, errs, problems)?;
    let chassis = chassis_spec(links[chassis_name], errs, problems)?;
    let (wheels, steer_limits) = find_wheels(robot, &parent_joint, chassis_name, errs, problems)?;
    check_wheel_layout(&wheels, errs, problems)?;
    let (max_steer, steer_rate) = steering_limits(&steer_limits, errs, problems)?;
    if !problems.is_empty() {
        return None;
    }
    Some(VehicleSpec {
        name: robot.name.clone(),
        chassis,
        wheels,
        max_steer,
        steer_rate,
        suspension: ext.suspension,
        tire: ext.tire,
        drive: ext.drive,
        resistance: ext.resistance,
    })
}

/// The joint whose child each link is. A joint naming a link that does not exist, or a link
/// that is the child of two joints, is not a tree, and nothing else can be checked.
fn joint_tree<'r>(
    robot: &'r urdf_rs::Robot,
    links: &HashMap<&str, &urdf_rs::Link>,
    errs: Errs<'_>,
    problems: &mut Problems,
) -> Option<HashMap<&'r str, &'r urdf_rs::Joint>> {
    let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    for j in &robot.joints {
        for end in [&j.parent.link, &j.child.link] {
            if !links.contains_key(end.as_str()) {
                return fail(
                    problems,
                    errs.joint(&j.name, format!("names link `{end}`, which does not exist")),
                );
            }
        }
        if parent_joint.insert(j.child.link.as_str(), j).is_some() {
            return fail(
                problems,
                errs.link(&j.child.link, "is the child of two joints".into()),
            );
        }
    }
    Some(parent_joint)
}

/// Every origin finite and within a car's reach of its parent frame (a NaN one loaded
/// before and blew the simulation up at the first step): joints first, then each link's.
fn check_origins(robot: &urdf_rs::Robot, errs: Errs<'_>, problems: &mut Problems) {
    let sane = |p: &urdf_rs::Pose| {
        finite3(p.xyz.0) && finite3(p.rpy.0) && p.xyz.0.iter().all(|v| v.abs() <= MAX_OFFSET_M)
    };
    let origin = |p: &urdf_rs::Pose| format!("xyz {:?} rpy {:?}", p.xyz.0, p.rpy.0);
    let bad_origin = |p: &urdf_rs::Pose| {
        format!(
            "<origin> must be finite with xyz within {MAX_OFFSET_M} m of its parent (got {})",
            origin(p)
        )
    };
    for j in &robot.joints {
        if !sane(&j.origin) {
            problems.push(errs.joint(&j.name, bad_origin(&j.origin)));
        }
    }
    for l in &robot.links {
        let origins = std::iter::once(("<inertial>", &l.inertial.origin))
            .chain(l.collision.iter().map(|c| ("<collision>", &c.origin)))
            .chain(l.visual.iter().map(|v| ("<visual>", &v.origin)));
        for (element, p) in origins {
            if !sane(p) {
                problems.push(errs.link(&l.name, format!("{element} {}", bad_origin(p))));
            }
        }
    }
}

/// The chassis: the one link that is no joint's child, with every wheel below it.
fn find_chassis<'r>(
    robot: &'r urdf_rs::Robot,
    parent_joint: &HashMap<&str, &urdf_rs::Joint>,
    errs: Errs<'_>,
    problems: &mut Problems,
) -> Option<&'r str> {
    let roots: Vec<&str> = robot
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|n| !parent_joint.contains_key(n))
        .collect();
    match roots.as_slice() {
        [one] => Some(*one),
        [] => fail(
            problems,
            errs.robot(
                "no root link (the joints form a cycle); the chassis must be the root".into(),
            ),
        ),
        many => fail(
            problems,
            errs.robot(format!(
                "{} root links ({}); expected one chassis link with every wheel below it",
                many.len(),
                many.join(", ")
            )),
        ),
    }
}

/// The chassis body: its mass and principal inertia (in the chassis axes) and its one
/// collision box, which the ray-cast vehicle needs as they are.
fn chassis_spec(
    chassis_link: &urdf_rs::Link,
    errs: Errs<'_>,
    problems: &mut Problems,
) -> Option<ChassisSpec> {
    let chassis_name = chassis_link.name.as_str();
    let inertial = &chassis_link.inertial;
    let mass = inertial.mass.value;
    if !(mass.is_finite() && mass > 0.0) {
        problems.push(errs.link(
            chassis_name,
            format!(
                "the chassis needs <inertial><mass value=\"...\"/> > 0 kg (got {mass}; missing <inertial>?)"
            ),
        ));
    }
    let i = &inertial.inertia;
    let inertia = [i.ixx, i.iyy, i.izz];
    if !(finite3(inertia) && inertia.iter().all(|&v| v > 0.0)) {
        problems.push(errs.link(
            chassis_name,
            format!(
                "the chassis needs <inertia> with ixx, iyy, izz > 0 kg m^2 (got {inertia:?}; missing <inertia>?)"
            ),
        ));
    }
    if i.ixy != 0.0 || i.ixz != 0.0 || i.iyz != 0.0 {
        problems.push(errs.link(
            chassis_name,
            "products of inertia (ixy, ixz, iyz) must be 0: give principal moments in the chassis axes".into(),
        ));
    }
    if inertial.origin.rpy.0 != [0.0; 3] {
        problems.push(errs.link(
            chassis_name,
            "<inertial><origin rpy> must be 0 0 0 (principal axes along the chassis axes)".into(),
        ));
    }
    let boxes: Vec<_> = chassis_link
        .collision
        .iter()
        .filter_map(|c| match c.geometry {
            urdf_rs::Geometry::Box { size } => Some((c, size.0)),
            _ => None,
        })
        .collect();
    let (collision, size) = match boxes.as_slice() {
        [one] => *one,
        [] => {
            return fail(problems, errs.link(
                chassis_name,
                "the chassis needs one <collision> with <box size=\"x y z\"/> geometry (found none)".into(),
            ));
        }
        _ => {
            return fail(
                problems,
                errs.link(
                    chassis_name,
                    "the chassis has more than one <collision> box; give exactly one".into(),
                ),
            );
        }
    };
    if !(finite3(size) && size.iter().all(|&v| v > 0.0)) {
        problems.push(errs.link(
            chassis_name,
            format!("chassis box size must be > 0 in x, y, z (got {size:?})"),
        ));
    }
    if collision.origin.rpy.0 != [0.0; 3] {
        problems.push(errs.link(
            chassis_name,
            "the chassis <collision><origin rpy> must be 0 0 0".into(),
        ));
    }
    Some(ChassisSpec {
        link: chassis_name.to_owned(),
        half_extents: size.map(|v| v / 2.0),
        box_center: collision.origin.xyz.0,
        mass,
        center_of_mass: inertial.origin.xyz.0,
        inertia,
    })
}

/// The wheels: links with a cylinder collision below a continuous joint, in link order, and
/// the limits of every steering joint met on the way up to the chassis.
fn find_wheels(
    robot: &urdf_rs::Robot,
    parent_joint: &HashMap<&str, &urdf_rs::Joint>,
    chassis_name: &str,
    errs: Errs<'_>,
    problems: &mut Problems,
) -> Option<(Vec<WheelSpec>, Vec<SteerLimit>)> {
    let mut wheels = Vec::new();
    let mut steer_limits: Vec<SteerLimit> = Vec::new();
    for link in &robot.links {
        let Some(joint) = parent_joint.get(link.name.as_str()) else {
            continue;
        };
        if joint.joint_type != urdf_rs::JointType::Continuous {
            continue;
        }
        let cylinder = link.collision.iter().find_map(|c| match c.geometry {
            urdf_rs::Geometry::Cylinder { radius, length } => Some((radius, length)),
            _ => None,
        });
        let Some((radius, width)) = cylinder else {
            return fail(
                problems,
                errs.link(
                    &link.name,
                    format!(
                        "is the child of continuous joint `{}`, so it is a wheel, but has no <collision> <cylinder radius length/>",
                        joint.name
                    ),
                ),
            );
        };
        if !(radius.is_finite() && radius > 0.0 && width.is_finite() && width > 0.0) {
            problems.push(errs.link(
                &link.name,
                format!("wheel cylinder radius and length must be > 0 (got {radius}, {width})"),
            ));
        }
        let axis = joint.axis.xyz.0;
        if axis != [0.0, 1.0, 0.0] && axis != [0.0, -1.0, 0.0] {
            problems.push(errs.joint(
                &joint.name,
                format!(
                    "a wheel's spin axis must be <axis xyz=\"0 1 0\"/> (got {axis:?}; missing <axis>?)"
                ),
            ));
        }
        let drive_torque = joint.limit.effort;
        if !(drive_torque.is_finite() && drive_torque >= 0.0) {
            problems.push(errs.joint(
                &joint.name,
                format!(
                    "<limit effort> (peak drive torque, N m) must be >= 0 (got {drive_torque})"
                ),
            ));
        }
        let (frame, steered) = wheel_frame(
            link,
            joint,
            parent_joint,
            chassis_name,
            errs,
            problems,
            &mut steer_limits,
        )?;
        let p = frame.t;
        wheels.push(WheelSpec {
            link: link.name.clone(),
            position: [p.x, p.y, p.z],
            radius,
            width,
            steered,
            drive_torque,
        });
    }
    Some((wheels, steer_limits))
}

/// Walks up from a wheel's joint to the chassis, composing joint origins: the wheel's frame
/// in the chassis frame, and whether a (single) revolute steering joint lies on the way,
/// whose limits go to `steer_limits`. Only fixed and steering joints may lie there.
fn wheel_frame(
    link: &urdf_rs::Link,
    joint: &urdf_rs::Joint,
    parent_joint: &HashMap<&str, &urdf_rs::Joint>,
    chassis_name: &str,
    errs: Errs<'_>,
    problems: &mut Problems,
    steer_limits: &mut Vec<SteerLimit>,
) -> Option<(Frame, bool)> {
    let mut frame = Frame::from_urdf(&joint.origin);
    let mut steered = false;
    let mut up = joint.parent.link.as_str();
    while up != chassis_name {
        let j = parent_joint[up];
        match &j.joint_type {
            urdf_rs::JointType::Fixed => {}
            urdf_rs::JointType::Revolute => {
                if j.axis.xyz.0 != [0.0, 0.0, 1.0] {
                    problems.push(errs.joint(
                        &j.name,
                        format!(
                            "a steering joint's axis must be <axis xyz=\"0 0 1\"/> (got {:?}; missing <axis>?)",
                            j.axis.xyz.0
                        ),
                    ));
                }
                if steered {
                    return fail(
                        problems,
                        errs.joint(&j.name, "a wheel has two steering joints".into()),
                    );
                }
                steered = true;
                if !(j.limit.velocity.is_finite() && j.limit.velocity > 0.0) {
                    problems.push(errs.joint(
                        &j.name,
                        format!(
                            "steering <limit velocity> (steering rate, rad/s) must be > 0 (got {})",
                            j.limit.velocity
                        ),
                    ));
                }
                steer_limits.push((
                    j.name.clone(),
                    j.limit.lower,
                    j.limit.upper,
                    j.limit.velocity,
                ));
            }
            other => {
                return fail(
                    problems,
                    errs.joint(
                        &j.name,
                        format!(
                            "type {other:?} between the chassis and wheel `{}`; only fixed and revolute (steering) joints may lie there",
                            link.name
                        ),
                    ),
                );
            }
        }
        frame = Frame::from_urdf(&j.origin).then(frame);
        up = j.parent.link.as_str();
    }
    Some((frame, steered))
}

/// Exactly four wheels, off the centre line, the steered ones ahead of the others, at least
/// one driven: what a missing `<origin>` or `<limit>` would silently break.
fn check_wheel_layout(wheels: &[WheelSpec], errs: Errs<'_>, problems: &mut Problems) -> Option<()> {
    if wheels.len() != 4 {
        return fail(
            problems,
            errs.robot(format!(
                "found {} wheels (links below continuous joints); a vehicle has exactly 4",
                wheels.len()
            )),
        );
    }
    // Geometry a missing <origin> would silently break: wheels at the chassis origin.
    for w in wheels {
        if w.position[1].abs() < 0.1 {
            problems.push(errs.link(
                &w.link,
                format!(
                    "the wheel sits at y = {} m, on the centre line: give its joints' <origin xyz> (missing <origin>?)",
                    w.position[1]
                ),
            ));
        }
    }
    let steered_min_x = wheels
        .iter()
        .filter(|w| w.steered)
        .map(|w| w.position[0])
        .fold(f64::MAX, f64::min);
    let fixed_max_x = wheels
        .iter()
        .filter(|w| !w.steered)
        .map(|w| w.position[0])
        .fold(f64::MIN, f64::max);
    if wheels.iter().any(|w| !w.steered) && steered_min_x - fixed_max_x < 0.5 {
        problems.push(errs.robot(format!(
            "the steered wheels must be at least 0.5 m ahead (x) of the others (steered from x = {steered_min_x} m, unsteered up to x = {fixed_max_x} m; missing <origin>?)"
        )));
    }
    if !wheels.iter().any(|w| w.drive_torque > 0.0) {
        problems.push(errs.robot(
            "no driven wheel: give at least one wheel's continuous joint <limit effort=\"...\"/> > 0 (N m)".into(),
        ));
    }
    Some(())
}

/// The vehicle's steering limit and rate (the smallest over its steering joints): each
/// joint's limits symmetric and below pi/2, and all joints agreeing on the limit.
fn steering_limits(
    steer_limits: &[SteerLimit],
    errs: Errs<'_>,
    problems: &mut Problems,
) -> Option<(f64, f64)> {
    if steer_limits.is_empty() {
        return fail(problems, errs.robot(
            "no steered wheel: front wheels need a revolute steering joint (axis 0 0 1) between the chassis and the wheel".into(),
        ));
    }
    let mut max_steer = f64::INFINITY;
    let mut steer_rate = f64::INFINITY;
    let before_limits = problems.0.len();
    for (name, lower, upper, rate) in steer_limits {
        if !(upper.is_finite()
            && lower.is_finite()
            && *upper > 0.0
            && (*lower + *upper).abs() < 1e-9)
        {
            problems.push(errs.joint(
                name,
                format!(
                    "steering <limit lower upper> must be symmetric and non-zero, e.g. lower=\"-0.6\" upper=\"0.6\" (got {lower}, {upper}; missing <limit>?)"
                ),
            ));
        }
        if *upper >= std::f64::consts::FRAC_PI_2 {
            problems.push(errs.joint(
                name,
                format!("steering limit {upper} rad must be below pi/2"),
            ));
        }
        max_steer = max_steer.min(*upper);
        steer_rate = steer_rate.min(*rate);
    }
    let steer_max_all = steer_limits.iter().map(|s| s.2).fold(f64::MIN, f64::max);
    // Compared only when each limit is fine on its own (else this repeats those problems).
    if problems.0.len() == before_limits && (steer_max_all - max_steer).abs() > 1e-9 {
        problems.push(errs.robot(format!(
            "steering joints disagree on the limit ({max_steer} vs {steer_max_all} rad); give all the same"
        )));
    }
    Some((max_steer, steer_rate))
}
