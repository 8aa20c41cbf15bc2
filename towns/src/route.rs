//! Routes over the directed lane graph: A* ([`Town::route`]), the seeded CoRL2017-like
//! sampler ([`Town::sample_route`]), and the queries a driver makes along a route.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::geom::{Polyline, dist};
use crate::town::{LaneKind, Town, Turn};
use crate::{LaneId, TownError, Vec2};

/// A position on a lane: the lane and the distance along its centerline, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LanePos {
    /// The lane.
    pub lane: LaneId,
    /// Distance along the lane's centerline, metres.
    pub s: f64,
}

/// The CoRL2017 task a route stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum RouteKind {
    /// No turn: straight through every junction on the way.
    Straight,
    /// Exactly one left or right turn.
    OneTurn,
    /// Navigation: at least two turns.
    Navigation,
}

impl RouteKind {
    /// Lowercase name: "straight", "one_turn", "navigation".
    pub fn name(self) -> &'static str {
        match self {
            RouteKind::Straight => "straight",
            RouteKind::OneTurn => "one_turn",
            RouteKind::Navigation => "navigation",
        }
    }

    fn tag(self) -> u64 {
        match self {
            RouteKind::Straight => 1,
            RouteKind::OneTurn => 2,
            RouteKind::Navigation => 3,
        }
    }
}

/// CARLA conditional-imitation high-level command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Command {
    /// No junction ahead: follow the lane.
    FollowLane,
    /// Turn left at the next junction.
    Left,
    /// Go straight through the next junction.
    Straight,
    /// Turn right at the next junction.
    Right,
}

impl From<Turn> for Command {
    fn from(t: Turn) -> Command {
        match t {
            Turn::Left => Command::Left,
            Turn::Straight => Command::Straight,
            Turn::Right => Command::Right,
        }
    }
}

/// Projection of a point onto a route's path.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RouteProjection {
    /// Distance along the route from its start, metres.
    pub s: f64,
    /// Signed lateral offset from the path, metres (+ = left).
    pub lateral: f64,
    /// Path heading there, radians.
    pub heading: f64,
    /// The route lane under that point.
    pub lane: LaneId,
    /// Distance from the point to the path, metres.
    pub distance: f64,
}

/// A junction on a route: where the route enters and leaves it, and how it turns.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RouteJunction {
    /// Route s where the connection begins, metres.
    pub entry: f64,
    /// Route s where it ends, metres.
    pub exit: f64,
    /// The turn.
    pub turn: Turn,
}

/// A route: a chain of lanes from a start position to a goal position.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Route {
    /// The lanes in driving order (each a successor of the one before).
    pub lanes: Vec<LaneId>,
    /// Where it starts (on `lanes(default 0)`).
    pub start: LanePos,
    /// Where it ends (on the last lane).
    pub goal: LanePos,
    /// The task it stands for (for a planned route: by its number of turns).
    pub kind: RouteKind,
    path: Polyline,
    /// Route s at which each lane begins (the first: 0).
    lane_starts: Vec<f64>,
    junctions: Vec<RouteJunction>,
}

impl Route {
    /// Builds a route from a lane chain. The caller guarantees each lane follows the last.
    fn new(
        town: &Town,
        lanes: Vec<LaneId>,
        start: LanePos,
        goal: LanePos,
        kind: Option<RouteKind>,
    ) -> Route {
        let mut pts: Vec<Vec2> = Vec::new();
        let mut lane_starts = Vec::with_capacity(lanes.len());
        let mut junctions = Vec::new();
        let mut s_acc = 0.0;
        let last = lanes.len() - 1;
        for (k, &id) in lanes.iter().enumerate() {
            let l = town.lane(id);
            let s0 = if k == 0 { start.s } else { 0.0 };
            let s1 = if k == last { goal.s } else { l.length() };
            let piece = l.centerline.slice(s0, s1);
            lane_starts.push(s_acc);
            if let LaneKind::Connection { turn, .. } = l.kind {
                junctions.push(RouteJunction {
                    entry: s_acc,
                    exit: s_acc + piece.length(),
                    turn,
                });
            }
            s_acc += piece.length();
            pts.extend_from_slice(piece.points());
        }
        let kind = kind.unwrap_or_else(|| {
            match junctions
                .iter()
                .filter(|j| j.turn != Turn::Straight)
                .count()
            {
                0 => RouteKind::Straight,
                1 => RouteKind::OneTurn,
                _ => RouteKind::Navigation,
            }
        });
        Route {
            lanes,
            start,
            goal,
            kind,
            path: Polyline::new(pts),
            lane_starts,
            junctions,
        }
    }

    /// Length of the path, metres.
    pub fn length(&self) -> f64 {
        self.path.length()
    }

    /// The driving path from start to goal: the lanes' centerlines joined.
    pub fn path(&self) -> &Polyline {
        &self.path
    }

    /// The junctions on the way, in order.
    pub fn junctions(&self) -> &[RouteJunction] {
        &self.junctions
    }

    /// Number of left and right turns.
    pub fn turns(&self) -> usize {
        self.junctions
            .iter()
            .filter(|j| j.turn != Turn::Straight)
            .count()
    }

    /// The lane of the route at route distance `s`.
    pub fn lane_at(&self, s: f64) -> LaneId {
        let k = self
            .lane_starts
            .partition_point(|&x| x <= s)
            .saturating_sub(1);
        self.lanes[k.min(self.lanes.len() - 1)]
    }

    /// Projection onto the path; `hint_s` (the last known s) makes it O(1)-ish by searching
    /// a window of 30 m behind to 60 m ahead of it.
    pub fn project(&self, p: Vec2, hint_s: Option<f64>) -> RouteProjection {
        let (s, lateral, heading, distance) = match hint_s {
            Some(h) => self.path.project_window(p, h - 30.0, h + 60.0),
            None => self.path.project(p),
        };
        RouteProjection {
            s,
            lateral,
            heading,
            lane: self.lane_at(s),
            distance,
        }
    }

    /// The command for the next junction ahead of `s` and the distance to its entry
    /// (FollowLane with the distance to the goal when no junction is left). Inside a
    /// junction: that junction's command with distance 0.
    pub fn next_command(&self, s: f64) -> (Command, f64) {
        for j in &self.junctions {
            if s < j.entry {
                return (j.turn.into(), j.entry - s);
            }
            if s < j.exit {
                return (j.turn.into(), 0.0);
            }
        }
        (Command::FollowLane, (self.length() - s).max(0.0))
    }
}

#[derive(PartialEq)]
struct Node {
    f: f64,
    lane: u32,
}

impl Eq for Node {}

impl Ord for Node {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on f; ties by lane id for determinism.
        other
            .f
            .total_cmp(&self.f)
            .then_with(|| other.lane.cmp(&self.lane))
    }
}

impl PartialOrd for Node {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Town {
    /// A* over the directed lane graph: the shortest drive from `from` to `to`. `None` when
    /// a lane id is not from this town (a built town is strongly connected, so otherwise a
    /// route always exists). Positions are clamped to their lanes.
    pub fn route(&self, from: LanePos, to: LanePos) -> Option<Route> {
        let fl = self.get_lane(from.lane)?;
        let tl = self.get_lane(to.lane)?;
        let from = LanePos {
            lane: from.lane,
            s: from.s.clamp(0.0, fl.length()),
        };
        let to = LanePos {
            lane: to.lane,
            s: to.s.clamp(0.0, tl.length()),
        };
        if from.lane == to.lane && to.s >= from.s {
            return Some(Route::new(self, vec![from.lane], from, to, None));
        }
        let goal_pt = tl.centerline.point_at(to.s);
        // g: distance from the start to the beginning of a lane (start lane: from.s).
        let mut g: HashMap<u32, f64> = HashMap::new();
        let mut parent: HashMap<u32, u32> = HashMap::new();
        let mut heap = BinaryHeap::new();
        let mut closed: HashMap<u32, ()> = HashMap::new();
        // Expand the start lane's successors directly (the start lane itself may be the
        // goal lane, reached again after a loop).
        let first_cost = fl.length() - from.s;
        for &n in &fl.successors {
            let gn = first_cost;
            if g.get(&n.0).is_none_or(|&x| gn < x) {
                g.insert(n.0, gn);
                parent.insert(n.0, from.lane.0);
                let h = dist(self.lane(n).centerline.points()[0], goal_pt);
                heap.push(Node {
                    f: gn + h,
                    lane: n.0,
                });
            }
        }
        while let Some(Node { lane, .. }) = heap.pop() {
            if closed.insert(lane, ()).is_some() {
                continue;
            }
            let gl = g[&lane];
            if lane == to.lane.0 {
                // Reconstruct.
                let mut chain = vec![LaneId(lane)];
                let mut cur = lane;
                while let Some(&p) = parent.get(&cur) {
                    chain.push(LaneId(p));
                    if p == from.lane.0 && chain.len() > 1 {
                        break;
                    }
                    cur = p;
                }
                chain.reverse();
                return Some(Route::new(self, chain, from, to, None));
            }
            let l = self.lane(LaneId(lane));
            for &n in &l.successors {
                let gn = gl + l.length();
                if closed.contains_key(&n.0) {
                    continue;
                }
                if g.get(&n.0).is_none_or(|&x| gn < x) {
                    g.insert(n.0, gn);
                    parent.insert(n.0, lane);
                    let h = dist(self.lane(n).centerline.points()[0], goal_pt);
                    heap.push(Node {
                        f: gn + h,
                        lane: n.0,
                    });
                }
            }
        }
        None
    }

    /// Seeded CoRL2017-like route: same (kind, min_length, seed) -> same route. Starts at a
    /// random point of a random road lane and drives on, choosing at each junction among
    /// the connections the kind allows, until at least `min_length` metres are covered;
    /// ends on a road lane. Never uses a lane twice.
    pub fn sample_route(
        &self,
        kind: RouteKind,
        min_length: f64,
        seed: u64,
    ) -> Result<Route, TownError> {
        if !(min_length.is_finite() && min_length >= 0.0) {
            return Err(TownError::NoRoute(format!(
                "min_length must be a non-negative number of metres, got {min_length}"
            )));
        }
        if self.is_circuit() {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7261_6365_7472_6b00);
            let s0 = rng.random_range(0.0..self.lanes[0].length());
            return Ok(self.circuit_route(s0, min_length.max(1.0)));
        }
        let road_lanes: Vec<LaneId> = self
            .lanes
            .iter()
            .filter(|l| !l.is_connection())
            .map(|l| l.id)
            .collect();
        if road_lanes.is_empty() {
            return Err(TownError::NoRoute(format!(
                "town `{}` has no road lanes to start a route on",
                self.name
            )));
        }
        let mut rng =
            ChaCha8Rng::seed_from_u64(seed ^ kind.tag().wrapping_mul(0x9E37_79B9_7F4A_7C15));
        const ATTEMPTS: usize = 2000;
        for _ in 0..ATTEMPTS {
            let start_lane = road_lanes[rng.random_range(0..road_lanes.len())];
            let l0 = self.lane(start_lane);
            // Start in the first half of the lane, at least 2 m from its ends when possible.
            let len0 = l0.length();
            let s0 = if len0 > 4.0 {
                rng.random_range(2.0..(len0 / 2.0).max(2.5))
            } else {
                0.0
            };
            if let Some(r) = self.walk(kind, min_length, start_lane, s0, &mut rng) {
                return Ok(r);
            }
        }
        Err(TownError::NoRoute(format!(
            "no {} route of at least {min_length} m found in {ATTEMPTS} attempts (town `{}`)",
            kind.name(),
            self.name
        )))
    }

    /// On a race track ([`Town::is_circuit`]): the drive of `length` metres from `s0` along
    /// the circuit, around as many times as it takes. [`Town::lap`] is one lap.
    /// [`RouteKind::Straight`]: a circuit has no junctions. Panics on a town that is not a
    /// circuit.
    pub fn circuit_route(&self, s0: f64, length: f64) -> Route {
        assert!(self.is_circuit(), "town `{}` is not a circuit", self.name);
        let lane = LaneId(0);
        let lap = self.lanes[0].length();
        let s0 = s0.rem_euclid(lap);
        let end = s0 + length.max(0.0);
        let laps = (end / lap).ceil().max(1.0) as usize;
        let goal_s = end - (laps - 1) as f64 * lap;
        Route::new(
            self,
            vec![lane; laps],
            LanePos { lane, s: s0 },
            LanePos { lane, s: goal_s },
            Some(RouteKind::Straight),
        )
    }

    /// On a race track: one full lap starting (and ending) at arc length `s0` of the circuit.
    pub fn lap(&self, s0: f64) -> Route {
        self.circuit_route(s0, self.lanes[0].length())
    }

    fn walk(
        &self,
        kind: RouteKind,
        min_length: f64,
        start: LaneId,
        s0: f64,
        rng: &mut ChaCha8Rng,
    ) -> Option<Route> {
        let mut chain = vec![start];
        let mut used = std::collections::HashSet::new();
        used.insert(start);
        // Route length up to the start of the current lane (the first lane starts at -s0).
        let mut before = -s0;
        let mut turns = 0usize;
        let turn_of = |c: LaneId| match self.lane(c).kind {
            LaneKind::Connection { turn, .. } => turn,
            LaneKind::Road { .. } => Turn::Straight,
        };
        loop {
            let cur = *chain.last()?;
            let l = self.lane(cur);
            let len = l.length();
            // Stop on this road lane once the length and the turns are right.
            let turns_ok = match kind {
                RouteKind::Straight => turns == 0,
                RouteKind::OneTurn => turns == 1,
                RouteKind::Navigation => turns >= 2,
            };
            let lo = (min_length - before).max(if chain.len() == 1 { s0 + 1.0 } else { 1.0 });
            let hi = len - 1.0;
            if turns_ok && lo <= hi {
                let s_goal = if hi > lo {
                    rng.random_range(lo..hi)
                } else {
                    lo
                };
                let goal = LanePos {
                    lane: cur,
                    s: s_goal,
                };
                let start = LanePos { lane: start, s: s0 };
                return Some(Route::new(self, chain, start, goal, Some(kind)));
            }
            before += len;
            // Choose a connection at the junction ahead: never back onto a used lane.
            let covered = before;
            let may_turn = match kind {
                RouteKind::Straight => false,
                RouteKind::OneTurn => turns == 0 && covered >= min_length * 0.5,
                RouteKind::Navigation => true,
            };
            let options: Vec<LaneId> = l
                .successors
                .iter()
                .copied()
                .filter(|&c| {
                    // A connection leads to exactly one road lane; one without any is skipped.
                    self.lane(c)
                        .successors
                        .first()
                        .is_some_and(|n| !used.contains(&c) && !used.contains(n))
                })
                .filter(|&c| may_turn || turn_of(c) == Turn::Straight)
                .collect();
            if options.is_empty() {
                return None;
            }
            // A one-turn route past its half turns at the first chance.
            let turning: Vec<LaneId> = if kind == RouteKind::OneTurn && may_turn {
                options
                    .iter()
                    .copied()
                    .filter(|&c| turn_of(c) != Turn::Straight)
                    .collect()
            } else {
                Vec::new()
            };
            let pool = if turning.is_empty() {
                &options
            } else {
                &turning
            };
            let pick = pool[rng.random_range(0..pool.len())];
            if turn_of(pick) != Turn::Straight {
                turns += 1;
            }
            let next = *self.lane(pick).successors.first()?;
            before += self.lane(pick).length();
            chain.push(pick);
            chain.push(next);
            used.insert(pick);
            used.insert(next);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_town_without_road_lanes_is_an_error_not_a_panic() {
        let mut town = Town::preset("town1").unwrap();
        assert!(town.sample_route(RouteKind::Straight, 50.0, 1).is_ok());
        town.lanes.retain(|l| l.is_connection());
        for kind in [
            RouteKind::Straight,
            RouteKind::OneTurn,
            RouteKind::Navigation,
        ] {
            let err = town.sample_route(kind, 50.0, 1).unwrap_err();
            assert!(matches!(err, TownError::NoRoute(_)), "{err:?}");
            assert!(err.to_string().contains("no road lanes"), "{err}");
        }
    }
}
