//! State shared by the worker, the editor and the audio thread: status counters, the newest
//! skeleton for drawing, the arrangement recording and messages. The audio thread touches only
//! atomics of [`Status`] (it reads `engine_latency` and stores `wanted_latency_samples` in
//! `process()`), never a lock.
//!
//! It lives as long as the plugin instance, so a restart of the worker (hosts deactivate and
//! reactivate on latency or sample-rate changes) keeps the recording and the loaded model.

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, AtomicUsize};
use std::sync::{Arc, Mutex, MutexGuard};

use atomic_float::AtomicF32;
use crossbeam::atomic::AtomicCell;
use pianist_core::body::Pose3;
use pianist_core::skeleton::{ImagePlane, Pose};

use crate::recording::ArrangementTake;

/// Editor width in logical pixels.
pub const EDITOR_WIDTH: f64 = 980.0;
/// Editor height in logical pixels.
pub const EDITOR_HEIGHT: f64 = 640.0;

/// Frames of piano roll the editor shows: 30 before the skeleton's frame and 30 after.
pub const ROLL_FRAMES: usize = 60;
/// Index of the skeleton's own frame in [`EditorView::roll_keys`].
pub const ROLL_NOW: usize = 30;

/// What the editor draws, published by the worker after every pose.
#[derive(Clone, Copy, Debug)]
pub struct EditorView {
    /// False until the first pose arrives.
    pub valid: bool,
    /// The newest skeleton in image-plane pixels.
    pub pose_px: Pose,
    /// The canvas the pixels refer to.
    pub plane: ImagePlane,
    /// The 3-D body the skeleton is the projection of, when the generator has one (the
    /// procedural performer's); else the 3-D view lifts the skeleton.
    pub body_m: Option<Pose3>,
    /// Frame index of the pose.
    pub frame_index: i64,
    /// Host seconds of the pose's frame.
    pub host_time_s: f64,
    /// Host quarter notes of the pose's frame (`NaN` if unknown).
    pub host_beats: f64,
    /// Keys down per frame around the pose (`ROLL_NOW` = the pose's frame).
    pub roll_keys: [u128; ROLL_FRAMES],
    /// Metric row per roll frame (0 downbeat, 1 beat, 2 none; 3 = no data).
    pub roll_metric: [u8; ROLL_FRAMES],
    /// Roll frames that come from the score rather than the played stream.
    pub roll_from_score: [bool; ROLL_FRAMES],
}

impl Default for EditorView {
    fn default() -> Self {
        EditorView {
            valid: false,
            pose_px: Pose::default(),
            plane: ImagePlane::default(),
            body_m: None,
            frame_index: 0,
            host_time_s: 0.0,
            host_beats: f64::NAN,
            roll_keys: [0; ROLL_FRAMES],
            roll_metric: [3; ROLL_FRAMES],
            roll_from_score: [false; ROLL_FRAMES],
        }
    }
}

/// Counters and flags the editor's status line reads (all `Relaxed`: display only).
#[derive(Default)]
pub struct Status {
    /// The worker thread runs.
    pub worker_running: AtomicBool,
    /// Mode the worker runs in (`Mode::index`).
    pub active_mode: AtomicUsize,
    /// Latency reported to the host at the last activation, in samples.
    pub latency_samples: AtomicU32,
    /// Latency the parameters ask for, in samples (audio thread, every block): when it differs
    /// from `latency_samples` the plugin waits for the host to restart it.
    pub wanted_latency_samples: AtomicU32,
    /// The latency of the engine the worker actually built, packed by [`pack_engine_latency`]
    /// (0 = none built yet): a model that fails to load falls back to a zero-latency engine,
    /// and the audio thread then reports that instead of the mode's usual latency.
    pub engine_latency: AtomicU32,
    /// Running mean of the engine's time per frame in microseconds.
    pub inference_mean_us: AtomicF32,
    /// Longest engine time per frame since the worker started, in microseconds.
    pub inference_max_us: AtomicF32,
    /// Frame records the worker received.
    pub frames_in: AtomicU64,
    /// Poses the engine produced.
    pub poses_out: AtomicU64,
    /// Records the audio thread dropped because the queue was full (all activations).
    pub queue_dropped: AtomicU64,
    /// OSC bundles sent.
    pub osc_sent: AtomicU64,
    /// OSC sends that failed.
    pub osc_errors: AtomicU64,
    /// Frames held by the recording.
    pub recorded_frames: AtomicUsize,
    /// JSON Lines frames written.
    pub jsonl_frames: AtomicU64,
}

/// Packs an engine's latency with the mode and smoothing it was built for.
pub fn pack_engine_latency(mode_index: usize, smoothing: bool, frames: usize) -> u32 {
    (1 << 31)
        | ((mode_index as u32 & 0xFF) << 16)
        | (u32::from(smoothing) << 24)
        | (frames as u32 & 0xFFFF)
}

/// The latency in frames stored by [`pack_engine_latency`], if it was built for this mode and
/// smoothing.
pub fn unpack_engine_latency(packed: u32, mode_index: usize, smoothing: bool) -> Option<usize> {
    let valid = packed & (1 << 31) != 0;
    let same = (packed >> 16) & 0xFF == mode_index as u32 & 0xFF
        && (packed >> 24) & 1 == u32::from(smoothing);
    (valid && same).then_some((packed & 0xFFFF) as usize)
}

/// Problems and facts shown as text in the editor.
#[derive(Default, Clone, Debug)]
pub struct Messages {
    /// The model in use (or why the chosen one failed).
    pub model: String,
    /// The score in use (or why it failed).
    pub score: String,
    /// OSC socket state (empty = fine).
    pub osc_error: String,
    /// Last export result.
    pub export: String,
    /// JSON Lines stream state.
    pub jsonl: String,
}

/// Everything the worker and the editor share.
pub struct Shared {
    /// Counters.
    pub status: Status,
    /// Newest skeleton and roll for the editor.
    pub view: AtomicCell<EditorView>,
    /// The editor's window state; editor-only work is skipped while it is closed.
    pub editor_state: Arc<nice_plug_egui::EguiEditorState>,
    /// Frames kept by arrangement position.
    pub recording: Mutex<ArrangementTake>,
    /// Text for the editor.
    pub messages: Mutex<Messages>,
    /// The last model loaded, by spec, so worker restarts and mode changes reuse it.
    pub model_cache: Mutex<Option<(String, Arc<pianist_core::network::file::PianistModel>)>>,
    /// Asks the editor to repaint (set by the worker after publishing a pose).
    pub repaint: nice_plug_egui::RepaintNotifier,
}

impl Shared {
    /// Fresh shared state.
    pub fn new() -> Arc<Self> {
        Arc::new(Shared {
            status: Status::default(),
            view: AtomicCell::new(EditorView::default()),
            editor_state: nice_plug_egui::EguiEditorState::from_size(
                nice_plug::editor::dpi::LogicalSize::new(EDITOR_WIDTH, EDITOR_HEIGHT),
                1.0,
            ),
            recording: Mutex::new(ArrangementTake::default()),
            messages: Mutex::new(Messages::default()),
            model_cache: Mutex::new(None),
            repaint: nice_plug_egui::RepaintNotifier::new(),
        })
    }

    /// The recording, even if a thread panicked while holding it.
    pub fn recording(&self) -> MutexGuard<'_, ArrangementTake> {
        self.recording.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The messages, even if a thread panicked while holding them.
    pub fn messages(&self) -> MutexGuard<'_, Messages> {
        self.messages.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// True while the editor is open.
    pub fn is_editor_open(&self) -> bool {
        self.editor_state.is_open()
    }
}
