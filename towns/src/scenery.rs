//! Automatic props: buildings behind the sidewalks, street-light poles on them, a wall
//! around the town. Deterministic in the layout and `Scenery::seed`; never on the road.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::Vec2;
use crate::geom::{self, add, dist, left, lerp, scale};
use crate::layout::{PropKind, Scenery};
use crate::town::{Area, Prop, Town};

/// Probe points on a footprint: its outline every ~2 m and its centre.
fn probes(p: &Prop) -> Vec<Vec2> {
    let c = p.corners();
    let mut out = vec![p.center];
    for k in 0..4 {
        let (a, b) = (c[k], c[(k + 1) % 4]);
        let n = ((dist(a, b) / 2.0).ceil() as usize).max(1);
        for q in 0..n {
            out.push(lerp(a, b, q as f64 / n as f64));
        }
    }
    out
}

/// Whether two footprints overlap (separating axis test on the two boxes).
fn overlap(a: &Prop, b: &Prop) -> bool {
    let ra = geom::norm(a.half_extents);
    let rb = geom::norm(b.half_extents);
    if dist(a.center, b.center) > ra + rb {
        return false;
    }
    let ca = a.corners();
    let cb = b.corners();
    for axis_src in [a.yaw, b.yaw] {
        for axis in [geom::dir(axis_src), left(geom::dir(axis_src))] {
            let proj = |cs: &[Vec2; 4]| {
                let v: Vec<f64> = cs.iter().map(|c| geom::dot(*c, axis)).collect();
                (
                    v.iter().copied().fold(f64::INFINITY, f64::min),
                    v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                )
            };
            let (a0, a1) = proj(&ca);
            let (b0, b1) = proj(&cb);
            if a1 < b0 || b1 < a0 {
                return false;
            }
        }
    }
    true
}

/// Places the automatic props of a built town (before its own props are set).
pub(crate) fn place(town: &Town, sc: &Scenery) -> Vec<Prop> {
    let mut rng = ChaCha8Rng::seed_from_u64(sc.seed);
    let mut buildings: Vec<Prop> = Vec::new();
    let mut poles: Vec<Prop> = Vec::new();
    for road in &town.roads {
        let half = road.width() / 2.0;
        let sw = road.sidewalk_width;
        let cl = &road.centerline;
        let len = cl.length();
        for side in [1.0f64, -1.0] {
            if sc.buildings {
                let mut s = rng.random_range(1.0..4.0);
                while s < len {
                    let l = rng.random_range(10.0..24.0);
                    let depth = rng.random_range(8.0..18.0);
                    let gap = rng.random_range(1.5..4.0);
                    let sm = s + l / 2.0;
                    if sm > len {
                        break;
                    }
                    let h = cl.heading_at(sm);
                    let p = cl.point_at(sm);
                    let n = left(geom::dir(h));
                    let off = half + sw + gap + depth / 2.0;
                    let prop = Prop {
                        kind: PropKind::Building,
                        center: add(p, scale(n, side * off)),
                        half_extents: [l / 2.0, depth / 2.0],
                        yaw: h,
                        height: rng.random_range(8.0..30.0),
                    };
                    let free = probes(&prop).iter().all(|q| town.area(*q) == Area::Offroad)
                        && !buildings.iter().any(|b| overlap(b, &prop));
                    if free {
                        buildings.push(prop);
                        s += l + rng.random_range(1.0..5.0);
                    } else {
                        s += 3.0;
                    }
                }
            }
            if sc.poles && sw > 0.6 {
                let mut s = rng.random_range(5.0..15.0);
                while s < len - 2.0 {
                    let h = cl.heading_at(s);
                    let p = cl.point_at(s);
                    let n = left(geom::dir(h));
                    let prop = Prop {
                        kind: PropKind::Pole,
                        center: add(p, scale(n, side * (half + sw - 0.35))),
                        half_extents: [0.15, 0.15],
                        yaw: h,
                        height: 6.0,
                    };
                    if probes(&prop)
                        .iter()
                        .all(|q| town.area(*q) == Area::Sidewalk)
                    {
                        poles.push(prop);
                    }
                    s += rng.random_range(25.0..35.0);
                }
            }
        }
    }
    let mut props = buildings;
    props.append(&mut poles);
    if sc.walls {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let mut grow = |p: Vec2| {
            lo = [lo[0].min(p[0]), lo[1].min(p[1])];
            hi = [hi[0].max(p[0]), hi[1].max(p[1])];
        };
        for s in town.road_edges.iter().chain(town.sidewalk_edges.iter()) {
            grow(s.a);
            grow(s.b);
        }
        for p in &props {
            for c in p.corners() {
                grow(c);
            }
        }
        if lo[0].is_finite() {
            let m = 8.0;
            let t = 0.5;
            let (x0, y0, x1, y1) = (lo[0] - m, lo[1] - m, hi[0] + m, hi[1] + m);
            let (w, h) = (x1 - x0, y1 - y0);
            let wall = |center: Vec2, len: f64, yaw: f64| Prop {
                kind: PropKind::Wall,
                center,
                half_extents: [len / 2.0, t / 2.0],
                yaw,
                height: 3.0,
            };
            let half_pi = std::f64::consts::FRAC_PI_2;
            props.push(wall([x0 + w / 2.0, y0], w + t, 0.0));
            props.push(wall([x0 + w / 2.0, y1], w + t, 0.0));
            props.push(wall([x0, y0 + h / 2.0], h + t, half_pi));
            props.push(wall([x1, y0 + h / 2.0], h + t, half_pi));
        }
    }
    props
}
