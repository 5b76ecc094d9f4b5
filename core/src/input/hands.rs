//! Which hand plays each note: a per-note left/right assignment.
//!
//! Used by the procedural performer to drive each wrist, and meant as the per-note "hand
//! hint" input of later models, so the rules are the same offline and live:
//!
//! 1. **By part.** When exactly two tracks carry notes (or, failing that, exactly two MIDI
//!    channels), each is one hand: the part with the lower mean pitch is the left hand.
//! 2. **By pitch with hysteresis** otherwise, with [`HandSplitter`]:
//!    - notes starting together (within [`CHORD_WINDOW_S`]) form a chord and are split at one
//!      pitch, so a chord's lower notes go left, its upper notes right, and repeated pitches
//!      share a hand;
//!    - the split point moves: it sits midway between the two hands' recent pitch centres,
//!      which follow each hand's notes, and a note may cross it by
//!      [`HYSTERESIS_SEMITONES`] before the crossing costs anything, so a melody dipping
//!      under middle C stays in its hand;
//!    - a hand spans at most [`MAX_SPAN_SEMITONES`] (an octave and a half, keys still held
//!      included) and plays at most [`MAX_NOTES_PER_HAND`] notes at once when the chord
//!      allows it; a split that breaks these is only chosen when every split does;
//!    - a hand idle for [`IDLE_RELAX_S`] drifts back toward its home register.
//!
//! [`HandSplitter`] is the streaming form (fixed-size state, never allocates): it assigns a
//! hand to each onset as it arrives, per frame ([`HandSplitter::assign_frame`]), per note
//! event ([`HandSplitter::note_on`]) or per chord ([`HandSplitter::assign_chord`]).
//! [`assign_hands`] applies the file-level rules to a whole note list.

use serde::{Deserialize, Serialize};

use crate::input::frames::{FrameInput, KeySet};
use crate::input::metric::Beat;
use crate::input::midi::Note;

/// Notes whose onsets fall within this window of a chord's first onset belong to the chord.
pub const CHORD_WINDOW_S: f64 = 0.035;

/// Widest span one hand is given when another split avoids it: an octave and a half.
pub const MAX_SPAN_SEMITONES: u8 = 18;

/// Most notes one hand is given at once when another split avoids it.
pub const MAX_NOTES_PER_HAND: usize = 5;

/// How far a note may cross the split point before the crossing costs anything.
pub const HYSTERESIS_SEMITONES: f32 = 3.0;

/// After this long without a note, a hand's pitch centre relaxes toward its home register.
pub const IDLE_RELAX_S: f64 = 2.0;

/// Home pitch centres `[left, right]`: an octave below and above middle C.
pub const HOME_PITCH: [f32; 2] = [48.0, 72.0];

/// Cost per semitone a hand spans beyond [`MAX_SPAN_SEMITONES`].
const SPAN_COST: f32 = 10.0;
/// Cost per note a hand plays beyond [`MAX_NOTES_PER_HAND`].
const CROWD_COST: f32 = 20.0;
/// Cost per semitone one hand's new notes cross the other hand's held keys.
const CROSS_COST: f32 = 4.0;
/// Cost per semitone between a note and its hand's pitch centre.
const CENTRE_COST: f32 = 0.15;
/// Cost per semitone between a note and its hand's previous note (melodic continuity).
const LAST_NOTE_COST: f32 = 0.2;
/// Share of the way a hand's centre moves toward each new chord part it plays.
const CENTRE_RATE: f32 = 0.5;
/// Time constant of the idle relaxation toward [`HOME_PITCH`], s.
const RELAX_TIME_S: f64 = 2.0;
/// Smallest gap kept between the left and the right pitch centres, semitones.
const MIN_CENTRE_GAP: f32 = 7.0;

/// One of the player's hands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Hand {
    /// The left hand (lower notes, usually).
    Left = 0,
    /// The right hand (higher notes, usually).
    Right = 1,
}

impl Hand {
    /// Both hands, left first (the order of every `[_; 2]` indexed by hand).
    pub const BOTH: [Hand; 2] = [Hand::Left, Hand::Right];

    /// 0 for the left hand, 1 for the right: the index into `[_; 2]` arrays.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The other hand.
    pub fn other(self) -> Hand {
        match self {
            Hand::Left => Hand::Right,
            Hand::Right => Hand::Left,
        }
    }
}

/// A hand for every note, in the order of `notes`: by part when the file has one track (or
/// channel) per hand, else by pitch with the [`HandSplitter`] rules (see the module doc).
pub fn assign_hands(notes: &[Note]) -> Vec<Hand> {
    split_by_part(notes).unwrap_or_else(|| split_by_pitch(notes))
}

/// The hands by part: `Some` when exactly two tracks hold notes (else exactly two channels)
/// and their mean pitches differ; the lower part is the left hand.
pub fn split_by_part(notes: &[Note]) -> Option<Vec<Hand>> {
    two_part_split(notes, |n| n.track as u32)
        .or_else(|| two_part_split(notes, |n| n.channel as u32))
}

fn two_part_split(notes: &[Note], part_of: impl Fn(&Note) -> u32) -> Option<Vec<Hand>> {
    // (part, pitch sum, count) for at most two parts.
    let mut parts: [(u32, f64, usize); 2] = [(0, 0.0, 0); 2];
    let mut found = 0;
    for note in notes {
        let part = part_of(note);
        let slot = match parts[..found].iter().position(|p| p.0 == part) {
            Some(i) => i,
            None if found < 2 => {
                parts[found].0 = part;
                found += 1;
                found - 1
            }
            None => return None,
        };
        parts[slot].1 += note.pitch as f64;
        parts[slot].2 += 1;
    }
    if found != 2 {
        return None;
    }
    let mean = |i: usize| parts[i].1 / parts[i].2 as f64;
    if mean(0) == mean(1) {
        return None;
    }
    let left_part = if mean(0) < mean(1) {
        parts[0].0
    } else {
        parts[1].0
    };
    Some(
        notes
            .iter()
            .map(|n| {
                if part_of(n) == left_part {
                    Hand::Left
                } else {
                    Hand::Right
                }
            })
            .collect(),
    )
}

/// The hands by pitch alone: [`HandSplitter`] over the notes' chords, keys still held
/// counting toward each hand's span.
pub fn split_by_pitch(notes: &[Note]) -> Vec<Hand> {
    let mut order: Vec<usize> = (0..notes.len()).collect();
    order.sort_by(|&a, &b| {
        notes[a]
            .onset_s
            .total_cmp(&notes[b].onset_s)
            .then(notes[a].pitch.cmp(&notes[b].pitch))
    });
    let mut hands = vec![Hand::Right; notes.len()];
    let mut splitter = HandSplitter::new();
    // Notes still held: (offset, pitch, hand).
    let mut sounding: Vec<(f64, u8, Hand)> = Vec::new();
    let mut pitches: Vec<u8> = Vec::new();
    let mut chord_hands: Vec<Hand> = Vec::new();
    let mut start = 0;
    while start < order.len() {
        let chord_time_s = notes[order[start]].onset_s;
        let mut end = start + 1;
        while end < order.len() && notes[order[end]].onset_s - chord_time_s <= CHORD_WINDOW_S {
            end += 1;
        }
        sounding.retain(|&(offset_s, _, _)| offset_s > chord_time_s + CHORD_WINDOW_S);
        let mut held: [Option<(u8, u8)>; 2] = [None; 2];
        for &(_, pitch, hand) in &sounding {
            held[hand.index()] = Some(widen(held[hand.index()], pitch));
        }
        pitches.clear();
        pitches.extend(order[start..end].iter().map(|&i| notes[i].pitch));
        chord_hands.clear();
        chord_hands.resize(pitches.len(), Hand::Right);
        splitter.assign_chord(chord_time_s, &pitches, held, &mut chord_hands);
        for (&i, &hand) in order[start..end].iter().zip(&chord_hands) {
            hands[i] = hand;
            sounding.push((notes[i].offset_s, notes[i].pitch, hand));
        }
        start = end;
    }
    hands
}

fn widen(range: Option<(u8, u8)>, pitch: u8) -> (u8, u8) {
    match range {
        Some((lo, hi)) => (lo.min(pitch), hi.max(pitch)),
        None => (pitch, pitch),
    }
}

fn keyset_range(keys: KeySet) -> Option<(u8, u8)> {
    if keys.is_empty() {
        return None;
    }
    Some((
        keys.0.trailing_zeros() as u8,
        127 - keys.0.leading_zeros() as u8,
    ))
}

/// Streaming hand assignment with a moving split point (the rules of the module doc).
///
/// Fixed-size and `Copy`; no method allocates, so it runs on a plugin worker thread, and a
/// copy can be run ahead over known future frames without disturbing the original.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandSplitter {
    /// Recent pitch centre of each hand `[left, right]`, which the split point follows.
    centre_pitch: [f32; 2],
    /// Most recent pitch each hand played, for melodic continuity.
    last_pitch: [f32; 2],
    /// Time of each hand's most recent onset (`-inf` before any), s.
    last_onset_s: [f64; 2],
    /// Time of the most recent call, for the idle relaxation, s.
    last_update_s: f64,
    /// Keys down that this splitter gave to each hand, for the frame and event interfaces.
    held: [KeySet; 2],
}

impl Default for HandSplitter {
    fn default() -> Self {
        Self::new()
    }
}

impl HandSplitter {
    /// A splitter with both hands at home, split at middle C.
    pub fn new() -> Self {
        HandSplitter {
            centre_pitch: HOME_PITCH,
            last_pitch: HOME_PITCH,
            last_onset_s: [f64::NEG_INFINITY; 2],
            last_update_s: f64::NEG_INFINITY,
            held: [KeySet::default(); 2],
        }
    }

    /// Forgets everything (transport jump, new piece).
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// The current split point as a (fractional) MIDI pitch.
    pub fn split_pitch(&self) -> f32 {
        0.5 * (self.centre_pitch[0] + self.centre_pitch[1])
    }

    /// The recent pitch centre of a hand.
    pub fn centre_pitch(&self, hand: Hand) -> f32 {
        self.centre_pitch[hand.index()]
    }

    /// Keys down that the frame or event interface gave to a hand.
    pub fn held_keys(&self, hand: Hand) -> KeySet {
        self.held[hand.index()]
    }

    /// Assigns a hand to each note of one chord (notes starting together at `time_s`),
    /// written to `out` in the order of `pitches` (`out` must be at least as long).
    /// `held` is the range of keys each hand `[left, right]` still holds from earlier
    /// notes (`None` = free), which counts toward its span. Does not allocate.
    pub fn assign_chord(
        &mut self,
        time_s: f64,
        pitches: &[u8],
        held: [Option<(u8, u8)>; 2],
        out: &mut [Hand],
    ) {
        assert!(out.len() >= pitches.len(), "one output slot per pitch");
        self.relax(time_s);
        // Distinct pitches ascending, with their counts: a split is a threshold between them.
        let mut count = [0u16; 128];
        for &p in pitches {
            count[(p & 127) as usize] += 1;
        }
        let mut distinct = [0u8; 128];
        let mut n = 0;
        for (p, &c) in count.iter().enumerate() {
            if c > 0 {
                distinct[n] = p as u8;
                n += 1;
            }
        }
        if n == 0 {
            return;
        }
        let distinct = &distinct[..n];
        let mut best_k = 0;
        let mut best_cost = f32::INFINITY;
        for k in 0..=n {
            let cost = self.split_cost(&distinct[..k], &distinct[k..], &count, held);
            if cost < best_cost {
                best_cost = cost;
                best_k = k;
            }
        }
        // Pitches below the threshold go left.
        let threshold = if best_k < n { distinct[best_k] } else { 128 };
        for (p, slot) in pitches.iter().zip(out.iter_mut()) {
            *slot = if (p & 127) < threshold {
                Hand::Left
            } else {
                Hand::Right
            };
        }
        for (hand, part) in [
            (Hand::Left, &distinct[..best_k]),
            (Hand::Right, &distinct[best_k..]),
        ] {
            let (Some(&lo), Some(&hi)) = (part.first(), part.last()) else {
                continue;
            };
            let h = hand.index();
            let centre = 0.5 * (lo as f32 + hi as f32);
            self.centre_pitch[h] += CENTRE_RATE * (centre - self.centre_pitch[h]);
            self.last_pitch[h] = centre;
            self.last_onset_s[h] = time_s;
        }
        self.keep_centres_apart();
    }

    /// Frame interface: assigns the onsets of one frame and remembers which hand holds each
    /// key. Returns the left hand's keys among the frame's keys down and onsets; every other
    /// such key is the right hand's. Keys found down without an onset seen (the stream
    /// started mid-note) go by the split point. Does not allocate.
    pub fn assign_frame(&mut self, time_s: f64, frame: &FrameInput) -> KeySet {
        let mut onsets = KeySet::default();
        let mut pitches = [0u8; 128];
        let mut n = 0;
        for (key, &v) in frame.onset_velocity.iter().enumerate() {
            if v > 0 {
                onsets.insert(key as u8);
                pitches[n] = key as u8;
                n += 1;
            }
        }
        let down = KeySet(frame.keys_down.0 | onsets.0);
        // Released keys leave their hand; struck keys are assigned afresh.
        for held in self.held.iter_mut() {
            held.0 &= frame.keys_down.0 & !onsets.0;
        }
        let orphans = down.0 & !onsets.0 & !self.held[0].0 & !self.held[1].0;
        if orphans != 0 {
            let split = self.split_pitch();
            for key in KeySet(orphans).iter() {
                let hand = if (key as f32) < split {
                    Hand::Left
                } else {
                    Hand::Right
                };
                self.held[hand.index()].insert(key);
            }
        }
        if n > 0 {
            let held = [keyset_range(self.held[0]), keyset_range(self.held[1])];
            let mut hands = [Hand::Right; 128];
            self.assign_chord(time_s, &pitches[..n], held, &mut hands[..n]);
            for (&key, &hand) in pitches[..n].iter().zip(&hands[..n]) {
                self.held[hand.index()].insert(key);
            }
        } else {
            self.relax(time_s);
        }
        self.held[0]
    }

    /// Event interface: assigns a hand to one note-on as it arrives. Keys still held count
    /// toward each hand's span, the earlier notes of a chord arriving note by note included.
    /// Pair with [`HandSplitter::note_off`]. Does not allocate.
    pub fn note_on(&mut self, time_s: f64, pitch: u8) -> Hand {
        let pitch = pitch & 127;
        for held in self.held.iter_mut() {
            held.remove(pitch);
        }
        let held = [keyset_range(self.held[0]), keyset_range(self.held[1])];
        let mut hand = [Hand::Right];
        self.assign_chord(time_s, &[pitch], held, &mut hand);
        self.held[hand[0].index()].insert(pitch);
        hand[0]
    }

    /// Event interface: a key was released.
    pub fn note_off(&mut self, pitch: u8) {
        for held in self.held.iter_mut() {
            held.remove(pitch & 127);
        }
    }

    /// Cost of giving `left` to the left hand and `right` to the right (both ascending).
    fn split_cost(
        &self,
        left: &[u8],
        right: &[u8],
        count: &[u16; 128],
        held: [Option<(u8, u8)>; 2],
    ) -> f32 {
        let split = self.split_pitch();
        let mut cost = 0.0;
        for (h, part) in [left, right].into_iter().enumerate() {
            let mut range = held[h];
            let mut notes = 0usize;
            for &p in part {
                let pf = p as f32;
                let c = count[p as usize] as f32;
                // Crossing the split point beyond the hysteresis band.
                let over = if h == 0 {
                    pf - (split + HYSTERESIS_SEMITONES)
                } else {
                    (split - HYSTERESIS_SEMITONES) - pf
                };
                cost += c * over.max(0.0);
                cost += c * CENTRE_COST * (pf - self.centre_pitch[h]).abs();
                cost += c * LAST_NOTE_COST * (pf - self.last_pitch[h]).abs();
                range = Some(widen(range, p));
                notes += count[p as usize] as usize;
            }
            if let Some((lo, hi)) = range {
                cost += SPAN_COST * (hi - lo).saturating_sub(MAX_SPAN_SEMITONES) as f32;
            }
            cost += CROWD_COST * notes.saturating_sub(MAX_NOTES_PER_HAND) as f32;
        }
        // New notes of one hand crossing keys the other hand holds.
        if let (Some(&top), Some((other_lo, _))) = (left.last(), held[1]) {
            cost += CROSS_COST * top.saturating_sub(other_lo) as f32;
        }
        if let (Some(&bottom), Some((_, other_hi))) = (right.first(), held[0]) {
            cost += CROSS_COST * other_hi.saturating_sub(bottom) as f32;
        }
        cost
    }

    /// Idle hands drift back toward their home register.
    fn relax(&mut self, time_s: f64) {
        let elapsed_s = time_s - self.last_update_s;
        self.last_update_s = time_s;
        if !(elapsed_s.is_finite() && elapsed_s > 0.0) {
            return;
        }
        let mut moved = false;
        let rate = (1.0 - (-elapsed_s / RELAX_TIME_S).exp()) as f32;
        for ((centre, home), last_onset_s) in self
            .centre_pitch
            .iter_mut()
            .zip(HOME_PITCH)
            .zip(self.last_onset_s)
        {
            if time_s - last_onset_s > IDLE_RELAX_S {
                *centre += rate * (home - *centre);
                moved = true;
            }
        }
        if moved {
            self.keep_centres_apart();
        }
    }

    /// The hands cannot share a register: the idle (or less recent) hand gives way.
    fn keep_centres_apart(&mut self) {
        let [left, right] = self.centre_pitch;
        if right - left >= MIN_CENTRE_GAP {
            return;
        }
        if self.last_onset_s[0] >= self.last_onset_s[1] {
            self.centre_pitch[1] = left + MIN_CENTRE_GAP;
        } else {
            self.centre_pitch[0] = right - MIN_CENTRE_GAP;
        }
    }
}

/// One frame with the hand of each key: the piano-roll record plus a left-hand key mask.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct HandedFrame {
    /// Keys, onsets, metric class and pedal of the frame.
    pub frame: FrameInput,
    /// Keys (down or struck) that the left hand plays; every other key is the right hand's.
    pub left_keys: KeySet,
}

impl HandedFrame {
    /// The keys (down or struck) of one hand.
    pub fn keys(&self, hand: Hand) -> KeySet {
        let mut all = self.frame.keys_down;
        for (key, &v) in self.frame.onset_velocity.iter().enumerate() {
            if v > 0 {
                all.insert(key as u8);
            }
        }
        match hand {
            Hand::Left => KeySet(all.0 & self.left_keys.0),
            Hand::Right => KeySet(all.0 & !self.left_keys.0),
        }
    }
}

/// Frame records for a whole piece with each key's hand from `hands` (one per note, as
/// [`assign_hands`] returns). A key that both hands hold in one frame counts as the left's.
pub fn handed_frames(
    notes: &[Note],
    hands: &[Hand],
    beats: &[Beat],
    frame_count: usize,
) -> Vec<HandedFrame> {
    assert_eq!(notes.len(), hands.len(), "one hand per note");
    let frames = crate::input::frames::frames_from_notes(notes, beats, frame_count);
    let mut out: Vec<HandedFrame> = frames
        .into_iter()
        .map(|frame| HandedFrame {
            frame,
            left_keys: KeySet::default(),
        })
        .collect();
    for (note, &hand) in notes.iter().zip(hands) {
        if hand != Hand::Left {
            continue;
        }
        for f in note.frames() {
            if f >= 0 && (f as usize) < frame_count {
                out[f as usize].left_keys.insert(note.pitch);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn note(onset_s: f64, pitch: u8) -> Note {
        Note {
            onset_s,
            offset_s: onset_s + 0.2,
            pitch,
            velocity: 80,
            channel: 0,
            track: 0,
        }
    }

    #[test]
    fn two_tracks_split_by_part_lower_is_left() {
        let mut notes = vec![note(0.0, 72), note(0.0, 50), note(0.5, 74), note(0.5, 62)];
        notes[1].track = 2;
        notes[3].track = 2;
        notes[0].track = 1;
        notes[2].track = 1;
        // Track 2 has the lower mean even though one of its notes is above middle C.
        let hands = assign_hands(&notes);
        assert_eq!(hands, [Hand::Right, Hand::Left, Hand::Right, Hand::Left]);
        // Two channels in one track work the same way.
        let mut by_channel = notes.clone();
        for n in by_channel.iter_mut() {
            n.channel = if n.track == 2 { 3 } else { 0 };
            n.track = 0;
        }
        assert_eq!(assign_hands(&by_channel), hands);
        // Three parts: back to pitch.
        notes[0].track = 5;
        assert!(split_by_part(&notes).is_none());
    }

    #[test]
    fn chords_split_once_and_respect_the_span() {
        let mut s = HandSplitter::new();
        let mut out = [Hand::Left; 6];
        // A wide chord: 36 43 48 | 64 67 72.
        s.assign_chord(0.0, &[72, 36, 64, 48, 67, 43], [None; 2], &mut out);
        assert_eq!(
            out,
            [
                Hand::Right,
                Hand::Left,
                Hand::Right,
                Hand::Left,
                Hand::Right,
                Hand::Left
            ]
        );
        // Repeated pitches of one chord share a hand.
        let mut out = [Hand::Left; 3];
        s.assign_chord(1.0, &[60, 60, 61], [None; 2], &mut out);
        assert_eq!(out[0], out[1]);
        // Two notes three octaves apart are never one hand.
        let mut out = [Hand::Left; 2];
        s.assign_chord(2.0, &[84, 48], [None; 2], &mut out);
        assert_eq!(out, [Hand::Right, Hand::Left]);
    }

    #[test]
    fn split_point_moves_with_a_melody_and_has_hysteresis() {
        // Left hand holds a low pattern; right hand melody descends below middle C.
        let mut notes = Vec::new();
        for i in 0..16 {
            let t = i as f64 * 0.25;
            notes.push(note(t, 36 + (i % 4) as u8 * 2));
            notes.push(note(t + 0.1, 67 - i as u8));
        }
        let hands = assign_hands(&notes);
        for (n, h) in notes.iter().zip(&hands) {
            let expected = if n.pitch < 45 {
                Hand::Left
            } else {
                Hand::Right
            };
            assert_eq!(*h, expected, "pitch {} at {}", n.pitch, n.onset_s);
        }
        // The melody reached 52 with the right hand, far below the initial split at 60.
        assert!(notes
            .iter()
            .zip(&hands)
            .any(|(n, h)| n.pitch == 52 && *h == Hand::Right));
    }

    #[test]
    fn held_keys_count_toward_the_span() {
        // 56 is below the split at middle C: the left hand's, unless the left still holds 36
        // (a span of 20 semitones), when the right hand takes it.
        let mut out = [Hand::Right];
        HandSplitter::new().assign_chord(0.0, &[56], [None, None], &mut out);
        assert_eq!(out[0], Hand::Left);
        HandSplitter::new().assign_chord(0.0, &[56], [Some((36, 36)), None], &mut out);
        assert_eq!(out[0], Hand::Right);
        HandSplitter::new().assign_chord(0.0, &[56], [Some((40, 40)), None], &mut out);
        assert_eq!(out[0], Hand::Left, "a span of 16 is allowed");
    }

    #[test]
    fn streaming_frames_and_events_agree_with_offline_rules() {
        let notes: Vec<Note> = (0..40)
            .map(|i| {
                note(
                    i as f64 * 0.2,
                    if i % 2 == 0 {
                        40 + (i % 7) as u8
                    } else {
                        70 - (i % 5) as u8
                    },
                )
            })
            .collect();
        let offline = assign_hands(&notes);
        let mut s = HandSplitter::new();
        let events: Vec<Hand> = notes
            .iter()
            .map(|n| {
                let h = s.note_on(n.onset_s, n.pitch);
                s.note_off(n.pitch);
                h
            })
            .collect();
        assert_eq!(events, offline);
        // Frame by frame.
        let frames = crate::input::frames::frames_from_notes(&notes, &[], 250);
        let mut s = HandSplitter::new();
        for (f, frame) in frames.iter().enumerate() {
            let left = s.assign_frame(f as f64 / 30.0, frame);
            for (n, h) in notes.iter().zip(&offline) {
                if n.frames().start == f as i64 {
                    assert_eq!(left.contains(n.pitch), *h == Hand::Left, "note {n:?}");
                }
            }
        }
    }

    #[test]
    fn handed_frames_mark_left_keys() {
        let notes = [note(0.0, 40), note(0.0, 70)];
        let frames = handed_frames(&notes, &[Hand::Left, Hand::Right], &[], 10);
        assert!(frames[0].left_keys.contains(40) && !frames[0].left_keys.contains(70));
        assert_eq!(frames[0].keys(Hand::Right).iter().collect::<Vec<_>>(), [70]);
        assert!(frames[9].keys(Hand::Left).is_empty());
    }
}
