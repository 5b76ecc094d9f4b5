//! The audio thread's frame clock: note events and host transport in, one [`FrameRecord`] per
//! 1/30 s video frame out.
//!
//! Plain code with no framework types, so it is unit-tested here and benchmarked alone. Every
//! method is realtime-safe: no allocation, no locks, no I/O; records leave through a caller's
//! closure (the lock-free queue in [`crate::bridge`]).
//!
//! Frame `k` covers the samples `s` with `floor(s * 30 / sample_rate) == k` of the timeline, the
//! sample-level version of [`pianist_core::input::time::frame_of`]. While the transport plays the
//! timeline is the arrangement position; while it is stopped (or the host reports none) a
//! free-running sample clock continues from where the transport was, so a live keyboard still
//! moves the skeleton.

use pianist_core::input::frames::{FrameInput, KeySet};
use pianist_core::input::metric::{Meter, MetricClass};
use pianist_core::input::time::FPS;

/// Flag: the record starts a new stretch of the timeline (transport started, jumped or looped):
/// the worker resets its window and LSTM state before using it.
pub const FLAG_RESTART: u8 = 1 << 0;
/// Flag: the restart was a jump of the play position (seek, or the host moved the cursor).
pub const FLAG_JUMP: u8 = 1 << 1;
/// Flag: the restart was a loop wrapping from its end back to its start.
pub const FLAG_LOOP: u8 = 1 << 2;
/// Flag: the host transport was playing during the frame (frames are recorded only then).
pub const FLAG_PLAYING: u8 = 1 << 3;
/// Flag: the transport stopped since the previous record.
pub const FLAG_STOPPED: u8 = 1 << 4;

/// Largest difference in samples between where the transport should be and where the host says
/// it is that still counts as continuous playback (hosts round seconds to samples).
const JUMP_TOLERANCE_SAMPLES: i64 = 2;

/// One video frame as the audio thread saw it: the engine's input plus where it happened.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameRecord {
    /// Keys, onsets, metric class and sustain of the frame.
    pub input: FrameInput,
    /// Frame index on the timeline (`floor(position_samples * 30 / sample_rate)`).
    pub frame_index: i64,
    /// First sample of the frame on the timeline.
    pub position_samples: i64,
    /// Start of the frame in host seconds (arrangement time while playing).
    pub host_time_s: f64,
    /// Start of the frame in host quarter notes (`NaN` when the host gives no musical time).
    pub host_beats: f64,
    /// Host tempo in quarter notes per minute during the frame (`NaN` when unknown).
    pub tempo_bpm: f64,
    /// `FLAG_*` bits.
    pub flags: u8,
}

impl FrameRecord {
    /// True when the worker must reset its streaming state before this frame.
    pub fn is_restart(&self) -> bool {
        self.flags & FLAG_RESTART != 0
    }

    /// True when the transport was playing (the frame belongs to the arrangement).
    pub fn is_playing(&self) -> bool {
        self.flags & FLAG_PLAYING != 0
    }
}

/// What the host said about its transport for one block, in the clock's own terms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TransportSnapshot {
    /// The transport is running.
    pub playing: bool,
    /// Tempo in quarter notes per minute.
    pub tempo_bpm: Option<f64>,
    /// Time signature `(numerator, denominator)`.
    pub time_signature: Option<(i32, i32)>,
    /// Position of the block's first sample in samples.
    pub position_samples: Option<i64>,
    /// Position of the block's first sample in quarter notes.
    pub position_beats: Option<f64>,
    /// Start of the bar containing the block's first sample, in quarter notes.
    pub bar_start_beats: Option<f64>,
    /// Active loop range `[start, end)` in samples.
    pub loop_range_samples: Option<(i64, i64)>,
}

/// Timeline the clock follows during the current block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Timeline {
    /// Nothing processed yet.
    Unstarted,
    /// Following the playing host transport.
    Transport,
    /// Counting samples on its own (transport stopped or absent).
    FreeRunning,
}

/// Musical time of the current block, for beats and metric classes of its frames.
#[derive(Clone, Copy, Debug)]
struct BlockMusic {
    /// Timeline sample of the block's first sample.
    block_start_samples: i64,
    /// Quarter notes at the block's first sample.
    block_start_beats: f64,
    /// Quarter notes per minute.
    tempo_bpm: f64,
    /// Start of the current bar in quarter notes.
    bar_start_beats: f64,
    /// Felt beat length in quarter notes (a dotted quarter in 6/8).
    beat_length_beats: f64,
    /// Felt beats per bar.
    beats_per_bar: u32,
}

/// Builds frame records from a block-wise stream of note events and transport snapshots.
pub struct FrameClock {
    /// Sample rate rounded to whole samples per second (frame boundaries are exact integers).
    sample_rate_hz: i64,
    /// Which timeline the last block followed.
    timeline: Timeline,
    /// Timeline sample of the next sample to be processed.
    position_samples: i64,
    /// Timeline sample of the current block's first sample.
    block_start_samples: i64,
    /// Index of the frame being accumulated.
    frame_index: i64,
    /// First sample of the next frame.
    next_boundary_samples: i64,
    /// Notes held per key, counted across channels so one channel's note-off does not release
    /// another channel's note.
    held_count: [u8; 128],
    /// Keys struck during the current frame (they count as down even if already released).
    struck: KeySet,
    /// Strike velocities 1..=127 of the current frame's onsets.
    onset_velocity: [u8; 128],
    /// Sustain pedal state.
    sustain_down: bool,
    /// Flags waiting for the next emitted record.
    pending_flags: u8,
    /// Musical time of the current block (`None` while stopped or without tempo).
    music: Option<BlockMusic>,
    /// Tempo of the last block that had one, kept for the free-running clock's beat count.
    last_tempo_bpm: Option<f64>,
    /// Beats at `free_beats_origin_samples` for the free-running clock.
    free_beats_origin: f64,
    /// Timeline sample where the free-running beat count was anchored.
    free_beats_origin_samples: i64,
}

impl FrameClock {
    /// A clock for a sample rate (rounded to whole Hz; non-positive rates are taken as 44.1 kHz).
    pub fn new(sample_rate_hz: f32) -> Self {
        let rate = if sample_rate_hz.is_finite() && sample_rate_hz >= 1.0 {
            sample_rate_hz.round() as i64
        } else {
            44_100
        };
        let mut clock = FrameClock {
            sample_rate_hz: rate,
            timeline: Timeline::Unstarted,
            position_samples: 0,
            block_start_samples: 0,
            frame_index: 0,
            next_boundary_samples: 0,
            held_count: [0; 128],
            struck: KeySet::default(),
            onset_velocity: [0; 128],
            sustain_down: false,
            pending_flags: FLAG_RESTART,
            music: None,
            last_tempo_bpm: None,
            free_beats_origin: 0.0,
            free_beats_origin_samples: 0,
        };
        clock.resync(0);
        clock
    }

    /// Sample rate in whole Hz.
    pub fn sample_rate_hz(&self) -> i64 {
        self.sample_rate_hz
    }

    /// Samples per video frame (not necessarily whole).
    pub fn samples_per_frame(&self) -> f64 {
        self.sample_rate_hz as f64 / FPS
    }

    /// Forgets held notes and the partial frame; the next record restarts the stream.
    pub fn reset(&mut self) {
        self.held_count = [0; 128];
        self.struck = KeySet::default();
        self.onset_velocity = [0; 128];
        self.sustain_down = false;
        self.timeline = Timeline::Unstarted;
        self.pending_flags = FLAG_RESTART;
        self.music = None;
    }

    /// Index of the frame that contains a timeline sample.
    pub fn frame_of_sample(&self, sample: i64) -> i64 {
        (sample as i128 * FPS as i128).div_euclid(self.sample_rate_hz as i128) as i64
    }

    /// First timeline sample of a frame: `ceil(frame * sample_rate / 30)`.
    pub fn frame_start_sample(&self, frame: i64) -> i64 {
        let num = frame as i128 * self.sample_rate_hz as i128;
        let fps = FPS as i128;
        (num.div_euclid(fps) + i128::from(num.rem_euclid(fps) != 0)) as i64
    }

    /// Starts a block: follows the host transport, detects jumps and loops, and switches between
    /// the transport and the free-running clock. Call before the block's events.
    pub fn begin_block(&mut self, transport: &TransportSnapshot) {
        if let Some(tempo) = transport.tempo_bpm.filter(|t| t.is_finite() && *t > 0.0) {
            self.last_tempo_bpm = Some(tempo);
        }
        let host_position = transport.position_samples.filter(|_| transport.playing);
        match (self.timeline, host_position) {
            (Timeline::Transport, Some(host)) => {
                let drift = host - self.position_samples;
                if drift.abs() > JUMP_TOLERANCE_SAMPLES {
                    let looped = transport.loop_range_samples.is_some_and(|(start, end)| {
                        end > start
                            && (host - start).abs() <= JUMP_TOLERANCE_SAMPLES
                            && self.position_samples >= end - JUMP_TOLERANCE_SAMPLES
                    });
                    self.pending_flags |= FLAG_RESTART | if looped { FLAG_LOOP } else { FLAG_JUMP };
                    self.resync(host);
                }
            }
            (_, Some(host)) => {
                // Transport started (or first block): frames follow the arrangement from here.
                self.pending_flags |= FLAG_RESTART;
                self.timeline = Timeline::Transport;
                self.resync(host);
            }
            (Timeline::Transport, None) => {
                // Stopped: keep counting from where the transport was.
                self.pending_flags |= FLAG_STOPPED;
                self.timeline = Timeline::FreeRunning;
                self.free_beats_origin = self.beats_at(self.position_samples).unwrap_or(0.0);
                self.free_beats_origin_samples = self.position_samples;
            }
            (Timeline::Unstarted, None) => {
                self.timeline = Timeline::FreeRunning;
                self.free_beats_origin = transport.position_beats.unwrap_or(0.0);
                self.free_beats_origin_samples = self.position_samples;
            }
            (Timeline::FreeRunning, None) => {}
        }
        self.block_start_samples = self.position_samples;
        self.music = match self.timeline {
            Timeline::Transport => self.block_music(transport),
            _ => None,
        };
    }

    /// Musical time of a playing block, when the host gives a tempo and a beat position.
    fn block_music(&self, transport: &TransportSnapshot) -> Option<BlockMusic> {
        let tempo_bpm = transport.tempo_bpm.filter(|t| t.is_finite() && *t > 0.0)?;
        let block_start_beats = transport.position_beats.filter(|b| b.is_finite())?;
        let (numerator, denominator) = transport
            .time_signature
            .filter(|&(n, d)| (1..=255).contains(&n) && (1..=64).contains(&d))
            .unwrap_or((4, 4));
        let meter = Meter {
            numerator: numerator as u8,
            denominator: denominator as u16,
        };
        let (beats_per_bar, units) = meter.grouping();
        let beat_length_beats = 4.0 / denominator as f64 * units as f64;
        let bar_length_beats = 4.0 * numerator as f64 / denominator as f64;
        let bar_start_beats = transport
            .bar_start_beats
            .filter(|b| b.is_finite() && *b <= block_start_beats + 1e-9)
            .unwrap_or_else(|| (block_start_beats / bar_length_beats).floor() * bar_length_beats);
        Some(BlockMusic {
            block_start_samples: self.position_samples,
            block_start_beats,
            tempo_bpm,
            bar_start_beats,
            beat_length_beats,
            beats_per_bar,
        })
    }

    /// Moves the timeline to `sample` and starts the frame containing it. Held keys stay held;
    /// onsets of the abandoned partial frame carry over into the new one.
    fn resync(&mut self, sample: i64) {
        self.position_samples = sample;
        self.frame_index = self.frame_of_sample(sample);
        self.next_boundary_samples = self.frame_start_sample(self.frame_index + 1);
    }

    /// Advances to `offset` samples into the current block, emitting every frame that ends on
    /// the way. Offsets never move the clock backwards (out-of-order events apply "now").
    pub fn advance_to(&mut self, offset: u32, emit: &mut impl FnMut(FrameRecord)) {
        let target = (self.block_start_samples + offset as i64).max(self.position_samples);
        while self.next_boundary_samples <= target {
            self.emit_frame(emit);
        }
        self.position_samples = target;
    }

    /// Ends a block of `block_len` samples, emitting the frames that end inside it.
    pub fn end_block(&mut self, block_len: u32, emit: &mut impl FnMut(FrameRecord)) {
        self.advance_to(block_len, emit);
    }

    /// A key went down.
    pub fn note_on(&mut self, key: u8, velocity: u8) {
        if key < 128 {
            let k = key as usize;
            self.held_count[k] = self.held_count[k].saturating_add(1);
            self.struck.insert(key);
            self.onset_velocity[k] = self.onset_velocity[k].max(velocity.clamp(1, 127));
        }
    }

    /// A key went up.
    pub fn note_off(&mut self, key: u8) {
        if key < 128 {
            let k = key as usize;
            self.held_count[k] = self.held_count[k].saturating_sub(1);
        }
    }

    /// The sustain pedal changed.
    pub fn sustain(&mut self, down: bool) {
        self.sustain_down = down;
    }

    /// Keys currently held.
    pub fn held_keys(&self) -> KeySet {
        let mut keys = KeySet::default();
        for (key, &count) in self.held_count.iter().enumerate() {
            if count > 0 {
                keys.insert(key as u8);
            }
        }
        keys
    }

    /// Quarter notes at a timeline sample, from the current block's musical time or the
    /// free-running count.
    fn beats_at(&self, sample: i64) -> Option<f64> {
        match self.music {
            Some(m) => Some(
                m.block_start_beats
                    + (sample - m.block_start_samples) as f64 / self.sample_rate_hz as f64
                        * m.tempo_bpm
                        / 60.0,
            ),
            None => {
                let tempo = self.last_tempo_bpm?;
                Some(
                    self.free_beats_origin
                        + (sample - self.free_beats_origin_samples) as f64
                            / self.sample_rate_hz as f64
                            * tempo
                            / 60.0,
                )
            }
        }
    }

    /// Metric class of a frame: a felt beat whose time rounds to the frame marks it (as
    /// [`pianist_core::input::metric::frame_classes`] does offline); a downbeat wins.
    fn metric_of(&self, frame: i64) -> MetricClass {
        let Some(m) = self.music else {
            return MetricClass::NoBeat;
        };
        let frame_time_s = frame as f64 / FPS;
        let block_start_s = m.block_start_samples as f64 / self.sample_rate_hz as f64;
        let center = m.block_start_beats + (frame_time_s - block_start_s) * m.tempo_bpm / 60.0;
        let half = 0.5 / FPS * m.tempo_bpm / 60.0;
        let first = ((center - half - m.bar_start_beats) / m.beat_length_beats).ceil() as i64;
        let mut class = MetricClass::NoBeat;
        // A window holds at most a few beats even at extreme tempi; the bound keeps it O(1).
        for n in first..first + 4 {
            let beat = m.bar_start_beats + n as f64 * m.beat_length_beats;
            if beat >= center + half {
                break;
            }
            if n.rem_euclid(m.beats_per_bar as i64) == 0 {
                return MetricClass::Downbeat;
            }
            class = MetricClass::Beat;
        }
        class
    }

    /// Closes the current frame and hands its record out.
    fn emit_frame(&mut self, emit: &mut impl FnMut(FrameRecord)) {
        let frame = self.frame_index;
        let start = self.frame_start_sample(frame);
        let playing = self.timeline == Timeline::Transport;
        let mut keys = self.held_keys();
        keys.0 |= self.struck.0;
        let record = FrameRecord {
            input: FrameInput {
                keys_down: keys,
                onset_velocity: self.onset_velocity,
                metric: self.metric_of(frame),
                sustain: self.sustain_down,
                ..FrameInput::default()
            },
            frame_index: frame,
            position_samples: start,
            host_time_s: start as f64 / self.sample_rate_hz as f64,
            host_beats: self.beats_at(start).unwrap_or(f64::NAN),
            tempo_bpm: match self.music {
                Some(m) => m.tempo_bpm,
                None => self.last_tempo_bpm.unwrap_or(f64::NAN),
            },
            flags: self.pending_flags | if playing { FLAG_PLAYING } else { 0 },
        };
        self.pending_flags = 0;
        self.struck = KeySet::default();
        self.onset_velocity = [0; 128];
        self.frame_index += 1;
        self.next_boundary_samples = self.frame_start_sample(self.frame_index + 1);
        emit(record);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn playing_at(pos: i64, sr: f64, bpm: f64) -> TransportSnapshot {
        TransportSnapshot {
            playing: true,
            tempo_bpm: Some(bpm),
            time_signature: Some((4, 4)),
            position_samples: Some(pos),
            position_beats: Some(pos as f64 / sr * bpm / 60.0),
            bar_start_beats: None,
            loop_range_samples: None,
        }
    }

    /// Runs `total` samples in blocks of `block`, with the transport playing from 0.
    fn run(sr: f32, block: usize, total: usize) -> Vec<FrameRecord> {
        let mut clock = FrameClock::new(sr);
        let mut out = Vec::new();
        let mut pos = 0usize;
        while pos < total {
            let n = block.min(total - pos);
            clock.begin_block(&playing_at(pos as i64, sr as f64, 120.0));
            if pos == 0 {
                clock.note_on(60, 100);
            }
            clock.end_block(n as u32, &mut |r| out.push(r));
            pos += n;
        }
        out
    }

    #[test]
    fn frames_are_sample_accurate_for_any_block_size() {
        for sr in [44_100.0, 48_000.0] {
            let reference = run(sr, 4096, sr as usize * 2);
            assert_eq!(reference.len(), 60, "two seconds at {sr} Hz");
            for block in [1, 17, 512, 4096] {
                let frames = run(sr, block, sr as usize * 2);
                assert_eq!(frames.len(), reference.len());
                for (a, b) in frames.iter().zip(&reference) {
                    let same = a.input == b.input
                        && (a.frame_index, a.position_samples, a.flags)
                            == (b.frame_index, b.position_samples, b.flags)
                        && (a.host_beats - b.host_beats).abs() < 1e-9;
                    assert!(
                        same,
                        "block size {block} at {sr} Hz: frame {} differs",
                        b.frame_index
                    );
                }
            }
            assert_eq!(reference[1].position_samples, sr as i64 / 30);
            assert!(reference[0].is_restart() && !reference[1].is_restart());
            assert_eq!(reference[0].input.onset_velocity[60], 100);
            assert!(reference[59].input.keys_down.contains(60));
        }
    }

    #[test]
    fn odd_sample_rates_tile_the_timeline() {
        let clock = FrameClock::new(22_051.0);
        for k in -5..100 {
            let s = clock.frame_start_sample(k);
            assert_eq!(clock.frame_of_sample(s), k);
            assert_eq!(clock.frame_of_sample(s - 1), k - 1);
        }
    }

    #[test]
    fn metric_follows_host_beats() {
        // 120 bpm 4/4: a quarter every 15 frames, a downbeat every 60.
        let frames = run(48_000.0, 512, 48_000 * 4);
        for f in &frames {
            let expected = match f.frame_index % 60 {
                0 => MetricClass::Downbeat,
                15 | 30 | 45 => MetricClass::Beat,
                _ => MetricClass::NoBeat,
            };
            assert_eq!(f.input.metric, expected, "frame {}", f.frame_index);
        }
    }

    #[test]
    fn jumps_loops_and_stops_are_flagged() {
        let sr = 48_000.0;
        let mut clock = FrameClock::new(sr as f32);
        let mut out = Vec::new();
        let block = |clock: &mut FrameClock, t: TransportSnapshot, out: &mut Vec<FrameRecord>| {
            clock.begin_block(&t);
            clock.end_block(1600, &mut |r| out.push(r));
        };
        block(&mut clock, playing_at(0, sr, 120.0), &mut out);
        block(&mut clock, playing_at(1600, sr, 120.0), &mut out);
        // Seek.
        block(&mut clock, playing_at(96_000, sr, 120.0), &mut out);
        assert_eq!(
            out[2].flags & (FLAG_RESTART | FLAG_JUMP),
            FLAG_RESTART | FLAG_JUMP
        );
        assert_eq!(out[2].frame_index, 60);
        // Loop [96000, 99200): the wrap is a loop, not a jump.
        let mut looped = playing_at(97_600, sr, 120.0);
        looped.loop_range_samples = Some((96_000, 99_200));
        block(&mut clock, looped, &mut out);
        looped.position_samples = Some(96_000);
        looped.position_beats = Some(4.0);
        block(&mut clock, looped, &mut out);
        assert_eq!(out[4].flags & (FLAG_LOOP | FLAG_JUMP), FLAG_LOOP);
        // Stop: frames keep coming, continuing the timeline, not flagged as playing.
        let stopped = TransportSnapshot::default();
        block(&mut clock, stopped, &mut out);
        block(&mut clock, stopped, &mut out);
        assert!(!out[5].is_playing() && !out[5].is_restart());
        assert_eq!(out[6].frame_index, out[5].frame_index + 1);
    }

    #[test]
    fn no_transport_runs_free() {
        let mut clock = FrameClock::new(44_100.0);
        let mut out = Vec::new();
        for _ in 0..100 {
            clock.begin_block(&TransportSnapshot::default());
            clock.end_block(441, &mut |r| out.push(r));
        }
        assert_eq!(out.len(), 30);
        assert!(out
            .iter()
            .all(|r| r.input.metric == MetricClass::NoBeat && r.host_beats.is_nan()));
    }
}
