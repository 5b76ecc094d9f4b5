//! Slow running means of the music that a seated player's trunk follows: where on the
//! keyboard the music is (the mean pitch of every key held), how many keys are held and how
//! many are struck per second, each over about 1 s and 4 s, read half a second ahead.
//!
//! The authors' model moves the head and shoulders with these beyond what the hands alone
//! explain (held out on the shared ASAP performances, the trunk's mean r with it rises from
//! 0.46 to 0.48, see [`crate::synthesis::procedural`]'s `TRUNK_FROM_MUSIC`); the procedural
//! performer steps one [`MusicMeans`] per frame, and `examples/fit_trunk_music.rs` steps the
//! same one to fit its gains.

use crate::input::frames::{FrameInput, KeySet};
use crate::input::time::FPS;

/// How far ahead the means read the music, frames (0.5 s; at most the lookahead given).
pub const MUSIC_LOOKAHEAD_FRAMES: usize = 15;

/// Time constants of the two running means of each quantity, s.
pub const MUSIC_TIME_S: [f32; 2] = [1.0, 4.0];

/// The means, in [`MusicMeans::values`] order.
pub const MUSIC_MEAN_NAMES: [&str; MUSIC_MEAN_COUNT] = [
    "register 1 s (MIDI pitch)",
    "register 4 s (MIDI pitch)",
    "keys held 1 s",
    "keys held 4 s",
    "onsets per second 1 s",
    "onsets per second 4 s",
];

/// How many means [`MusicMeans::values`] gives.
pub const MUSIC_MEAN_COUNT: usize = 6;

/// Register of the means before the first key, MIDI pitch: about the mean over the shared ASAP
/// performances (62.3), so a piece starts from a neutral posture.
const START_REGISTER_PITCH: f32 = 62.0;

/// Running means of the music, stepped once per frame; fixed-size state, no allocation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MusicMeans {
    /// Mean pitch of the keys held (kept while none are), then its running means.
    register_pitch: f32,
    /// The first stage of each mean.
    stages: [f32; MUSIC_MEAN_COUNT],
    means: [f32; MUSIC_MEAN_COUNT],
}

impl Default for MusicMeans {
    fn default() -> Self {
        let r = START_REGISTER_PITCH;
        MusicMeans {
            register_pitch: r,
            stages: [r, r, 0.0, 0.0, 0.0, 0.0],
            means: [r, r, 0.0, 0.0, 0.0, 0.0],
        }
    }
}

impl MusicMeans {
    /// Advances one frame with the frame [`MUSIC_LOOKAHEAD_FRAMES`] ahead (see
    /// [`music_frame`]).
    pub fn step(&mut self, ahead: &FrameInput) {
        let mut keys = ahead.keys_down;
        let mut onsets = 0u32;
        for (key, &v) in ahead.onset_velocity.iter().enumerate() {
            if v > 0 {
                keys.insert(key as u8);
                onsets += 1;
            }
        }
        if let Some(mean) = mean_pitch(keys) {
            self.register_pitch = mean;
        }
        let now = [
            self.register_pitch,
            keys.0.count_ones() as f32,
            onsets as f32 * FPS as f32,
        ];
        // Two first-order stages of half the time constant each: the mean's slope never jumps
        // at an onset (one stage would make the head start on every strike, half a second
        // ahead: a nod on every busy downbeat).
        for (k, (stage, mean)) in self.stages.iter_mut().zip(&mut self.means).enumerate() {
            let rate = (1.0 / FPS as f32) / (0.5 * MUSIC_TIME_S[k % 2]);
            *stage += rate * (now[k / 2] - *stage);
            *mean += rate * (*stage - *mean);
        }
    }

    /// The six means, in [`MUSIC_MEAN_NAMES`] order.
    pub fn values(&self) -> [f32; MUSIC_MEAN_COUNT] {
        self.means
    }
}

/// The frame the means read: [`MUSIC_LOOKAHEAD_FRAMES`] ahead of `now`, or the furthest of
/// `upcoming` known, or `now` without lookahead.
pub fn music_frame<'a, T>(now: &'a T, upcoming: &'a [T]) -> &'a T {
    match upcoming.len().min(MUSIC_LOOKAHEAD_FRAMES) {
        0 => now,
        n => &upcoming[n - 1],
    }
}

/// Mean MIDI pitch of the keys, `None` for none.
fn mean_pitch(keys: KeySet) -> Option<f32> {
    let count = keys.0.count_ones();
    (count > 0).then(|| keys.iter().map(f32::from).sum::<f32>() / count as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::metric::MetricClass;

    fn frame(keys: &[u8], struck: &[u8]) -> FrameInput {
        let mut f = FrameInput {
            keys_down: KeySet::default(),
            onset_velocity: [0; 128],
            metric: MetricClass::NoBeat,
            sustain: false,
            left_hand: KeySet::default(),
        };
        for &k in keys {
            f.keys_down.insert(k);
        }
        for &k in struck {
            f.onset_velocity[k as usize] = 80;
        }
        f
    }

    #[test]
    fn the_means_approach_the_music_at_their_own_pace_and_keep_the_register_in_silence() {
        let mut means = MusicMeans::default();
        let chord = frame(&[72, 76, 79], &[]);
        for _ in 0..(FPS as usize) {
            means.step(&chord);
        }
        let v = means.values();
        // After one second the 1 s mean has come most of the way (two stages of 0.5 s:
        // 1 - 3/e^2 = 0.59), the 4 s mean a tenth of it (two stages of 2 s).
        let target = 227.0 / 3.0;
        let share = |m: f32| (m - START_REGISTER_PITCH) / (target - START_REGISTER_PITCH);
        assert!((0.55..0.7).contains(&share(v[0])), "{v:?}");
        assert!((0.05..0.15).contains(&share(v[1])), "{v:?}");
        assert!((1.7..2.0).contains(&v[2]) && v[3] < v[2], "{v:?}");
        assert_eq!([v[4], v[5]], [0.0, 0.0]);
        // Silence keeps the register where the music was, while the keys held fall away.
        let silent = frame(&[], &[]);
        for _ in 0..(3 * FPS as usize) {
            means.step(&silent);
        }
        let later = means.values();
        assert!(later[0] > v[0] && later[0] < target, "{later:?}");
        assert!(later[2] < 0.2 * v[2], "{later:?}");
    }

    #[test]
    fn onsets_count_per_second_and_struck_keys_count_as_held() {
        let mut means = MusicMeans::default();
        // Four onsets a second of one key, struck and released within its frame.
        for f in 0..(10 * FPS as usize) {
            let struck: &[u8] = if f % 8 == 0 { &[48] } else { &[] };
            means.step(&frame(&[], struck));
        }
        let v = means.values();
        assert!((v[5] - 30.0 / 8.0).abs() < 0.5, "{v:?}");
        assert!((v[1] - 48.0).abs() < 2.0, "{v:?}");
    }

    #[test]
    fn the_means_read_the_furthest_frame_known_up_to_their_lookahead() {
        let frames: Vec<u32> = (0..40).collect();
        assert_eq!(*music_frame(&frames[0], &frames[1..]), 15);
        assert_eq!(*music_frame(&frames[0], &frames[1..5]), 4);
        assert_eq!(*music_frame(&frames[0], &frames[1..1]), 0);
    }
}
