//! Where the worker's poses come from: `core`'s [`LiveEngine`] built for a mode and model, and
//! the latency of each mode, known without building an engine.

use std::sync::Arc;

use pianist_core::live::{Generator, LiveEngine};
use pianist_core::network::file::PianistModel;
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

/// What an engine was built for; a change rebuilds it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EngineChoice {
    /// Streaming mode.
    pub mode: Mode,
    /// Online smoothing.
    pub smoothing: bool,
    /// A model's postural drift (see `PianistParams::postural_drift`).
    pub postural_drift: bool,
}

/// Builds the engine for a choice; returns it with a label for the editor (the model in use,
/// or why the chosen model could not be loaded). Models are cached in `shared`, so a restart of
/// the worker or a mode change does not read the file again.
pub fn build(choice: EngineChoice, model_path: &str, shared: &Arc<Shared>) -> (LiveEngine, String) {
    let generator_and_label = match choice.mode {
        Mode::Procedural => Ok((procedural(), "procedural performer".to_owned())),
        Mode::Live | Mode::Anticipation => model(model_path.trim(), shared),
    };
    let (generator, label) = generator_and_label.unwrap_or_else(|why| (procedural(), why));
    let engine =
        LiveEngine::new(generator, choice.smoothing).with_postural_drift(choice.postural_drift);
    (engine, label)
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

#[cfg(test)]
mod tests {
    use pianist_core::input::frames::FrameInput;

    use super::*;

    #[test]
    fn each_modes_latency_is_when_its_engine_delivers_the_first_pose() {
        let shared = Shared::new();
        let frame = FrameInput::default();
        let future = [FrameInput::default(); crate::score::FUTURE_FRAMES];
        for smoothing in [false, true] {
            for mode in [Mode::Live, Mode::Anticipation, Mode::Procedural] {
                let choice = EngineChoice {
                    mode,
                    smoothing,
                    postural_drift: true,
                };
                let (mut engine, label) = build(choice, "", &shared);
                let expected_label = match mode {
                    Mode::Procedural => "procedural performer",
                    _ => "embedded default model",
                };
                assert_eq!(label, expected_label);
                let anticipation = mode == Mode::Anticipation;
                let expected = latency_frames(mode, smoothing);
                assert_eq!(engine.latency_frames(anticipation), expected, "{mode:?}");
                let mut pushed = 0;
                let first = loop {
                    pushed += 1;
                    let out = if anticipation {
                        engine.push_anticipated(&frame, &future)
                    } else {
                        engine.push_live(&frame)
                    };
                    if let Some(out) = out {
                        break out;
                    }
                    assert!(pushed < 100, "{mode:?}: no pose");
                };
                assert_eq!(
                    first.frames_behind, expected,
                    "{mode:?} smoothing {smoothing}"
                );
                assert_eq!(pushed - 1, expected, "{mode:?} smoothing {smoothing}");
            }
        }
        // Live mode waits for the window's future half and the smoother's.
        assert_eq!(latency_frames(Mode::Live, false), LIVE_FUTURE_FRAMES);
        assert_eq!(
            latency_frames(Mode::Live, true),
            LIVE_FUTURE_FRAMES + SMOOTHING_FRAMES
        );
    }

    #[test]
    fn the_drift_switch_gives_the_embedded_network_with_or_without_its_drift() {
        let shared = Shared::new();
        let poses = |postural_drift: bool| {
            let choice = EngineChoice {
                mode: Mode::Live,
                smoothing: false,
                postural_drift,
            };
            let (mut engine, _) = build(choice, "", &shared);
            let mut frame = FrameInput::default();
            (0..90)
                .filter_map(|i| {
                    frame.keys_down = Default::default();
                    frame.keys_down.insert(48 + (i / 10 % 12) as u8);
                    engine.push_live(&frame).map(|out| out.normalized)
                })
                .collect::<Vec<_>>()
        };
        let (drifting, alone) = (poses(true), poses(false));
        assert_eq!(drifting.len(), alone.len());
        assert_ne!(drifting, alone, "the embedded default drifts by default");
        // The network alone is the network: the same input, the same poses.
        assert_eq!(alone, poses(false));
    }
}
