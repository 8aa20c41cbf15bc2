//! Proportional prioritized experience replay (Schaul et al. 2016) with a permanent
//! demonstration part (Hester et al. 2018, DQfD), the replay memory `D^PER` of Algorithm 1.
//!
//! # Priorities and sampling
//!
//! Slot `i` holds priority `p_i = (|delta_i| + eps_i)^alpha`, where `delta_i` is the last TD
//! error reported for it and `eps_i` is `eps_demo` for a demonstration and `eps_agent` for a
//! self-generated transition (DQfD's demonstration bonus: 1.0 versus 1e-3, so demonstrations
//! keep being sampled after their TD error is small; §5.4 "with a higher probability for the
//! expert demonstrations"). A new transition gets the largest priority seen so far, so it is
//! sampled at least about once before its TD error is known.
//!
//! `P(i) = p_i / sum_j p_j`. A batch of `k` is drawn by stratified sampling: the total mass is
//! cut into `k` equal segments and one point is drawn uniformly in each, then located on a sum
//! tree in `O(log n)`. The caller passes the RNG (a seeded `rand_chacha` generator), so replay
//! is reproducible and its state can be checkpointed with the rest of the run.
//!
//! Importance-sampling weights `w_i = (N * P(i))^-beta / max_j w_j` correct the bias of
//! prioritised sampling; `N` is the number of stored transitions, and the maximum is over the
//! whole buffer (`max_j w_j` belongs to the smallest priority, kept on a min tree), not the batch,
//! so a weight does not depend on what else was drawn. `beta` is annealed linearly to 1 by
//! [`PerConfig::beta_at`].
//!
//! # Demonstrations and replacement
//!
//! Demonstrations are pushed first ([`PrioritizedReplay::push_demo`]) and occupy slots
//! `0..n_demo`; they are never overwritten (§5.3). Self-generated transitions fill the remaining
//! `capacity - n_demo` slots; once those are full, a new one replaces either the oldest
//! self-generated transition (Algorithm 1, line 14, the default) or the one with the lowest
//! priority (§5.4), found on a second min tree over the self-generated slots in `O(log n)`. See
//! [`Replacement`].
//!
//! # Storage
//!
//! The buffer is generic over the stored item `T` and only manages slots and priorities; the
//! caller turns sampled indices into a tensor batch. Transitions hold a vector observation or a
//! `u8` raster (a 50k-transition raster buffer of `f32` rows would be four times larger), and the
//! A2CfD transition carries more than `(s, a, r, s')` (terminated flag, n-step return, expert
//! return for the Q-filter), so fixing a flat `f32` row layout here would either waste memory or
//! leak those details into the replay; tests store plain integers.

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// Which self-generated transition a new one replaces when the buffer is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Replacement {
    /// The oldest self-generated transition (a ring over the self-generated slots), as in
    /// Algorithm 1, line 14: "overwriting oldest self-generated transition if overcapacity".
    #[default]
    Oldest,
    /// The self-generated transition with the lowest priority, as in §5.4: "we replace the less
    /// important transitions by the new more important ones based on their priorities".
    /// Ties go to the lowest slot index.
    LowestPriority,
}

/// Hyperparameters of the prioritized replay. Defaults are DQfD's (Hester et al. 2018, Table
/// of hyperparameters) and the paper's buffer size (§5.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerConfig {
    /// Total number of slots, demonstrations included. Default 50,000 (§5.3: "a total of
    /// 5.10^4 steps"). Must exceed the number of demonstrations for self-generated data to fit.
    pub capacity: usize,
    /// Priority exponent `alpha`: 0 is uniform sampling, 1 fully proportional. Default 0.4
    /// (DQfD).
    pub alpha: f64,
    /// Importance-sampling exponent at step 0, annealed linearly to 1. Default 0.6 (DQfD).
    pub beta0: f64,
    /// Env steps over which `beta` goes from `beta0` to 1 (the learners count the interaction
    /// phase's env steps: pre-training samples at `beta0`). Default 450,000 (the paper's CARLA
    /// training steps, §5.4), so it reaches 1 at the end of training. (It used to be counted in
    /// updates, 40 env steps each: `beta` ended near 0.63 in the full profile.)
    pub beta_anneal_steps: u64,
    /// Priority bonus of self-generated transitions, `eps_a`. Default 1e-3 (DQfD).
    pub eps_agent: f64,
    /// Priority bonus of demonstrations, `eps_d`. Default 1.0 (DQfD).
    pub eps_demo: f64,
    /// What a new self-generated transition replaces once the buffer is full.
    /// Default [`Replacement::Oldest`] (Algorithm 1).
    pub replacement: Replacement,
}

impl Default for PerConfig {
    fn default() -> Self {
        PerConfig {
            capacity: 50_000,
            alpha: 0.4,
            beta0: 0.6,
            beta_anneal_steps: 450_000,
            eps_agent: 1e-3,
            eps_demo: 1.0,
            replacement: Replacement::Oldest,
        }
    }
}

impl PerConfig {
    /// `beta` at `step`: `beta0 + (1 - beta0) * min(1, step / beta_anneal_steps)`; 1 when
    /// `beta_anneal_steps` is 0.
    pub fn beta_at(&self, step: u64) -> f64 {
        if self.beta_anneal_steps == 0 {
            return 1.0;
        }
        let frac = (step as f64 / self.beta_anneal_steps as f64).min(1.0);
        self.beta0 + (1.0 - self.beta0) * frac
    }

    fn validate(&self) -> Result<(), PerError> {
        let bad = |what: &str| Err(PerError::Config(what.to_owned()));
        if self.capacity == 0 {
            return bad("capacity must be at least 1");
        }
        if !(self.alpha >= 0.0 && self.alpha.is_finite()) {
            return bad("alpha must be finite and >= 0");
        }
        if !(0.0..=1.0).contains(&self.beta0) {
            return bad("beta0 must lie in [0, 1]");
        }
        if !(self.eps_agent > 0.0 && self.eps_agent.is_finite()) {
            return bad("eps_agent must be finite and > 0");
        }
        if !(self.eps_demo > 0.0 && self.eps_demo.is_finite()) {
            return bad("eps_demo must be finite and > 0");
        }
        Ok(())
    }
}

/// Errors of the prioritized replay.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PerError {
    /// An invalid configuration.
    #[error("invalid PER config: {0}")]
    Config(String),
    /// `push_demo` after self-generated data was added: demonstrations must come first so
    /// that they occupy the protected slots `0..n_demo`.
    #[error("demonstrations must be pushed before any self-generated transition")]
    DemoAfterAgent,
    /// No slot is left for the item.
    #[error("no room: capacity {capacity}, {n_demo} demonstrations")]
    Full {
        /// Total slots.
        capacity: usize,
        /// Slots held by demonstrations.
        n_demo: usize,
    },
    /// Sampling from an empty buffer, or a batch size of zero.
    #[error("cannot sample {batch} from a buffer holding {len}")]
    Empty {
        /// Requested batch size.
        batch: usize,
        /// Stored transitions.
        len: usize,
    },
    /// An index that holds no transition.
    #[error("index {index} out of range (len {len})")]
    Index {
        /// The index.
        index: usize,
        /// Stored transitions.
        len: usize,
    },
    /// A TD error or priority that is NaN or infinite.
    #[error("TD error {0} at index {1} is not finite")]
    NotFinite(f64, usize),
    /// `indices` and `td_errors` of different lengths.
    #[error("{indices} indices but {td_errors} TD errors")]
    Mismatch {
        /// Number of indices.
        indices: usize,
        /// Number of TD errors.
        td_errors: usize,
    },
}

/// Sets leaf `i` of a tree of `size` leaf slots (`capacity` of them used; leaves from `size`,
/// node `k`'s children at `2k` and `2k + 1`) to `value`, and recomputes each ancestor as
/// `combine` of its children.
fn set_leaf(
    (nodes, size, capacity): (&mut [f64], usize, usize),
    (i, value): (usize, f64),
    combine: fn(f64, f64) -> f64,
) {
    assert!(i < capacity, "leaf {i} out of range");
    let mut k = i + size;
    nodes[k] = value;
    while k > 1 {
        k /= 2;
        nodes[k] = combine(nodes[2 * k], nodes[2 * k + 1]);
    }
}

/// A binary tree over `capacity` leaves whose inner nodes hold the sum of their children, for
/// `O(log n)` updates and prefix-sum search. Sums are `f64` and inner nodes are recomputed from
/// their children on every update (never incremented), so no rounding drift accumulates.
#[derive(Debug, Clone)]
pub struct SumTree {
    /// Leaves start at `size`; node `k` has children `2k`, `2k + 1`; node 0 is unused.
    nodes: Vec<f64>,
    size: usize,
    capacity: usize,
}

impl SumTree {
    /// A tree of `capacity` zero leaves.
    pub fn new(capacity: usize) -> Self {
        let size = capacity.max(1).next_power_of_two();
        SumTree {
            nodes: vec![0.0; 2 * size],
            size,
            capacity,
        }
    }

    /// Number of leaves.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Sets leaf `i` to `value` (>= 0) and updates its ancestors.
    pub fn set(&mut self, i: usize, value: f64) {
        let tree = (&mut self.nodes[..], self.size, self.capacity);
        set_leaf(tree, (i, value), |a, b| a + b);
    }

    /// Leaf `i`.
    pub fn get(&self, i: usize) -> f64 {
        self.nodes[i + self.size]
    }

    /// Sum of all leaves.
    pub fn total(&self) -> f64 {
        self.nodes[1]
    }

    /// The leaf `i` with `sum(leaves[..i]) <= mass < sum(leaves[..=i])`, skipping zero leaves.
    /// `mass` is clamped into `[0, total)`; with rounding the walk can still end past the last
    /// nonzero leaf, in which case the last nonzero leaf on the path is returned.
    pub fn find(&self, mass: f64) -> usize {
        let mut mass = mass.max(0.0);
        let mut k = 1;
        while k < self.size {
            let left = self.nodes[2 * k];
            if mass < left || self.nodes[2 * k + 1] <= 0.0 {
                k *= 2;
            } else {
                mass -= left;
                k = 2 * k + 1;
            }
        }
        k - self.size
    }

    /// Checks that every inner node equals the sum of its children (up to rounding) and that
    /// unused leaves are zero. For tests.
    pub fn check_invariants(&self) -> bool {
        (self.capacity..self.size).all(|i| self.get(i) == 0.0)
            && (1..self.size).all(|k| {
                let s = self.nodes[2 * k] + self.nodes[2 * k + 1];
                (self.nodes[k] - s).abs() <= 1e-9 * s.abs().max(1.0)
            })
    }
}

/// A binary tree whose inner nodes hold the minimum of their children, for the smallest
/// priority (importance-weight normalisation) and its slot (lowest-priority replacement).
/// Empty leaves hold `+inf`.
#[derive(Debug, Clone)]
pub struct MinTree {
    nodes: Vec<f64>,
    size: usize,
    capacity: usize,
}

impl MinTree {
    /// A tree of `capacity` leaves, all `+inf`.
    pub fn new(capacity: usize) -> Self {
        let size = capacity.max(1).next_power_of_two();
        MinTree {
            nodes: vec![f64::INFINITY; 2 * size],
            size,
            capacity,
        }
    }

    /// Sets leaf `i` to `value` and updates its ancestors.
    pub fn set(&mut self, i: usize, value: f64) {
        let tree = (&mut self.nodes[..], self.size, self.capacity);
        set_leaf(tree, (i, value), f64::min);
    }

    /// Leaf `i`.
    pub fn get(&self, i: usize) -> f64 {
        self.nodes[i + self.size]
    }

    /// The smallest leaf (`+inf` when all are empty).
    pub fn min(&self) -> f64 {
        self.nodes[1]
    }

    /// The lowest index of a smallest leaf, or `None` when all are `+inf`.
    pub fn argmin(&self) -> Option<usize> {
        if self.nodes[1] == f64::INFINITY {
            return None;
        }
        let mut k = 1;
        while k < self.size {
            // Prefer the left child on ties: the lowest slot wins.
            k = if self.nodes[2 * k] <= self.nodes[2 * k + 1] {
                2 * k
            } else {
                2 * k + 1
            };
        }
        Some(k - self.size)
    }

    /// Checks that every inner node is the minimum of its children. For tests.
    pub fn check_invariants(&self) -> bool {
        (1..self.size).all(|k| self.nodes[k] == self.nodes[2 * k].min(self.nodes[2 * k + 1]))
    }
}

/// A sampled mini-batch: slots, their importance weights and where they come from.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Slot indices, one per stratum, in increasing order of cumulative mass (a slot can appear
    /// more than once).
    pub indices: Vec<usize>,
    /// Normalised importance-sampling weights `w_i / max_j w_j`, in `(0, 1]`.
    pub weights: Vec<f32>,
    /// Whether each slot holds a demonstration (`lambda_E` applies only to these).
    pub is_demo: Vec<bool>,
}

/// The serialisable state of a [`PrioritizedReplay`]; the trees are rebuilt on restore.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerSnapshot<T> {
    /// The configuration.
    pub config: PerConfig,
    /// The stored items, slot by slot.
    pub items: Vec<T>,
    /// Number of demonstrations (slots `0..n_demo`).
    pub n_demo: usize,
    /// The priority of each stored slot.
    pub priorities: Vec<f64>,
    /// Next self-generated slot to overwrite under [`Replacement::Oldest`], minus `n_demo`.
    pub ring: usize,
    /// Largest priority given so far.
    pub max_priority: f64,
}

/// Proportional prioritized replay with a protected demonstration part. See the
/// [module documentation](self).
#[derive(Debug, Clone)]
pub struct PrioritizedReplay<T> {
    config: PerConfig,
    items: Vec<T>,
    n_demo: usize,
    /// `p_i^alpha`-weighted sampling mass per slot.
    sum: SumTree,
    /// Priorities of all stored slots (for the largest importance weight).
    min_all: MinTree,
    /// Priorities of the self-generated slots only (for lowest-priority replacement).
    min_agent: MinTree,
    /// Next slot to overwrite under [`Replacement::Oldest`], in `n_demo..capacity`.
    ring: usize,
    /// Largest priority `p = (|delta| + eps)^alpha` given so far; new items get it.
    max_priority: f64,
}

impl<T> PrioritizedReplay<T> {
    /// An empty buffer.
    pub fn new(config: PerConfig) -> Result<Self, PerError> {
        config.validate()?;
        let n = config.capacity;
        Ok(PrioritizedReplay {
            items: Vec::with_capacity(n.min(1 << 20)),
            n_demo: 0,
            sum: SumTree::new(n),
            min_all: MinTree::new(n),
            min_agent: MinTree::new(n),
            ring: 0,
            max_priority: 1.0,
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PerConfig {
        &self.config
    }

    /// Number of stored transitions, demonstrations included.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Number of demonstrations (slots `0..n_demo`).
    pub fn n_demo(&self) -> usize {
        self.n_demo
    }

    /// Whether slot `i` holds a demonstration.
    pub fn is_demo(&self, i: usize) -> bool {
        i < self.n_demo
    }

    /// The item in slot `i`.
    pub fn get(&self, i: usize) -> Option<&T> {
        self.items.get(i)
    }

    /// The priority `p_i = (|delta_i| + eps_i)^alpha` of slot `i` (0 for an empty slot).
    pub fn priority(&self, i: usize) -> f64 {
        self.sum.get(i)
    }

    /// Sum of all priorities.
    pub fn total_priority(&self) -> f64 {
        self.sum.total()
    }

    /// The sampling probability `P(i)` of slot `i`.
    pub fn probability(&self, i: usize) -> f64 {
        self.sum.get(i) / self.sum.total()
    }

    /// The sum tree, for inspection.
    pub fn sum_tree(&self) -> &SumTree {
        &self.sum
    }

    /// Adds a demonstration at the end of the protected part, with the largest priority so far.
    /// Errors after any self-generated transition was added or when the buffer is full.
    pub fn push_demo(&mut self, item: T) -> Result<usize, PerError> {
        if self.items.len() > self.n_demo {
            return Err(PerError::DemoAfterAgent);
        }
        if self.items.len() == self.config.capacity {
            return Err(self.full());
        }
        let i = self.items.len();
        self.items.push(item);
        self.n_demo += 1;
        self.write_priority(i, self.max_priority);
        Ok(i)
    }

    /// Adds a self-generated transition with the largest priority so far, appending while there
    /// is room and otherwise replacing per [`PerConfig::replacement`]. Returns its slot.
    /// Errors when every slot is a demonstration.
    pub fn push(&mut self, item: T) -> Result<usize, PerError> {
        let p = self.max_priority;
        self.push_with_priority(item, p)
    }

    /// As [`push`](Self::push), with the priority computed from a known TD error.
    pub fn push_with_td(&mut self, item: T, td_error: f64) -> Result<usize, PerError> {
        if !td_error.is_finite() {
            return Err(PerError::NotFinite(td_error, self.items.len()));
        }
        let p = self.priority_from_td(td_error, false);
        self.max_priority = self.max_priority.max(p);
        self.push_with_priority(item, p)
    }

    fn push_with_priority(&mut self, item: T, p: f64) -> Result<usize, PerError> {
        let cap = self.config.capacity;
        if self.n_demo == cap {
            return Err(self.full());
        }
        let i = if self.items.len() < cap {
            self.items.push(item);
            self.items.len() - 1
        } else {
            let i = match self.config.replacement {
                Replacement::Oldest => {
                    let i = self.n_demo + self.ring;
                    self.ring = (self.ring + 1) % (cap - self.n_demo);
                    i
                }
                Replacement::LowestPriority => self
                    .min_agent
                    .argmin()
                    .expect("a full buffer with agent slots has a finite minimum"),
            };
            self.items[i] = item;
            i
        };
        self.write_priority(i, p);
        Ok(i)
    }

    fn full(&self) -> PerError {
        PerError::Full {
            capacity: self.config.capacity,
            n_demo: self.n_demo,
        }
    }

    fn priority_from_td(&self, td_error: f64, demo: bool) -> f64 {
        let eps = if demo {
            self.config.eps_demo
        } else {
            self.config.eps_agent
        };
        (td_error.abs() + eps).powf(self.config.alpha)
    }

    fn write_priority(&mut self, i: usize, p: f64) {
        self.sum.set(i, p);
        self.min_all.set(i, p);
        if !self.is_demo(i) {
            self.min_agent.set(i, p);
        }
    }

    /// Sets the priorities of sampled slots from their new TD errors:
    /// `p_i = (|delta_i| + eps_i)^alpha` with the demonstration or agent `eps`. A slot listed
    /// twice takes the last value.
    pub fn update_priorities(
        &mut self,
        indices: &[usize],
        td_errors: &[f32],
    ) -> Result<(), PerError> {
        if indices.len() != td_errors.len() {
            return Err(PerError::Mismatch {
                indices: indices.len(),
                td_errors: td_errors.len(),
            });
        }
        // Validate everything first so that an error leaves the buffer unchanged.
        for (&i, &td) in indices.iter().zip(td_errors) {
            if i >= self.items.len() {
                return Err(PerError::Index {
                    index: i,
                    len: self.items.len(),
                });
            }
            if !td.is_finite() {
                return Err(PerError::NotFinite(td as f64, i));
            }
        }
        for (&i, &td) in indices.iter().zip(td_errors) {
            let p = self.priority_from_td(td as f64, self.is_demo(i));
            self.max_priority = self.max_priority.max(p);
            self.write_priority(i, p);
        }
        Ok(())
    }

    /// Draws `batch` slots by stratified proportional sampling, with importance weights for
    /// exponent `beta` (see [`PerConfig::beta_at`]). Does not change the buffer.
    pub fn sample<R: Rng + ?Sized>(
        &self,
        batch: usize,
        beta: f64,
        rng: &mut R,
    ) -> Result<Sample, PerError> {
        let len = self.items.len();
        if batch == 0 || len == 0 {
            return Err(PerError::Empty { batch, len });
        }
        let total = self.sum.total();
        let segment = total / batch as f64;
        // The largest weight belongs to the smallest priority.
        let p_min = self.min_all.min() / total;
        let max_weight = (len as f64 * p_min).powf(-beta);
        let mut indices = Vec::with_capacity(batch);
        let mut weights = Vec::with_capacity(batch);
        let mut is_demo = Vec::with_capacity(batch);
        for k in 0..batch {
            let u: f64 = rng.random();
            let mass = ((k as f64 + u) * segment).min(total * (1.0 - f64::EPSILON));
            let i = self.sum.find(mass).min(len - 1);
            let p = self.sum.get(i) / total;
            let w = (len as f64 * p).powf(-beta) / max_weight;
            indices.push(i);
            weights.push(w as f32);
            is_demo.push(self.is_demo(i));
        }
        Ok(Sample {
            indices,
            weights,
            is_demo,
        })
    }

    /// The buffer's whole state (items, priorities, replacement cursor), for checkpoints: a run
    /// resumed from [`from_snapshot`](Self::from_snapshot) samples exactly as the original.
    pub fn snapshot(&self) -> PerSnapshot<T>
    where
        T: Clone,
    {
        PerSnapshot {
            config: self.config.clone(),
            items: self.items.clone(),
            n_demo: self.n_demo,
            priorities: (0..self.items.len()).map(|i| self.sum.get(i)).collect(),
            ring: self.ring,
            max_priority: self.max_priority,
        }
    }

    /// Rebuilds a buffer from a [`snapshot`](Self::snapshot), checking its consistency.
    pub fn from_snapshot(snapshot: PerSnapshot<T>) -> Result<Self, PerError> {
        let PerSnapshot {
            config,
            items,
            n_demo,
            priorities,
            ring,
            max_priority,
        } = snapshot;
        let bad = |what: String| Err(PerError::Config(format!("inconsistent snapshot: {what}")));
        if items.len() > config.capacity || priorities.len() != items.len() {
            return bad(format!(
                "{} items, {} priorities, capacity {}",
                items.len(),
                priorities.len(),
                config.capacity
            ));
        }
        if n_demo > items.len() || (n_demo < config.capacity && ring >= config.capacity - n_demo) {
            return bad(format!("n_demo {n_demo}, ring {ring}"));
        }
        if let Some(p) = priorities.iter().find(|p| !(p.is_finite() && **p > 0.0)) {
            return bad(format!("priority {p}"));
        }
        if !(max_priority.is_finite() && max_priority > 0.0) {
            return bad(format!("max_priority {max_priority}"));
        }
        let mut per = PrioritizedReplay::new(config)?;
        per.items = items;
        per.n_demo = n_demo;
        per.ring = ring;
        per.max_priority = max_priority;
        for (i, p) in priorities.into_iter().enumerate() {
            per.write_priority(i, p);
        }
        Ok(per)
    }

    /// Checks the trees against the stored priorities. For tests.
    pub fn check_invariants(&self) -> bool {
        let len = self.items.len();
        self.sum.check_invariants()
            && self.min_all.check_invariants()
            && self.min_agent.check_invariants()
            && (0..len).all(|i| {
                let p = self.sum.get(i);
                p > 0.0
                    && self.min_all.get(i) == p
                    && (self.is_demo(i) || self.min_agent.get(i) == p)
                    && (!self.is_demo(i) || self.min_agent.get(i) == f64::INFINITY)
            })
            && (len..self.config.capacity).all(|i| self.sum.get(i) == 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn config(capacity: usize) -> PerConfig {
        PerConfig {
            capacity,
            alpha: 1.0,
            ..PerConfig::default()
        }
    }

    /// An empty replay of `config(capacity)` with `replacement`.
    fn replay(replacement: Replacement, capacity: usize) -> PrioritizedReplay<i32> {
        PrioritizedReplay::new(PerConfig {
            replacement,
            ..config(capacity)
        })
        .unwrap()
    }

    #[test]
    fn sum_tree_prefix_search_and_invariants() {
        let mut t = SumTree::new(5);
        for (i, v) in [1.0, 0.0, 2.0, 3.0, 4.0].into_iter().enumerate() {
            t.set(i, v);
        }
        assert_eq!(t.total(), 10.0);
        assert!(t.check_invariants());
        assert_eq!(t.find(0.0), 0);
        assert_eq!(t.find(0.999), 0);
        assert_eq!(t.find(1.0), 2); // leaf 1 is empty
        assert_eq!(t.find(2.999), 2);
        assert_eq!(t.find(3.0), 3);
        assert_eq!(t.find(6.0), 4);
        assert_eq!(t.find(9.999), 4);
        assert_eq!(t.find(1e9), 4); // past the end: the last nonzero leaf
        t.set(4, 0.0);
        assert_eq!(t.find(100.0), 3);
        assert!(t.check_invariants());
    }

    #[test]
    fn sum_tree_random_updates_keep_exact_sums() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut t = SumTree::new(1000);
        let mut leaves = vec![0.0f64; 1000];
        for _ in 0..20_000 {
            let i = rng.random_range(0..1000);
            let v = rng.random::<f64>() * 10.0;
            t.set(i, v);
            leaves[i] = v;
        }
        assert!(t.check_invariants());
        let s: f64 = leaves.iter().sum();
        assert!((t.total() - s).abs() < 1e-9 * s);
        // Every prefix search agrees with a linear scan.
        for _ in 0..1000 {
            let m = rng.random::<f64>() * s;
            let mut acc = 0.0;
            let expect = leaves
                .iter()
                .position(|&v| {
                    acc += v;
                    m < acc
                })
                .unwrap();
            assert_eq!(t.find(m), expect);
        }
    }

    #[test]
    fn min_tree_argmin_prefers_lowest_index() {
        let mut t = MinTree::new(6);
        assert_eq!(t.argmin(), None);
        for (i, v) in [5.0, 3.0, 4.0, 3.0, 9.0, 7.0].into_iter().enumerate() {
            t.set(i, v);
        }
        assert_eq!(t.min(), 3.0);
        assert_eq!(t.argmin(), Some(1));
        t.set(1, 8.0);
        assert_eq!(t.argmin(), Some(3));
        assert!(t.check_invariants());
    }

    /// Sampling frequencies follow `P(i)`: a chi-square statistic with a fixed seed, and the
    /// empirical frequencies against brute-force `p_i / sum p`.
    #[test]
    fn sampling_frequencies_match_priorities() {
        let mut per = PrioritizedReplay::new(PerConfig {
            capacity: 10,
            alpha: 0.7,
            ..PerConfig::default()
        })
        .unwrap();
        for i in 0..10 {
            per.push(i).unwrap();
        }
        let tds: Vec<f32> = (0..10).map(|i| 0.1 + i as f32 * 0.5).collect();
        per.update_priorities(&(0..10).collect::<Vec<_>>(), &tds)
            .unwrap();
        let brute: Vec<f64> = {
            let p: Vec<f64> = tds.iter().map(|&td| (td as f64 + 1e-3).powf(0.7)).collect();
            let s: f64 = p.iter().sum();
            p.iter().map(|x| x / s).collect()
        };
        for (i, &b) in brute.iter().enumerate() {
            assert!((per.probability(i) - b).abs() < 1e-12);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let mut counts = [0usize; 10];
        let draws = 2000;
        let batch = 32;
        for _ in 0..draws {
            for i in per.sample(batch, 0.5, &mut rng).unwrap().indices {
                counts[i] += 1;
            }
        }
        let n = (draws * batch) as f64;
        let chi2: f64 = counts
            .iter()
            .zip(&brute)
            .map(|(&c, &p)| (c as f64 - n * p).powi(2) / (n * p))
            .sum();
        // 9 degrees of freedom: the 99.9% quantile is 27.9. Stratification only lowers it.
        assert!(chi2 < 27.9, "chi2 = {chi2}, counts = {counts:?}");
        for (c, p) in counts.iter().zip(&brute) {
            assert!((*c as f64 / n - p).abs() < 0.01);
        }
    }

    #[test]
    fn importance_weights_match_formula() {
        let mut per = PrioritizedReplay::new(config(4)).unwrap();
        for i in 0..4 {
            per.push(i).unwrap();
        }
        // alpha = 1: priorities |td| + 1e-3.
        per.update_priorities(&[0, 1, 2, 3], &[1.0, 2.0, 3.0, 4.0])
            .unwrap();
        let p: Vec<f64> = [1.0, 2.0, 3.0, 4.0].iter().map(|x| x + 1e-3).collect();
        let total: f64 = p.iter().sum();
        let beta = 0.6;
        let w = |i: usize| (4.0 * p[i] / total).powf(-beta);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let s = per.sample(64, beta, &mut rng).unwrap();
        for (&i, &got) in s.indices.iter().zip(&s.weights) {
            let expect = w(i) / w(0);
            assert!((got as f64 - expect).abs() < 1e-6, "{i}: {got} vs {expect}");
        }
        // The smallest priority has weight 1; beta = 0 gives all ones.
        assert!(s.indices.contains(&0));
        let s0 = per.sample(16, 0.0, &mut rng).unwrap();
        assert!(s0.weights.iter().all(|&w| w == 1.0));
    }

    #[test]
    fn beta_anneals_linearly_to_one() {
        let c = PerConfig {
            beta0: 0.4,
            beta_anneal_steps: 100,
            ..PerConfig::default()
        };
        assert_eq!(c.beta_at(0), 0.4);
        assert!((c.beta_at(50) - 0.7).abs() < 1e-12);
        assert_eq!(c.beta_at(100), 1.0);
        assert_eq!(c.beta_at(1000), 1.0);
    }

    #[test]
    fn update_priorities_uses_demo_and_agent_eps() {
        let mut per = PrioritizedReplay::new(config(4)).unwrap();
        per.push_demo("d").unwrap();
        per.push("a").unwrap();
        per.update_priorities(&[0, 1], &[-0.5, 0.5]).unwrap();
        assert!((per.priority(0) - 1.5).abs() < 1e-12); // 0.5 + eps_d = 1.0
        assert!((per.priority(1) - 0.501).abs() < 1e-12); // 0.5 + eps_a = 1e-3
        // New items get the largest priority so far.
        let i = per.push("b").unwrap();
        assert!((per.priority(i) - 1.5).abs() < 1e-12);
        assert!(per.check_invariants());
        // Errors leave the buffer unchanged.
        assert!(matches!(
            per.update_priorities(&[0, 9], &[1.0, 1.0]),
            Err(PerError::Index { index: 9, .. })
        ));
        assert!(matches!(
            per.update_priorities(&[0, 1], &[1.0, f32::NAN]),
            Err(PerError::NotFinite(..))
        ));
        assert!(matches!(
            per.update_priorities(&[0], &[]),
            Err(PerError::Mismatch { .. })
        ));
        assert!((per.priority(0) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn demo_slots_survive_overfilling() {
        for replacement in [Replacement::Oldest, Replacement::LowestPriority] {
            let mut per = replay(replacement, 8);
            for d in 0..3 {
                per.push_demo(-1 - d).unwrap();
            }
            // Make the demonstrations the lowest priorities of all.
            per.update_priorities(&[0, 1, 2], &[0.0; 3]).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            for k in 0..1000 {
                let i = per.push(k).unwrap();
                assert!(i >= 3, "{replacement:?} wrote slot {i}");
                let tds: Vec<f32> = (0..3).map(|_| rng.random::<f32>()).collect();
                let s = per.sample(3, 1.0, &mut rng).unwrap();
                per.update_priorities(&s.indices, &tds).unwrap();
            }
            assert_eq!(per.len(), 8);
            assert_eq!(per.n_demo(), 3);
            assert_eq!(
                (0..3).map(|i| *per.get(i).unwrap()).collect::<Vec<_>>(),
                vec![-1, -2, -3]
            );
            assert!(per.check_invariants());
            assert_eq!(per.push_demo(0), Err(PerError::DemoAfterAgent));
        }
    }

    #[test]
    fn oldest_replacement_is_a_ring_over_agent_slots() {
        let mut per = PrioritizedReplay::new(config(5)).unwrap();
        per.push_demo(100).unwrap();
        per.push_demo(101).unwrap();
        let slots: Vec<usize> = (0..8).map(|k| per.push(k).unwrap()).collect();
        assert_eq!(slots, vec![2, 3, 4, 2, 3, 4, 2, 3]);
        let items: Vec<i32> = (0..5).map(|i| *per.get(i).unwrap()).collect();
        assert_eq!(items, vec![100, 101, 6, 7, 5]);
    }

    #[test]
    fn lowest_priority_replacement_takes_the_minimum_agent_slot() {
        let mut per = replay(Replacement::LowestPriority, 5);
        per.push_demo(100).unwrap();
        for k in 0..4 {
            per.push(k).unwrap();
        }
        // Agent slots 1..5 get priorities 3, 0.5, 2, 0.5 (+eps_a); the demo gets 0 + eps_d = 1.
        per.update_priorities(&[0, 1, 2, 3, 4], &[0.0, 3.0, 0.5, 2.0, 0.5])
            .unwrap();
        assert!(per.priority(0) > 0.0);
        // Tie between slots 2 and 4: the lowest index goes first.
        assert_eq!(per.push_with_td(10, 5.0).unwrap(), 2);
        assert_eq!(per.push_with_td(11, 5.0).unwrap(), 4);
        assert_eq!(per.push_with_td(12, 5.0).unwrap(), 3);
        assert_eq!(*per.get(0).unwrap(), 100);
        assert!(per.check_invariants());
        // Brute force against a linear scan over many random operations.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for k in 0..500 {
            let expect = (1..5)
                .min_by(|&a, &b| per.priority(a).total_cmp(&per.priority(b)))
                .unwrap();
            let td = rng.random::<f64>() * 4.0;
            assert_eq!(per.push_with_td(k, td).unwrap(), expect);
        }
    }

    #[test]
    fn sampling_is_deterministic_per_seed() {
        let build = || {
            let mut per = PrioritizedReplay::new(config(100)).unwrap();
            for k in 0..20 {
                per.push_demo(k).unwrap();
            }
            for k in 0..200 {
                per.push_with_td(k, (k % 7) as f64).unwrap();
            }
            per
        };
        let (a, b) = (build(), build());
        let draw = |per: &PrioritizedReplay<i32>, seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..10)
                .map(|_| per.sample(16, 0.6, &mut rng).unwrap())
                .collect::<Vec<_>>()
        };
        assert_eq!(draw(&a, 5), draw(&b, 5));
        assert_ne!(draw(&a, 5), draw(&a, 6));
    }

    #[test]
    fn stratified_sampling_covers_each_segment() {
        // Equal priorities and batch = len: stratification draws each slot exactly once.
        let mut per = PrioritizedReplay::new(config(16)).unwrap();
        for k in 0..16 {
            per.push(k).unwrap();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let s = per.sample(16, 1.0, &mut rng).unwrap();
        assert_eq!(s.indices, (0..16).collect::<Vec<_>>());
    }

    #[test]
    fn errors_on_bad_use() {
        assert!(matches!(
            PrioritizedReplay::<u8>::new(PerConfig {
                capacity: 0,
                ..PerConfig::default()
            }),
            Err(PerError::Config(_))
        ));
        assert!(
            PrioritizedReplay::<u8>::new(PerConfig {
                eps_demo: 0.0,
                ..PerConfig::default()
            })
            .is_err()
        );
        let mut per = PrioritizedReplay::new(config(2)).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert!(matches!(
            per.sample(4, 1.0, &mut rng),
            Err(PerError::Empty { .. })
        ));
        per.push_demo(1u8).unwrap();
        per.push_demo(2).unwrap();
        assert!(matches!(per.push_demo(3), Err(PerError::Full { .. })));
        assert!(matches!(per.push(3), Err(PerError::Full { .. })));
        assert!(matches!(
            per.push_with_td(3, f64::INFINITY),
            Err(PerError::NotFinite(..))
        ));
        let s = per.sample(4, 1.0, &mut rng).unwrap();
        assert!(s.is_demo.iter().all(|&d| d));
    }

    #[test]
    fn snapshot_restores_identical_sampling() {
        let mut per = replay(Replacement::Oldest, 6);
        per.push_demo(0).unwrap();
        for k in 1..9 {
            per.push_with_td(k, k as f64 * 0.3).unwrap();
        }
        let json = serde_json::to_string(&per.snapshot()).unwrap();
        let mut back = PrioritizedReplay::from_snapshot(
            serde_json::from_str::<PerSnapshot<i32>>(&json).unwrap(),
        )
        .unwrap();
        assert!(back.check_invariants());
        let mut r1 = ChaCha8Rng::seed_from_u64(3);
        let mut r2 = ChaCha8Rng::seed_from_u64(3);
        assert_eq!(
            per.sample(8, 0.7, &mut r1).unwrap(),
            back.sample(8, 0.7, &mut r2).unwrap()
        );
        // The replacement cursor survives too.
        assert_eq!(per.push(100).unwrap(), back.push(100).unwrap());
        let mut broken = per.snapshot();
        broken.priorities.pop();
        assert!(PrioritizedReplay::from_snapshot(broken).is_err());
        let mut broken = per.snapshot();
        broken.priorities[0] = f64::NAN;
        assert!(PrioritizedReplay::from_snapshot(broken).is_err());
    }

    #[test]
    fn config_round_trips_through_json() {
        let c = PerConfig {
            replacement: Replacement::LowestPriority,
            ..PerConfig::default()
        };
        let s = serde_json::to_string(&c).unwrap();
        assert!(s.contains("\"lowest_priority\""), "{s}");
        let back: PerConfig = serde_json::from_str(&s).unwrap();
        assert_eq!(back, c);
        let partial: PerConfig = serde_json::from_str(r#"{"capacity": 10}"#).unwrap();
        assert_eq!(partial.capacity, 10);
        assert_eq!(partial.alpha, 0.4);
    }
}
