//! `ocirl train`: trains BC, A2C, A2CfD or A2CfDoC into a run directory (see
//! [`ocirl_agents::train`] for its layout), with a progress bar showing the current return
//! and success rate.
//!
//! The config is the algorithm's defaults, or `--config FILE.toml`, then `--algo` and
//! `--town`, then each `--set key=value` in order. With `--resume` and no `--config`, the
//! run's own `config.toml` is the base, so `ocirl train --algo A --town T --out DIR --resume`
//! continues a killed run; when the run was killed before it wrote anything (`--out` missing
//! or empty), `--resume` starts it, so a script that always passes `--resume` is right.
//!
//! After training, `curve.png` in the run directory plots the training-episode return (mean
//! over the logging window) against env steps from `metrics.jsonl`, one line per series
//! (`policy`; A2CfDoC: `Expert` and `Explorer`), the periodic evaluations as a second kind of
//! line, and a marker where pre-training ends (env step 0: pre-training takes no env steps).
//! BC takes no env steps at all, so its curve is against gradient updates.

use std::path::{Path, PathBuf};

use crate::rerun_log::RerunArgs;
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use ocirl_agents::dataset::Dataset;
use ocirl_agents::eval::EpisodeObserver;
use ocirl_agents::train::metrics::MetricsRow;
use ocirl_agents::train::{Algo, Phase, TrainConfig, TrainOptions, TrainProgress, train};

use crate::plot::{LineChart, Marker, Series};

use crate::eval::print_stdout;

/// Flags of `ocirl train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// The algorithm: bc, a2c, a2cfd or a2cfdoc.
    #[arg(long)]
    pub algo: Algo,
    /// The training town: a preset (town1, town2, figure8), `seed:N`, `track:N`, or a layout file;
    /// or a set (`track:A..B`, `seed:A..B`, specs joined by commas): each training episode
    /// drives one of them, as CarRacing draws a new track every episode.
    #[arg(long)]
    pub town: String,
    /// Demonstrations (a dataset directory from `ocirl collect`); needed by bc, a2cfd, a2cfdoc.
    #[arg(long)]
    pub demos: Option<PathBuf>,
    /// A training config (TOML); see `ocirl_agents::train::TrainConfig` for every key.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override one config key, e.g. `--set a2c.lr=3e-4` (repeatable, applied in order).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// The run directory (must not exist or be empty, unless --resume).
    #[arg(long)]
    pub out: PathBuf,
    /// Continue the run in --out from its latest checkpoint (a missing or empty --out: start
    /// it).
    #[arg(long)]
    pub resume: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Records the periodic evaluation episodes (labelled by update count).
    #[command(flatten)]
    pub rerun: RerunArgs,
}

/// Builds the config from the flags.
pub fn config(args: &TrainArgs) -> Result<TrainConfig> {
    let mut c = match (&args.config, args.resume) {
        (Some(p), _) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading the training config {}", p.display()))?;
            TrainConfig::from_toml_str(&text, &p.display().to_string())?
        }
        // Nothing written yet (the run was killed before its config reached the disk): the
        // run starts, from the config these flags give, as the command that was killed did.
        (None, true) if ocirl_agents::train::checkpoint::nothing_written(&args.out) => {
            eprintln!(
                "nothing to resume in {}: starting the run",
                args.out.display()
            );
            TrainConfig::defaults(args.algo)
        }
        (None, true) => {
            let p = args.out.join("config.toml");
            let text = std::fs::read_to_string(&p).with_context(|| {
                format!(
                    "cannot resume: {} is unreadable (is --out a run directory?)",
                    p.display()
                )
            })?;
            TrainConfig::from_toml_str(&text, &p.display().to_string())?
        }
        (None, false) => TrainConfig::defaults(args.algo),
    };
    c.algo = args.algo;
    c.town = args.town.clone();
    for s in &args.set {
        c.set(s)?;
    }
    c.validate()?;
    Ok(c)
}

/// Runs `ocirl train`.
pub fn run(args: &TrainArgs) -> Result<()> {
    let config = config(args)?;
    let demos = match &args.demos {
        Some(dir) => Some(
            Dataset::load(dir)
                .with_context(|| format!("loading demonstrations from {}", dir.display()))?,
        ),
        None => None,
    };
    let bar = ProgressBar::with_draw_target(Some(1), ProgressDrawTarget::stderr());
    if args.quiet || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    if let Ok(style) = ProgressStyle::with_template(
        "{prefix} [{bar:30}] {pos}/{len} updates ({elapsed}, eta {eta}) {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(format!("train {}", config.algo));
    let mut recorder = args.rerun.recorder(&format!(
        "ocirl train {} on {} -> {}",
        config.algo,
        config.town,
        args.out.display()
    ))?;
    // The learning curves go into the recording live (the periodic evaluations' episodes
    // through the observer below).
    let curves = recorder.as_mut().and_then(|r| r.curves());
    let mut on_progress = |p: &TrainProgress| {
        if let Some(c) = &curves {
            c.log(p);
        }
        bar.set_length(p.total_updates.max(1));
        bar.set_position(p.updates);
        let ret = p.mean_return.map_or("-".to_string(), |r| format!("{r:.0}"));
        let sr = p
            .success_rate
            .map_or("-".to_string(), |s| format!("{:.0}%", 100.0 * s));
        bar.set_message(format!(
            "{} | steps {} | return {ret} | success {sr}",
            p.phase.name(),
            p.env_steps
        ));
    };
    let options = TrainOptions {
        resume: args.resume,
        progress: Some(&mut on_progress),
        observer: recorder.as_mut().map(|r| r as &mut dyn EpisodeObserver),
        ..TrainOptions::default()
    };
    let summary = train(&config, demos.as_ref(), &args.out, options);
    bar.finish_and_clear();
    // The curve logger holds a handle on the stream, which is closed (its footer written)
    // only when the last handle goes (the progress closure only borrows it).
    drop(curves);
    // Close the recording on every path, so a failed run leaves a complete file.
    let closed = recorder.map(|r| r.finish()).transpose();
    let summary = summary.with_context(|| format!("training into {}", args.out.display()))?;
    closed?;
    write_curve(&args.out, &config)?;
    let last = summary.curve.last();
    print_stdout(&format!(
        "trained {} on {}: {} updates, {} env steps in {:.1} s{} -> {}\n",
        config.algo,
        config.town,
        summary.updates,
        summary.env_steps,
        summary.wall_s,
        last.map_or(String::new(), |p| format!(
            ", last return {:.0}{}",
            p.episode_return,
            p.success_rate
                .map_or(String::new(), |s| format!(", success {:.0}%", 100.0 * s))
        )),
        summary.policy_path.display()
    ))
}

/// File name of the learning-curve chart in a run directory.
pub const CURVE_FILE: &str = "curve.png";

/// The metrics rows of a run directory (`metrics.jsonl`).
pub fn read_rows(run: &Path) -> Result<Vec<MetricsRow>> {
    let path = run.join("metrics.jsonl");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .with_context(|| format!("{} line {}: not a metrics row", path.display(), i + 1))
        })
        .collect()
}

/// The legend name of a metrics series.
fn series_name(series: &str) -> String {
    match series {
        "expert" => "Expert".into(),
        "explorer" => "Explorer".into(),
        other => other.into(),
    }
}

/// The learning-curve chart of `rows` (see the module docs).
pub fn curve_chart(rows: &[MetricsRow], config: &TrainConfig) -> LineChart {
    let by_updates = config.algo == Algo::Bc;
    let x = |r: &MetricsRow| {
        if by_updates {
            r.updates as f64
        } else {
            r.env_steps as f64
        }
    };
    let mut chart = LineChart::new(
        format!("{} on {} (seed {})", config.algo, config.town, config.seed),
        if by_updates {
            "gradient updates"
        } else {
            "env steps"
        },
        "episode return",
    );
    // A2CfDoC's pre-training rows (series `policy`) are the Expert's start: one line.
    let doc = rows.iter().any(|r| r.series == "expert");
    let series_of = |r: &MetricsRow| -> String {
        if doc && r.series == "policy" {
            "expert".into()
        } else {
            r.series.clone()
        }
    };
    let mut names: Vec<String> = Vec::new();
    for r in rows {
        let s = series_of(r);
        if !names.contains(&s) {
            names.push(s);
        }
    }
    // The final policy first (A2CfDoC: the Expert), so it gets the first colour.
    names.sort_by_key(|n| n != "expert");
    for name in &names {
        let of = |r: &&MetricsRow| series_of(r) == *name;
        let train: Vec<(f64, f64)> = rows
            .iter()
            .filter(of)
            .filter_map(|r| Some((x(r), r.episode_return?)))
            .collect();
        let eval: Vec<(f64, f64)> = rows
            .iter()
            .filter(of)
            .filter_map(|r| Some((x(r), r.eval_return?)))
            .collect();
        let label = series_name(name);
        // BC's rows carry its evaluation as the episode return; do not draw it twice.
        let duplicate = by_updates && train == eval;
        if !train.is_empty() && !duplicate {
            chart
                .series
                .push(Series::new(format!("{label}: training episodes"), train));
        }
        if !eval.is_empty() {
            chart
                .series
                .push(Series::new(format!("{label}: evaluation"), eval));
        }
    }
    if let Some(end) = rows.iter().rfind(|r| r.phase == Phase::Pretrain) {
        chart.markers.push(Marker {
            x: x(end),
            label: format!("pre-training ends ({} updates)", end.updates),
        });
    }
    chart
}

/// Writes `run/curve.png` from the run's metrics.
pub fn write_curve(run: &Path, config: &TrainConfig) -> Result<PathBuf> {
    let rows = read_rows(run)?;
    let path = run.join(CURVE_FILE);
    curve_chart(&rows, config).save(&path)?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(series: &str, phase: Phase, steps: u64, ret: Option<f64>) -> MetricsRow {
        MetricsRow {
            env_steps: steps,
            updates: steps / 10,
            phase,
            series: series.into(),
            episode_return: ret,
            ..MetricsRow::default()
        }
    }

    #[test]
    fn a2cfdoc_curves_have_both_series_and_the_pretraining_marker() {
        let mut rows = vec![
            row("policy", Phase::Pretrain, 0, None),
            row("explorer", Phase::Train, 100, Some(5.0)),
            row("expert", Phase::Train, 100, Some(7.0)),
            row("explorer", Phase::Train, 200, Some(6.0)),
            row("expert", Phase::Train, 200, Some(8.0)),
        ];
        rows[0].eval_return = Some(3.0);
        rows[4].eval_return = Some(9.0);
        let chart = curve_chart(&rows, &TrainConfig::defaults(Algo::A2cfdoc));
        let names: Vec<&str> = chart.series.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "Expert: training episodes",
                "Expert: evaluation",
                "Explorer: training episodes"
            ]
        );
        assert_eq!(chart.series[0].points, [(100.0, 7.0), (200.0, 8.0)]);
        // The pre-trained network's evaluation starts the Expert's evaluation line.
        assert_eq!(chart.series[1].points, [(0.0, 3.0), (200.0, 9.0)]);
        assert_eq!(chart.markers.len(), 1);
        assert_eq!(chart.markers[0].x, 0.0);
        assert!(chart.markers[0].label.contains("pre-training"));
        let png = chart.to_png().unwrap();
        assert_eq!(&png[1..4], b"PNG");
        // A2C: one series, no marker.
        let rows = vec![row("policy", Phase::Train, 100, Some(1.0))];
        let chart = curve_chart(&rows, &TrainConfig::defaults(Algo::A2c));
        assert_eq!(chart.series.len(), 1);
        assert!(chart.markers.is_empty());
    }
}
