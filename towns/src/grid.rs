//! A uniform grid over the lane segments for the per-step nearest-lane queries.
//!
//! Each cell lists the only segments that can be nearest to some point of the cell: with
//! `d0` the distance from the cell centre to its nearest segment and `h` the cell's half
//! diagonal, every point of the cell has a segment within `d0 + h`, so a segment farther
//! than `d0 + 2h` from the centre can never be the nearest. A second, wider list (`WIDE`
//! metres more) answers "nearest segment with a suitable heading" whenever that segment is
//! within `d0 + h + WIDE` of the point, which covers the opposite lane of a road. A query
//! scans one cell's list. The grid is built from the R-tree on first use.

use crate::Vec2;
use crate::geom::closest_on_segment;
use crate::town::LaneSeg;

/// Cell side, metres.
const CELL: f64 = 3.0;
/// Extra reach of the wide lists, metres.
const WIDE: f64 = 8.0;
/// Cells farther than this from every lane segment have no lists, metres.
const FAR: f64 = 20.0;
/// Largest grid, cells (beyond it the R-tree answers alone).
const MAX_CELLS: usize = 2_000_000;

#[derive(Debug)]
struct Lists {
    /// Per cell: start of its candidates in `items` (length cells + 1).
    offsets: Vec<u32>,
    items: Vec<u32>,
}

impl Lists {
    fn new(cells: usize) -> Lists {
        let mut offsets = Vec::with_capacity(cells + 1);
        offsets.push(0);
        Lists {
            offsets,
            items: Vec::new(),
        }
    }
    fn close_cell(&mut self) {
        self.offsets.push(self.items.len() as u32);
    }
    fn of(&self, c: usize) -> &[u32] {
        &self.items[self.offsets[c] as usize..self.offsets[c + 1] as usize]
    }
}

#[derive(Debug)]
pub(crate) struct LaneGrid {
    origin: Vec2,
    nx: usize,
    ny: usize,
    /// Per cell: `d0 + h`, a distance within which every point of the cell has a segment.
    bound: Vec<f64>,
    near: Lists,
    wide: Lists,
}

impl LaneGrid {
    /// Builds the grid over `lo..hi` from the lane segments (items refer to their index in
    /// `segs`, which is [`LaneSeg::idx`]). Cells farther than `FAR` from every segment get no
    /// lists: queries there go to the R-tree.
    pub(crate) fn build(segs: &[LaneSeg], lo: Vec2, hi: Vec2) -> Option<LaneGrid> {
        let nx = (((hi[0] - lo[0]) / CELL).ceil() as usize).max(1);
        let ny = (((hi[1] - lo[1]) / CELL).ceil() as usize).max(1);
        let cells = nx.checked_mul(ny)?;
        if cells > MAX_CELLS || segs.is_empty() {
            return None;
        }
        let h = CELL * std::f64::consts::SQRT_2 / 2.0;
        let center = |i: usize, j: usize| {
            [
                lo[0] + (i as f64 + 0.5) * CELL,
                lo[1] + (j as f64 + 0.5) * CELL,
            ]
        };
        // Cells whose centres lie within `r` of a segment's bounding box.
        let span = |s: &LaneSeg, r: f64| {
            let cl = |v: f64, o: f64, n: usize| {
                (((v - o) / CELL - 0.5).floor().max(0.0) as usize).min(n - 1)
            };
            let ch = |v: f64, o: f64, n: usize| {
                (((v - o) / CELL - 0.5).ceil().max(0.0) as usize).min(n - 1)
            };
            (
                cl(s.a[0].min(s.b[0]) - r, lo[0], nx),
                ch(s.a[0].max(s.b[0]) + r, lo[0], nx),
                cl(s.a[1].min(s.b[1]) - r, lo[1], ny),
                ch(s.a[1].max(s.b[1]) + r, lo[1], ny),
            )
        };
        // Pass 1: distance from each cell centre to its nearest segment (within FAR).
        let mut d0 = vec![f64::INFINITY; cells];
        for s in segs {
            let (i0, i1, j0, j1) = span(s, FAR);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let d = closest_on_segment(s.a, s.b, center(i, j)).1.sqrt();
                    let c = j * nx + i;
                    if d <= FAR && d < d0[c] {
                        d0[c] = d;
                    }
                }
            }
        }
        // Pass 2: the candidate lists, in segment order.
        let reach = FAR + 2.0 * h + WIDE + 1e-6;
        let mut near_lists: Vec<Vec<u32>> = vec![Vec::new(); cells];
        let mut wide_lists: Vec<Vec<u32>> = vec![Vec::new(); cells];
        for s in segs {
            let (i0, i1, j0, j1) = span(s, reach);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let c = j * nx + i;
                    if !d0[c].is_finite() {
                        continue;
                    }
                    let d = closest_on_segment(s.a, s.b, center(i, j)).1.sqrt();
                    let r_near = d0[c] + 2.0 * h + 1e-6;
                    if d <= r_near + WIDE {
                        wide_lists[c].push(s.idx);
                        if d <= r_near {
                            near_lists[c].push(s.idx);
                        }
                    }
                }
            }
        }
        let flatten = |lists: Vec<Vec<u32>>| {
            let mut l = Lists::new(cells);
            for v in lists {
                l.items.extend_from_slice(&v);
                l.close_cell();
            }
            l
        };
        Some(LaneGrid {
            origin: lo,
            nx,
            ny,
            bound: d0.iter().map(|d| d + h).collect(),
            near: flatten(near_lists),
            wide: flatten(wide_lists),
        })
    }

    fn cell(&self, p: Vec2) -> Option<usize> {
        let fx = (p[0] - self.origin[0]) / CELL;
        let fy = (p[1] - self.origin[1]) / CELL;
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        let (i, j) = (fx as usize, fy as usize);
        (i < self.nx && j < self.ny).then_some(j * self.nx + i)
    }

    /// Index (into the segment list) of the nearest segment, if `p` is inside the grid.
    pub(crate) fn nearest(&self, segs: &[LaneSeg], p: Vec2) -> Option<usize> {
        let c = self.cell(p)?;
        if !self.bound[c].is_finite() {
            return None;
        }
        let mut best = f64::INFINITY;
        let mut best_k = None;
        for &k in self.near.of(c) {
            let s = &segs[k as usize];
            let d2 = closest_on_segment(s.a, s.b, p).1;
            if d2 < best {
                best = d2;
                best_k = Some(k as usize);
            }
        }
        best_k
    }

    /// The nearest segment passing `accept` and the distance to the nearest segment of all,
    /// if the grid can vouch for the first (it lies within the cell's wide bound); `None`
    /// otherwise (ask the R-tree).
    pub(crate) fn nearest_where(
        &self,
        segs: &[LaneSeg],
        p: Vec2,
        accept: impl Fn(&LaneSeg) -> bool,
    ) -> Option<(usize, f64)> {
        let c = self.cell(p)?;
        if !self.bound[c].is_finite() {
            return None;
        }
        let mut best_all = f64::INFINITY;
        let mut best = f64::INFINITY;
        let mut best_k = None;
        for &k in self.wide.of(c) {
            let s = &segs[k as usize];
            let d2 = closest_on_segment(s.a, s.b, p).1;
            best_all = best_all.min(d2);
            if d2 < best && accept(s) {
                best = d2;
                best_k = Some(k as usize);
            }
        }
        let bound = self.bound[c] + WIDE;
        match best_k {
            Some(k) if best <= bound * bound => Some((k, best_all.sqrt())),
            _ => None,
        }
    }
}
