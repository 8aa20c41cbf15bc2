//! The procedural town generator: CARLA-like grid-ish plans.
//!
//! A plan starts as a grid of blocks with random column widths and row heights inside an
//! outer ring road. Interior streets are then removed at random (merging blocks into
//! irregular ones), most 4-way crossings are turned into T-junctions by dropping one of
//! their streets, and streets are removed until the plan is near the target length. A
//! removal is only made when it leaves no dead end and keeps the plan connected. Grid
//! nodes where three or four streets meet become junctions; where a street turns a corner
//! it bends with a rounded curve (the outer ring's corners too). Everything is drawn from
//! `ChaCha8Rng` seeded with the seed, so a seed always gives the same town.
//!
//! So that held-out towns do not all share one junction geometry, each grid node
//! (junction or street corner) is then moved by up to [`GenParams::jitter`] metres in x and
//! y, which turns streets a few degrees off the grid and varies the angles at which they
//! meet, and each junction gets its own curb corner radius drawn from
//! [`GenParams::corner_radius`], which varies the radii of the turns through it. These are
//! drawn from a second generator (seeded from the seed), so the street plan of a seed does
//! not depend on them.

use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::layout::{Defaults, JunctionDef, Layout, RoadDef, Scenery};
use crate::town::Town;
use crate::{TownError, Vec2};

/// Generator settings. `Default` gives towns of about 2 km.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GenParams {
    /// Target drivable length (sum of road centerlines), km (default 2.0); 0.5 to 20. The result
    /// lands within about 15 % of it.
    pub target_km: f64,
    /// Smallest block side, metres (default 60); at least 45.
    pub min_block: f64,
    /// Largest block side, metres (default 130); at least `min_block`.
    pub max_block: f64,
    /// Lanes per direction (default 1).
    pub lanes: u8,
    /// Lane width, metres (default 3.5).
    pub lane_width: f64,
    /// Sidewalk width, metres (default 2.0).
    pub sidewalk_width: f64,
    /// Radius of rounded street corners, metres (default 20).
    pub curve_radius: f64,
    /// Range `[low, high]` of the junctions' curb corner radii, metres, drawn uniformly per
    /// junction (default `[4.5, 10.0]`; the layout default, used by the presets, is 6). The
    /// right turn through a junction follows a curve of about this radius plus half a lane,
    /// the left turn one about a lane and a half wider. `0.5 <= low <= high <= min_block / 4`.
    pub corner_radius: [f64; 2],
    /// Largest displacement of each grid node (junction or street corner) along x and along
    /// y, metres, drawn uniformly (default 7.0: streets up to about 13 degrees off the grid
    /// on 60 m blocks). 0 to `min_block / 8`; 0 keeps the plan rectilinear.
    pub jitter: f64,
    /// Fraction of interior streets removed at random before the length is trimmed (default 0.15);
    /// higher gives larger, more irregular blocks.
    pub removal: f64,
    /// Probability that a 4-way crossing becomes a T-junction (default 0.6).
    pub t_bias: f64,
    /// Place buildings, poles and a perimeter wall (default true).
    pub scenery: bool,
}

impl Default for GenParams {
    fn default() -> Self {
        GenParams {
            target_km: 2.0,
            min_block: 60.0,
            max_block: 130.0,
            lanes: 1,
            lane_width: 3.5,
            sidewalk_width: 2.0,
            curve_radius: 20.0,
            corner_radius: [4.5, 10.0],
            jitter: 7.0,
            removal: 0.15,
            t_bias: 0.6,
            scenery: true,
        }
    }
}

impl GenParams {
    /// Checks the ranges.
    pub fn check(&self) -> Result<(), TownError> {
        let bad = |m: String| Err(TownError::BadParams(m));
        if !(self.target_km >= 0.5 && self.target_km <= 20.0) {
            return bad(format!("target_km = {} (0.5 to 20)", self.target_km));
        }
        if !(self.min_block >= 45.0 && self.min_block <= 1000.0) {
            return bad(format!("min_block = {} m (45 to 1000)", self.min_block));
        }
        if !(self.max_block >= self.min_block && self.max_block <= 1000.0) {
            return bad(format!(
                "max_block = {} m (min_block to 1000)",
                self.max_block
            ));
        }
        if !(0.0..=1.0).contains(&self.removal) || !(0.0..=1.0).contains(&self.t_bias) {
            return bad(format!(
                "removal = {}, t_bias = {} (both 0 to 1)",
                self.removal, self.t_bias
            ));
        }
        let max_half = self.lanes as f64 * self.lane_width + self.sidewalk_width;
        if !(self.curve_radius > max_half + 0.5 && self.curve_radius <= self.min_block / 2.0 - 10.0)
        {
            return bad(format!(
                "curve_radius = {} m (more than {:.1}, at most min_block / 2 - 10)",
                self.curve_radius,
                max_half + 0.5
            ));
        }
        let [lo, hi] = self.corner_radius;
        if !(lo >= 0.5 && lo <= hi && hi <= self.min_block / 4.0) {
            return bad(format!(
                "corner_radius = [{lo}, {hi}] m (0.5 <= low <= high <= min_block / 4 = {})",
                self.min_block / 4.0
            ));
        }
        if !(self.jitter >= 0.0 && self.jitter <= self.min_block / 8.0) {
            return bad(format!(
                "jitter = {} m (0 to min_block / 8 = {})",
                self.jitter,
                self.min_block / 8.0
            ));
        }
        Ok(())
    }
}

/// Street plan on a grid of `(nx + 1) x (ny + 1)` nodes.
struct StreetGrid {
    xs: Vec<f64>,
    ys: Vec<f64>,
    /// Horizontal edge (i, j)-(i+1, j) present.
    h: Vec<Vec<bool>>,
    /// Vertical edge (i, j)-(i, j+1) present.
    v: Vec<Vec<bool>>,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Edge {
    H(usize, usize),
    V(usize, usize),
}

impl StreetGrid {
    fn nx(&self) -> usize {
        self.xs.len() - 1
    }
    fn ny(&self) -> usize {
        self.ys.len() - 1
    }
    fn pos(&self, i: usize, j: usize) -> Vec2 {
        [self.xs[i], self.ys[j]]
    }
    fn has(&self, e: Edge) -> bool {
        match e {
            Edge::H(i, j) => self.h[i][j],
            Edge::V(i, j) => self.v[i][j],
        }
    }
    fn set(&mut self, e: Edge, on: bool) {
        match e {
            Edge::H(i, j) => self.h[i][j] = on,
            Edge::V(i, j) => self.v[i][j] = on,
        }
    }
    fn ends(e: Edge) -> [(usize, usize); 2] {
        match e {
            Edge::H(i, j) => [(i, j), (i + 1, j)],
            Edge::V(i, j) => [(i, j), (i, j + 1)],
        }
    }
    fn len(&self, e: Edge) -> f64 {
        match e {
            Edge::H(i, _) => self.xs[i + 1] - self.xs[i],
            Edge::V(_, j) => self.ys[j + 1] - self.ys[j],
        }
    }
    /// Edges at a node (present or not): east, north, west, south.
    fn incident(&self, i: usize, j: usize) -> Vec<Edge> {
        let mut out = Vec::new();
        if i < self.nx() {
            out.push(Edge::H(i, j));
        }
        if j < self.ny() {
            out.push(Edge::V(i, j));
        }
        if i > 0 {
            out.push(Edge::H(i - 1, j));
        }
        if j > 0 {
            out.push(Edge::V(i, j - 1));
        }
        out
    }
    fn degree(&self, i: usize, j: usize) -> usize {
        self.incident(i, j)
            .into_iter()
            .filter(|&e| self.has(e))
            .count()
    }
    fn is_ring(&self, e: Edge) -> bool {
        match e {
            Edge::H(_, j) => j == 0 || j == self.ny(),
            Edge::V(i, _) => i == 0 || i == self.nx(),
        }
    }
    fn interior_edges(&self) -> Vec<Edge> {
        let mut out = Vec::new();
        for j in 1..self.ny() {
            for i in 0..self.nx() {
                out.push(Edge::H(i, j));
            }
        }
        for i in 1..self.nx() {
            for j in 0..self.ny() {
                out.push(Edge::V(i, j));
            }
        }
        out
    }
    fn total_len(&self) -> f64 {
        let mut t = 0.0;
        for i in 0..self.nx() {
            for j in 0..=self.ny() {
                if self.h[i][j] {
                    t += self.len(Edge::H(i, j));
                }
            }
        }
        for i in 0..=self.nx() {
            for j in 0..self.ny() {
                if self.v[i][j] {
                    t += self.len(Edge::V(i, j));
                }
            }
        }
        t
    }
    /// Whether the present edges form one connected piece.
    fn connected(&self) -> bool {
        let (w, hh) = (self.nx() + 1, self.ny() + 1);
        let mut seen = vec![false; w * hh];
        let mut stack = vec![(0usize, 0usize)];
        seen[0] = true;
        while let Some((i, j)) = stack.pop() {
            for e in self.incident(i, j) {
                if !self.has(e) {
                    continue;
                }
                for (a, b) in StreetGrid::ends(e) {
                    if !seen[a * hh + b] {
                        seen[a * hh + b] = true;
                        stack.push((a, b));
                    }
                }
            }
        }
        (0..w).all(|i| (0..hh).all(|j| seen[i * hh + j] || self.degree(i, j) == 0))
    }
    /// Whether node (i, j) is on the outer ring.
    fn on_ring(&self, i: usize, j: usize) -> bool {
        i == 0 || j == 0 || i == self.nx() || j == self.ny()
    }
    /// Whether an interior node with two streets turns a corner there.
    fn is_corner(&self, i: usize, j: usize) -> bool {
        let inc: Vec<Edge> = self
            .incident(i, j)
            .into_iter()
            .filter(|&e| self.has(e))
            .collect();
        inc.len() == 2
            && !matches!(
                (inc[0], inc[1]),
                (Edge::H(..), Edge::H(..)) | (Edge::V(..), Edge::V(..))
            )
    }
    /// Removes `e` if that leaves no dead end, keeps the plan connected, and (unless
    /// `allow_corner`) makes no interior street turn a corner.
    fn try_remove(&mut self, e: Edge, allow_corner: bool) -> bool {
        if !self.has(e) || self.is_ring(e) {
            return false;
        }
        self.set(e, false);
        let ok = StreetGrid::ends(e).iter().all(|&(i, j)| {
            self.degree(i, j) != 1 && (allow_corner || self.on_ring(i, j) || !self.is_corner(i, j))
        }) && self.connected();
        if !ok {
            self.set(e, true);
        }
        ok
    }
}

fn sizes(rng: &mut ChaCha8Rng, n: usize, lo: f64, hi: f64) -> Vec<f64> {
    let mut out = vec![0.0];
    for _ in 0..n {
        let w: f64 = rng.random_range(lo..=hi);
        // Whole metres keep layout files readable.
        out.push(out.last().copied().unwrap_or(0.0) + w.round());
    }
    out
}

/// One attempt at a plan; `None` when it has too few junctions.
fn plan(p: &GenParams, rng: &mut ChaCha8Rng) -> Option<StreetGrid> {
    let target = p.target_km * 1000.0;
    let b = (p.min_block + p.max_block) / 2.0;
    let aspect: f64 = rng.random_range(0.75..1.35);
    // Grid of nx x ny blocks: the ring is 2 (nx + ny) b, the interior streets
    // (2 nx ny - nx - ny) b, of which about 70 % survive the removals. Pick the grid whose
    // expected length is nearest the target, preferring the drawn aspect ratio.
    let mut best = (f64::INFINITY, 1usize, 2usize);
    for nx in 1..=24usize {
        for ny in 1..=24usize {
            if nx * ny < 2 {
                continue;
            }
            let (fx, fy) = (nx as f64, ny as f64);
            let ring = 2.0 * (fx + fy) * b;
            let interior = (2.0 * fx * fy - fx - fy) * b;
            let expect = ring + interior * (1.0 - p.removal) * 0.78;
            let cost = (expect / target).ln().abs() + 0.15 * (fx / fy / aspect).ln().abs();
            if cost < best.0 {
                best = (cost, nx, ny);
            }
        }
    }
    let (_, nx, ny) = best;
    let xs = sizes(rng, nx, p.min_block, p.max_block);
    let ys = sizes(rng, ny, p.min_block, p.max_block);
    let mut plan = StreetGrid {
        h: vec![vec![true; ny + 1]; nx],
        v: vec![vec![true; ny]; nx + 1],
        xs,
        ys,
    };
    // Random removals: larger, irregular blocks. An interior street may turn a corner only
    // now and then.
    let mut edges = plan.interior_edges();
    edges.shuffle(rng);
    let n_remove = (edges.len() as f64 * p.removal).round() as usize;
    let mut removed = 0;
    for &e in &edges {
        if removed >= n_remove {
            break;
        }
        let allow_corner = rng.random_bool(0.1);
        if plan.try_remove(e, allow_corner) {
            removed += 1;
        }
    }
    // Stagger crossings into T-junctions.
    let mut nodes: Vec<(usize, usize)> =
        (1..nx).flat_map(|i| (1..ny).map(move |j| (i, j))).collect();
    nodes.shuffle(rng);
    for (i, j) in nodes {
        if plan.degree(i, j) == 4 && rng.random_bool(p.t_bias) {
            let mut inc = plan.incident(i, j);
            inc.shuffle(rng);
            for e in inc {
                if plan.try_remove(e, false) {
                    break;
                }
            }
        }
    }
    // Trim towards the target length.
    let mut edges = plan.interior_edges();
    edges.shuffle(rng);
    for &e in &edges {
        if plan.total_len() <= target * 1.08 {
            break;
        }
        plan.try_remove(e, false);
    }
    let junctions = (0..=nx)
        .flat_map(|i| (0..=ny).map(move |j| (i, j)))
        .filter(|&(i, j)| plan.degree(i, j) >= 3)
        .count();
    (junctions >= 2).then_some(plan)
}

/// Turns a plan into a layout: junctions where 3+ streets meet, one road per chain between
/// them with its corners as `via` points.
fn to_layout(plan: &StreetGrid, p: &GenParams, seed: u64) -> Layout {
    let (nx, ny) = (plan.nx(), plan.ny());
    let hh = ny + 1;
    let is_j = |i: usize, j: usize| plan.degree(i, j) >= 3;
    let jname = |i: usize, j: usize| format!("j{i}_{j}");
    // Geometry variety from its own stream: node offsets in grid order, then one corner
    // radius per junction in grid order.
    let mut geo = ChaCha8Rng::seed_from_u64(seed ^ 0x7A1E_6E0D_C0A5_E5ED);
    let offsets: Vec<Vec<Vec2>> = (0..=nx)
        .map(|_| {
            (0..=ny)
                .map(|_| {
                    if p.jitter > 0.0 {
                        [
                            geo.random_range(-p.jitter..=p.jitter),
                            geo.random_range(-p.jitter..=p.jitter),
                        ]
                    } else {
                        [0.0, 0.0]
                    }
                })
                .collect()
        })
        .collect();
    let pos = |i: usize, j: usize| {
        let [x, y] = plan.pos(i, j);
        let [dx, dy] = offsets[i][j];
        [x + dx, y + dy]
    };
    let [r_lo, r_hi] = p.corner_radius;
    let mut layout = Layout::new(&format!("generated-{seed}"));
    layout.defaults = Defaults {
        lane_width: p.lane_width,
        lanes: p.lanes,
        sidewalk_width: p.sidewalk_width,
        curve_radius: p.curve_radius,
        ..Defaults::default()
    };
    for i in 0..=nx {
        for j in 0..=ny {
            if is_j(i, j) {
                let corner_radius = if r_hi > r_lo {
                    geo.random_range(r_lo..=r_hi)
                } else {
                    r_lo
                };
                layout.junctions.push(JunctionDef {
                    id: jname(i, j),
                    pos: pos(i, j),
                    corner_radius: Some(corner_radius),
                });
            }
        }
    }
    let mut used_h = vec![vec![false; hh]; nx];
    let mut used_v = vec![vec![false; ny]; nx + 1];
    for i in 0..=nx {
        for j in 0..=ny {
            if !is_j(i, j) {
                continue;
            }
            for e0 in plan.incident(i, j) {
                let used_e = |e: Edge, uh: &Vec<Vec<bool>>, uv: &Vec<Vec<bool>>| match e {
                    Edge::H(a, b) => uh[a][b],
                    Edge::V(a, b) => uv[a][b],
                };
                if !plan.has(e0) || used_e(e0, &used_h, &used_v) {
                    continue;
                }
                let (end, via) =
                    walk_chain(plan, (i, j), e0, &is_j, &pos, &mut used_h, &mut used_v);
                let k = layout.roads.len();
                layout.roads.push(RoadDef {
                    id: format!("r{k}"),
                    from: jname(i, j),
                    to: jname(end.0, end.1),
                    via,
                    lanes: None,
                    lane_width: None,
                    sidewalk_width: None,
                    curve_radius: None,
                });
            }
        }
    }
    if p.scenery {
        layout.scenery = Some(Scenery {
            seed,
            ..Scenery::default()
        });
    }
    layout
}

/// Walks the chain of streets from junction `start` along its edge `e0` to the next junction,
/// marking each edge used: that junction and the chain's corners (where it turns between
/// horizontal and vertical edges) as `via` points.
fn walk_chain(
    plan: &StreetGrid,
    start: (usize, usize),
    e0: Edge,
    is_j: &impl Fn(usize, usize) -> bool,
    pos: &impl Fn(usize, usize) -> Vec2,
    used_h: &mut [Vec<bool>],
    used_v: &mut [Vec<bool>],
) -> ((usize, usize), Vec<Vec2>) {
    let other = |e: Edge, (i, j): (usize, usize)| {
        let [a, b] = StreetGrid::ends(e);
        if a == (i, j) { b } else { a }
    };
    let mut via = Vec::new();
    let mut e = e0;
    let mut at = start;
    let end;
    loop {
        match e {
            Edge::H(a, b) => used_h[a][b] = true,
            Edge::V(a, b) => used_v[a][b] = true,
        }
        let next = other(e, at);
        if is_j(next.0, next.1) {
            end = next;
            break;
        }
        // Degree-2 node: continue on its other edge; a corner becomes a via point.
        let e2 = plan
            .incident(next.0, next.1)
            .into_iter()
            .find(|&x| x != e && plan.has(x))
            .unwrap_or(e);
        let straight = matches!(
            (e, e2),
            (Edge::H(..), Edge::H(..)) | (Edge::V(..), Edge::V(..))
        );
        if !straight {
            via.push(pos(next.0, next.1));
        }
        at = next;
        e = e2;
    }
    (end, via)
}

/// The layout of a generated town: deterministic in `(params, seed)`.
pub fn generate_layout(params: &GenParams, seed: u64) -> Result<Layout, TownError> {
    let town = generate(params, seed)?;
    Ok(town
        .layout
        .clone()
        .unwrap_or_else(|| Layout::new(&town.name)))
}

/// Generates a valid town. Retries a few plans (from seeds derived from `seed`) if one is
/// unusable; every town returned has passed the same validation as a layout file.
pub(crate) fn generate(params: &GenParams, seed: u64) -> Result<Town, TownError> {
    params.check()?;
    let target = params.target_km * 1000.0;
    // Draw plans from seeds derived from `seed`; take the first within 15 % of the target
    // length, or the closest of the first few.
    let mut candidates: Vec<(f64, StreetGrid)> = Vec::new();
    for attempt in 0..32u64 {
        let sub = seed.wrapping_add(attempt.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let mut rng = ChaCha8Rng::seed_from_u64(sub);
        let Some(plan) = plan(params, &mut rng) else {
            continue;
        };
        let miss = (plan.total_len() / target).ln().abs();
        candidates.push((miss, plan));
        if miss < (1.15f64).ln() || candidates.len() >= 8 {
            break;
        }
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut last_err = None;
    for (_, plan) in &candidates {
        let layout = to_layout(plan, params, seed);
        match Town::from_layout(&layout) {
            Ok(t) => return Ok(t),
            Err(e) => last_err = Some(e),
        }
    }
    Err(last_err.unwrap_or_else(|| {
        TownError::BadParams(format!(
            "no usable plan for seed {seed} with these parameters"
        ))
    }))
}
