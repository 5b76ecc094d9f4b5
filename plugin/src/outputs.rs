//! The worker's outputs besides the editor: OSC to a listener, the arrangement recording and
//! the JSON Lines stream, each opened, fed and closed here so the worker only hands over poses.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;

use pianist_core::body::Pose3;
use pianist_core::io::motion::{JsonLinesWriter, MotionFrame};
use pianist_core::skeleton::{CoordFrame, ImagePlane, Pose};

use crate::clock::FrameRecord;
use crate::osc::{OscFrame, OscSender};
use crate::params::{read_setting, PianistParams};
use crate::recording::{export_source, spawn_export, RecordedFrame};
use crate::shared::Shared;

/// An open JSON Lines stream.
struct JsonlStream {
    /// Where it goes.
    path: PathBuf,
    /// The writer; recreated after a jump or loop, since indices must increase within one.
    writer: JsonLinesWriter<BufWriter<File>>,
}

/// OSC, the arrangement recording and the JSON Lines stream of one worker.
#[derive(Default)]
pub struct Outputs {
    osc: Option<OscSender>,
    jsonl: Option<JsonlStream>,
    /// The stream's path and whether recording was on when it was last (re)opened.
    jsonl_setting: (String, bool),
}

impl Outputs {
    /// (Re)connects OSC to `target` with addresses under `prefix` when enabled, else closes
    /// it; errors go to the messages.
    pub fn connect_osc(&mut self, target: &str, prefix: &str, enabled: bool, shared: &Shared) {
        self.osc = None;
        let mut messages = shared.messages();
        messages.osc_error.clear();
        if enabled {
            match OscSender::connect(target.trim(), prefix.trim()) {
                Ok(sender) => self.osc = Some(sender),
                Err(e) => messages.osc_error = e.to_string(),
            }
        }
    }

    /// Opens the JSON Lines stream at `path` (appending) while recording is on, after flushing
    /// the one open; state and errors go to the messages.
    pub fn open_jsonl(&mut self, path: &str, record: bool, shared: &Shared) {
        self.jsonl_setting = (path.to_owned(), record);
        if let Some(mut old) = self.jsonl.take() {
            let _ = old.writer.flush();
        }
        let path = path.trim();
        let mut messages = shared.messages();
        messages.jsonl.clear();
        if path.is_empty() || !record {
            return;
        }
        match open_append(Path::new(path)) {
            Ok(file) => {
                self.jsonl = Some(JsonlStream {
                    path: PathBuf::from(path),
                    writer: JsonLinesWriter::new(BufWriter::new(file), CoordFrame::Pixels),
                });
                messages.jsonl = format!("streaming to {path}");
            }
            Err(e) => messages.jsonl = format!("cannot open {path}: {e}"),
        }
    }

    /// After a transport jump or loop: frame indices start over, so the open stream gets a new
    /// writer on the same file.
    pub fn restart(&mut self, shared: &Shared) {
        if self.jsonl.is_some() {
            let (path, record) = self.jsonl_setting.clone();
            self.open_jsonl(&path, record, shared);
        }
    }

    /// Sends a pose of the frame `source` to OSC and, when `record` (the transport plays and
    /// Record is on), to the arrangement recording and the JSON Lines stream. `body_m` is the
    /// 3-D body the pose is the projection of, when the generator has one (else OSC and the
    /// rig export lift the pose).
    pub fn send(
        &mut self,
        source: &FrameRecord,
        pose_px: Pose,
        body_m: Option<Pose3>,
        plane: ImagePlane,
        record: bool,
        shared: &Shared,
    ) {
        let status = &shared.status;
        if let Some(osc) = self.osc.as_mut() {
            let frame = OscFrame {
                frame_index: source.frame_index,
                host_time_s: source.host_time_s,
                host_beats: source.host_beats,
                pose_px,
                body_m,
            };
            match osc.send_frame(&frame, &plane) {
                Ok(()) => {
                    status.osc_sent.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => {
                    status.osc_errors.fetch_add(1, Ordering::Relaxed);
                    shared.messages().osc_error = e.to_string();
                }
            }
        }
        if !record {
            return;
        }
        let mut recording = shared.recording();
        recording.insert(
            source.frame_index,
            RecordedFrame {
                host_time_s: source.host_time_s,
                host_beats: source.host_beats,
                pose_px,
                body_m,
            },
            plane,
        );
        status
            .recorded_frames
            .store(recording.len(), Ordering::Relaxed);
        drop(recording);
        if let Some(stream) = self.jsonl.as_mut() {
            let mut frame = MotionFrame::new(source.frame_index, source.host_time_s, pose_px);
            frame.beat = source.host_beats.is_finite().then_some(source.host_beats);
            match stream.writer.write_frame(&frame) {
                Ok(()) => {
                    status.jsonl_frames.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => {
                    shared.messages().jsonl = format!("{}: {e}", stream.path.display());
                    if e.kind() != std::io::ErrorKind::InvalidInput {
                        self.jsonl = None;
                    }
                }
            }
        }
    }

    /// The transport stopped and the last playing frame is out: flushes the stream and, when
    /// export on stop is set, exports the recording.
    pub fn transport_stopped(&mut self, params: &PianistParams, shared: &Arc<Shared>) {
        self.flush();
        if params.export_on_stop.load(Ordering::Relaxed) {
            let path = read_setting(&params.export_path);
            spawn_export(
                shared.clone(),
                PathBuf::from(path),
                export_source(params, shared),
            );
        }
    }

    /// Flushes the JSON Lines stream.
    pub fn flush(&mut self) {
        if let Some(stream) = self.jsonl.as_mut() {
            let _ = stream.writer.flush();
        }
    }

    /// Sends `PREFIX/status` with the counters of `shared` when OSC is connected; errors go
    /// to the messages.
    pub fn send_status(&mut self, shared: &Shared) {
        let status = &shared.status;
        let dropped = status.queue_dropped.load(Ordering::Relaxed);
        let sent = status.osc_sent.load(Ordering::Relaxed);
        let latency_samples = status.latency_samples.load(Ordering::Relaxed);
        let inference_ms = status.inference_mean_us.load(Ordering::Relaxed) / 1000.0;
        if let Some(osc) = self.osc.as_mut() {
            if let Err(e) = osc.send_status(dropped, sent, latency_samples, inference_ms) {
                shared.messages().osc_error = e.to_string();
            }
        }
    }
}

fn open_append(path: &Path) -> std::io::Result<File> {
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
}
