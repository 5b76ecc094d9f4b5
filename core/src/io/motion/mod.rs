//! Motion data in and out: OpenPose keypoint directories in, the project's motion JSON in and
//! out, CSV and JSON Lines out.
//!
//! A [`MotionClip`] is a run of [`MotionFrame`]s, each one [`Pose`] with a per-joint validity
//! flag (OpenPose loses joints; generated motion has them all). Every file writer goes through
//! [`write_atomically`], so a failed write never leaves half a file where an old one was.
//!
//! One file per format: `json` (the motion JSON document and the number layout both JSON
//! formats share), `jsonl` (JSON Lines), `csv`, `openpose` (keypoint directories in); this
//! module holds the types, the checks every writer makes, and the choice of format.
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
//! | `coords` | `"pixels"` or `"normalized"` | Pixels on the image plane (x right, y down), or the model's normalized coordinates (the paper's per piece: mean centroid at the origin, x and y variances summing to 1; one over the corpus for a model trained on the procedural performer). |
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
//! | `body_m` | 12 `[x, y, z]` triples, optional | The seated 3-D body in metres, in the order of `body_joints` (written by `pianist generate --body3d`): `x` toward the treble, `y` up, `z` from the keys toward the player, origin on the floor under middle C's front edge. |
//!
//! A file whose frames carry `body_m` also has the top-level `body_joints`: the 12 names
//! `pelvis`, `spine`, `neck`, `nose`, `right_shoulder`, `right_elbow`, `right_wrist`,
//! `right_hand`, `left_shoulder`, `left_elbow`, `left_wrist`, `left_hand`. Both are additions
//! to version 1 (readers of version 1 that do not know them ignore them).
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
//! empty. With the 3-D body, 36 columns follow: `pelvis_x_m,pelvis_y_m,pelvis_z_m,...,
//! left_hand_z_m`.

use std::io::{self, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::io::atomic::{write_atomically, AtomicWriteError};
use serde_json::Value;

use crate::body::{Pose3, JOINT3_NAMES};
use crate::input::time::FPS;
use crate::skeleton::{CoordFrame, ImagePlane, Pose, JOINT_COUNT, JOINT_NAMES};

mod csv;
mod json;
mod jsonl;
mod openpose;

pub use json::{read_motion_json, read_motion_json_with_source};
pub use jsonl::{read_motion_jsonl, JsonLinesWriter};
pub use openpose::read_openpose_dir;

/// The `"format"` string of a motion JSON file.
pub const MOTION_FORMAT_NAME: &str = "skeleton-pianist-motion";

/// The `"version"` of the motion JSON schema this build reads and writes.
pub const MOTION_FORMAT_VERSION: u64 = 1;

/// OpenPose confidence below which a joint counts as missing.
pub const DEFAULT_MIN_CONFIDENCE: f32 = 0.05;

/// A run of skeleton frames with the coordinate frame they are expressed in.
#[derive(Clone, Debug, PartialEq)]
pub struct MotionClip {
    /// Video frames per second of `MotionFrame::index` (30 for everything this project makes).
    pub fps: f64,
    /// Whether poses are pixels or normalized coordinates.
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
    /// The seated 3-D body of the frame in metres, when the writer was asked for it
    /// (`pianist generate --body3d`): the `body_m` field of the formats.
    pub body_m: Option<Pose3>,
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
            body_m: None,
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

impl From<AtomicWriteError> for MotionError {
    fn from(e: AtomicWriteError) -> Self {
        MotionError::Write {
            path: e.path,
            source: e.source,
        }
    }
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
    Ok(write_atomically(path, |w| {
        write_motion_to(w, clip, format, None)
    })?)
}

/// Writes a clip as a motion JSON file, atomically, with optional provenance.
pub fn write_motion_json(
    path: &Path,
    clip: &MotionClip,
    source: Option<&MotionSource>,
) -> Result<(), MotionError> {
    Ok(write_atomically(path, |w| {
        write_motion_to(w, clip, MotionFormat::Json, source)
    })?)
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
        MotionFormat::Json => json::write_json_document(writer, clip, source),
        MotionFormat::Csv => csv::write_csv(writer, clip),
        MotionFormat::JsonLines => {
            let mut lines = JsonLinesWriter::new(writer, clip.coords);
            for frame in &clip.frames {
                lines.write_frame(frame)?;
            }
            lines.flush()
        }
    }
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
    if let Some(body) = &frame.body_m {
        for (name, xyz) in JOINT3_NAMES.iter().zip(&body.joints_m) {
            if !xyz.iter().all(|v| v.is_finite()) {
                return Some(format!("3-D joint {name} is at {xyz:?}; it must be finite"));
            }
        }
    }
    None
}

/// Lowest frame rate a motion file may declare, in frames per second.
pub const MIN_FPS: f64 = 1.0;
/// Highest frame rate a motion file may declare, in frames per second.
pub const MAX_FPS: f64 = 1000.0;
/// Largest frame index (either sign) a motion file may hold: a day at 30 fps.
pub const MAX_FRAME_INDEX: i64 = 30 * 86_400;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::time::frame_time_s;
    use crate::skeleton::joint;
    use std::fs;

    /// A clip with awkward numbers: times i/30 (many need 17 digits), beats, invalid joints.
    pub(super) fn sample_clip(frames: usize) -> MotionClip {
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

    pub(super) fn write_text(path: &Path, text: &str) {
        fs::write(path, text).unwrap();
    }

    pub(super) fn message(err: MotionError) -> String {
        err.to_string()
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
