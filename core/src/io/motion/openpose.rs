//! OpenPose keypoint directories in: one `*_keypoints.json` file per video frame, the first 8
//! BODY_25 / COCO-18 keypoints as the skeleton's joints.

use std::borrow::Cow;
use std::fs;
use std::path::Path;

use serde_json::Value;

use super::{MotionClip, MotionError, MotionFrame};
use crate::input::time::{frame_time_s, FPS};
use crate::skeleton::{CoordFrame, Pose, JOINT_COUNT};

/// Largest span of frame numbers an OpenPose directory may cover (about 92 hours at 30 fps):
/// a stray file numbered in the billions would otherwise fill memory with missing frames.
const MAX_OPENPOSE_SPAN: i64 = 10_000_000;

/// Reads a directory of OpenPose `*_keypoints.json` files (pixel coordinates) into a clip.
///
/// Files are ordered by the frame number in their name (the last run of digits before
/// `_keypoints.json`, e.g. `video_000000000123_keypoints.json`), compared as numbers. The
/// joints are the first 8 keypoints of `people[0].pose_keypoints_2d` (`x, y, confidence` each),
/// the same joints in BODY_25 and COCO-18. MIDI frame = video frame + `frame_offset`; files
/// that land before frame 0 are skipped unread.
///
/// A joint is valid when x, y and confidence are finite numbers and the confidence is positive
/// and at least `min_confidence` ([`super::DEFAULT_MIN_CONFIDENCE`] is a good default). A frame with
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

#[cfg(test)]
mod tests {
    use super::super::tests::{message, write_text};
    use super::super::DEFAULT_MIN_CONFIDENCE;
    use super::*;
    use crate::skeleton::joint;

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
}
