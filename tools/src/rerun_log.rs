//! Rerun recordings of driven episodes: `--rerun FILE.rrd` (a file) and `--rerun-spawn` (a
//! live viewer) on `ocirl collect` and `ocirl eval` (and `ocirl train`, through
//! [`RerunArgs`]). [`RerunRecorder`] is an [`EpisodeObserver`], so the library's loops
//! ([`ocirl_agents::eval::evaluate_observed`], [`ocirl_agents::collect::collect_demos`]) drive
//! it without `ocirl-sim` or `ocirl-agents` ever depending on Rerun: only this crate compiles
//! the ~440 crates of the `rerun` SDK.
//!
//! # Viewing
//!
//! The files are written by the `rerun` crate 0.36.3; view them with the viewer of the same
//! version:
//!
//! ```text
//! pip install rerun-sdk==0.36.3
//! rerun FILE.rrd
//! ```
//!
//! (`rerun rrd verify FILE.rrd` checks a file, `rerun rrd stats FILE.rrd` lists its
//! entities.) `--rerun-spawn` starts that viewer itself, so `rerun` must be on `PATH`.
//!
//! # What is recorded
//!
//! World axes are the simulator's: x forward, y left, z up, metres (ROS REP 103).
//!
//! | entity | archetype | when |
//! |---|---|---|
//! | `town/<name>/surface/{lanes,junctions,sidewalks}`, `lane_lines`, `road_edges`, `junctions`, `props` | the town ([`crate::rerun_town`]) | static |
//! | `legend` | TextDocument: what the colours and series mean | static |
//! | `episodes/<label>/route` | LineStrips3D: the episode's route | episode start |
//! | `episodes/<label>/car` | Transform3D (full 3D chassis pose) + Boxes3D the chassis's size | every step |
//! | `episodes/<label>/car/camera_frame` | Points3D, invisible: what the 3D view's camera follows ([`CAMERA_FRAME`]) | episode start |
//! | `episodes/<label>/rays/{lane,obstacle}` | LineStrips3D: each ray to its hit or its range (lane green, obstacle red) | every step |
//! | `episodes/<label>/rays/{lane,obstacle}_hits` | Points3D: the hit points | every step |
//! | `episodes/<label>/action/{steer,throttle_brake}` | Scalars: the applied action | every step |
//! | `episodes/<label>/reward/total`, `reward/<term>` | Scalars: the reward and every term of both rewards | every step |
//! | `episodes/<label>/speed_kmh`, `route_progress_pct` | Scalars: km/h, % of the route | every step |
//! | `episodes/<label>/events` | TextLog: start, collision, lane invasion, off road, success, end reason, summary | when they happen |
//! | `episodes/<label>/raster` | Image (RGB) of the bird's-eye raster | every step, when the env renders one |
//! | `training/<series>/...` | Scalars: learning curves, `ocirl train` only ([`CurveLogger`]) | every logged row |
//! | `training/trust/{r_explorer,r_expert,difference,threshold}`, `training/trust_checks` | Scalars, TextLog: A2CfDoC's trust checks | each check |
//! | `episodes/trust_NNNN_{explorer,expert}_<label>/...` | both agents' drive of the same episode at check NNNN, as any episode | each check |
//!
//! Every plotted series has a static `SeriesLines` with its name (and unit) and colour. The
//! per-step geometry and scalars are buffered and sent as columns
//! ([`crate::rerun_columns`]), every 200 steps and at the episode's end. With the data goes
//! the default layout ([`crate::rerun_blueprint`]: a tab per episode, the 3D view following
//! the car, the plots and the event log beside it, `episode_time` as the timeline); a file
//! gets it when it is closed, a live viewer as each episode starts.
//!
//! `<label>` is the episode's label from the loop (`eval_0003_navigation`,
//! `collect_0003_navigation`, ...), so every episode has its own entity path (a label seen
//! twice gets `_2`, ...; [`RerunRecorder::set_group`] puts episodes under
//! `episodes/<group>/<label>`, for the periodic evaluations of a training run).
//!
//! **Timelines.** `sim_time`: simulated seconds since the recording began, episodes one after
//! another (episode k starts one control step after episode k-1 ended), so the episodes play
//! in turn; at each episode's end its car, rays, route and raster are cleared so only the
//! current car is on screen. `episode_time`: the episode's own clock, restarting at 0, for
//! laying episodes over each other. Rerun adds a wall-clock `log_time` on its own.
//!
//! # Closing
//!
//! A recording's footer is written only when the stream is closed; a file cut short is
//! rejected by `rerun rrd verify` ("Missing RRD footer"). So [`RerunRecorder::to_file`] writes
//! to a hidden temporary name beside the requested one (`.NAME.tmpPID`) and
//! [`RerunRecorder::finish`] closes the stream (footer written), syncs the file and renames it
//! into place. The CLI calls `finish` on its error paths too, so a run that fails midway
//! still leaves a complete recording of the episodes it drove. A recorder dropped without
//! `finish` (a panic) closes the stream and deletes the temporary file: nothing half-written
//! ever appears under the requested name (a process killed outright can leave the hidden
//! temporary file behind).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use ocirl_agents::eval::{EpisodeObserver, EpisodeRow};
use ocirl_sim::{Action, Env, RasterChannel, Step};
use ocirl_towns::Town;
use rerun::{RecordingStream, RecordingStreamBuilder};

use crate::rerun_blueprint::MAX_EPISODE_TABS;
use crate::rerun_columns::{EpisodeColumns, PoseRow};

/// The entity, under an episode's root, that the blueprint's 3D view tracks: four invisible
/// points 10 m ahead, behind and to each side of the car, moving with it. Rerun places a
/// camera that starts tracking an entity at 1.5 times the radius of the entity's bounding
/// sphere; tracking the car's own box (4.5 m) puts the eye inside the bonnet, so the camera
/// follows this frame instead and orbits the car at about 21 m.
pub const CAMERA_FRAME: &str = "car/camera_frame";

/// The points of [`CAMERA_FRAME`] in the car's frame, fully transparent.
fn camera_frame() -> rerun::Points3D {
    let r = 10.0;
    rerun::Points3D::new([[r, 0.0, 0.0], [-r, 0.0, 0.0], [0.0, r, 0.0], [0.0, -r, 0.0]])
        .with_radii([0.01])
        .with_colors([rerun::Color::from_unmultiplied_rgba(0, 0, 0, 0)])
}
/// The application id of every ocirl recording.
pub const APP_ID: &str = "ocirl";

/// Height of the drawn rays above the ground, m.
const RAY_Z: f32 = 0.5;
/// Height of the drawn route, m (above the town's lines).
const ROUTE_Z: f32 = crate::rerun_town::LINE_Z + 0.02;

/// The `--rerun` and `--rerun-spawn` flags, shared by every command that drives episodes
/// (`#[command(flatten)]`).
#[derive(Debug, Clone, Default, Args)]
pub struct RerunArgs {
    /// Record the episodes to this Rerun file (.rrd); view it with `rerun FILE.rrd`
    /// (`pip install rerun-sdk==0.36.3`).
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// Stream the episodes to a Rerun viewer it starts (`rerun` must be on PATH).
    #[arg(long, conflicts_with = "rerun")]
    pub rerun_spawn: bool,
}

impl RerunArgs {
    /// The recorder these flags ask for (`None` without either flag). `name` names the
    /// recording in the viewer ("ocirl eval town2").
    pub fn recorder(&self, name: &str) -> Result<Option<RerunRecorder>> {
        RerunRecorder::from_flags(self.rerun.as_deref(), self.rerun_spawn, name)
    }
}

/// Where a recording goes.
#[derive(Debug)]
enum Target {
    /// A file: written to `tmp`, renamed to `path` when closed.
    File { path: PathBuf, tmp: PathBuf },
    /// A viewer the recorder started.
    Spawn,
}

/// The current episode.
#[derive(Debug)]
struct EpisodeState {
    root: String,
    /// `sim_time` of the episode's start.
    offset: f64,
    prev_collision: bool,
    prev_other_lane: bool,
    prev_off_road: bool,
    last_time: f64,
    /// The env's control period, s.
    dt: f64,
    /// Whether the env renders a raster (so there is one to clear at the end).
    raster: bool,
    /// The steps not yet sent.
    columns: EpisodeColumns,
    /// Episode time of the current step.
    time: f64,
}

/// Records episodes into a Rerun stream (module docs). Log errors do not stop the run: the
/// first one is kept and returned by [`RerunRecorder::finish`].
pub struct RerunRecorder {
    rec: Option<RecordingStream>,
    target: Target,
    /// Towns already logged (by fingerprint) and their entity names.
    towns: Vec<(String, String)>,
    episode: Option<EpisodeState>,
    /// `sim_time` where the next episode starts.
    next_offset: f64,
    episodes: usize,
    /// Labels used so far and how often (a repeated label gets a `_2`, `_3`, ... suffix).
    labels: std::collections::HashMap<String, usize>,
    /// Entity group of the next episodes (`episodes/<group>/<label>`), see
    /// [`RerunRecorder::set_group`].
    group: Option<String>,
    /// The episodes the blueprint shows, in order.
    tabs: Vec<crate::rerun_blueprint::EpisodeTab>,
    /// Whether learning curves are logged ([`RerunRecorder::curves`]).
    training: bool,
    /// A2CfDoC's twin drives, one pair per trust check.
    twins: Vec<crate::rerun_blueprint::TwinTab>,
    error: Option<String>,
}

impl std::fmt::Debug for RerunRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RerunRecorder")
            .field("target", &self.target)
            .field("episodes", &self.episodes)
            .finish_non_exhaustive()
    }
}

/// The hidden temporary name a recording of `path` is written to.
fn temp_path(path: &Path) -> Result<PathBuf> {
    let name = path
        .file_name()
        .with_context(|| format!("`{}` is not a file path", path.display()))?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok(dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    )))
}

/// An entity-path-safe version of a name: ASCII letters, digits, `_` and `-`; anything else
/// becomes `_`.
pub(crate) fn slug(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() { "_".into() } else { s }
}

impl RerunRecorder {
    /// A recorder that writes `path` (module docs: a temporary name first, renamed by
    /// [`RerunRecorder::finish`]). `name` names the recording in the viewer.
    pub fn to_file(path: &Path, name: &str) -> Result<Self> {
        if path.is_dir() {
            bail!("--rerun {}: is a directory, not a file", path.display());
        }
        let tmp = temp_path(path)?;
        let rec = RecordingStreamBuilder::new(APP_ID)
            .recording_name(name)
            .save(&tmp)
            .with_context(|| format!("creating the Rerun recording {}", path.display()))?;
        Self::new(
            rec,
            Target::File {
                path: path.to_path_buf(),
                tmp,
            },
        )
    }

    /// A recorder that starts a Rerun viewer (`rerun` on `PATH`) and streams to it.
    pub fn spawn(name: &str) -> Result<Self> {
        let rec = RecordingStreamBuilder::new(APP_ID)
            .recording_name(name)
            .spawn()
            .context(
                "starting the Rerun viewer for --rerun-spawn (it needs `rerun` on PATH: \
                 pip install rerun-sdk==0.36.3)",
            )?;
        Self::new(rec, Target::Spawn)
    }

    /// The recorder for `--rerun FILE` (`file`) or `--rerun-spawn` (`spawn`); `None` for
    /// neither. Both at once is an error.
    pub fn from_flags(file: Option<&Path>, spawn: bool, name: &str) -> Result<Option<Self>> {
        match (file, spawn) {
            (Some(_), true) => bail!("--rerun and --rerun-spawn exclude each other"),
            (Some(path), false) => Self::to_file(path, name).map(Some),
            (None, true) => Self::spawn(name).map(Some),
            (None, false) => Ok(None),
        }
    }

    fn new(rec: RecordingStream, target: Target) -> Result<Self> {
        rec.log_static("/", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())
            .and_then(|()| {
                rec.log_static(
                    crate::rerun_blueprint::LEGEND_ENTITY,
                    &rerun::TextDocument::from_markdown(crate::rerun_blueprint::LEGEND),
                )
            })
            .context("writing the Rerun recording")?;
        Ok(Self {
            rec: Some(rec),
            target,
            towns: Vec::new(),
            episode: None,
            next_offset: 0.0,
            episodes: 0,
            labels: std::collections::HashMap::new(),
            group: None,
            tabs: Vec::new(),
            training: false,
            twins: Vec::new(),
            error: None,
        })
    }

    /// The file this recorder writes (after [`RerunRecorder::finish`]), if any.
    pub fn path(&self) -> Option<&Path> {
        match &self.target {
            Target::File { path, .. } => Some(path),
            Target::Spawn => None,
        }
    }

    /// Puts the next episodes under `episodes/<group>/<label>` (`None`: `episodes/<label>`).
    /// For runs that drive the same labels again, e.g. `ocirl train`'s periodic evaluations
    /// (`set_group(Some("update_001000"))`). A label repeated in one path still gets its own
    /// entity: `_2`, `_3`, ... is appended.
    #[allow(dead_code, reason = "for `ocirl train`'s periodic evaluations")]
    pub fn set_group(&mut self, group: Option<&str>) {
        self.group = group.map(slug);
    }

    /// The entity root of an episode labelled `label` (unique within the recording).
    fn episode_root(&mut self, label: &str) -> String {
        let base = match &self.group {
            Some(g) => format!("episodes/{g}/{}", slug(label)),
            None => format!("episodes/{}", slug(label)),
        };
        let n = self.labels.entry(base.clone()).or_insert(0);
        *n += 1;
        if *n == 1 { base } else { format!("{base}_{n}") }
    }

    /// Episodes recorded so far.
    pub fn episodes(&self) -> usize {
        self.episodes
    }

    /// Closes the recording: the stream is flushed and closed (for a file the footer is
    /// written, the file synced and renamed to the requested name). Returns the first
    /// logging error, if any, after closing.
    pub fn finish(mut self) -> Result<()> {
        if matches!(self.target, Target::File { .. }) {
            self.send_blueprint();
        }
        let closed = self.close();
        let published = match (&self.target, &closed) {
            (Target::File { path, tmp }, Ok(())) => std::fs::File::open(tmp)
                .and_then(|f| f.sync_all())
                .and_then(|()| std::fs::rename(tmp, path))
                .with_context(|| format!("writing the Rerun recording {}", path.display())),
            _ => Ok(()),
        };
        if published.is_err()
            && let Target::File { tmp, .. } = &self.target
        {
            let _ = std::fs::remove_file(tmp);
        }
        // Nothing left for Drop to do.
        self.target = Target::Spawn;
        closed?;
        published?;
        match self.error.take() {
            Some(e) => bail!("recording to Rerun: {e}"),
            None => Ok(()),
        }
    }

    /// Flushes and drops the stream (which writes a file's footer and joins its writer).
    fn close(&mut self) -> Result<()> {
        if let Some(rec) = self.rec.take() {
            let flushed = rec.flush_blocking();
            // Dropping the last handle flushes the batcher, shuts the sink down and joins
            // it; for a file that writes the footer.
            drop(rec);
            flushed.context("flushing the Rerun recording")?;
        }
        Ok(())
    }

    /// Runs one logging call, keeping the first error.
    fn log(&mut self, f: impl FnOnce(&RecordingStream) -> rerun::RecordingStreamResult<()>) {
        if let Some(rec) = &self.rec
            && let Err(e) = f(rec)
            && self.error.is_none()
        {
            self.error = Some(e.to_string());
        }
    }

    /// Sets both timelines for episode time `t` of the current episode.
    fn set_time(&mut self, t: f64) {
        if let Some(ep) = &mut self.episode {
            ep.time = t;
            if let Some(rec) = &self.rec {
                on_episode_timelines(rec);
                rec.set_duration_secs("sim_time", ep.offset + t);
                rec.set_duration_secs("episode_time", t);
            }
        }
    }

    /// Sends the current episode's buffered steps.
    fn flush_columns(&mut self) {
        let Some(ep) = &mut self.episode else { return };
        let (root, mut columns) = (ep.root.clone(), std::mem::take(&mut ep.columns));
        self.log(|rec| columns.flush(rec, &root));
        if let Some(ep) = &mut self.episode {
            ep.columns = columns;
        }
    }

    /// Logs `town` as static geometry, once per town (by fingerprint).
    fn log_town(&mut self, town: &Town) {
        let fp = town.fingerprint();
        if self.towns.iter().any(|(f, _)| *f == fp) {
            return;
        }
        let mut root = format!("town/{}", slug(town.name()));
        if self.towns.iter().any(|(_, r)| *r == root) {
            root = format!("{root}_{}", &fp[..fp.len().min(8)]);
        }
        self.towns.push((fp, root.clone()));
        self.log(|rec| crate::rerun_town::log(rec, town, &root));
    }

    /// Sends the default blueprint ([`crate::rerun_blueprint`]) for what is recorded so far.
    fn send_blueprint(&mut self) {
        let towns: Vec<String> = self.towns.iter().map(|(_, r)| r.clone()).collect();
        let tabs = self.tabs.clone();
        let training = self.training;
        let twins = self.twins.clone();
        self.log(|rec| crate::rerun_blueprint::send(rec, &towns, &tabs, training, &twins));
    }
}

/// The raster (C × H × W, values 0..1) as an RGB image, one colour per channel, later
/// channels painted over earlier ones; rows top to bottom as the sim stores them.
fn raster_rgb(raster: &[f32], channels: &[RasterChannel], h: usize, w: usize) -> Vec<u8> {
    let mut rgb = vec![30u8; h * w * 3];
    for (c, ch) in channels.iter().enumerate() {
        let color: [u8; 3] = match ch {
            RasterChannel::Drivable => [90, 90, 90],
            RasterChannel::LaneMarkings => [240, 240, 240],
            RasterChannel::Route => [40, 200, 220],
            RasterChannel::Ego => [60, 110, 255],
        };
        let plane = &raster[c * h * w..(c + 1) * h * w];
        for (i, &v) in plane.iter().enumerate() {
            if v > 0.5 {
                rgb[3 * i..3 * i + 3].copy_from_slice(&color);
            }
        }
    }
    rgb
}

/// One ray fan as line strips from `origin` and the hit points.
fn fan(
    origin: [f64; 2],
    yaw: f64,
    angles: &[f64],
    range: f64,
    readings: &[f32],
) -> (Vec<Vec<[f32; 3]>>, Vec<[f32; 3]>) {
    let o = [origin[0] as f32, origin[1] as f32, RAY_Z];
    let mut strips = Vec::with_capacity(angles.len());
    let mut hits = Vec::new();
    for (&a, &r) in angles.iter().zip(readings) {
        let d = f64::from(r.clamp(0.0, 1.0)) * range;
        let (s, c) = (yaw + a).sin_cos();
        let p = [
            (origin[0] + c * d) as f32,
            (origin[1] + s * d) as f32,
            RAY_Z,
        ];
        strips.push(vec![o, p]);
        if r < 1.0 {
            hits.push(p);
        }
    }
    (strips, hits)
}

impl EpisodeObserver for RerunRecorder {
    fn begin_episode(&mut self, label: &str, env: &Env) {
        self.log_town(env.town());
        let root = self.episode_root(label);
        self.episode = Some(EpisodeState {
            root: root.clone(),
            offset: self.next_offset,
            prev_collision: false,
            prev_other_lane: false,
            prev_off_road: false,
            last_time: 0.0,
            dt: env.control_dt(),
            raster: env.raster_shape().is_some(),
            columns: EpisodeColumns::default(),
            time: 0.0,
        });
        self.episodes += 1;
        let p = env.pose();
        let agent = twin_agent(label);
        self.tabs.push(crate::rerun_blueprint::EpisodeTab {
            root: root.clone(),
            title: root.rsplit('/').next().unwrap_or(&root).to_owned(),
            start: [p.x, p.y, p.yaw],
            raster: env.raster_shape().is_some(),
            agent,
        });
        self.log_series_styles(&root, agent);
        self.log_ray_styles(&root);
        // A live viewer gets the layout as episodes arrive; a file gets it once, when closed.
        if matches!(self.target, Target::Spawn) && self.tabs.len() <= MAX_EPISODE_TABS {
            self.send_blueprint();
        }
        self.set_time(0.0);
        let route: Vec<[f32; 3]> = env
            .route()
            .path()
            .points()
            .iter()
            .map(|p| [p[0] as f32, p[1] as f32, ROUTE_Z])
            .collect();
        let chassis = &env.vehicle_spec().chassis;
        let center = chassis.box_center.map(|v| v as f32);
        let half = chassis.half_extents.map(|v| v as f32);
        let c = env.config();
        let text = format!(
            "start: {} route of {:.0} m on {} ({}), seed {}, time limit {:.0} s",
            c.episode.route_kind.name(),
            env.route().length(),
            c.town,
            c.vehicle,
            env.info().seed,
            env.time_limit()
        );
        // A2CfDoC's Explorer drives orange beside the Expert's blue.
        let car_color = match agent {
            Some("explorer") => rerun::Color::from_rgb(255, 140, 30),
            _ => rerun::Color::from_rgb(60, 110, 255),
        };
        self.log(|rec| {
            rec.log(
                format!("{root}/route"),
                &rerun::LineStrips3D::new([route])
                    .with_colors([rerun::Color::from_rgb(40, 200, 220)])
                    .with_radii([0.15]),
            )?;
            rec.log(
                format!("{root}/car"),
                &rerun::Boxes3D::from_centers_and_half_sizes([center], [half])
                    .with_colors([car_color])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?;
            rec.log(format!("{root}/{CAMERA_FRAME}"), &camera_frame())?;
            rec.log(
                format!("{root}/events"),
                &rerun::TextLog::new(text).with_level(rerun::TextLogLevel::INFO),
            )
        });
        self.log_pose(env);
    }

    fn step(&mut self, env: &Env, action: &Action, step: &Step) {
        let Some(ep) = &self.episode else { return };
        let root = ep.root.clone();
        let info = &step.info;
        self.set_time(info.time);
        self.log_pose(env);
        let m = &info.measurements;
        // The actions, every reward term as `reward/NAME` (`reward/total` is the step's
        // reward), the speed and the route progress.
        let mut scalars: Vec<(String, f64)> = vec![
            ("action/steer".into(), f64::from(action.steer)),
            (
                "action/throttle_brake".into(),
                f64::from(action.throttle_brake),
            ),
        ];
        scalars.extend(
            info.terms
                .named()
                .map(|(name, v)| (format!("reward/{name}"), v)),
        );
        scalars.push(("speed_kmh".into(), m.speed * 3.6));
        scalars.push(("route_progress_pct".into(), 100.0 * m.route_progress));
        // Events: the step each condition starts on, and the end.
        let mut events: Vec<(String, &str)> = Vec::new();
        let ep = self.episode.as_mut().expect("checked above");
        if m.collision && !ep.prev_collision {
            events.push((
                format!(
                    "collision: impulse {:.0} N·s{}",
                    m.collision_impulse,
                    if info.blocking_collision {
                        " (blocking)"
                    } else {
                        ""
                    }
                ),
                rerun::TextLogLevel::WARN,
            ));
        }
        let other_lane = m.other_lane_fraction > 0.0;
        let off_road = m.off_road_fraction > 0.0;
        // The footprint's entries into an opposite lane and off the drivable area.
        let entered = [
            (
                other_lane && !ep.prev_other_lane,
                "lane invasion",
                m.other_lane_fraction,
                "in an opposite lane",
            ),
            (
                off_road && !ep.prev_off_road,
                "off road",
                m.off_road_fraction,
                "off the drivable area",
            ),
        ];
        for (_, what, fraction, place) in entered.into_iter().filter(|e| e.0) {
            events.push((
                format!("{what}: {:.0}% of the footprint {place}", 100.0 * fraction),
                rerun::TextLogLevel::WARN,
            ));
        }
        ep.prev_collision = m.collision;
        ep.prev_other_lane = other_lane;
        ep.prev_off_road = off_road;
        ep.last_time = info.time;
        if let Some(end) = info.end {
            if info.success {
                events.push(("success".into(), rerun::TextLogLevel::INFO));
            }
            events.push((
                format!(
                    "end: {} after {:.1} s ({})",
                    end.name(),
                    info.time,
                    if info.success { "success" } else { "failure" }
                ),
                if info.success {
                    rerun::TextLogLevel::INFO
                } else {
                    rerun::TextLogLevel::ERROR
                },
            ));
        }
        let (sim, t) = (ep.offset + ep.time, ep.time);
        ep.columns.push_scalars(sim, t, scalars);
        let full = ep.columns.full();
        let raster = env.config().sensors.raster.as_ref().and_then(|r| {
            let [_, h, w] = env.raster_shape()?;
            let data = env.raster();
            (data.len() == r.channels.len() * h * w)
                .then(|| (raster_rgb(data, &r.channels, h, w), [w as u32, h as u32]))
        });
        self.log(|rec| {
            for (text, level) in events {
                rec.log(
                    format!("{root}/events"),
                    &rerun::TextLog::new(text).with_level(level),
                )?;
            }
            if let Some((rgb, size)) = raster {
                rec.log(
                    format!("{root}/raster"),
                    &rerun::Image::from_rgb24(rgb, size),
                )?;
            }
            Ok(())
        });
        if full {
            self.flush_columns();
        }
    }

    /// Pairs the two drives just recorded into a twin tab and logs the check's window
    /// returns (`training/trust/{r_explorer,r_expert,difference,threshold}` on `env_steps`) and
    /// its decision as an event.
    fn trust_check(&mut self, check: &ocirl_agents::trust::TrustCheck) {
        let n = self.twins.len();
        let d = check.r_explorer - check.r_expert;
        let verdict = if check.accepted {
            "accepted"
        } else {
            "rejected"
        };
        let text = format!(
            "trust check {n} at {} env steps: {verdict}: R_explorer {:.1}, R_expert {:.1}, \
             |difference| {:.1} vs beta {:.1} (margin {:.1})",
            check.step,
            check.r_explorer,
            check.r_expert,
            d.abs(),
            check.threshold,
            check.threshold - d.abs()
        );
        // The two drives just recorded, the Explorer's then the Expert's (`twin_agent`).
        let k = self.tabs.len();
        if k >= 2
            && self.tabs[k - 2].agent == Some("explorer")
            && self.tabs[k - 1].agent == Some("expert")
        {
            let expert = self.tabs.pop().expect("two tabs");
            let explorer = self.tabs.pop().expect("two tabs");
            self.twins.push(crate::rerun_blueprint::TwinTab {
                title: format!("trust check {n}: {verdict}"),
                explorer,
                expert,
            });
        }
        self.log(|rec| {
            on_training_timelines(rec);
            rec.set_time_sequence("env_steps", check.step as i64);
            for (name, v) in [
                ("r_explorer", check.r_explorer),
                ("r_expert", check.r_expert),
                ("difference", d),
                ("threshold", check.threshold),
            ] {
                if v.is_finite() {
                    rec.log(format!("training/trust/{name}"), &rerun::Scalars::single(v))?;
                }
            }
            rec.log(
                "training/trust_checks",
                &rerun::TextLog::new(text).with_level(if check.accepted {
                    rerun::TextLogLevel::INFO
                } else {
                    rerun::TextLogLevel::WARN
                }),
            )
        });
    }

    fn end_episode(&mut self, row: &EpisodeRow) {
        self.flush_columns();
        let Some(ep) = self.episode.take() else {
            return;
        };
        let dt = ep.dt;
        let parts: &[&str] = if ep.raster {
            &["car", "rays", "route", "raster"]
        } else {
            &["car", "rays", "route"]
        };
        let end = ep.last_time.max(row.time_s);
        let text = format!(
            "summary: {}, route completion {:.1}%, {:.0} m in {:.1} s ({:.1} km/h), {} collisions, \
             return {:.1}",
            if row.success { "success" } else { "failure" },
            100.0 * row.route_completion,
            row.distance_m,
            row.time_s,
            row.mean_speed_kmh,
            row.collisions,
            row.reward
        );
        let root = ep.root.clone();
        let offset = ep.offset;
        self.episode = Some(ep);
        self.set_time(end);
        self.log(|rec| {
            rec.log(
                format!("{root}/events"),
                &rerun::TextLog::new(text).with_level(if row.success {
                    rerun::TextLogLevel::INFO
                } else {
                    rerun::TextLogLevel::ERROR
                }),
            )
        });
        // Clear the episode's scene one control step later, where the next episode starts.
        self.set_time(end + dt);
        self.log(|rec| {
            for part in parts {
                rec.log(format!("{root}/{part}"), &rerun::Clear::recursive())?;
            }
            Ok(())
        });
        self.episode = None;
        self.next_offset = offset + end + dt;
    }
}

impl RerunRecorder {
    /// The car's transform and the ray fans of the env's current state.
    fn log_pose(&mut self, env: &Env) {
        if self.episode.is_none() {
            return;
        }
        let pose = env.world().pose3();
        let tr = pose.translation.to_array();
        let q = pose.rotation.to_array();
        let p2 = env.pose();
        let sensors = &env.config().sensors;
        let obs = env.obs_vector();
        let nl = sensors.lane.count;
        let no = sensors.obstacle.count;
        let origin = [p2.x, p2.y];
        let (lane, lane_hits) = fan(
            origin,
            p2.yaw,
            &sensors.lane.angles(),
            sensors.lane.range,
            &obs[..nl.min(obs.len())],
        );
        let (obst, obst_hits) = fan(
            origin,
            p2.yaw,
            &sensors.obstacle.angles(),
            sensors.obstacle.range,
            &obs[nl.min(obs.len())..(nl + no).min(obs.len())],
        );
        let ep = self.episode.as_mut().expect("checked above");
        let (sim, t) = (ep.offset + ep.time, ep.time);
        ep.columns.push_pose(
            sim,
            t,
            PoseRow {
                translation: tr,
                rotation: q,
                lane,
                lane_hits,
                obstacle: obst,
                obstacle_hits: obst_hits,
            },
        );
    }

    /// The rays' colours and sizes, static for the episode (the per-step columns hold only
    /// the geometry): lane rays green, obstacle rays red, hits as small dots.
    fn log_ray_styles(&mut self, root: &str) {
        self.log(|rec| {
            for (name, [r, g, b, a]) in [
                ("lane", [80, 220, 120, 140]),
                ("obstacle", [240, 80, 80, 110]),
            ] {
                rec.log_static(
                    format!("{root}/rays/{name}"),
                    &rerun::LineStrips3D::update_fields()
                        .with_colors([rerun::Color::from_unmultiplied_rgba(r, g, b, a)])
                        .with_radii([0.03]),
                )?;
                rec.log_static(
                    format!("{root}/rays/{name}_hits"),
                    &rerun::Points3D::update_fields()
                        .with_colors([rerun::Color::from_rgb(r, g, b)])
                        .with_radii([0.08]),
                )?;
            }
            Ok(())
        });
    }
}

impl RerunRecorder {
    /// Names, colours and units of an episode's plotted series (static, so they hold for
    /// the whole episode): the plots' legends then read "steer [-1, 1]", "speed (km/h)", ...
    fn log_series_styles(&mut self, root: &str, agent: Option<&str>) {
        let mut styles: Vec<(String, String, [u8; 3])> = vec![
            (
                "action/steer".into(),
                "steer [-1 right, +1 left]".into(),
                [90, 160, 255],
            ),
            (
                "action/throttle_brake".into(),
                "throttle (+) / brake (-) [-1, 1]".into(),
                [255, 160, 60],
            ),
            ("speed_kmh".into(), "speed (km/h)".into(), [90, 160, 255]),
            (
                "route_progress_pct".into(),
                "route progress (%)".into(),
                [40, 200, 220],
            ),
        ];
        let terms = ocirl_sim::RewardTerms::default();
        for (k, (name, _)) in terms.named().into_iter().enumerate() {
            let rgb = if name == "total" {
                [250, 250, 250]
            } else {
                PALETTE[k % PALETTE.len()]
            };
            styles.push((format!("reward/{name}"), format!("reward: {name}"), rgb));
        }
        // A twin drive's series say whose they are, in the agent's colour (the twin tab plots
        // both agents' on the same axes: the Explorer orange, the Expert blue, as their cars).
        if let Some(agent) = agent {
            let (strong, light) = match agent {
                "explorer" => ([255, 140, 30], [255, 205, 140]),
                _ => ([60, 110, 255], [150, 185, 255]),
            };
            for (path, name, rgb) in &mut styles {
                *name = format!("{agent} {name}");
                match path.as_str() {
                    "action/steer" | "speed_kmh" | "reward/total" => *rgb = strong,
                    "action/throttle_brake" | "route_progress_pct" => *rgb = light,
                    _ => {}
                }
            }
        }
        self.log(|rec| {
            for (path, name, [r, g, b]) in styles {
                rec.log_static(
                    format!("{root}/{path}"),
                    &rerun::SeriesLines::new()
                        .with_names([name])
                        .with_colors([rerun::Color::from_rgb(r, g, b)]),
                )?;
            }
            Ok(())
        });
    }
}

/// Timelines a stream's time is set on, in pairs: a training row is stamped with the
/// training counters only, an episode's data with the episode clocks only (a stream keeps
/// the last time set on every timeline, so without this the learning curves would carry the
/// last episode's clock and an episode the env steps at which it was driven).
const EPISODE_TIMELINES: [&str; 2] = ["sim_time", "episode_time"];
const TRAINING_TIMELINES: [&str; 2] = ["env_steps", "updates"];

fn on_training_timelines(rec: &RecordingStream) {
    for t in EPISODE_TIMELINES {
        rec.disable_timeline(t);
    }
}

fn on_episode_timelines(rec: &RecordingStream) {
    for t in TRAINING_TIMELINES {
        rec.disable_timeline(t);
    }
}

/// The agent of one of A2CfDoC's twin drives, from its label (`trust_0003_explorer_...`,
/// see [`ocirl_agents::eval::EpisodeObserver::trust_check`]); `None` for any other episode.
fn twin_agent(label: &str) -> Option<&'static str> {
    let rest = label.strip_prefix("trust_")?;
    let (_, rest) = rest.split_once('_')?;
    ["explorer", "expert"]
        .into_iter()
        .find(|a| rest.starts_with(&format!("{a}_")))
}

/// Colours of the reward terms' lines (a qualitative palette, Tableau 10).
const PALETTE: [[u8; 3]; 10] = [
    [78, 121, 167],
    [242, 142, 43],
    [225, 87, 89],
    [118, 183, 178],
    [89, 161, 79],
    [237, 201, 72],
    [176, 122, 161],
    [255, 157, 167],
    [156, 117, 95],
    [186, 176, 172],
];

/// Logs a training run's learning curves live into the recorder's stream (`ocirl train
/// --rerun`): every column of the rows written to `metrics.csv`, on the `env_steps` and
/// `updates` timelines, under `training/<series>/` (`policy`, or A2CfDoC's `explorer` and
/// `expert`): `episode_return`, `success_rate_pct`, `eval_success_rate_pct`, `eval_return`,
/// `env_steps_per_s` and `losses/<term>` (every loss term, `log_std`, the gradient norms,
/// A2CfDoC's `clip_value`, `trust_accepted_total`, ...). Each trust check itself comes through
/// [`RerunRecorder`]'s `trust_check` (window returns, decision, the twin drives).
pub struct CurveLogger {
    rec: RecordingStream,
}

impl CurveLogger {
    /// Logs the rows of one progress report; errors are ignored (the recorder keeps the
    /// stream's first error for its own logging).
    pub fn log(&self, p: &ocirl_agents::train::TrainProgress) {
        let rec = &self.rec;
        on_training_timelines(rec);
        rec.set_time_sequence("env_steps", p.env_steps as i64);
        rec.set_time_sequence("updates", p.updates as i64);
        for row in &p.rows {
            let root = format!("training/{}", slug(&row.series));
            let mut scalars: Vec<(String, f64)> = Vec::new();
            let mut put = |name: &str, v: Option<f64>| {
                if let Some(v) = v.filter(|v| v.is_finite()) {
                    scalars.push((format!("{root}/{name}"), v));
                }
            };
            put("episode_return", row.episode_return);
            put("success_rate_pct", row.success_rate.map(|s| 100.0 * s));
            put(
                "eval_success_rate_pct",
                row.eval_success_rate.map(|s| 100.0 * s),
            );
            put("eval_return", row.eval_return);
            put("env_steps_per_s", row.env_steps_per_s);
            for (k, v) in &row.losses {
                put(&format!("losses/{}", slug(k)), Some(*v));
            }
            for (path, v) in scalars {
                let _ = rec.log(path, &rerun::Scalars::single(v));
            }
        }
    }
}

impl RerunRecorder {
    /// A logger of the learning curves into this recording ([`CurveLogger`]); the blueprint
    /// then opens on a "training" tab.
    pub fn curves(&mut self) -> Option<CurveLogger> {
        self.training = true;
        Some(CurveLogger {
            rec: self.rec.clone()?,
        })
    }
}

impl Drop for RerunRecorder {
    /// Without [`RerunRecorder::finish`] (a panic): close the stream and delete the
    /// temporary file, so nothing appears under the requested name.
    fn drop(&mut self) {
        let _ = self.close();
        if let Target::File { tmp, .. } = &self.target {
            let _ = std::fs::remove_file(tmp);
        }
    }
}
