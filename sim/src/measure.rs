//! [`Measurements`]: what the env measures about the car every step, and `Env::measure`,
//! which takes them after each step (and at a reset) and decides whether the episode ended.

use ocirl_towns::{Area, Command};
use serde::{Deserialize, Serialize};

use crate::world::ContactReport;
use crate::{Action, EndReason, Env, EpisodeKind, RewardKind};

/// One step's measurements. The reward ([`crate::reward()`]) reads a few of them; the
/// observation vector holds normalised copies ([`crate::obs_layout`]); `info` carries them all.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measurements {
    /// Forward speed, m/s (negative when rolling backwards).
    pub speed: f64,
    /// Sideways speed in the chassis frame, m/s (+ = sliding left).
    pub lateral_speed: f64,
    /// Yaw rate, rad/s (+ = turning left).
    pub yaw_rate: f64,
    /// Heading error to the lane (the route's lane when there is a route), rad, in (−π, π]
    /// (+ = car points left of the lane direction).
    pub heading_error: f64,
    /// Signed lateral offset from that lane's centre, m (+ = left).
    pub lateral_offset: f64,
    /// Half that lane's width, m.
    pub half_lane_width: f64,
    /// Fraction of the car's footprint in a lane of the opposite direction, 0..1. Junction
    /// area never counts (driving along a connection is not an invasion).
    pub other_lane_fraction: f64,
    /// Fraction of the car's footprint off the drivable surface (sidewalk or off-road), 0..1.
    pub off_road_fraction: f64,
    /// Any chassis contact other than the ground during the step.
    pub collision: bool,
    /// Chassis contact impulse during the step (sum over sub-steps), N·s.
    pub collision_impulse: f64,
    /// The applied (clipped) steering command of this step, [-1, 1].
    pub steer: f64,
    /// The applied (clipped) throttle/brake command of this step, [-1, 1].
    pub throttle_brake: f64,
    /// The car has left the track: off the drivable area past the grace period, or driving
    /// backwards (eq. 9's end condition).
    pub off_track: bool,
    /// Heading more than 90° away from the route direction.
    pub backwards: bool,
    /// Distance driven along the route, m.
    pub route_s: f64,
    /// Route progress, `route_s / route length`, 0..1.
    pub route_progress: f64,
    /// Distance left along the route to the goal, m.
    pub distance_to_goal: f64,
    /// Next high-level command (CARLA conditional imitation).
    pub command: Command,
    /// Distance to the next junction's entry (0 inside it; to the goal with FollowLane), m.
    pub command_distance: f64,
}

impl Default for Measurements {
    fn default() -> Self {
        Self {
            speed: 0.0,
            lateral_speed: 0.0,
            yaw_rate: 0.0,
            heading_error: 0.0,
            lateral_offset: 0.0,
            half_lane_width: 0.0,
            other_lane_fraction: 0.0,
            off_road_fraction: 0.0,
            collision: false,
            collision_impulse: 0.0,
            steer: 0.0,
            throttle_brake: 0.0,
            off_track: false,
            backwards: false,
            route_s: 0.0,
            route_progress: 0.0,
            distance_to_goal: 0.0,
            command: Command::FollowLane,
            command_distance: 0.0,
        }
    }
}

impl Env {
    /// Measurements, episode ends and success for the state after a step.
    pub(crate) fn measure(&mut self, contact: ContactReport, a: Action, dt: f64) {
        let town = &*self.assets.towns[self.town_index].town;
        let e = &self.config.episode;
        let pose = self.world.pose();
        let [v_fwd, v_left] = self.world.local_velocity();
        let p = [pose.x, pose.y];
        let rp = self.route.project(p, Some(self.route_s));
        self.route_s = rp.s;
        let heading_error = wrap(pose.yaw - rp.heading);
        let half_lane_width = 0.5 * town.lane(rp.lane).width;

        // Footprint fractions.
        let (s, c) = pose.yaw.sin_cos();
        let (mut other, mut off) = (0usize, 0usize);
        for q in &self.footprint {
            let w = [pose.x + c * q[0] - s * q[1], pose.y + s * q[0] + c * q[1]];
            match town.area(w) {
                Area::Lane { heading, .. } => {
                    if (heading - rp.heading).cos() < 0.0 {
                        other += 1;
                    }
                }
                Area::Junction(_) => {}
                Area::Sidewalk | Area::Offroad => off += 1,
            }
        }
        let n = self.footprint.len() as f64;
        let other_lane_fraction = other as f64 / n;
        let off_road_fraction = off as f64 / n;

        // Collisions over the window.
        if self.impulses.len() == self.window_len {
            self.impulses.pop_front();
        }
        self.impulses.push_back(contact.impulse);
        let window_impulse: f64 = self.impulses.iter().sum();
        if contact.any() && v_fwd.abs() < 0.5 {
            self.stuck_time += dt;
        } else {
            self.stuck_time = 0.0;
        }
        let blocking = contact.any()
            && (window_impulse >= self.blocking_impulse()
                || self.stuck_time >= e.stuck_time_s - 1e-9);

        if off_road_fraction >= e.off_road_threshold {
            self.off_road_time += dt;
        } else {
            self.off_road_time = 0.0;
        }
        let backwards = heading_error.abs() > std::f64::consts::FRAC_PI_2;
        let length = self.route.length();
        let goal = rp.s >= length - e.goal_tolerance;
        let started = dt > 0.0;
        let end = if !started {
            None
        } else if blocking {
            Some(EndReason::Collision)
        } else if self.off_road_time > e.off_road_grace_s {
            Some(EndReason::OffRoad)
        } else if backwards {
            Some(EndReason::Backwards)
        } else if rp.distance > e.max_route_deviation {
            Some(EndReason::LeftRoute)
        } else if goal && e.kind != EpisodeKind::Duration {
            Some(EndReason::GoalReached)
        } else if goal {
            Some(EndReason::RouteExhausted)
        } else if self.info.time >= self.time_limit - 1e-9 {
            Some(EndReason::TimeLimit)
        } else {
            None
        };
        let off_track = matches!(
            end,
            Some(EndReason::OffRoad | EndReason::Backwards | EndReason::LeftRoute)
        );
        let (command, command_distance) = self.route.next_command(rp.s);
        self.info.measurements = Measurements {
            speed: v_fwd,
            lateral_speed: v_left,
            yaw_rate: self.world.yaw_rate(),
            heading_error,
            lateral_offset: rp.lateral,
            half_lane_width,
            other_lane_fraction,
            off_road_fraction,
            collision: contact.any(),
            collision_impulse: contact.impulse,
            steer: f64::from(a.steer),
            throttle_brake: f64::from(a.throttle_brake),
            off_track,
            backwards,
            route_s: rp.s,
            route_progress: (rp.s / length).clamp(0.0, 1.0),
            distance_to_goal: (length - rp.s).max(0.0),
            command,
            command_distance,
        };
        self.info.contact = contact;
        self.info.window_impulse = window_impulse;
        self.info.blocking_collision = blocking;
        self.info.end = end;
        self.info.success = matches!(
            (end, e.kind),
            (Some(EndReason::GoalReached), _)
                | (
                    Some(EndReason::TimeLimit | EndReason::RouteExhausted),
                    EpisodeKind::Duration
                )
        );
        self.ended = end;
    }

    /// The window impulse that makes a contact a blocking collision:
    /// `episode.blocking_impulse`, or the ranked reward's `blocking_impulse` when that reward
    /// is the env's and sets a lower one.
    fn blocking_impulse(&self) -> f64 {
        let e = self.config.episode.blocking_impulse;
        let r = &self.config.reward;
        match (r.kind, r.ranked.blocking_impulse) {
            (RewardKind::Ranked, Some(x)) => x.min(e),
            _ => e,
        }
    }
}

/// `a` wrapped into (−π, π].
fn wrap(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}
