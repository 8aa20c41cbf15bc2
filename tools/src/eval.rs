//! `ocirl eval`: drive N evaluation episodes of a town with a policy and report the metrics
//! (the terminal table, one JSON object with `--json`, per-episode rows with `--csv`, a Rerun
//! recording with `--rerun FILE.rrd` or `--rerun-spawn`: [`crate::rerun_log`]).
//!
//! Episodes, time budget and seeds are those of [`ocirl_agents::eval`]: evaluation seeds
//! have bit 63 set, so they never coincide with a training or collection seed.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use ocirl_agents::autopilot::{Autopilot, AutopilotConfig};
use ocirl_agents::collect::parse_tasks;
use ocirl_agents::eval::{
    EpisodeObserver, EvalConfig, MAX_EVAL_SEED, NoObserver, Policy, evaluate_observed,
};
use ocirl_sim::EnvConfig;

use crate::rerun_log::RerunArgs;

/// Flags of `ocirl eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// `autopilot`, or a trained policy: a run directory of `ocirl train` or its
    /// policy.safetensors.
    #[arg(long, default_value = "autopilot")]
    pub policy: String,
    /// A preset (town1, town2, figure8), CARLA's `carla:Town01` / `carla:Town02`, `seed:N` for a
    /// generated town, `track:N` for a generated race track, or a layout (`.toml`) or OpenDRIVE (`.xodr`) file; or
    /// a set (`track:A..B`, `seed:A..B`, specs joined by commas): episode i drives its i-th
    /// town, round the set.
    #[arg(long)]
    pub town: String,
    /// Number of episodes (of the `--tasks` in turn).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..))]
    pub episodes: u32,
    /// The tasks, taken in turn per episode: a comma-separated list of straight, one_turn,
    /// navigation. `ocirl reproduce` drives its fixed-duration evaluations on `navigation`
    /// routes only (long routes with turns): `--tasks navigation` with a duration-mode
    /// `--config` repeats them.
    #[arg(long, default_value = "straight,one_turn,navigation")]
    pub tasks: String,
    /// Evaluation seed, 0 to 2^31 - 1; the same seed gives the same episodes.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=MAX_EVAL_SEED))]
    pub seed: u64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write the per-episode rows to this CSV file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// The vehicle ("sedan", "van", a `.urdf` path); default the config's.
    #[arg(long)]
    pub vehicle: Option<String>,
    /// An env config (TOML); `--town` and `--vehicle` override its values.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Also report the success rate counting only drives whose mean speed is at least this
    /// (km/h): Table 1's fixed-duration success, which `ocirl reproduce` scores with
    /// `eval.min_speed_kmh` (10), so a row is re-measured exactly.
    #[arg(long, value_parser = parse_min_speed)]
    pub min_speed_kmh: Option<f64>,
    /// Rerun recording.
    #[command(flatten)]
    pub rerun: RerunArgs,
}

fn parse_min_speed(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!(
            "`{s}` is not a speed in km/h (a finite number >= 0)"
        )),
    }
}

/// The fraction of `rows` that succeeded at a mean speed of at least `min_kmh`.
fn success_at_speed(rows: &[ocirl_agents::eval::EpisodeRow], min_kmh: f64) -> f64 {
    let ok = rows
        .iter()
        .filter(|r| r.succeeded_at_speed(min_kmh))
        .count();
    ok as f64 / rows.len().max(1) as f64
}

/// Reads `--config` (or the default env config) and applies `--town` and `--vehicle`.
pub fn env_config(config: Option<&Path>, town: &str, vehicle: Option<&str>) -> Result<EnvConfig> {
    let mut env = match config {
        Some(p) => EnvConfig::from_file(p)
            .with_context(|| format!("reading the env config {}", p.display()))?,
        None => EnvConfig::default(),
    };
    env.town = town.to_owned();
    if let Some(v) = vehicle {
        env.vehicle = v.to_owned();
    }
    // Loads the town first so an unknown town is reported as such.
    ocirl_towns::Town::set_from_spec(town).with_context(|| format!("loading town `{town}`"))?;
    env.validate().context("invalid env config")?;
    Ok(env)
}

/// A progress bar on stderr, hidden when `hidden` or stderr is not a terminal.
pub fn progress(len: u64, hidden: bool, what: &str) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    if hidden || !std::io::stderr().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    if let Ok(style) =
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} episodes ({elapsed})")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_owned());
    bar
}

/// `autopilot`, or a trained policy: a run directory of `ocirl train` or its
/// `policy.safetensors` (with `policy.json` beside it).
pub fn load_policy_arg(spec: &str) -> Result<Box<dyn Policy>> {
    if spec == "autopilot" {
        return Ok(Box::new(Autopilot::new(AutopilotConfig::default())?));
    }
    let p = Path::new(spec);
    if !p.exists() {
        bail!(
            "unknown policy `{spec}`: use `autopilot`, a run directory of `ocirl train`, or \
             its policy.safetensors"
        );
    }
    let policy = ocirl_agents::train::load_policy(p)
        .with_context(|| format!("loading the policy {spec}"))?;
    // The network acts on one observation per step: libtorch's intra-op threads (one per core
    // by default) only add synchronisation, and on busy cores they wait for each other.
    tch::set_num_threads(1);
    Ok(Box::new(policy))
}

/// Runs `ocirl eval`.
pub fn run(args: &EvalArgs) -> Result<()> {
    let env = env_config(args.config.as_deref(), &args.town, args.vehicle.as_deref())?;
    let mut config = EvalConfig::new(&args.town, args.episodes as usize, args.seed);
    config.env = env;
    config.tasks = parse_tasks(&args.tasks).context("--tasks")?;
    let mut policy = load_policy_arg(&args.policy)?;
    let mut recorder = args.rerun.recorder(&format!(
        "ocirl eval {} on {} seed {}",
        args.policy, args.town, args.seed
    ))?;
    let bar = progress(u64::from(args.episodes), args.json, "eval");
    let mut none = NoObserver;
    let observer: &mut dyn EpisodeObserver = match recorder.as_mut() {
        Some(r) => r,
        None => &mut none,
    };
    let report = evaluate_observed(&config, policy.as_mut(), |_| bar.inc(1), observer);
    bar.finish_and_clear();
    // Close the recording on every path: a failed run still leaves a complete file of the
    // episodes it drove.
    let recorded = recorder
        .as_ref()
        .and_then(|r| Some((r.path()?.to_path_buf(), r.episodes())));
    let closed = recorder.map(|r| r.finish()).transpose();
    let report = report.context("evaluation failed")?;
    closed?;
    if let Some(csv) = &args.csv {
        ocirl_agents::fsio::write_atomic(csv, report.to_csv().as_bytes())?;
    }
    let at_speed = args
        .min_speed_kmh
        .map(|v| (v, success_at_speed(&report.rows, v)));
    let mut text = if args.json {
        let mut json = serde_json::to_value(&report).context("serialising the report")?;
        if let (Some((v, rate)), Some(obj)) = (at_speed, json.as_object_mut()) {
            obj.insert("min_speed_kmh".into(), v.into());
            obj.insert("success_rate_at_min_speed".into(), rate.into());
        }
        format!("{json}\n")
    } else {
        let mut t = report.to_string();
        if let Some((v, rate)) = at_speed {
            t.push_str(&format!(
                "success at a mean speed of at least {v} km/h: {:.1}% (Table 1's)\n",
                100.0 * rate
            ));
        }
        t
    };
    if !args.json
        && let Some(csv) = &args.csv
    {
        text.push_str(&format!("per-episode rows: {}\n", csv.display()));
    }
    if !args.json
        && let Some((p, n)) = &recorded
    {
        text.push_str(&format!(
            "rerun recording: {} ({n} episodes)\n",
            p.display()
        ));
    }
    print_stdout(&text)
}

/// Prints `text` to stdout; a closed pipe (`| head`) is not an error.
pub fn print_stdout(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e).context("writing to stdout"),
        _ => Ok(()),
    }
}
