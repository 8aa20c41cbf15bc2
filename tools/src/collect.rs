//! `ocirl collect`: the thin command line over [`ocirl_agents::collect::collect_demos`]
//! (what is recorded, the task rotation and the seed rules are documented there), saved
//! atomically to a dataset directory, optionally recorded to Rerun (`--rerun FILE.rrd`,
//! `--rerun-spawn`; see [`crate::rerun_log`]).
//!
//! Episode `i` is of task `tasks[i % len]` (`--tasks`, default straight, one turn,
//! navigation) and is reset with seed `seed + i`; these seeds are checked to lie in the
//! training half of the seed space ([`ocirl_agents::eval::check_training_seeds`]), disjoint
//! from every evaluation seed.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use ocirl_agents::autopilot::SteerNoise;
use ocirl_agents::collect::{CollectConfig, collect_demos, parse_tasks};
use ocirl_agents::dataset::SaveOptions;
use ocirl_agents::eval::{EpisodeObserver, EpisodeRow};
use ocirl_sim::{Action, Env, Step};

use crate::eval::{env_config, print_stdout, progress};
use crate::rerun_log::RerunArgs;

/// Flags of `ocirl collect`.
#[derive(Debug, Args)]
pub struct CollectArgs {
    /// A preset (town1, town2, figure8), CARLA's `carla:Town01` / `carla:Town02`, `seed:N` for a
    /// generated town, `track:N` for a generated race track, or a layout (`.toml`) or OpenDRIVE (`.xodr`) file; or
    /// a set (`track:A..B`, `seed:A..B`, specs joined by commas): episode i drives its i-th
    /// town, round the set.
    #[arg(long)]
    pub town: String,
    /// Number of episodes.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub episodes: u32,
    /// First episode seed (episode i uses seed + i); must stay below 2^63.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The tasks, taken in turn per episode: a comma-separated list of straight, one_turn,
    /// navigation.
    #[arg(long, default_value = "straight,one_turn,navigation")]
    pub tasks: String,
    /// Perturb the applied steering (CARLA-style); `actions` stays the expert's label and
    /// `applied_actions` records what the car was driven with.
    #[arg(long)]
    pub noise: bool,
    /// The dataset directory to write.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Replace an existing non-empty output directory.
    #[arg(long)]
    pub overwrite: bool,
    /// The vehicle ("sedan", "van", a `.urdf` path); default the config's.
    #[arg(long)]
    pub vehicle: Option<String>,
    /// An env config (TOML); `--town` and `--vehicle` override its values.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Rerun recording.
    #[command(flatten)]
    pub rerun: RerunArgs,
}

/// Counts successes and passes every call on to an optional inner observer.
struct Tally<'a> {
    inner: Option<&'a mut dyn EpisodeObserver>,
    successes: usize,
}

impl EpisodeObserver for Tally<'_> {
    fn begin_episode(&mut self, label: &str, env: &Env) {
        if let Some(o) = self.inner.as_deref_mut() {
            o.begin_episode(label, env);
        }
    }
    fn step(&mut self, env: &Env, action: &Action, step: &Step) {
        if let Some(o) = self.inner.as_deref_mut() {
            o.step(env, action, step);
        }
    }
    fn end_episode(&mut self, row: &EpisodeRow) {
        self.successes += usize::from(row.success);
        if let Some(o) = self.inner.as_deref_mut() {
            o.end_episode(row);
        }
    }
}

/// The library config of these flags (checked, seeds included, before anything runs).
fn collect_config(args: &CollectArgs) -> Result<CollectConfig> {
    let tasks = parse_tasks(&args.tasks).context("--tasks")?;
    let config = CollectConfig {
        env: env_config(args.config.as_deref(), &args.town, args.vehicle.as_deref())?,
        episodes: args.episodes as usize,
        seed: args.seed,
        tasks,
        noise: args.noise.then(SteerNoise::default),
        ..CollectConfig::default()
    };
    config.validate().context(
        "invalid collection (collection seeds must lie below 2^63; the evaluation seeds lie above)",
    )?;
    Ok(config)
}

/// Runs `ocirl collect`.
pub fn run(args: &CollectArgs) -> Result<()> {
    if !args.overwrite
        && let Ok(mut entries) = std::fs::read_dir(&args.output)
        && entries.next().is_some()
    {
        bail!(
            "output directory {} exists and is not empty (pass --overwrite to replace it)",
            args.output.display()
        );
    }
    let config = collect_config(args)?;
    let mut recorder = args
        .rerun
        .recorder(&format!("ocirl collect {} seed {}", args.town, args.seed))?;
    let bar = progress(u64::from(args.episodes), false, "collect");
    let mut tally = Tally {
        inner: recorder.as_mut().map(|r| r as &mut dyn EpisodeObserver),
        successes: 0,
    };
    let data = collect_demos(&config, |_| bar.inc(1), Some(&mut tally));
    let successes = tally.successes;
    bar.finish_and_clear();
    // Close the recording on every path: a failed run still leaves a complete file of the
    // episodes it drove.
    let recorded = recorder
        .as_ref()
        .and_then(|r| Some((r.path()?.to_path_buf(), r.episodes())));
    let closed = recorder.map(|r| r.finish()).transpose();
    let data = data.context("collecting demonstrations")?;
    closed?;
    data.save(
        &args.output,
        SaveOptions {
            overwrite: args.overwrite,
        },
    )
    .with_context(|| format!("saving the dataset to {}", args.output.display()))?;
    let mut text = format!(
        "collected {} episodes, {} transitions, {successes}/{} successful -> {}\n",
        data.episodes(),
        data.len(),
        args.episodes,
        args.output.display()
    );
    if let Some((p, n)) = &recorded {
        text.push_str(&format!(
            "rerun recording: {} ({n} episodes)\n",
            p.display()
        ));
    }
    print_stdout(&text)
}
