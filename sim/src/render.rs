//! [`TopDown`]: an RGB picture of the car in its town from above, egocentric (the car points
//! up), for videos and viewers (`render_mode="rgb_array"` in the Python package).
//!
//! It reuses the observation raster's machinery (the town rasterised once, a rotated window
//! sampled per frame) at a viewing resolution of its own, so a picture costs a few hundred
//! microseconds and never changes what the agent observes.

use crate::raster::{RasterChannel, RasterConfig, RasterRenderer, TownRaster};
use crate::{Env, SimError};

/// Finest view, metres per pixel (the town is rasterised at half of it).
pub const MIN_RESOLUTION: f64 = 0.05;
/// Largest view side, pixels.
pub const MAX_SIZE: usize = 4096;
/// Largest rasterised town, pixels (one byte each): 2 km x 2 km at 0.125 m/px.
const MAX_TOWN_PIXELS: f64 = 256.0e6;

/// Colours, RGB: ground, road, lane markings, route, car.
const GROUND: [u8; 3] = [92, 118, 82];
const ROAD: [u8; 3] = [62, 62, 66];
const MARKING: [u8; 3] = [236, 236, 230];
const ROUTE: [u8; 3] = [64, 128, 214];
const CAR: [u8; 3] = [222, 48, 40];

/// A top-down view of one env's town (see the module docs). Build one per town and size; it
/// holds the town rasterised at half the view's metres per pixel.
#[derive(Debug, Clone)]
pub struct TopDown {
    config: RasterConfig,
    renderer: RasterRenderer,
    map: TownRaster,
    channels: Vec<f32>,
}

impl TopDown {
    /// A `size` × `size` view at `resolution` metres per pixel, of `env`'s town and car (the
    /// car at 70% of the height, seeing ahead). A size outside `1..=`[`MAX_SIZE`], a
    /// resolution below [`MIN_RESOLUTION`] (or not finite), or a town too large to rasterise
    /// at that resolution (over 256 M pixels) is an error.
    pub fn new(env: &Env, size: usize, resolution: f64) -> Result<Self, SimError> {
        if !(1..=MAX_SIZE).contains(&size) {
            return Err(SimError::Config(format!(
                "render: size must be 1..={MAX_SIZE} pixels (got {size})"
            )));
        }
        if !(resolution.is_finite() && resolution >= MIN_RESOLUTION) {
            return Err(SimError::Config(format!(
                "render: resolution must be at least {MIN_RESOLUTION} metres per pixel (got \
                 {resolution})"
            )));
        }
        let (lo, hi) = env.town().bounds();
        let town_px = ((hi[0] - lo[0] + 4.0) / (0.5 * resolution))
            * ((hi[1] - lo[1] + 4.0) / (0.5 * resolution));
        if town_px > MAX_TOWN_PIXELS {
            return Err(SimError::Config(format!(
                "render: the town ({:.0} m x {:.0} m) is too large to draw at {resolution} m per \
                 pixel; use a coarser resolution",
                hi[0] - lo[0],
                hi[1] - lo[1]
            )));
        }
        let config = RasterConfig {
            size,
            resolution,
            ego_row: 0.7,
            channels: vec![
                RasterChannel::Drivable,
                RasterChannel::LaneMarkings,
                RasterChannel::Route,
                RasterChannel::Ego,
            ],
        };
        let chassis = &env.vehicle_spec().chassis;
        let footprint = (
            chassis.box_center[0],
            chassis.half_extents[0],
            chassis.half_extents[1],
        );
        Ok(Self {
            renderer: RasterRenderer::new(&config, footprint),
            map: TownRaster::new(env.town(), 0.5 * resolution, 0.15_f64.max(resolution)),
            channels: vec![0.0; config.len()],
            config,
        })
    }

    /// Side of the picture, pixels.
    pub fn size(&self) -> usize {
        self.config.size
    }

    /// Metres per pixel.
    pub fn resolution(&self) -> f64 {
        self.config.resolution
    }

    /// Draws `env`'s current state into `rgb` (height × width × 3, row-major, row 0 ahead).
    ///
    /// # Panics
    /// If `rgb` is not `size² · 3` long.
    pub fn render(&mut self, env: &Env, rgb: &mut [u8]) {
        let n = self.config.size;
        assert_eq!(
            rgb.len(),
            n * n * 3,
            "a top-down picture is size x size x 3"
        );
        let pose = env.pose();
        let route = env.route_window(n as f64 * self.config.resolution * 1.5);
        let width = 2.0 * env.info().measurements.half_lane_width.max(1.0);
        self.renderer.render(
            &self.map,
            (pose.x, pose.y, pose.yaw),
            route,
            width,
            &mut self.channels,
        );
        let plane = n * n;
        let (drivable, rest) = self.channels.split_at(plane);
        let (marking, rest) = rest.split_at(plane);
        let (on_route, ego) = rest.split_at(plane);
        for (i, px) in rgb.chunks_exact_mut(3).enumerate() {
            let mut c = if drivable[i] > 0.0 { ROAD } else { GROUND };
            if on_route[i] > 0.0 {
                c = blend(c, ROUTE, 0.45);
            }
            if marking[i] > 0.0 {
                c = MARKING;
            }
            if ego[i] > 0.0 {
                c = CAR;
            }
            px.copy_from_slice(&c);
        }
    }
}

/// `a` mixed with `b` at weight `w` of `b`.
fn blend(a: [u8; 3], b: [u8; 3], w: f32) -> [u8; 3] {
    let mix = |x: u8, y: u8| (x as f32 * (1.0 - w) + y as f32 * w).round() as u8;
    [mix(a[0], b[0]), mix(a[1], b[1]), mix(a[2], b[2])]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::EnvConfig;

    #[test]
    fn the_car_is_drawn_on_the_road_at_its_row() {
        let mut env = Env::new(EnvConfig::default()).unwrap();
        env.reset(3);
        let mut view = TopDown::new(&env, 96, 0.5).unwrap();
        let mut rgb = vec![0u8; 96 * 96 * 3];
        view.render(&env, &mut rgb);
        let at = |x: usize, y: usize| {
            let i = (y * 96 + x) * 3;
            [rgb[i], rgb[i + 1], rgb[i + 2]]
        };
        // The car's centre: the middle column, 70% down.
        assert_eq!(at(48, 67), CAR);
        // It starts on a road: some road or route pixels just ahead of it.
        let road_ahead = (40..56)
            .flat_map(|x| (50..60).map(move |y| (x, y)))
            .filter(|&(x, y)| at(x, y) != GROUND)
            .count();
        assert!(road_ahead > 100, "{road_ahead} road pixels ahead");
        // Deterministic.
        let mut again = vec![0u8; rgb.len()];
        view.render(&env, &mut again);
        assert_eq!(rgb, again);
    }

    #[test]
    fn sizes_and_resolutions_that_cannot_be_drawn_are_errors() {
        let env = Env::new(EnvConfig::default()).unwrap();
        for (size, res) in [
            (0, 0.5),
            (5000, 0.5),
            (64, 0.001),
            (64, f64::NAN),
            (64, -1.0),
        ] {
            let e = TopDown::new(&env, size, res).unwrap_err().to_string();
            assert!(e.contains("render:"), "{e}");
        }
    }
}
