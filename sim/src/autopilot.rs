//! [`Autopilot`]: the rule-based expert that drives an episode's route.
//!
//! It reads the privileged state a learned policy never sees (the route, the car's pose and
//! speed, the vehicle's geometry) and acts only through the `[steer, throttle_brake]`
//! [`Action`] a learner has: no teleporting, no touching the physics.
//!
//! - **Steering: pure pursuit** from the rear axle on a *driving line*. The look-ahead
//!   distance grows with speed, `L = clamp(lookahead_min_m + lookahead_time_s · v,
//!   lookahead_min_m, lookahead_max_m)`, and the wheel angle is `δ = atan(2 · wheelbase ·
//!   sin α / L)`, α the angle between the car's heading and the look-ahead point, commanded as
//!   `δ / max_steer`.
//! - **The driving line** is the route path (the route lanes' centerlines joined, junction
//!   connections included) shifted towards the inside of each curve by the *swept-path
//!   offset* `f² κ / (4 (1 + h κ))`: f the distance from the rear axle to the front bumper,
//!   h the half width, κ the path curvature. A body whose rear axle runs on a circle of radius
//!   r sweeps from `r − h` (inner side at the rear axle) to `sqrt((r + h)² + f²)` (outer front
//!   corner); that offset centres this band on the path. Without it a long vehicle's outer
//!   front corner hits the curb at the exit of a left turn (the van failed every left turn at
//!   a junction: 60% success on town1). Traffic drives on the right, so the inside of a right
//!   curve is the near curb: the offset is applied with gain `swept_path_gain_left` (1.75) in
//!   left curves and `swept_path_gain_right` (0) in right ones. In the 90° junction turns
//!   of the shipped towns (left radius ≥ 9.3 m) the sedan's line is at most ~0.6 m inside
//!   the centerline, the van's ~0.95 m.
//! - **Speed: a target profile and a PID.** At the start of an episode the route is sampled
//!   every [`AutopilotConfig::profile_step_m`]; each sample gets a speed limit
//!   `min(cruise, sqrt(max_lateral_accel / |κ|))` (κ the path curvature over ±
//!   [`AutopilotConfig::curvature_window_m`]), capped at `junction_speed_kmh` on junction
//!   connections, and 0 at the goal (not on a lap, which ends with a flying finish: a policy
//!   that learned the expert's braking there stopped short of the line). A backward pass `v_i = min(v_i, sqrt(v_{i+1}² + 2 · decel
//!   · ds))` turns the limits into a profile the car can brake along, so it slows *before*
//!   turns, junctions and the goal. The target is the profile [`AutopilotConfig::preview_s`]
//!   ahead of the car, never below `creep_speed_kmh` before the goal (so it never stops
//!   short of it). A PID on the speed error gives `throttle_brake`; brake commands are
//!   scaled by `brake_gain` because the brakes are about three times stronger than the
//!   engine.
//! - **Optional steering noise** ([`SteerNoise`], CARLA style, for dataset diversity):
//!   seeded triangular perturbations of 0.5-2 s added to the steering. The expert keeps
//!   correcting from the perturbed state; [`AutopilotOutput`] gives both the *expert* action
//!   (what a dataset records) and the *applied* one (what the env steps with).
//!
//! Deterministic: the action depends only on the config, the env's state and, with noise, the
//! noise seed and the episode's seed.
//!
//! It lives in the simulator, not with the learners, for the reason CARLA's autopilot lives in
//! its server: it is privileged ground truth of the world, and every front end (the `ocirl`
//! learners, the Python package, which carries no libtorch) asks the same one.

use crate::seed::keyed;
use crate::{Action, Env};
use ocirl_towns::geom::{dir, wrap_angle};
use ocirl_towns::{Polyline, Route};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Errors of the autopilot: a bad parameter, or an action it computed that is not finite.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AutopilotError {
    /// A parameter out of range, naming it.
    #[error("policy config: {0}")]
    Config(String),
    /// A non-finite expert or applied action, naming the step and the episode's seed.
    #[error("policy: {0}")]
    NonFinite(String),
}

/// Every parameter of the autopilot. Serde; `Default` gives the values it was tuned with
/// (tuned on `town1`, `figure8` and generated towns `seed:1000` to `seed:1004`; see the
/// `autopilot_bar` example).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutopilotConfig {
    /// Target speed on straights, km/h (default 30).
    pub cruise_speed_kmh: f64,
    /// Speed cap on junction connections, straight ones included, km/h (default 22).
    pub junction_speed_kmh: f64,
    /// Lateral acceleration allowed in curves, m/s² (default 2.0): the curve speed limit is
    /// `sqrt(max_lateral_accel / |κ|)`. Lower = slower into turns.
    pub max_lateral_accel: f64,
    /// Deceleration the speed profile plans with, m/s² (default 2.0). Lower = brakes earlier
    /// and more gently.
    pub decel: f64,
    /// Floor of the target speed before the goal, km/h (default 4): the car never plans to
    /// stop short of the goal.
    pub creep_speed_kmh: f64,
    /// Spacing of the speed profile's samples along the route, m (default 0.5).
    pub profile_step_m: f64,
    /// Half-window over which the path curvature is measured, m (default 2.5).
    pub curvature_window_m: f64,
    /// How far ahead (in time at the current speed) the target speed is read from the
    /// profile, s (default 0.5): compensates the speed loop's lag.
    pub preview_s: f64,
    /// Gain on the swept-path offset of the driving line in left curves (default 1.75; 0 = drive
    /// the route's centerline itself). See the module docs.
    pub swept_path_gain_left: f64,
    /// The same in right curves (default 0: traffic drives on the right, so a right curve's
    /// inside is the near curb, and cutting in towards it gains nothing).
    pub swept_path_gain_right: f64,
    /// Largest offset of the driving line from the centerline, m (default 1.0).
    pub max_line_offset_m: f64,
    /// Shortest pure-pursuit look-ahead, m (default 3.5).
    pub lookahead_min_m: f64,
    /// Look-ahead per m/s of speed, s (default 0.45).
    pub lookahead_time_s: f64,
    /// Longest look-ahead, m (default 12).
    pub lookahead_max_m: f64,
    /// Speed PID: proportional gain, per m/s of speed error (default 0.5).
    pub speed_kp: f64,
    /// Speed PID: integral gain, per m of accumulated speed error (default 0.15).
    pub speed_ki: f64,
    /// Speed PID: derivative gain, per m/s² (default 0.0).
    pub speed_kd: f64,
    /// Bound of the integral term's contribution, in throttle units (default 0.4).
    pub integral_limit: f64,
    /// Factor on negative (brake) commands, 0..1 (default 0.4): full brake is about three
    /// times the engine's force.
    pub brake_gain: f64,
    /// Steering noise for dataset diversity; absent (default) = none.
    pub noise: Option<SteerNoise>,
}

impl Default for AutopilotConfig {
    fn default() -> Self {
        Self {
            cruise_speed_kmh: 30.0,
            junction_speed_kmh: 22.0,
            max_lateral_accel: 2.0,
            decel: 2.0,
            creep_speed_kmh: 4.0,
            profile_step_m: 0.5,
            curvature_window_m: 2.5,
            preview_s: 0.5,
            swept_path_gain_left: 1.75,
            swept_path_gain_right: 0.0,
            max_line_offset_m: 1.0,
            lookahead_min_m: 3.5,
            lookahead_time_s: 0.45,
            lookahead_max_m: 12.0,
            speed_kp: 0.5,
            speed_ki: 0.15,
            speed_kd: 0.0,
            integral_limit: 0.4,
            brake_gain: 0.4,
            noise: None,
        }
    }
}

impl AutopilotConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), AutopilotError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        let checks = [
            ("cruise_speed_kmh", pos(self.cruise_speed_kmh)),
            ("junction_speed_kmh", pos(self.junction_speed_kmh)),
            ("max_lateral_accel", pos(self.max_lateral_accel)),
            ("decel", pos(self.decel)),
            ("creep_speed_kmh", pos(self.creep_speed_kmh)),
            ("profile_step_m", pos(self.profile_step_m)),
            ("curvature_window_m", pos(self.curvature_window_m)),
            ("preview_s", nonneg(self.preview_s)),
            ("swept_path_gain_left", nonneg(self.swept_path_gain_left)),
            ("swept_path_gain_right", nonneg(self.swept_path_gain_right)),
            ("max_line_offset_m", nonneg(self.max_line_offset_m)),
            ("lookahead_min_m", pos(self.lookahead_min_m)),
            ("lookahead_time_s", nonneg(self.lookahead_time_s)),
            (
                "lookahead_max_m",
                pos(self.lookahead_max_m) && self.lookahead_max_m >= self.lookahead_min_m,
            ),
            ("speed_kp", nonneg(self.speed_kp)),
            ("speed_ki", nonneg(self.speed_ki)),
            ("speed_kd", nonneg(self.speed_kd)),
            ("integral_limit", nonneg(self.integral_limit)),
            (
                "brake_gain",
                self.brake_gain > 0.0 && self.brake_gain <= 1.0,
            ),
        ];
        for (key, ok) in checks {
            if !ok {
                return Err(AutopilotError::Config(format!(
                    "autopilot `{key}` is out of range"
                )));
            }
        }
        if let Some(n) = &self.noise {
            n.validate()?;
        }
        Ok(())
    }
}

/// CARLA-style steering noise: now and then a triangular perturbation of the steering
/// command (rising to its peak at mid-duration and back to 0), which the expert then
/// corrects. Seeded from `seed` and the episode's seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SteerNoise {
    /// Chance per second that a perturbation starts while none is active, 1/s (default 0.2:
    /// one every ~5 s of driving).
    pub rate_hz: f64,
    /// Shortest perturbation, s (default 0.5).
    pub min_duration_s: f64,
    /// Longest perturbation, s (default 2.0).
    pub max_duration_s: f64,
    /// Largest peak, in steering-command units (default 0.15: at 30 km/h about 2 m/s² of
    /// lateral acceleration at the peak; the sedan still succeeds in 99.8% of episodes, 0.3
    /// drops it to 93%); each peak is uniform in [0.5, 1] × this, left or right at random.
    pub max_amplitude: f64,
    /// Seed of the noise; mixed with each episode's seed (default 0).
    pub seed: u64,
}

impl Default for SteerNoise {
    fn default() -> Self {
        Self {
            rate_hz: 0.2,
            min_duration_s: 0.5,
            max_duration_s: 2.0,
            max_amplitude: 0.15,
            seed: 0,
        }
    }
}

impl SteerNoise {
    fn validate(&self) -> Result<(), AutopilotError> {
        let ok = self.rate_hz.is_finite()
            && self.rate_hz >= 0.0
            && self.min_duration_s.is_finite()
            && self.min_duration_s > 0.0
            && self.max_duration_s.is_finite()
            && self.max_duration_s >= self.min_duration_s
            && self.max_amplitude.is_finite()
            && (0.0..=2.0).contains(&self.max_amplitude);
        if ok {
            Ok(())
        } else {
            Err(AutopilotError::Config(format!(
                "autopilot noise out of range: {self:?}"
            )))
        }
    }
}

/// One control step of the autopilot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct AutopilotOutput {
    /// The expert's action for the current state: what a demonstration dataset records.
    pub expert: Action,
    /// The action to step the env with: `expert` plus the steering noise (clipped); equal to
    /// `expert` without noise.
    pub applied: Action,
    /// The steering noise added this step (0 without noise).
    pub noise: f32,
    /// The target speed of this step, m/s.
    pub target_speed: f64,
}

/// The plan of one episode: the route and its speed profile.
#[derive(Clone, Debug)]
struct EpisodePlan {
    /// The route the plan was made for (to notice an auto-reset to another route).
    route: Route,
    /// Target speed at route s = `i · profile_step_m`, m/s.
    profile: Vec<f64>,
    /// The driving line the rear axle follows.
    line: Polyline,
    /// Arc length of the rear axle's projection on `line`, m (the projection hint).
    s_rear: f64,
    /// Speed PID state.
    integral: f64,
    last_error: Option<f64>,
    /// Noise state.
    rng: Option<ChaCha8Rng>,
    /// Active perturbation: (elapsed s, duration s, signed peak).
    perturbation: Option<(f64, f64, f64)>,
    /// Whether `control` has run on this plan.
    driven: bool,
}

/// The rule-based expert (see the module docs).
#[derive(Clone, Debug)]
pub struct Autopilot {
    config: AutopilotConfig,
    plan: Option<EpisodePlan>,
}

impl Autopilot {
    /// An autopilot with these parameters (checked).
    pub fn new(config: AutopilotConfig) -> Result<Self, AutopilotError> {
        config.validate()?;
        Ok(Self { config, plan: None })
    }

    /// The parameters.
    pub fn config(&self) -> &AutopilotConfig {
        &self.config
    }

    /// Plans the env's current episode (its route and speed profile) and clears the
    /// controller state. [`Autopilot::control`] does this by itself on an episode's first
    /// step (also after a `VecEnv` auto-reset), so calling it is optional.
    pub fn reset(&mut self, env: &Env) {
        let route = env.route().clone();
        let curvature = curvature(&route, &self.config);
        // A lap ends with a flying finish: the line is crossed at speed, not stopped at.
        let stop_at_goal = env.config().episode.kind != crate::EpisodeKind::Lap;
        let profile = speed_profile(&route, &curvature, stop_at_goal, &self.config);
        let line = driving_line(&route, &curvature, env, &self.config);
        // Near the car's route position: a lap's line ends where it starts, and the rear
        // axle, behind the start, is nearest to the line's end.
        let s_car = env.measurements().route_s;
        let s_rear = line
            .project_window(rear_axle(env), s_car - 30.0, s_car + 60.0)
            .0;
        let rng = self.config.noise.as_ref().map(|n| {
            // One stream per noise seed, one seed per episode.
            ChaCha8Rng::seed_from_u64(keyed(n.seed, env.info().seed))
        });
        self.plan = Some(EpisodePlan {
            route,
            profile,
            line,
            s_rear,
            integral: 0.0,
            last_error: None,
            rng,
            perturbation: None,
            driven: false,
        });
    }

    /// The speed profile of the current plan: target speed every
    /// [`AutopilotConfig::profile_step_m`] along the route, m/s (empty before a plan).
    pub fn profile(&self) -> &[f64] {
        self.plan.as_ref().map_or(&[], |p| &p.profile)
    }

    /// [`Autopilot::control`], checked before anything applies it: a non-finite expert or
    /// applied action is an error naming the autopilot and the step (an autopilot bug, or a
    /// state the simulator should already have reported as diverged), never passed on to be
    /// blamed on "the action".
    pub fn checked_control(&mut self, env: &Env) -> Result<AutopilotOutput, AutopilotError> {
        let out = self.control(env);
        for (which, a) in [("expert", out.expert), ("applied", out.applied)] {
            if let Err(e) = a.validated() {
                return Err(AutopilotError::NonFinite(format!(
                    "the autopilot computed a non-finite {which} action at step {} of the episode \
                     (seed {}): {e}",
                    env.info().steps,
                    env.info().seed
                )));
            }
        }
        Ok(out)
    }

    /// One control step: the expert and applied actions for the env's current state.
    pub fn control(&mut self, env: &Env) -> AutopilotOutput {
        // Replan on a new episode (also after a `VecEnv` auto-reset) unless `reset` just
        // planned it, and whenever the plan is for another route.
        let fresh = env.info().steps == 0;
        let stale = self.plan.as_ref().is_none_or(|p| {
            (fresh && p.driven)
                || p.route.length() != env.route().length()
                || p.route.start != env.route().start
        });
        if stale {
            self.reset(env);
        }
        let c = &self.config;
        let plan = self.plan.as_mut().expect("planned above");
        plan.driven = true;
        let dt = env.control_dt();
        let spec = env.vehicle_spec();
        let wheelbase = spec.wheelbase();
        let pose = env.pose();
        let v = env.speed();
        let route = &plan.route;
        let length = route.length();

        // Steering: pure pursuit from the rear axle on the driving line.
        let rear = rear_axle(env);
        let line = &plan.line;
        let s_rear = line
            .project_window(rear, plan.s_rear - 30.0, plan.s_rear + 60.0)
            .0;
        plan.s_rear = s_rear;
        let lookahead = (c.lookahead_min_m + c.lookahead_time_s * v.max(0.0))
            .clamp(c.lookahead_min_m, c.lookahead_max_m);
        let target = point_along(line, s_rear + lookahead);
        let (dx, dy) = (target[0] - rear[0], target[1] - rear[1]);
        let dist = dx.hypot(dy).max(1e-6);
        let alpha = wrap_angle(dy.atan2(dx) - pose.yaw);
        let delta = (2.0 * wheelbase * alpha.sin() / dist).atan();
        let steer = (delta / spec.max_steer).clamp(-1.0, 1.0);

        // Speed: profile ahead, PID.
        let s_car = env.measurements().route_s;
        let s_read = s_car + c.preview_s * v.max(0.0);
        let mut v_target = sample(&plan.profile, c.profile_step_m, s_read).min(sample(
            &plan.profile,
            c.profile_step_m,
            s_car,
        ));
        if s_car < length {
            v_target = v_target.max(c.creep_speed_kmh / 3.6);
        }
        let error = v_target - v;
        let derivative = plan.last_error.map_or(0.0, |e| (error - e) / dt);
        plan.last_error = Some(error);
        let p_term = c.speed_kp * error + c.speed_kd * derivative;
        let mut u = p_term + plan.integral;
        // Anti-windup: integrate only while the command is not saturated that way.
        if !((u >= 1.0 && error > 0.0) || (u <= -1.0 && error < 0.0)) {
            plan.integral = (plan.integral + c.speed_ki * error * dt)
                .clamp(-c.integral_limit, c.integral_limit);
            u = p_term + plan.integral;
        }
        if u < 0.0 {
            u *= c.brake_gain;
        }
        let expert = Action::new(steer as f32, u.clamp(-1.0, 1.0) as f32);

        // Noise.
        let mut noise = 0.0f64;
        if let (Some(n), Some(rng)) = (&c.noise, plan.rng.as_mut()) {
            if plan.perturbation.is_none() && rng.random::<f64>() < n.rate_hz * dt {
                let duration = rng.random_range(n.min_duration_s..=n.max_duration_s);
                let peak = n.max_amplitude * rng.random_range(0.5..=1.0);
                let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                plan.perturbation = Some((0.0, duration, sign * peak));
            }
            if let Some((elapsed, duration, peak)) = plan.perturbation {
                // The triangle sampled at the middle of this control step.
                let x = ((elapsed + 0.5 * dt) / duration).min(1.0);
                noise = peak * (1.0 - (2.0 * x - 1.0).abs());
                let elapsed = elapsed + dt;
                plan.perturbation = (elapsed < duration).then_some((elapsed, duration, peak));
            }
        }
        let applied = Action::new(
            (f64::from(expert.steer) + noise).clamp(-1.0, 1.0) as f32,
            expert.throttle_brake,
        );
        AutopilotOutput {
            expert,
            applied,
            noise: noise as f32,
            target_speed: v_target,
        }
    }
}

/// The rear axle's position along the chassis x axis, m (the rearmost unsteered wheels).
fn rear_axle_x(env: &Env) -> f64 {
    env.vehicle_spec()
        .wheels
        .iter()
        .filter(|w| !w.steered)
        .map(|w| w.position[0])
        .fold(f64::MAX, f64::min)
}

/// The rear axle's centre on the ground plane, m.
fn rear_axle(env: &Env) -> [f64; 2] {
    let x = rear_axle_x(env);
    let pose = env.pose();
    let (s, c) = pose.yaw.sin_cos();
    [pose.x + c * x, pose.y + s * x]
}

/// The polyline's point at `s`, extended straight past its end along the last heading.
fn point_along(path: &Polyline, s: f64) -> [f64; 2] {
    let length = path.length();
    if s <= length {
        return path.point_at(s);
    }
    let end = path.point_at(length);
    let d = dir(path.heading_at(length));
    [end[0] + d[0] * (s - length), end[1] + d[1] * (s - length)]
}

/// Linear interpolation of a profile sampled every `ds` (clamped at both ends).
fn sample(profile: &[f64], ds: f64, s: f64) -> f64 {
    let Some(&last) = profile.last() else {
        return 0.0;
    };
    let x = (s / ds).max(0.0);
    let i = x.floor() as usize;
    if i + 1 >= profile.len() {
        return last;
    }
    let t = x - i as f64;
    profile[i] * (1.0 - t) + profile[i + 1] * t
}

/// The route's signed curvature (+ = turning left), 1/m, sampled every `profile_step_m`:
/// the heading change over ± `curvature_window_m` (clamped at the ends) over twice the
/// window.
fn curvature(route: &Route, c: &AutopilotConfig) -> Vec<f64> {
    let path = route.path();
    let length = path.length();
    let ds = c.profile_step_m;
    let n = (length / ds).ceil() as usize + 1;
    let w = c.curvature_window_m;
    (0..n)
        .map(|i| {
            let s = (i as f64 * ds).min(length);
            let (a, b) = ((s - w).max(0.0), (s + w).min(length));
            if b > a {
                wrap_angle(path.heading_at(b) - path.heading_at(a)) / (2.0 * w)
            } else {
                0.0
            }
        })
        .collect()
}

/// The driving line: the route's centerline shifted towards the inside of each curve by the
/// swept-path offset `gain · f² κ / (4 (1 + h κ))` (module docs), at most `max_line_offset_m`.
fn driving_line(route: &Route, curvature: &[f64], env: &Env, c: &AutopilotConfig) -> Polyline {
    let path = route.path();
    let length = path.length();
    let chassis = &env.vehicle_spec().chassis;
    let front = chassis.box_center[0] + chassis.half_extents[0] - rear_axle_x(env);
    let half_width = chassis.half_extents[1];
    let points = curvature
        .iter()
        .enumerate()
        .map(|(i, &k)| {
            let s = (i as f64 * c.profile_step_m).min(length);
            let p = path.point_at(s);
            let gain = if k > 0.0 {
                c.swept_path_gain_left
            } else {
                c.swept_path_gain_right
            };
            let offset = (gain * front * front * k / (4.0 * (1.0 + half_width * k.abs())))
                .clamp(-c.max_line_offset_m, c.max_line_offset_m);
            let [dx, dy] = dir(path.heading_at(s));
            [p[0] - dy * offset, p[1] + dx * offset]
        })
        .collect();
    Polyline::new(points)
}

/// The route's target speed profile, m/s, sampled every `profile_step_m` (module docs).
fn speed_profile(
    route: &Route,
    curvature: &[f64],
    stop_at_goal: bool,
    c: &AutopilotConfig,
) -> Vec<f64> {
    let length = route.length();
    let ds = c.profile_step_m;
    let n = curvature.len();
    let cruise = c.cruise_speed_kmh / 3.6;
    let junction = c.junction_speed_kmh / 3.6;
    let mut v: Vec<f64> = (0..n)
        .map(|i| {
            let s = (i as f64 * ds).min(length);
            let kappa = curvature[i].abs();
            let mut lim = cruise;
            if kappa > 1e-9 {
                lim = lim.min((c.max_lateral_accel / kappa).sqrt());
            }
            // Junction connections, with the car's length of margin on either side.
            let in_junction = route
                .junctions()
                .iter()
                .any(|j| s >= j.entry - 2.0 && s <= j.exit + 2.0);
            if in_junction {
                lim = lim.min(junction);
            }
            lim
        })
        .collect();
    if let Some(last) = v.last_mut().filter(|_| stop_at_goal) {
        *last = 0.0;
    }
    for i in (0..n.saturating_sub(1)).rev() {
        let reach = (v[i + 1] * v[i + 1] + 2.0 * c.decel * ds).sqrt();
        v[i] = v[i].min(reach);
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profile_sampling_interpolates_and_clamps() {
        let p = [0.0, 2.0, 4.0];
        assert_eq!(sample(&p, 0.5, 0.25), 1.0);
        assert_eq!(sample(&p, 0.5, -3.0), 0.0);
        assert_eq!(sample(&p, 0.5, 9.0), 4.0);
        assert_eq!(sample(&[], 0.5, 1.0), 0.0);
    }

    #[test]
    fn config_validation_names_the_field() {
        let c = AutopilotConfig {
            decel: -1.0,
            ..AutopilotConfig::default()
        };
        let e = Autopilot::new(c).unwrap_err().to_string();
        assert!(e.contains("`decel`"), "{e}");
        assert!(Autopilot::new(AutopilotConfig::default()).is_ok());
        let toml_like = serde_json::to_string(&AutopilotConfig::default()).unwrap();
        let back: AutopilotConfig = serde_json::from_str(&toml_like).unwrap();
        assert_eq!(back, AutopilotConfig::default());
    }
}
