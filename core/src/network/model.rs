//! The network of the paper (burn): a piano-roll CNN and a metric CNN feed two stacked LSTMs
//! and a linear layer that outputs 8 joints x (x, y) per frame, or, with the 3-D head
//! ([`OutputSpace::Body3d`]), the same 8 joints x (x, y, z) of the seated body.
//!
//! Two forward paths compute the same numbers: [`PianistNet::forward_sequence`] runs batches
//! of frame sequences (training, offline generation) and [`PianistNet::step`] one frame with
//! the LSTM state carried between calls (live).

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{
    BatchNorm, BatchNormConfig, LeakyRelu, LeakyReluConfig, Linear, LinearConfig, Lstm, LstmConfig,
    LstmState,
};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::input::window::{METRIC_ROWS, PITCHES, WINDOW_FRAMES};
use crate::skeleton::Pose;

/// Burn's backends draw initial weights from one random generator per process, so a seeded
/// initialization repeats only if no other one draws between its seed and its draws: every
/// initialization takes this lock (tests initialize networks on parallel threads).
static INIT_DRAWS: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Makes every lazy parameter draw its initial values now (see [`ModelConfig::init`]).
struct DrawNow;

impl burn::module::ModuleVisitor for DrawNow {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// The device inference tensors run on (burn's NdArray CPU backend). Inference of the default
/// network runs on `crate::network::fast` anyway; this is the burn path for the other configurations.
pub fn default_device() -> Device {
    #[allow(deprecated)] // NdArray is the backend this project was asked to default to.
    Device::ndarray()
}

/// The device training runs on: burn's Flex CPU backend when the `flex` feature is on (the
/// default build), else [`default_device`]. Flex trains several times faster than NdArray here:
/// burn-ndarray's transposed convolution, the input gradient of the second convolution, is a
/// direct loop over every input pixel and kernel tap, where Flex uses an im2col product
/// (see the README's speed section for the profile). Training moves the model here and back.
pub fn training_device() -> Device {
    #[cfg(feature = "flex")]
    {
        Device::flex()
    }
    #[cfg(not(feature = "flex"))]
    {
        default_device()
    }
}

/// The backend of [`training_device`], for reports: `"flex"` or `"ndarray"`.
pub fn training_backend_name() -> &'static str {
    if cfg!(feature = "flex") {
        "flex"
    } else {
        "ndarray"
    }
}

/// What the network's linear head outputs per frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutputSpace {
    /// The paper's output: 8 joints x (x, y) in per-piece normalized image coordinates,
    /// interleaved (16 values). Every model before the 3-D head is one.
    #[default]
    Image2d,
    /// The seated 3-D body: the 8 skeleton joints (in the 2-D joint order, body joints
    /// [`crate::body::JOINT3_OF_2D`]) x (x, y, z) in the world frame, relative to
    /// [`crate::body::fit::BODY_ORIGIN_M`] and divided by [`crate::body::fit::BODY_SCALE_M`]
    /// (24 values). No per-piece normalization: the body is already in metres.
    Body3d,
}

impl OutputSpace {
    /// Coordinates per joint: 2 or 3.
    pub fn coords(self) -> usize {
        match self {
            OutputSpace::Image2d => 2,
            OutputSpace::Body3d => 3,
        }
    }

    /// Values per frame: 16 or 24.
    pub fn values(self) -> usize {
        crate::skeleton::JOINT_COUNT * self.coords()
    }

    /// The name the command line and reports use (`image2d`, `body3d`).
    pub fn name(self) -> &'static str {
        match self {
            OutputSpace::Image2d => "image2d",
            OutputSpace::Body3d => "body3d",
        }
    }

    /// The normalized 2-D pose of one frame of output: the values themselves for a 2-D head;
    /// for a 3-D head the fitted body ([`crate::body::fit::fit_body_values`]) through the
    /// authors' camera, mapped to normalized coordinates by `plane`. Allocation-free (the live
    /// engine calls it per frame).
    pub fn normalized_pose(self, values: &[f32], plane: &crate::skeleton::ImagePlane) -> Pose {
        match self {
            OutputSpace::Image2d => Pose::from_interleaved(values),
            OutputSpace::Body3d => {
                let body = crate::body::fit::fit_body_values(values);
                plane.to_normalized(&crate::body::fit::project_body(&body))
            }
        }
    }
}

/// Largest number of values per frame of any output space (the 3-D head's 24).
pub const MAX_OUTPUT_VALUES: usize = 24;

/// Shape of the network; the default is the authors' published network plus the paper's
/// metric branch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ModelConfig {
    /// Piano-roll input channels (1 = key down; 2 adds a hand hint channel).
    pub roll_channels: usize,
    /// Channels of the first piano-roll convolution (5x5).
    pub conv1_channels: usize,
    /// Channels of the second piano-roll convolution (5x5).
    pub conv2_channels: usize,
    /// Kernel and stride of the first max pool (pitch, time), ceil mode.
    pub pool1: [usize; 2],
    /// Kernel and stride of the second max pool (pitch, time), ceil mode.
    pub pool2: [usize; 2],
    /// BatchNorm after each piano-roll convolution.
    pub batch_norm: bool,
    /// Size of the piano-roll feature.
    pub roll_features: usize,
    /// The metric branch; off = the paper's "phi_c fixed to 0" (the LSTM sees only the roll).
    pub metric_branch: bool,
    /// Channels of the metric convolution (3x5).
    pub metric_channels: usize,
    /// Size of the metric feature.
    pub metric_features: usize,
    /// Hidden size of the first LSTM.
    pub lstm1_hidden: usize,
    /// Hidden size of the second LSTM.
    pub lstm2_hidden: usize,
    /// What the linear head outputs; absent in every model file written before the 3-D head,
    /// which therefore read as 2-D.
    pub output: OutputSpace,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            roll_channels: 1,
            conv1_channels: 10,
            conv2_channels: 20,
            pool1: [3, 2],
            pool2: [2, 2],
            batch_norm: true,
            roll_features: 50,
            metric_branch: true,
            metric_channels: 5,
            metric_features: 10,
            lstm1_hidden: 128,
            lstm2_hidden: 50,
            output: OutputSpace::Image2d,
        }
    }
}

/// Largest channel, feature or hidden-unit count a model file may declare.
pub const MAX_LAYER_SIZE: usize = 4096;

/// Kernel of both piano-roll convolutions (pitches x frames).
const ROLL_KERNEL: [usize; 2] = [5, 5];
/// Kernel of the metric convolution (metric rows x frames).
const METRIC_KERNEL: [usize; 2] = [3, 5];

/// Output length of a ceil-mode pool over `len` (a window must start inside the input).
fn ceil_pool_len(len: usize, kernel: usize) -> usize {
    if len < kernel {
        return 1;
    }
    let out = (len - kernel).div_ceil(kernel) + 1;
    if (out - 1) * kernel >= len {
        out - 1
    } else {
        out
    }
}

impl ModelConfig {
    /// Size of the flattened piano-roll feature map (4560 for the default).
    pub fn roll_flat_len(&self) -> usize {
        let (h, w) = (PITCHES - 4, WINDOW_FRAMES - 4);
        let (h, w) = (
            ceil_pool_len(h, self.pool1[0]),
            ceil_pool_len(w, self.pool1[1]),
        );
        let (h, w) = (h - 4, w - 4);
        let (h, w) = (
            ceil_pool_len(h, self.pool2[0]),
            ceil_pool_len(w, self.pool2[1]),
        );
        self.conv2_channels * h * w
    }

    /// Size of the flattened metric feature map (140 for the default).
    pub fn metric_flat_len(&self) -> usize {
        self.metric_channels * ((WINDOW_FRAMES - 4) / 2)
    }

    /// Size of the LSTM input.
    pub fn lstm_input(&self) -> usize {
        self.roll_features
            + if self.metric_branch {
                self.metric_features
            } else {
                0
            }
    }

    /// Checks the sizes make a network.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            self.roll_channels,
            self.conv1_channels,
            self.conv2_channels,
            self.pool1[0],
            self.pool1[1],
            self.pool2[0],
            self.pool2[1],
            self.roll_features,
            self.lstm1_hidden,
            self.lstm2_hidden,
        ];
        if positive.contains(&0)
            || (self.metric_branch && (self.metric_channels == 0 || self.metric_features == 0))
        {
            return Err("every layer size must be positive".into());
        }
        if [
            self.conv1_channels,
            self.conv2_channels,
            self.roll_features,
            self.metric_channels,
            self.metric_features,
            self.lstm1_hidden,
            self.lstm2_hidden,
        ]
        .iter()
        .any(|&n| n > MAX_LAYER_SIZE)
        {
            return Err(format!(
                "a layer size above {MAX_LAYER_SIZE} (channels, features or hidden units)"
            ));
        }
        if self.roll_channels > 4 || self.pool1.iter().chain(&self.pool2).any(|&p| p > 8) {
            return Err("roll channels above 4 or pools above 8 are not supported".into());
        }
        let h = ceil_pool_len(PITCHES - 4, self.pool1[0]);
        let w = ceil_pool_len(WINDOW_FRAMES - 4, self.pool1[1]);
        if h < 5 || w < 5 {
            return Err("the first pool leaves too little for the second 5x5 convolution".into());
        }
        Ok(())
    }

    /// Number of values the network stores (weights, biases, BatchNorm statistics), `None`
    /// on overflow: a file must hold at least this many before anything is allocated.
    pub fn parameter_count(&self) -> Option<u64> {
        let m = |a: usize, b: usize| (a as u64).checked_mul(b as u64);
        let conv = |i: usize, o: usize, k: [usize; 2]| {
            m(i, o)?
                .checked_mul(k[0] as u64 * k[1] as u64)?
                .checked_add(o as u64)
        };
        let linear = |i: usize, o: usize| m(i, o)?.checked_add(o as u64);
        let lstm = |i: usize, h: usize| linear(i, h)?.checked_add(linear(h, h)?)?.checked_mul(4);
        let bn = |c: usize| if self.batch_norm { m(c, 4) } else { Some(0) };
        let mut total = conv(self.roll_channels, self.conv1_channels, ROLL_KERNEL)?;
        total = total.checked_add(bn(self.conv1_channels)?)?;
        total = total.checked_add(conv(self.conv1_channels, self.conv2_channels, ROLL_KERNEL)?)?;
        total = total.checked_add(bn(self.conv2_channels)?)?;
        total = total.checked_add(linear(self.roll_flat_len(), self.roll_features)?)?;
        if self.metric_branch {
            total = total.checked_add(conv(1, self.metric_channels, METRIC_KERNEL)?)?;
            total = total.checked_add(linear(self.metric_flat_len(), self.metric_features)?)?;
        }
        total = total.checked_add(lstm(self.lstm_input(), self.lstm1_hidden)?)?;
        total = total.checked_add(lstm(self.lstm1_hidden, self.lstm2_hidden)?)?;
        total.checked_add(linear(self.lstm2_hidden, self.output.values())?)
    }

    /// A network with freshly initialized weights.
    pub fn init(&self, device: &Device) -> PianistNet {
        let _draws = INIT_DRAWS
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        self.init_drawing(device)
    }

    /// A network initialized from `seed`: the seed and the draws happen under one lock, so
    /// another initialization on another thread cannot take numbers in between.
    pub fn init_seeded(&self, device: &Device, seed: u64) -> PianistNet {
        let _draws = INIT_DRAWS
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        device.seed(seed);
        self.init_drawing(device)
    }

    /// The initialization itself; callers hold [`INIT_DRAWS`]. Burn's parameters are lazy (they
    /// draw their values at the first access), so every parameter is touched here, under the
    /// lock, before the network is handed out.
    fn init_drawing(&self, device: &Device) -> PianistNet {
        let net = self.init_lazily(device);
        net.visit(&mut DrawNow);
        net
    }

    /// The network with lazy parameters that have not drawn their values yet.
    fn init_lazily(&self, device: &Device) -> PianistNet {
        let conv = |i, o, k: [usize; 2]| Conv2dConfig::new([i, o], k).init(device);
        let bn = |c| BatchNormConfig::new(c).with_epsilon(2e-5).init(device);
        let pool = |k: [usize; 2]| MaxPool2dConfig::new(k).with_ceil_mode(true).init();
        let lstm = |i, h| LstmConfig::new(i, h, true).init(device);
        PianistNet {
            conv1: conv(self.roll_channels, self.conv1_channels, ROLL_KERNEL),
            bn1: self.batch_norm.then(|| bn(self.conv1_channels)),
            pool1: pool(self.pool1),
            conv2: conv(self.conv1_channels, self.conv2_channels, ROLL_KERNEL),
            bn2: self.batch_norm.then(|| bn(self.conv2_channels)),
            pool2: pool(self.pool2),
            roll_fc: LinearConfig::new(self.roll_flat_len(), self.roll_features).init(device),
            metric_conv: self
                .metric_branch
                .then(|| conv(1, self.metric_channels, METRIC_KERNEL)),
            metric_pool: MaxPool2dConfig::new([1, 2]).init(),
            metric_fc: self.metric_branch.then(|| {
                LinearConfig::new(self.metric_flat_len(), self.metric_features).init(device)
            }),
            lstm1: lstm(self.lstm_input(), self.lstm1_hidden),
            lstm2: lstm(self.lstm1_hidden, self.lstm2_hidden),
            out: LinearConfig::new(self.lstm2_hidden, self.output.values()).init(device),
            activation: LeakyReluConfig::new().with_negative_slope(0.2).init(),
            batch_norm_per_window: false,
        }
    }
}

/// The paper's network.
#[derive(Module, Debug)]
pub struct PianistNet {
    /// Piano roll: 5x5 convolution.
    pub conv1: Conv2d,
    /// BatchNorm after `conv1`.
    pub bn1: Option<BatchNorm>,
    /// Ceil-mode max pool after `conv1`.
    pub pool1: MaxPool2d,
    /// Piano roll: second 5x5 convolution.
    pub conv2: Conv2d,
    /// BatchNorm after `conv2`.
    pub bn2: Option<BatchNorm>,
    /// Ceil-mode max pool after `conv2`.
    pub pool2: MaxPool2d,
    /// Flattened roll map to the roll feature.
    pub roll_fc: Linear,
    /// Metric: 3x5 convolution.
    pub metric_conv: Option<Conv2d>,
    /// Metric: (1, 2) max pool.
    pub metric_pool: MaxPool2d,
    /// Flattened metric map to the metric feature.
    pub metric_fc: Option<Linear>,
    /// First LSTM.
    pub lstm1: Lstm,
    /// Second LSTM.
    pub lstm2: Lstm,
    /// LSTM output to 8 joints x (x, y) interleaved, or x (x, y, z) for a 3-D head
    /// ([`ModelConfig::output`]).
    pub out: Linear,
    /// Leaky ReLU, slope 0.2.
    pub activation: LeakyRelu,
    /// BatchNorm on each window's own per-channel statistics instead of the running averages:
    /// what the authors' Chainer script computes (Chainer defaults to train mode).
    pub batch_norm_per_window: bool,
}

/// The recurrent state carried between calls.
#[derive(Clone, Debug)]
pub struct NetState {
    /// State of the first LSTM, `[batch, lstm1_hidden]`.
    pub lstm1: LstmState<2>,
    /// State of the second LSTM, `[batch, lstm2_hidden]`.
    pub lstm2: LstmState<2>,
}

impl NetState {
    /// The same state cut from the autodiff graph (truncated backpropagation).
    pub fn detach(self) -> Self {
        let d = |s: LstmState<2>| LstmState::new(s.cell.detach(), s.hidden.detach());
        NetState {
            lstm1: d(self.lstm1),
            lstm2: d(self.lstm2),
        }
    }
}

impl PianistNet {
    /// Per-frame features of a batch of windows.
    ///
    /// `roll`: `[n, roll_channels, 128, 60]`, `metric`: `[n, 1, 3, 60]` -> `[n, lstm_input]`.
    pub fn features(&self, roll: Tensor<4>, metric: Tensor<4>) -> Tensor<2> {
        let x = self.conv1.forward(roll); // [n, 10, 124, 56]
        let x = self.normalize(self.bn1.as_ref(), x);
        let x = self.pool1.forward(self.activation.forward(x)); // [n, 10, 42, 28]
        let x = self.conv2.forward(x); // [n, 20, 38, 24]
        let x = self.normalize(self.bn2.as_ref(), x);
        let x = self.pool2.forward(self.activation.forward(x)); // [n, 20, 19, 12]
        let x: Tensor<2> = x.flatten(1, 3); // [n, 4560]
        let roll_feature = self.activation.forward(self.roll_fc.forward(x)); // [n, 50]
        match (&self.metric_conv, &self.metric_fc) {
            (Some(conv), Some(fc)) => {
                let c = self.activation.forward(conv.forward(metric)); // [n, 5, 1, 56]
                let c = self.metric_pool.forward(c); // [n, 5, 1, 28]
                let c = self.activation.forward(fc.forward(c.flatten::<2>(1, 3))); // [n, 10]
                Tensor::cat(vec![roll_feature, c], 1) // [n, 60]
            }
            _ => roll_feature,
        }
    }

    /// BatchNorm with running averages, or on the window's own statistics (per sample and
    /// channel over pitch x time, biased variance) when `batch_norm_per_window` is set.
    fn normalize(&self, bn: Option<&BatchNorm>, x: Tensor<4>) -> Tensor<4> {
        let Some(bn) = bn else { return x };
        if !self.batch_norm_per_window {
            return bn.forward(x);
        }
        let [n, c, h, w] = x.dims();
        let flat: Tensor<3> = x.reshape([n, c, h * w]);
        let mean = flat.clone().mean_dim(2); // [n, c, 1]
        let centered = flat - mean;
        let var = centered.clone().powi_scalar(2).mean_dim(2); // [n, c, 1]
        let normed = centered / (var + bn.epsilon).sqrt();
        let gamma: Tensor<3> = bn.gamma.val().reshape([1, c, 1]);
        let beta: Tensor<3> = bn.beta.val().reshape([1, c, 1]);
        (normed * gamma + beta).reshape([n, c, h, w])
    }

    /// The recurrent part over per-frame features.
    ///
    /// `features`: `[batch, time, lstm_input]` -> `[batch, time, outputs]` (16, or 24 for a
    /// 3-D head) and the final state.
    pub fn recurrent(&self, features: Tensor<3>, state: Option<NetState>) -> (Tensor<3>, NetState) {
        let (s1, s2) = match state {
            Some(s) => (Some(s.lstm1), Some(s.lstm2)),
            None => (None, None),
        };
        let (h, s1) = self.lstm1.forward(features, s1); // [b, t, 128]
        let (h, s2) = self.lstm2.forward(h, s2); // [b, t, 50]
        (
            self.out.forward(h),
            NetState {
                lstm1: s1,
                lstm2: s2,
            },
        ) // [b, t, outputs]
    }

    /// Sequence path: `batch` sequences of `time` frames, windows in (batch, time) order.
    ///
    /// `roll`: `[batch * time, roll_channels, 128, 60]`, `metric`: `[batch * time, 1, 3, 60]`
    /// -> `[batch, time, outputs]` (normalized coordinates, or the 3-D head's body units), and
    /// the final state.
    pub fn forward_sequence(
        &self,
        roll: Tensor<4>,
        metric: Tensor<4>,
        batch: usize,
        state: Option<NetState>,
    ) -> (Tensor<3>, NetState) {
        let n = roll.dims()[0];
        let features = self.features(roll, metric); // [b * t, f]
        let f = features.dims()[1];
        self.recurrent(features.reshape([batch, n / batch.max(1), f]), state)
    }

    /// Sequence path over strips: `batch` strips of `time + 59` columns, each holding the
    /// windows of `time` consecutive frames side by side. The convolutions run once over each
    /// strip instead of once per window (the windows overlap in 59 of 60 columns); per-window
    /// features are then gathered by pooling phase. Equal to [`Self::forward_sequence`] on the
    /// same windows in eval mode (in train mode BatchNorm's batch statistics cover the strip).
    ///
    /// When a time pool does not tile a window ([`Self::strips_tile_windows`] is false) the
    /// windows' last pooled columns are partial, which pooled strip columns cannot express:
    /// the windows are then cut from the strips and run on [`Self::forward_sequence`].
    ///
    /// `roll`: `[batch, roll_channels, 128, time + 59]`, `metric`: `[batch, 1, 3, time + 59]`
    /// -> `[batch, time, outputs]` and the final state.
    pub fn forward_strips(
        &self,
        roll: Tensor<4>,
        metric: Tensor<4>,
        time: usize,
        state: Option<NetState>,
    ) -> (Tensor<3>, NetState) {
        let [batch, ..] = roll.dims();
        if !self.strips_tile_windows() {
            let windows = |strips: Tensor<4>| -> Tensor<4> {
                let [b, c, h, _] = strips.dims();
                let per_frame: Vec<Tensor<4>> = (0..time)
                    .map(|k| strips.clone().narrow(3, k, WINDOW_FRAMES))
                    .collect();
                let stacked: Tensor<5> = Tensor::stack(per_frame, 1); // [b, t, c, h, 60]
                stacked.reshape([b * time, c, h, WINDOW_FRAMES])
            };
            return self.forward_sequence(windows(roll), windows(metric), batch, state);
        }
        let x = self.conv1.forward(roll); // [b, 10, 124, time + 55]
        let x = self
            .activation
            .forward(self.normalize(self.bn1.as_ref(), x));
        // Window k pools time columns from k: phase k % 2 of the strip.
        let [pt1, pt2] = [self.pool1.kernel_size[1], self.pool2.kernel_size[1]];
        let mut second = Vec::new(); // [phase1][phase2] -> [b, 20, 19, cols]
        for p in 0..pt1 {
            let pooled = self.pool1.forward(x.clone().narrow(3, p, x.dims()[3] - p)); // [b, 10, 42, _]
            let y = self.conv2.forward(pooled); // [b, 20, 38, _]
            let y = self
                .activation
                .forward(self.normalize(self.bn2.as_ref(), y));
            let phases: Vec<Tensor<4>> = (0..pt2)
                .map(|q| self.pool2.forward(y.clone().narrow(3, q, y.dims()[3] - q)))
                .collect();
            second.push(phases);
        }
        let window_cols = second[0][0].dims()[3].min(self.roll_window_cols());
        let per_frame: Vec<Tensor<4>> = (0..time)
            .map(|k| {
                let (p, s) = (k % pt1, k / pt1);
                let (q, u) = (s % pt2, s / pt2);
                second[p][q].clone().narrow(3, u, window_cols) // [b, 20, 19, 12]
            })
            .collect();
        let maps: Tensor<5> = Tensor::stack(per_frame, 1); // [b, t, 20, 19, 12]
        let flat: Tensor<2> = maps
            .flatten::<3>(2, 4)
            .reshape([batch * time, self.roll_fc.weight.dims()[0]]);
        let roll_feature = self.activation.forward(self.roll_fc.forward(flat)); // [b * t, 50]
        let features = match (&self.metric_conv, &self.metric_fc) {
            (Some(conv), Some(fc)) => {
                let c = self.activation.forward(conv.forward(metric)); // [b, 5, 1, time + 55]
                let cols = c.dims()[3];
                let phases: Vec<Tensor<4>> = (0..2)
                    .map(|p| self.metric_pool.forward(c.clone().narrow(3, p, cols - p)))
                    .collect();
                let per_frame: Vec<Tensor<4>> = (0..time)
                    .map(|k| {
                        phases[k % 2]
                            .clone()
                            .narrow(3, k / 2, (WINDOW_FRAMES - 4) / 2)
                    })
                    .collect();
                let maps: Tensor<5> = Tensor::stack(per_frame, 1); // [b, t, 5, 1, 28]
                let flat: Tensor<2> = maps
                    .flatten::<3>(2, 4)
                    .reshape([batch * time, fc.weight.dims()[0]]);
                let c = self.activation.forward(fc.forward(flat)); // [b * t, 10]
                Tensor::cat(vec![roll_feature, c], 1)
            }
            _ => roll_feature,
        };
        let f = features.dims()[1];
        self.recurrent(features.reshape([batch, time, f]), state)
    }

    /// Values per frame of the linear head (16, or 24 for a 3-D head).
    pub fn output_values(&self) -> usize {
        self.out.weight.dims()[1]
    }

    /// Whether both time pools tile a window's columns exactly (no partial last column), so
    /// that every pooled column of a window is a pooled column of the strip: what
    /// [`Self::forward_strips`] needs to gather windows from strips (true for the default).
    pub fn strips_tile_windows(&self) -> bool {
        let [pt1, pt2] = [self.pool1.kernel_size[1], self.pool2.kernel_size[1]];
        let conv1_cols = WINDOW_FRAMES - 4;
        conv1_cols % pt1 == 0 && (conv1_cols / pt1 - 4) % pt2 == 0
    }

    /// Time columns of one window's final pooled map (12 for the default).
    fn roll_window_cols(&self) -> usize {
        let w = ceil_pool_len(WINDOW_FRAMES - 4, self.pool1.kernel_size[1]) - 4;
        ceil_pool_len(w, self.pool2.kernel_size[1])
    }

    /// Streaming step: one window, batch 1. `roll`: `[1, c, 128, 60]`, `metric`: `[1, 1, 3, 60]`
    /// -> `[1, outputs]` and the state for the next frame.
    pub fn step(
        &self,
        roll: Tensor<4>,
        metric: Tensor<4>,
        state: Option<NetState>,
    ) -> (Tensor<2>, NetState) {
        let (out, state) = self.forward_sequence(roll, metric, 1, state);
        (out.reshape([1, self.output_values()]), state)
    }
}

/// Shape helper: a host buffer of windows as a `[n, c, 128, 60]` tensor.
pub fn roll_tensor(data: Vec<f32>, n: usize, channels: usize, device: &Device) -> Tensor<4> {
    Tensor::from_data(
        TensorData::new(data, [n, channels, PITCHES, WINDOW_FRAMES]),
        device,
    )
}

/// Shape helper: a host buffer of metric windows as a `[n, 1, 3, 60]` tensor.
pub fn metric_tensor(data: Vec<f32>, n: usize, device: &Device) -> Tensor<4> {
    Tensor::from_data(
        TensorData::new(data, [n, 1, METRIC_ROWS, WINDOW_FRAMES]),
        device,
    )
}

/// A tensor's values on the host.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::window::{METRIC_LEN, ROLL_LEN};

    fn random_windows(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
        let mut s = seed;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let roll = (0..n * ROLL_LEN)
            .map(|_| (next() < 0.05) as u8 as f32)
            .collect();
        let metric = (0..n * METRIC_LEN)
            .map(|_| (next() < 0.3) as u8 as f32)
            .collect();
        (roll, metric)
    }

    #[test]
    fn default_shapes_match_the_authors_network() {
        let c = ModelConfig::default();
        assert_eq!(c.roll_flat_len(), 4560);
        assert_eq!(c.metric_flat_len(), 140);
        assert_eq!(c.lstm_input(), 60);
        assert!(c.validate().is_ok());
        assert!(ModelConfig {
            pool1: [3, 16],
            ..c.clone()
        }
        .validate()
        .is_err());
        assert!(ModelConfig {
            lstm1_hidden: 0,
            ..c
        }
        .validate()
        .is_err());
    }

    #[test]
    fn streaming_steps_equal_the_sequence_path() {
        let device = default_device();
        let net = ModelConfig::default().init(&device);
        let t = 12;
        let (roll, metric) = random_windows(t, 7);
        let (seq, _) = net.forward_sequence(
            roll_tensor(roll.clone(), t, 1, &device),
            metric_tensor(metric.clone(), t, &device),
            1,
            None,
        );
        let seq = to_vec(seq);
        let mut state = None;
        for i in 0..t {
            let r = roll[i * ROLL_LEN..(i + 1) * ROLL_LEN].to_vec();
            let m = metric[i * METRIC_LEN..(i + 1) * METRIC_LEN].to_vec();
            let (out, s) = net.step(
                roll_tensor(r, 1, 1, &device),
                metric_tensor(m, 1, &device),
                state,
            );
            state = Some(s);
            for (k, v) in to_vec(out).iter().enumerate() {
                let expected = seq[i * crate::skeleton::POSE_VALUES + k];
                assert!(
                    (v - expected).abs() < 1e-5,
                    "frame {i} value {k}: {v} vs {expected}"
                );
            }
        }
    }

    #[test]
    fn strip_path_equals_the_window_path() {
        use crate::input::frames::FrameInput;
        use crate::input::window::{piece_strip, piece_window, strip_columns, MetricMode};
        let device = default_device();
        for config in [
            ModelConfig::default(),
            ModelConfig {
                metric_branch: false,
                ..Default::default()
            },
            // Time pools that leave partial last columns (56 columns in threes; 56 / 8 - 4 = 3
            // columns in fours): the window path stands in.
            ModelConfig {
                conv1_channels: 4,
                conv2_channels: 6,
                pool1: [2, 3],
                pool2: [3, 2],
                ..Default::default()
            },
            ModelConfig {
                conv1_channels: 3,
                conv2_channels: 5,
                pool1: [4, 8],
                pool2: [2, 4],
                ..Default::default()
            },
        ] {
            let net = config.init(&device);
            let tiles = config.pool1[1] == 2 && config.pool2[1] == 2;
            assert_eq!(net.strips_tile_windows(), tiles, "{config:?}");
            let frames: Vec<FrameInput> = (0..40)
                .map(|i| {
                    let mut f = FrameInput::default();
                    f.keys_down.insert((30 + i * 7 % 60) as u8);
                    f.metric = if i % 4 == 0 {
                        crate::input::metric::MetricClass::Beat
                    } else {
                        crate::input::metric::MetricClass::NoBeat
                    };
                    f
                })
                .collect();
            let (t, first) = (9, 13);
            let width = strip_columns(t);
            let (mut roll, mut metric) =
                (vec![0.0; PITCHES * width], vec![0.0; METRIC_ROWS * width]);
            piece_strip(&frames, first, t, MetricMode::On, 1, &mut roll, &mut metric);
            let roll_t = Tensor::from_data(TensorData::new(roll, [1, 1, PITCHES, width]), &device);
            let metric_t =
                Tensor::from_data(TensorData::new(metric, [1, 1, METRIC_ROWS, width]), &device);
            let (strip_out, _) = net.forward_strips(roll_t, metric_t, t, None);
            let (mut w, mut wm) = (vec![0.0; t * ROLL_LEN], vec![0.0; t * METRIC_LEN]);
            for k in 0..t {
                piece_window(
                    &frames,
                    first + k,
                    MetricMode::On,
                    &mut w[k * ROLL_LEN..(k + 1) * ROLL_LEN],
                    &mut wm[k * METRIC_LEN..(k + 1) * METRIC_LEN],
                );
            }
            let (window_out, _) = net.forward_sequence(
                roll_tensor(w, t, 1, &device),
                metric_tensor(wm, t, &device),
                1,
                None,
            );
            let (a, b) = (to_vec(strip_out), to_vec(window_out));
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() < 1e-5, "{x} vs {y}");
            }
        }
    }

    #[test]
    fn metric_branch_off_feeds_only_the_roll() {
        let device = default_device();
        let config = ModelConfig {
            metric_branch: false,
            ..Default::default()
        };
        let net = config.init(&device);
        let (roll, metric) = random_windows(3, 1);
        let f = net.features(
            roll_tensor(roll, 3, 1, &device),
            metric_tensor(metric, 3, &device),
        );
        assert_eq!(f.dims(), [3, 50]);
    }
}
