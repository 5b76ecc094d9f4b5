//! The pass-through delay of live mode: when the plugin reports the engine's latency to the host,
//! its MIDI and audio outputs are delayed by exactly that many samples, so the host's delay
//! compensation lines the whole mix up with the (late) skeleton instead of playing this track
//! early. Everything is allocated in [`PassThroughDelay::new`]; the rest is realtime-safe.

use std::collections::VecDeque;

use nice_plug::prelude::NoteEvent;

/// Delayed note events the line holds before it drops (and counts) new ones.
pub const MIDI_DELAY_CAPACITY: usize = 8192;

/// A note event with its timing set to `timing` (variants this plugin does not know keep theirs).
pub fn with_timing<S>(mut event: NoteEvent<S>, new_timing: u32) -> NoteEvent<S> {
    match &mut event {
        NoteEvent::NoteOn { timing, .. }
        | NoteEvent::NoteOff { timing, .. }
        | NoteEvent::Choke { timing, .. }
        | NoteEvent::VoiceTerminated { timing, .. }
        | NoteEvent::PolyModulation { timing, .. }
        | NoteEvent::MonoAutomation { timing, .. }
        | NoteEvent::PolyPressure { timing, .. }
        | NoteEvent::PolyVolume { timing, .. }
        | NoteEvent::PolyPan { timing, .. }
        | NoteEvent::PolyTuning { timing, .. }
        | NoteEvent::PolyVibrato { timing, .. }
        | NoteEvent::PolyExpression { timing, .. }
        | NoteEvent::PolyBrightness { timing, .. }
        | NoteEvent::MidiChannelPressure { timing, .. }
        | NoteEvent::MidiPitchBend { timing, .. }
        | NoteEvent::MidiCC { timing, .. }
        | NoteEvent::MidiProgramChange { timing, .. }
        | NoteEvent::MidiSysEx { timing, .. } => *timing = new_timing,
        _ => {}
    }
    event
}

/// Delay line for a stereo pair and note events.
pub struct PassThroughDelay {
    /// Current delay in samples (0 = straight through).
    delay_samples: usize,
    /// Ring per channel, `max_delay_samples` long; the first `delay_samples` are in use.
    audio: [Vec<f32>; 2],
    /// Next ring slot.
    audio_pos: usize,
    /// Delayed events with their due sample on the line's own clock.
    midi: VecDeque<(u64, NoteEvent<()>)>,
    /// Samples processed so far (the line's clock).
    now_samples: u64,
    /// Events dropped because the line was full.
    dropped_events: u64,
}

impl PassThroughDelay {
    /// A line that can delay by up to `max_delay_samples` (allocates).
    pub fn new(max_delay_samples: usize) -> Self {
        PassThroughDelay {
            delay_samples: 0,
            audio: [
                vec![0.0; max_delay_samples.max(1)],
                vec![0.0; max_delay_samples.max(1)],
            ],
            audio_pos: 0,
            midi: VecDeque::with_capacity(MIDI_DELAY_CAPACITY),
            now_samples: 0,
            dropped_events: 0,
        }
    }

    /// Current delay in samples.
    pub fn delay_samples(&self) -> usize {
        self.delay_samples
    }

    /// Events dropped because the line was full.
    pub fn dropped_events(&self) -> u64 {
        self.dropped_events
    }

    /// Changes the delay (clamped to the maximum). Waiting events are handed to `flush` at once
    /// (so no note is left hanging) and the audio ring is cleared.
    pub fn set_delay(&mut self, delay_samples: usize, flush: &mut impl FnMut(NoteEvent<()>)) {
        let delay = delay_samples.min(self.audio[0].len());
        if delay == self.delay_samples {
            return;
        }
        while let Some((_, event)) = self.midi.pop_front() {
            flush(with_timing(event, 0));
        }
        for ch in &mut self.audio {
            ch.fill(0.0);
        }
        self.audio_pos = 0;
        self.delay_samples = delay;
    }

    /// Forgets waiting events and audio (realtime-safe).
    pub fn reset(&mut self) {
        self.midi.clear();
        for ch in &mut self.audio {
            ch.fill(0.0);
        }
        self.audio_pos = 0;
    }

    /// Takes an incoming event; returns it when it passes straight through (no delay).
    pub fn push_event(&mut self, event: NoteEvent<()>) -> Option<NoteEvent<()>> {
        if self.delay_samples == 0 {
            return Some(event);
        }
        let due = self.now_samples + event.timing() as u64 + self.delay_samples as u64;
        if self.midi.len() == self.midi.capacity() {
            self.dropped_events += 1;
        } else {
            self.midi.push_back((due, event));
        }
        None
    }

    /// Hands out the delayed events due in the next `block_len` samples with block timings.
    /// Events come out in arrival order, which is time order for hosts that sort their events.
    pub fn pop_due(&mut self, block_len: usize, emit: &mut impl FnMut(NoteEvent<()>)) {
        let end = self.now_samples + block_len as u64;
        while let Some(&(due, event)) = self.midi.front() {
            if due >= end {
                break;
            }
            self.midi.pop_front();
            emit(with_timing(
                event,
                due.saturating_sub(self.now_samples) as u32,
            ));
        }
    }

    /// Delays one block of audio in place and advances the clock. Channels past the second are
    /// left as they are.
    pub fn process_audio(&mut self, channels: &mut [&mut [f32]], block_len: usize) {
        let delay = self.delay_samples;
        if delay > 0 {
            let start = self.audio_pos;
            for (ch, ring) in channels.iter_mut().zip(self.audio.iter_mut()) {
                // Each sample trades places with the one `delay` samples older; done in
                // contiguous runs up to the ring's end (a per-sample loop cost ~1 ns a sample).
                let len = block_len.min(ch.len());
                let block = &mut ch[..len];
                let ring = &mut ring[..delay];
                let (mut done, mut pos) = (0, start);
                while done < block.len() {
                    let run = (block.len() - done).min(delay - pos);
                    block[done..done + run].swap_with_slice(&mut ring[pos..pos + run]);
                    done += run;
                    pos = (pos + run) % delay;
                }
            }
            self.audio_pos = (start + block_len) % delay;
        }
        self.now_samples += block_len as u64;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nice_plug::midi::{Channel, Key, VoiceID};

    fn note_on(timing: u32) -> NoteEvent<()> {
        NoteEvent::NoteOn {
            timing,
            voice_id: VoiceID::Wildcard,
            channel: Channel::Number(0),
            key: Key::Number(60),
            velocity: 0.5,
        }
    }

    #[test]
    fn delays_audio_and_events_by_the_same_samples() {
        let mut line = PassThroughDelay::new(100);
        line.set_delay(10, &mut |_| panic!("nothing waits"));
        let mut out_times = Vec::new();
        let mut audio_out = Vec::new();
        for block in 0..5 {
            if block == 0 {
                assert!(line.push_event(note_on(3)).is_none());
            }
            line.pop_due(7, &mut |e| out_times.push(block * 7 + e.timing()));
            let mut left: Vec<f32> = (0..7).map(|i| (block * 7 + i) as f32).collect();
            let mut right = left.clone();
            line.process_audio(&mut [&mut left[..], &mut right[..]], 7);
            audio_out.extend(left);
        }
        assert_eq!(out_times, [13]);
        assert_eq!(&audio_out[..10], &[0.0; 10]);
        assert_eq!(audio_out[10], 0.0);
        assert_eq!(audio_out[11], 1.0);
        assert_eq!(audio_out[34], 24.0);
    }

    #[test]
    fn audio_comes_out_delay_samples_later_for_any_block_size() {
        for (delay, block) in [
            (10, 3),
            (10, 10),
            (10, 25),
            (7, 512),
            (3200, 512),
            (3200, 4096),
        ] {
            let mut line = PassThroughDelay::new(4000);
            line.set_delay(delay, &mut |_| {});
            let total = 3 * delay.max(block) + 11;
            let input: Vec<f32> = (0..total).map(|i| i as f32 + 1.0).collect();
            let mut output = Vec::new();
            for chunk in input.chunks(block) {
                let mut left = chunk.to_vec();
                let mut right: Vec<f32> = chunk.iter().map(|v| -v).collect();
                line.process_audio(&mut [&mut left[..], &mut right[..]], chunk.len());
                assert!(left.iter().zip(&right).all(|(l, r)| *l == -*r));
                output.extend(left);
            }
            let expected: Vec<f32> = (0..total)
                .map(|t| if t < delay { 0.0 } else { input[t - delay] })
                .collect();
            assert_eq!(output, expected, "delay {delay}, block {block}");
        }
    }

    #[test]
    fn changing_the_delay_flushes_waiting_events() {
        let mut line = PassThroughDelay::new(100);
        line.set_delay(50, &mut |_| {});
        line.push_event(note_on(0));
        let mut flushed = Vec::new();
        line.set_delay(0, &mut |e| flushed.push(e.timing()));
        assert_eq!(flushed, [0]);
        assert_eq!(line.push_event(note_on(4)).map(|e| e.timing()), Some(4));
    }
}
