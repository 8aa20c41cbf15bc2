//! Expert demonstration datasets: the transitions an autopilot recorded, held as contiguous
//! columns, saved as one `.safetensors` file plus a JSON manifest, merged, and split into
//! training and validation sets by whole episodes.
//!
//! # In memory
//!
//! A [`Dataset`] holds `N` transitions as row-major columns: `obs [N, D]`, `actions [N, 2]`
//! (steer, throttle_brake: the expert's recorded, corrective action, the label behaviour
//! cloning imitates), `applied_actions [N, 2]` (the action the env was stepped with, from which
//! the reward and `next_obs` came), `rewards [N]`, the
//! reward's named terms `[N, T]`, `next_obs [N, D]`, `terminated [N]`, `truncated [N]`,
//! `episode [N]` and, when the environment renders one, `raster` and `next_raster`
//! `[N, C, H, W]` of `u8`. `D` is the width of the [`ObsLayout`] and the term names and their
//! order come from the [`RewardSpec`]; both, with the vehicle and the raster shape, form the
//! [`EnvSpec`] that a dataset shares with the environment it is used with
//! ([`Dataset::check_compatible`]). Transitions are recorded one step at a time with
//! [`Dataset::push`], which checks each one (lengths, finite values, episode numbering).
//!
//! `terminated` means the MDP ended (collision, goal, off road) and `truncated` that something
//! outside it stopped the episode (the time limit); `next_obs` is always the real next
//! observation, the final one of a truncated episode included, never the reset observation.
//! Episodes are numbered `0..E` in the order they first appear; the rows of one episode are in
//! time order, and rows of different episodes may interleave (a vectorised collector).
//!
//! **Why two actions.** With steering noise (CARLA/CoIL's protocol) the car is driven by the
//! expert's action plus noise while the expert's own, noise-free correction is the label: a
//! cloned policy learns to recover from perturbed states. The reward and next state, however,
//! are outcomes of the applied action, so anything that learns from `(s, a, r, s')` (the TD
//! and policy-gradient terms of A2CfD's and A2CfDoC's replay) must take `applied_actions`,
//! while what imitates (BC, the replay's imitation terms) takes `actions`. Without noise the
//! two are equal.
//!
//! # On disk (format version 2)
//!
//! A dataset is a directory holding exactly two files:
//!
//! - `data.safetensors` (see [`DATA_FILE`]), little-endian, readable with
//!   `safetensors.numpy.load_file`. Tensors, all with `N` rows:
//!
//!   | name                   | dtype | shape          |
//!   |------------------------|-------|----------------|
//!   | `obs`                  | F32   | `[N, D]`       |
//!   | `actions`              | F32   | `[N, 2]`, the expert's label, in `[-1, 1]` |
//!   | `applied_actions`      | F32   | `[N, 2]`, the action the env stepped with, in `[-1, 1]` |
//!   | `rewards`              | F32   | `[N]`          |
//!   | `reward_terms.<term>`  | F32   | `[N]`, one per term |
//!   | `next_obs`             | F32   | `[N, D]`       |
//!   | `terminated`           | U8    | `[N]`, 0 or 1  |
//!   | `truncated`            | U8    | `[N]`, 0 or 1  |
//!   | `episode`              | U32   | `[N]`, `0..E`  |
//!   | `raster`, `next_raster`| U8    | `[N, C, H, W]`, only with a raster |
//!
//!   No `__metadata__`: everything else is in the manifest.
//! - `manifest.json` (see [`MANIFEST_FILE`] and [`Manifest`]): `format` (`"ocirl-dataset"`),
//!   `format_version` (3), `ocirl_version`, `vehicle`, `control_dt` (the control period the
//!   actions were held for, s), `obs_layout` (`version` and `fields`,
//!   each `name`, `offset`, `len`), `reward` (`kind`, `terms`), `raster` (`channels`, `height`,
//!   `width`, or `null`), `sources` (one per collection merged in: `town`, `env_config` as an
//!   opaque JSON value, `seeds`), `episodes`, `transitions`, `data_file`, `data_bytes` and
//!   `data_sha256` (lowercase hex of the data file).
//!
//! **Version 2** (read, never written) is version 3 without `control_dt`; it loads as recorded
//! at 0.05 s (20 Hz), the default period and the only one ocirl's studies used then.
//!
//! **Version 1** (read, never written) is version 2 without `applied_actions`: it stored only
//! the expert's action, which is what was applied when such datasets were collected without
//! steering noise, so a version-1 dataset loads with `applied_actions` equal to `actions`. A
//! version-1 dataset collected *with* noise cannot be told apart and carries the old mismatch
//! between action and outcome; collect it again.
//!
//! Nothing in either file depends on the clock or on hash-map order, so the same transitions
//! and spec always give byte-identical files (with the same ocirl version, which the manifest
//! records).
//!
//! [`Dataset::save`] writes the data file to a temporary name in the directory, syncs it, hashes
//! it and renames it into place, then does the same for the manifest, syncing the directory
//! after each rename. The manifest is written last, so a directory with data but no manifest is
//! an interrupted write, and [`Dataset::load`] says so ([`DatasetError::Interrupted`]). A
//! directory that is not empty is refused unless [`SaveOptions::overwrite`] is set; overwriting
//! first deletes the old manifest, so a crash part-way leaves an interrupted write rather than an
//! old manifest over new data.
//!
//! [`Dataset::load`] checks everything and returns a [`DatasetError`] naming the file and what is
//! wrong, never panicking: the manifest (JSON syntax with line and column, unknown fields,
//! format and version, a valid layout and term names), the data file's size and SHA-256, the
//! safetensors header, the set of tensors, their dtypes and shapes against the manifest,
//! non-finite floats (naming the tensor and the first bad row), actions outside `[-1, 1]`, flags that are not 0 or 1 and
//! episode numbers outside `0..E` or skipping one. Loading reads the whole data file into memory
//! and then copies it into columns, so it needs about twice the file's size at its peak.

mod io;
#[cfg(test)]
mod tests;

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use io::{Manifest, SaveOptions, read_manifest};

/// The `format` string of every manifest.
pub const FORMAT: &str = "ocirl-dataset";
/// The manifest format version this build writes and reads. Version 3 added `control_dt`
/// (a version 2 or 1 manifest was recorded at the only rate those builds used by default,
/// 20 Hz, and is read so).
pub const FORMAT_VERSION: u32 = 3;
/// The oldest manifest format version this build reads: version 1, which has no
/// `applied_actions` (the module docs say how it is read).
pub const OLDEST_FORMAT_VERSION: u32 = 1;
/// File name of the manifest inside a dataset directory.
pub const MANIFEST_FILE: &str = "manifest.json";
/// File name of the tensors inside a dataset directory.
pub const DATA_FILE: &str = "data.safetensors";
/// Width of an action row: steer and throttle_brake.
pub const ACTION_DIM: usize = 2;

/// Errors of recording, saving, loading, merging and splitting datasets. Every variant about a
/// file names it.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// An invalid spec or argument (an observation layout with gaps, a duplicated term name, a
    /// split fraction outside `0..=1`, ...).
    #[error("invalid dataset: {0}")]
    Invalid(String),
    /// A transition passed to [`Dataset::push`] that does not fit the spec.
    #[error("transition {row}: {detail}")]
    BadTransition {
        /// Its row, the number of transitions pushed before it.
        row: usize,
        /// What is wrong.
        detail: String,
    },
    /// Reading, writing, syncing or renaming a file failed.
    #[error("{path}: {source}", path = path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// [`Dataset::save`] into a directory that is not empty, without
    /// [`SaveOptions::overwrite`].
    #[error(
        "{dir} is not empty (holds {entries}); refusing to write a dataset into it without overwrite",
        dir = dir.display()
    )]
    NotEmpty {
        /// The directory.
        dir: PathBuf,
        /// Some of the entries found, comma separated.
        entries: String,
    },
    /// A directory with no manifest and nothing a dataset write leaves behind.
    #[error("{dir}: no {MANIFEST_FILE}, not an ocirl dataset", dir = dir.display())]
    MissingManifest {
        /// The directory.
        dir: PathBuf,
    },
    /// A directory with a data file or temporary files but no manifest: a write that did not
    /// finish (the manifest is written last).
    #[error(
        "{dir}: interrupted write: {found} present but no {MANIFEST_FILE} (the manifest is written last); record the dataset again",
        dir = dir.display()
    )]
    Interrupted {
        /// The directory.
        dir: PathBuf,
        /// The leftover files, comma separated.
        found: String,
    },
    /// The manifest is not valid JSON or does not have the manifest's fields; the message
    /// gives the line and column.
    #[error("{path}: invalid manifest: {source}", path = path.display())]
    ManifestJson {
        /// The manifest.
        path: PathBuf,
        /// serde_json's error, with line and column.
        source: serde_json::Error,
    },
    /// A manifest of another format or of a format version this build does not read.
    #[error("{path}: unsupported format: {detail}", path = path.display())]
    UnsupportedFormat {
        /// The manifest.
        path: PathBuf,
        /// What was found and what is supported.
        detail: String,
    },
    /// A manifest that parses but contradicts itself (an invalid layout, a bad checksum string,
    /// more episodes than transitions, ...).
    #[error("{path}: invalid manifest: {detail}", path = path.display())]
    InvalidManifest {
        /// The manifest.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// The data file's size or SHA-256 differs from the manifest's: truncated or altered.
    #[error("{path}: corrupt: {detail}", path = path.display())]
    Corrupt {
        /// The data file.
        path: PathBuf,
        /// Which check failed, with both values.
        detail: String,
    },
    /// The data file is not a readable safetensors file (garbage or a broken header).
    #[error("{path}: not a valid safetensors file: {source}", path = path.display())]
    DataFile {
        /// The data file.
        path: PathBuf,
        /// The safetensors parser's error.
        source: safetensors::SafeTensorError,
    },
    /// The data file's tensors are not the set the manifest implies.
    #[error(
        "{path}: tensors do not match the manifest: {}",
        tensor_set_detail(missing, extra),
        path = path.display()
    )]
    TensorSet {
        /// The data file.
        path: PathBuf,
        /// Expected tensors that are absent, sorted.
        missing: Vec<String>,
        /// Tensors that should not be there, sorted.
        extra: Vec<String>,
    },
    /// A tensor with the wrong element type.
    #[error("{path}: tensor `{name}` has dtype {found}, expected {expected}", path = path.display())]
    WrongDtype {
        /// The data file.
        path: PathBuf,
        /// The tensor.
        name: String,
        /// The dtype required.
        expected: String,
        /// The dtype in the file.
        found: String,
    },
    /// A tensor whose shape disagrees with the manifest (row count or width).
    #[error(
        "{path}: tensor `{name}` has shape {found:?}, expected {expected:?} ({why})",
        path = path.display()
    )]
    WrongShape {
        /// The data file.
        path: PathBuf,
        /// The tensor.
        name: String,
        /// The shape required.
        expected: Vec<usize>,
        /// The shape in the file.
        found: Vec<usize>,
        /// Where the expected shape comes from.
        why: String,
    },
    /// A NaN or infinity in a float tensor.
    #[error(
        "{path}: tensor `{tensor}` holds {value} at row {row} (the first non-finite row)",
        path = path.display()
    )]
    NonFinite {
        /// The data file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
        /// The first row holding a non-finite value.
        row: usize,
        /// That value.
        value: f32,
    },
    /// An out-of-range value in a tensor (a flag that is not 0 or 1, an episode number outside
    /// `0..E`, an action outside `[-1, 1]`).
    #[error("{path}: tensor `{tensor}` at row {row}: {detail}", path = path.display())]
    BadValue {
        /// The data file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
        /// The row.
        row: usize,
        /// What is wrong.
        detail: String,
    },
    /// A dataset whose spec differs from the environment it is used with, or from another
    /// dataset it is merged with; one entry per difference.
    #[error("{what}: {}", mismatches.join("; "))]
    Incompatible {
        /// Which dataset, against what.
        what: String,
        /// Each difference, e.g. "dataset recorded with observation layout v2, this
        /// environment has v3".
        mismatches: Vec<String>,
    },
}

fn tensor_set_detail(missing: &[String], extra: &[String]) -> String {
    let quote = |v: &[String]| {
        v.iter()
            .map(|n| format!("`{n}`"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut parts = Vec::new();
    if !missing.is_empty() {
        parts.push(format!("missing {}", quote(missing)));
    }
    if !extra.is_empty() {
        parts.push(format!("unexpected {}", quote(extra)));
    }
    parts.join("; ")
}

/// One named slice of the observation vector.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObsField {
    /// Name, e.g. `"speed"` or `"rays"`.
    pub name: String,
    /// Index of its first element in the observation vector.
    pub offset: usize,
    /// Number of elements.
    pub len: usize,
}

/// The layout of the observation vector, given by the environment: a version bumped whenever
/// the meaning of the vector changes, and its fields. The fields tile `0..D` in order, with no
/// gap or overlap.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObsLayout {
    /// Layout version.
    pub version: u32,
    /// Fields in order of offset.
    pub fields: Vec<ObsField>,
}

impl ObsLayout {
    /// Width `D` of the observation vector: the end of the last field.
    pub fn dim(&self) -> usize {
        self.fields.last().map_or(0, |f| f.offset + f.len)
    }

    /// Checks that there is at least one field, names are non-empty and unique, lengths are
    /// positive and the fields tile `0..D` in order.
    pub fn validate(&self) -> Result<(), String> {
        if self.fields.is_empty() {
            return Err("the observation layout has no fields".into());
        }
        let mut names = BTreeSet::new();
        let mut end = 0usize;
        for f in &self.fields {
            if f.name.is_empty() {
                return Err("an observation field has an empty name".into());
            }
            if !names.insert(f.name.as_str()) {
                return Err(format!("observation field `{}` appears twice", f.name));
            }
            if f.len == 0 {
                return Err(format!("observation field `{}` has length 0", f.name));
            }
            if f.offset != end {
                return Err(format!(
                    "observation field `{}` starts at {}, expected {end} (fields must tile the \
                     vector in order)",
                    f.name, f.offset
                ));
            }
            end = f
                .offset
                .checked_add(f.len)
                .ok_or_else(|| format!("observation field `{}` overflows", f.name))?;
        }
        Ok(())
    }
}

/// Which reward the transitions were recorded with.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardSpec {
    /// Name of the reward function and its weights, e.g. `"fenjiro2019"`; any change to how the
    /// reward is computed should change it.
    pub kind: String,
    /// Names of the reward's terms in the order [`TransitionRef::reward_terms`] gives them
    /// (e.g. `speed`, `other_lane`, `offroad`, `collision`, `steer`): ASCII letters, digits and
    /// `_`, unique.
    pub terms: Vec<String>,
}

/// Shape of the raster observation, `channels x height x width` bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RasterShape {
    /// Channels `C`.
    pub channels: usize,
    /// Height `H` in pixels.
    pub height: usize,
    /// Width `W` in pixels.
    pub width: usize,
}

impl RasterShape {
    /// Bytes in one raster, `C * H * W`.
    pub fn len(&self) -> usize {
        self.channels * self.height * self.width
    }

    /// Whether one dimension is 0 (never true of a valid shape).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl std::fmt::Display for RasterShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}x{}", self.channels, self.height, self.width)
    }
}

/// What a dataset must share with the environment it is used with: the vehicle, the control
/// period, the observation layout, the reward and the raster shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSpec {
    /// The vehicle's identifier (preset name or URDF file name); datasets of different
    /// vehicles are not interchangeable.
    pub vehicle: String,
    /// The control period the actions were applied for, s (`world.control_dt`): a transition
    /// of a 20 Hz recording is a quarter of a 5 Hz one's, so datasets and policies of another
    /// rate are not interchangeable either. Missing (files written before it was recorded):
    /// 0.05, the default.
    #[serde(default = "default_control_dt")]
    pub control_dt: f64,
    /// Layout of `obs` and `next_obs`.
    pub obs_layout: ObsLayout,
    /// The reward the transitions were recorded with.
    pub reward: RewardSpec,
    /// Shape of `raster` and `next_raster`, or `None` when the raster is disabled.
    pub raster: Option<RasterShape>,
}

/// [`EnvSpec::control_dt`] of a file that does not give it: the simulator's default.
pub fn default_control_dt() -> f64 {
    ocirl_sim::WorldConfig::default().control_dt
}

impl EnvSpec {
    /// Checks the control period, the layout, the reward's kind and term names, and the
    /// raster shape.
    pub fn validate(&self) -> Result<(), String> {
        if self.vehicle.is_empty() {
            return Err("the vehicle is empty".into());
        }
        if !(0.001..=1.0).contains(&self.control_dt) {
            return Err(format!(
                "control_dt {} s is not in [0.001, 1] s",
                self.control_dt
            ));
        }
        self.obs_layout.validate()?;
        if self.reward.kind.is_empty() {
            return Err("the reward kind is empty".into());
        }
        let mut names = BTreeSet::new();
        for t in &self.reward.terms {
            let valid = !t.is_empty() && t.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_');
            if !valid {
                return Err(format!(
                    "reward term name `{t}` must be non-empty ASCII letters, digits and `_`"
                ));
            }
            if !names.insert(t.as_str()) {
                return Err(format!("reward term `{t}` appears twice"));
            }
        }
        if let Some(r) = self.raster
            && r.is_empty()
        {
            return Err(format!("raster shape {r} has a zero dimension"));
        }
        Ok(())
    }

    /// Every field in which `self` and `other` differ, in the order they are checked: the
    /// one list of what makes two recordings (or a recording and an env) incompatible, which
    /// datasets ([`mismatches`](Self::mismatches)) and policies (which ignore the reward)
    /// word each in their own terms.
    pub(crate) fn diffs<'a>(&'a self, other: &'a EnvSpec) -> Vec<SpecDiff<'a>> {
        let mut out = Vec::new();
        let (a, b) = (&self.obs_layout, &other.obs_layout);
        if a.version != b.version {
            out.push(SpecDiff::ObsVersion(a, b));
        } else if a.fields != b.fields {
            out.push(SpecDiff::ObsFields(a, b));
        }
        if self.reward.kind != other.reward.kind {
            out.push(SpecDiff::RewardKind(&self.reward.kind, &other.reward.kind));
        }
        if self.reward.terms != other.reward.terms {
            out.push(SpecDiff::RewardTerms(
                &self.reward.terms,
                &other.reward.terms,
            ));
        }
        if self.raster != other.raster {
            out.push(SpecDiff::Raster(self.raster, other.raster));
        }
        if self.vehicle != other.vehicle {
            out.push(SpecDiff::Vehicle(&self.vehicle, &other.vehicle));
        }
        if self.control_dt != other.control_dt {
            out.push(SpecDiff::ControlDt(self.control_dt, other.control_dt));
        }
        out
    }

    /// Every difference between `self` (called `ours`) and `other` (called `theirs`), as
    /// sentences like "dataset recorded with observation layout v2, this environment has v3".
    fn mismatches(&self, other: &EnvSpec, ours: &str, theirs: &str) -> Vec<String> {
        let fields = |l: &ObsLayout| {
            l.fields
                .iter()
                .map(|f| format!("{}[{}..{}]", f.name, f.offset, f.offset + f.len))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let raster =
            |r: Option<RasterShape>| r.map_or("no raster".to_string(), |r| format!("raster {r}"));
        let sentence = |d: SpecDiff<'_>| match d {
            SpecDiff::ObsVersion(a, b) => format!(
                "{ours} recorded with observation layout v{}, {theirs} has v{}",
                a.version, b.version
            ),
            SpecDiff::ObsFields(a, b) => format!(
                "observation layout v{} fields differ: {ours} has {}, {theirs} has {}",
                a.version,
                fields(a),
                fields(b)
            ),
            SpecDiff::RewardKind(a, b) => {
                format!("{ours} recorded with reward `{a}`, {theirs} has `{b}`")
            }
            SpecDiff::RewardTerms(a, b) => format!(
                "{ours} has reward terms [{}], {theirs} has [{}]",
                a.join(", "),
                b.join(", ")
            ),
            SpecDiff::Raster(a, b) => {
                format!(
                    "{ours} recorded with {}, {theirs} has {}",
                    raster(a),
                    raster(b)
                )
            }
            SpecDiff::Vehicle(a, b) => {
                format!("{ours} recorded with vehicle `{a}`, {theirs} uses `{b}`")
            }
            SpecDiff::ControlDt(a, b) => format!(
                "{ours} recorded at a control period of {a} s, {theirs} steps {b} s (world.control_dt)"
            ),
        };
        self.diffs(other).into_iter().map(sentence).collect()
    }
}

/// One field in which two [`EnvSpec`]s differ ([`EnvSpec::diffs`]): each side's value, ours
/// first.
#[derive(Debug, Clone, Copy)]
pub(crate) enum SpecDiff<'a> {
    /// Another observation layout version.
    ObsVersion(&'a ObsLayout, &'a ObsLayout),
    /// The same version with other fields.
    ObsFields(&'a ObsLayout, &'a ObsLayout),
    /// Another reward kind.
    RewardKind(&'a str, &'a str),
    /// Other reward term names.
    RewardTerms(&'a [String], &'a [String]),
    /// Another raster shape (or none).
    Raster(Option<RasterShape>, Option<RasterShape>),
    /// Another vehicle.
    Vehicle(&'a str, &'a str),
    /// Another control period, s.
    ControlDt(f64, f64),
}

/// Where a dataset's transitions came from: one collection run. A merged dataset lists one per
/// part, in order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Source {
    /// The town spec as given to the collector (a preset name or a generator spec).
    pub town: String,
    /// The environment's configuration, stored as given and never interpreted here.
    pub env_config: serde_json::Value,
    /// The seeds the collection used (the run seed, or one per episode: the collector's choice).
    pub seeds: Vec<u64>,
}

/// One transition, borrowed: what [`Dataset::push`] takes and [`Dataset::get`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransitionRef<'a> {
    /// Observation `s_t`, `D` values laid out as the spec's [`ObsLayout`].
    pub obs: &'a [f32],
    /// The expert's action `[steer, throttle_brake]`, each in `[-1, 1]`: the label (what
    /// behaviour cloning imitates), the noise-free correction when the collector injected noise.
    pub action: [f32; ACTION_DIM],
    /// The action the env was stepped with, each in `[-1, 1]`: `action` plus the collector's
    /// noise, equal to `action` without noise. `reward`, `reward_terms` and `next_obs` are its
    /// outcome, so learners of `(s, a, r, s')` take this one.
    pub applied_action: [f32; ACTION_DIM],
    /// Reward `r_t`.
    pub reward: f32,
    /// The reward's terms, in the order of [`RewardSpec::terms`].
    pub reward_terms: &'a [f32],
    /// Observation `s_{t+1}`, the real one even when the episode was truncated.
    pub next_obs: &'a [f32],
    /// The MDP ended at this step (collision, goal, off road).
    pub terminated: bool,
    /// The episode was stopped from outside the MDP at this step (the time limit).
    pub truncated: bool,
    /// Episode number: an existing one, or the next new one (`episodes()`).
    pub episode: u32,
    /// Raster of `s_t`, `C * H * W` bytes, present exactly when the spec has a raster.
    pub raster: Option<&'a [u8]>,
    /// Raster of `s_{t+1}`, present exactly when the spec has a raster.
    pub next_raster: Option<&'a [u8]>,
}

/// Demonstration transitions in columns, with the spec they were recorded under and where they
/// came from. See the [module docs](self) for the layout and the file format.
#[derive(Debug, Clone)]
pub struct Dataset {
    spec: EnvSpec,
    sources: Vec<Source>,
    /// The directory it was loaded from, for messages.
    origin: Option<PathBuf>,
    /// Number of episodes `E`; episode numbers are `0..E`.
    episodes: u32,
    obs: Vec<f32>,
    actions: Vec<f32>,
    applied_actions: Vec<f32>,
    rewards: Vec<f32>,
    /// `[N, T]` row-major.
    reward_terms: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<u8>,
    truncated: Vec<u8>,
    episode: Vec<u32>,
    raster: Option<Vec<u8>>,
    next_raster: Option<Vec<u8>>,
}

/// Equal spec, sources and columns; where a dataset was loaded from does not count.
impl PartialEq for Dataset {
    fn eq(&self, other: &Self) -> bool {
        self.spec == other.spec
            && self.sources == other.sources
            && self.episodes == other.episodes
            && self.obs == other.obs
            && self.actions == other.actions
            && self.applied_actions == other.applied_actions
            && self.rewards == other.rewards
            && self.reward_terms == other.reward_terms
            && self.next_obs == other.next_obs
            && self.terminated == other.terminated
            && self.truncated == other.truncated
            && self.episode == other.episode
            && self.raster == other.raster
            && self.next_raster == other.next_raster
    }
}

impl Dataset {
    /// An empty dataset for transitions recorded under `spec`, from `source`.
    pub fn new(spec: EnvSpec, source: Source) -> Result<Self, DatasetError> {
        Self::with_sources(spec, vec![source])
    }

    fn with_sources(spec: EnvSpec, sources: Vec<Source>) -> Result<Self, DatasetError> {
        spec.validate().map_err(DatasetError::Invalid)?;
        let raster = spec.raster.map(|_| Vec::new());
        Ok(Self {
            spec,
            sources,
            origin: None,
            episodes: 0,
            obs: Vec::new(),
            actions: Vec::new(),
            applied_actions: Vec::new(),
            rewards: Vec::new(),
            reward_terms: Vec::new(),
            next_obs: Vec::new(),
            terminated: Vec::new(),
            truncated: Vec::new(),
            episode: Vec::new(),
            next_raster: raster.clone(),
            raster,
        })
    }

    /// Reserves room for `additional` more transitions in every column.
    pub fn reserve(&mut self, additional: usize) {
        let d = self.obs_dim();
        let t = self.spec.reward.terms.len();
        self.obs.reserve(additional * d);
        self.actions.reserve(additional * ACTION_DIM);
        self.applied_actions.reserve(additional * ACTION_DIM);
        self.rewards.reserve(additional);
        self.reward_terms.reserve(additional * t);
        self.next_obs.reserve(additional * d);
        self.terminated.reserve(additional);
        self.truncated.reserve(additional);
        self.episode.reserve(additional);
        if let Some(r) = self.spec.raster {
            for col in [&mut self.raster, &mut self.next_raster]
                .into_iter()
                .flatten()
            {
                col.reserve(additional * r.len());
            }
        }
    }

    /// Appends one transition after checking it against the spec: `obs` and `next_obs` of
    /// length `D`, one value per reward term, rasters present with `C * H * W` bytes exactly
    /// when the spec has a raster, every float finite, both actions in `[-1, 1]`, and `episode`
    /// an existing episode or the next new one. On error the dataset is unchanged.
    pub fn push(&mut self, t: TransitionRef<'_>) -> Result<(), DatasetError> {
        let row = self.len();
        let bad = |detail: String| DatasetError::BadTransition { row, detail };
        let d = self.obs_dim();
        for (name, v) in [("obs", t.obs), ("next_obs", t.next_obs)] {
            if v.len() != d {
                return Err(bad(format!(
                    "`{name}` has {} values, the observation layout has {d}",
                    v.len()
                )));
            }
        }
        let n_terms = self.spec.reward.terms.len();
        if t.reward_terms.len() != n_terms {
            return Err(bad(format!(
                "{} reward terms, the reward has {n_terms} ({})",
                t.reward_terms.len(),
                self.spec.reward.terms.join(", ")
            )));
        }
        let floats: [(&str, &[f32]); 6] = [
            ("obs", t.obs),
            ("action", &t.action),
            ("applied_action", &t.applied_action),
            ("reward", std::slice::from_ref(&t.reward)),
            ("reward_terms", t.reward_terms),
            ("next_obs", t.next_obs),
        ];
        for (name, v) in floats {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(bad(format!("`{name}` holds {} at index {i}", v[i])));
            }
        }
        for (name, v) in [("action", &t.action), ("applied_action", &t.applied_action)] {
            if let Some(i) = v.iter().position(|x| !(-1.0..=1.0).contains(x)) {
                return Err(bad(format!(
                    "`{name}` holds {} at index {i}, outside [-1, 1]",
                    v[i]
                )));
            }
        }
        match (self.spec.raster, t.raster, t.next_raster) {
            (None, None, None) => {}
            (None, _, _) => {
                return Err(bad("a raster was given but the spec has none".into()));
            }
            (Some(shape), Some(r), Some(nr)) => {
                for (name, v) in [("raster", r), ("next_raster", nr)] {
                    if v.len() != shape.len() {
                        return Err(bad(format!(
                            "`{name}` has {} bytes, raster {shape} has {}",
                            v.len(),
                            shape.len()
                        )));
                    }
                }
            }
            (Some(shape), _, _) => {
                return Err(bad(format!(
                    "the spec has raster {shape} but `raster` or `next_raster` is missing"
                )));
            }
        }
        if t.episode > self.episodes {
            return Err(bad(format!(
                "episode {} skips ahead: {} episodes so far, so a new one must be {}",
                t.episode, self.episodes, self.episodes
            )));
        }
        if t.episode == self.episodes {
            self.episodes = self
                .episodes
                .checked_add(1)
                .ok_or_else(|| bad("too many episodes".into()))?;
        }
        self.obs.extend_from_slice(t.obs);
        self.actions.extend_from_slice(&t.action);
        self.applied_actions.extend_from_slice(&t.applied_action);
        self.rewards.push(t.reward);
        self.reward_terms.extend_from_slice(t.reward_terms);
        self.next_obs.extend_from_slice(t.next_obs);
        self.terminated.push(u8::from(t.terminated));
        self.truncated.push(u8::from(t.truncated));
        self.episode.push(t.episode);
        if let (Some(col), Some(r)) = (&mut self.raster, t.raster) {
            col.extend_from_slice(r);
        }
        if let (Some(col), Some(r)) = (&mut self.next_raster, t.next_raster) {
            col.extend_from_slice(r);
        }
        Ok(())
    }

    /// Transition `i`, or `None` past the end.
    pub fn get(&self, i: usize) -> Option<TransitionRef<'_>> {
        if i >= self.len() {
            return None;
        }
        let d = self.obs_dim();
        let t = self.spec.reward.terms.len();
        let rl = self.spec.raster.map_or(0, |r| r.len());
        Some(TransitionRef {
            obs: &self.obs[i * d..(i + 1) * d],
            action: [self.actions[2 * i], self.actions[2 * i + 1]],
            applied_action: [self.applied_actions[2 * i], self.applied_actions[2 * i + 1]],
            reward: self.rewards[i],
            reward_terms: &self.reward_terms[i * t..(i + 1) * t],
            next_obs: &self.next_obs[i * d..(i + 1) * d],
            terminated: self.terminated[i] != 0,
            truncated: self.truncated[i] != 0,
            episode: self.episode[i],
            raster: self.raster.as_deref().map(|r| &r[i * rl..(i + 1) * rl]),
            next_raster: self
                .next_raster
                .as_deref()
                .map(|r| &r[i * rl..(i + 1) * rl]),
        })
    }

    /// Number of transitions `N`.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether there are no transitions.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Number of episodes `E`; episode numbers are `0..E`.
    pub fn episodes(&self) -> usize {
        self.episodes as usize
    }

    /// Observation width `D`.
    pub fn obs_dim(&self) -> usize {
        self.spec.obs_layout.dim()
    }

    /// The spec the transitions were recorded under.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// The collections the transitions came from, in order.
    pub fn sources(&self) -> &[Source] {
        &self.sources
    }

    /// The directory the dataset was loaded from, if it was.
    pub fn origin(&self) -> Option<&Path> {
        self.origin.as_deref()
    }

    /// Observations, `[N, D]` row-major.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// The expert's actions `[steer, throttle_brake]` (the labels), `[N, 2]` row-major.
    pub fn actions(&self) -> &[f32] {
        &self.actions
    }

    /// The actions the env was stepped with (the expert's plus the collector's noise; equal to
    /// [`Dataset::actions`] without noise), `[N, 2]` row-major: the reward and next
    /// observation of each row are their outcome.
    pub fn applied_actions(&self) -> &[f32] {
        &self.applied_actions
    }

    /// Rewards, `[N]`.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    /// Reward terms, `[N, T]` row-major, columns in the order of [`RewardSpec::terms`].
    pub fn reward_terms(&self) -> &[f32] {
        &self.reward_terms
    }

    /// The column of reward term `name` (`[N]`, copied out of the `[N, T]` matrix), or `None`
    /// for an unknown term.
    pub fn reward_term(&self, name: &str) -> Option<Vec<f32>> {
        let terms = &self.spec.reward.terms;
        let k = terms.iter().position(|t| t == name)?;
        Some(
            self.reward_terms
                .iter()
                .skip(k)
                .step_by(terms.len())
                .copied()
                .collect(),
        )
    }

    /// Next observations, `[N, D]` row-major.
    pub fn next_obs(&self) -> &[f32] {
        &self.next_obs
    }

    /// Terminated flags (0 or 1), `[N]`.
    pub fn terminated(&self) -> &[u8] {
        &self.terminated
    }

    /// Truncated flags (0 or 1), `[N]`.
    pub fn truncated(&self) -> &[u8] {
        &self.truncated
    }

    /// Episode numbers, `[N]`, in `0..E`.
    pub fn episode(&self) -> &[u32] {
        &self.episode
    }

    /// Rasters of `s_t`, `[N, C, H, W]`, when the spec has a raster.
    pub fn raster(&self) -> Option<&[u8]> {
        self.raster.as_deref()
    }

    /// Rasters of `s_{t+1}`, `[N, C, H, W]`, when the spec has a raster.
    pub fn next_raster(&self) -> Option<&[u8]> {
        self.next_raster.as_deref()
    }

    /// Refuses a dataset recorded under a different spec than `expected`, the environment's:
    /// the error lists every difference (observation layout version or fields, reward kind or
    /// terms, raster shape, vehicle). The town and the env config are not compared: demonstrations
    /// recorded in one town are meant to be used in others.
    pub fn check_compatible(&self, expected: &EnvSpec) -> Result<(), DatasetError> {
        let mismatches = self
            .spec
            .mismatches(expected, "dataset", "this environment");
        if mismatches.is_empty() {
            return Ok(());
        }
        let what = match &self.origin {
            Some(dir) => format!("dataset {} does not fit this environment", dir.display()),
            None => "the dataset does not fit this environment".to_string(),
        };
        Err(DatasetError::Incompatible { what, mismatches })
    }

    /// Concatenates `parts` in order: the same spec is required of all, episodes are
    /// renumbered (part `k`'s episode `e` becomes `e` plus the episodes of the parts before it)
    /// and the sources are concatenated.
    pub fn merge(parts: &[&Dataset]) -> Result<Dataset, DatasetError> {
        let Some(first) = parts.first() else {
            return Err(DatasetError::Invalid("nothing to merge".into()));
        };
        let name = |k: usize, d: &Dataset| match &d.origin {
            Some(dir) => format!("dataset {k} ({})", dir.display()),
            None => format!("dataset {k}"),
        };
        for (k, part) in parts.iter().enumerate().skip(1) {
            let mismatches = part
                .spec
                .mismatches(&first.spec, &name(k, part), &name(0, first));
            if !mismatches.is_empty() {
                return Err(DatasetError::Incompatible {
                    what: format!("cannot merge {} into {}", name(k, part), name(0, first)),
                    mismatches,
                });
            }
        }
        let sources = parts
            .iter()
            .flat_map(|p| p.sources.iter().cloned())
            .collect();
        let mut out = Dataset::with_sources(first.spec.clone(), sources)?;
        out.reserve(parts.iter().map(|p| p.len()).sum());
        let mut offset = 0u32;
        for part in parts {
            for i in 0..part.len() {
                let Some(mut t) = part.get(i) else { break };
                t.episode += offset;
                out.push(t)?;
            }
            offset = offset
                .checked_add(part.episodes)
                .ok_or_else(|| DatasetError::Invalid("too many episodes to merge".into()))?;
        }
        Ok(out)
    }

    /// The transitions of the given episodes, in their original row order, with episodes
    /// renumbered `0..` in order of first appearance. Duplicates in `episodes` are ignored; a
    /// number outside `0..E` is an error. The spec and sources are kept.
    pub fn select_episodes(&self, episodes: &[u32]) -> Result<Dataset, DatasetError> {
        if let Some(&e) = episodes.iter().find(|&&e| e >= self.episodes) {
            return Err(DatasetError::Invalid(format!(
                "episode {e} does not exist (the dataset has {})",
                self.episodes
            )));
        }
        let wanted: BTreeSet<u32> = episodes.iter().copied().collect();
        let mut out = Dataset::with_sources(self.spec.clone(), self.sources.clone())?;
        let mut renumber: HashMap<u32, u32> = HashMap::new();
        for i in 0..self.len() {
            let Some(mut t) = self.get(i) else { break };
            if !wanted.contains(&t.episode) {
                continue;
            }
            let next = renumber.len() as u32;
            t.episode = *renumber.entry(t.episode).or_insert(next);
            out.push(t)?;
        }
        Ok(out)
    }

    /// Splits by whole episodes into `(train, validation)`, with the episodes of each chosen
    /// by [`split_episode_ids`]; the same seed always gives the same split.
    pub fn split_episodes(
        &self,
        validation_fraction: f64,
        seed: u64,
    ) -> Result<(Dataset, Dataset), DatasetError> {
        let (train, validation) = split_episode_ids(self.episodes(), validation_fraction, seed)?;
        Ok((
            self.select_episodes(&train)?,
            self.select_episodes(&validation)?,
        ))
    }
}

/// Chooses which of `episodes` episodes go to validation: the episode numbers are shuffled with
/// a `ChaCha8Rng` seeded with `seed` and the first `round(validation_fraction * episodes)` are
/// taken, but at least one and at most `episodes - 1` when the fraction lies strictly between
/// 0 and 1 (which needs at least two episodes). The fraction must lie in `0..=1`. Returns
/// `(train, validation)`, each sorted. The split depends only on its arguments (and on the
/// shuffle of the locked `rand` 0.10, pinned by a test).
pub fn split_episode_ids(
    episodes: usize,
    validation_fraction: f64,
    seed: u64,
) -> Result<(Vec<u32>, Vec<u32>), DatasetError> {
    if !(0.0..=1.0).contains(&validation_fraction) {
        return Err(DatasetError::Invalid(format!(
            "validation fraction {validation_fraction} is not in [0, 1]"
        )));
    }
    let n = u32::try_from(episodes)
        .map_err(|_| DatasetError::Invalid(format!("{episodes} episodes is too many")))?;
    let mut n_val = (validation_fraction * f64::from(n)).round() as u32;
    if validation_fraction > 0.0 && validation_fraction < 1.0 {
        if n < 2 {
            return Err(DatasetError::Invalid(format!(
                "cannot split {n} episode(s) into training and validation"
            )));
        }
        n_val = n_val.clamp(1, n - 1);
    }
    let mut ids: Vec<u32> = (0..n).collect();
    ids.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let mut validation = ids[..n_val as usize].to_vec();
    let mut train = ids[n_val as usize..].to_vec();
    validation.sort_unstable();
    train.sort_unstable();
    Ok((train, validation))
}
