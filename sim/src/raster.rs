//! The bird's-eye raster: C × H × W channels around the car (drivable area, lane markings,
//! route, ego), the image input of the paper's CNN.
//!
//! The town is rasterised once ([`TownRaster`], at half the output resolution, shared by
//! every env of the town); each step samples a rotated window of it (nearest neighbour) and
//! draws the route ahead and the ego footprint. The image is egocentric: up is the car's
//! forward direction, right is the car's right; row 0 is the far end ahead.

use ocirl_towns::{Town, Vec2};
use serde::{Deserialize, Serialize};

use crate::SimError;

/// One raster channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RasterChannel {
    /// 1 on lanes and junctions.
    Drivable,
    /// 1 on painted lines (centre lines and lines between same-direction lanes).
    LaneMarkings,
    /// 1 on the route's lanes ahead (and a little behind) the car.
    Route,
    /// 1 on the car's own footprint.
    Ego,
}

/// Raster settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RasterConfig {
    /// Image width and height, pixels (default 64).
    pub size: usize,
    /// Metres per pixel (default 0.5: a 32 m × 32 m window).
    pub resolution: f64,
    /// Row of the car's centre as a fraction of the height from the top (default 0.75: it sees
    /// three quarters of the window ahead).
    pub ego_row: f64,
    /// The channels, in order (default all four: drivable, lane_markings, route, ego).
    pub channels: Vec<RasterChannel>,
}

impl Default for RasterConfig {
    fn default() -> Self {
        Self {
            size: 64,
            resolution: 0.5,
            ego_row: 0.75,
            channels: vec![
                RasterChannel::Drivable,
                RasterChannel::LaneMarkings,
                RasterChannel::Route,
                RasterChannel::Ego,
            ],
        }
    }
}

impl RasterConfig {
    /// Floats in one image: channels × size × size.
    pub fn len(&self) -> usize {
        self.channels.len() * self.size * self.size
    }

    /// Whether the image has no pixels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<(), SimError> {
        let ok = (1..=512).contains(&self.size)
            && self.resolution.is_finite()
            && self.resolution > 0.01
            && (0.0..=1.0).contains(&self.ego_row)
            && !self.channels.is_empty();
        if !ok {
            return Err(SimError::Config(format!(
                "sensors.raster: 1 <= size <= 512, resolution > 0.01 m, 0 <= ego_row <= 1 and at least one channel required (got {self:?})"
            )));
        }
        Ok(())
    }
}

const DRIVABLE: u8 = 1;
const MARKING: u8 = 2;

/// A town rasterised once: a bit map of drivable area and lane markings.
#[derive(Clone)]
pub struct TownRaster {
    origin: Vec2,
    resolution: f64,
    width: usize,
    height: usize,
    bits: Vec<u8>,
}

impl std::fmt::Debug for TownRaster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TownRaster")
            .field("resolution", &self.resolution)
            .field("width", &self.width)
            .field("height", &self.height)
            .finish_non_exhaustive()
    }
}

/// Calls `set(x, y)` for every pixel whose centre lies inside the polygon (even-odd rule);
/// the polygon is in pixel coordinates (pixel (x, y) covers [x, x+1) × [y, y+1)).
fn fill_polygon(poly: &[Vec2], width: usize, height: usize, mut set: impl FnMut(usize, usize)) {
    if poly.len() < 3 {
        return;
    }
    let (mut y0, mut y1) = (f64::MAX, f64::MIN);
    for p in poly {
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    let row0 = (y0 - 0.5).ceil().max(0.0) as usize;
    let row1 = ((y1 - 0.5).floor()).min(height as f64 - 1.0);
    if row1 < 0.0 {
        return;
    }
    let mut xs: Vec<f64> = Vec::with_capacity(8);
    for row in row0..=row1 as usize {
        let yc = row as f64 + 0.5;
        xs.clear();
        for i in 0..poly.len() {
            let a = poly[i];
            let b = poly[(i + 1) % poly.len()];
            if (a[1] <= yc) != (b[1] <= yc) {
                xs.push(a[0] + (yc - a[1]) / (b[1] - a[1]) * (b[0] - a[0]));
            }
        }
        xs.sort_by(f64::total_cmp);
        for pair in xs.chunks_exact(2) {
            let c0 = (pair[0] - 0.5).ceil().max(0.0) as usize;
            let c1 = (pair[1] - 0.5).floor().min(width as f64 - 1.0);
            if c1 < 0.0 {
                continue;
            }
            for col in c0..=c1 as usize {
                set(col, row);
            }
        }
    }
}

/// The quad covering segment a–b with the given full width, extended by `extend` at both
/// ends.
fn segment_quad(a: Vec2, b: Vec2, width: f64, extend: f64) -> Option<[Vec2; 4]> {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len = (dx * dx + dy * dy).sqrt();
    if len.is_nan() || len <= 1e-9 {
        return None;
    }
    let (ux, uy) = (dx / len, dy / len);
    let (nx, ny) = (-uy * 0.5 * width, ux * 0.5 * width);
    let a = [a[0] - ux * extend, a[1] - uy * extend];
    let b = [b[0] + ux * extend, b[1] + uy * extend];
    Some([
        [a[0] + nx, a[1] + ny],
        [b[0] + nx, b[1] + ny],
        [b[0] - nx, b[1] - ny],
        [a[0] - nx, a[1] - ny],
    ])
}

impl TownRaster {
    /// Rasterises the town's lanes, junctions and lane markings at `resolution` m/px.
    /// Markings are drawn `line_width` m wide.
    pub fn new(town: &Town, resolution: f64, line_width: f64) -> Self {
        let (lo, hi) = town.bounds();
        let origin = [lo[0] - 2.0, lo[1] - 2.0];
        let width = (((hi[0] + 2.0) - origin[0]) / resolution).ceil() as usize;
        let height = (((hi[1] + 2.0) - origin[1]) / resolution).ceil() as usize;
        let mut r = Self {
            origin,
            resolution,
            width,
            height,
            bits: vec![0; width * height],
        };
        let to_px = |p: Vec2| {
            [
                (p[0] - origin[0]) / resolution,
                (p[1] - origin[1]) / resolution,
            ]
        };
        let (w, h) = (width, height);
        let bits = &mut r.bits;
        for lane in town.lanes().iter().filter(|l| !l.is_connection()) {
            let pts = lane.centerline.points();
            for seg in pts.windows(2) {
                // Extend by half a lane width so joints of curved centerlines leave no gaps.
                if let Some(q) = segment_quad(seg[0], seg[1], lane.width, 0.25 * lane.width) {
                    fill_polygon(&q.map(to_px), w, h, |x, y| bits[y * w + x] |= DRIVABLE);
                }
            }
        }
        // Roads' lanes end where junctions begin; the junction outlines fill the rest.
        for j in town.junctions() {
            let poly: Vec<Vec2> = j.boundary.iter().map(|&p| to_px(p)).collect();
            fill_polygon(&poly, w, h, |x, y| bits[y * w + x] |= DRIVABLE);
        }
        for s in town.lane_boundaries() {
            if let Some(q) = segment_quad(s.a, s.b, line_width, 0.0) {
                fill_polygon(&q.map(to_px), w, h, |x, y| bits[y * w + x] |= MARKING);
            }
        }
        r
    }

    /// Whether the map marks `p` as drivable (nearest pixel); off the map: false.
    pub fn drivable_at(&self, p: Vec2) -> bool {
        self.at(p) & DRIVABLE != 0
    }

    fn at(&self, p: Vec2) -> u8 {
        let x = ((p[0] - self.origin[0]) / self.resolution).floor();
        let y = ((p[1] - self.origin[1]) / self.resolution).floor();
        if x < 0.0 || y < 0.0 || x >= self.width as f64 || y >= self.height as f64 {
            return 0;
        }
        self.bits[y as usize * self.width + x as usize]
    }

    /// Bytes of the map.
    pub fn memory_bytes(&self) -> usize {
        self.bits.len()
    }
}

/// Per-env raster state: the precomputed ego channel.
#[derive(Clone, Debug)]
pub(crate) struct RasterRenderer {
    config: RasterConfig,
    ego: Vec<f32>,
}

impl RasterRenderer {
    /// `footprint`: the car's box on the ground in its own frame (x forward, y left):
    /// (centre x, half length, half width).
    pub(crate) fn new(config: &RasterConfig, footprint: (f64, f64, f64)) -> Self {
        let n = config.size;
        let mut ego = vec![0.0; n * n];
        let (cx, hl, hw) = footprint;
        let quad = [[cx - hl, hw], [cx + hl, hw], [cx + hl, -hw], [cx - hl, -hw]]
            .map(|p| local_to_px(config, p));
        fill_polygon(&quad, n, n, |x, y| ego[y * n + x] = 1.0);
        Self {
            config: config.clone(),
            ego,
        }
    }

    /// Renders the window around `pose` (x, y, yaw) into `out` (channels × size × size).
    /// `route` is the route's path points near the car; `route_width` the width to draw it.
    pub(crate) fn render(
        &self,
        map: &TownRaster,
        pose: (f64, f64, f64),
        route: &[Vec2],
        route_width: f64,
        out: &mut [f32],
    ) {
        let c = &self.config;
        let n = c.size;
        let (px, py, yaw) = pose;
        let (s, co) = yaw.sin_cos();
        for (k, channel) in c.channels.iter().enumerate() {
            let img = &mut out[k * n * n..(k + 1) * n * n];
            match channel {
                RasterChannel::Drivable | RasterChannel::LaneMarkings => {
                    let bit = if *channel == RasterChannel::Drivable {
                        DRIVABLE
                    } else {
                        MARKING
                    };
                    // Pixel (col, row) centre in the car frame: forward f, left l.
                    let inv = 1.0 / map.resolution;
                    for row in 0..n {
                        let f = (c.ego_row * n as f64 - row as f64 - 0.5) * c.resolution;
                        let l0 = (0.5 * n as f64 - 0.5) * c.resolution;
                        // World point of column 0 and the step per column (towards the right).
                        let wx0 = px + co * f - s * l0;
                        let wy0 = py + s * f + co * l0;
                        let (dx, dy) = (s * c.resolution, -co * c.resolution);
                        let mut mx = (wx0 - map.origin[0]) * inv;
                        let mut my = (wy0 - map.origin[1]) * inv;
                        let (sx, sy) = (dx * inv, dy * inv);
                        let line = &mut img[row * n..(row + 1) * n];
                        for v in line.iter_mut() {
                            let inside = mx >= 0.0
                                && my >= 0.0
                                && mx < map.width as f64
                                && my < map.height as f64;
                            *v = if inside
                                && map.bits[my as usize * map.width + mx as usize] & bit != 0
                            {
                                1.0
                            } else {
                                0.0
                            };
                            mx += sx;
                            my += sy;
                        }
                    }
                }
                RasterChannel::Route => {
                    img.fill(0.0);
                    let to_local = |p: Vec2| {
                        let (dx, dy) = (p[0] - px, p[1] - py);
                        [co * dx + s * dy, -s * dx + co * dy]
                    };
                    for seg in route.windows(2) {
                        let a = to_local(seg[0]);
                        let b = to_local(seg[1]);
                        if let Some(q) = segment_quad(a, b, route_width, 0.25 * route_width) {
                            let q = q.map(|p| local_to_px(c, p));
                            fill_polygon(&q, n, n, |x, y| img[y * n + x] = 1.0);
                        }
                    }
                }
                RasterChannel::Ego => img.copy_from_slice(&self.ego),
            }
        }
    }
}

/// Car-frame point (forward, left) in metres to image pixel coordinates (x = column,
/// y = row), continuous.
fn local_to_px(c: &RasterConfig, p: Vec2) -> Vec2 {
    let n = c.size as f64;
    [
        0.5 * n - p[1] / c.resolution,
        c.ego_row * n - p[0] / c.resolution,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polygon_fill_covers_pixel_centres() {
        let mut hits = Vec::new();
        fill_polygon(
            &[[1.0, 1.0], [4.0, 1.0], [4.0, 3.0], [1.0, 3.0]],
            10,
            10,
            |x, y| hits.push((x, y)),
        );
        assert_eq!(hits.len(), 6);
        assert!(hits.contains(&(1, 1)) && hits.contains(&(3, 2)) && !hits.contains(&(4, 1)));
        // Clipped to the image.
        let mut n = 0;
        fill_polygon(
            &[[-5.0, -5.0], [50.0, -5.0], [50.0, 50.0], [-5.0, 50.0]],
            4,
            3,
            |_, _| n += 1,
        );
        assert_eq!(n, 12);
    }

    #[test]
    fn ego_footprint_sits_at_the_ego_row() {
        let c = RasterConfig::default();
        let r = RasterRenderer::new(&c, (0.0, 2.35, 0.9));
        let n = c.size;
        let lit: Vec<(usize, usize)> = (0..n * n)
            .filter(|i| r.ego[*i] > 0.0)
            .map(|i| (i % n, i / n))
            .collect();
        // 4.7 m x 1.8 m at 0.5 m/px: about 9-10 rows by 3-4 columns around (32, 48).
        assert!(lit.len() >= 27 && lit.len() <= 40, "{}", lit.len());
        assert!(
            lit.iter()
                .all(|&(x, y)| (30..=33).contains(&x) && (43..=52).contains(&y))
        );
    }
}
