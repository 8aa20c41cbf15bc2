//! The paper's two rewards as one pure function, [`reward`].
//!
//! - **Eq. (10)**, the CARLA reward (default):
//!   `capped_speed − α1·[other lane] − α2·[off road] − α3·[collision] − α4·|steer|`
//!   with (α1, α2, α3, α4) = (100, 5, 10, 10). Units: `capped_speed` is the forward speed in
//!   km/h, capped above at [`CarlaReward::speed_cap_kmh`] (signed: rolling backwards is
//!   negative); `[other lane]` and `[off road]` are the fractions (0..1) of the car's footprint
//!   in an opposite-direction lane and off the drivable area (CARLA's
//!   `intersection_otherlane` / `intersection_offroad`); `[collision]` is 1 on a control step
//!   with any chassis contact other than the ground ([`CollisionUnit::Indicator`], default) or
//!   the contact impulse in units of [`CarlaReward::intensity_scale`] N·s
//!   ([`CollisionUnit::Intensity`]); `|steer|` is the applied steering command in [0, 1].
//! - **Eq. (9)**, the CarRacing reward: `cos θ − λ·sin θ − d/w` while |θ| < π/2 and the car
//!   is on the track, else −2 (and the episode ends). θ is the heading error to the lane
//!   (rad), d the lateral offset from the lane centre (m), w the half lane width (m). The paper
//!   writes `sin θ` and `d` signed, which would reward drifting to one side; by default this
//!   uses |sin θ| and |d|; [`CarRacingReward::signed`] selects the literal form.
//!
//! Both are computed on every step and every term is reported in [`RewardTerms`]; the
//! selected one is [`RewardTerms::total`].

use serde::{Deserialize, Serialize};

use crate::Measurements;

/// Which reward is the env's reward.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardKind {
    /// Eq. (10), the paper's CARLA reward.
    #[default]
    Carla,
    /// Eq. (9), the paper's CarRacing reward.
    CarRacing,
}

/// How eq. (10)'s collision term is measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionUnit {
    /// 1 on a step with a collision, else 0.
    #[default]
    Indicator,
    /// The step's contact impulse divided by `intensity_scale` (unbounded).
    Intensity,
}

/// Eq. (10)'s parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CarlaReward {
    /// Speed cap, km/h (default 30, about CARLA Town01's speed limit).
    pub speed_cap_kmh: f64,
    /// α1, weight of the opposite-lane fraction (default 100).
    pub alpha_other_lane: f64,
    /// α2, weight of the off-road fraction (default 5).
    pub alpha_off_road: f64,
    /// α3, weight of the collision term (default 10).
    pub alpha_collision: f64,
    /// α4, weight of |steer| (default 10).
    pub alpha_steer: f64,
    /// Unit of the collision term (default indicator).
    pub collision_unit: CollisionUnit,
    /// Impulse per unit of the collision term with [`CollisionUnit::Intensity`], N·s
    /// (default 1000).
    pub intensity_scale: f64,
}

impl Default for CarlaReward {
    fn default() -> Self {
        Self {
            speed_cap_kmh: 30.0,
            alpha_other_lane: 100.0,
            alpha_off_road: 5.0,
            alpha_collision: 10.0,
            alpha_steer: 10.0,
            collision_unit: CollisionUnit::Indicator,
            intensity_scale: 1000.0,
        }
    }
}

/// Eq. (9)'s parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CarRacingReward {
    /// λ, weight of the heading term (default 1; the paper does not give it).
    pub lambda: f64,
    /// The reward on leaving the track or driving backwards (default −2).
    pub off_track_reward: f64,
    /// Use the paper's literal signed `sin θ` and `d` (default false: |sin θ| and |d|).
    pub signed: bool,
    /// Weight the on-track reward by the forward speed: each term times
    /// `clamp(v / speed_weight_kmh, 0, 1)`, km/h (default 0: off, the paper's eq. 9). Eq. 9
    /// has no speed term, so a car standing on the centre line earns its maximum of 1 per
    /// step until the time limit: A2C on laps learned to stand still (0.00 km/h on 20
    /// held-out tracks after 100k steps). Beyond the paper.
    pub speed_weight_kmh: f64,
}

impl Default for CarRacingReward {
    fn default() -> Self {
        Self {
            lambda: 1.0,
            off_track_reward: -2.0,
            signed: false,
            speed_weight_kmh: 0.0,
        }
    }
}

/// Reward selection and parameters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// The env's reward (default eq. 10).
    pub kind: RewardKind,
    /// Eq. (10)'s parameters.
    pub carla: CarlaReward,
    /// Eq. (9)'s parameters.
    pub car_racing: CarRacingReward,
}

/// Every term of both rewards for one step. The eq. (10) terms are signed contributions
/// that sum to `carla`; the eq. (9) terms sum to `car_racing`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// The selected reward: `carla` or `car_racing`.
    pub total: f64,
    /// Eq. (10) total.
    pub carla: f64,
    /// Eq. (10): capped forward speed, km/h.
    pub capped_speed: f64,
    /// Eq. (10): −α1 · opposite-lane fraction.
    pub other_lane: f64,
    /// Eq. (10): −α2 · off-road fraction.
    pub off_road: f64,
    /// Eq. (10): −α3 · collision term.
    pub collision: f64,
    /// Eq. (10): −α4 · |steer|.
    pub steer: f64,
    /// Eq. (9) total.
    pub car_racing: f64,
    /// Eq. (9): cos θ (0 when off track).
    pub heading_cos: f64,
    /// Eq. (9): −λ · sin θ (0 when off track).
    pub heading_sin: f64,
    /// Eq. (9): −d / w (0 when off track).
    pub lateral: f64,
    /// Eq. (9): the off-track reward (−2) when off track or |θ| ≥ π/2, else 0.
    pub off_track: f64,
}

impl RewardTerms {
    /// The name of every field, in declaration order (the order of [`RewardTerms::values`]).
    /// These names are part of the file formats: datasets list the terms of their reward by
    /// them, recordings log `reward/NAME`.
    pub const NAMES: [&'static str; 12] = [
        "total",
        "carla",
        "capped_speed",
        "other_lane",
        "off_road",
        "collision",
        "steer",
        "car_racing",
        "heading_cos",
        "heading_sin",
        "lateral",
        "off_track",
    ];

    /// Every field's value, in [`RewardTerms::NAMES`] order.
    pub fn values(&self) -> [f64; 12] {
        [
            self.total,
            self.carla,
            self.capped_speed,
            self.other_lane,
            self.off_road,
            self.collision,
            self.steer,
            self.car_racing,
            self.heading_cos,
            self.heading_sin,
            self.lateral,
            self.off_track,
        ]
    }

    /// Every field with its name, in declaration order.
    pub fn named(&self) -> [(&'static str, f64); 12] {
        let v = self.values();
        std::array::from_fn(|i| (Self::NAMES[i], v[i]))
    }

    /// Where the terms that sum to `kind`'s total lie in [`RewardTerms::NAMES`]: eq. (10)'s
    /// five after `carla`, eq. (9)'s four after `car_racing`.
    fn term_range(kind: RewardKind) -> std::ops::Range<usize> {
        match kind {
            RewardKind::Carla => 2..7,
            RewardKind::CarRacing => 8..12,
        }
    }

    /// The names of the terms that sum to `kind`'s total, in order (eq. 10: `capped_speed`,
    /// `other_lane`, `off_road`, `collision`, `steer`; eq. 9: `heading_cos`, `heading_sin`,
    /// `lateral`, `off_track`).
    pub fn term_names(kind: RewardKind) -> &'static [&'static str] {
        &Self::NAMES[Self::term_range(kind)]
    }

    /// The values of the terms that sum to `kind`'s total, in [`RewardTerms::term_names`]
    /// order.
    pub fn term_values(&self, kind: RewardKind) -> Vec<f64> {
        self.values()[Self::term_range(kind)].to_vec()
    }

    /// The total of `kind`'s reward: `carla` or `car_racing`.
    pub fn total_of(&self, kind: RewardKind) -> f64 {
        match kind {
            RewardKind::Carla => self.carla,
            RewardKind::CarRacing => self.car_racing,
        }
    }
}

/// Both rewards and all their terms for one step's measurements.
pub fn reward(m: &Measurements, config: &RewardConfig) -> RewardTerms {
    let c = &config.carla;
    let speed_kmh = m.speed * 3.6;
    let capped_speed = speed_kmh.min(c.speed_cap_kmh);
    let other_lane = -c.alpha_other_lane * m.other_lane_fraction;
    let off_road = -c.alpha_off_road * m.off_road_fraction;
    let collision_term = match c.collision_unit {
        CollisionUnit::Indicator => f64::from(u8::from(m.collision)),
        CollisionUnit::Intensity => m.collision_impulse / c.intensity_scale,
    };
    let collision = -c.alpha_collision * collision_term;
    let steer = -c.alpha_steer * m.steer.abs();
    let carla = capped_speed + other_lane + off_road + collision + steer;

    let r = &config.car_racing;
    let theta = m.heading_error;
    let (mut heading_cos, mut heading_sin, mut lateral, mut off_track) = (0.0, 0.0, 0.0, 0.0);
    if m.off_track || theta.abs() >= std::f64::consts::FRAC_PI_2 {
        off_track = r.off_track_reward;
    } else {
        let d_over_w = if m.half_lane_width > 0.0 {
            m.lateral_offset / m.half_lane_width
        } else {
            0.0
        };
        let weight = if r.speed_weight_kmh > 0.0 {
            (speed_kmh / r.speed_weight_kmh).clamp(0.0, 1.0)
        } else {
            1.0
        };
        heading_cos = weight * theta.cos();
        if r.signed {
            heading_sin = -weight * r.lambda * theta.sin();
            lateral = -weight * d_over_w;
        } else {
            heading_sin = -weight * r.lambda * theta.sin().abs();
            lateral = -weight * d_over_w.abs();
        }
    }
    let car_racing = heading_cos + heading_sin + lateral + off_track;
    let total = match config.kind {
        RewardKind::Carla => carla,
        RewardKind::CarRacing => car_racing,
    };
    RewardTerms {
        total,
        carla,
        capped_speed,
        other_lane,
        off_road,
        collision,
        steer,
        car_racing,
        heading_cos,
        heading_sin,
        lateral,
        off_track,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs() -> Measurements {
        Measurements {
            speed: 5.0,
            heading_error: 0.1,
            lateral_offset: -0.5,
            half_lane_width: 1.75,
            other_lane_fraction: 0.2,
            off_road_fraction: 0.1,
            collision: true,
            collision_impulse: 2500.0,
            steer: -0.3,
            off_track: false,
            ..Measurements::default()
        }
    }

    #[test]
    fn eq10_with_the_papers_weights() {
        let t = reward(&inputs(), &RewardConfig::default());
        assert!((t.capped_speed - 18.0).abs() < 1e-12);
        assert!((t.other_lane - -20.0).abs() < 1e-12);
        assert!((t.off_road - -0.5).abs() < 1e-12);
        assert!((t.collision - -10.0).abs() < 1e-12);
        assert!((t.steer - -3.0).abs() < 1e-12);
        assert!((t.carla - (18.0 - 20.0 - 0.5 - 10.0 - 3.0)).abs() < 1e-12);
        assert_eq!(t.total, t.carla);
    }

    #[test]
    fn eq10_caps_speed_and_measures_intensity() {
        let mut m = inputs();
        m.speed = 20.0; // 72 km/h
        let mut cfg = RewardConfig::default();
        cfg.carla.collision_unit = CollisionUnit::Intensity;
        let t = reward(&m, &cfg);
        assert_eq!(t.capped_speed, 30.0);
        assert!((t.collision - -25.0).abs() < 1e-12);
        m.speed = -2.0;
        assert!((reward(&m, &cfg).capped_speed - -7.2).abs() < 1e-12);
    }

    #[test]
    fn eq9_on_track_off_track_and_backwards() {
        let cfg = RewardConfig {
            kind: RewardKind::CarRacing,
            ..RewardConfig::default()
        };
        let m = inputs();
        let t = reward(&m, &cfg);
        let expect = 0.1f64.cos() - 0.1f64.sin() - 0.5 / 1.75;
        assert!((t.car_racing - expect).abs() < 1e-12);
        assert_eq!(t.total, t.car_racing);
        assert_eq!(t.off_track, 0.0);
        // Symmetric by default: the mirrored state earns the same.
        let mirrored = Measurements {
            heading_error: -0.1,
            lateral_offset: 0.5,
            ..m
        };
        assert_eq!(reward(&mirrored, &cfg).car_racing, t.car_racing);
        // The literal signed reading.
        let mut signed = cfg;
        signed.car_racing.signed = true;
        let s = reward(&m, &signed);
        assert!((s.car_racing - (0.1f64.cos() - 0.1f64.sin() + 0.5 / 1.75)).abs() < 1e-12);

        let off = Measurements {
            off_track: true,
            ..m
        };
        assert_eq!(reward(&off, &cfg).total, -2.0);
        let backwards = Measurements {
            heading_error: 2.0,
            ..m
        };
        let b = reward(&backwards, &cfg);
        assert_eq!((b.total, b.heading_cos, b.lateral), (-2.0, 0.0, 0.0));
    }

    #[test]
    fn eq9_weighted_by_speed_pays_nothing_for_standing_still() {
        let mut cfg = RewardConfig {
            kind: RewardKind::CarRacing,
            ..RewardConfig::default()
        };
        cfg.car_racing.speed_weight_kmh = 36.0;
        let m = inputs(); // 5 m/s = 18 km/h: half the weight
        let literal = reward(
            &m,
            &RewardConfig {
                kind: RewardKind::CarRacing,
                ..RewardConfig::default()
            },
        );
        let t = reward(&m, &cfg);
        assert!((t.car_racing - 0.5 * literal.car_racing).abs() < 1e-12);
        let sum = t.heading_cos + t.heading_sin + t.lateral + t.off_track;
        assert!(
            (sum - t.car_racing).abs() < 1e-12,
            "the terms still sum to the total"
        );
        for (speed, weight) in [(0.0, 0.0), (-3.0, 0.0), (20.0, 1.0)] {
            let t = reward(&Measurements { speed, ..m }, &cfg);
            assert!(
                (t.car_racing - weight * literal.car_racing).abs() < 1e-12,
                "{speed}"
            );
        }
        // Off the track the penalty stays whole.
        let off = reward(
            &Measurements {
                off_track: true,
                speed: 0.0,
                ..m
            },
            &cfg,
        );
        assert_eq!(off.total, -2.0);
    }

    #[test]
    fn names_are_the_serde_field_names_in_order() {
        let t = reward(&inputs(), &RewardConfig::default());
        let json = serde_json::to_value(t).unwrap();
        let object = json.as_object().unwrap();
        assert_eq!(object.len(), RewardTerms::NAMES.len());
        for (name, v) in t.named() {
            assert_eq!(object[name].as_f64(), Some(v), "{name}");
        }
        let carla = RewardTerms::term_names(RewardKind::Carla);
        let racing = RewardTerms::term_names(RewardKind::CarRacing);
        assert_eq!(
            carla,
            [
                "capped_speed",
                "other_lane",
                "off_road",
                "collision",
                "steer"
            ]
        );
        assert_eq!(
            racing,
            ["heading_cos", "heading_sin", "lateral", "off_track"]
        );
        let v = t.term_values(RewardKind::Carla);
        assert_eq!(
            v,
            [
                t.capped_speed,
                t.other_lane,
                t.off_road,
                t.collision,
                t.steer
            ]
        );
    }

    #[test]
    fn terms_sum_to_totals() {
        let t = reward(&inputs(), &RewardConfig::default());
        for kind in [RewardKind::Carla, RewardKind::CarRacing] {
            let sum: f64 = t.term_values(kind).iter().sum();
            assert!((sum - t.total_of(kind)).abs() < 1e-12, "{kind:?}");
        }
    }
}
