//! PNG charts for training curves and result tables: line charts (named series, an optional
//! shaded interval per series, vertical marker lines such as "pre-training ends") and grouped
//! bar charts with error bars (success per algorithm and town).
//!
//! Drawing is [`plotters`] on its in-memory bitmap backend; the PNG is encoded with the `png`
//! crate, so no image library is pulled in. Text uses DejaVu Sans, bundled in the binary
//! (`tools/assets/fonts/`, Bitstream Vera licence, see the `LICENSE` there), so charts render the
//! same on every machine and nothing is read from the system or the network at run time.
//!
//! Bad data never panics: non-finite points are left out (a line breaks there), a series with
//! no finite point is still named in the legend as "(no data)", and a chart without any data
//! renders its axes with a "no data" note. Only a degenerate canvas is an error.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{Context, Result, ensure};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// What the charts draw on: the bitmap, and its plot area in data coordinates.
type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
/// A drawing step's result.
type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// DejaVu Sans 2.37 (Bitstream Vera licence with public-domain DejaVu changes).
static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// The font family name the bundled font is registered under.
const FAMILY: &str = "sans-serif";

/// Series colours in order (the Tableau-10 palette: distinguishable, also in grey print).
pub const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// The colour of series (or bar) `i`; the palette repeats after ten.
pub fn series_color(i: usize) -> [u8; 3] {
    PALETTE[i % PALETTE.len()]
}

/// Smallest canvas side, in pixels, that still leaves room for the axes and text.
pub const MIN_SIDE: u32 = 200;
/// Largest canvas side, in pixels (a guard against a typo allocating gigabytes).
pub const MAX_SIDE: u32 = 8000;

/// One named line of a [`LineChart`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    /// Legend name.
    pub name: String,
    /// `(x, y)` points in drawing order; non-finite ones are skipped and break the line.
    pub points: Vec<(f64, f64)>,
    /// Optional shaded interval `(x, low, high)`, e.g. a 95% band over seeds, drawn under the
    /// line in the series' colour; non-finite entries are skipped and break the band.
    pub band: Option<Vec<(f64, f64, f64)>>,
}

impl Series {
    /// A series without a band.
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            band: None,
        }
    }

    /// The same series with a shaded interval.
    pub fn with_band(mut self, band: Vec<(f64, f64, f64)>) -> Self {
        self.band = Some(band);
        self
    }
}

/// A vertical dashed line across the plot with a label at its top, e.g. "pre-training ends".
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Where on the x axis (data units); a non-finite marker is skipped.
    pub x: f64,
    /// Text written beside the line.
    pub label: String,
}

/// A line chart of several named series.
#[derive(Debug, Clone, PartialEq)]
pub struct LineChart {
    /// Title above the plot.
    pub title: String,
    /// X axis caption (with its unit).
    pub x_label: String,
    /// Y axis caption (with its unit).
    pub y_label: String,
    /// The lines, coloured by [`series_color`] in order.
    pub series: Vec<Series>,
    /// Vertical marker lines.
    pub markers: Vec<Marker>,
    /// Fixed y range; `None` fits the data (with 5% margins).
    pub y_range: Option<(f64, f64)>,
    /// Start the x axis at 0 even when the data start later (training curves).
    pub x_from_zero: bool,
    /// Canvas width in pixels, default 1000.
    pub width: u32,
    /// Canvas height in pixels, default 600.
    pub height: u32,
}

impl LineChart {
    /// An empty chart with the given texts and the default 1000 x 600 canvas.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            markers: Vec::new(),
            y_range: None,
            x_from_zero: false,
            width: 1000,
            height: 600,
        }
    }

    /// Renders the chart to PNG bytes.
    pub fn to_png(&self) -> Result<Vec<u8>> {
        render_png(self.width, self.height, "line chart", |root| {
            self.draw(root)
        })
    }

    /// Renders the chart and writes it to `path` atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        save_png(path, self.to_png())
    }

    fn draw(&self, root: &Area<'_>) -> DrawResult {
        register_font()?;
        let (xs, ys) = self.extent();
        let mut no_data = xs.is_none();
        let (x0, x1) = xs.unwrap_or((0.0, 1.0));
        let x0 = if self.x_from_zero { x0.min(0.0) } else { x0 };
        let (y0, y1) = match self.y_range {
            Some((a, b)) if a.is_finite() && b.is_finite() && a < b => (a, b),
            _ => pad(ys.unwrap_or((0.0, 1.0)), 0.05),
        };
        let (x0, x1) = pad((x0, x1), 0.0);
        if ys.is_none() {
            no_data = true;
        }
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FAMILY, 28))
            .margin(16)
            .x_label_area_size(56)
            .y_label_area_size(86)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .axis_desc_style((FAMILY, 20))
            .label_style((FAMILY, 16))
            .x_labels(8)
            .y_labels(8)
            .x_label_formatter(&|v| format_tick(*v))
            .y_label_formatter(&|v| format_tick(*v))
            .light_line_style(TRANSPARENT)
            .bold_line_style(RGBColor(210, 210, 210))
            .draw()?;
        self.draw_series(&mut chart)?;
        let corner = self.emptiest_corner((x0, x1), (y0, y1));
        self.draw_markers(root, &mut chart, &corner, (x0, x1), (y0, y1))?;
        if no_data {
            let (px, py) = chart.backend_coord(&((x0 + x1) / 2.0, (y0 + y1) / 2.0));
            root.draw(&Text::new(
                "no data",
                (px - 30, py - 10),
                (FAMILY, 20).into_font().color(&RGBColor(120, 120, 120)),
            ))?;
        }
        if !self.series.is_empty() {
            chart
                .configure_series_labels()
                .position(corner)
                .label_font((FAMILY, 16))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(160, 160, 160))
                .margin(10)
                .draw()?;
        }
        Ok(())
    }

    /// The series' bands, then their lines with their legend entries.
    fn draw_series(&self, chart: &mut Chart<'_, '_>) -> DrawResult {
        for (i, s) in self.series.iter().enumerate() {
            let [r, g, b] = series_color(i);
            let color = RGBColor(r, g, b);
            if let Some(band) = &s.band {
                for seg in finite_runs(band.iter().map(|&(x, lo, hi)| (x, lo.min(hi), lo.max(hi))))
                {
                    let mut poly: Vec<(f64, f64)> = seg.iter().map(|&(x, lo, _)| (x, lo)).collect();
                    poly.extend(seg.iter().rev().map(|&(x, _, hi)| (x, hi)));
                    chart.draw_series(std::iter::once(Polygon::new(poly, color.mix(0.2))))?;
                }
            }
        }
        for (i, s) in self.series.iter().enumerate() {
            let [r, g, b] = series_color(i);
            let color = RGBColor(r, g, b);
            let style = ShapeStyle::from(color).stroke_width(3);
            let runs = finite_runs(s.points.iter().map(|&(x, y)| (x, y, y)));
            let name = if runs.is_empty() {
                format!("{} (no data)", s.name)
            } else {
                s.name.clone()
            };
            let mut first = true;
            for seg in &runs {
                let pts: Vec<(f64, f64)> = seg.iter().map(|&(x, y, _)| (x, y)).collect();
                if pts.len() == 1 {
                    // A lone point between gaps would be invisible as a line.
                    chart.draw_series(std::iter::once(Circle::new(pts[0], 4, color.filled())))?;
                }
                let drawn = chart.draw_series(LineSeries::new(pts, style))?;
                if first {
                    drawn
                        .label(name.clone())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
                    first = false;
                }
            }
            if runs.is_empty() {
                chart
                    .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
                    .label(name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
            }
        }
        Ok(())
    }

    /// The marker lines with their labels, kept clear of the legend in `corner`.
    fn draw_markers(
        &self,
        root: &Area<'_>,
        chart: &mut Chart<'_, '_>,
        corner: &SeriesLabelPosition,
        (x0, x1): (f64, f64),
        (y0, y1): (f64, f64),
    ) -> DrawResult {
        let marker_style = ShapeStyle::from(RGBColor(60, 60, 60)).stroke_width(2);
        for m in self.markers.iter().filter(|m| m.x.is_finite()) {
            chart.draw_series(DashedLineSeries::new(
                vec![(m.x, y0), (m.x, y1)],
                8,
                6,
                marker_style,
            ))?;
            // The label goes at the line's top, or at its bottom where the legend sits in the
            // upper corner on the line's side.
            let left_half = (m.x - x0) / (x1 - x0) < 0.5;
            let under_legend = match corner {
                SeriesLabelPosition::UpperLeft => left_half,
                SeriesLabelPosition::UpperRight => !left_half,
                _ => false,
            } && !self.series.is_empty();
            let (px, py) = if under_legend {
                let (px, py) = chart.backend_coord(&(m.x, y0));
                (px, py - 26)
            } else {
                let (px, py) = chart.backend_coord(&(m.x, y1));
                (px, py + 6)
            };
            // Near the right edge the label goes to the left of its line.
            let text_w = estimate_text_width(&m.label, 16);
            let tx = if px + 6 + text_w > self.width as i32 - 16 {
                px - 6 - text_w
            } else {
                px + 6
            };
            root.draw(&Text::new(
                m.label.clone(),
                (tx, py),
                (FAMILY, 16).into_font().color(&RGBColor(60, 60, 60)),
            ))?;
        }
        Ok(())
    }

    /// The finite x and y extents of points, bands and markers.
    fn extent(&self) -> (Option<Range>, Option<Range>) {
        let mut xs = Extent::default();
        let mut ys = Extent::default();
        for s in &self.series {
            for &(x, y) in &s.points {
                if x.is_finite() && y.is_finite() {
                    xs.add(x);
                    ys.add(y);
                }
            }
            for &(x, lo, hi) in s.band.iter().flatten() {
                if x.is_finite() && lo.is_finite() && hi.is_finite() {
                    xs.add(x);
                    ys.add(lo);
                    ys.add(hi);
                }
            }
        }
        let data_x = xs.get();
        if data_x.is_some() {
            for m in self.markers.iter().filter(|m| m.x.is_finite()) {
                xs.add(m.x);
            }
        }
        (xs.get(), ys.get())
    }

    /// The legend corner that covers the fewest data points.
    fn emptiest_corner(&self, (x0, x1): (f64, f64), (y0, y1): (f64, f64)) -> SeriesLabelPosition {
        let corners = [
            (SeriesLabelPosition::UpperLeft, false, true),
            (SeriesLabelPosition::UpperRight, true, true),
            (SeriesLabelPosition::LowerRight, true, false),
            (SeriesLabelPosition::LowerLeft, false, false),
        ];
        let legend_h = (0.08 * self.series.len() as f64 + 0.06).min(0.9);
        let count = |right: bool, upper: bool| {
            self.series
                .iter()
                .flat_map(|s| s.points.iter())
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .filter(|&&(x, y)| {
                    let u = (x - x0) / (x1 - x0);
                    let v = (y - y0) / (y1 - y0);
                    let in_x = if right { u > 0.6 } else { u < 0.4 };
                    let in_y = if upper {
                        v > 1.0 - legend_h
                    } else {
                        v < legend_h
                    };
                    in_x && in_y
                })
                .count()
        };
        corners
            .into_iter()
            .min_by_key(|&(_, right, upper)| count(right, upper))
            .map(|(pos, _, _)| pos)
            .unwrap_or(SeriesLabelPosition::UpperLeft)
    }
}

/// One bar: a value with an optional interval drawn as an error bar.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bar {
    /// Bar height; a non-finite value draws no bar and writes "n/a".
    pub value: f64,
    /// Optional `(low, high)` interval, e.g. a 95% confidence interval.
    pub interval: Option<(f64, f64)>,
}

/// One named set of bars, one bar per group (e.g. one algorithm across towns).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BarSeries {
    /// Legend name.
    pub name: String,
    /// One bar per group of the chart, in the chart's group order; missing trailing bars are
    /// left empty.
    pub bars: Vec<Bar>,
}

/// How bar values are written above the bars: `decimals` digits after the point, then
/// `suffix` (e.g. 0 and "%" gives "93%").
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ValueLabels {
    /// Digits after the decimal point.
    pub decimals: usize,
    /// Text after the number, such as "%".
    pub suffix: String,
}

/// A grouped bar chart: groups along x (e.g. towns), one coloured bar per series in each.
#[derive(Debug, Clone, PartialEq)]
pub struct BarChart {
    /// Title above the plot.
    pub title: String,
    /// Y axis caption.
    pub y_label: String,
    /// Group captions along x.
    pub groups: Vec<String>,
    /// The series, coloured by [`series_color`] in order.
    pub series: Vec<BarSeries>,
    /// Fixed y range; `None` is 0 to the largest value or interval end (plus 12% headroom).
    pub y_range: Option<(f64, f64)>,
    /// The value written above each bar; `None` writes nothing.
    pub value_labels: Option<ValueLabels>,
    /// Canvas width in pixels, default 1000.
    pub width: u32,
    /// Canvas height in pixels, default 600.
    pub height: u32,
}

impl BarChart {
    /// An empty chart with the given texts and the default 1000 x 600 canvas.
    pub fn new(title: impl Into<String>, y_label: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            y_label: y_label.into(),
            groups: Vec::new(),
            series: Vec::new(),
            y_range: None,
            value_labels: None,
            width: 1000,
            height: 600,
        }
    }

    /// Renders the chart to PNG bytes.
    pub fn to_png(&self) -> Result<Vec<u8>> {
        render_png(self.width, self.height, "bar chart", |root| self.draw(root))
    }

    /// Renders the chart and writes it to `path` atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        save_png(path, self.to_png())
    }

    fn draw(&self, root: &Area<'_>) -> DrawResult {
        register_font()?;
        let n_groups = self.groups.len().max(1);
        let (y0, y1) = self.y_extent();
        // The legend gets its own column right of the plot, so it never hides a bar.
        let legend_w = self
            .series
            .iter()
            .map(|s| estimate_text_width(&s.name, 16) + estimate_text_width(" (no data)", 16))
            .max()
            .map_or(0, |w| w + 48)
            .min(self.width as i32 / 3);
        let body = root.margin(12, 0, 0, 0).titled(&self.title, (FAMILY, 28))?;
        let (body_w, _) = body.dim_in_pixel();
        let (plot, legend) = body.split_horizontally(body_w as i32 - legend_w);
        let mut chart = ChartBuilder::on(&plot)
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(86)
            .build_cartesian_2d(0.0..n_groups as f64, y0..y1)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc(&self.y_label)
            .axis_desc_style((FAMILY, 20))
            .label_style((FAMILY, 16))
            .y_labels(8)
            .y_label_formatter(&|v| format_tick(*v))
            .light_line_style(TRANSPARENT)
            .bold_line_style(RGBColor(210, 210, 210))
            .draw()?;
        self.draw_bars(root, &mut chart, (y0, y1))?;
        let text_color = RGBColor(40, 40, 40);
        for (gi, g) in self.groups.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(gi as f64 + 0.5, y0));
            let half = estimate_text_width(g, 18) / 2;
            root.draw(&Text::new(
                g.clone(),
                (px - half, py + 10),
                (FAMILY, 18).into_font().color(&text_color),
            ))?;
        }
        self.draw_legend(&legend)
    }

    /// The value axis: `y_range`, or 0 and every finite value and interval end with room for
    /// the labels above.
    fn y_extent(&self) -> (f64, f64) {
        let mut ys = Extent::default();
        ys.add(0.0);
        for s in &self.series {
            for b in &s.bars {
                if b.value.is_finite() {
                    ys.add(b.value);
                }
                if let Some((lo, hi)) = b.interval
                    && lo.is_finite()
                    && hi.is_finite()
                {
                    ys.add(lo);
                    ys.add(hi);
                }
            }
        }
        match self.y_range {
            Some((a, b)) if a.is_finite() && b.is_finite() && a < b => (a, b),
            _ => {
                let (lo, hi) = ys.get().unwrap_or((0.0, 1.0));
                let hi = if hi > lo { hi } else { lo + 1.0 };
                (lo, hi + 0.12 * (hi - lo))
            }
        }
    }

    /// Every series' bars with their intervals and value labels.
    fn draw_bars(
        &self,
        root: &Area<'_>,
        chart: &mut Chart<'_, '_>,
        (y0, y1): (f64, f64),
    ) -> DrawResult {
        // Each group is one unit wide: 80% of it holds the bars side by side.
        let n_series = self.series.len().max(1) as f64;
        let bar_w = 0.8 / n_series;
        let base = y0.max(0.0).min(y1);
        let text_color = RGBColor(40, 40, 40);
        for (i, s) in self.series.iter().enumerate() {
            let [r, g, b] = series_color(i);
            let color = RGBColor(r, g, b);
            for (gi, bar) in s.bars.iter().enumerate().take(self.groups.len()) {
                let left = gi as f64 + 0.1 + i as f64 * bar_w;
                let mid = left + bar_w / 2.0;
                if bar.value.is_finite() {
                    let v = bar.value.clamp(y0, y1);
                    chart.draw_series(std::iter::once(Rectangle::new(
                        [(left + bar_w * 0.06, base), (left + bar_w * 0.94, v)],
                        color.filled(),
                    )))?;
                } else {
                    let (px, py) = chart.backend_coord(&(mid, base));
                    root.draw(&Text::new(
                        "n/a",
                        (px - 12, py - 22),
                        (FAMILY, 14).into_font().color(&text_color),
                    ))?;
                }
                let mut top = bar.value;
                if let Some((lo, hi)) = bar.interval
                    && lo.is_finite()
                    && hi.is_finite()
                {
                    let (lo, hi) = (lo.min(hi).clamp(y0, y1), lo.max(hi).clamp(y0, y1));
                    let half_whisker = bar_w * 0.2;
                    let style = ShapeStyle::from(BLACK).stroke_width(2);
                    chart.draw_series(
                        [
                            vec![(mid, lo), (mid, hi)],
                            vec![(mid - half_whisker, lo), (mid + half_whisker, lo)],
                            vec![(mid - half_whisker, hi), (mid + half_whisker, hi)],
                        ]
                        .into_iter()
                        .map(|p| PathElement::new(p, style)),
                    )?;
                    top = if top.is_finite() { top.max(hi) } else { hi };
                }
                if let (Some(fmt), true) = (&self.value_labels, bar.value.is_finite()) {
                    let label = format!("{:.*}{}", fmt.decimals, bar.value, fmt.suffix);
                    let (px, py) = chart.backend_coord(&(mid, top.clamp(y0, y1)));
                    let half = estimate_text_width(&label, 14) / 2;
                    root.draw(&Text::new(
                        label,
                        (px - half, py - 24),
                        (FAMILY, 14).into_font().color(&text_color),
                    ))?;
                }
            }
        }
        Ok(())
    }

    /// The legend column: each series' colour and name ("(no data)" when it has no value).
    fn draw_legend(&self, legend: &Area<'_>) -> DrawResult {
        let text_color = RGBColor(40, 40, 40);
        for (i, s) in self.series.iter().enumerate() {
            let [r, g, b] = series_color(i);
            let y = 24 + 26 * i as i32;
            legend.draw(&Rectangle::new(
                [(4, y - 8), (22, y + 8)],
                RGBColor(r, g, b).filled(),
            ))?;
            let has_data = s
                .bars
                .iter()
                .take(self.groups.len())
                .any(|b| b.value.is_finite());
            let name = if has_data {
                s.name.clone()
            } else {
                format!("{} (no data)", s.name)
            };
            legend.draw(&Text::new(
                name,
                (30, y - 2),
                (FAMILY, 16).into_font().color(&text_color),
            ))?;
        }
        Ok(())
    }
}

/// The width of `text` at `size` pixels in the bundled font (0 if it cannot be measured).
fn estimate_text_width(text: &str, size: u32) -> i32 {
    (FAMILY, size)
        .into_font()
        .box_size(text)
        .map(|(w, _)| w as i32)
        .unwrap_or(0)
}

/// A `(low, high)` range in data units.
type Range = (f64, f64);

/// Min/max accumulator over finite values.
#[derive(Debug, Default, Clone, Copy)]
struct Extent(Option<(f64, f64)>);

impl Extent {
    fn add(&mut self, v: f64) {
        if v.is_finite() {
            self.0 = Some(match self.0 {
                None => (v, v),
                Some((a, b)) => (a.min(v), b.max(v)),
            });
        }
    }

    fn get(self) -> Option<(f64, f64)> {
        self.0
    }
}

/// Widens `(lo, hi)` by `frac` of its span on each side; a zero span becomes a unit one.
fn pad((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let span = hi - lo;
    if span > 0.0 && span.is_finite() {
        (lo - frac * span, hi + frac * span)
    } else {
        let d = if lo.abs() > 0.0 { lo.abs() * 0.1 } else { 1.0 };
        (lo - d, hi + d)
    }
}

/// Splits triples into runs of consecutive all-finite entries.
fn finite_runs(items: impl Iterator<Item = (f64, f64, f64)>) -> Vec<Vec<(f64, f64, f64)>> {
    let mut runs = Vec::new();
    let mut cur = Vec::new();
    for t in items {
        if t.0.is_finite() && t.1.is_finite() && t.2.is_finite() {
            cur.push(t);
        } else if !cur.is_empty() {
            runs.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        runs.push(cur);
    }
    runs
}

/// A tick label: thousands as "12k", small numbers with at most three significant decimals.
pub fn format_tick(v: f64) -> String {
    let a = v.abs();
    if a >= 1e6 {
        trim(format!("{:.2}", v / 1e6)) + "M"
    } else if a >= 1e4 {
        trim(format!("{:.1}", v / 1e3)) + "k"
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        trim(format!("{v:.2}"))
    } else if a == 0.0 {
        "0".to_owned()
    } else {
        trim(format!("{v:.3}"))
    }
}

fn trim(s: String) -> String {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    }
}

fn check_canvas(w: u32, h: u32) -> Result<()> {
    ensure!(
        (MIN_SIDE..=MAX_SIDE).contains(&w) && (MIN_SIDE..=MAX_SIDE).contains(&h),
        "a chart of {w} x {h} pixels: each side must be {MIN_SIDE} to {MAX_SIDE}"
    );
    Ok(())
}

/// Registers the bundled font once per process.
fn register_font() -> Result<(), Box<dyn std::error::Error>> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if !ok {
        return Err("the bundled font DejaVuSans.ttf could not be parsed".into());
    }
    Ok(())
}

/// Draws with `draw` on a white RGB canvas of `w` x `h` and encodes it as PNG; `what` names
/// the chart in errors.
fn render_png(
    w: u32,
    h: u32,
    what: &str,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<Vec<u8>> {
    check_canvas(w, h)?;
    let mut buf = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw(&root).map_err(|e| anyhow::anyhow!("drawing the {what}: {e}"))?;
        root.present()
            .map_err(|e| anyhow::anyhow!("drawing the {what}: {e}"))?;
    }
    encode_png(&buf, w, h)
}

/// Writes a rendered chart to `path` atomically.
fn save_png(path: &Path, png: Result<Vec<u8>>) -> Result<()> {
    let png = png.with_context(|| format!("rendering {}", path.display()))?;
    Ok(ocirl_agents::fsio::write_atomic(path, &png)?)
}

/// Encodes an RGB8 buffer as PNG.
fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().context("encoding PNG")?;
        writer.write_image_data(rgb).context("encoding PNG")?;
        writer.finish().context("encoding PNG")?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Decodes PNG bytes to (width, height, RGB8 pixels).
    fn decode(png_bytes: &[u8]) -> (u32, u32, Vec<u8>) {
        let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
        let mut reader = decoder.read_info().expect("a PNG header");
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).expect("a PNG frame");
        assert_eq!(info.color_type, png::ColorType::Rgb);
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    /// Decodes `png`, checks its size and that each of the first `series` colours covers more
    /// than `min_pixels`; returns the pixels.
    fn decode_with_colours(
        png: &[u8],
        size: (u32, u32),
        series: usize,
        min_pixels: usize,
    ) -> Vec<u8> {
        let (w, h, rgb) = decode(png);
        assert_eq!((w, h), size);
        for k in 0..series {
            let n = count_color(&rgb, series_color(k));
            assert!(n > min_pixels, "series {k}: only {n} pixels of its colour");
        }
        rgb
    }

    fn count_color(rgb: &[u8], c: [u8; 3]) -> usize {
        rgb.chunks_exact(3).filter(|p| *p == c).count()
    }

    fn non_white(rgb: &[u8]) -> usize {
        rgb.chunks_exact(3)
            .filter(|p| *p != [255, 255, 255])
            .count()
    }

    fn curve(offset: f64) -> Vec<(f64, f64)> {
        (0..50)
            .map(|i| (i as f64 * 1000.0, offset + (i as f64 * 0.3).sin() * 100.0))
            .collect()
    }

    fn sample_line() -> LineChart {
        let mut c = LineChart::new("training", "environment steps", "return");
        c.width = 640;
        c.height = 400;
        for k in 0..3 {
            let pts = curve(k as f64 * 500.0);
            let band = pts.iter().map(|&(x, y)| (x, y - 50.0, y + 50.0)).collect();
            c.series
                .push(Series::new(format!("s{k}"), pts).with_band(band));
        }
        c.markers.push(Marker {
            x: 10_000.0,
            label: "pre-training ends".into(),
        });
        c
    }

    #[test]
    fn line_chart_decodes_with_its_size_and_every_series_colour() {
        let rgb = decode_with_colours(&sample_line().to_png().unwrap(), (640, 400), 3, 200);
        assert!(non_white(&rgb) > 10_000, "the chart is nearly blank");
        // A colour no series uses is absent.
        assert_eq!(count_color(&rgb, series_color(5)), 0);
    }

    #[test]
    fn rendering_is_deterministic() {
        let c = sample_line();
        assert_eq!(c.to_png().unwrap(), c.to_png().unwrap());
    }

    #[test]
    fn non_finite_points_and_empty_series_do_not_fail() {
        let mut c = sample_line();
        c.series[0].points[10].1 = f64::NAN;
        c.series[1].points[0].0 = f64::INFINITY;
        c.series[2].band.as_mut().unwrap()[3].2 = f64::NEG_INFINITY;
        c.series.push(Series::new("empty", vec![]));
        c.series.push(Series::new(
            "all nan",
            vec![(f64::NAN, 1.0), (2.0, f64::NAN)],
        ));
        c.markers.push(Marker {
            x: f64::NAN,
            label: "never drawn".into(),
        });
        c.y_range = Some((f64::NAN, 3.0)); // invalid: falls back to fitting the data
        let (_, _, rgb) = decode(&c.to_png().unwrap());
        assert!(count_color(&rgb, series_color(0)) > 200);
    }

    #[test]
    fn a_chart_without_data_renders_axes() {
        for c in [LineChart::new("nothing", "x", "y"), {
            let mut c = LineChart::new("nothing", "x", "y");
            c.series.push(Series::new("empty", vec![]));
            c
        }] {
            let (w, h, rgb) = decode(&c.to_png().unwrap());
            assert_eq!((w, h), (1000, 600));
            assert!(non_white(&rgb) > 1000, "axes and text are drawn");
        }
    }

    #[test]
    fn a_single_point_is_visible() {
        let mut c = LineChart::new("one", "x", "y");
        c.series.push(Series::new("p", vec![(1.0, 1.0)]));
        let (_, _, rgb) = decode(&c.to_png().unwrap());
        assert!(count_color(&rgb, series_color(0)) > 20);
    }

    #[test]
    fn degenerate_canvases_are_errors() {
        for (w, h) in [(0, 400), (400, 10), (MAX_SIDE + 1, 400)] {
            let mut c = sample_line();
            c.width = w;
            c.height = h;
            let err = c.to_png().unwrap_err().to_string();
            assert!(err.contains("pixels"), "{err}");
            let mut b = BarChart::new("t", "y");
            b.width = w;
            b.height = h;
            assert!(b.to_png().is_err());
        }
    }

    fn sample_bars() -> BarChart {
        let mut b = BarChart::new("success", "success rate (%)");
        b.width = 800;
        b.height = 500;
        b.groups = vec!["town1".into(), "town2".into(), "generated".into()];
        for k in 0..4 {
            b.series.push(BarSeries {
                name: format!("algo{k}"),
                bars: (0..3)
                    .map(|g| {
                        let v = 90.0 - 10.0 * k as f64 - 5.0 * g as f64;
                        Bar {
                            value: v,
                            interval: Some((v - 5.0, v + 5.0)),
                        }
                    })
                    .collect(),
            });
        }
        b.y_range = Some((0.0, 105.0));
        b.value_labels = Some(ValueLabels {
            decimals: 0,
            suffix: "%".into(),
        });
        b
    }

    #[test]
    fn bar_chart_decodes_with_every_series_colour() {
        // Bars are solid rectangles: thousands of pixels each.
        let rgb = decode_with_colours(&sample_bars().to_png().unwrap(), (800, 500), 4, 3000);
        assert!(
            count_color(&rgb, [0, 0, 0]) > 100,
            "error bars are drawn in black"
        );
    }

    #[test]
    fn bar_chart_survives_bad_values() {
        let mut b = sample_bars();
        b.series[0].bars[0].value = f64::NAN;
        b.series[1].bars[1].interval = Some((f64::NAN, 3.0));
        b.series[2].bars.clear(); // no bars at all
        b.series[3].bars.truncate(1); // fewer bars than groups
        b.series.push(BarSeries {
            name: "extra".into(),
            bars: vec![
                Bar {
                    value: 1e9, // clamped to the fixed y range
                    interval: None,
                };
                5 // more bars than groups: the extra ones are ignored
            ],
        });
        let (_, _, rgb) = decode(&b.to_png().unwrap());
        assert!(count_color(&rgb, series_color(1)) > 3000);
        // Nothing at all: still a picture.
        decode(&BarChart::new("empty", "y").to_png().unwrap());
    }

    #[test]
    fn ticks_are_short() {
        assert_eq!(format_tick(0.0), "0");
        assert_eq!(format_tick(250_000.0), "250k");
        assert_eq!(format_tick(12_500.0), "12.5k");
        assert_eq!(format_tick(2_000_000.0), "2M");
        assert_eq!(format_tick(4000.0), "4000");
        assert_eq!(format_tick(0.25), "0.25");
        assert_eq!(format_tick(-1.5), "-1.5");
    }

    #[test]
    fn save_writes_the_file_atomically() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.png");
        sample_line().save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(decode(&bytes).0, 640);
        let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(leftovers.len(), 1, "no temporary file is left");
        let err = sample_line()
            .save(&dir.path().join("missing/dir/c.png"))
            .unwrap_err();
        assert!(format!("{err:#}").contains("missing/dir"), "{err:#}");
    }
}
