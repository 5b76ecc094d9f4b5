//! Random models and pieces shared by the crate's unit tests, and a counting global allocator
//! for the tests that check the realtime paths do not allocate.

use burn::module::{Param, RunningState};
use burn::prelude::*;
use burn::tensor::Distribution;

use crate::input::frames::FrameInput;
use crate::input::metric::MetricClass;
use crate::network::file::PianistModel;
use crate::network::model::{default_device, ModelConfig};
use crate::skeleton::Pose;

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

/// Asserts that two pose sequences are equally long and agree to `tolerance` in every
/// coordinate (a NaN fails); `what` names the comparison in the message.
pub fn assert_poses_close(a: &[Pose], b: &[Pose], tolerance: f32, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: pose counts differ");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        let diff = x.max_abs_diff(y);
        assert!(diff < tolerance, "{what}: pose {i} differs by {diff}");
    }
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
