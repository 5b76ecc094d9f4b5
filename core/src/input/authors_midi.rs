//! A MIDI file read as the authors' code reads it: the notes of `instruments[0]` of
//! pretty_midi 0.2.8 (on mido 1.2.9), the reader of their 2019 script, which
//! [`TrackSelection::FirstInstrument`](crate::input::midi::TrackSelection) and `--compat-2019` use.
//!
//! pretty_midi differs from this crate's own reading of a file in ways that change the
//! authors' frame count and piano roll (checked against pretty_midi 0.2.8 on the files of
//! `tests/reference/multitrack`):
//! - tempo comes from track 0 alone; a tempo event at tick 0 replaces the 120 bpm default, a
//!   later one equal to the tempo before it is ignored (so times after it round as one segment);
//! - an instrument is a (program, channel, track) group, created when its first note is
//!   *released*, and the program is the channel's program at the note-off: `instruments[0]` is
//!   the group of the first note-off that ends a note, in the first track that has one;
//! - a note-off ends every earlier note-on of its key (a key struck twice gives two notes
//!   ending together), but not a note-on of the same tick: a note of zero length is dropped;
//! - a note never released is dropped (it does not last to the end of the file);
//! - events behind a track's end-of-track event still count (mido reads the whole chunk, as
//!   midly does);
//! - drums (channel 9) are an instrument like any other.
//!
//! SMPTE time division is the one case not followed: mido reads the division as a negative
//! tick count and the authors' code fails on such files, so their real time is used.

use midly::{MetaMessage, MidiMessage, Smf, TrackEventKind};

use crate::input::midi::{Note, TempoMap};

/// The authors' `instruments[0]`: its notes (in note-off order, as pretty_midi lists them)
/// and which group of the file it is.
#[derive(Clone, Debug, PartialEq)]
pub struct FirstInstrument {
    /// The instrument's notes.
    pub notes: Vec<Note>,
    /// Track the instrument's notes are in.
    pub track: u16,
    /// MIDI channel 0..=15.
    pub channel: u8,
    /// General MIDI program of the group.
    pub program: u8,
}

/// pretty_midi's seconds per tick for a tempo in microseconds per quarter:
/// `60 / ((6e7 / tempo) * resolution)`, in this order so that times round the same.
fn tick_scale(tempo_us: u32, ticks_per_quarter: u16) -> f64 {
    60.0 / ((6e7 / tempo_us as f64) * ticks_per_quarter as f64)
}

/// The tempo map pretty_midi builds for a metrical file: track 0's tempo events only.
pub fn tempo_map(smf: &Smf, ticks_per_quarter: u16) -> TempoMap {
    let mut scales = vec![(0u64, tick_scale(500_000, ticks_per_quarter))];
    if let Some(track) = smf.tracks.first() {
        let mut tick = 0u64;
        for event in track {
            tick += event.delta.as_int() as u64;
            let TrackEventKind::Meta(MetaMessage::Tempo(us)) = event.kind else {
                continue;
            };
            // A tempo of 0 divides by zero in pretty_midi; skip it as this crate's reader does.
            if us.as_int() == 0 {
                continue;
            }
            let scale = tick_scale(us.as_int(), ticks_per_quarter);
            if tick == 0 {
                scales = vec![(0, scale)];
            } else if scale != scales.last().expect("never empty").1 {
                scales.push((tick, scale));
            }
        }
    }
    TempoMap::from_tick_scales(ticks_per_quarter, &scales)
}

/// The notes of pretty_midi's `instruments[0]`, timed by `tempo_map`; `None` when no note of
/// the file is ever released (pretty_midi then has no instrument and the authors' code fails).
pub fn first_instrument(smf: &Smf, tempo_map: &TempoMap) -> Option<FirstInstrument> {
    for (track_index, track) in smf.tracks.iter().enumerate() {
        let track_index = track_index as u16;
        // Open note-ons per (channel, key): (tick, velocity), in file order.
        let mut open: std::collections::HashMap<(u8, u8), Vec<(u64, u8)>> = Default::default();
        let mut program = [0u8; 16];
        let mut first: Option<FirstInstrument> = None;
        let mut tick = 0u64;
        for event in track {
            tick += event.delta.as_int() as u64;
            let TrackEventKind::Midi { channel, message } = event.kind else {
                continue;
            };
            let channel = channel.as_int();
            let key = match message {
                MidiMessage::ProgramChange { program: p } => {
                    program[channel as usize] = p.as_int();
                    continue;
                }
                MidiMessage::NoteOn { key, vel } if vel.as_int() > 0 => {
                    open.entry((channel, key.as_int()))
                        .or_default()
                        .push((tick, vel.as_int()));
                    continue;
                }
                MidiMessage::NoteOn { key, .. } | MidiMessage::NoteOff { key, .. } => key.as_int(),
                _ => continue,
            };
            let Some(notes_on) = open.remove(&(channel, key)) else {
                continue;
            };
            let (keep, close): (Vec<_>, Vec<_>) =
                notes_on.into_iter().partition(|&(start, _)| start == tick);
            let group = (program[channel as usize], channel);
            for (start, velocity) in &close {
                let instrument = first.get_or_insert_with(|| FirstInstrument {
                    notes: Vec::new(),
                    track: track_index,
                    channel,
                    program: group.0,
                });
                if (instrument.program, instrument.channel) == group {
                    instrument.notes.push(Note {
                        onset_s: tempo_map.seconds_at(*start),
                        offset_s: tempo_map.seconds_at(tick),
                        pitch: key,
                        velocity: *velocity,
                        channel,
                        track: track_index,
                    });
                }
            }
            // pretty_midi keeps the same-tick note-ons only when the note-off also ended an
            // earlier note; a lone note-on of this tick is forgotten.
            if !close.is_empty() && !keep.is_empty() {
                open.insert((channel, key), keep);
            }
        }
        if first.is_some() {
            return first;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hostile::smf_with;

    const END: [u8; 4] = [0x00, 0xFF, 0x2F, 0x00];

    fn read(tracks: &[Vec<u8>]) -> Option<FirstInstrument> {
        let bytes = smf_with(1, [0x01, 0xE0], tracks);
        let smf = Smf::parse(&bytes).unwrap();
        let map = tempo_map(&smf, 480);
        first_instrument(&smf, &map)
    }

    fn times(first: &FirstInstrument) -> Vec<(u8, f64, f64)> {
        let mut t: Vec<_> = first
            .notes
            .iter()
            .map(|n| (n.pitch, n.onset_s, n.offset_s))
            .collect();
        t.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        t
    }

    #[test]
    fn the_first_instrument_is_the_first_released_and_unreleased_notes_are_dropped() {
        // Channel 1 strikes at 0 and releases at 2 quarters; channel 0 strikes at 0.5 quarter
        // and releases at 1: channel 0 is instruments[0]. A key never released is dropped.
        let mut t = vec![
            0x00, 0x91, 36, 90, // ch 1 on
            0x81, 0x70, 0x90, 60, 80, // +240: ch 0 on
            0x00, 0x90, 61, 80, // ch 0 on, never released
            0x81, 0x70, 0x80, 60, 0, // +240: ch 0 off
            0x83, 0x60, 0x81, 36, 0, // +480: ch 1 off
        ];
        t.extend(END);
        let first = read(&[END.to_vec(), t]).unwrap();
        assert_eq!((first.track, first.channel, first.program), (1, 0, 0));
        assert_eq!(times(&first), [(60, 0.25, 0.5)]);
    }

    #[test]
    fn program_at_the_note_off_decides_the_instrument() {
        // Note 60 is released after a program change: it belongs to program 5, not to
        // instruments[0] (program 0, whose first note 62 ended earlier).
        let mut t = vec![
            0x00, 0x90, 62, 80, 0x60, 0x80, 62, 0, // 0..96
            0x00, 0x90, 60, 80, // 96: on
            0x60, 0xC0, 5, // 192: program 5
            0x60, 0x80, 60, 0, // 288: off (program 5)
            0x00, 0x90, 64, 80, 0x60, 0x80, 64, 0, // 288..384 (program 5)
            0x00, 0xC0, 0, 0x00, 0x90, 65, 80, 0x60, 0x80, 65, 0, // 384..480 (program 0)
        ];
        t.extend(END);
        let first = read(&[t]).unwrap();
        assert_eq!(first.program, 0);
        assert_eq!(
            times(&first).iter().map(|n| n.0).collect::<Vec<_>>(),
            [62, 65]
        );
    }

    #[test]
    fn restruck_keys_end_together_and_zero_length_notes_are_dropped() {
        let mut t = vec![
            0x00, 0x90, 60, 80, // 0: on
            0x81, 0x70, 0x90, 60, 70, // 240: on again
            0x81, 0x70, 0x80, 60, 0, // 480: off ends both
            0x00, 0x90, 62, 80, 0x00, 0x80, 62, 0, // 480: zero length, dropped
            0x00, 0x90, 64, 80, // 480: on
            0x81, 0x70, 0x90, 64, 80, // 720: on
            0x00, 0x80, 64, 0, // 720: off ends the first, keeps the one of this tick
            0x81, 0x70, 0x80, 64, 0, // 960: off ends the second
        ];
        t.extend(END);
        let first = read(&[t]).unwrap();
        assert_eq!(
            times(&first),
            [
                (60, 0.0, 0.5),
                (60, 0.25, 0.5),
                (64, 0.5, 0.75),
                (64, 0.75, 1.0)
            ]
        );
    }

    #[test]
    fn tempo_from_track_0_only_and_repeats_ignored() {
        // Track 0: 60 bpm at tick 0 (replaces 120), 60 again at 480 (ignored), 120 at 960.
        let mut t0 = vec![
            0x00, 0xFF, 0x51, 0x03, 0x0F, 0x42, 0x40, // 0: 1 s per quarter
            0x83, 0x60, 0xFF, 0x51, 0x03, 0x0F, 0x42, 0x40, // 480: the same
            0x83, 0x60, 0xFF, 0x51, 0x03, 0x07, 0xA1, 0x20, // 960: 0.5 s per quarter
        ];
        t0.extend(END);
        // Track 1: a tempo event pretty_midi ignores, and a note from 1 to 3 quarters.
        let mut t1 = vec![
            0x00, 0xFF, 0x51, 0x03, 0x01, 0x86, 0xA0, // 0: 0.1 s per quarter (ignored)
            0x83, 0x60, 0x90, 60, 80, // 480
            0x87, 0x40, 0x80, 60, 0, // 1440
        ];
        t1.extend(END);
        let bytes = smf_with(1, [0x01, 0xE0], &[t0, t1]);
        let smf = Smf::parse(&bytes).unwrap();
        let map = tempo_map(&smf, 480);
        assert_eq!(map.bpm_at(700), Some(60.0));
        assert_eq!(map.bpm_at(1000), Some(120.0));
        let first = first_instrument(&smf, &map).unwrap();
        let [(pitch, onset_s, offset_s)] = times(&first)[..] else {
            panic!("one note expected: {first:?}");
        };
        assert_eq!(pitch, 60);
        assert!((onset_s - 1.0).abs() < 1e-12 && (offset_s - 2.5).abs() < 1e-12);
    }

    #[test]
    fn no_released_note_means_no_instrument() {
        let mut t = vec![0x00, 0x90, 60, 80, 0x00, 0x80, 60, 0, 0x00, 0x90, 61, 80];
        t.extend(END);
        assert_eq!(read(&[t]), None);
    }
}
