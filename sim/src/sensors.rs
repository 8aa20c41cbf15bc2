//! Ray sensors: the lane sensor (rays against lane boundaries and road edges) and the
//! obstacle sensor (rays against curbs and props, like a 2D lidar), both cast in the ground
//! plane against static segment geometry built once per town ([`RayScene`]), independent of
//! the physics world.
//!
//! Two casters give the same distances (a test pins it):
//!
//! - [`RayBackend::Grid`] (default): the segments binned in a uniform 2D grid (4 m cells),
//!   traversed cell by cell along the ray (Amanatides-Woo).
//! - [`RayBackend::Parry`]: each segment as one triangle standing on it (its cut with z = 0
//!   is exactly the segment) in a parry `TriMesh`, cast with parry's BVH. An order of
//!   magnitude slower than the grid, so it is kept as the reference the grid is checked
//!   against.
//!
//! What each costs per ray is measured in `sim/README.md` ("Pieces", "Speed").

use ocirl_towns::{Town, Vec2};
use rapier3d::parry::query::{Ray, RayCast};
use rapier3d::parry::shape::TriMesh;
use rapier3d::prelude::Vector;
use serde::{Deserialize, Serialize};

use crate::SimError;

/// A fan of rays in the ground plane, centred on the car's heading.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RayFan {
    /// Number of rays (0 disables the sensor).
    pub count: usize,
    /// Angular spread, degrees. Below 360 the rays run from −fov/2 to +fov/2 (both ends
    /// included; one ray points straight ahead); at 360 they are evenly spaced around the
    /// car, the first straight ahead.
    pub fov_deg: f64,
    /// Range, m; a reading is distance / range, 1 when nothing is within range.
    pub range: f64,
}

impl RayFan {
    /// The rays' angles relative to the heading, rad (+ = left), in order.
    pub fn angles(&self) -> Vec<f64> {
        let n = self.count;
        let fov = self.fov_deg.to_radians();
        if n == 0 {
            return Vec::new();
        }
        if n == 1 {
            return vec![0.0];
        }
        if self.fov_deg >= 360.0 {
            (0..n)
                .map(|i| std::f64::consts::TAU * i as f64 / n as f64)
                .map(|a| {
                    if a > std::f64::consts::PI {
                        a - std::f64::consts::TAU
                    } else {
                        a
                    }
                })
                .collect()
        } else {
            (0..n)
                .map(|i| -0.5 * fov + fov * i as f64 / (n - 1) as f64)
                .collect()
        }
    }

    /// Checks ranges.
    pub fn validate(&self, name: &str) -> Result<(), SimError> {
        if self.count > 1024
            || !(self.fov_deg.is_finite() && self.fov_deg > 0.0 && self.fov_deg <= 360.0)
            || !(self.range.is_finite() && self.range > 0.0)
        {
            return Err(SimError::Config(format!(
                "sensors.{name}: count <= 1024, 0 < fov_deg <= 360 and range > 0 required (got {self:?})"
            )));
        }
        Ok(())
    }
}

/// Which ray sensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RaySensor {
    /// Lane boundaries and road edges.
    Lane,
    /// Curbs and props.
    Obstacle,
}

/// Which ray caster (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RayBackend {
    /// Uniform 2D grid of segments (fast; default).
    #[default]
    Grid,
    /// parry `TriMesh` (the reference; much slower, see the module docs).
    Parry,
}

/// Segments binned in a uniform grid.
#[derive(Clone, Debug)]
struct SegmentGrid {
    origin: Vec2,
    cell: f64,
    nx: usize,
    ny: usize,
    /// `starts[c]..starts[c + 1]` indexes `items` for cell `c = y * nx + x`.
    starts: Vec<u32>,
    items: Vec<u32>,
    segs: Vec<[f64; 4]>,
}

const GRID_CELL: f64 = 4.0;

impl SegmentGrid {
    fn new(segments: &[(Vec2, Vec2)]) -> Option<Self> {
        if segments.is_empty() {
            return None;
        }
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for (a, b) in segments {
            for p in [a, b] {
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
        let origin = [lo[0] - 1.0, lo[1] - 1.0];
        let nx = (((hi[0] + 1.0 - origin[0]) / GRID_CELL).ceil() as usize).max(1);
        let ny = (((hi[1] + 1.0 - origin[1]) / GRID_CELL).ceil() as usize).max(1);
        let cell_of =
            |v: f64, o: f64, n: usize| (((v - o) / GRID_CELL).floor().max(0.0) as usize).min(n - 1);
        let mut per_cell: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        for (i, (a, b)) in segments.iter().enumerate() {
            let eps = 1e-6;
            let (x0, x1) = (
                cell_of(a[0].min(b[0]) - eps, origin[0], nx),
                cell_of(a[0].max(b[0]) + eps, origin[0], nx),
            );
            let (y0, y1) = (
                cell_of(a[1].min(b[1]) - eps, origin[1], ny),
                cell_of(a[1].max(b[1]) + eps, origin[1], ny),
            );
            for y in y0..=y1 {
                for x in x0..=x1 {
                    // Keep only cells the segment really crosses (diagonal segments).
                    let cmin = [
                        origin[0] + x as f64 * GRID_CELL - eps,
                        origin[1] + y as f64 * GRID_CELL - eps,
                    ];
                    let cmax = [
                        cmin[0] + GRID_CELL + 2.0 * eps,
                        cmin[1] + GRID_CELL + 2.0 * eps,
                    ];
                    if segment_touches_box(*a, *b, cmin, cmax) {
                        per_cell[y * nx + x].push(i as u32);
                    }
                }
            }
        }
        let mut starts = Vec::with_capacity(nx * ny + 1);
        let mut items = Vec::new();
        for c in &per_cell {
            starts.push(items.len() as u32);
            items.extend_from_slice(c);
        }
        starts.push(items.len() as u32);
        Some(Self {
            origin,
            cell: GRID_CELL,
            nx,
            ny,
            starts,
            items,
            segs: segments
                .iter()
                .map(|(a, b)| [a[0], a[1], b[0] - a[0], b[1] - a[1]])
                .collect(),
        })
    }

    /// Distance to the first segment along the unit direction `d` from `o`, or `max`.
    fn cast(&self, o: Vec2, d: Vec2, max: f64) -> f64 {
        // Clip the ray to the grid's box.
        let lo = self.origin;
        let hi = [
            lo[0] + self.nx as f64 * self.cell,
            lo[1] + self.ny as f64 * self.cell,
        ];
        let (mut t0, mut t1) = (0.0f64, max);
        for k in 0..2 {
            if d[k].abs() < 1e-300 {
                if o[k] < lo[k] || o[k] > hi[k] {
                    return max;
                }
            } else {
                let inv = 1.0 / d[k];
                let (mut a, mut b) = ((lo[k] - o[k]) * inv, (hi[k] - o[k]) * inv);
                if a > b {
                    std::mem::swap(&mut a, &mut b);
                }
                t0 = t0.max(a);
                t1 = t1.min(b);
            }
        }
        if t0 > t1 {
            return max;
        }
        let start = [o[0] + d[0] * t0, o[1] + d[1] * t0];
        let mut cx = (((start[0] - lo[0]) / self.cell).floor().max(0.0) as usize).min(self.nx - 1);
        let mut cy = (((start[1] - lo[1]) / self.cell).floor().max(0.0) as usize).min(self.ny - 1);
        let step_x: isize = if d[0] > 0.0 { 1 } else { -1 };
        let step_y: isize = if d[1] > 0.0 { 1 } else { -1 };
        let next_boundary = |c: usize, step: isize, o: f64, dk: f64, lo: f64| -> (f64, f64) {
            if dk.abs() < 1e-300 {
                return (f64::INFINITY, f64::INFINITY);
            }
            let edge = lo + (c as f64 + if step > 0 { 1.0 } else { 0.0 }) * self.cell;
            ((edge - o) / dk, self.cell / dk.abs())
        };
        let (mut tx, dtx) = next_boundary(cx, step_x, o[0], d[0], lo[0]);
        let (mut ty, dty) = next_boundary(cy, step_y, o[1], d[1], lo[1]);
        let mut best = max;
        loop {
            let c = cy * self.nx + cx;
            for &i in &self.items[self.starts[c] as usize..self.starts[c + 1] as usize] {
                let [ax, ay, ex, ey] = self.segs[i as usize];
                let denom = d[0] * ey - d[1] * ex;
                if denom.abs() < 1e-12 {
                    continue;
                }
                let (wx, wy) = (ax - o[0], ay - o[1]);
                let t = (wx * ey - wy * ex) / denom;
                let u = (wx * d[1] - wy * d[0]) / denom;
                if t >= 0.0 && t < best && (0.0..=1.0).contains(&u) {
                    best = t;
                }
            }
            let t_exit = tx.min(ty);
            if best <= t_exit || t_exit > t1 {
                return best;
            }
            if tx < ty {
                let n = cx as isize + step_x;
                if n < 0 || n >= self.nx as isize {
                    return best;
                }
                cx = n as usize;
                tx += dtx;
            } else {
                let n = cy as isize + step_y;
                if n < 0 || n >= self.ny as isize {
                    return best;
                }
                cy = n as usize;
                ty += dty;
            }
        }
    }
}

/// Whether segment a-b touches the box [lo, hi] (Liang-Barsky clip).
fn segment_touches_box(a: Vec2, b: Vec2, lo: Vec2, hi: Vec2) -> bool {
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for k in 0..2 {
        if d[k].abs() < 1e-300 {
            if a[k] < lo[k] || a[k] > hi[k] {
                return false;
            }
        } else {
            let (mut p, mut q) = ((lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]);
            if p > q {
                std::mem::swap(&mut p, &mut q);
            }
            t0 = t0.max(p);
            t1 = t1.min(q);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// The geometry of one sensor in both casters' forms.
#[derive(Clone)]
struct SensorGeometry {
    grid: Option<SegmentGrid>,
    mesh: Option<TriMesh>,
    segments: usize,
}

impl SensorGeometry {
    fn new(segments: Vec<(Vec2, Vec2)>) -> Self {
        let segments: Vec<(Vec2, Vec2)> = segments
            .into_iter()
            .filter(|(a, b)| {
                let l2 = (b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2);
                l2.is_finite() && l2 > 1e-12
            })
            .collect();
        Self {
            grid: SegmentGrid::new(&segments),
            mesh: segment_mesh(segments.iter().copied()),
            segments: segments.len(),
        }
    }
}

/// The static ray geometry of a town: one segment set per sensor.
#[derive(Clone)]
pub struct RayScene {
    lane: SensorGeometry,
    obstacle: SensorGeometry,
    backend: RayBackend,
}

impl std::fmt::Debug for RayScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RayScene")
            .field("lane_segments", &self.lane.segments)
            .field("obstacle_segments", &self.obstacle.segments)
            .field("backend", &self.backend)
            .finish()
    }
}

/// One triangle per segment whose z = 0 cut is the segment: apex below its midpoint at
/// z = −1, the two top corners at z = +1 so the edges cross z = 0 at the segment's ends.
fn segment_mesh(segments: impl Iterator<Item = (Vec2, Vec2)>) -> Option<TriMesh> {
    let mut vertices = Vec::new();
    let mut indices = Vec::new();
    for (a, b) in segments {
        let len2 = (b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2);
        if !(len2.is_finite() && len2 > 1e-12) {
            continue;
        }
        let c = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
        let i = vertices.len() as u32;
        vertices.push(Vector::new(c[0] as f32, c[1] as f32, -1.0));
        vertices.push(Vector::new(
            (2.0 * a[0] - c[0]) as f32,
            (2.0 * a[1] - c[1]) as f32,
            1.0,
        ));
        vertices.push(Vector::new(
            (2.0 * b[0] - c[0]) as f32,
            (2.0 * b[1] - c[1]) as f32,
            1.0,
        ));
        indices.push([i, i + 1, i + 2]);
    }
    if indices.is_empty() {
        return None;
    }
    Some(TriMesh::new(vertices, indices).expect("non-degenerate triangles"))
}

impl RayScene {
    /// Builds the meshes from raw segments: `lane` for the lane sensor, `obstacle` for the
    /// obstacle sensor.
    pub fn from_segments(lane: &[[Vec2; 2]], obstacle: &[[Vec2; 2]]) -> Self {
        Self {
            lane: SensorGeometry::new(lane.iter().map(|s| (s[0], s[1])).collect()),
            obstacle: SensorGeometry::new(obstacle.iter().map(|s| (s[0], s[1])).collect()),
            backend: RayBackend::Grid,
        }
    }

    /// The same scene cast with another backend.
    pub fn with_backend(mut self, backend: RayBackend) -> Self {
        self.backend = backend;
        self
    }

    /// The caster in use.
    pub fn backend(&self) -> RayBackend {
        self.backend
    }

    /// The lane sensor sees `lane_boundaries` and `road_edges`; the obstacle sensor sees
    /// `road_edges` (the curbs) and the four sides of every prop.
    pub fn from_town(town: &Town) -> Self {
        let lane = town
            .lane_boundaries()
            .iter()
            .chain(town.road_edges())
            .map(|s| (s.a, s.b));
        let props = town.props().iter().flat_map(|p| {
            let c = p.corners();
            (0..4).map(move |i| (c[i], c[(i + 1) % 4]))
        });
        let obstacle = town.road_edges().iter().map(|s| (s.a, s.b)).chain(props);
        Self {
            lane: SensorGeometry::new(lane.collect()),
            obstacle: SensorGeometry::new(obstacle.collect()),
            backend: RayBackend::Grid,
        }
    }

    /// Casts the fan from `origin` (ground plane, m) around `yaw` (rad) and writes the
    /// normalised distances (0..1, 1 = nothing within range) into `out` (`fan.count` long).
    /// `angles` are the fan's precomputed [`RayFan::angles`].
    pub fn cast(
        &self,
        sensor: RaySensor,
        origin: Vec2,
        yaw: f64,
        fan: &RayFan,
        angles: &[f64],
        out: &mut [f32],
    ) {
        let geometry = match sensor {
            RaySensor::Lane => &self.lane,
            RaySensor::Obstacle => &self.obstacle,
        };
        match (self.backend, &geometry.grid, &geometry.mesh) {
            (RayBackend::Grid, Some(grid), _) => {
                for (slot, a) in out.iter_mut().zip(angles) {
                    let (s, c) = (yaw + a).sin_cos();
                    let toi = grid.cast(origin, [c, s], fan.range);
                    *slot = (toi / fan.range).clamp(0.0, 1.0) as f32;
                }
            }
            (RayBackend::Parry, _, Some(mesh)) => {
                let o = Vector::new(origin[0] as f32, origin[1] as f32, 0.0);
                let range = fan.range as f32;
                for (slot, a) in out.iter_mut().zip(angles) {
                    let (s, c) = (yaw + a).sin_cos();
                    let ray = Ray::new(o, Vector::new(c as f32, s as f32, 0.0));
                    let toi = mesh.cast_local_ray(&ray, range, true).unwrap_or(range);
                    *slot = (toi / range).clamp(0.0, 1.0);
                }
            }
            _ => out.fill(1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fan_angles() {
        let f = RayFan {
            count: 5,
            fov_deg: 180.0,
            range: 10.0,
        };
        let a = f.angles();
        assert_eq!(a.len(), 5);
        assert!((a[0] + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(a[2].abs() < 1e-12);
        let full = RayFan {
            fov_deg: 360.0,
            count: 4,
            range: 1.0,
        }
        .angles();
        assert!((full[1] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((full[2] - std::f64::consts::PI).abs() < 1e-12);
        assert!((full[3] + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn rays_hit_segments_at_the_right_distance() {
        // A wall at x = 5 from y = -10 to 10, and a lane line at y = 2.
        let scene = RayScene::from_segments(
            &[[[-50.0, 2.0], [50.0, 2.0]]],
            &[[[5.0, -10.0], [5.0, 10.0]]],
        );
        let fan = RayFan {
            count: 3,
            fov_deg: 180.0,
            range: 20.0,
        };
        let angles = fan.angles();
        for backend in [RayBackend::Grid, RayBackend::Parry] {
            let scene = scene.clone().with_backend(backend);
            let mut out = [0.0; 3];
            let yaw = 0.001;
            scene.cast(
                RaySensor::Obstacle,
                [0.0, 0.0],
                yaw,
                &fan,
                &angles,
                &mut out,
            );
            // Right: nothing; ahead: 5 m; left: nothing.
            assert_eq!(out[0], 1.0);
            assert!(
                (out[1] - 5.0 / 20.0 / yaw.cos() as f32).abs() < 1e-4,
                "{out:?}"
            );
            assert_eq!(out[2], 1.0);
            scene.cast(RaySensor::Lane, [0.0, 0.0], yaw, &fan, &angles, &mut out);
            assert_eq!(out[0], 1.0);
            assert!((out[2] - 2.0 / 20.0).abs() < 1e-4, "{out:?}");
            // Out of range.
            scene.cast(
                RaySensor::Obstacle,
                [-30.0, 0.0],
                yaw,
                &fan,
                &angles,
                &mut out,
            );
            assert_eq!(out[1], 1.0);
        }
    }
}
