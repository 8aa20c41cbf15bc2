//! The study stage by stage, for drivers that spread it over machines (the Python package's
//! Ray driver, `python -m ocirl.reproduce --ray`): the plan as data (`ocirl reproduce
//! --plan-only --json`), one stage run on its own (`ocirl reproduce --stage ID`), and the
//! record it leaves.
//!
//! A stage runs under a lock of its own (`DIR/stage-records/running/ID/.lock`, also taken by a
//! whole run's workers), so no stage ever runs twice at once. A stage run on its own writes its
//! outputs atomically as in a whole run, then its record to
//! `DIR/stage-records/ID.json` (the id with every character but `[A-Za-z0-9._-]` as `%XX`),
//! atomically, with the profile's fingerprint. Many such runs share a folder at once (their
//! outputs are disjoint), so they take no folder lock and never write `state.json`; the next
//! whole `ocirl reproduce --resume` on the folder merges the records into `state.json` and,
//! finding every stage done, writes Table 1, the figures and the report from the outputs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use super::stages::{Stage, StageKind, StageRecord, State, run_alone, write_atomic};

/// Folder of the records, in the reproduction folder.
pub const RECORDS_DIR: &str = "stage-records";

/// One record file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RecordFile {
    /// The profile the stage ran with.
    profile_fingerprint: String,
    /// The stage.
    id: String,
    /// Its completion record.
    record: StageRecord,
}

/// A stage as `--plan-only --json` lists it.
#[derive(Debug, Clone, Serialize)]
pub struct PlannedStage {
    /// Its id (`--stage ID`).
    pub id: String,
    /// collect | train | eval.
    pub kind: StageKind,
    /// Ids of the stages it waits for.
    pub after: Vec<String>,
    /// What it reads: the outputs of `after`, relative to the folder.
    pub inputs: Vec<PathBuf>,
    /// What it writes, relative to the folder.
    pub outputs: Vec<PathBuf>,
    /// Estimated seconds on one core.
    pub cost_s: f64,
    /// Cores it needs: every stage runs its learner or evaluation on one thread.
    pub cpus: u32,
    /// Whether the folder already records it as finished (`state.json` or a record).
    pub done: bool,
}

/// Locks stage `id` in `dir` for this process (`DIR/stage-records/running/ID/.lock`), so that
/// it never runs twice at once: not as two `--stage` runs (a retry while an orphaned attempt
/// still runs), nor as a `--stage` run and a whole run's worker. Fails, naming the holder, when
/// it is held.
pub fn lock_stage(dir: &Path, id: &str) -> Result<ocirl_agents::dirlock::DirLock> {
    let name = file_name(id);
    let folder = dir
        .join(RECORDS_DIR)
        .join("running")
        .join(name.trim_end_matches(".json"));
    std::fs::create_dir_all(&folder).with_context(|| format!("creating {}", folder.display()))?;
    ocirl_agents::dirlock::DirLock::acquire(&folder)
        .with_context(|| format!("stage `{id}` is already running"))
}

/// The record of `id`, read by its name (on a network filesystem, opening a file by name sees
/// another node's fresh write where a directory listing may still be cached).
fn read_one(dir: &Path, id: &str, fingerprint: &str) -> Result<Option<StageRecord>> {
    let path = dir.join(RECORDS_DIR).join(file_name(id));
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let file = parse_record(&path, &text, fingerprint)?;
    Ok(Some(file.record))
}

fn parse_record(path: &Path, text: &str, fingerprint: &str) -> Result<RecordFile> {
    let file: RecordFile = serde_json::from_str(text)
        .with_context(|| format!("parsing the stage record {}", path.display()))?;
    if file.profile_fingerprint != fingerprint {
        bail!(
            "{} was written by a stage run with a different profile (fingerprint {}, this one \
             {fingerprint}); resume with the same --profile/--config/--set, or choose another \
             --out",
            path.display(),
            file.profile_fingerprint
        );
    }
    Ok(file)
}

/// The file name of `id`'s record.
fn file_name(id: &str) -> String {
    let mut name = String::with_capacity(id.len() + 5);
    for b in id.bytes() {
        if b.is_ascii_alphanumeric() || b"._-".contains(&b) {
            name.push(b as char);
        } else {
            name.push_str(&format!("%{b:02X}"));
        }
    }
    name + ".json"
}

/// Every record in `dir`, by stage id; a record of another profile is an error naming it.
pub fn read_all(dir: &Path, fingerprint: &str) -> Result<BTreeMap<String, StageRecord>> {
    let folder = dir.join(RECORDS_DIR);
    let mut out = BTreeMap::new();
    let entries = match std::fs::read_dir(&folder) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(e).with_context(|| format!("reading {}", folder.display())),
    };
    for entry in entries {
        let path = entry
            .with_context(|| format!("reading {}", folder.display()))?
            .path();
        // Temporary files of an interrupted atomic write and the locks are not records.
        if !path.is_file() || path.extension().is_none_or(|e| e != "json") {
            continue;
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let file = parse_record(&path, &text, fingerprint)?;
        out.insert(file.id, file.record);
    }
    Ok(out)
}

/// The ids the folder records as finished: `state.json`'s and the records'.
fn finished(dir: &Path, fingerprint: &str) -> Result<BTreeMap<String, StageRecord>> {
    let mut done = read_all(dir, fingerprint)?;
    let path = dir.join("state.json");
    if path.exists() {
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let state: State =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        if state.profile_fingerprint != fingerprint {
            bail!(
                "{} was made with a different profile (see its profile.toml); use the same \
                 --profile/--config/--set, or choose another --out",
                dir.display()
            );
        }
        done.extend(state.stages);
    }
    Ok(done)
}

/// The plan of `stages` in `dir` as data.
pub fn plan(dir: &Path, fingerprint: &str, stages: &[Stage<'_>]) -> Result<Vec<PlannedStage>> {
    let done = finished(dir, fingerprint)?;
    let outputs: BTreeMap<&str, &[PathBuf]> = stages
        .iter()
        .map(|s| (s.id.as_str(), s.outputs.as_slice()))
        .collect();
    Ok(stages
        .iter()
        .map(|s| PlannedStage {
            id: s.id.clone(),
            kind: s.kind,
            after: s.after.clone(),
            inputs: s
                .after
                .iter()
                .flat_map(|d| outputs.get(d.as_str()).copied().unwrap_or_default())
                .cloned()
                .collect(),
            outputs: s.outputs.clone(),
            cost_s: s.cost,
            cpus: 1,
            done: done.contains_key(&s.id),
        })
        .collect())
}

/// Runs stage `id` of `stages` alone in `dir` and records it; returns its one-line summary.
/// Its dependencies must be recorded as finished; a stage already recorded is not run again.
pub fn run_stage(
    dir: &Path,
    fingerprint: &str,
    stages: Vec<Stage<'_>>,
    id: &str,
    quiet: bool,
) -> Result<String> {
    let mut done = finished(dir, fingerprint)?;
    if let Some(record) = done.get(id) {
        return Ok(format!("{id}: already done ({})", record.summary));
    }
    let Some(stage) = stages.into_iter().find(|s| s.id == id) else {
        bail!(
            "no stage `{id}` in this study's plan (list them with `ocirl reproduce --plan-only` \
             and the same --profile/--config/--set)"
        );
    };
    // Dependencies another node just finished: their records by name.
    for d in &stage.after {
        if !done.contains_key(d)
            && let Some(record) = read_one(dir, d, fingerprint)?
        {
            done.insert(d.clone(), record);
        }
    }
    let waiting: Vec<&String> = stage
        .after
        .iter()
        .filter(|d| !done.contains_key(*d))
        .collect();
    if !waiting.is_empty() {
        bail!(
            "stage `{id}` waits for {} that {} not finished in {}",
            waiting
                .iter()
                .map(|d| format!("`{d}`"))
                .collect::<Vec<_>>()
                .join(", "),
            if waiting.len() == 1 { "has" } else { "have" },
            dir.display()
        );
    }
    let _running = lock_stage(dir, id)?;
    // It may have finished between the check above and the lock.
    if let Some(record) = read_one(dir, id, fingerprint)? {
        return Ok(format!("{id}: already done ({})", record.summary));
    }
    let record = run_alone(dir, stage, quiet)?;
    let summary = record.summary.clone();
    let file = RecordFile {
        profile_fingerprint: fingerprint.to_owned(),
        id: id.to_owned(),
        record,
    };
    let json = serde_json::to_string_pretty(&file).context("serialising the stage record")?;
    write_atomic(&dir.join(RECORDS_DIR).join(file_name(id)), json.as_bytes())?;
    Ok(format!("{id}: {summary}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_names_are_one_flat_file_per_id() {
        assert_eq!(
            file_name("eval/bc-s0/seed:5000/duration"),
            "eval%2Fbc-s0%2Fseed%3A5000%2Fduration.json"
        );
        assert_eq!(file_name("collect"), "collect.json");
        assert_ne!(file_name("a/b"), file_name("a%2Fb"));
    }
}
