//! A trained policy on disk and as an evaluation [`Policy`].
//!
//! A final policy is two files in the run directory: `policy.safetensors` (the network's
//! weights, [`crate::nets::save_weights`]) and `policy.json` ([`PolicyFile`]: the network config,
//! the observation shape, and the [`EnvSpec`] it was trained on: vehicle, observation layout
//! and version, reward, raster shape). Loading checks the JSON against the weights, and
//! driving an env checks the env's spec against the JSON, so a policy is never run on an
//! observation it was not trained on: the error lists every difference.
//!
//! The network's input row is the raster (when enabled, channel-major) followed by the
//! observation vector ([`flat_obs_row`]).

use std::path::{Path, PathBuf};

use ocirl_sim::{Action, Env, Obs};
use serde::{Deserialize, Serialize};
use tch::nn::VarStore;
use tch::{Device, Tensor};

use crate::dataset::{EnvSpec, SpecDiff};
use crate::eval::{Policy, PolicyError};
use crate::nets::{ActorCritic, NetConfig, ObsShape, load_weights};
use crate::train::{Algo, TrainError};

/// File name of the final policy's weights in a run directory.
pub const POLICY_FILE: &str = "policy.safetensors";
/// File name of the final policy's description in a run directory.
pub const POLICY_JSON: &str = "policy.json";
/// `format` of a `policy.json`.
pub const POLICY_FORMAT: &str = "ocirl-policy";

/// The contents of `policy.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyFile {
    /// Always [`POLICY_FORMAT`].
    pub format: String,
    /// Format version (1).
    pub format_version: u32,
    /// The ocirl version that wrote it.
    pub ocirl_version: String,
    /// The algorithm that trained it.
    pub algo: Algo,
    /// The training town.
    pub town: String,
    /// The network config.
    pub net: NetConfig,
    /// The network's input shape.
    pub obs_shape: ObsShape,
    /// What the env must match.
    pub env_spec: EnvSpec,
    /// Updates and env steps of training.
    pub updates: u64,
    /// Env steps of training.
    pub env_steps: u64,
}

/// The [`EnvSpec`] of an env: one definition, shared with `ocirl collect`'s dataset manifests
/// (so a policy's spec and a dataset's are the same by construction).
pub use crate::collect::env_spec;

/// The network input shape for `env`: the vector, or the raster plus the vector as extra.
pub fn obs_shape(env: &Env) -> ObsShape {
    let dim = env.obs_dim() as i64;
    match env.raster_shape() {
        None => ObsShape::Vector { dim },
        Some([c, h, w]) => ObsShape::Raster {
            channels: c as i64,
            height: h as i64,
            width: w as i64,
            extra: dim,
        },
    }
}

/// One network input row: `raster ++ vector` (the raster only when present).
pub fn flat_obs_row(vector: &[f32], raster: Option<&[f32]>, out: &mut Vec<f32>) {
    if let Some(r) = raster {
        out.extend_from_slice(r);
    }
    out.extend_from_slice(vector);
}

/// The paths of a policy given as a run directory or a `.safetensors` file: `(weights, json)`.
fn policy_paths(path: &Path) -> (PathBuf, PathBuf) {
    if path.is_dir() {
        (path.join(POLICY_FILE), path.join(POLICY_JSON))
    } else {
        (path.to_path_buf(), path.with_extension("json"))
    }
}

/// Writes `policy.json` and `policy.safetensors` of `vs` into `dir`, each atomically.
pub fn save_policy(dir: &Path, vs: &VarStore, file: &PolicyFile) -> Result<(), TrainError> {
    crate::nets::save_weights(vs, &dir.join(POLICY_FILE))?;
    let json = serde_json::to_string_pretty(file).expect("a policy file serialises");
    crate::train::metrics::write_atomic(&dir.join(POLICY_JSON), json.as_bytes())
}

/// A trained network driving with its mean action (owns its weights).
#[derive(Debug)]
pub struct NetPolicy {
    name: String,
    file: PolicyFile,
    _vs: VarStore,
    net: ActorCritic,
}

/// Loads a final policy from a run directory or its `policy.safetensors` (with the
/// `policy.json` beside it) as an evaluation [`Policy`] (mean action).
pub fn load_policy(path: &Path) -> Result<NetPolicy, TrainError> {
    let (weights, json) = policy_paths(path);
    let bad = |p: &Path, message: String| TrainError::checkpoint(p, message);
    if !weights.exists() {
        return Err(bad(
            &weights,
            "no such policy file (give a run directory holding policy.safetensors, or the file)"
                .into(),
        ));
    }
    let text = std::fs::read_to_string(&json)
        .map_err(|e| bad(&json, format!("cannot read the policy description: {e}")))?;
    let file: PolicyFile =
        serde_json::from_str(&text).map_err(|e| bad(&json, format!("not a policy.json: {e}")))?;
    if file.format != POLICY_FORMAT || file.format_version != 1 {
        return Err(bad(
            &json,
            format!(
                "format `{}` v{} is not {POLICY_FORMAT} v1",
                file.format, file.format_version
            ),
        ));
    }
    let mut vs = VarStore::new(Device::Cpu);
    // Building the network draws its (then overwritten) initial weights from libtorch's
    // process-wide generator: hold it, or a policy loaded for an evaluation shifts the dropout
    // masks of a BC run training on another thread (`ocirl reproduce` runs both at once).
    let net = {
        let _generator = crate::train::torch_generator();
        ActorCritic::new(&vs.root(), file.obs_shape, &file.net)?
    };
    load_weights(&mut vs, &weights)?;
    let name = match path.file_name() {
        Some(n) if path.is_dir() => n.to_string_lossy().into_owned(),
        _ => weights.display().to_string(),
    };
    Ok(NetPolicy {
        name: format!("{} ({})", name, file.algo),
        file,
        _vs: vs,
        net,
    })
}

impl NetPolicy {
    /// The policy's description.
    pub fn file(&self) -> &PolicyFile {
        &self.file
    }

    /// The network.
    pub fn net(&self) -> &ActorCritic {
        &self.net
    }

    /// Refuses an env the policy cannot drive: another observation layout, raster, vehicle or
    /// control period (another reward is fine: the policy drives, and [`NetPolicy`]'s
    /// evaluation notes it).
    pub fn check_env(&self, env: &Env) -> Result<(), PolicyError> {
        check_spec(&self.file.env_spec, env)
    }
}

/// Compares a policy's spec with an env's: what decides how it acts (the observation layout,
/// the raster, the vehicle, how long each action is held) must be the same, and the error
/// lists every difference. The reward does not change how a policy acts, so a policy trained
/// under another reward drives (its returns are then in the env's reward: [`spec_notes`]
/// says so).
pub(crate) fn check_spec(trained: &EnvSpec, env: &Env) -> Result<(), PolicyError> {
    let here = env_spec(env);
    let sentence = |d: SpecDiff<'_>| match d {
        SpecDiff::ObsVersion(..) | SpecDiff::ObsFields(..) => Some(format!(
            "observation layout: trained on v{} with {} values, this env has v{} with {}",
            trained.obs_layout.version,
            trained.obs_layout.dim(),
            here.obs_layout.version,
            here.obs_layout.dim()
        )),
        // How the policy acts does not depend on the reward.
        SpecDiff::RewardKind(..) | SpecDiff::RewardTerms(..) => None,
        SpecDiff::Raster(a, b) => Some(format!("raster: trained on {a:?}, this env has {b:?}")),
        SpecDiff::Vehicle(a, b) => Some(format!("vehicle: trained on `{a}`, this env uses `{b}`")),
        SpecDiff::ControlDt(a, b) => Some(format!(
            "control period: trained acting every {a} s, this env steps {b} s (set world.control_dt = {a})"
        )),
    };
    let diffs: Vec<String> = trained
        .diffs(&here)
        .into_iter()
        .filter_map(sentence)
        .collect();
    if diffs.is_empty() {
        return Ok(());
    }
    Err(PolicyError::Config(format!(
        "the policy does not fit this environment: {}",
        diffs.join("; ")
    )))
}

/// What a report of a policy trained under `trained` should say about `env`: a different
/// reward (kind or parameters).
pub(crate) fn spec_notes(trained: &EnvSpec, env: &Env) -> Vec<String> {
    let here = env_spec(env);
    if trained.reward == here.reward {
        return Vec::new();
    }
    let show = |r: &crate::dataset::RewardSpec| format!("`{}`", r.kind);
    vec![format!(
        "trained with reward {}, evaluated with {}: returns are in the evaluation's reward",
        show(&trained.reward),
        show(&here.reward)
    )]
}

/// The mean action of `net` for one observation.
pub(crate) fn mean_action(net: &ActorCritic, obs: &Obs) -> Result<Action, PolicyError> {
    let mut row = Vec::with_capacity(obs.vector.len() + obs.raster.as_ref().map_or(0, Vec::len));
    flat_obs_row(&obs.vector, obs.raster.as_deref(), &mut row);
    let x = Tensor::from_slice(&row).reshape([1, row.len() as i64]);
    // The deterministic path draws nothing from the generator.
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let out = net.act(&x, true, &mut rng)?;
    let a = out.env_action_rows()?[0];
    Ok(Action::new(a[0], a[1]))
}

impl Policy for NetPolicy {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn reset(&mut self, env: &Env) -> Result<(), PolicyError> {
        self.check_env(env)
    }

    fn act(&mut self, obs: &Obs, _env: &Env) -> Result<Action, PolicyError> {
        mean_action(&self.net, obs)
    }

    fn notes(&self, env: &Env) -> Vec<String> {
        spec_notes(&self.file.env_spec, env)
    }
}

/// A borrowed network as a [`Policy`], for the periodic evaluations of a run.
pub(crate) struct BorrowedPolicy<'a> {
    pub net: &'a ActorCritic,
    pub spec: &'a EnvSpec,
}

impl Policy for BorrowedPolicy<'_> {
    fn name(&self) -> String {
        "training".into()
    }

    fn reset(&mut self, env: &Env) -> Result<(), PolicyError> {
        check_spec(self.spec, env)
    }

    fn act(&mut self, obs: &Obs, _env: &Env) -> Result<Action, PolicyError> {
        mean_action(self.net, obs)
    }
}
