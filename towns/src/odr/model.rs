//! The parts of an OpenDRIVE file the importer uses, read from the element tree with every
//! number checked (present, finite, in a sane range) and every position kept for errors.

use super::Ctx;
use super::xml::Elem;

/// Largest coordinate or length accepted, metres: a town is kilometres across; beyond this
/// a value is a mistake (and would overflow the geometry).
pub(crate) const MAX_COORD: f64 = 1.0e6;
/// Longest road accepted, metres.
pub(crate) const MAX_LENGTH: f64 = 1.0e5;
/// Largest magnitude of a polynomial coefficient or curvature.
pub(crate) const MAX_COEF: f64 = 1.0e4;

/// `a + b ds + c ds^2 + d ds^3` from `s` on.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Poly {
    pub(crate) s: f64,
    pub(crate) a: f64,
    pub(crate) b: f64,
    pub(crate) c: f64,
    pub(crate) d: f64,
}

impl Poly {
    pub(crate) fn at(&self, s: f64) -> f64 {
        let ds = s - self.s;
        self.a + ds * (self.b + ds * (self.c + ds * self.d))
    }
}

/// The value at `s` of a piecewise polynomial (records sorted by `s`; 0 before the first).
pub(crate) fn piecewise(records: &[Poly], s: f64) -> f64 {
    let k = records.partition_point(|p| p.s <= s + 1e-9);
    if k == 0 {
        return 0.0;
    }
    records[k - 1].at(s)
}

/// A plan view geometry's shape.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Shape {
    Line,
    Arc {
        curvature: f64,
    },
    Spiral {
        start: f64,
        end: f64,
    },
    Poly3 {
        a: f64,
        b: f64,
        c: f64,
        d: f64,
    },
    ParamPoly3 {
        u: [f64; 4],
        v: [f64; 4],
        normalized: bool,
    },
}

/// One `<geometry>` record of a road's plan view.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Geometry {
    pub(crate) s: f64,
    pub(crate) x: f64,
    pub(crate) y: f64,
    pub(crate) hdg: f64,
    pub(crate) length: f64,
    pub(crate) shape: Shape,
    pub(crate) pos: usize,
}

/// What a road link points at.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Target {
    Road { id: String, at_start: bool },
    Junction(String),
}

/// A road's predecessor or successor.
#[derive(Clone, Debug)]
pub(crate) struct Link {
    pub(crate) target: Target,
    pub(crate) pos: usize,
}

/// What a lane is for the importer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum LaneUse {
    /// Driving, entry, exit, ramps, bidirectional: a lane of the lane graph.
    Driving,
    /// A sidewalk.
    Sidewalk,
    /// Anything else (shoulder, border, parking, median, biking, curb, none, ...): off-road.
    Other,
}

/// One `<lane>` of a lane section (not the centre lane).
#[derive(Clone, Debug)]
pub(crate) struct LaneDef {
    pub(crate) id: i32,
    pub(crate) usage: LaneUse,
    pub(crate) widths: Vec<Poly>,
    pub(crate) pred: Option<i32>,
    pub(crate) succ: Option<i32>,
    pub(crate) pos: usize,
}

/// A `<laneSection>`: lanes sorted from the left outermost to the right outermost.
#[derive(Clone, Debug)]
pub(crate) struct Section {
    pub(crate) s: f64,
    /// Left lanes (id > 0), by id ascending (centre outwards).
    pub(crate) left: Vec<LaneDef>,
    /// Right lanes (id < 0), by id descending (centre outwards).
    pub(crate) right: Vec<LaneDef>,
    pub(crate) pos: usize,
}

impl Section {
    pub(crate) fn lane(&self, id: i32) -> Option<&LaneDef> {
        if id > 0 {
            self.left.iter().find(|l| l.id == id)
        } else {
            self.right.iter().find(|l| l.id == id)
        }
    }
}

/// One `<road>`.
#[derive(Clone, Debug)]
pub(crate) struct Road {
    pub(crate) id: String,
    pub(crate) length: f64,
    /// The junction it belongs to (a connecting road), or `None` (`junction="-1"`).
    pub(crate) junction: Option<String>,
    pub(crate) pred: Option<Link>,
    pub(crate) succ: Option<Link>,
    pub(crate) geometry: Vec<Geometry>,
    pub(crate) offsets: Vec<Poly>,
    pub(crate) sections: Vec<Section>,
    pub(crate) pos: usize,
}

/// One `<connection>` of a junction: the roads it names, which end of the connecting road
/// touches the incoming road, and its lane links (incoming lane -> connecting lane).
#[derive(Clone, Debug)]
pub(crate) struct Connection {
    pub(crate) incoming: String,
    pub(crate) connecting: String,
    pub(crate) at_start: bool,
    pub(crate) lane_links: Vec<(i32, i32)>,
    pub(crate) pos: usize,
}

/// One `<junction>`.
#[derive(Clone, Debug)]
pub(crate) struct Junction {
    pub(crate) id: String,
    pub(crate) connections: Vec<Connection>,
    pub(crate) pos: usize,
}

/// The file: its name, roads and junctions in document order.
#[derive(Clone, Debug)]
pub(crate) struct Model {
    pub(crate) name: String,
    pub(crate) roads: Vec<Road>,
    pub(crate) junctions: Vec<Junction>,
}

impl Ctx<'_> {
    fn req_str<'e>(&mut self, e: &'e Elem, key: &str) -> Option<&'e str> {
        match e.attr(key) {
            Some(a) => Some(a.value.as_str()),
            None => {
                self.err(e.pos, format!("<{}> has no `{key}` attribute", e.name));
                None
            }
        }
    }

    /// A required number in `[-limit, limit]`.
    fn num(&mut self, e: &Elem, key: &str, limit: f64) -> Option<f64> {
        let a = match e.attr(key) {
            Some(a) => a,
            None => {
                self.err(e.pos, format!("<{}> has no `{key}` attribute", e.name));
                return None;
            }
        };
        match a.value.trim().parse::<f64>() {
            Ok(v) if !v.is_finite() => {
                self.err(
                    a.pos,
                    format!("<{}> `{key}` = {} is not a finite number", e.name, a.value),
                );
                None
            }
            Ok(v) if v.abs() > limit => {
                self.err(
                    a.pos,
                    format!(
                        "<{}> `{key}` = {} is out of range (|value| <= {limit:e})",
                        e.name, a.value
                    ),
                );
                None
            }
            Ok(v) => Some(v),
            Err(_) => {
                self.err(
                    a.pos,
                    format!("<{}> `{key}` = `{}` is not a number", e.name, a.value),
                );
                None
            }
        }
    }

    fn int(&mut self, e: &Elem, key: &str) -> Option<i32> {
        let a = match e.attr(key) {
            Some(a) => a,
            None => {
                self.err(e.pos, format!("<{}> has no `{key}` attribute", e.name));
                return None;
            }
        };
        match a.value.trim().parse::<i32>() {
            Ok(v) if v.abs() <= 1000 => Some(v),
            _ => {
                self.err(
                    a.pos,
                    format!(
                        "<{}> `{key}` = `{}` is not a lane id (an integer, |id| <= 1000)",
                        e.name, a.value
                    ),
                );
                None
            }
        }
    }

    fn poly(&mut self, e: &Elem, s_key: &str) -> Option<Poly> {
        let s = self.num(e, s_key, MAX_LENGTH);
        let a = self.num(e, "a", MAX_COEF);
        let b = self.num(e, "b", MAX_COEF);
        let c = self.num(e, "c", MAX_COEF);
        let d = self.num(e, "d", MAX_COEF);
        if let Some(s) = s
            && s < 0.0
        {
            self.err(e.pos, format!("<{}> `{s_key}` = {s} is negative", e.name));
            return None;
        }
        Some(Poly {
            s: s?,
            a: a?,
            b: b?,
            c: c?,
            d: d?,
        })
    }

    fn link(&mut self, e: &Elem) -> Option<Link> {
        let kind = self.req_str(e, "elementType")?;
        let id = self.req_str(e, "elementId")?.to_string();
        let target = match kind {
            "road" => {
                let at_start = match e.attr("contactPoint").map(|a| a.value.as_str()) {
                    Some("start") => true,
                    Some("end") => false,
                    Some(other) => {
                        let pos = e.attr("contactPoint").map_or(e.pos, |a| a.pos);
                        self.err(
                            pos,
                            format!(
                                "<{}> contactPoint `{other}` is not `start` or `end`",
                                e.name
                            ),
                        );
                        return None;
                    }
                    None => {
                        self.err(
                            e.pos,
                            format!(
                                "<{}> to road `{id}` has no `contactPoint` attribute",
                                e.name
                            ),
                        );
                        return None;
                    }
                };
                Target::Road { id, at_start }
            }
            "junction" => Target::Junction(id),
            other => {
                let pos = e.attr("elementType").map_or(e.pos, |a| a.pos);
                self.err(
                    pos,
                    format!(
                        "<{}> elementType `{other}` is not `road` or `junction`",
                        e.name
                    ),
                );
                return None;
            }
        };
        Some(Link { target, pos: e.pos })
    }

    fn geometry(&mut self, g: &Elem, road_length: f64) -> Option<Geometry> {
        let s = self.num(g, "s", MAX_LENGTH);
        let x = self.num(g, "x", MAX_COORD);
        let y = self.num(g, "y", MAX_COORD);
        let hdg = self.num(g, "hdg", 1.0e3);
        let length = self.num(g, "length", MAX_LENGTH);
        let (s, x, y, hdg, length) = (s?, x?, y?, hdg?, length?);
        if length <= 1e-9 {
            self.err(
                g.pos,
                format!("<geometry> has zero length (length = {length})"),
            );
            return None;
        }
        if s < -1e-6 || s > road_length + 1e-3 {
            self.err(
                g.pos,
                format!("<geometry> s = {s} is outside the road (length {road_length})"),
            );
            return None;
        }
        let kinds: Vec<&Elem> = g.children.iter().collect();
        let Some(k) = kinds.first() else {
            self.err(
                g.pos,
                "<geometry> has no shape (line, arc, spiral, poly3 or paramPoly3)".into(),
            );
            return None;
        };
        let shape = match k.name.as_str() {
            "line" => Shape::Line,
            "arc" => Shape::Arc {
                curvature: self.num(k, "curvature", MAX_COEF)?,
            },
            "spiral" => {
                let start = self.num(k, "curvStart", MAX_COEF);
                let end = self.num(k, "curvEnd", MAX_COEF);
                Shape::Spiral {
                    start: start?,
                    end: end?,
                }
            }
            "poly3" => {
                let a = self.num(k, "a", MAX_COEF);
                let b = self.num(k, "b", MAX_COEF);
                let c = self.num(k, "c", MAX_COEF);
                let d = self.num(k, "d", MAX_COEF);
                Shape::Poly3 {
                    a: a?,
                    b: b?,
                    c: c?,
                    d: d?,
                }
            }
            "paramPoly3" => {
                let mut u = [0.0; 4];
                let mut v = [0.0; 4];
                let mut ok = true;
                for (i, n) in ["a", "b", "c", "d"].iter().enumerate() {
                    match self.num(k, &format!("{n}U"), MAX_COORD) {
                        Some(x) => u[i] = x,
                        None => ok = false,
                    }
                    match self.num(k, &format!("{n}V"), MAX_COORD) {
                        Some(x) => v[i] = x,
                        None => ok = false,
                    }
                }
                let normalized = match k.attr("pRange").map(|a| a.value.as_str()) {
                    None | Some("normalized") => true,
                    Some("arcLength") => false,
                    Some(other) => {
                        let pos = k.attr("pRange").map_or(k.pos, |a| a.pos);
                        self.err(
                            pos,
                            format!(
                                "<paramPoly3> pRange `{other}` is not `normalized` or `arcLength`"
                            ),
                        );
                        return None;
                    }
                };
                if !ok {
                    return None;
                }
                Shape::ParamPoly3 { u, v, normalized }
            }
            other => {
                self.err(
                    k.pos,
                    format!(
                        "<geometry> shape <{other}> is not line, arc, spiral, poly3 or paramPoly3"
                    ),
                );
                return None;
            }
        };
        Some(Geometry {
            s,
            x,
            y,
            hdg,
            length,
            shape,
            pos: g.pos,
        })
    }

    fn lane(&mut self, l: &Elem, left: bool) -> Option<LaneDef> {
        let id = self.int(l, "id")?;
        if (left && id <= 0) || (!left && id >= 0) {
            self.err(
                l.pos,
                format!(
                    "lane id {id} on the {} side (left lanes have ids > 0, right lanes < 0)",
                    if left { "left" } else { "right" }
                ),
            );
            return None;
        }
        let kind = self.req_str(l, "type")?;
        let usage = match kind {
            "driving" | "entry" | "exit" | "onRamp" | "offRamp" | "connectingRamp"
            | "bidirectional" => LaneUse::Driving,
            "sidewalk" => LaneUse::Sidewalk,
            _ => LaneUse::Other,
        };
        let mut widths = Vec::new();
        for w in l.all("width") {
            widths.push(self.poly(w, "sOffset")?);
        }
        if widths.is_empty() {
            if l.first("border").is_some() {
                self.err(
                    l.pos,
                    format!("lane {id}: <border> lane outlines are not supported (use <width>)"),
                );
            } else {
                self.err(l.pos, format!("lane {id} has no <width>"));
            }
            return None;
        }
        widths.sort_by(|a, b| a.s.total_cmp(&b.s));
        let mut pred = None;
        let mut succ = None;
        if let Some(link) = l.first("link") {
            if let Some(p) = link.first("predecessor") {
                pred = Some(self.int(p, "id")?);
            }
            if let Some(s) = link.first("successor") {
                succ = Some(self.int(s, "id")?);
            }
        }
        Some(LaneDef {
            id,
            usage,
            widths,
            pred,
            succ,
            pos: l.pos,
        })
    }

    fn road(&mut self, r: &Elem) -> Option<Road> {
        let id = self.req_str(r, "id")?.to_string();
        let length = self.num(r, "length", MAX_LENGTH)?;
        if length <= 1e-6 {
            self.err(r.pos, format!("road `{id}` has zero length"));
            return None;
        }
        let junction = match self.req_str(r, "junction")? {
            "-1" => None,
            j => Some(j.to_string()),
        };
        let mut pred = None;
        let mut succ = None;
        if let Some(link) = r.first("link") {
            if let Some(p) = link.first("predecessor") {
                pred = Some(self.link(p)?);
            }
            if let Some(s) = link.first("successor") {
                succ = Some(self.link(s)?);
            }
        }
        let Some(pv) = r.first("planView") else {
            self.err(r.pos, format!("road `{id}` has no <planView>"));
            return None;
        };
        let mut geometry = Vec::new();
        for g in pv.all("geometry") {
            geometry.push(self.geometry(g, length)?);
        }
        if geometry.is_empty() {
            self.err(pv.pos, format!("road `{id}`: <planView> has no <geometry>"));
            return None;
        }
        geometry.sort_by(|a, b| a.s.total_cmp(&b.s));
        let Some(lanes) = r.first("lanes") else {
            self.err(r.pos, format!("road `{id}` has no <lanes>"));
            return None;
        };
        let mut offsets = Vec::new();
        for o in lanes.all("laneOffset") {
            offsets.push(self.poly(o, "s")?);
        }
        offsets.sort_by(|a, b| a.s.total_cmp(&b.s));
        let mut sections = Vec::new();
        for sec in lanes.all("laneSection") {
            let s = self.num(sec, "s", MAX_LENGTH)?;
            let mut left = Vec::new();
            let mut right = Vec::new();
            if let Some(side) = sec.first("left") {
                for l in side.all("lane") {
                    left.push(self.lane(l, true)?);
                }
            }
            if let Some(side) = sec.first("right") {
                for l in side.all("lane") {
                    right.push(self.lane(l, false)?);
                }
            }
            left.sort_by_key(|l| l.id);
            right.sort_by_key(|l| -l.id);
            for (side, lanes) in [("left", &left), ("right", &right)] {
                for (k, l) in lanes.iter().enumerate() {
                    if l.id.unsigned_abs() as usize != k + 1 {
                        self.err(
                            l.pos,
                            format!(
                                "road `{id}`: the {side} lanes' ids are not 1, 2, ... without gaps or repeats"
                            ),
                        );
                        return None;
                    }
                }
            }
            if s < -1e-6 || s > length + 1e-3 {
                self.err(
                    sec.pos,
                    format!(
                        "road `{id}`: <laneSection> s = {s} is outside the road (length {length})"
                    ),
                );
                return None;
            }
            sections.push(Section {
                s: s.max(0.0),
                left,
                right,
                pos: sec.pos,
            });
        }
        if sections.is_empty() {
            self.err(lanes.pos, format!("road `{id}` has no <laneSection>"));
            return None;
        }
        sections.sort_by(|a, b| a.s.total_cmp(&b.s));
        for w in sections.windows(2) {
            if w[1].s - w[0].s < 1e-6 {
                let (s, pos) = (w[1].s, w[1].pos);
                self.err(
                    pos,
                    format!("road `{id}`: two <laneSection>s start at s = {s}"),
                );
                return None;
            }
        }
        Some(Road {
            id,
            length,
            junction,
            pred,
            succ,
            geometry,
            offsets,
            sections,
            pos: r.pos,
        })
    }

    fn junction(&mut self, j: &Elem) -> Option<Junction> {
        let id = self.req_str(j, "id")?.to_string();
        let mut connections = Vec::new();
        for c in j.all("connection") {
            let incoming = self.req_str(c, "incomingRoad");
            let connecting = self.req_str(c, "connectingRoad");
            let at_start = match c.attr("contactPoint").map(|a| a.value.as_str()) {
                None | Some("start") => true,
                Some("end") => false,
                Some(other) => {
                    let pos = c.attr("contactPoint").map_or(c.pos, |a| a.pos);
                    self.err(
                        pos,
                        format!("<connection> contactPoint `{other}` is not `start` or `end`"),
                    );
                    continue;
                }
            };
            let mut lane_links = Vec::new();
            for l in c.all("laneLink") {
                let from = self.int(l, "from");
                let to = self.int(l, "to");
                if let (Some(f), Some(t)) = (from, to) {
                    lane_links.push((f, t));
                }
            }
            if let (Some(i), Some(k)) = (incoming, connecting) {
                connections.push(Connection {
                    incoming: i.to_string(),
                    connecting: k.to_string(),
                    at_start,
                    lane_links,
                    pos: c.pos,
                });
            }
        }
        Some(Junction {
            id,
            connections,
            pos: j.pos,
        })
    }

    /// Reads the whole file's model; problems go to the context's diagnostics.
    pub(crate) fn model(&mut self, root: &Elem, fallback_name: &str) -> Option<Model> {
        if root.name != "OpenDRIVE" {
            self.err(
                root.pos,
                format!("the root element is <{}>, not <OpenDRIVE>", root.name),
            );
            return None;
        }
        let name = root
            .first("header")
            .and_then(|h| h.attr("name"))
            .map(|a| a.value.trim().to_string())
            .filter(|n| !n.is_empty())
            .unwrap_or_else(|| fallback_name.to_string());
        let mut roads = Vec::new();
        for r in root.all("road") {
            if let Some(road) = self.road(r) {
                roads.push(road);
            }
        }
        let mut junctions = Vec::new();
        for j in root.all("junction") {
            if let Some(jn) = self.junction(j) {
                junctions.push(jn);
            }
        }
        if roads.is_empty() && self.ok() {
            self.err(root.pos, "the file has no <road>".into());
        }
        Some(Model {
            name,
            roads,
            junctions,
        })
    }
}
