//! One episode's per-step data, buffered and sent to Rerun as columns (`send_columns`: one
//! chunk per entity for many steps) instead of one `log` call per entity and step. A step
//! logs ~25 entities (the car's pose, four ray layers, two actions, twelve reward terms,
//! speed, progress); logged one by one that cost ~5x the wall time of the episode itself,
//! sent as columns it is a fraction of it (docs/rerun.md).
//!
//! The style of each entity (colours, radii) is logged once, statically, by the recorder;
//! the columns hold only what changes per step. Both timelines (`sim_time`, `episode_time`)
//! index every column.

use rerun::{RecordingStream, RecordingStreamResult, TimeColumn};

/// The step times of one column group.
#[derive(Debug, Default)]
struct Times {
    sim: Vec<f64>,
    episode: Vec<f64>,
}

impl Times {
    fn push(&mut self, sim: f64, episode: f64) {
        self.sim.push(sim);
        self.episode.push(episode);
    }

    fn columns(&self) -> [TimeColumn; 2] {
        [
            TimeColumn::new_duration_secs("sim_time", self.sim.iter().copied()),
            TimeColumn::new_duration_secs("episode_time", self.episode.iter().copied()),
        ]
    }

    fn len(&self) -> usize {
        self.sim.len()
    }

    fn clear(&mut self) {
        self.sim.clear();
        self.episode.clear();
    }
}

/// Lists of points, one list per step (ray strips are two-point lists; hits any number).
#[derive(Debug, Default)]
struct Lists<T> {
    flat: Vec<T>,
    lengths: Vec<usize>,
}

impl<T> Lists<T> {
    fn push(&mut self, items: impl IntoIterator<Item = T>) {
        let before = self.flat.len();
        self.flat.extend(items);
        self.lengths.push(self.flat.len() - before);
    }
}

/// The car's pose and ray fans of a step.
#[derive(Debug, Clone)]
pub struct PoseRow {
    /// The car's position, m.
    pub translation: [f32; 3],
    /// Quaternion, xyzw.
    pub rotation: [f32; 4],
    /// The lane sensor's rays, each a line from the car to its reading.
    pub lane: Vec<Vec<[f32; 3]>>,
    /// Where the lane sensor's rays hit.
    pub lane_hits: Vec<[f32; 3]>,
    /// The obstacle sensor's rays, each a line from the car to its reading.
    pub obstacle: Vec<Vec<[f32; 3]>>,
    /// Where the obstacle sensor's rays hit.
    pub obstacle_hits: Vec<[f32; 3]>,
}

/// The buffered columns of the current episode.
#[derive(Debug, Default)]
pub struct EpisodeColumns {
    pose_times: Times,
    translations: Vec<[f32; 3]>,
    rotations: Vec<rerun::Quaternion>,
    lane: Lists<Vec<[f32; 3]>>,
    lane_hits: Lists<[f32; 3]>,
    obstacle: Lists<Vec<[f32; 3]>>,
    obstacle_hits: Lists<[f32; 3]>,
    scalar_times: Times,
    /// Entity (below the episode root) and its values, in the order of the first step.
    scalars: Vec<(String, Vec<f64>)>,
}

/// Steps buffered before they are sent anyway (bounds the memory and lets a live viewer
/// follow a long episode: 200 steps are 10 s of driving at 20 Hz).
pub const FLUSH_ROWS: usize = 200;

impl EpisodeColumns {
    /// Buffers a pose at `sim` / `episode` seconds.
    pub fn push_pose(&mut self, sim: f64, episode: f64, row: PoseRow) {
        self.pose_times.push(sim, episode);
        self.translations.push(row.translation);
        self.rotations
            .push(rerun::Quaternion::from_xyzw(row.rotation));
        self.lane.push(row.lane);
        self.lane_hits.push(row.lane_hits);
        self.obstacle.push(row.obstacle);
        self.obstacle_hits.push(row.obstacle_hits);
    }

    /// Buffers a step's scalars (the same names every step of an episode; a name missing
    /// from a step would misalign its column, so the first step's names are the list and a
    /// later step must give exactly those, in order).
    pub fn push_scalars(&mut self, sim: f64, episode: f64, values: Vec<(String, f64)>) {
        if self.scalars.is_empty() {
            self.scalars = values
                .iter()
                .map(|(k, _)| (k.clone(), Vec::new()))
                .collect();
        }
        debug_assert!(
            values.len() == self.scalars.len()
                && values
                    .iter()
                    .zip(&self.scalars)
                    .all(|((a, _), (b, _))| a == b),
            "every step logs the same scalars"
        );
        self.scalar_times.push(sim, episode);
        for ((_, column), (_, v)) in self.scalars.iter_mut().zip(values) {
            column.push(v);
        }
    }

    /// Whether enough rows are buffered to send them now.
    pub fn full(&self) -> bool {
        self.pose_times.len() >= FLUSH_ROWS || self.scalar_times.len() >= FLUSH_ROWS
    }

    /// Sends what is buffered under `root` and empties the buffer (the scalars' names stay).
    pub fn flush(&mut self, rec: &RecordingStream, root: &str) -> RecordingStreamResult<()> {
        if self.pose_times.len() > 0 {
            let times = self.pose_times.columns();
            rec.send_columns(
                format!("{root}/car"),
                times.clone(),
                rerun::Transform3D::update_fields()
                    .with_many_translation(self.translations.drain(..))
                    .with_many_quaternion(self.rotations.drain(..))
                    .columns_of_unit_batches()?,
            )?;
            for (name, lists) in [("lane", &mut self.lane), ("obstacle", &mut self.obstacle)] {
                rec.send_columns(
                    format!("{root}/rays/{name}"),
                    times.clone(),
                    rerun::LineStrips3D::update_fields()
                        .with_strips(lists.flat.drain(..))
                        .columns(lists.lengths.drain(..).collect::<Vec<_>>())?,
                )?;
            }
            for (name, lists) in [
                ("lane_hits", &mut self.lane_hits),
                ("obstacle_hits", &mut self.obstacle_hits),
            ] {
                rec.send_columns(
                    format!("{root}/rays/{name}"),
                    times.clone(),
                    rerun::Points3D::update_fields()
                        .with_positions(lists.flat.drain(..))
                        .columns(lists.lengths.drain(..).collect::<Vec<_>>())?,
                )?;
            }
            self.pose_times.clear();
        }
        if self.scalar_times.len() > 0 {
            let times = self.scalar_times.columns();
            for (name, values) in &mut self.scalars {
                rec.send_columns(
                    format!("{root}/{name}"),
                    times.clone(),
                    rerun::Scalars::new(values.drain(..)).columns_of_unit_batches()?,
                )?;
            }
            self.scalar_times.clear();
        }
        Ok(())
    }
}
