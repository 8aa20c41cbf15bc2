//! A town as static Rerun geometry under `town/<name>`: the ground as surfaces (so the 3D view
//! reads like `ocirl town render`'s map), the painted and curb lines on top, and the props.
//!
//! | entity | archetype |
//! |---|---|
//! | `surface/lanes`, `surface/junctions`, `surface/sidewalks` | Mesh3D: [`Town::surface`]'s polygons, triangulated |
//! | `lane_lines` | LineStrips3D: lane boundaries (painted lines) |
//! | `road_edges` | LineStrips3D: road edges (the curbs) |
//! | `junctions` | LineStrips3D: each junction's outline |
//! | `props` | Boxes3D: every prop, its size and yaw |

use ocirl_towns::{Area, Town, Vec2};
use rerun::{RecordingStream, RecordingStreamResult};

/// Height of the drawn lane lines and outlines, m (just above the surfaces).
pub const LINE_Z: f32 = 0.03;
/// Heights of the surfaces, m: sidewalks under lanes under junctions, so that where two
/// pieces touch the nearer one wins without z-fighting.
const SIDEWALK_Z: f32 = 0.0;
const LANE_Z: f32 = 0.005;
const JUNCTION_Z: f32 = 0.01;

/// Logs `town` under `root` (`town/<name>`) as static entities.
pub fn log(rec: &RecordingStream, town: &Town, root: &str) -> RecordingStreamResult<()> {
    for (name, pick, z, rgb) in [
        (
            "sidewalks",
            (|a: &Area| *a == Area::Sidewalk) as fn(&Area) -> bool,
            SIDEWALK_Z,
            [190, 186, 176],
        ),
        (
            "lanes",
            |a: &Area| matches!(a, Area::Lane { .. }),
            LANE_Z,
            [62, 64, 68],
        ),
        (
            "junctions",
            |a: &Area| matches!(a, Area::Junction(_)),
            JUNCTION_Z,
            [76, 78, 82],
        ),
    ] {
        let (positions, triangles) = mesh(
            town.surface().filter(|p| pick(&p.area)).map(|p| p.polygon),
            z,
        );
        if triangles.is_empty() {
            continue;
        }
        rec.log_static(
            format!("{root}/surface/{name}"),
            &rerun::Mesh3D::new(positions)
                .with_triangle_indices(triangles)
                .with_albedo_factor(rerun::Rgba32::from_rgb(rgb[0], rgb[1], rgb[2])),
        )?;
    }
    let seg = |s: &ocirl_towns::Segment| {
        vec![
            [s.a[0] as f32, s.a[1] as f32, LINE_Z],
            [s.b[0] as f32, s.b[1] as f32, LINE_Z],
        ]
    };
    let lanes: Vec<Vec<[f32; 3]>> = town.lane_boundaries().iter().map(seg).collect();
    let edges: Vec<Vec<[f32; 3]>> = town.road_edges().iter().map(seg).collect();
    let junctions: Vec<Vec<[f32; 3]>> = town
        .junctions()
        .iter()
        .filter(|j| j.boundary.len() >= 2)
        .map(|j| {
            let mut strip: Vec<[f32; 3]> = j
                .boundary
                .iter()
                .map(|p| [p[0] as f32, p[1] as f32, LINE_Z])
                .collect();
            strip.push(strip[0]);
            strip
        })
        .collect();
    let props = town.props();
    let centers = props.iter().map(|p| {
        [
            p.center[0] as f32,
            p.center[1] as f32,
            0.5 * p.height as f32,
        ]
    });
    let halves = props.iter().map(|p| {
        [
            p.half_extents[0] as f32,
            p.half_extents[1] as f32,
            0.5 * p.height as f32,
        ]
    });
    let quats: Vec<rerun::Quaternion> = props.iter().map(|p| yaw_quat(p.yaw)).collect();
    rec.log_static(
        format!("{root}/lane_lines"),
        &rerun::LineStrips3D::new(lanes)
            .with_colors([rerun::Color::from_rgb(235, 235, 235)])
            .with_radii([0.06]),
    )?;
    rec.log_static(
        format!("{root}/road_edges"),
        &rerun::LineStrips3D::new(edges)
            .with_colors([rerun::Color::from_rgb(255, 150, 40)])
            .with_radii([0.1]),
    )?;
    rec.log_static(
        format!("{root}/junctions"),
        &rerun::LineStrips3D::new(junctions)
            .with_colors([rerun::Color::from_rgb(240, 220, 60)])
            .with_radii([0.08]),
    )?;
    rec.log_static(
        format!("{root}/props"),
        &rerun::Boxes3D::from_centers_and_half_sizes(centers, halves)
            .with_quaternions(quats)
            .with_colors([rerun::Color::from_unmultiplied_rgba(140, 100, 70, 160)])
            .with_fill_mode(rerun::FillMode::Solid),
    )
}

/// The rotation by `yaw` about z.
pub fn yaw_quat(yaw: f64) -> rerun::Quaternion {
    let h = 0.5 * yaw;
    rerun::Quaternion::from_xyzw([0.0, 0.0, h.sin() as f32, h.cos() as f32])
}

/// One mesh of `polygons` at height `z`: vertex positions and triangles.
fn mesh<'a>(polygons: impl Iterator<Item = &'a [Vec2]>, z: f32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let (mut positions, mut triangles) = (Vec::new(), Vec::new());
    for poly in polygons {
        let base = positions.len() as u32;
        positions.extend(poly.iter().map(|p| [p[0] as f32, p[1] as f32, z]));
        triangles.extend(
            triangulate(poly)
                .into_iter()
                .map(|t| t.map(|i| base + i as u32)),
        );
    }
    (positions, triangles)
}

/// Twice the signed area of `poly` (positive counter-clockwise).
fn signed_area2(poly: &[Vec2]) -> f64 {
    (0..poly.len())
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum()
}

/// `(b - a) x (c - a)`: positive when a, b, c turn left.
fn cross(a: Vec2, b: Vec2, c: Vec2) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// Triangles (vertex indices) covering the simple polygon `poly` by ear clipping: the town's
/// pieces are quads between two polylines, which may be slightly concave on tight curves,
/// and junction outlines. A degenerate remainder (collinear vertices) is fanned.
fn triangulate(poly: &[Vec2]) -> Vec<[usize; 3]> {
    let n = poly.len();
    if n < 3 {
        return Vec::new();
    }
    let ccw = signed_area2(poly) >= 0.0;
    let left = |a: usize, b: usize, c: usize| {
        let x = cross(poly[a], poly[b], poly[c]);
        if ccw { x > 0.0 } else { x < 0.0 }
    };
    let inside = |p: Vec2, a: usize, b: usize, c: usize| {
        let (d1, d2, d3) = (
            cross(poly[a], poly[b], p),
            cross(poly[b], poly[c], p),
            cross(poly[c], poly[a], p),
        );
        if ccw {
            d1 >= 0.0 && d2 >= 0.0 && d3 >= 0.0
        } else {
            d1 <= 0.0 && d2 <= 0.0 && d3 <= 0.0
        }
    };
    let mut idx: Vec<usize> = (0..n).collect();
    let mut out = Vec::with_capacity(n - 2);
    while idx.len() > 3 {
        let m = idx.len();
        let ear = (0..m).find(|&k| {
            let (a, b, c) = (idx[(k + m - 1) % m], idx[k], idx[(k + 1) % m]);
            left(a, b, c)
                && idx
                    .iter()
                    .filter(|&&v| v != a && v != b && v != c)
                    .all(|&v| {
                        poly[v] == poly[a]
                            || poly[v] == poly[b]
                            || poly[v] == poly[c]
                            || !inside(poly[v], a, b, c)
                    })
        });
        match ear {
            Some(k) => {
                out.push([idx[(k + m - 1) % m], idx[k], idx[(k + 1) % m]]);
                idx.remove(k);
            }
            None => break,
        }
    }
    // The last triangle, or a fan over what ear clipping could not cut (no valid ear:
    // collinear or self-touching vertices).
    for k in 1..idx.len().saturating_sub(1) {
        out.push([idx[0], idx[k], idx[k + 1]]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The summed area of the triangles.
    fn area(poly: &[Vec2], tris: &[[usize; 3]]) -> f64 {
        tris.iter()
            .map(|t| 0.5 * cross(poly[t[0]], poly[t[1]], poly[t[2]]).abs())
            .sum()
    }

    #[test]
    fn ear_clipping_covers_convex_and_concave_polygons_in_either_winding() {
        let square = vec![[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        // An L: concave at (1, 1).
        let ell = vec![
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 2.0],
            [0.0, 2.0],
        ];
        for poly in [square, ell] {
            let want = 0.5 * signed_area2(&poly).abs();
            for p in [poly.clone(), poly.iter().rev().copied().collect()] {
                let tris = triangulate(&p);
                assert_eq!(tris.len(), p.len() - 2, "{p:?}");
                assert!((area(&p, &tris) - want).abs() < 1e-12, "{p:?}: {tris:?}");
            }
        }
        assert!(triangulate(&[[0.0, 0.0], [1.0, 0.0]]).is_empty());
    }

    /// Whether two edges of `poly` that share no vertex cross.
    fn self_intersects(poly: &[Vec2]) -> bool {
        let n = poly.len();
        let crosses = |a: Vec2, b: Vec2, c: Vec2, d: Vec2| {
            cross(a, b, c) * cross(a, b, d) < 0.0 && cross(c, d, a) * cross(c, d, b) < 0.0
        };
        (0..n).any(|i| {
            (i + 2..n).any(|j| {
                (j + 1) % n != i && crosses(poly[i], poly[(i + 1) % n], poly[j], poly[(j + 1) % n])
            })
        })
    }

    #[test]
    fn every_town_surface_is_covered_by_its_meshes() {
        // Exactly covered: a triangle outside its polygon (a wrong ear, or the fan over a
        // concave remainder) would add area. CARLA's Town01 import has sidewalk quads that
        // fold over themselves at its tightest corners (a bow tie: area is not defined);
        // they are drawn as two triangles and left out of the sum.
        for spec in ["town1", "town2", "figure8", "seed:3", "carla:Town01"] {
            let town = Town::from_spec(spec).unwrap();
            let (mut want, mut got, mut folded) = (0.0, 0.0, 0);
            for p in town.surface() {
                if self_intersects(p.polygon) {
                    folded += 1;
                    continue;
                }
                want += 0.5 * signed_area2(p.polygon).abs();
                got += area(p.polygon, &triangulate(p.polygon));
            }
            assert!(want > 1000.0, "{spec}");
            assert!((got - want).abs() < 1e-6 * want, "{spec}: {got} vs {want}");
            assert!(spec.starts_with("carla") || folded == 0, "{spec}: {folded}");
        }
    }
}
