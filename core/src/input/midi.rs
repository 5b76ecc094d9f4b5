//! Notes, sustain pedal and the tempo map, read from standard MIDI files with `midly`.
//!
//! Every track is merged by default; [`TrackSelection::FirstInstrument`] reads only the first
//! instrument, exactly as the authors' code does through pretty_midi
//! ([`crate::input::authors_midi`]). Time is resolved through the file's tempo map (or SMPTE
//! time division).

use std::path::{Path, PathBuf};

use midly::{MetaMessage, MidiMessage, Smf, Timing, TrackEventKind};

use super::time::frame_of;

use crate::input::authors_midi;

/// One played note.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Note {
    /// Key-down time in seconds.
    pub onset_s: f64,
    /// Key-up time in seconds (>= onset).
    pub offset_s: f64,
    /// MIDI key number 0..=127.
    pub pitch: u8,
    /// Strike velocity 1..=127.
    pub velocity: u8,
    /// MIDI channel 0..=15.
    pub channel: u8,
    /// Index of the track the note came from.
    pub track: u16,
}

impl Note {
    /// Frames the key is down: `[onset frame, offset frame)`, at least the onset frame.
    pub fn frames(&self) -> std::ops::Range<i64> {
        let on = frame_of(self.onset_s);
        let off = frame_of(self.offset_s).max(on + 1);
        on..off
    }
}

/// A change of the sustain pedal (CC64; value >= 64 = down).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PedalChange {
    /// Time of the change in seconds.
    pub time_s: f64,
    /// Pedal state after the change.
    pub down: bool,
    /// MIDI channel of the controller message.
    pub channel: u8,
}

/// A time signature taking effect at a point of the file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimeSignatureChange {
    /// Position in ticks.
    pub tick: u64,
    /// Position in seconds.
    pub time_s: f64,
    /// Beats per bar as written (e.g. 6 in 6/8).
    pub numerator: u8,
    /// Note value of a written beat (e.g. 8 in 6/8).
    pub denominator: u16,
}

/// Maps ticks to seconds through tempo changes (or a fixed SMPTE rate).
#[derive(Clone, Debug, PartialEq)]
pub struct TempoMap {
    /// Ticks per quarter note; `None` for SMPTE time division.
    pub ticks_per_quarter: Option<u16>,
    /// Seconds per tick for SMPTE files.
    smpte_s_per_tick: f64,
    /// Tempo segments `(start tick, start seconds, seconds per tick)`, sorted.
    segments: Vec<(u64, f64, f64)>,
}

impl TempoMap {
    fn metrical(ticks_per_quarter: u16, mut changes: Vec<(u64, u32)>) -> Self {
        changes.sort_by_key(|c| c.0);
        // Seconds per tick as pretty_midi computes it (60 / (bpm * resolution)), so frame
        // boundaries fall exactly where the authors' code puts them.
        let scale = |us: u32| 60.0 / ((6e7 / us as f64) * ticks_per_quarter as f64);
        let mut segments: Vec<(u64, f64, f64)> = vec![(0, 0.0, scale(500_000))];
        for (tick, us) in changes {
            let &(t0, s0, scale0) = segments.last().expect("never empty");
            if tick == t0 {
                segments.pop();
                segments.push((tick, s0, scale(us)));
            } else {
                segments.push((tick, s0 + scale0 * (tick - t0) as f64, scale(us)));
            }
        }
        TempoMap {
            ticks_per_quarter: Some(ticks_per_quarter),
            smpte_s_per_tick: 0.0,
            segments,
        }
    }

    /// A map from tempo segments `(start tick, seconds per tick)` sorted by tick, the first at
    /// tick 0, each segment's start time accumulated from the one before (as pretty_midi's
    /// tick-to-time table is).
    pub(crate) fn from_tick_scales(ticks_per_quarter: u16, scales: &[(u64, f64)]) -> Self {
        let mut segments: Vec<(u64, f64, f64)> = Vec::with_capacity(scales.len());
        for &(tick, scale) in scales {
            let start_s = segments
                .last()
                .map_or(0.0, |&(t0, s0, scale0)| s0 + scale0 * (tick - t0) as f64);
            segments.push((tick, start_s, scale));
        }
        TempoMap {
            ticks_per_quarter: Some(ticks_per_quarter),
            smpte_s_per_tick: 0.0,
            segments,
        }
    }

    /// A map at one constant tempo, 480 ticks per quarter (for pieces made in memory).
    pub fn constant_bpm(bpm: f64) -> Self {
        let us = (60e6 / bpm.max(1.0)).round() as u32;
        TempoMap::metrical(480, vec![(0, us)])
    }

    fn smpte(s_per_tick: f64) -> Self {
        TempoMap {
            ticks_per_quarter: None,
            smpte_s_per_tick: s_per_tick,
            segments: Vec::new(),
        }
    }

    /// Seconds at a tick position.
    pub fn seconds_at(&self, tick: u64) -> f64 {
        if self.ticks_per_quarter.is_none() {
            return tick as f64 * self.smpte_s_per_tick;
        }
        let i = self
            .segments
            .partition_point(|s| s.0 <= tick)
            .saturating_sub(1);
        let (t0, s0, scale) = self.segments[i];
        s0 + scale * (tick - t0) as f64
    }

    /// Quarter notes per minute at a tick position (`None` for SMPTE files).
    pub fn bpm_at(&self, tick: u64) -> Option<f64> {
        let tpq = self.ticks_per_quarter? as f64;
        let i = self
            .segments
            .partition_point(|s| s.0 <= tick)
            .saturating_sub(1);
        Some(60.0 / (self.segments[i].2 * tpq))
    }
}

/// Which tracks to read notes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TrackSelection {
    /// Every note of every track (the default).
    #[default]
    All,
    /// Only the first instrument, read as the authors' code reads it (pretty_midi 0.2.8
    /// `instruments[0]`, see [`crate::input::authors_midi`]): the (program, channel, track)
    /// group of the file's first note-off, tempo from track 0, unreleased and zero-length
    /// notes dropped.
    FirstInstrument,
}

/// Everything the engine needs from a MIDI file.
#[derive(Clone, Debug, PartialEq)]
pub struct Performance {
    /// Notes sorted by onset, then pitch.
    pub notes: Vec<Note>,
    /// Sustain pedal changes sorted by time.
    pub sustain: Vec<PedalChange>,
    /// The file's tempo map.
    pub tempo_map: TempoMap,
    /// Time signatures sorted by tick (empty if the file has none).
    pub time_signatures: Vec<TimeSignatureChange>,
    /// Time of the last event in seconds.
    pub end_s: f64,
    /// Number of tracks in the file.
    pub track_count: usize,
}

impl Performance {
    /// Length in frames: up to the end of the last note (as the authors' code counts).
    pub fn frame_count(&self) -> usize {
        self.notes
            .iter()
            .map(|n| n.frames().end)
            .max()
            .unwrap_or(0)
            .max(0) as usize
    }
}

/// Why a MIDI file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum MidiError {
    /// The file could not be opened or read.
    #[error("{path}: cannot read MIDI file: {source}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The bytes are not a valid standard MIDI file.
    #[error("{path}: not a valid MIDI file: {reason}")]
    Invalid {
        /// File that failed.
        path: PathBuf,
        /// What the parser found.
        reason: String,
    },
    /// The file parsed but holds no notes.
    #[error("{path}: the MIDI file has no notes")]
    NoNotes {
        /// File that failed.
        path: PathBuf,
    },
}

/// Reads a MIDI file from disk.
pub fn read_midi_file(path: &Path, selection: TrackSelection) -> Result<Performance, MidiError> {
    let bytes = std::fs::read(path).map_err(|source| MidiError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_midi(&bytes, selection).map_err(|e| e.with_path(path))
}

impl MidiError {
    fn with_path(self, path: &Path) -> Self {
        match self {
            MidiError::Invalid { reason, .. } => MidiError::Invalid {
                path: path.to_owned(),
                reason,
            },
            MidiError::NoNotes { .. } => MidiError::NoNotes {
                path: path.to_owned(),
            },
            other => other,
        }
    }
}

/// A raw event of the merged timeline.
struct TimedEvent {
    tick: u64,
    track: u16,
    kind: EventKind,
}

enum EventKind {
    NoteOn { channel: u8, key: u8, velocity: u8 },
    NoteOff { channel: u8, key: u8 },
    Sustain { channel: u8, down: bool },
    Program { channel: u8, program: u8 },
    Other,
}

/// Parses MIDI bytes (`path` in errors is left empty; [`read_midi_file`] fills it).
pub fn parse_midi(bytes: &[u8], selection: TrackSelection) -> Result<Performance, MidiError> {
    let invalid = |reason: String| MidiError::Invalid {
        path: PathBuf::new(),
        reason,
    };
    if bytes.is_empty() {
        return Err(invalid("the file is empty".into()));
    }
    let smf = Smf::parse(bytes).map_err(|e| invalid(e.to_string()))?;
    check_chunks_complete(bytes).map_err(invalid)?;

    let mut tempo_changes = Vec::new();
    let mut raw_time_signatures = Vec::new();
    let mut events = Vec::new();
    for (track_index, track) in smf.tracks.iter().enumerate() {
        let track_index = track_index as u16;
        let mut tick = 0u64;
        for event in track {
            tick += event.delta.as_int() as u64;
            let kind = match event.kind {
                TrackEventKind::Meta(MetaMessage::Tempo(us)) => {
                    if us.as_int() > 0 {
                        tempo_changes.push((tick, us.as_int()));
                    }
                    EventKind::Other
                }
                TrackEventKind::Meta(MetaMessage::TimeSignature(num, den_pow, _, _)) => {
                    if num > 0 && den_pow < 16 {
                        raw_time_signatures.push((tick, num, 1u16 << den_pow));
                    }
                    EventKind::Other
                }
                TrackEventKind::Midi { channel, message } => {
                    let channel = channel.as_int();
                    match message {
                        MidiMessage::NoteOn { key, vel } if vel.as_int() > 0 => EventKind::NoteOn {
                            channel,
                            key: key.as_int(),
                            velocity: vel.as_int(),
                        },
                        MidiMessage::NoteOn { key, .. } | MidiMessage::NoteOff { key, .. } => {
                            EventKind::NoteOff {
                                channel,
                                key: key.as_int(),
                            }
                        }
                        MidiMessage::Controller { controller, value }
                            if controller.as_int() == 64 =>
                        {
                            EventKind::Sustain {
                                channel,
                                down: value.as_int() >= 64,
                            }
                        }
                        MidiMessage::ProgramChange { program } => EventKind::Program {
                            channel,
                            program: program.as_int(),
                        },
                        _ => EventKind::Other,
                    }
                }
                _ => EventKind::Other,
            };
            events.push(TimedEvent {
                tick,
                track: track_index,
                kind,
            });
        }
    }
    // Stable: events at one tick keep their track and file order.
    events.sort_by_key(|e| e.tick);

    let tempo_map = match smf.header.timing {
        Timing::Metrical(tpq) if tpq.as_int() > 0 => match selection {
            TrackSelection::All => TempoMap::metrical(tpq.as_int(), tempo_changes),
            TrackSelection::FirstInstrument => authors_midi::tempo_map(&smf, tpq.as_int()),
        },
        Timing::Metrical(_) => return Err(invalid("time division of 0 ticks per quarter".into())),
        Timing::Timecode(fps, subframes) => {
            if subframes == 0 {
                return Err(invalid("SMPTE time division with 0 ticks per frame".into()));
            }
            TempoMap::smpte(1.0 / (fps.as_f32() as f64 * subframes as f64))
        }
    };
    raw_time_signatures.sort_by_key(|t| t.0);
    let time_signatures = raw_time_signatures
        .into_iter()
        .map(|(tick, numerator, denominator)| TimeSignatureChange {
            tick,
            time_s: tempo_map.seconds_at(tick),
            numerator,
            denominator,
        })
        .collect();

    let (notes, sustain, end_tick) = match selection {
        TrackSelection::All => pair_notes(&events, &tempo_map, None),
        TrackSelection::FirstInstrument => match authors_midi::first_instrument(&smf, &tempo_map) {
            Some(first) => {
                // The pedal of the instrument's track and channel, and the file's last tick.
                let group = Some((first.track, first.channel, first.program));
                let (_, sustain, end_tick) = pair_notes(&events, &tempo_map, group);
                let mut notes = first.notes;
                sort_notes(&mut notes);
                (notes, sustain, end_tick)
            }
            None => (Vec::new(), Vec::new(), 0),
        },
    };
    if notes.is_empty() {
        return Err(MidiError::NoNotes {
            path: PathBuf::new(),
        });
    }
    Ok(Performance {
        notes,
        sustain,
        end_s: tempo_map.seconds_at(end_tick),
        tempo_map,
        time_signatures,
        track_count: smf.tracks.len(),
    })
}

/// midly accepts a file whose last chunk is cut short; a cut file must be an error here.
fn check_chunks_complete(bytes: &[u8]) -> Result<(), String> {
    let mut pos = 0usize;
    while pos + 8 <= bytes.len() {
        let len = u32::from_be_bytes([
            bytes[pos + 4],
            bytes[pos + 5],
            bytes[pos + 6],
            bytes[pos + 7],
        ]);
        let end = pos + 8 + len as usize;
        if end > bytes.len() {
            let id = String::from_utf8_lossy(&bytes[pos..pos + 4]).into_owned();
            return Err(format!(
                "the file is truncated: chunk '{id}' at byte {pos} needs {len} bytes, {} remain",
                bytes.len() - pos - 8
            ));
        }
        pos = end;
    }
    Ok(())
}

/// Pairs note-ons with note-offs, tracks the pedal, and finds the last tick.
fn pair_notes(
    events: &[TimedEvent],
    tempo_map: &TempoMap,
    keep: Option<(u16, u8, u8)>,
) -> (Vec<Note>, Vec<PedalChange>, u64) {
    // Open notes per (track, channel, key): (start tick, velocity).
    let mut open: std::collections::HashMap<(u16, u8, u8), Vec<(u64, u8)>> = Default::default();
    let mut program = vec![
        [0u8; 16];
        events
            .iter()
            .map(|e| e.track as usize + 1)
            .max()
            .unwrap_or(0)
    ];
    let mut notes = Vec::new();
    let mut sustain = Vec::new();
    let mut end_tick = 0u64;
    let close =
        |notes: &mut Vec<Note>, track: u16, channel: u8, key: u8, start: u64, vel: u8, end: u64| {
            notes.push(Note {
                onset_s: tempo_map.seconds_at(start),
                offset_s: tempo_map.seconds_at(end),
                pitch: key,
                velocity: vel,
                channel,
                track,
            });
        };
    let kept =
        |track: u16, channel: u8, program: u8| keep.is_none_or(|k| k == (track, channel, program));
    for e in events {
        end_tick = end_tick.max(e.tick);
        match e.kind {
            EventKind::Program {
                channel,
                program: p,
            } => {
                program[e.track as usize][channel as usize] = p;
            }
            EventKind::NoteOn {
                channel,
                key,
                velocity,
            } => {
                if !kept(
                    e.track,
                    channel,
                    program[e.track as usize][channel as usize],
                ) {
                    continue;
                }
                let stack = open.entry((e.track, channel, key)).or_default();
                // A key struck again before its note-off: the earlier note ends here.
                let (still_open, ended): (Vec<_>, Vec<_>) =
                    stack.drain(..).partition(|&(start, _)| start == e.tick);
                for (start, vel) in ended {
                    close(&mut notes, e.track, channel, key, start, vel, e.tick);
                }
                *stack = still_open;
                stack.push((e.tick, velocity));
            }
            EventKind::NoteOff { channel, key } => {
                let Some(stack) = open.get_mut(&(e.track, channel, key)) else {
                    continue;
                };
                // As pretty_midi: a note-off does not end a note struck at the same tick.
                let (still_open, ended): (Vec<_>, Vec<_>) =
                    stack.drain(..).partition(|&(start, _)| start == e.tick);
                for (start, vel) in ended {
                    close(&mut notes, e.track, channel, key, start, vel, e.tick);
                }
                *stack = still_open;
            }
            EventKind::Sustain { channel, down } => {
                if keep.is_none_or(|k| k.0 == e.track && k.1 == channel) {
                    sustain.push(PedalChange {
                        time_s: tempo_map.seconds_at(e.tick),
                        down,
                        channel,
                    });
                }
            }
            EventKind::Other => {}
        }
    }
    // Notes never released end with the file rather than being lost.
    for ((track, channel, key), stack) in open {
        for (start, vel) in stack {
            close(
                &mut notes,
                track,
                channel,
                key,
                start,
                vel,
                end_tick.max(start),
            );
        }
    }
    sort_notes(&mut notes);
    (notes, sustain, end_tick)
}

/// Sorts notes by onset, then pitch, then track (stable).
fn sort_notes(notes: &mut [Note]) {
    notes.sort_by(|a, b| {
        a.onset_s
            .total_cmp(&b.onset_s)
            .then(a.pitch.cmp(&b.pitch))
            .then(a.track.cmp(&b.track))
    });
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    use crate::hostile::{smf_with, END_OF_TRACK as END};

    #[test]
    fn running_status_and_velocity_zero_note_off() {
        // 480 tpq, 120 bpm default: 1 quarter = 0.5 s. Running status after the first note-on.
        let mut t = vec![
            0x00, 0x90, 60, 100, 0x83, 0x60, 60, 0, 0x00, 64, 90, 0x83, 0x60, 64, 0,
        ];
        t.extend(END);
        let p = parse_midi(&smf_with(0, [0x01, 0xE0], &[t]), TrackSelection::All).unwrap();
        assert_eq!(p.notes.len(), 2);
        assert_eq!(
            (p.notes[0].pitch, p.notes[0].onset_s, p.notes[0].offset_s),
            (60, 0.0, 0.5)
        );
        assert_eq!(
            (p.notes[1].pitch, p.notes[1].onset_s, p.notes[1].offset_s),
            (64, 0.5, 1.0)
        );
        assert_eq!(p.notes[1].velocity, 90);
    }

    #[test]
    fn tempo_change_and_format_1_merge() {
        // Track 0: tempo 1 s per quarter after one quarter at 120 bpm.
        let mut t0 = vec![0x83, 0x60, 0xFF, 0x51, 0x03, 0x0F, 0x42, 0x40];
        t0.extend(END);
        let mut t1 = vec![0x87, 0x40, 0x91, 67, 80, 0x83, 0x60, 0x81, 67, 0];
        t1.extend(END);
        let p = parse_midi(&smf_with(1, [0x01, 0xE0], &[t0, t1]), TrackSelection::All).unwrap();
        let n = p.notes[0];
        // Onset at tick 960: 0.5 s + 1 quarter at 1 s = 1.5 s; offset 1 quarter later.
        assert!((n.onset_s - 1.5).abs() < 1e-12 && (n.offset_s - 2.5).abs() < 1e-12);
        assert_eq!((n.channel, n.track), (1, 1));
        assert_eq!(p.tempo_map.bpm_at(2000), Some(60.0));
    }

    #[test]
    fn restruck_key_ends_the_earlier_note() {
        let mut t = vec![
            0x00, 0x90, 60, 100, 0x81, 0x70, 0x90, 60, 50, 0x81, 0x70, 0x80, 60, 0,
        ];
        t.extend(END);
        let p = parse_midi(&smf_with(0, [0x01, 0xE0], &[t]), TrackSelection::All).unwrap();
        assert_eq!(p.notes.len(), 2);
        assert_eq!((p.notes[0].onset_s, p.notes[0].offset_s), (0.0, 0.25));
        assert_eq!(
            (p.notes[1].onset_s, p.notes[1].offset_s, p.notes[1].velocity),
            (0.25, 0.5, 50)
        );
    }

    #[test]
    fn smpte_division() {
        // 25 fps x 40 subframes = 1000 ticks per second.
        let mut t = vec![0x00, 0x90, 60, 100, 0x87, 0x68, 0x80, 60, 0];
        t.extend(END);
        let p = parse_midi(&smf_with(0, [0xE7, 40], &[t]), TrackSelection::All).unwrap();
        assert!((p.notes[0].offset_s - 1.0).abs() < 1e-12);
    }

    #[test]
    fn sustain_pedal_and_first_instrument() {
        let mut t1 = vec![
            0x00, 0xB0, 64, 127, 0x00, 0x90, 60, 100, 0x83, 0x60, 0x80, 60, 0, 0x00, 0xB0, 64, 0,
        ];
        t1.extend(END);
        let mut t2 = vec![0x00, 0x91, 72, 100, 0x83, 0x60, 0x81, 72, 0];
        t2.extend(END);
        let bytes = smf_with(1, [0x01, 0xE0], &[t1, t2]);
        let all = parse_midi(&bytes, TrackSelection::All).unwrap();
        assert_eq!(all.notes.len(), 2);
        assert_eq!(all.sustain.len(), 2);
        assert!(all.sustain[0].down && !all.sustain[1].down);
        let first = parse_midi(&bytes, TrackSelection::FirstInstrument).unwrap();
        assert_eq!(first.notes.len(), 1);
        assert_eq!(first.notes[0].pitch, 60);
    }

    #[test]
    fn note_frames_cover_onset_even_when_short() {
        let n = Note {
            onset_s: 1.0,
            offset_s: 1.01,
            pitch: 60,
            velocity: 1,
            channel: 0,
            track: 0,
        };
        assert_eq!(n.frames(), 30..31);
        let n = Note {
            onset_s: 0.1,
            offset_s: 0.2,
            ..n
        };
        assert_eq!(n.frames(), 3..6);
        assert_eq!(frame_of(0.1), 3);
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        assert!(matches!(
            parse_midi(b"", TrackSelection::All),
            Err(MidiError::Invalid { .. })
        ));
        assert!(parse_midi(b"garbage bytes that are not midi", TrackSelection::All).is_err());
        let mut t = vec![0x00, 0x90, 60, 100, 0x83, 0x60, 0x80, 60, 0];
        t.extend(END);
        let bytes = smf_with(0, [0x01, 0xE0], &[t]);
        for cut in 1..bytes.len() {
            assert!(
                parse_midi(&bytes[..cut], TrackSelection::All).is_err(),
                "cut at {cut}"
            );
        }
        let empty = smf_with(0, [0x01, 0xE0], &[END.to_vec()]);
        assert!(matches!(
            parse_midi(&empty, TrackSelection::All),
            Err(MidiError::NoNotes { .. })
        ));
        // Random bytes behind a valid header never panic.
        let mut rng = 12345u64;
        for _ in 0..200 {
            let mut junk = smf_with(0, [0x01, 0xE0], &[vec![0; 64]]);
            for b in junk.iter_mut().skip(22) {
                rng = rng
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                *b = (rng >> 33) as u8;
            }
            let _ = parse_midi(&junk, TrackSelection::All);
        }
    }
}
