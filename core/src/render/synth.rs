//! The audio of a video: the MIDI's notes as decaying additive partials, written as WAV.

use std::io::{self, Write};

use crate::input::midi::{Note, PedalChange};

/// Relative amplitudes of the partials of the synthetic piano tone.
pub(super) const PARTIALS: [f64; 6] = [1.0, 0.5, 0.28, 0.14, 0.08, 0.04];

/// The time a note stops sounding: its key-up, or the pedal's release when the pedal holds it.
pub(super) fn sounding_end_s(note: &Note, sustain: &[PedalChange]) -> f64 {
    let at = sustain.partition_point(|c| c.time_s <= note.offset_s);
    if at == 0 || !sustain[at - 1].down {
        return note.offset_s;
    }
    sustain[at..]
        .iter()
        .find(|c| !c.down)
        .map_or(note.offset_s.max(note.onset_s) + 8.0, |c| c.time_s)
}

/// A piano-ish mono signal for `[start_s, start_s + duration_s)`: each note a sum of
/// slightly inharmonic decaying sines, louder and brighter with velocity, damped at key-up
/// (or pedal-up). Normalized so the loudest sample is 1 dB below full scale.
pub fn synthesize(
    notes: &[Note],
    sustain: &[PedalChange],
    start_s: f64,
    duration_s: f64,
    sample_rate: u32,
) -> Vec<i16> {
    let sr = sample_rate as f64;
    let n = (duration_s.max(0.0) * sr).ceil() as usize;
    let mut mix = vec![0.0f64; n];
    let (attack_s, release_s) = (0.004, 0.12);
    for note in notes {
        let freq = 440.0 * 2f64.powf((note.pitch as f64 - 69.0) / 12.0);
        let loud = note.velocity as f64 / 127.0;
        let amp = 0.15 * loud.powf(1.6);
        // Low strings ring longer than high ones.
        let tau = (1.6 * (261.6 / freq).powf(0.6)).clamp(0.2, 5.0);
        let end_s = sounding_end_s(note, sustain);
        let stop_s = (end_s + 5.0 * release_s).min(note.onset_s + 6.0 * tau);
        let first = (((note.onset_s - start_s) * sr).ceil().max(0.0)) as usize;
        let last = ((((stop_s - start_s) * sr).ceil()).max(0.0) as usize).min(n);
        if first >= last {
            continue;
        }
        let t_first = start_s + first as f64 / sr - note.onset_s;
        for (k, &weight) in PARTIALS.iter().enumerate() {
            let order = (k + 1) as f64;
            let f = freq * order * (1.0 + 0.0004 * order * order).sqrt();
            if f >= sr * 0.45 {
                break;
            }
            // Soft notes are duller: upper partials fade in with velocity.
            let weight = amp * weight * loud.powf(0.5 * k as f64);
            let tau_k = tau / order.powf(0.7);
            // Phasor and envelope advanced by multiplication, sample by sample.
            let step = 2.0 * std::f64::consts::PI * f / sr;
            let (mut re, mut im) = ((step * t_first * sr).cos(), (step * t_first * sr).sin());
            let (c, s) = (step.cos(), step.sin());
            let mut envelope = (-t_first / tau_k).exp();
            let decay = (-1.0 / (tau_k * sr)).exp();
            for (i, out) in mix[first..last].iter_mut().enumerate() {
                let t = t_first + i as f64 / sr;
                let attack = (t / attack_s).min(1.0);
                let after_end = start_s + (first + i) as f64 / sr - end_s;
                let damper = if after_end > 0.0 {
                    (-after_end / release_s).exp()
                } else {
                    1.0
                };
                *out += weight * envelope * attack * damper * im;
                (re, im) = (re * c - im * s, re * s + im * c);
                envelope *= decay;
            }
        }
    }
    let peak = mix.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let gain = if peak > 0.0 { 0.89 / peak } else { 0.0 };
    mix.iter()
        .map(|v| (v * gain * i16::MAX as f64).round() as i16)
        .collect()
}

/// A 16-bit mono PCM WAV file.
pub(super) fn write_wav(
    sink: &mut impl Write,
    samples: &[i16],
    sample_rate: u32,
) -> io::Result<()> {
    let data_len =
        u32::try_from(samples.len() * 2).map_err(|_| io::Error::other("audio too long for WAV"))?;
    let mut w = io::BufWriter::new(sink);
    w.write_all(b"RIFF")?;
    w.write_all(&(36 + data_len).to_le_bytes())?;
    w.write_all(b"WAVEfmt ")?;
    w.write_all(&16u32.to_le_bytes())?;
    w.write_all(&1u16.to_le_bytes())?; // PCM
    w.write_all(&1u16.to_le_bytes())?; // mono
    w.write_all(&sample_rate.to_le_bytes())?;
    w.write_all(&(sample_rate * 2).to_le_bytes())?; // bytes per second
    w.write_all(&2u16.to_le_bytes())?; // bytes per frame
    w.write_all(&16u16.to_le_bytes())?; // bits per sample
    w.write_all(b"data")?;
    w.write_all(&data_len.to_le_bytes())?;
    for s in samples {
        w.write_all(&s.to_le_bytes())?;
    }
    w.flush()
}
