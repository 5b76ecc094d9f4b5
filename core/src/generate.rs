//! Offline generation: a whole piece's frames in, one pose per frame out; and, for the 3-D
//! exports, one body per frame ([`generate_bodies`]).

use crate::body::fit::{fit_body_values, project_body};
use crate::body::lift::lift_sequence;
use crate::body::Pose3;
use crate::input::frames::FrameInput;
use crate::network::fast::generate_values_threads;
use crate::network::file::PianistModel;
use crate::network::model::{
    default_device, metric_tensor, roll_tensor, to_vec, NetState, OutputSpace,
};
use crate::network::{offline_evaluator, OfflineEvaluator};
use crate::skeleton::{Pose, POSE_VALUES};
use crate::smooth::{smooth_offline, DEFAULT_HALF_WIDTH};
use crate::synthesis::drift::OutputDrift;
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
    /// Seed of the postural drift added to a model trained on the procedural performer
    /// ([`ModelHeader::postural_drift`](crate::network::file::ModelHeader)); `None` = the
    /// network's output alone.
    pub drift_seed: Option<u64>,
}

/// The drift seed of [`GenerateOptions::default`] and of the live engine.
pub const DEFAULT_DRIFT_SEED: u64 = 1;

impl Default for GenerateOptions {
    fn default() -> Self {
        GenerateOptions {
            metric: MetricMode::On,
            smooth: true,
            compat_2019: false,
            chunk_frames: 128,
            threads: 0,
            drift_seed: Some(DEFAULT_DRIFT_SEED),
        }
    }
}

/// The network's raw output for frames `range` of a piece, the LSTM starting from zero at
/// `range.start`; normalized coordinates (for a 3-D head: its fitted body's projection,
/// [`OutputSpace::normalized_pose`]).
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
    poses_of_values(model, &run_model_values(model, frames, range, options))
}

/// The network's output values for frames `range` ([`run_model`] before the output space is
/// read): `model.header.config.output.values()` per frame, in frame order.
pub fn run_model_values(
    model: &PianistModel,
    frames: &[FrameInput],
    range: std::ops::Range<usize>,
    options: &GenerateOptions,
) -> Vec<f32> {
    let threads = match options.threads {
        0 => std::thread::available_parallelism().map_or(1, usize::from),
        n => n,
    };
    match offline_evaluator(model, options.compat_2019) {
        // Chainer's order runs 2-D heads only (it refuses the others).
        OfflineEvaluator::ChainerOrder(net) => net
            .generate_raw(frames, range, threads)
            .iter()
            .flat_map(Pose::to_interleaved)
            .collect(),
        OfflineEvaluator::Fast(net) => {
            generate_values_threads(&net, frames, range, options.metric, threads)
        }
        OfflineEvaluator::Burn => run_model_burn_values(model, frames, range, options),
    }
}

/// Normalized poses of output values, one per frame.
fn poses_of_values(model: &PianistModel, values: &[f32]) -> Vec<Pose> {
    let output = model.header.config.output;
    let plane = model.image_plane();
    values
        .chunks_exact(output.values())
        .map(|v| output.normalized_pose(v, &plane))
        .collect()
}

/// [`run_model`] on burn for every model: each window on its own when BatchNorm uses
/// per-window statistics, else strips of `chunk_frames` windows.
pub fn run_model_burn(
    model: &PianistModel,
    frames: &[FrameInput],
    range: std::ops::Range<usize>,
    options: &GenerateOptions,
) -> Vec<Pose> {
    poses_of_values(model, &run_model_burn_values(model, frames, range, options))
}

/// [`run_model_values`] on burn for every model (see [`run_model_burn`]).
pub fn run_model_burn_values(
    model: &PianistModel,
    frames: &[FrameInput],
    range: std::ops::Range<usize>,
    options: &GenerateOptions,
) -> Vec<f32> {
    let device = default_device();
    let channels = model.header.config.roll_channels;
    let chunk = options.chunk_frames.max(1);
    let mut out = Vec::with_capacity(range.len() * model.header.config.output.values());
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
        out.extend(to_vec(y));
        start += n;
    }
    out
}

/// The postural drift generation adds to a model's raw output: for a model trained on the
/// procedural performer, with a drift seed, outside `compat_2019` (the authors' network has
/// none).
pub fn output_drift(model: &PianistModel, options: &GenerateOptions) -> Option<OutputDrift> {
    let wanted = model.header.postural_drift && !options.compat_2019;
    options.drift_seed.filter(|_| wanted).map(OutputDrift::new)
}

/// The raw (unsmoothed) normalized poses of a 2-D model for every frame of a piece: the
/// network's output with its [`output_drift`]. What [`generate`] smooths.
pub fn generate_raw(
    model: &PianistModel,
    frames: &[FrameInput],
    options: &GenerateOptions,
) -> Vec<Pose> {
    let mut raw = run_model(model, frames, 0..frames.len(), options);
    if let Some(mut drift) = output_drift(model, options) {
        drift.apply_all(&mut raw);
    }
    raw
}

/// Normalized poses for every frame of a piece. A 3-D model's poses are its bodies'
/// ([`generate_bodies`]) projections through the authors' camera, normalized by the model's
/// image plane (`compat_2019` is for the authors' 2-D network and does not apply to them).
pub fn generate(
    model: &PianistModel,
    frames: &[FrameInput],
    options: &GenerateOptions,
) -> Vec<Pose> {
    let n = frames.len();
    if model.header.config.output == OutputSpace::Body3d {
        let plane = model.image_plane();
        return generate_bodies(model, frames, options)
            .iter()
            .map(|body| plane.to_normalized(&project_body(body)))
            .collect();
    }
    if !options.compat_2019 {
        let raw = generate_raw(model, frames, options);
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

/// The seated 3-D body for every frame of a piece, in metres. A 3-D model's own output: its
/// joints smoothed (with `options.smooth`, the same centered average as the 2-D output) then
/// fitted to the body with constant bones ([`crate::body::fit`]); `compat_2019` does not
/// apply. A 2-D model's poses ([`generate`]) in pixels of its image plane, lifted
/// ([`lift_sequence`]).
pub fn generate_bodies(
    model: &PianistModel,
    frames: &[FrameInput],
    options: &GenerateOptions,
) -> Vec<Pose3> {
    let output = model.header.config.output;
    if output == OutputSpace::Image2d {
        let plane = model.image_plane();
        let pixels: Vec<Pose> = generate(model, frames, options)
            .iter()
            .map(|p| plane.to_pixels(p))
            .collect();
        return lift_sequence(&pixels).0;
    }
    let options = GenerateOptions {
        compat_2019: false,
        ..*options
    };
    let raw = run_model_values(model, frames, 0..frames.len(), &options);
    let width = output.values();
    let values = if options.smooth {
        smooth_rows(&raw, width, DEFAULT_HALF_WIDTH)
    } else {
        raw
    };
    values.chunks_exact(width).map(fit_body_values).collect()
}

/// [`smooth_offline`] on rows of `width` values: each value the mean of its own and up to
/// `half_width` rows either side (over the rows that exist at the ends).
fn smooth_rows(values: &[f32], width: usize, half_width: usize) -> Vec<f32> {
    let rows = values.len() / width.max(1);
    let mut out = vec![0.0; rows * width];
    for (i, row) in out.chunks_exact_mut(width).enumerate() {
        let lo = i.saturating_sub(half_width);
        let hi = (i + half_width + 1).min(rows);
        for k in lo..hi {
            for (o, v) in row.iter_mut().zip(&values[k * width..(k + 1) * width]) {
                *o += v;
            }
        }
        let count = (hi - lo) as f32;
        for o in row.iter_mut() {
            *o /= count;
        }
    }
    out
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
    use crate::skeleton::joint;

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
    fn only_a_model_trained_on_the_performer_drifts_and_never_in_compat_2019() {
        let mut model = crate::test_support::random_model(ModelConfig::default());
        let frames = crate::test_support::random_piece(90, 4);
        let raw = |model: &PianistModel, options: &GenerateOptions| {
            generate(
                model,
                &frames,
                &GenerateOptions {
                    smooth: false,
                    ..*options
                },
            )
        };
        let seeded = |seed| GenerateOptions {
            drift_seed: Some(seed),
            ..Default::default()
        };
        let network = run_model(&model, &frames, 0..90, &GenerateOptions::default());
        assert_eq!(raw(&model, &seeded(1)), network, "no drift flag, no drift");
        model.header.postural_drift = true;
        let drifted = raw(&model, &seeded(1));
        assert_eq!(drifted, raw(&model, &seeded(1)), "seeded");
        assert_ne!(drifted, raw(&model, &seeded(2)));
        let none = GenerateOptions {
            drift_seed: None,
            ..Default::default()
        };
        assert_eq!(raw(&model, &none), network);
        // The head, elbows and wrists wander by a few pixels, the shoulder girdle side to
        // side only and as one.
        let plane = model.image_plane();
        for (d, n) in drifted.iter().zip(&network) {
            let sway = d.joints[joint::NECK][0] - n.joints[joint::NECK][0];
            for j in [joint::NECK, joint::RIGHT_SHOULDER, joint::LEFT_SHOULDER] {
                assert_eq!(d.joints[j][1], n.joints[j][1]);
                assert!((d.joints[j][0] - n.joints[j][0] - sway).abs() < 1e-6);
            }
            let px = d.max_abs_diff(n) * plane.scale_px;
            assert!(px < 20.0, "{px} px");
        }
        assert_ne!(
            drifted[60].joints[joint::LEFT_WRIST],
            network[60].joints[joint::LEFT_WRIST]
        );
        let compat = |model: &PianistModel| {
            generate(
                model,
                &frames,
                &GenerateOptions {
                    compat_2019: true,
                    ..Default::default()
                },
            )
        };
        let with_flag = compat(&model);
        model.header.postural_drift = false;
        assert_eq!(with_flag, compat(&model), "compat-2019 has no drift");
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
    fn a_3d_head_gives_24_values_per_frame_on_both_paths_and_they_agree() {
        let model = crate::test_support::random_model(ModelConfig {
            output: OutputSpace::Body3d,
            ..ModelConfig::default()
        });
        assert!(matches!(
            offline_evaluator(&model, false),
            OfflineEvaluator::Fast(_)
        ));
        let frames = crate::test_support::random_piece(90, 3);
        let options = GenerateOptions {
            chunk_frames: 32,
            ..Default::default()
        };
        let fast = run_model_values(&model, &frames, 0..90, &options);
        let burn = run_model_burn_values(&model, &frames, 0..90, &options);
        assert_eq!(fast.len(), 90 * 24);
        assert_eq!(burn.len(), 90 * 24);
        let diff = crate::test_support::max_abs_diff(&fast, &burn);
        assert!(diff < 1e-5, "fast vs burn: {diff}");
        // Bodies with constant bones, and 2-D poses that are their projections.
        let bodies = generate_bodies(&model, &frames, &options);
        let poses = generate(&model, &frames, &options);
        assert_eq!((bodies.len(), poses.len()), (90, 90));
        let plane = model.image_plane();
        for (body, pose) in bodies.iter().zip(&poses) {
            let projected = plane.to_normalized(&project_body(body));
            assert!(projected.max_abs_diff(pose) < 1e-5);
        }
        // Compat-2019 is for 2-D heads: it changes nothing here.
        let compat = generate(
            &model,
            &frames,
            &GenerateOptions {
                compat_2019: true,
                ..options
            },
        );
        assert_eq!(compat, poses);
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
