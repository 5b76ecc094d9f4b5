//! Arrangement recording: skeleton frames kept by arrangement position while the transport
//! plays (playing a passage again replaces it), and the export of the whole arrangement (on
//! its own thread, for the editor's button and for export on stop): motion JSON, or a 3-D rig
//! for a character (`.bvh`, `.glb`) when the path ends so.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use pianist_core::body::Pose3;
use pianist_core::input::time::frame_time_s;
use pianist_core::io::avatar::{
    write_avatar_bodies, write_avatar_from_2d, AvatarError, AvatarFormat,
};
use pianist_core::io::motion::{
    write_motion_json, MotionClip, MotionError, MotionFrame, MotionSource,
};
use pianist_core::skeleton::{CoordFrame, ImagePlane, Pose};

use crate::params::{read_setting, PianistParams};
use crate::shared::Shared;

/// One recorded skeleton frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordedFrame {
    /// Start of the frame in arrangement seconds.
    pub host_time_s: f64,
    /// Start of the frame in arrangement quarter notes (`NaN` if the host gave none).
    pub host_beats: f64,
    /// Pose in image-plane pixels.
    pub pose_px: Pose,
    /// The 3-D body the pose is the projection of, when the generator has one (the
    /// procedural performer's).
    pub body_m: Option<Pose3>,
}

/// Frames by arrangement frame index.
#[derive(Clone, Debug, Default)]
pub struct ArrangementTake {
    /// Frames keyed by arrangement frame index (`floor(seconds * 30)`).
    frames: BTreeMap<i64, RecordedFrame>,
    /// The canvas of the pixel poses (the model's image plane).
    plane: ImagePlane,
    /// Frames added or replaced since the last export.
    dirty: bool,
}

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Nothing has been recorded.
    #[error("nothing recorded yet: play the arrangement with Record on")]
    Empty,
    /// No export path was chosen.
    #[error("no export path set")]
    NoPath,
    /// Writing the file failed (the old file, if any, is unchanged).
    #[error(transparent)]
    Write(#[from] MotionError),
    /// Writing the rig failed (the old file, if any, is unchanged).
    #[error(transparent)]
    Avatar(#[from] AvatarError),
}

impl ArrangementTake {
    /// Keeps a frame at its arrangement position, replacing what was there.
    pub fn insert(&mut self, frame_index: i64, frame: RecordedFrame, plane: ImagePlane) {
        self.frames.insert(frame_index, frame);
        self.plane = plane;
        self.dirty = true;
    }

    /// Frames held.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// True when nothing is recorded.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// True when frames changed since the last export.
    pub fn is_dirty(&self) -> bool {
        self.dirty
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.frames.clear();
        self.dirty = false;
    }

    /// The frames in arrangement order.
    pub fn frames(&self) -> impl Iterator<Item = (i64, &RecordedFrame)> {
        self.frames.iter().map(|(&i, f)| (i, f))
    }

    /// Marks the current content as exported.
    pub fn mark_exported(&mut self) {
        self.dirty = false;
    }

    /// The motion of the whole arrangement: every frame from the first recorded one to the
    /// last at 30 fps; frames never played (gaps) are written as missing (all joints invalid),
    /// so indices and times stay on the arrangement's 30 fps grid.
    pub fn to_clip(&self) -> Result<MotionClip, ExportError> {
        let (&first, _) = self.frames.first_key_value().ok_or(ExportError::Empty)?;
        let (&last, _) = self.frames.last_key_value().ok_or(ExportError::Empty)?;
        let mut clip = MotionClip::new(CoordFrame::Pixels, Some(self.plane));
        clip.frames.reserve((last - first + 1) as usize);
        for index in first..=last {
            let time_s = frame_time_s(index);
            clip.frames.push(match self.frames.get(&index) {
                Some(f) => MotionFrame {
                    beat: f.host_beats.is_finite().then_some(f.host_beats),
                    ..MotionFrame::new(index, time_s, f.pose_px)
                },
                None => MotionFrame::missing(index, time_s),
            });
        }
        Ok(clip)
    }

    /// The poses of the whole arrangement for a rig, one per frame from the first recorded
    /// one to the last: a rig has no missing frames, so a gap holds the last pose played
    /// before it.
    pub fn to_rig_poses(&self) -> Result<Vec<Pose>, ExportError> {
        self.held_over_gaps(|f| Some(f.pose_px))
            .ok_or(ExportError::Empty)
    }

    /// The 3-D bodies of the whole arrangement for a rig, gaps held as in
    /// [`ArrangementTake::to_rig_poses`], when every recorded frame has its body (a take of the
    /// procedural performer); `None` when any frame has none.
    pub fn to_rig_bodies(&self) -> Option<Vec<Pose3>> {
        self.held_over_gaps(|f| f.body_m)
    }

    /// `value` of every frame from the first recorded one to the last, a gap holding the
    /// value before it; `None` for an empty take or when `value` gives `None` for a frame.
    fn held_over_gaps<T: Copy>(
        &self,
        value: impl Fn(&RecordedFrame) -> Option<T>,
    ) -> Option<Vec<T>> {
        let (&first, held) = self.frames.first_key_value()?;
        let (&last, _) = self.frames.last_key_value()?;
        let mut held = value(held)?;
        (first..=last)
            .map(|index| {
                if let Some(f) = self.frames.get(&index) {
                    held = value(f)?;
                }
                Some(held)
            })
            .collect()
    }

    /// Writes the whole arrangement to `path`, atomically: a `.bvh` or `.glb` rig of the seated
    /// 3-D body (the performer's own bodies when every frame has one, else the poses lifted
    /// to it), otherwise motion JSON. Returns the number of frames written.
    pub fn export(&self, path: &Path, source: &MotionSource) -> Result<usize, ExportError> {
        if path.as_os_str().is_empty() {
            return Err(ExportError::NoPath);
        }
        if let Some(format) = AvatarFormat::from_path(path) {
            if let Some(bodies) = self.to_rig_bodies() {
                write_avatar_bodies(path, format, &bodies)?;
                return Ok(bodies.len());
            }
            let poses = self.to_rig_poses()?;
            write_avatar_from_2d(path, format, &poses)?;
            return Ok(poses.len());
        }
        let clip = self.to_clip()?;
        write_motion_json(path, &clip, Some(source))?;
        Ok(clip.frames.len())
    }
}

/// Provenance for exports: the score and the model.
pub fn export_source(params: &PianistParams, shared: &Shared) -> MotionSource {
    let score = read_setting(&params.score_path);
    MotionSource {
        midi: (!score.trim().is_empty()).then_some(score),
        model: Some(shared.messages().model.clone()),
        generator: Some(format!(
            "Skeleton Pianist plugin {}",
            env!("CARGO_PKG_VERSION")
        )),
        extra: Default::default(),
    }
}

/// Exports the recording on a short-lived thread, so neither the editor nor the worker waits
/// for the disk; the result goes to the editor's messages.
pub fn spawn_export(shared: Arc<Shared>, path: PathBuf, source: MotionSource) {
    let spawned = std::thread::Builder::new()
        .name("skeleton-pianist-export".into())
        .spawn(move || {
            let snapshot = shared.recording().clone();
            let message = match snapshot.export(&path, &source) {
                Ok(count) => {
                    shared.recording().mark_exported();
                    format!("exported {count} frames to {}", path.display())
                }
                Err(e) => format!("export failed: {e}"),
            };
            shared.messages().export = message;
            shared.repaint.request_repaint();
        });
    if let Err(e) = spawned {
        // NOTE: without a thread there is no export; say so rather than write on this thread.
        nice_plug::nice_error!("cannot start the export thread: {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(t: f64) -> RecordedFrame {
        RecordedFrame {
            host_time_s: t,
            host_beats: t * 2.0,
            pose_px: Pose::from_interleaved(&[t as f32; 16]),
            body_m: None,
        }
    }

    #[test]
    fn replaying_replaces_and_export_marks_gaps() {
        let mut rec = ArrangementTake::default();
        let plane = ImagePlane::default();
        for i in 0..10 {
            rec.insert(i, frame(i as f64 / 30.0), plane);
        }
        rec.insert(3, frame(99.0), plane);
        rec.insert(12, frame(0.4), plane);
        assert_eq!(rec.len(), 11);
        let clip = rec.to_clip().unwrap();
        assert_eq!(clip.frames.len(), 13);
        assert!(
            !clip.frames[10].valid[0] && !clip.frames[11].valid[0] && clip.frames[12].all_valid()
        );
        assert_eq!(clip.frames[3].pose.joints[0][0], 99.0);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("motion.json");
        assert_eq!(rec.export(&path, &MotionSource::default()).unwrap(), 13);
        let back: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(back["frames"][12]["index"], 12);
        assert_eq!(back["frames"][12]["time_s"], 0.4);
        assert!(matches!(
            ArrangementTake::default().export(&path, &MotionSource::default()),
            Err(ExportError::Empty)
        ));
    }

    /// A `.bvh` or `.glb` path exports the rig: one animation frame per arrangement frame
    /// from the first recorded to the last, gaps holding the pose before them.
    #[test]
    fn a_bvh_or_glb_path_exports_the_rig_with_gaps_held() {
        let mut rec = ArrangementTake::default();
        let plane = ImagePlane::default();
        let mean = pianist_core::synthesis::procedural::REFERENCE_MEAN_POSE_PX;
        for i in [5, 6, 7, 10] {
            let mut pose = Pose { joints: mean };
            pose.joints[4][0] += i as f32;
            rec.insert(
                i,
                RecordedFrame {
                    host_time_s: i as f64 / 30.0,
                    host_beats: f64::NAN,
                    pose_px: pose,
                    body_m: None,
                },
                plane,
            );
        }
        let poses = rec.to_rig_poses().unwrap();
        assert_eq!(poses.len(), 6);
        assert_eq!(poses[3], poses[2], "frame 8 holds frame 7");
        assert_eq!(poses[4], poses[2], "frame 9 holds frame 7");
        assert_ne!(poses[5], poses[2]);
        let dir = tempfile::tempdir().unwrap();
        let bvh = dir.path().join("take.bvh");
        assert_eq!(rec.export(&bvh, &MotionSource::default()).unwrap(), 6);
        let text = std::fs::read_to_string(&bvh).unwrap();
        assert!(text.starts_with("HIERARCHY\nROOT pelvis"));
        assert!(text.contains("\nFrames: 6\n"));
        let glb = dir.path().join("take.glb");
        assert_eq!(rec.export(&glb, &MotionSource::default()).unwrap(), 6);
        assert_eq!(&std::fs::read(&glb).unwrap()[..4], b"glTF");
        assert!(matches!(
            ArrangementTake::default().export(&glb, &MotionSource::default()),
            Err(ExportError::Empty)
        ));
    }

    /// A take of the procedural performer (every frame with its body) exports those bodies,
    /// gaps held; one frame without a body and the whole take is lifted from its poses.
    #[test]
    fn a_take_with_bodies_exports_the_bodies() {
        use pianist_core::body::lift::LiftBody;
        let mut rec = ArrangementTake::default();
        let plane = ImagePlane::default();
        let mean = pianist_core::synthesis::procedural::REFERENCE_MEAN_POSE_PX;
        let body = |i: usize| {
            let mut b = LiftBody::rest().rest;
            b.joints_m[6][2] -= 0.01 * i as f32;
            b
        };
        for i in [2usize, 3, 5] {
            let frame = RecordedFrame {
                host_time_s: i as f64 / 30.0,
                host_beats: f64::NAN,
                pose_px: Pose { joints: mean },
                body_m: Some(body(i)),
            };
            rec.insert(i as i64, frame, plane);
        }
        let bodies = rec.to_rig_bodies().expect("every frame has its body");
        assert_eq!(bodies, vec![body(2), body(3), body(3), body(5)]);
        let dir = tempfile::tempdir().unwrap();
        let exported = dir.path().join("take.bvh");
        let direct = dir.path().join("direct.bvh");
        assert_eq!(rec.export(&exported, &MotionSource::default()).unwrap(), 4);
        write_avatar_bodies(&direct, AvatarFormat::Bvh, &bodies).unwrap();
        let text = std::fs::read_to_string(&exported).unwrap();
        assert_eq!(text, std::fs::read_to_string(&direct).unwrap());

        let lifted = RecordedFrame {
            host_time_s: 0.2,
            host_beats: f64::NAN,
            pose_px: Pose { joints: mean },
            body_m: None,
        };
        rec.insert(6, lifted, plane);
        assert!(rec.to_rig_bodies().is_none());
        assert_eq!(rec.export(&exported, &MotionSource::default()).unwrap(), 5);
        assert_ne!(std::fs::read_to_string(&exported).unwrap(), text);
    }
}
