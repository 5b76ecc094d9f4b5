//! A piece ready for the engine: its MIDI, its beats (from the best source available) and the
//! per-frame inputs.

use std::path::{Path, PathBuf};

use crate::input::frames::{apply_sustain, frames_from_notes_framed, FrameInput, Framing};
use crate::input::hands::{assign_hands, Hand};
use crate::input::metric::{
    beat_position_at, beats_constant, beats_from_tempo_map, read_asap_annotations, Beat, Meter,
    MetricError,
};
use crate::input::midi::{read_midi_file, MidiError, Performance, TrackSelection};
use crate::input::time::frame_time_s;
use crate::io::motion::{MotionClip, MotionFrame};
use crate::skeleton::{CoordFrame, ImagePlane, Pose};

/// Where a piece's beats came from.
#[derive(Clone, Debug, PartialEq)]
pub enum BeatSource {
    /// An ASAP-format annotation file.
    Annotations(PathBuf),
    /// The MIDI file's tempo map and time signatures.
    TempoMap,
    /// A constant tempo and meter.
    Constant {
        /// Written beat units per minute.
        bpm: f64,
        /// Meter.
        meter: Meter,
    },
    /// No metric structure (the metric rows are all zero).
    None,
}

impl std::fmt::Display for BeatSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BeatSource::Annotations(p) => write!(f, "annotations {}", p.display()),
            BeatSource::TempoMap => write!(f, "the MIDI tempo map"),
            BeatSource::Constant { bpm, meter } => {
                write!(
                    f,
                    "constant {bpm} bpm in {}/{}",
                    meter.numerator, meter.denominator
                )
            }
            BeatSource::None => write!(f, "none"),
        }
    }
}

/// The longest piece read by default, in minutes (2 hours): longer files are refused before
/// anything is allocated per frame or per beat (raise it with [`PieceOptions::max_minutes`]).
pub const DEFAULT_MAX_MINUTES: f64 = 120.0;

/// How to read a piece.
#[derive(Clone, Debug)]
pub struct PieceOptions {
    /// Which MIDI tracks to read.
    pub selection: TrackSelection,
    /// An annotation file; when `None`, `<stem>_annotations.txt` beside the MIDI file is used
    /// if it exists (the ASAP layout).
    pub beats_file: Option<PathBuf>,
    /// A constant tempo and meter: used instead of the MIDI tempo map when given.
    pub constant_tempo: Option<(f64, Meter)>,
    /// No metric structure at all.
    pub no_metric: bool,
    /// How notes become frames (the authors' rule for `--compat-2019`).
    pub framing: Framing,
    /// Longest piece accepted, in minutes ([`DEFAULT_MAX_MINUTES`] by default).
    pub max_minutes: f64,
}

impl Default for PieceOptions {
    fn default() -> Self {
        PieceOptions {
            selection: TrackSelection::default(),
            beats_file: None,
            constant_tempo: None,
            no_metric: false,
            framing: Framing::default(),
            max_minutes: DEFAULT_MAX_MINUTES,
        }
    }
}

/// Why a piece could not be read.
#[derive(Debug, thiserror::Error)]
pub enum PieceError {
    /// The MIDI file failed.
    #[error(transparent)]
    Midi(#[from] MidiError),
    /// The beat annotations failed.
    #[error(transparent)]
    Beats(#[from] MetricError),
    /// The piece (its notes, tempo map or time signatures) runs past the maximum length.
    #[error("{path}: the piece runs {minutes:.1} min, longer than the maximum of {max_minutes} min (raise it with --max-minutes)")]
    TooLong {
        /// The MIDI file.
        path: PathBuf,
        /// Length found, in minutes (the latest note end, tempo or meter event).
        minutes: f64,
        /// The limit in force.
        max_minutes: f64,
    },
}

/// Refuses a performance longer than `max_minutes`, before per-frame or per-beat allocation.
pub fn check_length(
    path: &Path,
    performance: &Performance,
    max_minutes: f64,
) -> Result<(), PieceError> {
    let latest_s = performance
        .notes
        .iter()
        .map(|n| n.offset_s)
        .chain(performance.time_signatures.iter().map(|t| t.time_s))
        .chain(std::iter::once(performance.end_s))
        .fold(
            0.0_f64,
            |a, b| if b.is_nan() { f64::INFINITY } else { a.max(b) },
        );
    let minutes = latest_s / 60.0;
    if minutes.is_finite() && minutes <= max_minutes {
        return Ok(());
    }
    Err(PieceError::TooLong {
        path: path.to_owned(),
        minutes,
        max_minutes,
    })
}

/// A piece ready to run.
#[derive(Clone, Debug)]
pub struct Piece {
    /// The MIDI file it came from.
    pub midi_path: PathBuf,
    /// Notes, pedal, tempo map.
    pub performance: Performance,
    /// Beats (empty with no metric structure).
    pub beats: Vec<Beat>,
    /// Where the beats came from.
    pub beat_source: BeatSource,
    /// One input record per frame.
    pub frames: Vec<FrameInput>,
}

/// Marks the keys each frame's left hand holds (the hand hint), by the hand split rule.
fn mark_left_hand(notes: &[crate::input::midi::Note], frames: &mut [FrameInput], framing: Framing) {
    for (note, hand) in notes.iter().zip(assign_hands(notes)) {
        if hand != Hand::Left {
            continue;
        }
        for f in framing.note_frames(note) {
            if let Some(frame) = usize::try_from(f).ok().and_then(|f| frames.get_mut(f)) {
                frame.left_hand.insert(note.pitch);
            }
        }
    }
}

/// The annotation file ASAP keeps beside a performance: `X.mid` -> `X_annotations.txt`.
pub fn sibling_annotations(midi: &Path) -> Option<PathBuf> {
    let stem = midi.file_stem()?.to_str()?;
    let path = midi.with_file_name(format!("{stem}_annotations.txt"));
    path.exists().then_some(path)
}

/// Reads a MIDI file and its beats: an annotation file (given, or beside the MIDI file), else
/// a constant tempo when given, else the MIDI tempo map; none with `no_metric`.
pub fn load_piece(midi: &Path, options: &PieceOptions) -> Result<Piece, PieceError> {
    let performance = read_midi_file(midi, options.selection)?;
    check_length(midi, &performance, options.max_minutes)?;
    let annotations = options
        .beats_file
        .clone()
        .or_else(|| sibling_annotations(midi));
    let (beats, beat_source) = if options.no_metric {
        (Vec::new(), BeatSource::None)
    } else if let Some(path) = annotations {
        (read_asap_annotations(&path)?, BeatSource::Annotations(path))
    } else if let Some((bpm, meter)) = options.constant_tempo {
        let end = options.framing.frame_count(&performance.notes) as f64 / crate::input::time::FPS;
        (
            beats_constant(bpm, meter, 0.0, end),
            BeatSource::Constant { bpm, meter },
        )
    } else if let Some(beats) = beats_from_tempo_map(&performance) {
        (beats, BeatSource::TempoMap)
    } else {
        (Vec::new(), BeatSource::None)
    };
    Ok(Piece::with_framing(
        midi.to_owned(),
        performance,
        beats,
        beat_source,
        options.framing,
    ))
}

impl Piece {
    /// A piece from parts already in memory.
    pub fn new(
        midi_path: PathBuf,
        performance: Performance,
        beats: Vec<Beat>,
        beat_source: BeatSource,
    ) -> Self {
        Piece::with_framing(
            midi_path,
            performance,
            beats,
            beat_source,
            Framing::AtLeastOneFrame,
        )
    }

    /// [`Piece::new`] with a choice of [`Framing`].
    pub fn with_framing(
        midi_path: PathBuf,
        performance: Performance,
        beats: Vec<Beat>,
        beat_source: BeatSource,
        framing: Framing,
    ) -> Self {
        let count = framing.frame_count(&performance.notes);
        let mut frames = frames_from_notes_framed(&performance.notes, &beats, count, framing);
        apply_sustain(&mut frames, &performance.sustain);
        mark_left_hand(&performance.notes, &mut frames, framing);
        Piece {
            midi_path,
            performance,
            beats,
            beat_source,
            frames,
        }
    }

    /// Poses of this piece as a motion clip, with times and beat positions.
    pub fn clip(
        &self,
        poses: &[Pose],
        coords: CoordFrame,
        image_plane: Option<ImagePlane>,
    ) -> MotionClip {
        let mut clip = MotionClip::new(coords, image_plane);
        clip.frames = poses
            .iter()
            .enumerate()
            .map(|(i, pose)| {
                let time_s = frame_time_s(i as i64);
                MotionFrame {
                    beat: beat_position_at(&self.beats, time_s),
                    ..MotionFrame::new(i as i64, time_s, *pose)
                }
            })
            .collect();
        clip
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hostile::{maximal_delta_midi, note_after_hours};

    #[test]
    fn pieces_past_the_maximum_length_are_refused_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        for (name, bytes) in [
            ("maximal.mid", maximal_delta_midi()),
            ("day.mid", note_after_hours(24.0)),
            ("three_hours.mid", note_after_hours(3.0)),
        ] {
            let path = dir.path().join(name);
            std::fs::write(&path, bytes).unwrap();
            let err = load_piece(&path, &PieceOptions::default()).unwrap_err();
            assert!(matches!(err, PieceError::TooLong { .. }), "{err}");
            let text = err.to_string();
            assert!(
                text.contains(name) && text.contains("--max-minutes"),
                "{text}"
            );
        }
        let path = dir.path().join("hour.mid");
        std::fs::write(&path, note_after_hours(1.0)).unwrap();
        let piece = load_piece(&path, &PieceOptions::default()).unwrap();
        assert_eq!(piece.frames.len(), piece.performance.frame_count());
        let options = PieceOptions {
            max_minutes: 30.0,
            ..Default::default()
        };
        assert!(load_piece(&path, &options).is_err());
    }
}
