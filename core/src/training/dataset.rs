//! Recordings for training and evaluation: a piece with target motion, from a motion file, an
//! OpenPose directory, or the procedural performer; and the synthetic corpus the default
//! model is trained on.

use std::path::{Path, PathBuf};

use crate::body::Pose3;
use crate::generate::{generate, generate_bodies, GenerateOptions};
use crate::input::midi::{Performance, TempoMap};
use crate::input::piece::{BeatSource, Piece};
use crate::input::time::FPS;
use crate::io::motion::{read_motion_json, read_openpose_dir, MotionClip, MotionError};
use crate::network::file::PianistModel;
use crate::skeleton::{CoordFrame, ImagePlane, Normalization, Pose, JOINT_COUNT};
use crate::synthesis::compose::compose;
use crate::synthesis::procedural::{perform_bodies, Style};
use crate::training::train::Recording;

/// Why a recording could not be made.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// Reading the motion failed.
    #[error(transparent)]
    Motion(#[from] MotionError),
    /// The motion has no usable joint.
    #[error("{0}: the motion has no valid joints to learn from")]
    NoValidJoints(String),
}

/// Motion of a piece in pixels turned into a normalized training recording; frames beyond
/// the motion are masked out, motion beyond the piece is dropped.
pub fn recording_from_motion(
    name: &str,
    piece: &Piece,
    clip: &MotionClip,
) -> Result<(Recording, Normalization), DatasetError> {
    let n = piece.frames.len();
    let mut poses = vec![Pose::default(); n];
    let mut valid = vec![[false; JOINT_COUNT]; n];
    for frame in &clip.frames {
        if frame.index >= 0 && (frame.index as usize) < n {
            let i = frame.index as usize;
            poses[i] = frame.pose;
            for ((slot, &ok), xy) in valid[i]
                .iter_mut()
                .zip(&frame.valid)
                .zip(&frame.pose.joints)
            {
                *slot = ok && xy.iter().all(|v| v.is_finite());
            }
        }
    }
    let norm = match clip.coords {
        CoordFrame::Normalized => Normalization {
            center_x: 0.0,
            center_y: 0.0,
            scale: 1.0,
        },
        CoordFrame::Pixels => Normalization::fit(&poses, Some(&valid))
            .ok_or_else(|| DatasetError::NoValidJoints(name.to_owned()))?,
    };
    let poses = poses.iter().map(|p| norm.apply(p)).collect();
    Ok((
        Recording {
            name: name.to_owned(),
            frames: piece.frames.clone(),
            poses,
            valid,
            bodies: Vec::new(),
        },
        norm,
    ))
}

/// The procedural performer's motion for a piece as a training recording (pixels too), with
/// the performer's 3-D bodies (the targets of a 3-D model).
pub fn procedural_recording(
    name: &str,
    piece: &Piece,
    style: &Style,
    seed: u64,
) -> (Recording, Normalization, Vec<Pose>) {
    let (pixels, bodies): (Vec<Pose>, Vec<Pose3>) = perform_bodies(
        &piece.performance.notes,
        &piece.beats,
        piece.frames.len(),
        style,
        seed,
    )
    .into_iter()
    .unzip();
    let mut clip = MotionClip::new(CoordFrame::Pixels, None);
    clip.frames = pixels
        .iter()
        .enumerate()
        .map(|(i, p)| crate::io::motion::MotionFrame::new(i as i64, i as f64 / FPS, *p))
        .collect();
    let (mut rec, norm) =
        recording_from_motion(name, piece, &clip).expect("procedural poses are finite");
    rec.bodies = bodies;
    (rec, norm, pixels)
}

/// Reads a motion file (`.json`) or an OpenPose directory for a piece.
pub fn read_motion_for(
    path: &Path,
    openpose_frame_offset: i64,
    min_confidence: f32,
) -> Result<MotionClip, MotionError> {
    if path.is_dir() {
        read_openpose_dir(path, openpose_frame_offset, min_confidence)
    } else {
        read_motion_json(path)
    }
}

/// A synthetic piece from the composer, as a [`Piece`].
pub fn synthetic_piece(seed: u64, duration_s: f64) -> Piece {
    let c = compose(seed, duration_s);
    let end_s = c
        .notes
        .iter()
        .map(|n| n.offset_s)
        .fold(c.duration_s, f64::max);
    let performance = Performance {
        notes: c.notes,
        sustain: c.sustain,
        tempo_map: TempoMap::constant_bpm(c.bpm),
        time_signatures: Vec::new(),
        end_s,
        track_count: 2,
    };
    let beat_source = BeatSource::Annotations(PathBuf::from(format!("composer seed {seed}")));
    Piece::new(
        PathBuf::from(format!("synthetic-{seed}.mid")),
        performance,
        c.beats,
        beat_source,
    )
}

/// Style presets used as distinct players.
pub fn style_presets() -> Vec<(&'static str, Style)> {
    vec![("calm", Style::calm()), ("expressive", Style::expressive())]
}

/// How the procedural performer of training data knows which hand plays a note.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TrainingHands {
    /// By the file's two parts when it has them (the composer writes one per hand): the true
    /// hands, which a network, seeing only the piano roll, has to guess.
    #[default]
    ByPart,
    /// By pitch, as the performer splits one-track MIDI (a live keyboard, most recorded
    /// performances): a function of the notes alone, which a network can learn to reproduce.
    ByPitch,
}

/// The piece as the performer of training data sees it: with [`TrainingHands::ByPitch`] its
/// notes lose their tracks and channels, so the hands are split by pitch. The piano roll,
/// the network's input, is the same either way.
pub fn with_training_hands(mut piece: Piece, hands: TrainingHands) -> Piece {
    if hands == TrainingHands::ByPitch {
        for note in &mut piece.performance.notes {
            note.track = 0;
            note.channel = 0;
        }
        piece.performance.track_count = 1;
    }
    piece
}

/// The synthetic corpus: `count` composed pieces of `duration_s`, each played by the next of
/// `players` (named styles, in turn; none: the [`style_presets`]) with `hands`, seeds from
/// `seed`.
pub fn synthetic_recordings(
    count: usize,
    duration_s: f64,
    seed: u64,
    players: &[(&str, Style)],
    hands: TrainingHands,
) -> (Vec<Recording>, Vec<Normalization>) {
    let presets = style_presets();
    let styles = if players.is_empty() {
        &presets[..]
    } else {
        players
    };
    let mut recordings = Vec::new();
    let mut norms = Vec::new();
    for k in 0..count {
        let piece_seed = seed.wrapping_mul(1000).wrapping_add(k as u64);
        let piece = with_training_hands(synthetic_piece(piece_seed, duration_s), hands);
        let (style_name, style) = &styles[k % styles.len()];
        let (rec, norm, _) = procedural_recording(
            &format!("synthetic-{piece_seed}-{style_name}"),
            &piece,
            style,
            piece_seed,
        );
        recordings.push(rec);
        norms.push(norm);
    }
    (recordings, norms)
}

/// Gives procedural recordings, which one camera films, one normalization, the mean of their
/// own (`norms`, updated), instead of the paper's per piece. The paper centres and scales each
/// video on its own because every video has its own camera; done to the performer's pieces it
/// would take away where a whole piece sits (a trunk leaning toward a high piece's register
/// for all of it, wrists kept over the treble), which is what a network should learn from the
/// notes.
pub fn share_one_normalization(recordings: &mut [Recording], norms: &mut [Normalization]) {
    let plane = image_plane_from(norms);
    let shared = Normalization {
        center_x: plane.center_x_px,
        center_y: plane.center_y_px,
        scale: plane.scale_px,
    };
    for (recording, norm) in recordings.iter_mut().zip(norms.iter_mut()) {
        let own = norm.image_plane();
        for pose in &mut recording.poses {
            *pose = plane.to_normalized(&own.to_pixels(pose));
        }
        *norm = shared;
    }
}

/// The image plane a trained model maps to: the mean of its training pieces' normalizations.
pub fn image_plane_from(norms: &[Normalization]) -> ImagePlane {
    if norms.is_empty() {
        return ImagePlane::default();
    }
    let n = norms.len() as f32;
    ImagePlane {
        center_x_px: norms.iter().map(|m| m.center_x).sum::<f32>() / n,
        center_y_px: norms.iter().map(|m| m.center_y).sum::<f32>() / n,
        scale_px: norms.iter().map(|m| m.scale).sum::<f32>() / n,
        ..ImagePlane::default()
    }
}

/// Mean absolute error per coordinate over valid joints (normalized units, as the paper).
pub fn mean_absolute_error(predicted: &[Pose], recording: &Recording) -> f64 {
    let (mut sum, mut count) = (0.0f64, 0usize);
    for ((p, t), valid) in predicted.iter().zip(&recording.poses).zip(&recording.valid) {
        for ((a, b), _) in p
            .joints
            .iter()
            .zip(&t.joints)
            .zip(valid)
            .filter(|(_, &ok)| ok)
        {
            sum += (a[0] - b[0]).abs() as f64 + (a[1] - b[1]).abs() as f64;
            count += 2;
        }
    }
    if count == 0 {
        f64::NAN
    } else {
        sum / count as f64
    }
}

/// The mean normalized pose over recordings (the mean-pose baseline).
pub fn mean_pose(recordings: &[Recording]) -> Pose {
    let mut sum = [[0.0f64; 2]; JOINT_COUNT];
    let mut count = [0usize; JOINT_COUNT];
    for r in recordings {
        for (p, valid) in r.poses.iter().zip(&r.valid) {
            for j in 0..JOINT_COUNT {
                if valid[j] {
                    sum[j][0] += p.joints[j][0] as f64;
                    sum[j][1] += p.joints[j][1] as f64;
                    count[j] += 1;
                }
            }
        }
    }
    let mut pose = Pose::default();
    for j in 0..JOINT_COUNT {
        let c = count[j].max(1) as f64;
        pose.joints[j] = [(sum[j][0] / c) as f32, (sum[j][1] / c) as f32];
    }
    pose
}

/// MAE of a model on recordings (no smoothing, as the paper's evaluation of raw output).
pub fn model_mae(
    model: &PianistModel,
    recordings: &[Recording],
    options: &GenerateOptions,
) -> Vec<f64> {
    recordings
        .iter()
        .map(|r| mean_absolute_error(&generate(model, &r.frames, options), r))
        .collect()
}

/// Mean distance per joint between two sequences of bodies, in millimetres: over all 12 joints
/// of every frame both have (the pelvis, fixed in both, counts as 0, as in
/// `scripts/heldout3d.py`); NaN when there is no frame.
pub fn mean_joint_error_mm(predicted: &[Pose3], truth: &[Pose3]) -> f64 {
    let (mut sum, mut count) = (0.0f64, 0usize);
    for (a, b) in predicted.iter().zip(truth) {
        for (p, q) in a.joints_m.iter().zip(&b.joints_m) {
            let d2: f64 = p.iter().zip(q).map(|(x, y)| f64::from(x - y).powi(2)).sum();
            sum += d2.sqrt();
            count += 1;
        }
    }
    if count == 0 {
        f64::NAN
    } else {
        sum / count as f64 * 1000.0
    }
}

/// The mean body of a sequence (the 3-D statue baseline).
pub fn mean_body(bodies: &[Pose3]) -> Pose3 {
    let mut sum = [[0.0f64; 3]; crate::body::JOINT3_COUNT];
    for b in bodies {
        for (s, p) in sum.iter_mut().zip(&b.joints_m) {
            for (a, v) in s.iter_mut().zip(p) {
                *a += f64::from(*v);
            }
        }
    }
    let n = bodies.len().max(1) as f64;
    let mut mean = Pose3::default();
    for (m, s) in mean.joints_m.iter_mut().zip(sum) {
        *m = s.map(|v| (v / n) as f32);
    }
    mean
}

/// Per recording, the mean 3-D joint error in mm of a model's bodies ([`generate_bodies`]: a
/// 3-D model's fitted body, a 2-D model's lifted skeleton) against the recording's own
/// bodies; NaN for a recording without bodies.
pub fn model_body_error_mm(
    model: &PianistModel,
    recordings: &[Recording],
    options: &GenerateOptions,
) -> Vec<f64> {
    recordings
        .iter()
        .map(|r| {
            if r.bodies.len() != r.frames.len() {
                return f64::NAN;
            }
            mean_joint_error_mm(&generate_bodies(model, &r.frames, options), &r.bodies)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::hands::{assign_hands, split_by_part, split_by_pitch};

    #[test]
    fn the_synthetic_corpus_is_played_by_the_players_asked_for_in_turn() {
        let calm = [("calm", Style::calm())];
        let (only_calm, _) = synthetic_recordings(2, 4.0, 3, &calm, TrainingHands::ByPart);
        let (presets, _) = synthetic_recordings(2, 4.0, 3, &[], TrainingHands::ByPart);
        let names = |r: &[Recording]| r.iter().map(|r| r.name.clone()).collect::<Vec<_>>();
        assert_eq!(
            names(&only_calm),
            ["synthetic-3000-calm", "synthetic-3001-calm"]
        );
        assert_eq!(
            names(&presets),
            ["synthetic-3000-calm", "synthetic-3001-expressive"]
        );
        // The same piece by the same player is the same motion; by another player it is not.
        assert_eq!(only_calm[0].poses, presets[0].poses);
        assert_ne!(only_calm[1].poses, presets[1].poses);
    }

    #[test]
    fn training_hands_by_pitch_split_the_notes_as_one_track_midi_and_keep_the_roll() {
        let piece = synthetic_piece(5, 20.0);
        assert!(
            split_by_part(&piece.performance.notes).is_some(),
            "the composer writes two parts"
        );
        let by_part = with_training_hands(piece.clone(), TrainingHands::ByPart);
        assert_eq!(by_part.performance.notes, piece.performance.notes);
        let by_pitch = with_training_hands(piece.clone(), TrainingHands::ByPitch);
        assert_eq!(
            by_pitch.frames, piece.frames,
            "the network's input is unchanged"
        );
        let notes = &by_pitch.performance.notes;
        assert_eq!(assign_hands(notes), split_by_pitch(notes));
        assert_ne!(
            assign_hands(notes),
            assign_hands(&piece.performance.notes),
            "the pitch split differs from the parts somewhere in 20 s"
        );
        // And the performer then plays it differently.
        let calm = [("calm", Style::calm())];
        let part = synthetic_recordings(1, 20.0, 0, &calm, TrainingHands::ByPart).0;
        let pitch = synthetic_recordings(1, 20.0, 0, &calm, TrainingHands::ByPitch).0;
        assert_eq!(part[0].frames, pitch[0].frames);
        assert_ne!(part[0].poses, pitch[0].poses);
    }

    #[test]
    fn one_shared_normalization_keeps_where_each_piece_sits() {
        let calm = [("calm", Style::calm())];
        let (mut recordings, mut norms) =
            synthetic_recordings(3, 6.0, 11, &calm, TrainingHands::ByPitch);
        let pixels: Vec<Vec<Pose>> = recordings
            .iter()
            .zip(&norms)
            .map(|(r, n)| {
                r.poses
                    .iter()
                    .map(|p| n.image_plane().to_pixels(p))
                    .collect()
            })
            .collect();
        let centroid_x = |poses: &[Pose]| {
            let sum: f32 = poses.iter().flat_map(|p| p.joints.map(|xy| xy[0])).sum();
            sum / (poses.len() * JOINT_COUNT) as f32
        };
        for r in &recordings {
            assert!(centroid_x(&r.poses).abs() < 1e-4, "per piece: centred each");
        }
        let plane = image_plane_from(&norms);
        share_one_normalization(&mut recordings, &mut norms);
        assert!(norms.windows(2).all(|w| w[0] == w[1]));
        assert_eq!(image_plane_from(&norms).scale_px, plane.scale_px);
        for ((r, n), px) in recordings.iter().zip(&norms).zip(&pixels) {
            // Each piece's pixels come back through the shared normalization, and its centroid
            // keeps its place relative to the corpus's.
            for (pose, original) in r.poses.iter().zip(px) {
                let back = n.image_plane().to_pixels(pose);
                for (a, b) in back.joints.iter().zip(&original.joints) {
                    assert!((a[0] - b[0]).abs() < 1e-3 && (a[1] - b[1]).abs() < 1e-3);
                }
            }
            let expected = (centroid_x(px) - plane.center_x_px) / plane.scale_px;
            assert!((centroid_x(&r.poses) - expected).abs() < 1e-4);
        }
        let placed: Vec<f32> = recordings.iter().map(|r| centroid_x(&r.poses)).collect();
        assert!(
            placed.iter().any(|c| c.abs() > 1e-3),
            "the pieces sit in different places: {placed:?}"
        );
    }
}
