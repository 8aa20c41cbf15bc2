//! Driving figures of a vehicle measured in the simulator: straight-line runs on an empty
//! ground plane (no town, no curbs), what `ocirl vehicle check` prints beside the figures the
//! vehicle file states.

use serde::Serialize;

use ocirl_vehicles::VehicleSpec;

use crate::SimError;
use crate::world::{Pose2, StaticScene, World, WorldConfig};

/// What the runs measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DriveFigures {
    /// Time from rest to 50 km/h at full throttle, s (None if not reached in `duration_s`).
    pub zero_to_50_kmh_s: Option<f64>,
    /// Highest forward speed reached at full throttle within `duration_s`, km/h.
    pub top_speed_reached_kmh: f64,
    /// Distance to stop from 50 km/h at full brake, m (None if 50 km/h was not reached).
    pub braking_50_to_0_m: Option<f64>,
    /// Length of the full-throttle run, s.
    pub duration_s: f64,
}

/// Full throttle from rest for `duration_s` (then, from 50 km/h, full brake) on flat ground.
/// A state that is not finite ends the run with [`SimError::Diverged`].
pub fn drive_figures(
    spec: &VehicleSpec,
    config: &WorldConfig,
    duration_s: f64,
) -> Result<DriveFigures, SimError> {
    // 60 s at 100 m/s stays on the plane.
    let reach = 100.0 * duration_s + 100.0;
    let scene = StaticScene {
        curbs: vec![],
        props: vec![],
        bounds: ([-100.0, -100.0], [reach, 100.0]),
    };
    let start = Pose2 {
        x: 0.0,
        y: 0.0,
        yaw: 0.0,
    };
    let dt = config.control_dt;
    let steps = (duration_s / dt).ceil() as usize;
    let fifty = 50.0 / 3.6;
    let mut world = World::new(spec, &scene, config, start)?;
    let (mut to_50, mut top) = (None, 0.0f64);
    for step in 1..=steps {
        world.step(0.0, 1.0);
        let v = finite_speed(&world, step)?;
        top = top.max(v);
        if to_50.is_none() && v >= fifty {
            to_50 = Some(step as f64 * dt);
        }
    }
    let braking = match to_50 {
        None => None,
        Some(_) => {
            // Again to 50 km/h, then full brake until (nearly) stopped.
            let mut world = World::new(spec, &scene, config, start)?;
            let mut step = 0;
            while finite_speed(&world, step)? < fifty && step < steps {
                world.step(0.0, 1.0);
                step += 1;
            }
            let x0 = world.pose().x;
            while finite_speed(&world, step)? > 0.1 && step < 2 * steps {
                world.step(0.0, -1.0);
                step += 1;
            }
            Some(world.pose().x - x0)
        }
    };
    Ok(DriveFigures {
        zero_to_50_kmh_s: to_50,
        top_speed_reached_kmh: 3.6 * top,
        braking_50_to_0_m: braking,
        duration_s,
    })
}

fn finite_speed(world: &World, step: usize) -> Result<f64, SimError> {
    let v = world.forward_speed();
    if v.is_finite() {
        Ok(v)
    } else {
        Err(SimError::Diverged {
            step: step as u32,
            body: "chassis",
            quantity: "forward speed",
            value: v,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sedan_accelerates_and_brakes_like_a_car() {
        let spec = VehicleSpec::from_spec("sedan").unwrap();
        let f = drive_figures(&spec, &WorldConfig::default(), 30.0).unwrap();
        let t = f.zero_to_50_kmh_s.unwrap();
        assert!((2.0..15.0).contains(&t), "0-50 km/h in {t} s");
        assert!(f.top_speed_reached_kmh > 50.0, "{f:?}");
        let b = f.braking_50_to_0_m.unwrap();
        assert!((3.0..40.0).contains(&b), "50-0 km/h in {b} m");
    }
}
