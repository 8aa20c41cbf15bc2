//! The actor-critic network of A2C, A2CfD and A2CfDoC (§5, Fig. 3), on tch, and its
//! checkpoints.
//!
//! # Architecture
//!
//! A shared trunk feeds three heads:
//!
//! - **trunk**: either an MLP over a flat observation vector, or a CNN over a `C x H x W` raster
//!   whose flattened features are concatenated with an optional extra vector (speed, heading
//!   error, ...) before the fully connected layers. ReLU throughout; batch norm after each conv
//!   layer and at the end of the fully connected trunk, and dropout after each fully connected
//!   layer (§5: "Relu function to all the network's layers", "batch normalization after each
//!   convolutional layer and at the end of the fully connected network"; §5.1: "we use dropout").
//! - **actor**: a diagonal Gaussian over the two actions (steer, throttle), each in `[-1, 1]`.
//! - **critic**: `V(s)`.
//! - **discrete** (optional): one score per action of a fixed [`ActionGrid`] (steer x throttle),
//!   read as `Q(s, a)` by DQfD's large-margin loss (eq. 6) in its original, discrete form.
//!
//! # Why a state-independent log-std and no tanh squashing
//!
//! The policy is `N(mu(s), diag(exp(log_std)^2))` with `log_std` a learned vector that does
//! not depend on the state (as in Stable-Baselines3's A2C for continuous actions), and the
//! sampled action is clipped to `[-1, 1]` only when it is sent to the environment. The mean can
//! be bounded by a `tanh` ([`NetConfig::bounded_mean`]); the distribution itself is not squashed.
//!
//! - BC and evaluation want a deterministic action: here it is the mean, which is also the
//!   maximum-likelihood action. A tanh-squashed Gaussian's mode is not `tanh(mu)` in general.
//! - A2C needs `log pi(a|s)` and the entropy `H(pi)` of eq. (4)-(5). Both are exact and closed
//!   form for a Gaussian; a squashed Gaussian has no closed-form entropy (it must be estimated
//!   from samples) and its log-prob needs the change-of-variables correction.
//! - The expert's actions sit on the bounds (full throttle is 1.0, full lock is ±1.0). Under a
//!   squashed Gaussian their likelihood is zero (`atanh(±1)` is infinite), so the imitation loss
//!   (negative log-likelihood of the expert action) would have to clip them; under the plain
//!   Gaussian they are ordinary points.
//! - A state-independent std keeps exploration noise from collapsing on demonstration states
//!   during pre-training (a state-dependent std trained by BC shrinks to the expert's zero noise
//!   exactly where the RL phase needs to explore), and is the "lower exploration rate" knob of
//!   §5.4 as one number.
//!
//! # Parameter names
//!
//! The network is built from an `nn::Path` with one sub-path per part, and the resulting names
//! are the checkpoint format: `trunk.conv0.weight`, `trunk.conv0_bn.running_mean`,
//! `trunk.fc0.weight`, `trunk.fc_bn.weight`, `actor.fc0.weight`, `actor.mean.weight`,
//! `actor.log_std`, `critic.fc0.weight`, `critic.value.weight`, `discrete.fc0.weight`,
//! `discrete.logits.weight` (and `.bias` for each linear layer). [`save_weights`] and
//! [`load_weights`] write and read them as `.safetensors`; [`copy_weights`] copies them between
//! two stores built by the same constructor (A2CfDoC's Expert taking the Explorer's weights).
//!
//! # Input layout
//!
//! Every method takes observations as a float tensor `[N, D]` with `D = `[`ObsShape::flat_dim`]:
//! for a raster, the first `C * H * W` columns are the image in channel-major (`C, H, W`) order
//! and the remaining columns are the extra vector. A raster without an extra vector may also be
//! passed as `[N, C, H, W]`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};
use tch::nn::{self, Module, ModuleT};
use tch::{Kind, TchError, Tensor};

/// `ln(2 pi) / 2`, the constant of the Gaussian log-density.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// Number of continuous actions: steer and throttle.
pub const ACTION_DIM: i64 = 2;

/// Errors of network construction, evaluation and checkpoints.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// An invalid configuration or a configuration that does not fit the observation.
    #[error("invalid network config: {0}")]
    Config(String),
    /// An input tensor of the wrong shape or kind.
    #[error("bad `{name}` input: expected {expected}, got {got}")]
    Input {
        /// Which input.
        name: &'static str,
        /// What was expected.
        expected: String,
        /// What was passed.
        got: String,
    },
    /// A checkpoint that cannot be read (missing, truncated, not safetensors).
    #[error("cannot read checkpoint {path}: {source}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What went wrong.
        source: TchError,
    },
    /// A checkpoint or source store whose tensors do not match this network's.
    #[error("weights in {origin} do not match the network: {detail}")]
    Mismatch {
        /// The file or store the weights come from.
        origin: String,
        /// Which names or shapes differ.
        detail: String,
    },
    /// Writing a checkpoint failed.
    #[error("cannot write checkpoint {path}: {detail}")]
    Write {
        /// The file.
        path: String,
        /// What went wrong.
        detail: String,
    },
    /// libtorch reported an error.
    #[error(transparent)]
    Torch(#[from] TchError),
}

/// The shape of one observation, given by the environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ObsShape {
    /// A flat vector of `dim` features.
    Vector {
        /// Number of features.
        dim: i64,
    },
    /// A `channels x height x width` raster plus `extra` vector features.
    Raster {
        /// Image channels.
        channels: i64,
        /// Image height in pixels.
        height: i64,
        /// Image width in pixels.
        width: i64,
        /// Extra vector features concatenated after the conv features (0 for none).
        extra: i64,
    },
}

impl ObsShape {
    /// Every size positive and the whole at most 2^24 features (a width read from a broken
    /// `policy.json` must be an error, not a multi-gigabyte allocation or an overflow).
    pub fn validate(&self) -> Result<(), NetError> {
        const MAX_FEATURES: i64 = 1 << 24;
        let (sizes, extra) = match *self {
            ObsShape::Vector { dim } => (vec![dim], 0),
            ObsShape::Raster {
                channels,
                height,
                width,
                extra,
            } => (vec![channels, height, width], extra),
        };
        let total = sizes
            .iter()
            .try_fold(
                1i64,
                |acc, &d| if d > 0 { acc.checked_mul(d) } else { None },
            )
            .filter(|_| extra >= 0)
            .and_then(|t| t.checked_add(extra));
        match total {
            Some(t) if t <= MAX_FEATURES => Ok(()),
            _ => Err(NetError::Config(format!(
                "observation {self:?}: every size must be positive and the whole at most \
                 {MAX_FEATURES} features"
            ))),
        }
    }

    /// The raster's `(channels, height, width)` and the number of extra vector features, or
    /// `None` for a flat vector.
    pub fn raster(&self) -> Option<((i64, i64, i64), i64)> {
        match *self {
            ObsShape::Vector { .. } => None,
            ObsShape::Raster {
                channels,
                height,
                width,
                extra,
            } => Some(((channels, height, width), extra)),
        }
    }

    /// Length of the flat observation row: `dim`, or `channels * height * width + extra`.
    pub fn flat_dim(&self) -> i64 {
        match *self {
            ObsShape::Vector { dim } => dim,
            ObsShape::Raster {
                channels,
                height,
                width,
                extra,
            } => channels * height * width + extra,
        }
    }
}

/// One convolution layer of the CNN trunk (no padding).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvLayer {
    /// Output channels.
    pub out_channels: i64,
    /// Square kernel size in pixels.
    pub kernel: i64,
    /// Stride in pixels.
    pub stride: i64,
}

impl ConvLayer {
    /// The output height and width for an `h x w` input (no padding).
    pub fn output_size(&self, h: i64, w: i64) -> (i64, i64) {
        (
            (h - self.kernel) / self.stride + 1,
            (w - self.kernel) / self.stride + 1,
        )
    }
}

/// The shapes `(channels, height, width)` a stack of convolutions goes through from a raster
/// of shape `input`: `input` first, then each layer's output (the last one is what the fully
/// connected layers flatten). It stops before a layer whose output size is not defined (a
/// non-positive stride or kernel, or a kernel larger than its input), which [`Trunk::new`]
/// refuses: so no size is computed from a kernel that could overflow it.
pub fn conv_shapes(layers: &[ConvLayer], input: (i64, i64, i64)) -> Vec<(i64, i64, i64)> {
    let mut shapes = vec![input];
    let (_, mut h, mut w) = input;
    for layer in layers {
        if layer.stride <= 0 || !(1..=h.min(w)).contains(&layer.kernel) {
            break;
        }
        (h, w) = layer.output_size(h, w);
        shapes.push((layer.out_channels, h, w));
    }
    shapes
}

/// Which trunk turns the observation into features.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TrunkConfig {
    /// Fully connected layers over the flat observation (a raster is flattened).
    Mlp {
        /// Widths of the fully connected layers; the last one is the feature size.
        hidden: Vec<i64>,
    },
    /// Conv layers over the raster, flattened and concatenated with the extra vector, then
    /// fully connected layers. Needs an [`ObsShape::Raster`].
    Cnn {
        /// The conv layers, in order.
        convs: Vec<ConvLayer>,
        /// Widths of the fully connected layers after the convs; the last is the feature size.
        hidden: Vec<i64>,
    },
}

impl TrunkConfig {
    /// The CNN of the DQN Nature paper (32 8x8/4, 64 4x4/2, 64 3x3/1, then 512), a common
    /// choice for driving from pixels; the paper's Fig. 3 gives the shape but not the sizes.
    pub fn nature_cnn() -> Self {
        TrunkConfig::Cnn {
            convs: vec![
                ConvLayer {
                    out_channels: 32,
                    kernel: 8,
                    stride: 4,
                },
                ConvLayer {
                    out_channels: 64,
                    kernel: 4,
                    stride: 2,
                },
                ConvLayer {
                    out_channels: 64,
                    kernel: 3,
                    stride: 1,
                },
            ],
            hidden: vec![512],
        }
    }

    /// The widths of the fully connected layers.
    pub fn hidden(&self) -> &[i64] {
        match self {
            TrunkConfig::Mlp { hidden } | TrunkConfig::Cnn { hidden, .. } => hidden,
        }
    }
}

/// A fixed grid of discrete actions: every `(steer, throttle)` pair, steer-major
/// (index `i_steer * throttle.len() + i_throttle`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionGrid {
    /// Steering values in `[-1, 1]` (+ = left).
    pub steer: Vec<f32>,
    /// Throttle values in `[-1, 1]` (negative brakes).
    pub throttle: Vec<f32>,
}

impl Default for ActionGrid {
    /// Five steering values and three throttle values: 15 actions.
    fn default() -> Self {
        ActionGrid {
            steer: vec![-1.0, -0.5, 0.0, 0.5, 1.0],
            throttle: vec![-1.0, 0.0, 1.0],
        }
    }
}

impl ActionGrid {
    /// Number of grid actions.
    pub fn len(&self) -> usize {
        self.steer.len() * self.throttle.len()
    }

    /// Whether the grid is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The continuous action of grid index `k`.
    pub fn action(&self, k: usize) -> [f32; 2] {
        let n = self.throttle.len();
        [self.steer[k / n], self.throttle[k % n]]
    }

    /// The grid index nearest to a continuous action, per coordinate (ties go to the lower
    /// value); maps expert actions onto the grid for the large-margin loss.
    pub fn nearest(&self, action: [f32; 2]) -> usize {
        fn closest(values: &[f32], x: f32) -> usize {
            let mut best = 0;
            for (i, v) in values.iter().enumerate() {
                if (v - x).abs() < (values[best] - x).abs() {
                    best = i;
                }
            }
            best
        }
        closest(&self.steer, action[0]) * self.throttle.len() + closest(&self.throttle, action[1])
    }
}

/// Every hyperparameter of the actor-critic network. `Default` is the paper's architecture
/// (§5, Fig. 3: CNN trunk, ReLU, batch norm, dropout) with sizes the paper does not give filled
/// in from common practice.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetConfig {
    /// The trunk. Default [`TrunkConfig::nature_cnn`]; use [`TrunkConfig::Mlp`] for a vector
    /// observation.
    pub trunk: TrunkConfig,
    /// Hidden layer widths of the actor head, after the trunk. Default `[256]`.
    pub actor_hidden: Vec<i64>,
    /// Hidden layer widths of the critic head, after the trunk. Default `[256]`.
    pub critic_hidden: Vec<i64>,
    /// Dropout probability after each fully connected trunk layer, in `[0, 1)`; active only in
    /// training mode. Default 0.2 (the paper uses dropout but gives no rate).
    pub dropout: f64,
    /// Batch norm after each conv layer and at the end of the fully connected trunk. Default
    /// true (§5). Training-mode batches then need at least 2 rows.
    pub batch_norm: bool,
    /// Initial value of each component of the state-independent `log_std`. Default -0.5
    /// (std 0.61 on actions in `[-1, 1]`); lower it to explore less.
    pub init_log_std: f64,
    /// `log_std` is clamped to `[min, max]` when used, so that the policy neither collapses to
    /// a point nor spreads far beyond the action bounds. Default `[-5.0, 1.0]`.
    pub log_std_bounds: [f64; 2],
    /// Pass the mean through `tanh` so the deterministic action lies in `(-1, 1)`. The
    /// distribution itself is not squashed (see the module docs). Default true.
    pub bounded_mean: bool,
    /// The discrete head's action grid, or `None` for no discrete head. Default `None`; set
    /// `Some(ActionGrid::default())` for DQfD's large-margin loss in its discrete form.
    pub action_grid: Option<ActionGrid>,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            trunk: TrunkConfig::nature_cnn(),
            actor_hidden: vec![256],
            critic_hidden: vec![256],
            dropout: 0.2,
            batch_norm: true,
            init_log_std: -0.5,
            log_std_bounds: [-5.0, 1.0],
            bounded_mean: true,
            action_grid: None,
        }
    }
}

impl NetConfig {
    /// A small MLP configuration (two layers of `width`, one hidden layer per head), for vector
    /// observations and tests.
    pub fn mlp(width: i64) -> Self {
        NetConfig {
            trunk: TrunkConfig::Mlp {
                hidden: vec![width, width],
            },
            actor_hidden: vec![width],
            critic_hidden: vec![width],
            ..NetConfig::default()
        }
    }

    fn validate(&self) -> Result<(), NetError> {
        let bad = |s: String| Err(NetError::Config(s));
        if self.trunk.hidden().is_empty() {
            return bad("the trunk needs at least one fully connected layer".into());
        }
        let widths = self
            .trunk
            .hidden()
            .iter()
            .chain(&self.actor_hidden)
            .chain(&self.critic_hidden);
        if let Some(w) = widths
            .into_iter()
            .find(|&&w| !(1..=MAX_LAYER_WIDTH).contains(&w))
        {
            return bad(format!("layer width {w} must lie in 1..={MAX_LAYER_WIDTH}"));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad(format!("dropout {} must lie in [0, 1)", self.dropout));
        }
        let [lo, hi] = self.log_std_bounds;
        if !(lo <= hi && LOG_STD_RANGE.contains(&lo) && LOG_STD_RANGE.contains(&hi)) {
            return bad(format!(
                "log_std_bounds [{lo}, {hi}] must lie in [{}, {}], min <= max",
                LOG_STD_RANGE.start(),
                LOG_STD_RANGE.end()
            ));
        }
        if !LOG_STD_RANGE.contains(&self.init_log_std) {
            return bad(format!(
                "init_log_std {} must lie in [{}, {}]",
                self.init_log_std,
                LOG_STD_RANGE.start(),
                LOG_STD_RANGE.end()
            ));
        }
        if let Some(grid) = &self.action_grid
            && grid.is_empty()
        {
            return bad("the action grid is empty".into());
        }
        Ok(())
    }
}

/// Widest layer: 8192 units (a 8192 x 8192 layer is 256 MiB of weights; a width read from a
/// broken file must not ask for 40 GB).
const MAX_LAYER_WIDTH: i64 = 8192;

/// Log standard deviations a Gaussian head may be configured with: std from 2e-9 to 148 action
/// units, beyond which nothing meaningful is sampled (and a bound like -5e300 does not even
/// convert to libtorch's scalar).
const LOG_STD_RANGE: std::ops::RangeInclusive<f64> = -20.0..=5.0;

fn bn_config() -> nn::BatchNormConfig {
    nn::BatchNormConfig {
        // PyTorch's default (tch's default draws the scale from U(0, 1)).
        ws_init: nn::Init::Const(1.0),
        ..Default::default()
    }
}

/// Linear layer whose weight is orthogonal with `gain` and bias zero (SB3's head init: small
/// gain for the policy mean so initial actions are near zero).
fn head_linear(p: nn::Path, in_dim: i64, out_dim: i64, gain: f64) -> nn::Linear {
    nn::linear(
        p,
        in_dim,
        out_dim,
        nn::LinearConfig {
            ws_init: nn::Init::Orthogonal { gain },
            bs_init: Some(nn::Init::Const(0.0)),
            bias: true,
        },
    )
}

/// Fully connected ReLU layers named `fc0, fc1, ...` under `p`.
fn mlp_layers(p: &nn::Path, in_dim: i64, widths: &[i64]) -> (Vec<nn::Linear>, i64) {
    let mut dim = in_dim;
    let layers = widths
        .iter()
        .enumerate()
        .map(|(i, &w)| {
            let l = nn::linear(p / format!("fc{i}"), dim, w, Default::default());
            dim = w;
            l
        })
        .collect();
    (layers, dim)
}

fn relu_stack(layers: &[nn::Linear], xs: &Tensor) -> Tensor {
    layers
        .iter()
        .fold(xs.shallow_clone(), |x, l| l.forward(&x).relu())
}

/// The shared trunk: observation rows `[N, D]` to features `[N, F]`.
#[derive(Debug)]
pub struct Trunk {
    obs: ObsShape,
    convs: Vec<(nn::Conv2D, Option<nn::BatchNorm>)>,
    fcs: Vec<nn::Linear>,
    fc_bn: Option<nn::BatchNorm>,
    dropout: f64,
    out_dim: i64,
}

impl Trunk {
    /// Builds the trunk under `p` (`p / "conv0"`, `p / "conv0_bn"`, `p / "fc0"`, `p / "fc_bn"`).
    pub fn new(p: &nn::Path, obs: ObsShape, config: &NetConfig) -> Result<Self, NetError> {
        config.validate()?;
        obs.validate()?;
        let mut convs = Vec::new();
        let fc_in = match (&config.trunk, obs) {
            (TrunkConfig::Mlp { .. }, obs) => obs.flat_dim(),
            (
                TrunkConfig::Cnn { convs: layers, .. },
                ObsShape::Raster {
                    channels,
                    height,
                    width,
                    extra,
                },
            ) => {
                if channels <= 0 || height <= 0 || width <= 0 || extra < 0 {
                    return Err(NetError::Config(format!("bad raster shape {obs:?}")));
                }
                let shapes = conv_shapes(layers, (channels, height, width));
                for (i, layer) in layers.iter().enumerate() {
                    let (c, h, w) = shapes[i];
                    if !(1..=MAX_LAYER_WIDTH).contains(&layer.out_channels)
                        || layer.kernel <= 0
                        || layer.stride <= 0
                    {
                        return Err(NetError::Config(format!("bad conv layer {i}: {layer:?}")));
                    }
                    if layer.kernel > h || layer.kernel > w {
                        return Err(NetError::Config(format!(
                            "conv layer {i} (kernel {}) does not fit a {h}x{w} input",
                            layer.kernel
                        )));
                    }
                    let conv_cfg = nn::ConvConfig {
                        stride: layer.stride,
                        bias: !config.batch_norm,
                        ..Default::default()
                    };
                    let conv = nn::conv2d(
                        p / format!("conv{i}"),
                        c,
                        layer.out_channels,
                        layer.kernel,
                        conv_cfg,
                    );
                    let bn = config.batch_norm.then(|| {
                        nn::batch_norm2d(p / format!("conv{i}_bn"), layer.out_channels, bn_config())
                    });
                    convs.push((conv, bn));
                }
                let (c, h, w) = shapes[layers.len()];
                c * h * w + extra
            }
            (TrunkConfig::Cnn { .. }, ObsShape::Vector { .. }) => {
                return Err(NetError::Config(
                    "a CNN trunk needs a raster observation".into(),
                ));
            }
        };
        let (fcs, out_dim) = mlp_layers(p, fc_in, config.trunk.hidden());
        let fc_bn = config
            .batch_norm
            .then(|| nn::batch_norm1d(p / "fc_bn", out_dim, bn_config()));
        Ok(Trunk {
            obs,
            convs,
            fcs,
            fc_bn,
            dropout: config.dropout,
            out_dim,
        })
    }

    /// Feature size `F`.
    pub fn out_dim(&self) -> i64 {
        self.out_dim
    }

    /// Checks `xs` against the observation shape and the batch norm's batch-size need.
    pub fn check_input(&self, xs: &Tensor, train: bool) -> Result<(), NetError> {
        let size = xs.size();
        let flat = self.obs.flat_dim();
        let ok_shape = match (size.as_slice(), self.obs) {
            ([_, d], _) => *d == flat,
            (
                [_, c, h, w],
                ObsShape::Raster {
                    channels,
                    height,
                    width,
                    extra: 0,
                },
            ) => (*c, *h, *w) == (channels, height, width) && !self.convs.is_empty(),
            _ => false,
        };
        if !ok_shape || size[0] == 0 {
            return Err(NetError::Input {
                name: "obs",
                expected: format!("[N >= 1, {flat}] for {:?}", self.obs),
                got: format!("{size:?}"),
            });
        }
        if xs.kind() != Kind::Float {
            return Err(NetError::Input {
                name: "obs",
                expected: "a Float tensor".into(),
                got: format!("{:?}", xs.kind()),
            });
        }
        let has_bn = self.fc_bn.is_some();
        if train && has_bn && size[0] < 2 {
            return Err(NetError::Input {
                name: "obs",
                expected: "at least 2 rows in training mode (batch norm)".into(),
                got: format!("{size:?}"),
            });
        }
        Ok(())
    }
}

impl ModuleT for Trunk {
    /// Features of observation rows; panics on a bad shape (the public methods of
    /// [`ActorCritic`] check first and return an error).
    fn forward_t(&self, xs: &Tensor, train: bool) -> Tensor {
        let x = match self.obs {
            ObsShape::Raster {
                channels,
                height,
                width,
                extra,
            } if !self.convs.is_empty() => {
                let n = xs.size()[0];
                let pixels = channels * height * width;
                let (image, vector) = if xs.dim() == 4 {
                    (xs.shallow_clone(), None)
                } else {
                    let image = xs
                        .narrow(1, 0, pixels)
                        .reshape([n, channels, height, width]);
                    (image, (extra > 0).then(|| xs.narrow(1, pixels, extra)))
                };
                let mut x = image;
                for (conv, bn) in &self.convs {
                    x = conv.forward(&x);
                    if let Some(bn) = bn {
                        x = bn.forward_t(&x, train);
                    }
                    x = x.relu();
                }
                let x = x.flatten(1, -1);
                match vector {
                    Some(v) => Tensor::cat(&[x, v], 1),
                    None => x,
                }
            }
            _ if xs.dim() == 2 => xs.shallow_clone(),
            _ => xs.flatten(1, -1),
        };
        let last = self.fcs.len() - 1;
        self.fcs.iter().enumerate().fold(x, |x, (i, fc)| {
            let mut x = fc.forward(&x);
            if i == last
                && let Some(bn) = &self.fc_bn
            {
                x = bn.forward_t(&x, train);
            }
            let x = x.relu();
            // Dropout is the identity outside training (skipped: one op less per layer).
            if train && self.dropout > 0.0 {
                x.dropout(self.dropout, train)
            } else {
                x
            }
        })
    }
}

/// A diagonal Gaussian over actions, `[N, A]` means and log-stds.
#[derive(Debug)]
pub struct DiagGaussian {
    /// Means `[N, A]`.
    pub mean: Tensor,
    /// Log standard deviations `[N, A]` (already clamped).
    pub log_std: Tensor,
}

impl DiagGaussian {
    /// `log pi(a|s)` summed over action dimensions: `[N]`.
    pub fn log_prob(&self, actions: &Tensor) -> Tensor {
        let z = (actions - &self.mean) * (-&self.log_std).exp();
        (z.square() * -0.5 - &self.log_std - HALF_LN_2PI).sum_dim_intlist(-1, false, Kind::Float)
    }

    /// Entropy summed over action dimensions: `sum(0.5 + ln(2 pi)/2 + log_std)`, `[N]`.
    pub fn entropy(&self) -> Tensor {
        (&self.log_std + 0.5 + HALF_LN_2PI).sum_dim_intlist(-1, false, Kind::Float)
    }

    /// `mean + std * noise` for standard-normal `noise` of the same shape.
    pub fn sample_with(&self, noise: &Tensor) -> Tensor {
        &self.mean + self.log_std.exp() * noise
    }
}

/// Everything the network computes for a batch of observations.
#[derive(Debug)]
pub struct PolicyOutput {
    /// The action distribution.
    pub dist: DiagGaussian,
    /// `V(s)`, `[N]`.
    pub value: Tensor,
    /// Scores of the discrete head over the [`ActionGrid`], `[N, K]`, when configured.
    pub logits: Option<Tensor>,
}

/// The result of [`ActorCritic::act`]; computed without gradient.
#[derive(Debug)]
pub struct ActOutput {
    /// The sampled (or mean) action `[N, 2]`, unclipped: what `log pi` refers to and what A2C
    /// stores (the learners evaluate `log pi` again, with gradient, when they learn).
    pub action: Tensor,
    /// `action` clipped to `[-1, 1]`, what the environment receives.
    pub env_action: Tensor,
    /// `V(s)`, `[N]`.
    pub value: Tensor,
}

impl ActOutput {
    /// The environment actions as rows `[steer, throttle]`.
    pub fn env_action_rows(&self) -> Result<Vec<[f32; 2]>, NetError> {
        let flat: Vec<f32> = Vec::try_from(&self.env_action.flatten(0, -1))?;
        Ok(flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
    }
}

/// `log pi`, entropy and value of given actions from one forward pass (so that training-mode
/// dropout masks agree between the terms of a loss).
#[derive(Debug)]
pub struct ActionEvaluation {
    /// The action distribution (for the log-probability of other actions of the same rows).
    pub dist: DiagGaussian,
    /// `log pi(a|s)`, `[N]`.
    pub log_prob: Tensor,
    /// Policy entropy `H(pi(.|s))`, `[N]`.
    pub entropy: Tensor,
    /// `V(s)`, `[N]`.
    pub value: Tensor,
    /// Discrete-head scores `[N, K]`, when configured.
    pub logits: Option<Tensor>,
}

/// The actor-critic network (see the [module documentation](self)).
#[derive(Debug)]
pub struct ActorCritic {
    config: NetConfig,
    trunk: Trunk,
    actor: Vec<nn::Linear>,
    mean: nn::Linear,
    log_std: Tensor,
    critic: Vec<nn::Linear>,
    value: nn::Linear,
    discrete: Option<(Vec<nn::Linear>, nn::Linear)>,
}

impl ActorCritic {
    /// Builds the network under `p`: `p / "trunk"`, `p / "actor"`, `p / "critic"` and, with an
    /// action grid, `p / "discrete"`. Weights are drawn from libtorch's global generator, so
    /// `tch::manual_seed(seed)` before this call fixes them.
    pub fn new(p: &nn::Path, obs: ObsShape, config: &NetConfig) -> Result<Self, NetError> {
        let trunk = Trunk::new(&(p / "trunk"), obs, config)?;
        let features = trunk.out_dim();
        let pa = p / "actor";
        let (actor, a_dim) = mlp_layers(&pa, features, &config.actor_hidden);
        let mean = head_linear(&pa / "mean", a_dim, ACTION_DIM, 0.01);
        let log_std = pa.var(
            "log_std",
            &[ACTION_DIM],
            nn::Init::Const(config.init_log_std),
        );
        let pc = p / "critic";
        let (critic, c_dim) = mlp_layers(&pc, features, &config.critic_hidden);
        let value = head_linear(&pc / "value", c_dim, 1, 1.0);
        let discrete = config.action_grid.as_ref().map(|grid| {
            let pd = p / "discrete";
            let (layers, d_dim) = mlp_layers(&pd, features, &config.actor_hidden);
            let logits = head_linear(&pd / "logits", d_dim, grid.len() as i64, 0.01);
            (layers, logits)
        });
        Ok(ActorCritic {
            config: config.clone(),
            trunk,
            actor,
            mean,
            log_std,
            critic,
            value,
            discrete,
        })
    }

    /// The configuration the network was built with.
    pub fn config(&self) -> &NetConfig {
        &self.config
    }

    /// The discrete action grid, when the network has a discrete head.
    pub fn action_grid(&self) -> Option<&ActionGrid> {
        self.config.action_grid.as_ref()
    }

    /// One forward pass: distribution, value and discrete scores. `train` switches dropout and
    /// batch-norm batch statistics on; acting, evaluation and targets pass `false`.
    pub fn forward_t(&self, obs: &Tensor, train: bool) -> Result<PolicyOutput, NetError> {
        self.trunk.check_input(obs, train)?;
        let features = self.trunk.forward_t(obs, train);
        let mut mean = self.mean.forward(&relu_stack(&self.actor, &features));
        if self.config.bounded_mean {
            mean = mean.tanh();
        }
        let [lo, hi] = self.config.log_std_bounds;
        let log_std = self.log_std.clamp(lo, hi).expand_as(&mean);
        let value = self
            .value
            .forward(&relu_stack(&self.critic, &features))
            .squeeze_dim(-1);
        let logits = self
            .discrete
            .as_ref()
            .map(|(layers, head)| head.forward(&relu_stack(layers, &features)));
        Ok(PolicyOutput {
            dist: DiagGaussian { mean, log_std },
            value,
            logits,
        })
    }

    /// Chooses actions in evaluation mode and without gradient: the mean when `deterministic`
    /// (BC, evaluation, the Expert of A2CfDoC if so configured), otherwise a sample whose
    /// standard-normal noise is drawn from `rng` (Box-Muller on its `f64`s), so sampling is
    /// reproducible from the run's seeded generator on any device and independent of
    /// libtorch's global generator. `rng` is untouched when `deterministic`.
    pub fn act<R: Rng + ?Sized>(
        &self,
        obs: &Tensor,
        deterministic: bool,
        rng: &mut R,
    ) -> Result<ActOutput, NetError> {
        self.trunk.check_input(obs, false)?;
        let rows = obs.size()[0] as usize;
        let noise = (!deterministic).then(|| standard_normal(rng, rows * ACTION_DIM as usize));
        self.act_with_noise(obs, noise.as_deref())
    }

    /// [`ActorCritic::act`] with the standard-normal noise given (`[N, 2]` row-major), or the
    /// mean for `None`: for callers that draw the noise of several steps up front (A2CfDoC's
    /// Explorer and Expert act on two threads from one generator).
    pub fn act_with_noise(
        &self,
        obs: &Tensor,
        noise: Option<&[f32]>,
    ) -> Result<ActOutput, NetError> {
        let _guard = tch::no_grad_guard();
        let out = self.forward_t(obs, false)?;
        let action = match noise {
            None => out.dist.mean.shallow_clone(),
            Some(noise) => {
                let size = out.dist.mean.size();
                if noise.len() as i64 != size[0] * size[1] {
                    return Err(NetError::Input {
                        name: "noise",
                        expected: format!("{} values ({size:?})", size[0] * size[1]),
                        got: format!("{} values", noise.len()),
                    });
                }
                let noise = Tensor::from_slice(noise)
                    .reshape(size)
                    .to_device(obs.device());
                out.dist.sample_with(&noise)
            }
        };
        let env_action = action.clamp(-1.0, 1.0);
        Ok(ActOutput {
            action,
            env_action,
            value: out.value,
        })
    }

    /// `log pi(actions|obs)` and the entropy, both `[N]`, with gradient.
    pub fn log_prob_entropy(
        &self,
        obs: &Tensor,
        actions: &Tensor,
        train: bool,
    ) -> Result<(Tensor, Tensor), NetError> {
        let e = self.evaluate_actions(obs, actions, train)?;
        Ok((e.log_prob, e.entropy))
    }

    /// `V(obs)`, `[N]`, with gradient (wrap in `tch::no_grad` for targets).
    pub fn value(&self, obs: &Tensor, train: bool) -> Result<Tensor, NetError> {
        Ok(self.forward_t(obs, train)?.value)
    }

    /// `log pi(actions|obs)`, entropy, value and discrete scores from one forward pass, with
    /// gradient: the inputs of the A2C loss.
    pub fn evaluate_actions(
        &self,
        obs: &Tensor,
        actions: &Tensor,
        train: bool,
    ) -> Result<ActionEvaluation, NetError> {
        self.trunk.check_input(obs, train)?;
        let n = obs.size()[0];
        if actions.size() != [n, ACTION_DIM] || actions.kind() != Kind::Float {
            return Err(NetError::Input {
                name: "actions",
                expected: format!("Float [{n}, {ACTION_DIM}]"),
                got: format!("{:?} {:?}", actions.kind(), actions.size()),
            });
        }
        let out = self.forward_t(obs, train)?;
        Ok(ActionEvaluation {
            log_prob: out.dist.log_prob(actions),
            entropy: out.dist.entropy(),
            dist: out.dist,
            value: out.value,
            logits: out.logits,
        })
    }
}

/// `n` standard-normal draws from `rng` by the Box-Muller transform.
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R, n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        // 1 - u lies in (0, 1], so the log is finite.
        let u1: f64 = 1.0 - rng.random::<f64>();
        let u2: f64 = rng.random();
        let r = (-2.0 * u1.ln()).sqrt();
        let theta = std::f64::consts::TAU * u2;
        out.push((r * theta.cos()) as f32);
        out.push((r * theta.sin()) as f32);
    }
    out.truncate(n);
    out
}

/// Name, shape and kind of every variable of a store, sorted by name.
fn signature(vars: &std::collections::HashMap<String, Tensor>) -> BTreeMap<String, String> {
    vars.iter()
        .map(|(k, t)| (k.clone(), format!("{:?} {:?}", t.kind(), t.size())))
        .collect()
}

/// Describes the differences between two signatures, or `None` when they agree.
fn diff(ours: &BTreeMap<String, String>, theirs: &BTreeMap<String, String>) -> Option<String> {
    let a: BTreeSet<&String> = ours.keys().collect();
    let b: BTreeSet<&String> = theirs.keys().collect();
    let mut parts = Vec::new();
    let missing: Vec<_> = a.difference(&b).collect();
    if !missing.is_empty() {
        parts.push(format!("missing {missing:?}"));
    }
    let extra: Vec<_> = b.difference(&a).collect();
    if !extra.is_empty() {
        parts.push(format!("unexpected {extra:?}"));
    }
    for name in a.intersection(&b) {
        if ours[*name] != theirs[*name] {
            parts.push(format!(
                "{name}: network has {}, source has {}",
                ours[*name], theirs[*name]
            ));
        }
    }
    (!parts.is_empty()).then(|| parts.join("; "))
}

/// Writes every variable of `vs` (batch-norm running statistics included) to `path`, which
/// must end in `.safetensors`. The file is written beside the target and renamed into place, so
/// a crash never leaves a half-written checkpoint under the final name.
pub fn save_weights(vs: &nn::VarStore, path: &Path) -> Result<(), NetError> {
    let write_err = |detail: String| NetError::Write {
        path: path.display().to_string(),
        detail,
    };
    if path.extension().and_then(|e| e.to_str()) != Some("safetensors") {
        return Err(write_err("the file name must end in .safetensors".into()));
    }
    // tch picks the format from the extension, so the temporary name keeps it.
    let tmp = path.with_extension("tmp.safetensors");
    let result = vs
        .save(&tmp)
        .map_err(|e| e.to_string())
        .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| e.to_string()));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(write_err)
}

/// Loads `path` (`.safetensors`) into `vs`. The file must hold exactly the store's variables
/// with the same shapes and kinds: a missing, extra or reshaped tensor is an error that names
/// it, and `vs` is unchanged on any error.
pub fn load_weights(vs: &mut nn::VarStore, path: &Path) -> Result<(), NetError> {
    let origin = path.display().to_string();
    let tensors = Tensor::read_safetensors(path).map_err(|source| NetError::Checkpoint {
        path: origin.clone(),
        source,
    })?;
    let file: std::collections::HashMap<String, Tensor> = tensors.into_iter().collect();
    let ours = vs.variables();
    if let Some(detail) = diff(&signature(&ours), &signature(&file)) {
        return Err(NetError::Mismatch { origin, detail });
    }
    tch::no_grad(|| {
        for (name, mut var) in ours {
            var.f_copy_(&file[&name])?;
        }
        Ok::<(), TchError>(())
    })?;
    Ok(())
}

/// Copies every variable of `src` into `dst` (batch-norm running statistics included), both
/// built by the same constructor: A2CfDoC's `theta_Expert <- theta_Explorer` (Algorithm 1,
/// line 18). Unlike a bare `VarStore::copy`, a name only in `src` or a shape difference (which
/// `copy_` would broadcast silently) is an error; `dst` is unchanged on any error.
pub fn copy_weights(dst: &mut nn::VarStore, src: &nn::VarStore) -> Result<(), NetError> {
    if let Some(detail) = diff(&signature(&dst.variables()), &signature(&src.variables())) {
        return Err(NetError::Mismatch {
            origin: "the source store".into(),
            detail,
        });
    }
    dst.copy(src)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use tch::Device;

    fn vector_net(config: &NetConfig, dim: i64) -> (nn::VarStore, ActorCritic) {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ActorCritic::new(&vs.root(), ObsShape::Vector { dim }, config).unwrap();
        (vs, net)
    }

    fn small_cnn() -> NetConfig {
        NetConfig {
            trunk: TrunkConfig::Cnn {
                convs: vec![
                    ConvLayer {
                        out_channels: 4,
                        kernel: 3,
                        stride: 2,
                    },
                    ConvLayer {
                        out_channels: 8,
                        kernel: 3,
                        stride: 1,
                    },
                ],
                hidden: vec![16],
            },
            actor_hidden: vec![8],
            critic_hidden: vec![8],
            action_grid: Some(ActionGrid::default()),
            ..NetConfig::default()
        }
    }

    const RASTER: ObsShape = ObsShape::Raster {
        channels: 2,
        height: 11,
        width: 9,
        extra: 3,
    };

    #[test]
    fn parameter_names_are_the_checkpoint_format() {
        let vs = nn::VarStore::new(Device::Cpu);
        let _net = ActorCritic::new(&vs.root(), RASTER, &small_cnn()).unwrap();
        let names: BTreeSet<String> = vs.variables().into_keys().collect();
        for name in [
            "trunk.conv0.weight",
            "trunk.conv0_bn.weight",
            "trunk.conv0_bn.running_mean",
            "trunk.conv1_bn.running_var",
            "trunk.fc0.weight",
            "trunk.fc_bn.bias",
            "actor.fc0.weight",
            "actor.mean.weight",
            "actor.mean.bias",
            "actor.log_std",
            "critic.fc0.weight",
            "critic.value.weight",
            "discrete.fc0.weight",
            "discrete.logits.weight",
        ] {
            assert!(names.contains(name), "{name} missing from {names:?}");
        }
        // With batch norm the conv bias is redundant and absent.
        assert!(!names.contains("trunk.conv0.bias"));
        assert!(names.iter().all(|n| !n.contains("__")), "{names:?}");
    }

    #[test]
    fn cnn_shapes_with_extra_vector_and_4d_input() {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ActorCritic::new(&vs.root(), RASTER, &small_cnn()).unwrap();
        let xs = Tensor::randn([5, RASTER.flat_dim()], (Kind::Float, Device::Cpu));
        let out = net.forward_t(&xs, true).unwrap();
        assert_eq!(out.dist.mean.size(), [5, 2]);
        assert_eq!(out.dist.log_std.size(), [5, 2]);
        assert_eq!(out.value.size(), [5]);
        assert_eq!(out.logits.unwrap().size(), [5, 15]);
        // A 4-D raster is accepted only when there is no extra vector.
        let img = Tensor::randn([5, 2, 11, 9], (Kind::Float, Device::Cpu));
        assert!(matches!(
            net.forward_t(&img, false),
            Err(NetError::Input { .. })
        ));
        let no_extra = ObsShape::Raster {
            channels: 2,
            height: 11,
            width: 9,
            extra: 0,
        };
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ActorCritic::new(&vs.root(), no_extra, &small_cnn()).unwrap();
        let a = net.forward_t(&img, false).unwrap().value;
        let b = net.forward_t(&img.flatten(1, -1), false).unwrap().value;
        assert!(a.allclose(&b, 1e-6, 1e-6, false));
    }

    #[test]
    fn config_errors_are_reported_not_panics() {
        let vs = nn::VarStore::new(Device::Cpu);
        let root = vs.root();
        let err = ActorCritic::new(&root, ObsShape::Vector { dim: 4 }, &small_cnn()).unwrap_err();
        assert!(err.to_string().contains("raster"), "{err}");
        let tiny = ObsShape::Raster {
            channels: 1,
            height: 3,
            width: 3,
            extra: 0,
        };
        let err = ActorCritic::new(&root, tiny, &small_cnn()).unwrap_err();
        assert!(err.to_string().contains("does not fit"), "{err}");
        let bad = NetConfig {
            dropout: 1.0,
            ..NetConfig::mlp(8)
        };
        assert!(ActorCritic::new(&root, ObsShape::Vector { dim: 4 }, &bad).is_err());
    }

    /// A kernel whose output size would overflow `i64` (`h - kernel`) is refused by the layer
    /// checks, not a panic in the shape arithmetic that runs before them.
    #[test]
    fn extreme_kernels_are_reported_not_overflows() {
        let vs = nn::VarStore::new(Device::Cpu);
        let raster = ObsShape::Raster {
            channels: 1,
            height: 32,
            width: 32,
            extra: 0,
        };
        for (i, kernel) in [i64::MAX, i64::MIN, 0, -1, 33].into_iter().enumerate() {
            let conv = |kernel| ConvLayer {
                out_channels: 4,
                kernel,
                stride: 1,
            };
            let config = NetConfig {
                trunk: TrunkConfig::Cnn {
                    convs: vec![conv(3), conv(kernel)],
                    hidden: vec![8],
                },
                ..NetConfig::mlp(8)
            };
            let err = ActorCritic::new(&(vs.root() / i), raster, &config).unwrap_err();
            assert!(
                err.to_string().contains("conv layer 1"),
                "kernel {kernel}: {err}"
            );
        }
    }

    #[test]
    fn input_errors_are_reported_not_panics() {
        let (_vs, net) = vector_net(&NetConfig::mlp(8), 4);
        let cpu = (Kind::Float, Device::Cpu);
        assert!(net.forward_t(&Tensor::zeros([3, 5], cpu), false).is_err());
        assert!(net.forward_t(&Tensor::zeros([0, 4], cpu), false).is_err());
        assert!(
            net.forward_t(&Tensor::zeros([3, 4], (Kind::Double, Device::Cpu)), false)
                .is_err()
        );
        // Batch norm cannot train on one row; evaluation can.
        let one = Tensor::zeros([1, 4], cpu);
        let err = net.forward_t(&one, true).unwrap_err();
        assert!(err.to_string().contains("at least 2 rows"), "{err}");
        assert!(net.forward_t(&one, false).is_ok());
        let obs = Tensor::zeros([3, 4], cpu);
        assert!(
            net.evaluate_actions(&obs, &Tensor::zeros([3, 3], cpu), false)
                .is_err()
        );
    }

    #[test]
    fn gaussian_log_prob_and_entropy_match_closed_form() {
        let mean = Tensor::from_slice(&[0.0f32, 1.0]).reshape([1, 2]);
        let log_std = Tensor::from_slice(&[0.0f32, (2.0f32).ln()]).reshape([1, 2]);
        let d = DiagGaussian { mean, log_std };
        let a = Tensor::from_slice(&[1.0f32, 0.0]).reshape([1, 2]);
        // Dim 0: N(0, 1) at 1; dim 1: N(1, 4) at 0.
        let expect = (-0.5 - HALF_LN_2PI) + (-0.5 * 0.25 - 2f64.ln() - HALF_LN_2PI);
        assert!((d.log_prob(&a).double_value(&[0]) - expect).abs() < 1e-6);
        let h = 2.0 * (0.5 + HALF_LN_2PI) + 2f64.ln();
        assert!((d.entropy().double_value(&[0]) - h).abs() < 1e-6);
    }

    #[test]
    fn act_deterministic_is_the_clipped_mean_and_sampling_follows_rng() {
        let (_vs, net) = vector_net(&NetConfig::mlp(8), 4);
        let obs = Tensor::randn([6, 4], (Kind::Float, Device::Cpu));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let det = net.act(&obs, true, &mut rng).unwrap();
        let mean = net.forward_t(&obs, false).unwrap().dist.mean;
        assert!(det.action.allclose(&mean, 1e-6, 1e-6, false));
        assert!(!det.action.requires_grad());
        // The deterministic path draws nothing.
        assert_eq!(rng, ChaCha8Rng::seed_from_u64(1));
        let a = net
            .act(&obs, false, &mut ChaCha8Rng::seed_from_u64(9))
            .unwrap();
        let b = net
            .act(&obs, false, &mut ChaCha8Rng::seed_from_u64(9))
            .unwrap();
        let c = net
            .act(&obs, false, &mut ChaCha8Rng::seed_from_u64(10))
            .unwrap();
        assert!(a.action.equal(&b.action));
        assert!(!a.action.equal(&c.action));
        let rows = a.env_action_rows().unwrap();
        assert_eq!(rows.len(), 6);
        assert!(rows.iter().flatten().all(|x| (-1.0..=1.0).contains(x)));
        // The action is the unclipped sample, the env action its clip, the value V(s).
        assert!(a.env_action.equal(&a.action.clamp(-1.0, 1.0)));
        assert!(a.value.equal(&net.value(&obs, false).unwrap().detach()));
    }

    #[test]
    fn box_muller_moments() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let x = standard_normal(&mut rng, 20_001);
        assert_eq!(x.len(), 20_001);
        let n = x.len() as f64;
        let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.05, "{var}");
    }

    #[test]
    fn log_std_is_state_independent_and_clamped() {
        let config = NetConfig {
            init_log_std: -9.0,
            ..NetConfig::mlp(8)
        };
        let (_vs, net) = vector_net(&config, 4);
        let obs = Tensor::randn([3, 4], (Kind::Float, Device::Cpu));
        let out = net.forward_t(&obs, false).unwrap();
        let ls: Vec<f32> = Vec::try_from(&out.dist.log_std.flatten(0, -1)).unwrap();
        assert!(ls.iter().all(|&v| v == -5.0), "{ls:?}");
    }

    #[test]
    fn gradients_reach_every_trainable_variable() {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ActorCritic::new(&vs.root(), RASTER, &small_cnn()).unwrap();
        let obs = Tensor::randn([4, RASTER.flat_dim()], (Kind::Float, Device::Cpu));
        let actions = Tensor::randn([4, 2], (Kind::Float, Device::Cpu));
        let e = net.evaluate_actions(&obs, &actions, true).unwrap();
        let loss = e.log_prob.sum(Kind::Float)
            + e.entropy.sum(Kind::Float)
            + e.value.sum(Kind::Float)
            + e.logits.unwrap().sum(Kind::Float);
        loss.backward();
        for (name, t) in vs.variables() {
            if t.requires_grad() {
                let g = t.grad();
                assert!(g.defined(), "{name} has no gradient");
            }
        }
    }

    #[test]
    fn save_load_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("net.safetensors");
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ActorCritic::new(&vs.root(), RASTER, &small_cnn()).unwrap();
        // Move the batch-norm running statistics off their initial values.
        let obs = Tensor::randn([4, RASTER.flat_dim()], (Kind::Float, Device::Cpu));
        let _ = net.forward_t(&obs, true).unwrap();
        save_weights(&vs, &path).unwrap();
        assert!(!dir.path().join("net.tmp.safetensors").exists());
        let mut vs2 = nn::VarStore::new(Device::Cpu);
        let net2 = ActorCritic::new(&vs2.root(), RASTER, &small_cnn()).unwrap();
        load_weights(&mut vs2, &path).unwrap();
        let (a, b) = (vs.variables(), vs2.variables());
        assert_eq!(a.len(), b.len());
        for (name, t) in &a {
            assert!(t.equal(&b[name]), "{name} differs after load");
        }
        let va = net.value(&obs, false).unwrap();
        let vb = net2.value(&obs, false).unwrap();
        assert!(va.equal(&vb));
        assert!(save_weights(&vs, &dir.path().join("net.pt")).is_err());
        let err = save_weights(&vs, &dir.path().join("absent/net.safetensors")).unwrap_err();
        assert!(matches!(err, NetError::Write { .. }), "{err:?}");
    }

    #[test]
    fn corrupt_or_mismatched_checkpoints_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("good.safetensors");
        let vs = nn::VarStore::new(Device::Cpu);
        let _net =
            ActorCritic::new(&vs.root(), ObsShape::Vector { dim: 4 }, &NetConfig::mlp(8)).unwrap();
        save_weights(&vs, &good).unwrap();
        let bytes = std::fs::read(&good).unwrap();

        let mut target = nn::VarStore::new(Device::Cpu);
        let _t = ActorCritic::new(
            &target.root(),
            ObsShape::Vector { dim: 4 },
            &NetConfig::mlp(8),
        )
        .unwrap();
        let before: Vec<(String, Tensor)> = target
            .variables()
            .into_iter()
            .map(|(k, v)| (k, v.copy()))
            .collect();

        let cases: Vec<(&str, Vec<u8>)> = vec![
            ("truncated", bytes[..bytes.len() / 2].to_vec()),
            ("garbage", b"not a checkpoint at all".to_vec()),
            ("empty", Vec::new()),
            ("header_only", bytes[..12].to_vec()),
        ];
        for (name, data) in cases {
            let p = dir.path().join(format!("{name}.safetensors"));
            std::fs::write(&p, data).unwrap();
            let err = load_weights(&mut target, &p).unwrap_err();
            assert!(
                matches!(err, NetError::Checkpoint { .. }),
                "{name}: {err:?}"
            );
            assert!(err.to_string().contains(&format!("{name}.safetensors")));
        }
        let err = load_weights(&mut target, &dir.path().join("absent.safetensors")).unwrap_err();
        assert!(matches!(err, NetError::Checkpoint { .. }), "{err:?}");

        // A checkpoint of a wider network: same names, other shapes.
        let wide = dir.path().join("wide.safetensors");
        let vs_wide = nn::VarStore::new(Device::Cpu);
        let _w = ActorCritic::new(
            &vs_wide.root(),
            ObsShape::Vector { dim: 4 },
            &NetConfig::mlp(16),
        )
        .unwrap();
        save_weights(&vs_wide, &wide).unwrap();
        let err = load_weights(&mut target, &wide).unwrap_err();
        assert!(err.to_string().contains("trunk.fc0.weight"), "{err}");
        // A checkpoint with a discrete head has unexpected names.
        let grid = dir.path().join("grid.safetensors");
        let vs_grid = nn::VarStore::new(Device::Cpu);
        let cfg = NetConfig {
            action_grid: Some(ActionGrid::default()),
            ..NetConfig::mlp(8)
        };
        let _g = ActorCritic::new(&vs_grid.root(), ObsShape::Vector { dim: 4 }, &cfg).unwrap();
        save_weights(&vs_grid, &grid).unwrap();
        let err = load_weights(&mut target, &grid).unwrap_err();
        assert!(err.to_string().contains("unexpected"), "{err}");
        // Nothing was changed by the failed loads.
        let after = target.variables();
        for (name, t) in before {
            assert!(t.equal(&after[&name]), "{name} changed");
        }
    }

    #[test]
    fn copy_weights_makes_expert_equal_to_explorer() {
        let config = small_cnn();
        let explorer_vs = nn::VarStore::new(Device::Cpu);
        let explorer = ActorCritic::new(&explorer_vs.root(), RASTER, &config).unwrap();
        let mut expert_vs = nn::VarStore::new(Device::Cpu);
        let expert = ActorCritic::new(&expert_vs.root(), RASTER, &config).unwrap();
        let obs = Tensor::randn([4, RASTER.flat_dim()], (Kind::Float, Device::Cpu));
        // Train-mode forward updates the explorer's running statistics.
        let _ = explorer.forward_t(&obs, true).unwrap();
        assert!(
            !explorer
                .value(&obs, false)
                .unwrap()
                .equal(&expert.value(&obs, false).unwrap())
        );
        copy_weights(&mut expert_vs, &explorer_vs).unwrap();
        for (name, t) in explorer_vs.variables() {
            assert!(t.equal(&expert_vs.variables()[&name]), "{name}");
        }
        let a = explorer.forward_t(&obs, false).unwrap();
        let b = expert.forward_t(&obs, false).unwrap();
        assert!(a.value.equal(&b.value));
        assert!(a.dist.mean.equal(&b.dist.mean));
        // The copy is by value: changing the explorer later leaves the expert alone.
        tch::no_grad(|| {
            let _ = explorer_vs.variables()["actor.log_std"]
                .shallow_clone()
                .fill_(0.3);
        });
        assert!(
            !explorer_vs.variables()["actor.log_std"]
                .equal(&expert_vs.variables()["actor.log_std"])
        );
        // Stores from different constructors are refused.
        let other_vs = nn::VarStore::new(Device::Cpu);
        let _o = ActorCritic::new(
            &other_vs.root(),
            ObsShape::Vector { dim: 4 },
            &NetConfig::mlp(8),
        )
        .unwrap();
        let err = copy_weights(&mut expert_vs, &other_vs).unwrap_err();
        assert!(matches!(err, NetError::Mismatch { .. }), "{err}");
    }

    #[test]
    fn action_grid_indexing() {
        let g = ActionGrid::default();
        assert_eq!(g.len(), 15);
        assert_eq!(g.action(0), [-1.0, -1.0]);
        assert_eq!(g.action(7), [0.0, 0.0]);
        assert_eq!(g.action(14), [1.0, 1.0]);
        for k in 0..g.len() {
            assert_eq!(g.nearest(g.action(k)), k);
        }
        assert_eq!(g.nearest([0.3, 0.8]), 3 * 3 + 2);
        assert_eq!(g.nearest([-0.25, -0.5]), 3); // ties go to the lower value: (-0.5, -1)
    }

    #[test]
    fn config_serde_round_trip_and_defaults() {
        let c = NetConfig {
            action_grid: Some(ActionGrid::default()),
            ..NetConfig::default()
        };
        let s = serde_json::to_string(&c).unwrap();
        let back: NetConfig = serde_json::from_str(&s).unwrap();
        assert_eq!(back, c);
        let partial: NetConfig =
            serde_json::from_str(r#"{"trunk": {"kind": "mlp", "hidden": [64]}}"#).unwrap();
        assert_eq!(partial.trunk, TrunkConfig::Mlp { hidden: vec![64] });
        assert_eq!(partial.dropout, NetConfig::default().dropout);
        assert!(serde_json::from_str::<NetConfig>(r#"{"dropot": 0.1}"#).is_err());
    }
}
