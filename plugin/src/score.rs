//! The score of anticipation mode: a MIDI file whose frames are looked up by the host's beat
//! position, so the future half of the model's window comes from what will be played.

use std::path::Path;

use pianist_core::input::frames::{apply_sustain, frames_from_notes, FrameInput};
use pianist_core::input::metric::beats_from_tempo_map;
use pianist_core::input::midi::{read_midi_file, MidiError, TempoMap, TrackSelection};
use pianist_core::input::time::{frame_of, FPS};

/// Future frames the engine takes after the played one.
pub const FUTURE_FRAMES: usize = pianist_core::live::ANTICIPATION_FUTURE_FRAMES;

/// A loaded score.
pub struct Score {
    /// Frame records of the score in its own time (frame 0 = the file's start).
    frames: Vec<FrameInput>,
    /// The file's tempo map, to turn host quarter notes into score seconds.
    tempo_map: TempoMap,
    /// Length in quarter notes (for the editor).
    pub length_beats: f64,
}

impl Score {
    /// Reads a MIDI file.
    pub fn load(path: &Path) -> Result<Score, MidiError> {
        let performance = read_midi_file(path, TrackSelection::All)?;
        let beats = beats_from_tempo_map(&performance).unwrap_or_default();
        let count = performance.frame_count();
        let mut frames = frames_from_notes(&performance.notes, &beats, count);
        apply_sustain(&mut frames, &performance.sustain);
        let length_beats = match performance.tempo_map.ticks_per_quarter {
            Some(_) => seconds_to_quarters(&performance.tempo_map, count as f64 / FPS),
            None => count as f64 / FPS * 2.0,
        };
        Ok(Score {
            frames,
            tempo_map: performance.tempo_map,
            length_beats,
        })
    }

    /// Score frames, for tests.
    pub fn frame_count(&self) -> usize {
        self.frames.len()
    }

    /// The score frame at a host position in quarter notes (silence outside the score).
    /// Quarter notes map to ticks, ticks to score seconds through the file's tempo map, so
    /// the score follows the host's tempo; SMPTE files are read at 120 quarters per minute.
    pub fn frame_at_beats(&self, quarters: f64) -> FrameInput {
        if !quarters.is_finite() || quarters < 0.0 {
            return FrameInput::default();
        }
        let seconds = match self.tempo_map.ticks_per_quarter {
            Some(tpq) => self
                .tempo_map
                .seconds_at((quarters * tpq as f64).round() as u64),
            None => quarters * 0.5,
        };
        let index = frame_of(seconds);
        usize::try_from(index)
            .ok()
            .and_then(|i| self.frames.get(i))
            .copied()
            .unwrap_or_default()
    }

    /// Fills `out` with the frames after a played frame at `host_beats`, spaced 1/30 s apart at
    /// the host tempo. Without musical time (transport stopped) the future is silence.
    pub fn future_frames(&self, host_beats: f64, tempo_bpm: f64, out: &mut [FrameInput]) {
        let beats_per_frame = tempo_bpm / 60.0 / FPS;
        for (j, slot) in out.iter_mut().enumerate() {
            *slot = if host_beats.is_finite() && beats_per_frame.is_finite() {
                self.frame_at_beats(host_beats + (j + 1) as f64 * beats_per_frame)
            } else {
                FrameInput::default()
            };
        }
    }
}

/// Quarter notes at a score time (bisection over ticks; the map is monotonic).
fn seconds_to_quarters(map: &TempoMap, seconds: f64) -> f64 {
    let tpq = map.ticks_per_quarter.unwrap_or(480) as f64;
    let (mut lo, mut hi) = (0u64, 1u64);
    while map.seconds_at(hi) < seconds && hi < u64::MAX / 4 {
        hi *= 2;
    }
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if map.seconds_at(mid) < seconds {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    lo as f64 / tpq
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A MIDI file at 120 bpm: eighth notes at `(quarter, key)`.
    pub(crate) fn midi_bytes(notes: &[(u32, u8)]) -> Vec<u8> {
        pianist_core::synthesis::compose::to_midi_bytes(
            &pianist_core::synthesis::compose::eighths_at_quarters(notes),
        )
    }

    #[test]
    fn score_frames_follow_host_beats() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("score.mid");
        std::fs::write(&path, midi_bytes(&[(0, 60), (4, 64)])).unwrap();
        let score = Score::load(&path).unwrap();
        // Quarter 4 = 2 s in the file at 120 bpm; the host position in beats finds it whatever
        // the host tempo is.
        assert!(score.frame_at_beats(4.0).keys_down.contains(64));
        assert_eq!(score.frame_at_beats(4.0).onset_velocity[64], 100);
        assert!(score.frame_at_beats(0.1).keys_down.contains(60));
        assert!(score.frame_at_beats(2.0).keys_down.is_empty());
        assert!(score.frame_at_beats(1000.0).keys_down.is_empty());
        let mut future = [FrameInput::default(); FUTURE_FRAMES];
        // At 60 bpm a frame is 1/30 s = 1/30 quarter: quarter 4 is 30 frames after 3.0.
        score.future_frames(3.0, 60.0, &mut future);
        assert!(future[29].keys_down.contains(64));
        assert!(!future[27].keys_down.contains(64));
    }
}
