//! JSON Lines motion (`.jsonl`): one frame object per line, written frame by frame for live
//! recording and read back with a cut-short last line tolerated.

use std::fs;
use std::io::{self, Write};
use std::path::Path;

use serde::Serialize;
use serde_json::error::Category;
use serde_json::Value;

use super::json::{f32_overflow, FrameIn, FrameOut, MotionFormatter};
use super::{frame_problem, MotionClip, MotionError, MotionFrame};
use crate::input::time::FPS;
use crate::skeleton::CoordFrame;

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
        let previous = frames.last().map(|f| f.index);
        let frame = raw
            .into_next_frame(&format!("line {line_no}"), previous)
            .map_err(invalid)?;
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

#[cfg(test)]
mod tests {
    use super::super::tests::{message, sample_clip, write_text};
    use super::super::write_motion;
    use super::*;
    use crate::skeleton::Pose;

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
}
