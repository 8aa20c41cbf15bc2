//! OpenDRIVE model -> [`Town`]: sampling every road, lane pieces and their links, road lanes
//! (driving lanes of ordinary roads chained junction to junction), roads, junction
//! connections, junction outlines, curbs, sidewalks and the area cells.

use std::collections::{BTreeMap, HashMap};

use super::Ctx;
use super::geometry::{Pose, RefLine};
use super::model::{LaneUse, Model, Shape, Target, piecewise};
use crate::build::{Parts, push_line};
use crate::geom::{self, Polyline, Segment, dist, heading_of, normalize, sub, wrap_angle};
use crate::town::{Cell, CellTag, Junction, Lane, LaneKind, Road, Town, Turn};
use crate::{JunctionId, LaneId, RoadId, Vec2};

/// Longest sample spacing along a road, metres.
const MAX_STEP: f64 = 2.0;
/// Largest heading change between samples on curves, radians (2 degrees).
const MAX_TURN: f64 = 2.0 * std::f64::consts::PI / 180.0;
/// Most samples of one geometry record.
const MAX_SAMPLES: usize = 2000;
/// Widest lane accepted (wider evaluated widths are clamped), metres.
const MAX_WIDTH: f64 = 100.0;

/// One lane section of one road, sampled.
struct SecGeo {
    poses: Vec<Pose>,
    /// The lane offset line's `t` at each sample.
    offset: Vec<f64>,
    /// Lane id -> (inner t, outer t) at each sample.
    bounds: BTreeMap<i32, (Vec<f64>, Vec<f64>)>,
}

impl SecGeo {
    fn line(&self, t: &[f64]) -> Vec<Vec2> {
        self.poses.iter().zip(t).map(|(p, &t)| p.at_t(t)).collect()
    }
}

/// A driving lane of one lane section: the unit the lane graph is built from.
struct Piece {
    road: usize,
    sec: usize,
    id: i32,
    /// Centre and right edge in driving direction.
    center: Vec<Vec2>,
    right: Vec<Vec2>,
    /// Inner and outer edges in the section's `s` order (for area cells).
    inner: Vec<Vec2>,
    outer: Vec<Vec2>,
    /// Mean width, metres.
    width: f64,
}

impl Piece {
    /// Right lanes (id < 0) drive along `s`, left lanes against it (right-hand traffic).
    fn plus(&self) -> bool {
        self.id < 0
    }
    fn length(&self) -> f64 {
        self.center.windows(2).map(|w| dist(w[0], w[1])).sum()
    }
}

/// A chain of pieces driven one after another: a road lane or a junction connection.
struct Chain {
    pieces: Vec<usize>,
}

/// A road end at a junction.
#[derive(Clone, Copy)]
struct Arm {
    group: usize,
    at_start: bool,
    mouth: Vec2,
    /// Unit vector out of the junction along the road.
    u: Vec2,
    /// Drivable edge points at the mouth, right and left looking out of the junction.
    ra: Vec2,
    la: Vec2,
}

/// A junction connection as the junction outline needs it: junction, the arm it comes from
/// and the arm it goes to (road group, at the road's start), its right edge.
type ConnInfo = (usize, (usize, bool), (usize, bool), Vec<Vec2>);

/// An ocirl road: the lane chains over one sequence of OpenDRIVE roads.
struct Group {
    seq: Vec<usize>,
    forward: Vec<usize>,
    backward: Vec<usize>,
    /// Whether each road of `seq` is traversed along `s` when driving forward.
    plus: Vec<bool>,
}

/// The piece of each (road, lane section, lane id).
type PieceIndex = HashMap<(usize, usize, i32), usize>;

/// Road and junction indexes by id.
struct Ids<'m> {
    road: HashMap<&'m str, usize>,
    junction: HashMap<&'m str, usize>,
}

/// The driving lane pieces and their links in driving direction: the lane graph before its
/// pieces are chained into lanes.
struct Graph<'m> {
    m: &'m Model,
    ids: Ids<'m>,
    pieces: Vec<Piece>,
    succ: Vec<Vec<usize>>,
    pred: Vec<Vec<usize>>,
}

impl Graph<'_> {
    /// Whether piece `p` lies on a junction's connecting road.
    fn in_junction(&self, p: usize) -> bool {
        self.m.roads[self.pieces[p].road].junction.is_some()
    }

    /// The junction piece `p` lies in, if any.
    fn junction_of(&self, p: usize) -> Option<usize> {
        self.m.roads[self.pieces[p].road]
            .junction
            .as_ref()
            .and_then(|j| self.ids.junction.get(j.as_str()).copied())
    }

    /// Whether `q` is driven right after `p` in the same lane: `p`'s only successor, `q`'s
    /// only predecessor, both inside the same junction or both outside any.
    fn continues(&self, p: usize, q: usize) -> bool {
        self.succ[p] == [q] && self.pred[q] == [p] && self.junction_of(p) == self.junction_of(q)
    }
}

/// The pieces chained into lanes.
struct Chains {
    chains: Vec<Chain>,
    /// The chain of each piece.
    chain_of: Vec<usize>,
}

/// The town's lane ids: road lanes by road (forward, then backward), then the connections.
struct LaneNumbers {
    /// The lane id of each chain.
    of_chain: Vec<u32>,
    /// The connection chains, by junction.
    conn_chains: Vec<usize>,
    /// How many lanes there are.
    count: u32,
}

/// The lines and area cells drawn so far, in the order the town stores them.
#[derive(Default)]
struct Drawn {
    road_edges: Vec<Segment>,
    lane_boundaries: Vec<Segment>,
    sidewalk_edges: Vec<Segment>,
    cells: Vec<Cell>,
}

/// Builds a town from a model, stage by stage: the ids, the sampled roads, the driving lane
/// pieces and their links, the lane chains, the roads (chains grouped by the OpenDRIVE roads
/// they drive), the lane ids, the road geometry, the lanes and junction connections, the
/// junction outlines, the area cells and painted lines, and the connectivity check. A stage
/// that finds problems records all of them in `ctx` and the build stops there (`None`).
pub(super) fn build(ctx: &mut Ctx<'_>, m: &Model) -> Option<Town> {
    let ids = index_ids(ctx, m)?;
    let geo = sample_roads(ctx, m)?;
    let (pieces, piece_of) = cut_pieces(m, &geo);
    let net = link_pieces(ctx, m, ids, pieces, &piece_of)?;
    check_no_splits(ctx, &net)?;
    let chains = chain_pieces(ctx, &net)?;
    let groups = group_roads(&net, &chains);
    let numbers = number_lanes(&net, &chains, &groups);
    let mut drawn = Drawn::default();
    let (roads, arms) = lay_roads(ctx, &net, &geo, &chains, &groups, &numbers, &mut drawn)?;
    let (lanes, conn_info) = make_lanes(ctx, &net, &chains, &groups, &numbers)?;
    let junctions = outline_junctions(m, &arms, &lanes, &conn_info, &mut drawn);
    tag_lane_cells(&net, &chains, &numbers, &mut drawn.cells);
    draw_sidewalks_and_lines(m, &geo, &mut drawn);
    check_connected(ctx, m, &groups, &roads, &lanes, &junctions)?;
    let drivable_length = drivable_length(&roads, &junctions);
    // OpenDRIVE objects are not read: the scenery is placed as for a layout with a default
    // `[scenery]` table (seed 0), so that imported towns have buildings, poles and a wall.
    let town = crate::build::assemble(Parts {
        name: m.name.clone(),
        layout: None,
        junctions,
        roads,
        lanes,
        road_edges: drawn.road_edges,
        lane_boundaries: drawn.lane_boundaries,
        sidewalk_edges: drawn.sidewalk_edges,
        cells: drawn.cells,
        drivable_length,
    });
    Some(crate::build::with_scenery(
        town,
        &crate::layout::Scenery::default(),
    ))
}

/// Indexes roads and junctions by id, and checks that ids are unique and that every link and
/// connection names a road or junction that exists: everything later looks them up.
fn index_ids<'m>(ctx: &mut Ctx<'_>, m: &'m Model) -> Option<Ids<'m>> {
    let mut road_idx: HashMap<&str, usize> = HashMap::new();
    for (i, r) in m.roads.iter().enumerate() {
        if road_idx.insert(r.id.as_str(), i).is_some() {
            ctx.err(r.pos, format!("duplicate road id `{}`", r.id));
        }
    }
    let mut junction_idx: HashMap<&str, usize> = HashMap::new();
    for (i, j) in m.junctions.iter().enumerate() {
        if junction_idx.insert(j.id.as_str(), i).is_some() {
            ctx.err(j.pos, format!("duplicate junction id `{}`", j.id));
        }
    }
    for r in &m.roads {
        if let Some(j) = &r.junction
            && !junction_idx.contains_key(j.as_str())
        {
            ctx.err(
                r.pos,
                format!(
                    "road `{}` belongs to junction `{j}`, which is not defined",
                    r.id
                ),
            );
        }
        for l in [&r.pred, &r.succ].into_iter().flatten() {
            match &l.target {
                Target::Road { id, .. } if !road_idx.contains_key(id.as_str()) => {
                    ctx.err(
                        l.pos,
                        format!("road `{}` links to unknown road `{id}`", r.id),
                    );
                }
                Target::Junction(j) if !junction_idx.contains_key(j.as_str()) => {
                    ctx.err(
                        l.pos,
                        format!("road `{}` links to unknown junction `{j}`", r.id),
                    );
                }
                _ => {}
            }
        }
    }
    for j in &m.junctions {
        for c in &j.connections {
            for id in [&c.incoming, &c.connecting] {
                if !road_idx.contains_key(id.as_str()) {
                    ctx.err(
                        c.pos,
                        format!("junction `{}`: connection names unknown road `{id}`", j.id),
                    );
                }
            }
        }
    }
    ctx.ok().then_some(Ids {
        road: road_idx,
        junction: junction_idx,
    })
}

/// Samples every road ([`sample_road`]); a lane section of zero length or a geometry that
/// evaluates to non-finite points is an error, since every later stage works on the samples.
fn sample_roads(ctx: &mut Ctx<'_>, m: &Model) -> Option<Vec<Vec<SecGeo>>> {
    let geo: Vec<Vec<SecGeo>> = m.roads.iter().map(sample_road).collect();
    for (r, secs) in m.roads.iter().zip(&geo) {
        for (k, sg) in secs.iter().enumerate() {
            if sg.poses.len() < 2 {
                ctx.err(
                    r.sections[k].pos,
                    format!("road `{}`: lane section {k} has zero length", r.id),
                );
            }
            let finite = sg
                .poses
                .iter()
                .all(|p| p.p[0].is_finite() && p.p[1].is_finite() && p.hdg.is_finite());
            if !finite {
                ctx.err(
                    r.geometry[0].pos,
                    format!(
                        "road `{}`: its geometry evaluates to non-finite points",
                        r.id
                    ),
                );
            }
        }
    }
    ctx.ok().then_some(geo)
}

/// The driving lanes of every lane section as pieces, in driving direction, and the piece of
/// each (road, section, lane id): the units the lane graph is built from.
fn cut_pieces(m: &Model, geo: &[Vec<SecGeo>]) -> (Vec<Piece>, PieceIndex) {
    let mut pieces: Vec<Piece> = Vec::new();
    let mut piece_of: PieceIndex = HashMap::new();
    for (ri, r) in m.roads.iter().enumerate() {
        for (k, sec) in r.sections.iter().enumerate() {
            let sg = &geo[ri][k];
            for l in sec.left.iter().chain(sec.right.iter()) {
                if l.usage != LaneUse::Driving {
                    continue;
                }
                let (ti, to) = &sg.bounds[&l.id];
                let tc: Vec<f64> = ti.iter().zip(to).map(|(a, b)| 0.5 * (a + b)).collect();
                let inner = sg.line(ti);
                let outer = sg.line(to);
                let mut center = sg.line(&tc);
                let width = ti.iter().zip(to).map(|(a, b)| (a - b).abs()).sum::<f64>()
                    / ti.len().max(1) as f64;
                // Driving along s, the right edge is the outer one for right lanes; for left
                // lanes (driven against s) it is the outer one too.
                let mut right = outer.clone();
                if l.id > 0 {
                    center.reverse();
                    right.reverse();
                }
                piece_of.insert((ri, k, l.id), pieces.len());
                pieces.push(Piece {
                    road: ri,
                    sec: k,
                    id: l.id,
                    center,
                    right,
                    inner,
                    outer,
                    width,
                });
            }
        }
    }
    (pieces, piece_of)
}

/// Links every piece to the pieces driven before and after it ([`neighbour`]); a broken link
/// is an error, since the chains follow these links.
fn link_pieces<'m>(
    ctx: &mut Ctx<'_>,
    m: &'m Model,
    ids: Ids<'m>,
    pieces: Vec<Piece>,
    piece_of: &PieceIndex,
) -> Option<Graph<'m>> {
    let np = pieces.len();
    let mut succ: Vec<Vec<usize>> = vec![Vec::new(); np];
    let mut pred: Vec<Vec<usize>> = vec![Vec::new(); np];
    for (p, piece) in pieces.iter().enumerate() {
        for ahead in [true, false] {
            if let Some(q) = neighbour(ctx, m, &ids.road, piece_of, piece, ahead) {
                let (a, b) = if ahead { (p, q) } else { (q, p) };
                succ[a].push(b);
                pred[b].push(a);
            }
        }
    }
    for v in succ.iter_mut().chain(pred.iter_mut()) {
        v.sort_unstable();
        v.dedup();
    }
    ctx.ok().then_some(Graph {
        m,
        ids,
        pieces,
        succ,
        pred,
    })
}

/// Outside junctions a lane must run on into exactly one lane: ocirl roads have no splits or
/// merges, so a lane that forks there is an error.
fn check_no_splits(ctx: &mut Ctx<'_>, net: &Graph<'_>) -> Option<()> {
    let (m, pieces) = (net.m, &net.pieces);
    for (p, piece) in pieces.iter().enumerate() {
        if !net.in_junction(p) {
            let outside_next: Vec<usize> = net.succ[p]
                .iter()
                .copied()
                .filter(|&q| !net.in_junction(q))
                .collect();
            let one_on = outside_next.len() == 1 && net.continues(p, outside_next[0]);
            if !outside_next.is_empty() && !one_on {
                let r = &m.roads[piece.road];
                ctx.err(
                    r.sections[piece.sec].pos,
                    format!(
                        "road `{}` lane {}: lanes split or merge outside a junction (not supported: put the split in a junction)",
                        r.id, piece.id
                    ),
                );
            }
        }
    }
    ctx.ok().then_some(())
}

/// Chains the pieces driven one after another: road lanes (outside junctions) and
/// connections (inside one junction). Pieces left over run in a loop with no start, which is
/// an error.
fn chain_pieces(ctx: &mut Ctx<'_>, net: &Graph<'_>) -> Option<Chains> {
    let np = net.pieces.len();
    let (succ, pred) = (&net.succ, &net.pred);
    let mut chain_of = vec![usize::MAX; np];
    let mut chains: Vec<Chain> = Vec::new();
    for p in 0..np {
        let starts = !(pred[p].len() == 1 && net.continues(pred[p][0], p));
        if !starts || chain_of[p] != usize::MAX {
            continue;
        }
        let c = chains.len();
        let mut v = vec![p];
        chain_of[p] = c;
        let mut cur = p;
        while succ[cur].len() == 1 && net.continues(cur, succ[cur][0]) {
            let q = succ[cur][0];
            if chain_of[q] != usize::MAX {
                break;
            }
            chain_of[q] = c;
            v.push(q);
            cur = q;
        }
        chains.push(Chain { pieces: v });
    }
    if let Some(p) = (0..np).find(|&p| chain_of[p] == usize::MAX) {
        let r = &net.m.roads[net.pieces[p].road];
        ctx.err(
            r.pos,
            format!(
                "road `{}` lane {}: its lanes run in a loop without a junction (not supported)",
                r.id, net.pieces[p].id
            ),
        );
        return None;
    }
    Some(Chains { chains, chain_of })
}

/// The ocirl roads: road-lane chains grouped by the sequence of OpenDRIVE roads they drive,
/// each direction's lanes sorted from the centre out, with the orientation of each road.
fn group_roads(net: &Graph<'_>, ch: &Chains) -> Vec<Group> {
    let (pieces, chains) = (&net.pieces, &ch.chains);
    let mut groups: BTreeMap<Vec<usize>, Group> = BTreeMap::new();
    for (c, ch) in chains.iter().enumerate() {
        if net.in_junction(ch.pieces[0]) {
            continue;
        }
        let mut seq: Vec<usize> = ch.pieces.iter().map(|&p| pieces[p].road).collect();
        seq.dedup();
        let mut rev = seq.clone();
        rev.reverse();
        // Forward drives the lower of the two orders of the roads; over one road (or a
        // palindrome), forward drives the first road along its `s` (its right lanes).
        let forward = seq < rev || (seq == rev && pieces[ch.pieces[0]].plus());
        let key = if seq <= rev { seq } else { rev };
        let g = groups.entry(key.clone()).or_insert_with(|| Group {
            seq: key,
            forward: Vec::new(),
            backward: Vec::new(),
            plus: Vec::new(),
        });
        if forward {
            g.forward.push(c);
        } else {
            g.backward.push(c);
        }
    }
    let mut groups: Vec<Group> = groups.into_values().collect();
    for g in &mut groups {
        let lane_rank = |c: &usize| pieces[chains[*c].pieces[0]].id.unsigned_abs();
        g.forward.sort_by_key(lane_rank);
        g.backward.sort_by_key(lane_rank);
        // Orientation of each road when driving forward.
        let (chain, flip) = match g.forward.first() {
            Some(&c) => (c, false),
            None => (g.backward[0], true),
        };
        let mut dir_of: HashMap<usize, bool> = HashMap::new();
        for &p in &chains[chain].pieces {
            dir_of
                .entry(pieces[p].road)
                .or_insert(pieces[p].plus() != flip);
        }
        g.plus = g
            .seq
            .iter()
            .map(|r| dir_of.get(r).copied().unwrap_or(true))
            .collect();
    }
    groups
}

/// Numbers the lanes: road lanes by road (forward, then backward), then the connections by
/// junction, so that lane ids follow the town's road order.
fn number_lanes(net: &Graph<'_>, ch: &Chains, groups: &[Group]) -> LaneNumbers {
    let chains = &ch.chains;
    let mut lane_of_chain = vec![u32::MAX; chains.len()];
    let mut next_id = 0u32;
    for g in groups {
        for &c in g.forward.iter().chain(g.backward.iter()) {
            lane_of_chain[c] = next_id;
            next_id += 1;
        }
    }
    let mut conn_chains: Vec<usize> = (0..chains.len())
        .filter(|&c| net.in_junction(chains[c].pieces[0]))
        .collect();
    conn_chains.sort_by_key(|&c| (net.junction_of(chains[c].pieces[0]), c));
    for &c in &conn_chains {
        lane_of_chain[c] = next_id;
        next_id += 1;
    }
    LaneNumbers {
        of_chain: lane_of_chain,
        conn_chains,
        count: next_id,
    }
}

/// A road group's centre line and its right and left curbs (the outer edges of its driving
/// lanes) in its forward direction, over all its OpenDRIVE roads and lane sections.
fn group_lines(m: &Model, geo: &[Vec<SecGeo>], g: &Group) -> (Polyline, Polyline, Polyline) {
    let mut center = Vec::new();
    let mut right_curb = Vec::new();
    let mut left_curb = Vec::new();
    for (&ri, &plus) in g.seq.iter().zip(&g.plus) {
        let mut c = Vec::new();
        let mut lo = Vec::new();
        let mut hi = Vec::new();
        for (k, sg) in geo[ri].iter().enumerate() {
            let sec = &m.roads[ri].sections[k];
            let driving: Vec<i32> = sec
                .left
                .iter()
                .chain(sec.right.iter())
                .filter(|l| l.usage == LaneUse::Driving)
                .map(|l| l.id)
                .collect();
            c.extend(sg.line(&sg.offset));
            let n = sg.poses.len();
            let ext = |f: fn(f64, f64) -> f64, init: f64| -> Vec<f64> {
                (0..n)
                    .map(|i| {
                        driving.iter().fold(init, |acc, id| {
                            let (a, b) = &sg.bounds[id];
                            f(f(acc, a[i]), b[i])
                        })
                    })
                    .collect()
            };
            if !driving.is_empty() {
                lo.extend(sg.line(&ext(f64::min, f64::INFINITY)));
                hi.extend(sg.line(&ext(f64::max, f64::NEG_INFINITY)));
            }
        }
        let (mut r_side, mut l_side) = if plus { (lo, hi) } else { (hi, lo) };
        if !plus {
            c.reverse();
            r_side.reverse();
            l_side.reverse();
        }
        center.extend(c);
        right_curb.extend(r_side);
        left_curb.extend(l_side);
    }
    (
        Polyline::new(center),
        Polyline::new(right_curb),
        Polyline::new(left_curb),
    )
}

/// The junction a road end leads to, directly or through a connecting road; none is an
/// error, since every ocirl road runs junction to junction.
fn end_junction(
    ctx: &mut Ctx<'_>,
    m: &Model,
    ids: &Ids<'_>,
    road: &super::model::Road,
    link: &Option<super::model::Link>,
    which: &str,
) -> Option<usize> {
    let j = link.as_ref().and_then(|l| match &l.target {
        Target::Junction(j) => ids.junction.get(j.as_str()).copied(),
        Target::Road { id, .. } => ids
            .road
            .get(id.as_str())
            .and_then(|&r| m.roads[r].junction.as_ref())
            .and_then(|j| ids.junction.get(j.as_str()).copied()),
    });
    if j.is_none() {
        ctx.err(
            road.pos,
            format!(
                "road `{}`: its {which} leads to no junction (a dead end, or a road link without lane links); every road must end in a junction",
                road.id
            ),
        );
    }
    j
}

/// The ocirl roads: each group's centre line, curbs (drawn as road edges), end junctions and
/// lane widths, and the arms (road ends) of each junction for its outline.
fn lay_roads(
    ctx: &mut Ctx<'_>,
    net: &Graph<'_>,
    geo: &[Vec<SecGeo>],
    ch: &Chains,
    groups: &[Group],
    numbers: &LaneNumbers,
    drawn: &mut Drawn,
) -> Option<(Vec<Road>, Vec<Vec<Arm>>)> {
    let (m, pieces, chains) = (net.m, &net.pieces, &ch.chains);
    let lane_of_chain = &numbers.of_chain;
    let mut roads: Vec<Road> = Vec::new();
    let mut arms: Vec<Vec<Arm>> = vec![Vec::new(); m.junctions.len()];
    for (gi, g) in groups.iter().enumerate() {
        let (center, right_curb, left_curb) = group_lines(m, geo, g);
        push_line(&mut drawn.road_edges, right_curb.points());
        push_line(&mut drawn.road_edges, left_curb.points());
        // Junctions at the two ends.
        let first = &m.roads[g.seq[0]];
        let last = &m.roads[*g.seq.last().unwrap_or(&g.seq[0])];
        let start_link = if g.plus[0] { &first.pred } else { &first.succ };
        let end_link = if *g.plus.last().unwrap_or(&true) {
            &last.succ
        } else {
            &last.pred
        };
        let from_side = if g.plus[0] { "start" } else { "end" };
        let to_side = if *g.plus.last().unwrap_or(&true) {
            "end"
        } else {
            "start"
        };
        let jf = end_junction(ctx, m, &net.ids, first, start_link, from_side);
        let jt = end_junction(ctx, m, &net.ids, last, end_link, to_side);
        let (Some(jf), Some(jt)) = (jf, jt) else {
            continue;
        };
        let pts = center.points();
        let n = pts.len();
        if n < 2 || right_curb.points().len() < 2 || left_curb.points().len() < 2 {
            ctx.err(first.pos, format!("road `{}` has no length", first.id));
            continue;
        }
        let rc = right_curb.points();
        let lc = left_curb.points();
        arms[jf].push(Arm {
            group: gi,
            at_start: true,
            mouth: pts[0],
            u: normalize(sub(pts[1], pts[0])),
            ra: rc[0],
            la: lc[0],
        });
        arms[jt].push(Arm {
            group: gi,
            at_start: false,
            mouth: pts[n - 1],
            u: normalize(sub(pts[n - 2], pts[n - 1])),
            ra: lc[lc.len() - 1],
            la: rc[rc.len() - 1],
        });
        let lanes_per_direction = g.forward.len().max(g.backward.len()).min(255) as u8;
        let all: Vec<usize> = g.forward.iter().chain(g.backward.iter()).copied().collect();
        let lane_width = all
            .iter()
            .map(|&c| chain_width(pieces, &chains[c]))
            .sum::<f64>()
            / all.len().max(1) as f64;
        let sidewalk_width = sidewalk_mean(m, geo, &g.seq);
        roads.push(Road {
            id: RoadId(roads.len() as u32),
            name: g
                .seq
                .iter()
                .map(|&r| m.roads[r].id.as_str())
                .collect::<Vec<_>>()
                .join("+"),
            from: Some(JunctionId(jf as u32)),
            to: Some(JunctionId(jt as u32)),
            lanes_per_direction,
            lane_width,
            sidewalk_width,
            length: center.length(),
            centerline: center,
            forward_lanes: g
                .forward
                .iter()
                .map(|&c| LaneId(lane_of_chain[c]))
                .collect(),
            backward_lanes: g
                .backward
                .iter()
                .map(|&c| LaneId(lane_of_chain[c]))
                .collect(),
        });
    }
    ctx.ok().then_some((roads, arms))
}

/// The lanes: every road lane, then every junction connection joined to the road lanes it
/// comes from and goes to, with what the junction outline needs of each connection. A
/// connection that is not fed by exactly one lane and feeds exactly one is an error.
fn make_lanes(
    ctx: &mut Ctx<'_>,
    net: &Graph<'_>,
    ch: &Chains,
    groups: &[Group],
    numbers: &LaneNumbers,
) -> Option<(Vec<Lane>, Vec<ConnInfo>)> {
    let (m, pieces, chains) = (net.m, &net.pieces, &ch.chains);
    let lane_of_chain = &numbers.of_chain;
    let mut lanes: Vec<Lane> = Vec::with_capacity(numbers.count as usize);
    for (ri, g) in groups.iter().enumerate() {
        for (forward, list) in [(true, &g.forward), (false, &g.backward)] {
            for (index, &c) in list.iter().enumerate() {
                lanes.push(Lane {
                    id: LaneId(lane_of_chain[c]),
                    kind: LaneKind::Road {
                        road: RoadId(ri as u32),
                        forward,
                        index: index.min(255) as u8,
                    },
                    width: chain_width(pieces, &chains[c]),
                    centerline: chain_line(pieces, &chains[c], |p| &p.center),
                    successors: Vec::new(),
                    predecessors: Vec::new(),
                });
            }
        }
    }
    // Which arm a road lane arrives at / leaves from: (group, at_start).
    let mut road_lane_arm: HashMap<u32, (usize, bool, bool)> = HashMap::new();
    for (gi, g) in groups.iter().enumerate() {
        for &c in &g.forward {
            // Forward lanes leave `from` (start) and arrive at `to` (end).
            road_lane_arm.insert(lane_of_chain[c], (gi, true, false));
        }
        for &c in &g.backward {
            road_lane_arm.insert(lane_of_chain[c], (gi, false, true));
        }
    }
    let mut conn_info: Vec<ConnInfo> = Vec::new();
    for &c in &numbers.conn_chains {
        let chn = &chains[c];
        let first = chn.pieces[0];
        let last = *chn.pieces.last().unwrap_or(&first);
        let j = net.junction_of(first).unwrap_or(0);
        let road = &m.roads[pieces[first].road];
        let inc: Vec<usize> = net.pred[first]
            .iter()
            .copied()
            .filter(|&q| !net.in_junction(q))
            .collect();
        let out: Vec<usize> = net.succ[last]
            .iter()
            .copied()
            .filter(|&q| !net.in_junction(q))
            .collect();
        if inc.len() != 1
            || out.len() != 1
            || net.pred[first].len() != 1
            || net.succ[last].len() != 1
        {
            ctx.err(
                road.pos,
                format!(
                    "connecting road `{}` lane {}: needs exactly one incoming and one outgoing lane outside the junction (found {} and {})",
                    road.id,
                    pieces[first].id,
                    net.pred[first].len(),
                    net.succ[last].len()
                ),
            );
            continue;
        }
        let lin = lane_of_chain[ch.chain_of[inc[0]]];
        let lout = lane_of_chain[ch.chain_of[out[0]]];
        let id = lane_of_chain[c];
        let centerline = chain_line(pieces, chn, |p| &p.center);
        let cin = &lanes[lin as usize].centerline;
        let h_in = cin.heading_at(cin.length());
        let h_out = lanes[lout as usize].centerline.heading_at(0.0);
        let turn = Turn::between(h_in, h_out);
        lanes.push(Lane {
            id: LaneId(id),
            kind: LaneKind::Connection {
                junction: JunctionId(j as u32),
                turn,
            },
            width: chain_width(pieces, chn),
            centerline,
            successors: vec![LaneId(lout)],
            predecessors: vec![LaneId(lin)],
        });
        lanes[lin as usize].successors.push(LaneId(id));
        lanes[lout as usize].predecessors.push(LaneId(id));
        let (gi, _, at_end_in) = road_lane_arm[&lin];
        let (go, at_start_out, _) = road_lane_arm[&lout];
        // Incoming forward lanes arrive at the road's end (at_start = false).
        let arm_in = (gi, !at_end_in);
        let arm_out = (go, at_start_out);
        conn_info.push((
            j,
            arm_in,
            arm_out,
            chain_line(pieces, chn, |p| &p.right).points().to_vec(),
        ));
    }
    ctx.ok().then_some((lanes, conn_info))
}

/// The junctions: centre, arms counter-clockwise, and an outline that runs along each arm's
/// mouth and from arm to arm along the outermost connection between them (or a smooth curve
/// where none turns there), its corners drawn as road edges and the outline an area cell.
fn outline_junctions(
    m: &Model,
    arms: &[Vec<Arm>],
    lanes: &[Lane],
    conn_info: &[ConnInfo],
    drawn: &mut Drawn,
) -> Vec<Junction> {
    let mut junctions: Vec<Junction> = Vec::with_capacity(m.junctions.len());
    for (j, jd) in m.junctions.iter().enumerate() {
        let ja = &arms[j];
        let connections: Vec<LaneId> = lanes
            .iter()
            .filter(|l| matches!(l.kind, LaneKind::Connection { junction, .. } if junction.0 as usize == j))
            .map(|l| l.id)
            .collect();
        let center = junction_center(ja).unwrap_or_else(|| {
            let pts: Vec<Vec2> = connections
                .iter()
                .flat_map(|id| lanes[id.0 as usize].centerline.points().iter().copied())
                .collect();
            mean(&pts)
        });
        let mut sorted: Vec<Arm> = ja.clone();
        let angle = |a: &Arm| {
            let d = sub(a.mouth, center);
            if geom::norm(d) > 1e-6 {
                heading_of(d)
            } else {
                heading_of(a.u)
            }
        };
        sorted.sort_by(|a, b| angle(a).total_cmp(&angle(b)));
        let mut boundary = Vec::new();
        let k = sorted.len();
        if k >= 2 {
            for i in 0..k {
                let a = sorted[i];
                let b = sorted[(i + 1) % k];
                boundary.push(a.ra);
                boundary.push(a.la);
                let corner = junction_corner(j, center, a, b, conn_info);
                push_line(&mut drawn.road_edges, &corner);
                if corner.len() > 2 {
                    boundary.extend_from_slice(&corner[1..corner.len() - 1]);
                }
            }
            drawn
                .cells
                .push(Cell::new(CellTag::Junction(j as u32), boundary.clone()));
        }
        let radius = ja.iter().map(|a| dist(a.mouth, center)).fold(0.0, f64::max);
        junctions.push(Junction {
            id: JunctionId(j as u32),
            name: jd.id.clone(),
            center,
            roads: sorted.iter().map(|a| RoadId(a.group as u32)).collect(),
            boundary,
            connections,
            radius,
        });
    }
    junctions
}

/// The curb corner of junction `j` from arm `a` to the next arm `b` counter-clockwise: the
/// right edge of the connection from `a` to `b` that swings widest from the centre, or a
/// smooth curve where no connection turns there.
fn junction_corner(j: usize, center: Vec2, a: Arm, b: Arm, conn_info: &[ConnInfo]) -> Vec<Vec2> {
    let best = conn_info
        .iter()
        .filter(|ci| ci.0 == j && ci.1 == (a.group, a.at_start) && ci.2 == (b.group, b.at_start))
        .max_by(|x, y| {
            let fx = dist(x.3[x.3.len() / 2], center);
            let fy = dist(y.3[y.3.len() / 2], center);
            fx.total_cmp(&fy)
        });
    match best {
        Some(ci) if ci.3.len() >= 2 => {
            let mut v = vec![a.la];
            v.extend_from_slice(&ci.3[1..ci.3.len() - 1]);
            v.push(b.ra);
            v
        }
        _ => geom::smooth_transition(
            a.la,
            heading_of(geom::scale(a.u, -1.0)),
            b.ra,
            heading_of(b.u),
            0.5,
        ),
    }
}

/// One area cell per sample step of every driving piece: tagged with its junction inside
/// one, else with its lane and driving heading (what [`Town::area`] answers).
fn tag_lane_cells(net: &Graph<'_>, ch: &Chains, numbers: &LaneNumbers, cells: &mut Vec<Cell>) {
    for (p, pc) in net.pieces.iter().enumerate() {
        let tag_lane = numbers.of_chain[ch.chain_of[p]];
        let junction = net.junction_of(p);
        let n = pc.inner.len();
        for i in 0..n.saturating_sub(1) {
            let quad = vec![pc.inner[i], pc.inner[i + 1], pc.outer[i + 1], pc.outer[i]];
            let tag = match junction {
                Some(j) => CellTag::Junction(j as u32),
                None => {
                    let mut h = heading_of(sub(pc.inner[i + 1], pc.inner[i]));
                    if !pc.plus() {
                        h = wrap_angle(h + std::f64::consts::PI);
                    }
                    CellTag::Lane {
                        lane: tag_lane,
                        heading: h,
                    }
                }
            };
            cells.push(Cell::new(tag, quad));
        }
    }
}

/// Sidewalks (outer edges and area cells) and the painted lines between driving lanes of
/// ordinary roads: between lanes of one side and along the centre where both sides drive.
fn draw_sidewalks_and_lines(m: &Model, geo: &[Vec<SecGeo>], drawn: &mut Drawn) {
    for (ri, r) in m.roads.iter().enumerate() {
        for (k, sec) in r.sections.iter().enumerate() {
            let sg = &geo[ri][k];
            for side in [&sec.left, &sec.right] {
                for (i, l) in side.iter().enumerate() {
                    let (ti, to) = &sg.bounds[&l.id];
                    match l.usage {
                        LaneUse::Sidewalk => {
                            let inner = sg.line(ti);
                            let outer = sg.line(to);
                            push_line(&mut drawn.sidewalk_edges, &outer);
                            for q in 0..inner.len().saturating_sub(1) {
                                drawn.cells.push(Cell::new(
                                    CellTag::Sidewalk,
                                    vec![inner[q], inner[q + 1], outer[q + 1], outer[q]],
                                ));
                            }
                        }
                        // Painted line to the next driving lane outwards.
                        LaneUse::Driving
                            if r.junction.is_none()
                                && side.get(i + 1).is_some_and(|o| o.usage == LaneUse::Driving) =>
                        {
                            push_line(&mut drawn.lane_boundaries, &sg.line(to));
                        }
                        _ => {}
                    }
                }
            }
            let both = sec.lane(1).is_some_and(|l| l.usage == LaneUse::Driving)
                && sec.lane(-1).is_some_and(|l| l.usage == LaneUse::Driving);
            if both && r.junction.is_none() {
                push_line(&mut drawn.lane_boundaries, &sg.line(&sg.offset));
            }
        }
    }
}

/// The network must be strongly connected (every lane reachable from every lane), as routes
/// and episodes assume; else an error names a lane outside the largest component.
fn check_connected(
    ctx: &mut Ctx<'_>,
    m: &Model,
    groups: &[Group],
    roads: &[Road],
    lanes: &[Lane],
    junctions: &[Junction],
) -> Option<()> {
    let outside = crate::build::largest_scc_outside(lanes);
    if let Some(&ex) = outside.first() {
        let road = match lanes[ex].kind {
            LaneKind::Road { road, .. } => roads[road.0 as usize].name.clone(),
            LaneKind::Connection { junction, .. } => {
                format!("(junction {})", junctions[junction.0 as usize].name)
            }
        };
        let pos = match lanes[ex].kind {
            LaneKind::Road { road, .. } => m.roads[groups[road.0 as usize].seq[0]].pos,
            LaneKind::Connection { junction, .. } => m.junctions[junction.0 as usize].pos,
        };
        ctx.err(
            pos,
            format!(
                "disconnected network: {} of {} lanes cannot be reached from every lane (e.g. lane {ex} on road `{road}`)",
                outside.len(),
                lanes.len()
            ),
        );
        return None;
    }
    Some(())
}

/// Every road's length plus the reach from its ends to its junctions' centres: the town's
/// drivable length, measured as for a layout (junction centre to junction centre).
fn drivable_length(roads: &[Road], junctions: &[Junction]) -> f64 {
    roads
        .iter()
        .map(|r| {
            let pts = r.centerline.points();
            let reach = |j: Option<JunctionId>, p: Vec2| {
                j.map_or(0.0, |j| dist(p, junctions[j.0 as usize].center))
            };
            r.length + reach(r.from, pts[0]) + reach(r.to, pts[pts.len() - 1])
        })
        .collect::<Vec<f64>>()
        .iter()
        .sum()
}

/// The next (`ahead`) or previous piece in driving direction, through lane sections and
/// road links (junction links are resolved from the connecting roads' side).
fn neighbour(
    ctx: &mut Ctx<'_>,
    m: &Model,
    road_idx: &HashMap<&str, usize>,
    piece_of: &PieceIndex,
    p: &Piece,
    ahead: bool,
) -> Option<usize> {
    let r = &m.roads[p.road];
    let sec = &r.sections[p.sec];
    let lane = sec.lane(p.id)?;
    // Towards +s (the section's end) or -s.
    let towards_end = ahead == p.plus();
    let link_id = if towards_end { lane.succ } else { lane.pred };
    let nsec = r.sections.len();
    let within = if towards_end {
        (p.sec + 1 < nsec).then_some(p.sec + 1)
    } else {
        p.sec.checked_sub(1)
    };
    if let Some(k) = within {
        let id = link_id.unwrap_or(p.id);
        return piece_of.get(&(p.road, k, id)).copied();
    }
    let link = if towards_end { &r.succ } else { &r.pred };
    let link = link.as_ref()?;
    let Target::Road { id, at_start } = &link.target else {
        return None;
    };
    // A connecting road's lane without a lane link back to its incoming road: the junction's
    // `<connection>` lane links say which incoming lane feeds it.
    let id2 = match link_id {
        Some(id2) => id2,
        None => {
            let j = r.junction.as_ref()?;
            let jd = m.junctions.iter().find(|jd| &jd.id == j)?;
            let c = jd
                .connections
                .iter()
                .find(|c| c.connecting == r.id && &c.incoming == id && c.at_start != towards_end)?;
            c.lane_links.iter().find(|(_, to)| *to == p.id)?.0
        }
    };
    let &r2 = road_idx.get(id.as_str())?;
    let road2 = &m.roads[r2];
    let k2 = if *at_start {
        0
    } else {
        road2.sections.len() - 1
    };
    let Some(&q) = piece_of.get(&(r2, k2, id2)) else {
        ctx.err(
            lane.pos,
            format!(
                "road `{}` lane {}: linked lane {id2} of road `{}` is not a driving lane at its {}",
                r.id,
                p.id,
                road2.id,
                if *at_start { "start" } else { "end" }
            ),
        );
        return None;
    };
    // Driving on, the next lane must drive away from the contact point (and the previous
    // one towards it).
    let q_plus = id2 < 0;
    let consistent = if ahead {
        q_plus == *at_start
    } else {
        q_plus != *at_start
    };
    if !consistent {
        ctx.err(
            lane.pos,
            format!(
                "road `{}` lane {}: the link to lane {id2} of road `{}` reverses the driving direction",
                r.id, p.id, road2.id
            ),
        );
        return None;
    }
    Some(q)
}

/// Samples road `r`: per lane section, the reference line poses and every lane's edges.
fn sample_road(r: &super::model::Road) -> Vec<SecGeo> {
    let line = RefLine::new(&r.geometry);
    let mut s_all: Vec<f64> = vec![0.0, r.length];
    for (s0, len, shape) in line.breaks() {
        let kmax = match *shape {
            Shape::Line => 0.0,
            Shape::Arc { curvature } => curvature.abs(),
            Shape::Spiral { start, end } => start.abs().max(end.abs()),
            _ => 0.2,
        };
        let step = if kmax > 1e-9 {
            MAX_STEP.min(MAX_TURN / kmax)
        } else {
            MAX_STEP
        };
        let n = ((len / step).ceil() as usize).clamp(1, MAX_SAMPLES);
        for i in 0..=n {
            let s = s0 + len * i as f64 / n as f64;
            if s < r.length {
                s_all.push(s);
            }
        }
    }
    for sec in &r.sections {
        s_all.push(sec.s.min(r.length));
    }
    s_all.sort_by(f64::total_cmp);
    s_all.dedup_by(|b, a| (*b - *a).abs() < 1e-4);
    let nsec = r.sections.len();
    (0..nsec)
        .map(|k| {
            let sec = &r.sections[k];
            let s0 = sec.s.min(r.length);
            let s1 = if k + 1 < nsec {
                r.sections[k + 1].s.min(r.length)
            } else {
                r.length
            };
            let mut ss: Vec<f64> = s_all
                .iter()
                .copied()
                .filter(|&s| s > s0 + 1e-4 && s < s1 - 1e-4)
                .collect();
            if s1 - s0 > 1e-4 {
                ss.insert(0, s0);
                ss.push(s1);
            }
            let poses: Vec<Pose> = ss.iter().map(|&s| line.pose(s)).collect();
            let offset: Vec<f64> = ss.iter().map(|&s| piecewise(&r.offsets, s)).collect();
            let mut bounds = BTreeMap::new();
            for (side, sign) in [(&sec.left, 1.0), (&sec.right, -1.0)] {
                let mut inner = offset.clone();
                for l in side.iter() {
                    let outer: Vec<f64> = ss
                        .iter()
                        .zip(&inner)
                        .map(|(&s, &t)| {
                            let w = piecewise(&l.widths, s - sec.s);
                            let w = if w.is_finite() {
                                w.clamp(0.0, MAX_WIDTH)
                            } else {
                                0.0
                            };
                            t + sign * w
                        })
                        .collect();
                    bounds.insert(l.id, (inner.clone(), outer.clone()));
                    inner = outer;
                }
            }
            SecGeo {
                poses,
                offset,
                bounds,
            }
        })
        .collect()
}

/// A chain's polyline from each piece's `f` line.
fn chain_line(pieces: &[Piece], ch: &Chain, f: impl Fn(&Piece) -> &Vec<Vec2>) -> Polyline {
    let mut pts = Vec::new();
    for &p in &ch.pieces {
        pts.extend_from_slice(f(&pieces[p]));
    }
    Polyline::new(pts)
}

/// A chain's mean width, weighted by length.
fn chain_width(pieces: &[Piece], ch: &Chain) -> f64 {
    let (mut wl, mut l) = (0.0, 0.0);
    for &p in &ch.pieces {
        let len = pieces[p].length().max(1e-6);
        wl += pieces[p].width * len;
        l += len;
    }
    if l > 0.0 { wl / l } else { 0.0 }
}

/// Mean width of a road sequence's sidewalks (0 without any).
fn sidewalk_mean(m: &Model, geo: &[Vec<SecGeo>], seq: &[usize]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for &ri in seq {
        for (k, sec) in m.roads[ri].sections.iter().enumerate() {
            for l in sec.left.iter().chain(sec.right.iter()) {
                if l.usage == LaneUse::Sidewalk {
                    let (a, b) = &geo[ri][k].bounds[&l.id];
                    for (x, y) in a.iter().zip(b) {
                        sum += (x - y).abs();
                        n += 1;
                    }
                }
            }
        }
    }
    if n > 0 { sum / n as f64 } else { 0.0 }
}

fn mean(pts: &[Vec2]) -> Vec2 {
    if pts.is_empty() {
        return [0.0, 0.0];
    }
    let n = pts.len() as f64;
    [
        pts.iter().map(|p| p[0]).sum::<f64>() / n,
        pts.iter().map(|p| p[1]).sum::<f64>() / n,
    ]
}

/// Where the arms' axes meet (least squares), or their mouths' mean where the axes are
/// (nearly) parallel; `None` without arms.
fn junction_center(arms: &[Arm]) -> Option<Vec2> {
    if arms.is_empty() {
        return None;
    }
    let mouths: Vec<Vec2> = arms.iter().map(|a| a.mouth).collect();
    let avg = mean(&mouths);
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for a in arms {
        let [ux, uy] = a.u;
        let (p11, p12, p22) = (1.0 - ux * ux, -ux * uy, 1.0 - uy * uy);
        a11 += p11;
        a12 += p12;
        a22 += p22;
        b1 += p11 * a.mouth[0] + p12 * a.mouth[1];
        b2 += p12 * a.mouth[0] + p22 * a.mouth[1];
    }
    let det = a11 * a22 - a12 * a12;
    let tr = a11 + a22;
    if det.abs() < 1e-3 * tr * tr {
        return Some(avg);
    }
    let c = [(b1 * a22 - b2 * a12) / det, (a11 * b2 - a12 * b1) / det];
    let spread = mouths.iter().map(|m| dist(*m, avg)).fold(0.0, f64::max);
    if !(c[0].is_finite() && c[1].is_finite()) || dist(c, avg) > 2.0 * spread + 1.0 {
        return Some(avg);
    }
    Some(c)
}
