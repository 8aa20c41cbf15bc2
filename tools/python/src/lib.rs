//! `ocirl._ocirl`: the native half of the Python package. A thin layer over `ocirl-sim`'s
//! [`Env`] and [`VecEnv`] (and the autopilot, which lives in the simulator): the Rust types stay
//! the one implementation, the Python package (`tools/python/python/ocirl`) puts Gymnasium's
//! contract on top.
//!
//! What crosses the boundary, and how:
//! - Observations leave as numpy arrays, one copy of the contiguous Rust buffer per call (never
//!   one per env), so they stay valid after the next step, as Gymnasium users expect.
//! - The GIL is released while the simulator steps or resets (`Python::detach`), so other Python
//!   threads (a learner, Ray's workers) run meanwhile and a vector env steps on all its threads.
//! - Every simulator error becomes `ocirl.OcirlError` (a `ValueError`) carrying the Rust
//!   message unchanged; nothing the caller passes can crash the interpreter.

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use ocirl_sim::reward::RewardTerms;
use ocirl_sim::{
    Action, Autopilot, AutopilotConfig, Env, EnvAssets, EnvConfig, Info, RasterConfig, SimError,
    TopDown, VecEnv, obs_layout,
};
use ocirl_towns::Command;
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::sync::Arc;

create_exception!(
    ocirl,
    OcirlError,
    PyValueError,
    "A bad argument or a failed simulator call; the message is the Rust API's."
);

/// What a reset returns: the observation vector(s), the raster(s) or None, the info.
type Reset<'py> = (Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyDict>);
/// What `Sim.step` returns: vector, raster or None, reward, terminated, truncated, info.
type SingleStep<'py> = (
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    f64,
    bool,
    bool,
    Bound<'py, PyDict>,
);
/// What `SimVec.step` returns: vectors, rasters or None, rewards, terminated, truncated, info,
/// final vectors and final rasters (None unless an env ended).
type VectorStep<'py> = (
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyDict>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
);

fn err(e: impl std::fmt::Display) -> PyErr {
    OcirlError::new_err(e.to_string())
}

/// The measurements that are numbers, by name (the rest are flags and the command).
fn measurement_values(info: &Info) -> [(&'static str, f64); 15] {
    let m = &info.measurements;
    [
        ("speed", m.speed),
        ("lateral_speed", m.lateral_speed),
        ("yaw_rate", m.yaw_rate),
        ("heading_error", m.heading_error),
        ("lateral_offset", m.lateral_offset),
        ("half_lane_width", m.half_lane_width),
        ("other_lane_fraction", m.other_lane_fraction),
        ("off_road_fraction", m.off_road_fraction),
        ("collision_impulse", m.collision_impulse),
        ("steer", m.steer),
        ("throttle_brake", m.throttle_brake),
        ("route_s", m.route_s),
        ("route_progress", m.route_progress),
        ("distance_to_goal", m.distance_to_goal),
        ("command_distance", m.command_distance),
    ]
}

/// The measurements that are flags, by name.
fn measurement_flags(info: &Info) -> [(&'static str, bool); 3] {
    let m = &info.measurements;
    [
        ("collision", m.collision),
        ("off_track", m.off_track),
        ("backwards", m.backwards),
    ]
}

fn command_name(c: Command) -> &'static str {
    match c {
        Command::FollowLane => "follow_lane",
        Command::Left => "left",
        Command::Straight => "straight",
        Command::Right => "right",
    }
}

/// One env's info as a dict: `reward_terms` and `measurements` (nested dicts), then the
/// episode's state (`end` is None until the last step).
fn info_dict<'py>(py: Python<'py>, info: &Info) -> PyResult<Bound<'py, PyDict>> {
    let terms = PyDict::new(py);
    for (name, v) in RewardTerms::NAMES.iter().zip(info.terms.values()) {
        terms.set_item(name, v)?;
    }
    let m = PyDict::new(py);
    for (name, v) in measurement_values(info) {
        m.set_item(name, v)?;
    }
    for (name, v) in measurement_flags(info) {
        m.set_item(name, v)?;
    }
    m.set_item("command", command_name(info.measurements.command))?;
    let d = PyDict::new(py);
    d.set_item("reward_terms", terms)?;
    d.set_item("measurements", m)?;
    d.set_item("contact_impulse", info.contact.impulse)?;
    d.set_item("window_impulse", info.window_impulse)?;
    d.set_item("blocking_collision", info.blocking_collision)?;
    d.set_item("end", info.end.map(|e| e.name()))?;
    d.set_item("success", info.success)?;
    d.set_item("time", info.time)?;
    d.set_item("steps", info.steps)?;
    d.set_item("seed", info.seed)?;
    Ok(d)
}

/// `n` envs' infos as a Gymnasium vector info: the same keys as [`info_dict`], each an array over
/// the envs with its `_key` mask (all true: every env reports every key every step); `end` is a
/// list (None where the episode goes on), which the Python side turns into an object array.
fn vector_info_dict<'py>(py: Python<'py>, infos: &[Info]) -> PyResult<Bound<'py, PyDict>> {
    let n = infos.len();
    let mask = || PyArray1::from_vec(py, vec![true; n]);
    let floats = |f: &dyn Fn(&Info) -> f64| {
        PyArray1::from_vec(py, infos.iter().map(f).collect::<Vec<f64>>())
    };
    let flags = |f: &dyn Fn(&Info) -> bool| {
        PyArray1::from_vec(py, infos.iter().map(f).collect::<Vec<bool>>())
    };
    let put = |d: &Bound<'py, PyDict>, key: &str, v: Bound<'py, PyAny>| -> PyResult<()> {
        d.set_item(key, v)?;
        d.set_item(format!("_{key}"), mask())
    };
    let terms = PyDict::new(py);
    for (k, name) in RewardTerms::NAMES.iter().enumerate() {
        put(&terms, name, floats(&|i| i.terms.values()[k]).into_any())?;
    }
    let m = PyDict::new(py);
    for (k, (name, _)) in measurement_values(&Info::default()).iter().enumerate() {
        put(&m, name, floats(&|i| measurement_values(i)[k].1).into_any())?;
    }
    for (k, (name, _)) in measurement_flags(&Info::default()).iter().enumerate() {
        put(&m, name, flags(&|i| measurement_flags(i)[k].1).into_any())?;
    }
    let commands: Vec<&str> = infos
        .iter()
        .map(|i| command_name(i.measurements.command))
        .collect();
    put(&m, "command", PyList::new(py, commands)?.into_any())?;
    let d = PyDict::new(py);
    put(&d, "reward_terms", terms.into_any())?;
    put(&d, "measurements", m.into_any())?;
    put(
        &d,
        "contact_impulse",
        floats(&|i| i.contact.impulse).into_any(),
    )?;
    put(
        &d,
        "window_impulse",
        floats(&|i| i.window_impulse).into_any(),
    )?;
    put(
        &d,
        "blocking_collision",
        flags(&|i| i.blocking_collision).into_any(),
    )?;
    let ends: Vec<Option<&str>> = infos.iter().map(|i| i.end.map(|e| e.name())).collect();
    put(&d, "end", PyList::new(py, ends)?.into_any())?;
    put(&d, "success", flags(&|i| i.success).into_any())?;
    put(&d, "time", floats(&|i| i.time).into_any())?;
    let steps: Vec<u32> = infos.iter().map(|i| i.steps).collect();
    put(&d, "steps", PyArray1::from_vec(py, steps).into_any())?;
    let seeds: Vec<u64> = infos.iter().map(|i| i.seed).collect();
    put(&d, "seed", PyArray1::from_vec(py, seeds).into_any())?;
    Ok(d)
}

/// The env config from the Python arguments: a TOML text (named `file` in errors) or a JSON
/// object (a Python dict, serialised by the caller), then `town` / `vehicle` over it, and the
/// raster enabled (at its defaults) when the observation needs it.
fn build_config(
    toml_text: Option<&str>,
    file: Option<&str>,
    json: Option<&str>,
    town: Option<&str>,
    vehicle: Option<&str>,
    raster: bool,
) -> Result<EnvConfig, SimError> {
    let mut config = match (toml_text, json) {
        (Some(_), Some(_)) => {
            return Err(SimError::Config(
                "give the env config as TOML or as a dict, not both".into(),
            ));
        }
        (Some(text), None) => EnvConfig::from_toml_str(text, file.unwrap_or("config"))?,
        (None, Some(json)) => {
            serde_json::from_str::<EnvConfig>(json).map_err(|e| SimError::ConfigFile {
                file: file.unwrap_or("config dict").to_owned(),
                message: e.to_string(),
            })?
        }
        (None, None) => EnvConfig::default(),
    };
    if let Some(t) = town {
        config.town = t.to_owned();
    }
    if let Some(v) = vehicle {
        config.vehicle = v.to_owned();
    }
    if raster && config.sensors.raster.is_none() {
        config.sensors.raster = Some(RasterConfig::default());
    }
    config.validate()?;
    Ok(config)
}

/// The action from a numpy array of shape `(2,)`, checked as `Env::step` checks it.
fn single_action(a: &PyReadonlyArrayDyn<'_, f32>) -> PyResult<Action> {
    if a.ndim() != 1 {
        return Err(err(format!(
            "an action has shape (2,) [steer, throttle_brake], got shape {:?}",
            a.shape()
        )));
    }
    let s = a.as_slice().map_err(err)?;
    if s.len() != 2 {
        return Err(err(SimError::ActionLength(s.len())));
    }
    Action::new(s[0], s[1]).validated().map_err(err)
}

/// A top-down picture of `env` as a numpy array `(size, size, 3)` of `u8`; the view (the town
/// rasterised at its resolution) is built on first use and again when size or resolution change.
fn render_view<'py>(
    py: Python<'py>,
    view: &mut Option<TopDown>,
    env: &Env,
    size: usize,
    resolution: f64,
) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
    if view
        .as_ref()
        .is_none_or(|v| v.size() != size || v.resolution() != resolution)
    {
        *view = Some(
            py.detach(|| TopDown::new(env, size, resolution))
                .map_err(err)?,
        );
    }
    let mut rgb = vec![0u8; size * size * 3];
    view.as_mut().expect("just built").render(env, &mut rgb);
    PyArray1::from_vec(py, rgb).reshape(vec![size, size, 3])
}

fn raster_array<'py>(
    py: Python<'py>,
    data: &[f32],
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    PyArray1::from_slice(py, data).reshape(shape.to_vec())
}

/// Static facts of an env config for the Python side to build its spaces from.
fn describe<'py>(py: Python<'py>, config: &EnvConfig, env: &Env) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let fields = PyList::empty(py);
    for f in obs_layout(&config.sensors) {
        fields.append((f.name, f.offset, f.len, f.low, f.high, f.description))?;
    }
    d.set_item("obs_layout", fields)?;
    d.set_item("obs_dim", env.obs_dim())?;
    d.set_item("raster_shape", env.raster_shape())?;
    d.set_item("control_dt", env.control_dt())?;
    d.set_item("town", env.town().name())?;
    d.set_item("vehicle", &config.vehicle)?;
    d.set_item("reward_terms", RewardTerms::NAMES.to_vec())?;
    d.set_item("config_toml", config.to_toml())?;
    Ok(d)
}

/// One env (`ocirl.DriveEnv` wraps it).
#[pyclass(module = "ocirl._ocirl")]
struct Sim {
    env: Env,
    config: EnvConfig,
    autopilot: Autopilot,
    view: Option<TopDown>,
}

#[pymethods]
impl Sim {
    #[new]
    #[pyo3(signature = (*, toml=None, file=None, json=None, town=None, vehicle=None, raster=false))]
    fn new(
        py: Python<'_>,
        toml: Option<&str>,
        file: Option<&str>,
        json: Option<&str>,
        town: Option<&str>,
        vehicle: Option<&str>,
        raster: bool,
    ) -> PyResult<Self> {
        let config = build_config(toml, file, json, town, vehicle, raster).map_err(err)?;
        let c = config.clone();
        let env = py.detach(move || Env::new(c)).map_err(err)?;
        Ok(Self {
            env,
            config,
            autopilot: Autopilot::new(AutopilotConfig::default()).map_err(err)?,
            view: None,
        })
    }

    /// Static facts: observation layout, raster shape, control period, names.
    fn describe<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        describe(py, &self.config, &self.env)
    }

    /// Starts the episode with this episode seed; returns `(obs, raster or None, info)`.
    fn reset<'py>(&mut self, py: Python<'py>, episode_seed: u64) -> PyResult<Reset<'py>> {
        let env = &mut self.env;
        py.detach(|| env.try_reset_in_place(episode_seed))
            .map_err(err)?;
        self.autopilot.reset(&self.env);
        let (obs, raster) = self.observation(py)?;
        Ok((obs, raster, info_dict(py, self.env.info())?))
    }

    /// One step; returns `(obs, raster or None, reward, terminated, truncated, info)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArrayDyn<'py, f32>,
    ) -> PyResult<SingleStep<'py>> {
        let action = single_action(&action)?;
        let env = &mut self.env;
        let out = py.detach(|| env.step_in_place(action)).map_err(err)?;
        let (obs, raster) = self.observation(py)?;
        Ok((
            obs,
            raster,
            out.reward,
            out.terminated,
            out.truncated,
            info_dict(py, self.env.info())?,
        ))
    }

    /// The autopilot's noise-free action for the current state, `[steer, throttle_brake]`.
    /// The autopilot keeps its speed controller's state between calls: call it once per step.
    fn expert_action<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let out = self.autopilot.checked_control(&self.env).map_err(err)?;
        Ok(PyArray1::from_slice(
            py,
            &[out.expert.steer, out.expert.throttle_brake],
        ))
    }

    /// A top-down RGB picture, `(size, size, 3)` `u8`, the car pointing up.
    fn render<'py>(
        &mut self,
        py: Python<'py>,
        size: usize,
        resolution: f64,
    ) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        render_view(py, &mut self.view, &self.env, size, resolution)
    }
}

impl Sim {
    fn observation<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let obs = PyArray1::from_slice(py, self.env.obs_vector()).into_any();
        let raster = match self.env.raster_shape() {
            Some(shape) => raster_array(py, self.env.raster(), &shape)?.into_any(),
            None => py.None().into_bound(py),
        };
        Ok((obs, raster))
    }
}

/// N envs stepped together (`ocirl.DriveVectorEnv` wraps it).
#[pyclass(module = "ocirl._ocirl")]
struct SimVec {
    venv: VecEnv,
    config: EnvConfig,
    autopilots: Vec<Autopilot>,
    view: Option<TopDown>,
}

#[pymethods]
impl SimVec {
    #[new]
    #[pyo3(signature = (num_envs, *, threads=0, toml=None, file=None, json=None, town=None, vehicle=None, raster=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        num_envs: usize,
        threads: usize,
        toml: Option<&str>,
        file: Option<&str>,
        json: Option<&str>,
        town: Option<&str>,
        vehicle: Option<&str>,
        raster: bool,
    ) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(err("num_envs must be at least 1"));
        }
        let config = build_config(toml, file, json, town, vehicle, raster).map_err(err)?;
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
        }
        .min(num_envs);
        let c = config.clone();
        let venv = py
            .detach(move || {
                let assets = Arc::new(EnvAssets::new(&c)?);
                VecEnv::with_assets(assets, num_envs, threads)
            })
            .map_err(err)?;
        let pilot = Autopilot::new(AutopilotConfig::default()).map_err(err)?;
        Ok(Self {
            venv,
            config,
            autopilots: vec![pilot; num_envs],
            view: None,
        })
    }

    /// Static facts, as `Sim.describe`, plus `num_envs` and `threads`.
    fn describe<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = describe(py, &self.config, &self.venv.envs()[0])?;
        d.set_item("num_envs", self.venv.num_envs())?;
        d.set_item("threads", self.venv.threads())?;
        Ok(d)
    }

    /// Resets every env (env `i` with `episode_seed(seed, i, 0)`); returns `(obs, raster or
    /// None, info)`.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Reset<'py>> {
        let venv = &mut self.venv;
        py.detach(|| venv.try_reset(seed).map(|_| ()))
            .map_err(err)?;
        for (pilot, env) in self.autopilots.iter_mut().zip(self.venv.envs()) {
            pilot.reset(env);
        }
        let (obs, raster) = self.rows(py, self.venv.obs(), self.venv.raster())?;
        Ok((obs, raster, vector_info_dict(py, self.venv.infos())?))
    }

    /// Steps every env with its row of `actions` `(num_envs, 2)`; returns `(obs, raster,
    /// rewards, terminated, truncated, info, final_obs, final_raster)`, the `final_*` arrays
    /// None unless an env ended (then their rows of the envs that did not end are stale).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArrayDyn<'py, f32>,
    ) -> PyResult<VectorStep<'py>> {
        let n = self.venv.num_envs();
        if actions.shape() != [n, 2] {
            return Err(err(format!(
                "actions have shape ({n}, 2) [steer, throttle_brake] per env, got shape {:?}",
                actions.shape()
            )));
        }
        let flat = actions.as_slice().map_err(err)?.to_vec();
        let venv = &mut self.venv;
        py.detach(|| venv.step(&flat)).map_err(err)?;
        let v = &self.venv;
        let (obs, raster) = self.rows(py, v.obs(), v.raster())?;
        let ended = v
            .terminated()
            .iter()
            .zip(v.truncated())
            .any(|(a, b)| *a || *b);
        let (final_obs, final_raster) = if ended {
            self.rows(py, v.final_obs(), v.final_raster())?
        } else {
            (py.None().into_bound(py), py.None().into_bound(py))
        };
        Ok((
            obs,
            raster,
            PyArray1::from_slice(py, v.rewards()),
            PyArray1::from_slice(py, v.terminated()),
            PyArray1::from_slice(py, v.truncated()),
            vector_info_dict(py, v.infos())?,
            final_obs,
            final_raster,
        ))
    }

    /// The autopilot's noise-free action for every env's current state, `(num_envs, 2)`. Each
    /// env has its own autopilot, which keeps its controller state: call it once per step.
    fn expert_actions<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let mut out = Vec::with_capacity(2 * self.autopilots.len());
        for (pilot, env) in self.autopilots.iter_mut().zip(self.venv.envs()) {
            let a = pilot.checked_control(env).map_err(err)?.expert;
            out.extend([a.steer, a.throttle_brake]);
        }
        PyArray1::from_vec(py, out).reshape(vec![self.autopilots.len(), 2])
    }

    /// A top-down RGB picture of env `index`, as `Sim.render`.
    fn render<'py>(
        &mut self,
        py: Python<'py>,
        index: usize,
        size: usize,
        resolution: f64,
    ) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        let env = self.venv.envs().get(index).ok_or_else(|| {
            err(format!(
                "render: env {index} does not exist (num_envs {})",
                self.venv.num_envs()
            ))
        })?;
        render_view(py, &mut self.view, env, size, resolution)
    }
}

impl SimVec {
    /// `(obs (n, D), raster (n, C, H, W) or None)` copied out of the VecEnv's buffers.
    fn rows<'py>(
        &self,
        py: Python<'py>,
        obs: &[f32],
        raster: &[f32],
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let n = self.venv.num_envs();
        let obs = PyArray1::from_slice(py, obs)
            .reshape(vec![n, self.venv.obs_dim()])?
            .into_any();
        let raster = match self.venv.envs()[0].raster_shape() {
            Some([c, h, w]) => raster_array(py, raster, &[n, c, h, w])?.into_any(),
            None => py.None().into_bound(py),
        };
        Ok((obs, raster))
    }
}

/// The reset seed of episode `episode` of env `env` in a vector env reset with `seed` (the
/// Rust `episode_seed`): the single env uses env 0's sequence, so it drives what a one-env
/// vector env drives.
#[pyfunction]
fn episode_seed(seed: u64, env: usize, episode: u64) -> u64 {
    ocirl_sim::episode_seed(seed, env, episode)
}

/// The built-in town names: the presets and CARLA's maps (`seed:N` and layout or OpenDRIVE
/// files work too).
#[pyfunction]
fn town_names() -> Vec<&'static str> {
    let mut names = ocirl_towns::presets::NAMES.to_vec();
    names.extend_from_slice(ocirl_towns::odr::CARLA_PRESETS);
    names
}

#[pymodule]
fn _ocirl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Sim>()?;
    m.add_class::<SimVec>()?;
    m.add_function(wrap_pyfunction!(episode_seed, m)?)?;
    m.add_function(wrap_pyfunction!(town_names, m)?)?;
    m.add("OcirlError", m.py().get_type::<OcirlError>())?;
    m.add("OBS_LAYOUT_VERSION", ocirl_sim::OBS_LAYOUT_VERSION)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
