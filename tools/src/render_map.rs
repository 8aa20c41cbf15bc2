//! Top-down PNG maps of a town (tiny-skia): grass, sidewalks, asphalt, curbs, lane markings,
//! junction stop lines, props, and optionally a route.

use anyhow::{Context, Result};
use ocirl_towns::{Area, LaneKind, PropKind, Route, Segment, Town, Vec2};
use tiny_skia::{
    Color, FillRule, LineCap, LineJoin, Paint, PathBuilder, Pixmap, Stroke, StrokeDash, Transform,
};

/// Map options.
#[derive(Clone, Debug)]
pub struct MapStyle {
    /// Pixels per metre.
    pub scale: f64,
    /// Margin around the town's bounds, metres.
    pub margin: f64,
    /// Draw only this window `(min, max)` of the world, metres (default: the whole town).
    pub window: Option<(Vec2, Vec2)>,
}

impl Default for MapStyle {
    fn default() -> Self {
        MapStyle {
            scale: 2.0,
            margin: 5.0,
            window: None,
        }
    }
}

struct Canvas {
    pixmap: Pixmap,
    origin: Vec2,
    scale: f64,
    height: f64,
}

impl Canvas {
    fn px(&self, p: Vec2) -> (f32, f32) {
        (
            ((p[0] - self.origin[0]) * self.scale) as f32,
            (self.height - (p[1] - self.origin[1]) * self.scale) as f32,
        )
    }

    fn polygon(&mut self, pts: &[Vec2], color: Color, aa: bool) {
        let mut pb = PathBuilder::new();
        for (i, p) in pts.iter().enumerate() {
            let (x, y) = self.px(*p);
            if i == 0 {
                pb.move_to(x, y);
            } else {
                pb.line_to(x, y);
            }
        }
        pb.close();
        if let Some(path) = pb.finish() {
            self.fill(&path, color, aa);
        }
    }

    /// Fills a closed path (non-zero winding) in one colour.
    fn fill(&mut self, path: &tiny_skia::Path, color: Color, aa: bool) {
        let mut paint = Paint::default();
        paint.set_color(color);
        paint.anti_alias = aa;
        self.pixmap
            .fill_path(path, &paint, FillRule::Winding, Transform::identity(), None);
    }

    /// Strokes polylines made of chained segments; `width` in metres.
    fn lines(&mut self, chains: &[Vec<Vec2>], color: Color, width: f64, dash: Option<(f64, f64)>) {
        let mut pb = PathBuilder::new();
        for chain in chains {
            for (i, p) in chain.iter().enumerate() {
                let (x, y) = self.px(*p);
                if i == 0 {
                    pb.move_to(x, y);
                } else {
                    pb.line_to(x, y);
                }
            }
        }
        let Some(path) = pb.finish() else { return };
        let mut paint = Paint::default();
        paint.set_color(color);
        paint.anti_alias = true;
        let stroke = Stroke {
            width: (width * self.scale).max(0.6) as f32,
            line_cap: LineCap::Butt,
            line_join: LineJoin::Round,
            dash: dash.and_then(|(on, off)| {
                StrokeDash::new(
                    vec![(on * self.scale) as f32, (off * self.scale) as f32],
                    0.0,
                )
            }),
            ..Stroke::default()
        };
        self.pixmap
            .stroke_path(&path, &paint, &stroke, Transform::identity(), None);
    }

    fn dot(&mut self, p: Vec2, radius_m: f64, color: Color) {
        let (x, y) = self.px(p);
        if let Some(path) = PathBuilder::from_circle(x, y, (radius_m * self.scale).max(1.0) as f32)
        {
            self.fill(&path, color, true);
        }
    }
}

/// Joins segments that continue one another into polylines.
fn chains(segs: &[Segment]) -> Vec<Vec<Vec2>> {
    let mut out: Vec<Vec<Vec2>> = Vec::new();
    for s in segs {
        match out.last_mut() {
            Some(c)
                if c.last().is_some_and(|q| {
                    (q[0] - s.a[0]).abs() < 1e-9 && (q[1] - s.a[1]).abs() < 1e-9
                }) =>
            {
                c.push(s.b)
            }
            _ => out.push(vec![s.a, s.b]),
        }
    }
    out
}

fn rgb(r: u8, g: u8, b: u8) -> Color {
    Color::from_rgba8(r, g, b, 255)
}

/// Renders `town` (and `route`, if any) to a pixmap.
pub fn render(town: &Town, route: Option<&Route>, style: &MapStyle) -> Result<Pixmap> {
    let (lo, hi) = match style.window {
        Some((a, b)) => (
            [a[0] + style.margin, a[1] + style.margin],
            [b[0] - style.margin, b[1] - style.margin],
        ),
        None => town.bounds(),
    };
    let origin = [lo[0] - style.margin, lo[1] - style.margin];
    let w = ((hi[0] - lo[0] + 2.0 * style.margin) * style.scale).ceil();
    let h = ((hi[1] - lo[1] + 2.0 * style.margin) * style.scale).ceil();
    anyhow::ensure!(
        w >= 1.0 && h >= 1.0 && w * h <= 1.0e8,
        "map of {w} x {h} pixels is empty or too large: lower --scale"
    );
    let pixmap = Pixmap::new(w as u32, h as u32).context("cannot allocate the map")?;
    let mut cv = Canvas {
        pixmap,
        origin,
        scale: style.scale,
        height: h,
    };
    cv.pixmap.fill(rgb(104, 132, 84));

    // Ground: sidewalks first, then asphalt. Cells are filled without anti-aliasing so that
    // neighbouring pieces leave no seams; the curb lines drawn later give clean edges.
    let sidewalk = rgb(190, 186, 176);
    let asphalt = rgb(62, 64, 68);
    let junction = rgb(70, 72, 76);
    for patch in town.surface() {
        if patch.area == Area::Sidewalk {
            cv.polygon(patch.polygon, sidewalk, false);
        }
    }
    for patch in town.surface() {
        match patch.area {
            Area::Lane { .. } => cv.polygon(patch.polygon, asphalt, false),
            Area::Junction(_) => cv.polygon(patch.polygon, junction, false),
            _ => {}
        }
    }

    // Curbs and sidewalk edges.
    cv.lines(
        &chains(town.sidewalk_edges()),
        rgb(150, 146, 138),
        0.3,
        None,
    );
    cv.lines(&chains(town.road_edges()), rgb(225, 222, 214), 0.35, None);

    // Lane markings: dashed white lines; solid stop lines where lanes enter junctions.
    cv.lines(
        &chains(town.lane_boundaries()),
        rgb(240, 240, 240),
        0.15,
        Some((3.0, 3.0)),
    );
    // Multi-lane roads: a solid double centre line.
    let centres: Vec<Vec<Vec2>> = town
        .roads()
        .iter()
        .filter(|r| r.lanes_per_direction > 1)
        .map(|r| r.centerline.points().to_vec())
        .collect();
    cv.lines(&centres, rgb(240, 240, 240), 0.5, None);
    cv.lines(&centres, asphalt, 0.2, None);
    let mut stops = Vec::new();
    for lane in town.lanes() {
        if let LaneKind::Road { .. } = lane.kind {
            let pts = lane.centerline.points();
            let n = pts.len();
            if n >= 2 && lane.length() > 4.0 {
                let end = pts[n - 1];
                let h = lane.centerline.heading_at(lane.length());
                let nrm = [-h.sin(), h.cos()];
                let back = [end[0] - h.cos() * 0.4, end[1] - h.sin() * 0.4];
                let hw = lane.width / 2.0 - 0.15;
                stops.push(vec![
                    [back[0] + nrm[0] * hw, back[1] + nrm[1] * hw],
                    [back[0] - nrm[0] * hw, back[1] - nrm[1] * hw],
                ]);
            }
        }
    }
    cv.lines(&stops, rgb(240, 240, 240), 0.4, None);

    // Props.
    for p in town.props() {
        let c = p.corners();
        match p.kind {
            PropKind::Building => {
                let shade = (150.0 + (p.height - 8.0).clamp(0.0, 22.0) * 2.5) as u8;
                cv.polygon(&c, rgb(shade, shade - 30, shade - 50), true);
                let mut closed = c.to_vec();
                closed.push(c[0]);
                cv.lines(&[closed], rgb(80, 60, 50), 0.4, None);
            }
            PropKind::Pole => cv.dot(p.center, 0.45, rgb(30, 30, 30)),
            PropKind::Wall => cv.polygon(&c, rgb(120, 110, 100), true),
        }
    }

    // Route.
    if let Some(r) = route {
        cv.lines(
            &[r.path().points().to_vec()],
            Color::from_rgba8(255, 140, 0, 200),
            1.6,
            None,
        );
        let p = r.path().points();
        if let (Some(a), Some(b)) = (p.first(), p.last()) {
            cv.dot(*a, 2.2, rgb(40, 200, 60));
            cv.dot(*b, 2.2, rgb(220, 40, 40));
        }
    }
    Ok(cv.pixmap)
}
