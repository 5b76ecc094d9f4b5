//! Metric structure: beat and downbeat times, and the per-frame class of the paper's metric
//! matrix (downbeat, other beat, no beat).
//!
//! Sources in order of preference: an ASAP beat annotation file, the MIDI file's tempo map and
//! time signatures, a constant tempo and meter, or none (the paper's ablation, rows all zero).

use std::path::{Path, PathBuf};

use crate::input::midi::Performance;
use crate::input::time::FPS;

/// Whether a beat starts a bar.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BeatKind {
    /// First beat of a bar.
    Downbeat,
    /// Any other beat (pick-up beats included).
    Beat,
}

/// One beat in performance time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Beat {
    /// Time of the beat in seconds.
    pub time_s: f64,
    /// Downbeat or other beat.
    pub kind: BeatKind,
}

/// The class of a frame in the metric matrix; the discriminant is its row.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MetricClass {
    /// A downbeat falls on this frame.
    Downbeat = 0,
    /// Another beat falls on this frame.
    Beat = 1,
    /// No beat on this frame.
    #[default]
    NoBeat = 2,
}

impl MetricClass {
    /// Row of the one-hot 3 x 60 metric matrix.
    pub fn row(self) -> usize {
        self as usize
    }
}

/// A time signature as the user writes it (`4/4`, `6/8`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Meter {
    /// Written beats per bar.
    pub numerator: u8,
    /// Written beat unit.
    pub denominator: u16,
}

impl Meter {
    /// Felt beats per bar and written units per felt beat: compound meters (6/8, 9/8, 12/8,
    /// 6/4...) group three units into one beat, so 6/8 has 2 beats and 9/8 has 3.
    pub fn grouping(self) -> (u32, u32) {
        let n = self.numerator as u32;
        if n > 3 && n % 3 == 0 && self.denominator >= 4 && n != 3 {
            (n / 3, 3)
        } else {
            (n.max(1), 1)
        }
    }
}

impl std::str::FromStr for Meter {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("'{s}' is not a meter like 4/4 or 6/8");
        let (n, d) = s.split_once('/').ok_or_else(bad)?;
        let numerator: u8 = n.trim().parse().map_err(|_| bad())?;
        let denominator: u16 = d.trim().parse().map_err(|_| bad())?;
        if numerator == 0 || !denominator.is_power_of_two() || denominator > 64 {
            return Err(bad());
        }
        Ok(Meter {
            numerator,
            denominator,
        })
    }
}

/// Why a beat annotation file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum MetricError {
    /// The file could not be read.
    #[error("{path}: cannot read beat annotations: {source}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// A line does not follow `time <TAB> time <TAB> label`.
    #[error("{path}:{line}: {reason}")]
    BadLine {
        /// File that failed.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with the line.
        reason: String,
    },
    /// The file has no beats at all.
    #[error("{path}: no beats in the annotation file")]
    Empty {
        /// File that failed.
        path: PathBuf,
    },
}

/// Reads an ASAP annotation file: `time_s <TAB> time_s <TAB> b|db|bR[,timesig[,keysig]]`.
pub fn read_asap_annotations(path: &Path) -> Result<Vec<Beat>, MetricError> {
    let text = std::fs::read_to_string(path).map_err(|source| MetricError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_asap_annotations(&text).map_err(|(line, reason)| match line {
        0 => MetricError::Empty {
            path: path.to_owned(),
        },
        line => MetricError::BadLine {
            path: path.to_owned(),
            line,
            reason,
        },
    })
}

/// Latest beat time accepted in an annotation file (a day; pieces are capped far below).
pub const MAX_BEAT_TIME_S: f64 = 86_400.0;

/// Parses ASAP annotation text; errors are `(line, reason)`, line 0 = no beats.
pub fn parse_asap_annotations(text: &str) -> Result<Vec<Beat>, (usize, String)> {
    let mut beats: Vec<Beat> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split('\t').collect();
        if fields.len() < 3 {
            return Err((
                line_no,
                format!(
                    "expected 'time<TAB>time<TAB>label', found '{}'",
                    line.escape_debug()
                ),
            ));
        }
        let time_s: f64 = fields[0]
            .trim()
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite() && *t >= 0.0)
            .ok_or_else(|| {
                (
                    line_no,
                    format!("'{}' is not a time in seconds", fields[0].escape_debug()),
                )
            })?;
        if time_s != 0.0 && !time_s.is_normal() {
            return Err((line_no, format!("time {time_s:e} s is subnormal")));
        }
        if time_s > MAX_BEAT_TIME_S {
            return Err((
                line_no,
                format!("time {time_s} s is beyond {MAX_BEAT_TIME_S} s (a day)"),
            ));
        }
        let label = fields[2].trim().split(',').next().unwrap_or("");
        let kind = match label {
            "db" => BeatKind::Downbeat,
            "b" | "bR" => BeatKind::Beat,
            other => {
                return Err((
                    line_no,
                    format!(
                        "unknown beat label '{}' (b, db or bR)",
                        other.escape_debug()
                    ),
                ))
            }
        };
        if let Some(prev) = beats.last() {
            if time_s <= prev.time_s {
                let how = if time_s == prev.time_s {
                    "repeats"
                } else {
                    "goes backwards"
                };
                return Err((
                    line_no,
                    format!(
                        "time {time_s} s {how} (previous beat at {} s): beat times must increase",
                        prev.time_s
                    ),
                ));
            }
        }
        beats.push(Beat { time_s, kind });
    }
    if beats.is_empty() {
        return Err((0, "no beats".into()));
    }
    Ok(beats)
}

/// Most beats taken from a tempo map (two hours at 8,000 beats per minute); a file whose tempo
/// map gives more has no usable beats.
pub const MAX_TEMPO_MAP_BEATS: usize = 1_000_000;

/// Beats from the MIDI file's tempo map and time signatures (4/4 where none is given).
/// Bars start at each time signature; beats before the first one are pick-ups. `None` for
/// SMPTE files, which have no musical time, and for more than [`MAX_TEMPO_MAP_BEATS`] beats.
pub fn beats_from_tempo_map(performance: &Performance) -> Option<Vec<Beat>> {
    let tpq = performance.tempo_map.ticks_per_quarter? as u64;
    let end_tick = tick_at_seconds(
        performance,
        performance.end_s.max(last_offset_s(performance)),
    );
    let mut segments: Vec<(u64, Meter)> = performance
        .time_signatures
        .iter()
        .map(|t| {
            (
                t.tick,
                Meter {
                    numerator: t.numerator,
                    denominator: t.denominator,
                },
            )
        })
        .collect();
    let default_meter = Meter {
        numerator: 4,
        denominator: 4,
    };
    let mut beats = Vec::new();
    if let Some(&(first_tick, meter)) = segments.first() {
        // Pick-up beats before the first signature, counted back from its first bar.
        let beat_ticks = beat_ticks(tpq, meter);
        let mut pickups = Vec::new();
        let mut tick = first_tick as i64 - beat_ticks as i64;
        while tick >= 0 {
            if pickups.len() >= MAX_TEMPO_MAP_BEATS {
                return None;
            }
            pickups.push(tick as u64);
            tick -= beat_ticks as i64;
        }
        for tick in pickups.into_iter().rev() {
            beats.push(Beat {
                time_s: performance.tempo_map.seconds_at(tick),
                kind: BeatKind::Beat,
            });
        }
    } else {
        segments.push((0, default_meter));
    }
    for (i, &(start, meter)) in segments.iter().enumerate() {
        let stop = segments.get(i + 1).map_or(end_tick + 1, |s| s.0);
        let (per_bar, _) = meter.grouping();
        let step = beat_ticks(tpq, meter);
        let mut k = 0u64;
        while start + k * step < stop {
            if beats.len() >= MAX_TEMPO_MAP_BEATS {
                return None;
            }
            let tick = start + k * step;
            let kind = if k % per_bar as u64 == 0 {
                BeatKind::Downbeat
            } else {
                BeatKind::Beat
            };
            beats.push(Beat {
                time_s: performance.tempo_map.seconds_at(tick),
                kind,
            });
            k += 1;
        }
    }
    Some(beats)
}

fn beat_ticks(tpq: u64, meter: Meter) -> u64 {
    let (_, units) = meter.grouping();
    (tpq * 4 * units as u64 / meter.denominator as u64).max(1)
}

fn last_offset_s(performance: &Performance) -> f64 {
    performance
        .notes
        .iter()
        .map(|n| n.offset_s)
        .fold(0.0, f64::max)
}

fn tick_at_seconds(performance: &Performance, time_s: f64) -> u64 {
    // The tempo map is monotonic: bisect over ticks.
    let (mut lo, mut hi) = (0u64, 1u64);
    while performance.tempo_map.seconds_at(hi) < time_s && hi < u64::MAX / 4 {
        hi *= 2;
    }
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if performance.tempo_map.seconds_at(mid) < time_s {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Beats at a constant tempo and meter from `start_s` (a downbeat) to `end_s`.
pub fn beats_constant(bpm: f64, meter: Meter, start_s: f64, end_s: f64) -> Vec<Beat> {
    let (per_bar, units) = meter.grouping();
    // `bpm` counts written units (quarters in 4/4, eighths in 6/8): a felt beat is `units` of them.
    let beat_s = 60.0 / bpm * units as f64;
    if !(beat_s.is_finite() && beat_s > 0.0) {
        return Vec::new();
    }
    (0..)
        .map(|k| (k, start_s + k as f64 * beat_s))
        .take_while(|&(_, t)| t <= end_s)
        .map(|(k, time_s)| Beat {
            time_s,
            kind: if k % per_bar as usize == 0 {
                BeatKind::Downbeat
            } else {
                BeatKind::Beat
            },
        })
        .collect()
}

/// The metric class of every frame: each beat marks the frame nearest its time; a downbeat
/// wins over another beat in the same frame.
pub fn frame_classes(beats: &[Beat], frame_count: usize) -> Vec<MetricClass> {
    let mut classes = vec![MetricClass::NoBeat; frame_count];
    for beat in beats {
        let frame = (beat.time_s * FPS).round();
        if frame < 0.0 || frame >= frame_count as f64 {
            continue;
        }
        let slot = &mut classes[frame as usize];
        *slot = match (beat.kind, *slot) {
            (BeatKind::Downbeat, _) | (_, MetricClass::Downbeat) => MetricClass::Downbeat,
            _ => MetricClass::Beat,
        };
    }
    classes
}

/// Position in beats (beat 0 = the first beat) at a time, interpolated between beats and
/// extrapolated by the nearest beat period outside them. `None` with fewer than two beats.
pub fn beat_position_at(beats: &[Beat], time_s: f64) -> Option<f64> {
    if beats.len() < 2 {
        return None;
    }
    let i = beats
        .partition_point(|b| b.time_s <= time_s)
        .clamp(1, beats.len() - 1);
    let (a, b) = (beats[i - 1].time_s, beats[i].time_s);
    let period = (b - a).max(1e-6);
    Some((i - 1) as f64 + (time_s - a) / period)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hostile::smf_with;
    use crate::input::midi::{parse_midi, TrackSelection};

    #[test]
    fn asap_annotations_parse_labels_and_extras() {
        let text = "1.0\t1.0\tb,,0\n2.0\t2.0\tdb,4/4,-2\n3.0\t3.0\tbR\n\n4.0\t4.0\tdb\n";
        let beats = parse_asap_annotations(text).unwrap();
        assert_eq!(beats.len(), 4);
        assert_eq!(beats[0].kind, BeatKind::Beat);
        assert_eq!(beats[1].kind, BeatKind::Downbeat);
        assert_eq!(beats[2].kind, BeatKind::Beat);
    }

    #[test]
    fn asap_annotations_reject_garbage_and_backwards_times() {
        assert_eq!(
            parse_asap_annotations("1.0\t1.0\tb\nhello\n")
                .unwrap_err()
                .0,
            2
        );
        assert_eq!(parse_asap_annotations("x\tx\tb\n").unwrap_err().0, 1);
        assert_eq!(parse_asap_annotations("1.0\t1.0\tq\n").unwrap_err().0, 1);
        let err = parse_asap_annotations("2.0\t2.0\tb\n1.0\t1.0\tb\n").unwrap_err();
        assert_eq!(err.0, 2);
        assert!(err.1.contains("backwards"));
        assert_eq!(parse_asap_annotations("\n\n").unwrap_err().0, 0);
    }

    #[test]
    fn asap_annotations_reject_repeated_subnormal_and_absurd_times() {
        let err = parse_asap_annotations("0.0\t0.0\tdb\n1.0\t1.0\tb\n1.0\t1.0\tb\n").unwrap_err();
        assert_eq!(err.0, 3);
        assert!(err.1.contains("repeats"), "{}", err.1);
        let err = parse_asap_annotations("0.0\t0.0\tdb\n5e-324\t0\tb\n").unwrap_err();
        assert_eq!(err.0, 2);
        assert!(err.1.contains("subnormal"), "{}", err.1);
        for absurd in ["1e308", "1e300", "86401"] {
            let err = parse_asap_annotations(&format!("0.5\t0\tdb\n{absurd}\t0\tb\n")).unwrap_err();
            assert_eq!(err.0, 2, "{absurd}");
            assert!(err.1.contains("beyond"), "{}", err.1);
        }
        assert!(parse_asap_annotations("0.0\t0.0\tdb\n86400\t0\tb\n").is_ok());
        let err = parse_asap_annotations("0.0\t0.0\tx\x1b[2J\n").unwrap_err();
        assert!(!err.1.contains('\x1b'), "{}", err.1);
    }

    #[test]
    fn compound_meters_group_three_units() {
        let m = |s: &str| s.parse::<Meter>().unwrap().grouping().0;
        assert_eq!(
            (m("4/4"), m("3/4"), m("6/8"), m("9/8"), m("12/8"), m("2/2")),
            (4, 3, 2, 3, 4, 2)
        );
        assert!("5/0".parse::<Meter>().is_err() && "x".parse::<Meter>().is_err());
    }

    #[test]
    fn constant_tempo_beats_and_frame_classes() {
        let beats = beats_constant(120.0, "3/4".parse().unwrap(), 0.0, 3.0);
        assert_eq!(beats.len(), 7);
        let kinds: Vec<_> = beats.iter().map(|b| b.kind == BeatKind::Downbeat).collect();
        assert_eq!(kinds, [true, false, false, true, false, false, true]);
        let classes = frame_classes(&beats, 100);
        assert_eq!(classes[0], MetricClass::Downbeat);
        assert_eq!(classes[15], MetricClass::Beat);
        assert_eq!(classes[16], MetricClass::NoBeat);
        assert_eq!(classes[45], MetricClass::Downbeat);
        // 6/8 at 180 eighths per minute: a felt beat every 1 s, 2 per bar.
        let beats = beats_constant(180.0, "6/8".parse().unwrap(), 0.0, 3.0);
        assert_eq!(
            beats.iter().map(|b| b.time_s).collect::<Vec<_>>(),
            [0.0, 1.0, 2.0, 3.0]
        );
    }

    #[test]
    fn tempo_map_beats_with_time_signature_and_pickup() {
        // 480 tpq, 120 bpm. A 3/4 signature at tick 480 (one pick-up quarter), notes to 2.5 s.
        let mut t = vec![0x83, 0x60, 0xFF, 0x58, 0x04, 3, 2, 24, 8];
        t.extend([
            0x00, 0x90, 60, 100, 0xA5, 0x40, 0x80, 60, 0, 0x00, 0xFF, 0x2F, 0x00,
        ]);
        let p = parse_midi(&smf_with(1, [0x01, 0xE0], &[t]), TrackSelection::All).unwrap();
        let beats = beats_from_tempo_map(&p).unwrap();
        assert_eq!(
            beats[0],
            Beat {
                time_s: 0.0,
                kind: BeatKind::Beat
            }
        );
        assert_eq!(
            beats[1],
            Beat {
                time_s: 0.5,
                kind: BeatKind::Downbeat
            }
        );
        assert_eq!(beats[4].kind, BeatKind::Downbeat);
        assert!((beats[4].time_s - 2.0).abs() < 1e-12);
    }

    #[test]
    fn beat_position_interpolates() {
        let beats = beats_constant(60.0, "4/4".parse().unwrap(), 1.0, 5.0);
        assert_eq!(beat_position_at(&beats, 1.0), Some(0.0));
        assert!((beat_position_at(&beats, 2.5).unwrap() - 1.5).abs() < 1e-12);
        assert!((beat_position_at(&beats, 0.5).unwrap() + 0.5).abs() < 1e-12);
        assert_eq!(beat_position_at(&beats[..1], 1.0), None);
    }
}
