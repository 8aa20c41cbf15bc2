//! [`Action`]: the car's two continuous controls (paper §5.1).

use serde::{Deserialize, Serialize};

use crate::SimError;

/// `[steer, throttle_brake]` in [-1, 1]²: `steer` > 0 turns left (REP 103: + yaw), times the
/// vehicle's steering limit; `throttle_brake` > 0 is throttle, < 0 brake. Out-of-range values
/// are clipped; NaN or infinity is an error ([`Action::validated`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Action {
    /// Steering command, [-1, 1], + = left.
    pub steer: f32,
    /// Throttle (> 0) or brake (< 0), [-1, 1].
    pub throttle_brake: f32,
}

impl Action {
    /// An action from its two components (not yet validated).
    pub const fn new(steer: f32, throttle_brake: f32) -> Self {
        Self {
            steer,
            throttle_brake,
        }
    }

    /// An action from a slice `[steer, throttle_brake]` (not yet validated).
    pub fn from_slice(a: &[f32]) -> Result<Self, SimError> {
        match a {
            [s, t] => Ok(Self::new(*s, *t)),
            _ => Err(SimError::ActionLength(a.len())),
        }
    }

    /// The action clipped to [-1, 1]², or an error if a component is NaN or infinite.
    pub fn validated(self) -> Result<Self, SimError> {
        for (component, value) in [
            ("steer", self.steer),
            ("throttle_brake", self.throttle_brake),
        ] {
            if !value.is_finite() {
                return Err(SimError::NonFiniteAction { component, value });
            }
        }
        Ok(Self::new(
            self.steer.clamp(-1.0, 1.0),
            self.throttle_brake.clamp(-1.0, 1.0),
        ))
    }

    /// The action as `[steer, throttle_brake]`.
    pub fn to_array(self) -> [f32; 2] {
        [self.steer, self.throttle_brake]
    }

    /// A fixed discrete action set (for DQfD's large-margin loss in its discrete form): the
    /// grid of `steer_levels` evenly spaced steering values in [-1, 1] times
    /// `throttle_levels` evenly spaced throttle/brake values in [-1, 1], steering-major
    /// (index = steer_index * throttle_levels + throttle_index). A level count of 1 gives 0.
    pub fn discrete_set(steer_levels: usize, throttle_levels: usize) -> Vec<Action> {
        let level = |i: usize, n: usize| {
            if n <= 1 {
                0.0
            } else {
                -1.0 + 2.0 * i as f32 / (n - 1) as f32
            }
        };
        (0..steer_levels)
            .flat_map(|i| {
                (0..throttle_levels)
                    .map(move |j| Action::new(level(i, steer_levels), level(j, throttle_levels)))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clips_out_of_range_and_rejects_non_finite() {
        assert_eq!(
            Action::new(3.0, -7.5).validated().unwrap(),
            Action::new(1.0, -1.0)
        );
        assert_eq!(
            Action::new(0.25, 0.5).validated().unwrap(),
            Action::new(0.25, 0.5)
        );
        let e = Action::new(f32::NAN, 0.0)
            .validated()
            .unwrap_err()
            .to_string();
        assert!(e.contains("`steer` is NaN"), "{e}");
        let e = Action::new(0.0, f32::NEG_INFINITY)
            .validated()
            .unwrap_err()
            .to_string();
        assert!(e.contains("`throttle_brake` is -inf"), "{e}");
        assert!(matches!(
            Action::from_slice(&[1.0]),
            Err(SimError::ActionLength(1))
        ));
    }

    #[test]
    fn discrete_set_is_a_steering_major_grid() {
        let set = Action::discrete_set(3, 2);
        assert_eq!(set.len(), 6);
        assert_eq!(set[0], Action::new(-1.0, -1.0));
        assert_eq!(set[1], Action::new(-1.0, 1.0));
        assert_eq!(set[2], Action::new(0.0, -1.0));
        assert_eq!(set[5], Action::new(1.0, 1.0));
        assert_eq!(Action::discrete_set(1, 1), vec![Action::new(0.0, 0.0)]);
    }
}
