//! A dedicated inference path for trained weights: the network of [`crate::network::model`] on plain
//! f32 buffers, tested equal to burn's output to 1e-5.
//!
//! NOTE: why a hand-written path exists. burn runs the network as a graph of generic tensor
//! operations; each operation allocates its output, dispatches through the backend and, on the
//! CPU backends, convolves by unfolding the whole 128 x 60 window. For this tiny network that
//! per-operation overhead and the slow CPU convolutions dominate: the piano-roll features of
//! 64 windows take about 0.8 s in burn (ndarray), about 12 ms a window, where the arithmetic is
//! under a millisecond. This module does the same arithmetic with three changes:
//! - eval-mode BatchNorm is a per-channel affine map and is folded into the convolutions;
//! - the window slides by one frame, so the convolution and pooling columns are cached in rings
//!   keyed by the frame they start at, and a streaming step computes only the new columns
//!   ([`FastStream`]);
//! - offline, the piano roll of a whole piece is convolved once (every column, every pooling
//!   phase) and the per-frame features come from batched matrix products ([`generate_raw`]).
//!
//! The matrix products run on the `gemm` crate (runtime-dispatched AVX2/FMA or AVX-512); the
//! streaming step sticks to gemm's dot-product and matrix-vector kernels, which neither pack
//! nor allocate. Training stays on burn; models whose BatchNorm uses per-window statistics
//! (`batch_norm_per_window`) cannot fold and are refused: offline they run on
//! [`crate::network::chainer_order`] (or burn when they have a metric branch), live on burn.

mod columns;
mod kernels;
mod offline;
mod stream;
mod weights;

pub use offline::{generate_raw, generate_raw_threads, generate_values, generate_values_threads};
pub use stream::FastStream;
pub use weights::FastNet;

use crate::network::weights::WeightError;

/// Why a model cannot run on the fast path (the caller falls back to burn).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FastError {
    /// The model uses a feature the fast path does not implement.
    #[error("the fast inference path does not support this model: {0}")]
    Unsupported(String),
    /// The model's weights cannot be read into plain buffers.
    #[error("the fast inference path cannot read the model's weights: {0}")]
    Weights(#[from] WeightError),
}
