//! The one place the plugin meets `core`'s streaming engine: a small trait the worker drives,
//! its latency, and the construction of the engine for a mode.

use std::sync::Arc;

use pianist_core::frames::FrameInput;
use pianist_core::skeleton::{ImagePlane, Pose};

use crate::params::Mode;
use crate::shared::Shared;

/// Latency of live mode in frames without smoothing: the future half of the model's window.
pub const LIVE_FUTURE_FRAMES: usize = pianist_core::window::FUTURE_FRAMES;
/// Frames the online smoother adds.
pub const SMOOTHING_FRAMES: usize = pianist_core::smooth::DEFAULT_HALF_WIDTH;

/// Frames the skeleton runs behind the played stream in a mode (what `LiveEngine::latency_frames`
/// reports, known here without building an engine so the audio thread can report it).
pub fn latency_frames(mode: Mode, smoothing: bool) -> usize {
    match mode {
        Mode::Live => LIVE_FUTURE_FRAMES + if smoothing { SMOOTHING_FRAMES } else { 0 },
        Mode::Anticipation | Mode::Procedural => 0,
    }
}

/// One pose out of the engine.
#[derive(Clone, Copy, Debug)]
pub struct PoseOut {
    /// How many frames before the newest pushed frame this pose belongs to.
    pub frames_behind: usize,
    /// The pose in image-plane pixels.
    pub pixels: Pose,
}

/// What the worker needs from a streaming engine.
pub trait PoseEngine: Send {
    /// Pushes a played frame; the future comes from the stream itself.
    fn push_live(&mut self, frame: &FrameInput) -> Option<PoseOut>;
    /// Pushes a played frame with the score's frames after it.
    fn push_anticipated(&mut self, played: &FrameInput, future: &[FrameInput]) -> Option<PoseOut>;
    /// Forgets the window and the recurrent state.
    fn reset(&mut self);
    /// The canvas of the pixel poses.
    fn image_plane(&self) -> ImagePlane;
}

/// What an engine was built for; a change rebuilds it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EngineChoice {
    /// Streaming mode.
    pub mode: Mode,
    /// Online smoothing.
    pub smoothing: bool,
}

/// Builds the engine for a choice; returns it with a label for the editor (the model in use,
/// or why the chosen model could not be loaded).
pub fn build(
    choice: EngineChoice,
    model_path: &str,
    shared: &Arc<Shared>,
) -> (Box<dyn PoseEngine>, String) {
    let _ = (model_path, shared);
    // TODO: switch to `pianist_core::engine::LiveEngine` once core provides it.
    let label = match choice.mode {
        Mode::Procedural => "procedural performer".to_owned(),
        _ => "placeholder engine (core engine not yet available)".to_owned(),
    };
    (
        Box::new(PlaceholderEngine::new(latency_frames(
            choice.mode,
            choice.smoothing,
        ))),
        label,
    )
}

/// Rest pose on the default canvas, in pixels.
const REST_PX: [[f32; 2]; 8] = [
    [352.1, 181.0],
    [350.2, 240.3],
    [301.7, 245.9],
    [280.4, 310.2],
    [330.0, 352.8],
    [398.6, 236.4],
    [420.9, 305.1],
    [395.3, 350.7],
];

/// Stand-in until core's engine exists: wrists follow the held keys, with the latency of the
/// real engine so the plumbing behaves the same.
struct PlaceholderEngine {
    /// Frames of delay.
    latency: usize,
    /// Frames pushed since the reset.
    pushed: usize,
}

impl PlaceholderEngine {
    fn new(latency: usize) -> Self {
        PlaceholderEngine { latency, pushed: 0 }
    }

    fn pose(frame: &FrameInput) -> Pose {
        let mut pose = Pose { joints: REST_PX };
        let keys: Vec<u8> = frame.keys_down.iter().collect();
        if let (Some(&low), Some(&high)) = (keys.first(), keys.last()) {
            pose.joints[4][0] += (low as f32 - 48.0) * 2.0;
            pose.joints[7][0] += (high as f32 - 72.0) * 2.0;
        }
        pose
    }
}

impl PoseEngine for PlaceholderEngine {
    fn push_live(&mut self, frame: &FrameInput) -> Option<PoseOut> {
        self.pushed += 1;
        (self.pushed > self.latency).then(|| PoseOut {
            frames_behind: self.latency,
            pixels: Self::pose(frame),
        })
    }

    fn push_anticipated(&mut self, played: &FrameInput, _future: &[FrameInput]) -> Option<PoseOut> {
        Some(PoseOut {
            frames_behind: 0,
            pixels: Self::pose(played),
        })
    }

    fn reset(&mut self) {
        self.pushed = 0;
    }

    fn image_plane(&self) -> ImagePlane {
        ImagePlane::default()
    }
}
