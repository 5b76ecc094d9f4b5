//! Motion data in and out: OpenPose keypoint directories in, the project's motion JSON in and
//! out, CSV and JSON Lines out.
//!
//! A [`MotionClip`] is a run of [`MotionFrame`]s, each one [`Pose`] with a per-joint validity
//! flag (OpenPose loses joints; generated motion has them all). Every file writer goes through
//! [`write_atomically`], so a failed write never leaves half a file where an old one was.
//!
//! # The motion JSON format, version 1
//!
//! One UTF-8 JSON object that describes itself, so a file can be read without this crate:
//!
//! ```json
//! {
//!   "format": "skeleton-pianist-motion",
//!   "version": 1,
//!   "fps": 30.0,
//!   "coords": "pixels",
//!   "image_plane": {"width_px":720,"height_px":480,"center_x_px":350.89914,"center_y_px":267.10202,"scale_px":85.5141},
//!   "joints": ["nose","neck","right_shoulder","right_elbow","right_wrist","left_shoulder","left_elbow","left_wrist"],
//!   "limbs": [[1,0],[1,2],[2,3],[3,4],[1,5],[5,6],[6,7]],
//!   "source": {"midi":"pieces/etude.mid","model":"models/pianist.safetensors","generator":"pianist 0.1.0"},
//!   "frames": [
//!     {"index":0,"time_s":0.0,"beat":-0.5,"joints":[[352.1,181.0],[350.2,240.3],[301.7,245.9],[280.4,310.2],[330.0,352.8],[398.6,236.4],[420.9,305.1],[395.3,350.7]]},
//!     {"index":1,"time_s":0.03333333333333333,"beat":null,"joints":[[352.0,181.2],[350.2,240.3],[301.7,245.9],[280.4,310.2],[0.0,0.0],[398.6,236.4],[420.9,305.1],[395.3,350.7]],"valid":[true,true,true,true,false,true,true,true]}
//!   ]
//! }
//! ```
//!
//! | Field | Type | Meaning |
//! |---|---|---|
//! | `format` | string | Always `"skeleton-pianist-motion"`. |
//! | `version` | integer | Schema version, `1`. Readers reject other versions. |
//! | `fps` | number | Video frames per second (30). |
//! | `coords` | `"pixels"` or `"normalized"` | Pixels on the image plane (x right, y down), or per-piece normalized coordinates (mean centroid at the origin, x and y variances summing to 1). |
//! | `image_plane` | object, optional | Canvas and mapping from normalized to pixel coordinates: `pixel = value * scale_px + center_px`, canvas `width_px` x `height_px`. Written when known. |
//! | `joints` | 8 strings | Joint names in OpenPose order: the order of each frame's `joints`. |
//! | `limbs` | 7 `[parent, child]` pairs | Joint indices of the limbs, for drawing. Optional when reading; checked when present. |
//! | `source` | object, optional | Free-form provenance: `midi`, `model` and `generator` strings, and any other keys. |
//! | `frames` | array of frame objects | Frames in strictly increasing `index`. |
//!
//! Each frame object:
//!
//! | Field | Type | Meaning |
//! |---|---|---|
//! | `index` | integer | Video frame number; frame `index` starts at `index / fps` seconds. |
//! | `time_s` | number | Start time of the frame in seconds. |
//! | `beat` | number or `null` | Position in beats (beat 0 = the first beat, fractional between beats), `null` when unknown. |
//! | `joints` | 8 `[x, y]` pairs | Joint positions in the order of `joints`, in the frame `coords` names. |
//! | `valid` | 8 booleans, optional | `false` marks a joint as missing or not confident; its coordinates mean nothing. Written only when some joint is invalid; absent means all valid. |
//!
//! Every number is finite: JSON has no NaN or infinity, and a `null` coordinate is an error.
//! Numbers are written in their shortest form that reads back exactly, and this module reads
//! them back bit for bit. Readers ignore fields they do not know, so fields added later do not
//! need a new version.
//!
//! # JSON Lines and CSV
//!
//! JSON Lines (`.jsonl`) holds one frame object per line, as above plus `"coords"`, so a live
//! recording can be appended frame by frame ([`JsonLinesWriter`]).
//!
//! CSV (`.csv`) has the header `index,time_s,beat,nose_x,nose_y,neck_x,...,left_wrist_y` and
//! one row per frame; `beat` is empty when unknown and the coordinates of an invalid joint are
//! empty.

use std::borrow::Cow;
use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::error::Category;
use serde_json::Value;

use crate::input::midi::{frame_time_s, FPS};
use crate::skeleton::{CoordFrame, ImagePlane, Pose, JOINT_COUNT, JOINT_NAMES, LIMBS};

/// The `"format"` string of a motion JSON file.
pub const MOTION_FORMAT_NAME: &str = "skeleton-pianist-motion";

/// The `"version"` of the motion JSON schema this build reads and writes.
pub const MOTION_FORMAT_VERSION: u64 = 1;

/// OpenPose confidence below which a joint counts as missing.
pub const DEFAULT_MIN_CONFIDENCE: f32 = 0.05;

/// Largest span of frame numbers an OpenPose directory may cover (about 92 hours at 30 fps):
/// a stray file numbered in the billions would otherwise fill memory with missing frames.
const MAX_OPENPOSE_SPAN: i64 = 10_000_000;

/// A run of skeleton frames with the coordinate frame they are expressed in.
#[derive(Clone, Debug, PartialEq)]
pub struct MotionClip {
    /// Video frames per second of `MotionFrame::index` (30 for everything this project makes).
    pub fps: f64,
    /// Whether poses are pixels or per-piece normalized coordinates.
    pub coords: CoordFrame,
    /// The canvas and normalized-to-pixel mapping, when known.
    pub image_plane: Option<ImagePlane>,
    /// Frames in strictly increasing index.
    pub frames: Vec<MotionFrame>,
}

impl MotionClip {
    /// An empty clip at 30 fps.
    pub fn new(coords: CoordFrame, image_plane: Option<ImagePlane>) -> Self {
        MotionClip {
            fps: FPS,
            coords,
            image_plane,
            frames: Vec::new(),
        }
    }

    /// The poses of all frames, in order.
    pub fn poses(&self) -> Vec<Pose> {
        self.frames.iter().map(|f| f.pose).collect()
    }

    /// The validity flags of all frames, in order (the mask `Normalization::fit` takes).
    pub fn valid_masks(&self) -> Vec<[bool; JOINT_COUNT]> {
        self.frames.iter().map(|f| f.valid).collect()
    }
}

/// One video frame of motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionFrame {
    /// Video frame number, aligned to the MIDI file (frame 0 starts at time 0).
    pub index: i64,
    /// Start time of the frame in seconds.
    pub time_s: f64,
    /// Position in beats (beat 0 = the first beat), when the metric structure is known.
    pub beat: Option<f64>,
    /// Joint positions; an invalid joint's coordinates mean nothing.
    pub pose: Pose,
    /// Per joint: present and confident. All true unless the motion came from a detector.
    pub valid: [bool; JOINT_COUNT],
}

impl Default for MotionFrame {
    fn default() -> Self {
        MotionFrame::new(0, 0.0, Pose::default())
    }
}

impl MotionFrame {
    /// A frame with every joint valid and no beat position.
    pub fn new(index: i64, time_s: f64, pose: Pose) -> Self {
        MotionFrame {
            index,
            time_s,
            beat: None,
            pose,
            valid: [true; JOINT_COUNT],
        }
    }

    /// A frame with no joint known (a gap in a detector's output).
    pub fn missing(index: i64, time_s: f64) -> Self {
        MotionFrame {
            valid: [false; JOINT_COUNT],
            ..MotionFrame::new(index, time_s, Pose::default())
        }
    }

    /// True when every joint is valid.
    pub fn all_valid(&self) -> bool {
        self.valid.iter().all(|&v| v)
    }
}

/// Free-form provenance stored as `"source"` in a motion JSON file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MotionSource {
    /// The MIDI file the motion was made from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub midi: Option<String>,
    /// The model (file or name) that generated the motion.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    /// The program that wrote the file, e.g. `pianist 0.1.0`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub generator: Option<String>,
    /// Any other keys, kept as they were read.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, Value>,
}

/// A motion file format, chosen by file extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MotionFormat {
    /// The self-describing motion JSON document (`.json`).
    Json,
    /// One row per frame (`.csv`).
    Csv,
    /// One JSON object per frame and line (`.jsonl`).
    JsonLines,
}

impl MotionFormat {
    /// The format a file name asks for: `.json`, `.csv` or `.jsonl` (any letter case).
    pub fn from_path(path: &Path) -> Result<Self, MotionError> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        match ext.to_ascii_lowercase().as_str() {
            "json" => Ok(MotionFormat::Json),
            "csv" => Ok(MotionFormat::Csv),
            "jsonl" => Ok(MotionFormat::JsonLines),
            _ => Err(MotionError::UnknownFormat {
                path: path.to_owned(),
            }),
        }
    }

    /// The file extension of the format, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            MotionFormat::Json => "json",
            MotionFormat::Csv => "csv",
            MotionFormat::JsonLines => "jsonl",
        }
    }
}

/// Why motion data could not be read or written. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    /// A file or directory could not be read.
    #[error("{path}: cannot read: {source}")]
    Read {
        /// File or directory that failed.
        path: PathBuf,
        /// Underlying error.
        source: io::Error,
    },
    /// A file could not be written; any old file at `path` is unchanged.
    #[error("{path}: cannot write: {source}")]
    Write {
        /// File that was to be written.
        path: PathBuf,
        /// Underlying error (or what is wrong with the data).
        source: io::Error,
    },
    /// A file is not valid JSON.
    #[error("{path}: not valid JSON: {source}")]
    NotJson {
        /// File that failed.
        path: PathBuf,
        /// serde_json's description, with line and column.
        source: serde_json::Error,
    },
    /// A file is JSON but not valid motion data.
    #[error("{path}: {reason}")]
    Invalid {
        /// File (or directory) that failed.
        path: PathBuf,
        /// What is wrong, on one line.
        reason: String,
    },
    /// A directory holds no OpenPose keypoint files.
    #[error("{dir}: no OpenPose *_keypoints.json files in the directory")]
    NoKeypointFiles {
        /// Directory that was searched.
        dir: PathBuf,
    },
    /// A file name's extension names no motion format.
    #[error("{path}: unknown motion format; use a .json, .csv or .jsonl file name")]
    UnknownFormat {
        /// File name that was given.
        path: PathBuf,
    },
}

// ---------------------------------------------------------------------------------------------
// Atomic writes

/// Writes a file so that it is either complete or not replaced at all.
///
/// `write` fills a temporary file in the same directory (buffered); after it succeeds, the
/// data is flushed and synced and the temporary file is renamed over `path`. If anything fails
/// the temporary file is removed and an old file at `path` keeps its content. An existing file's
/// permissions are kept; a new file gets the usual permissions for the user's umask.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> Result<(), MotionError> {
    let fail = |source: io::Error| MotionError::Write {
        path: path.to_owned(),
        source,
    };
    let Some(file_name) = path.file_name() else {
        return Err(fail(io::Error::new(
            io::ErrorKind::InvalidInput,
            "the path names no file",
        )));
    };
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        let problem = if dir.exists() {
            "is not a directory"
        } else {
            "does not exist"
        };
        return Err(fail(io::Error::new(
            io::ErrorKind::NotFound,
            format!("directory {} {problem}", dir.display()),
        )));
    }

    // A dot prefix and .tmp suffix make a file left by a crash recognizable (and hidden).
    let mut prefix = std::ffi::OsString::from(".");
    prefix.push(file_name);
    prefix.push(".");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        // tempfile creates 0600 files; a motion file should be as readable as any other.
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder.tempfile_in(dir).map_err(|e| {
        // tempfile appends the random temporary name, which only confuses the reader.
        let message = e.to_string();
        let cause = message.split(" at path ").next().unwrap_or(&message);
        fail(io::Error::new(
            e.kind(),
            format!("cannot create a file in {}: {cause}", dir.display()),
        ))
    })?;
    if let Ok(meta) = fs::metadata(path) {
        // Best effort: a failure here still leaves a correct file.
        let _ = tmp.as_file().set_permissions(meta.permissions());
    }

    {
        let mut buffered = BufWriter::with_capacity(1 << 16, tmp.as_file_mut());
        write(&mut buffered).map_err(fail)?;
        buffered.flush().map_err(fail)?;
    }
    tmp.as_file().sync_all().map_err(fail)?;
    tmp.persist(path).map_err(|e| fail(e.error))?;
    // Make the rename itself durable; not every platform or file system supports this.
    #[cfg(unix)]
    if let Ok(d) = fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Writers

/// Writes a clip to a file, atomically, in `format` or (`None`) the format of the extension.
pub fn write_motion(
    path: &Path,
    clip: &MotionClip,
    format: Option<MotionFormat>,
) -> Result<(), MotionError> {
    let format = match format {
        Some(f) => f,
        None => MotionFormat::from_path(path)?,
    };
    write_atomically(path, |w| write_motion_to(w, clip, format, None))
}

/// Writes a clip as a motion JSON file, atomically, with optional provenance.
pub fn write_motion_json(
    path: &Path,
    clip: &MotionClip,
    source: Option<&MotionSource>,
) -> Result<(), MotionError> {
    write_atomically(path, |w| {
        write_motion_to(w, clip, MotionFormat::Json, source)
    })
}

/// Writes a clip to any writer (`source` goes only into the JSON format).
///
/// The clip is checked first: `fps` positive, indices strictly increasing, times and beats
/// finite, valid joints finite (an error of kind `InvalidInput` otherwise, before any byte is
/// written). Non-finite coordinates of invalid joints are written as 0.
pub fn write_motion_to(
    writer: &mut dyn Write,
    clip: &MotionClip,
    format: MotionFormat,
    source: Option<&MotionSource>,
) -> io::Result<()> {
    if let Some(problem) = clip_problem(clip) {
        return Err(io::Error::new(io::ErrorKind::InvalidInput, problem));
    }
    match format {
        MotionFormat::Json => write_json_document(writer, clip, source),
        MotionFormat::Csv => write_csv(writer, clip),
        MotionFormat::JsonLines => {
            let mut lines = JsonLinesWriter::new(writer, clip.coords);
            for frame in &clip.frames {
                lines.write_frame(frame)?;
            }
            lines.flush()
        }
    }
}

/// Streams frames as JSON Lines, one object per `write_frame`, for recording live.
///
/// Each line is built in memory and handed to the inner writer with one `write_all`, so a
/// recording cut short loses at most its last line. Wrap a file in a `BufWriter` for speed and
/// call [`flush`](Self::flush) when done.
pub struct JsonLinesWriter<W: Write> {
    /// Where the lines go.
    inner: W,
    /// Written into every line, so each line stands alone.
    coords: CoordFrame,
    /// The line being built, kept to reuse its allocation.
    line: Vec<u8>,
    /// Index of the last frame written, to keep indices increasing.
    last_index: Option<i64>,
    /// Frames written so far.
    frames_written: u64,
}

impl<W: Write> JsonLinesWriter<W> {
    /// A writer of frames in the given coordinate frame.
    pub fn new(inner: W, coords: CoordFrame) -> Self {
        JsonLinesWriter {
            inner,
            coords,
            line: Vec::with_capacity(512),
            last_index: None,
            frames_written: 0,
        }
    }

    /// Writes one frame as one line. Fails with `InvalidInput` (writing nothing) when the index
    /// does not follow the previous one or a number cannot be stored.
    pub fn write_frame(&mut self, frame: &MotionFrame) -> io::Result<()> {
        let invalid = |m: String| io::Error::new(io::ErrorKind::InvalidInput, m);
        if let Some(last) = self.last_index {
            if frame.index <= last {
                return Err(invalid(format!(
                    "frame index {} does not follow index {last}; indices must increase",
                    frame.index
                )));
            }
        }
        if let Some(problem) = frame_problem(frame) {
            return Err(invalid(format!("frame index {}: {problem}", frame.index)));
        }
        self.line.clear();
        let record = FrameOut::new(frame, Some(self.coords));
        let mut ser =
            serde_json::Serializer::with_formatter(&mut self.line, MotionFormatter::compact());
        record.serialize(&mut ser).map_err(io::Error::other)?;
        self.line.push(b'\n');
        self.inner.write_all(&self.line)?;
        self.last_index = Some(frame.index);
        self.frames_written += 1;
        Ok(())
    }

    /// Flushes the inner writer.
    pub fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }

    /// Frames written so far.
    pub fn frames_written(&self) -> u64 {
        self.frames_written
    }

    /// The inner writer.
    pub fn get_ref(&self) -> &W {
        &self.inner
    }

    /// The inner writer, unflushed.
    pub fn into_inner(self) -> W {
        self.inner
    }
}

/// The top-level object as written.
#[derive(Serialize)]
struct DocumentOut<'a> {
    format: &'static str,
    version: u64,
    fps: f64,
    coords: CoordFrame,
    #[serde(skip_serializing_if = "Option::is_none")]
    image_plane: Option<&'a ImagePlane>,
    joints: [&'static str; JOINT_COUNT],
    limbs: [[usize; 2]; LIMBS.len()],
    #[serde(skip_serializing_if = "Option::is_none")]
    source: Option<&'a MotionSource>,
    frames: FramesOut<'a>,
}

/// Serializes frames without first copying them into output records.
struct FramesOut<'a>(&'a [MotionFrame]);

impl Serialize for FramesOut<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_seq(self.0.iter().map(|f| FrameOut::new(f, None)))
    }
}

/// One frame object as written (JSON Lines adds `coords`).
#[derive(Serialize)]
struct FrameOut {
    #[serde(skip_serializing_if = "Option::is_none")]
    coords: Option<CoordFrame>,
    index: i64,
    time_s: f64,
    beat: Option<f64>,
    joints: [[f32; 2]; JOINT_COUNT],
    #[serde(skip_serializing_if = "Option::is_none")]
    valid: Option<[bool; JOINT_COUNT]>,
}

impl FrameOut {
    fn new(frame: &MotionFrame, coords: Option<CoordFrame>) -> Self {
        let mut joints = frame.pose.joints;
        for xy in joints.iter_mut().flatten() {
            if !xy.is_finite() {
                // Only invalid joints get here (checked before writing); JSON has no NaN.
                *xy = 0.0;
            }
        }
        FrameOut {
            coords,
            index: frame.index,
            time_s: frame.time_s,
            beat: frame.beat,
            joints,
            valid: (!frame.all_valid()).then_some(frame.valid),
        }
    }
}

fn write_json_document(
    writer: &mut dyn Write,
    clip: &MotionClip,
    source: Option<&MotionSource>,
) -> io::Result<()> {
    let document = DocumentOut {
        format: MOTION_FORMAT_NAME,
        version: MOTION_FORMAT_VERSION,
        fps: clip.fps,
        coords: clip.coords,
        image_plane: clip.image_plane.as_ref(),
        joints: JOINT_NAMES,
        limbs: LIMBS.map(|(parent, child)| [parent, child]),
        source,
        frames: FramesOut(&clip.frames),
    };
    let mut ser = serde_json::Serializer::with_formatter(&mut *writer, MotionFormatter::document());
    document.serialize(&mut ser).map_err(io::Error::other)?;
    writer.write_all(b"\n")
}

fn write_csv(writer: &mut dyn Write, clip: &MotionClip) -> io::Result<()> {
    let mut header = String::from("index,time_s,beat");
    for name in JOINT_NAMES {
        header.push_str(&format!(",{name}_x,{name}_y"));
    }
    header.push('\n');
    writer.write_all(header.as_bytes())?;

    let mut row = String::with_capacity(256);
    for frame in &clip.frames {
        use std::fmt::Write as _;
        row.clear();
        // Writing to a String cannot fail.
        let _ = write!(row, "{},{}", frame.index, frame.time_s);
        row.push(',');
        if let Some(beat) = frame.beat {
            let _ = write!(row, "{beat}");
        }
        for (xy, &valid) in frame.pose.joints.iter().zip(&frame.valid) {
            if valid {
                let _ = write!(row, ",{},{}", xy[0], xy[1]);
            } else {
                row.push_str(",,");
            }
        }
        row.push('\n');
        writer.write_all(row.as_bytes())?;
    }
    Ok(())
}

/// What makes a frame unstorable, if anything.
fn frame_problem(frame: &MotionFrame) -> Option<String> {
    if !frame.time_s.is_finite() {
        return Some(format!("time_s is {}", frame.time_s));
    }
    if let Some(beat) = frame.beat.filter(|b| !b.is_finite()) {
        return Some(format!("beat is {beat}"));
    }
    for (j, (xy, &valid)) in frame.pose.joints.iter().zip(&frame.valid).enumerate() {
        if valid && !(xy[0].is_finite() && xy[1].is_finite()) {
            return Some(format!(
                "joint {} is valid but at ({}, {}); mark it invalid or give finite coordinates",
                JOINT_NAMES[j], xy[0], xy[1]
            ));
        }
    }
    None
}

/// What makes a clip unstorable, if anything.
fn clip_problem(clip: &MotionClip) -> Option<String> {
    if !(clip.fps.is_finite() && clip.fps > 0.0) {
        return Some(format!("fps is {}; it must be a positive number", clip.fps));
    }
    if let Some(problem) = clip.image_plane.as_ref().and_then(image_plane_problem) {
        return Some(problem);
    }
    let mut last = None;
    for (i, frame) in clip.frames.iter().enumerate() {
        if let Some(problem) = frame_problem(frame) {
            return Some(format!("frames[{i}] (index {}): {problem}", frame.index));
        }
        if let Some(prev) = last.filter(|&prev| frame.index <= prev) {
            return Some(format!(
                "frames[{i}] has index {} after index {prev}; indices must increase",
                frame.index
            ));
        }
        last = Some(frame.index);
    }
    None
}

fn image_plane_problem(plane: &ImagePlane) -> Option<String> {
    let finite = [plane.center_x_px, plane.center_y_px, plane.scale_px]
        .iter()
        .all(|v| v.is_finite());
    (!finite || plane.scale_px <= 0.0).then(|| {
        format!(
            "image_plane center ({}, {}) and scale {} must be finite with a positive scale",
            plane.center_x_px, plane.center_y_px, plane.scale_px
        )
    })
}

// ---------------------------------------------------------------------------------------------
// Readers of the project's formats

/// Reads a motion JSON file.
pub fn read_motion_json(path: &Path) -> Result<MotionClip, MotionError> {
    read_motion_json_with_source(path).map(|(clip, _)| clip)
}

/// Reads a motion JSON file and its `"source"` metadata.
pub fn read_motion_json_with_source(
    path: &Path,
) -> Result<(MotionClip, Option<MotionSource>), MotionError> {
    let bytes = fs::read(path).map_err(|source| MotionError::Read {
        path: path.to_owned(),
        source,
    })?;
    let invalid = |reason: String| MotionError::Invalid {
        path: path.to_owned(),
        reason,
    };
    // Format and version first, so a file of another kind or version gets that message rather
    // than a complaint about whichever field differs first.
    let header: HeaderIn = serde_json::from_slice(&bytes).map_err(|e| json_error(path, e))?;
    check_header(&header).map_err(invalid)?;
    let doc: DocumentIn = serde_json::from_slice(&bytes).map_err(|e| {
        let value: Value = serde_json::from_slice(&bytes).unwrap_or_default();
        let frames = value["frames"]
            .as_array()
            .map(Vec::as_slice)
            .unwrap_or_default();
        frames
            .iter()
            .enumerate()
            .find_map(|(i, frame)| {
                let problem = f32_overflow(frame)?;
                Some(invalid(format!(
                    "frames[{i}] (index {}): {problem}",
                    frame["index"]
                )))
            })
            .unwrap_or_else(|| json_error(path, e))
    })?;

    if !(doc.fps.is_finite() && doc.fps > 0.0) {
        return Err(invalid(format!(
            "fps is {}; it must be a positive number",
            doc.fps
        )));
    }
    if doc.joints.len() != JOINT_COUNT {
        return Err(invalid(format!(
            "\"joints\" lists {} joints ({}); expected the {JOINT_COUNT} joints {}",
            doc.joints.len(),
            doc.joints.join(", "),
            JOINT_NAMES.join(", ")
        )));
    }
    if doc.joints.iter().zip(JOINT_NAMES).any(|(a, b)| a != b) {
        return Err(invalid(format!(
            "\"joints\" are {}; expected {} in this order",
            doc.joints.join(", "),
            JOINT_NAMES.join(", ")
        )));
    }
    if let Some(limbs) = &doc.limbs {
        if !limbs.iter().map(|l| (l[0], l[1])).eq(LIMBS) {
            return Err(invalid(format!(
                "\"limbs\" are {limbs:?}; expected {:?}",
                LIMBS.map(|(p, c)| [p, c])
            )));
        }
    }
    if let Some(problem) = doc.image_plane.as_ref().and_then(image_plane_problem) {
        return Err(invalid(problem));
    }

    let mut frames = Vec::with_capacity(doc.frames.len());
    for (i, raw) in doc.frames.into_iter().enumerate() {
        let index = raw.index;
        let frame = raw
            .into_frame()
            .map_err(|p| invalid(format!("frames[{i}] (index {index}): {p}")))?;
        if let Some(prev) = frames.last().map(|f: &MotionFrame| f.index) {
            if index <= prev {
                return Err(invalid(format!(
                    "frames[{i}] has index {index} after index {prev}; frames must be in \
                     increasing index order"
                )));
            }
        }
        frames.push(frame);
    }
    let clip = MotionClip {
        fps: doc.fps,
        coords: doc.coords,
        image_plane: doc.image_plane,
        frames,
    };
    Ok((clip, doc.source))
}

/// Reads a JSON Lines motion file (as [`JsonLinesWriter`] writes it) at 30 fps.
///
/// Blank lines are skipped. A last line that is cut short (no newline, incomplete JSON), as a
/// recording that was interrupted leaves it, is ignored; any other bad line is an error.
pub fn read_motion_jsonl(path: &Path) -> Result<MotionClip, MotionError> {
    let bytes = fs::read(path).map_err(|source| MotionError::Read {
        path: path.to_owned(),
        source,
    })?;
    let invalid = |reason: String| MotionError::Invalid {
        path: path.to_owned(),
        reason,
    };
    let text = std::str::from_utf8(&bytes).map_err(|e| invalid(format!("not UTF-8 text: {e}")))?;
    let ends_with_newline = text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    let mut coords = None;
    let mut frames: Vec<MotionFrame> = Vec::new();
    for (n, line) in lines.iter().enumerate() {
        let line_no = n + 1;
        if line.trim().is_empty() {
            continue;
        }
        let raw: FrameIn = match serde_json::from_str(line) {
            Ok(raw) => raw,
            Err(e)
                if e.classify() == Category::Eof
                    && line_no == lines.len()
                    && !ends_with_newline =>
            {
                break;
            }
            Err(e) => {
                let value: Value = serde_json::from_str(line).unwrap_or_default();
                if let Some(problem) = f32_overflow(&value) {
                    return Err(invalid(format!(
                        "line {line_no} (index {}): {problem}",
                        value["index"]
                    )));
                }
                let message = e.to_string();
                let suffix = format!(" at line {} column {}", e.line(), e.column());
                let what = if e.is_data() {
                    "unexpected content"
                } else {
                    "not valid JSON"
                };
                return Err(invalid(format!(
                    "line {line_no}, column {}: {what}: {}",
                    e.column(),
                    message.strip_suffix(&suffix).unwrap_or(&message)
                )));
            }
        };
        let line_coords = raw
            .coords
            .ok_or_else(|| invalid(format!("line {line_no}: no \"coords\" field")))?;
        match coords {
            None => coords = Some(line_coords),
            Some(c) if c != line_coords => {
                return Err(invalid(format!(
                    "line {line_no}: coords {line_coords:?} differ from {c:?} of the lines before"
                )))
            }
            Some(_) => {}
        }
        let index = raw.index;
        let frame = raw
            .into_frame()
            .map_err(|p| invalid(format!("line {line_no} (index {index}): {p}")))?;
        if let Some(prev) = frames.last().map(|f| f.index).filter(|&prev| index <= prev) {
            return Err(invalid(format!(
                "line {line_no} has index {index} after index {prev}; frames must be in \
                 increasing index order"
            )));
        }
        frames.push(frame);
    }
    let Some(coords) = coords else {
        return Err(invalid("the file holds no frames".into()));
    };
    Ok(MotionClip {
        fps: FPS,
        coords,
        image_plane: None,
        frames,
    })
}

/// The two fields read before anything else.
#[derive(Deserialize)]
#[serde(expecting = "a skeleton-pianist-motion JSON object")]
struct HeaderIn {
    #[serde(default)]
    format: Option<Value>,
    #[serde(default)]
    version: Option<Value>,
}

fn check_header(header: &HeaderIn) -> Result<(), String> {
    match &header.format {
        Some(Value::String(s)) if s == MOTION_FORMAT_NAME => {}
        Some(other) => {
            return Err(format!(
                "\"format\" is {other}, expected \"{MOTION_FORMAT_NAME}\"; not a motion file"
            ))
        }
        None => {
            return Err(format!(
                "no \"format\": \"{MOTION_FORMAT_NAME}\" field; not a motion file"
            ))
        }
    }
    match &header.version {
        Some(Value::Number(n)) if n.as_u64() == Some(MOTION_FORMAT_VERSION) => Ok(()),
        Some(other) => Err(format!(
            "motion format version {other} is not supported; this build reads version \
             {MOTION_FORMAT_VERSION}"
        )),
        None => Err("no \"version\" field".into()),
    }
}

/// The top-level object as read (format and version were checked by [`HeaderIn`]).
#[derive(Deserialize)]
#[serde(expecting = "a skeleton-pianist-motion JSON object")]
struct DocumentIn {
    fps: f64,
    coords: CoordFrame,
    #[serde(default)]
    image_plane: Option<ImagePlane>,
    joints: Vec<String>,
    #[serde(default)]
    limbs: Option<Vec<[usize; 2]>>,
    #[serde(default)]
    source: Option<MotionSource>,
    frames: Vec<FrameIn>,
}

/// One frame object as read; nullable numbers so a `null` gets a clear message.
#[derive(Deserialize)]
#[serde(expecting = "a frame object")]
struct FrameIn {
    index: i64,
    #[serde(default)]
    time_s: Option<f64>,
    #[serde(default)]
    beat: Option<f64>,
    /// Read straight to f32, exactly (serde_json's `float_roundtrip`); through f64 would round
    /// twice.
    joints: Vec<[Option<f32>; 2]>,
    #[serde(default)]
    valid: Option<Vec<bool>>,
    /// Only in JSON Lines.
    #[serde(default)]
    coords: Option<CoordFrame>,
}

impl FrameIn {
    /// The frame, checked.
    fn into_frame(self) -> Result<MotionFrame, String> {
        let time_s = self
            .time_s
            .ok_or("\"time_s\" is missing or null; it must be a finite number")?;
        if self.joints.len() != JOINT_COUNT {
            return Err(format!(
                "{} joints; expected {JOINT_COUNT}",
                self.joints.len()
            ));
        }
        let mut pose = Pose::default();
        for (j, (out, raw)) in pose.joints.iter_mut().zip(&self.joints).enumerate() {
            for (axis, (slot, value)) in out.iter_mut().zip(raw).enumerate() {
                let name = || format!("joint {} {}", JOINT_NAMES[j], ["x", "y"][axis]);
                *slot = value
                    .ok_or_else(|| format!("{} is null; it must be a finite number", name()))?;
            }
        }
        let valid = match self.valid {
            None => [true; JOINT_COUNT],
            Some(v) => v.as_slice().try_into().map_err(|_| {
                format!("\"valid\" has {} entries; expected {JOINT_COUNT}", v.len())
            })?,
        };
        Ok(MotionFrame {
            index: self.index,
            time_s,
            beat: self.beat,
            pose,
            valid,
        })
    }
}

/// Names a coordinate of `frame` too large for f32, which serde refuses with only "number out
/// of range"; `frame` is the frame object read again, with f64 numbers.
fn f32_overflow(frame: &Value) -> Option<String> {
    let joints = frame.get("joints")?.as_array()?;
    joints.iter().zip(JOINT_NAMES).find_map(|(xy, name)| {
        let xy = xy.as_array()?;
        xy.iter().zip(["x", "y"]).find_map(|(v, axis)| {
            let v = v.as_f64().filter(|v| (*v as f32).is_infinite())?;
            Some(format!(
                "joint {name} {axis} = {v} does not fit a 32-bit float"
            ))
        })
    })
}

/// A JSON error as the user should see it: syntax errors are "not valid JSON", structure errors
/// describe the content.
fn json_error(path: &Path, e: serde_json::Error) -> MotionError {
    match e.classify() {
        Category::Data => MotionError::Invalid {
            path: path.to_owned(),
            reason: format!("not a valid motion file: {e}"),
        },
        _ => MotionError::NotJson {
            path: path.to_owned(),
            source: e,
        },
    }
}

// ---------------------------------------------------------------------------------------------
// OpenPose

/// Reads a directory of OpenPose `*_keypoints.json` files (pixel coordinates) into a clip.
///
/// Files are ordered by the frame number in their name (the last run of digits before
/// `_keypoints.json`, e.g. `video_000000000123_keypoints.json`), compared as numbers. The
/// joints are the first 8 keypoints of `people[0].pose_keypoints_2d` (`x, y, confidence` each),
/// the same joints in BODY_25 and COCO-18. MIDI frame = video frame + `frame_offset`; files
/// that land before frame 0 are skipped unread.
///
/// A joint is valid when x, y and confidence are finite numbers and the confidence is positive
/// and at least `min_confidence` ([`DEFAULT_MIN_CONFIDENCE`] is a good default). A frame with
/// no people or a short keypoint list gives invalid joints, not an error; so do the `NaN` and
/// `Infinity` that some writers put in JSON. Frame numbers missing between the first and the
/// last file become frames with every joint invalid, so indices are contiguous from the first
/// file's MIDI frame. Coordinates of invalid joints are kept when finite (OpenPose writes 0).
///
/// Errors: a directory without keypoint files, a file that is not JSON (with line and column),
/// a file name without a frame number, two files with one frame number, or every file falling
/// before MIDI frame 0.
pub fn read_openpose_dir(
    dir: &Path,
    frame_offset: i64,
    min_confidence: f32,
) -> Result<MotionClip, MotionError> {
    let read_error = |path: &Path| {
        let path = path.to_owned();
        move |source| MotionError::Read { path, source }
    };
    let invalid = |path: &Path, reason: String| MotionError::Invalid {
        path: path.to_owned(),
        reason,
    };

    let mut files = Vec::new();
    for entry in fs::read_dir(dir).map_err(read_error(dir))? {
        let path = entry.map_err(read_error(dir))?.path();
        let Some(stem) = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix("_keypoints.json"))
        else {
            continue;
        };
        if path.is_dir() {
            continue;
        }
        let number = frame_number_in(stem).ok_or_else(|| {
            invalid(
                &path,
                "no frame number in the file name (expected a name like \
                 video_000000000123_keypoints.json)"
                    .into(),
            )
        })?;
        files.push((number, path));
    }
    if files.is_empty() {
        return Err(MotionError::NoKeypointFiles {
            dir: dir.to_owned(),
        });
    }
    files.sort();
    for pair in files.windows(2) {
        if pair[0].0 == pair[1].0 {
            return Err(invalid(
                &pair[1].1,
                format!(
                    "frame number {} is also in {}; one video per directory",
                    pair[0].0,
                    pair[0].1.display()
                ),
            ));
        }
    }

    let mut poses = Vec::with_capacity(files.len());
    for (number, path) in &files {
        let Some(midi_frame) = number.checked_add(frame_offset) else {
            return Err(invalid(
                path,
                format!("frame {number} with offset {frame_offset} is out of range"),
            ));
        };
        if midi_frame < 0 {
            continue;
        }
        let bytes = fs::read(path).map_err(read_error(path))?;
        let value: Value =
            serde_json::from_slice(&quote_non_finite_tokens(&bytes)).map_err(|source| {
                MotionError::NotJson {
                    path: path.clone(),
                    source,
                }
            })?;
        let (pose, valid) = openpose_joints(&value, min_confidence);
        poses.push((midi_frame, pose, valid));
    }
    let (Some(first), Some(last)) = (poses.first(), poses.last()) else {
        return Err(invalid(
            dir,
            format!(
                "all {} keypoint files fall before MIDI frame 0 with frame offset {frame_offset}",
                files.len()
            ),
        ));
    };
    let (first, last) = (first.0, last.0);
    if last - first >= MAX_OPENPOSE_SPAN {
        return Err(invalid(
            dir,
            format!(
                "frame numbers run from {} to {}, more than {MAX_OPENPOSE_SPAN} frames; \
                 is a stray file in the directory?",
                first - frame_offset,
                last - frame_offset
            ),
        ));
    }
    let mut frames: Vec<MotionFrame> = (first..=last)
        .map(|index| MotionFrame::missing(index, frame_time_s(index)))
        .collect();
    for (index, pose, valid) in poses {
        let frame = &mut frames[(index - first) as usize];
        frame.pose = pose;
        frame.valid = valid;
    }
    Ok(MotionClip {
        fps: FPS,
        coords: CoordFrame::Pixels,
        image_plane: None,
        frames,
    })
}

/// The frame number of an OpenPose file stem: its last run of ASCII digits.
fn frame_number_in(stem: &str) -> Option<i64> {
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let start = stem[..end]
        .rfind(|c: char| !c.is_ascii_digit())
        .map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

/// Our 8 joints from one parsed keypoint file; anything missing or malformed is invalid.
fn openpose_joints(value: &Value, min_confidence: f32) -> (Pose, [bool; JOINT_COUNT]) {
    let mut pose = Pose::default();
    let mut valid = [false; JOINT_COUNT];
    let Some(keypoints) = value
        .get("people")
        .and_then(Value::as_array)
        .and_then(|people| people.first())
        .and_then(|person| person.get("pose_keypoints_2d"))
        .and_then(Value::as_array)
    else {
        return (pose, valid);
    };
    for (j, (xy, ok)) in pose.joints.iter_mut().zip(valid.iter_mut()).enumerate() {
        let get = |k: usize| {
            keypoints
                .get(3 * j + k)
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN)
        };
        let (x, y, confidence) = (get(0) as f32, get(1) as f32, get(2) as f32);
        let finite = x.is_finite() && y.is_finite();
        if finite {
            *xy = [x, y];
        }
        // Compared in f32, so a confidence written as 0.05 passes a threshold of 0.05.
        *ok = finite && confidence.is_finite() && confidence > 0.0 && confidence >= min_confidence;
    }
    (pose, valid)
}

/// Python's `json` and some C++ writers put `NaN`, `Infinity` or `nan` into JSON, which has
/// neither. Each such bare token outside strings becomes a string of the same length (so serde's
/// line and column numbers still point into the original text), which reads as a missing value.
fn quote_non_finite_tokens(bytes: &[u8]) -> Cow<'_, [u8]> {
    const TOKENS: [&[u8]; 6] = [b"Infinity", b"infinity", b"Inf", b"inf", b"NaN", b"nan"];
    let is_word = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
    let mut out: Option<Vec<u8>> = None;
    let (mut in_string, mut escaped) = (false, false);
    let mut i = 0;
    while i < bytes.len() {
        let b = bytes[i];
        if in_string {
            if escaped {
                escaped = false;
            } else if b == b'\\' {
                escaped = true;
            } else if b == b'"' {
                in_string = false;
            }
            i += 1;
            continue;
        }
        if b == b'"' {
            in_string = true;
            i += 1;
            continue;
        }
        let word_start = if b == b'-' || b == b'+' { i + 1 } else { i };
        let at_boundary = i == 0 || !is_word(bytes[i - 1]);
        let token = TOKENS.iter().find(|t| {
            bytes[word_start..].starts_with(t)
                && bytes.get(word_start + t.len()).is_none_or(|&c| !is_word(c))
        });
        if let (true, Some(token)) = (at_boundary, token) {
            let end = word_start + token.len();
            let out = out.get_or_insert_with(|| bytes.to_vec());
            out[i] = b'"';
            out[i + 1..end - 1].fill(b'_');
            out[end - 1] = b'"';
            i = end;
            continue;
        }
        i += 1;
    }
    out.map_or(Cow::Borrowed(bytes), Cow::Owned)
}

// ---------------------------------------------------------------------------------------------
// Layout

/// The layout of motion JSON: compact, except that the document form puts each top-level field
/// and each frame on its own line.
struct MotionFormatter {
    /// Document layout (true) or one compact line (false).
    document: bool,
    /// Open containers, outermost first.
    stack: Vec<Nest>,
}

#[derive(Clone, Copy)]
enum Nest {
    Object,
    /// An array, and whether its elements were put on lines of their own.
    Array {
        broken: bool,
    },
}

impl MotionFormatter {
    fn document() -> Self {
        MotionFormatter {
            document: true,
            stack: Vec::with_capacity(4),
        }
    }

    fn compact() -> Self {
        MotionFormatter {
            document: false,
            stack: Vec::with_capacity(4),
        }
    }

    /// True inside the top-level object, where keys go on their own lines.
    fn at_top(&self) -> bool {
        self.document && self.stack.len() == 1
    }
}

impl serde_json::ser::Formatter for MotionFormatter {
    fn begin_array<W: ?Sized + Write>(&mut self, writer: &mut W) -> io::Result<()> {
        self.stack.push(Nest::Array { broken: false });
        writer.write_all(b"[")
    }

    fn end_array<W: ?Sized + Write>(&mut self, writer: &mut W) -> io::Result<()> {
        match self.stack.pop() {
            Some(Nest::Array { broken: true }) => writer.write_all(b"\n  ]"),
            _ => writer.write_all(b"]"),
        }
    }

    fn begin_array_value<W: ?Sized + Write>(
        &mut self,
        writer: &mut W,
        first: bool,
    ) -> io::Result<()> {
        if first {
            Ok(())
        } else {
            writer.write_all(b",")
        }
    }

    fn begin_object<W: ?Sized + Write>(&mut self, writer: &mut W) -> io::Result<()> {
        // An object in an array that is a top-level field (a frame) starts a line.
        if self.document && self.stack.len() == 2 {
            if let Nest::Array { broken } = &mut self.stack[1] {
                *broken = true;
                writer.write_all(b"\n    ")?;
            }
        }
        self.stack.push(Nest::Object);
        writer.write_all(b"{")
    }

    fn end_object<W: ?Sized + Write>(&mut self, writer: &mut W) -> io::Result<()> {
        self.stack.pop();
        if self.document && self.stack.is_empty() {
            writer.write_all(b"\n}")
        } else {
            writer.write_all(b"}")
        }
    }

    fn begin_object_key<W: ?Sized + Write>(
        &mut self,
        writer: &mut W,
        first: bool,
    ) -> io::Result<()> {
        match (self.at_top(), first) {
            (true, true) => writer.write_all(b"\n  "),
            (true, false) => writer.write_all(b",\n  "),
            (false, true) => Ok(()),
            (false, false) => writer.write_all(b","),
        }
    }

    fn begin_object_value<W: ?Sized + Write>(&mut self, writer: &mut W) -> io::Result<()> {
        writer.write_all(if self.at_top() { b": " } else { b":" })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::joint;

    /// A clip with awkward numbers: times i/30 (many need 17 digits), beats, invalid joints.
    fn sample_clip(frames: usize) -> MotionClip {
        let mut clip = MotionClip::new(CoordFrame::Pixels, Some(ImagePlane::default()));
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        for i in 0..frames {
            let mut pose = Pose::default();
            for v in pose.joints.iter_mut().flatten() {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                *v = (seed >> 40) as f32 / 16_777_216.0 * 720.0 - 10.0;
            }
            let mut frame = MotionFrame::new(i as i64, frame_time_s(i as i64), pose);
            frame.beat = (i % 4 != 3).then(|| i as f64 * 0.1 + 1.0 / 3.0);
            if i % 5 == 2 {
                frame.valid[joint::RIGHT_WRIST] = false;
            }
            clip.frames.push(frame);
        }
        clip
    }

    fn write_text(path: &Path, text: &str) {
        fs::write(path, text).unwrap();
    }

    /// An OpenPose keypoint file with one person: joint j at (100 + j, 200 + j).
    fn openpose_json(keypoints: usize, confidence: &[f32]) -> String {
        let mut values = Vec::new();
        for j in 0..keypoints {
            let c = confidence.get(j).copied().unwrap_or(0.9);
            values.push(format!("{},{},{}", 100 + j, 200 + j, c));
        }
        format!(
            "{{\"version\":1.3,\"people\":[{{\"person_id\":[-1],\"pose_keypoints_2d\":[{}],\
             \"face_keypoints_2d\":[]}}]}}",
            values.join(",")
        )
    }

    fn keypoint_file(dir: &Path, frame: u64, text: &str) {
        write_text(&dir.join(format!("take_{frame:012}_keypoints.json")), text);
    }

    fn message(err: MotionError) -> String {
        err.to_string()
    }

    #[test]
    fn json_round_trip_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("motion.json");
        let clip = sample_clip(600);
        let source = MotionSource {
            midi: Some("pieces/étude.mid".into()),
            model: Some("models/pianist.safetensors".into()),
            generator: Some("pianist test".into()),
            extra: [("seed".to_string(), Value::from(7))].into_iter().collect(),
        };
        write_motion_json(&path, &clip, Some(&source)).unwrap();
        let (back, back_source) = read_motion_json_with_source(&path).unwrap();
        assert_eq!(back, clip);
        for (a, b) in back.frames.iter().zip(&clip.frames) {
            assert_eq!(a.time_s.to_bits(), b.time_s.to_bits());
        }
        assert_eq!(back_source, Some(source));

        let text = fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[1], "  \"format\": \"skeleton-pianist-motion\",");
        assert_eq!(lines[2], "  \"version\": 1,");
        assert!(text.contains("\"joints\": [\"nose\",\"neck\",\"right_shoulder\""));
        assert!(text.contains("\"limbs\": [[1,0],[1,2],[2,3],[3,4],[1,5],[5,6],[6,7]]"));
        // One line per frame; "valid" only where a joint is invalid.
        assert_eq!(
            lines
                .iter()
                .filter(|l| l.starts_with("    {\"index\""))
                .count(),
            600
        );
        assert_eq!(text.matches("\"valid\"").count(), 120);
        // Any JSON parser reads it.
        let value: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(value["frames"][3]["beat"], Value::Null);
        assert_eq!(value["coords"], "pixels");

        // Without image plane or source, normalized.
        let mut bare = sample_clip(3);
        bare.coords = CoordFrame::Normalized;
        bare.image_plane = None;
        write_motion(&path, &bare, None).unwrap();
        let (back, src) = read_motion_json_with_source(&path).unwrap();
        assert_eq!((back, src), (bare, None));
    }

    #[test]
    fn numbers_serde_misreads_come_back_exactly() {
        // serde_json without `float_roundtrip` reads this shortest text of 7/30 one unit high;
        // the workspace enables the feature, so serde reads it exactly.
        let seven_thirtieths: f64 = 7.0 / 30.0;
        let serde_reading: f64 = serde_json::from_str("0.23333333333333334").unwrap();
        assert_eq!(serde_reading.to_bits(), seven_thirtieths.to_bits());

        let dir = tempfile::tempdir().unwrap();
        let mut clip = sample_clip(2000);
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        for frame in &mut clip.frames {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let unit = (seed >> 11) as f64 / (1u64 << 53) as f64;
            frame.time_s += unit * 1e-3;
            frame.beat = Some(unit * 2e4 - 1e4);
            frame.pose.joints[0] = [unit as f32 * 1e-6, (unit * 4e9) as f32];
        }
        // The shortest text of this f32, read as f64 and then rounded to f32, is one unit off.
        clip.frames[1].pose.joints[1] = [7.038_531e-26, -7.038_531e-26];
        assert_ne!("7.038531e-26".parse::<f64>().unwrap() as f32, 7.038_531e-26);
        for ext in ["json", "jsonl"] {
            let path = dir.path().join(format!("exact.{ext}"));
            write_motion(&path, &clip, None).unwrap();
            let back = match ext {
                "json" => read_motion_json(&path).unwrap(),
                _ => read_motion_jsonl(&path).unwrap(),
            };
            for (a, b) in back.frames.iter().zip(&clip.frames) {
                assert_eq!(a.time_s.to_bits(), b.time_s.to_bits());
                assert_eq!(a.beat.map(f64::to_bits), b.beat.map(f64::to_bits));
                assert_eq!(a.pose, b.pose);
            }
        }

        // Foreign text (as Python writes it) is read exactly too.
        let path = dir.path().join("python.jsonl");
        let zeros = ["[0, 0]"; 8].join(", ");
        write_text(
            &path,
            &format!(
                "{{\"coords\": \"pixels\", \"index\": 7, \"time_s\": 0.23333333333333334, \
                 \"beat\": 1, \"joints\": [{zeros}]}}\n"
            ),
        );
        let back = read_motion_jsonl(&path).unwrap();
        assert_eq!(back.frames[0].time_s.to_bits(), seven_thirtieths.to_bits());
        assert_eq!(back.frames[0].beat, Some(1.0));
    }

    #[test]
    fn csv_has_header_and_one_row_per_frame() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("motion.csv");
        let clip = sample_clip(10);
        write_motion(&path, &clip, None).unwrap();
        let text = fs::read_to_string(&path).unwrap();
        let rows: Vec<&str> = text.lines().collect();
        assert_eq!(
            rows[0],
            "index,time_s,beat,nose_x,nose_y,neck_x,neck_y,right_shoulder_x,right_shoulder_y,\
             right_elbow_x,right_elbow_y,right_wrist_x,right_wrist_y,left_shoulder_x,\
             left_shoulder_y,left_elbow_x,left_elbow_y,left_wrist_x,left_wrist_y"
        );
        assert_eq!(rows.len(), 11);
        for (row, frame) in rows[1..].iter().zip(&clip.frames) {
            let cells: Vec<&str> = row.split(',').collect();
            assert_eq!(cells.len(), 19);
            assert_eq!(cells[0].parse::<i64>().unwrap(), frame.index);
            assert_eq!(cells[1].parse::<f64>().unwrap(), frame.time_s);
            assert_eq!(cells[2].parse::<f64>().ok(), frame.beat);
            assert_eq!(cells[3].parse::<f32>().unwrap(), frame.pose.joints[0][0]);
            let wrist = &cells[3 + 2 * joint::RIGHT_WRIST..5 + 2 * joint::RIGHT_WRIST];
            assert_eq!(
                wrist.iter().all(|c| c.is_empty()),
                !frame.valid[joint::RIGHT_WRIST]
            );
        }
        assert_eq!(rows[4].split(',').nth(2), Some(""), "frame 3 has no beat");
    }

    #[test]
    fn jsonl_has_one_parseable_line_per_frame() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("motion.jsonl");
        let mut clip = sample_clip(25);
        clip.image_plane = None;
        write_motion(&path, &clip, None).unwrap();
        let text = fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), 25);
        for (line, frame) in text.lines().zip(&clip.frames) {
            let value: Value = serde_json::from_str(line).unwrap();
            assert_eq!(value["coords"], "pixels");
            assert_eq!(value["index"], frame.index);
            assert_eq!(value["joints"].as_array().unwrap().len(), 8);
            assert_eq!(value.get("valid").is_some(), !frame.all_valid());
        }
        assert_eq!(read_motion_jsonl(&path).unwrap(), clip);

        // A recording cut mid-line still reads; a bad line in the middle does not.
        let cut = &text[..text.len() - 40];
        write_text(&path, cut);
        assert_eq!(read_motion_jsonl(&path).unwrap().frames.len(), 24);
        let broken = text.replacen("{\"coords\"", "{coords", 2);
        write_text(&path, &broken);
        let err = message(read_motion_jsonl(&path).unwrap_err());
        assert!(
            err.contains("motion.jsonl") && err.contains("line 1, column 2"),
            "{err}"
        );
        // A coordinate too large for f32 is named.
        let at = text.find("\"joints\":[[").unwrap() + "\"joints\":[[".len();
        let comma = text[at..].find(',').unwrap() + at;
        write_text(&path, &format!("{}1e39{}", &text[..at], &text[comma..]));
        let err = message(read_motion_jsonl(&path).unwrap_err());
        assert!(
            err.contains("line 1 (index 0): joint nose x = 1000000000000000000000000000000000000000 does not fit a 32-bit float"),
            "{err}"
        );
    }

    #[test]
    fn json_lines_writer_streams_frames() {
        let clip = sample_clip(4);
        let mut writer = JsonLinesWriter::new(Vec::new(), CoordFrame::Normalized);
        for frame in &clip.frames {
            writer.write_frame(frame).unwrap();
        }
        writer.flush().unwrap();
        assert_eq!(writer.frames_written(), 4);
        let err = writer.write_frame(&clip.frames[1]).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        let mut nan = MotionFrame::new(10, 0.5, Pose::default());
        nan.pose.joints[0][1] = f32::NAN;
        assert!(writer.write_frame(&nan).is_err());
        nan.valid[0] = false;
        writer.write_frame(&nan).unwrap();
        let text = String::from_utf8(writer.into_inner()).unwrap();
        assert_eq!(text.lines().count(), 5);
        assert!(text
            .lines()
            .all(|l| l.starts_with("{\"coords\":\"normalized\",\"index\":")));
        assert!(text
            .lines()
            .last()
            .unwrap()
            .contains("\"joints\":[[0.0,0.0],"));
    }

    #[test]
    fn writers_refuse_unstorable_clips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.json");
        let mut clip = sample_clip(3);
        clip.frames[1].pose.joints[joint::NOSE][0] = f32::INFINITY;
        let err = message(write_motion(&path, &clip, None).unwrap_err());
        assert!(
            err.contains("bad.json: cannot write") && err.contains("joint nose"),
            "{err}"
        );
        clip.frames[1].valid[joint::NOSE] = false;
        write_motion(&path, &clip, None).unwrap();
        let back = read_motion_json(&path).unwrap();
        assert_eq!(back.frames[1].pose.joints[joint::NOSE][0], 0.0);
        clip.frames[2].index = 1;
        let err = message(write_motion(&path, &clip, Some(MotionFormat::Csv)).unwrap_err());
        assert!(err.contains("indices must increase"), "{err}");
        assert!(!fs::read_dir(dir.path())
            .unwrap()
            .any(|e| { e.unwrap().file_name().to_string_lossy().ends_with(".tmp") }));
    }

    #[test]
    fn format_follows_extension() {
        let f = |p: &str| MotionFormat::from_path(Path::new(p));
        assert_eq!(f("a/b.json").unwrap(), MotionFormat::Json);
        assert_eq!(f("B.JSON").unwrap(), MotionFormat::Json);
        assert_eq!(f("x.csv").unwrap(), MotionFormat::Csv);
        assert_eq!(f("x.jsonl").unwrap(), MotionFormat::JsonLines);
        let err = message(f("x.txt").unwrap_err());
        assert!(err.starts_with("x.txt: unknown motion format"), "{err}");
        assert!(f("noext").is_err());
        assert_eq!(MotionFormat::JsonLines.extension(), "jsonl");
    }

    #[test]
    fn openpose_body25_sorted_by_frame_number() {
        let dir = tempfile::tempdir().unwrap();
        // Unpadded numbers: lexical order would put 10 before 9.
        for n in [8, 9, 10, 11] {
            write_text(
                &dir.path().join(format!("cam_{n}_keypoints.json")),
                &openpose_json(25, &[]),
            );
        }
        write_text(&dir.path().join("notes.txt"), "not a keypoint file");
        let clip = read_openpose_dir(dir.path(), 0, DEFAULT_MIN_CONFIDENCE).unwrap();
        assert_eq!(clip.coords, CoordFrame::Pixels);
        assert_eq!(clip.fps, FPS);
        let indices: Vec<i64> = clip.frames.iter().map(|f| f.index).collect();
        assert_eq!(indices, [8, 9, 10, 11]);
        assert_eq!(clip.frames[2].time_s, frame_time_s(10));
        assert!(clip
            .frames
            .iter()
            .all(|f| f.all_valid() && f.beat.is_none()));
        assert_eq!(
            clip.frames[0].pose.joints[joint::LEFT_WRIST],
            [107.0, 207.0]
        );
    }

    #[test]
    fn openpose_coco_and_bad_frames_give_invalid_joints() {
        let dir = tempfile::tempdir().unwrap();
        keypoint_file(dir.path(), 0, &openpose_json(18, &[]));
        // No people.
        keypoint_file(dir.path(), 1, "{\"version\":1.3,\"people\":[]}");
        // Python-style NaN for the neck x, Infinity for the elbow's confidence.
        let mut nan = openpose_json(18, &[]);
        nan = nan.replacen("101,", "NaN,", 1);
        nan = nan.replacen(",0.9,104", ",Infinity,104", 1);
        keypoint_file(dir.path(), 2, &nan);
        // Low confidence on the nose, 0 on the right shoulder, too short after 4 joints.
        let mut short = openpose_json(4, &[0.01, 0.9, 0.0, 0.9]);
        short = short.replacen(",203,0.9]", ",203]", 1);
        keypoint_file(dir.path(), 3, &short);
        // Gap: frames 4 and 5 missing.
        keypoint_file(dir.path(), 6, &openpose_json(25, &[]));

        let clip = read_openpose_dir(dir.path(), 0, 0.05).unwrap();
        assert_eq!(clip.frames.len(), 7);
        let indices: Vec<i64> = clip.frames.iter().map(|f| f.index).collect();
        assert_eq!(indices, [0, 1, 2, 3, 4, 5, 6]);
        assert!(clip.frames[0].all_valid());
        assert_eq!(clip.frames[1].valid, [false; 8]);
        let nan_valid = clip.frames[2].valid;
        assert!(!nan_valid[joint::NECK] && !nan_valid[joint::RIGHT_ELBOW]);
        assert_eq!(nan_valid.iter().filter(|&&v| v).count(), 6);
        assert_eq!(
            clip.frames[3].valid,
            [false, true, false, false, false, false, false, false]
        );
        assert_eq!(clip.frames[4].valid, [false; 8]);
        assert_eq!(clip.frames[5].time_s, frame_time_s(5));
        assert!(clip.frames[6].all_valid());

        // Confidence 0 is invalid even with no threshold; low confidence then passes.
        let clip = read_openpose_dir(dir.path(), 0, 0.0).unwrap();
        assert!(clip.frames[3].valid[joint::NOSE]);
        assert!(!clip.frames[3].valid[joint::RIGHT_SHOULDER]);
    }

    #[test]
    fn openpose_frame_offset_shifts_and_drops() {
        let dir = tempfile::tempdir().unwrap();
        for n in 0..5 {
            keypoint_file(dir.path(), n, &openpose_json(25, &[]));
        }
        // A broken file that the offset drops is never read.
        keypoint_file(dir.path(), 0, "garbage");
        let later = read_openpose_dir(dir.path(), -1, 0.05).unwrap();
        assert_eq!(later.frames.len(), 4);
        assert_eq!(later.frames[0].index, 0);
        assert_eq!(later.frames[0].time_s, 0.0);

        keypoint_file(dir.path(), 0, &openpose_json(25, &[]));
        let earlier = read_openpose_dir(dir.path(), 30, 0.05).unwrap();
        assert_eq!(earlier.frames.len(), 5);
        assert_eq!(earlier.frames[0].index, 30);
        assert_eq!(earlier.frames[4].time_s, frame_time_s(34));

        let err = message(read_openpose_dir(dir.path(), -5, 0.05).unwrap_err());
        assert!(
            err.contains("all 5 keypoint files fall before MIDI frame 0"),
            "{err}"
        );
    }

    #[test]
    fn openpose_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let err = read_openpose_dir(dir.path(), 0, 0.05).unwrap_err();
        assert!(matches!(err, MotionError::NoKeypointFiles { .. }), "{err}");
        assert!(message(err).contains("no OpenPose *_keypoints.json files"));

        keypoint_file(dir.path(), 0, &openpose_json(25, &[]));
        keypoint_file(
            dir.path(),
            1,
            "{\"people\": [\n  {\"pose_keypoints_2d\": [1, 2,, 3]}]}",
        );
        let err = message(read_openpose_dir(dir.path(), 0, 0.05).unwrap_err());
        assert!(
            err.contains("take_000000000001_keypoints.json: not valid JSON")
                && err.contains("line 2 column 31"),
            "{err}"
        );

        let missing = dir.path().join("nope");
        let err = message(read_openpose_dir(&missing, 0, 0.05).unwrap_err());
        assert!(err.contains("nope: cannot read"), "{err}");

        let dup = tempfile::tempdir().unwrap();
        write_text(&dup.path().join("a_7_keypoints.json"), "{}");
        write_text(&dup.path().join("b_7_keypoints.json"), "{}");
        let err = message(read_openpose_dir(dup.path(), 0, 0.05).unwrap_err());
        assert!(err.contains("frame number 7 is also in"), "{err}");
    }

    #[test]
    fn non_finite_tokens_become_same_length_strings() {
        let text = br#"{"a":[NaN,-Infinity,nan, -nan,inf],"s":"NaN","n":null,"t":true}"#;
        let fixed = quote_non_finite_tokens(text);
        assert_eq!(fixed.len(), text.len());
        let value: Value = serde_json::from_slice(&fixed).unwrap();
        assert!(value["a"].as_array().unwrap().iter().all(|v| v.is_string()));
        assert_eq!(value["s"], "NaN");
        assert!(value["n"].is_null() && value["t"] == true);
        assert!(matches!(
            quote_non_finite_tokens(b"[1,2]"),
            Cow::Borrowed(_)
        ));
    }

    #[test]
    fn broken_motion_json_gives_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.json");
        write_motion(&path, &sample_clip(3), None).unwrap();
        let good = fs::read_to_string(&path).unwrap();
        let check = |text: &str, expected: &str| {
            write_text(&path, text);
            let err = message(read_motion_json(&path).unwrap_err());
            assert!(err.starts_with(&path.display().to_string()), "{err}");
            assert!(err.contains(expected), "expected '{expected}' in: {err}");
            assert_eq!(err.lines().count(), 1, "{err}");
        };
        check(
            &good.replace("\"version\": 1", "\"version\": 2"),
            "motion format version 2 is not supported; this build reads version 1",
        );
        check(
            &good.replace("skeleton-pianist-motion", "something-else"),
            "\"format\" is \"something-else\"",
        );
        check("{\"people\": []}", "no \"format\"");
        check(
            "\"motion\"",
            "invalid type: string \"motion\", expected a skeleton-pianist-motion",
        );
        check(&good[..good.len() / 2], "not valid JSON: EOF while parsing");
        // Seven joint names.
        check(&good.replace("\"nose\",", ""), "\"joints\" lists 7 joints");
        check(&good.replace("\"nose\"", "\"head\""), "expected nose, neck");
        // A frame with seven joints.
        let mut seven: Value = serde_json::from_str(&good).unwrap();
        seven["frames"][0]["joints"].as_array_mut().unwrap().pop();
        check(
            &seven.to_string(),
            "frames[0] (index 0): 7 joints; expected 8",
        );
        // JSON has no NaN: a null coordinate (what serde_json writes for NaN) is refused.
        let at = good.find("\"joints\":[[").unwrap() + "\"joints\":[[".len();
        let comma = good[at..].find(',').unwrap() + at;
        let nulled = format!("{}null{}", &good[..at], &good[comma..]);
        check(&nulled, "frames[0] (index 0): joint nose x is null");
        // Too large for f32.
        let huge = format!("{}1e39{}", &good[..at], &good[comma..]);
        check(&huge, "does not fit a 32-bit float");
        check(
            &format!("{}1e999{}", &good[..at], &good[comma..]),
            "number out of range",
        );
        // Out of order.
        check(
            &good.replace("{\"index\":2,", "{\"index\":0,"),
            "frames[2] has index 0 after index 1",
        );
        check(
            &good.replace("\"coords\": \"pixels\"", "\"coords\": \"meters\""),
            "unknown variant `meters`",
        );
        check(&good.replace("\"fps\": 30.0", "\"fps\": -1"), "fps is -1");
        check(
            &good.replace(
                "\"valid\":[true,true,true,true,false,true,true,true]",
                "\"valid\":[true]",
            ),
            "\"valid\" has 1 entries",
        );
        let err = message(read_motion_json(&dir.path().join("absent.json")).unwrap_err());
        assert!(err.contains("absent.json: cannot read"), "{err}");
    }

    #[test]
    fn failed_write_keeps_old_file_and_leaves_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.json");
        write_text(&path, "old content");
        let err = write_atomically(&path, |w| {
            w.write_all(&[b'x'; 200_000])?;
            Err(io::Error::other("disk on fire"))
        })
        .unwrap_err();
        assert!(matches!(err, MotionError::Write { .. }));
        assert!(message(err).contains("out.json: cannot write: disk on fire"));
        assert_eq!(fs::read_to_string(&path).unwrap(), "old content");
        let names: Vec<String> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["out.json"]);

        write_atomically(&path, |w| w.write_all(b"new content")).unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), "new content");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);

        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            fs::set_permissions(&path, fs::Permissions::from_mode(0o640)).unwrap();
            write_atomically(&path, |w| w.write_all(b"again")).unwrap();
            let mode = fs::metadata(&path).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o640, "an existing file keeps its permissions");
        }
    }

    #[test]
    fn unwritable_paths_error() {
        let dir = tempfile::tempdir().unwrap();
        let clip = sample_clip(2);
        let missing = dir.path().join("no/such/dir/out.json");
        let err = write_motion(&missing, &clip, None).unwrap_err();
        assert!(matches!(err, MotionError::Write { .. }));
        let err = message(err);
        assert!(
            err.contains("out.json: cannot write: directory") && err.contains("does not exist"),
            "{err}"
        );

        let file = dir.path().join("plain");
        write_text(&file, "");
        let err = message(write_motion(&file.join("out.csv"), &clip, None).unwrap_err());
        assert!(err.contains("is not a directory"), "{err}");

        let err = message(write_motion(dir.path(), &clip, Some(MotionFormat::Json)).unwrap_err());
        assert!(err.contains("cannot write"), "{err}");

        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let locked = dir.path().join("locked");
            fs::create_dir(&locked).unwrap();
            fs::set_permissions(&locked, fs::Permissions::from_mode(0o555)).unwrap();
            // Root ignores permissions; only check where they apply.
            if fs::File::create(locked.join("probe")).is_err() {
                let err = message(write_motion(&locked.join("out.json"), &clip, None).unwrap_err());
                assert!(err.contains("cannot create a file in"), "{err}");
            }
            fs::set_permissions(&locked, fs::Permissions::from_mode(0o755)).unwrap();
        }
    }
}
