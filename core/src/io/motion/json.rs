//! The motion JSON document (`.json`, format in [`super`]'s docs), in and out, and the layout
//! of numbers and frame objects that JSON Lines shares.

use std::fs;
use std::io::{self, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::error::Category;
use serde_json::Value;

use super::{
    image_plane_problem, MotionClip, MotionError, MotionFrame, MotionSource, MOTION_FORMAT_NAME,
    MOTION_FORMAT_VERSION,
};
use crate::body::{Pose3, JOINT3_COUNT, JOINT3_NAMES};
use crate::skeleton::{CoordFrame, ImagePlane, Pose, JOINT_COUNT, JOINT_NAMES, LIMBS};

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
    body_joints: Option<[&'static str; JOINT3_COUNT]>,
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
pub(super) struct FrameOut {
    #[serde(skip_serializing_if = "Option::is_none")]
    coords: Option<CoordFrame>,
    index: i64,
    time_s: f64,
    beat: Option<f64>,
    joints: [[f32; 2]; JOINT_COUNT],
    #[serde(skip_serializing_if = "Option::is_none")]
    valid: Option<[bool; JOINT_COUNT]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    body_m: Option<[[f32; 3]; JOINT3_COUNT]>,
}

impl FrameOut {
    pub(super) fn new(frame: &MotionFrame, coords: Option<CoordFrame>) -> Self {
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
            body_m: frame.body_m.map(|b| b.joints_m),
        }
    }
}

pub(super) fn write_json_document(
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
        body_joints: clip
            .frames
            .iter()
            .any(|f| f.body_m.is_some())
            .then_some(JOINT3_NAMES),
        source,
        frames: FramesOut(&clip.frames),
    };
    let mut ser = serde_json::Serializer::with_formatter(&mut *writer, MotionFormatter::document());
    document.serialize(&mut ser).map_err(io::Error::other)?;
    writer.write_all(b"\n")
}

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

    if !(doc.fps.is_finite() && (super::MIN_FPS..=super::MAX_FPS).contains(&doc.fps)) {
        return Err(invalid(format!(
            "fps is {}; it must be a number from {} to {}",
            doc.fps,
            super::MIN_FPS,
            super::MAX_FPS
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
    if let Some(names) = doc
        .body_joints
        .as_ref()
        .filter(|n| !n.iter().eq(JOINT3_NAMES.iter()))
    {
        return Err(invalid(format!(
            "\"body_joints\" are {}; expected {} in this order",
            names.join(", "),
            JOINT3_NAMES.join(", ")
        )));
    }

    let mut frames = Vec::with_capacity(doc.frames.len());
    for (i, raw) in doc.frames.into_iter().enumerate() {
        let previous = frames.last().map(|f: &MotionFrame| f.index);
        let frame = raw
            .into_next_frame(&format!("frames[{i}]"), previous)
            .map_err(invalid)?;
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
    body_joints: Option<Vec<String>>,
    #[serde(default)]
    source: Option<MotionSource>,
    frames: Vec<FrameIn>,
}

/// One frame object as read; nullable numbers so a `null` gets a clear message.
#[derive(Deserialize)]
#[serde(expecting = "a frame object")]
pub(super) struct FrameIn {
    pub(super) index: i64,
    #[serde(default)]
    pub(super) time_s: Option<f64>,
    #[serde(default)]
    pub(super) beat: Option<f64>,
    /// Read straight to f32, exactly (serde_json's `float_roundtrip`); through f64 would round
    /// twice.
    pub(super) joints: Vec<[Option<f32>; 2]>,
    #[serde(default)]
    pub(super) valid: Option<Vec<bool>>,
    /// Only in JSON Lines.
    #[serde(default)]
    pub(super) coords: Option<CoordFrame>,
    /// The 3-D body, when written.
    #[serde(default)]
    pub(super) body_m: Option<Vec<[Option<f32>; 3]>>,
}

impl FrameIn {
    /// The frame at `place` (`frames[3]`, `line 4`), checked, and checked to come after the
    /// frame index `previous`: the frame checks both JSON formats make.
    pub(super) fn into_next_frame(
        self,
        place: &str,
        previous: Option<i64>,
    ) -> Result<MotionFrame, String> {
        let index = self.index;
        if index.unsigned_abs() > super::MAX_FRAME_INDEX as u64 {
            return Err(format!(
                "{place} has index {index}, beyond +-{} (a day at 30 fps)",
                super::MAX_FRAME_INDEX
            ));
        }
        if let Some(prev) = previous.filter(|&prev| index <= prev) {
            return Err(format!(
                "{place} has index {index} after index {prev}; frames must be in increasing \
                 index order"
            ));
        }
        self.into_frame()
            .map_err(|p| format!("{place} (index {index}): {p}"))
    }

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
        let body_m = match self.body_m {
            None => None,
            Some(raw) => {
                if raw.len() != JOINT3_COUNT {
                    return Err(format!(
                        "\"body_m\" has {} joints; expected {JOINT3_COUNT}",
                        raw.len()
                    ));
                }
                let mut body = Pose3::default();
                for (j, (out, xyz)) in body.joints_m.iter_mut().zip(&raw).enumerate() {
                    for (axis, (slot, value)) in out.iter_mut().zip(xyz).enumerate() {
                        *slot = value.ok_or_else(|| {
                            format!(
                                "3-D joint {} {} is null; it must be a finite number",
                                JOINT3_NAMES[j],
                                ["x", "y", "z"][axis]
                            )
                        })?;
                    }
                }
                Some(body)
            }
        };
        Ok(MotionFrame {
            index: self.index,
            time_s,
            beat: self.beat,
            pose,
            valid,
            body_m,
        })
    }
}

/// Names a coordinate of `frame` too large for f32, which serde refuses with only "number out
/// of range"; `frame` is the frame object read again, with f64 numbers.
pub(super) fn f32_overflow(frame: &Value) -> Option<String> {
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

/// The layout of motion JSON: compact, except that the document form puts each top-level field
/// and each frame on its own line.
pub(super) struct MotionFormatter {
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

    pub(super) fn compact() -> Self {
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
    use super::super::tests::{message, sample_clip, write_text};
    use super::super::{read_motion_jsonl, write_motion, write_motion_json};
    use super::*;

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

    /// The 3-D body (`body_m`, `body_joints`) round-trips exactly through JSON and JSON Lines,
    /// a file without it reads as before, and a wrong body is one clear line.
    #[test]
    fn the_3d_body_round_trips_and_bad_bodies_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut clip = sample_clip(5);
        for (i, frame) in clip.frames.iter_mut().enumerate() {
            let mut body = Pose3::default();
            for (j, xyz) in body.joints_m.iter_mut().enumerate() {
                *xyz = [0.01 * i as f32, 0.5 + 0.05 * j as f32, -1.0 / 3.0];
            }
            frame.body_m = Some(body);
        }
        for ext in ["json", "jsonl"] {
            let path = dir.path().join(format!("body.{ext}"));
            write_motion(&path, &clip, None).unwrap();
            let back = match ext {
                "json" => read_motion_json(&path).unwrap(),
                _ => read_motion_jsonl(&path).unwrap(),
            };
            assert_eq!(back.frames, clip.frames, "{ext}");
        }
        let path = dir.path().join("body.json");
        let good = fs::read_to_string(&path).unwrap();
        assert!(good.contains("\"body_joints\": [\"pelvis\",\"spine\",\"neck\",\"nose\""));
        let check = |text: &str, expected: &str| {
            write_text(&path, text);
            let err = message(read_motion_json(&path).unwrap_err());
            assert!(err.contains(expected), "expected '{expected}' in: {err}");
            assert_eq!(err.lines().count(), 1, "{err}");
        };
        check(
            &good.replace("\"pelvis\",", ""),
            "\"body_joints\" are spine",
        );
        let mut short: Value = serde_json::from_str(&good).unwrap();
        short["frames"][1]["body_m"].as_array_mut().unwrap().pop();
        check(
            &short.to_string(),
            "frames[1] (index 1): \"body_m\" has 11 joints",
        );
        let mut nulled: Value = serde_json::from_str(&good).unwrap();
        nulled["frames"][0]["body_m"][2][1] = Value::Null;
        check(&nulled.to_string(), "3-D joint neck y is null");

        // Without a body nothing changes: no body fields are written.
        let plain = sample_clip(5);
        write_motion(&path, &plain, None).unwrap();
        let text = fs::read_to_string(&path).unwrap();
        assert!(!text.contains("body"), "{text}");
        assert_eq!(read_motion_json(&path).unwrap(), plain);

        // A non-finite 3-D joint is refused before anything is written.
        let mut bad = clip.clone();
        bad.frames[2].body_m.as_mut().unwrap().joints_m[4][0] = f32::NAN;
        let out = dir.path().join("bad.json");
        let err = message(write_motion(&out, &bad, None).unwrap_err());
        assert!(err.contains("3-D joint right_shoulder"), "{err}");
        assert!(!out.exists());
    }
}
