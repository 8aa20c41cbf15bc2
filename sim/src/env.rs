//! [`Env`]: one driving environment with a Gymnasium-like contract.
//!
//! `Env::reset(seed)` samples a route (or a fixed-duration drive) in the town with that seed,
//! spawns the car at its start and returns the first observation; `Env::step(action)`
//! advances one control step (20 Hz by default) and returns [`Step`] `{ obs, reward,
//! terminated, truncated, info }`.
//!
//! - `terminated`: the MDP ended — a blocking collision, off the drivable area longer than the
//!   grace period, driving backwards, leaving the route, or the goal reached.
//! - `truncated`: something outside the MDP stopped the episode — the time limit (in duration
//!   mode, the fixed duration). Bootstrap from the final observation of a truncated episode.
//! - `info` holds diagnostics — every reward term, every measurement, the contacts, success
//!   and why the episode ended — never agent inputs.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use ocirl_towns::{Route, Town, Vec2};
use ocirl_vehicles::{Vehicle, VehicleSpec};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::obs::{SCALARS, write_scalars};
use crate::raster::{RasterConfig, RasterRenderer, TownRaster};
use crate::sensors::{RayScene, RaySensor};
use crate::world::{ContactReport, Pose2, PropBox, StaticScene, StaticWorld, World};
use crate::{
    Action, EnvConfig, EpisodeConfig, EpisodeKind, Measurements, ObsField, RewardConfig,
    RewardTerms, SimError, obs_dim, obs_layout, reward, reward::EpisodeStatus,
};

/// Yaw added to every start pose, rad: exactly axis-aligned poses make ray casts much slower
/// (measured in `sim/README.md`, "Episodes"), and grid towns start many routes axis-aligned.
pub const START_YAW_TILT: f64 = 1.3e-3;

/// Why an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// A blocking collision (terminated).
    Collision,
    /// Off the drivable area longer than the grace period (terminated).
    OffRoad,
    /// Heading more than 90° against the route (terminated).
    Backwards,
    /// Farther from the route than `max_route_deviation` (terminated).
    LeftRoute,
    /// The route's goal reached (terminated; success).
    GoalReached,
    /// The time limit (truncated; in duration mode this is the end of the duration and a
    /// success).
    TimeLimit,
    /// Duration mode only: the car reached the end of the route sampled for the drive before
    /// the duration was up (it drove faster than the route was sized for). The route's end is
    /// an artefact of the simulator, not of the task, so this is a truncation (learners
    /// bootstrap from it) and, with no blocking collision, a success.
    RouteExhausted,
}

impl EndReason {
    /// Whether this end is a termination of the MDP (else a truncation).
    pub fn is_termination(self) -> bool {
        !matches!(self, EndReason::TimeLimit | EndReason::RouteExhausted)
    }

    /// Whether this end is a failure of the drive: a termination other than the goal (a
    /// blocking collision, off road, backwards, off the route). The time limit is not one
    /// (it is outside the MDP), though a route not finished in time is no success either.
    pub fn is_failure(self) -> bool {
        self.is_termination() && self != EndReason::GoalReached
    }

    /// Lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            EndReason::Collision => "collision",
            EndReason::OffRoad => "off_road",
            EndReason::Backwards => "backwards",
            EndReason::LeftRoute => "left_route",
            EndReason::GoalReached => "goal_reached",
            EndReason::TimeLimit => "time_limit",
            EndReason::RouteExhausted => "route_exhausted",
        }
    }
}

/// Diagnostics of one step (never agent inputs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Info {
    /// Every term of both rewards.
    pub terms: RewardTerms,
    /// Every measurement.
    pub measurements: Measurements,
    /// The chassis contacts of this step.
    pub contact: ContactReport,
    /// Contact impulse summed over the blocking window, N·s.
    pub window_impulse: f64,
    /// Whether this step's collision is blocking (it ends the episode).
    pub blocking_collision: bool,
    /// Why the episode ended, on its last step.
    pub end: Option<EndReason>,
    /// Paper §6.3: the route (or the duration) done without a blocking collision. Set on the
    /// last step.
    pub success: bool,
    /// Episode time after this step, s.
    pub time: f64,
    /// Steps in this episode so far.
    pub steps: u32,
    /// The seed of this episode's reset.
    pub seed: u64,
}

/// An observation: the flat vector and, when enabled, the raster (C × H × W, row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct Obs {
    /// The flat vector ([`crate::obs_layout`]).
    pub vector: Vec<f32>,
    /// The raster, if enabled.
    pub raster: Option<Vec<f32>>,
}

/// The result of [`Env::step`].
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The observation after the step (on the last step: the final observation).
    pub obs: Obs,
    /// The reward ([`RewardConfig::kind`]).
    pub reward: f64,
    /// The MDP ended (collision, off road, backwards, left the route, goal).
    pub terminated: bool,
    /// Stopped from outside the MDP (the time limit).
    pub truncated: bool,
    /// Diagnostics.
    pub info: Info,
}

/// The scalar results of [`Env::step_into`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    /// The reward.
    pub reward: f64,
    /// The MDP ended.
    pub terminated: bool,
    /// The time limit stopped it.
    pub truncated: bool,
}

/// The points of `route`'s path within `reach` metres of arc length `s` (see
/// [`Env::route_window`]).
fn route_window(route: &Route, s: f64, reach: f64) -> &[Vec2] {
    let path = route.path();
    let cum = path.cumulative();
    let i0 = cum.partition_point(|&x| x < s - reach).saturating_sub(1);
    let i1 = (cum.partition_point(|&x| x <= s + reach) + 1).min(cum.len());
    &path.points()[i0..i1]
}

/// One town's share of [`EnvAssets`]: the town, its physics template, ray meshes and raster.
#[derive(Debug)]
pub(crate) struct TownAssets {
    pub(crate) town: Arc<Town>,
    statics: Arc<StaticWorld>,
    rays: RayScene,
    map: Option<TownRaster>,
}

/// What an env is built on, shared (`Arc`) by every env of the same towns and config: the
/// towns (one, or a set such as `track:0..8`), the vehicle, and per town the physics
/// template, the ray meshes and the town raster.
///
/// **A set of towns** (CarRacing's "a new track every episode"): each reset drives the town
/// `seed mod K` of the K towns ([`EnvAssets::town_for`]). Training episode seeds are hashes
/// ([`crate::episode_seed`]), so training spreads evenly over the set; evaluation and
/// collection seeds count up, so their episode `i` drives town `(first + i) mod K` (with `T`
/// tasks taken in turn, choose `K` and `T` coprime to drive every task in every town).
#[derive(Debug)]
pub struct EnvAssets {
    pub(crate) towns: Vec<TownAssets>,
    vehicle: VehicleSpec,
    config: EnvConfig,
}

impl EnvAssets {
    /// Loads the town (or the set of towns, [`Town::set_from_spec`]) and the vehicle and
    /// builds the shared geometry for `config`.
    pub fn new(config: &EnvConfig) -> Result<Self, SimError> {
        config.validate()?;
        let towns = Town::set_from_spec(&config.town).map_err(|e| SimError::Town(e.to_string()))?;
        Self::with_towns(config, towns.into_iter().map(Arc::new).collect())
    }

    /// Like [`EnvAssets::new`] with a town already built (`config.town` is then only a label).
    pub fn with_town(config: &EnvConfig, town: Arc<Town>) -> Result<Self, SimError> {
        Self::with_towns(config, vec![town])
    }

    /// Like [`EnvAssets::new`] with the towns already built (`config.town` is then only a
    /// label).
    pub fn with_towns(config: &EnvConfig, towns: Vec<Arc<Town>>) -> Result<Self, SimError> {
        config.validate()?;
        if towns.is_empty() {
            return Err(SimError::Config("an env needs at least one town".into()));
        }
        let vehicle = VehicleSpec::from_spec(&config.vehicle)?;
        let towns = towns
            .into_iter()
            .map(|town| {
                let statics = Arc::new(StaticWorld::new(&static_scene(&town), &config.world)?);
                let rays = RayScene::from_town(&town);
                let map = config
                    .sensors
                    .raster
                    .as_ref()
                    .map(|r| TownRaster::new(&town, 0.5 * r.resolution, r.resolution));
                Ok(TownAssets {
                    town,
                    statics,
                    rays,
                    map,
                })
            })
            .collect::<Result<Vec<_>, SimError>>()?;
        Ok(Self {
            towns,
            vehicle,
            config: config.clone(),
        })
    }

    /// The town, or the first town of a set.
    pub fn town(&self) -> &Arc<Town> {
        &self.towns[0].town
    }

    /// Every town, in the order of the spec.
    pub fn towns(&self) -> impl ExactSizeIterator<Item = &Arc<Town>> + '_ {
        self.towns.iter().map(|t| &t.town)
    }

    /// The index (into [`EnvAssets::towns`]) of the town an episode reset with `seed`
    /// drives: `seed mod K`.
    pub fn town_for(&self, seed: u64) -> usize {
        (seed % self.towns.len() as u64) as usize
    }

    /// The vehicle.
    pub fn vehicle(&self) -> &VehicleSpec {
        &self.vehicle
    }

    /// The config they were built for.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }
}

/// The physics scene of a town: curbs along every road edge, every prop.
pub fn static_scene(town: &Town) -> StaticScene {
    StaticScene {
        curbs: town.road_edges().iter().map(|s| [s.a, s.b]).collect(),
        props: town
            .props()
            .iter()
            .map(|p| PropBox {
                center: p.center,
                half_extents: p.half_extents,
                yaw: p.yaw,
                height: p.height,
            })
            .collect(),
        bounds: town.bounds(),
    }
}

/// Time spent in each part of `step`, summed (see [`Env::set_step_timing`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StepTimes {
    /// Steps measured.
    pub steps: u64,
    /// Physics: the vehicle controller and the Rapier sub-steps.
    pub physics: Duration,
    /// Measurements: route projection, footprint fractions, commands, episode ends.
    pub measurements: Duration,
    /// Ray sensors.
    pub rays: Duration,
    /// The raster.
    pub raster: Duration,
    /// Reward and the observation vector.
    pub reward: Duration,
}

/// One driving environment (see the module docs). The fields that `Env::measure`
/// (`measure.rs`) reads and updates are `pub(crate)`.
pub struct Env {
    pub(crate) config: EnvConfig,
    pub(crate) assets: Arc<EnvAssets>,
    /// The index of this episode's town in the assets' towns.
    pub(crate) town_index: usize,
    pub(crate) world: World,
    renderer: Option<RasterRenderer>,
    lane_angles: Vec<f64>,
    obstacle_angles: Vec<f64>,
    /// Footprint sample points in the chassis frame.
    pub(crate) footprint: Vec<Vec2>,
    pub(crate) route: Route,
    /// The car's distance along the route at the last measurement, m.
    pub(crate) route_s: f64,
    pub(crate) time_limit: f64,
    /// The most steps this episode can last ([`Env::step_limit`]).
    step_limit: u32,
    started: bool,
    /// The physics diverged this episode ([`SimError::Diverged`]): only a reset continues.
    diverged: bool,
    pub(crate) ended: Option<EndReason>,
    /// Time spent off the drivable area so far, s.
    pub(crate) off_road_time: f64,
    /// Time spent in contact below 0.5 m/s so far, s.
    pub(crate) stuck_time: f64,
    /// The contact impulses of the last `window_len` steps (the blocking window).
    pub(crate) impulses: VecDeque<f64>,
    pub(crate) window_len: usize,
    pub(crate) info: Info,
    obs: Vec<f32>,
    raster: Vec<f32>,
    step_times: Option<StepTimes>,
}

impl std::fmt::Debug for Env {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Env")
            .field("town", &self.town().name())
            .field("vehicle", &self.assets.vehicle.name)
            .field("time", &self.info.time)
            .field("ended", &self.ended)
            .finish_non_exhaustive()
    }
}

impl Env {
    /// Builds an env: loads the town and vehicle and builds the physics and sensor geometry.
    /// Call [`Env::reset`] before the first step.
    pub fn new(config: EnvConfig) -> Result<Self, SimError> {
        let assets = Arc::new(EnvAssets::new(&config)?);
        Self::with_assets(assets)
    }

    /// An env on shared assets (cheap: no town or geometry is rebuilt).
    pub fn with_assets(assets: Arc<EnvAssets>) -> Result<Self, SimError> {
        let config = assets.config.clone();
        let spec = &assets.vehicle;
        let first = &assets.towns[0];
        let route = sample_route(&first.town, &config.episode, &config.reward, 0)?;
        let start = start_pose(&first.town, &route, &config.episode, 0);
        let world = World::from_static(first.statics.clone(), spec, start);
        let c = &spec.chassis;
        let box_cx = c.box_center[0];
        let (hl, hw) = (c.half_extents[0], c.half_extents[1]);
        let renderer = config
            .sensors
            .raster
            .as_ref()
            .map(|r| RasterRenderer::new(r, (box_cx, hl, hw)));
        let [na, nc] = config.sensors.footprint_samples;
        let mut footprint = Vec::with_capacity(na * nc);
        for i in 0..na {
            for j in 0..nc {
                let u = -1.0 + (2 * i + 1) as f64 / na as f64;
                let v = -1.0 + (2 * j + 1) as f64 / nc as f64;
                footprint.push([box_cx + u * hl, v * hw]);
            }
        }
        let window_len = (config.episode.blocking_window_s / config.world.control_dt)
            .ceil()
            .max(1.0) as usize;
        let raster_len = config.sensors.raster.as_ref().map_or(0, RasterConfig::len);
        Ok(Self {
            lane_angles: config.sensors.lane.angles(),
            obstacle_angles: config.sensors.obstacle.angles(),
            obs: vec![0.0; obs_dim(&config.sensors)],
            raster: vec![0.0; raster_len],
            config,
            town_index: 0,
            world,
            renderer,
            footprint,
            route,
            route_s: 0.0,
            time_limit: 0.0,
            step_limit: 0,
            started: false,
            diverged: false,
            ended: None,
            off_road_time: 0.0,
            stuck_time: 0.0,
            impulses: VecDeque::with_capacity(window_len),
            window_len,
            info: Info::default(),
            step_times: None,
            assets,
        })
    }

    /// Starts an episode: samples its route with `seed`, spawns the car at rest at the route's
    /// start and returns the first observation. The same seed gives the same episode.
    ///
    /// # Panics
    /// If the town cannot produce a route for this seed (the sampler tries 2000 starts, and
    /// [`Env::new`] checked that the town produces one for seed 0, so this takes a town with
    /// very few usable routes). [`Env::try_reset`] returns that failure as an error instead.
    pub fn reset(&mut self, seed: u64) -> Obs {
        self.reset_in_place(seed);
        self.obs()
    }

    /// [`Env::reset`] that returns an error, and changes nothing, when the town cannot
    /// produce a route for `seed`.
    pub fn try_reset(&mut self, seed: u64) -> Result<Obs, SimError> {
        self.try_reset_in_place(seed)?;
        Ok(self.obs())
    }

    /// [`Env::reset`] without building an [`Obs`]: the observation stays in the env
    /// ([`Env::obs_vector`], [`Env::raster`]).
    ///
    /// # Panics
    /// As [`Env::reset`]; [`Env::try_reset_in_place`] returns the error instead.
    pub fn reset_in_place(&mut self, seed: u64) {
        if let Err(err) = self.try_reset_in_place(seed) {
            panic!("{err}");
        }
    }

    /// [`Env::reset_in_place`] that returns an error, and changes nothing, when the town
    /// cannot produce a route for `seed`.
    pub fn try_reset_in_place(&mut self, seed: u64) -> Result<(), SimError> {
        let e = &self.config.episode;
        let k = self.assets.town_for(seed);
        let here = &self.assets.towns[k];
        let route = sample_route(&here.town, e, &self.config.reward, seed)?;
        let start = start_pose(&here.town, &route, e, seed);
        self.time_limit = match (e.time_limit_s, e.kind) {
            (Some(t), _) => t,
            (None, EpisodeKind::Duration) => e.duration_s,
            (None, EpisodeKind::Route | EpisodeKind::Lap) => {
                route.length() / (e.time_limit_speed_kmh / 3.6) + 10.0
            }
        };
        self.step_limit = step_limit(self.time_limit, self.config.world.control_dt);
        self.route = route;
        if k == self.town_index {
            self.world.reset(start);
        } else {
            self.world.reset_in(here.statics.clone(), start);
            self.town_index = k;
        }
        // Hinted at s = 0: a route that later passes near its start must not snap there.
        self.route_s = self.route.project([start.x, start.y], Some(0.0)).s;
        self.started = true;
        self.diverged = false;
        self.ended = None;
        self.off_road_time = 0.0;
        self.stuck_time = 0.0;
        self.impulses.clear();
        self.info = Info {
            seed,
            ..Info::default()
        };
        self.check_diverged()?;
        self.measure(ContactReport::default(), Action::default(), 0.0);
        self.info.terms = self.reward_terms();
        self.write_obs();
        Ok(())
    }

    /// Every reward term for the last measurements and episode end.
    fn reward_terms(&self) -> RewardTerms {
        let episode = EpisodeStatus {
            failed: self.info.end.is_some_and(EndReason::is_failure),
            step_limit: self.step_limit,
        };
        reward(&self.info.measurements, &episode, &self.config.reward)
    }

    /// [`SimError::Diverged`] if the physics state has blown up; the episode then needs a
    /// reset (stepping it again is an error).
    fn check_diverged(&mut self) -> Result<(), SimError> {
        match self.world.divergence() {
            None => Ok(()),
            Some((quantity, value)) => {
                self.diverged = true;
                Err(SimError::Diverged {
                    step: self.info.steps,
                    body: "chassis",
                    quantity,
                    value,
                })
            }
        }
    }

    /// Advances one control step with `action` (clipped to [-1, 1]²). A NaN or infinite
    /// action, a step before the first reset or after the episode ended is an error, and
    /// changes nothing.
    pub fn step(&mut self, action: Action) -> Result<Step, SimError> {
        let out = self.step_in_place(action)?;
        Ok(Step {
            obs: self.obs(),
            reward: out.reward,
            terminated: out.terminated,
            truncated: out.truncated,
            info: self.info,
        })
    }

    /// [`Env::step`] that writes the observation into `obs` (`obs_dim` long) and, when the
    /// raster is enabled, `raster` (its length; ignored when the raster is disabled), without
    /// allocating. The info is [`Env::info`]. A buffer of the wrong length is an error and
    /// nothing is stepped.
    pub fn step_into(
        &mut self,
        action: Action,
        obs: &mut [f32],
        raster: &mut [f32],
    ) -> Result<StepOutcome, SimError> {
        if obs.len() != self.obs.len() {
            return Err(SimError::BufferLength {
                buffer: "obs",
                got: obs.len(),
                expected: self.obs.len(),
            });
        }
        if !self.raster.is_empty() && raster.len() != self.raster.len() {
            return Err(SimError::BufferLength {
                buffer: "raster",
                got: raster.len(),
                expected: self.raster.len(),
            });
        }
        let out = self.step_in_place(action)?;
        obs.copy_from_slice(&self.obs);
        if !self.raster.is_empty() {
            raster.copy_from_slice(&self.raster);
        }
        Ok(out)
    }

    /// [`Env::step`] that leaves the observation in the env.
    pub fn step_in_place(&mut self, action: Action) -> Result<StepOutcome, SimError> {
        let a = action.validated()?;
        if !self.started {
            return Err(SimError::NotReset);
        }
        if let Some(end) = self.ended {
            return Err(SimError::EpisodeOver(end.name().to_owned()));
        }
        if self.diverged {
            return Err(SimError::EpisodeOver("the simulation diverged".to_owned()));
        }
        let t0 = self.step_times.map(|_| Instant::now());
        let contact = self
            .world
            .step(f64::from(a.steer), f64::from(a.throttle_brake));
        let t1 = self.step_times.map(|_| Instant::now());
        let dt = self.config.world.control_dt;
        self.info.steps += 1;
        self.check_diverged()?;
        self.info.time = f64::from(self.info.steps) * dt;
        self.measure(contact, a, dt);
        let t2 = self.step_times.map(|_| Instant::now());
        self.info.terms = self.reward_terms();
        let t3 = self.step_times.map(|_| Instant::now());
        let (rays, raster) = self.write_obs();
        if let (Some(p), Some(t0), Some(t1), Some(t2), Some(t3)) =
            (self.step_times.as_mut(), t0, t1, t2, t3)
        {
            p.steps += 1;
            p.physics += t1 - t0;
            p.measurements += t2 - t1;
            p.reward += t3 - t2;
            p.rays += rays;
            p.raster += raster;
        }
        let end = self.ended;
        Ok(StepOutcome {
            reward: self.info.terms.total,
            terminated: end.is_some_and(EndReason::is_termination),
            truncated: end.is_some_and(|e| !e.is_termination()),
        })
    }

    /// Fills the observation vector and raster; returns the time spent on rays and raster
    /// when step timing is on.
    fn write_obs(&mut self) -> (Duration, Duration) {
        let t0 = self.step_times.map(|_| Instant::now());
        let pose = self.world.pose();
        let origin = [pose.x, pose.y];
        let sensors = &self.config.sensors;
        let (nl, no) = (sensors.lane.count, sensors.obstacle.count);
        let rays = &self.assets.towns[self.town_index].rays;
        rays.cast(
            RaySensor::Lane,
            origin,
            pose.yaw,
            &sensors.lane,
            &self.lane_angles,
            &mut self.obs[..nl],
        );
        rays.cast(
            RaySensor::Obstacle,
            origin,
            pose.yaw,
            &sensors.obstacle,
            &self.obstacle_angles,
            &mut self.obs[nl..nl + no],
        );
        let t1 = self.step_times.map(|_| Instant::now());
        let steer_angle = self.world.vehicle().steering_angle() / self.assets.vehicle.max_steer;
        write_scalars(
            &self.info.measurements,
            steer_angle,
            &mut self.obs[nl + no..nl + no + SCALARS],
        );
        let t2 = self.step_times.map(|_| Instant::now());
        let map = &self.assets.towns[self.town_index].map;
        if let (Some(renderer), Some(map)) = (&self.renderer, map) {
            let r = sensors
                .raster
                .as_ref()
                .expect("renderer implies raster config");
            let reach = r.size as f64 * r.resolution * 1.5;
            let route = route_window(&self.route, self.route_s, reach);
            let width = 2.0 * self.info.measurements.half_lane_width;
            renderer.render(
                map,
                (pose.x, pose.y, pose.yaw),
                route,
                width,
                &mut self.raster,
            );
        }
        let t3 = self.step_times.map(|_| Instant::now());
        match (t0, t1, t2, t3) {
            (Some(t0), Some(t1), Some(t2), Some(t3)) => (t1 - t0, t3 - t2),
            _ => (Duration::ZERO, Duration::ZERO),
        }
    }

    /// The route's path points within `reach` metres of the car along the route (ahead and
    /// behind), with one point beyond each end: what a bird's-eye view of that reach draws.
    pub(crate) fn route_window(&self, reach: f64) -> &[Vec2] {
        route_window(&self.route, self.route_s, reach)
    }

    /// The current observation, copied.
    pub fn obs(&self) -> Obs {
        Obs {
            vector: self.obs.clone(),
            raster: self.renderer.as_ref().map(|_| self.raster.clone()),
        }
    }

    /// The current observation vector.
    pub fn obs_vector(&self) -> &[f32] {
        &self.obs
    }

    /// The current raster (empty when disabled).
    pub fn raster(&self) -> &[f32] {
        &self.raster
    }

    /// Shape of the raster, `[channels, height, width]`, when enabled.
    pub fn raster_shape(&self) -> Option<[usize; 3]> {
        self.config
            .sensors
            .raster
            .as_ref()
            .map(|r| [r.channels.len(), r.size, r.size])
    }

    /// Length of the observation vector.
    pub fn obs_dim(&self) -> usize {
        self.obs.len()
    }

    /// The observation vector's layout.
    pub fn obs_layout(&self) -> Vec<ObsField> {
        obs_layout(&self.config.sensors)
    }

    /// The last step's (or the reset's) diagnostics.
    pub fn info(&self) -> &Info {
        &self.info
    }

    /// The last measurements.
    pub fn measurements(&self) -> &Measurements {
        &self.info.measurements
    }

    /// The config.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// The shared assets (town, vehicle, geometry).
    pub fn assets(&self) -> &Arc<EnvAssets> {
        &self.assets
    }

    /// The town of the current episode (of a set of towns: the one this episode drives).
    pub fn town(&self) -> &Town {
        &self.assets.towns[self.town_index].town
    }

    /// The vehicle's spec.
    pub fn vehicle_spec(&self) -> &VehicleSpec {
        &self.assets.vehicle
    }

    /// The current episode's route.
    pub fn route(&self) -> &Route {
        &self.route
    }

    /// Mutable access to the physics world, for tests that need a state no action reaches
    /// (a diverged one). Changing it mid-episode breaks the episode's measurements.
    #[doc(hidden)]
    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    /// The physics world, read only (the car's pose, velocity, wheels, contacts).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The car's pose on the ground plane.
    pub fn pose(&self) -> Pose2 {
        self.world.pose()
    }

    /// The car's yaw, rad.
    pub fn yaw(&self) -> f64 {
        self.world.pose().yaw
    }

    /// The car's world velocity (x, y, z), m/s.
    pub fn velocity(&self) -> [f64; 3] {
        self.world.velocity()
    }

    /// Yaw rate, rad/s.
    pub fn yaw_rate(&self) -> f64 {
        self.world.yaw_rate()
    }

    /// Forward speed, m/s.
    pub fn speed(&self) -> f64 {
        self.world.forward_speed()
    }

    /// The car's current wheel steering angle, rad.
    pub fn steering_angle(&self) -> f64 {
        self.world.vehicle().steering_angle()
    }

    /// Control period, s.
    pub fn control_dt(&self) -> f64 {
        self.config.world.control_dt
    }

    /// The episode's time limit, s.
    pub fn time_limit(&self) -> f64 {
        self.time_limit
    }

    /// The most steps the episode can last: the time limit over the control period, rounded
    /// up (the step on which the time limit ends it). The ranked reward's failure cost is
    /// counted in it.
    pub fn step_limit(&self) -> u32 {
        self.step_limit
    }

    /// Why the current episode ended, if it did.
    pub fn ended(&self) -> Option<EndReason> {
        self.ended
    }

    /// Turns per-part timing of `step` on or off (off by default; on costs a few clock reads
    /// per step). Turning it on resets the totals.
    pub fn set_step_timing(&mut self, on: bool) {
        self.step_times = on.then(StepTimes::default);
    }

    /// The timing totals since step timing was turned on.
    pub fn step_times(&self) -> Option<StepTimes> {
        self.step_times
    }

    /// The vehicle (read only).
    pub fn vehicle(&self) -> &Vehicle {
        self.world.vehicle()
    }
}

impl Env {
    /// Test access to the config, to make resets fail after construction.
    #[cfg(test)]
    pub(crate) fn config_mut(&mut self) -> &mut EnvConfig {
        &mut self.config
    }
}

/// The step on which an episode with `time_limit` ends at the latest: the first `n` with
/// `n · dt` at the limit, computed as the episode's own end test is (`Env::measure`), so no
/// episode has more steps. At least 1.
fn step_limit(time_limit: f64, dt: f64) -> u32 {
    let reached = |n: u32| f64::from(n) * dt >= time_limit - 1e-9;
    let mut n = ((time_limit - 1e-9) / dt)
        .ceil()
        .clamp(1.0, f64::from(u32::MAX)) as u32;
    while n > 1 && reached(n - 1) {
        n -= 1;
    }
    while !reached(n) {
        n += 1;
    }
    n
}

/// Samples the episode's route for `seed`.
fn sample_route(
    town: &Town,
    e: &EpisodeConfig,
    reward: &RewardConfig,
    seed: u64,
) -> Result<Route, SimError> {
    let min_length = match e.kind {
        EpisodeKind::Lap => {
            if !town.is_circuit() {
                return Err(SimError::Town(format!(
                    "episode.kind = \"lap\" needs a race track (track:N or a layout with a \
                     [track]); town `{}` is not one",
                    town.name()
                )));
            }
            let mut rng = ChaCha8Rng::seed_from_u64(crate::seed::lap_start(seed));
            let lap = town.lanes()[0].length();
            return Ok(town.lap(rng.random_range(0.0..lap)));
        }
        EpisodeKind::Route => e.min_route_length,
        EpisodeKind::Duration => e
            .min_route_length
            .max(reward.carla.speed_cap_kmh / 3.6 * e.duration_s * 1.2),
    };
    town.sample_route(e.route_kind, min_length, seed)
        .map_err(|err| SimError::Town(format!("reset with seed {seed}: {err}")))
}

/// The start pose of a route: its start point on the lane centreline, along the lane, with
/// the seeded start noise and [`START_YAW_TILT`].
fn start_pose(town: &Town, route: &Route, e: &EpisodeConfig, seed: u64) -> Pose2 {
    let lane = town.lane(route.start.lane);
    let p = lane.centerline.point_at(route.start.s);
    let heading = lane.centerline.heading_at(route.start.s);
    let mut rng = ChaCha8Rng::seed_from_u64(crate::seed::start_noise(seed));
    let lateral = if e.start_lateral_noise > 0.0 {
        rng.random_range(-e.start_lateral_noise..=e.start_lateral_noise)
    } else {
        0.0
    };
    let dyaw = if e.start_yaw_noise > 0.0 {
        rng.random_range(-e.start_yaw_noise..=e.start_yaw_noise)
    } else {
        0.0
    };
    let (s, c) = heading.sin_cos();
    Pose2 {
        x: p[0] - s * lateral,
        y: p[1] + c * lateral,
        yaw: heading + dyaw + START_YAW_TILT,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An env whose episode config asks for a route longer than the town holds, installed
    /// after construction (which checks seed 0 with a sane config).
    fn env_without_routes() -> Env {
        let mut env = Env::new(EnvConfig {
            town: "town2".into(),
            ..EnvConfig::default()
        })
        .unwrap();
        env.reset(3);
        env.config_mut().episode.min_route_length = 1.0e6;
        env
    }

    #[test]
    fn try_reset_reports_a_seed_without_route_and_changes_nothing() {
        let mut env = env_without_routes();
        let before = (env.info, env.route.length(), env.obs.clone());
        let err = env.try_reset(42).unwrap_err();
        assert!(matches!(err, SimError::Town(_)), "{err:?}");
        let text = err.to_string();
        assert!(
            text.contains("seed 42") && text.contains("no route"),
            "{text}"
        );
        assert!(env.try_reset_in_place(43).is_err());
        assert_eq!(before, (env.info, env.route.length(), env.obs.clone()));
    }

    #[test]
    #[should_panic(expected = "reset with seed 42")]
    fn reset_panics_with_the_error() {
        env_without_routes().reset(42);
    }
}
