//! Parameters (automatable, stable ids) and the persisted non-parameter settings.

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, RwLock};

use nice_plug::prelude::*;

use crate::osc::DEFAULT_OSC_PREFIX;

/// Default OSC destination.
pub const DEFAULT_OSC_TARGET: &str = "127.0.0.1:9000";

/// Where the future half of the model's window comes from.
#[derive(Enum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Future frames from the live stream: the skeleton runs about 1 s behind (reported as
    /// latency).
    #[id = "live"]
    #[name = "Live"]
    Live,
    /// Future frames from the score loaded in the editor, at the host's beat position: no
    /// latency.
    #[id = "anticipation"]
    #[name = "Anticipation"]
    Anticipation,
    /// The procedural performer of `core`: no model, no latency.
    #[id = "procedural"]
    #[name = "Procedural"]
    Procedural,
}

impl Mode {
    /// Short label for the editor's status line.
    pub fn label(self) -> &'static str {
        match self {
            Mode::Live => "live",
            Mode::Anticipation => "anticipation",
            Mode::Procedural => "procedural",
        }
    }

    /// Index for atomics (`Enum::to_index`).
    pub fn index(self) -> usize {
        Enum::to_index(self)
    }
}

/// Everything the host automates and saves.
#[derive(Params)]
pub struct PianistParams {
    /// Streaming mode.
    #[id = "mode"]
    pub mode: EnumParam<Mode>,
    /// Online smoothing of the joints (adds its delay to the live latency).
    #[id = "smooth"]
    pub smoothing: BoolParam,
    /// Add the procedural performer's quick postural drift (head, wrists, shoulders) to a
    /// model trained on it, as offline generation does; off: the network alone. (The
    /// procedural mode's performer drifts as part of its motion either way.)
    #[id = "drift"]
    pub postural_drift: BoolParam,
    /// Scales the skeleton's movement around its running mean pose (1 = as predicted).
    #[id = "motion"]
    pub motion_scale: FloatParam,
    /// In live mode, report the engine's latency to the host and delay the MIDI and audio
    /// pass-through by the same amount, so delay compensation lines the skeleton up with the
    /// mix. Off: pass-through is immediate (for playing live) and the skeleton trails by 1 s.
    #[id = "pdc"]
    pub delay_compensation: BoolParam,
    /// Send OSC.
    #[id = "osc"]
    pub osc_enabled: BoolParam,
    /// Keep frames by arrangement position while the transport plays.
    #[id = "record"]
    pub record: BoolParam,

    /// Model file (`path` or `chainer:PATH`); empty = the embedded default.
    #[persist = "model-path"]
    pub model_path: Arc<RwLock<String>>,
    /// Score MIDI file for anticipation mode; empty = none.
    #[persist = "score-path"]
    pub score_path: Arc<RwLock<String>>,
    /// OSC destination `host:port`.
    #[persist = "osc-target"]
    pub osc_target: Arc<RwLock<String>>,
    /// Start of every OSC address of this instance (`/pianist`), so that several instances can
    /// share one port.
    #[persist = "osc-prefix"]
    pub osc_prefix: Arc<RwLock<String>>,
    /// Where the export writes the arrangement: motion JSON, or a 3-D rig (`.bvh`, `.glb`).
    #[persist = "export-path"]
    pub export_path: Arc<RwLock<String>>,
    /// Export automatically each time the transport stops after recording.
    #[persist = "export-on-stop"]
    pub export_on_stop: Arc<AtomicBool>,
    /// JSON Lines file written frame by frame while recording; empty = off.
    #[persist = "jsonl-path"]
    pub jsonl_path: Arc<RwLock<String>>,
}

impl Default for PianistParams {
    fn default() -> Self {
        PianistParams {
            mode: EnumParam::new("Mode", Mode::Live),
            smoothing: BoolParam::new("Smoothing", true),
            postural_drift: BoolParam::new("Postural drift", true),
            motion_scale: FloatParam::new(
                "Motion scale",
                1.0,
                FloatRange::Linear { min: 0.0, max: 3.0 },
            )
            .with_step_size(0.01)
            .with_unit(" x"),
            delay_compensation: BoolParam::new("Delay compensation", true),
            osc_enabled: BoolParam::new("OSC out", true),
            record: BoolParam::new("Record", true),
            model_path: Arc::new(RwLock::new(String::new())),
            score_path: Arc::new(RwLock::new(String::new())),
            osc_target: Arc::new(RwLock::new(DEFAULT_OSC_TARGET.to_owned())),
            osc_prefix: Arc::new(RwLock::new(DEFAULT_OSC_PREFIX.to_owned())),
            export_path: Arc::new(RwLock::new(String::new())),
            export_on_stop: Arc::new(AtomicBool::new(false)),
            jsonl_path: Arc::new(RwLock::new(String::new())),
        }
    }
}

/// Reads a persisted string; a poisoned lock still yields its value.
pub fn read_setting(lock: &RwLock<String>) -> String {
    match lock.read() {
        Ok(s) => s.clone(),
        Err(poisoned) => poisoned.into_inner().clone(),
    }
}

/// Replaces a persisted string.
pub fn write_setting(lock: &RwLock<String>, value: &str) {
    match lock.write() {
        Ok(mut s) => value.clone_into(&mut s),
        Err(poisoned) => value.clone_into(&mut poisoned.into_inner()),
    }
}
