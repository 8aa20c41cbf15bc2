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
}
