//! The worker thread: runs the streaming engine on the frame records of the audio thread and
//! feeds the editor, OSC, the arrangement recording and the JSON Lines stream.
//!
//! Started at activation, stopped and joined at deactivation and drop. The audio thread never
//! waits for it: when it falls behind, the queue fills and the audio thread drops records.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use pianist_core::body::Pose3;
use pianist_core::input::frames::FrameInput;
use pianist_core::live::LiveEngine;
use pianist_core::skeleton::{ImagePlane, Pose, JOINT_COUNT};

use crate::bridge::FrameReceiver;
use crate::clock::FrameRecord;
use crate::latency::PoseHold;
use crate::outputs::Outputs;
use crate::params::{read_setting, Mode, PianistParams};
use crate::pose_source::EngineChoice;
use crate::score::{Score, FUTURE_FRAMES};
use crate::shared::{EditorView, Shared, ROLL_FRAMES, ROLL_NOW};

/// How long the worker sleeps when the queue is empty. Frames come every 33 ms.
const IDLE_SLEEP: Duration = Duration::from_millis(2);
/// How often settings (files, OSC target) are compared with what the worker uses.
const SETTINGS_POLL: Duration = Duration::from_millis(50);
/// Records kept for looking up the frame a delayed pose belongs to and for the editor's roll.
const HISTORY: usize = 128;
/// How long stopping may spend on records still queued, so the last frames of a take reach the
/// outputs and the recording without holding the host's deactivate for long.
const DRAIN_ON_STOP: Duration = Duration::from_millis(500);
/// Frames between two OSC status messages.
const STATUS_EVERY_FRAMES: u64 = 30;
/// Time constant of the running mean pose that motion scale works around, in frames.
const MEAN_POSE_FRAMES: f32 = 60.0;

/// Test hook (feature `test-hooks`, which only the tests enable): while the file this variable
/// names exists, the worker takes no records (so the host tests can show that a stalled worker
/// makes the audio thread drop, not block).
#[cfg(feature = "test-hooks")]
pub const STALL_ENV: &str = "SKELETON_PIANIST_TEST_STALL_FILE";

/// A running worker; stopping joins the thread.
pub struct WorkerHandle {
    /// Asks the thread to finish.
    stop: Arc<AtomicBool>,
    /// The thread.
    thread: Option<JoinHandle<()>>,
}

impl WorkerHandle {
    /// Starts the worker on `receiver`; its skeleton keeps at least `reported_latency_frames`
    /// behind the played stream, the latency the host was told at this activation.
    pub fn spawn(
        receiver: FrameReceiver,
        params: Arc<PianistParams>,
        shared: Arc<Shared>,
        sample_rate_hz: f32,
        reported_latency_frames: usize,
    ) -> std::io::Result<WorkerHandle> {
        let stop = Arc::new(AtomicBool::new(false));
        let thread_stop = stop.clone();
        let thread = std::thread::Builder::new()
            .name("skeleton-pianist-worker".into())
            .spawn(move || {
                shared.status.worker_running.store(true, Ordering::Relaxed);
                let mut worker = Worker::new(
                    receiver,
                    params,
                    shared.clone(),
                    sample_rate_hz,
                    reported_latency_frames,
                );
                worker.run(&thread_stop);
                worker.finish();
                shared.status.worker_running.store(false, Ordering::Relaxed);
            })?;
        Ok(WorkerHandle {
            stop,
            thread: Some(thread),
        })
    }

    /// Stops the thread and waits for it.
    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            thread.thread().unpark();
            if thread.join().is_err() {
                nice_plug::nice_error!("the worker thread panicked");
            }
        }
    }
}

impl Drop for WorkerHandle {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Settings the worker applied last, to notice changes from the editor or a loaded state.
#[derive(Clone, Debug, Default, PartialEq)]
struct Applied {
    model_path: String,
    score_path: String,
    osc_target: String,
    osc_prefix: String,
    osc_enabled: bool,
    jsonl_path: String,
    recording_jsonl: bool,
}

/// The worker's state.
struct Worker {
    receiver: FrameReceiver,
    params: Arc<PianistParams>,
    shared: Arc<Shared>,
    /// Samples per second, for latency.
    sample_rate_hz: f32,
    /// The engine in use and what it was built for.
    engine: Option<LiveEngine>,
    engine_choice: Option<EngineChoice>,
    /// Mode of the last frame.
    mode: Mode,
    /// Poses (with their canvas) held until they are as late as the reported latency, for an
    /// engine faster than that until the host restarts the plugin.
    hold: PoseHold<HeldPose>,
    /// Score for anticipation.
    score: Option<Arc<Score>>,
    /// Future frames buffer for anticipation (reused).
    future: [FrameInput; FUTURE_FRAMES],
    /// Recent records (ring), newest at `history_next - 1`.
    history: Box<[FrameRecord]>,
    /// Records pushed into `history` in total.
    history_count: u64,
    /// Settings in use.
    applied: Applied,
    last_settings_poll: Instant,
    /// OSC, the arrangement recording and the JSON Lines stream.
    outputs: Outputs,
    /// Running mean poses (pixels) for motion scale; `None` until the first pose after a reset.
    mean_px: Option<Pose>,
    /// The pose timeline was in playing frames (for export on stop).
    pose_playing: bool,
    /// Frames since the last OSC status message.
    frames_since_status: u64,
    /// Drops already reported in a status message.
    drops_reported: u64,
    /// Drops counted by earlier activations, so the status is cumulative.
    drops_base: u64,
}

impl Worker {
    fn new(
        receiver: FrameReceiver,
        params: Arc<PianistParams>,
        shared: Arc<Shared>,
        sample_rate_hz: f32,
        reported_latency_frames: usize,
    ) -> Self {
        let drops_base = shared.status.queue_dropped.load(Ordering::Relaxed);
        Worker {
            receiver,
            params,
            shared,
            sample_rate_hz,
            engine: None,
            engine_choice: None,
            mode: Mode::Live,
            hold: PoseHold::new(reported_latency_frames),
            score: None,
            future: [FrameInput::default(); FUTURE_FRAMES],
            history: vec![empty_record(); HISTORY].into_boxed_slice(),
            history_count: 0,
            applied: Applied::default(),
            last_settings_poll: Instant::now() - SETTINGS_POLL,
            outputs: Outputs::default(),
            mean_px: None,
            pose_playing: false,
            frames_since_status: 0,
            drops_reported: 0,
            drops_base,
        }
    }

    fn run(&mut self, stop: &AtomicBool) {
        self.poll_settings(true);
        while !stop.load(Ordering::Relaxed) {
            if self.last_settings_poll.elapsed() >= SETTINGS_POLL {
                self.poll_settings(false);
            }
            if stalled() {
                std::thread::park_timeout(IDLE_SLEEP);
                continue;
            }
            let handled =
                self.handle_queued(|handled| handled < 64 && !stop.load(Ordering::Relaxed));
            if handled == 0 {
                std::thread::park_timeout(IDLE_SLEEP);
            }
        }
    }

    /// Handles queued records while `more(handled so far)` holds, then publishes the drop count;
    /// returns how many it handled.
    fn handle_queued(&mut self, more: impl Fn(usize) -> bool) -> usize {
        let mut handled = 0;
        while more(handled) {
            let Some(record) = self.receiver.recv() else {
                break;
            };
            self.handle(&record);
            handled += 1;
        }
        self.shared
            .status
            .queue_dropped
            .store(self.drops_base + self.receiver.dropped(), Ordering::Relaxed);
        handled
    }

    /// Handles the records still queued (within `DRAIN_ON_STOP`) and flushes outputs before the
    /// thread ends.
    fn finish(&mut self) {
        let started = Instant::now();
        if !stalled() {
            self.handle_queued(|_| started.elapsed() < DRAIN_ON_STOP);
        }
        if let Some(newest) = self.history_count.checked_sub(1) {
            while let Some((behind, held)) = self.hold.pop_any(newest) {
                self.publish(behind, held);
            }
        }
        self.outputs.flush();
        self.send_status();
    }

    /// Re-reads the settings and applies what changed.
    fn poll_settings(&mut self, first: bool) {
        self.last_settings_poll = Instant::now();
        let p = &self.params;
        let now = Applied {
            model_path: read_setting(&p.model_path),
            score_path: read_setting(&p.score_path),
            osc_target: read_setting(&p.osc_target),
            osc_prefix: read_setting(&p.osc_prefix),
            osc_enabled: p.osc_enabled.value(),
            jsonl_path: read_setting(&p.jsonl_path),
            recording_jsonl: p.record.value(),
        };
        if first || now.model_path != self.applied.model_path {
            // The engine is rebuilt on the next frame with the new model.
            self.engine_choice = None;
            self.engine = None;
        }
        if first || now.score_path != self.applied.score_path {
            self.load_score(&now.score_path);
        }
        if first
            || now.osc_target != self.applied.osc_target
            || now.osc_prefix != self.applied.osc_prefix
            || now.osc_enabled != self.applied.osc_enabled
        {
            self.outputs.connect_osc(
                &now.osc_target,
                &now.osc_prefix,
                now.osc_enabled,
                &self.shared,
            );
        }
        if first
            || now.jsonl_path != self.applied.jsonl_path
            || now.recording_jsonl != self.applied.recording_jsonl
        {
            self.outputs
                .open_jsonl(&now.jsonl_path, now.recording_jsonl, &self.shared);
        }
        self.applied = now;
    }

    fn load_score(&mut self, path: &str) {
        let path = path.trim();
        let mut messages = self.shared.messages();
        if path.is_empty() {
            self.score = None;
            messages.score = "no score loaded".into();
            return;
        }
        match Score::load(Path::new(path)) {
            Ok(score) => {
                messages.score = format!("{path} ({:.0} beats)", score.length_beats);
                self.score = Some(Arc::new(score));
            }
            Err(e) => {
                self.score = None;
                messages.score = format!("score not loaded: {e}");
            }
        }
    }

    /// Builds the engine for the current mode and settings if needed.
    fn ensure_engine(&mut self, mode: Mode, smoothing: bool) {
        let choice = EngineChoice {
            mode,
            smoothing,
            postural_drift: self.params.postural_drift.value(),
        };
        if self.engine.is_some() && self.engine_choice == Some(choice) {
            return;
        }
        let (engine, label) =
            crate::pose_source::build(choice, &self.applied.model_path, &self.shared);
        self.shared.messages().model = label;
        let latency = engine.latency_frames(mode == Mode::Anticipation);
        self.shared.status.engine_latency.store(
            crate::shared::pack_engine_latency(mode.index(), smoothing, latency),
            Ordering::Relaxed,
        );
        self.engine = Some(engine);
        self.engine_choice = Some(choice);
        self.mean_px = None;
        self.shared
            .status
            .active_mode
            .store(mode.index(), Ordering::Relaxed);
    }

    fn handle(&mut self, record: &FrameRecord) {
        self.shared.status.frames_in.fetch_add(1, Ordering::Relaxed);
        let mode = self.params.mode.value();
        let smoothing = self.params.smoothing.value();
        self.ensure_engine(mode, smoothing);
        if record.is_restart() || mode != self.mode {
            if let Some(engine) = self.engine.as_mut() {
                engine.reset();
            }
            self.mean_px = None;
            // Indices start over after a jump or loop.
            self.outputs.restart(&self.shared);
        }
        let status = &self.shared.status;
        self.mode = mode;
        self.history[(self.history_count % HISTORY as u64) as usize] = *record;
        self.history_count += 1;

        let started = Instant::now();
        let engine = self.engine.as_mut().expect("built above");
        let out = match mode {
            Mode::Anticipation => {
                match &self.score {
                    Some(score) => {
                        score.future_frames(record.host_beats, record.tempo_bpm, &mut self.future)
                    }
                    None => self.future = [FrameInput::default(); FUTURE_FRAMES],
                }
                engine.push_anticipated(&record.input, &self.future)
            }
            Mode::Live | Mode::Procedural => engine.push_live(&record.input),
        };
        let elapsed_us = started.elapsed().as_secs_f32() * 1e6;
        let mean = status.inference_mean_us.load(Ordering::Relaxed);
        let mean = if mean == 0.0 {
            elapsed_us
        } else {
            mean + (elapsed_us - mean) * 0.05
        };
        status.inference_mean_us.store(mean, Ordering::Relaxed);
        if elapsed_us > status.inference_max_us.load(Ordering::Relaxed) {
            status.inference_max_us.store(elapsed_us, Ordering::Relaxed);
        }

        let newest = self.history_count - 1;
        if let Some(out) = out {
            let plane = engine.image_plane();
            if let Some(position) = newest.checked_sub(out.frames_behind as u64) {
                let held = HeldPose {
                    pose_px: out.pixels,
                    plane,
                    body_m: out.body_m,
                };
                self.hold.push(position, held);
            }
        }
        while let Some((behind, held)) = self.hold.pop_due(newest) {
            self.publish(behind, held);
        }
        self.frames_since_status += 1;
        let dropped = self.drops_base + self.receiver.dropped();
        if self.frames_since_status >= STATUS_EVERY_FRAMES || dropped > self.drops_reported {
            self.send_status();
        }
    }

    /// The record `frames_behind` frames before the newest one.
    fn record_behind(&self, frames_behind: usize) -> Option<&FrameRecord> {
        if frames_behind as u64 >= self.history_count || frames_behind >= HISTORY {
            return None;
        }
        let index = (self.history_count - 1 - frames_behind as u64) % HISTORY as u64;
        Some(&self.history[index as usize])
    }

    /// Sends a pose to every output.
    fn publish(&mut self, frames_behind: usize, held: HeldPose) {
        let Some(source) = self.record_behind(frames_behind).copied() else {
            return;
        };
        let HeldPose { plane, .. } = held;
        let pose_px = self.scale_motion(held.pose_px);
        // A pose scaled by *Motion scale* is no longer the body's projection: it is lifted.
        let body_m = held
            .body_m
            .filter(|_| self.params.motion_scale.value() == 1.0);
        let status = &self.shared.status;
        status.poses_out.fetch_add(1, Ordering::Relaxed);

        if self.shared.is_editor_open() {
            self.publish_view(frames_behind, &source, pose_px, body_m, plane);
        }

        let playing = source.is_playing();
        self.outputs.send(
            &source,
            pose_px,
            body_m,
            plane,
            playing && self.params.record.value(),
            &self.shared,
        );
        if self.pose_playing && !playing {
            self.outputs.transport_stopped(&self.params, &self.shared);
        }
        self.pose_playing = playing;
    }

    /// Applies the motion-scale parameter around a running mean pose.
    fn scale_motion(&mut self, pose: Pose) -> Pose {
        let scale = self.params.motion_scale.value();
        let mean = self.mean_px.get_or_insert(pose);
        let alpha = 1.0 / MEAN_POSE_FRAMES;
        let mut out = pose;
        for j in 0..JOINT_COUNT {
            for c in 0..2 {
                let m = &mut mean.joints[j][c];
                *m += (pose.joints[j][c] - *m) * alpha;
                out.joints[j][c] = *m + (pose.joints[j][c] - *m) * scale;
            }
        }
        out
    }

    /// Publishes the pose and the piano roll around its frame for the editor.
    fn publish_view(
        &self,
        frames_behind: usize,
        source: &FrameRecord,
        pose_px: Pose,
        body_m: Option<Pose3>,
        plane: ImagePlane,
    ) {
        let mut view = EditorView {
            valid: true,
            pose_px,
            plane,
            body_m,
            frame_index: source.frame_index,
            host_time_s: source.host_time_s,
            host_beats: source.host_beats,
            ..EditorView::default()
        };
        for slot in 0..ROLL_FRAMES {
            // Offset of the roll slot from the pose's frame; negative = past.
            let offset = slot as i64 - ROLL_NOW as i64;
            let behind = frames_behind as i64 - offset;
            if behind >= 0 {
                if let Some(r) = self.record_behind(behind as usize) {
                    view.roll_keys[slot] = r.input.keys_down.0;
                    view.roll_metric[slot] = r.input.metric.row() as u8;
                }
            } else if self.mode == Mode::Anticipation {
                let ahead = (-behind) as usize;
                if ahead <= FUTURE_FRAMES {
                    let f = &self.future[ahead - 1];
                    view.roll_keys[slot] = f.keys_down.0;
                    view.roll_metric[slot] = f.metric.row() as u8;
                    view.roll_from_score[slot] = true;
                }
            }
        }
        self.shared.view.store(view);
        self.shared.repaint.request_repaint();
    }

    /// Sends `PREFIX/status`.
    fn send_status(&mut self) {
        self.frames_since_status = 0;
        let status = &self.shared.status;
        let dropped = self.drops_base + self.receiver.dropped();
        self.drops_reported = dropped;
        status.queue_dropped.store(dropped, Ordering::Relaxed);
        self.outputs.send_status(&self.shared);
        let _ = self.sample_rate_hz;
    }
}

/// True while the stall test hook's file exists.
#[cfg(feature = "test-hooks")]
fn stalled() -> bool {
    std::env::var_os(STALL_ENV).is_some_and(|p| Path::new(&p).exists())
}

/// Without the test hooks the worker never stalls on purpose.
#[cfg(not(feature = "test-hooks"))]
fn stalled() -> bool {
    false
}

fn empty_record() -> FrameRecord {
    FrameRecord {
        input: FrameInput::default(),
        frame_index: 0,
        position_samples: 0,
        host_time_s: 0.0,
        host_beats: f64::NAN,
        tempo_bpm: f64::NAN,
        flags: 0,
    }
}

/// A pose on its way out (held for the latency): pixels, their canvas and, from the
/// procedural performer, the 3-D body it is the projection of.
#[derive(Clone, Copy, Debug)]
struct HeldPose {
    pose_px: Pose,
    plane: ImagePlane,
    body_m: Option<Pose3>,
}
