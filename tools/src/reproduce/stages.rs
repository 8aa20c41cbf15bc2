//! The stage runner: a reproduction is a list of named stages with dependencies; each writes
//! its outputs atomically, then a completion record goes into `DIR/state.json` (itself
//! rewritten atomically). A killed reproduction run again with `--resume` skips every
//! recorded stage and redoes only the unfinished ones, whose partial outputs are overwritten.
//!
//! Independent stages run on `workers` threads at once (the machine's cores). Progress is one
//! bar over every stage, weighted by each stage's estimated cost in seconds; the remaining
//! time is the remaining cost divided by the rate measured in this session (so a resumed
//! run's estimate is not flattered by the stages it skipped). Without a terminal, one line
//! per finished stage goes to stderr instead.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};

/// Version of the `state.json` format.
pub const STATE_VERSION: u32 = 1;

/// What `state.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// [`STATE_VERSION`].
    pub version: u32,
    /// Fingerprint of the profile this folder was made with; `--resume` refuses another.
    pub profile_fingerprint: String,
    /// One entry per finished stage, by id.
    pub stages: BTreeMap<String, StageRecord>,
    /// Each invocation's start (Unix seconds) and wall time, s.
    pub sessions: Vec<Session>,
}

/// A finished stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    /// Unix time it finished, s.
    pub finished_unix: u64,
    /// Its wall time, s.
    pub wall_s: f64,
    /// A one-line result for the log ("town2 duration: 97/100").
    pub summary: String,
}

/// One invocation of the reproduction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Session {
    /// Unix time it started, s.
    pub started_unix: u64,
    /// Wall time until it ended (or until the last stage it finished), s.
    pub wall_s: f64,
    /// Stages it ran.
    pub stages_run: usize,
}

/// What a stage's work function is handed.
pub struct StageCtx<'a> {
    /// The reproduction folder.
    pub dir: &'a Path,
    id: &'a str,
    progress: &'a ProgressState,
    cost: f64,
}

impl StageCtx<'_> {
    /// Reports the fraction (0..1) of this stage done, for the progress bar.
    pub fn set_fraction(&self, fraction: f64) {
        self.progress
            .set_partial(self.id, self.cost * fraction.clamp(0.0, 1.0));
    }
}

/// The work of one stage; returns its one-line summary.
pub type Work<'s> = Box<dyn FnOnce(&StageCtx<'_>) -> Result<String> + Send + 's>;

/// What a stage does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StageKind {
    /// Records the demonstrations.
    Collect,
    /// Trains one run (or a shared pre-training).
    Train,
    /// Evaluates one policy on one town in one mode.
    Eval,
}

/// One stage.
pub struct Stage<'s> {
    /// Unique id, also the key in `state.json` ("eval/bc-s0/town2/duration").
    pub id: String,
    /// What it does.
    pub kind: StageKind,
    /// Ids of stages that must finish first.
    pub after: Vec<String>,
    /// What it writes, relative to the reproduction folder (a folder or a file); a stage's
    /// inputs are the outputs of the stages it waits for.
    pub outputs: Vec<PathBuf>,
    /// Estimated cost, s (weights the progress bar).
    pub cost: f64,
    /// The work.
    pub work: Work<'s>,
}

/// The runner of one reproduction folder.
pub struct Runner {
    dir: PathBuf,
    /// One reproduction writes a folder at a time (`ocirl_agents::dirlock`).
    _lock: ocirl_agents::dirlock::DirLock,
    state: Mutex<State>,
    session: usize,
    started: Instant,
    quiet: bool,
}

impl Runner {
    /// Opens `dir` for a reproduction made with the profile `fingerprint`. A folder with a
    /// `state.json` is continued only with `resume` and the same fingerprint; without
    /// `resume` it is an error, so finished work is never overwritten by accident. The folder
    /// is locked while the runner lives: a second reproduction started on it refuses.
    pub fn open(dir: &Path, fingerprint: &str, resume: bool, quiet: bool) -> Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let lock = ocirl_agents::dirlock::DirLock::acquire(dir)?;
        let path = dir.join("state.json");
        let mut state = if path.exists() {
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("reading {}", path.display()))?;
            let state: State = serde_json::from_str(&text)
                .with_context(|| format!("parsing {}", path.display()))?;
            if !resume {
                bail!(
                    "{} already holds a reproduction ({} stages done): pass --resume to continue \
                     it, or choose another --out",
                    dir.display(),
                    state.stages.len()
                );
            }
            if state.version != STATE_VERSION {
                bail!(
                    "{}: state version {} (this build writes {STATE_VERSION}); use a fresh --out",
                    path.display(),
                    state.version
                );
            }
            if state.profile_fingerprint != fingerprint {
                bail!(
                    "{} was made with a different profile (see its profile.toml); resume it with \
                     the same --profile/--config/--set, or choose another --out",
                    dir.display()
                );
            }
            state
        } else {
            State {
                version: STATE_VERSION,
                profile_fingerprint: fingerprint.to_owned(),
                stages: BTreeMap::new(),
                sessions: Vec::new(),
            }
        };
        // Stages run one by one elsewhere (`ocirl reproduce --stage`, e.g. by the Ray driver)
        // left records of their own: they join the state.
        let records = super::records::read_all(dir, fingerprint)?;
        if !records.is_empty() && !resume && !path.exists() {
            bail!(
                "{} holds {} stage record(s) of a reproduction run stage by stage: pass --resume \
                 to continue it, or choose another --out",
                dir.display(),
                records.len()
            );
        }
        for (id, record) in records {
            state.stages.entry(id).or_insert(record);
        }
        state.sessions.push(Session {
            started_unix: unix_now(),
            wall_s: 0.0,
            stages_run: 0,
        });
        let session = state.sessions.len() - 1;
        let runner = Self {
            dir: dir.to_path_buf(),
            _lock: lock,
            state: Mutex::new(state),
            session,
            started: Instant::now(),
            quiet,
        };
        runner.save()?;
        Ok(runner)
    }

    /// The reproduction folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// A copy of the state.
    pub fn state(&self) -> State {
        self.lock().clone()
    }

    /// Whether stage `id` is recorded as finished.
    pub fn is_done(&self, id: &str) -> bool {
        self.lock().stages.contains_key(id)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Writes `state.json` atomically (with this session's wall time so far).
    fn save(&self) -> Result<()> {
        let text = {
            let mut s = self.lock();
            s.sessions[self.session].wall_s = self.started.elapsed().as_secs_f64();
            serde_json::to_string_pretty(&*s).context("serialising the state")?
        };
        write_atomic(&self.dir.join("state.json"), text.as_bytes())
    }

    /// Runs every stage not yet recorded, `workers` at a time, each after its dependencies.
    /// On a failure no further stage starts, the running ones finish, and the first error is
    /// returned (the finished stages stay recorded, so `--resume` continues from there).
    pub fn run(&self, stages: Vec<Stage<'_>>, workers: usize) -> Result<()> {
        let ids: Vec<String> = stages.iter().map(|s| s.id.clone()).collect();
        for (i, s) in stages.iter().enumerate() {
            if ids[..i].contains(&s.id) {
                bail!("internal: stage `{}` is listed twice", s.id);
            }
            for d in &s.after {
                if !ids.contains(d) && !self.is_done(d) {
                    bail!("internal: stage `{}` waits for unknown stage `{d}`", s.id);
                }
            }
        }
        let total: f64 = stages.iter().map(|s| s.cost).sum();
        let done_cost: f64 = stages
            .iter()
            .filter(|s| self.is_done(&s.id))
            .map(|s| s.cost)
            .sum();
        let pending: Vec<Stage<'_>> = stages
            .into_iter()
            .filter(|s| !self.is_done(&s.id))
            .collect();
        let n_pending = pending.len();
        let n_total = ids.len();
        let progress =
            ProgressState::new(total, done_cost, n_total, n_total - n_pending, self.quiet);
        if pending.is_empty() {
            progress.finish();
            return Ok(());
        }
        let queue = Mutex::new(Queue {
            pending: pending.into_iter().map(Some).collect(),
            running: 0,
            failed: None,
        });
        let wake = Condvar::new();
        let workers = workers.clamp(1, n_pending);
        std::thread::scope(|scope| {
            for _ in 0..workers {
                scope.spawn(|| self.worker(&queue, &wake, &progress));
            }
        });
        progress.finish();
        let q = queue.into_inner().unwrap_or_else(|e| e.into_inner());
        self.save()?;
        match q.failed {
            Some(err) => Err(err),
            None => Ok(()),
        }
    }

    fn worker(&self, queue: &Mutex<Queue<'_>>, wake: &Condvar, progress: &ProgressState) {
        // libtorch's thread count is per thread (OpenMP's and MKL's settings are thread-local):
        // every stage computes on one, whichever thread runs it, as a stage run alone does.
        tch::set_num_threads(1);
        loop {
            let stage = {
                let mut q = queue.lock().unwrap_or_else(|e| e.into_inner());
                loop {
                    if q.failed.is_some() {
                        return;
                    }
                    let ready = q.pending.iter().position(|s| {
                        s.as_ref()
                            .is_some_and(|s| s.after.iter().all(|d| self.is_done(d)))
                    });
                    if let Some(i) = ready {
                        q.running += 1;
                        break q.pending[i].take().expect("checked above");
                    }
                    if q.pending.iter().all(Option::is_none) {
                        return;
                    }
                    if q.running == 0 {
                        // Nothing runs and nothing is ready: a dependency can never finish.
                        q.failed = Some(anyhow::anyhow!(
                            "internal: stages wait for each other in a cycle"
                        ));
                        wake.notify_all();
                        return;
                    }
                    q = wake.wait(q).unwrap_or_else(|e| e.into_inner());
                }
            };
            let id = stage.id.clone();
            let cost = stage.cost;
            progress.start(&id);
            let t0 = Instant::now();
            let ctx = StageCtx {
                dir: &self.dir,
                id: &id,
                progress,
                cost,
            };
            let result = super::records::lock_stage(&self.dir, &id)
                .and_then(|_running| (stage.work)(&ctx).with_context(|| format!("stage `{id}`")));
            let wall_s = t0.elapsed().as_secs_f64();
            let result = result.and_then(|summary| {
                {
                    let mut s = self.lock();
                    s.stages.insert(
                        id.clone(),
                        StageRecord {
                            finished_unix: unix_now(),
                            wall_s,
                            summary: summary.clone(),
                        },
                    );
                    s.sessions[self.session].stages_run += 1;
                }
                self.save()?;
                Ok(summary)
            });
            progress.stage_done(&id, cost, wall_s, result.as_ref().ok().map(String::as_str));
            let mut q = queue.lock().unwrap_or_else(|e| e.into_inner());
            q.running -= 1;
            if let Err(e) = result
                && q.failed.is_none()
            {
                q.failed = Some(e);
            }
            // Remove the finished slot so the queue shrinks.
            q.pending.retain(Option::is_some);
            wake.notify_all();
        }
    }
}

/// Runs one stage by itself in `dir` (no folder lock: stages run this way write disjoint
/// outputs, and several run at once), with a bar of its own unless `quiet`; returns its
/// record. The caller checks its dependencies and stores the record.
pub fn run_alone(dir: &Path, stage: Stage<'_>, quiet: bool) -> Result<StageRecord> {
    // One libtorch thread, as on the runner's workers.
    tch::set_num_threads(1);
    let progress = ProgressState::new(stage.cost, 0.0, 1, 0, quiet);
    progress.start(&stage.id);
    let t0 = Instant::now();
    let ctx = StageCtx {
        dir,
        id: &stage.id,
        progress: &progress,
        cost: stage.cost,
    };
    let result = (stage.work)(&ctx).with_context(|| format!("stage `{}`", stage.id));
    let wall_s = t0.elapsed().as_secs_f64();
    progress.stage_done(
        &stage.id,
        stage.cost,
        wall_s,
        result.as_ref().ok().map(String::as_str),
    );
    progress.finish();
    Ok(StageRecord {
        finished_unix: unix_now(),
        wall_s,
        summary: result?,
    })
}

struct Queue<'s> {
    pending: Vec<Option<Stage<'s>>>,
    running: usize,
    failed: Option<anyhow::Error>,
}

/// The progress bar and the remaining-time estimate.
struct ProgressState {
    bar: ProgressBar,
    inner: Mutex<ProgressInner>,
    started: Instant,
    terminal: bool,
    quiet: bool,
}

struct ProgressInner {
    total: f64,
    /// Cost finished before this session.
    done_before: f64,
    /// Cost finished in this session.
    done_now: f64,
    /// Partial cost of running stages, by id.
    partial: BTreeMap<String, f64>,
    stages_total: usize,
    stages_done: usize,
    running: Vec<String>,
}

/// Bar resolution: the bar counts thousandths of the total cost.
const BAR_LEN: u64 = 1000;

impl ProgressState {
    fn new(
        total: f64,
        done_before: f64,
        stages_total: usize,
        stages_done: usize,
        quiet: bool,
    ) -> Self {
        let terminal = std::io::stderr().is_terminal() && !quiet;
        let bar = ProgressBar::with_draw_target(Some(BAR_LEN), ProgressDrawTarget::stderr());
        if !terminal {
            bar.set_draw_target(ProgressDrawTarget::hidden());
        }
        if let Ok(style) =
            ProgressStyle::with_template("[{elapsed_precise}] [{bar:30}] {percent:>3}% {msg}")
        {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.enable_steady_tick(Duration::from_millis(500));
        let s = Self {
            bar,
            inner: Mutex::new(ProgressInner {
                total,
                done_before,
                done_now: 0.0,
                partial: BTreeMap::new(),
                stages_total,
                stages_done,
                running: Vec::new(),
            }),
            started: Instant::now(),
            terminal,
            quiet,
        };
        s.redraw(&s.lock());
        s
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, ProgressInner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn start(&self, id: &str) {
        let mut p = self.lock();
        p.running.push(id.to_owned());
        p.partial.insert(id.to_owned(), 0.0);
        self.redraw(&p);
    }

    fn set_partial(&self, id: &str, done: f64) {
        let mut p = self.lock();
        if let Some(v) = p.partial.get_mut(id) {
            *v = done;
        }
        self.redraw(&p);
    }

    fn stage_done(&self, id: &str, cost: f64, wall_s: f64, summary: Option<&str>) {
        let mut p = self.lock();
        p.running.retain(|r| r != id);
        p.partial.remove(id);
        if summary.is_some() {
            p.done_now += cost;
            p.stages_done += 1;
        }
        let line = format!(
            "[{}/{}] {id}: {} ({}){}",
            p.stages_done,
            p.stages_total,
            summary.unwrap_or("failed"),
            format_secs(wall_s),
            remaining(&p, self.started.elapsed().as_secs_f64())
                .map(|r| format!(", about {} left", format_secs(r)))
                .unwrap_or_default()
        );
        if self.terminal {
            self.bar.println(line);
        } else if !self.quiet {
            eprintln!("{line}");
        }
        self.redraw(&p);
    }

    fn redraw(&self, p: &ProgressInner) {
        let done = p.done_before + p.done_now + p.partial.values().sum::<f64>();
        let frac = if p.total > 0.0 { done / p.total } else { 1.0 };
        self.bar
            .set_position((frac.clamp(0.0, 1.0) * BAR_LEN as f64) as u64);
        let eta = remaining(p, self.started.elapsed().as_secs_f64())
            .map(|r| format!("~{} left", format_secs(r)))
            .unwrap_or_else(|| "estimating".into());
        let running = match p.running.len() {
            0 => String::new(),
            1 => format!(" | {}", p.running[0]),
            n => format!(" | {} (+{} more)", p.running[0], n - 1),
        };
        self.bar.set_message(format!(
            "{}/{} stages, {eta}{running}",
            p.stages_done, p.stages_total
        ));
    }

    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// Remaining seconds: remaining cost over this session's measured rate (cost units per
/// second); `None` before anything finished in this session.
fn remaining(p: &ProgressInner, elapsed_s: f64) -> Option<f64> {
    let partial: f64 = p.partial.values().sum();
    remaining_time(p.total, p.done_before, p.done_now + partial, elapsed_s)
}

/// Remaining seconds for `total` cost of which `done_before` was finished before this session
/// and `done_now` in its `elapsed_s` seconds: `(total - done_before - done_now) / rate` with
/// `rate = done_now / elapsed_s`. `None` while `done_now` or `elapsed_s` is 0.
pub fn remaining_time(total: f64, done_before: f64, done_now: f64, elapsed_s: f64) -> Option<f64> {
    if done_now <= 0.0 || elapsed_s <= 0.0 {
        return None;
    }
    let left = (total - done_before - done_now).max(0.0);
    Some(left / (done_now / elapsed_s))
}

/// "42 s", "3 min 05 s", "1 h 02 min".
pub fn format_secs(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    if s < 60 {
        format!("{s} s")
    } else if s < 3600 {
        format!("{} min {:02} s", s / 60, s % 60)
    } else {
        format!("{} h {:02} min", s / 3600, (s % 3600) / 60)
    }
}

fn unix_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// Writes `bytes` to `path` atomically ([`ocirl_agents::fsio::write_atomic`]), creating its
/// folder if missing.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    Ok(ocirl_agents::fsio::write_atomic(path, bytes)?)
}
