//! The 88-key keyboard the seated body plays, in the body's world frame (metres, `x` toward
//! the treble, `y` up, `z` toward the player; origin on the floor under middle C's front
//! edge): a key's place is where a real piano's key is, so a wrist over middle C is over
//! middle C.
//!
//! Sizes are a modern piano's: white keys 23.5 mm wide (an octave 164.5 mm), 150 mm long,
//! their tops 0.72 m above the floor; black keys 95 mm long. A black key is centred on the
//! gap between its two white neighbours; real black keys sit up to 3 mm off that, which no
//! motion here can show.

use glam::DVec3;

use super::lift::PinholeCamera;

/// Lowest key of an 88-key piano (A0).
pub const LOWEST_PITCH: u8 = 21;
/// Highest key of an 88-key piano (C8).
pub const HIGHEST_PITCH: u8 = 108;
/// Middle C, the key at `x = 0`.
pub const MIDDLE_C: u8 = 60;
/// Width of a white key, metres.
pub const WHITE_KEY_WIDTH_M: f64 = 0.0235;
/// Visible length of a white key from its front edge (`z = 0`) toward the fall-board, metres.
pub const WHITE_KEY_LENGTH_M: f64 = 0.150;
/// Length of a black key from its front end, metres; it starts this much short of the
/// white keys' length, at the fall-board.
pub const BLACK_KEY_LENGTH_M: f64 = 0.095;
/// Height of the white keys' tops above the floor, metres.
pub const KEY_TOP_Y_M: f64 = 0.72;
/// How far a black key's top stands above the white keys', metres.
pub const BLACK_KEY_RISE_M: f64 = 0.012;

/// White-key index within the octave of each pitch class, `None` for the black keys.
const WHITE_OF_PITCH_CLASS: [Option<i32>; 12] = [
    Some(0),
    None,
    Some(1),
    None,
    Some(2),
    Some(3),
    None,
    Some(4),
    None,
    Some(5),
    None,
    Some(6),
];

/// Whether a MIDI pitch is a black key.
pub fn is_black(pitch: u8) -> bool {
    WHITE_OF_PITCH_CLASS[usize::from(pitch % 12)].is_none()
}

/// White keys from middle C to `pitch`'s white key (or, for a black key, to the white key
/// below it), negative below middle C.
fn white_keys_from_middle_c(pitch: i32) -> i32 {
    let octave = pitch.div_euclid(12);
    let class = pitch.rem_euclid(12) as usize;
    // A black key's lower neighbour (class - 1; class 0 is white) is a white key.
    let white = WHITE_OF_PITCH_CLASS[class]
        .or_else(|| WHITE_OF_PITCH_CLASS[class.saturating_sub(1)])
        .unwrap_or(0);
    octave * 7 + white - 35
}

/// The centre of key `pitch` across the keyboard, `x` in metres (middle C at 0). Defined for
/// every MIDI pitch, continuing the keyboard's pattern beyond the 88 keys.
pub fn key_centre_x_m(pitch: u8) -> f64 {
    let whites = f64::from(white_keys_from_middle_c(i32::from(pitch)));
    let gap = if is_black(pitch) { 0.5 } else { 0.0 };
    (whites + gap) * WHITE_KEY_WIDTH_M
}

/// The keyboard's `x` under a fractional pitch (the centre of a hand's keys, a hand on its
/// way between keys), metres: linear between the neighbouring keys' centres; clamped to the
/// MIDI range, and middle C for a non-finite pitch.
pub fn keyboard_x_m(pitch: f32) -> f64 {
    if !pitch.is_finite() {
        return 0.0;
    }
    let pitch = f64::from(pitch).clamp(0.0, 127.0);
    let below = pitch.floor().min(126.0);
    let t = pitch - below;
    let below = below as u8;
    key_centre_x_m(below) * (1.0 - t) + key_centre_x_m(below + 1) * t
}

/// `x` of the 88-key keyboard's ends, metres: A0's bass edge and C8's treble edge.
pub fn keyboard_x_range_m() -> [f64; 2] {
    let half = 0.5 * WHITE_KEY_WIDTH_M;
    [
        key_centre_x_m(LOWEST_PITCH) - half,
        key_centre_x_m(HIGHEST_PITCH) + half,
    ]
}

/// The keyboard top's four corners through `camera` (front bass, front treble, back treble,
/// back bass), `None` when one is behind it.
pub fn keyboard_outline_px(camera: &PinholeCamera) -> Option<[[f32; 2]; 4]> {
    let [x0, x1] = keyboard_x_range_m();
    let [front, back] = [0.0, -WHITE_KEY_LENGTH_M];
    let corner = |x: f64, z: f64| {
        camera
            .project(DVec3::new(x, KEY_TOP_Y_M, z))
            .map(|p| p.map(|v| v as f32))
    };
    Some([
        corner(x0, front)?,
        corner(x1, front)?,
        corner(x1, back)?,
        corner(x0, back)?,
    ])
}

/// Bit mask of the black keys among the 128 MIDI pitches, in the layout of
/// [`crate::input::frames::KeySet`].
pub const BLACK_KEY_MASK: u128 = {
    let mut mask = 0u128;
    let mut pitch = 0;
    while pitch < 128 {
        if WHITE_OF_PITCH_CLASS[pitch % 12].is_none() {
            mask |= 1u128 << pitch;
        }
        pitch += 1;
    }
    mask
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_sit_where_a_piano_has_them() {
        assert_eq!(key_centre_x_m(MIDDLE_C), 0.0);
        // An octave is seven white keys, 164.5 mm.
        for pitch in [MIDDLE_C, 61, 64, 70] {
            let octave = key_centre_x_m(pitch + 12) - key_centre_x_m(pitch);
            assert!((octave - 0.1645).abs() < 1e-9, "{pitch}: {octave}");
        }
        // C#4 between C4 and D4; E4 and F4 adjacent white keys.
        assert!((key_centre_x_m(61) - 0.5 * WHITE_KEY_WIDTH_M).abs() < 1e-9);
        assert!((key_centre_x_m(65) - key_centre_x_m(64) - WHITE_KEY_WIDTH_M).abs() < 1e-9);
        // The 88 keys: 52 white keys, 1.222 m from A0's centre to C8's plus one key.
        let whites = (LOWEST_PITCH..=HIGHEST_PITCH)
            .filter(|&p| !is_black(p))
            .count();
        assert_eq!(whites, 52);
        let [bass, treble] = keyboard_x_range_m();
        assert!((treble - bass - 1.222).abs() < 1e-3, "{bass} {treble}");
        // Every key is right of the one below it.
        for p in 0..127u8 {
            assert!(key_centre_x_m(p + 1) > key_centre_x_m(p), "{p}");
        }
    }

    #[test]
    fn fractional_pitches_interpolate_and_bad_ones_are_safe() {
        let mid = keyboard_x_m(60.5);
        assert!((mid - 0.5 * key_centre_x_m(61)).abs() < 1e-9);
        assert_eq!(keyboard_x_m(72.0), key_centre_x_m(72));
        assert_eq!(keyboard_x_m(f32::NAN), 0.0);
        assert_eq!(keyboard_x_m(500.0), key_centre_x_m(127));
        assert_eq!(keyboard_x_m(-3.0), key_centre_x_m(0));
        assert_eq!(BLACK_KEY_MASK.count_ones(), 53);
        for pitch in 0..128u8 {
            assert_eq!(
                (BLACK_KEY_MASK >> pitch) & 1 == 1,
                is_black(pitch),
                "{pitch}"
            );
        }
        assert!(is_black(61) && !is_black(60) && is_black(106) && !is_black(108));
    }
}
