//! The run directory and its checkpoints.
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

use crate::train::metrics::{EpisodeWindow, MetricsFiles, MetricsRow, write_atomic};
use crate::train::{Algo, Phase, TrainConfig, TrainError, TrustCheckRow};

/// `format` of `state.json`.
pub const STATE_FORMAT: &str = "ocirl-train-checkpoint";

/// A `ChaCha8Rng`'s full state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// Interaction segments finished.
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
    pub checks: Vec<TrustCheckRow>,
    /// Which tensor files the checkpoint holds.
    pub files: Vec<String>,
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
}

const CONFIG_FILE: &str = "config.toml";

impl RunDir {
    /// Opens `out` for a new run (it must be absent or empty) or, with `resume`, for
    /// continuing: `config.toml` must hold `config`, and the latest checkpoint is read (a run
    /// killed before its first checkpoint starts over).
    pub fn open(out: &Path, config: &TrainConfig, resume: bool) -> Result<Self, TrainError> {
        let err = |message: String| TrainError::RunDir {
            path: out.to_path_buf(),
            message,
        };
        let io = |p: &Path, e: std::io::Error| TrainError::Io {
            path: p.to_path_buf(),
            message: e.to_string(),
        };
        let exists_nonempty = std::fs::read_dir(out).is_ok_and(|mut d| d.next().is_some());
        if !resume {
            if exists_nonempty {
                return Err(err(
                    "exists and is not empty; pass --resume to continue it, or choose a new \
                     --out"
                        .into(),
                ));
            }
            std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
            write_atomic(&out.join(CONFIG_FILE), config.to_toml().as_bytes())?;
            let metrics = MetricsFiles::create(out, Vec::new())?;
            return Ok(RunDir {
                path: out.to_path_buf(),
                metrics,
                resume_from: None,
            });
        }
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
        let ckpt = [out.join("checkpoint"), out.join("checkpoint.old")]
            .into_iter()
            .find(|p| p.join("state.json").exists());
        let resume_from = match ckpt {
            None => None,
            Some(dir) => Some((read_state(&dir, config.algo)?, dir)),
        };
        let rows = resume_from
            .as_ref()
            .map(|(s, _)| s.rows.clone())
            .unwrap_or_default();
        let metrics = MetricsFiles::create(out, rows)?;
        Ok(RunDir {
            path: out.to_path_buf(),
            metrics,
            resume_from,
        })
    }

    /// Writes a checkpoint: `state` plus the tensor files `write_files` puts into the
    /// directory it is given (they must be the names in `state.files`).
    pub fn save_checkpoint(
        &mut self,
        mut state: State,
        write_files: impl FnOnce(&Path) -> Result<(), TrainError>,
    ) -> Result<(), TrainError> {
        let io = |p: &Path, e: std::io::Error| TrainError::Io {
            path: p.to_path_buf(),
            message: e.to_string(),
        };
        let tmp = self.path.join("checkpoint.tmp");
        let cur = self.path.join("checkpoint");
        let old = self.path.join("checkpoint.old");
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
        }
        std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
        write_files(&tmp)?;
        for f in &state.files {
            let p = tmp.join(f);
            std::fs::File::open(&p)
                .and_then(|f| f.sync_all())
                .map_err(|e| io(&p, e))?;
        }
        state.rows = self.metrics.rows.clone();
        let json = serde_json::to_vec(&state).expect("a state serialises");
        write_atomic(&tmp.join("state.json"), &json)?;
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
    let path = dir.join("state.json");
    let corrupt = |message: String| TrainError::Checkpoint {
        path: path.clone(),
        message,
    };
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
