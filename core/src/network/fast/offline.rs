//! Offline generation on the fast path: the piano roll of a piece convolved once, per-frame
//! features from batched matrix products, then the LSTMs over the sequence.
//!
//! The piece is cut into chunks of output frames; a chunk computes every column (every pooling
//! phase) its windows read, plus a 59-frame halo. Chunks are independent, so with two threads
//! a worker computes chunk features while the calling thread runs the (sequential) LSTMs on the
//! chunks finished so far and helps with the features when it would otherwise wait.

use std::ops::Range;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

use super::columns::{conv1_column, conv2_column, max_of, metric_column, Conv2Scratch, FrameBits};
use super::kernels::{leaky_relu, lstm_update, matmul, matmul_dot, MatRef};
use super::weights::{FastNet, LstmWeights, CONV1_COLS, CONV1_ROWS, KERNEL, METRIC_POOLED_COLS};
use crate::input::frames::FrameInput;
use crate::input::window::{MetricMode, PAST_FRAMES, WINDOW_FRAMES};
use crate::skeleton::Pose;

/// Output frames per feature chunk: the 59-frame halo costs about 10 % at this size, and a
/// chunk's buffers (a few MB) stay near the cache.
const CHUNK_FRAMES: usize = 512;

/// The frames of a piece as window columns (absent outside the piece).
struct Source<'a> {
    frames: &'a [FrameInput],
    hand_hint: bool,
}

impl Source<'_> {
    fn bits(&self, index: i64) -> FrameBits {
        usize::try_from(index)
            .ok()
            .and_then(|i| self.frames.get(i))
            .map_or(FrameBits::ABSENT, |f| FrameBits::of(f, self.hand_hint))
    }
}

/// Buffers of one chunk's feature computation (one per thread, reused across chunks).
#[derive(Default)]
struct ChunkScratch {
    frames: Vec<FrameBits>,
    conv1_rows: Vec<f32>,
    /// First convolution, pitch-pooled, one column per start frame.
    conv1: Vec<f32>,
    /// First pool, one full column per start frame (every phase), plus 4 rows of padding.
    pool1: Vec<f32>,
    /// Second convolution before its pitch pool: `[start][pool1 pitch][c2]`.
    conv2_rows: Vec<f32>,
    /// Second convolution, pitch-pooled.
    conv2: Vec<f32>,
    /// Second pool, one full column per start frame.
    pool2: Vec<f32>,
    /// Per window: its second-pool columns that depend on where it ends.
    special: Vec<f32>,
    pool1_last: Vec<f32>,
    conv2_last: Vec<f32>,
    conv2_scratch: Option<Conv2Scratch>,
    metric: Vec<f32>,
    /// Per window: the pooled metric map, `[col][channel]`.
    metric_map: Vec<f32>,
    roll_out: Vec<f32>,
    metric_out: Vec<f32>,
}

/// The 5 frames a convolution column starting at `start` reads.
fn five(frames: &[FrameBits], start: usize) -> [&FrameBits; KERNEL] {
    std::array::from_fn(|k| &frames[start + k])
}

/// Per-frame LSTM input features of output frames `outputs` into `features`
/// (`outputs.len() x lstm_input` row-major).
fn chunk_features(
    net: &FastNet,
    src: &Source<'_>,
    mode: MetricMode,
    outputs: Range<usize>,
    s: &mut ChunkScratch,
    features: &mut [f32],
) {
    let g = &net.geo;
    let n = outputs.len();
    let lo = outputs.start as i64 - PAST_FRAMES as i64;
    let (c1, c2, kt1, kt2) = (g.c1, g.c2, g.pool1_time, g.pool2_time);
    let (len1, len2) = (g.pool1_len(), g.pool2_len());
    s.frames.clear();
    s.frames
        .extend((0..n + WINDOW_FRAMES - 1).map(|k| src.bits(lo + k as i64)));

    // First convolution: every column the chunk's windows read.
    let cols1 = n + CONV1_COLS - 1;
    s.conv1.resize(cols1 * len1, 0.0);
    s.conv1_rows.resize(CONV1_ROWS * c1, 0.0);
    for (start, out) in s.conv1.chunks_exact_mut(len1).enumerate() {
        conv1_column(net, five(&s.frames, start), &mut s.conv1_rows, out);
    }
    // First pool: a full column at every start (the windows' phases differ).
    let pool1_cols = cols1 + 1 - kt1;
    s.pool1.clear();
    s.pool1.resize(pool1_cols * len1 + (KERNEL - 1) * c1, 0.0);
    for (start, out) in s.pool1.chunks_exact_mut(len1).take(pool1_cols).enumerate() {
        max_of(
            out,
            s.conv1[start * len1..(start + kt1) * len1].chunks_exact(len1),
        );
    }
    // Second convolution at every start, one product per time tap. Row r of tap kw's view is
    // the 5 x c1 patch at pitch r of the pooled columns laid end to end: rows at a pitch past
    // the column's last valid one straddle into the next column and are discarded.
    let conv2_cols = pool1_cols - (KERNEL - 1) * kt1;
    let rows = conv2_cols * g.pool1_rows;
    let patch = KERNEL * c1;
    s.conv2_rows.resize(rows * c2, 0.0);
    for kw in 0..KERNEL {
        matmul(
            &mut s.conv2_rows,
            c2,
            MatRef::new(&s.pool1, kw * kt1 * len1, rows, patch, c1, 1),
            MatRef::new(&net.conv2_w, kw * patch, patch, c2, 1, g.conv2_depth()),
            kw > 0,
        );
    }
    s.conv2.resize(conv2_cols * len2, 0.0);
    for (column, out) in s
        .conv2_rows
        .chunks_exact_mut(g.pool1_rows * c2)
        .zip(s.conv2.chunks_exact_mut(len2))
    {
        let valid = &mut column[..g.conv2_rows * c2];
        for row in valid.chunks_exact_mut(c2) {
            for (v, b) in row.iter_mut().zip(&net.conv2_b) {
                *v += b;
            }
        }
        leaky_relu(valid, net.slope);
        super::kernels::pitch_pool(valid, c2, g.pool2_pitch, out);
    }
    // Second pool: full columns.
    let pool2_cols = conv2_cols.saturating_sub((kt2 - 1) * kt1);
    s.pool2.resize(pool2_cols * len2, 0.0);
    for (start, out) in s.pool2.chunks_exact_mut(len2).enumerate() {
        max_of(
            out,
            (0..kt2).map(|j| &s.conv2[(start + j * kt1) * len2..(start + j * kt1 + 1) * len2]),
        );
    }
    // Columns that depend on where each window ends (ceil-mode pools only).
    let specials = g.special_pool2_cols();
    if !specials.is_empty() {
        s.special.resize(n * specials.len() * len2, 0.0);
        s.pool1_last.resize(len1, 0.0);
        s.conv2_last.resize(len2, 0.0);
        let scratch = s
            .conv2_scratch
            .get_or_insert_with(|| Conv2Scratch::new(net));
        for w in 0..n {
            if g.partial1 {
                let first = w + (g.pool1_cols - 1) * kt1;
                max_of(
                    &mut s.pool1_last,
                    s.conv1[first * len1..(w + CONV1_COLS) * len1].chunks_exact(len1),
                );
                let first = w + (g.pool1_cols - KERNEL) * kt1;
                let (pool1, last) = (&s.pool1, &s.pool1_last);
                let inputs = std::array::from_fn(|kw| {
                    if kw + 1 < KERNEL {
                        &pool1[(first + kw * kt1) * len1..(first + kw * kt1 + 1) * len1]
                    } else {
                        &last[..]
                    }
                });
                conv2_column(net, inputs, scratch, &mut s.conv2_last);
            }
            for (k, q) in specials.clone().enumerate() {
                let cols = q * kt2..((q + 1) * kt2).min(g.conv2_cols);
                let (conv2, last) = (&s.conv2, &s.conv2_last);
                let sources = cols.map(|j| {
                    if j < g.full_conv2_cols {
                        &conv2[(w + j * kt1) * len2..(w + j * kt1 + 1) * len2]
                    } else {
                        &last[..]
                    }
                });
                let out = &mut s.special[(w * specials.len() + k) * len2..][..len2];
                max_of(out, sources);
            }
        }
    }
    // Roll linear layer: one product per second-pool column; window w's column q is the full
    // column starting q * kt2 * kt1 frames after the window's first frame.
    let rf = g.roll_features;
    s.roll_out.resize(n * rf, 0.0);
    for row in s.roll_out.chunks_exact_mut(rf) {
        row.copy_from_slice(&net.roll_fc_b);
    }
    for q in 0..g.full_pool2_cols {
        let a = MatRef::new(&s.pool2, q * kt2 * kt1 * len2, n, len2, len2, 1);
        let b = MatRef::new(&net.roll_fc_w, q * rf * len2, len2, rf, 1, len2);
        matmul(&mut s.roll_out, rf, a, b, true);
    }
    for (k, q) in specials.clone().enumerate() {
        let a = MatRef::new(&s.special, k * len2, n, len2, specials.len() * len2, 1);
        let b = MatRef::new(&net.roll_fc_w, q * rf * len2, len2, rf, 1, len2);
        matmul(&mut s.roll_out, rf, a, b, true);
    }
    leaky_relu(&mut s.roll_out, net.slope);
    let width = g.lstm_input;
    for (f, r) in features
        .chunks_exact_mut(width)
        .zip(s.roll_out.chunks_exact(rf))
    {
        f[..rf].copy_from_slice(r);
    }
    // Metric branch.
    if let Some(m) = &net.metric {
        let mc = m.channels;
        s.metric.resize(cols1 * mc, 0.0);
        for (start, out) in s.metric.chunks_exact_mut(mc).enumerate() {
            metric_column(net, five(&s.frames, start), mode, out);
        }
        let mflat = METRIC_POOLED_COLS * mc;
        s.metric_map.resize(n * mflat, 0.0);
        for (w, map) in s.metric_map.chunks_exact_mut(mflat).enumerate() {
            for (q, out) in map.chunks_exact_mut(mc).enumerate() {
                let (a, b) = (
                    &s.metric[(w + 2 * q) * mc..][..mc],
                    &s.metric[(w + 2 * q + 1) * mc..][..mc],
                );
                for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
                    *o = x.max(*y);
                }
            }
        }
        s.metric_out.resize(n * m.features, 0.0);
        for row in s.metric_out.chunks_exact_mut(m.features) {
            row.copy_from_slice(&m.fc_b);
        }
        let b = MatRef::new(&m.fc_w, 0, mflat, m.features, 1, mflat);
        matmul(
            &mut s.metric_out,
            m.features,
            MatRef::row_major(&s.metric_map, n, mflat),
            b,
            true,
        );
        leaky_relu(&mut s.metric_out, net.slope);
        for (f, r) in features
            .chunks_exact_mut(width)
            .zip(s.metric_out.chunks_exact(m.features))
        {
            f[rf..rf + m.features].copy_from_slice(r);
        }
    }
}

/// One LSTM layer run over a sequence, state carried across calls.
struct LstmRun {
    hidden: Vec<f32>,
    cell: Vec<f32>,
    gates: Vec<f32>,
    /// Hidden state per frame of the last sequence.
    output: Vec<f32>,
}

impl LstmRun {
    fn new(l: &LstmWeights) -> Self {
        LstmRun {
            hidden: vec![0.0; l.hidden],
            cell: vec![0.0; l.hidden],
            gates: Vec::new(),
            output: Vec::new(),
        }
    }

    /// Runs `input` (`frames x l.input`): input transforms as one product, then the recurrence.
    fn run(&mut self, l: &LstmWeights, input: &[f32], frames: usize) {
        let (h, row) = (l.hidden, l.row_len());
        self.gates.resize(frames * 4 * h, 0.0);
        for g in self.gates.chunks_exact_mut(4 * h) {
            g.copy_from_slice(&l.bias);
        }
        let w_input = MatRef::new(&l.weight, 0, l.input, 4 * h, 1, row);
        matmul(
            &mut self.gates,
            4 * h,
            MatRef::row_major(input, frames, l.input),
            w_input,
            true,
        );
        let w_hidden = MatRef::new(&l.weight, l.input, 4 * h, h, row, 1);
        self.output.resize(frames * h, 0.0);
        for (gates, out) in self
            .gates
            .chunks_exact_mut(4 * h)
            .zip(self.output.chunks_exact_mut(h))
        {
            matmul_dot(gates, 1, w_hidden, MatRef::column(&self.hidden), true);
            lstm_update(gates, &mut self.cell, &mut self.hidden);
            out.copy_from_slice(&self.hidden);
        }
    }
}

/// The network's raw output for frames `range` of a piece on one thread, with the semantics of
/// `generate::run_model`: the LSTM starts from zero at `range.start`, windows are zero-padded
/// outside the piece, a two-channel model gets the left-hand hint. Normalized coordinates of a
/// 2-D head; a 3-D head's output is [`generate_values`].
pub fn generate_raw(
    net: &FastNet,
    frames: &[FrameInput],
    range: Range<usize>,
    mode: MetricMode,
) -> Vec<Pose> {
    generate_raw_threads(net, frames, range, mode, 1)
}

/// [`generate_raw`] with the convolutional part spread over `threads` threads (the LSTMs are
/// sequential and stay on the calling thread). The result does not depend on `threads`.
pub fn generate_raw_threads(
    net: &FastNet,
    frames: &[FrameInput],
    range: Range<usize>,
    mode: MetricMode,
    threads: usize,
) -> Vec<Pose> {
    generate_values_threads(net, frames, range, mode, threads)
        .chunks_exact(net.outputs)
        .map(Pose::from_interleaved)
        .collect()
}

/// The network's output values for frames `range`, [`FastNet::output_values`] per frame in
/// frame order, for any head (as [`generate_raw`] on one thread).
pub fn generate_values(
    net: &FastNet,
    frames: &[FrameInput],
    range: Range<usize>,
    mode: MetricMode,
) -> Vec<f32> {
    generate_values_threads(net, frames, range, mode, 1)
}

/// [`generate_values`] with the convolutional part on `threads` threads.
pub fn generate_values_threads(
    net: &FastNet,
    frames: &[FrameInput],
    range: Range<usize>,
    mode: MetricMode,
    threads: usize,
) -> Vec<f32> {
    let src = Source {
        frames,
        hand_hint: net.geo.used_channels > 1,
    };
    let chunks: Vec<Range<usize>> = range
        .clone()
        .step_by(CHUNK_FRAMES)
        .map(|start| start..(start + CHUNK_FRAMES).min(range.end))
        .collect();
    let width = net.geo.lstm_input;
    let results: Vec<OnceLock<Vec<f32>>> = chunks.iter().map(|_| OnceLock::new()).collect();
    let next_chunk = AtomicUsize::new(0);
    // Computes the next chunk nobody has taken; false when none is left.
    let work = |scratch: &mut ChunkScratch| -> bool {
        let k = next_chunk.fetch_add(1, Ordering::Relaxed);
        let Some(chunk) = chunks.get(k) else {
            return false;
        };
        let mut features = vec![0.0; chunk.len() * width];
        chunk_features(net, &src, mode, chunk.clone(), scratch, &mut features);
        results[k]
            .set(features)
            .expect("each chunk is computed once");
        true
    };
    let outputs = net.outputs;
    let mut values = Vec::with_capacity(range.len() * outputs);
    std::thread::scope(|scope| {
        for _ in 1..threads.min(chunks.len()) {
            scope.spawn(|| {
                let mut scratch = ChunkScratch::default();
                while work(&mut scratch) {}
            });
        }
        let mut scratch = ChunkScratch::default();
        let (mut lstm1, mut lstm2) = (LstmRun::new(&net.lstm1), LstmRun::new(&net.lstm2));
        let mut out = Vec::new();
        for (chunk, result) in chunks.iter().zip(&results) {
            let features = loop {
                if let Some(f) = result.get() {
                    break f;
                }
                if !work(&mut scratch) {
                    std::thread::yield_now();
                }
            };
            let n = chunk.len();
            lstm1.run(&net.lstm1, features, n);
            lstm2.run(&net.lstm2, &lstm1.output, n);
            out.resize(n * outputs, 0.0);
            for row in out.chunks_exact_mut(outputs) {
                row.copy_from_slice(&net.out_b);
            }
            let w_out = MatRef::new(&net.out_w, 0, net.geo.lstm2, outputs, 1, net.geo.lstm2);
            matmul(
                &mut out,
                outputs,
                MatRef::row_major(&lstm2.output, n, net.geo.lstm2),
                w_out,
                true,
            );
            values.extend_from_slice(&out);
        }
    });
    values
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{run_model_burn_values, GenerateOptions};
    use crate::input::window::{piece_window_channels, METRIC_LEN, ROLL_LEN};
    use crate::network::file::PianistModel;
    use crate::network::model::{default_device, metric_tensor, roll_tensor, to_vec, ModelConfig};
    use crate::test_support::{max_abs_diff, random_model, random_piece};

    fn flat(poses: &[Pose]) -> Vec<f32> {
        poses.iter().flat_map(Pose::to_interleaved).collect()
    }

    /// burn's window path (`PianistNet::forward_sequence` on `piece_window_channels` windows):
    /// the reference semantics, for every configuration.
    fn window_path(
        model: &PianistModel,
        piece: &[FrameInput],
        range: Range<usize>,
        mode: MetricMode,
    ) -> Vec<f32> {
        let device = default_device();
        let (n, channels) = (range.len(), model.header.config.roll_channels);
        let (mut roll, mut metric) = (
            vec![0.0; n * ROLL_LEN * channels],
            vec![0.0; n * METRIC_LEN],
        );
        for (i, frame) in range.enumerate() {
            let r = &mut roll[i * ROLL_LEN * channels..(i + 1) * ROLL_LEN * channels];
            piece_window_channels(
                piece,
                frame,
                mode,
                channels,
                r,
                &mut metric[i * METRIC_LEN..(i + 1) * METRIC_LEN],
            );
        }
        let (y, _) = model.net.forward_sequence(
            roll_tensor(roll, n, channels, &device),
            metric_tensor(metric, n, &device),
            1,
            None,
        );
        to_vec(y)
    }

    fn assert_equals_burn(
        config: ModelConfig,
        frames: usize,
        ranges: &[Range<usize>],
        mode: MetricMode,
        also_run_model: bool,
    ) {
        let model = random_model(config.clone());
        let net = FastNet::from_model(&model).unwrap();
        let piece = random_piece(frames, 11);
        for range in ranges {
            let got = generate_values(&net, &piece, range.clone(), mode);
            assert_eq!(got.len(), range.len() * config.output.values());
            let diff = max_abs_diff(&got, &window_path(&model, &piece, range.clone(), mode));
            assert!(
                diff < 1e-5,
                "{config:?} {range:?}: max abs diff {diff} to the window path"
            );
            if also_run_model {
                let options = GenerateOptions {
                    metric: mode,
                    ..Default::default()
                };
                let diff = max_abs_diff(
                    &got,
                    &run_model_burn_values(&model, &piece, range.clone(), &options),
                );
                assert!(
                    diff < 1e-5,
                    "{config:?} {range:?}: max abs diff {diff} to run_model_burn"
                );
            }
        }
    }

    #[test]
    fn offline_equals_run_model_default() {
        // The whole piece, and the compat-2019 inner range (windows read frames outside it).
        assert_equals_burn(
            ModelConfig::default(),
            100,
            &[0..100, 30..70],
            MetricMode::On,
            true,
        );
    }

    #[test]
    fn offline_equals_burn_other_configs() {
        let two_channels = ModelConfig {
            roll_channels: 2,
            metric_branch: false,
            conv1_channels: 5,
            conv2_channels: 7,
            ..Default::default()
        };
        assert_equals_burn(two_channels, 70, &[0..70, 10..60], MetricMode::On, true);
        // Ceil-mode partial pool columns (time pools 3 and 2 here): `forward_strips` falls back
        // to the window path for them.
        let partial = ModelConfig {
            conv1_channels: 4,
            conv2_channels: 6,
            pool1: [2, 3],
            pool2: [3, 2],
            ..Default::default()
        };
        assert_equals_burn(partial, 64, &[0..64, 3..50], MetricMode::Off, true);
        // The 3-D head: 24 values per frame.
        let body3d = ModelConfig {
            output: crate::network::model::OutputSpace::Body3d,
            ..Default::default()
        };
        assert_equals_burn(body3d, 70, &[0..70, 20..50], MetricMode::On, true);
    }

    #[test]
    fn threads_and_chunks_do_not_change_the_output() {
        let model = random_model(ModelConfig::default());
        let net = FastNet::from_model(&model).unwrap();
        let piece = random_piece(CHUNK_FRAMES * 2 + 77, 4);
        let one = generate_raw(&net, &piece, 5..piece.len(), MetricMode::On);
        let two = generate_raw_threads(&net, &piece, 5..piece.len(), MetricMode::On, 2);
        assert_eq!(one, two);
        // Chunk borders are invisible: streaming the piece with the score as the future (the
        // anticipation path at lead 0) gives the same windows.
        let all = flat(&generate_raw(&net, &piece, 0..piece.len(), MetricMode::On));
        let mut stream = crate::network::fast::FastStream::new(std::sync::Arc::new(net));
        let mut streamed = Vec::new();
        for (i, frame) in piece.iter().enumerate() {
            stream.push_frame(frame);
            let future =
                &piece[i + 1..(i + 1 + crate::input::window::FUTURE_FRAMES).min(piece.len())];
            streamed.extend(stream.step_ahead(future, 0, MetricMode::On));
        }
        let diff = max_abs_diff(&streamed, &all);
        assert!(diff < 1e-5, "stream vs offline: {diff}");
        assert!(generate_raw(
            &FastNet::from_model(&model).unwrap(),
            &piece,
            0..0,
            MetricMode::On
        )
        .is_empty());
    }
}
