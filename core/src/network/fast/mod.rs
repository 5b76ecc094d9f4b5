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

pub use offline::{generate_raw, generate_raw_threads};
pub use stream::FastStream;
pub use weights::FastNet;
pub(crate) use weights::{
    conv as conv_weights, linear as linear_weights, standard_lstm_forget_gate,
    values as tensor_values,
};

/// Why a model cannot run on the fast path (the caller falls back to burn).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FastError {
    /// The model uses a feature the fast path does not implement.
    #[error("the fast inference path does not support this model: {0}")]
    Unsupported(String),
    /// A tensor does not have the shape the model's configuration implies.
    #[error("model tensor {name} has shape {found:?}, the configuration implies {expected:?}")]
    Shape {
        /// Which tensor.
        name: String,
        /// Its shape.
        found: Vec<usize>,
        /// The shape the configuration implies.
        expected: Vec<usize>,
    },
}

#[cfg(test)]
pub(crate) mod test_support {
    //! Random models and pieces shared by the fast path's tests.

    use burn::module::{Param, RunningState};
    use burn::prelude::*;
    use burn::tensor::Distribution;

    use crate::input::frames::FrameInput;
    use crate::input::metric::MetricClass;
    use crate::network::file::PianistModel;
    use crate::network::model::{default_device, ModelConfig};

    /// A model with random weights and random BatchNorm statistics (so folding is exercised).
    pub fn random_model(config: ModelConfig) -> PianistModel {
        let device = default_device();
        let mut model = PianistModel::new(config, &device);
        let random = |c: usize, lo: f64, hi: f64| {
            Tensor::<1>::random([c], Distribution::Uniform(lo, hi), &device)
        };
        for bn in [model.net.bn1.as_mut(), model.net.bn2.as_mut()]
            .into_iter()
            .flatten()
        {
            let c = bn.gamma.val().dims()[0];
            bn.gamma = Param::from_tensor(random(c, 0.5, 1.5));
            bn.beta = Param::from_tensor(random(c, -0.3, 0.3));
            bn.running_mean = RunningState::new(random(c, -0.2, 0.2));
            bn.running_var = RunningState::new(random(c, 0.3, 2.0));
        }
        model
    }

    /// A piece of `n` frames: a few keys down per frame (some held), hand hints, beats.
    pub fn random_piece(n: usize, seed: u64) -> Vec<FrameInput> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        let mut held: u128 = 0;
        (0..n)
            .map(|_| {
                let mut f = FrameInput::default();
                // Release some held keys, press a few new ones.
                held &= (next() as u128) << 64 | next() as u128;
                for _ in 0..(next() % 4) {
                    held |= 1u128 << (21 + next() % 88);
                }
                f.keys_down.0 = held;
                f.left_hand.0 = held & ((1u128 << 60) - 1);
                f.metric = match next() % 8 {
                    0 => MetricClass::Downbeat,
                    1 | 2 => MetricClass::Beat,
                    _ => MetricClass::NoBeat,
                };
                f
            })
            .collect()
    }

    /// Largest absolute difference of two equally long slices.
    pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    /// Counts the allocations of the current thread.
    pub mod counting {
        use std::alloc::{GlobalAlloc, Layout, System};
        use std::cell::Cell;

        thread_local! {
            static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
        }

        /// The system allocator, counting per thread.
        pub struct Counting;

        // SAFETY: every call forwards to the system allocator unchanged; the counter is a
        // thread-local `Cell` without destructor, so touching it never allocates or re-enters.
        #[allow(unsafe_code)]
        unsafe impl GlobalAlloc for Counting {
            unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
                let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
                // SAFETY: the caller's contract for `alloc` is passed on as is.
                unsafe { System.alloc(layout) }
            }
            unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
                // SAFETY: the caller's contract for `dealloc` is passed on as is.
                unsafe { System.dealloc(ptr, layout) }
            }
            unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
                let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
                // SAFETY: the caller's contract for `realloc` is passed on as is.
                unsafe { System.realloc(ptr, layout, new_size) }
            }
        }

        #[global_allocator]
        static GLOBAL: Counting = Counting;

        /// Allocations this thread made so far.
        pub fn count() -> usize {
            ALLOCATIONS.with(Cell::get)
        }
    }
}
