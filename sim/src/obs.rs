//! The observation: one flat `f32` vector with a documented, versioned layout, plus the
//! bird's-eye raster when enabled.
//!
//! Layout version 1, in order (`n_lane` and `n_obstacle` are the ray counts):
//!
//! | field | len | range | meaning |
//! |---|---|---|---|
//! | `lane_rays` | n_lane | 0..1 | lane-sensor distance / range, right to left |
//! | `obstacle_rays` | n_obstacle | 0..1 | obstacle-sensor distance / range |
//! | `speed` | 1 | −1..3 | forward speed / 10 m/s |
//! | `lateral_speed` | 1 | −1..1 | sideways speed / 5 m/s (+ = left) |
//! | `yaw_rate` | 1 | −1..1 | yaw rate / 2 rad/s (+ = left) |
//! | `heading_error` | 1 | −1..1 | heading error to the lane / π (+ = left of it) |
//! | `lateral_offset` | 1 | −3..3 | d / w: offset from the lane centre in half lane widths (+ = left) |
//! | `half_lane_width` | 1 | 0..1 | w / 5 m |
//! | `other_lane_fraction` | 1 | 0..1 | footprint fraction in an opposite lane |
//! | `off_road_fraction` | 1 | 0..1 | footprint fraction off the drivable area |
//! | `route_progress` | 1 | 0..1 | route s / route length |
//! | `distance_to_goal` | 1 | 0..1 | distance to the goal / 1000 m, capped at 1 |
//! | `command` | 4 | 0..1 | one-hot: follow lane, left, straight, right |
//! | `command_distance` | 1 | 0..1 | distance to the next junction / 100 m, capped at 1 |
//! | `previous_action` | 2 | −1..1 | the last applied [steer, throttle_brake] (0 after reset) |
//! | `steering_angle` | 1 | −1..1 | current wheel angle / steering limit |
//!
//! Values are clipped to their ranges. The raster is C × H × W row-major, values 0 or 1
//! ([`crate::RasterConfig`]).

use serde::Serialize;

use crate::{Measurements, SensorConfig};

/// Version of the observation vector's layout; bumped on any change of order, scale or range.
pub const OBS_LAYOUT_VERSION: u32 = 1;

/// One named field of the observation vector.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObsField {
    /// Its name.
    pub name: &'static str,
    /// Index of its first element.
    pub offset: usize,
    /// Number of elements.
    pub len: usize,
    /// Lowest value.
    pub low: f32,
    /// Highest value.
    pub high: f32,
    /// What it is, with its unit and scale.
    pub description: &'static str,
}

/// Number of elements after the two ray blocks.
pub(crate) const SCALARS: usize = 18;
const SPEED_SCALE: f64 = 10.0;
const LATERAL_SPEED_SCALE: f64 = 5.0;
const YAW_RATE_SCALE: f64 = 2.0;
const LANE_WIDTH_SCALE: f64 = 5.0;
const GOAL_SCALE: f64 = 1000.0;
const COMMAND_SCALE: f64 = 100.0;

/// The layout of the observation vector for these sensors (see the module docs).
pub fn obs_layout(sensors: &SensorConfig) -> Vec<ObsField> {
    let fields: [(&'static str, usize, f32, f32, &'static str); 16] = [
        (
            "lane_rays",
            sensors.lane.count,
            0.0,
            1.0,
            "lane-sensor distance / range (1 = nothing), right to left",
        ),
        (
            "obstacle_rays",
            sensors.obstacle.count,
            0.0,
            1.0,
            "obstacle-sensor distance / range (1 = nothing)",
        ),
        ("speed", 1, -1.0, 3.0, "forward speed / 10 m/s"),
        (
            "lateral_speed",
            1,
            -1.0,
            1.0,
            "sideways speed / 5 m/s (+ = left)",
        ),
        ("yaw_rate", 1, -1.0, 1.0, "yaw rate / 2 rad/s (+ = left)"),
        (
            "heading_error",
            1,
            -1.0,
            1.0,
            "heading error to the lane / pi (+ = pointing left of it)",
        ),
        (
            "lateral_offset",
            1,
            -3.0,
            3.0,
            "offset from the lane centre / half lane width (+ = left)",
        ),
        ("half_lane_width", 1, 0.0, 1.0, "half lane width / 5 m"),
        (
            "other_lane_fraction",
            1,
            0.0,
            1.0,
            "footprint fraction in an opposite-direction lane",
        ),
        (
            "off_road_fraction",
            1,
            0.0,
            1.0,
            "footprint fraction off the drivable area",
        ),
        ("route_progress", 1, 0.0, 1.0, "route s / route length"),
        (
            "distance_to_goal",
            1,
            0.0,
            1.0,
            "distance to the goal / 1000 m, capped at 1",
        ),
        (
            "command",
            4,
            0.0,
            1.0,
            "next command one-hot: follow lane, left, straight, right",
        ),
        (
            "command_distance",
            1,
            0.0,
            1.0,
            "distance to the next junction / 100 m, capped at 1",
        ),
        (
            "previous_action",
            2,
            -1.0,
            1.0,
            "last applied [steer, throttle_brake] (0 after reset)",
        ),
        (
            "steering_angle",
            1,
            -1.0,
            1.0,
            "wheel steering angle / steering limit",
        ),
    ];
    let mut offset = 0;
    let mut out = Vec::new();
    for (name, len, low, high, description) in fields {
        out.push(ObsField {
            name,
            offset,
            len,
            low,
            high,
            description,
        });
        offset += len;
    }
    out
}

/// Length of the observation vector for these sensors.
pub fn obs_dim(sensors: &SensorConfig) -> usize {
    sensors.lane.count + sensors.obstacle.count + SCALARS
}

/// Writes the non-ray part of the vector (everything after the two ray blocks).
pub(crate) fn write_scalars(m: &Measurements, steering_angle: f64, out: &mut [f32]) {
    let c = |v: f64, lo: f64, hi: f64| v.clamp(lo, hi) as f32;
    let cmd = m.command as usize;
    let d_over_w = if m.half_lane_width > 0.0 {
        m.lateral_offset / m.half_lane_width
    } else {
        0.0
    };
    let vals = [
        c(m.speed / SPEED_SCALE, -1.0, 3.0),
        c(m.lateral_speed / LATERAL_SPEED_SCALE, -1.0, 1.0),
        c(m.yaw_rate / YAW_RATE_SCALE, -1.0, 1.0),
        c(m.heading_error / std::f64::consts::PI, -1.0, 1.0),
        c(d_over_w, -3.0, 3.0),
        c(m.half_lane_width / LANE_WIDTH_SCALE, 0.0, 1.0),
        c(m.other_lane_fraction, 0.0, 1.0),
        c(m.off_road_fraction, 0.0, 1.0),
        c(m.route_progress, 0.0, 1.0),
        c(m.distance_to_goal / GOAL_SCALE, 0.0, 1.0),
        f32::from(u8::from(cmd == 0)),
        f32::from(u8::from(cmd == 1)),
        f32::from(u8::from(cmd == 2)),
        f32::from(u8::from(cmd == 3)),
        c(m.command_distance / COMMAND_SCALE, 0.0, 1.0),
        c(m.steer, -1.0, 1.0),
        c(m.throttle_brake, -1.0, 1.0),
        c(steering_angle, -1.0, 1.0),
    ];
    out[..vals.len()].copy_from_slice(&vals);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_contiguous_and_matches_dim() {
        let s = SensorConfig::default();
        let l = obs_layout(&s);
        let mut off = 0;
        for f in &l {
            assert_eq!(f.offset, off, "{}", f.name);
            off += f.len;
        }
        assert_eq!(off, obs_dim(&s));
        assert_eq!(l[0].len, 16);
        assert_eq!(l.last().unwrap().name, "steering_angle");
    }
}
