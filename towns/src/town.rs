//! [`Town`]: the built road network and its queries.

use std::path::Path;
use std::sync::OnceLock;

use rstar::{AABB, PointDistance, RTree, RTreeObject};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::geom::{self, Polyline, Segment, closest_on_segment, point_in_polygon};
use crate::grid::LaneGrid;
use crate::layout::{self, Layout, PropKind};
use crate::{GenParams, JunctionId, LaneId, RoadId, TownError, Vec2};

/// Which way a junction connection turns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Turn {
    /// Turns left (counter-clockwise).
    Left,
    /// Goes (about) straight on.
    Straight,
    /// Turns right (clockwise).
    Right,
}

impl Turn {
    /// Turns within this angle of straight on are [`Turn::Straight`], radians (35 degrees).
    pub const STRAIGHT_TOL: f64 = 35.0 * std::f64::consts::PI / 180.0;

    /// The turn from heading `h_in` to heading `h_out` (radians): straight within
    /// [`Turn::STRAIGHT_TOL`], else left for a counter-clockwise change, right otherwise.
    pub fn between(h_in: f64, h_out: f64) -> Turn {
        let delta = geom::wrap_angle(h_out - h_in);
        if delta.abs() < Turn::STRAIGHT_TOL {
            Turn::Straight
        } else if delta > 0.0 {
            Turn::Left
        } else {
            Turn::Right
        }
    }
}

/// What a lane is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum LaneKind {
    /// A driving lane of a road; `forward` = drives from the road's start junction to its end.
    Road {
        /// The road.
        road: RoadId,
        /// Whether it drives from the road's `from` junction to its `to` junction.
        forward: bool,
        /// 0 = the lane next to the centre line, counting outwards.
        index: u8,
    },
    /// A lane connection through a junction (smooth turn path).
    Connection {
        /// The junction.
        junction: JunctionId,
        /// Which way it turns.
        turn: Turn,
    },
}

/// A directed lane: a road lane or a junction connection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lane {
    /// Its id (its index in [`Town::lanes`]).
    pub id: LaneId,
    /// Road lane or junction connection.
    pub kind: LaneKind,
    /// Width, metres.
    pub width: f64,
    /// Centerline in driving direction.
    pub centerline: Polyline,
    /// Lanes that start where this one ends (for a road lane: its junction connections).
    pub successors: Vec<LaneId>,
    /// Lanes that end where this one starts.
    pub predecessors: Vec<LaneId>,
}

impl Lane {
    /// Whether it is a junction connection.
    pub fn is_connection(&self) -> bool {
        matches!(self.kind, LaneKind::Connection { .. })
    }

    /// The road of a road lane.
    pub fn road(&self) -> Option<RoadId> {
        match self.kind {
            LaneKind::Road { road, .. } => Some(road),
            LaneKind::Connection { .. } => None,
        }
    }

    /// Length of the centerline, metres.
    pub fn length(&self) -> f64 {
        self.centerline.length()
    }
}

/// A two-way road between two junctions, or the one-way lane of a race track.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Road {
    /// Its id (index in [`Town::roads`]).
    pub id: RoadId,
    /// Its id in the layout file.
    pub name: String,
    /// Start junction (`None` on a race track, a circuit that meets no junction).
    pub from: Option<JunctionId>,
    /// End junction (`None` on a race track).
    pub to: Option<JunctionId>,
    /// Lanes per direction.
    pub lanes_per_direction: u8,
    /// Lane width, metres.
    pub lane_width: f64,
    /// Sidewalk width on each side, metres.
    pub sidewalk_width: f64,
    /// The centre line between the two directions, from the mouth of `from` to the mouth of
    /// `to` (the part outside the junctions). On a one-way race track, which has no backward
    /// lanes: its left edge, closed (OpenDRIVE's reference line of a right-hand lane).
    pub centerline: Polyline,
    /// Length of the road's reference line from junction centre to junction centre, metres
    /// (what [`Town::drivable_length`] sums).
    pub length: f64,
    /// Forward lanes (from -> to), index 0 first.
    pub forward_lanes: Vec<LaneId>,
    /// Backward lanes (to -> from), index 0 first.
    pub backward_lanes: Vec<LaneId>,
}

impl Road {
    /// Width of the carriageway (all lanes), metres.
    pub fn width(&self) -> f64 {
        if self.backward_lanes.is_empty() {
            return self.forward_lanes.len() as f64 * self.lane_width;
        }
        2.0 * self.lanes_per_direction as f64 * self.lane_width
    }
}

/// A junction's kind, by the number of road ends that meet there.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum JunctionKind {
    /// Two road ends (a plain joint).
    Two,
    /// Three road ends (T- or Y-junction).
    T,
    /// Four road ends (crossroads).
    X,
    /// Five or more.
    Multi,
}

impl JunctionKind {
    /// Short name: "2-way", "T", "X", "multi".
    pub fn name(self) -> &'static str {
        match self {
            JunctionKind::Two => "2-way",
            JunctionKind::T => "T",
            JunctionKind::X => "X",
            JunctionKind::Multi => "multi",
        }
    }
}

/// A junction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Junction {
    /// Its id (index in [`Town::junctions`]).
    pub id: JunctionId,
    /// Its id in the layout file.
    pub name: String,
    /// Centre, metres.
    pub center: Vec2,
    /// The roads whose ends meet here, counter-clockwise (a loop road appears twice).
    pub roads: Vec<RoadId>,
    /// Outline of the drivable area (counter-clockwise polygon).
    pub boundary: Vec<Vec2>,
    /// Lane connections through it.
    pub connections: Vec<LaneId>,
    /// Distance from the centre to where the roads begin, metres.
    pub radius: f64,
}

impl Junction {
    /// T, X, ... by the number of road ends.
    pub fn kind(&self) -> JunctionKind {
        match self.roads.len() {
            0..=2 => JunctionKind::Two,
            3 => JunctionKind::T,
            4 => JunctionKind::X,
            _ => JunctionKind::Multi,
        }
    }
}

/// A static prop: a box standing on the ground.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Prop {
    /// Building, pole or wall.
    pub kind: PropKind,
    /// Centre of the footprint, metres.
    pub center: Vec2,
    /// Half the footprint's length (along `yaw`) and width, metres.
    pub half_extents: Vec2,
    /// Rotation of the footprint, radians CCW from +x.
    pub yaw: f64,
    /// Height, metres.
    pub height: f64,
}

impl Prop {
    /// The four footprint corners, counter-clockwise.
    pub fn corners(&self) -> [Vec2; 4] {
        let u = geom::dir(self.yaw);
        let v = geom::left(u);
        let (hx, hy) = (self.half_extents[0], self.half_extents[1]);
        let c = self.center;
        let at = |a: f64, b: f64| geom::add(c, geom::add(geom::scale(u, a), geom::scale(v, b)));
        [at(-hx, -hy), at(hx, -hy), at(hx, hy), at(-hx, hy)]
    }
}

/// The result of projecting a point onto a lane.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LaneProjection {
    /// The lane.
    pub lane: LaneId,
    /// Distance along the lane's centerline, metres.
    pub s: f64,
    /// Signed lateral offset from the centerline, metres (+ = left of the driving direction).
    pub lateral: f64,
    /// Lane heading at the closest point, radians.
    pub heading: f64,
    /// The closest centerline point.
    pub point: Vec2,
    /// Distance from the query point to `point`, metres.
    pub distance: f64,
}

/// What lies under a ground point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Area {
    /// On a road lane (outside junctions): within the lane's half width of its centerline.
    Lane {
        /// The lane.
        lane: LaneId,
        /// Its heading there, radians; "own lane" vs "opposite lane" is the caller's call
        /// from this heading and the car's.
        heading: f64,
    },
    /// Inside a junction's drivable area.
    Junction(JunctionId),
    /// Between a curb (road edge) and the outer edge of its sidewalk.
    Sidewalk,
    /// Anywhere else.
    Offroad,
}

impl Area {
    /// Whether the point is on the drivable surface (a lane or a junction).
    pub fn is_drivable(&self) -> bool {
        matches!(self, Area::Lane { .. } | Area::Junction(_))
    }
}

/// A piece of the ground surface ([`Town::surface`]): what it is and its outline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePatch<'a> {
    /// What it is ([`Area::Lane`] with the lane's heading on that piece, [`Area::Junction`]
    /// or [`Area::Sidewalk`]; never [`Area::Offroad`]).
    pub area: Area,
    /// Its outline (a simple polygon), metres.
    pub polygon: &'a [Vec2],
}

/// A lane centerline segment in the spatial index.
#[derive(Clone, Debug)]
pub(crate) struct LaneSeg {
    /// Index in `Town::lane_segs`.
    pub(crate) idx: u32,
    pub(crate) lane: u32,
    pub(crate) seg: u32,
    pub(crate) heading: f64,
    pub(crate) a: Vec2,
    pub(crate) b: Vec2,
}

impl RTreeObject for LaneSeg {
    type Envelope = AABB<Vec2>;
    fn envelope(&self) -> Self::Envelope {
        AABB::from_corners(self.a, self.b)
    }
}

impl PointDistance for LaneSeg {
    fn distance_2(&self, p: &Vec2) -> f64 {
        closest_on_segment(self.a, self.b, *p).1
    }
}

/// What an area cell is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum CellTag {
    Lane { lane: u32, heading: f64 },
    Junction(u32),
    Sidewalk,
}

/// A piece of surface in the area index: a polygon with a tag.
#[derive(Clone, Debug)]
pub(crate) struct Cell {
    pub(crate) tag: CellTag,
    pub(crate) poly: Box<[Vec2]>,
    pub(crate) aabb: AABB<Vec2>,
}

impl Cell {
    pub(crate) fn new(tag: CellTag, poly: Vec<Vec2>) -> Cell {
        let aabb = AABB::from_points(poly.iter());
        Cell {
            tag,
            poly: poly.into_boxed_slice(),
            aabb,
        }
    }
}

impl RTreeObject for Cell {
    type Envelope = AABB<Vec2>;
    fn envelope(&self) -> Self::Envelope {
        self.aabb
    }
}

impl PointDistance for Cell {
    fn distance_2(&self, p: &Vec2) -> f64 {
        if self.contains_point(p) {
            0.0
        } else {
            self.aabb.distance_2(p).max(1e-12)
        }
    }
    fn contains_point(&self, p: &Vec2) -> bool {
        use rstar::Envelope;
        self.aabb.contains_point(p) && point_in_polygon(&self.poly, *p)
    }
}

/// A town: the road network, its geometry, props and spatial indexes. Immutable, `Send +
/// Sync`; share it with an `Arc`.
#[derive(Debug)]
pub struct Town {
    pub(crate) name: String,
    pub(crate) layout: Option<Layout>,
    pub(crate) junctions: Vec<Junction>,
    pub(crate) roads: Vec<Road>,
    pub(crate) lanes: Vec<Lane>,
    pub(crate) road_edges: Vec<Segment>,
    pub(crate) lane_boundaries: Vec<Segment>,
    pub(crate) sidewalk_edges: Vec<Segment>,
    pub(crate) props: Vec<Prop>,
    pub(crate) bounds: (Vec2, Vec2),
    pub(crate) drivable_length: f64,
    pub(crate) fingerprint: String,
    pub(crate) lane_segs: Vec<LaneSeg>,
    pub(crate) lane_index: RTree<LaneSeg>,
    pub(crate) lane_grid: OnceLock<Option<LaneGrid>>,
    pub(crate) area_index: RTree<Cell>,
}

impl Town {
    /// "town1" | "town2" | "figure8" (a preset) | "carla:Town01" | "carla:Town02" (CARLA's
    /// maps, imported from OpenDRIVE) | "seed:N" (generated, default params) | "track:N" (a
    /// generated race track, default params) | a path to a layout file (`.toml`) or an
    /// OpenDRIVE file (`.xodr`).
    pub fn from_spec(spec: &str) -> Result<Town, TownError> {
        let spec_t = spec.trim();
        if spec_t.starts_with("carla:") {
            return crate::odr::carla(spec_t);
        }
        if let Some(seed) = spec_t.strip_prefix("track:") {
            let seed: u64 = seed.trim().parse().map_err(|_| TownError::BadSpec {
                spec: spec.to_string(),
                reason: "`track:` must be followed by an unsigned integer, e.g. track:7 (a \
                         set such as track:0..8 names several towns: name one here)"
                    .to_string(),
            })?;
            return Town::track(&crate::TrackParams::default(), seed);
        }
        if let Some(seed) = spec_t.strip_prefix("seed:") {
            let seed: u64 = seed.trim().parse().map_err(|_| TownError::BadSpec {
                spec: spec.to_string(),
                reason: "`seed:` must be followed by an unsigned integer, e.g. seed:7".to_string(),
            })?;
            return Town::generate(&GenParams::default(), seed);
        }
        if crate::presets::NAMES.contains(&spec_t) {
            return Town::preset(spec_t);
        }
        let path = Path::new(spec_t);
        if path.exists() {
            return Town::from_file(path);
        }
        Err(TownError::BadSpec {
            spec: spec.to_string(),
            reason: format!(
                "not a preset ({}, {}), not `seed:N` or `track:N`, and no such file",
                crate::presets::NAMES.join(", "),
                crate::odr::CARLA_PRESETS.join(", ")
            ),
        })
    }

    /// The specs a set names: `track:A..B` and `seed:A..B` (B excluded) for ranges of
    /// generated tracks or towns, and any specs joined by commas (`track:0..4,track:9`,
    /// `town1,town2`); any other spec is itself. At most [`Town::MAX_SET`] towns.
    pub fn expand_spec(spec: &str) -> Result<Vec<String>, TownError> {
        let bad = |reason: String| TownError::BadSpec {
            spec: spec.to_string(),
            reason,
        };
        let mut out = Vec::new();
        for part in spec.split(',').map(str::trim) {
            if part.is_empty() {
                return Err(bad("an empty name between commas".into()));
            }
            let range = ["track:", "seed:"].into_iter().find_map(|prefix| {
                let (a, b) = part.strip_prefix(prefix)?.split_once("..")?;
                Some((prefix, a.trim().parse::<u64>(), b.trim().parse::<u64>()))
            });
            match range {
                Some((prefix, Ok(a), Ok(b))) if a < b => {
                    if b - a > Town::MAX_SET as u64 {
                        return Err(bad(format!("more than {} towns", Town::MAX_SET)));
                    }
                    out.extend((a..b).map(|s| format!("{prefix}{s}")));
                }
                Some((prefix, ..)) => {
                    return Err(bad(format!(
                        "a range is `{prefix}A..B` with integers A < B (B excluded), got `{part}`"
                    )));
                }
                None => out.push(part.to_string()),
            }
            if out.len() > Town::MAX_SET {
                return Err(bad(format!("more than {} towns", Town::MAX_SET)));
            }
        }
        Ok(out)
    }

    /// The largest set [`Town::expand_spec`] accepts.
    pub const MAX_SET: usize = 1000;

    /// The towns of a spec ([`Town::expand_spec`]): one for a single spec, several for a set.
    pub fn set_from_spec(spec: &str) -> Result<Vec<Town>, TownError> {
        Town::expand_spec(spec)?
            .iter()
            .map(|s| Town::from_spec(s))
            .collect()
    }

    /// A preset: "town1" (training), "town2" (held out), "figure8".
    pub fn preset(name: &str) -> Result<Town, TownError> {
        let layout = crate::presets::layout(name)?;
        Town::from_layout(&layout)
    }

    /// A generated town (see [`crate::generate`]); deterministic in `(params, seed)`.
    pub fn generate(params: &GenParams, seed: u64) -> Result<Town, TownError> {
        crate::generate::generate(params, seed)
    }

    /// A generated race track (see [`crate::track`]); deterministic in `(params, seed)`.
    pub fn track(params: &crate::TrackParams, seed: u64) -> Result<Town, TownError> {
        crate::track::generate(params, seed)
    }

    /// Whether it is a race track: one lane that is its own successor (a closed circuit).
    pub fn is_circuit(&self) -> bool {
        self.lanes.len() == 1 && self.lanes[0].successors == [LaneId(0)]
    }

    /// Reads, validates and builds a layout file, or imports an OpenDRIVE file (by its
    /// `.xodr` extension).
    pub fn from_file(path: &Path) -> Result<Town, TownError> {
        let xodr = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("xodr"));
        if xodr {
            return crate::odr::load(path);
        }
        Town::from_layout(&layout::load(path)?)
    }

    /// Builds and validates a town from a layout: geometry, lanes, connections, props,
    /// indexes. Problems come back as [`TownError::Layout`] naming the file positions.
    pub fn from_layout(layout: &Layout) -> Result<Town, TownError> {
        Ok(crate::build::build(layout)?)
    }

    /// Its name (the layout's `name`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The layout it was built from ([`Layout::to_toml`] writes it as a file); `None` for a
    /// town imported from OpenDRIVE.
    pub fn layout(&self) -> Option<&Layout> {
        self.layout.as_ref()
    }

    /// A short hex digest of the geometry (lanes, connections, curbs, lines, sidewalks,
    /// props), independent of the name: equal fingerprints mean the same town.
    pub fn fingerprint(&self) -> String {
        self.fingerprint.clone()
    }

    /// All lanes; `LaneId(i)` is `lanes()[i]`.
    pub fn lanes(&self) -> &[Lane] {
        &self.lanes
    }

    /// One lane. Panics if `id` is not from this town (use [`Town::get_lane`] otherwise).
    pub fn lane(&self, id: LaneId) -> &Lane {
        &self.lanes[id.0 as usize]
    }

    /// One lane, or `None` for an id not from this town.
    pub fn get_lane(&self, id: LaneId) -> Option<&Lane> {
        self.lanes.get(id.0 as usize)
    }

    /// All roads.
    pub fn roads(&self) -> &[Road] {
        &self.roads
    }

    /// All junctions.
    pub fn junctions(&self) -> &[Junction] {
        &self.junctions
    }

    /// Nearest lane (road lanes and junction connections), via a spatial index.
    pub fn nearest_lane(&self, p: Vec2) -> LaneProjection {
        if let Some(k) = self.grid().and_then(|g| g.nearest(&self.lane_segs, p)) {
            return self.project_seg(&self.lane_segs[k], p);
        }
        match self.lane_index.nearest_neighbor(&p) {
            Some(e) => self.project_seg(e, p),
            None => self.project_on_lane(LaneId(0), p),
        }
    }

    /// Nearest lane whose direction at the closest point is within 90 degrees of `heading`
    /// (falls back to [`Town::nearest_lane`] if none is within 10 m of the nearest one).
    pub fn nearest_lane_with_heading(&self, p: Vec2, heading: f64) -> LaneProjection {
        let accept =
            |e: &LaneSeg| geom::wrap_angle(e.heading - heading).abs() < std::f64::consts::FRAC_PI_2;
        if let Some((k, d_near)) = self
            .grid()
            .and_then(|g| g.nearest_where(&self.lane_segs, p, accept))
        {
            let best = &self.lane_segs[k];
            if closest_on_segment(best.a, best.b, p).1.sqrt() <= d_near + 10.0 {
                return self.project_seg(best, p);
            }
        }
        self.nearest_with_heading_tree(p, accept)
    }

    /// The R-tree path of [`Town::nearest_lane_with_heading`].
    fn nearest_with_heading_tree(
        &self,
        p: Vec2,
        accept: impl Fn(&LaneSeg) -> bool,
    ) -> LaneProjection {
        let mut limit2 = f64::INFINITY;
        let mut first = None;
        for (e, d2) in self.lane_index.nearest_neighbor_iter_with_distance_2(&p) {
            if first.is_none() {
                first = Some(e);
                let d = d2.sqrt() + 10.0;
                limit2 = d * d;
            }
            if d2 > limit2 {
                break;
            }
            if accept(e) {
                return self.project_seg(e, p);
            }
        }
        match first {
            Some(e) => self.project_seg(e, p),
            None => self.project_on_lane(LaneId(0), p),
        }
    }

    /// The lane grid, built on first use.
    fn grid(&self) -> Option<&LaneGrid> {
        self.lane_grid
            .get_or_init(|| {
                let (lo, hi) = self.bounds;
                LaneGrid::build(
                    &self.lane_segs,
                    [lo[0] - 10.0, lo[1] - 10.0],
                    [hi[0] + 10.0, hi[1] + 10.0],
                )
            })
            .as_ref()
    }

    fn project_seg(&self, e: &LaneSeg, p: Vec2) -> LaneProjection {
        let lane = &self.lanes[e.lane as usize];
        let (s, lateral, heading, distance) = lane.centerline.project_segment(e.seg as usize, p);
        LaneProjection {
            lane: LaneId(e.lane),
            s,
            lateral,
            heading,
            point: lane.centerline.point_at(s),
            distance,
        }
    }

    /// Projection of `p` onto one lane's centerline (clamped to its ends). Panics if `lane`
    /// is not from this town.
    pub fn project_on_lane(&self, lane: LaneId, p: Vec2) -> LaneProjection {
        let l = &self.lanes[lane.0 as usize];
        let (s, lateral, heading, distance) = l.centerline.project(p);
        LaneProjection {
            lane,
            s,
            lateral,
            heading,
            point: l.centerline.point_at(s),
            distance,
        }
    }

    /// What lies under `p`: a lane, a junction, a sidewalk, or off-road.
    pub fn area(&self, p: Vec2) -> Area {
        let mut best = Area::Offroad;
        for cell in self.area_index.locate_all_at_point(&p) {
            match cell.tag {
                CellTag::Junction(j) => return Area::Junction(JunctionId(j)),
                CellTag::Lane { lane, heading } => {
                    best = Area::Lane {
                        lane: LaneId(lane),
                        heading,
                    }
                }
                CellTag::Sidewalk => {
                    if best == Area::Offroad {
                        best = Area::Sidewalk;
                    }
                }
            }
        }
        best
    }

    /// The ground surface as polygons: lane pieces, junction areas and sidewalk pieces.
    /// Together they cover exactly what [`Town::area`] classifies as not off-road (for
    /// rasters and maps).
    pub fn surface(&self) -> impl Iterator<Item = SurfacePatch<'_>> + '_ {
        self.area_index.iter().map(|c| SurfacePatch {
            area: match c.tag {
                CellTag::Lane { lane, heading } => Area::Lane {
                    lane: LaneId(lane),
                    heading,
                },
                CellTag::Junction(j) => Area::Junction(JunctionId(j)),
                CellTag::Sidewalk => Area::Sidewalk,
            },
            polygon: &c.poly,
        })
    }

    /// Curb lines: the boundary of the drivable surface (roads and junctions together),
    /// closed around junction corners, open where a road meets a junction.
    pub fn road_edges(&self) -> &[Segment] {
        &self.road_edges
    }

    /// Painted lines: the centre line between opposite directions and lines between
    /// same-direction lanes; none inside junctions.
    pub fn lane_boundaries(&self) -> &[Segment] {
        &self.lane_boundaries
    }

    /// Outer edges of the sidewalks (where the sidewalk ends and off-road begins).
    pub fn sidewalk_edges(&self) -> &[Segment] {
        &self.sidewalk_edges
    }

    /// Static props: buildings, poles, walls.
    pub fn props(&self) -> &[Prop] {
        &self.props
    }

    /// Axis-aligned bounds of everything (roads, sidewalks, props): (min, max).
    pub fn bounds(&self) -> (Vec2, Vec2) {
        self.bounds
    }

    /// Sum of road centerline lengths (the "drivable km" figure), metres. Each road counts
    /// from junction centre to junction centre.
    pub fn drivable_length(&self) -> f64 {
        self.drivable_length
    }

    /// Whether every lane can be reached from every lane (always true for a built town).
    pub fn is_strongly_connected(&self) -> bool {
        crate::build::largest_scc_outside(&self.lanes).is_empty()
    }

    /// Number of junctions of a kind.
    pub fn junction_count(&self, kind: JunctionKind) -> usize {
        self.junctions.iter().filter(|j| j.kind() == kind).count()
    }
}

/// Computes the fingerprint of built geometry.
pub(crate) fn fingerprint(town: &Town) -> String {
    let mut h = Sha256::new();
    let q = |v: f64| -> [u8; 8] { ((v * 1e6).round() as i64).to_le_bytes() };
    let put_pt = |h: &mut Sha256, p: Vec2| {
        h.update(q(p[0]));
        h.update(q(p[1]));
    };
    h.update(b"ocirl-town-v1");
    for l in &town.lanes {
        h.update(format!("{:?}", l.kind).as_bytes());
        h.update(q(l.width));
        for p in l.centerline.points() {
            put_pt(&mut h, *p);
        }
        for s in &l.successors {
            h.update(s.0.to_le_bytes());
        }
        h.update(b";");
    }
    for (tag, segs) in [
        (b'e', &town.road_edges),
        (b'b', &town.lane_boundaries),
        (b's', &town.sidewalk_edges),
    ] {
        h.update([tag]);
        for s in segs {
            put_pt(&mut h, s.a);
            put_pt(&mut h, s.b);
        }
    }
    for p in &town.props {
        h.update(p.kind.name().as_bytes());
        put_pt(&mut h, p.center);
        put_pt(&mut h, p.half_extents);
        h.update(q(p.yaw));
        h.update(q(p.height));
    }
    let d = h.finalize();
    d.iter().take(8).map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_and_tree_agree() {
        let town = Town::preset("town2").unwrap();
        let (lo, hi) = town.bounds();
        let mut x = 12345u64;
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..5000 {
            let p = [
                lo[0] - 30.0 + next() * (hi[0] - lo[0] + 60.0),
                lo[1] - 30.0 + next() * (hi[1] - lo[1] + 60.0),
            ];
            let g = town.nearest_lane(p);
            let t = town.lane_index.nearest_neighbor(&p).unwrap();
            let d = closest_on_segment(t.a, t.b, p).1.sqrt();
            assert!(
                (g.distance - d).abs() < 1e-9,
                "{p:?}: {} vs {d}",
                g.distance
            );
            let h = next() * 6.0 - 3.0;
            let accept =
                |e: &LaneSeg| geom::wrap_angle(e.heading - h).abs() < std::f64::consts::FRAC_PI_2;
            let a = town.nearest_lane_with_heading(p, h);
            let b = town.nearest_with_heading_tree(p, accept);
            assert!(
                (a.distance - b.distance).abs() < 1e-9,
                "{p:?} {h}: {a:?} vs {b:?}"
            );
        }
    }
}
