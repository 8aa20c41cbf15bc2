//! Layout -> Town: road reference lines (straights and circular bends), junction shapes,
//! lanes and lane connections, curbs, sidewalks, the area cells, validation, props.

use std::collections::HashMap;
use std::f64::consts::{PI, TAU};

use rstar::RTree;

use crate::error::{Diagnostic, ErrorKind, LayoutError};
use crate::geom::{
    self, Polyline, Segment, add, dir, dist, heading_of, left, lerp, normalize, scale, sub,
    wrap_angle,
};
use crate::layout::Layout;
use crate::town::{
    Cell, CellTag, Junction, Lane, LaneKind, LaneSeg, Prop, Road, Town, Turn, fingerprint,
};
use crate::{JunctionId, LaneId, RoadId, Vec2};

/// Most road ends at one junction.
pub(crate) const MAX_ARMS: usize = 6;
/// Smallest angle between two roads leaving a junction, degrees.
pub(crate) const MIN_ARM_ANGLE_DEG: f64 = 30.0;
/// Largest bend at a `via` point, degrees.
const MAX_BEND_DEG: f64 = 170.0;
/// Longest sample spacing on straight pieces, metres.
const LINE_CHUNK: f64 = 5.0;
/// Largest angle step on bends, radians (2 degrees).
const ARC_STEP: f64 = 2.0 * PI / 180.0;
/// Sample spacing of junction curves, metres.
const CURVE_STEP: f64 = 0.5;

/// One piece of a road's reference line.
#[derive(Clone, Copy, Debug)]
enum Piece {
    Line {
        a: Vec2,
        b: Vec2,
    },
    /// Circular arc around `c` of radius `r`, from angle `a0` turning by `sweep` (+ = CCW).
    Arc {
        c: Vec2,
        r: f64,
        a0: f64,
        sweep: f64,
    },
}

impl Piece {
    fn length(&self) -> f64 {
        match *self {
            Piece::Line { a, b } => dist(a, b),
            Piece::Arc { r, sweep, .. } => r * sweep.abs(),
        }
    }

    fn samples(&self) -> usize {
        match *self {
            Piece::Line { a, b } => ((dist(a, b) / LINE_CHUNK).ceil() as usize).max(1),
            Piece::Arc { sweep, .. } => ((sweep.abs() / ARC_STEP).ceil() as usize).max(1),
        }
    }

    /// Point at parameter `u` in [0, 1], offset `d` to the left.
    fn eval(&self, u: f64, d: f64) -> Vec2 {
        match *self {
            Piece::Line { a, b } => {
                let n = left(normalize(sub(b, a)));
                add(lerp(a, b, u), scale(n, d))
            }
            Piece::Arc { c, r, a0, sweep } => {
                let rr = r - d * sweep.signum();
                let ang = a0 + sweep * u;
                add(c, scale(dir(ang), rr))
            }
        }
    }
}

/// A road's reference line, trimmed at the junction mouths, with its sampling.
struct RoadGeom {
    pieces: Vec<Piece>,
    /// (piece, u) of each sample, in order.
    samples: Vec<(usize, f64)>,
}

impl RoadGeom {
    fn offset(&self, d: f64) -> Vec<Vec2> {
        self.samples
            .iter()
            .map(|&(k, u)| self.pieces[k].eval(u, d))
            .collect()
    }
}

/// Where a road end meets a junction.
#[derive(Clone, Copy, Debug)]
struct Arm {
    road: usize,
    /// Whether the road starts here (its `from` end).
    at_start: bool,
    /// Unit vector from the junction centre along the road.
    u: Vec2,
    /// Half the carriageway width, metres.
    half: f64,
    sidewalk: f64,
}

fn diags_err(d: Vec<Diagnostic>) -> Result<(), LayoutError> {
    if d.is_empty() {
        Ok(())
    } else {
        Err(LayoutError { diagnostics: d })
    }
}

/// Builds and validates a town, phase by phase: the skeleton (shape points, road ends at each
/// junction), the junction radii, the road reference lines, the roads (lanes, lines, curbs,
/// sidewalks, area cells), the junctions (outlines, curb and sidewalk corners), the lane
/// connections, the network checks, the spatial indexes and the props. A phase that finds
/// problems reports all of them and the build stops there.
pub(crate) fn build(layout: &Layout) -> Result<Town, LayoutError> {
    layout.check()?;
    if let Some(def) = &layout.track {
        return crate::track::build(layout, def);
    }
    let skeleton = Skeleton::new(layout);
    let trim = skeleton.junction_radii()?;
    let lines = skeleton.reference_lines(&trim)?;
    let mut net = Network::default();
    for (i, line) in lines.iter().enumerate() {
        net.add_road(&skeleton, i, line);
    }
    for (j, &radius) in trim.iter().enumerate() {
        net.add_junction(&skeleton, j, radius);
    }
    for j in 0..layout.junctions.len() {
        net.connect_lanes(&skeleton, j);
    }
    net.validate(&skeleton, &trim)?;
    let drivable_length: f64 = lines.iter().map(|l| l.full_length).sum();
    let town = net.into_town(layout, drivable_length);
    place_props(layout, town)
}

/// What a layout says before any geometry: each road's shape points and half width, and the
/// road ends at each junction.
struct Skeleton<'a> {
    layout: &'a Layout,
    /// Junction index by id.
    jidx: HashMap<&'a str, usize>,
    /// Shape points of each road, junction centre to junction centre.
    chains: Vec<Vec<Vec2>>,
    /// Half the carriageway width of each road, metres.
    half: Vec<f64>,
    /// Arms of each junction, counter-clockwise.
    arms: Vec<Vec<Arm>>,
}

/// One road's reference line and the length of the road from junction centre to junction
/// centre (its part of the town's drivable length).
struct ReferenceLine {
    geom: RoadGeom,
    full_length: f64,
}

impl<'a> Skeleton<'a> {
    fn new(layout: &'a Layout) -> Self {
        let jidx: HashMap<&str, usize> = layout
            .junctions
            .iter()
            .enumerate()
            .map(|(i, j)| (j.id.as_str(), i))
            .collect();
        let nj = layout.junctions.len();
        let nr = layout.roads.len();

        // Shape points of each road, junction centre to junction centre.
        let chains: Vec<Vec<Vec2>> = layout
            .roads
            .iter()
            .map(|r| {
                let mut c = vec![layout.junctions[jidx[r.from.as_str()]].pos];
                c.extend(r.via.iter().copied());
                c.push(layout.junctions[jidx[r.to.as_str()]].pos);
                c
            })
            .collect();
        let half: Vec<f64> = (0..nr)
            .map(|i| layout.road_lanes(i) as f64 * layout.road_lane_width(i))
            .collect();

        // Arms of each junction, counter-clockwise.
        let mut arms: Vec<Vec<Arm>> = vec![Vec::new(); nj];
        for (i, r) in layout.roads.iter().enumerate() {
            let c = &chains[i];
            let n = c.len();
            let sw = layout.road_sidewalk_width(i);
            arms[jidx[r.from.as_str()]].push(Arm {
                road: i,
                at_start: true,
                u: normalize(sub(c[1], c[0])),
                half: half[i],
                sidewalk: sw,
            });
            arms[jidx[r.to.as_str()]].push(Arm {
                road: i,
                at_start: false,
                u: normalize(sub(c[n - 2], c[n - 1])),
                half: half[i],
                sidewalk: sw,
            });
        }
        for a in arms.iter_mut() {
            a.sort_by(|x, y| heading_of(x.u).total_cmp(&heading_of(y.u)));
        }
        Skeleton {
            layout,
            jidx,
            chains,
            half,
            arms,
        }
    }

    /// Junction radius (trim distance) of each junction: edges of neighbouring arms must not
    /// meet before the mouths, plus the junction's curb corner radius. Arms closer than
    /// [`MIN_ARM_ANGLE_DEG`] are errors.
    fn junction_radii(&self) -> Result<Vec<f64>, LayoutError> {
        let layout = self.layout;
        let mut diags = Vec::new();
        let mut trim = vec![0.0; layout.junctions.len()];
        for (j, ja) in self.arms.iter().enumerate() {
            let m = ja.len();
            let mut need: f64 = ja.iter().map(|a| a.half).fold(0.0, f64::max) * 0.5;
            for k in 0..m {
                let a = ja[k];
                let b = ja[(k + 1) % m];
                let mut theta = heading_of(b.u) - heading_of(a.u);
                if theta <= 0.0 {
                    theta += TAU;
                }
                let theta_min = theta.min(TAU - theta);
                if m >= 2 && theta_min < MIN_ARM_ANGLE_DEG.to_radians() {
                    diags.push(layout.diag(
                        layout.junction_loc(j),
                        ErrorKind::SharpAngle {
                            junction: layout.junctions[j].id.clone(),
                            a: layout.roads[a.road].id.clone(),
                            b: layout.roads[b.road].id.clone(),
                            angle_deg: theta_min.to_degrees(),
                            min_deg: MIN_ARM_ANGLE_DEG,
                        },
                    ));
                    continue;
                }
                if theta < PI - 1e-9 {
                    // Left edge of a: a.u s + n_a h_a ; right edge of b: b.u t - n_b h_b.
                    let na = left(a.u);
                    let nb = left(b.u);
                    let rhs = sub(scale(nb, -b.half), scale(na, a.half));
                    // a.u s - b.u t = rhs
                    let det = geom::cross(a.u, scale(b.u, -1.0));
                    if det.abs() > 1e-12 {
                        let s = geom::cross(rhs, scale(b.u, -1.0)) / det;
                        let t = geom::cross(a.u, rhs) / det;
                        need = need.max(s).max(t);
                    }
                }
            }
            trim[j] = need + layout.junction_corner_radius(j);
        }
        diags_err(diags)?;
        Ok(trim)
    }

    /// Every road's reference line, trimmed at the junction mouths; bends that are too sharp
    /// or too tight and straights too short for what is cut from them are errors.
    fn reference_lines(&self, trim: &[f64]) -> Result<Vec<ReferenceLine>, LayoutError> {
        let mut diags = Vec::new();
        let lines = (0..self.layout.roads.len())
            .map(|i| {
                self.reference_line(i, trim, &mut diags)
                    .unwrap_or(ReferenceLine {
                        geom: RoadGeom {
                            pieces: Vec::new(),
                            samples: Vec::new(),
                        },
                        full_length: 0.0,
                    })
            })
            .collect();
        diags_err(diags)?;
        Ok(lines)
    }

    /// Road `i`'s reference line, or `None` (with the problems in `diags`) when it does not
    /// fit.
    fn reference_line(
        &self,
        i: usize,
        trim: &[f64],
        diags: &mut Vec<Diagnostic>,
    ) -> Option<ReferenceLine> {
        let layout = self.layout;
        let r = &layout.roads[i];
        let c = &self.chains[i];
        let n = c.len();
        let radius = layout.road_curve_radius(i);
        let legs: Vec<(Vec2, f64)> = c
            .windows(2)
            .map(|w| (normalize(sub(w[1], w[0])), dist(w[0], w[1])))
            .collect();
        let (bend, bends_fit) = self.bends(i, &legs, diags);
        let straights_fit = self.check_straights(i, &legs, &bend, trim, diags);
        if !(bends_fit && straights_fit) {
            return None;
        }
        let ja = self.jidx[r.from.as_str()];
        let jb = self.jidx[r.to.as_str()];
        // Pieces: lines between tangent points, arcs at the bends.
        let mut pieces = Vec::new();
        let mut cursor = add(c[0], scale(legs[0].0, trim[ja]));
        let mut total = trim[ja] + trim[jb];
        for k in 1..n {
            let (phi, t) = bend[k];
            let end = if k == n - 1 {
                sub(c[n - 1], scale(legs[n - 2].0, trim[jb]))
            } else {
                sub(c[k], scale(legs[k - 1].0, t))
            };
            if dist(cursor, end) > 1e-9 {
                pieces.push(Piece::Line { a: cursor, b: end });
            }
            if k < n - 1 {
                if phi.abs() > 1e-9 {
                    let d_in = legs[k - 1].0;
                    let cen = add(end, scale(left(d_in), radius * phi.signum()));
                    let a0 = heading_of(sub(end, cen));
                    pieces.push(Piece::Arc {
                        c: cen,
                        r: radius,
                        a0,
                        sweep: phi,
                    });
                }
                cursor = add(c[k], scale(legs[k].0, t));
            }
        }
        for p in &pieces {
            total += p.length();
        }
        let mut samples = Vec::new();
        for (k, p) in pieces.iter().enumerate() {
            let m = p.samples();
            let start = if k == 0 { 0 } else { 1 };
            for s in start..=m {
                samples.push((k, s as f64 / m as f64));
            }
        }
        Some(ReferenceLine {
            geom: RoadGeom { pieces, samples },
            full_length: total,
        })
    }

    /// The bend at each via point of road `i` (`legs`: the unit direction and length of each
    /// straight between its shape points): signed turning angle and tangent length, and
    /// whether every bend fits (not too sharp, a curve radius wider than the road).
    fn bends(
        &self,
        i: usize,
        legs: &[(Vec2, f64)],
        diags: &mut Vec<Diagnostic>,
    ) -> (Vec<(f64, f64)>, bool) {
        let layout = self.layout;
        let r = &layout.roads[i];
        let n = self.chains[i].len();
        let radius = layout.road_curve_radius(i);
        let loc = layout.road_loc(i);
        let outer = self.half[i] + layout.road_sidewalk_width(i);
        let mut bend = vec![(0.0, 0.0); n];
        let mut ok = true;
        for k in 1..n - 1 {
            let phi = wrap_angle(heading_of(legs[k].0) - heading_of(legs[k - 1].0));
            if phi.abs().to_degrees() > MAX_BEND_DEG {
                diags.push(layout.diag(
                    loc,
                    ErrorKind::DoesNotFit {
                        road: r.id.clone(),
                        detail: format!(
                            "bends by {:.0} degrees at via point {} (at most {MAX_BEND_DEG})",
                            phi.abs().to_degrees(),
                            k - 1
                        ),
                    },
                ));
                ok = false;
                continue;
            }
            if phi.abs() > 1e-9 && radius <= outer + 0.5 {
                diags.push(layout.diag(
                    loc,
                    ErrorKind::DoesNotFit {
                        road: r.id.clone(),
                        detail: format!(
                            "curve_radius {radius} m is too small for a road this wide (more than {:.1} m needed)",
                            outer + 0.5
                        ),
                    },
                ));
                ok = false;
            }
            bend[k] = (phi, radius * (phi.abs() / 2.0).tan());
        }
        (bend, ok)
    }

    /// Whether every straight of road `i` is long enough for what its bends' tangents and the
    /// junctions at its ends cut from it.
    fn check_straights(
        &self,
        i: usize,
        legs: &[(Vec2, f64)],
        bend: &[(f64, f64)],
        trim: &[f64],
        diags: &mut Vec<Diagnostic>,
    ) -> bool {
        let layout = self.layout;
        let r = &layout.roads[i];
        let n = self.chains[i].len();
        let loc = layout.road_loc(i);
        let mut ok = true;
        let ja = self.jidx[r.from.as_str()];
        let jb = self.jidx[r.to.as_str()];
        for k in 0..n - 1 {
            let mut used = bend[k].1 + bend[k + 1].1;
            let mut what = Vec::new();
            if k == 0 {
                used += trim[ja];
                what.push(format!("junction `{}`", r.from));
            }
            if k == n - 2 {
                used += trim[jb];
                what.push(format!("junction `{}`", r.to));
            }
            if k > 0 || k + 1 < n - 1 {
                what.push("its bends".to_string());
            }
            let min_straight = if n == 2 { 1.0 } else { 0.0 };
            if used + min_straight > legs[k].1 + 1e-6 {
                diags.push(layout.diag(
                    loc,
                    ErrorKind::DoesNotFit {
                        road: r.id.clone(),
                        detail: format!(
                            "straight {k} is {:.1} m long but {} need {:.1} m (move the points apart, or lower curve_radius / corner_radius)",
                            legs[k].1,
                            what.join(" and "),
                            used + min_straight
                        ),
                    },
                ));
                ok = false;
            }
        }
        ok
    }
}

/// What the geometry phases build, in the order the town stores it.
#[derive(Default)]
struct Network {
    lanes: Vec<Lane>,
    roads: Vec<Road>,
    junctions: Vec<Junction>,
    road_edges: Vec<Segment>,
    lane_boundaries: Vec<Segment>,
    sidewalk_edges: Vec<Segment>,
    cells: Vec<Cell>,
}

/// Appends the segments of the polyline `pts` to `v`.
pub(crate) fn push_line(v: &mut Vec<Segment>, pts: &[Vec2]) {
    for w in pts.windows(2) {
        v.push(Segment { a: w[0], b: w[1] });
    }
}

/// Appends the quads between two polylines sampled alike, quad `k` tagged `tag(k)`.
pub(crate) fn quads(
    cells: &mut Vec<Cell>,
    inner: &[Vec2],
    outer: &[Vec2],
    tag: &dyn Fn(usize) -> CellTag,
) {
    for k in 0..inner.len().saturating_sub(1) {
        cells.push(Cell::new(
            tag(k),
            vec![inner[k], inner[k + 1], outer[k + 1], outer[k]],
        ));
    }
}

impl Network {
    /// Road `i` on its reference line: its lanes, lane boundaries, curbs, sidewalks and area
    /// cells.
    fn add_road(&mut self, skeleton: &Skeleton<'_>, i: usize, line: &ReferenceLine) {
        let layout = skeleton.layout;
        let r = &layout.roads[i];
        let g = &line.geom;
        let nl = layout.road_lanes(i);
        let w = layout.road_lane_width(i);
        let sw = layout.road_sidewalk_width(i);
        let center = g.offset(0.0);
        let mut forward_lanes = Vec::new();
        let mut backward_lanes = Vec::new();
        // Boundaries at k * w for k = -nl..=nl.
        let bounds: Vec<Vec<Vec2>> = (-(nl as i32)..=nl as i32)
            .map(|k| {
                if k == 0 {
                    center.clone()
                } else {
                    g.offset(k as f64 * w)
                }
            })
            .collect();
        let bidx = |k: i32| (k + nl as i32) as usize;
        for forward in [true, false] {
            for idx in 0..nl {
                let id = self.lanes.len() as u32;
                let off = if forward {
                    -(idx as f64 + 0.5) * w
                } else {
                    (idx as f64 + 0.5) * w
                };
                let mut pts = g.offset(off);
                if !forward {
                    pts.reverse();
                }
                let centerline = Polyline::new(pts);
                let (inner, outer) = if forward {
                    (
                        &bounds[bidx(-(idx as i32))],
                        &bounds[bidx(-(idx as i32) - 1)],
                    )
                } else {
                    (&bounds[bidx(idx as i32 + 1)], &bounds[bidx(idx as i32)])
                };
                let nseg = inner.len() - 1;
                let cl = &centerline;
                quads(&mut self.cells, inner, outer, &|k| {
                    let seg = if forward { k } else { nseg - 1 - k };
                    let seg = seg.min(cl.points().len().saturating_sub(2));
                    let pts = cl.points();
                    let heading = if pts.len() >= 2 {
                        heading_of(sub(pts[seg + 1], pts[seg]))
                    } else {
                        0.0
                    };
                    CellTag::Lane { lane: id, heading }
                });
                self.lanes.push(Lane {
                    id: LaneId(id),
                    kind: LaneKind::Road {
                        road: RoadId(i as u32),
                        forward,
                        index: idx,
                    },
                    width: w,
                    centerline,
                    successors: Vec::new(),
                    predecessors: Vec::new(),
                });
                if forward {
                    forward_lanes.push(LaneId(id));
                } else {
                    backward_lanes.push(LaneId(id));
                }
            }
        }
        for k in -(nl as i32 - 1)..=(nl as i32 - 1) {
            push_line(&mut self.lane_boundaries, &bounds[bidx(k)]);
        }
        let right_edge = &bounds[bidx(-(nl as i32))];
        let left_edge = &bounds[bidx(nl as i32)];
        push_line(&mut self.road_edges, right_edge);
        push_line(&mut self.road_edges, left_edge);
        if sw > 0.0 {
            let half = skeleton.half[i];
            let right_out = g.offset(-(half + sw));
            let left_out = g.offset(half + sw);
            push_line(&mut self.sidewalk_edges, &right_out);
            push_line(&mut self.sidewalk_edges, &left_out);
            quads(&mut self.cells, right_edge, &right_out, &|_| {
                CellTag::Sidewalk
            });
            quads(&mut self.cells, left_edge, &left_out, &|_| {
                CellTag::Sidewalk
            });
        }
        self.roads.push(Road {
            id: RoadId(i as u32),
            name: r.id.clone(),
            from: Some(JunctionId(skeleton.jidx[r.from.as_str()] as u32)),
            to: Some(JunctionId(skeleton.jidx[r.to.as_str()] as u32)),
            lanes_per_direction: nl,
            lane_width: w,
            sidewalk_width: sw,
            centerline: Polyline::new(center),
            length: line.full_length,
            forward_lanes,
            backward_lanes,
        });
    }

    /// Junction `j` of radius `trim`: its outline, curb corners and sidewalk corners (its
    /// lane connections come from [`Network::connect_lanes`]).
    fn add_junction(&mut self, skeleton: &Skeleton<'_>, j: usize, trim: f64) {
        let ja = &skeleton.arms[j];
        let jd = &skeleton.layout.junctions[j];
        let m = ja.len();
        let c = jd.pos;
        let mouth = |a: &Arm| add(c, scale(a.u, trim));
        let mut boundary = Vec::new();
        for k in 0..m {
            let a = ja[k];
            let b = ja[(k + 1) % m];
            let na = left(a.u);
            let nb = left(b.u);
            let ra = sub(mouth(&a), scale(na, a.half));
            let la = add(mouth(&a), scale(na, a.half));
            let rb = sub(mouth(&b), scale(nb, b.half));
            boundary.push(ra);
            boundary.push(la);
            let curve = geom::smooth_transition(
                la,
                heading_of(scale(a.u, -1.0)),
                rb,
                heading_of(b.u),
                CURVE_STEP,
            );
            push_line(&mut self.road_edges, &curve);
            // Sidewalk outside the corner: offset to the right of the curve's direction.
            let n = curve.len();
            let outer: Vec<Vec2> = (0..n)
                .map(|q| {
                    let t = normalize(sub(curve[(q + 1).min(n - 1)], curve[q.saturating_sub(1)]));
                    let sw = a.sidewalk + (b.sidewalk - a.sidewalk) * q as f64 / (n - 1) as f64;
                    sub(curve[q], scale(left(t), sw))
                })
                .collect();
            if a.sidewalk > 0.0 || b.sidewalk > 0.0 {
                push_line(&mut self.sidewalk_edges, &outer);
                quads(&mut self.cells, &curve, &outer, &|_| CellTag::Sidewalk);
            }
            boundary.extend_from_slice(&curve[1..n - 1]);
        }
        self.cells
            .push(Cell::new(CellTag::Junction(j as u32), boundary.clone()));
        self.junctions.push(Junction {
            id: JunctionId(j as u32),
            name: jd.id.clone(),
            center: c,
            roads: ja.iter().map(|a| RoadId(a.road as u32)).collect(),
            boundary,
            connections: Vec::new(),
            radius: trim,
        });
    }

    /// The connection lanes of junction `j`: from every lane arriving at an arm to the lanes
    /// leaving by every other arm (no U-turns).
    fn connect_lanes(&mut self, skeleton: &Skeleton<'_>, j: usize) {
        let ja = &skeleton.arms[j];
        for a in ja {
            let rin = &self.roads[a.road];
            // Lanes arriving at this arm: forward lanes end at `to`, backward ones at `from`.
            let incoming = if a.at_start {
                &rin.backward_lanes
            } else {
                &rin.forward_lanes
            };
            for b in ja {
                if a.road == b.road && a.at_start == b.at_start {
                    continue; // no U-turns
                }
                let rout = &self.roads[b.road];
                let outgoing = if b.at_start {
                    &rout.forward_lanes
                } else {
                    &rout.backward_lanes
                };
                let h_in = heading_of(scale(a.u, -1.0));
                let h_out = heading_of(b.u);
                let turn = Turn::between(h_in, h_out);
                // Lane i -> lane min(i, n_out - 1); extra outgoing lanes are fed from the
                // outermost incoming one.
                let mut pairs = Vec::new();
                for (ii, &lin) in incoming.iter().enumerate() {
                    pairs.push((lin, outgoing[ii.min(outgoing.len() - 1)]));
                }
                let outermost = *incoming.last().unwrap_or(&incoming[0]);
                for &lout in outgoing.iter().skip(incoming.len()) {
                    pairs.push((outermost, lout));
                }
                // On multi-lane roads a left turn from the inner lane and a right turn from
                // the outer lane may end in any lane, so that every lane stays reachable.
                let extra_from = match turn {
                    Turn::Left => Some(incoming[0]),
                    Turn::Right => Some(outermost),
                    Turn::Straight => None,
                };
                if let Some(lin) = extra_from {
                    for &lout in outgoing.iter() {
                        if !pairs.contains(&(lin, lout)) {
                            pairs.push((lin, lout));
                        }
                    }
                }
                for (lin, lout) in pairs {
                    let cin = &self.lanes[lin.0 as usize].centerline;
                    let cout = &self.lanes[lout.0 as usize].centerline;
                    let p0 = *cin.points().last().unwrap_or(&[0.0, 0.0]);
                    let p3 = cout.points()[0];
                    let pts = geom::smooth_transition(p0, h_in, p3, h_out, CURVE_STEP);
                    let id = LaneId(self.lanes.len() as u32);
                    let width = self.lanes[lin.0 as usize].width;
                    self.lanes.push(Lane {
                        id,
                        kind: LaneKind::Connection {
                            junction: JunctionId(j as u32),
                            turn,
                        },
                        width,
                        centerline: Polyline::new(pts),
                        successors: vec![lout],
                        predecessors: vec![lin],
                    });
                    self.lanes[lin.0 as usize].successors.push(id);
                    self.lanes[lout.0 as usize].predecessors.push(id);
                    self.junctions[j].connections.push(id);
                }
            }
        }
    }

    /// The network checks: roads crossing or overlapping outside junctions, roads through
    /// junctions, and strong connectivity of the lane graph.
    fn validate(&self, skeleton: &Skeleton<'_>, trim: &[f64]) -> Result<(), LayoutError> {
        let layout = skeleton.layout;
        let (lanes, roads, junctions) = (&self.lanes, &self.roads, &self.junctions);
        let mut diags = Vec::new();
        // Roads crossing or overlapping outside junctions, roads through junctions.
        check_crossings(layout, roads, &skeleton.half, &mut diags);
        for (j, jn) in junctions.iter().enumerate() {
            for (i, r) in roads.iter().enumerate() {
                let here = Some(JunctionId(j as u32));
                if r.from == here || r.to == here {
                    continue;
                }
                let (_, _, _, d) = r.centerline.project(jn.center);
                if d < trim[j] + skeleton.half[i] - 0.5 {
                    diags.push(layout.diag(
                        layout.road_loc(i),
                        ErrorKind::RoadThroughJunction {
                            road: r.name.clone(),
                            junction: jn.name.clone(),
                        },
                    ));
                }
            }
        }
        // Strong connectivity.
        let outside = largest_scc_outside(lanes);
        if !outside.is_empty() {
            let ex = &lanes[outside[0]];
            let road = match ex.kind {
                LaneKind::Road { road, .. } => roads[road.0 as usize].name.clone(),
                LaneKind::Connection { junction, .. } => {
                    format!("(junction {})", junctions[junction.0 as usize].name)
                }
            };
            let loc = match ex.kind {
                LaneKind::Road { road, .. } => layout.road_loc(road.0 as usize),
                LaneKind::Connection { junction, .. } => layout.junction_loc(junction.0 as usize),
            };
            diags.push(layout.diag(
                loc,
                ErrorKind::Disconnected {
                    unreachable: outside.len(),
                    lanes: lanes.len(),
                    example: ex.id.0,
                    road,
                },
            ));
        }
        diags_err(diags)
    }

    /// The town, with its spatial indexes (lane segments, area cells) and no props yet.
    fn into_town(self, layout: &Layout, drivable_length: f64) -> Town {
        assemble(Parts {
            name: layout.name.clone(),
            layout: Some(layout.clone()),
            junctions: self.junctions,
            roads: self.roads,
            lanes: self.lanes,
            road_edges: self.road_edges,
            lane_boundaries: self.lane_boundaries,
            sidewalk_edges: self.sidewalk_edges,
            cells: self.cells,
            drivable_length,
        })
    }
}

/// What a town is made of before its indexes: from a layout ([`build`]) or an OpenDRIVE
/// file ([`crate::odr`]).
pub(crate) struct Parts {
    pub(crate) name: String,
    pub(crate) layout: Option<Layout>,
    pub(crate) junctions: Vec<Junction>,
    pub(crate) roads: Vec<Road>,
    pub(crate) lanes: Vec<Lane>,
    pub(crate) road_edges: Vec<Segment>,
    pub(crate) lane_boundaries: Vec<Segment>,
    pub(crate) sidewalk_edges: Vec<Segment>,
    pub(crate) cells: Vec<Cell>,
    pub(crate) drivable_length: f64,
}

/// The town from its parts, with its spatial indexes (lane segments, area cells), bounds
/// and fingerprint, and no props (those come from [`place_props`], which recomputes both).
pub(crate) fn assemble(p: Parts) -> Town {
    let mut segs = Vec::new();
    for l in &p.lanes {
        let pts = l.centerline.points();
        for (k, w) in pts.windows(2).enumerate() {
            segs.push(LaneSeg {
                idx: segs.len() as u32,
                lane: l.id.0,
                seg: k as u32,
                heading: heading_of(sub(w[1], w[0])),
                a: w[0],
                b: w[1],
            });
        }
    }
    let lane_index = RTree::bulk_load(segs.clone());
    let area_index = RTree::bulk_load(p.cells);
    let mut town = Town {
        name: p.name,
        layout: p.layout,
        junctions: p.junctions,
        roads: p.roads,
        lanes: p.lanes,
        road_edges: p.road_edges,
        lane_boundaries: p.lane_boundaries,
        sidewalk_edges: p.sidewalk_edges,
        props: Vec::new(),
        bounds: ([0.0, 0.0], [0.0, 0.0]),
        drivable_length: p.drivable_length,
        fingerprint: String::new(),
        lane_segs: segs,
        lane_index,
        lane_grid: std::sync::OnceLock::new(),
        area_index,
    };
    town.bounds = compute_bounds(&town);
    town.fingerprint = fingerprint(&town);
    town
}

/// `town` with the automatic scenery `sc` placed (buildings, poles, walls), its bounds and
/// fingerprint recomputed: the props of an imported town, which has no layout.
pub(crate) fn with_scenery(mut town: Town, sc: &crate::layout::Scenery) -> Town {
    town.props = crate::scenery::place(&town, sc);
    town.bounds = compute_bounds(&town);
    town.lane_grid = std::sync::OnceLock::new();
    town.fingerprint = fingerprint(&town);
    town
}

/// Props: the automatic scenery, then the hand-placed ones (checked: none on the road); then
/// the town's bounds and fingerprint.
pub(crate) fn place_props(layout: &Layout, mut town: Town) -> Result<Town, LayoutError> {
    let mut diags = Vec::new();
    let mut props = Vec::new();
    if let Some(sc) = &layout.scenery {
        props.extend(crate::scenery::place(&town, sc));
    }
    for (i, p) in layout.props.iter().enumerate() {
        let prop = Prop {
            kind: p.kind,
            center: p.center,
            half_extents: [p.size[0] / 2.0, p.size[1] / 2.0],
            yaw: p.yaw_deg.to_radians(),
            height: p.height,
        };
        if prop_on_road(&town, &prop) {
            diags.push(layout.diag(
                layout.prop_loc(i),
                ErrorKind::PropOnRoad {
                    index: i,
                    kind: p.kind.name().to_string(),
                    x: p.center[0],
                    y: p.center[1],
                },
            ));
        }
        props.push(prop);
    }
    diags_err(diags)?;
    town.props = props;
    town.bounds = compute_bounds(&town);
    // The lane grid covers the final bounds: drop one built early (by prop checks).
    town.lane_grid = std::sync::OnceLock::new();
    town.fingerprint = fingerprint(&town);
    Ok(town)
}

/// Whether a prop's footprint touches the drivable surface.
pub(crate) fn prop_on_road(town: &Town, prop: &Prop) -> bool {
    let corners = prop.corners();
    let mut probes: Vec<Vec2> = corners.to_vec();
    probes.push(prop.center);
    for k in 0..4 {
        probes.push(lerp(corners[k], corners[(k + 1) % 4], 0.5));
    }
    if probes.iter().any(|p| town.area(*p).is_drivable()) {
        return true;
    }
    // Curb lines through the footprint.
    let lo = [
        corners.iter().map(|c| c[0]).fold(f64::INFINITY, f64::min),
        corners.iter().map(|c| c[1]).fold(f64::INFINITY, f64::min),
    ];
    let hi = [
        corners
            .iter()
            .map(|c| c[0])
            .fold(f64::NEG_INFINITY, f64::max),
        corners
            .iter()
            .map(|c| c[1])
            .fold(f64::NEG_INFINITY, f64::max),
    ];
    let mid = lerp(lo, hi, 0.5);
    let reach = dist(lo, hi) / 2.0 + 30.0;
    let near = town.nearest_lane(mid);
    if near.distance > reach {
        return false;
    }
    town.road_edges.iter().any(|s| {
        let inside_box = |p: Vec2| p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1];
        (inside_box(s.a) || inside_box(s.b) || dist(s.a, mid) < reach)
            && (0..4).any(|k| {
                geom::segments_intersect(s.a, s.b, corners[k], corners[(k + 1) % 4]).is_some()
            })
    })
}

fn compute_bounds(town: &Town) -> (Vec2, Vec2) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let mut add_pt = |p: Vec2| {
        lo = [lo[0].min(p[0]), lo[1].min(p[1])];
        hi = [hi[0].max(p[0]), hi[1].max(p[1])];
    };
    // Lane boundaries count for a track without curbs, whose painted edges bound it.
    for s in town
        .road_edges
        .iter()
        .chain(town.sidewalk_edges.iter())
        .chain(town.lane_boundaries.iter())
    {
        add_pt(s.a);
        add_pt(s.b);
    }
    for p in &town.props {
        for c in p.corners() {
            add_pt(c);
        }
    }
    if !lo[0].is_finite() {
        return ([0.0, 0.0], [0.0, 0.0]);
    }
    (lo, hi)
}

fn check_crossings(layout: &Layout, roads: &[Road], half: &[f64], diags: &mut Vec<Diagnostic>) {
    let boxes: Vec<(Vec2, Vec2)> = roads
        .iter()
        .zip(half)
        .map(|(r, h)| {
            let pts = r.centerline.points();
            let mut lo = [f64::INFINITY; 2];
            let mut hi = [f64::NEG_INFINITY; 2];
            for p in pts {
                lo = [lo[0].min(p[0] - h), lo[1].min(p[1] - h)];
                hi = [hi[0].max(p[0] + h), hi[1].max(p[1] + h)];
            }
            (lo, hi)
        })
        .collect();
    for i in 0..roads.len() {
        for j in i + 1..roads.len() {
            let (a, b) = (boxes[i], boxes[j]);
            if a.1[0] < b.0[0] || b.1[0] < a.0[0] || a.1[1] < b.0[1] || b.1[1] < a.0[1] {
                continue;
            }
            let limit = half[i] + half[j];
            let pi = roads[i].centerline.points();
            let pj = roads[j].centerline.points();
            let mut found: Option<(&'static str, Vec2)> = None;
            'outer: for u in pi.windows(2) {
                for v in pj.windows(2) {
                    if let Some(x) = geom::segments_intersect(u[0], u[1], v[0], v[1]) {
                        found = Some(("cross", x));
                        break 'outer;
                    }
                    if found.is_none() {
                        let d = seg_seg_dist(u[0], u[1], v[0], v[1]);
                        if d.0 < limit - 0.05 {
                            found = Some(("overlap", d.1));
                        }
                    }
                }
            }
            if let Some((how, x)) = found {
                diags.push(layout.diag(
                    layout.road_loc(j),
                    ErrorKind::RoadsCross {
                        a: roads[i].name.clone(),
                        b: roads[j].name.clone(),
                        how,
                        x: x[0],
                        y: x[1],
                    },
                ));
            }
        }
    }
}

/// Distance between two non-crossing segments and a point between the closest pair.
fn seg_seg_dist(a: Vec2, b: Vec2, c: Vec2, d: Vec2) -> (f64, Vec2) {
    let mut best = (f64::INFINITY, a);
    for (p, s0, s1) in [(a, c, d), (b, c, d), (c, a, b), (d, a, b)] {
        let (t, d2) = geom::closest_on_segment(s0, s1, p);
        if d2 < best.0 {
            best = (d2, lerp(p, lerp(s0, s1, t), 0.5));
        }
    }
    (best.0.sqrt(), best.1)
}

/// Indexes of the lanes outside the largest strongly connected component (Kosaraju).
pub(crate) fn largest_scc_outside(lanes: &[Lane]) -> Vec<usize> {
    let n = lanes.len();
    if n == 0 {
        return Vec::new();
    }
    // First pass: finishing order on the forward graph (iterative DFS).
    let mut visited = vec![false; n];
    let mut order = Vec::with_capacity(n);
    for s in 0..n {
        if visited[s] {
            continue;
        }
        visited[s] = true;
        let mut stack = vec![(s, 0usize)];
        while let Some(&mut (v, ref mut k)) = stack.last_mut() {
            let succ = &lanes[v].successors;
            if *k < succ.len() {
                let w = succ[*k].0 as usize;
                *k += 1;
                if !visited[w] {
                    visited[w] = true;
                    stack.push((w, 0));
                }
            } else {
                order.push(v);
                stack.pop();
            }
        }
    }
    // Second pass on the reverse graph in reverse finishing order.
    let mut comp = vec![usize::MAX; n];
    let mut sizes = Vec::new();
    for &s in order.iter().rev() {
        if comp[s] != usize::MAX {
            continue;
        }
        let c = sizes.len();
        let mut size = 0;
        let mut stack = vec![s];
        comp[s] = c;
        while let Some(v) = stack.pop() {
            size += 1;
            for p in &lanes[v].predecessors {
                let w = p.0 as usize;
                if comp[w] == usize::MAX {
                    comp[w] = c;
                    stack.push(w);
                }
            }
        }
        sizes.push(size);
    }
    let big = (0..sizes.len()).max_by_key(|&c| sizes[c]).unwrap_or(0);
    (0..n).filter(|&v| comp[v] != big).collect()
}
