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
//! - **Ranked** (beyond the paper, opt-in, [`RankedReward`]): a reward whose episode returns
//!   rank drives the way success does. Per step
//!   `r_v·clamp(v, 0, v*)/v* − c_lane·[other lane] − c_road·[off road] − c_contact·[contact]`,
//!   and on the step that ends the episode in a failure ([`crate::EndReason::is_failure`]:
//!   a blocking collision, off road past the grace period, backwards, off the route) a
//!   terminal `−(c_fail + r_v·N)`, N the episode's step limit ([`EpisodeStatus`]). Speed pays
//!   at most `r_v` per step, so no speed over an episode of at most N steps pays a failure
//!   back: every failed episode returns at most `−c_fail`, every episode without failure or
//!   infraction at least 0 (the speed term is never negative).
//!
//! All three are computed on every step and every term is reported in [`RewardTerms`]; the
//! selected one is [`RewardTerms::total`].

use serde::{Deserialize, Serialize};

use crate::{Measurements, SimError};

/// Which reward is the env's reward.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardKind {
    /// Eq. (10), the paper's CARLA reward.
    #[default]
    Carla,
    /// Eq. (9), the paper's CarRacing reward.
    CarRacing,
    /// The ranked reward ([`RankedReward`]; beyond the paper).
    Ranked,
}

impl RewardKind {
    /// Every kind, in declaration order.
    pub const ALL: [RewardKind; 3] = [RewardKind::Carla, RewardKind::CarRacing, RewardKind::Ranked];

    /// The serde (TOML) name: `carla`, `car_racing` or `ranked`.
    pub fn name(self) -> &'static str {
        match self {
            RewardKind::Carla => "carla",
            RewardKind::CarRacing => "car_racing",
            RewardKind::Ranked => "ranked",
        }
    }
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

/// The ranked reward's parameters (`reward.ranked.*`; see the module docs for the formula).
/// Every value is a finite number in [0, 1e9] (the target > 0), and each infraction cost is at
/// least `speed_reward`: [`RankedReward::validate`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RankedReward {
    /// v*, the speed above which speed pays no more, km/h (default 25: CIRL's min(25, v)
    /// when following a lane, just under the autopilot's 26 km/h mean on town1; above it a
    /// faster drive earns nothing, so the RL phase has no reason to outrun the imitation it
    /// starts from).
    pub target_speed_kmh: f64,
    /// r_v, the reward of a step at or above the target (default 25: the speed term is then
    /// min(v, 25) in km/h, CIRL's form and the scale of eq. 10's 30 km/h cap, so the
    /// learners' `reward_scale` fits both).
    pub speed_reward: f64,
    /// c_lane, the cost of a step with the whole footprint in an opposite-direction lane,
    /// times the fraction (default 100: CIRL's −100 and eq. 10's α1; four steps' speed).
    pub other_lane_cost: f64,
    /// c_road, the cost of a step with the whole footprint off the drivable area, times the
    /// fraction (default 100: CIRL's −100 for the sidewalk).
    pub off_road_cost: f64,
    /// c_contact, the cost of a step with any chassis contact other than the ground, blocking
    /// or not (default 50: CIRL's −50 for a collision with a static object; a curb scrape
    /// costs two steps' speed).
    pub contact_cost: f64,
    /// c_fail, the margin of the failure cost `c_fail + r_v·N` (default 100: CIRL's −100 for
    /// a collision): a failed episode returns at most −c_fail.
    pub failure_cost: f64,
    /// Window impulse (N·s over `episode.blocking_window_s`) at or above which any chassis
    /// contact is a blocking collision under this reward; absent (default): the episode's own
    /// rule alone (`episode.blocking_impulse`, `episode.stuck_time_s`), so the episodes and
    /// the success they count are eq. 10's. 0 ends the episode on any contact at all, as
    /// Roach does. It changes which episodes succeed: evaluate with it absent.
    pub blocking_impulse: Option<f64>,
}

impl Default for RankedReward {
    fn default() -> Self {
        Self {
            target_speed_kmh: 25.0,
            speed_reward: 25.0,
            other_lane_cost: 100.0,
            off_road_cost: 100.0,
            contact_cost: 50.0,
            failure_cost: 100.0,
            blocking_impulse: None,
        }
    }
}

impl RankedReward {
    /// The largest value any parameter may take: with it the failure cost stays finite at the
    /// longest episode (a day at 1 ms steps is 8.64e7 steps).
    pub const MAX_VALUE: f64 = 1e9;

    /// Whether these are the defaults (the config omits the section then, so configs
    /// written before this reward existed stay byte-identical).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Checks every parameter: finite, in [0, [`RankedReward::MAX_VALUE`]], the target
    /// above 0, and each infraction cost at least `speed_reward` (a step wholly in the
    /// opposite lane, off the road or in contact then never earns more than a step standing
    /// still in its lane). The error names the field.
    pub fn validate(&self) -> Result<(), SimError> {
        let in_range = |key: &str, v: f64| {
            if v.is_finite() && (0.0..=Self::MAX_VALUE).contains(&v) {
                Ok(())
            } else {
                Err(SimError::Config(format!(
                    "`reward.ranked.{key}` must be a finite number between 0 and {:e} (got {v})",
                    Self::MAX_VALUE
                )))
            }
        };
        in_range("target_speed_kmh", self.target_speed_kmh)?;
        if self.target_speed_kmh <= 0.0 {
            return Err(SimError::Config(format!(
                "`reward.ranked.target_speed_kmh` must be above 0 km/h (got {})",
                self.target_speed_kmh
            )));
        }
        in_range("speed_reward", self.speed_reward)?;
        in_range("failure_cost", self.failure_cost)?;
        if let Some(x) = self.blocking_impulse {
            in_range("blocking_impulse", x)?;
        }
        for (key, cost) in [
            ("other_lane_cost", self.other_lane_cost),
            ("off_road_cost", self.off_road_cost),
            ("contact_cost", self.contact_cost),
        ] {
            in_range(key, cost)?;
            if cost < self.speed_reward {
                return Err(SimError::Config(format!(
                    "`reward.ranked.{key}` ({cost}) must be at least `reward.ranked.speed_reward` \
                     ({}): a step wholly in that infraction would otherwise pay",
                    self.speed_reward
                )));
            }
        }
        Ok(())
    }
}

/// What the ranked reward needs beyond one step's [`Measurements`]: whether the step ended the
/// episode in a failure and how many steps the episode may last. Eq. (10) and eq. (9) ignore
/// it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EpisodeStatus {
    /// This step ended the episode in a failure ([`crate::EndReason::is_failure`]).
    pub failed: bool,
    /// The most steps the episode can last ([`crate::Env::step_limit`]): its time limit
    /// over the control period, rounded up.
    pub step_limit: u32,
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
    /// The ranked reward's parameters (omitted from a written config when they are the
    /// defaults).
    #[serde(skip_serializing_if = "RankedReward::is_default")]
    pub ranked: RankedReward,
}

/// Every term of the three rewards for one step. The eq. (10) terms are signed contributions
/// that sum to `carla`; the eq. (9) terms sum to `car_racing`; the ranked terms to `ranked`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// The selected reward: `carla`, `car_racing` or `ranked`.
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
    /// Ranked total.
    pub ranked: f64,
    /// Ranked: r_v · clamp(v, 0, v*) / v*.
    pub ranked_speed: f64,
    /// Ranked: −c_lane · opposite-lane fraction.
    pub ranked_other_lane: f64,
    /// Ranked: −c_road · off-road fraction.
    pub ranked_off_road: f64,
    /// Ranked: −c_contact on a step with chassis contact.
    pub ranked_contact: f64,
    /// Ranked: −(c_fail + r_v · step limit) on the step that ends the episode in a failure,
    /// else 0.
    pub ranked_failure: f64,
}

impl RewardTerms {
    /// The name of every field, in declaration order (the order of [`RewardTerms::values`]).
    /// These names are part of the file formats: datasets list the terms of their reward by
    /// them, recordings log `reward/NAME`.
    pub const NAMES: [&'static str; 18] = [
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
        "ranked",
        "ranked_speed",
        "ranked_other_lane",
        "ranked_off_road",
        "ranked_contact",
        "ranked_failure",
    ];

    /// Every field's value, in [`RewardTerms::NAMES`] order.
    pub fn values(&self) -> [f64; 18] {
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
            self.ranked,
            self.ranked_speed,
            self.ranked_other_lane,
            self.ranked_off_road,
            self.ranked_contact,
            self.ranked_failure,
        ]
    }

    /// Every field with its name, in declaration order.
    pub fn named(&self) -> [(&'static str, f64); 18] {
        let v = self.values();
        std::array::from_fn(|i| (Self::NAMES[i], v[i]))
    }

    /// Where the terms that sum to `kind`'s total lie in [`RewardTerms::NAMES`]: eq. (10)'s
    /// five after `carla`, eq. (9)'s four after `car_racing`, the ranked five after `ranked`.
    fn term_range(kind: RewardKind) -> std::ops::Range<usize> {
        match kind {
            RewardKind::Carla => 2..7,
            RewardKind::CarRacing => 8..12,
            RewardKind::Ranked => 13..18,
        }
    }

    /// The names of the terms that sum to `kind`'s total, in order (eq. 10: `capped_speed`,
    /// `other_lane`, `off_road`, `collision`, `steer`; eq. 9: `heading_cos`, `heading_sin`,
    /// `lateral`, `off_track`; ranked: `ranked_speed`, `ranked_other_lane`, `ranked_off_road`,
    /// `ranked_contact`, `ranked_failure`).
    pub fn term_names(kind: RewardKind) -> &'static [&'static str] {
        &Self::NAMES[Self::term_range(kind)]
    }

    /// The values of the terms that sum to `kind`'s total, in [`RewardTerms::term_names`]
    /// order.
    pub fn term_values(&self, kind: RewardKind) -> Vec<f64> {
        self.values()[Self::term_range(kind)].to_vec()
    }

    /// The total of `kind`'s reward: `carla`, `car_racing` or `ranked`.
    pub fn total_of(&self, kind: RewardKind) -> f64 {
        match kind {
            RewardKind::Carla => self.carla,
            RewardKind::CarRacing => self.car_racing,
            RewardKind::Ranked => self.ranked,
        }
    }
}

/// Every reward and all their terms for one step's measurements; `episode` is read by the
/// ranked reward only.
pub fn reward(m: &Measurements, episode: &EpisodeStatus, config: &RewardConfig) -> RewardTerms {
    let mut t = RewardTerms::default();
    eq10(m, &config.carla, &mut t);
    eq9(m, &config.car_racing, &mut t);
    ranked(m, episode, &config.ranked, &mut t);
    t.total = t.total_of(config.kind);
    t
}

/// Eq. (10)'s terms and total into `t`.
fn eq10(m: &Measurements, c: &CarlaReward, t: &mut RewardTerms) {
    let speed_kmh = m.speed * 3.6;
    t.capped_speed = speed_kmh.min(c.speed_cap_kmh);
    t.other_lane = -c.alpha_other_lane * m.other_lane_fraction;
    t.off_road = -c.alpha_off_road * m.off_road_fraction;
    let collision_term = match c.collision_unit {
        CollisionUnit::Indicator => f64::from(u8::from(m.collision)),
        CollisionUnit::Intensity => m.collision_impulse / c.intensity_scale,
    };
    t.collision = -c.alpha_collision * collision_term;
    t.steer = -c.alpha_steer * m.steer.abs();
    t.carla = t.capped_speed + t.other_lane + t.off_road + t.collision + t.steer;
}

/// Eq. (9)'s terms and total into `t`.
fn eq9(m: &Measurements, r: &CarRacingReward, t: &mut RewardTerms) {
    let theta = m.heading_error;
    if m.off_track || theta.abs() >= std::f64::consts::FRAC_PI_2 {
        t.off_track = r.off_track_reward;
    } else {
        let d_over_w = if m.half_lane_width > 0.0 {
            m.lateral_offset / m.half_lane_width
        } else {
            0.0
        };
        let weight = if r.speed_weight_kmh > 0.0 {
            (m.speed * 3.6 / r.speed_weight_kmh).clamp(0.0, 1.0)
        } else {
            1.0
        };
        t.heading_cos = weight * theta.cos();
        if r.signed {
            t.heading_sin = -weight * r.lambda * theta.sin();
            t.lateral = -weight * d_over_w;
        } else {
            t.heading_sin = -weight * r.lambda * theta.sin().abs();
            t.lateral = -weight * d_over_w.abs();
        }
    }
    t.car_racing = t.heading_cos + t.heading_sin + t.lateral + t.off_track;
}

/// The ranked reward's terms and total into `t` (module docs). Rolling backwards earns 0,
/// not a negative speed: a step without infraction never pays less than 0.
fn ranked(m: &Measurements, episode: &EpisodeStatus, r: &RankedReward, t: &mut RewardTerms) {
    let fraction = (m.speed * 3.6).clamp(0.0, r.target_speed_kmh) / r.target_speed_kmh;
    t.ranked_speed = r.speed_reward * fraction;
    t.ranked_other_lane = -r.other_lane_cost * m.other_lane_fraction;
    t.ranked_off_road = -r.off_road_cost * m.off_road_fraction;
    t.ranked_contact = -r.contact_cost * f64::from(u8::from(m.collision));
    t.ranked_failure = if episode.failed {
        -(r.failure_cost + r.speed_reward * f64::from(episode.step_limit))
    } else {
        0.0
    };
    t.ranked = t.ranked_speed
        + t.ranked_other_lane
        + t.ranked_off_road
        + t.ranked_contact
        + t.ranked_failure;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A step in the middle of an episode of 1200 steps (60 s at 20 Hz) that goes on.
    const RUNNING: EpisodeStatus = EpisodeStatus {
        failed: false,
        step_limit: 1200,
    };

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
        let t = reward(&inputs(), &RUNNING, &RewardConfig::default());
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
        let t = reward(&m, &RUNNING, &cfg);
        assert_eq!(t.capped_speed, 30.0);
        assert!((t.collision - -25.0).abs() < 1e-12);
        m.speed = -2.0;
        assert!((reward(&m, &RUNNING, &cfg).capped_speed - -7.2).abs() < 1e-12);
    }

    #[test]
    fn eq9_on_track_off_track_and_backwards() {
        let cfg = RewardConfig {
            kind: RewardKind::CarRacing,
            ..RewardConfig::default()
        };
        let m = inputs();
        let t = reward(&m, &RUNNING, &cfg);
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
        assert_eq!(reward(&mirrored, &RUNNING, &cfg).car_racing, t.car_racing);
        // The literal signed reading.
        let mut signed = cfg;
        signed.car_racing.signed = true;
        let s = reward(&m, &RUNNING, &signed);
        assert!((s.car_racing - (0.1f64.cos() - 0.1f64.sin() + 0.5 / 1.75)).abs() < 1e-12);

        let off = Measurements {
            off_track: true,
            ..m
        };
        assert_eq!(reward(&off, &RUNNING, &cfg).total, -2.0);
        let backwards = Measurements {
            heading_error: 2.0,
            ..m
        };
        let b = reward(&backwards, &RUNNING, &cfg);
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
            &RUNNING,
            &RewardConfig {
                kind: RewardKind::CarRacing,
                ..RewardConfig::default()
            },
        );
        let t = reward(&m, &RUNNING, &cfg);
        assert!((t.car_racing - 0.5 * literal.car_racing).abs() < 1e-12);
        let sum = t.heading_cos + t.heading_sin + t.lateral + t.off_track;
        assert!(
            (sum - t.car_racing).abs() < 1e-12,
            "the terms still sum to the total"
        );
        for (speed, weight) in [(0.0, 0.0), (-3.0, 0.0), (20.0, 1.0)] {
            let t = reward(&Measurements { speed, ..m }, &RUNNING, &cfg);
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
            &RUNNING,
            &cfg,
        );
        assert_eq!(off.total, -2.0);
    }

    #[test]
    fn names_are_the_serde_field_names_in_order() {
        let t = reward(&inputs(), &RUNNING, &RewardConfig::default());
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
        let t = reward(&inputs(), &RUNNING, &RewardConfig::default());
        for kind in RewardKind::ALL {
            let sum: f64 = t.term_values(kind).iter().sum();
            assert!((sum - t.total_of(kind)).abs() < 1e-12, "{kind:?}");
        }
    }

    /// The ranked reward's config.
    fn ranked_config(r: RankedReward) -> RewardConfig {
        RewardConfig {
            kind: RewardKind::Ranked,
            ranked: r,
            ..RewardConfig::default()
        }
    }

    /// A step on the centre of its lane at `kmh`, no contact.
    fn clean(kmh: f64) -> Measurements {
        Measurements {
            speed: kmh / 3.6,
            half_lane_width: 1.75,
            ..Measurements::default()
        }
    }

    #[test]
    fn ranked_speed_pays_up_to_the_target_and_no_more() {
        let cfg = ranked_config(RankedReward::default());
        let at = |kmh: f64| reward(&clean(kmh), &RUNNING, &cfg);
        for (kmh, expect) in [
            (0.0, 0.0),
            (-10.0, 0.0),
            (12.5, 12.5),
            (25.0, 25.0),
            (30.0, 25.0),
            (90.0, 25.0),
        ] {
            let t = at(kmh);
            assert!((t.ranked_speed - expect).abs() < 1e-9, "{kmh} km/h: {t:?}");
            assert_eq!(t.total, t.ranked, "{kmh}");
            assert_eq!(
                t.ranked, t.ranked_speed,
                "{kmh}: no other term on a clean step"
            );
        }
        // Another target and scale: r_v · min(v, v*) / v*.
        let cfg = ranked_config(RankedReward {
            target_speed_kmh: 20.0,
            speed_reward: 1.0,
            ..RankedReward::default()
        });
        let t = reward(&clean(10.0), &RUNNING, &cfg);
        assert!((t.ranked_speed - 0.5).abs() < 1e-12);
        assert_eq!(reward(&clean(40.0), &RUNNING, &cfg).ranked_speed, 1.0);
        // Eq. 10, computed beside it, still pays for speed up to its own 30 km/h cap.
        assert!((reward(&clean(40.0), &RUNNING, &cfg).capped_speed - 30.0).abs() < 1e-12);
    }

    #[test]
    fn ranked_infractions_and_the_failure_cost_per_step() {
        let cfg = ranked_config(RankedReward::default());
        let failed = EpisodeStatus {
            failed: true,
            step_limit: 1200,
        };
        let t = reward(&inputs(), &failed, &cfg);
        // inputs(): 18 km/h, 20% opposite lane, 10% off road, contact.
        assert!((t.ranked_speed - 18.0).abs() < 1e-12);
        assert!((t.ranked_other_lane - -20.0).abs() < 1e-12);
        assert!((t.ranked_off_road - -10.0).abs() < 1e-12);
        assert_eq!(t.ranked_contact, -50.0);
        assert_eq!(t.ranked_failure, -(100.0 + 25.0 * 1200.0));
        let sum: f64 = t.term_values(RewardKind::Ranked).iter().sum();
        assert!((sum - t.ranked).abs() < 1e-9);
        // Only a failing step pays the failure cost; the other rewards ignore the status.
        let going = reward(&inputs(), &RUNNING, &cfg);
        assert_eq!(going.ranked_failure, 0.0);
        assert_eq!((going.carla, going.car_racing), (t.carla, t.car_racing));
    }

    /// Parameter sets at the edges validation allows: the smallest margin, infraction costs
    /// equal to the speed reward, a tiny and a huge target, the largest speed reward.
    fn edge_parameters() -> Vec<RankedReward> {
        let d = RankedReward::default();
        vec![
            d,
            RankedReward {
                failure_cost: 0.0,
                other_lane_cost: d.speed_reward,
                off_road_cost: d.speed_reward,
                contact_cost: d.speed_reward,
                ..d
            },
            RankedReward {
                target_speed_kmh: 1e-6,
                speed_reward: 1.0,
                other_lane_cost: 1.0,
                off_road_cost: 1.0,
                contact_cost: 1.0,
                failure_cost: 0.0,
                ..d
            },
            RankedReward {
                target_speed_kmh: 1e9,
                ..d
            },
            RankedReward {
                speed_reward: 1e9,
                other_lane_cost: 1e9,
                off_road_cost: 1e9,
                contact_cost: 1e9,
                failure_cost: 1.0,
                ..d
            },
        ]
    }

    /// The return of `n` steps of `first` followed by one step of `last`, each step's
    /// reward from [`reward`] with `status` (the last with `last_status`).
    fn episode_return(
        cfg: &RewardConfig,
        (first, status): (&Measurements, EpisodeStatus),
        (last, last_status): (&Measurements, EpisodeStatus),
        n: u32,
    ) -> f64 {
        f64::from(n) * reward(first, &status, cfg).total + reward(last, &last_status, cfg).total
    }

    #[test]
    fn a_crash_at_full_speed_scores_below_a_slow_clean_drive_of_the_same_length() {
        // Episode step limits from one step to the longest a config allows (a day at 1 ms).
        for limit in [1u32, 2, 1200, 1640, 36_000, 86_400_000] {
            for r in edge_parameters() {
                let cfg = ranked_config(r);
                let going = EpisodeStatus {
                    failed: false,
                    step_limit: limit,
                };
                let failed = EpisodeStatus {
                    failed: true,
                    ..going
                };
                // The worst case: as fast as pays (at or above the target) for every step the
                // episode allows, crashing on the last one without another infraction
                // (the contact is the crash itself).
                let fast = clean(r.target_speed_kmh.min(1e6) * 3.0);
                let crash = Measurements {
                    collision: true,
                    collision_impulse: 5000.0,
                    ..fast
                };
                let crashed = episode_return(&cfg, (&fast, going), (&crash, failed), limit - 1);
                // Slow and clean: 5 km/h (or the target if lower) for as many steps.
                let slow = clean(5.0f64.min(r.target_speed_kmh));
                let clean_return = episode_return(&cfg, (&slow, going), (&slow, going), limit - 1);
                assert!(
                    crashed < clean_return && clean_return > 0.0,
                    "{r:?}, {limit} steps: crash {crashed} vs slow clean {clean_return}"
                );
                assert!(crashed <= -r.failure_cost, "{r:?}, {limit}: {crashed}");
                // A crash with no speed at all still scores below standing still (0).
                let stopped = clean(0.0);
                let crash_at_rest = Measurements {
                    collision: true,
                    ..stopped
                };
                let at_rest =
                    episode_return(&cfg, (&stopped, going), (&crash_at_rest, failed), limit - 1);
                assert!(at_rest < 0.0, "{r:?}, {limit}: {at_rest}");
            }
        }
    }

    #[test]
    fn a_step_wholly_in_an_infraction_never_pays_more_than_standing_still() {
        for r in edge_parameters() {
            let cfg = ranked_config(r);
            let fast = clean(r.target_speed_kmh.min(1e6) * 2.0);
            for m in [
                Measurements {
                    other_lane_fraction: 1.0,
                    ..fast
                },
                Measurements {
                    off_road_fraction: 1.0,
                    ..fast
                },
                Measurements {
                    collision: true,
                    ..fast
                },
            ] {
                let t = reward(&m, &RUNNING, &cfg);
                assert!(t.ranked <= 0.0, "{r:?}: {t:?}");
            }
        }
    }

    #[test]
    fn ranked_parameters_are_validated_by_name() {
        assert!(RankedReward::default().validate().is_ok());
        for r in edge_parameters() {
            r.validate().unwrap_or_else(|e| panic!("{r:?}: {e}"));
        }
        let d = RankedReward::default();
        let cases = [
            (
                RankedReward {
                    target_speed_kmh: 0.0,
                    ..d
                },
                "target_speed_kmh",
                "above 0",
            ),
            (
                RankedReward {
                    target_speed_kmh: f64::NAN,
                    ..d
                },
                "target_speed_kmh",
                "finite",
            ),
            (
                RankedReward {
                    speed_reward: -1.0,
                    ..d
                },
                "speed_reward",
                "between 0",
            ),
            (
                RankedReward {
                    speed_reward: f64::INFINITY,
                    ..d
                },
                "speed_reward",
                "finite",
            ),
            (
                RankedReward {
                    failure_cost: -0.5,
                    ..d
                },
                "failure_cost",
                "between 0",
            ),
            (
                RankedReward {
                    failure_cost: 1e10,
                    ..d
                },
                "failure_cost",
                "1e9",
            ),
            (
                RankedReward {
                    blocking_impulse: Some(-1.0),
                    ..d
                },
                "blocking_impulse",
                "between 0",
            ),
            (
                RankedReward {
                    other_lane_cost: 10.0,
                    ..d
                },
                "other_lane_cost",
                "at least `reward.ranked.speed_reward`",
            ),
            (
                RankedReward {
                    off_road_cost: f64::NAN,
                    ..d
                },
                "off_road_cost",
                "finite",
            ),
            (
                RankedReward {
                    contact_cost: 24.0,
                    ..d
                },
                "contact_cost",
                "at least",
            ),
        ];
        for (r, field, words) in cases {
            let e = r.validate().unwrap_err().to_string();
            assert!(
                e.contains(&format!("`reward.ranked.{field}`")) && e.contains(words),
                "{e}"
            );
        }
    }
}
