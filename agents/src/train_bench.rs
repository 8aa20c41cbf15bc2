//! `ocirl bench train`: how fast each learner trains at its default config, where the time
//! goes, and how close its update comes to the machine's own matrix-multiply speed.
//!
//! Each learner runs through [`crate::train::train`] itself (the same driver, envs and
//! network as a user's run) into a temporary run directory, with the periodic evaluation off
//! and one checkpoint at the end, under [`crate::train::timing`]. The interaction learners
//! (A2C, A2CfD, A2CfDoC) are timed over their interaction phase alone (no pre-training: it is
//! timed separately as A2CfD's offline updates), BC over its updates.
//!
//! **GFLOP/s.** An update's floating-point work is counted from the network's linear and
//! convolution layers: `2 * rows * in * out` for a linear layer's forward pass (a convolution:
//! `2 * rows * out_h * out_w * out_c * k * k * in_c`) and twice that for its backward pass
//! (gradients of the input and of the weights), over the rows the update evaluates (the
//! on-policy segment, the replayed mini-batch, and for A2CfD the mini-batch's `V(s')` forward).
//! Achieved GFLOP/s is that work over the "loss + backward" time. The machine's reference is
//! libtorch's `mm` on the same threads, once at a large square size (what the cores can do)
//! and once at the update's own shape (rows x 256 by 256 x 256: what they can do at this
//! batch size).

use std::time::Instant;

use serde::Serialize;
use tch::{Device, Kind, Tensor};

use crate::collect::{CollectConfig, collect_demos};
use crate::dataset::Dataset;
use crate::nets::{ObsShape, TrunkConfig, conv_shapes};
use crate::train::timing::{TimeSplit, Timing};
use crate::train::{Algo, TrainConfig, TrainError, TrainOptions, train};

/// What to benchmark.
#[derive(Debug, Clone)]
pub struct TrainBenchConfig {
    /// The learners, in order.
    pub algos: Vec<Algo>,
    /// Interaction env steps per interaction learner (Explorer steps for A2CfDoC).
    pub env_steps: u64,
    /// Updates of the offline learners (BC, A2CfD's pre-training).
    pub offline_updates: u64,
    /// The training town.
    pub town: String,
    /// Autopilot episodes recorded as the demonstrations (BC, A2CfD, A2CfDoC).
    pub demo_episodes: usize,
    /// `--set` overrides applied to every learner's default config.
    pub overrides: Vec<String>,
}

impl Default for TrainBenchConfig {
    fn default() -> Self {
        TrainBenchConfig {
            algos: vec![Algo::A2c, Algo::A2cfd, Algo::A2cfdoc, Algo::Bc],
            env_steps: 40_000,
            offline_updates: 500,
            town: "town1".into(),
            demo_episodes: 6,
            overrides: Vec::new(),
        }
    }
}

/// The machine's matrix-multiply speed on libtorch's threads.
#[derive(Debug, Clone, Serialize)]
pub struct MatmulBench {
    /// libtorch intra-op threads (the learners' `torch_threads`).
    pub threads: usize,
    /// GFLOP/s of a 1024 x 1024 by 1024 x 1024 `mm`.
    pub square_gflops: f64,
    /// GFLOP/s of `mm` at the interaction update's shape (`rows` x 256 by 256 x 256).
    pub update_shape_gflops: f64,
    /// The rows of that shape (A2C's `num_envs * n_steps`).
    pub update_rows: usize,
}

/// One learner's measurement.
#[derive(Debug, Clone, Serialize)]
pub struct LearnerBench {
    /// The algorithm.
    pub algo: Algo,
    /// `interaction` or `offline` (BC, A2CfD's pre-training).
    pub phase: &'static str,
    /// Env steps (the Explorer's for A2CfDoC; 0 offline).
    pub env_steps: u64,
    /// Gradient updates.
    pub updates: u64,
    /// Env steps per second (0 offline).
    pub env_steps_per_s: f64,
    /// Gradient updates per second.
    pub updates_per_s: f64,
    /// Where the time went.
    pub split: TimeSplit,
    /// Fraction of the wall time spent stepping the simulator.
    pub sim_share: f64,
    /// Floating-point work of one update's loss + backward, GFLOP.
    pub update_gflop: f64,
    /// That work over the measured loss + backward time, GFLOP/s.
    pub update_gflops: f64,
}

/// The interaction learners' shape, for a reference learner to run the same (see
/// `tools/bench/sb3-reference.sh`).
#[derive(Debug, Clone, Serialize)]
pub struct BenchShape {
    /// `a2c.num_envs`.
    pub num_envs: usize,
    /// `a2c.n_steps`.
    pub n_steps: usize,
    /// The network's input width.
    pub obs_dim: i64,
    /// The width of the trunk's first layer (the default network is uniformly this wide).
    pub width: i64,
}

/// The whole benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct TrainBench {
    /// The shape of the first learner's default config.
    pub config: BenchShape,
    /// The machine's reference speed.
    pub matmul: MatmulBench,
    /// One row per learner (and A2CfD's pre-training).
    pub learners: Vec<LearnerBench>,
}

/// Runs the benchmark; `progress` is told what is running.
pub fn run_train_bench(
    config: &TrainBenchConfig,
    mut progress: impl FnMut(&str),
) -> Result<TrainBench, TrainError> {
    let base = |algo: Algo| -> Result<TrainConfig, TrainError> {
        let mut c = TrainConfig::defaults(algo);
        c.town = config.town.clone();
        for s in &config.overrides {
            c.set(s)?;
        }
        c.log.eval_episodes = 0;
        c.log.checkpoint_every_updates = u64::MAX / 4;
        Ok(c)
    };
    let first = base(config.algos.first().copied().unwrap_or(Algo::A2c))?;
    let needs_demos = config.algos.iter().any(|a| a.needs_demos());
    let demos = if needs_demos {
        progress("recording the demonstrations");
        // In the learners' env (the overrides may switch on the raster or change the task).
        let mut collect = CollectConfig::new(&config.town, config.demo_episodes, 0);
        collect.env = first.env_config();
        Some(collect_demos(&collect, |_| {}, None).map_err(|e| TrainError::Demos(e.to_string()))?)
    } else {
        None
    };
    tch::set_num_threads(first.torch_threads as i32);
    let rows = first.a2c.num_envs * first.a2c.n_steps;
    let matmul = MatmulBench {
        threads: first.torch_threads,
        square_gflops: mm_gflops(1024, 1024, 1024, 8),
        update_shape_gflops: mm_gflops(rows as i64, 256, 256, 4000),
        update_rows: rows,
    };
    let env = ocirl_sim::Env::new(first.env_config())?;
    let shape = BenchShape {
        num_envs: first.a2c.num_envs,
        n_steps: first.a2c.n_steps,
        obs_dim: crate::train::policy::obs_shape(&env).flat_dim(),
        width: first.net.trunk.hidden().first().copied().unwrap_or(0),
    };
    let mut learners = Vec::new();
    for &algo in &config.algos {
        let mut c = base(algo)?;
        match algo {
            Algo::Bc => {
                c.bc.updates = config.offline_updates;
                progress("bc");
                learners.push(measure(&c, demos.as_ref(), "offline")?);
            }
            Algo::A2c => {
                c.env_steps = config.env_steps;
                progress("a2c");
                learners.push(measure(&c, None, "interaction")?);
            }
            Algo::A2cfd | Algo::A2cfdoc => {
                if algo == Algo::A2cfd {
                    let mut pre = c.clone();
                    pre.env_steps = 0;
                    pre.fd.pretrain_updates = config.offline_updates;
                    progress("a2cfd pre-training");
                    learners.push(measure(&pre, demos.as_ref(), "offline")?);
                }
                c.env_steps = config.env_steps;
                c.fd.pretrain_updates = 0;
                progress(&algo.to_string());
                learners.push(measure(&c, demos.as_ref(), "interaction")?);
            }
        }
    }
    Ok(TrainBench {
        config: shape,
        matmul,
        learners,
    })
}

/// Trains `config` once under the timer ([`Timing`]).
fn measure(
    config: &TrainConfig,
    demos: Option<&Dataset>,
    phase: &'static str,
) -> Result<LearnerBench, TrainError> {
    let dir = tempfile::tempdir().map_err(|e| TrainError::io(&std::env::temp_dir(), e))?;
    let timing = Timing::start();
    let summary = train(
        config,
        demos,
        &dir.path().join("run"),
        TrainOptions::default(),
    );
    let split = timing.stop();
    let summary = summary?;
    let offline = phase == "offline";
    let env_steps = if offline { 0 } else { summary.env_steps };
    let wall = split.wall_s.max(1e-9);
    let env = ocirl_sim::Env::new(config.env_config())?;
    let obs = crate::train::policy::obs_shape(&env);
    let update_gflop = update_flops(config, obs, offline) / 1e9;
    Ok(LearnerBench {
        algo: config.algo,
        phase,
        env_steps,
        updates: summary.updates,
        env_steps_per_s: env_steps as f64 / wall,
        updates_per_s: summary.updates as f64 / wall,
        split,
        sim_share: split.env_s / wall,
        update_gflop,
        update_gflops: update_gflop * summary.updates as f64 / split.loss_backward_s.max(1e-9),
    })
}

/// Forward FLOPs of one row through the network's convolution and linear layers.
fn row_flops(config: &TrainConfig, obs: ObsShape) -> f64 {
    let net = &config.net;
    let trunk = net.trunk.hidden().to_vec();
    // The input of the fully connected layers, and the convolutions' work before them.
    let (obs_dim, conv_flops) = match (&net.trunk, obs.raster()) {
        (TrunkConfig::Cnn { convs, .. }, Some((raster, extra))) => {
            let shapes = conv_shapes(convs, raster);
            let mut flops = 0.0;
            for (l, s) in convs.iter().zip(shapes.windows(2)) {
                let ((c, _, _), (out_c, h, w)) = (s[0], s[1]);
                flops += 2.0 * (h * w * out_c * l.kernel * l.kernel * c) as f64;
            }
            let (c, h, w) = shapes[shapes.len() - 1];
            (c * h * w + extra, flops)
        }
        _ => (obs.flat_dim(), 0.0),
    };
    let chain = |input: i64, widths: &[i64], out: i64| -> f64 {
        let mut flops = 0.0;
        let mut d = input;
        for &w in widths.iter().chain(std::iter::once(&out)) {
            flops += 2.0 * (d * w) as f64;
            d = w;
        }
        flops
    };
    let features = *trunk.last().unwrap_or(&obs_dim);
    let trunk_flops =
        conv_flops + chain(obs_dim, &trunk[..trunk.len().saturating_sub(1)], features);
    trunk_flops + chain(features, &net.actor_hidden, 2) + chain(features, &net.critic_hidden, 1)
}

/// Floating-point work of one update's loss + backward (see the module docs).
fn update_flops(config: &TrainConfig, obs: ObsShape, offline: bool) -> f64 {
    let f = row_flops(config, obs);
    let onpolicy = (config.a2c.num_envs * config.a2c.n_steps) as f64;
    let replayed = config.fd.batch_size as f64;
    match (config.algo, offline) {
        (Algo::Bc, _) => 3.0 * f * config.bc.batch_size as f64,
        (Algo::A2c, _) => 3.0 * f * onpolicy,
        (_, true) => f * (3.0 + 1.0) * replayed,
        (_, false) => 3.0 * f * (onpolicy + replayed) + f * replayed,
    }
}

/// GFLOP/s of `reps` products of `[m, k]` by `[k, n]` (after a warm-up).
fn mm_gflops(m: i64, k: i64, n: i64, reps: usize) -> f64 {
    let opts = (Kind::Float, Device::Cpu);
    let a = Tensor::randn([m, k], opts);
    let b = Tensor::randn([k, n], opts);
    let _ = a.mm(&b);
    let start = Instant::now();
    for _ in 0..reps {
        let _ = a.mm(&b);
    }
    let s = start.elapsed().as_secs_f64();
    2.0 * (m * k * n) as f64 * reps as f64 / s / 1e9
}
