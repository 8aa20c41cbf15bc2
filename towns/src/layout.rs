//! The layout file format: a TOML description of junctions, roads and props.
//!
//! [`parse`] turns text into a [`Layout`] and checks everything that needs no geometry
//! (schema, ids, ranges); [`crate::Town::from_layout`] builds the geometry and checks the rest
//! (crossings, fit, connectivity, props on the road). Both report [`LayoutError`]s whose
//! diagnostics carry the file name, line and column. File I/O lives only in [`load`].
//! The format is documented field by field in `towns/README.md`.

use std::collections::HashMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use toml::Spanned;

use crate::Vec2;
use crate::error::{Diagnostic, ErrorKind, LayoutError, Loc, TownError};

/// The layout format number this version reads and writes.
pub const FORMAT: u32 = 1;
/// Allowed lane widths, metres (inclusive).
pub const LANE_WIDTH_RANGE: (f64, f64) = (2.5, 5.0);
/// Largest coordinate magnitude, metres.
pub const COORD_MAX: f64 = 1.0e6;
/// Allowed lanes per direction (inclusive).
pub const LANES_RANGE: (u8, u8) = (1, 4);

/// Values used where a road does not set its own. Every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Defaults {
    /// Lane width, metres (default 3.5); 2.5 to 5.0.
    pub lane_width: f64,
    /// Lanes per direction (default 1); 1 to 4.
    pub lanes: u8,
    /// Sidewalk width beside each road edge, metres (default 2.0); 0 to 10 (0: no sidewalk).
    pub sidewalk_width: f64,
    /// Radius of the rounded road bends at `via` points, metres (default 20.0), measured on the road
    /// centerline; must exceed half the road width plus the sidewalk.
    pub curve_radius: f64,
    /// Radius of the curb corners inside junctions, metres (default 6.0); larger gives wider
    /// junctions and gentler turns.
    pub corner_radius: f64,
}

impl Defaults {
    fn is_default(&self) -> bool {
        *self == Defaults::default()
    }
}

impl Default for Defaults {
    fn default() -> Self {
        Defaults {
            lane_width: 3.5,
            lanes: 1,
            sidewalk_width: 2.0,
            curve_radius: 20.0,
            corner_radius: 6.0,
        }
    }
}

/// A junction: where two or more road ends meet.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JunctionDef {
    /// Unique id, referred to by roads' `from` and `to`.
    pub id: String,
    /// Centre, metres: `[x, y]`.
    pub pos: Vec2,
    /// Radius of this junction's curb corners, metres (default: `defaults.corner_radius`);
    /// 0.5 to 50. Larger gives a wider junction and gentler turns through it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corner_radius: Option<f64>,
}

/// A two-way road between two junctions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadDef {
    /// Unique id.
    pub id: String,
    /// Junction at the start; "forward" lanes drive from here to `to`.
    pub from: String,
    /// Junction at the end (may equal `from` for a loop, which then needs `via` points).
    pub to: String,
    /// Intermediate shape points, metres; the road runs straight between them and bends
    /// with a circular arc of `curve_radius` at each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub via: Vec<Vec2>,
    /// Lanes per direction (default: `defaults.lanes`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lanes: Option<u8>,
    /// Lane width, metres (default: `defaults.lane_width`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lane_width: Option<f64>,
    /// Sidewalk width, metres (default: `defaults.sidewalk_width`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sidewalk_width: Option<f64>,
    /// Bend radius at `via` points, metres (default: `defaults.curve_radius`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub curve_radius: Option<f64>,
}

/// A race track: a closed one-lane circuit through `points`, driven in their order
/// (CarRacing-like; see [`crate::track`]). A layout with a `[track]` has no junctions or roads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackDef {
    /// Control points of the centreline, metres, in driving order; the last joins the first.
    /// The centreline is the closed centripetal Catmull-Rom spline through them. At least 3.
    pub points: Vec<Vec2>,
    /// Width of the track, metres (default 40/3, CarRacing's); 4 to 40.
    #[serde(default = "TrackDef::default_width")]
    pub width: f64,
    /// Physical curbs along both edges (default false: grass beyond painted edge lines, as in
    /// CarRacing).
    #[serde(default)]
    pub curbs: bool,
    /// Tightest bend allowed on the centreline, metres (default 15); more than half the
    /// width plus 1 m, so the edges never fold.
    #[serde(default = "TrackDef::default_min_curve_radius")]
    pub min_curve_radius: f64,
}

impl TrackDef {
    /// CarRacing's track width: twice its `TRACK_WIDTH` of 40/6 units, a unit being about a
    /// metre (its car is about 4.6 x 2.8 units).
    pub const DEFAULT_WIDTH: f64 = 40.0 / 3.0;
    /// The default tightest bend, metres.
    pub const DEFAULT_MIN_CURVE_RADIUS: f64 = 15.0;

    fn default_width() -> f64 {
        Self::DEFAULT_WIDTH
    }

    fn default_min_curve_radius() -> f64 {
        Self::DEFAULT_MIN_CURVE_RADIUS
    }
}

/// Kind of a static prop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PropKind {
    /// A building (a box).
    Building,
    /// A pole: street light, sign post (a thin box).
    Pole,
    /// A wall (a long thin box).
    Wall,
}

impl PropKind {
    /// The lowercase name used in files.
    pub fn name(self) -> &'static str {
        match self {
            PropKind::Building => "building",
            PropKind::Pole => "pole",
            PropKind::Wall => "wall",
        }
    }
}

/// A prop placed by hand.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PropDef {
    /// What it is.
    pub kind: PropKind,
    /// Centre of its footprint, metres.
    pub center: Vec2,
    /// Footprint `[length, width]`, metres: length along the yaw direction.
    pub size: Vec2,
    /// Rotation of the footprint, degrees CCW from +x (default 0).
    #[serde(default)]
    pub yaw_deg: f64,
    /// Height, metres.
    pub height: f64,
}

/// Props placed automatically beside the roads, deterministically from `seed`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenery {
    /// Seed of the placement (default 0).
    pub seed: u64,
    /// Buildings along the roads, behind the sidewalks (default true).
    pub buildings: bool,
    /// Street-light poles on the sidewalks (default true).
    pub poles: bool,
    /// A wall around the whole town (default true).
    pub walls: bool,
}

impl Default for Scenery {
    fn default() -> Self {
        Scenery {
            seed: 0,
            buildings: true,
            poles: true,
            walls: true,
        }
    }
}

/// Positions of a layout's items in its file (absent for layouts built in code).
#[derive(Clone, Debug, Default)]
pub(crate) struct Locs {
    pub(crate) source: String,
    pub(crate) defaults: Option<Loc>,
    /// Positions of the fields of `[defaults]`, by name.
    pub(crate) default_fields: Vec<(&'static str, Loc)>,
    pub(crate) junctions: Vec<Loc>,
    pub(crate) roads: Vec<RoadLocs>,
    pub(crate) props: Vec<Loc>,
    pub(crate) track: Option<Loc>,
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct RoadLocs {
    pub(crate) whole: Loc,
    pub(crate) from: Loc,
    pub(crate) to: Loc,
    pub(crate) lane_width: Option<Loc>,
}

impl PartialEq for Locs {
    /// Positions never make two layouts different.
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// A town layout: what a layout file holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Layout {
    /// Format number; must be [`FORMAT`].
    pub format: u32,
    /// Name of the town.
    pub name: String,
    /// Defaults for roads and junctions.
    #[serde(default, skip_serializing_if = "Defaults::is_default")]
    pub defaults: Defaults,
    /// The junctions.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub junctions: Vec<JunctionDef>,
    /// The roads.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub roads: Vec<RoadDef>,
    /// A race track instead of junctions and roads.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track: Option<TrackDef>,
    /// Automatic props, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenery: Option<Scenery>,
    /// Props placed by hand.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub props: Vec<PropDef>,
    #[serde(skip)]
    pub(crate) locs: Locs,
}

impl Layout {
    /// An empty layout named `name` with default settings.
    pub fn new(name: &str) -> Layout {
        Layout {
            format: FORMAT,
            name: name.to_string(),
            defaults: Defaults::default(),
            junctions: Vec::new(),
            roads: Vec::new(),
            track: None,
            scenery: None,
            props: Vec::new(),
            locs: Locs::default(),
        }
    }

    /// The name diagnostics use for this layout's source (its file, or `<name>`).
    pub fn source_name(&self) -> String {
        if self.locs.source.is_empty() {
            format!("<{}>", self.name)
        } else {
            self.locs.source.clone()
        }
    }

    pub(crate) fn diag(&self, loc: Option<Loc>, kind: ErrorKind) -> Diagnostic {
        Diagnostic {
            source_name: self.source_name(),
            loc,
            kind,
        }
    }

    pub(crate) fn junction_loc(&self, i: usize) -> Option<Loc> {
        self.locs.junctions.get(i).copied()
    }

    pub(crate) fn road_loc(&self, i: usize) -> Option<Loc> {
        self.locs.roads.get(i).map(|r| r.whole)
    }

    pub(crate) fn prop_loc(&self, i: usize) -> Option<Loc> {
        self.locs.props.get(i).copied()
    }

    pub(crate) fn track_loc(&self) -> Option<Loc> {
        self.locs.track
    }

    /// Lanes per direction of road `i`.
    pub fn road_lanes(&self, i: usize) -> u8 {
        self.roads[i].lanes.unwrap_or(self.defaults.lanes)
    }

    /// Lane width of road `i`, metres.
    pub fn road_lane_width(&self, i: usize) -> f64 {
        self.roads[i].lane_width.unwrap_or(self.defaults.lane_width)
    }

    /// Sidewalk width of road `i`, metres.
    pub fn road_sidewalk_width(&self, i: usize) -> f64 {
        self.roads[i]
            .sidewalk_width
            .unwrap_or(self.defaults.sidewalk_width)
    }

    /// Curb corner radius of junction `j`, metres.
    pub fn junction_corner_radius(&self, j: usize) -> f64 {
        self.junctions[j]
            .corner_radius
            .unwrap_or(self.defaults.corner_radius)
    }

    /// Bend radius of road `i`, metres.
    pub fn road_curve_radius(&self, i: usize) -> f64 {
        self.roads[i]
            .curve_radius
            .unwrap_or(self.defaults.curve_radius)
    }

    /// Checks that need no geometry: ids, references, ranges, road-end counts. Every
    /// problem found is reported, in this order: the format, the defaults, the junctions, the
    /// track (or that there are roads), each road, the road ends at each junction, the props.
    pub fn check(&self) -> Result<(), LayoutError> {
        let mut diags = Vec::new();
        if self.format != FORMAT {
            diags.push(self.diag(
                None,
                ErrorKind::Format {
                    found: self.format,
                    supported: FORMAT,
                },
            ));
        }
        self.check_defaults(&mut diags);
        let junction_index = self.check_junctions(&mut diags);
        let mut ends = vec![0usize; self.junctions.len()];
        let mut road_ids: HashMap<&str, usize> = HashMap::new();
        if let Some(t) = &self.track {
            self.check_track(t, &mut diags);
        } else if self.roads.is_empty() {
            diags.push(self.diag(None, ErrorKind::Empty));
        }
        for (i, r) in self.roads.iter().enumerate() {
            if road_ids.insert(r.id.as_str(), i).is_some() {
                let loc = self.locs.roads.get(i).map(|l| l.whole);
                diags.push(self.diag(
                    loc,
                    ErrorKind::DuplicateId {
                        what: "road",
                        id: r.id.clone(),
                    },
                ));
            }
            self.check_road(i, &junction_index, &mut ends, &mut diags);
        }
        self.check_road_ends(&ends, &mut diags);
        self.check_props(&mut diags);
        if diags.is_empty() {
            Ok(())
        } else {
            Err(LayoutError { diagnostics: diags })
        }
    }

    /// The `[defaults]` table's ranges, each reported at its own field where it has one.
    fn check_defaults(&self, diags: &mut Vec<Diagnostic>) {
        let d = &self.defaults;
        let dl = |field: &str| {
            self.locs
                .default_fields
                .iter()
                .find(|(f, _)| *f == field)
                .map(|(_, l)| *l)
                .or(self.locs.defaults)
        };
        self.check_lane_width("defaults", d.lane_width, dl("lane_width"), diags);
        self.check_lanes("defaults", d.lanes, dl("lanes"), diags);
        for (field, v, lo, hi) in [
            ("sidewalk_width", d.sidewalk_width, 0.0, 10.0),
            ("curve_radius", d.curve_radius, 1.0, 10_000.0),
            ("corner_radius", d.corner_radius, 0.5, 50.0),
        ] {
            self.check_range("defaults", field, v, lo, hi, dl(field), diags);
        }
    }

    /// Unique junction ids and the junctions' ranges; the index of each junction by id, for
    /// the roads' ends.
    fn check_junctions(&self, diags: &mut Vec<Diagnostic>) -> HashMap<&str, usize> {
        let mut junction_index: HashMap<&str, usize> = HashMap::new();
        for (i, j) in self.junctions.iter().enumerate() {
            let loc = self.junction_loc(i);
            if junction_index.insert(j.id.as_str(), i).is_some() {
                diags.push(self.diag(
                    loc,
                    ErrorKind::DuplicateId {
                        what: "junction",
                        id: j.id.clone(),
                    },
                ));
            }
            let what = format!("junction `{}`", j.id);
            for v in j.pos {
                self.check_range(&what, "pos", v, -COORD_MAX, COORD_MAX, loc, diags);
            }
            if let Some(c) = j.corner_radius {
                self.check_range(&what, "corner_radius", c, 0.5, 50.0, loc, diags);
            }
        }
        junction_index
    }

    /// Road `i`: junctions that exist at both ends (counted in `ends`), its own ranges, and
    /// a length above zero.
    fn check_road(
        &self,
        i: usize,
        junction_index: &HashMap<&str, usize>,
        ends: &mut [usize],
        diags: &mut Vec<Diagnostic>,
    ) {
        let r = &self.roads[i];
        let rl = self.locs.roads.get(i).copied();
        let loc = rl.map(|l| l.whole);
        let what = format!("road `{}`", r.id);
        let mut pts = Vec::new();
        for (end, id, eloc) in [
            ("from", &r.from, rl.map(|l| l.from)),
            ("to", &r.to, rl.map(|l| l.to)),
        ] {
            match junction_index.get(id.as_str()) {
                Some(&j) => {
                    ends[j] += 1;
                    pts.push(Some(self.junctions[j].pos));
                }
                None => {
                    let _ = end;
                    pts.push(None);
                    diags.push(self.diag(
                        eloc,
                        ErrorKind::UnknownJunction {
                            road: r.id.clone(),
                            junction: id.clone(),
                        },
                    ));
                }
            }
        }
        if let Some(w) = r.lane_width {
            let wl = rl.and_then(|l| l.lane_width).or(loc);
            self.check_lane_width(&what, w, wl, diags);
        }
        if let Some(n) = r.lanes {
            self.check_lanes(&what, n, loc, diags);
        }
        if let Some(w) = r.sidewalk_width {
            self.check_range(&what, "sidewalk_width", w, 0.0, 10.0, loc, diags);
        }
        if let Some(c) = r.curve_radius {
            self.check_range(&what, "curve_radius", c, 1.0, 10_000.0, loc, diags);
        }
        if let Some(v) = r
            .via
            .iter()
            .flatten()
            .find(|v| v.is_nan() || v.abs() > COORD_MAX)
        {
            self.check_range(&what, "via", *v, -COORD_MAX, COORD_MAX, loc, diags);
        }
        self.check_road_length(r, loc, &pts, diags);
    }

    /// Zero length: consecutive shape points that coincide (checked where both ends' junctions
    /// exist: `pts` are their positions).
    fn check_road_length(
        &self,
        r: &RoadDef,
        loc: Option<Loc>,
        pts: &[Option<Vec2>],
        diags: &mut Vec<Diagnostic>,
    ) {
        if let (Some(a), Some(b)) = (pts[0], pts[1]) {
            let mut chain = vec![a];
            chain.extend(r.via.iter().copied());
            chain.push(b);
            let detail = if chain.len() == 2 && crate::geom::dist(a, b) < 0.01 {
                Some(if r.from == r.to {
                    " (it starts and ends at the same junction without `via` points)".to_string()
                } else {
                    " (its junctions are at the same place)".to_string()
                })
            } else {
                chain.windows(2).enumerate().find_map(|(k, w)| {
                    (crate::geom::dist(w[0], w[1]) < 0.01)
                        .then(|| format!(" (shape points {k} and {} coincide)", k + 1))
                })
            };
            if let Some(detail) = detail {
                diags.push(self.diag(
                    loc,
                    ErrorKind::ZeroLengthRoad {
                        road: r.id.clone(),
                        detail,
                    },
                ));
            }
        }
    }

    /// Every junction has at least two road ends and at most `MAX_ARMS`.
    fn check_road_ends(&self, ends: &[usize], diags: &mut Vec<Diagnostic>) {
        for (j, &n) in ends.iter().enumerate() {
            if n < 2 {
                diags.push(self.diag(
                    self.junction_loc(j),
                    ErrorKind::TooFewRoads {
                        junction: self.junctions[j].id.clone(),
                        roads: n,
                    },
                ));
            } else if n > crate::build::MAX_ARMS {
                diags.push(self.diag(
                    self.junction_loc(j),
                    ErrorKind::TooManyRoads {
                        junction: self.junctions[j].id.clone(),
                        roads: n,
                        max: crate::build::MAX_ARMS,
                    },
                ));
            }
        }
    }

    /// The props' ranges.
    fn check_props(&self, diags: &mut Vec<Diagnostic>) {
        for (i, p) in self.props.iter().enumerate() {
            let what = format!("prop #{i}");
            let loc = self.prop_loc(i);
            for v in p.center {
                self.check_range(&what, "center", v, -COORD_MAX, COORD_MAX, loc, diags);
            }
            self.check_range(&what, "yaw_deg", p.yaw_deg, -3600.0, 3600.0, loc, diags);
            for v in p.size {
                self.check_range(&what, "size", v, 0.05, 1000.0, loc, diags);
            }
            self.check_range(&what, "height", p.height, 0.05, 500.0, loc, diags);
        }
    }

    /// A `[track]`'s own ranges, and no junctions or roads beside it.
    fn check_track(&self, t: &TrackDef, diags: &mut Vec<Diagnostic>) {
        let loc = self.track_loc();
        if !self.junctions.is_empty() || !self.roads.is_empty() {
            diags.push(self.diag(
                loc,
                ErrorKind::Track(format!(
                    "a layout with a [track] has no junctions or roads (found {} junctions, {} roads)",
                    self.junctions.len(),
                    self.roads.len()
                )),
            ));
        }
        if self.scenery.is_some() {
            diags.push(self.diag(
                loc,
                ErrorKind::Track(
                    "[scenery] places buildings along streets; a track takes hand-placed [[props]] only"
                        .to_string(),
                ),
            ));
        }
        if t.points.len() < 3 {
            diags.push(self.diag(
                loc,
                ErrorKind::Track(format!(
                    "`points` needs at least 3 control points, found {}",
                    t.points.len()
                )),
            ));
        }
        for p in &t.points {
            for v in p {
                self.check_range("track", "points", *v, -COORD_MAX, COORD_MAX, loc, diags);
            }
        }
        self.check_range("track", "width", t.width, 4.0, 40.0, loc, diags);
        let lo = 0.5 * t.width + 1.0;
        if t.width.is_finite() {
            self.check_range(
                "track",
                "min_curve_radius",
                t.min_curve_radius,
                lo,
                10_000.0,
                loc,
                diags,
            );
        }
    }

    fn check_lane_width(&self, what: &str, w: f64, loc: Option<Loc>, diags: &mut Vec<Diagnostic>) {
        let (min, max) = LANE_WIDTH_RANGE;
        if !(w >= min && w <= max) {
            diags.push(self.diag(
                loc,
                ErrorKind::LaneWidth {
                    what: what.to_string(),
                    width: w,
                    min,
                    max,
                },
            ));
        }
    }

    fn check_lanes(&self, what: &str, n: u8, loc: Option<Loc>, diags: &mut Vec<Diagnostic>) {
        let (min, max) = LANES_RANGE;
        if n < min || n > max {
            diags.push(self.diag(
                loc,
                ErrorKind::OutOfRange {
                    what: what.to_string(),
                    field: "lanes",
                    value: n as f64,
                    expected: format!("{min} to {max} lanes per direction"),
                },
            ));
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn check_range(
        &self,
        what: &str,
        field: &'static str,
        v: f64,
        min: f64,
        max: f64,
        loc: Option<Loc>,
        diags: &mut Vec<Diagnostic>,
    ) {
        if !(v >= min && v <= max) {
            diags.push(self.diag(
                loc,
                ErrorKind::OutOfRange {
                    what: what.to_string(),
                    field,
                    value: v,
                    expected: if v.is_finite() {
                        format!("{min} to {max}")
                    } else {
                        "a finite number".to_string()
                    },
                },
            ));
        }
    }

    /// The layout as TOML text (a header comment, then the fields), ready to [`parse`] back.
    pub fn to_toml(&self) -> String {
        let body =
            toml::to_string(self).unwrap_or_else(|e| format!("# serialisation failed: {e}\n"));
        format!(
            "# ocirl town layout (format {FORMAT}); fields are documented in towns/README.md.\n{body}"
        )
    }
}

// ---- Parsing with positions -------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLayout {
    format: u32,
    name: String,
    #[serde(default)]
    defaults: Option<RawDefaults>,
    #[serde(default)]
    junctions: Vec<Spanned<RawJunction>>,
    #[serde(default)]
    roads: Vec<Spanned<RawRoad>>,
    #[serde(default)]
    track: Option<Spanned<TrackDef>>,
    #[serde(default)]
    scenery: Option<Scenery>,
    #[serde(default)]
    props: Vec<Spanned<PropDef>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDefaults {
    lane_width: Option<Spanned<f64>>,
    lanes: Option<Spanned<u8>>,
    sidewalk_width: Option<Spanned<f64>>,
    curve_radius: Option<Spanned<f64>>,
    corner_radius: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJunction {
    id: String,
    pos: Vec2,
    #[serde(default)]
    corner_radius: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRoad {
    id: String,
    from: Spanned<String>,
    to: Spanned<String>,
    #[serde(default)]
    via: Vec<Vec2>,
    #[serde(default)]
    lanes: Option<u8>,
    #[serde(default)]
    lane_width: Option<Spanned<f64>>,
    #[serde(default)]
    sidewalk_width: Option<f64>,
    #[serde(default)]
    curve_radius: Option<f64>,
}

/// Parses layout text. `source_name` (usually the file path) names the source in errors.
/// Checks the schema and everything that needs no geometry ([`Layout::check`]); geometry is
/// checked by [`crate::Town::from_layout`].
pub fn parse(text: &str, source_name: &str) -> Result<Layout, LayoutError> {
    let raw: RawLayout = toml::from_str(text).map_err(|e| LayoutError {
        diagnostics: vec![Diagnostic {
            source_name: source_name.to_string(),
            loc: e.span().map(|s| Loc::of_offset(text, s.start)),
            kind: ErrorKind::Syntax(e.message().trim().to_string()),
        }],
    })?;
    let loc = |span: std::ops::Range<usize>| Loc::of_offset(text, span.start);
    let mut locs = Locs {
        source: source_name.to_string(),
        ..Locs::default()
    };
    let mut defaults = Defaults::default();
    if let Some(d) = raw.defaults {
        let mut take = |name: &'static str, v: Option<Spanned<f64>>, out: &mut f64| {
            if let Some(v) = v {
                locs.default_fields.push((name, loc(v.span())));
                *out = v.into_inner();
            }
        };
        take("lane_width", d.lane_width, &mut defaults.lane_width);
        take(
            "sidewalk_width",
            d.sidewalk_width,
            &mut defaults.sidewalk_width,
        );
        take("curve_radius", d.curve_radius, &mut defaults.curve_radius);
        take(
            "corner_radius",
            d.corner_radius,
            &mut defaults.corner_radius,
        );
        if let Some(n) = d.lanes {
            locs.default_fields.push(("lanes", loc(n.span())));
            defaults.lanes = n.into_inner();
        }
    }
    let junctions = raw
        .junctions
        .into_iter()
        .map(|j| {
            locs.junctions.push(loc(j.span()));
            let j = j.into_inner();
            JunctionDef {
                id: j.id,
                pos: j.pos,
                corner_radius: j.corner_radius,
            }
        })
        .collect();
    let roads = raw
        .roads
        .into_iter()
        .map(|r| {
            let whole = loc(r.span());
            let r = r.into_inner();
            locs.roads.push(RoadLocs {
                whole,
                from: loc(r.from.span()),
                to: loc(r.to.span()),
                lane_width: r.lane_width.as_ref().map(|w| loc(w.span())),
            });
            RoadDef {
                id: r.id,
                from: r.from.into_inner(),
                to: r.to.into_inner(),
                via: r.via,
                lanes: r.lanes,
                lane_width: r.lane_width.map(Spanned::into_inner),
                sidewalk_width: r.sidewalk_width,
                curve_radius: r.curve_radius,
            }
        })
        .collect();
    let props = raw
        .props
        .into_iter()
        .map(|p| {
            locs.props.push(loc(p.span()));
            p.into_inner()
        })
        .collect();
    let track = raw.track.map(|t| {
        locs.track = Some(loc(t.span()));
        t.into_inner()
    });
    let layout = Layout {
        format: raw.format,
        name: raw.name,
        defaults,
        junctions,
        roads,
        track,
        scenery: raw.scenery,
        props,
        locs,
    };
    layout.check()?;
    Ok(layout)
}

/// Reads and [`parse`]s a layout file.
pub fn load(path: &Path) -> Result<Layout, TownError> {
    let text = std::fs::read_to_string(path).map_err(|source| TownError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(parse(&text, &path.display().to_string())?)
}
