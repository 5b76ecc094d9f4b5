//! The incremental streaming step: one window per call, batch 1, LSTM state carried.
//!
//! Each layer's full columns (see [`super::weights::Geometry`]) live in a ring keyed by the
//! global index of the frame they start at, whatever the pooling phase of the window that
//! first asked for them; a window gathers the columns it needs and computes only those missing.
//! Frames live on a timeline keyed the same way; writing a frame that differs from the stored
//! one (a new frame, or a score's future that did not happen) invalidates exactly the cached
//! columns that read it. So the live path computes one new column per layer per frame, the
//! anticipation path the same while the score agrees with what is played, and never a stale
//! value when it does not.
//!
//! The roll linear layer is cached the same way: a pooled column meets each block of its
//! weights in a different window, so its products with all blocks are kept per column and
//! computed for four consecutive columns per pass over the weights (one step in four pays
//! for the pass; the layer's 0.9 MB of weights are otherwise the bulk of a step's memory
//! traffic).

use std::sync::Arc;

use super::columns::{conv1_column, conv2_column, max_of, metric_column, Conv2Scratch, FrameBits};
use super::kernels::{leaky_relu, lstm_update, matmul, matmul_dot, MatRef};
use super::weights::{FastNet, LstmWeights, CONV1_COLS, CONV1_ROWS, KERNEL, METRIC_POOLED_COLS};
use crate::input::frames::FrameInput;
use crate::input::window::{MetricMode, PAST_FRAMES, WINDOW_FRAMES};
use crate::network::model::MAX_OUTPUT_VALUES;

/// Slots of every column ring; more than the 60 frames a window spans, so the columns of one
/// window never share a slot.
const RING: usize = 64;
/// Slots of the frame timeline: the frames of every window reachable from the newest played
/// frame, from its 59 predecessors to the 59 frames the anticipation path may look ahead.
const TIMELINE: usize = 128;
/// Key of an empty slot.
const INVALID: i64 = i64::MIN;
/// Second-pool columns whose roll-layer products one pass over the weights computes.
const FC_BATCH: usize = 4;

fn slot(index: i64) -> usize {
    index.rem_euclid(RING as i64) as usize
}

fn frame_slot(index: i64) -> usize {
    index.rem_euclid(TIMELINE as i64) as usize
}

/// Cached columns of one layer, keyed by the global frame index they start at.
#[derive(Clone, Debug)]
struct Ring {
    keys: [i64; RING],
    data: Vec<f32>,
    width: usize,
}

impl Ring {
    fn new(width: usize) -> Self {
        Ring {
            keys: [INVALID; RING],
            data: vec![0.0; RING * width],
            width,
        }
    }

    fn has(&self, start: i64) -> bool {
        self.keys[slot(start)] == start
    }

    fn col(&self, start: i64) -> &[f32] {
        debug_assert!(self.has(start), "column {start} not cached");
        let s = slot(start);
        &self.data[s * self.width..(s + 1) * self.width]
    }

    /// The slot of `start`, marked as holding it; the caller fills it.
    fn fill(&mut self, start: i64) -> &mut [f32] {
        let s = slot(start);
        self.keys[s] = start;
        &mut self.data[s * self.width..(s + 1) * self.width]
    }

    /// Forgets the columns starting in `lo..=hi`.
    fn invalidate(&mut self, lo: i64, hi: i64) {
        for start in lo..=hi {
            let s = slot(start);
            if self.keys[s] == start {
                self.keys[s] = INVALID;
            }
        }
    }

    fn clear(&mut self) {
        self.keys = [INVALID; RING];
    }
}

/// Frames by global index (the last [`TIMELINE`] written).
#[derive(Clone, Debug)]
struct Timeline {
    keys: [i64; TIMELINE],
    bits: [FrameBits; TIMELINE],
}

impl Timeline {
    fn get(&self, index: i64) -> &FrameBits {
        let s = frame_slot(index);
        debug_assert_eq!(self.keys[s], index, "frame {index} not on the timeline");
        if self.keys[s] == index {
            &self.bits[s]
        } else {
            &FrameBits::ABSENT
        }
    }

    /// The 5 frames a convolution column starting at `start` reads.
    fn five(&self, start: i64) -> [&FrameBits; KERNEL] {
        std::array::from_fn(|k| self.get(start + k as i64))
    }

    /// Stores a frame; true when it differs from what the index held.
    fn set(&mut self, index: i64, bits: FrameBits) -> bool {
        let s = frame_slot(index);
        if self.keys[s] == index && self.bits[s] == bits {
            return false;
        }
        self.keys[s] = index;
        self.bits[s] = bits;
        true
    }

    fn all_absent(&self, lo: i64, hi: i64) -> bool {
        (lo..=hi).all(|i| *self.get(i) == FrameBits::ABSENT)
    }
}

/// Every cache and scratch buffer of the convolutional part.
#[derive(Clone, Debug)]
struct Columns {
    timeline: Timeline,
    /// First convolution, pitch-pooled, one column per start frame.
    conv1: Ring,
    /// First pool (full columns).
    pool1: Ring,
    /// Second convolution, pitch-pooled (full columns).
    conv2: Ring,
    /// Second pool (full columns).
    pool2: Ring,
    /// Roll linear layer, the window's last full pooled column: `W_last * column`.
    fc_last: Ring,
    /// Roll linear layer, every earlier position: `[W_q * column for q < last]`, one vector of
    /// `roll_features` per position. A column takes each position in a later window, so its
    /// products are computed once, for [`FC_BATCH`] consecutive columns per pass over the
    /// weights (a quarter of the weight traffic of one matrix-vector product per window).
    fc_earlier: Ring,
    /// Metric convolution.
    metric: Ring,
    /// Metric mode the cached metric columns were computed with.
    metric_mode: MetricMode,
    /// The second-layer column of a stretch of absent frames (computed once; the start of
    /// every stream is such a stretch).
    conv2_absent: Vec<f32>,
    conv1_rows: Vec<f32>,
    conv2_scratch: Conv2Scratch,
    /// The window's partial last first-pool column.
    pool1_last: Vec<f32>,
    /// The window's last second-convolution column, which reads `pool1_last`.
    conv2_last: Vec<f32>,
    /// [`FC_BATCH`] columns of `fc_earlier` products, row-major `[product][column]`.
    fc_batch: Vec<f32>,
    /// A pooled column that depends on where the window ends.
    special: Vec<f32>,
    /// The window's roll feature before the leaky ReLU.
    roll_feature: Vec<f32>,
    /// The window's pooled metric map, `[col][channel]`.
    metric_map: Vec<f32>,
}

impl Columns {
    fn new(net: &FastNet) -> Self {
        let g = &net.geo;
        let metric_channels = g.metric.map_or(0, |m| m.0);
        let mut columns = Columns {
            timeline: Timeline {
                keys: [INVALID; TIMELINE],
                bits: [FrameBits::ABSENT; TIMELINE],
            },
            conv1: Ring::new(g.pool1_len()),
            pool1: Ring::new(g.pool1_len()),
            conv2: Ring::new(g.pool2_len()),
            pool2: Ring::new(g.pool2_len()),
            fc_last: Ring::new(g.roll_features),
            fc_earlier: Ring::new(g.full_pool2_cols.saturating_sub(1) * g.roll_features),
            metric: Ring::new(metric_channels),
            metric_mode: MetricMode::On,
            conv2_absent: vec![0.0; g.pool2_len()],
            conv1_rows: vec![0.0; CONV1_ROWS * g.c1],
            conv2_scratch: Conv2Scratch::new(net),
            pool1_last: vec![0.0; g.pool1_len()],
            conv2_last: vec![0.0; g.pool2_len()],
            fc_batch: vec![0.0; g.full_pool2_cols.saturating_sub(1) * g.roll_features * FC_BATCH],
            special: vec![0.0; g.pool2_len()],
            roll_feature: vec![0.0; g.roll_features],
            metric_map: vec![0.0; METRIC_POOLED_COLS * metric_channels],
        };
        // The absent-stretch column, through the same kernels as any other.
        let absent = [&FrameBits::ABSENT; KERNEL];
        let mut pooled = vec![0.0; g.pool1_len()];
        conv1_column(net, absent, &mut columns.conv1_rows, &mut pooled);
        conv2_column(
            net,
            [&pooled[..]; KERNEL],
            &mut columns.conv2_scratch,
            &mut columns.conv2_absent,
        );
        columns
    }

    /// Empties every cache; frames before index 0 are absent.
    fn reset(&mut self) {
        for index in -(TIMELINE as i64)..0 {
            self.timeline.keys[frame_slot(index)] = index;
            self.timeline.bits[frame_slot(index)] = FrameBits::ABSENT;
        }
        for ring in [
            &mut self.conv1,
            &mut self.pool1,
            &mut self.conv2,
            &mut self.pool2,
            &mut self.fc_last,
            &mut self.fc_earlier,
            &mut self.metric,
        ] {
            ring.clear();
        }
    }

    /// Writes a frame, forgetting every cached column that read a different value there.
    fn set_frame(&mut self, net: &FastNet, index: i64, bits: FrameBits) {
        if !self.timeline.set(index, bits) {
            return;
        }
        let [conv1, pool1, conv2, pool2] = net.geo.reach().map(|r| r as i64);
        self.conv1.invalidate(index - conv1, index);
        self.metric.invalidate(index - conv1, index);
        self.pool1.invalidate(index - pool1, index);
        self.conv2.invalidate(index - conv2, index);
        self.pool2.invalidate(index - pool2, index);
        self.fc_last.invalidate(index - pool2, index);
        self.fc_earlier.invalidate(index - pool2, index);
    }

    fn ensure_conv1(&mut self, net: &FastNet, start: i64) {
        if self.conv1.has(start) {
            return;
        }
        let frames = self.timeline.five(start);
        conv1_column(net, frames, &mut self.conv1_rows, self.conv1.fill(start));
    }

    fn ensure_pool1(&mut self, net: &FastNet, start: i64) {
        if self.pool1.has(start) {
            return;
        }
        let kt = net.geo.pool1_time as i64;
        for j in 0..kt {
            self.ensure_conv1(net, start + j);
        }
        let conv1 = &self.conv1;
        max_of(
            self.pool1.fill(start),
            (0..kt).map(|j| conv1.col(start + j)),
        );
    }

    fn ensure_conv2(&mut self, net: &FastNet, start: i64) {
        if self.conv2.has(start) {
            return;
        }
        let kt = net.geo.pool1_time as i64;
        if self
            .timeline
            .all_absent(start, start + net.geo.reach()[2] as i64)
        {
            self.conv2.fill(start).copy_from_slice(&self.conv2_absent);
            return;
        }
        for kw in 0..KERNEL as i64 {
            self.ensure_pool1(net, start + kw * kt);
        }
        let pool1 = &self.pool1;
        let inputs = std::array::from_fn(|kw| pool1.col(start + kw as i64 * kt));
        conv2_column(net, inputs, &mut self.conv2_scratch, self.conv2.fill(start));
    }

    fn ensure_pool2(&mut self, net: &FastNet, start: i64) {
        if self.pool2.has(start) {
            return;
        }
        let (kt1, kt2) = (net.geo.pool1_time as i64, net.geo.pool2_time as i64);
        for j in 0..kt2 {
            self.ensure_conv2(net, start + j * kt1);
        }
        let conv2 = &self.conv2;
        max_of(
            self.pool2.fill(start),
            (0..kt2).map(|j| conv2.col(start + j * kt1)),
        );
    }

    /// The roll layer's product with full column `start` at the window's last full position.
    fn ensure_fc_last(&mut self, net: &FastNet, start: i64) {
        if self.fc_last.has(start) {
            return;
        }
        self.ensure_pool2(net, start);
        let g = &net.geo;
        let (rf, len) = (g.roll_features, g.pool2_len());
        let w = MatRef::new(
            &net.roll_fc_w,
            (g.full_pool2_cols - 1) * rf * len,
            rf,
            len,
            len,
            1,
        );
        let column = MatRef::column(self.pool2.col(start));
        matmul_dot(self.fc_last.fill(start), 1, w, column, false);
    }

    /// The roll layer's products with full column `start` at every earlier position, computed
    /// together with those of the next cached columns (up to [`FC_BATCH`]).
    fn ensure_fc_earlier(&mut self, net: &FastNet, start: i64) {
        if self.fc_earlier.has(start) {
            return;
        }
        self.ensure_pool2(net, start);
        let g = &net.geo;
        let len = g.pool2_len();
        let products = self.fc_earlier.width;
        let mut count = 1;
        // Consecutive starts sit in consecutive slots unless the ring wraps between them.
        while count < FC_BATCH
            && slot(start) + count < RING
            && self.pool2.has(start + count as i64)
            && !self.fc_earlier.has(start + count as i64)
        {
            count += 1;
        }
        let columns = MatRef::new(&self.pool2.data, slot(start) * len, len, count, 1, len);
        let w = MatRef::row_major(&net.roll_fc_w, products, len);
        let batch = &mut self.fc_batch[..products * count];
        matmul_dot(batch, count, w, columns, false);
        for j in 0..count {
            let out = self.fc_earlier.fill(start + j as i64);
            for (o, row) in out.iter_mut().zip(batch.chunks_exact(count)) {
                *o = row[j];
            }
        }
    }

    fn ensure_metric(&mut self, net: &FastNet, start: i64, mode: MetricMode) {
        if self.metric.has(start) {
            return;
        }
        let frames = self.timeline.five(start);
        metric_column(net, frames, mode, self.metric.fill(start));
    }

    /// Computes `roll_feature` (before its activation) and `metric_map` for the window whose
    /// first column is frame `base`.
    fn gather(&mut self, net: &FastNet, base: i64, mode: MetricMode) {
        let g = &net.geo;
        let (kt1, kt2) = (g.pool1_time as i64, g.pool2_time as i64);
        let (rf, len) = (g.roll_features, g.pool2_len());
        self.roll_feature.copy_from_slice(&net.roll_fc_b);
        if let Some(last) = g.full_pool2_cols.checked_sub(1) {
            for q in 0..last {
                let start = base + q as i64 * kt2 * kt1;
                self.ensure_fc_earlier(net, start);
                let product = &self.fc_earlier.col(start)[q * rf..(q + 1) * rf];
                for (f, p) in self.roll_feature.iter_mut().zip(product) {
                    *f += p;
                }
            }
            let start = base + last as i64 * kt2 * kt1;
            self.ensure_fc_last(net, start);
            for (f, p) in self.roll_feature.iter_mut().zip(self.fc_last.col(start)) {
                *f += p;
            }
        }
        if g.partial1 {
            // The first pool's last column covers the window's remaining conv1 columns.
            let first = base + ((g.pool1_cols - 1) * g.pool1_time) as i64;
            let end = base + CONV1_COLS as i64;
            for start in first..end {
                self.ensure_conv1(net, start);
            }
            let conv1 = &self.conv1;
            max_of(&mut self.pool1_last, (first..end).map(|s| conv1.col(s)));
            // The last conv2 column reads 4 full first-pool columns and that partial one.
            let first = base + ((g.pool1_cols - KERNEL) * g.pool1_time) as i64;
            for kw in 0..KERNEL as i64 - 1 {
                self.ensure_pool1(net, first + kw * kt1);
            }
            let pool1 = &self.pool1;
            let pool1_last = &self.pool1_last;
            let inputs = std::array::from_fn(|kw| {
                if kw + 1 < KERNEL {
                    pool1.col(first + kw as i64 * kt1)
                } else {
                    &pool1_last[..]
                }
            });
            conv2_column(net, inputs, &mut self.conv2_scratch, &mut self.conv2_last);
        }
        for q in g.special_pool2_cols() {
            let cols = q * g.pool2_time..((q + 1) * g.pool2_time).min(g.conv2_cols);
            for j in cols.clone().filter(|&j| j < g.full_conv2_cols) {
                self.ensure_conv2(net, base + j as i64 * kt1);
            }
            let (conv2, last) = (&self.conv2, &self.conv2_last);
            let sources = cols.map(|j| {
                if j < g.full_conv2_cols {
                    conv2.col(base + j as i64 * kt1)
                } else {
                    &last[..]
                }
            });
            max_of(&mut self.special, sources);
            let w = MatRef::new(&net.roll_fc_w, q * rf * len, rf, len, len, 1);
            matmul_dot(
                &mut self.roll_feature,
                1,
                w,
                MatRef::column(&self.special),
                true,
            );
        }
        if let Some((channels, _)) = g.metric {
            if mode != self.metric_mode {
                self.metric.clear();
                self.metric_mode = mode;
            }
            for q in 0..METRIC_POOLED_COLS as i64 {
                self.ensure_metric(net, base + 2 * q, mode);
                self.ensure_metric(net, base + 2 * q + 1, mode);
                let (a, b) = (
                    self.metric.col(base + 2 * q),
                    self.metric.col(base + 2 * q + 1),
                );
                let out = &mut self.metric_map[q as usize * channels..(q as usize + 1) * channels];
                for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
                    *o = x.max(*y);
                }
            }
        }
    }
}

/// One LSTM's state and its `[input, hidden]` vector.
#[derive(Clone, Debug)]
struct LstmState {
    /// `[input, hidden]`: the caller writes the input, the step updates the hidden part.
    input_hidden: Vec<f32>,
    cell: Vec<f32>,
    gates: Vec<f32>,
}

impl LstmState {
    fn new(l: &LstmWeights) -> Self {
        LstmState {
            input_hidden: vec![0.0; l.row_len()],
            cell: vec![0.0; l.hidden],
            gates: vec![0.0; 4 * l.hidden],
        }
    }

    fn reset(&mut self) {
        self.input_hidden.fill(0.0);
        self.cell.fill(0.0);
    }

    fn step(&mut self, l: &LstmWeights) {
        self.gates.copy_from_slice(&l.bias);
        matmul_dot(
            &mut self.gates,
            1,
            MatRef::row_major(&l.weight, 4 * l.hidden, l.row_len()),
            MatRef::column(&self.input_hidden),
            true,
        );
        lstm_update(
            &self.gates,
            &mut self.cell,
            &mut self.input_hidden[l.input..],
        );
    }

    fn hidden(&self, l: &LstmWeights) -> &[f32] {
        &self.input_hidden[l.input..]
    }
}

/// The network stepped one window at a time on trained weights: the fast, allocation-free
/// replacement of `FrameRing` + `PianistNet::step` (see [`crate::network::fast`]).
///
/// Every method after [`FastStream::new`] runs without allocating.
#[derive(Clone, Debug)]
pub struct FastStream {
    net: Arc<FastNet>,
    /// Fill the hand-hint channel from the frames' `left_hand` (else it stays zero).
    hand_hint: bool,
    columns: Columns,
    /// Index of the newest pushed frame; -1 after a reset.
    newest: i64,
    /// Frames pushed since the reset, saturating at the window size.
    filled: usize,
    lstm1: LstmState,
    lstm2: LstmState,
    /// The last step's output; its first [`FastNet::output_values`] values are the output
    /// (a fixed array, so a step allocates nothing whatever the head).
    out: [f32; MAX_OUTPUT_VALUES],
}

impl FastStream {
    /// A stream at its start (no frames, zero LSTM state). Hand-hint channels stay zero.
    pub fn new(net: Arc<FastNet>) -> Self {
        Self::with_hand_hint(net, false)
    }

    /// As [`FastStream::new`]; with `hand_hint` a two-channel model's second channel carries
    /// the frames' left-hand keys (as offline windows do).
    pub fn with_hand_hint(net: Arc<FastNet>, hand_hint: bool) -> Self {
        let mut stream = FastStream {
            columns: Columns::new(&net),
            lstm1: LstmState::new(&net.lstm1),
            lstm2: LstmState::new(&net.lstm2),
            net,
            hand_hint,
            newest: -1,
            filled: 0,
            out: [0.0; MAX_OUTPUT_VALUES],
        };
        stream.reset();
        stream
    }

    /// Forgets every frame and the LSTM state (after a transport jump), like
    /// `FrameRing::reset` with the state set to `None`.
    pub fn reset(&mut self) {
        self.columns.reset();
        self.lstm1.reset();
        self.lstm2.reset();
        self.newest = -1;
        self.filled = 0;
    }

    /// Frames pushed since the last reset, up to 60 (as `FrameRing::filled`).
    pub fn filled(&self) -> usize {
        self.filled
    }

    /// Appends the newest frame without running the network (as `FrameRing::push`).
    pub fn push_frame(&mut self, frame: &FrameInput) {
        self.newest += 1;
        self.filled = (self.filled + 1).min(WINDOW_FRAMES);
        self.columns
            .set_frame(&self.net, self.newest, FrameBits::of(frame, self.hand_hint));
    }

    /// Runs the network on the window whose newest column is the newest frame (as
    /// `FrameRing::window` + `PianistNet::step`): interleaved normalized `x, y` of 8 joints,
    /// or `x, y, z` for a 3-D head.
    pub fn step(&mut self, mode: MetricMode) -> &[f32] {
        self.run_window(self.newest, mode)
    }

    /// [`FastStream::push_frame`] then [`FastStream::step`].
    pub fn push(&mut self, frame: &FrameInput, mode: MetricMode) -> &[f32] {
        self.push_frame(frame);
        self.step(mode)
    }

    /// Runs the network on the window of the frame `lead` after the newest, the frames after
    /// the newest taken from `future` (`future[0]` is the next frame, zero padding beyond it):
    /// the anticipation path, as `FrameRing::window_ahead` + `PianistNet::step`. The future
    /// may differ from what is later pushed; cached columns that read it are then recomputed.
    pub fn step_ahead(&mut self, future: &[FrameInput], lead: usize, mode: MetricMode) -> &[f32] {
        let played_columns = PAST_FRAMES.saturating_sub(lead);
        let newest_column = self.newest + (WINDOW_FRAMES - 1 - played_columns) as i64;
        for index in self.newest + 1..=newest_column {
            let bits = future
                .get((index - self.newest - 1) as usize)
                .map_or(FrameBits::ABSENT, |f| FrameBits::of(f, self.hand_hint));
            self.columns.set_frame(&self.net, index, bits);
        }
        self.run_window(newest_column, mode)
    }

    fn run_window(&mut self, newest_column: i64, mode: MetricMode) -> &[f32] {
        let net = &*self.net;
        let g = &net.geo;
        let c = &mut self.columns;
        c.gather(net, newest_column - (WINDOW_FRAMES as i64 - 1), mode);
        // Piano-roll and metric features straight into the first LSTM's input.
        let rf = g.roll_features;
        let features = &mut self.lstm1.input_hidden[..g.lstm_input];
        features[..rf].copy_from_slice(&c.roll_feature);
        if let Some(m) = &net.metric {
            let out = &mut features[rf..rf + m.features];
            out.copy_from_slice(&m.fc_b);
            matmul(
                out,
                1,
                MatRef::row_major(&m.fc_w, m.features, c.metric_map.len()),
                MatRef::column(&c.metric_map),
                true,
            );
        }
        leaky_relu(features, net.slope);
        self.lstm1.step(&net.lstm1);
        let h1 = g.lstm1;
        let (x2, h1_src) = (
            &mut self.lstm2.input_hidden[..h1],
            self.lstm1.hidden(&net.lstm1),
        );
        x2.copy_from_slice(h1_src);
        self.lstm2.step(&net.lstm2);
        let out = &mut self.out[..net.outputs];
        out.copy_from_slice(&net.out_b);
        matmul(
            out,
            1,
            MatRef::row_major(&net.out_w, net.outputs, g.lstm2),
            MatRef::column(self.lstm2.hidden(&net.lstm2)),
            true,
        );
        &self.out[..net.outputs]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::window::{FrameRing, METRIC_LEN, ROLL_LEN};
    use crate::network::file::PianistModel;
    use crate::network::model::{
        default_device, metric_tensor, roll_tensor, to_vec, ModelConfig, NetState,
    };
    use crate::test_support::{counting, max_abs_diff, random_model, random_piece};

    /// burn's streaming step on a window, channels beyond the first zero (as the engine).
    struct BurnStepper<'a> {
        model: &'a PianistModel,
        state: Option<NetState>,
        roll: Vec<f32>,
        metric: Vec<f32>,
    }

    impl<'a> BurnStepper<'a> {
        fn new(model: &'a PianistModel) -> Self {
            BurnStepper {
                model,
                state: None,
                roll: vec![0.0; ROLL_LEN],
                metric: vec![0.0; METRIC_LEN],
            }
        }

        fn step(&mut self) -> Vec<f32> {
            let device = default_device();
            let channels = self.model.header.config.roll_channels;
            let mut roll = self.roll.clone();
            roll.resize(ROLL_LEN * channels, 0.0);
            let (out, state) = self.model.net.step(
                roll_tensor(roll, 1, channels, &device),
                metric_tensor(self.metric.clone(), 1, &device),
                self.state.take(),
            );
            self.state = Some(state);
            to_vec(out)
        }
    }

    /// Live steps over a piece with a reset in the middle, against burn on `FrameRing` windows.
    fn assert_live_equals_burn(config: ModelConfig, frames: usize, mode: MetricMode) {
        let model = random_model(config.clone());
        let mut fast = FastStream::new(Arc::new(FastNet::from_model(&model).unwrap()));
        let mut burn = BurnStepper::new(&model);
        let mut ring = FrameRing::default();
        let piece = random_piece(frames, 3);
        let reset_at = frames * 2 / 3;
        let mut worst = 0.0f32;
        for (i, frame) in piece.iter().enumerate() {
            if i == reset_at {
                ring.reset();
                burn.state = None;
                fast.reset();
            }
            ring.push(frame);
            ring.window(mode, &mut burn.roll, &mut burn.metric);
            let expected = burn.step();
            let got = fast.push(frame, mode).to_vec();
            assert_eq!(got.len(), config.output.values());
            assert_eq!(fast.filled(), ring.filled());
            let diff = max_abs_diff(&got, &expected);
            assert!(diff < 1e-5, "{config:?}: frame {i}: max abs diff {diff}");
            worst = worst.max(diff);
        }
        assert!(worst > 0.0 || frames == 0, "suspiciously exact");
    }

    #[test]
    fn live_steps_equal_burn_default() {
        assert_live_equals_burn(ModelConfig::default(), 100, MetricMode::On);
    }

    #[test]
    fn live_steps_equal_burn_with_a_3d_head() {
        assert_live_equals_burn(
            ModelConfig {
                output: crate::network::model::OutputSpace::Body3d,
                ..Default::default()
            },
            80,
            MetricMode::On,
        );
    }

    #[test]
    fn live_steps_equal_burn_without_metric_branch() {
        assert_live_equals_burn(
            ModelConfig {
                metric_branch: false,
                ..Default::default()
            },
            90,
            MetricMode::On,
        );
    }

    #[test]
    fn live_steps_equal_burn_two_channels_metric_off() {
        let config = ModelConfig {
            roll_channels: 2,
            conv1_channels: 6,
            conv2_channels: 8,
            ..Default::default()
        };
        assert_live_equals_burn(config, 80, MetricMode::Off);
    }

    #[test]
    fn live_steps_equal_burn_with_partial_pool_columns() {
        // Time pools 3 and 2 leave partial last columns in both pools; no BatchNorm.
        let config = ModelConfig {
            conv1_channels: 4,
            conv2_channels: 6,
            pool1: [2, 3],
            pool2: [3, 2],
            batch_norm: false,
            ..Default::default()
        };
        assert_live_equals_burn(config, 75, MetricMode::On);
        let config = ModelConfig {
            conv1_channels: 3,
            conv2_channels: 5,
            pool1: [4, 8],
            pool2: [2, 4],
            ..Default::default()
        };
        assert_live_equals_burn(config, 70, MetricMode::On);
    }

    #[test]
    fn embedded_model_runs_on_the_fast_path() {
        let model = PianistModel::embedded_default();
        let mut fast = FastStream::new(Arc::new(FastNet::from_model(&model).unwrap()));
        let mut burn = BurnStepper::new(&model);
        let mut ring = FrameRing::default();
        for (i, frame) in random_piece(60, 8).iter().enumerate() {
            ring.push(frame);
            ring.window(MetricMode::On, &mut burn.roll, &mut burn.metric);
            let diff = max_abs_diff(fast.push(frame, MetricMode::On), &burn.step());
            assert!(diff < 1e-5, "frame {i}: {diff}");
        }
    }

    #[test]
    fn anticipation_equals_burn_when_the_score_disagrees() {
        let model = random_model(ModelConfig::default());
        let mut fast = FastStream::new(Arc::new(FastNet::from_model(&model).unwrap()));
        let mut burn = BurnStepper::new(&model);
        let mut ring = FrameRing::default();
        let played = random_piece(80, 5);
        let score = random_piece(120, 6);
        for i in 0..played.len() {
            ring.push(&played[i]);
            fast.push_frame(&played[i]);
            // The score agrees with the performance on some stretches, not on others, and
            // sometimes runs out.
            let future: Vec<FrameInput> = match i / 10 % 3 {
                0 => played[i + 1..(i + 32).min(played.len())].to_vec(),
                1 => score[i..i + 31].to_vec(),
                _ => played[i + 1..(i + 12).min(played.len())].to_vec(),
            };
            for lead in [0, 2, 31].into_iter().filter(|&l| l == 2 || i % 7 == 0) {
                ring.window_ahead(
                    &future,
                    lead,
                    MetricMode::On,
                    &mut burn.roll,
                    &mut burn.metric,
                );
                let expected = burn.step();
                let got = fast.step_ahead(&future, lead, MetricMode::On).to_vec();
                let diff = max_abs_diff(&got, &expected);
                assert!(diff < 1e-5, "frame {i} lead {lead}: max abs diff {diff}");
            }
            if i % 9 == 4 {
                // Live windows in between read the played frames only.
                ring.window(MetricMode::On, &mut burn.roll, &mut burn.metric);
                let diff = max_abs_diff(fast.step(MetricMode::On), &burn.step());
                assert!(diff < 1e-5, "live frame {i}: {diff}");
            }
        }
    }

    #[test]
    fn streaming_steps_do_not_allocate() {
        for config in [
            ModelConfig::default(),
            ModelConfig {
                pool1: [2, 3],
                pool2: [3, 2],
                roll_channels: 2,
                metric_branch: false,
                ..Default::default()
            },
            ModelConfig {
                output: crate::network::model::OutputSpace::Body3d,
                ..Default::default()
            },
        ] {
            let model = random_model(config);
            let net = Arc::new(FastNet::from_model(&model).unwrap());
            let piece = random_piece(200, 9);
            let mut stream = FastStream::new(net);
            let before = counting::count();
            let mut sum = 0.0;
            for (i, frame) in piece.iter().enumerate() {
                if i == 120 {
                    stream.reset();
                }
                let out = if i % 5 == 0 {
                    stream.push_frame(frame);
                    stream.step_ahead(&piece[i + 1..(i + 20).min(piece.len())], 2, MetricMode::On)
                } else {
                    stream.push(
                        frame,
                        if i % 50 < 25 {
                            MetricMode::On
                        } else {
                            MetricMode::Off
                        },
                    )
                };
                sum += out[0];
            }
            assert_eq!(
                counting::count() - before,
                0,
                "allocations in streaming steps"
            );
            assert!(sum.is_finite());
        }
    }
}
