//! The weights of a trained [`PianistNet`] as plain f32 buffers, BatchNorm folded into the
//! convolutions, laid out for the column kernels and matrix products of the fast path.

use burn::nn::pool::MaxPool2d;
use burn::nn::{BatchNorm, Lstm, PaddingConfig2d};
use burn::prelude::*;

use super::FastError;
use crate::input::window::{METRIC_ROWS, PITCHES, WINDOW_FRAMES};
use crate::network::file::PianistModel;
use crate::network::model::{ModelConfig, PianistNet};
use crate::network::weights::{conv, linear, standard_lstm_forget_gate, values};

/// Width and height of the piano-roll convolution kernels (pitch x time).
pub(crate) const KERNEL: usize = 5;
/// Columns of the first convolution (and of the metric convolution) in a window.
pub(crate) const CONV1_COLS: usize = WINDOW_FRAMES - (KERNEL - 1);
/// Rows of the first convolution.
pub(crate) const CONV1_ROWS: usize = PITCHES - (KERNEL - 1);
/// Columns of the metric map after its (1, 2) max pool.
pub(crate) const METRIC_POOLED_COLS: usize = CONV1_COLS / 2;

/// Output length of a ceil-mode max pool whose stride equals its kernel (burn's
/// `calculate_pool_output_size` for that case): the last window may be partial.
fn ceil_pool_len(len: usize, kernel: usize) -> usize {
    len.div_ceil(kernel)
}

/// Sizes of every layer, derived from a [`ModelConfig`].
///
/// Time columns are counted within one 60-frame window; a "full" column is one whose value does
/// not depend on where the window ends (the partial last window of a ceil-mode pool does), so it
/// can be cached by the frame it starts at and shared between windows.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Geometry {
    /// Roll channels the input carries that can be non-zero: channel 0 (keys) and, when the
    /// model has it, channel 1 (left-hand hint). Further channels are always zero.
    pub used_channels: usize,
    /// Channels of the first convolution.
    pub c1: usize,
    /// Channels of the second convolution.
    pub c2: usize,
    /// First pool: pitch kernel.
    pub pool1_pitch: usize,
    /// First pool: time kernel (= stride).
    pub pool1_time: usize,
    /// Second pool: pitch kernel.
    pub pool2_pitch: usize,
    /// Second pool: time kernel (= stride).
    pub pool2_time: usize,
    /// Rows after the first pool.
    pub pool1_rows: usize,
    /// Columns after the first pool.
    pub pool1_cols: usize,
    /// The first pool's last column is partial (56 is not a multiple of its time kernel).
    pub partial1: bool,
    /// Rows of the second convolution.
    pub conv2_rows: usize,
    /// Columns of the second convolution.
    pub conv2_cols: usize,
    /// Leading columns of the second convolution that are full (all but a last one that reads
    /// the first pool's partial column).
    pub full_conv2_cols: usize,
    /// Rows after the second pool.
    pub pool2_rows: usize,
    /// Columns after the second pool.
    pub pool2_cols: usize,
    /// Leading columns of the second pool made of `pool2_time` full convolution columns.
    pub full_pool2_cols: usize,
    /// Size of the piano-roll feature.
    pub roll_features: usize,
    /// Metric branch: (convolution channels, feature size).
    pub metric: Option<(usize, usize)>,
    /// LSTM input size.
    pub lstm_input: usize,
    /// First LSTM hidden size.
    pub lstm1: usize,
    /// Second LSTM hidden size.
    pub lstm2: usize,
}

impl Geometry {
    /// The sizes of a valid configuration.
    pub fn new(config: &ModelConfig) -> Result<Self, FastError> {
        config.validate().map_err(FastError::Unsupported)?;
        let [pool1_pitch, pool1_time] = config.pool1;
        let [pool2_pitch, pool2_time] = config.pool2;
        let pool1_rows = ceil_pool_len(CONV1_ROWS, pool1_pitch);
        let pool1_cols = ceil_pool_len(CONV1_COLS, pool1_time);
        let partial1 = CONV1_COLS % pool1_time != 0;
        let conv2_rows = pool1_rows - (KERNEL - 1);
        let conv2_cols = pool1_cols - (KERNEL - 1);
        let full_conv2_cols = conv2_cols - partial1 as usize;
        let geometry = Geometry {
            used_channels: config.roll_channels.min(2),
            c1: config.conv1_channels,
            c2: config.conv2_channels,
            pool1_pitch,
            pool1_time,
            pool2_pitch,
            pool2_time,
            pool1_rows,
            pool1_cols,
            partial1,
            conv2_rows,
            conv2_cols,
            full_conv2_cols,
            pool2_rows: ceil_pool_len(conv2_rows, pool2_pitch),
            pool2_cols: ceil_pool_len(conv2_cols, pool2_time),
            full_pool2_cols: full_conv2_cols / pool2_time,
            roll_features: config.roll_features,
            metric: config
                .metric_branch
                .then_some((config.metric_channels, config.metric_features)),
            lstm_input: config.lstm_input(),
            lstm1: config.lstm1_hidden,
            lstm2: config.lstm2_hidden,
        };
        if geometry.roll_flat_len() != config.roll_flat_len() {
            return Err(FastError::Unsupported(format!(
                "flattened roll map of {} values where the model has {}",
                geometry.roll_flat_len(),
                config.roll_flat_len()
            )));
        }
        Ok(geometry)
    }

    /// Floats in one pooled first-layer column (`[pitch][channel]`).
    pub fn pool1_len(&self) -> usize {
        self.pool1_rows * self.c1
    }

    /// Floats in one pooled second-layer column (`[pitch][channel]`).
    pub fn pool2_len(&self) -> usize {
        self.pool2_rows * self.c2
    }

    /// Length of the im2col row of the second convolution: 5 time taps x 5 pitch taps x c1.
    pub fn conv2_depth(&self) -> usize {
        KERNEL * KERNEL * self.c1
    }

    /// Size of the flattened roll map.
    pub fn roll_flat_len(&self) -> usize {
        self.pool2_cols * self.pool2_len()
    }

    /// Window columns of the second pool that depend on where the window ends.
    pub fn special_pool2_cols(&self) -> std::ops::Range<usize> {
        self.full_pool2_cols..self.pool2_cols
    }

    /// Frames after its start that a full column of each layer reads (its span minus one):
    /// first convolution, first pool, second convolution, second pool.
    pub fn reach(&self) -> [usize; 4] {
        let conv1 = KERNEL - 1;
        let pool1 = conv1 + self.pool1_time - 1;
        let conv2 = pool1 + (KERNEL - 1) * self.pool1_time;
        let pool2 = conv2 + (self.pool2_time - 1) * self.pool1_time;
        [conv1, pool1, conv2, pool2]
    }
}

/// Weights of one LSTM with its four gates stacked, ready for one matrix-vector product per
/// step over the concatenated `[input, hidden]` vector.
#[derive(Clone, Debug)]
pub(crate) struct LstmWeights {
    /// Input size.
    pub input: usize,
    /// Hidden size.
    pub hidden: usize,
    /// `[4 * hidden][input + hidden]` row-major, gate blocks in the order input, forget,
    /// output, cell; columns `0..input` act on the input, the rest on the hidden state.
    pub weight: Vec<f32>,
    /// `[4 * hidden]`: the input and hidden transforms' biases summed.
    pub bias: Vec<f32>,
}

impl LstmWeights {
    /// Row length of [`LstmWeights::weight`].
    pub fn row_len(&self) -> usize {
        self.input + self.hidden
    }
}

/// Weights of the metric branch.
#[derive(Clone, Debug)]
pub(crate) struct MetricWeights {
    /// Convolution channels.
    pub channels: usize,
    /// Feature size.
    pub features: usize,
    /// Convolution, `[row][time tap][channel]`: what one set metric cell adds.
    pub conv_w: Vec<f32>,
    /// Convolution bias, `[channel]`.
    pub conv_b: Vec<f32>,
    /// Linear layer, `[feature][pooled column][channel]` row-major.
    pub fc_w: Vec<f32>,
    /// Linear bias, `[feature]`.
    pub fc_b: Vec<f32>,
}

/// A trained network's weights for the fast path (see [`crate::network::fast`]).
#[derive(Clone, Debug)]
pub struct FastNet {
    /// The configuration the weights came with.
    pub(crate) config: ModelConfig,
    /// Layer sizes.
    pub(crate) geo: Geometry,
    /// Slope of the leaky ReLU.
    pub(crate) slope: f32,
    /// First convolution with BatchNorm folded, `[channel in][pitch tap][time tap][channel out]`:
    /// what one set piano-roll cell adds to the rows it touches.
    pub(crate) conv1_w: Vec<f32>,
    /// First convolution bias (BatchNorm folded), `[channel]`.
    pub(crate) conv1_b: Vec<f32>,
    /// Second convolution with BatchNorm folded, `[channel out][time tap][pitch tap][channel in]`
    /// row-major: one row per output channel over the im2col order.
    pub(crate) conv2_w: Vec<f32>,
    /// Second convolution bias (BatchNorm folded), `[channel]`.
    pub(crate) conv2_b: Vec<f32>,
    /// Roll linear layer, `[pooled column][feature][pitch][channel]` row-major: block `q`
    /// (`roll_features x pool2_len`) maps the window's pooled column `q` to the feature.
    pub(crate) roll_fc_w: Vec<f32>,
    /// Roll linear bias, `[feature]`.
    pub(crate) roll_fc_b: Vec<f32>,
    /// The metric branch, when the model has one.
    pub(crate) metric: Option<MetricWeights>,
    /// First LSTM.
    pub(crate) lstm1: LstmWeights,
    /// Second LSTM.
    pub(crate) lstm2: LstmWeights,
    /// Values per frame of the output layer: 16, or 24 for a 3-D head ([`ModelConfig::output`]).
    pub(crate) outputs: usize,
    /// Output layer, `[outputs][lstm2]` row-major.
    pub(crate) out_w: Vec<f32>,
    /// Output bias, `[outputs]`.
    pub(crate) out_b: Vec<f32>,
}

/// `[out][in]` row-major from `[in][out]` row-major.
fn transposed(w: &[f32], input: usize, output: usize) -> Vec<f32> {
    let mut t = vec![0.0; w.len()];
    for i in 0..input {
        for o in 0..output {
            t[o * input + i] = w[i * output + o];
        }
    }
    t
}

/// Eval-mode BatchNorm as a per-channel (scale, shift): `y = x * scale + shift`.
fn batch_norm(
    bn: Option<&BatchNorm>,
    name: &str,
    channels: usize,
) -> Result<(Vec<f64>, Vec<f64>), FastError> {
    let Some(bn) = bn else {
        return Ok((vec![1.0; channels], vec![0.0; channels]));
    };
    let get = |t: Tensor<1>, what: &str| values(t, &format!("{name}.{what}"), [channels]);
    let gamma = get(bn.gamma.val(), "gamma")?;
    let beta = get(bn.beta.val(), "beta")?;
    let mean = get(bn.running_mean.value(), "running_mean")?;
    let var = get(bn.running_var.value(), "running_var")?;
    let scale: Vec<f64> = (0..channels)
        .map(|c| gamma[c] as f64 / (var[c] as f64 + bn.epsilon).sqrt())
        .collect();
    let shift = (0..channels)
        .map(|c| beta[c] as f64 - mean[c] as f64 * scale[c])
        .collect();
    Ok((scale, shift))
}

/// Folds a per-channel (scale, shift) into a convolution's weight (`[out][...]`) and bias.
fn fold(w: &mut [f32], b: &mut [f32], (scale, shift): (Vec<f64>, Vec<f64>)) {
    let per_channel = w.len() / b.len();
    for (o, row) in w.chunks_exact_mut(per_channel).enumerate() {
        for v in row {
            *v = (*v as f64 * scale[o]) as f32;
        }
        b[o] = (b[o] as f64 * scale[o] + shift[o]) as f32;
    }
}

fn check_pool(
    pool: &MaxPool2d,
    name: &str,
    kernel: [usize; 2],
    ceil: bool,
) -> Result<(), FastError> {
    if pool.kernel_size != kernel
        || pool.stride != kernel
        || pool.dilation != [1, 1]
        || pool.ceil_mode != ceil
        || !matches!(pool.padding, PaddingConfig2d::Valid)
    {
        return Err(FastError::Unsupported(format!(
            "{name}: not the {kernel:?} max pool the configuration implies"
        )));
    }
    Ok(())
}

fn lstm(l: &Lstm, name: &str, input: usize, hidden: usize) -> Result<LstmWeights, FastError> {
    let forget = standard_lstm_forget_gate(l, name, hidden)?;
    let row = input + hidden;
    let mut weight = vec![0.0; 4 * hidden * row];
    let mut bias = vec![0.0; 4 * hidden];
    for (gate, controller) in [&l.input_gate, forget, &l.output_gate, &l.cell_gate]
        .into_iter()
        .enumerate()
    {
        let (wi, bi) = linear(
            &controller.input_transform,
            &format!("{name}.gate{gate}.input"),
            input,
            hidden,
        )?;
        let (wh, bh) = linear(
            &controller.hidden_transform,
            &format!("{name}.gate{gate}.hidden"),
            hidden,
            hidden,
        )?;
        for j in 0..hidden {
            let out = &mut weight[(gate * hidden + j) * row..(gate * hidden + j + 1) * row];
            for (k, v) in out[..input].iter_mut().enumerate() {
                *v = wi[k * hidden + j];
            }
            for (k, v) in out[input..].iter_mut().enumerate() {
                *v = wh[k * hidden + j];
            }
            bias[gate * hidden + j] = bi[j] + bh[j];
        }
    }
    Ok(LstmWeights {
        input,
        hidden,
        weight,
        bias,
    })
}

impl FastNet {
    /// Extracts the weights of a model in inference mode, folding BatchNorm into the
    /// convolutions.
    ///
    /// Fails for what the fast path does not implement, so the caller falls back to burn:
    /// BatchNorm on per-window statistics (`batch_norm_per_window`, the authors' compat
    /// option, which cannot fold) and layers that differ from what [`ModelConfig`] builds.
    pub fn from_model(model: &PianistModel) -> Result<FastNet, FastError> {
        if model.net.batch_norm_per_window || model.header.batch_norm_per_window {
            return Err(FastError::Unsupported(
                "BatchNorm on per-window statistics (batch_norm_per_window) cannot be folded"
                    .into(),
            ));
        }
        Self::from_net(&model.net, &model.header.config)
    }

    /// As [`FastNet::from_model`] for a bare network and its configuration.
    pub fn from_net(net: &PianistNet, config: &ModelConfig) -> Result<FastNet, FastError> {
        if net.batch_norm_per_window {
            return Err(FastError::Unsupported(
                "BatchNorm on per-window statistics (batch_norm_per_window) cannot be folded"
                    .into(),
            ));
        }
        let geo = Geometry::new(config)?;
        if net.bn1.is_some() != config.batch_norm || net.bn2.is_some() != config.batch_norm {
            return Err(FastError::Unsupported(
                "BatchNorm layers differ from the configuration".into(),
            ));
        }
        check_pool(&net.pool1, "pool1", config.pool1, true)?;
        check_pool(&net.pool2, "pool2", config.pool2, true)?;
        let (c0, c1, c2) = (config.roll_channels, geo.c1, geo.c2);

        let (mut w1, mut b1) = conv(&net.conv1, "conv1", [c1, c0, KERNEL, KERNEL])?;
        fold(&mut w1, &mut b1, batch_norm(net.bn1.as_ref(), "bn1", c1)?);
        // [o][ci][kh][kt] -> [ci][kh][kt][o]; channels that are always zero are dropped.
        let mut conv1_w = vec![0.0; geo.used_channels * KERNEL * KERNEL * c1];
        for o in 0..c1 {
            for ci in 0..geo.used_channels {
                for tap in 0..KERNEL * KERNEL {
                    conv1_w[(ci * KERNEL * KERNEL + tap) * c1 + o] =
                        w1[(o * c0 + ci) * KERNEL * KERNEL + tap];
                }
            }
        }

        let (mut w2, mut b2) = conv(&net.conv2, "conv2", [c2, c1, KERNEL, KERNEL])?;
        fold(&mut w2, &mut b2, batch_norm(net.bn2.as_ref(), "bn2", c2)?);
        // [o][ci][kh][kw] -> [o][kw][kh][ci], the im2col order of the column kernel.
        let depth = geo.conv2_depth();
        let mut conv2_w = vec![0.0; c2 * depth];
        for o in 0..c2 {
            for ci in 0..c1 {
                for kh in 0..KERNEL {
                    for kw in 0..KERNEL {
                        conv2_w[o * depth + (kw * KERNEL + kh) * c1 + ci] =
                            w2[((o * c1 + ci) * KERNEL + kh) * KERNEL + kw];
                    }
                }
            }
        }

        // burn flattens [c2][pitch][col]; the fast path keeps one [feature][pitch][c2] block
        // per pooled column.
        let flat = geo.roll_flat_len();
        let rf = geo.roll_features;
        let (wf, roll_fc_b) = linear(&net.roll_fc, "roll_fc", flat, rf)?;
        let mut roll_fc_w = vec![0.0; rf * flat];
        let (rows2, cols2, len2) = (geo.pool2_rows, geo.pool2_cols, geo.pool2_len());
        for o in 0..c2 {
            for h in 0..rows2 {
                for q in 0..cols2 {
                    let burn_index = (o * rows2 + h) * cols2 + q;
                    for f in 0..rf {
                        roll_fc_w[(q * rf + f) * len2 + h * c2 + o] = wf[burn_index * rf + f];
                    }
                }
            }
        }

        let metric = match (&net.metric_conv, &net.metric_fc, geo.metric) {
            (Some(mconv), Some(mfc), Some((mc, mf))) => {
                check_pool(&net.metric_pool, "metric_pool", [1, 2], false)?;
                let (w, conv_b) = conv(mconv, "metric_conv", [mc, 1, METRIC_ROWS, KERNEL])?;
                let mut conv_w = vec![0.0; METRIC_ROWS * KERNEL * mc];
                for o in 0..mc {
                    for tap in 0..METRIC_ROWS * KERNEL {
                        conv_w[tap * mc + o] = w[o * METRIC_ROWS * KERNEL + tap];
                    }
                }
                let mflat = mc * METRIC_POOLED_COLS;
                let (w, fc_b) = linear(mfc, "metric_fc", mflat, mf)?;
                // burn flattens [channel][col]; the fast path gathers [col][channel].
                let mut fc_w = vec![0.0; mf * mflat];
                for o in 0..mc {
                    for q in 0..METRIC_POOLED_COLS {
                        for f in 0..mf {
                            fc_w[f * mflat + q * mc + o] = w[(o * METRIC_POOLED_COLS + q) * mf + f];
                        }
                    }
                }
                Some(MetricWeights {
                    channels: mc,
                    features: mf,
                    conv_w,
                    conv_b,
                    fc_w,
                    fc_b,
                })
            }
            (None, None, None) => None,
            _ => {
                return Err(FastError::Unsupported(
                    "metric branch layers differ from the configuration".into(),
                ))
            }
        };

        let lstm1 = lstm(&net.lstm1, "lstm1", geo.lstm_input, geo.lstm1)?;
        let lstm2 = lstm(&net.lstm2, "lstm2", geo.lstm1, geo.lstm2)?;
        let outputs = config.output.values();
        let (wo, out_b) = linear(&net.out, "out", geo.lstm2, outputs)?;
        Ok(FastNet {
            config: config.clone(),
            slope: net.activation.negative_slope as f32,
            conv1_w,
            conv1_b: b1,
            conv2_w,
            conv2_b: b2,
            roll_fc_w,
            roll_fc_b,
            metric,
            lstm1,
            lstm2,
            outputs,
            out_w: transposed(&wo, geo.lstm2, outputs),
            out_b,
            geo,
        })
    }

    /// The configuration of the network the weights came from.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Values per frame the network outputs (16, or 24 for a 3-D head).
    pub fn output_values(&self) -> usize {
        self.outputs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::model::default_device;

    #[test]
    fn geometry_matches_the_network_for_odd_pools() {
        for (pool1, pool2) in [
            ([3, 2], [2, 2]),
            ([2, 3], [3, 2]),
            ([4, 8], [2, 1]),
            ([1, 5], [8, 4]),
            ([3, 7], [1, 3]),
        ] {
            let config = ModelConfig {
                pool1,
                pool2,
                ..Default::default()
            };
            let g = Geometry::new(&config).unwrap();
            assert_eq!(
                g.roll_flat_len(),
                config.roll_flat_len(),
                "{pool1:?} {pool2:?}"
            );
            assert!(g.full_pool2_cols * g.pool2_time <= g.full_conv2_cols);
            // Every full column fits inside one window.
            assert!(g.reach()[3] < WINDOW_FRAMES || g.full_pool2_cols == 0);
        }
        let g = Geometry::new(&ModelConfig::default()).unwrap();
        assert_eq!(
            (
                g.pool1_rows,
                g.pool1_cols,
                g.conv2_rows,
                g.conv2_cols,
                g.pool2_rows,
                g.pool2_cols
            ),
            (42, 28, 38, 24, 19, 12)
        );
        assert!(!g.partial1 && g.special_pool2_cols().is_empty());
    }

    #[test]
    fn per_window_batch_norm_is_refused() {
        let mut model = PianistModel::new(ModelConfig::default(), &default_device());
        assert!(FastNet::from_model(&model).is_ok());
        model.net.batch_norm_per_window = true;
        assert!(matches!(
            FastNet::from_model(&model),
            Err(FastError::Unsupported(_))
        ));
    }
}
