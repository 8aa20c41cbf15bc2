//! [`Measurements`]: what the env measures about the car every step.

use ocirl_towns::Command;
use serde::{Deserialize, Serialize};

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
