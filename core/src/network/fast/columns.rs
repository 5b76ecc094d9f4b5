//! Column kernels shared by the streaming and offline paths: one time column of each layer,
//! computed from the frames (or the lower layer's columns) it reads.
//!
//! Layouts: a column is `[pitch][channel]` (channels contiguous), so the 5 x 5 patches of the
//! second convolution are contiguous runs of a pooled column.

use super::kernels::{leaky_relu, matmul_dot, max_assign, pitch_pool, MatRef};
use super::weights::{FastNet, CONV1_ROWS, KERNEL};
use crate::input::frames::FrameInput;
use crate::input::window::MetricMode;

/// What one frame puts into a window column: the keys (roll channel 0), the left-hand hint
/// (channel 1, when used) and the metric row. An absent frame (before the stream started,
/// beyond the piece or the score) is all zero, like a column `FrameRing` never filled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct FrameBits {
    /// Keys down.
    pub keys: u128,
    /// Left-hand keys among them (zero when the hint is not used).
    pub hand: u128,
    /// Metric row (downbeat, beat, no beat); `None` for an absent frame.
    pub metric_row: Option<u8>,
}

impl FrameBits {
    /// A column of zero padding.
    pub const ABSENT: FrameBits = FrameBits {
        keys: 0,
        hand: 0,
        metric_row: None,
    };

    /// The column of a frame; `hand_hint` fills channel 1 as `piece_hand_window` does.
    pub fn of(frame: &FrameInput, hand_hint: bool) -> Self {
        FrameBits {
            keys: frame.keys_down.0,
            hand: if hand_hint {
                frame.left_hand.0 & frame.keys_down.0
            } else {
                0
            },
            metric_row: Some(frame.metric.row() as u8),
        }
    }
}

/// First convolution (BatchNorm folded), leaky ReLU and the first pool's pitch half for the
/// column reading `frames` (5 consecutive frames). The input is binary and sparse, so each set
/// cell adds its kernel taps instead of a dense convolution.
///
/// `rows`: scratch of `124 x c1`; `out`: `pool1_rows x c1`.
pub(crate) fn conv1_column(
    net: &FastNet,
    frames: [&FrameBits; KERNEL],
    rows: &mut [f32],
    out: &mut [f32],
) {
    let c1 = net.geo.c1;
    for row in rows.chunks_exact_mut(c1) {
        row.copy_from_slice(&net.conv1_b);
    }
    for (kt, frame) in frames.iter().enumerate() {
        for channel in 0..net.geo.used_channels {
            let mut bits = if channel == 0 { frame.keys } else { frame.hand };
            while bits != 0 {
                let pitch = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                for kh in 0..KERNEL.min(pitch + 1) {
                    let row = pitch - kh;
                    if row >= CONV1_ROWS {
                        continue;
                    }
                    let taps = &net.conv1_w[((channel * KERNEL + kh) * KERNEL + kt) * c1..][..c1];
                    for (r, w) in rows[row * c1..(row + 1) * c1].iter_mut().zip(taps) {
                        *r += w;
                    }
                }
            }
        }
    }
    leaky_relu(rows, net.slope);
    pitch_pool(rows, c1, net.geo.pool1_pitch, out);
}

/// Scratch of [`conv2_column`].
#[derive(Clone, Debug)]
pub(crate) struct Conv2Scratch {
    /// `conv2_rows x conv2_depth`: the 5 x 5 x c1 patches, one row per output pitch.
    im2col: Vec<f32>,
    /// `conv2_rows x c2`: the convolution before the pitch pool.
    rows: Vec<f32>,
}

impl Conv2Scratch {
    pub fn new(net: &FastNet) -> Self {
        let g = &net.geo;
        Conv2Scratch {
            im2col: vec![0.0; g.conv2_rows * g.conv2_depth()],
            rows: vec![0.0; g.conv2_rows * g.c2],
        }
    }
}

/// Second convolution (BatchNorm folded), leaky ReLU and the second pool's pitch half for the
/// column reading the 5 pooled first-layer columns `inputs`. Allocation-free.
///
/// `out`: `pool2_rows x c2`.
pub(crate) fn conv2_column(
    net: &FastNet,
    inputs: [&[f32]; KERNEL],
    scratch: &mut Conv2Scratch,
    out: &mut [f32],
) {
    let g = &net.geo;
    let (c1, c2, depth) = (g.c1, g.c2, g.conv2_depth());
    let patch = KERNEL * c1;
    for (h, row) in scratch.im2col.chunks_exact_mut(depth).enumerate() {
        for (dst, input) in row.chunks_exact_mut(patch).zip(inputs) {
            dst.copy_from_slice(&input[h * c1..h * c1 + patch]);
        }
    }
    for row in scratch.rows.chunks_exact_mut(c2) {
        row.copy_from_slice(&net.conv2_b);
    }
    matmul_dot(
        &mut scratch.rows,
        c2,
        MatRef::row_major(&scratch.im2col, g.conv2_rows, depth),
        MatRef::new(&net.conv2_w, 0, depth, c2, 1, depth),
        true,
    );
    leaky_relu(&mut scratch.rows, net.slope);
    pitch_pool(&scratch.rows, c2, g.pool2_pitch, out);
}

/// Metric convolution and leaky ReLU for the column reading `frames` (5 consecutive frames);
/// `out`: the metric channels. Rows stay zero with [`MetricMode::Off`].
pub(crate) fn metric_column(
    net: &FastNet,
    frames: [&FrameBits; KERNEL],
    mode: MetricMode,
    out: &mut [f32],
) {
    let Some(m) = &net.metric else { return };
    out.copy_from_slice(&m.conv_b);
    if mode == MetricMode::On {
        for (kt, frame) in frames.iter().enumerate() {
            if let Some(row) = frame.metric_row {
                let taps = &m.conv_w[(row as usize * KERNEL + kt) * m.channels..][..m.channels];
                for (o, w) in out.iter_mut().zip(taps) {
                    *o += w;
                }
            }
        }
    }
    leaky_relu(out, net.slope);
}

/// `out = max` of `columns` (at least one) element-wise.
pub(crate) fn max_of<'a>(out: &mut [f32], mut columns: impl Iterator<Item = &'a [f32]>) {
    out.copy_from_slice(columns.next().expect("at least one column"));
    for c in columns {
        max_assign(out, c);
    }
}
