//! `ocirl reproduce`: the paper's study end to end. Collects autopilot demonstrations on the
//! training town, trains every algorithm with every seed, evaluates each policy and the
//! autopilot on the named towns and the generated ones, and writes Table 1, Fig. 7, Fig. 8,
//! the generalization figure and `report.md` into the output folder.
//!
//! Modules: [`profile`] (the study's size), [`stages`] (the resumable stage runner),
//! [`plan`] (which stages, where they write, evaluation), [`learn`] (the seam to the
//! learners), [`stats`] (seed means and bootstrap intervals), [`table1`], [`figures`],
//! [`report`].

pub mod figures;
pub mod learn;
pub mod plan;
pub mod profile;
pub mod report;
pub mod stages;
pub mod stats;
pub mod table1;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;

use self::profile::Profile;
use self::stages::{Runner, write_atomic};

/// Flags of `ocirl reproduce`.
#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// The study's size: `quick` (2 seeds, small budgets; the README's first command) or
    /// `full` (5 seeds, larger budgets).
    #[arg(long, default_value = "quick")]
    pub profile: String,
    /// A TOML file whose keys override the profile's (any subset of `DIR/profile.toml`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// One profile override, `key=value` with a dotted key (`eval.episodes=50`); repeatable,
    /// applied after `--config`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// The output folder.
    #[arg(long, default_value = "reproduce-out")]
    pub out: PathBuf,
    /// Continue the reproduction in `--out` (same profile), skipping finished stages.
    #[arg(long)]
    pub resume: bool,
    /// No progress output (the table is still printed).
    #[arg(long, short)]
    pub quiet: bool,
}

/// The profile these flags make.
pub fn resolve_profile(args: &ReproduceArgs) -> Result<Profile> {
    let mut p = Profile::named(&args.profile)?;
    if let Some(file) = &args.config {
        let text = std::fs::read_to_string(file)
            .with_context(|| format!("reading the profile file {}", file.display()))?;
        p.overlay_toml(&text, &file.display().to_string())?;
    }
    for kv in &args.set {
        p.set(kv)?;
    }
    Ok(p)
}

/// Runs `ocirl reproduce`.
pub fn run(args: &ReproduceArgs) -> Result<()> {
    let profile = resolve_profile(args)?;
    // Towns are checked before any work.
    for t in plan::eval_towns(&profile).iter().map(|(t, _)| t) {
        ocirl_towns::Town::from_spec(t).with_context(|| format!("loading town `{t}`"))?;
    }
    let command: Vec<String> = std::env::args().collect();
    let outcome = run_study(&args.out, &profile, args.resume, args.quiet, &command)?;
    crate::eval::print_stdout(&outcome)
}

/// Runs (or resumes) the study in `dir` and writes the results; returns the text for the
/// terminal (Table 1 and where the files are).
pub fn run_study(
    dir: &Path,
    profile: &Profile,
    resume: bool,
    quiet: bool,
    command: &[String],
) -> Result<String> {
    // The plan first: every training config is built and checked before the folder is
    // touched.
    let stages = plan::stages(dir, profile)?;
    let toml = profile.to_toml();
    let fingerprint = format!("{:016x}", table1::fnv1a(&toml));
    let runner = Runner::open(dir, &fingerprint, resume, quiet)?;
    write_atomic(&dir.join("profile.toml"), toml.as_bytes())?;
    let result = runner.run(stages, profile.workers());
    // Results are written from whatever is finished, also after a failure.
    let written = write_results(&runner, profile, command);
    result.with_context(|| {
        format!(
            "the reproduction stopped; finished stages are kept: rerun with --resume --out {}",
            dir.display()
        )
    })?;
    written
}

/// Table 1, the figures and the report, from the stored stage outputs.
fn write_results(runner: &Runner, profile: &Profile, command: &[String]) -> Result<String> {
    let dir = runner.dir();
    let rows = table1::build(dir, profile)?;
    let md = table1::to_markdown(&rows, profile);
    write_atomic(&dir.join("table1.md"), md.as_bytes())?;
    write_atomic(&dir.join("table1.csv"), table1::to_csv(&rows).as_bytes())?;
    let json = serde_json::to_string_pretty(&rows).context("serialising Table 1")?;
    write_atomic(&dir.join("table1.json"), json.as_bytes())?;
    let figures = figures::write_all(dir, profile, &rows)?;
    let state = runner.state();
    let mut trust = Vec::new();
    for id in plan::a2cfdoc_runs(profile)? {
        trust.extend(learn::trust_summary(&dir.join("runs"), &id)?);
    }
    let text = report::render(&report::ReportInput {
        command,
        profile,
        state: &state,
        table_md: &md,
        rows: &rows,
        trust: &trust,
        figures: &figures,
        libtorch: libtorch_version(),
    });
    write_atomic(&dir.join("report.md"), text.as_bytes())?;
    Ok(format!(
        "{md}\nwritten to {}: table1.md, table1.csv, table1.json, {}, report.md\n",
        dir.display(),
        figures.join(", ")
    ))
}

/// The loaded libtorch's version, if it can be read.
fn libtorch_version() -> Option<String> {
    use ocirl_agents::torch_check;
    let lib = torch_check::loaded_libtorch_lib().or_else(|| {
        (!torch_check::LINKED_LIBTORCH_LIB.is_empty())
            .then(|| torch_check::LINKED_LIBTORCH_LIB.into())
    })?;
    torch_check::libtorch_version(&lib).ok()
}
