//! `ocirl train`: trains BC, A2C, A2CfD or A2CfDoC into a run directory (see
//! [`ocirl_agents::train`] for its layout), with a progress bar showing the current return
//! and success rate.
//!
//! The config is the algorithm's defaults, or `--config FILE.toml`, then `--algo` and
//! `--town`, then each `--set key=value` in order. With `--resume` and no `--config`, the
//! run's own `config.toml` is the base, so `ocirl train --algo A --town T --out DIR --resume`
//! continues a killed run.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use ocirl_agents::dataset::Dataset;
use ocirl_agents::train::{Algo, TrainConfig, TrainOptions, TrainProgress, train};

use crate::eval::print_stdout;

/// Flags of `ocirl train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// The algorithm: bc, a2c, a2cfd or a2cfdoc.
    #[arg(long)]
    pub algo: Algo,
    /// The training town: a preset (town1, town2, figure8), `seed:N`, or a layout file.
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
    /// Continue the run in --out from its latest checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Builds the config from the flags.
pub fn config(args: &TrainArgs) -> Result<TrainConfig> {
    let mut c = match (&args.config, args.resume) {
        (Some(p), _) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading the training config {}", p.display()))?;
            TrainConfig::from_toml_str(&text, &p.display().to_string())?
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
    let mut on_progress = |p: &TrainProgress| {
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
        ..TrainOptions::default()
    };
    let summary = train(&config, demos.as_ref(), &args.out, options);
    bar.finish_and_clear();
    let summary = summary.with_context(|| format!("training into {}", args.out.display()))?;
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
