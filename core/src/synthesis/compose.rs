//! A small seeded composer of piano pieces, so the project has MIDI it may redistribute: the
//! default model's training data and the built-in demo piece come from here.
//!
//! Rules: a key and tempo per piece, a meter from 4/4, 3/4, 2/4 and 6/8; per phrase a
//! right-hand texture (a melody that moves mostly by step over the scale, with leaps, held
//! notes and rests; the melody in octaves or over chords; scale runs; arpeggios over two
//! octaves) and a left-hand accompaniment pattern (block chords, Alberti bass, waltz bass,
//! broken octaves, a walking line, wide arpeggios, stride) over a chord progression; each
//! hand's register moved by octaves from phrase to phrase (both hands up or down the keyboard
//! together, or apart), so the music covers the keyboard as real repertoire does and not only
//! the middle; phrase-level dynamics and a little rubato and timing noise; the sustain pedal
//! changed with each chord in some phrases; now and then a phrase leaves one hand silent.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::input::metric::{Beat, BeatKind, Meter};
use crate::input::midi::{Note, PedalChange};

/// A generated piece: notes, pedal, beats and its meter.
#[derive(Clone, Debug)]
pub struct Composition {
    /// Notes sorted by onset; track 0 = right hand, track 1 = left hand.
    pub notes: Vec<Note>,
    /// Sustain pedal changes.
    pub sustain: Vec<PedalChange>,
    /// Beats as performed (with rubato).
    pub beats: Vec<Beat>,
    /// The meter of the piece.
    pub meter: Meter,
    /// Nominal tempo in beats per minute.
    pub bpm: f64,
    /// Length in seconds.
    pub duration_s: f64,
}

/// Major-scale steps; minor pieces lower the third, sixth and seventh.
const MAJOR: [i32; 7] = [0, 2, 4, 5, 7, 9, 11];
const MINOR: [i32; 7] = [0, 2, 3, 5, 7, 8, 10];
/// Chord roots as scale degrees for a few common progressions.
const PROGRESSIONS: [[usize; 4]; 5] = [
    [0, 3, 4, 0],
    [0, 5, 3, 4],
    [0, 4, 5, 3],
    [1, 4, 0, 0],
    [0, 3, 1, 4],
];

#[derive(Clone, Copy)]
enum Accompaniment {
    Block,
    Alberti,
    Waltz,
    Octaves,
    Walking,
    /// The chord broken over two octaves, from the root an octave down up to the fifth and
    /// back, one note per subdivision.
    WideArpeggio,
    /// A low bass on strong beats, the chord an octave above on the others.
    Stride,
}

/// What the right hand plays in a phrase.
#[derive(Clone, Copy, PartialEq)]
enum Texture {
    /// A single line.
    Melody,
    /// The line doubled an octave below.
    MelodyOctaves,
    /// The line with a third and a fifth below each note.
    MelodyChords,
    /// Scale runs, two notes per subdivision, turning at random.
    Runs,
    /// The chord broken upward and back over two octaves.
    Arpeggio,
}

/// Octave shifts of a phrase's register, right hand then left hand, and their weights: most
/// phrases in the middle, some with both hands higher or lower, some with the hands apart.
const REGISTER_SHIFTS: [([i32; 2], u32); 6] = [
    ([0, 0], 8),
    ([1, 0], 2),
    ([1, 1], 2),
    ([-1, -1], 1),
    ([0, -1], 2),
    ([-1, 0], 1),
];

/// Composes a piece of about `duration_s` seconds from a seed.
pub fn compose(seed: u64, duration_s: f64) -> Composition {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let meter = [(4, 4), (3, 4), (2, 4), (6, 8)][rng.random_range(0..4)];
    let meter = Meter {
        numerator: meter.0,
        denominator: meter.1,
    };
    let (beats_per_bar, _) = meter.grouping();
    let bpm: f64 = rng.random_range(56.0..150.0);
    let scale = if rng.random_bool(0.7) { MAJOR } else { MINOR };
    let tonic = 60 + rng.random_range(-5..7);
    let beat_s = 60.0 / bpm;
    // Subdivisions per beat: 2 in simple meters, 3 in compound.
    let subdivisions: usize = if meter.denominator == 8 { 3 } else { 2 };

    let mut notes = Vec::new();
    let mut sustain = Vec::new();
    let mut beats = Vec::new();
    let mut t = rng.random_range(0.2..1.0);
    let mut melody_degree: i32 = rng.random_range(0..7);
    let mut bar = 0usize;
    while t < duration_s {
        // A phrase: 4 bars with one progression, one pattern and a dynamic arc.
        let progression = PROGRESSIONS[rng.random_range(0..PROGRESSIONS.len())];
        let pattern = [
            Accompaniment::Block,
            Accompaniment::Alberti,
            Accompaniment::Waltz,
            Accompaniment::Octaves,
            Accompaniment::Walking,
            Accompaniment::WideArpeggio,
            Accompaniment::Stride,
        ][rng.random_range(0..7)];
        let texture = [
            Texture::Melody,
            Texture::Melody,
            Texture::Melody,
            Texture::MelodyOctaves,
            Texture::MelodyChords,
            Texture::Runs,
            Texture::Arpeggio,
        ][rng.random_range(0..7)];
        let [rh_shift, lh_shift] = {
            let total: u32 = REGISTER_SHIFTS.iter().map(|(_, w)| w).sum();
            let mut pick = rng.random_range(0..total);
            let mut shift = [0, 0];
            for &(s, w) in &REGISTER_SHIFTS {
                if pick < w {
                    shift = s;
                    break;
                }
                pick -= w;
            }
            shift.map(|octaves| 12 * octaves)
        };
        let rh_tonic = tonic + rh_shift;
        let lh_tonic = tonic - 12 + lh_shift;
        let base_velocity: f64 = rng.random_range(45.0..95.0);
        let right_silent = rng.random_bool(0.12);
        let left_silent = !right_silent && rng.random_bool(0.12);
        let pedal = rng.random_bool(0.5);
        let tempo_scale: f64 = rng.random_range(0.9..1.1);
        let density: f64 = rng.random_range(0.5..1.0);
        for (bar_in_phrase, &root_degree) in progression.iter().enumerate() {
            let arc =
                1.0 + 0.25 * ((bar_in_phrase as f64 + 0.5) / 4.0 * std::f64::consts::PI).sin();
            let bar_beat_s = beat_s
                * tempo_scale
                * if bar_in_phrase == 3 {
                    rng.random_range(1.0..1.15)
                } else {
                    1.0
                };
            let bar_start = t;
            let chord: Vec<i32> = [0, 2, 4]
                .iter()
                .map(|d| degree_pitch(lh_tonic, &scale, root_degree as i32 + d))
                .collect();
            if pedal {
                sustain.push(PedalChange {
                    time_s: (bar_start - 0.02).max(0.0),
                    down: false,
                    channel: 0,
                });
                sustain.push(PedalChange {
                    time_s: bar_start + 0.05,
                    down: true,
                    channel: 0,
                });
            }
            for b in 0..beats_per_bar as usize {
                let kind = if b == 0 {
                    BeatKind::Downbeat
                } else {
                    BeatKind::Beat
                };
                beats.push(Beat {
                    time_s: bar_start + b as f64 * bar_beat_s,
                    kind,
                });
            }
            let steps = beats_per_bar as usize * subdivisions;
            let step_s = bar_beat_s / subdivisions as f64;
            let velocity = |rng: &mut ChaCha8Rng, accent: bool| -> u8 {
                let v = base_velocity * arc * if accent { 1.15 } else { 1.0 }
                    + rng.random_range(-8.0..8.0);
                v.clamp(15.0, 127.0) as u8
            };
            // Right hand: runs and arpeggios fill the bar; the melodies are lines over it.
            if !right_silent && matches!(texture, Texture::Runs | Texture::Arpeggio) {
                let notes_in_bar = steps * 2;
                let note_s = step_s / 2.0;
                let mut direction = if rng.random_bool(0.5) { 1 } else { -1 };
                let arpeggio = [0, 2, 4, 7, 9, 11, 14, 11, 9, 7, 4, 2];
                let start = rng.random_range(0..arpeggio.len());
                for i in 0..notes_in_bar {
                    let degree = if texture == Texture::Runs {
                        if rng.random_bool(0.15)
                            || !(-4..=16).contains(&(melody_degree + direction))
                        {
                            direction = -direction;
                        }
                        melody_degree += direction;
                        melody_degree
                    } else {
                        root_degree as i32 + arpeggio[(start + i) % arpeggio.len()]
                    };
                    let onset = bar_start + i as f64 * note_s + rng.random_range(-0.01..0.01);
                    push_note(
                        &mut notes,
                        onset,
                        note_s * 0.9,
                        degree_pitch(rh_tonic, &scale, degree),
                        velocity(&mut rng, i % (2 * subdivisions) == 0),
                        0,
                    );
                }
                melody_degree = melody_degree.clamp(-2, 14);
            } else if !right_silent {
                let mut s = 0;
                while s < steps {
                    let len = *[1usize, 1, 2, 2, 3, 4]
                        .get(rng.random_range(0..6))
                        .unwrap_or(&1);
                    let len = len.min(steps - s);
                    if rng.random_bool(density) {
                        let step: i32 = match rng.random_range(0..10) {
                            0..=5 => rng.random_range(-1..=1),
                            6..=8 => rng.random_range(-2..=2),
                            _ => rng.random_range(-5..=5),
                        };
                        melody_degree = (melody_degree + step).clamp(-2, 14);
                        let pitch = degree_pitch(rh_tonic, &scale, melody_degree);
                        let onset = bar_start + s as f64 * step_s + rng.random_range(-0.015..0.015);
                        let held = len as f64 * step_s * rng.random_range(0.6..1.0);
                        let accent = s % subdivisions == 0;
                        push_note(
                            &mut notes,
                            onset,
                            held,
                            pitch,
                            velocity(&mut rng, accent),
                            0,
                        );
                        // Voices below the line: a third now and then, or the texture's.
                        let below: &[i32] = match texture {
                            Texture::MelodyOctaves => &[-7],
                            Texture::MelodyChords => &[-2, -4],
                            _ if rng.random_bool(0.15) => &[-2],
                            _ => &[],
                        };
                        for &degrees in below {
                            push_note(
                                &mut notes,
                                onset + 0.005,
                                held,
                                degree_pitch(rh_tonic, &scale, melody_degree + degrees),
                                velocity(&mut rng, false),
                                0,
                            );
                        }
                    }
                    s += len;
                }
            }
            // Left hand: the phrase's accompaniment pattern over the chord.
            if !left_silent {
                let lh = |i: usize| chord[i % 3];
                for s in 0..steps {
                    let onset = bar_start + s as f64 * step_s + rng.random_range(-0.015..0.015);
                    let on_beat = s % subdivisions == 0;
                    let beat_index = s / subdivisions;
                    match pattern {
                        Accompaniment::Block if on_beat => {
                            for &p in &chord {
                                push_note(
                                    &mut notes,
                                    onset,
                                    bar_beat_s * 0.9,
                                    p,
                                    velocity(&mut rng, beat_index == 0),
                                    1,
                                );
                            }
                        }
                        Accompaniment::Alberti => {
                            let order = [0, 2, 1, 2];
                            push_note(
                                &mut notes,
                                onset,
                                step_s * 0.95,
                                lh(order[s % 4]),
                                velocity(&mut rng, s == 0),
                                1,
                            );
                        }
                        Accompaniment::Waltz if on_beat => {
                            if beat_index == 0 {
                                push_note(
                                    &mut notes,
                                    onset,
                                    bar_beat_s * 0.9,
                                    chord[0] - 12,
                                    velocity(&mut rng, true),
                                    1,
                                );
                            } else {
                                push_note(
                                    &mut notes,
                                    onset,
                                    bar_beat_s * 0.6,
                                    chord[1],
                                    velocity(&mut rng, false),
                                    1,
                                );
                                push_note(
                                    &mut notes,
                                    onset,
                                    bar_beat_s * 0.6,
                                    chord[2],
                                    velocity(&mut rng, false),
                                    1,
                                );
                            }
                        }
                        Accompaniment::Octaves if on_beat => {
                            let p = if beat_index % 2 == 0 {
                                chord[0] - 12
                            } else {
                                chord[0]
                            };
                            push_note(
                                &mut notes,
                                onset,
                                bar_beat_s * 0.8,
                                p,
                                velocity(&mut rng, beat_index == 0),
                                1,
                            );
                        }
                        Accompaniment::Walking if on_beat => {
                            let p = degree_pitch(
                                lh_tonic,
                                &scale,
                                root_degree as i32 + beat_index as i32 % 4,
                            );
                            push_note(
                                &mut notes,
                                onset,
                                bar_beat_s * 0.85,
                                p,
                                velocity(&mut rng, beat_index == 0),
                                1,
                            );
                        }
                        Accompaniment::WideArpeggio => {
                            let order = [-7, -3, 0, 2, 4, 2, 0, -3];
                            let degree = root_degree as i32 + order[s % order.len()];
                            push_note(
                                &mut notes,
                                onset,
                                step_s * 1.5,
                                degree_pitch(lh_tonic, &scale, degree),
                                velocity(&mut rng, s == 0),
                                1,
                            );
                        }
                        Accompaniment::Stride if on_beat => {
                            if beat_index % 2 == 0 {
                                push_note(
                                    &mut notes,
                                    onset,
                                    bar_beat_s * 0.5,
                                    chord[0] - 12,
                                    velocity(&mut rng, true),
                                    1,
                                );
                            } else {
                                for &p in &chord {
                                    push_note(
                                        &mut notes,
                                        onset,
                                        bar_beat_s * 0.5,
                                        p + 12,
                                        velocity(&mut rng, false),
                                        1,
                                    );
                                }
                            }
                        }
                        _ => {}
                    }
                }
            }
            t = bar_start + beats_per_bar as f64 * bar_beat_s;
            bar += 1;
        }
    }
    if sustain.last().is_some_and(|p| p.down) {
        sustain.push(PedalChange {
            time_s: t,
            down: false,
            channel: 0,
        });
    }
    notes.sort_by(|a, b| a.onset_s.total_cmp(&b.onset_s).then(a.pitch.cmp(&b.pitch)));
    let _ = bar;
    Composition {
        notes,
        sustain,
        beats,
        meter,
        bpm,
        duration_s: t,
    }
}

fn degree_pitch(tonic: i32, scale: &[i32; 7], degree: i32) -> i32 {
    let octave = degree.div_euclid(7);
    let step = scale[degree.rem_euclid(7) as usize];
    tonic + 12 * octave + step
}

/// Adds a note, its pitch moved by octaves onto the 88 keys.
fn push_note(
    notes: &mut Vec<Note>,
    onset_s: f64,
    held_s: f64,
    pitch: i32,
    velocity: u8,
    track: u16,
) {
    let onset_s = onset_s.max(0.0);
    let mut pitch = pitch;
    while pitch > 108 {
        pitch -= 12;
    }
    while pitch < 21 {
        pitch += 12;
    }
    let pitch = pitch as u8;
    notes.push(Note {
        onset_s,
        offset_s: onset_s + held_s.max(0.03),
        pitch,
        velocity: velocity.max(1),
        channel: track as u8,
        track,
    });
}

/// Eighth notes at 120 bpm in 4/4, one per `(quarter, key)`: a file with known beat positions
/// for tests of score following, written by the same encoder as the composer's pieces.
pub fn eighths_at_quarters(notes: &[(u32, u8)]) -> Composition {
    const QUARTER_S: f64 = 0.5;
    let notes: Vec<Note> = notes
        .iter()
        .map(|&(quarter, key)| Note {
            onset_s: quarter as f64 * QUARTER_S,
            offset_s: (quarter as f64 + 0.5) * QUARTER_S,
            pitch: key,
            velocity: 100,
            channel: 0,
            track: 0,
        })
        .collect();
    let duration_s = notes.iter().map(|n| n.offset_s).fold(0.0, f64::max);
    Composition {
        notes,
        sustain: Vec::new(),
        beats: Vec::new(),
        meter: Meter {
            numerator: 4,
            denominator: 4,
        },
        bpm: 120.0,
        duration_s,
    }
}

/// Encodes a composition as a standard MIDI file (format 1: a tempo track, right hand, left
/// hand), at 480 ticks per quarter and the nominal tempo; rubato is kept in the tick times.
pub fn to_midi_bytes(piece: &Composition) -> Vec<u8> {
    use midly::num::{u15, u24, u28, u4, u7};
    use midly::{
        Format, Header, MetaMessage, MidiMessage, Smf, Timing, TrackEvent, TrackEventKind,
    };
    const TPQ: u16 = 480;
    // Ticks per second at the nominal tempo, in quarter notes.
    let quarter_s = 60.0 / piece.bpm
        * if piece.meter.denominator == 8 {
            1.5
        } else {
            1.0
        };
    let ticks = |t: f64| (t / quarter_s * TPQ as f64).round().max(0.0) as u64;
    let tempo_us = (quarter_s * 1e6).round() as u32;
    let den_pow = piece.meter.denominator.trailing_zeros() as u8;
    let mut tempo_track = vec![
        (
            0u64,
            TrackEventKind::Meta(MetaMessage::Tempo(u24::new(tempo_us))),
        ),
        (
            0,
            TrackEventKind::Meta(MetaMessage::TimeSignature(
                piece.meter.numerator,
                den_pow,
                24,
                8,
            )),
        ),
    ];
    let first_beat = piece.beats.first().map_or(0.0, |b| b.time_s);
    if first_beat > 0.0 {
        // Keep bars aligned: the first bar starts at the first downbeat.
        tempo_track[1].0 = ticks(first_beat);
    }
    let mut hands: [Vec<(u64, TrackEventKind)>; 2] = [Vec::new(), Vec::new()];
    for n in &piece.notes {
        let hand = &mut hands[(n.track as usize).min(1)];
        let channel = u4::new(n.track.min(1) as u8);
        let key = u7::new(n.pitch.min(127));
        hand.push((
            ticks(n.onset_s),
            TrackEventKind::Midi {
                channel,
                message: MidiMessage::NoteOn {
                    key,
                    vel: u7::new(n.velocity.min(127)),
                },
            },
        ));
        hand.push((
            ticks(n.offset_s).max(ticks(n.onset_s) + 1),
            TrackEventKind::Midi {
                channel,
                message: MidiMessage::NoteOff {
                    key,
                    vel: u7::new(0),
                },
            },
        ));
    }
    for p in &piece.sustain {
        let value = if p.down { 127 } else { 0 };
        hands[1].push((
            ticks(p.time_s),
            TrackEventKind::Midi {
                channel: u4::new(1),
                message: MidiMessage::Controller {
                    controller: u7::new(64),
                    value: u7::new(value),
                },
            },
        ));
    }
    let to_track = |mut events: Vec<(u64, TrackEventKind<'static>)>| {
        // Note-offs before note-ons at the same tick, so a repeated key is released first.
        events.sort_by_key(|(t, e)| {
            (
                *t,
                matches!(
                    e,
                    TrackEventKind::Midi {
                        message: MidiMessage::NoteOn { .. },
                        ..
                    }
                ),
            )
        });
        let mut last = 0u64;
        let mut track: Vec<TrackEvent<'static>> = events
            .into_iter()
            .map(|(t, kind)| {
                let delta = u28::new((t - last).min(0x0FFF_FFFF) as u32);
                last = t;
                TrackEvent { delta, kind }
            })
            .collect();
        track.push(TrackEvent {
            delta: u28::new(0),
            kind: TrackEventKind::Meta(MetaMessage::EndOfTrack),
        });
        track
    };
    let [right, left] = hands;
    let smf = Smf {
        header: Header::new(Format::Parallel, Timing::Metrical(u15::new(TPQ))),
        tracks: vec![to_track(tempo_track), to_track(right), to_track(left)],
    };
    let mut out = Vec::new();
    smf.write_std(&mut out)
        .expect("writing to memory cannot fail");
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::midi::{parse_midi, TrackSelection};

    #[test]
    fn seeded_and_plausible() {
        let a = compose(3, 30.0);
        let b = compose(3, 30.0);
        assert_eq!(a.notes, b.notes);
        assert_ne!(compose(4, 30.0).notes, a.notes);
        assert!(
            a.duration_s >= 30.0 && a.notes.len() > 40,
            "{} notes",
            a.notes.len()
        );
        assert!(a
            .notes
            .iter()
            .all(|n| (21..=108).contains(&n.pitch) && n.offset_s > n.onset_s));
        assert!(a.beats.windows(2).all(|w| w[1].time_s > w[0].time_s));
        assert_eq!(a.beats[0].kind, BeatKind::Downbeat);
    }

    #[test]
    fn midi_round_trip_keeps_notes() {
        let piece = compose(11, 20.0);
        let perf = parse_midi(&to_midi_bytes(&piece), TrackSelection::All).unwrap();
        assert_eq!(perf.notes.len(), piece.notes.len());
        let tick_s = 60.0 / piece.bpm / 480.0 * 1.5;
        for (a, b) in perf.notes.iter().zip(&piece.notes) {
            assert!((a.onset_s - b.onset_s).abs() <= tick_s, "{a:?} vs {b:?}");
        }
        assert_eq!(perf.track_count, 3);
    }
}
