//! The live engine: one frame record in, the newest skeleton out, for the plugin's worker and
//! any other real-time user.
//!
//! Three ways to fill the future half of the model's window:
//! - live: it comes from the stream itself, so a pose is ready 29 frames (about 1 s) after its
//!   frame, plus the smoother's 2 frames;
//! - anticipation: a score supplies the future (the paper's anticipation), and the model runs
//!   2 frames ahead of the played frame so the centered smoother still gives zero latency;
//! - procedural: the procedural performer, causal, zero latency, no model.
//!
//! Models with the hand-hint channel get the played frames' hands from the streaming
//! [`HandSplitter`] (live MIDI carries no hand information); a score's future frames keep the
//! hands the score was read with.

use std::sync::Arc;

use crate::body::Pose3;
use crate::generate::{output_drift, GenerateOptions};
use crate::input::frames::FrameInput;
use crate::input::hands::HandSplitter;
use crate::input::time::FPS;
use crate::input::window::{FrameRing, MetricMode, FUTURE_FRAMES, METRIC_LEN, ROLL_LEN};
use crate::network::fast::FastStream;
use crate::network::file::PianistModel;
use crate::network::model::{
    default_device, metric_tensor, roll_tensor, to_vec, NetState, OutputSpace,
};
use crate::network::{live_evaluator, LiveEvaluator};
use crate::skeleton::{ImagePlane, Pose};
use crate::smooth::{OnlineSmoother, DEFAULT_HALF_WIDTH};
use crate::synthesis::drift::OutputDrift;
use crate::synthesis::procedural::{ProceduralPerformer, Style};

/// Score frames after the played one that anticipation reads: the model runs
/// [`DEFAULT_HALF_WIDTH`] frames ahead (so the centered smoother adds no latency) and that
/// frame's window needs its [`FUTURE_FRAMES`] future frames.
pub const ANTICIPATION_FUTURE_FRAMES: usize = FUTURE_FRAMES + DEFAULT_HALF_WIDTH;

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
    /// The seated 3-D body (metres) whose projection the pose is, when the generator has one:
    /// the procedural performer's, with its wrists over the keys it plays. `None` for a
    /// network, whose 2-D pose consumers lift to a body ([`crate::body::lift`]).
    pub body_m: Option<Pose3>,
}

/// The network on burn, stepped one window at a time with its LSTM state, on the windows of
/// its own [`FrameRing`]: the fallback for models the fast path refuses. Allocates per step.
struct ModelStepper {
    model: Arc<PianistModel>,
    state: Option<NetState>,
    device: burn::prelude::Device,
    ring: FrameRing,
    roll: Vec<f32>,
    metric: Vec<f32>,
}

impl ModelStepper {
    fn new(model: Arc<PianistModel>) -> Self {
        // The key roll and, for hand-hint models, the hint channel (FrameRing fills both).
        let channels = model.header.config.roll_channels.min(2);
        ModelStepper {
            model,
            state: None,
            device: default_device(),
            ring: FrameRing::default(),
            roll: vec![0.0; ROLL_LEN * channels],
            metric: vec![0.0; METRIC_LEN],
        }
    }

    /// Runs the network on the window in `roll` and `metric`.
    fn run(&mut self) -> Pose {
        let channels = self.model.header.config.roll_channels;
        let mut input = self.roll.clone();
        // Channels beyond the key roll and the hand hint are always zero.
        input.resize(ROLL_LEN * channels, 0.0);
        let (out, state) = self.model.net.step(
            roll_tensor(input, 1, channels, &self.device),
            metric_tensor(self.metric.clone(), 1, &self.device),
            self.state.take(),
        );
        self.state = Some(state);
        let output = self.model.header.config.output;
        output.normalized_pose(&to_vec(out), &self.model.image_plane())
    }

    /// The window whose newest column is the newest frame.
    fn step(&mut self, mode: MetricMode) -> Pose {
        self.ring.window(mode, &mut self.roll, &mut self.metric);
        self.run()
    }

    /// The window of the frame `ahead` after the newest, its future from `future`.
    fn step_ahead(&mut self, future: &[FrameInput], ahead: usize, mode: MetricMode) -> Pose {
        self.ring
            .window_ahead(future, ahead, mode, &mut self.roll, &mut self.metric);
        self.run()
    }

    fn reset(&mut self) {
        self.ring.reset();
        self.state = None;
    }
}

/// Both variants are boxed: each is large, and the engine moves between threads at start-up.
enum Core {
    /// The fast path: incremental, allocation-free steps (its own frame window).
    Fast(Box<FastStream>),
    /// burn on the windows of the engine's [`FrameRing`].
    Model(Box<ModelStepper>),
    Procedural(Box<ProceduralPerformer>),
}

/// Frame-by-frame generation with a window ring, recurrent state and smoother.
pub struct LiveEngine {
    core: Core,
    /// What the model's head outputs: a 3-D head's body is fitted and projected per frame
    /// (then smoothed in 2-D, as a 2-D head's output).
    output: OutputSpace,
    image_plane: ImagePlane,
    smoother: Option<OnlineSmoother>,
    metric_mode: MetricMode,
    /// Anticipation: the frames before the lead have been run since the last reset.
    primed: bool,
    /// Assigns the played frames' hands, for models with the hand-hint channel.
    hands: Option<HandSplitter>,
    /// Frames played since the last reset (the splitter's clock).
    frames_played: u64,
    /// The postural drift added to the raw output of a model trained on the procedural
    /// performer, as offline generation adds it ([`crate::generate::output_drift`]).
    drift: Option<OutputDrift>,
}

impl LiveEngine {
    /// An engine for a generator; `smoothing` applies the 5-frame moving average to model output.
    pub fn new(generator: Generator, smoothing: bool) -> Self {
        let mut hands = None;
        let mut output = OutputSpace::Image2d;
        let mut drift = None;
        let (core, image_plane) = match generator {
            Generator::Model(model) => {
                output = model.header.config.output;
                drift = output_drift(&model, &GenerateOptions::default());
                let plane = model.image_plane();
                let hint = model.header.config.roll_channels > 1;
                hands = hint.then(HandSplitter::new);
                let core = match live_evaluator(&model) {
                    LiveEvaluator::Fast(net) => {
                        Core::Fast(Box::new(FastStream::with_hand_hint(net, hint)))
                    }
                    LiveEvaluator::Burn => Core::Model(Box::new(ModelStepper::new(model))),
                };
                (core, plane)
            }
            Generator::Procedural { style, seed } => (
                Core::Procedural(Box::new(ProceduralPerformer::new(style, seed))),
                ImagePlane::default(),
            ),
        };
        let smoother = (smoothing && !matches!(core, Core::Procedural(_)))
            .then(|| OnlineSmoother::new(DEFAULT_HALF_WIDTH));
        LiveEngine {
            core,
            output,
            image_plane,
            smoother,
            metric_mode: MetricMode::On,
            primed: false,
            hands,
            frames_played: 0,
            drift,
        }
    }

    /// The played frame with its left-hand keys from the hand splitter (hand-hint models).
    fn with_hands(&mut self, frame: &FrameInput) -> FrameInput {
        let mut played = *frame;
        if let Some(splitter) = self.hands.as_mut() {
            played.left_hand = splitter.assign_frame(self.frames_played as f64 / FPS, frame);
        }
        self.frames_played += 1;
        played
    }

    /// Metric rows on, or all zero (for models trained without the metric input).
    pub fn set_metric_mode(&mut self, mode: MetricMode) {
        self.metric_mode = mode;
    }

    /// Frames between a played frame and its pose.
    pub fn latency_frames(&self, anticipation: bool) -> usize {
        match self.core {
            Core::Procedural(_) => 0,
            Core::Fast(_) | Core::Model(_) if anticipation => 0,
            Core::Fast(_) | Core::Model(_) => FUTURE_FRAMES + self.smoother_delay(),
        }
    }

    fn smoother_delay(&self) -> usize {
        self.smoother
            .as_ref()
            .map_or(0, OnlineSmoother::delay_frames)
    }

    /// The image plane poses are mapped to.
    pub fn image_plane(&self) -> ImagePlane {
        self.image_plane
    }

    /// The engine without the postural drift a model trained on the procedural performer adds
    /// (the network alone, as `pianist generate --no-drift`); `on` keeps it. The procedural
    /// performer's own drift is part of its motion and stays.
    pub fn with_postural_drift(mut self, on: bool) -> Self {
        if !on {
            self.drift = None;
        }
        self
    }

    /// The model's raw pose with its drift.
    fn drifted(&mut self, mut raw: Pose) -> Pose {
        if let Some(drift) = self.drift.as_mut() {
            drift.apply(&mut raw);
        }
        raw
    }

    fn finish(&mut self, raw: Pose, frames_behind: usize) -> Option<PoseOut> {
        let raw = self.drifted(raw);
        let normalized = match self.smoother.as_mut() {
            Some(s) => s.push(raw)?,
            None => raw,
        };
        Some(PoseOut {
            frames_behind,
            normalized,
            pixels: self.image_plane.to_pixels(&normalized),
            body_m: None,
        })
    }

    /// Live mode: pushes the newest frame; returns the pose of an older frame once the window
    /// and smoother have filled (`frames_behind` says which).
    pub fn push_live(&mut self, frame: &FrameInput) -> Option<PoseOut> {
        let frame = &self.with_hands(frame);
        let behind = FUTURE_FRAMES + self.smoother_delay();
        match &mut self.core {
            Core::Fast(stream) => {
                stream.push_frame(frame);
                if stream.filled() <= FUTURE_FRAMES {
                    return None;
                }
                let raw = self
                    .output
                    .normalized_pose(stream.step(self.metric_mode), &self.image_plane);
                self.finish(raw, behind)
            }
            Core::Procedural(p) => {
                let pixels = p.step(frame, &[]);
                Some(PoseOut {
                    frames_behind: 0,
                    normalized: self.image_plane.to_normalized(&pixels),
                    pixels,
                    body_m: Some(*p.body()),
                })
            }
            Core::Model(stepper) => {
                stepper.ring.push(frame);
                if stepper.ring.filled() <= FUTURE_FRAMES {
                    return None;
                }
                let raw = stepper.step(self.metric_mode);
                self.finish(raw, behind)
            }
        }
    }

    /// Anticipation mode: pushes the played frame with the score's frames after it (`future[0]`
    /// is the next frame; [`ANTICIPATION_FUTURE_FRAMES`] are used, fewer are zero padding); returns the pose of the played
    /// frame itself.
    pub fn push_anticipated(
        &mut self,
        played: &FrameInput,
        future: &[FrameInput],
    ) -> Option<PoseOut> {
        if let Core::Procedural(p) = &mut self.core {
            let pixels = p.step(played, future);
            return Some(PoseOut {
                frames_behind: 0,
                normalized: self.image_plane.to_normalized(&pixels),
                pixels,
                body_m: Some(*p.body()),
            });
        }
        let played = &self.with_hands(played);
        match &mut self.core {
            Core::Fast(stream) => stream.push_frame(played),
            Core::Model(stepper) => stepper.ring.push(played),
            Core::Procedural(_) => {}
        }
        let lead = self.smoother_delay();
        // After a reset the frames between the played one and the lead run first, so the LSTM
        // sees every frame once and the smoother is full.
        let first = if self.primed { lead } else { 0 };
        self.primed = true;
        let mut out = None;
        for ahead in first..=lead {
            let raw = self.step_ahead(future, ahead);
            let raw = self.drifted(raw);
            out = match self.smoother.as_mut() {
                Some(s) => s.push(raw),
                None => Some(raw),
            };
        }
        out.map(|normalized| PoseOut {
            frames_behind: 0,
            normalized,
            pixels: self.image_plane.to_pixels(&normalized),
            body_m: None,
        })
    }

    /// The network's raw pose for the window `ahead` frames after the newest played one.
    fn step_ahead(&mut self, future: &[FrameInput], ahead: usize) -> Pose {
        match &mut self.core {
            Core::Fast(stream) => self.output.normalized_pose(
                stream.step_ahead(future, ahead, self.metric_mode),
                &self.image_plane,
            ),
            Core::Model(stepper) => stepper.step_ahead(future, ahead, self.metric_mode),
            Core::Procedural(_) => unreachable!("the procedural performer has no window"),
        }
    }

    /// Forgets the window, the LSTM state and the smoother (after a transport jump or loop).
    pub fn reset(&mut self) {
        self.primed = false;
        self.frames_played = 0;
        if let Some(h) = self.hands.as_mut() {
            h.reset();
        }
        if let Some(s) = self.smoother.as_mut() {
            s.reset();
        }
        if let Some(d) = self.drift.as_mut() {
            d.reset();
        }
        match &mut self.core {
            Core::Fast(stream) => stream.reset(),
            Core::Model(stepper) => stepper.reset(),
            Core::Procedural(p) => p.reset(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{generate, GenerateOptions};
    use crate::network::fast_net_for;
    use crate::network::model::ModelConfig;
    use crate::test_support::assert_poses_close;

    fn piece(n: usize) -> Vec<FrameInput> {
        (0..n)
            .map(|i| {
                let mut f = FrameInput::default();
                f.keys_down.insert(36 + (i * 5 % 50) as u8);
                f
            })
            .collect()
    }

    /// A model trained on the performer: generation adds the postural drift.
    fn drifting_model() -> Arc<PianistModel> {
        let mut model = PianistModel::new(ModelConfig::default(), &default_device());
        model.header.postural_drift = true;
        Arc::new(model)
    }

    #[test]
    fn live_output_equals_offline_generation_delayed() {
        let model = drifting_model();
        let frames = piece(80);
        let offline = generate(&model, &frames, &GenerateOptions::default());
        let still = GenerateOptions {
            drift_seed: None,
            ..Default::default()
        };
        assert_ne!(
            offline,
            generate(&model, &frames, &still),
            "the drift is added"
        );
        let mut engine = LiveEngine::new(Generator::Model(model.clone()), true);
        assert_eq!(engine.latency_frames(false), 31);
        let mut outputs = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            if let Some(out) = engine.push_live(f) {
                assert_eq!(out.frames_behind, 31);
                outputs.push((i - out.frames_behind, out.normalized));
            }
        }
        assert_eq!(outputs.len(), 80 - 31);
        let (frames_out, live): (Vec<usize>, Vec<Pose>) = outputs.into_iter().unzip();
        assert_eq!(frames_out, (0..80 - 31).collect::<Vec<_>>());
        assert_poses_close(&live, &offline[..80 - 31], 1e-5, "live vs offline");
        // After a reset the engine starts over, as at the start of a piece, drift included.
        engine.reset();
        assert!(engine.push_live(&frames[0]).is_none());
        let again: Vec<Pose> = frames[1..]
            .iter()
            .filter_map(|f| engine.push_live(f))
            .map(|out| out.normalized)
            .collect();
        assert_poses_close(&again, &offline[..again.len()], 1e-5, "after a reset");

        // Without the drift the engine gives the network alone, as offline with --no-drift.
        let mut network_alone =
            LiveEngine::new(Generator::Model(model.clone()), true).with_postural_drift(false);
        let live: Vec<Pose> = frames
            .iter()
            .filter_map(|f| network_alone.push_live(f))
            .map(|out| out.normalized)
            .collect();
        let offline_still = generate(&model, &frames, &still);
        assert_ne!(live, offline[..live.len()], "the drift is gone");
        assert_poses_close(&live, &offline_still[..live.len()], 1e-5, "without drift");
    }

    #[test]
    fn a_3d_model_runs_live_as_offline() {
        let model = Arc::new(crate::test_support::random_model(ModelConfig {
            output: OutputSpace::Body3d,
            ..ModelConfig::default()
        }));
        let frames = piece(70);
        let options = GenerateOptions {
            smooth: false,
            ..Default::default()
        };
        let offline = generate(&model, &frames, &options);
        let mut engine = LiveEngine::new(Generator::Model(model), false);
        let live: Vec<Pose> = frames
            .iter()
            .filter_map(|f| engine.push_live(f))
            .map(|out| out.normalized)
            .collect();
        assert_eq!(live.len(), 70 - 29);
        assert_poses_close(
            &live,
            &offline[..70 - 29],
            1e-4,
            "live vs offline, 3-D head",
        );
    }

    #[test]
    fn procedural_mode_has_zero_latency_and_stays_on_the_canvas() {
        let mut engine = LiveEngine::new(
            Generator::Procedural {
                style: Style::expressive(),
                seed: 3,
            },
            true,
        );
        assert_eq!(engine.latency_frames(false), 0);
        for f in piece(120) {
            let out = engine.push_live(&f).expect("a pose every frame");
            assert_eq!(out.frames_behind, 0);
            assert!(out
                .pixels
                .joints
                .iter()
                .all(|[x, y]| (0.0..720.0).contains(x) && (0.0..480.0).contains(y)));
            let back = engine.image_plane().to_pixels(&out.normalized);
            assert!((back.joints[4][0] - out.pixels.joints[4][0]).abs() < 1e-3);
        }
    }

    #[test]
    fn the_procedural_pose_comes_with_the_body_it_projects_and_a_model_has_none() {
        use crate::body::lift::PinholeCamera;
        let generator = || Generator::Procedural {
            style: Style::default(),
            seed: 5,
        };
        let frames = piece(60);
        let camera = PinholeCamera::authors();
        let mut live = LiveEngine::new(generator(), true);
        let mut anticipating = LiveEngine::new(generator(), true);
        for (i, f) in frames.iter().enumerate() {
            let outs = [
                live.push_live(f).expect("a pose every frame"),
                anticipating
                    .push_anticipated(f, &frames[i + 1..])
                    .expect("a pose every frame"),
            ];
            for out in outs {
                let body = out.body_m.expect("the performer's body");
                let projected = camera.project_pose(&body).expect("in front of the camera");
                for (a, b) in projected.joints.iter().zip(&out.pixels.joints) {
                    // The pose is kept on the canvas; this piece stays well inside it.
                    assert!(
                        (a[0] - b[0]).abs() < 0.05 && (a[1] - b[1]).abs() < 0.05,
                        "{a:?} {b:?}"
                    );
                }
            }
        }
        let mut model = LiveEngine::new(Generator::Model(drifting_model()), true);
        let outs: Vec<PoseOut> = frames.iter().filter_map(|f| model.push_live(f)).collect();
        assert!(!outs.is_empty() && outs.iter().all(|o| o.body_m.is_none()));
    }

    #[test]
    fn anticipation_has_zero_latency_and_matches_offline() {
        let model = drifting_model();
        let frames = piece(90);
        let offline = generate(&model, &frames, &GenerateOptions::default());
        let mut engine = LiveEngine::new(Generator::Model(model), true);
        assert_eq!(engine.latency_frames(true), 0);
        // With the score equal to the performance, every played frame gets its offline pose
        // at once (the last 2 frames would need poses past the end).
        let mut anticipated = Vec::new();
        for i in 0..frames.len() - 2 {
            let future = &frames[i + 1..(i + 32).min(frames.len())];
            let out = engine
                .push_anticipated(&frames[i], future)
                .expect("zero latency");
            assert_eq!(out.frames_behind, 0);
            anticipated.push(out.normalized);
        }
        let played = frames.len() - 2;
        assert_poses_close(
            &anticipated,
            &offline[..played],
            1e-5,
            "anticipated vs offline",
        );
    }

    #[test]
    fn engines_share_the_fast_weights_of_a_model() {
        let model = Arc::new(PianistModel::new(ModelConfig::default(), &default_device()));
        let a = fast_net_for(&model).expect("default models run on the fast path");
        let b = fast_net_for(&model).expect("cached");
        assert!(Arc::ptr_eq(&a, &b));
        let engine = LiveEngine::new(Generator::Model(model.clone()), true);
        assert!(matches!(engine.core, Core::Fast(_)));
        let other = Arc::new(PianistModel::new(ModelConfig::default(), &default_device()));
        assert!(!Arc::ptr_eq(&a, &fast_net_for(&other).unwrap()));
    }

    #[test]
    fn hand_hint_models_get_the_splitters_hands_live() {
        use crate::test_support::{random_model, random_piece};
        let model = Arc::new(random_model(ModelConfig {
            roll_channels: 2,
            ..ModelConfig::default()
        }));
        // Offline reference: the same splitter over the same frames and clock.
        let mut frames = random_piece(90, 7);
        let mut splitter = HandSplitter::new();
        for (i, f) in frames.iter_mut().enumerate() {
            f.left_hand = splitter.assign_frame(i as f64 / FPS, f);
        }
        assert!(frames.iter().any(|f| !f.left_hand.is_empty()));
        let options = GenerateOptions {
            smooth: false,
            ..Default::default()
        };
        let offline = generate(&model, &frames, &options);
        let unhinted: Vec<FrameInput> = frames
            .iter()
            .map(|f| FrameInput {
                left_hand: Default::default(),
                ..*f
            })
            .collect();
        for fast in [true, false] {
            let mut model = (*model).clone();
            model.net.batch_norm_per_window = !fast; // the burn fallback too
            let model = Arc::new(model);
            let reference = if fast {
                offline.clone()
            } else {
                generate(&model, &frames, &options)
            };
            let mut engine = LiveEngine::new(Generator::Model(model), false);
            assert_eq!(matches!(engine.core, Core::Fast(_)), fast);
            let mut live = Vec::new();
            for (i, f) in unhinted.iter().enumerate() {
                if let Some(out) = engine.push_live(f) {
                    assert_eq!(i - out.frames_behind, live.len());
                    live.push(out.normalized);
                }
            }
            assert!(!live.is_empty());
            assert_poses_close(
                &live,
                &reference[..live.len()],
                1e-4,
                &format!("fast {fast}: live vs offline"),
            );
        }
    }

    #[test]
    fn per_window_batch_norm_falls_back_to_burn_and_matches_offline() {
        let mut model = PianistModel::new(ModelConfig::default(), &default_device());
        model.net.batch_norm_per_window = true;
        let model = Arc::new(model);
        assert!(fast_net_for(&model).is_none());
        let frames = piece(40);
        let offline = generate(&model, &frames, &GenerateOptions::default());
        let mut engine = LiveEngine::new(Generator::Model(model), true);
        assert!(matches!(engine.core, Core::Model(_)));
        let mut live = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            if let Some(out) = engine.push_live(f) {
                assert_eq!(i - out.frames_behind, live.len());
                live.push(out.normalized);
            }
        }
        assert_eq!(live.len(), 40 - 31);
        assert_poses_close(&live, &offline[..live.len()], 1e-5, "burn live vs offline");
    }

    #[test]
    fn live_and_anticipated_steps_do_not_allocate() {
        use crate::test_support::{counting, random_piece};
        let frames = random_piece(200, 4);
        // The key roll alone, and with the hand hint (the splitter runs every frame).
        for (channels, anticipation) in [(1, false), (1, true), (2, false), (2, true)] {
            let config = ModelConfig {
                roll_channels: channels,
                ..ModelConfig::default()
            };
            let model = Arc::new(PianistModel::new(config, &default_device()));
            let mut engine = LiveEngine::new(Generator::Model(model), true);
            let mut sum = 0.0;
            let mut run = |engine: &mut LiveEngine, range: std::ops::Range<usize>| {
                for i in range {
                    let out = if anticipation {
                        let future = &frames[i + 1..(i + 32).min(frames.len())];
                        engine.push_anticipated(&frames[i], future)
                    } else {
                        engine.push_live(&frames[i])
                    };
                    sum += out.map_or(0.0, |o| o.pixels.joints[4][0]);
                }
            };
            // Warm-up: the window and smoother fill.
            run(&mut engine, 0..40);
            let before = counting::count();
            run(&mut engine, 40..120);
            engine.reset();
            engine.set_metric_mode(MetricMode::Off);
            run(&mut engine, 120..200);
            let allocations = counting::count() - before;
            assert_eq!(
                allocations, 0,
                "{channels} channels, anticipation {anticipation}"
            );
            assert!(sum.is_finite() && sum != 0.0);
        }
    }
}
