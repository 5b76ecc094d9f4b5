//! The authors' network evaluated in the float32 operation order of Chainer 3 on NumPy, so
//! that `--compat-2019` reproduces their published outputs to rounding, not just to the
//! network's semantics.
//!
//! NOTE: why this path exists. On two stretches the authors' outputs hang on float32 rounding:
//! - song_wo_words' 9 s silent opening, in eval mode: every pixel of `conv_2` holds the same
//!   value, and `bn_2`'s running variance is small enough that the last bit of that value moves
//!   the output by 6e-4. Chainer's convolution is one OpenBLAS sgemm per window, and each
//!   output there is a sequential chain of FMAs over the im2col order (channel, pitch tap,
//!   time tap).
//! - per-window BatchNorm (Chainer's train mode): NumPy sums a window's statistics pixel by
//!   pixel in float32, and the variance of a quiet window is nearly cancelled, so the order of
//!   that sum moves the output by up to 1e-3 (4e-3 on song_wo_words).
//!
//! Chainer 3.0.0 with NumPy 1.23.5 on this kind of machine gives the reference files bit for bit
//! (`tests/reference/chainer3_forward.py`), and a float64 run of the same network differs from
//! them by those amounts, so no order-agnostic implementation can meet a 1e-4 bound there. This
//! module follows Chainer's order where it matters: the convolutions (sequential FMA), the
//! BatchNorm formulas (eval: `sqrt(1 / (var + eps))`; train: sequential float32 sums, then
//! `var ** -0.5`), the LSTM's gate formulas (`sigmoid(x) = tanh(x / 2) / 2 + 1 / 2`, Chainer's
//! `upward(x) + lateral(h)`). The linear layers are sequential FMA dot products too, which
//! costs at most 6.8e-5 on the reference pieces (song_wo_words' silent opening). OpenBLAS's
//! sgemv sums in blocks of 4096 inputs, 8 FMA lanes each, reduced by horizontal adds, except
//! for the last column of each of its threads' column ranges (another kernel): matching that
//! would tie this code to one OpenBLAS build and thread count, so it is left alone.
//!
//! The first convolution does not depend on the window, so it runs once over a strip of the
//! piece's roll; the rest runs window by window (per-window BatchNorm needs that), the windows
//! of a chunk spread over threads, and the LSTM steps the features in order.

use burn::nn::{BatchNorm, Lstm};
use burn::prelude::*;

use crate::input::frames::FrameInput;
use crate::input::window::{
    piece_strip, strip_columns, MetricMode, METRIC_ROWS, PITCHES, WINDOW_FRAMES,
};
use crate::network::file::PianistModel;
use crate::network::model::ModelConfig;
use crate::network::weights::{
    conv as conv_weights, linear as linear_weights, standard_lstm_forget_gate,
    values as tensor_values, WeightError,
};
use crate::skeleton::{Pose, POSE_VALUES};

/// Convolution kernel size (pitch and time).
const KERNEL: usize = 5;
/// Chainer's leaky ReLU slope in the authors' network.
const LEAKY_SLOPE: f32 = 0.2;
/// Windows whose features are computed between two LSTM passes (bounds the strip's memory).
const CHUNK_FRAMES: usize = 256;

/// Why a model cannot run in Chainer's order (the caller falls back to burn).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ChainerOrderError {
    /// The model is not the authors' kind of network (e.g. it has a metric branch).
    #[error("Chainer's float32 order does not support this model: {0}")]
    Unsupported(String),
    /// The model's weights cannot be read into plain buffers.
    #[error("Chainer's float32 order cannot read the model's weights: {0}")]
    Weights(#[from] WeightError),
}

/// One convolution: `[out][in][kh][kw]` weights and a bias, as Chainer stores them.
#[derive(Clone, Debug)]
struct Conv {
    inputs: usize,
    outputs: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

/// BatchNorm parameters; `None` in [`ChainerNet`] when the model has no BatchNorm.
#[derive(Clone, Debug)]
struct Norm {
    gamma: Vec<f32>,
    beta: Vec<f32>,
    /// Eval mode's `1 / sqrt(avg_var + eps)` per channel, computed as Chainer does.
    eval_inv_std: Vec<f32>,
    avg_mean: Vec<f32>,
    eps: f32,
}

impl Norm {
    /// Channel `c` with the running averages (eval mode).
    fn eval_affine(&self, c: usize) -> Affine {
        Affine {
            gamma: self.gamma[c],
            beta: self.beta[c],
            mean: self.avg_mean[c],
            inv_std: self.eval_inv_std[c],
        }
    }
}

/// A linear layer: `[in][out]` weights (a row per input, for FMA across outputs) and a bias.
#[derive(Clone, Debug)]
struct Dense {
    inputs: usize,
    outputs: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

/// A Chainer LSTM: `upward` (input, with bias) and `lateral` (hidden, no bias), columns
/// `4j + g` for gate `g` of unit `j` (0 cell input, 1 input, 2 forget, 3 output gate).
#[derive(Clone, Debug)]
struct ChainerLstm {
    hidden: usize,
    upward: Dense,
    lateral: Dense,
}

/// A model's weights laid out for Chainer's order of operations (see the module docs).
#[derive(Clone, Debug)]
pub struct ChainerNet {
    channels: usize,
    conv1: Conv,
    norm1: Option<Norm>,
    pool1: [usize; 2],
    conv2: Conv,
    norm2: Option<Norm>,
    pool2: [usize; 2],
    linear1: Dense,
    lstm1: ChainerLstm,
    lstm2: ChainerLstm,
    out: Dense,
    /// BatchNorm on each window's own statistics (Chainer's train mode).
    per_window: bool,
    fma: FmaTaps,
}

/// Layer sizes within one window.
#[derive(Clone, Copy, Debug)]
struct Sizes {
    conv1_rows: usize,
    conv1_cols: usize,
    pool1_rows: usize,
    pool1_cols: usize,
    conv2_rows: usize,
    conv2_cols: usize,
    pool2_rows: usize,
    pool2_cols: usize,
}

impl Sizes {
    fn new(pool1: [usize; 2], pool2: [usize; 2]) -> Sizes {
        let conv1_rows = PITCHES - (KERNEL - 1);
        let conv1_cols = WINDOW_FRAMES - (KERNEL - 1);
        let pool1_rows = conv1_rows.div_ceil(pool1[0]);
        let pool1_cols = conv1_cols.div_ceil(pool1[1]);
        let conv2_rows = pool1_rows - (KERNEL - 1);
        let conv2_cols = pool1_cols - (KERNEL - 1);
        Sizes {
            conv1_rows,
            conv1_cols,
            pool1_rows,
            pool1_cols,
            conv2_rows,
            conv2_cols,
            pool2_rows: conv2_rows.div_ceil(pool2[0]),
            pool2_cols: conv2_cols.div_ceil(pool2[1]),
        }
    }
}

fn conv(
    c: &burn::nn::conv::Conv2d,
    name: &str,
    inputs: usize,
    outputs: usize,
) -> Result<Conv, ChainerOrderError> {
    let (weight, bias) = conv_weights(c, name, [outputs, inputs, KERNEL, KERNEL])?;
    Ok(Conv {
        inputs,
        outputs,
        weight,
        bias,
    })
}

fn norm(
    bn: Option<&BatchNorm>,
    name: &str,
    channels: usize,
) -> Result<Option<Norm>, ChainerOrderError> {
    let Some(bn) = bn else { return Ok(None) };
    let get = |t: Tensor<1>| tensor_values(t, name, [channels]);
    let eps = bn.epsilon as f32;
    let avg_var = get(bn.running_var.value())?;
    Ok(Some(Norm {
        gamma: get(bn.gamma.val())?,
        beta: get(bn.beta.val())?,
        // Chainer's fixed_batch_normalization: inv_std = sqrt(reciprocal(var + eps)).
        eval_inv_std: avg_var.iter().map(|v| (1.0 / (v + eps)).sqrt()).collect(),
        avg_mean: get(bn.running_mean.value())?,
        eps,
    }))
}

fn dense(
    l: &burn::nn::Linear,
    name: &str,
    inputs: usize,
    outputs: usize,
) -> Result<Dense, ChainerOrderError> {
    let (weight, bias) = linear_weights(l, name, inputs, outputs)?;
    Ok(Dense {
        inputs,
        outputs,
        weight,
        bias,
    })
}

/// Chainer's interleaved `upward`/`lateral` from burn's four gate controllers.
fn lstm(
    l: &Lstm,
    name: &str,
    inputs: usize,
    hidden: usize,
) -> Result<ChainerLstm, ChainerOrderError> {
    let forget = standard_lstm_forget_gate(l, name, hidden)?;
    let four = 4 * hidden;
    let mut upward = Dense {
        inputs,
        outputs: four,
        weight: vec![0.0; inputs * four],
        bias: vec![0.0; four],
    };
    let mut lateral = Dense {
        inputs: hidden,
        outputs: four,
        weight: vec![0.0; hidden * four],
        bias: vec![0.0; four],
    };
    for (g, gate) in [&l.cell_gate, &l.input_gate, forget, &l.output_gate]
        .into_iter()
        .enumerate()
    {
        let wi = dense(&gate.input_transform, name, inputs, hidden)?;
        let wh = dense(&gate.hidden_transform, name, hidden, hidden)?;
        for j in 0..hidden {
            for k in 0..inputs {
                upward.weight[k * four + 4 * j + g] = wi.weight[k * hidden + j];
            }
            for k in 0..hidden {
                lateral.weight[k * four + 4 * j + g] = wh.weight[k * hidden + j];
            }
            // Chainer's lateral link has no bias; an imported model's hidden biases are zero.
            upward.bias[4 * j + g] = wi.bias[j] + wh.bias[j];
        }
    }
    Ok(ChainerLstm {
        hidden,
        upward,
        lateral,
    })
}

impl ChainerNet {
    /// The weights of a model without the metric branch (the authors' network has none);
    /// BatchNorm uses each window's own statistics when the model says so.
    pub fn from_model(model: &PianistModel) -> Result<ChainerNet, ChainerOrderError> {
        let config: &ModelConfig = &model.header.config;
        config.validate().map_err(ChainerOrderError::Unsupported)?;
        if config.metric_branch {
            return Err(ChainerOrderError::Unsupported(
                "Chainer's order covers the authors' network, which has no metric branch".into(),
            ));
        }
        if config.output != crate::network::model::OutputSpace::Image2d {
            return Err(ChainerOrderError::Unsupported(
                "Chainer's order covers the authors' network, which has a 2-D head".into(),
            ));
        }
        let net = &model.net;
        let sizes = Sizes::new(config.pool1, config.pool2);
        for (pool, kernel, name) in [
            (&net.pool1, config.pool1, "pool1"),
            (&net.pool2, config.pool2, "pool2"),
        ] {
            if pool.kernel_size != kernel
                || pool.stride != kernel
                || pool.dilation != [1, 1]
                || !pool.ceil_mode
            {
                return Err(ChainerOrderError::Unsupported(format!(
                    "{name}: not the ceil-mode {kernel:?} max pool of the configuration"
                )));
            }
        }
        let (c1, c2) = (config.conv1_channels, config.conv2_channels);
        let flat = c2 * sizes.pool2_rows * sizes.pool2_cols;
        Ok(ChainerNet {
            channels: config.roll_channels,
            conv1: conv(&net.conv1, "conv1", config.roll_channels, c1)?,
            norm1: norm(net.bn1.as_ref(), "bn1", c1)?,
            pool1: config.pool1,
            conv2: conv(&net.conv2, "conv2", c1, c2)?,
            norm2: norm(net.bn2.as_ref(), "bn2", c2)?,
            pool2: config.pool2,
            linear1: dense(&net.roll_fc, "roll_fc", flat, config.roll_features)?,
            lstm1: lstm(
                &net.lstm1,
                "lstm1",
                config.roll_features,
                config.lstm1_hidden,
            )?,
            lstm2: lstm(
                &net.lstm2,
                "lstm2",
                config.lstm1_hidden,
                config.lstm2_hidden,
            )?,
            out: dense(&net.out, "out", config.lstm2_hidden, POSE_VALUES)?,
            per_window: model.net.batch_norm_per_window,
            fma: FmaTaps::detect(),
        })
    }

    fn sizes(&self) -> Sizes {
        Sizes::new(self.pool1, self.pool2)
    }

    /// The network's raw output for frames `range` of a piece, the LSTM starting from zero at
    /// `range.start`; `threads` share each chunk's windows (results do not depend on it).
    pub fn generate_raw(
        &self,
        frames: &[FrameInput],
        range: std::ops::Range<usize>,
        threads: usize,
    ) -> Vec<Pose> {
        let sizes = self.sizes();
        let mut lstm1 = LstmState::new(self.lstm1.hidden);
        let mut lstm2 = LstmState::new(self.lstm2.hidden);
        let features = self.linear1.outputs;
        let mut out = Vec::with_capacity(range.len());
        let mut start = range.start;
        while start < range.end {
            let n = CHUNK_FRAMES.min(range.end - start);
            let width = strip_columns(n);
            let mut roll = vec![0.0f32; self.channels * PITCHES * width];
            let mut metric = vec![0.0f32; METRIC_ROWS * width];
            piece_strip(
                frames,
                start,
                n,
                MetricMode::Off,
                self.channels,
                &mut roll,
                &mut metric,
            );
            // conv_1 over the whole strip: row stride `width`, the last 4 columns unused.
            let mut conv1 = vec![0.0f32; self.conv1.outputs * sizes.conv1_rows * width];
            self.convolve(
                &self.conv1,
                &roll,
                PITCHES,
                width,
                sizes.conv1_rows,
                &mut conv1,
            );
            if !self.per_window {
                self.activate_strip(&mut conv1, sizes.conv1_rows * width);
            }
            let mut feats = vec![0.0f32; n * features];
            let threads = threads.clamp(1, n);
            let per_thread = n.div_ceil(threads);
            std::thread::scope(|scope| {
                for (t, chunk) in feats.chunks_mut(per_thread * features).enumerate() {
                    let conv1 = &conv1;
                    scope.spawn(move || {
                        let mut scratch = Scratch::new(self, sizes);
                        for (i, f) in chunk.chunks_exact_mut(features).enumerate() {
                            self.window_features(conv1, width, t * per_thread + i, &mut scratch, f);
                        }
                    });
                }
            });
            for f in feats.chunks_exact(features) {
                let h1 = self.lstm1.step(f, &mut lstm1, self.fma);
                let h2 = self.lstm2.step(&h1, &mut lstm2, self.fma);
                let mut y = vec![0.0f32; POSE_VALUES];
                self.out.apply(&h2, &mut y, self.fma);
                out.push(Pose::from_interleaved(&y));
            }
            start += n;
        }
        out
    }

    /// Eval-mode `bn_1` and leaky ReLU are the same for every window: applied once to the
    /// strip's `[channel][plane]` conv_1 output.
    fn activate_strip(&self, conv1: &mut [f32], plane: usize) {
        for (c, values) in conv1.chunks_exact_mut(plane).enumerate() {
            let affine = self
                .norm1
                .as_ref()
                .map_or(Affine::IDENTITY, |n| n.eval_affine(c));
            for v in values {
                *v = leaky(affine.apply(*v));
            }
        }
    }

    /// A valid 5x5 convolution of `[in][rows][stride]` into `[out][out_rows][stride]`: each
    /// output is `0` then one FMA per tap in (channel, pitch tap, time tap) order, then `+ b`,
    /// like Chainer's im2col + sgemm + bias. Columns past `stride - 4` are computed from
    /// neighbouring rows and never read.
    fn convolve(
        &self,
        c: &Conv,
        input: &[f32],
        rows: usize,
        stride: usize,
        out_rows: usize,
        out: &mut [f32],
    ) {
        let len = (out_rows - 1) * stride + (stride - (KERNEL - 1));
        for o in 0..c.outputs {
            let acc = &mut out[o * out_rows * stride..][..len];
            acc.fill(0.0);
            for ci in 0..c.inputs {
                let plane = &input[ci * rows * stride..(ci + 1) * rows * stride];
                for i in 0..KERNEL {
                    let w = &c.weight[((o * c.inputs + ci) * KERNEL + i) * KERNEL..][..KERNEL];
                    self.fma.apply(acc, &plane[i * stride..], w);
                }
            }
            let b = c.bias[o];
            for v in acc.iter_mut() {
                *v += b;
            }
        }
    }

    /// The roll feature of window `k` of a strip whose `conv_1` output is `conv1` (already
    /// through eval-mode `bn_1` unless BatchNorm is per window).
    fn window_features(
        &self,
        conv1: &[f32],
        stride: usize,
        k: usize,
        s: &mut Scratch,
        feature: &mut [f32],
    ) {
        let z = self.sizes();
        let pooled1 = z.pool1_rows * z.pool1_cols;
        for c in 0..self.conv1.outputs {
            // The window's conv_1 columns k .. k + 56.
            let map = Map {
                data: &conv1[c * z.conv1_rows * stride + k..],
                stride,
                rows: z.conv1_rows,
                cols: z.conv1_cols,
            };
            // Eval mode activated the strip once (`activate_strip`).
            let affine = self
                .per_window
                .then(|| self.affine(self.norm1.as_ref(), c, map));
            let dst = &mut s.pool1[c * pooled1..][..pooled1];
            pool_channel(map, affine, self.pool1, dst, z.pool1_cols);
        }
        self.convolve(
            &self.conv2,
            &s.pool1,
            z.pool1_rows,
            z.pool1_cols,
            z.conv2_rows,
            &mut s.conv2,
        );
        let pooled2 = z.pool2_rows * z.pool2_cols;
        for c in 0..self.conv2.outputs {
            let map = Map {
                data: &s.conv2[c * z.conv2_rows * z.pool1_cols..],
                stride: z.pool1_cols,
                rows: z.conv2_rows,
                cols: z.conv2_cols,
            };
            let affine = Some(self.affine(self.norm2.as_ref(), c, map));
            let dst = &mut s.flat[c * pooled2..][..pooled2];
            pool_channel(map, affine, self.pool2, dst, z.pool2_cols);
        }
        self.linear1.apply(&s.flat, feature, self.fma);
        for v in feature.iter_mut() {
            *v = leaky(*v);
        }
    }

    /// Channel `c`'s BatchNorm: the running averages, or (per window) NumPy's `x.mean()` and
    /// `x.var()` of the map, float32 sums pixel by pixel in row order.
    fn affine(&self, norm: Option<&Norm>, c: usize, map: Map) -> Affine {
        let Some(n) = norm else {
            return Affine::IDENTITY;
        };
        if !self.per_window {
            return n.eval_affine(c);
        }
        let count = (map.rows * map.cols) as f32;
        let mut sum = 0.0f32;
        for r in 0..map.rows {
            for &x in map.row(r) {
                sum += x;
            }
        }
        let mean = sum / count;
        let mut squares = 0.0f32;
        for r in 0..map.rows {
            for &x in map.row(r) {
                let d = x - mean;
                squares += d * d;
            }
        }
        let var = squares / count + n.eps;
        Affine {
            gamma: n.gamma[c],
            beta: n.beta[c],
            mean,
            inv_std: var.powf(-0.5),
        }
    }
}

/// A `rows x cols` map in a buffer with row stride `stride`, starting at `data[0]`.
#[derive(Clone, Copy)]
struct Map<'a> {
    data: &'a [f32],
    stride: usize,
    rows: usize,
    cols: usize,
}

impl Map<'_> {
    fn row(&self, r: usize) -> &[f32] {
        &self.data[r * self.stride..][..self.cols]
    }
}

/// One channel's BatchNorm, `gamma * ((x - mean) * inv_std) + beta` with Chainer's rounding.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Affine {
    gamma: f32,
    beta: f32,
    mean: f32,
    inv_std: f32,
}

impl Affine {
    /// No BatchNorm: every step is exact, so `apply(x) == x`.
    const IDENTITY: Affine = Affine {
        gamma: 1.0,
        beta: 0.0,
        mean: 0.0,
        inv_std: 1.0,
    };

    #[inline]
    fn apply(self, x: f32) -> f32 {
        self.gamma * ((x - self.mean) * self.inv_std) + self.beta
    }
}

/// Chainer's leaky ReLU: `x * 0.2` where negative.
fn leaky(x: f32) -> f32 {
    if x < 0.0 {
        x * LEAKY_SLOPE
    } else {
        x
    }
}

/// BatchNorm and leaky ReLU (unless `affine` is `None`: the map is activated already), then a
/// ceil-mode `[kh, kw]` max pool of one map into `dst` (`[pooled row][out_cols]`).
fn pool_channel(
    map: Map,
    affine: Option<Affine>,
    [kh, kw]: [usize; 2],
    dst: &mut [f32],
    out_cols: usize,
) {
    for (pr, dst_row) in dst.chunks_exact_mut(out_cols).enumerate() {
        dst_row.fill(f32::NEG_INFINITY);
        for r in pr * kh..((pr + 1) * kh).min(map.rows) {
            for (d, block) in dst_row.iter_mut().zip(map.row(r).chunks(kw)) {
                match affine {
                    Some(a) => block.iter().for_each(|&x| *d = d.max(leaky(a.apply(x)))),
                    None => block.iter().for_each(|&x| *d = d.max(x)),
                }
            }
        }
    }
}

/// Per-thread buffers of one window's layers.
struct Scratch {
    pool1: Vec<f32>,
    conv2: Vec<f32>,
    flat: Vec<f32>,
}

impl Scratch {
    fn new(net: &ChainerNet, z: Sizes) -> Scratch {
        Scratch {
            pool1: vec![0.0; net.conv1.outputs * z.pool1_rows * z.pool1_cols],
            conv2: vec![0.0; net.conv2.outputs * z.conv2_rows * z.pool1_cols],
            flat: vec![0.0; net.conv2.outputs * z.pool2_rows * z.pool2_cols],
        }
    }
}

impl Dense {
    /// `y = x W + b`: per output a sequential FMA chain over the inputs, then the bias.
    fn apply(&self, x: &[f32], y: &mut [f32], fma: FmaTaps) {
        self.dot(x, y, fma);
        for (v, b) in y.iter_mut().zip(&self.bias) {
            *v += b;
        }
    }

    /// `y = x W` without the bias.
    fn dot(&self, x: &[f32], y: &mut [f32], fma: FmaTaps) {
        y.fill(0.0);
        for (k, &xk) in x.iter().enumerate().take(self.inputs) {
            fma.apply(
                y,
                &self.weight[k * self.outputs..(k + 1) * self.outputs],
                &[xk],
            );
        }
    }
}

/// An LSTM's `(c, h)`; `h` is `None` before the first step (Chainer then skips `lateral`).
struct LstmState {
    c: Vec<f32>,
    h: Option<Vec<f32>>,
}

impl LstmState {
    fn new(hidden: usize) -> Self {
        LstmState {
            c: vec![0.0; hidden],
            h: None,
        }
    }
}

/// Chainer's sigmoid: `tanh(x / 2) / 2 + 1 / 2` in float32.
fn sigmoid(x: f32) -> f32 {
    (x * 0.5).tanh() * 0.5 + 0.5
}

impl ChainerLstm {
    /// One step: `z = upward(x) + lateral(h)`, then Chainer's gate formulas; returns `h`.
    fn step(&self, x: &[f32], state: &mut LstmState, fma: FmaTaps) -> Vec<f32> {
        let mut z = vec![0.0f32; 4 * self.hidden];
        self.upward.apply(x, &mut z, fma);
        if let Some(h) = &state.h {
            let mut lateral = vec![0.0f32; 4 * self.hidden];
            self.lateral.dot(h, &mut lateral, fma);
            for (a, b) in z.iter_mut().zip(&lateral) {
                *a += b;
            }
        }
        let mut h = vec![0.0f32; self.hidden];
        for j in 0..self.hidden {
            let a = z[4 * j].tanh();
            let (i, f, o) = (
                sigmoid(z[4 * j + 1]),
                sigmoid(z[4 * j + 2]),
                sigmoid(z[4 * j + 3]),
            );
            let c = a * i + f * state.c[j];
            state.c[j] = c;
            h[j] = o * c.tanh();
        }
        state.h = Some(h.clone());
        h
    }
}

/// `acc[x] = fma(input[x + t], taps[t], acc[x])` for each tap `t` in order: what one output
/// of a sequential FMA dot product sees, for many outputs at once. SIMD across outputs through
/// `pulp` (runtime-dispatched; its `mul_add` is fused on every target, so every kernel rounds
/// alike). A GEMM crate cannot do this: it blocks and reorders each output's sum.
#[derive(Clone, Copy, Debug)]
struct FmaTaps {
    arch: pulp::Arch,
}

impl FmaTaps {
    fn detect() -> FmaTaps {
        FmaTaps {
            arch: pulp::Arch::new(),
        }
    }

    /// Applies the taps; `input` must hold `acc.len() + taps.len() - 1` values.
    fn apply(self, acc: &mut [f32], input: &[f32], taps: &[f32]) {
        assert!(
            input.len() + 1 >= acc.len() + taps.len(),
            "input too short for the taps"
        );
        self.arch.dispatch(Taps { acc, input, taps });
    }
}

struct Taps<'a> {
    acc: &'a mut [f32],
    input: &'a [f32],
    taps: &'a [f32],
}

impl pulp::WithSimd for Taps<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        match self.taps.len() {
            1 => self.run::<S, 1>(simd),
            KERNEL => self.run::<S, KERNEL>(simd),
            _ => self.run_scalar(0),
        }
    }
}

impl Taps<'_> {
    /// `N` taps over the vector part, then the scalar tail.
    #[inline(always)]
    fn run<S: pulp::Simd, const N: usize>(self, simd: S) {
        let (head, _) = S::as_mut_simd_f32s(self.acc);
        let vectors = head.len();
        let shifted: [&[S::f32s]; N] =
            std::array::from_fn(|t| &S::as_simd_f32s(&self.input[t..]).0[..vectors]);
        let weights: [S::f32s; N] = std::array::from_fn(|t| simd.splat_f32s(self.taps[t]));
        for (i, a) in head.iter_mut().enumerate() {
            let mut v = *a;
            for t in 0..N {
                v = simd.mul_add_f32s(shifted[t][i], weights[t], v);
            }
            *a = v;
        }
        self.run_scalar(vectors * S::F32_LANES);
    }

    /// Outputs `first..` one at a time.
    #[inline(always)]
    fn run_scalar(self, first: usize) {
        for (x, a) in self.acc.iter_mut().enumerate().skip(first) {
            for (t, &w) in self.taps.iter().enumerate() {
                *a = self.input[x + t].mul_add(w, *a);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fma_taps_round_like_sequential_scalar_fmas() {
        let input: Vec<f32> = (0..40)
            .map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.1373)
            .collect();
        let taps = [0.31f32, -1.7, 2.9e-3, 0.5, -0.77];
        // 21 outputs: vector lanes and a scalar tail on 4-, 8- and 16-lane targets.
        let mut expected = vec![0.25f32; 21];
        for (x, a) in expected.iter_mut().enumerate() {
            for (t, w) in taps.iter().enumerate() {
                *a = input[x + t].mul_add(*w, *a);
            }
        }
        let mut got = vec![0.25f32; 21];
        FmaTaps::detect().apply(&mut got, &input, &taps);
        assert_eq!(got, expected);
        // A product only a fused multiply-add keeps: (1 + 2^-12)^2 - (1 + 2^-11) = 2^-24.
        let e = 2f32.powi(-12);
        let mut fused = [-(1.0 + 2.0 * e); 17];
        FmaTaps::detect().apply(&mut fused, &[1.0 + e; 17], &[1.0 + e]);
        assert_eq!(
            fused,
            [e * e; 17],
            "every lane must fuse the multiply and the add"
        );
    }

    #[test]
    fn numpy_order_statistics_of_a_constant_map_are_exact_for_small_maps() {
        // 4 x 4 ones: the float32 sums are exact, mean 1, variance 0.
        let mut model = crate::test_support::random_model(ModelConfig {
            metric_branch: false,
            ..ModelConfig::default()
        });
        model.net.batch_norm_per_window = true;
        let net = ChainerNet::from_model(&model).unwrap();
        let map = Map {
            data: &[1.0; 16],
            stride: 4,
            rows: 4,
            cols: 4,
        };
        let affine = net.affine(net.norm1.as_ref(), 0, map);
        assert_eq!(affine.mean, 1.0);
        assert_eq!(affine.inv_std, net.norm1.as_ref().unwrap().eps.powf(-0.5));
    }

    #[test]
    fn refuses_the_metric_branch_and_matches_burn_in_eval_mode() {
        let with_metric = crate::test_support::random_model(ModelConfig::default());
        assert!(ChainerNet::from_model(&with_metric).is_err());
        let model = crate::test_support::random_model(ModelConfig {
            metric_branch: false,
            ..ModelConfig::default()
        });
        let frames = crate::test_support::random_piece(50, 3);
        let net = ChainerNet::from_model(&model).unwrap();
        let ours = net.generate_raw(&frames, 5..45, 2);
        let options = crate::generate::GenerateOptions {
            metric: MetricMode::Off,
            ..Default::default()
        };
        let burn = crate::generate::run_model_burn(&model, &frames, 5..45, &options);
        assert_eq!(ours.len(), 40);
        crate::test_support::assert_poses_close(&ours, &burn, 1e-4, "Chainer order vs burn");
        // Threads share a chunk's windows without changing a bit.
        assert_eq!(net.generate_raw(&frames, 5..45, 1), ours);
    }

    #[test]
    fn per_window_statistics_match_burn_per_window() {
        let mut model = crate::test_support::random_model(ModelConfig {
            metric_branch: false,
            ..ModelConfig::default()
        });
        model.net.batch_norm_per_window = true;
        let frames = crate::test_support::random_piece(40, 4);
        let net = ChainerNet::from_model(&model).unwrap();
        let ours = net.generate_raw(&frames, 0..40, 2);
        let options = crate::generate::GenerateOptions {
            metric: MetricMode::Off,
            chunk_frames: 16,
            ..Default::default()
        };
        let burn = crate::generate::run_model_burn(&model, &frames, 0..40, &options);
        crate::test_support::assert_poses_close(&ours, &burn, 1e-4, "Chainer order vs burn");
    }
}
