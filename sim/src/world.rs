//! [`World`]: the Rapier physics of one environment — a flat ground, static curbs and props,
//! and one car driven by rapier's `DynamicRayCastVehicleController`.
//!
//! The world owns the Rapier sets as plain fields (rapier's `PhysicsWorld`). The static part
//! (ground, curbs, props) is built once into a template, stepped once so its broad phase is
//! filled, and every [`World::reset`] copies the template back and spawns a fresh chassis, so
//! a reset world is bit-identical to a new one, whatever ran before.

use std::sync::Arc;

use ocirl_vehicles::{Vehicle, VehicleSpec};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::SimError;

/// Marks a collider as the ground (collider `user_data`).
const TAG_GROUND: u128 = 1;
/// Marks a collider as a curb.
const TAG_CURB: u128 = 2;
/// Marks a collider as a prop (building, pole, wall).
const TAG_PROP: u128 = 3;

/// The chassis's distance from the origin beyond which the simulation has diverged, m.
pub const DIVERGED_POSITION_M: f64 = 1.0e6;
/// The chassis speed beyond which the simulation has diverged, m/s.
pub const DIVERGED_SPEED_MS: f64 = 1.0e3;
/// The chassis spin beyond which the simulation has diverged, rad/s.
pub const DIVERGED_SPIN_RADS: f64 = 1.0e3;

/// Physics settings of a world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Control period, s, in [0.001, 1] (default 0.05: 20 Hz control, as in the paper's CARLA
    /// set-up).
    pub control_dt: f64,
    /// Physics sub-steps per control step (default 2, i.e. 40 Hz physics). More sub-steps
    /// give stiffer tires and contacts at a proportional cost; the chassis uses CCD, so
    /// curbs are not tunnelled through at top speed even with 1.
    pub substeps: u32,
    /// Height of the curb colliders above the ground, m (default 0.25). Taller than the
    /// chassis's ground clearance, so a curb stops the car instead of being climbed.
    pub curb_height: f64,
    /// Thickness of the curb colliders, centred on the road edge, m (default 0.2).
    pub curb_thickness: f64,
    /// Whether curbs are colliders at all (default true). Without them the car can drive
    /// onto sidewalks and off the road (CARLA-like), and only props stop it.
    pub curbs: bool,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            control_dt: 0.05,
            substeps: 2,
            curb_height: 0.25,
            curb_thickness: 0.2,
            curbs: true,
        }
    }
}

impl WorldConfig {
    /// Checks ranges; every field must be finite and positive.
    pub fn validate(&self) -> Result<(), SimError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !((0.001..=1.0).contains(&self.control_dt)
            && self.substeps >= 1
            && ok(self.curb_height)
            && ok(self.curb_thickness))
        {
            return Err(SimError::Config(format!(
                "world: control_dt must lie in [0.001, 1] s, curb_height and curb_thickness must be > 0 and substeps >= 1 (got {self:?})"
            )));
        }
        if self.substeps > 64 {
            return Err(SimError::Config(format!(
                "world: substeps = {} is more than 64",
                self.substeps
            )));
        }
        Ok(())
    }

    /// The physics step, s: `control_dt / substeps`.
    pub fn physics_dt(&self) -> f64 {
        self.control_dt / f64::from(self.substeps)
    }
}

/// A pose on the ground plane: position (m) and yaw (rad, CCW from +x).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// Yaw, rad, counter-clockwise from +x.
    pub yaw: f64,
}

/// A static box prop (building, pole, wall) standing on the ground.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PropBox {
    /// Centre on the ground plane, m.
    pub center: [f64; 2],
    /// Half extents on the ground plane (along its yawed x and y), m.
    pub half_extents: [f64; 2],
    /// Yaw, rad.
    pub yaw: f64,
    /// Height, m.
    pub height: f64,
}

/// The static geometry of a world: curbs (segments on the ground plane) and props.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StaticScene {
    /// Curb lines, each a segment `[a, b]` on the ground plane, m.
    pub curbs: Vec<[[f64; 2]; 2]>,
    /// Props.
    pub props: Vec<PropBox>,
    /// Axis-aligned bounds the ground must cover (min, max), m.
    pub bounds: ([f64; 2], [f64; 2]),
}

/// What the car touched during one control step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ContactReport {
    /// Sum over the sub-steps of the contact impulses between the chassis and anything but
    /// the ground, N·s (CARLA's collision intensity, integrated over the control step).
    pub impulse: f64,
    /// Whether the chassis touched a curb.
    pub curb: bool,
    /// Whether the chassis touched a prop.
    pub prop: bool,
    /// Whether the chassis touched the ground itself (rolled over or bottomed out).
    pub ground: bool,
}

impl ContactReport {
    /// Whether the chassis touched anything but the ground.
    pub fn any(&self) -> bool {
        self.curb || self.prop
    }
}

/// The clonable Rapier state of the static scene.
#[derive(Clone)]
struct Sets {
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    ccd_solver: CCDSolver,
}

/// The static part of a world (ground, curbs, props) built once, stepped once so its broad
/// phase is filled, and shared (`Arc`) by every [`World`] of the same scene: each world
/// starts from a copy of it.
pub struct StaticWorld {
    config: WorldConfig,
    sets: Sets,
    ground: ColliderHandle,
}

impl std::fmt::Debug for StaticWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StaticWorld")
            .field("config", &self.config)
            .field("colliders", &self.sets.colliders.len())
            .finish_non_exhaustive()
    }
}

/// The Rapier world of one environment.
pub struct World {
    config: WorldConfig,
    physics: PhysicsWorld,
    template: Arc<StaticWorld>,
    spec: VehicleSpec,
    vehicle: Vehicle,
    ground: ColliderHandle,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("config", &self.config)
            .field("vehicle", &self.spec.name)
            .field("colliders", &self.physics.colliders.len())
            .finish_non_exhaustive()
    }
}

fn empty_physics(config: &WorldConfig) -> PhysicsWorld {
    let mut physics = PhysicsWorld::new();
    physics.gravity = Vector::new(0.0, 0.0, -9.81);
    physics.integration_parameters.dt = config.physics_dt() as f32;
    physics
}

impl StaticWorld {
    /// Builds the ground (covering `scene.bounds` with a 500 m margin), curbs and props.
    pub fn new(scene: &StaticScene, config: &WorldConfig) -> Result<Self, SimError> {
        config.validate()?;
        let mut physics = empty_physics(config);

        // Ground: a finite box (an infinite half-space would spoil the broad phase's tree),
        // its top face at z = 0, covering the scene with a wide margin.
        let margin = 500.0;
        let (lo, hi) = scene.bounds;
        let cx = 0.5 * (lo[0] + hi[0]);
        let cy = 0.5 * (lo[1] + hi[1]);
        let hx = 0.5 * (hi[0] - lo[0]).max(0.0) + margin;
        let hy = 0.5 * (hi[1] - lo[1]).max(0.0) + margin;
        let ground = physics.insert_collider(
            ColliderBuilder::cuboid(hx as f32, hy as f32, 1.0)
                .translation(Vector::new(cx as f32, cy as f32, -1.0))
                .user_data(TAG_GROUND),
            None,
        );
        // All curbs form one compound collider and all props another: the shapes are shared
        // (`Arc`) by every world cloned from this one, so a world's collider set stays tiny
        // and 64 worlds do not thrash the cache.
        let h = config.curb_height as f32;
        let t = config.curb_thickness as f32;
        let mut curbs = Vec::new();
        for [a, b] in scene.curbs.iter().filter(|_| config.curbs) {
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len = (dx * dx + dy * dy).sqrt();
            if !(len.is_finite() && len > 1e-6) {
                continue;
            }
            let yaw = dy.atan2(dx) as f32;
            let pose = Pose::from_parts(
                Vector::new(
                    (0.5 * (a[0] + b[0])) as f32,
                    (0.5 * (a[1] + b[1])) as f32,
                    0.5 * h,
                ),
                Rotation::from_rotation_z(yaw),
            );
            curbs.push((
                pose,
                SharedShape::cuboid(0.5 * len as f32 + 0.5 * t, 0.5 * t, 0.5 * h),
            ));
        }
        let mut props = Vec::new();
        for p in &scene.props {
            let ok = p.half_extents.iter().all(|v| v.is_finite() && *v > 0.0)
                && p.height.is_finite()
                && p.height > 0.0;
            if !ok {
                return Err(SimError::Config(format!(
                    "prop with non-positive size: {p:?}"
                )));
            }
            let hz = 0.5 * p.height as f32;
            let pose = Pose::from_parts(
                Vector::new(p.center[0] as f32, p.center[1] as f32, hz),
                Rotation::from_rotation_z(p.yaw as f32),
            );
            props.push((
                pose,
                SharedShape::cuboid(p.half_extents[0] as f32, p.half_extents[1] as f32, hz),
            ));
        }
        for (shapes, tag) in [(curbs, TAG_CURB), (props, TAG_PROP)] {
            if !shapes.is_empty() {
                physics.insert_collider(
                    ColliderBuilder::compound(shapes)
                        .friction(0.3)
                        .user_data(tag),
                    None,
                );
            }
        }
        // One step fills the broad phase with the static colliders.
        physics.step();
        let PhysicsWorld {
            islands,
            broad_phase,
            narrow_phase,
            bodies,
            colliders,
            impulse_joints,
            multibody_joints,
            ccd_solver,
            ..
        } = physics;
        Ok(Self {
            config: config.clone(),
            sets: Sets {
                islands,
                broad_phase,
                narrow_phase,
                bodies,
                colliders,
                impulse_joints,
                multibody_joints,
                ccd_solver,
            },
            ground,
        })
    }

    /// The settings it was built with.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// Number of static colliders (ground included).
    pub fn collider_count(&self) -> usize {
        self.sets.colliders.len()
    }

    fn restore_into(&self, physics: &mut PhysicsWorld) {
        let t = &self.sets;
        physics.islands = t.islands.clone();
        physics.broad_phase = t.broad_phase.clone();
        physics.narrow_phase = t.narrow_phase.clone();
        physics.bodies = t.bodies.clone();
        physics.colliders = t.colliders.clone();
        physics.impulse_joints = t.impulse_joints.clone();
        physics.multibody_joints = t.multibody_joints.clone();
        physics.ccd_solver = t.ccd_solver.clone();
        physics.physics_pipeline = PhysicsPipeline::new();
    }
}

impl World {
    /// Builds the static scene and spawns the car at `start` (a convenience for
    /// [`StaticWorld::new`] then [`World::from_static`]).
    pub fn new(
        spec: &VehicleSpec,
        scene: &StaticScene,
        config: &WorldConfig,
        start: Pose2,
    ) -> Result<Self, SimError> {
        let statics = Arc::new(StaticWorld::new(scene, config)?);
        Ok(Self::from_static(statics, spec, start))
    }

    /// A world on a shared static scene, with the car spawned at `start`.
    pub fn from_static(statics: Arc<StaticWorld>, spec: &VehicleSpec, start: Pose2) -> Self {
        let mut physics = empty_physics(&statics.config);
        statics.restore_into(&mut physics);
        let vehicle = spawn(spec, &mut physics, start);
        Self {
            config: statics.config.clone(),
            physics,
            ground: statics.ground,
            template: statics,
            spec: spec.clone(),
            vehicle,
        }
    }

    /// Replaces the static scene by `statics` (another town's, built with the same config),
    /// restores it and spawns a fresh car at `start`: a [`World::reset`] in another town.
    pub fn reset_in(&mut self, statics: Arc<StaticWorld>, start: Pose2) {
        self.ground = statics.ground;
        self.template = statics;
        self.reset(start);
    }

    /// Restores the static scene exactly as built and spawns a fresh car at `start`.
    pub fn reset(&mut self, start: Pose2) {
        self.template.restore_into(&mut self.physics);
        self.vehicle = spawn(&self.spec, &mut self.physics, start);
    }

    /// The settings.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The car.
    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    /// Read access to the Rapier world (bodies, colliders, narrow phase).
    pub fn physics(&self) -> &PhysicsWorld {
        &self.physics
    }

    /// The chassis body.
    fn chassis(&self) -> &RigidBody {
        &self.physics.bodies[self.vehicle.chassis()]
    }

    /// The chassis frame's pose projected on the ground plane.
    pub fn pose(&self) -> Pose2 {
        let pose = self.chassis().position();
        let fwd = pose.rotation * Vector::X;
        Pose2 {
            x: f64::from(pose.translation.x),
            y: f64::from(pose.translation.y),
            yaw: f64::from(fwd.y).atan2(f64::from(fwd.x)),
        }
    }

    /// The first sign that the simulation has diverged, as `(quantity, value)`: a non-finite
    /// or exploding chassis position (beyond [`DIVERGED_POSITION_M`]), orientation, linear
    /// velocity (beyond [`DIVERGED_SPEED_MS`]) or angular velocity (beyond
    /// [`DIVERGED_SPIN_RADS`]). `None` for a sane state. The bounds are far beyond anything a
    /// car reaches (a town is a few km, a car < 100 m/s), so they catch only blow-ups.
    pub fn divergence(&self) -> Option<(&'static str, f64)> {
        let body = self.chassis();
        let p = body.position();
        let t = p.translation;
        let q = p.rotation;
        let (v, w) = (body.linvel(), body.angvel());
        let norm = |x: f32, y: f32, z: f32| {
            (f64::from(x).powi(2) + f64::from(y).powi(2) + f64::from(z).powi(2)).sqrt()
        };
        let checks = [
            ("position, m", norm(t.x, t.y, t.z), DIVERGED_POSITION_M),
            (
                "orientation (quaternion norm)",
                norm(q.x, q.y, q.z).hypot(f64::from(q.w)),
                2.0,
            ),
            (
                "linear velocity, m/s",
                norm(v.x, v.y, v.z),
                DIVERGED_SPEED_MS,
            ),
            (
                "angular velocity, rad/s",
                norm(w.x, w.y, w.z),
                DIVERGED_SPIN_RADS,
            ),
        ];
        checks
            .into_iter()
            .find(|&(_, value, bound)| !(value.is_finite() && value <= bound))
            .map(|(what, value, _)| (what, value))
    }

    /// Sets the chassis's position (tests: a diverged state on demand).
    #[doc(hidden)]
    pub fn set_chassis_translation(&mut self, p: [f32; 3]) {
        let chassis = self.vehicle.chassis();
        self.physics.bodies[chassis].set_translation(Vector::new(p[0], p[1], p[2]), true);
    }

    /// The full 3D pose of the chassis frame.
    pub fn pose3(&self) -> Pose {
        *self.chassis().position()
    }

    /// The chassis's linear velocity in the world frame (x, y, z), m/s.
    pub fn velocity(&self) -> [f64; 3] {
        let v = self.chassis().linvel();
        [f64::from(v.x), f64::from(v.y), f64::from(v.z)]
    }

    /// Yaw rate, rad/s (+ = turning left).
    pub fn yaw_rate(&self) -> f64 {
        f64::from(self.chassis().angvel().z)
    }

    /// Forward speed along the chassis's x axis, m/s.
    pub fn forward_speed(&self) -> f64 {
        self.vehicle.forward_speed(&self.physics.bodies)
    }

    /// Velocity in the chassis frame projected on the ground: (forward, left), m/s.
    pub fn local_velocity(&self) -> [f64; 2] {
        let pose = self.pose();
        let [vx, vy, _] = self.velocity();
        let (s, c) = pose.yaw.sin_cos();
        [c * vx + s * vy, -s * vx + c * vy]
    }

    /// Advances one control step: `substeps` physics steps with the given commands. The
    /// commands must be finite and in [-1, 1] (the `Env` validates and clips actions).
    pub fn step(&mut self, steer: f64, throttle_brake: f64) -> ContactReport {
        let dt = self.config.physics_dt();
        let chassis = self.vehicle.chassis();
        let collider = self.vehicle.collider();
        let mut report = ContactReport::default();
        for _ in 0..self.config.substeps {
            let p = &mut self.physics;
            self.vehicle
                .apply_controls(&p.bodies, steer, throttle_brake, dt);
            let queries = p.broad_phase.as_query_pipeline_mut(
                p.narrow_phase.query_dispatcher(),
                &mut p.bodies,
                &mut p.colliders,
                QueryFilter::exclude_dynamic().exclude_rigid_body(chassis),
            );
            self.vehicle.update(dt, queries);
            self.vehicle.apply_drag(&mut p.bodies, dt);
            p.step();
            for pair in p.narrow_phase.contact_pairs_with(collider) {
                if !pair.has_any_active_contact() {
                    continue;
                }
                let other = if pair.collider1 == collider {
                    pair.collider2
                } else {
                    pair.collider1
                };
                match p.colliders.get(other).map(|c| c.user_data) {
                    Some(TAG_GROUND) => report.ground = true,
                    Some(TAG_CURB) => {
                        report.curb = true;
                        report.impulse += f64::from(pair.total_impulse_magnitude());
                    }
                    Some(TAG_PROP) => {
                        report.prop = true;
                        report.impulse += f64::from(pair.total_impulse_magnitude());
                    }
                    _ => {}
                }
            }
        }
        report
    }

    /// The ground collider.
    pub fn ground(&self) -> ColliderHandle {
        self.ground
    }
}

fn spawn(spec: &VehicleSpec, physics: &mut PhysicsWorld, start: Pose2) -> Vehicle {
    let z = Vehicle::spawn_height(spec);
    let pose = Pose::from_parts(
        Vector::new(start.x as f32, start.y as f32, z as f32),
        Rotation::from_rotation_z(start.yaw as f32),
    );
    Vehicle::spawn(
        spec,
        &mut physics.bodies,
        &mut physics.colliders,
        pose,
        |c| c,
    )
}
