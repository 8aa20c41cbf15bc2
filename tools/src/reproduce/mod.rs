//! `ocirl reproduce`: the paper's study end to end. Collects autopilot demonstrations on the
//! training town, trains every algorithm with every seed, evaluates each policy and the
//! autopilot on the named towns and the generated ones, and writes Table 1, Fig. 7, Fig. 8,
//! the generalization figure and `report.md` into the output folder.
//!
//! Modules: [`profile`] (the study's size), [`stages`] (the resumable stage runner),
//! [`records`] (the study stage by stage: the plan as data, one stage alone),
//! [`study`] (which stages, where they write, evaluation), [`run_id`] (a training run's
//! name), [`learners`] (the seam to the learners), [`stats`] (seed means and bootstrap
//! intervals), [`table1`], [`figures`], [`report`].

pub mod figures;
pub mod learners;
pub mod profile;
pub mod records;
pub mod report;
pub mod run_id;
pub mod stages;
pub mod stats;
pub mod study;
pub mod table1;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, ensure};
use clap::{Args, ValueEnum};

use self::profile::{Profile, ProfileKind, Study};
use self::stages::{Runner, write_atomic};

/// Flags of `ocirl reproduce`.
#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// Which of the paper's two experiments: `towns` (CARLA's half: town1, the held-out town2
    /// and generated towns, eq. 10), `carracing` (CarRacing-v0's half: laps of training and
    /// held-out race tracks, eq. 9, the raster through the CNN) or `all` (both, one after the
    /// other, into `OUT/towns` and `OUT/carracing`).
    #[arg(long, value_enum, default_value_t = StudyChoice::Towns)]
    pub study: StudyChoice,
    /// The study's size: `quick` (2 seeds, small budgets; the README's first command), `full`
    /// (5 seeds, the paper's budgets; A2C with the departures docs/departures.md tables),
    /// `full-literal` (`full` with the paper's A2C as written) or `ablate` (A2C and A2CfDoC
    /// with one variant per candidate cause of their failures, 2 seeds, on a development
    /// evaluation seed). The CarRacing study has `quick` and `full` (3 seeds, the paper's
    /// 200,000 env steps), also named `carracing-quick` and `carracing-full`.
    // Parsed by `ProfileKind`'s `FromStr`, whose message (the names) clap prints for an
    // unknown one; a name that the study has not (`--study carracing --profile ablate`) is
    // refused when the profile is resolved.
    #[arg(long, default_value = "quick")]
    pub profile: ProfileKind,
    /// A TOML file whose keys override the profile's (any subset of `DIR/profile.toml`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// One profile override, `key=value` with a dotted key (`eval.episodes=50`); repeatable,
    /// applied after `--config`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// The output folder [default: `reproduce-out`; `reproduce-carracing-out` for `--study
    /// carracing`].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the reproduction in `--out` (same profile), skipping finished stages.
    #[arg(long)]
    pub resume: bool,
    /// No progress output (the table is still printed).
    #[arg(long, short)]
    pub quiet: bool,
    /// Print the plan (every stage with its kind, dependencies, inputs, outputs, cost and
    /// whether `--out` already has it) and run nothing.
    #[arg(long, conflicts_with_all = ["stage", "resume"])]
    pub plan_only: bool,
    /// With `--plan-only`: the plan as JSON on stdout.
    #[arg(long, requires = "plan_only")]
    pub json: bool,
    /// Run exactly this stage (an id from `--plan-only`) in `--out` and record it; its
    /// dependencies must be finished there. Many such runs may share a folder at once (what
    /// `python -m ocirl.reproduce --ray` does); a whole `ocirl reproduce --resume` then writes
    /// the results. Needs one study (not `--study all`).
    #[arg(long, value_name = "ID", conflicts_with = "resume")]
    pub stage: Option<String>,
    /// Write a Rerun recording of every training and evaluation stage that runs into this
    /// folder (`train_a2c-s0.rrd`, `eval_bc-s0_town2_duration.rrd`, ...; view one with `rerun
    /// FILE.rrd`; with `--study all`, into `DIR/towns` and `DIR/carracing`). Recording changes
    /// no result and is not part of the profile; stages already done in `--out` are not rerun,
    /// so they get none.
    #[arg(long, value_name = "DIR")]
    pub rerun: Option<PathBuf>,
}

/// What `--study` names: one of the two studies, or both.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StudyChoice {
    /// [`Study::Towns`].
    Towns,
    /// [`Study::Carracing`].
    Carracing,
    /// Both, one after the other.
    All,
}

// By hand rather than derived, so that the help lists the names alone (a derived one would
// add each variant's doc).
impl ValueEnum for StudyChoice {
    fn value_variants<'a>() -> &'a [Self] {
        &[StudyChoice::Towns, StudyChoice::Carracing, StudyChoice::All]
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        Some(clap::builder::PossibleValue::new(match self {
            StudyChoice::Towns => Study::Towns.name(),
            StudyChoice::Carracing => Study::Carracing.name(),
            StudyChoice::All => "all",
        }))
    }
}

impl StudyChoice {
    /// The studies it names, in the order they run.
    pub fn studies(self) -> Vec<Study> {
        match self {
            StudyChoice::Towns => vec![Study::Towns],
            StudyChoice::Carracing => vec![Study::Carracing],
            StudyChoice::All => vec![Study::Towns, Study::Carracing],
        }
    }
}

/// The profile these flags make for `study`.
pub fn resolve_profile(args: &ReproduceArgs, study: Study) -> Result<Profile> {
    let mut p = Profile::of_study(study, args.profile)?;
    if let Some(file) = &args.config {
        let text = std::fs::read_to_string(file)
            .with_context(|| format!("reading the profile file {}", file.display()))?;
        p.overlay_toml(&text, &file.display().to_string())?;
    }
    for kv in &args.set {
        p.set(kv)?;
    }
    p.check_training()?;
    Ok(p)
}

/// The studies `--study` names, each with its output folder.
fn studies(args: &ReproduceArgs) -> Result<Vec<(Study, PathBuf)>> {
    let [study] = args.study.studies()[..] else {
        ensure!(
            args.stage.is_none(),
            "`--stage` runs one stage of one study: name `--study towns` or `--study carracing`"
        );
        let out = args.out.clone().unwrap_or_else(|| "reproduce-out".into());
        return Ok(args
            .study
            .studies()
            .into_iter()
            .map(|s| (s, out.join(s.name())))
            .collect());
    };
    let default = match study {
        Study::Towns => "reproduce-out",
        Study::Carracing => "reproduce-carracing-out",
    };
    Ok(vec![(
        study,
        args.out.clone().unwrap_or_else(|| default.into()),
    )])
}

/// Runs `ocirl reproduce`: every study `--study` names, each profile resolved and its towns
/// loaded before any of them starts.
pub fn run(args: &ReproduceArgs) -> Result<()> {
    let mut todo = Vec::new();
    for (study, out) in studies(args)? {
        let profile = resolve_profile(args, study)?;
        for t in study::eval_towns(&profile).iter().map(|(t, _)| t) {
            ocirl_towns::Town::set_from_spec(t).with_context(|| format!("loading town `{t}`"))?;
        }
        ocirl_towns::Town::set_from_spec(&profile.train_town)
            .with_context(|| format!("loading the training town `{}`", profile.train_town))?;
        todo.push((out, profile));
    }
    for (out, profile) in &todo {
        // Both studies have stages of the same ids: `--study all` records each into its own
        // folder.
        let rerun = match &args.rerun {
            Some(dir) if args.study == StudyChoice::All => Some(dir.join(profile.study.name())),
            other => other.clone(),
        };
        run_one(args, out, profile, rerun.as_deref())?;
    }
    Ok(())
}

/// One study of `ocirl reproduce` in `out`, recording its stages into `rerun` if given.
fn run_one(
    args: &ReproduceArgs,
    out: &Path,
    profile: &Profile,
    rerun: Option<&Path>,
) -> Result<()> {
    if args.plan_only {
        return print_plan(out, profile, args.json);
    }
    if let Some(dir) = rerun {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the recordings folder {}", dir.display()))?;
    }
    if let Some(id) = &args.stage {
        let stages = study::stages_recorded(out, profile, rerun)?;
        let fingerprint = fingerprint(profile);
        let line = records::run_stage(out, &fingerprint, stages, id, args.quiet)?;
        return crate::eval::print_stdout(&format!("{line}\n"));
    }
    let command: Vec<String> = std::env::args().collect();
    let outcome = run_study(out, profile, args.resume, args.quiet, &command, rerun)?;
    crate::eval::print_stdout(&outcome)
}

/// The profile's fingerprint, which a folder's state and stage records carry.
fn fingerprint(profile: &Profile) -> String {
    format!("{:016x}", table1::fnv1a(&profile.to_toml()))
}

/// `--plan-only`: the stages as a table or JSON; writes nothing.
fn print_plan(dir: &Path, profile: &Profile, json: bool) -> Result<()> {
    let stages = study::stages(dir, profile)?;
    let planned = records::plan(dir, &fingerprint(profile), &stages)?;
    let text = if json {
        serde_json::to_string_pretty(&planned).context("serialising the plan")? + "\n"
    } else {
        let mut t = format!(
            "{} stages ({} done), {} s estimated on one core\n",
            planned.len(),
            planned.iter().filter(|s| s.done).count(),
            planned.iter().map(|s| s.cost_s).sum::<f64>().round()
        );
        for s in &planned {
            t += &format!(
                "{} {:<48} after [{}]\n",
                if s.done { "done" } else { "todo" },
                s.id,
                s.after.join(", ")
            );
        }
        t
    };
    crate::eval::print_stdout(&text)
}

/// Runs (or resumes) the study in `dir` and writes the results, the stages that run
/// recorded into `rerun` when given; returns the text for the terminal (Table 1 and where the
/// files are).
pub fn run_study(
    dir: &Path,
    profile: &Profile,
    resume: bool,
    quiet: bool,
    command: &[String],
    rerun: Option<&Path>,
) -> Result<String> {
    // The plan first: every training config is built and checked before the folder is
    // touched.
    let stages = study::stages_recorded(dir, profile, rerun)?;
    let toml = profile.to_toml();
    let runner = Runner::open(dir, &fingerprint(profile), resume, quiet)?;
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
    for id in study::a2cfdoc_runs(profile)? {
        trust.extend(learners::trust_summary(&dir.join("runs"), &id.to_string())?);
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
