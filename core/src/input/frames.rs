//! Per-frame input records: what the engine knows about one 1/30 s video frame.
//!
//! The same record comes from a MIDI file offline and from the plugin's audio thread live,
//! so both paths feed one window builder. Records are `Copy` and fixed-size: the audio thread
//! builds them without allocating.

use crate::input::metric::{frame_classes, Beat, MetricClass};
use crate::input::midi::Note;
use crate::input::time::frame_of;

/// A set of MIDI keys 0..=127 as a 128-bit mask.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct KeySet(pub u128);

impl KeySet {
    /// Adds a key (keys above 127 are ignored).
    pub fn insert(&mut self, key: u8) {
        if key < 128 {
            self.0 |= 1u128 << key;
        }
    }

    /// Removes a key.
    pub fn remove(&mut self, key: u8) {
        if key < 128 {
            self.0 &= !(1u128 << key);
        }
    }

    /// True when the key is in the set.
    pub fn contains(&self, key: u8) -> bool {
        key < 128 && self.0 & (1u128 << key) != 0
    }

    /// Number of keys in the set.
    pub fn len(&self) -> usize {
        self.0.count_ones() as usize
    }

    /// True when no key is in the set.
    pub fn is_empty(&self) -> bool {
        self.0 == 0
    }

    /// The keys in ascending order.
    pub fn iter(&self) -> impl Iterator<Item = u8> + '_ {
        let bits = self.0;
        (0..128u8).filter(move |k| bits & (1u128 << k) != 0)
    }
}

/// Everything known about one video frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameInput {
    /// Keys down during the frame (the piano-roll column).
    pub keys_down: KeySet,
    /// Strike velocity per key for notes starting in this frame (0 = no onset).
    pub onset_velocity: [u8; 128],
    /// Metric class of the frame.
    pub metric: MetricClass,
    /// Sustain pedal down during the frame.
    pub sustain: bool,
    /// Keys of `keys_down` played by the left hand (the optional hand hint; the others are
    /// the right hand's).
    pub left_hand: KeySet,
}

impl Default for FrameInput {
    fn default() -> Self {
        FrameInput {
            keys_down: KeySet::default(),
            onset_velocity: [0; 128],
            metric: MetricClass::NoBeat,
            sustain: false,
            left_hand: KeySet::default(),
        }
    }
}

impl FrameInput {
    /// True when at least one note starts in the frame.
    pub fn has_onset(&self) -> bool {
        self.onset_velocity.iter().any(|&v| v > 0)
    }
}

/// How notes become frames: this crate's rule, or the authors' (`--compat-2019`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Framing {
    /// A note holds its key over `[onset frame, offset frame)` but at least its onset frame,
    /// so a note shorter than a frame is still seen ([`Note::frames`]); the piece lasts to the
    /// end of its last note's frames.
    #[default]
    AtLeastOneFrame,
    /// The authors' piano roll: `[trunc(onset * 30), trunc(offset * 30))`, empty for a note
    /// within one frame, and `trunc(max offset * 30)` frames (both divided by 1/30 in f64).
    Authors2019,
}

impl Framing {
    /// Frames a note holds its key down.
    pub fn note_frames(self, note: &Note) -> std::ops::Range<i64> {
        match self {
            Framing::AtLeastOneFrame => note.frames(),
            Framing::Authors2019 => frame_of(note.onset_s)..frame_of(note.offset_s),
        }
    }

    /// Frames of a piece with these notes.
    pub fn frame_count(self, notes: &[Note]) -> usize {
        let end = match self {
            Framing::AtLeastOneFrame => notes.iter().map(|n| n.frames().end).max(),
            Framing::Authors2019 => notes
                .iter()
                .map(|n| n.offset_s)
                .max_by(f64::total_cmp)
                .map(frame_of),
        };
        end.unwrap_or(0).max(0) as usize
    }
}

/// Frame records for a whole piece: `frame_count` frames from time 0, keys from `notes`,
/// metric classes from `beats` (empty = the all-no-beat class of the ablation is decided by
/// the caller through [`crate::input::window::MetricMode`]).
pub fn frames_from_notes(notes: &[Note], beats: &[Beat], frame_count: usize) -> Vec<FrameInput> {
    frames_from_notes_framed(notes, beats, frame_count, Framing::AtLeastOneFrame)
}

/// [`frames_from_notes`] with a choice of [`Framing`]; a note with no frames sets no onset.
pub fn frames_from_notes_framed(
    notes: &[Note],
    beats: &[Beat],
    frame_count: usize,
    framing: Framing,
) -> Vec<FrameInput> {
    let mut frames = vec![FrameInput::default(); frame_count];
    for note in notes {
        let range = framing.note_frames(note);
        if range.is_empty() {
            continue;
        }
        for f in range.clone() {
            if f >= 0 && (f as usize) < frame_count {
                frames[f as usize].keys_down.insert(note.pitch);
            }
        }
        let on = range.start;
        if on >= 0 && (on as usize) < frame_count {
            let slot = &mut frames[on as usize].onset_velocity[note.pitch as usize & 127];
            *slot = (*slot).max(note.velocity.max(1));
        }
    }
    for (frame, class) in frames.iter_mut().zip(frame_classes(beats, frame_count)) {
        frame.metric = class;
    }
    frames
}

/// Sustain state per frame from the pedal timeline.
pub fn apply_sustain(frames: &mut [FrameInput], changes: &[crate::input::midi::PedalChange]) {
    let mut down = false;
    let mut next = changes.iter().peekable();
    for (f, frame) in frames.iter_mut().enumerate() {
        while let Some(c) = next.peek() {
            if frame_of(c.time_s) <= f as i64 {
                down = c.down;
                next.next();
            } else {
                break;
            }
        }
        frame.sustain = down;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::metric::BeatKind;

    #[test]
    fn keyset_basics() {
        let mut k = KeySet::default();
        k.insert(0);
        k.insert(127);
        k.insert(200);
        assert!(k.contains(0) && k.contains(127) && !k.contains(5));
        assert_eq!(k.iter().collect::<Vec<_>>(), [0, 127]);
        k.remove(0);
        assert_eq!(k.len(), 1);
    }

    #[test]
    fn frames_mark_keys_onsets_and_beats() {
        let notes = [Note {
            onset_s: 0.1,
            offset_s: 0.2,
            pitch: 60,
            velocity: 70,
            channel: 0,
            track: 0,
        }];
        let beats = [
            Beat {
                time_s: 0.0,
                kind: BeatKind::Downbeat,
            },
            Beat {
                time_s: 0.5,
                kind: BeatKind::Beat,
            },
        ];
        let frames = frames_from_notes(&notes, &beats, 20);
        assert_eq!(frames.len(), 20);
        assert!((3..6).all(|f| frames[f].keys_down.contains(60)));
        assert!(!frames[6].keys_down.contains(60) && !frames[2].keys_down.contains(60));
        assert_eq!(frames[3].onset_velocity[60], 70);
        assert!(!frames[4].has_onset());
        assert_eq!(frames[0].metric, MetricClass::Downbeat);
        assert_eq!(frames[15].metric, MetricClass::Beat);
    }

    #[test]
    fn the_authors_framing_drops_sub_frame_notes_and_truncates_the_end() {
        let note = |onset_s: f64, offset_s: f64| Note {
            onset_s,
            offset_s,
            pitch: 60,
            velocity: 70,
            channel: 0,
            track: 0,
        };
        // 1.00..1.01 s lies within frame 30; 0.1..0.2 s is frames 3..6 either way.
        let notes = [note(0.1, 0.2), note(1.0, 1.01)];
        assert_eq!(Framing::AtLeastOneFrame.frame_count(&notes), 31);
        assert_eq!(Framing::Authors2019.frame_count(&notes), 30);
        assert_eq!(Framing::Authors2019.note_frames(&notes[1]), 30..30);
        assert_eq!(Framing::Authors2019.note_frames(&notes[0]), 3..6);
        let frames = frames_from_notes_framed(&notes, &[], 31, Framing::Authors2019);
        assert!(!frames[30].keys_down.contains(60) && !frames[30].has_onset());
        assert!(frames[5].keys_down.contains(60) && frames[3].has_onset());
        let frames = frames_from_notes(&notes, &[], 31);
        assert!(frames[30].keys_down.contains(60) && frames[30].has_onset());
    }
}
