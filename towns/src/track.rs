//! Race tracks: closed one-lane circuits like OpenAI CarRacing's, for the paper's CarRacing
//! half (lane keeping, eq. 9).
//!
//! A track is a [`Town`] like any other (the sim, the sensors, the raster, routes, maps and
//! `ocirl town` all work on it), with one road, one lane and no junctions:
//!
//! - **Generation** ([`generate_layout`], `track:N`) follows CarRacing's `_create_track`:
//!   `TrackParams::checkpoints` checkpoints at jittered angles around a centre, at radii
//!   drawn between a third of [`TrackParams::radius`] and all of it, the first and the last at
//!   1.5 times it (CarRacing's long start straight). CarRacing then steers a point towards
//!   the checkpoints with a limited turn rate; here the checkpoints are joined by a closed
//!   centripetal Catmull-Rom spline, which passes through every one and has no cusps or
//!   self-loops between them. A draw whose spline bends tighter than
//!   [`TrackParams::min_curve_radius`] or comes too close to itself is redrawn (from a seed
//!   derived from the track's), as CarRacing redraws a track that does not close.
//! - **The layout** of a generated track is a `[track]` table with the checkpoints as
//!   `points`; a hand-written `[track]` is built the same way (`build`), so a generated
//!   track written out with [`crate::Layout::to_toml`] reads back as the same town.
//! - **Geometry**: the centreline is resampled every [`STEP`] m; the edges are its offsets at
//!   half the width; the drivable surface is the band between them, tagged as the lane, and
//!   everything else is grass ([`crate::Area::Offroad`]). The edges are painted lines
//!   ([`Town::lane_boundaries`], what the lane sensor sees); with `curbs = true` they are
//!   also curbs ([`Town::road_edges`], colliders in the sim).
//! - **Checks**: a bend tighter than `min_curve_radius` (the curvature over ±[`STEP`]·2 m), or
//!   two parts of the circuit more than half a tightest circle apart along it whose
//!   centrelines are closer than the width plus [`MIN_GRASS`] m, is a [`ErrorKind::Track`]
//!   error naming where.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::build::{Parts, assemble, place_props, push_line, quads};
use crate::error::{ErrorKind, LayoutError};
use crate::geom::{Polyline, add, dist, heading_of, left, normalize, scale, sub, wrap_angle};
use crate::layout::{Layout, TrackDef};
use crate::town::{CellTag, Lane, LaneKind, Road, Town};
use crate::{LaneId, RoadId, TownError, Vec2};

/// Spacing of the resampled centreline, metres.
pub const STEP: f64 = 2.0;
/// Least grass between the edges of two parts of a circuit that pass each other, metres.
pub const MIN_GRASS: f64 = 4.0;
/// Samples on each side over which the curvature is measured (±4 m at [`STEP`]).
const CURVATURE_SAMPLES: usize = 2;
/// Draws tried before [`generate`] gives up.
const ATTEMPTS: u64 = 200;

/// Track generator settings. `Default` gives CarRacing's tracks at about a metre per unit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackParams {
    /// Checkpoints around the centre (default 12, CarRacing's); 4 to 64.
    pub checkpoints: usize,
    /// CarRacing's `TRACK_RAD`, metres (default 150, its 900/6): checkpoints lie between a
    /// third of it and all of it from the centre, the first and last at 1.5 times it; 30 to
    /// 2000.
    pub radius: f64,
    /// Width of the track, metres (default 40/3, CarRacing's).
    pub width: f64,
    /// Tightest bend allowed, metres (default 15: the sedan takes it at about 20 km/h).
    pub min_curve_radius: f64,
    /// Curbs along the edges (default false: grass, as in CarRacing).
    pub curbs: bool,
}

impl Default for TrackParams {
    fn default() -> Self {
        TrackParams {
            checkpoints: 12,
            radius: 150.0,
            width: TrackDef::DEFAULT_WIDTH,
            min_curve_radius: TrackDef::DEFAULT_MIN_CURVE_RADIUS,
            curbs: false,
        }
    }
}

impl TrackParams {
    /// Checks the ranges (the width and the bend radius are checked with the layout).
    pub fn check(&self) -> Result<(), TownError> {
        if !(4..=64).contains(&self.checkpoints) {
            return Err(TownError::BadParams(format!(
                "track checkpoints must be 4 to 64, got {}",
                self.checkpoints
            )));
        }
        if !(self.radius >= 30.0 && self.radius <= 2000.0) {
            return Err(TownError::BadParams(format!(
                "track radius must be 30 to 2000 m, got {}",
                self.radius
            )));
        }
        Ok(())
    }

    /// CarRacing's checkpoints, counter-clockwise around the origin.
    fn checkpoints(&self, rng: &mut ChaCha8Rng) -> Vec<Vec2> {
        let n = self.checkpoints;
        let sector = std::f64::consts::TAU / n as f64;
        (0..n)
            .map(|c| {
                let noise = rng.random_range(0.0..sector);
                let rad = rng.random_range(self.radius / 3.0..self.radius);
                let (alpha, rad) = if c == 0 {
                    (0.0, 1.5 * self.radius)
                } else if c == n - 1 {
                    (sector * c as f64, 1.5 * self.radius)
                } else {
                    (sector * c as f64 + noise, rad)
                };
                [rad * alpha.cos(), rad * alpha.sin()]
            })
            .collect()
    }
}

/// What [`shape`] tells of a race track.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackShape {
    /// Width, metres.
    pub width: f64,
    /// Radius of the tightest bend of the centreline, metres (measured as the build checks it).
    pub tightest_bend: f64,
    /// Where it is, metres.
    pub tightest_at: Vec2,
    /// Whether its edges are curbs.
    pub curbs: bool,
}

/// The shape of a race track ([`Town::is_circuit`]); `None` for any other town.
pub fn shape(town: &Town) -> Option<TrackShape> {
    if !town.is_circuit() {
        return None;
    }
    let lane = &town.lanes()[0];
    let pts = lane.centerline.points();
    // The centreline is closed by repeating its first point.
    let line = &pts[..pts.len().saturating_sub(1)];
    let (tightest_bend, k) = tightest(line);
    Some(TrackShape {
        width: lane.width,
        tightest_bend,
        tightest_at: line[k],
        curbs: !town.road_edges().is_empty(),
    })
}

/// The name of generated track `seed`, which is also its `--town` spec.
pub fn track_name(seed: u64) -> String {
    format!("track:{seed}")
}

/// The layout of a generated track: deterministic in `(params, seed)`.
pub fn generate_layout(params: &TrackParams, seed: u64) -> Result<Layout, TownError> {
    let town = generate(params, seed)?;
    Ok(town
        .layout()
        .cloned()
        .unwrap_or_else(|| Layout::new(&track_name(seed))))
}

/// Generates a valid track, redrawing checkpoints (from seeds derived from `seed`) until
/// one passes the same checks as a layout file.
pub(crate) fn generate(params: &TrackParams, seed: u64) -> Result<Town, TownError> {
    params.check()?;
    let mut last_err = None;
    for attempt in 0..ATTEMPTS {
        let sub = seed ^ attempt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mut rng = ChaCha8Rng::seed_from_u64(sub);
        let mut layout = Layout::new(&track_name(seed));
        let Some(points) = rounded(&params.checkpoints(&mut rng), params.min_curve_radius) else {
            continue;
        };
        layout.track = Some(TrackDef {
            points,
            width: params.width,
            curbs: params.curbs,
            min_curve_radius: params.min_curve_radius,
        });
        match Town::from_layout(&layout) {
            Ok(t) => return Ok(t),
            Err(e) => last_err = Some(e),
        }
    }
    Err(TownError::BadParams(format!(
        "no valid track for seed {seed} in {ATTEMPTS} draws (last: {})",
        last_err.map_or_else(String::new, |e| e.to_string())
    )))
}

/// Control points, about [`CONTROL_SPACING`] m apart, of the loop through `checkpoints`
/// rounded until no bend is tighter than `min_radius` (with a 20 % margin): the spline
/// through the checkpoints, resampled, then smoothed (each sample moved halfway towards the
/// mean of its neighbours) until its bends pass, as CarRacing's turn-rate limit rounds its
/// corners. `None` when that takes more than 4000 passes.
fn rounded(checkpoints: &[Vec2], min_radius: f64) -> Option<Vec<Vec2>> {
    let mut line = resample(&catmull_rom_closed(checkpoints));
    let target = 1.2 * min_radius;
    for _ in 0..4000 {
        if check_bends(&line, target).is_ok() {
            let m = line.len();
            let every = (CONTROL_SPACING / STEP).round().max(1.0) as usize;
            // Millimetres: what a layout file needs, and it reads back as written.
            let mm = |v: f64| (v * 1000.0).round() / 1000.0;
            return Some(
                (0..m)
                    .step_by(every)
                    .map(|k| [mm(line[k][0]), mm(line[k][1])])
                    .collect(),
            );
        }
        let m = line.len();
        let smoothed: Vec<Vec2> = (0..m)
            .map(|k| {
                let mean = scale(add(line[(k + m - 1) % m], line[(k + 1) % m]), 0.5);
                add(line[k], scale(sub(mean, line[k]), 0.5))
            })
            .collect();
        line = resample(&smoothed);
    }
    None
}

/// Spacing of a generated track's control points, metres.
const CONTROL_SPACING: f64 = 10.0;

/// Builds the town of a layout with a `[track]` (already checked by [`Layout::check`]).
pub(crate) fn build(layout: &Layout, def: &TrackDef) -> Result<Town, LayoutError> {
    let err = |msg: String| LayoutError {
        diagnostics: vec![layout.diag(layout.track_loc(), ErrorKind::Track(msg))],
    };
    let n = def.points.len();
    for k in 0..n {
        let (a, b) = (def.points[k], def.points[(k + 1) % n]);
        if dist(a, b) < 1.0 {
            return Err(err(format!(
                "control points {k} and {} are {:.2} m apart, less than 1 m: ({:.1}, {:.1})",
                (k + 1) % n,
                dist(a, b),
                a[0],
                a[1]
            )));
        }
    }
    let line = resample(&catmull_rom_closed(&def.points));
    check_bends(&line, def.min_curve_radius).map_err(&err)?;
    check_clearance(&line, def).map_err(&err)?;

    // The band between the edges, sample by sample (the loop closed by repeating the first).
    let m = line.len();
    let mut right = Vec::with_capacity(m + 1);
    let mut left_edge = Vec::with_capacity(m + 1);
    for k in 0..m {
        let t = normalize(sub(line[(k + 1) % m], line[(k + m - 1) % m]));
        let nrm = left(t);
        left_edge.push(add(line[k], scale(nrm, 0.5 * def.width)));
        right.push(add(line[k], scale(nrm, -0.5 * def.width)));
    }
    let mut centre = line.clone();
    for v in [&mut centre, &mut right, &mut left_edge] {
        v.push(v[0]);
    }
    let mut cells = Vec::new();
    let heading = |k: usize| heading_of(sub(centre[k + 1], centre[k]));
    quads(&mut cells, &right, &left_edge, &|k| CellTag::Lane {
        lane: 0,
        heading: heading(k),
    });
    let mut edges = Vec::new();
    push_line(&mut edges, &right);
    push_line(&mut edges, &left_edge);
    let centerline = Polyline::new(centre);
    let length = centerline.length();
    let lane = Lane {
        id: LaneId(0),
        kind: LaneKind::Road {
            road: RoadId(0),
            forward: true,
            index: 0,
        },
        width: def.width,
        centerline,
        successors: vec![LaneId(0)],
        predecessors: vec![LaneId(0)],
    };
    let road = Road {
        id: RoadId(0),
        name: "track".to_string(),
        from: None,
        to: None,
        lanes_per_direction: 1,
        lane_width: def.width,
        sidewalk_width: 0.0,
        centerline: Polyline::new(left_edge),
        length,
        forward_lanes: vec![LaneId(0)],
        backward_lanes: Vec::new(),
    };
    let town = assemble(Parts {
        name: layout.name.clone(),
        layout: Some(layout.clone()),
        junctions: Vec::new(),
        roads: vec![road],
        lanes: vec![lane],
        road_edges: if def.curbs { edges.clone() } else { Vec::new() },
        lane_boundaries: edges,
        sidewalk_edges: Vec::new(),
        cells,
        drivable_length: length,
    });
    place_props(layout, town)
}

/// The closed centripetal Catmull-Rom spline through `points`, densely sampled (every 0.25 m
/// or finer), without repeating the first point at the end.
fn catmull_rom_closed(points: &[Vec2]) -> Vec<Vec2> {
    let n = points.len();
    let mut out = Vec::new();
    for i in 0..n {
        let p = [
            points[(i + n - 1) % n],
            points[i],
            points[(i + 1) % n],
            points[(i + 2) % n],
        ];
        // Centripetal knots: t_{k+1} = t_k + |p_{k+1} - p_k|^0.5.
        let mut t = [0.0; 4];
        for k in 1..4 {
            t[k] = t[k - 1] + dist(p[k - 1], p[k]).sqrt();
        }
        let lerp_t = |a: Vec2, b: Vec2, ta: f64, tb: f64, u: f64| {
            add(
                scale(a, (tb - u) / (tb - ta)),
                scale(b, (u - ta) / (tb - ta)),
            )
        };
        let samples = (dist(p[1], p[2]) / 0.25).ceil().max(1.0) as usize;
        for s in 0..samples {
            let u = t[1] + (t[2] - t[1]) * s as f64 / samples as f64;
            let a1 = lerp_t(p[0], p[1], t[0], t[1], u);
            let a2 = lerp_t(p[1], p[2], t[1], t[2], u);
            let a3 = lerp_t(p[2], p[3], t[2], t[3], u);
            let b1 = lerp_t(a1, a2, t[0], t[2], u);
            let b2 = lerp_t(a2, a3, t[1], t[3], u);
            out.push(lerp_t(b1, b2, t[1], t[2], u));
        }
    }
    out
}

/// A closed dense loop resampled at equal arc-length steps of about [`STEP`] m (the first
/// point kept, not repeated at the end).
fn resample(dense: &[Vec2]) -> Vec<Vec2> {
    let mut closed = dense.to_vec();
    closed.push(dense[0]);
    let line = Polyline::new(closed);
    let count = (line.length() / STEP).round().max(8.0) as usize;
    let step = line.length() / count as f64;
    (0..count).map(|k| line.point_at(k as f64 * step)).collect()
}

/// Arc length between samples `i` and `j` of a closed loop of `m` equal steps, the shorter
/// way round, in steps.
fn loop_gap(i: usize, j: usize, m: usize) -> usize {
    let d = i.abs_diff(j);
    d.min(m - d)
}

/// Every bend at least `min_radius` (the heading change between the chords to the samples
/// [`CURVATURE_SAMPLES`] behind and ahead, over their length).
fn check_bends(line: &[Vec2], min_radius: f64) -> Result<(), String> {
    match tightest(line) {
        (r, k) if r < min_radius => Err(format!(
            "the centreline bends with a radius of {r:.1} m at ({:.1}, {:.1}), tighter than \
             min_curve_radius = {min_radius} m (move the control points apart or smooth the corner)",
            line[k][0], line[k][1]
        )),
        _ => Ok(()),
    }
}

/// The tightest bend of a closed loop of samples and its sample: the radius from the
/// heading change between the chords to the samples [`CURVATURE_SAMPLES`] behind and
/// ahead, over their mean length.
fn tightest(line: &[Vec2]) -> (f64, usize) {
    let m = line.len();
    let w = CURVATURE_SAMPLES;
    let mut worst = (f64::INFINITY, 0);
    for k in 0..m {
        let back = line[(k + m - w) % m];
        let ahead = line[(k + w) % m];
        let turn = wrap_angle(heading_of(sub(ahead, line[k])) - heading_of(sub(line[k], back)));
        let arc = 0.5 * (dist(back, line[k]) + dist(line[k], ahead));
        let radius = arc / turn.abs().max(1e-12);
        if radius < worst.0 {
            worst = (radius, k);
        }
    }
    worst
}

/// Parts of the circuit more than half a tightest circle apart along it keep the width
/// plus [`MIN_GRASS`] m between their centrelines (closer parts are kept apart by the bend
/// check: a curve of bounded curvature cannot come back sooner).
fn check_clearance(line: &[Vec2], def: &TrackDef) -> Result<(), String> {
    let m = line.len();
    let step = dist(line[0], line[1]).max(1e-9);
    let skip = (std::f64::consts::PI * def.min_curve_radius / step).ceil() as usize;
    let need = def.width + MIN_GRASS;
    if 2 * skip >= m {
        return Ok(());
    }
    let mut worst: Option<(f64, usize, usize)> = None;
    for i in 0..m {
        for j in i + 1..m {
            if loop_gap(i, j, m) <= skip {
                continue;
            }
            let d = dist(line[i], line[j]);
            if d < need && worst.is_none_or(|(w, _, _)| d < w) {
                worst = Some((d, i, j));
            }
        }
    }
    match worst {
        Some((d, i, j)) => {
            let how = if d < def.width { "overlaps" } else { "passes" };
            Err(format!(
                "the circuit {how} itself: ({:.1}, {:.1}) and ({:.1}, {:.1}) are {d:.1} m \
                 apart, less than the width plus {MIN_GRASS} m of grass ({need:.1} m)",
                line[i][0], line[i][1], line[j][0], line[j][1]
            ))
        }
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_circle_resamples_to_equal_steps_and_its_bends_measure_its_radius() {
        let pts: Vec<Vec2> = (0..16)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 16.0;
                [60.0 * a.cos(), 60.0 * a.sin()]
            })
            .collect();
        let line = resample(&catmull_rom_closed(&pts));
        let m = line.len();
        for k in 0..m {
            let r = dist(line[k], [0.0, 0.0]);
            assert!((r - 60.0).abs() < 0.3, "sample {k} at radius {r}");
            let s = dist(line[k], line[(k + 1) % m]);
            assert!((s - STEP).abs() < 0.05, "step {s}");
        }
        // Curvature jumps a little at the control points (the spline is only C1).
        let (r, _) = tightest(&line);
        assert!((54.0..=60.5).contains(&r), "{r}");
        assert!(check_bends(&line, 50.0).is_ok());
        let e = check_bends(&line, 65.0).unwrap_err();
        assert!(e.contains("tighter than min_curve_radius = 65 m"), "{e}");
    }
}
