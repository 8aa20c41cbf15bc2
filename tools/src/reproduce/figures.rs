//! The study's figures, as PNG (drawn by `crate::plot`):
//!
//! - `fig8_training_curves.png`: A2C, A2CfD and A2CfDoC on the training town, episode return
//!   (the learners' window mean) against training steps, the mean over seeds with the range
//!   over seeds shaded (with two seeds a confidence band would pretend too much), and a dashed
//!   line where pre-training ends.
//! - `fig7_beta_sweep_absolute.png`, `fig7_beta_sweep_fraction.png`: A2CfDoC with each trust
//!   margin of the sweep, the absolute margins (the paper's 100, 300, 1000) and the margins as
//!   a fraction of the Expert's window return.
//! - `generalization.png`: success (paper's sense) with its 95% interval per algorithm on
//!   each named town and the generated towns.
//!
//! The CarRacing study writes `fig8_carracing_training_curves.png`,
//! `fig7_carracing_beta_sweep.png` (the absolute margins; `..._fraction.png` when its sweep has
//! fractions) and `carracing_lap_success.png` (lap success on the training and held-out
//! tracks).
//!
//! Curves of different seeds are logged at different steps: each is linearly interpolated on
//! 100 common steps over the span every seed covers.

use std::path::Path;

use anyhow::{Context, Result};

use super::learners::TrainedRun;
use super::profile::{Profile, Study};
use super::run_id::RunId;
use super::table1::{self, Row};
use crate::plot::{Bar, BarChart, BarSeries, LineChart, Marker, Series, ValueLabels};

/// Grid points of an averaged curve.
const GRID: usize = 100;

/// A training run's stored curve (`runs/ID/curve.json`), if it finished.
pub fn read_run(dir: &Path, id: &str) -> Result<Option<TrainedRun>> {
    let path = dir.join("runs").join(id).join("curve.json");
    if !path.exists() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let run = serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    Ok(Some(run))
}

/// The mean over curves on a common grid, with the (min, max) range: `(x, mean, lo, hi)`.
/// Non-finite points are dropped; curves with no point are ignored; the grid spans from the
/// largest first step to the smallest last step (the span every curve covers).
pub fn mean_curve(curves: &[Vec<(f64, f64)>]) -> Vec<(f64, f64, f64, f64)> {
    let curves: Vec<Vec<(f64, f64)>> = curves
        .iter()
        .map(|c| {
            let mut c: Vec<(f64, f64)> = c
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            c.sort_by(|a, b| a.0.total_cmp(&b.0));
            c
        })
        .filter(|c| !c.is_empty())
        .collect();
    if curves.is_empty() {
        return Vec::new();
    }
    let x0 = curves
        .iter()
        .map(|c| c[0].0)
        .fold(f64::NEG_INFINITY, f64::max);
    let x1 = curves
        .iter()
        .map(|c| c[c.len() - 1].0)
        .fold(f64::INFINITY, f64::min);
    if x1 < x0 {
        return Vec::new();
    }
    let n = if x1 > x0 { GRID } else { 1 };
    (0..n)
        .map(|i| {
            let x = if n == 1 {
                x0
            } else {
                x0 + (x1 - x0) * i as f64 / (n - 1) as f64
            };
            let ys: Vec<f64> = curves.iter().map(|c| interpolate(c, x)).collect();
            let mean = ys.iter().sum::<f64>() / ys.len() as f64;
            let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (x, mean, lo, hi)
        })
        .collect()
}

/// Linear interpolation of sorted `c` at `x` (clamped to its ends).
fn interpolate(c: &[(f64, f64)], x: f64) -> f64 {
    let i = c.partition_point(|p| p.0 < x);
    if i == 0 {
        return c[0].1;
    }
    if i >= c.len() {
        return c[c.len() - 1].1;
    }
    let (a, b) = (c[i - 1], c[i]);
    if b.0 > a.0 {
        a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0)
    } else {
        b.1
    }
}

/// One line (with its seed range) from runs.
fn series_of(name: &str, runs: &[TrainedRun]) -> Series {
    let curves: Vec<Vec<(f64, f64)>> = runs
        .iter()
        .map(|r| r.curve.iter().map(|p| (p.step, p.episode_return)).collect())
        .collect();
    let m = mean_curve(&curves);
    let label = format!(
        "{name} ({} seed{})",
        runs.len(),
        if runs.len() == 1 { "" } else { "s" }
    );
    let s = Series::new(label, m.iter().map(|&(x, y, _, _)| (x, y)).collect());
    if runs.len() > 1 {
        s.with_band(m.iter().map(|&(x, _, lo, hi)| (x, lo, hi)).collect())
    } else {
        s
    }
}

/// Fig. 8 from the runs of A2C, A2CfD and A2CfDoC.
pub fn fig8(dir: &Path, profile: &Profile) -> Result<LineChart> {
    let mut chart = LineChart::new(
        format!("Training on {} (cf. paper Fig. 8)", profile.train_town),
        "training steps (pre-training updates, then env steps)",
        "episode return (window mean)",
    );
    chart.x_from_zero = true;
    let mut ends = Vec::new();
    for (algo, label) in [("a2c", "A2C"), ("a2cfd", "A2CfD"), ("a2cfdoc", "A2CfDoC")] {
        if !profile.algos.iter().any(|a| a == algo) {
            continue;
        }
        let mut runs = Vec::new();
        for &s in &profile.seeds {
            if let Some(r) = read_run(dir, &RunId::of_row(algo, s).to_string())? {
                runs.push(r);
            }
        }
        ends.extend(runs.iter().filter_map(|r| r.pretrain_end));
        chart.series.push(series_of(label, &runs));
    }
    if let Some(&end) = ends.first() {
        chart.markers.push(Marker {
            x: end,
            label: "pre-training ends".into(),
        });
    }
    Ok(chart)
}

/// Fig. 7: one chart per margin scale, one line per margin.
pub fn fig7(dir: &Path, profile: &Profile) -> Result<[LineChart; 2]> {
    let mut out = [
        LineChart::new(
            "A2CfDoC, absolute trust margin beta (cf. paper Fig. 7)",
            "training steps (pre-training updates, then env steps)",
            "Expert episode return (window mean)",
        ),
        LineChart::new(
            "A2CfDoC, trust margin as a fraction of the Expert's window return",
            "training steps (pre-training updates, then env steps)",
            "Expert episode return (window mean)",
        ),
    ];
    for (chart, (kind, betas)) in out.iter_mut().zip(super::study::sweep_kinds(profile)) {
        chart.x_from_zero = true;
        let mut end = None;
        for beta in betas {
            let mut runs = Vec::new();
            for &s in &profile.sweep.seeds {
                let id = super::study::sweep_run_id(profile, kind, beta, s)?;
                if let Some(r) = read_run(dir, &id.to_string())? {
                    runs.push(r);
                }
            }
            end = end.or_else(|| runs.iter().find_map(|r| r.pretrain_end));
            chart
                .series
                .push(series_of(&super::study::beta_label(kind, beta), &runs));
        }
        if let Some(end) = end {
            chart.markers.push(Marker {
                x: end,
                label: "pre-training ends".into(),
            });
        }
    }
    Ok(out)
}

/// The generalization bars from Table 1's rows.
pub fn generalization(rows: &[Row], profile: &Profile) -> BarChart {
    let towns = table1::towns(profile);
    let title = match profile.study {
        Study::Towns => format!(
            "Success ({:.0} s drive without a blocking collision), 95% interval",
            profile.eval.duration_s
        ),
        Study::Carracing => {
            "Lap success (a lap in time without leaving the track), 95% interval".to_string()
        }
    };
    let mut chart = BarChart::new(title, "success rate (%)");
    chart.groups = towns
        .iter()
        .map(|t| {
            if profile.study == Study::Carracing {
                table1::town_label(t, profile).replace('`', "")
            } else if t == table1::GENERATED {
                format!("{} generated towns", profile.eval.generated_count)
            } else if *t == profile.train_town {
                format!("{t} (training town)")
            } else {
                format!("{t} (held out)")
            }
        })
        .collect();
    chart.y_range = Some((0.0, 112.0));
    chart.value_labels = Some(ValueLabels {
        decimals: 0,
        suffix: "%".into(),
    });
    for algo in table1::algos(profile) {
        let bars = towns
            .iter()
            .map(|t| {
                let r = rows.iter().find(|r| r.algo == algo && &r.town == t);
                Bar {
                    value: r
                        .and_then(|r| r.success_rate)
                        .map_or(f64::NAN, |v| 100.0 * v),
                    interval: r.and_then(|r| r.ci95).map(|[a, b]| (100.0 * a, 100.0 * b)),
                }
            })
            .collect();
        chart.series.push(BarSeries { name: algo, bars });
    }
    chart
}

/// Renders every figure into `dir`; returns the file names written.
pub fn write_all(dir: &Path, profile: &Profile, rows: &[Row]) -> Result<Vec<String>> {
    if profile.study == Study::Carracing {
        return write_carracing(dir, profile, rows);
    }
    let mut names = Vec::new();
    let g = generalization(rows, profile);
    g.save(&dir.join("generalization.png"))?;
    names.push("generalization.png".to_string());
    fig8(dir, profile)?.save(&dir.join("fig8_training_curves.png"))?;
    names.push("fig8_training_curves.png".to_string());
    let [abs, frac] = fig7(dir, profile)?;
    abs.save(&dir.join("fig7_beta_sweep_absolute.png"))?;
    frac.save(&dir.join("fig7_beta_sweep_fraction.png"))?;
    names.push("fig7_beta_sweep_absolute.png".to_string());
    names.push("fig7_beta_sweep_fraction.png".to_string());
    Ok(names)
}

/// The CarRacing study's figures (module docs).
fn write_carracing(dir: &Path, profile: &Profile, rows: &[Row]) -> Result<Vec<String>> {
    let mut names = Vec::new();
    let mut save = |name: &str, save: &dyn Fn(&Path) -> Result<()>| -> Result<()> {
        save(&dir.join(name))?;
        names.push(name.to_string());
        Ok(())
    };
    let mut curves = fig8(dir, profile)?;
    curves.title = format!(
        "Laps of the training tracks {} (cf. paper Fig. 8, CarRacing-v0)",
        profile.train_town
    );
    save("fig8_carracing_training_curves.png", &|p| curves.save(p))?;
    let [mut abs, mut frac] = fig7(dir, profile)?;
    abs.title = "A2CfDoC on race tracks, trust margin beta (cf. paper Fig. 7, CarRacing-v0)".into();
    save("fig7_carracing_beta_sweep.png", &|p| abs.save(p))?;
    if !profile.sweep.fraction.is_empty() {
        frac.title = format!("{} (race tracks)", frac.title);
        save("fig7_carracing_beta_sweep_fraction.png", &|p| frac.save(p))?;
    }
    let bars = generalization(rows, profile);
    save("carracing_lap_success.png", &|p| bars.save(p))?;
    Ok(names)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_curve_interpolates_on_the_common_span() {
        let a = vec![(0.0, 0.0), (10.0, 10.0)];
        let b = vec![(2.0, 4.0), (12.0, 4.0), (f64::NAN, 1.0)];
        let m = mean_curve(&[a, b, vec![]]);
        assert_eq!(m.len(), GRID);
        assert_eq!(m[0].0, 2.0);
        assert_eq!(m[GRID - 1].0, 10.0);
        // At x = 2: a = 2, b = 4 -> mean 3, range 2..4.
        assert_eq!(m[0], (2.0, 3.0, 2.0, 4.0));
        // At x = 10: a = 10, b = 4 -> mean 7.
        assert_eq!(m[GRID - 1], (10.0, 7.0, 4.0, 10.0));
        assert!(mean_curve(&[]).is_empty());
        assert!(mean_curve(&[vec![(5.0, 1.0)], vec![(0.0, 1.0), (1.0, 2.0)]]).is_empty());
        assert_eq!(mean_curve(&[vec![(5.0, 1.0)]]), vec![(5.0, 1.0, 1.0, 1.0)]);
    }
}
