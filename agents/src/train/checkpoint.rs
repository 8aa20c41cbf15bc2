//! The run directory and its checkpoints: every file name of a run is spelled here.
//!
//! A checkpoint is the directory `out/checkpoint/` holding:
//!
//! - `state.json` ([`State`]): counters (updates, env steps, segment), phase, the
//!   `ChaCha8Rng`'s seed, stream and word position, the episode windows, every metrics row so
//!   far, the trust-region state and its checks;
//! - `net.safetensors` (and `expert.safetensors` for A2CfDoC): every network variable, batch
//!   norm statistics included;
//! - `optim.safetensors`: the optimiser's moments and step count ([`super::optim`]);
//! - `per.safetensors` (A2CfD, A2CfDoC): the replay's items and priorities ([`super::replay`]).
//!
//! It is written whole into `checkpoint.tmp/`, synced, and swapped in by renames
//! (`checkpoint` -> `checkpoint.old`, `checkpoint.tmp` -> `checkpoint`, then `checkpoint.old`
//! removed), so a crash at any point leaves a complete checkpoint under `checkpoint` or
//! `checkpoint.old`, which [`RunDir::open`] falls back to. A file that is missing, truncated
//! or does not fit the run's networks is an error, never a silent restart.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dirlock::DirLock;
use crate::nets::{load_weights, save_weights};
use crate::train::driver::Net;
use crate::train::metrics::{EpisodeWindow, MetricsFiles, MetricsRow, write_atomic};
use crate::train::optim::Optimizer;
use crate::train::replay::Replay;
use crate::train::{Algo, Phase, TrainConfig, TrainError};
use crate::trust::TrustCheck;

/// `format` of `state.json`.
pub const STATE_FORMAT: &str = "ocirl-train-checkpoint";

/// The run's config in the run directory.
pub const CONFIG_FILE: &str = "config.toml";
/// A2CfDoC's trust-region checks in the run directory.
pub const CHECKS_FILE: &str = "checks.csv";
/// The latest checkpoint directory in the run directory.
pub const CHECKPOINT_DIR: &str = "checkpoint";
/// Where a checkpoint is written before it is swapped in.
const CHECKPOINT_TMP: &str = "checkpoint.tmp";
/// Where the previous checkpoint waits while the new one is swapped in.
const CHECKPOINT_OLD: &str = "checkpoint.old";
/// A checkpoint's counters, generator, rows and trust region ([`State`]).
pub const STATE_FILE: &str = "state.json";
/// A checkpoint's trained network (A2CfDoC: the Explorer).
pub const NET_FILE: &str = "net.safetensors";
/// A2CfDoC's Expert in a checkpoint.
pub const EXPERT_FILE: &str = "expert.safetensors";
/// A checkpoint's optimiser state.
pub const OPTIM_FILE: &str = "optim.safetensors";
/// A checkpoint's replay (A2CfD, A2CfDoC).
pub const PER_FILE: &str = "per.safetensors";

/// A `ChaCha8Rng`'s full state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct RngState {
    /// The 32-byte seed, hex.
    pub seed: String,
    /// The stream.
    pub stream: u64,
    /// The word position (a u128, as a decimal string).
    pub word_pos: String,
}

impl RngState {
    /// Captures `rng`.
    pub fn of(rng: &ChaCha8Rng) -> Self {
        RngState {
            seed: rng.get_seed().iter().map(|b| format!("{b:02x}")).collect(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    /// Rebuilds the generator.
    pub fn restore(&self) -> Result<ChaCha8Rng, String> {
        use rand::SeedableRng;
        if self.seed.len() != 64 {
            return Err(format!("rng seed `{}` is not 32 hex bytes", self.seed));
        }
        let mut seed = [0u8; 32];
        for (i, b) in seed.iter_mut().enumerate() {
            *b = u8::from_str_radix(&self.seed[2 * i..2 * i + 2], 16)
                .map_err(|e| format!("rng seed: {e}"))?;
        }
        let pos: u128 = self
            .word_pos
            .parse()
            .map_err(|e| format!("rng word_pos `{}`: {e}", self.word_pos))?;
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

/// `state.json` of a checkpoint (see the [module documentation](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct State {
    /// Always [`STATE_FORMAT`].
    pub format: String,
    /// The algorithm.
    pub algo: Algo,
    /// Phase at the checkpoint.
    pub phase: Phase,
    /// Updates so far (all phases).
    pub updates: u64,
    /// Env steps so far.
    pub env_steps: u64,
    /// Training segments finished (pre-training's are not counted).
    pub segment: u64,
    /// The run's generator.
    pub rng: RngState,
    /// Episode windows by series.
    pub windows: BTreeMap<String, EpisodeWindow>,
    /// Every metrics row so far.
    pub rows: Vec<MetricsRow>,
    /// The trust region's state (A2CfDoC).
    pub trust: Option<serde_json::Value>,
    /// Trust-region checks so far (A2CfDoC).
    pub checks: Vec<TrustCheck>,
    /// Which tensor files the checkpoint holds.
    pub files: Vec<String>,
}

/// What a learner writes into a checkpoint directory: each tensor file is named in
/// `state.files` as it is written.
pub(crate) struct Saver<'a> {
    dir: &'a Path,
    /// The checkpoint's state (a learner sets its trust region and checks here).
    pub state: &'a mut State,
}

impl Saver<'_> {
    /// Writes the tensor file `name` with `write` and names it in `state.files`.
    fn file(
        &mut self,
        name: &str,
        write: impl FnOnce(&Path) -> Result<(), TrainError>,
    ) -> Result<(), TrainError> {
        write(&self.dir.join(name))?;
        self.state.files.push(name.into());
        Ok(())
    }

    /// Saves a network as `name` ([`NET_FILE`], [`EXPERT_FILE`]).
    pub fn net(&mut self, name: &str, net: &Net) -> Result<(), TrainError> {
        self.file(name, |p| Ok(save_weights(&net.vs, p)?))
    }

    /// Saves the optimiser.
    pub fn optim(&mut self, opt: &Optimizer) -> Result<(), TrainError> {
        self.file(OPTIM_FILE, |p| opt.save(p))
    }

    /// Saves the replay.
    pub fn replay(&mut self, replay: &Replay) -> Result<(), TrainError> {
        self.file(PER_FILE, |p| replay.save(p))
    }

    /// Keeps the episode window of `series`.
    pub fn window(&mut self, series: &str, window: &EpisodeWindow) {
        self.state.windows.insert(series.into(), window.clone());
    }
}

/// A checkpoint to resume (or warm-start) from: its directory and state.
pub(crate) struct Loader<'a> {
    dir: &'a Path,
    /// The checkpoint's state.
    pub state: &'a State,
}

impl<'a> Loader<'a> {
    /// The checkpoint in `dir` with `state` ([`read_state`]).
    pub fn new(dir: &'a Path, state: &'a State) -> Self {
        Loader { dir, state }
    }

    /// Whether the checkpoint holds the tensor file `name`.
    pub fn has(&self, name: &str) -> bool {
        self.state.files.iter().any(|f| f == name)
    }

    /// Loads the network saved as `name` into `net`, naming the file on error.
    pub fn net(&self, name: &str, net: &mut Net) -> Result<(), TrainError> {
        let path = self.dir.join(name);
        load_weights(&mut net.vs, &path).map_err(|e| TrainError::checkpoint(&path, e))
    }

    /// Loads the optimiser.
    pub fn optim(&self, opt: &mut Optimizer) -> Result<(), TrainError> {
        opt.load(&self.dir.join(OPTIM_FILE))
    }

    /// The replay of `config.per` for `dim`-wide network inputs.
    pub fn replay(&self, config: &TrainConfig, dim: usize) -> Result<Replay, TrainError> {
        Replay::load(&self.dir.join(PER_FILE), config, dim)
    }

    /// Replaces `window` by the saved window of `series`, if there is one.
    pub fn window(&self, series: &str, window: &mut EpisodeWindow) {
        if let Some(w) = self.state.windows.get(series) {
            *window = w.clone();
        }
    }

    /// An error about the checkpoint's `state.json`.
    pub fn corrupt(&self, message: String) -> TrainError {
        TrainError::checkpoint(&self.dir.join(STATE_FILE), message)
    }

    /// The generator at the checkpoint.
    pub fn rng(&self) -> Result<ChaCha8Rng, TrainError> {
        self.state.rng.restore().map_err(|m| self.corrupt(m))
    }
}

/// The run directory (see [`crate::train`]).
#[derive(Debug)]
pub struct RunDir {
    /// The directory.
    pub path: PathBuf,
    /// The metrics files.
    pub metrics: MetricsFiles,
    /// The checkpoint to resume from, if any.
    pub resume_from: Option<(State, PathBuf)>,
    /// This process's lock on the directory (one writer at a time: [`crate::dirlock`]).
    _lock: Option<DirLock>,
}

/// Removes every checkpoint of the finished run in `out` (the latest, one being written, and
/// one waiting to be dropped), keeping its policy, config and metrics: a run that nothing will
/// resume needs none, and with image observations each holds gigabytes of replay.
pub fn remove_checkpoints(out: &Path) -> std::io::Result<()> {
    for name in [CHECKPOINT_DIR, CHECKPOINT_TMP, CHECKPOINT_OLD] {
        let path = out.join(name);
        if path.exists() {
            std::fs::remove_dir_all(&path)?;
        }
    }
    Ok(())
}

/// `dir` is missing or holds at most its lock file: a run that was killed before it wrote
/// anything, which `--resume` starts.
pub fn nothing_written(dir: &Path) -> bool {
    std::fs::read_dir(dir).map_or(true, |d| {
        d.flatten()
            .all(|e| e.file_name() == std::ffi::OsStr::new(crate::dirlock::LOCK_FILE))
    })
}

impl RunDir {
    /// Opens `out` for a new run (it must be absent or empty) or, with `resume`, for
    /// continuing: `config.toml` must hold `config`, and the latest checkpoint is read (a run
    /// killed before its first checkpoint starts over; resuming a missing or empty directory,
    /// which a run killed before it wrote `config.toml` leaves, starts the run). The
    /// directory is locked for this
    /// process while the `RunDir` lives: another process writing it is an error naming it.
    pub fn open(out: &Path, config: &TrainConfig, resume: bool) -> Result<Self, TrainError> {
        let err = |message: String| TrainError::RunDir {
            path: out.to_path_buf(),
            message,
        };
        let exists_nonempty = !nothing_written(out);
        // Resuming a run that has not written anything yet (no directory, or one a run killed
        // at once left empty but for its lock file) starts it: a script that always passes
        // `--resume` is then right whenever it is killed.
        if !resume || !exists_nonempty {
            if exists_nonempty {
                return Err(err(
                    "exists and is not empty; pass --resume to continue it, or choose a new \
                     --out"
                        .into(),
                ));
            }
            std::fs::create_dir_all(out).map_err(|e| TrainError::io(out, e))?;
            let lock = DirLock::acquire(out)?;
            write_atomic(&out.join(CONFIG_FILE), config.to_toml().as_bytes())?;
            return Ok(RunDir {
                path: out.to_path_buf(),
                metrics: MetricsFiles::create(out, Vec::new())?,
                resume_from: None,
                _lock: Some(lock),
            });
        }
        // A missing directory has no config: the read below names it.
        let lock = out.is_dir().then(|| DirLock::acquire(out)).transpose()?;
        let cfg_path = out.join(CONFIG_FILE);
        let text = std::fs::read_to_string(&cfg_path).map_err(|e| {
            err(format!(
                "cannot resume: {} is unreadable ({e}); is this a run directory?",
                cfg_path.display()
            ))
        })?;
        let saved = TrainConfig::from_toml_str(&text, &cfg_path.display().to_string())?;
        if &saved != config {
            return Err(err(format!(
                "cannot resume with a different config: {}",
                saved.differences(config, "run has", "given")
            )));
        }
        let ckpt = [out.join(CHECKPOINT_DIR), out.join(CHECKPOINT_OLD)]
            .into_iter()
            .find(|p| p.join(STATE_FILE).exists());
        let resume_from = match ckpt {
            None => None,
            Some(dir) => Some((read_state(&dir, config.algo)?, dir)),
        };
        let rows = resume_from
            .as_ref()
            .map(|(s, _)| s.rows.clone())
            .unwrap_or_default();
        Ok(RunDir {
            path: out.to_path_buf(),
            metrics: MetricsFiles::create(out, rows)?,
            resume_from,
            _lock: lock,
        })
    }

    /// Writes a checkpoint: `state` plus the tensor files `write_files` puts into it.
    pub(crate) fn save_checkpoint(
        &mut self,
        mut state: State,
        write_files: impl FnOnce(&mut Saver<'_>) -> Result<(), TrainError>,
    ) -> Result<(), TrainError> {
        let io = TrainError::io;
        let tmp = self.path.join(CHECKPOINT_TMP);
        let cur = self.path.join(CHECKPOINT_DIR);
        let old = self.path.join(CHECKPOINT_OLD);
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
        }
        std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
        write_files(&mut Saver {
            dir: &tmp,
            state: &mut state,
        })?;
        for f in &state.files {
            let p = tmp.join(f);
            std::fs::File::open(&p)
                .and_then(|f| f.sync_all())
                .map_err(|e| io(&p, e))?;
        }
        state.rows = self.metrics.rows.clone();
        let json = serde_json::to_vec(&state).expect("a state serialises");
        write_atomic(&tmp.join(STATE_FILE), &json)?;
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
        }
        if cur.exists() {
            std::fs::rename(&cur, &old).map_err(|e| io(&cur, e))?;
        }
        std::fs::rename(&tmp, &cur).map_err(|e| io(&tmp, e))?;
        if let Ok(d) = std::fs::File::open(&self.path) {
            let _ = d.sync_all();
        }
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
        }
        Ok(())
    }
}

/// Reads and checks `state.json` of a checkpoint directory.
pub fn read_state(dir: &Path, algo: Algo) -> Result<State, TrainError> {
    let path = dir.join(STATE_FILE);
    let corrupt = |message: String| TrainError::checkpoint(&path, message);
    let bytes = std::fs::read(&path).map_err(|e| corrupt(format!("cannot read: {e}")))?;
    let state: State = serde_json::from_slice(&bytes)
        .map_err(|e| corrupt(format!("corrupt checkpoint state: {e}")))?;
    if state.format != STATE_FORMAT {
        return Err(corrupt(format!(
            "format `{}` is not {STATE_FORMAT}",
            state.format
        )));
    }
    if state.algo != algo {
        return Err(corrupt(format!(
            "checkpoint of {} cannot resume a {algo} run",
            state.algo
        )));
    }
    for f in &state.files {
        if !dir.join(f).exists() {
            return Err(corrupt(format!("the checkpoint lacks {f}")));
        }
    }
    state.rng.restore().map_err(corrupt)?;
    Ok(state)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn rng_state_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let _ = rng.next_u64();
        let _ = rng.next_u32();
        let s = RngState::of(&rng);
        let mut back = s.restore().unwrap();
        for _ in 0..10 {
            assert_eq!(rng.next_u64(), back.next_u64());
        }
        let bad = RngState {
            seed: "zz".into(),
            ..s
        };
        assert!(bad.restore().is_err());
    }
}
