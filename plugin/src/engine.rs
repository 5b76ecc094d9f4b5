//! The one place the plugin meets `core`'s streaming engine: a small trait the worker drives,
//! its latency, and the construction of the engine for a mode.

use std::sync::Arc;

use pianist_core::input::frames::FrameInput;
use pianist_core::live::{Generator, LiveEngine};
use pianist_core::network::file::PianistModel;
use pianist_core::skeleton::{ImagePlane, Pose};
use pianist_core::synthesis::procedural::Style;

use crate::params::Mode;
use crate::shared::Shared;

/// Latency of live mode in frames without smoothing: the future half of the model's window.
pub const LIVE_FUTURE_FRAMES: usize = pianist_core::input::window::FUTURE_FRAMES;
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
    /// Frames between a played frame and its pose.
    fn latency_frames(&self, anticipation: bool) -> usize;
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
/// or why the chosen model could not be loaded). Models are cached in `shared`, so a restart of
/// the worker or a mode change does not read the file again.
pub fn build(
    choice: EngineChoice,
    model_path: &str,
    shared: &Arc<Shared>,
) -> (Box<dyn PoseEngine>, String) {
    let generator_and_label = match choice.mode {
        Mode::Procedural => Ok((procedural(), "procedural performer".to_owned())),
        Mode::Live | Mode::Anticipation => model(model_path.trim(), shared),
    };
    let (generator, label) = generator_and_label.unwrap_or_else(|why| (procedural(), why));
    (
        Box::new(LiveEngine::new(generator, choice.smoothing)),
        label,
    )
}

/// The procedural performer's generator.
fn procedural() -> Generator {
    Generator::Procedural {
        style: Style::default(),
        seed: 0,
    }
}

/// The model for a spec (empty = the embedded default), from the cache or loaded. When it
/// cannot be loaded the error says so and the procedural performer stands in.
fn model(spec: &str, shared: &Arc<Shared>) -> Result<(Generator, String), String> {
    let mut cache = shared.model_cache.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((cached_spec, model)) = cache.as_ref() {
        if cached_spec == spec {
            return Ok((Generator::Model(model.clone()), model_label(spec)));
        }
    }
    // An empty model field means the embedded default.
    let loaded = PianistModel::load_spec(if spec.is_empty() { "embedded" } else { spec })
        .map_err(|e| format!("{e}; using the procedural performer"));
    let model = Arc::new(loaded?);
    *cache = Some((spec.to_owned(), model.clone()));
    Ok((Generator::Model(model), model_label(spec)))
}

fn model_label(spec: &str) -> String {
    if spec.is_empty() {
        "embedded default model".to_owned()
    } else {
        spec.to_owned()
    }
}

impl PoseEngine for LiveEngine {
    fn push_live(&mut self, frame: &FrameInput) -> Option<PoseOut> {
        LiveEngine::push_live(self, frame).map(|out| PoseOut {
            frames_behind: out.frames_behind,
            pixels: out.pixels,
        })
    }

    fn push_anticipated(&mut self, played: &FrameInput, future: &[FrameInput]) -> Option<PoseOut> {
        LiveEngine::push_anticipated(self, played, future).map(|out| PoseOut {
            frames_behind: out.frames_behind,
            pixels: out.pixels,
        })
    }

    fn reset(&mut self) {
        LiveEngine::reset(self);
    }

    fn image_plane(&self) -> ImagePlane {
        LiveEngine::image_plane(self)
    }

    fn latency_frames(&self, anticipation: bool) -> usize {
        LiveEngine::latency_frames(self, anticipation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_matches_the_core_engine() {
        for smoothing in [false, true] {
            let engine = LiveEngine::new(procedural(), smoothing);
            assert_eq!(
                engine.latency_frames(false),
                latency_frames(Mode::Procedural, smoothing)
            );
        }
        assert_eq!(latency_frames(Mode::Live, true), 31);
        assert_eq!(latency_frames(Mode::Live, false), 29);
        assert_eq!(latency_frames(Mode::Anticipation, true), 0);
    }
}
