//! [`EnvConfig`]: everything an env is built from ([`SensorConfig`], [`EpisodeConfig`], and
//! the physics and reward configs of their own modules), serde (TOML) with every field
//! defaulted and unknown keys rejected.

use std::path::Path;

use ocirl_towns::RouteKind;
use serde::{Deserialize, Serialize};

use crate::raster::RasterConfig;
use crate::sensors::RayFan;
use crate::world::WorldConfig;
use crate::{RewardConfig, SimError};

/// Sensor settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Lane sensor: rays against lane boundaries and road edges (default 16 rays over 180°,
    /// 20 m). A partial `[sensors.lane]` table keeps this default for the keys it omits.
    #[serde(deserialize_with = "lane_fan")]
    pub lane: RayFan,
    /// Obstacle sensor: rays against curbs and props (default 16 rays around the car, 40 m).
    /// A partial `[sensors.obstacle]` table keeps this default for the keys it omits.
    #[serde(deserialize_with = "obstacle_fan")]
    pub obstacle: RayFan,
    /// The bird's-eye raster; absent (default) = off. `[sensors.raster]` in TOML enables it.
    pub raster: Option<RasterConfig>,
    /// Footprint sample grid for the opposite-lane and off-road fractions: points along and
    /// across the chassis box (default [5, 3]).
    pub footprint_samples: [usize; 2],
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            lane: RayFan {
                count: 16,
                fov_deg: 180.0,
                range: 20.0,
            },
            obstacle: RayFan {
                count: 16,
                fov_deg: 360.0,
                range: 40.0,
            },
            raster: None,
            footprint_samples: [5, 3],
        }
    }
}

/// A `[sensors.lane]` or `[sensors.obstacle]` table: the keys it gives, over that sensor's
/// default (the two fans have different defaults, so `RayFan` itself has none).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RayFanTable {
    count: Option<usize>,
    fov_deg: Option<f64>,
    range: Option<f64>,
}

impl RayFanTable {
    fn over(self, default: RayFan) -> RayFan {
        RayFan {
            count: self.count.unwrap_or(default.count),
            fov_deg: self.fov_deg.unwrap_or(default.fov_deg),
            range: self.range.unwrap_or(default.range),
        }
    }
}

fn lane_fan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<RayFan, D::Error> {
    Ok(RayFanTable::deserialize(d)?.over(SensorConfig::default().lane))
}

fn obstacle_fan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<RayFan, D::Error> {
    Ok(RayFanTable::deserialize(d)?.over(SensorConfig::default().obstacle))
}

/// How an episode is specified.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeKind {
    /// Drive a sampled route to its goal (CoRL2017-like); success = goal reached.
    #[default]
    Route,
    /// Drive for a fixed duration along a long sampled route (as in the paper); success = the
    /// duration elapsed (truncated) without a blocking collision or other failure.
    Duration,
    /// Drive one lap of a race track (`track:N` or a `[track]` layout), from a start point
    /// the reset seed draws; success = back at the start within the time limit without
    /// leaving the track (the CarRacing task; route progress is the lap completed).
    Lap,
}

/// Episode settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EpisodeConfig {
    /// Route, fixed duration or lap (default route).
    pub kind: EpisodeKind,
    /// The route task (default `Navigation`: at least two turns).
    pub route_kind: RouteKind,
    /// Shortest route, m (default 200). In duration mode the route is at least long enough
    /// to drive `duration_s` at the reward's speed cap.
    pub min_route_length: f64,
    /// Duration of a duration-mode episode, s (default 60).
    pub duration_s: f64,
    /// Time limit, s; absent (default): route length at `time_limit_speed_kmh` plus 10 s in
    /// route mode (CARLA's CoRL2017 rule), `duration_s` in duration mode.
    pub time_limit_s: Option<f64>,
    /// Speed the default route time limit allows, km/h (default 10).
    pub time_limit_speed_kmh: f64,
    /// Footprint fraction off the drivable area that counts as "off the drivable area"
    /// (default 0.5).
    pub off_road_threshold: f64,
    /// Time off the drivable area after which the episode ends, s (default 1).
    pub off_road_grace_s: f64,
    /// Chassis contact impulse within `blocking_window_s` that makes a collision blocking,
    /// N·s (default 3000: about a 7 km/h speed change of the 1500 kg sedan, e.g. hitting a
    /// curb at 30° at 18 km/h; scraping along a curb stays below it).
    pub blocking_impulse: f64,
    /// A collision is also blocking when the car stays in contact (curb or prop) below
    /// 0.5 m/s for this long, s (default 1: stuck against a wall).
    pub stuck_time_s: f64,
    /// Window over which contact impulses are summed, s (default 0.25; rapier's impulse can
    /// read 0 on the first contact step).
    pub blocking_window_s: f64,
    /// Distance from the route's path beyond which the car has left the route, m (default 10).
    pub max_route_deviation: f64,
    /// The goal is reached within this distance of the route's end, m (default 2).
    pub goal_tolerance: f64,
    /// Start pose noise: uniform lateral offset up to ± this, m (default 0).
    pub start_lateral_noise: f64,
    /// Start pose noise: uniform yaw offset up to ± this, rad (default 0).
    pub start_yaw_noise: f64,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            kind: EpisodeKind::Route,
            route_kind: RouteKind::Navigation,
            min_route_length: 200.0,
            duration_s: 60.0,
            time_limit_s: None,
            time_limit_speed_kmh: 10.0,
            off_road_threshold: 0.5,
            off_road_grace_s: 1.0,
            blocking_impulse: 3000.0,
            stuck_time_s: 1.0,
            blocking_window_s: 0.25,
            max_route_deviation: 10.0,
            goal_tolerance: 2.0,
            start_lateral_noise: 0.0,
            start_yaw_noise: 0.0,
        }
    }
}

/// Everything an env is built from. Serde (TOML): every field has a default, unknown keys
/// are errors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// The town: "town1" | "town2" | "carla:Town01" | "carla:Town02" | "seed:N" | a layout
    /// (`.toml`) or OpenDRIVE (`.xodr`) file path (`Town::from_spec`; default "town1").
    pub town: String,
    /// The vehicle: "sedan" | "van" | a `.urdf` path (default "sedan").
    pub vehicle: String,
    /// Physics.
    pub world: WorldConfig,
    /// Sensors.
    pub sensors: SensorConfig,
    /// Reward.
    pub reward: RewardConfig,
    /// Episodes.
    pub episode: EpisodeConfig,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            town: "town1".into(),
            vehicle: "sedan".into(),
            world: WorldConfig::default(),
            sensors: SensorConfig::default(),
            reward: RewardConfig::default(),
            episode: EpisodeConfig::default(),
        }
    }
}

impl EnvConfig {
    /// Parses a TOML text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, SimError> {
        let c: Self = toml::from_str(text).map_err(|e| SimError::ConfigFile {
            file: file.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        c.validate()?;
        Ok(c)
    }

    /// Reads a TOML file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, SimError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| SimError::ConfigFile {
            file: path.display().to_string(),
            message: format!("cannot read: {e}"),
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The config as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("an EnvConfig serialises")
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<(), SimError> {
        /// Longest episode: a day of simulated time.
        const MAX_EPISODE_S: f64 = 86_400.0;
        /// Longest grace period or contact window: an hour.
        const MAX_WINDOW_S: f64 = 3_600.0;
        /// Longest route asked for: 100 km.
        const MAX_ROUTE_M: f64 = 100_000.0;
        self.world.validate()?;
        self.sensors.lane.validate("lane")?;
        self.sensors.obstacle.validate("obstacle")?;
        if let Some(r) = &self.sensors.raster {
            r.validate()?;
        }
        let [a, b] = self.sensors.footprint_samples;
        if !(1..=32).contains(&a) || !(1..=32).contains(&b) {
            return Err(SimError::Config(format!(
                "sensors.footprint_samples: each between 1 and 32 (got {:?})",
                self.sensors.footprint_samples
            )));
        }
        let e = &self.episode;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        // Times are bounded too: the episode keeps per-step windows of them (1e300 s asked
        // for a buffer larger than memory, found by the fuzz test).
        let time = |v: f64, max: f64| pos(v) && v <= max;
        let checks = [
            (
                "episode.min_route_length (at most 100 km)",
                nonneg(e.min_route_length) && e.min_route_length <= MAX_ROUTE_M,
            ),
            (
                "episode.duration_s (at most a day)",
                time(e.duration_s, MAX_EPISODE_S),
            ),
            (
                "episode.time_limit_s (at most a day)",
                e.time_limit_s.is_none_or(|t| time(t, MAX_EPISODE_S)),
            ),
            ("episode.time_limit_speed_kmh", pos(e.time_limit_speed_kmh)),
            (
                "episode.off_road_threshold",
                e.off_road_threshold > 0.0 && e.off_road_threshold <= 1.0,
            ),
            (
                "episode.off_road_grace_s (at most an hour)",
                nonneg(e.off_road_grace_s) && e.off_road_grace_s <= MAX_WINDOW_S,
            ),
            ("episode.blocking_impulse", pos(e.blocking_impulse)),
            (
                "episode.blocking_window_s (at most an hour)",
                time(e.blocking_window_s, MAX_WINDOW_S),
            ),
            (
                "episode.stuck_time_s (at most an hour)",
                time(e.stuck_time_s, MAX_WINDOW_S),
            ),
            ("episode.max_route_deviation", pos(e.max_route_deviation)),
            ("episode.goal_tolerance", nonneg(e.goal_tolerance)),
            ("episode.start_lateral_noise", nonneg(e.start_lateral_noise)),
            (
                "episode.start_yaw_noise",
                nonneg(e.start_yaw_noise) && e.start_yaw_noise < 1.0,
            ),
            (
                "reward.carla.speed_cap_kmh",
                pos(self.reward.carla.speed_cap_kmh),
            ),
            (
                "reward.carla.intensity_scale",
                pos(self.reward.carla.intensity_scale),
            ),
            // Weights may be any finite number (a user may flip a sign on purpose), never
            // NaN or infinite, which would make every reward NaN without a word.
            (
                "reward.carla.alpha_other_lane",
                self.reward.carla.alpha_other_lane.is_finite(),
            ),
            (
                "reward.carla.alpha_off_road",
                self.reward.carla.alpha_off_road.is_finite(),
            ),
            (
                "reward.carla.alpha_collision",
                self.reward.carla.alpha_collision.is_finite(),
            ),
            (
                "reward.carla.alpha_steer",
                self.reward.carla.alpha_steer.is_finite(),
            ),
            (
                "reward.car_racing.lambda",
                self.reward.car_racing.lambda.is_finite(),
            ),
            (
                "reward.car_racing.off_track_reward",
                self.reward.car_racing.off_track_reward.is_finite(),
            ),
            (
                "reward.car_racing.speed_weight_kmh",
                self.reward.car_racing.speed_weight_kmh.is_finite()
                    && self.reward.car_racing.speed_weight_kmh >= 0.0,
            ),
        ];
        for (key, ok) in checks {
            if !ok {
                return Err(SimError::Config(format!("`{key}` is out of range")));
            }
        }
        self.reward.ranked.validate()
    }
}
