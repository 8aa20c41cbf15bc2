//! Saving and loading a [`Dataset`] directory: `data.safetensors` and `manifest.json`.

use std::borrow::Cow;
use std::fs::{self, File};
use std::io::BufReader;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView, View};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::{
    ACTION_DIM, DATA_FILE, Dataset, DatasetError, EnvSpec, FORMAT, FORMAT_VERSION, MANIFEST_FILE,
    OLDEST_FORMAT_VERSION, ObsLayout, RasterShape, RewardSpec, Source,
};

/// Temporary name of the data file while it is written and synced.
const DATA_PARTIAL: &str = ".data.safetensors.partial";
/// Temporary name of the manifest while it is written and synced.
const MANIFEST_PARTIAL: &str = ".manifest.json.partial";
/// Prefix of the temporary files the safetensors writer creates in the directory.
const TMP_PREFIX: &str = ".tmp";

/// How [`Dataset::save`] treats a directory that is not empty.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SaveOptions {
    /// Replace the dataset in a non-empty directory. Default `false`: refuse. Overwriting deletes
    /// the old manifest first and replaces the data file; other files are left alone.
    pub overwrite: bool,
}

/// The contents of `manifest.json`. Fields appear in the file in this order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`FORMAT`], `"ocirl-dataset"`.
    pub format: String,
    /// Format version of the writer: [`FORMAT_VERSION`] when written by this build, or an
    /// older one it reads (from [`OLDEST_FORMAT_VERSION`]).
    pub format_version: u32,
    /// Version of the ocirl crates that wrote it (informational, not checked on load).
    pub ocirl_version: String,
    /// [`EnvSpec::vehicle`].
    pub vehicle: String,
    /// [`EnvSpec::control_dt`] (from format version 3; older manifests read as 0.05 s).
    #[serde(default = "super::default_control_dt")]
    pub control_dt: f64,
    /// [`EnvSpec::obs_layout`].
    pub obs_layout: ObsLayout,
    /// [`EnvSpec::reward`].
    pub reward: RewardSpec,
    /// [`EnvSpec::raster`]; `null` without a raster.
    pub raster: Option<RasterShape>,
    /// Where the transitions came from, one entry per collection merged in.
    pub sources: Vec<Source>,
    /// Number of episodes `E`.
    pub episodes: u64,
    /// Number of transitions `N`.
    pub transitions: u64,
    /// File name of the tensors, [`DATA_FILE`].
    pub data_file: String,
    /// Size of the data file in bytes.
    pub data_bytes: u64,
    /// SHA-256 of the data file, 64 lowercase hex digits.
    pub data_sha256: String,
}

impl Manifest {
    /// The spec stored in the manifest.
    pub fn spec(&self) -> EnvSpec {
        EnvSpec {
            vehicle: self.vehicle.clone(),
            control_dt: self.control_dt,
            obs_layout: self.obs_layout.clone(),
            reward: self.reward.clone(),
            raster: self.raster,
        }
    }

    fn validate(&self) -> Result<(), String> {
        self.spec().validate()?;
        if self.data_file != DATA_FILE {
            return Err(format!(
                "data_file is `{}`, this format version always uses `{DATA_FILE}`",
                self.data_file
            ));
        }
        let hex = |c: char| c.is_ascii_digit() || ('a'..='f').contains(&c);
        if self.data_sha256.len() != 64 || !self.data_sha256.chars().all(hex) {
            return Err(format!(
                "data_sha256 `{}` is not 64 lowercase hex digits",
                self.data_sha256
            ));
        }
        if self.sources.is_empty() {
            return Err("no sources".into());
        }
        if self.episodes > self.transitions || (self.transitions > 0 && self.episodes == 0) {
            return Err(format!(
                "{} episodes for {} transitions (every episode has at least one)",
                self.episodes, self.transitions
            ));
        }
        if self.episodes > u64::from(u32::MAX) {
            return Err(format!("{} episodes is too many", self.episodes));
        }
        Ok(())
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Reads and checks `dir/manifest.json` without touching the data file: the format and its
/// version first, then every field, then its consistency (layout, term names, checksum string,
/// counts). A directory without a manifest is reported as [`DatasetError::Interrupted`] when a
/// write left files behind and as [`DatasetError::MissingManifest`] otherwise.
pub fn read_manifest(dir: &Path) -> Result<Manifest, DatasetError> {
    let path = dir.join(MANIFEST_FILE);
    let text = match fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(no_manifest(dir)),
        Err(e) => return Err(io_err(&path)(e)),
    };
    let json_err = |source| DatasetError::ManifestJson {
        path: path.clone(),
        source,
    };
    // Syntax first (with line and column), then the format and its version, and only then the
    // fields, so that a manifest of another version is reported as such rather than as
    // unknown or missing fields.
    let value: serde_json::Value = serde_json::from_str(&text).map_err(json_err)?;
    let unsupported = |detail: String| DatasetError::UnsupportedFormat {
        path: path.clone(),
        detail,
    };
    let Some(object) = value.as_object() else {
        return Err(unsupported("the manifest is not a JSON object".into()));
    };
    match object.get("format").and_then(|f| f.as_str()) {
        Some(FORMAT) => {}
        Some(other) => {
            return Err(unsupported(format!(
                "format is `{other}`, expected `{FORMAT}`"
            )));
        }
        None => return Err(unsupported(format!("no `format: \"{FORMAT}\"` field"))),
    }
    match object.get("format_version").and_then(|v| v.as_u64()) {
        Some(v) if (u64::from(OLDEST_FORMAT_VERSION)..=u64::from(FORMAT_VERSION)).contains(&v) => {}
        Some(v) => {
            return Err(unsupported(format!(
                "format version {v}, this build of ocirl {} reads versions \
                 {OLDEST_FORMAT_VERSION} to {FORMAT_VERSION}",
                env!("CARGO_PKG_VERSION")
            )));
        }
        None => return Err(unsupported("no integer `format_version` field".into())),
    }
    let manifest: Manifest = serde_json::from_str(&text).map_err(json_err)?;
    manifest
        .validate()
        .map_err(|detail| DatasetError::InvalidManifest {
            path: path.clone(),
            detail,
        })?;
    Ok(manifest)
}

/// The error for a directory without a manifest: missing, interrupted, or no such directory.
fn no_manifest(dir: &Path) -> DatasetError {
    let entries = match fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) => return io_err(dir)(e),
    };
    let mut found: Vec<String> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| {
            n == DATA_FILE
                || n == DATA_PARTIAL
                || n == MANIFEST_PARTIAL
                || n.starts_with(TMP_PREFIX)
        })
        .collect();
    if found.is_empty() {
        return DatasetError::MissingManifest {
            dir: dir.to_path_buf(),
        };
    }
    found.sort();
    DatasetError::Interrupted {
        dir: dir.to_path_buf(),
        found: found.join(", "),
    }
}

/// The elements of one column, converted to little-endian bytes only when the writer asks.
enum Elements<'a> {
    F32(&'a [f32]),
    /// Column `col` of a row-major matrix with `stride` columns.
    F32Column {
        data: &'a [f32],
        col: usize,
        stride: usize,
    },
    U32(&'a [u32]),
    U8(&'a [u8]),
}

/// One tensor to write, as safetensors' [`View`].
struct Column<'a> {
    shape: Vec<usize>,
    elements: Elements<'a>,
}

impl View for Column<'_> {
    fn dtype(&self) -> Dtype {
        match self.elements {
            Elements::F32(_) | Elements::F32Column { .. } => Dtype::F32,
            Elements::U32(_) => Dtype::U32,
            Elements::U8(_) => Dtype::U8,
        }
    }

    fn shape(&self) -> &[usize] {
        &self.shape
    }

    fn data(&self) -> Cow<'_, [u8]> {
        match self.elements {
            Elements::F32(v) => Cow::Owned(v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Elements::F32Column { data, col, stride } => Cow::Owned(
                data.iter()
                    .skip(col)
                    .step_by(stride)
                    .flat_map(|x| x.to_le_bytes())
                    .collect(),
            ),
            Elements::U32(v) => Cow::Owned(v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Elements::U8(v) => Cow::Borrowed(v),
        }
    }

    fn data_len(&self) -> usize {
        self.shape.iter().product::<usize>() * self.dtype().bitsize() / 8
    }
}

/// Name of the tensor holding reward term `term`.
pub(super) fn term_tensor(term: &str) -> String {
    format!("reward_terms.{term}")
}

/// Whether datasets of format `version` store `applied_actions` (from version 2; version 1
/// stored only the expert's action).
fn has_applied_actions(version: u32) -> bool {
    version >= 2
}

/// Every tensor a dataset of format `version` with `spec` and `n` transitions has, with dtype
/// and shape, in a fixed order (the order checks report in).
fn expected_tensors(spec: &EnvSpec, n: usize, version: u32) -> Vec<(String, Dtype, Vec<usize>)> {
    let d = spec.obs_layout.dim();
    let mut out = vec![
        ("obs".to_string(), Dtype::F32, vec![n, d]),
        ("actions".to_string(), Dtype::F32, vec![n, ACTION_DIM]),
    ];
    if has_applied_actions(version) {
        out.push((
            "applied_actions".to_string(),
            Dtype::F32,
            vec![n, ACTION_DIM],
        ));
    }
    out.push(("rewards".to_string(), Dtype::F32, vec![n]));
    for t in &spec.reward.terms {
        out.push((term_tensor(t), Dtype::F32, vec![n]));
    }
    out.push(("next_obs".to_string(), Dtype::F32, vec![n, d]));
    out.push(("terminated".to_string(), Dtype::U8, vec![n]));
    out.push(("truncated".to_string(), Dtype::U8, vec![n]));
    out.push(("episode".to_string(), Dtype::U32, vec![n]));
    if let Some(r) = spec.raster {
        for name in ["raster", "next_raster"] {
            out.push((
                name.to_string(),
                Dtype::U8,
                vec![n, r.channels, r.height, r.width],
            ));
        }
    }
    out
}

/// `fsync` of a directory, so that a rename in it is durable ([`crate::fsio::sync_dir`]).
fn sync_dir(dir: &Path) -> Result<(), DatasetError> {
    crate::fsio::sync_dir(dir).map_err(write_err)
}

fn write_err(e: crate::fsio::WriteError) -> DatasetError {
    DatasetError::Io {
        path: e.path,
        source: e.error,
    }
}

/// Size and SHA-256 (lowercase hex) of a file, read back from disk.
fn hash_file(path: &Path) -> Result<(u64, String), DatasetError> {
    let mut reader = BufReader::with_capacity(1 << 20, File::open(path).map_err(io_err(path))?);
    let mut hasher = Sha256::new();
    let bytes = std::io::copy(&mut reader, &mut hasher).map_err(io_err(path))?;
    Ok((bytes, format!("{:x}", hasher.finalize())))
}

/// Writes `bytes` to `dir/tmp_name`, syncs it, renames it to `dir/name` and syncs `dir`
/// ([`crate::fsio::write_atomic_via`]).
fn write_atomic(dir: &Path, tmp_name: &str, name: &str, bytes: &[u8]) -> Result<(), DatasetError> {
    crate::fsio::write_atomic_via(&dir.join(tmp_name), &dir.join(name), bytes).map_err(write_err)
}

impl Dataset {
    /// Writes the dataset into `dir` (created if needed) as described in the
    /// [module docs](super): the data file first, through a temporary name, synced and hashed,
    /// then the manifest the same way. A non-empty `dir` is refused unless
    /// [`SaveOptions::overwrite`]. On error the temporary files are removed where possible and
    /// no manifest is left, so the directory reads as an interrupted write.
    pub fn save(&self, dir: &Path, options: SaveOptions) -> Result<(), DatasetError> {
        fs::create_dir_all(dir).map_err(io_err(dir))?;
        let mut entries: Vec<String> = fs::read_dir(dir)
            .map_err(io_err(dir))?
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        if !entries.is_empty() && !options.overwrite {
            entries.sort();
            let shown = entries.len().min(5);
            let mut list = entries[..shown].join(", ");
            if entries.len() > shown {
                list.push_str(&format!(", ... ({} entries)", entries.len()));
            }
            return Err(DatasetError::NotEmpty {
                dir: dir.to_path_buf(),
                entries: list,
            });
        }
        let manifest_path = dir.join(MANIFEST_FILE);
        if manifest_path.exists() {
            fs::remove_file(&manifest_path).map_err(io_err(&manifest_path))?;
            sync_dir(dir)?;
        }
        let result = self.write_files(dir);
        if result.is_err() {
            let _ = fs::remove_file(dir.join(DATA_PARTIAL));
            let _ = fs::remove_file(dir.join(MANIFEST_PARTIAL));
        }
        result
    }

    fn write_files(&self, dir: &Path) -> Result<(), DatasetError> {
        let n = self.len();
        let d = self.obs_dim();
        let column = |shape: Vec<usize>, elements| Column { shape, elements };
        let mut columns = vec![
            (
                "obs".to_string(),
                column(vec![n, d], Elements::F32(&self.obs)),
            ),
            (
                "actions".to_string(),
                column(vec![n, ACTION_DIM], Elements::F32(&self.actions)),
            ),
            (
                "applied_actions".to_string(),
                column(vec![n, ACTION_DIM], Elements::F32(&self.applied_actions)),
            ),
            (
                "rewards".to_string(),
                column(vec![n], Elements::F32(&self.rewards)),
            ),
            (
                "next_obs".to_string(),
                column(vec![n, d], Elements::F32(&self.next_obs)),
            ),
            (
                "terminated".to_string(),
                column(vec![n], Elements::U8(&self.terminated)),
            ),
            (
                "truncated".to_string(),
                column(vec![n], Elements::U8(&self.truncated)),
            ),
            (
                "episode".to_string(),
                column(vec![n], Elements::U32(&self.episode)),
            ),
        ];
        let terms = &self.spec.reward.terms;
        for (col, term) in terms.iter().enumerate() {
            let elements = Elements::F32Column {
                data: &self.reward_terms,
                col,
                stride: terms.len(),
            };
            columns.push((term_tensor(term), column(vec![n], elements)));
        }
        if let (Some(r), Some(raster), Some(next_raster)) =
            (self.spec.raster, &self.raster, &self.next_raster)
        {
            let shape = vec![n, r.channels, r.height, r.width];
            columns.push((
                "raster".to_string(),
                column(shape.clone(), Elements::U8(raster)),
            ));
            columns.push((
                "next_raster".to_string(),
                column(shape, Elements::U8(next_raster)),
            ));
        }
        let partial = dir.join(DATA_PARTIAL);
        safetensors::serialize_to_file(columns, None, &partial).map_err(|e| match e {
            safetensors::SafeTensorError::IoError(source) => DatasetError::Io {
                path: partial.clone(),
                source,
            },
            other => DatasetError::Invalid(format!("cannot serialize the tensors: {other}")),
        })?;
        File::open(&partial)
            .and_then(|f| f.sync_all())
            .map_err(io_err(&partial))?;
        let (data_bytes, data_sha256) = hash_file(&partial)?;
        let data_path = dir.join(DATA_FILE);
        fs::rename(&partial, &data_path).map_err(io_err(&data_path))?;
        sync_dir(dir)?;

        let manifest = Manifest {
            format: FORMAT.to_string(),
            format_version: FORMAT_VERSION,
            ocirl_version: env!("CARGO_PKG_VERSION").to_string(),
            vehicle: self.spec.vehicle.clone(),
            control_dt: self.spec.control_dt,
            obs_layout: self.spec.obs_layout.clone(),
            reward: self.spec.reward.clone(),
            raster: self.spec.raster,
            sources: self.sources.clone(),
            episodes: u64::from(self.episodes),
            transitions: n as u64,
            data_file: DATA_FILE.to_string(),
            data_bytes,
            data_sha256,
        };
        let mut text = serde_json::to_string_pretty(&manifest)
            .map_err(|e| DatasetError::Invalid(format!("cannot encode the manifest: {e}")))?;
        text.push('\n');
        write_atomic(dir, MANIFEST_PARTIAL, MANIFEST_FILE, text.as_bytes())
    }

    /// Loads the dataset in `dir`, checking the manifest, the data file's size and SHA-256,
    /// its tensors, dtypes and shapes against the manifest, and every value (see the
    /// [module docs](super)).
    pub fn load(dir: &Path) -> Result<Dataset, DatasetError> {
        let manifest = read_manifest(dir)?;
        let path = dir.join(&manifest.data_file);
        let bytes = fs::read(&path).map_err(io_err(&path))?;
        if bytes.len() as u64 != manifest.data_bytes {
            return Err(DatasetError::Corrupt {
                path,
                detail: format!(
                    "{} bytes, the manifest records {} (truncated or altered)",
                    bytes.len(),
                    manifest.data_bytes
                ),
            });
        }
        let sha = format!("{:x}", Sha256::digest(&bytes));
        if sha != manifest.data_sha256 {
            return Err(DatasetError::Corrupt {
                path,
                detail: format!(
                    "SHA-256 is {sha}, the manifest records {}",
                    manifest.data_sha256
                ),
            });
        }
        let st = SafeTensors::deserialize(&bytes).map_err(|source| DatasetError::DataFile {
            path: path.clone(),
            source,
        })?;
        Decoder {
            path,
            manifest,
            st: &st,
        }
        .decode(dir)
    }

    /// [`Dataset::load`] followed by [`Dataset::check_compatible`] with `expected`.
    pub fn load_for(dir: &Path, expected: &EnvSpec) -> Result<Dataset, DatasetError> {
        let dataset = Self::load(dir)?;
        dataset.check_compatible(expected)?;
        Ok(dataset)
    }
}

/// Turns checked safetensors into columns.
struct Decoder<'a> {
    path: PathBuf,
    manifest: Manifest,
    st: &'a SafeTensors<'a>,
}

impl Decoder<'_> {
    fn decode(self, dir: &Path) -> Result<Dataset, DatasetError> {
        let spec = self.manifest.spec();
        let n = usize::try_from(self.manifest.transitions).map_err(|_| {
            DatasetError::InvalidManifest {
                path: dir.join(MANIFEST_FILE),
                detail: format!("{} transitions is too many", self.manifest.transitions),
            }
        })?;
        let version = self.manifest.format_version;
        let expected = expected_tensors(&spec, n, version);
        self.check_tensor_set(&expected)?;
        let d = spec.obs_layout.dim();
        for (name, dtype, shape) in &expected {
            let view = self.view(name)?;
            if view.dtype() != *dtype {
                return Err(DatasetError::WrongDtype {
                    path: self.path.clone(),
                    name: name.clone(),
                    expected: dtype.to_string(),
                    found: view.dtype().to_string(),
                });
            }
            if view.shape() != shape.as_slice() {
                let why = match name.as_str() {
                    "obs" | "next_obs" => format!(
                        "{n} transitions in the manifest, observation layout v{} has {d} values",
                        spec.obs_layout.version
                    ),
                    "raster" | "next_raster" => format!(
                        "{n} transitions in the manifest, raster {}",
                        spec.raster.map(|r| r.to_string()).unwrap_or_default()
                    ),
                    _ => format!("{n} transitions in the manifest"),
                };
                return Err(DatasetError::WrongShape {
                    path: self.path.clone(),
                    name: name.clone(),
                    expected: shape.clone(),
                    found: view.shape().to_vec(),
                    why,
                });
            }
        }

        let obs = self.f32s("obs", d)?;
        let actions = self.actions("actions")?;
        // Version 1 stored only the expert's action, which is what was applied when those
        // datasets were collected (without steering noise).
        let applied_actions = if has_applied_actions(version) {
            self.actions("applied_actions")?
        } else {
            actions.clone()
        };
        let rewards = self.f32s("rewards", 1)?;
        let n_terms = spec.reward.terms.len();
        let mut reward_terms = vec![0.0f32; n * n_terms];
        for (k, term) in spec.reward.terms.iter().enumerate() {
            let col = self.f32s(&term_tensor(term), 1)?;
            for (i, v) in col.into_iter().enumerate() {
                reward_terms[i * n_terms + k] = v;
            }
        }
        let next_obs = self.f32s("next_obs", d)?;
        let terminated = self.flags("terminated")?;
        let truncated = self.flags("truncated")?;
        let episodes = self.manifest.episodes as u32;
        let episode = self.episodes(episodes)?;
        let (raster, next_raster) = match spec.raster {
            Some(_) => (
                Some(self.view("raster")?.data().to_vec()),
                Some(self.view("next_raster")?.data().to_vec()),
            ),
            None => (None, None),
        };
        Ok(Dataset {
            spec,
            sources: self.manifest.sources,
            origin: Some(dir.to_path_buf()),
            episodes,
            obs,
            actions,
            applied_actions,
            rewards,
            reward_terms,
            next_obs,
            terminated,
            truncated,
            episode,
            raster,
            next_raster,
        })
    }

    fn check_tensor_set(
        &self,
        expected: &[(String, Dtype, Vec<usize>)],
    ) -> Result<(), DatasetError> {
        let mut found: Vec<String> = self.st.names().into_iter().map(str::to_string).collect();
        found.sort();
        let mut missing: Vec<String> = expected
            .iter()
            .map(|(n, _, _)| n.clone())
            .filter(|n| found.binary_search(n).is_err())
            .collect();
        missing.sort();
        let extra: Vec<String> = found
            .into_iter()
            .filter(|n| !expected.iter().any(|(e, _, _)| e == n))
            .collect();
        if missing.is_empty() && extra.is_empty() {
            return Ok(());
        }
        Err(DatasetError::TensorSet {
            path: self.path.clone(),
            missing,
            extra,
        })
    }

    fn view(&self, name: &str) -> Result<TensorView<'_>, DatasetError> {
        self.st
            .tensor(name)
            .map_err(|source| DatasetError::DataFile {
                path: self.path.clone(),
                source,
            })
    }

    /// A float tensor of rows of `width`, checked finite.
    fn f32s(&self, name: &str, width: usize) -> Result<Vec<f32>, DatasetError> {
        let values: Vec<f32> = self
            .view(name)?
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if let Some(i) = values.iter().position(|x| !x.is_finite()) {
            return Err(DatasetError::NonFinite {
                path: self.path.clone(),
                tensor: name.to_string(),
                row: i / width.max(1),
                value: values[i],
            });
        }
        Ok(values)
    }

    /// An action tensor `[N, 2]`, checked finite and in `[-1, 1]`.
    fn actions(&self, name: &str) -> Result<Vec<f32>, DatasetError> {
        let values = self.f32s(name, ACTION_DIM)?;
        if let Some(i) = values.iter().position(|x| !(-1.0..=1.0).contains(x)) {
            return Err(DatasetError::BadValue {
                path: self.path.clone(),
                tensor: name.to_string(),
                row: i / ACTION_DIM,
                detail: format!("{} is outside [-1, 1]", values[i]),
            });
        }
        Ok(values)
    }

    /// A `u8` flag tensor, checked 0 or 1.
    fn flags(&self, name: &str) -> Result<Vec<u8>, DatasetError> {
        let values = self.view(name)?.data().to_vec();
        if let Some(row) = values.iter().position(|&x| x > 1) {
            return Err(DatasetError::BadValue {
                path: self.path.clone(),
                tensor: name.to_string(),
                row,
                detail: format!("{} is not 0 or 1", values[row]),
            });
        }
        Ok(values)
    }

    /// The episode tensor, checked to number episodes `0..episodes` in order of first
    /// appearance, each one present.
    fn episodes(&self, episodes: u32) -> Result<Vec<u32>, DatasetError> {
        let values: Vec<u32> = self
            .view("episode")?
            .data()
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let bad = |row: usize, detail: String| DatasetError::BadValue {
            path: self.path.clone(),
            tensor: "episode".to_string(),
            row,
            detail,
        };
        let mut seen = 0u32;
        for (row, &e) in values.iter().enumerate() {
            if e >= episodes {
                return Err(bad(
                    row,
                    format!("episode {e}, the manifest records {episodes} episodes"),
                ));
            }
            if e > seen {
                return Err(bad(
                    row,
                    format!("episode {e} appears before episode {seen}"),
                ));
            }
            if e == seen {
                seen += 1;
            }
        }
        if seen != episodes {
            return Err(bad(
                values.len(),
                format!("only {seen} episodes present, the manifest records {episodes}"),
            ));
        }
        Ok(values)
    }
}
