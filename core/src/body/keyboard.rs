//! An 88-key piano keyboard in the body's world frame: every key where a real piano has it.
//!
//! White keys are 23.5 mm wide (an octave spans 164.5 mm), middle C's centre is at `x = 0`,
//! the keys' front edge at `z = 0`, and they run 150 mm back toward the fall-board (`-z`).
//! Black keys sit on the boundary of the two white keys they lie between (real pianos shift
//! the groups C#-D# and F#-G#-A# by a millimetre or two; the performer's hands do not feel it).

use glam::Vec3;

/// Lowest key of an 88-key piano (A0), MIDI pitch.
pub const LOWEST_PITCH: u8 = 21;

/// Highest key of an 88-key piano (C8), MIDI pitch.
pub const HIGHEST_PITCH: u8 = 108;

/// Middle C, MIDI pitch: its key's centre is the origin of `x`.
pub const MIDDLE_C: u8 = 60;

/// Width of a white key (and the spacing of white key centres), m.
pub const WHITE_KEY_WIDTH_M: f32 = 0.0235;

/// Length of a white key's visible top, from its front edge to the fall-board, m.
pub const WHITE_KEY_LENGTH_M: f32 = 0.150;

/// Length of a black key's top, from the fall-board forward, m.
pub const BLACK_KEY_LENGTH_M: f32 = 0.095;

/// Height of the white keys' top surface above the floor, m (a grand or upright's 72 cm).
pub const KEY_TOP_Y_M: f32 = 0.72;

/// How far a black key's top stands above the white keys', m.
pub const BLACK_KEY_RISE_M: f32 = 0.012;

/// `z` of the fall-board: the back end of the keys, m.
pub const FALLBOARD_Z_M: f32 = -WHITE_KEY_LENGTH_M;

/// True for the black keys (C#, D#, F#, G#, A#).
pub fn is_black(pitch: u8) -> bool {
    matches!(pitch % 12, 1 | 3 | 6 | 8 | 10)
}

/// Index of the white key at or just below `pitch`, counted from C-1 (MIDI pitch 0).
fn white_index(pitch: u8) -> i32 {
    const IN_OCTAVE: [i32; 12] = [0, 0, 1, 1, 2, 3, 3, 4, 4, 5, 5, 6];
    (pitch / 12) as i32 * 7 + IN_OCTAVE[(pitch % 12) as usize]
}

/// `x` of a key's centre, m: white keys every [`WHITE_KEY_WIDTH_M`] from middle C, black keys
/// on the boundary of their white neighbours. Pitches outside the piano extrapolate.
pub fn key_centre_x_m(pitch: u8) -> f32 {
    let whites = white_index(pitch) - white_index(MIDDLE_C);
    let offset = if is_black(pitch) { 0.5 } else { 0.0 };
    (whites as f32 + offset) * WHITE_KEY_WIDTH_M
}

/// `x` under a fractional pitch (a hand's centre between keys), m: linear between the two
/// neighbouring key centres, clamped to the piano's range.
pub fn pitch_x_m(pitch: f32) -> f32 {
    let p = if pitch.is_finite() {
        pitch.clamp(LOWEST_PITCH as f32, HIGHEST_PITCH as f32)
    } else {
        MIDDLE_C as f32
    };
    let lo = p.floor() as u8;
    let hi = lo.saturating_add(1).min(HIGHEST_PITCH);
    let (x0, x1) = (key_centre_x_m(lo), key_centre_x_m(hi));
    x0 + (p - lo as f32) * (x1 - x0)
}

/// Middle of a key's top surface, where a finger presses it, in the world frame, m.
pub fn key_top_centre_m(pitch: u8) -> Vec3 {
    if is_black(pitch) {
        Vec3::new(
            key_centre_x_m(pitch),
            KEY_TOP_Y_M + BLACK_KEY_RISE_M,
            FALLBOARD_Z_M + 0.5 * BLACK_KEY_LENGTH_M,
        )
    } else {
        Vec3::new(key_centre_x_m(pitch), KEY_TOP_Y_M, -0.5 * WHITE_KEY_LENGTH_M)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_sit_where_a_real_piano_has_them() {
        assert_eq!(key_centre_x_m(MIDDLE_C), 0.0);
        // A0 is 23 white keys below middle C, C8 28 above (four octaves).
        assert!((key_centre_x_m(LOWEST_PITCH) + 23.0 * 0.0235).abs() < 1e-6);
        assert!((key_centre_x_m(HIGHEST_PITCH) - 28.0 * 0.0235).abs() < 1e-6);
        // 52 white keys: 1.222 m between the outer keys' outer edges.
        let span = key_centre_x_m(HIGHEST_PITCH) - key_centre_x_m(LOWEST_PITCH) + WHITE_KEY_WIDTH_M;
        assert!((span - 1.222).abs() < 1e-5, "{span}");
        let whites = (LOWEST_PITCH..=HIGHEST_PITCH).filter(|&p| !is_black(p)).count();
        assert_eq!(whites, 52);
        // An octave is 164.5 mm; C#4 lies halfway between C4 and D4.
        assert!((key_centre_x_m(72) - 0.1645).abs() < 1e-6);
        assert!((key_centre_x_m(61) - 0.5 * key_centre_x_m(62)).abs() < 1e-6);
        // Keys increase to the right, strictly for the white ones.
        for p in LOWEST_PITCH..HIGHEST_PITCH {
            assert!(key_centre_x_m(p + 1) > key_centre_x_m(p), "{p}");
        }
    }

    #[test]
    fn fractional_pitches_interpolate_and_clamp() {
        assert!((pitch_x_m(60.5) - 0.5 * key_centre_x_m(61)).abs() < 1e-6);
        assert_eq!(pitch_x_m(0.0), key_centre_x_m(LOWEST_PITCH));
        assert_eq!(pitch_x_m(127.0), key_centre_x_m(HIGHEST_PITCH));
        assert_eq!(pitch_x_m(f32::NAN), 0.0);
        let black = key_top_centre_m(61);
        let white = key_top_centre_m(60);
        assert!(black.y > white.y && black.z < white.z);
    }
}
