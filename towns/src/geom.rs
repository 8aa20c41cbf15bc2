//! Plane geometry: 2-D vector helpers, [`Polyline`] and [`Segment`].
//!
//! Everything is in metres and radians, in the ground plane (x east, y north); headings are
//! counter-clockwise from +x.

use serde::{Deserialize, Serialize};

use crate::Vec2;

/// `a + b`.
#[inline]
pub fn add(a: Vec2, b: Vec2) -> Vec2 {
    [a[0] + b[0], a[1] + b[1]]
}

/// `a - b`.
#[inline]
pub fn sub(a: Vec2, b: Vec2) -> Vec2 {
    [a[0] - b[0], a[1] - b[1]]
}

/// `a * k`.
#[inline]
pub fn scale(a: Vec2, k: f64) -> Vec2 {
    [a[0] * k, a[1] * k]
}

/// Dot product.
#[inline]
pub fn dot(a: Vec2, b: Vec2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// 2-D cross product (z of the 3-D cross product): positive when `b` is left of `a`.
#[inline]
pub fn cross(a: Vec2, b: Vec2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Euclidean length.
#[inline]
pub fn norm(a: Vec2) -> f64 {
    a[0].hypot(a[1])
}

/// Distance between two points.
#[inline]
pub fn dist(a: Vec2, b: Vec2) -> f64 {
    norm(sub(a, b))
}

/// Unit vector of a heading.
#[inline]
pub fn dir(heading: f64) -> Vec2 {
    let (s, c) = heading.sin_cos();
    [c, s]
}

/// Heading of a vector.
#[inline]
pub fn heading_of(v: Vec2) -> f64 {
    v[1].atan2(v[0])
}

/// Left normal (the vector turned by +90 degrees).
#[inline]
pub fn left(v: Vec2) -> Vec2 {
    [-v[1], v[0]]
}

/// `a + (b - a) * t`.
#[inline]
pub fn lerp(a: Vec2, b: Vec2, t: f64) -> Vec2 {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
}

/// An angle wrapped to `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a % two_pi;
    if r <= -std::f64::consts::PI {
        r += two_pi;
    } else if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

/// Normalised vector; the zero vector stays zero.
pub fn normalize(v: Vec2) -> Vec2 {
    let n = norm(v);
    if n > 0.0 {
        scale(v, 1.0 / n)
    } else {
        [0.0, 0.0]
    }
}

/// Closest point of segment `a`-`b` to `p`: (parameter t in [0, 1], squared distance).
#[inline]
pub fn closest_on_segment(a: Vec2, b: Vec2, p: Vec2) -> (f64, f64) {
    let ab = sub(b, a);
    let l2 = dot(ab, ab);
    let t = if l2 > 0.0 {
        (dot(sub(p, a), ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = add(a, scale(ab, t));
    let d = sub(p, q);
    (t, dot(d, d))
}

/// Whether the closed segments `a`-`b` and `c`-`d` intersect, with the intersection point
/// for proper crossings (collinear overlaps report the first shared end point found).
pub fn segments_intersect(a: Vec2, b: Vec2, c: Vec2, d: Vec2) -> Option<Vec2> {
    let r = sub(b, a);
    let s = sub(d, c);
    let denom = cross(r, s);
    let qp = sub(c, a);
    if denom.abs() < 1e-12 {
        // Parallel: only collinear overlaps count.
        if cross(qp, r).abs() > 1e-9 {
            return None;
        }
        let rr = dot(r, r);
        if rr == 0.0 {
            return None;
        }
        let t0 = dot(qp, r) / rr;
        let t1 = t0 + dot(s, r) / rr;
        let (lo, hi) = if t0 < t1 { (t0, t1) } else { (t1, t0) };
        if hi < 0.0 || lo > 1.0 {
            return None;
        }
        return Some(add(a, scale(r, lo.max(0.0))));
    }
    let t = cross(qp, s) / denom;
    let u = cross(qp, r) / denom;
    if (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u) {
        Some(add(a, scale(r, t)))
    } else {
        None
    }
}

/// Whether `p` lies inside the simple polygon `poly` (even-odd rule; any orientation).
pub fn point_in_polygon(poly: &[Vec2], p: Vec2) -> bool {
    let mut inside = false;
    let n = poly.len();
    if n < 3 {
        return false;
    }
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// A straight piece of a line: from `a` to `b`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// Start point, metres.
    pub a: Vec2,
    /// End point, metres.
    pub b: Vec2,
}

impl Segment {
    /// Length, metres.
    pub fn length(&self) -> f64 {
        dist(self.a, self.b)
    }
}

/// A polyline with its cumulative arc length: a lane centerline, a route path.
///
/// Arc length `s` runs from 0 at the first point to [`Polyline::length`] at the last; queries
/// clamp `s` to that range.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Polyline {
    points: Vec<Vec2>,
    cum: Vec<f64>,
}

impl Polyline {
    /// A polyline through `points`. Consecutive duplicates are dropped; a polyline keeps at
    /// least one point (an empty input gives the single point (0, 0)).
    pub fn new(points: Vec<Vec2>) -> Polyline {
        let mut pts: Vec<Vec2> = Vec::with_capacity(points.len());
        for p in points {
            if pts.last().is_none_or(|q| dist(*q, p) > 1e-9) {
                pts.push(p);
            }
        }
        if pts.is_empty() {
            pts.push([0.0, 0.0]);
        }
        let mut cum = Vec::with_capacity(pts.len());
        let mut s = 0.0;
        cum.push(0.0);
        for w in pts.windows(2) {
            s += dist(w[0], w[1]);
            cum.push(s);
        }
        Polyline { points: pts, cum }
    }

    /// The vertices.
    pub fn points(&self) -> &[Vec2] {
        &self.points
    }

    /// Cumulative arc length at each vertex, metres (same length as [`Polyline::points`]).
    pub fn cumulative(&self) -> &[f64] {
        &self.cum
    }

    /// Total length, metres.
    pub fn length(&self) -> f64 {
        *self.cum.last().unwrap_or(&0.0)
    }

    /// Index of the segment holding arc length `s` (clamped).
    pub fn segment_at(&self, s: f64) -> usize {
        let n = self.points.len();
        if n < 2 {
            return 0;
        }
        let i = self.cum.partition_point(|&c| c <= s);
        i.saturating_sub(1).min(n - 2)
    }

    /// The point at arc length `s` (clamped to the polyline).
    pub fn point_at(&self, s: f64) -> Vec2 {
        if self.points.len() < 2 {
            return self.points[0];
        }
        let i = self.segment_at(s);
        let l = self.cum[i + 1] - self.cum[i];
        let t = if l > 0.0 {
            ((s - self.cum[i]) / l).clamp(0.0, 1.0)
        } else {
            0.0
        };
        lerp(self.points[i], self.points[i + 1], t)
    }

    /// Heading (radians, CCW from +x) of the segment at arc length `s` (clamped).
    pub fn heading_at(&self, s: f64) -> f64 {
        if self.points.len() < 2 {
            return 0.0;
        }
        let i = self.segment_at(s);
        heading_of(sub(self.points[i + 1], self.points[i]))
    }

    /// Closest point to `p`: (s, signed lateral offset (+ = left of direction), heading,
    /// distance). A linear scan over the segments.
    pub fn project(&self, p: Vec2) -> (f64, f64, f64, f64) {
        self.project_range(p, 0, self.points.len().saturating_sub(1))
    }

    /// [`Polyline::project`] restricted to the segments of arc length in `[s0, s1]`.
    pub fn project_window(&self, p: Vec2, s0: f64, s1: f64) -> (f64, f64, f64, f64) {
        let i0 = self.segment_at(s0);
        let i1 = self.segment_at(s1) + 1;
        self.project_range(p, i0, i1)
    }

    /// Projection onto segment `i`.
    pub(crate) fn project_segment(&self, i: usize, p: Vec2) -> (f64, f64, f64, f64) {
        let (a, b) = (self.points[i], self.points[i + 1]);
        let (t, d2) = closest_on_segment(a, b, p);
        let ab = sub(b, a);
        let s = self.cum[i] + t * (self.cum[i + 1] - self.cum[i]);
        let h = heading_of(ab);
        let q = lerp(a, b, t);
        let d = d2.sqrt();
        let c = cross(ab, sub(p, q));
        let lateral = if c >= 0.0 { d } else { -d };
        (s, lateral, h, d)
    }

    fn project_range(&self, p: Vec2, i0: usize, i1: usize) -> (f64, f64, f64, f64) {
        if self.points.len() < 2 {
            let d = dist(self.points[0], p);
            return (0.0, 0.0, 0.0, d);
        }
        let mut best_i = i0;
        let mut best = f64::INFINITY;
        for i in i0..i1.min(self.points.len() - 1) {
            let (_, d2) = closest_on_segment(self.points[i], self.points[i + 1], p);
            if d2 < best {
                best = d2;
                best_i = i;
            }
        }
        self.project_segment(best_i, p)
    }

    /// The part between arc lengths `s0 <= s1` (clamped) as a new polyline.
    pub fn slice(&self, s0: f64, s1: f64) -> Polyline {
        let s0 = s0.clamp(0.0, self.length());
        let s1 = s1.clamp(s0, self.length());
        let mut pts = vec![self.point_at(s0)];
        for (i, &c) in self.cum.iter().enumerate() {
            if c > s0 && c < s1 {
                pts.push(self.points[i]);
            }
        }
        pts.push(self.point_at(s1));
        Polyline::new(pts)
    }

    /// The same points in reverse order.
    pub fn reversed(&self) -> Polyline {
        let mut pts = self.points.clone();
        pts.reverse();
        Polyline::new(pts)
    }

    /// Segments between consecutive points.
    pub fn segments(&self) -> impl Iterator<Item = Segment> + '_ {
        self.points.windows(2).map(|w| Segment { a: w[0], b: w[1] })
    }
}

/// Points of a cubic Bezier curve, `n + 1` samples including both ends.
pub fn cubic_bezier(p0: Vec2, p1: Vec2, p2: Vec2, p3: Vec2, n: usize) -> Vec<Vec2> {
    let n = n.max(1);
    (0..=n)
        .map(|k| {
            let t = k as f64 / n as f64;
            let u = 1.0 - t;
            let (a, b, c, d) = (u * u * u, 3.0 * u * u * t, 3.0 * u * t * t, t * t * t);
            [
                a * p0[0] + b * p1[0] + c * p2[0] + d * p3[0],
                a * p0[1] + b * p1[1] + c * p2[1] + d * p3[1],
            ]
        })
        .collect()
}

/// A smooth transition from `p0` heading `h0` to `p3` heading `h3`: a cubic Bezier whose
/// handles make it close to a circular arc when the two tangents meet ahead of both ends,
/// and a straight line (or a gentle S-curve) when they are parallel. Sampled so that the
/// heading turns by at most about 3 degrees per segment, with segments of at most
/// `max(step, 5)` metres.
pub fn smooth_transition(p0: Vec2, h0: f64, p3: Vec2, h3: f64, step: f64) -> Vec<Vec2> {
    let d0 = dir(h0);
    let d3 = dir(h3);
    let chord = dist(p0, p3);
    let phi = wrap_angle(h3 - h0).abs();
    let (mut k0, mut k3) = (chord / 3.0, chord / 3.0);
    if phi > 10f64.to_radians() && phi < 179f64.to_radians() {
        // Intersection of the tangent lines p0 + a d0 and p3 - b d3.
        let den = cross(d0, d3);
        if den.abs() > 1e-9 {
            let w = sub(p3, p0);
            let a = cross(w, d3) / den;
            let b = -cross(w, d0) / den;
            if a > 0.0 && b > 0.0 {
                let ratio = (4.0 / 3.0) * (phi / 4.0).tan() / (phi / 2.0).tan();
                k0 = a * ratio;
                k3 = b * ratio;
            }
        }
    }
    let p1 = add(p0, scale(d0, k0));
    let p2 = sub(p3, scale(d3, k3));
    // Enough segments that the heading turns by at most about 3 degrees per segment and no
    // segment is longer than `step`... or 5 m on straight stretches.
    let fine = cubic_bezier(p0, p1, p2, p3, 64);
    let mut turn = 0.0;
    let mut len = 0.0;
    for w in fine.windows(3) {
        turn += wrap_angle(heading_of(sub(w[2], w[1])) - heading_of(sub(w[1], w[0]))).abs();
    }
    for w in fine.windows(2) {
        len += dist(w[0], w[1]);
    }
    let by_angle = (turn / 3f64.to_radians()).ceil() as usize;
    let by_len = (len / step.max(5.0)).ceil() as usize;
    cubic_bezier(p0, p1, p2, p3, by_angle.max(by_len).max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polyline_queries_on_a_straight_line() {
        let pl = Polyline::new(vec![[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [20.0, 0.0]]);
        assert_eq!(pl.points().len(), 3);
        assert!((pl.length() - 20.0).abs() < 1e-12);
        assert_eq!(pl.point_at(15.0), [15.0, 0.0]);
        assert_eq!(pl.point_at(-3.0), [0.0, 0.0]);
        let (s, lat, h, d) = pl.project([12.0, 3.0]);
        assert!((s - 12.0).abs() < 1e-12 && (lat - 3.0).abs() < 1e-12);
        assert!(h.abs() < 1e-12 && (d - 3.0).abs() < 1e-12);
        let (_, lat, _, _) = pl.project([5.0, -2.0]);
        assert!((lat + 2.0).abs() < 1e-12);
    }

    #[test]
    fn slice_and_reverse() {
        let pl = Polyline::new(vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]);
        let sl = pl.slice(5.0, 15.0);
        assert!((sl.length() - 10.0).abs() < 1e-12);
        assert_eq!(sl.points(), &[[5.0, 0.0], [10.0, 0.0], [10.0, 5.0]]);
        assert_eq!(pl.reversed().points()[0], [10.0, 10.0]);
    }

    #[test]
    fn intersections_and_polygons() {
        assert!(segments_intersect([0.0, 0.0], [2.0, 2.0], [0.0, 2.0], [2.0, 0.0]).is_some());
        assert!(segments_intersect([0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]).is_none());
        let sq = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert!(point_in_polygon(&sq, [0.5, 0.5]));
        assert!(!point_in_polygon(&sq, [1.5, 0.5]));
    }

    #[test]
    fn quarter_turn_is_close_to_a_circle() {
        let pts = smooth_transition(
            [10.0, 0.0],
            std::f64::consts::FRAC_PI_2,
            [0.0, 10.0],
            std::f64::consts::PI,
            0.5,
        );
        for p in pts {
            assert!((norm(p) - 10.0).abs() < 0.05, "{p:?}");
        }
    }
}
