//! Plan view geometry: the road reference line at any `s` (line, arc, clothoid spiral,
//! poly3, paramPoly3), and the lateral frame (`t` to the left of the reference line).

use super::model::{Geometry, Shape};
use crate::Vec2;

/// Sub-steps per metre of the numerical integrals (spirals, poly3 arc length).
const STEPS_PER_M: f64 = 4.0;
/// Most sub-steps of one integral.
const MAX_STEPS: usize = 4000;

/// A point of the reference line: position and heading (radians, CCW from +x).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Pose {
    pub(crate) p: Vec2,
    pub(crate) hdg: f64,
}

impl Pose {
    /// The point `t` metres to the left.
    pub(crate) fn at_t(&self, t: f64) -> Vec2 {
        [
            self.p[0] - t * self.hdg.sin(),
            self.p[1] + t * self.hdg.cos(),
        ]
    }
}

/// A road's reference line: its geometries sorted by `s`, with what each needs precomputed
/// (poly3: the arc length of `u`).
pub(crate) struct RefLine {
    geoms: Vec<(Geometry, Vec<(f64, f64)>)>,
}

impl RefLine {
    pub(crate) fn new(geoms: &[Geometry]) -> RefLine {
        RefLine {
            geoms: geoms
                .iter()
                .map(|g| {
                    let table = match g.shape {
                        Shape::Poly3 { b, c, d, .. } => poly3_table(b, c, d, g.length),
                        _ => Vec::new(),
                    };
                    (*g, table)
                })
                .collect(),
        }
    }

    /// Starts of the geometries (`s` where the shape changes), for sampling.
    pub(crate) fn breaks(&self) -> impl Iterator<Item = (f64, f64, &Shape)> + '_ {
        self.geoms.iter().map(|(g, _)| (g.s, g.length, &g.shape))
    }

    /// The reference line at `s` (clamped to the geometry holding it).
    pub(crate) fn pose(&self, s: f64) -> Pose {
        let k = self
            .geoms
            .partition_point(|(g, _)| g.s <= s + 1e-9)
            .saturating_sub(1);
        let (g, table) = &self.geoms[k];
        let ds = (s - g.s).clamp(0.0, g.length);
        local(g, table, ds)
    }
}

/// The pose `ds` metres along geometry `g`.
fn local(g: &Geometry, table: &[(f64, f64)], ds: f64) -> Pose {
    let (c, sn) = (g.hdg.cos(), g.hdg.sin());
    // Local (u, v) and heading in the geometry's frame.
    let (u, v, h) = match g.shape {
        Shape::Line => (ds, 0.0, 0.0),
        Shape::Arc { curvature: k } => {
            if k.abs() < 1e-12 {
                (ds, 0.0, 0.0)
            } else {
                let h = k * ds;
                (h.sin() / k, (1.0 - h.cos()) / k, h)
            }
        }
        Shape::Spiral { start, end } => {
            let rate = (end - start) / g.length;
            let theta = |x: f64| start * x + 0.5 * rate * x * x;
            let n = ((ds * STEPS_PER_M).ceil() as usize).clamp(2, MAX_STEPS) & !1;
            let hstep = ds / n as f64;
            // Simpson's rule on cos/sin of the heading.
            let (mut su, mut sv) = (0.0, 0.0);
            for i in 0..=n {
                let w = if i == 0 || i == n {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                let th = theta(i as f64 * hstep);
                su += w * th.cos();
                sv += w * th.sin();
            }
            (su * hstep / 3.0, sv * hstep / 3.0, theta(ds))
        }
        Shape::Poly3 { a, b, c, d } => {
            let u = poly3_u(table, ds);
            let v = a + u * (b + u * (c + u * d));
            let dv = b + u * (2.0 * c + 3.0 * d * u);
            (u, v, dv.atan())
        }
        Shape::ParamPoly3 { u, v, normalized } => {
            let p = if normalized { ds / g.length } else { ds };
            let f = |k: &[f64; 4]| k[0] + p * (k[1] + p * (k[2] + p * k[3]));
            let df = |k: &[f64; 4]| k[1] + p * (2.0 * k[2] + 3.0 * k[3] * p);
            let (du, dv) = (df(&u), df(&v));
            let h = if du.abs() + dv.abs() > 1e-12 {
                dv.atan2(du)
            } else {
                0.0
            };
            (f(&u), f(&v), h)
        }
    };
    Pose {
        p: [g.x + c * u - sn * v, g.y + sn * u + c * v],
        hdg: g.hdg + h,
    }
}

/// Arc length -> u of a poly3 `v(u)`, as (arc length, u) pairs up to `length`.
fn poly3_table(b: f64, c: f64, d: f64, length: f64) -> Vec<(f64, f64)> {
    let speed = |u: f64| {
        let dv = b + u * (2.0 * c + 3.0 * d * u);
        (1.0 + dv * dv).sqrt()
    };
    let n = ((length * STEPS_PER_M).ceil() as usize).clamp(8, MAX_STEPS);
    let du = length / n as f64;
    let mut table = vec![(0.0, 0.0)];
    let (mut s, mut u) = (0.0, 0.0);
    // Walk in u until the arc length reaches `length` (u <= length always: speed >= 1).
    while s < length && table.len() <= MAX_STEPS {
        let ds = du / 6.0 * (speed(u) + 4.0 * speed(u + du / 2.0) + speed(u + du));
        if !ds.is_finite() {
            break;
        }
        s += ds;
        u += du;
        table.push((s, u));
    }
    table
}

/// The u of a poly3 at arc length `ds`.
fn poly3_u(table: &[(f64, f64)], ds: f64) -> f64 {
    let k = table.partition_point(|&(s, _)| s <= ds);
    if k == 0 {
        return 0.0;
    }
    if k >= table.len() {
        return table.last().map_or(0.0, |&(_, u)| u);
    }
    let (s0, u0) = table[k - 1];
    let (s1, u1) = table[k];
    if s1 > s0 {
        u0 + (u1 - u0) * (ds - s0) / (s1 - s0)
    } else {
        u0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geom(shape: Shape, length: f64) -> Geometry {
        Geometry {
            s: 0.0,
            x: 1.0,
            y: 2.0,
            hdg: 0.5,
            length,
            shape,
            pos: 0,
        }
    }

    #[test]
    fn shapes_agree_where_they_coincide() {
        let l = 30.0;
        let arc = RefLine::new(&[geom(Shape::Arc { curvature: 0.05 }, l)]);
        let spiral = RefLine::new(&[geom(
            Shape::Spiral {
                start: 0.05,
                end: 0.05,
            },
            l,
        )]);
        let line = RefLine::new(&[geom(Shape::Line, l)]);
        let poly = RefLine::new(&[geom(
            Shape::Poly3 {
                a: 0.0,
                b: 0.0,
                c: 0.0,
                d: 0.0,
            },
            l,
        )]);
        let pp = RefLine::new(&[geom(
            Shape::ParamPoly3 {
                u: [0.0, l, 0.0, 0.0],
                v: [0.0; 4],
                normalized: true,
            },
            l,
        )]);
        for s in [0.0, 7.5, 30.0] {
            let (a, b) = (arc.pose(s), spiral.pose(s));
            assert!((a.p[0] - b.p[0]).abs() < 1e-6 && (a.p[1] - b.p[1]).abs() < 1e-6);
            assert!((a.hdg - b.hdg).abs() < 1e-9);
            for other in [&poly, &pp] {
                let (a, b) = (line.pose(s), other.pose(s));
                assert!((a.p[0] - b.p[0]).abs() < 1e-6 && (a.p[1] - b.p[1]).abs() < 1e-6);
                assert!((a.hdg - b.hdg).abs() < 1e-9);
            }
        }
        // A quarter circle ends a radius away, turned by 90 degrees.
        let q = RefLine::new(&[Geometry {
            hdg: 0.0,
            x: 0.0,
            y: 0.0,
            ..geom(Shape::Arc { curvature: 0.1 }, 5.0 * std::f64::consts::PI)
        }]);
        let e = q.pose(5.0 * std::f64::consts::PI);
        assert!((e.p[0] - 10.0).abs() < 1e-9 && (e.p[1] - 10.0).abs() < 1e-9);
        // A clothoid from 0 to k over L turns by k L / 2.
        let c = RefLine::new(&[geom(
            Shape::Spiral {
                start: 0.0,
                end: 0.1,
            },
            20.0,
        )]);
        assert!((c.pose(20.0).hdg - 0.5 - 1.0).abs() < 1e-9);
        // poly3 v = u^2 / 100: arc length beyond the chord.
        let p = RefLine::new(&[Geometry {
            hdg: 0.0,
            x: 0.0,
            y: 0.0,
            ..geom(
                Shape::Poly3 {
                    a: 0.0,
                    b: 0.0,
                    c: 0.01,
                    d: 0.0,
                },
                20.0,
            )
        }]);
        let e = p.pose(20.0);
        // The arc length of y = x^2/100 from 0 to u is 20 at u = 19.51526 (closed form).
        assert!((e.p[0] - 19.51526).abs() < 1e-3, "{:?}", e.p);
        assert!((e.p[1] - e.p[0] * e.p[0] / 100.0).abs() < 1e-6);
    }
}
