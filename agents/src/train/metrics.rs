//! Training metrics: the episode window, metric rows, and the `metrics.jsonl` / `metrics.csv`
//! files of a run.
//!
//! Rows are appended as they are made; a checkpoint holds every row made so far, and a resumed
//! run rewrites both files from it, so rows of an interrupted tail never survive.

use std::collections::{BTreeMap, VecDeque};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::csvio::Plain;
use crate::train::{CurvePoint, Phase, TrainError};

/// The last `capacity` finished training episodes (returns in env units) and counters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct EpisodeWindow {
    /// Window size.
    pub capacity: usize,
    /// `(return, success)` of the latest episodes, oldest first.
    pub recent: VecDeque<(f64, bool)>,
    /// Episodes finished so far.
    pub total: u64,
}

impl EpisodeWindow {
    /// An empty window of `capacity` episodes.
    pub fn new(capacity: usize) -> Self {
        EpisodeWindow {
            capacity,
            recent: VecDeque::new(),
            total: 0,
        }
    }

    /// Adds one finished episode.
    pub fn push(&mut self, ret: f64, success: bool) {
        if self.recent.len() == self.capacity {
            self.recent.pop_front();
        }
        self.recent.push_back((ret, success));
        self.total += 1;
    }

    /// Mean return over the window.
    pub fn mean_return(&self) -> Option<f64> {
        (!self.recent.is_empty())
            .then(|| self.recent.iter().map(|r| r.0).sum::<f64>() / self.recent.len() as f64)
    }

    /// Success rate over the window.
    pub fn success_rate(&self) -> Option<f64> {
        (!self.recent.is_empty())
            .then(|| self.recent.iter().filter(|r| r.1).count() as f64 / self.recent.len() as f64)
    }
}

/// One metrics row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct MetricsRow {
    /// Env steps so far.
    pub env_steps: u64,
    /// Updates so far.
    pub updates: u64,
    /// Phase.
    pub phase: Phase,
    /// Which network the episode columns describe: "policy", or "expert"/"explorer" for
    /// A2CfDoC.
    pub series: String,
    /// Training episodes finished so far.
    pub episodes: u64,
    /// Mean training-episode return over the window (env units).
    pub episode_return: Option<f64>,
    /// Training success rate over the window.
    pub success_rate: Option<f64>,
    /// Success rate of the evaluation made at this row, if any.
    pub eval_success_rate: Option<f64>,
    /// Mean return of the evaluation episodes, if any.
    pub eval_return: Option<f64>,
    /// Env steps per second since the previous row (wall clock).
    pub env_steps_per_s: Option<f64>,
    /// Gradient updates per second since the previous row (wall clock).
    pub updates_per_s: Option<f64>,
    /// Loss terms, averaged over the updates since the previous row.
    pub losses: BTreeMap<String, f64>,
}

impl MetricsRow {
    /// The curve point of this row, when it has an episode return.
    pub fn curve_point(&self) -> Option<CurvePoint> {
        Some(CurvePoint {
            env_steps: self.env_steps,
            updates: self.updates,
            phase: self.phase,
            episode_return: self.episode_return?,
            episodes: self.episodes,
            success_rate: self.success_rate,
        })
    }
}

/// Loss columns of `metrics.csv`, in order (the JSONL has every term); `reward_per_step` is
/// the mean env reward per step of the interval's rollouts (env units).
pub const CSV_LOSSES: [&str; 12] = [
    "reward_per_step",
    "total",
    "value_loss",
    "policy_loss",
    "entropy",
    "imitation_loss",
    "margin_loss",
    "imitation_applied",
    "grad_norm",
    "bc_loss",
    "val_loss",
    "log_std",
];

/// The columns of a `metrics.csv` line before the [`CSV_LOSSES`]: the header is these
/// field names (the first fields of [`MetricsRow`]); floats print as `{}` does.
#[derive(Serialize)]
struct CsvColumns<'a> {
    env_steps: u64,
    updates: u64,
    phase: Phase,
    series: &'a str,
    episodes: u64,
    episode_return: Plain,
    success_rate: Plain,
    eval_success_rate: Plain,
    eval_return: Plain,
    env_steps_per_s: Plain,
    updates_per_s: Plain,
}

impl<'a> From<&'a MetricsRow> for CsvColumns<'a> {
    fn from(r: &'a MetricsRow) -> Self {
        CsvColumns {
            env_steps: r.env_steps,
            updates: r.updates,
            phase: r.phase,
            series: &r.series,
            episodes: r.episodes,
            episode_return: Plain(r.episode_return),
            success_rate: Plain(r.success_rate),
            eval_success_rate: Plain(r.eval_success_rate),
            eval_return: Plain(r.eval_return),
            env_steps_per_s: Plain(r.env_steps_per_s),
            updates_per_s: Plain(r.updates_per_s),
        }
    }
}

fn csv_header() -> String {
    let mut names = crate::csvio::field_names(&CsvColumns::from(&MetricsRow::default()));
    names.extend(CSV_LOSSES.map(String::from));
    crate::csvio::lines([names])
}

fn csv_line(r: &MetricsRow) -> String {
    let losses = CSV_LOSSES.map(|l| Plain(r.losses.get(l).copied()));
    crate::csvio::lines([(CsvColumns::from(r), losses)])
}

/// The metrics files of a run.
#[derive(Debug)]
pub struct MetricsFiles {
    jsonl: PathBuf,
    csv: PathBuf,
    /// Every row so far (saved in checkpoints).
    pub rows: Vec<MetricsRow>,
}

impl MetricsFiles {
    /// (Re)writes both files in `dir` from `rows`.
    pub fn create(dir: &Path, rows: Vec<MetricsRow>) -> Result<Self, TrainError> {
        let m = MetricsFiles {
            jsonl: dir.join("metrics.jsonl"),
            csv: dir.join("metrics.csv"),
            rows,
        };
        let mut j = String::new();
        let mut c = csv_header();
        for r in &m.rows {
            j.push_str(&serde_json::to_string(r).expect("a row serialises"));
            j.push('\n');
            c.push_str(&csv_line(r));
        }
        write_atomic(&m.jsonl, j.as_bytes())?;
        write_atomic(&m.csv, c.as_bytes())?;
        Ok(m)
    }

    /// Appends a row to both files.
    pub fn push(&mut self, row: MetricsRow) -> Result<(), TrainError> {
        let mut line = serde_json::to_string(&row).expect("a row serialises");
        line.push('\n');
        append(&self.jsonl, line.as_bytes())?;
        append(&self.csv, csv_line(&row).as_bytes())?;
        self.rows.push(row);
        Ok(())
    }

    /// The learning curve of `series`.
    pub fn curve(&self, series: &str) -> Vec<CurvePoint> {
        self.rows
            .iter()
            .filter(|r| r.series == series)
            .filter_map(MetricsRow::curve_point)
            .collect()
    }
}

fn append(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .and_then(|mut f| f.write_all(bytes))
        .map_err(|e| TrainError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
}

/// Writes `bytes` to `path` atomically (a temporary file beside it, synced, then renamed).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    crate::fsio::write_atomic(path, bytes).map_err(|e| TrainError::Io {
        path: e.path,
        message: e.error.to_string(),
    })
}

/// Averages loss terms over the updates of a logging interval.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LossMeans {
    sums: BTreeMap<String, f64>,
    counts: BTreeMap<String, u64>,
}

impl LossMeans {
    /// Adds one update's terms.
    pub fn add(&mut self, terms: &[(impl AsRef<str>, f64)]) {
        for (k, v) in terms {
            *self.sums.entry(k.as_ref().to_owned()).or_default() += v;
            *self.counts.entry(k.as_ref().to_owned()).or_default() += 1;
        }
    }

    /// The means, and resets.
    pub fn take(&mut self) -> BTreeMap<String, f64> {
        let out = self
            .sums
            .iter()
            .map(|(k, s)| (k.clone(), s / self.counts[k] as f64))
            .collect();
        self.sums.clear();
        self.counts.clear();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_keeps_the_latest() {
        let mut w = EpisodeWindow::new(2);
        assert_eq!(w.mean_return(), None);
        w.push(1.0, true);
        w.push(3.0, false);
        w.push(5.0, false);
        assert_eq!(w.total, 3);
        assert_eq!(w.mean_return(), Some(4.0));
        assert_eq!(w.success_rate(), Some(0.0));
    }

    #[test]
    fn files_rewrite_and_append() {
        let dir = tempfile::tempdir().unwrap();
        let row = MetricsRow {
            env_steps: 5,
            series: "policy".into(),
            episode_return: Some(2.0),
            losses: [("total".to_string(), 0.5)].into(),
            ..Default::default()
        };
        let mut m = MetricsFiles::create(dir.path(), vec![row.clone()]).unwrap();
        m.push(row.clone()).unwrap();
        let csv = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
        assert_eq!(csv.lines().count(), 3);
        assert!(
            csv.lines()
                .nth(1)
                .unwrap()
                .starts_with("5,0,train,policy,0,2,")
        );
        assert_eq!(
            csv.lines().next().unwrap().split(',').count(),
            11 + CSV_LOSSES.len()
        );
        let j = std::fs::read_to_string(dir.path().join("metrics.jsonl")).unwrap();
        let back: MetricsRow = serde_json::from_str(j.lines().next().unwrap()).unwrap();
        assert_eq!(back, row);
        assert_eq!(m.curve("policy").len(), 2);
        let mut l = LossMeans::default();
        l.add(&[("a", 1.0)]);
        l.add(&[("a", 3.0)]);
        assert_eq!(l.take()["a"], 2.0);
        assert!(l.take().is_empty());
    }
}
