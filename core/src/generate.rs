//! Offline generation: a whole piece's frames in, one pose per frame out.

use crate::input::frames::FrameInput;
use crate::network::fast::generate_raw_threads;
use crate::network::file::PianistModel;
use crate::network::model::{default_device, metric_tensor, roll_tensor, to_vec, NetState};
use crate::network::{offline_evaluator, OfflineEvaluator};
use crate::skeleton::{Pose, POSE_VALUES};
use crate::smooth::{smooth_offline, DEFAULT_HALF_WIDTH};
use burn::prelude::{Tensor, TensorData};

use crate::input::window::{
    piece_strip, piece_window_channels, strip_columns, MetricMode, METRIC_LEN, METRIC_ROWS,
    PAST_FRAMES, PITCHES, ROLL_LEN, WINDOW_FRAMES,
};

/// Frames the authors' script leaves out at each end of a piece (windows must fit inside).
pub const COMPAT_2019_MARGIN: usize = PAST_FRAMES;
/// The authors' smoothing window: 7 frames, zero-padded.
pub const COMPAT_2019_SMOOTH_HALF_WIDTH: usize = 3;

/// How to generate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GenerateOptions {
    /// Metric rows on, or all zero.
    pub metric: MetricMode,
    /// Apply the moving average.
    pub smooth: bool,
    /// Reproduce the authors' script: only frames 30..n-30 run (from a zero state), the 7-frame
    /// zero-padded smoothing, and zero (normalized) poses in the margins.
    pub compat_2019: bool,
    /// Windows per batched pass of the burn path (memory bound; results do not depend on it).
    pub chunk_frames: usize,
    /// Threads of the fast path's convolutions; 0 = every available core (results do not
    /// depend on it).
    pub threads: usize,
}

impl Default for GenerateOptions {
    fn default() -> Self {
        GenerateOptions {
            metric: MetricMode::On,
            smooth: true,
            compat_2019: false,
            chunk_frames: 128,
            threads: 0,
        }
    }
}

/// The network's raw output for frames `range` of a piece, the LSTM starting from zero at
/// `range.start`; normalized coordinates.
///
/// The evaluator is [`offline_evaluator`]'s choice (see [`crate::network`] for the rules):
/// the fast path and burn ([`run_model_burn`]) give the same numbers to 1e-5 on the models
/// this project trains; Chainer's float32 order reproduces the authors' outputs to rounding.
pub fn run_model(
    model: &PianistModel,
    frames: &[FrameInput],
    range: std::ops::Range<usize>,
    options: &GenerateOptions,
) -> Vec<Pose> {
    let threads = match options.threads {
        0 => std::thread::available_parallelism().map_or(1, usize::from),
        n => n,
    };
    match offline_evaluator(model, options.compat_2019) {
        OfflineEvaluator::ChainerOrder(net) => net.generate_raw(frames, range, threads),
        OfflineEvaluator::Fast(net) => {
            generate_raw_threads(&net, frames, range, options.metric, threads)
        }
        OfflineEvaluator::Burn => run_model_burn(model, frames, range, options),
    }
}

/// [`run_model`] on burn for every model: each window on its own when BatchNorm uses
/// per-window statistics, else strips of `chunk_frames` windows.
pub fn run_model_burn(
    model: &PianistModel,
    frames: &[FrameInput],
    range: std::ops::Range<usize>,
    options: &GenerateOptions,
) -> Vec<Pose> {
    let device = default_device();
    let channels = model.header.config.roll_channels;
    let chunk = options.chunk_frames.max(1);
    let mut out = Vec::with_capacity(range.len());
    let mut state: Option<NetState> = None;
    let mut start = range.start;
    while start < range.end {
        let n = chunk.min(range.end - start);
        let (y, s) = if model.net.batch_norm_per_window {
            // Per-window statistics need each window on its own.
            let mut roll = vec![0.0f32; n * ROLL_LEN * channels];
            let mut metric = vec![0.0f32; n * METRIC_LEN];
            for i in 0..n {
                let r = &mut roll[i * ROLL_LEN * channels..(i + 1) * ROLL_LEN * channels];
                piece_window_channels(
                    frames,
                    start + i,
                    options.metric,
                    channels,
                    r,
                    &mut metric[i * METRIC_LEN..(i + 1) * METRIC_LEN],
                );
            }
            model.net.forward_sequence(
                roll_tensor(roll, n, channels, &device),
                metric_tensor(metric, n, &device),
                1,
                state,
            )
        } else {
            let width = strip_columns(n);
            let mut roll = vec![0.0f32; channels * PITCHES * width];
            let mut metric = vec![0.0f32; METRIC_ROWS * width];
            piece_strip(
                frames,
                start,
                n,
                options.metric,
                channels,
                &mut roll,
                &mut metric,
            );
            let roll = Tensor::from_data(
                TensorData::new(roll, [1, channels, PITCHES, width]),
                &device,
            );
            let metric =
                Tensor::from_data(TensorData::new(metric, [1, 1, METRIC_ROWS, width]), &device);
            model.net.forward_strips(roll, metric, n, state)
        };
        state = Some(s);
        let values = to_vec(y);
        out.extend(values.chunks_exact(POSE_VALUES).map(Pose::from_interleaved));
        start += n;
    }
    out
}

/// Normalized poses for every frame of a piece.
pub fn generate(
    model: &PianistModel,
    frames: &[FrameInput],
    options: &GenerateOptions,
) -> Vec<Pose> {
    let n = frames.len();
    if !options.compat_2019 {
        let raw = run_model(model, frames, 0..n, options);
        return if options.smooth {
            smooth_offline(&raw, DEFAULT_HALF_WIDTH)
        } else {
            raw
        };
    }
    let mut poses = vec![Pose::default(); n];
    if n < WINDOW_FRAMES {
        return poses;
    }
    let inner = COMPAT_2019_MARGIN..n - COMPAT_2019_MARGIN;
    let raw = run_model(model, frames, inner.clone(), options);
    let raw = if options.smooth {
        smooth_zero_padded(&raw, COMPAT_2019_SMOOTH_HALF_WIDTH)
    } else {
        raw
    };
    poses[inner].copy_from_slice(&raw);
    poses
}

/// numpy's `convolve(x, ones(w) / w, 'same')`: a moving average with zeros beyond the ends.
pub fn smooth_zero_padded(poses: &[Pose], half_width: usize) -> Vec<Pose> {
    let width = (2 * half_width + 1) as f32;
    (0..poses.len())
        .map(|i| {
            let lo = i.saturating_sub(half_width);
            let hi = (i + half_width + 1).min(poses.len());
            let mut sum = [0.0f32; POSE_VALUES];
            for p in &poses[lo..hi] {
                for (s, v) in sum.iter_mut().zip(p.to_interleaved()) {
                    *s += v / width;
                }
            }
            Pose::from_interleaved(&sum)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::model::ModelConfig;

    #[test]
    fn chunking_does_not_change_the_output() {
        let model = PianistModel::new(ModelConfig::default(), &default_device());
        let mut frames = vec![FrameInput::default(); 70];
        for (i, f) in frames.iter_mut().enumerate() {
            f.keys_down.insert(40 + (i % 30) as u8);
        }
        let a = generate(
            &model,
            &frames,
            &GenerateOptions {
                chunk_frames: 7,
                smooth: false,
                ..Default::default()
            },
        );
        let b = generate(
            &model,
            &frames,
            &GenerateOptions {
                chunk_frames: 64,
                smooth: false,
                ..Default::default()
            },
        );
        assert_eq!(a.len(), 70);
        crate::test_support::assert_poses_close(&a, &b, 1e-5, "chunked vs whole");
        let compat = generate(
            &model,
            &frames,
            &GenerateOptions {
                compat_2019: true,
                ..Default::default()
            },
        );
        assert_eq!(compat[0], Pose::default());
        assert_eq!(compat[69], Pose::default());
        assert_ne!(compat[35], Pose::default());
    }

    #[test]
    fn fast_path_equals_burn_and_per_window_batch_norm_falls_back() {
        let mut model = crate::test_support::random_model(ModelConfig::default());
        let frames = crate::test_support::random_piece(90, 2);
        let options = GenerateOptions {
            chunk_frames: 32,
            ..Default::default()
        };
        for range in [0..90, 30..60] {
            let fast = run_model(&model, &frames, range.clone(), &options);
            let burn = run_model_burn(&model, &frames, range.clone(), &options);
            assert_eq!(fast.len(), range.len());
            crate::test_support::assert_poses_close(
                &fast,
                &burn,
                1e-5,
                &format!("fast vs burn, {range:?}"),
            );
        }
        // The fast path refuses per-window statistics; run_model is then burn's window path.
        model.net.batch_norm_per_window = true;
        assert!(crate::network::fast::FastNet::from_model(&model).is_err());
        let a = run_model(&model, &frames, 0..40, &options);
        let b = run_model_burn(&model, &frames, 0..40, &options);
        assert_eq!(a, b);
    }

    #[test]
    fn zero_padded_smoothing_matches_numpy_same() {
        let poses: Vec<Pose> = (0..5)
            .map(|i| Pose::from_interleaved(&[i as f32 + 1.0; 16]))
            .collect();
        let s = smooth_zero_padded(&poses, 1);
        // convolve([1,2,3,4,5], [1/3]*3, 'same') = [1, 2, 3, 4, 3]
        let got: Vec<f32> = s.iter().map(|p| p.joints[0][0]).collect();
        for (g, e) in got.iter().zip([1.0, 2.0, 3.0, 4.0, 3.0]) {
            assert!((g - e).abs() < 1e-6, "{got:?}");
        }
    }
}
