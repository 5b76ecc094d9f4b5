//! The live engine: one frame record in, the newest skeleton out, for the plugin's worker and
//! any other real-time user.
//!
//! Three ways to fill the future half of the model's window:
//! - live: it comes from the stream itself, so a pose is ready 29 frames (about 1 s) after its
//!   frame, plus the smoother's 2 frames;
//! - anticipation: a score supplies the future (the paper's anticipation), and the model runs
//!   2 frames ahead of the played frame so the centered smoother still gives zero latency;
//! - procedural: the procedural performer, causal, zero latency, no model.

use std::sync::Arc;

use crate::frames::FrameInput;
use crate::model::{default_device, metric_tensor, roll_tensor, to_vec, NetState};
use crate::model_file::PianistModel;
use crate::procedural::{ProceduralPerformer, Style};
use crate::skeleton::{ImagePlane, Pose};
use crate::smooth::{OnlineSmoother, DEFAULT_HALF_WIDTH};
use crate::window::{FrameRing, MetricMode, FUTURE_FRAMES, METRIC_LEN, ROLL_LEN};

/// What produces poses.
#[derive(Clone)]
pub enum Generator {
    /// A trained network.
    Model(Arc<PianistModel>),
    /// The procedural performer with a style and seed.
    Procedural {
        /// Player style.
        style: Style,
        /// Variation seed.
        seed: u64,
    },
}

/// One skeleton from the engine.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseOut {
    /// How many frames before the newest pushed frame this pose belongs to.
    pub frames_behind: usize,
    /// Normalized coordinates.
    pub normalized: Pose,
    /// Pixels on the generator's image plane.
    pub pixels: Pose,
}

/// The network stepped one window at a time with its LSTM state.
struct ModelStepper {
    model: Arc<PianistModel>,
    state: Option<NetState>,
    device: burn::prelude::Device,
}

impl ModelStepper {
    fn step(&mut self, roll: &[f32], metric: &[f32]) -> Pose {
        let channels = self.model.header.config.roll_channels;
        let mut input = roll.to_vec();
        // Channels beyond the key roll (the hand hint) are not known live: zeros.
        input.resize(ROLL_LEN * channels, 0.0);
        let (out, state) = self.model.net.step(
            roll_tensor(input, 1, channels, &self.device),
            metric_tensor(metric.to_vec(), 1, &self.device),
            self.state.take(),
        );
        self.state = Some(state);
        Pose::from_interleaved(&to_vec(out))
    }
}

/// Both variants are boxed: each is large, and the engine moves between threads at start-up.
enum Core {
    Model(Box<ModelStepper>),
    Procedural(Box<ProceduralPerformer>),
}

/// Frame-by-frame generation with a window ring, recurrent state and smoother.
pub struct LiveEngine {
    core: Core,
    image_plane: ImagePlane,
    ring: FrameRing,
    smoother: Option<OnlineSmoother>,
    metric_mode: MetricMode,
    roll: Vec<f32>,
    metric: Vec<f32>,
    /// Anticipation: the frames before the lead have been run since the last reset.
    primed: bool,
}

impl LiveEngine {
    /// An engine for a generator; `smoothing` applies the 5-frame moving average to model output.
    pub fn new(generator: Generator, smoothing: bool) -> Self {
        let (core, image_plane) = match generator {
            Generator::Model(model) => {
                let plane = model.image_plane();
                let stepper = ModelStepper { model, state: None, device: default_device() };
                (Core::Model(Box::new(stepper)), plane)
            }
            Generator::Procedural { style, seed } => {
                (Core::Procedural(Box::new(ProceduralPerformer::new(style, seed))), ImagePlane::default())
            }
        };
        let smoother = (smoothing && matches!(core, Core::Model(_))).then(|| OnlineSmoother::new(DEFAULT_HALF_WIDTH));
        LiveEngine {
            core,
            image_plane,
            ring: FrameRing::default(),
            smoother,
            metric_mode: MetricMode::On,
            roll: vec![0.0; ROLL_LEN],
            metric: vec![0.0; METRIC_LEN],
            primed: false,
        }
    }

    /// Metric rows on, or all zero (for models trained without the metric input).
    pub fn set_metric_mode(&mut self, mode: MetricMode) {
        self.metric_mode = mode;
    }

    /// Frames between a played frame and its pose.
    pub fn latency_frames(&self, anticipation: bool) -> usize {
        match self.core {
            Core::Procedural(_) => 0,
            Core::Model(_) if anticipation => 0,
            Core::Model(_) => FUTURE_FRAMES + self.smoother_delay(),
        }
    }

    fn smoother_delay(&self) -> usize {
        self.smoother.as_ref().map_or(0, OnlineSmoother::delay_frames)
    }

    /// The image plane poses are mapped to.
    pub fn image_plane(&self) -> ImagePlane {
        self.image_plane
    }

    fn finish(&mut self, raw: Pose, frames_behind: usize) -> Option<PoseOut> {
        let normalized = match self.smoother.as_mut() {
            Some(s) => s.push(raw)?,
            None => raw,
        };
        Some(PoseOut {
            frames_behind,
            normalized,
            pixels: self.image_plane.to_pixels(&normalized),
        })
    }

    /// Live mode: pushes the newest frame; returns the pose of an older frame once the window
    /// and smoother have filled (`frames_behind` says which).
    pub fn push_live(&mut self, frame: &FrameInput) -> Option<PoseOut> {
        self.ring.push(frame);
        match &mut self.core {
            Core::Procedural(p) => {
                let pixels = p.step(frame, &[]);
                Some(PoseOut { frames_behind: 0, normalized: self.image_plane.to_normalized(&pixels), pixels })
            }
            Core::Model(stepper) => {
                if self.ring.filled() <= FUTURE_FRAMES {
                    return None;
                }
                self.ring.window(self.metric_mode, &mut self.roll, &mut self.metric);
                let raw = stepper.step(&self.roll, &self.metric);
                let behind = FUTURE_FRAMES + self.smoother_delay();
                self.finish(raw, behind)
            }
        }
    }

    /// Anticipation mode: pushes the played frame with the score's frames after it (`future[0]`
    /// is the next frame; 31 are used, fewer are zero padding); returns the pose of the played
    /// frame itself.
    pub fn push_anticipated(&mut self, played: &FrameInput, future: &[FrameInput]) -> Option<PoseOut> {
        self.ring.push(played);
        let lead = self.smoother_delay();
        match &mut self.core {
            Core::Procedural(p) => {
                let pixels = p.step(played, future);
                Some(PoseOut { frames_behind: 0, normalized: self.image_plane.to_normalized(&pixels), pixels })
            }
            Core::Model(stepper) => {
                // After a reset the frames between the played one and the lead run first, so
                // the LSTM sees every frame once and the smoother is full.
                let first = if self.primed { lead } else { 0 };
                self.primed = true;
                let mut out = None;
                for ahead in first..=lead {
                    self.ring.window_ahead(future, ahead, self.metric_mode, &mut self.roll, &mut self.metric);
                    let raw = stepper.step(&self.roll, &self.metric);
                    out = match self.smoother.as_mut() {
                        Some(s) => s.push(raw),
                        None => Some(raw),
                    };
                }
                out.map(|normalized| PoseOut { frames_behind: 0, normalized, pixels: self.image_plane.to_pixels(&normalized) })
            }
        }
    }

    /// Forgets the window, the LSTM state and the smoother (after a transport jump or loop).
    pub fn reset(&mut self) {
        self.ring.reset();
        self.primed = false;
        if let Some(s) = self.smoother.as_mut() {
            s.reset();
        }
        match &mut self.core {
            Core::Model(stepper) => stepper.state = None,
            Core::Procedural(p) => p.reset(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{generate, GenerateOptions};
    use crate::model::ModelConfig;

    fn piece(n: usize) -> Vec<FrameInput> {
        (0..n)
            .map(|i| {
                let mut f = FrameInput::default();
                f.keys_down.insert(36 + (i * 5 % 50) as u8);
                f
            })
            .collect()
    }

    #[test]
    fn live_output_equals_offline_generation_delayed() {
        let model = Arc::new(PianistModel::new(ModelConfig::default(), &default_device()));
        let frames = piece(80);
        let offline = generate(&model, &frames, &GenerateOptions::default());
        let mut engine = LiveEngine::new(Generator::Model(model), true);
        assert_eq!(engine.latency_frames(false), 31);
        let mut outputs = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            if let Some(out) = engine.push_live(f) {
                assert_eq!(out.frames_behind, 31);
                outputs.push((i - out.frames_behind, out.normalized));
            }
        }
        assert_eq!(outputs.len(), 80 - 31);
        for (frame, pose) in outputs {
            for (a, b) in pose.to_interleaved().iter().zip(offline[frame].to_interleaved()) {
                assert!((a - b).abs() < 1e-5, "frame {frame}");
            }
        }
        // After a reset the engine starts over, as at the start of a piece.
        engine.reset();
        assert!(engine.push_live(&frames[0]).is_none());
    }

    #[test]
    fn procedural_mode_has_zero_latency_and_stays_on_the_canvas() {
        let mut engine = LiveEngine::new(Generator::Procedural { style: Style::expressive(), seed: 3 }, true);
        assert_eq!(engine.latency_frames(false), 0);
        for f in piece(120) {
            let out = engine.push_live(&f).expect("a pose every frame");
            assert_eq!(out.frames_behind, 0);
            assert!(out.pixels.joints.iter().all(|[x, y]| (0.0..720.0).contains(x) && (0.0..480.0).contains(y)));
            let back = engine.image_plane().to_pixels(&out.normalized);
            assert!((back.joints[4][0] - out.pixels.joints[4][0]).abs() < 1e-3);
        }
    }

    #[test]
    fn anticipation_has_zero_latency_and_matches_offline() {
        let model = Arc::new(PianistModel::new(ModelConfig::default(), &default_device()));
        let frames = piece(90);
        let offline = generate(&model, &frames, &GenerateOptions::default());
        let mut engine = LiveEngine::new(Generator::Model(model), true);
        assert_eq!(engine.latency_frames(true), 0);
        // With the score equal to the performance, every played frame gets its offline pose
        // at once (the last 2 frames would need poses past the end).
        for i in 0..frames.len() - 2 {
            let future = &frames[i + 1..(i + 32).min(frames.len())];
            let out = engine.push_anticipated(&frames[i], future).expect("zero latency");
            assert_eq!(out.frames_behind, 0);
            for (a, b) in out.normalized.to_interleaved().iter().zip(offline[i].to_interleaved()) {
                assert!((a - b).abs() < 1e-5, "frame {i}: {a} vs {b}");
            }
        }
    }
}
