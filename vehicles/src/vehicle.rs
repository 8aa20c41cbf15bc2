//! [`Vehicle`]: a [`VehicleSpec`] turned into a Rapier chassis body driven by rapier's
//! `DynamicRayCastVehicleController`.
//!
//! Like the controller, a `Vehicle` keeps handles, never references: the caller owns the
//! Rapier sets and hands them in on each call. One physics sub-step of length `dt` is
//!
//! 1. [`Vehicle::apply_controls`] (steering slew, drive, brake and rolling resistance on the
//!    wheels),
//! 2. [`Vehicle::update`] (the controller's wheel rays, suspension and tire impulses),
//! 3. [`Vehicle::apply_drag`] (aerodynamic drag on the chassis),
//! 4. the physics step.

use rapier3d::control::{DynamicRayCastVehicleController, WheelTuning};
use rapier3d::prelude::*;

use crate::spec::{GRAVITY, VehicleSpec};

/// Speeds below this count as standing still for drag and the power limit, m/s.
const STANDSTILL: f64 = 0.05;
/// The drive force fades to zero over this last stretch below the top speed, m/s.
const GOVERNOR_BAND: f64 = 2.0;

/// A spawned vehicle: its chassis body and collider handles, and its wheel controller.
#[derive(Clone, Debug)]
pub struct Vehicle {
    spec: VehicleSpec,
    chassis: RigidBodyHandle,
    collider: ColliderHandle,
    controller: DynamicRayCastVehicleController,
    /// Current steering angle at the wheels, rad (+ = left).
    steer: f64,
    /// Rolling resistance force per wheel, N.
    rolling_per_wheel: f64,
}

impl Vehicle {
    /// Height of the chassis frame's origin above flat ground at which the unloaded wheels
    /// just touch it, m. Spawn the chassis there; it settles by its static sag.
    pub fn spawn_height(spec: &VehicleSpec) -> f64 {
        spec.wheels
            .iter()
            .map(|w| w.radius - w.position[2])
            .fold(f64::MIN, f64::max)
    }

    /// Inserts the chassis (a dynamic body with the spec's mass properties and box collider)
    /// at `pose` (the chassis frame) and builds the wheel controller. The controller's axes
    /// are REP 103: up = z, forward = x. `collider_builder` lets the caller add collision
    /// groups or active events to the chassis collider.
    pub fn spawn(
        spec: &VehicleSpec,
        bodies: &mut RigidBodySet,
        colliders: &mut ColliderSet,
        pose: Pose,
        collider_builder: impl FnOnce(ColliderBuilder) -> ColliderBuilder,
    ) -> Self {
        let c = &spec.chassis;
        let v3 = |a: [f64; 3]| Vector::new(a[0] as f32, a[1] as f32, a[2] as f32);
        let body = RigidBodyBuilder::dynamic()
            .pose(pose)
            .additional_mass_properties(MassProperties::new(
                v3(c.center_of_mass),
                c.mass as f32,
                v3(c.inertia),
            ))
            .can_sleep(false)
            .ccd_enabled(true)
            .build();
        let chassis = bodies.insert(body);
        let [hx, hy, hz] = c.half_extents.map(|v| v as f32);
        let collider = collider_builder(
            ColliderBuilder::cuboid(hx, hy, hz)
                .translation(v3(c.box_center))
                .density(0.0)
                .friction(0.3),
        );
        let collider = colliders.insert_with_parent(collider, chassis, bodies);
        // Rapier computes mass properties at the first step; the wheel controller runs before
        // it and divides by them, so compute them now.
        bodies[chassis].recompute_mass_properties_from_colliders(colliders);

        let s = &spec.suspension;
        let tuning = WheelTuning {
            suspension_stiffness: s.stiffness as f32,
            suspension_compression: s.compression as f32,
            suspension_damping: s.relaxation as f32,
            max_suspension_travel: s.max_travel as f32,
            side_friction_stiffness: spec.tire.side_friction_stiffness as f32,
            friction_slip: spec.tire.friction_slip as f32,
            max_suspension_force: s.max_force as f32,
        };
        let mut controller = DynamicRayCastVehicleController::new(chassis);
        controller.index_up_axis = 2;
        controller.index_forward_axis = 0;
        for w in &spec.wheels {
            let mut hard_point = w.position;
            hard_point[2] += s.rest_length;
            // Forward = up x axle: with up = +z, the axle -y makes +x forward.
            controller.add_wheel(
                v3(hard_point),
                -Vector::Z,
                -Vector::Y,
                s.rest_length as f32,
                w.radius as f32,
                &tuning,
            );
        }
        let rolling_per_wheel =
            spec.resistance.rolling_coefficient * c.mass * GRAVITY / spec.wheels.len() as f64;
        Self {
            spec: spec.clone(),
            chassis,
            collider,
            controller,
            steer: 0.0,
            rolling_per_wheel,
        }
    }

    /// The spec this vehicle was built from.
    pub fn spec(&self) -> &VehicleSpec {
        &self.spec
    }

    /// The chassis body.
    pub fn chassis(&self) -> RigidBodyHandle {
        self.chassis
    }

    /// The chassis collider.
    pub fn collider(&self) -> ColliderHandle {
        self.collider
    }

    /// Rapier's wheel controller (read only: wheel contacts, suspension lengths, impulses).
    pub fn controller(&self) -> &DynamicRayCastVehicleController {
        &self.controller
    }

    /// Current steering angle at the steered wheels, rad (+ = left).
    pub fn steering_angle(&self) -> f64 {
        self.steer
    }

    /// Resets the steering angle (for a re-spawn).
    pub fn reset_steering(&mut self) {
        self.steer = 0.0;
        for w in self.controller.wheels_mut() {
            w.steering = 0.0;
            w.engine_force = 0.0;
            w.brake = 0.0;
        }
    }

    /// Forward speed of the chassis along its x axis, m/s (negative when rolling backwards).
    pub fn forward_speed(&self, bodies: &RigidBodySet) -> f64 {
        let body = &bodies[self.chassis];
        let fwd = body.position().rotation * Vector::X;
        f64::from(fwd.dot(body.linvel()))
    }

    /// The drive force at `speed` (m/s) and full throttle, N: min(Σ torque/radius,
    /// power/speed), faded to zero over the last 2 m/s below the top speed.
    pub fn drive_force(&self, speed: f64) -> f64 {
        let d = &self.spec.drive;
        let v = speed.abs().max(STANDSTILL);
        let f = self.spec.max_drive_force().min(d.max_power / v);
        let governor = ((d.top_speed - speed.abs()) / GOVERNOR_BAND).clamp(0.0, 1.0);
        f * governor
    }

    /// Sets the wheels for one sub-step of `dt` seconds from normalised commands, which must
    /// be finite and in [-1, 1] (the caller validates and clips): `steer` (+ = left, times the
    /// steering limit; the angle slews at most at the steering rate) and `throttle_brake`
    /// (> 0 drive, < 0 brake). Rolling resistance acts as a brake on every wheel, and is
    /// subtracted from the drive force on driven wheels.
    pub fn apply_controls(
        &mut self,
        bodies: &RigidBodySet,
        steer: f64,
        throttle_brake: f64,
        dt: f64,
    ) {
        let spec = &self.spec;
        let target = steer.clamp(-1.0, 1.0) * spec.max_steer;
        let max_delta = spec.steer_rate * dt;
        self.steer += (target - self.steer).clamp(-max_delta, max_delta);

        let speed = self.forward_speed(bodies);
        let throttle = throttle_brake.clamp(0.0, 1.0);
        let brake = (-throttle_brake).clamp(0.0, 1.0);
        let drive = throttle * self.drive_force(speed);
        let total_torque_per_radius = spec.max_drive_force();
        let brake_per_wheel = brake * spec.drive.brake_force / spec.wheels.len() as f64;
        for (wheel, ws) in self.controller.wheels_mut().iter_mut().zip(&spec.wheels) {
            if ws.steered {
                wheel.steering = self.steer as f32;
            }
            let share = ws.drive_torque / ws.radius / total_torque_per_radius;
            let net = drive * share - self.rolling_per_wheel;
            if net > 0.0 {
                wheel.engine_force = net as f32;
                wheel.brake = 0.0;
            } else {
                wheel.engine_force = 0.0;
                // Rapier's brake is the largest impulse per update, N·s.
                wheel.brake = ((brake_per_wheel - net.min(0.0)) * dt) as f32;
            }
        }
    }

    /// Runs the wheel controller for one sub-step: wheel rays, suspension and tire impulses.
    /// `queries` must exclude the chassis (or the wheel rays hit the car itself).
    pub fn update(&mut self, dt: f64, queries: QueryPipelineMut<'_>) {
        self.controller.update_vehicle(dt as f32, queries);
    }

    /// Applies aerodynamic drag (½ ρ Cd A v², against the horizontal velocity) for one
    /// sub-step of `dt` seconds, as an impulse at the centre of mass.
    pub fn apply_drag(&self, bodies: &mut RigidBodySet, dt: f64) {
        let r = &self.spec.resistance;
        let body = &mut bodies[self.chassis];
        let v = body.linvel();
        let vh = Vector::new(v.x, v.y, 0.0);
        let speed = f64::from(vh.length());
        if speed < STANDSTILL {
            return;
        }
        let force = 0.5 * r.air_density * r.drag_coefficient * r.frontal_area * speed * speed;
        let impulse = (force * dt).min(self.spec.chassis.mass * speed);
        body.apply_impulse(-vh / speed as f32 * impulse as f32, false);
    }
}
