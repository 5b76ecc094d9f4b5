//! Procedural performer: plausible upper-body pianist motion from notes and beats, without a
//! network. It makes training data when no recordings exist, and it is a generation mode of
//! its own, live in the plugin included: [`ProceduralPerformer::step`] runs frame by frame,
//! causally, with whatever lookahead the caller has, on fixed-size state, and never allocates.
//!
//! Poses are in pixels on the authors' 720x480 image plane (x right, y down, camera at the
//! player's left front), calibrated against the authors' model outputs (see the constants).
//! In this view the player's right hand is at the image left, and the keyboard runs from the
//! low keys at the lower right toward the high keys at the upper left.
//!
//! Rules, applied every 1/30 s frame:
//!
//! 1. **Hands.** Each key belongs to a hand ([`crate::input::hands`]: by part or by pitch with
//!    hysteresis; live, a streaming [`HandSplitter`] assigns each onset as it arrives).
//! 2. **Keyboard position.** A hand aims its wrist over the centre of the keys it holds on
//!    the 3-D keyboard ([`crate::body::keyboard`], a real piano's key places), nearer the
//!    fall-board on black keys, with a slow drift of its depth; toward its own end of the
//!    keyboard (the left hand in the bass) the wrist stays inward and the outer fingers
//!    reach ([`wrist_pitch`]); in the image it aims at that
//!    point's projection ([`wrist_over_key_px`]), pulled at most about 5 cm off it by the
//!    music's slow means (`WRIST_SLOW_GAIN`, `WRIST_FROM_MUSIC`, fitted to the authors'
//!    model: the hands lean toward the register the music is in, the fingers reach their
//!    keys). When its next onset is known
//!    (lookahead) it moves toward it ahead of time: a free hand at once, a hand still holding
//!    keys progressively over the last [`Style::anticipation_s`].
//! 3. **Lift and strike.** Before a known onset the wrist lifts (more for louder notes);
//!    at the onset it strikes down with a depth scaled by velocity and [`Style::amplitude`],
//!    rests on the keys while they are held and hovers just above them once released.
//! 4. **Rest.** A hand with nothing held, nothing struck for [`Style::rest_after_s`] and no
//!    onset within the lookahead drops to its rest position in the lap; with both hands
//!    resting the torso sits back and stops swaying.
//! 5. **Arms.** On the 2-D rig, elbows come from two-link inverse kinematics from the
//!    shoulder to the wrist with fixed upper-arm and forearm lengths, taking the bend seen in
//!    every frame of the reference (the elbow on the +x side of the shoulder-wrist line); the
//!    3-D body's arms are solved again in 3-D by rule 11.
//! 6. **Torso.** The head, neck and shoulders follow where both wrists are going (their
//!    targets' displacement from their neutral places) through a coupling fitted to the
//!    authors' model (`TRUNK_FROM_WRISTS`, scaled by [`Style::lean`]): reaching up the
//!    keyboard brings the head and shoulders forward, the near (left) shoulder follows both
//!    hands. The trunk also leans into loud,
//!    busy passages (a running mean of onset density times velocity), and each shoulder
//!    follows its wrist's strikes. Last, the head and shoulders keep part of that motion
//!    (`TRUNK_OWN_GAIN`) and go with the music's slow means (`TRUNK_FROM_MUSIC`,
//!    [`crate::synthesis::music_means`]): toward the register of the last seconds, with how
//!    many keys are held and struck; both fitted to the authors' model.
//! 7. **Beat.** The body sways side to side, switching side on beats (at most every
//!    `SWAY_MIN_FLIP_S`; on a slow timer when no beats are given), by [`Style::sway_px`].
//! 8. **Head.** The nose follows the torso, and nods forward and down, a few pixels, on
//!    downbeats (full [`Style::nod_px`]), strong onsets (louder than the running mean, or big
//!    chords) and, a little, on other beats: real players' heads hardly keep the beat.
//! 9. **Dynamics.** Every target is followed by a second-order spring-damper (natural
//!    frequency times [`Style::agility`], damping ratio times [`Style::damping`]) integrated
//!    at a fixed 1/30 s step, so motion is smooth and slightly springy.
//! 10. **Individuality.** A seed (ChaCha8) varies body proportions, where the player sits,
//!     the gains of the style and a quick postural drift of head, wrists and shoulders; the
//!     same seed and input give bit-identical output, and [`ProceduralPerformer::reset`]
//!     replays it.
//!
//! 11. **The 3-D body.** The trunk of the 2-D rig of rules 1-10 is lifted to the seated 3-D
//!     body ([`crate::body::lift`], fixed bone lengths, the authors' camera); each wrist goes
//!     where the ray of its image target meets the hand's depth over the keyboard, so a hand
//!     over middle C has its wrist over middle C (within the music's pull), and the elbows
//!     come from two-bone IK in 3-D
//!     ([`crate::body::arm`], bent out to the side as at rest). The frame's pose is that
//!     body's projection: the performer's 2-D skeleton and its 3-D body
//!     ([`ProceduralPerformer::body`], [`perform_bodies`]) are one motion, equal to rounding.
//!     Where a target is beyond the body's reach, the body keeps its bone lengths and the
//!     skeleton follows the body.
//!
//! The sustain pedal moves no joint of the upper body and is ignored.

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::body::arm::{place_arm, LEFT_ARM, RIGHT_ARM};
use crate::body::keyboard::{keyboard_x_m, BLACK_KEY_MASK};
use crate::body::lift::{lift_pose, LiftBody, LiftReport, PinholeCamera};
use crate::body::Pose3;
use crate::input::frames::{FrameInput, KeySet};
use crate::input::hands::{assign_hands, handed_frames, Hand, HandSplitter, HandedFrame};
use crate::input::metric::{Beat, MetricClass};
use crate::input::midi::Note;
use crate::input::time::FPS;
use crate::skeleton::{joint, Pose, JOINT_COUNT};
use crate::synthesis::drift::{ornstein_uhlenbeck_step, PosturalDrift};
use crate::synthesis::music_means::{music_frame, MusicMeans, MUSIC_MEAN_COUNT};
use crate::synthesis::spring::Spring;

/// Fixed time step of the dynamics: one video frame.
pub const FRAME_DT_S: f32 = (1.0 / FPS) as f32;

/// Upcoming frames [`ProceduralPerformer::step`] looks at (1 s); later ones are ignored.
pub const MAX_LOOKAHEAD_FRAMES: usize = 30;

/// Lookahead [`perform`] gives the performer: 15 frames, 0.5 s.
pub const PERFORM_LOOKAHEAD_FRAMES: usize = 15;

/// Canvas width of the authors' image plane.
pub const CANVAS_WIDTH_PX: f32 = 720.0;

/// Canvas height of the authors' image plane.
pub const CANVAS_HEIGHT_PX: f32 = 480.0;

/// Mean pose of the authors' model over their four example pieces, the average of the
/// per-piece means of `reference/{Bach_FrenchSuite_1, Beethoven_No31_Op110_Ch1,
/// Mozart_K545_Ch2, song_wo_words}/pixels_eval.npy`, frames 30..n-30, OpenPose order.
pub const REFERENCE_MEAN_POSE_PX: [[f32; 2]; JOINT_COUNT] = [
    [318.75, 131.10],
    [384.28, 195.48],
    [327.28, 192.20],
    [298.08, 300.40],
    [242.00, 354.20],
    [440.18, 196.43],
    [432.28, 358.00],
    [313.38, 390.03],
];

/// Neutral pose of the head and torso relative to [`REFERENCE_MEAN_POSE_PX`]. Nods, strikes,
/// the trunk's coupling to the hands and leaning into loud passages all push one way, so the
/// neutral pose sits this far from the reference mean for the mean of [`perform`] to come out
/// on the authors' model's: over the 51 ASAP performances, by the mean-pose offsets that
/// `fit_performer` prints (to within 0.5 px). The authors' model's mean there is up to 9 px
/// from its mean on its four examples (the wrists most: ASAP's music spreads the hands
/// wider), where the calibration test checks the performer within its tolerances. Arm
/// joints unused.
const NEUTRAL_CORRECTION_PX: [[f32; 2]; JOINT_COUNT] = [
    [-0.4, -5.8],
    [-1.0, -5.4],
    [-1.5, -3.6],
    [0.0, 0.0],
    [0.0, 0.0],
    [0.3, -5.1],
    [0.0, 0.0],
    [0.0, 0.0],
];

/// Upper-arm and forearm lengths `[upper, fore]` per hand `[left, right]`: the mean 2D limb
/// lengths in the same reference frames (left 164/158/167/158 and 126/123/127/121 px, right
/// 113/110/117/111 and 81/86/79/75 px). The left arm is nearer the camera, hence longer.
pub const ARM_LENGTHS_PX: [[f32; 2]; 2] = [[163.2, 124.4], [113.0, 80.3]];

/// Pitch each hand `[left, right]` is over at its neutral wrist position: the mean pitch of
/// each hand's notes by [`assign_hands`] over the four reference pieces (left
/// 54.8/57.9/59.9/59.3, right 71.7/75.6/73.3/66.0).
const NEUTRAL_PITCH: [f32; 2] = [58.0, 71.7];

/// Wrist position `[left, right]` over [`NEUTRAL_PITCH`]: the reference mean wrists plus a
/// correction, tuned like [`NEUTRAL_CORRECTION_PX`] so that [`perform`] on the 51 ASAP
/// performances reproduces the authors' model's mean wrists there (to 0.1 px) despite the
/// lopsided lift, strike, reach and rest.
const NEUTRAL_WRIST_PX: [[f32; 2]; 2] = [[306.8, 385.9], [233.5, 351.2]];

/// Height and depth `[y, z]` of each wrist `[left, right]` while its hand plays white keys,
/// metres in the body's world frame: solved so that the wrist over [`NEUTRAL_PITCH`]'s key
/// projects through the authors' camera onto [`NEUTRAL_WRIST_PX`] (a test checks it). Some
/// 8-13 cm in front of the keys' front edge and 4-8 cm above their tops, as a pianist's
/// wrists are; through that camera the real keyboard's 13.7 mm per semitone then moves a
/// wrist 3-4 px along the image and 1.5-2.5 px up per semitone near the middle of the
/// keyboard, the slope of the reference's wrists on the keys they play (-2.4..-3.3 px in x,
/// -0.6..-1.6 px in y by a regression that underestimates it).
const WRIST_OVER_KEYS_M: [[f64; 2]; 2] = [[0.758_84, 0.125_83], [0.802_68, 0.077_83]];
/// Share of a hand's move away from its [`NEUTRAL_PITCH`] toward its own end of the keyboard
/// (`[left: the bass, right: the treble]`) that its wrist makes; the outer fingers reach the
/// rest, as a left hand takes a low bass note with its fifth finger while the wrist stays
/// inward (at 0.65 a wrist two octaves down is some 11 cm inside the key, under the hand).
/// Fitted with `pianist compare` to the authors' model on the 51 shared ASAP performances:
/// its left wrist goes into the bass at about 2.1 px per semitone where the keyboard under
/// this camera runs 3.9 px, its right wrist into the treble at the keyboard's own rate
/// (left shares 1.0 / 0.75 / 0.7 / 0.65 / 0.6 with the rest as it is now: MAE ratio 1.08 /
/// 0.98 / 0.97 / 0.95 / 0.96, spread 0.99 / 0.87 / 0.85 / 0.82 / 0.81). Toward the middle
/// both wrists follow their keys in full.
const REACH_SHARE: [f32; 2] = [0.65, 1.0];
/// How much nearer the fall-board a hand plays black keys than white ones, metres: the
/// black keys are shorter and stand back, so the hand moves in for them.
const BLACK_KEY_IN_M: f32 = 0.025;
/// Depth `z` of the wrists before the first frame, metres (in the lap, nearer the body);
/// afterwards a resting hand goes to the depth the lift of the 2-D rig gives its wrist.
const REST_DEPTH_M: f32 = 0.20;
/// Slow drift of each wrist's depth (toward and away from the fall-board): standard
/// deviation m and time constant s, like [`crate::synthesis::drift::DRIFT`]'s for the image.
const DEPTH_DRIFT: (f32, f32) = (0.012, 0.8);
/// Spring of a wrist's depth, Hz and damping ratio: slower than its move along the keys.
const DEPTH_HZ: f32 = 2.0;
const DEPTH_ZETA: f32 = 1.0;

/// Turn of each elbow `[left, right]` about its shoulder-wrist line from the rest pose's
/// side, radians ([`place_arm`]): the left elbow a little higher and further out in the
/// image, where the authors' model has it on the ASAP performances (left 0 / 0.1 / 0.2: MAE
/// ratio 0.949 / 0.945 / 0.948; right -0.1: 0.952).
const ELBOW_SWIVEL_RAD: [f64; 2] = [0.1, 0.0];

/// Rest position of each wrist `[left, right]` relative to its neutral position: hands
/// dropped toward the lap, nearer the body. The reference has no rest (its model output in
/// long silences is meaningless), so this is placed by hand, within reach of the arms.
const REST_OFFSET_PX: [[f32; 2]; 2] = [[30.0, 18.0], [25.0, 12.0]];

/// How much of the torso displacement (leaning into loud passages, sitting back, sway and
/// drift) each joint takes: the head more than the neck, the near (left) shoulder more than
/// the far one, as in the reference.
const TORSO_GAIN: [f32; JOINT_COUNT] = [1.3, 1.0, 0.75, 0.0, 0.0, 1.25, 0.0, 0.0];

/// The trunk joints [`TRUNK_FROM_WRISTS`] and [`TRUNK_FROM_MUSIC`] move, in their order.
pub const TRUNK_JOINTS: [usize; 4] = [
    joint::NOSE,
    joint::NECK,
    joint::RIGHT_SHOULDER,
    joint::LEFT_SHOULDER,
];

/// How the trunk follows the hands: px of each trunk joint's `[x, y]` displacement per px of
/// the wrists' displacement from their neutral places, `[left x, left y, right x, right y]`.
/// Fitted to the authors' model on the 51 ASAP performances of `../shared/data/asap` by
/// `cargo run --release --example fit_performer -- REF PERFORMER` (least squares of each of
/// the reference's trunk coordinates on this performer's own wrists 3 frames earlier, per
/// performance about its mean; the fit's r with the reference's trunk is 0.43 / 0.10 for the
/// nose, 0.49 / 0.41 the neck, 0.37 / 0.20 the right and 0.58 / 0.58 the left shoulder,
/// x / y). Fitted on the reference's own wrists instead, as before, the coupling described
/// how the reference's trunk goes with the reference's hands, which the performer's hands
/// match only at r 0.6; the performer's trunk then reached a mean r of 0.36, now 0.40. (These
/// numbers are the fit to the performer one calibration step before its final mean pose;
/// refitted on the final performer, `fit_performer` prints the same to within 0.005.)
/// Reaching for the high keys (right wrist to the image left and up) brings the head and
/// shoulders forward; the near shoulder follows both hands.
const TRUNK_FROM_WRISTS: [[[f32; 4]; 2]; 4] = [
    [[0.084, -0.026, 0.260, 0.183], [0.054, 0.040, 0.004, -0.065]],
    [[0.094, 0.009, 0.195, 0.155], [0.043, 0.038, 0.037, 0.005]],
    [
        [0.051, -0.029, 0.143, 0.112],
        [0.005, 0.002, -0.028, -0.042],
    ],
    [[0.146, 0.054, 0.257, 0.197], [0.076, 0.076, 0.092, 0.048]],
];

/// Share of [`TRUNK_FROM_WRISTS`] the trunk follows per unit of [`Style::lean`]: the calm
/// preset (lean 0.4, the command line's default, with which the figures are measured) follows
/// at 1.69 times the fitted coupling, the default style (0.65) at 2.75 times; more than 1
/// makes up for a least squares fit's shrinkage toward zero (by its r) and brings the
/// trunk's spread near the reference's. Chosen with `pianist compare` (README, "Judging a
/// generator"): the calm preset at 0.62 / 0.98 / 1.23 / 1.54 / 1.69 / 1.85 times gave mean r
/// 0.446 / 0.458 / 0.460 / 0.461 / 0.461 / 0.460, spread 0.66 / 0.72 / 0.76 / 0.81 / 0.84 /
/// 0.87 and MAE ratio 0.94 / 0.93 / 0.93 / 0.93 / 0.94 / 0.95.
const TRUNK_FOLLOW_PER_LEAN: f32 = 2.75 / 0.65;
/// Spring frequency of the trunk following the hands, Hz. The trunk follows where the wrists
/// are going (their targets, which move ahead of known onsets), not where they are: following
/// the wrists themselves at the torso's 1.05 Hz, the performer's trunk came some 0.6 s after
/// the authors' model's (its best lag); the change raised the mean r from 0.434 to 0.438,
/// measured with the trunk coupling of the time.
const TRUNK_FOLLOW_HZ: f32 = 1.6;
/// Share of its own motion each trunk joint (in [`TRUNK_JOINTS`] order, `[x, y]`) keeps
/// about its neutral place, before [`TRUNK_FROM_MUSIC`] adds the music's slow means: the
/// least-squares weight of the performer's own trunk coordinate in the fit that
/// `examples/fit_trunk_music.rs` makes, times [`TRUNK_MUSIC_BOOST`].
pub const TRUNK_OWN_GAIN: [[f32; 2]; 4] = [
    [0.722, 0.754],
    [0.662, 0.614],
    [0.769, 0.592],
    [0.594, 0.558],
];
/// How each trunk joint ([`TRUNK_JOINTS`] order, `[x, y]`) moves with the music's slow means
/// ([`MusicMeans::values`], each less its [`MUSIC_NEUTRAL`]), px per unit, at the calm
/// preset's lean (proportional to [`Style::lean`]): the head and shoulders go toward the
/// register the music has been in for the last seconds and sink or rise with how many keys
/// are held and struck. Fitted with `examples/fit_trunk_music.rs` (least squares of the
/// authors' model's trunk coordinates on the performer's own and these six means, per
/// performance about its mean, on the 51 ASAP performances), times [`TRUNK_MUSIC_BOOST`].
pub const TRUNK_FROM_MUSIC: [[[f32; MUSIC_MEAN_COUNT]; 2]; 4] = [
    [
        [-0.435, 0.460, 0.383, 1.270, -1.228, 0.267],
        [-0.183, 0.033, -2.607, -1.864, 0.684, -0.319],
    ],
    [
        [-0.555, 0.335, -0.320, 1.238, -0.729, 0.321],
        [-0.282, 0.135, -1.015, 0.033, -0.059, -0.091],
    ],
    [
        [-0.192, 0.230, -0.295, 0.311, -0.633, 0.320],
        [0.026, 0.045, -0.886, -0.570, 0.123, -0.176],
    ],
    [
        [-0.958, 0.434, -0.371, 2.008, -0.802, 0.316],
        [-0.542, 0.226, -1.312, 0.703, -0.255, 0.037],
    ],
];
/// [`MusicMeans::values`] at which [`TRUNK_FROM_MUSIC`] moves nothing: their frame-weighted
/// means over the 51 ASAP performances, as `fit_trunk_music` prints them.
pub const MUSIC_NEUTRAL: [f32; MUSIC_MEAN_COUNT] = [62.189, 62.202, 2.075, 2.050, 9.760, 9.707];
/// Factor on the least-squares gains of [`TRUNK_OWN_GAIN`] and [`TRUNK_FROM_MUSIC`]: a fit
/// shrinks toward zero by its r; 1.3 brings the trunk's spread back (chosen with `pianist
/// compare`, see the README's *Judging a generator*).
pub const TRUNK_MUSIC_BOOST: f32 = 1.3;
/// The wrists [`WRIST_SLOW_GAIN`] and [`WRIST_FROM_MUSIC`] move, by hand `[left, right]`.
pub const WRIST_JOINTS: [usize; 2] = [joint::LEFT_WRIST, joint::RIGHT_WRIST];
/// Where the slow part of each wrist `[left, right]` sits on average, px: the frame-weighted
/// mean of the performer's own over the 51 ASAP performances (the wrist tables at rest), as
/// `fit_trunk_music` prints it, so that [`WRIST_SLOW_GAIN`] draws the wrists toward their
/// usual place and moves their mean pose by nothing.
pub const WRIST_SLOW_NEUTRAL_PX: [[f32; 2]; 2] = [[319.144, 398.814], [233.528, 355.968]];
/// Time constant of the slow part of each wrist's motion ([`SlowPart`]), s.
pub const WRIST_SLOW_TIME_S: f32 = 0.3;
/// Share of the slow part of its own motion ([`SlowPart`] of the wrist's place over the keys,
/// lift and strike included) each wrist `[left, right]` keeps, `[x, y]`, before
/// [`WRIST_FROM_MUSIC`] adds the music's slow means; the faster rest (strikes, lifts, quick
/// moves) is kept whole. The authors' model's wrists follow where the music has been for the
/// last seconds more, and each hand's own keys less, than a hand over its keys does (its
/// r(left wrist x, left-hand pitch) is -0.54, the performer's was -0.85): the least-squares
/// weight of the slow part in the fit `examples/fit_trunk_music.rs` makes, times
/// [`WRIST_MUSIC_BOOST`].
pub const WRIST_SLOW_GAIN: [[f32; 2]; 2] = [[0.601, 0.479], [0.709, 0.465]];
/// How each wrist (`[left, right]`, `[x, y]`) moves with the music's slow means
/// ([`MusicMeans::values`], each less its [`MUSIC_NEUTRAL`]), px per unit, at the calm
/// preset's amplitude (proportional to [`Style::amplitude`]): both hands go toward the
/// register the music is in. Fitted with `examples/fit_trunk_music.rs` like
/// [`TRUNK_FROM_MUSIC`], times [`WRIST_MUSIC_BOOST`].
pub const WRIST_FROM_MUSIC: [[[f32; MUSIC_MEAN_COUNT]; 2]; 2] = [
    [
        [-2.247, 0.458, 0.455, 0.269, -0.688, -0.393],
        [-1.078, 0.194, 0.162, 3.249, -0.385, 0.082],
    ],
    [
        [-0.545, 0.006, -1.071, -0.262, -0.807, -0.908],
        [-0.423, -0.004, -0.506, 1.724, -0.494, -0.220],
    ],
];
/// Factor on the least-squares gains of [`WRIST_SLOW_GAIN`] and [`WRIST_FROM_MUSIC`]: the fit
/// shrinks toward zero by its r; 1.3, as the trunk's, brings the wrists' spread back (chosen
/// with `pianist compare`, see the README's *Judging a generator*: 1.1 left a spread of 0.77,
/// 1.5 swung the elbows to twice the reference's).
pub const WRIST_MUSIC_BOOST: f32 = 1.3;
/// Largest offset, px per image axis, by which [`WRIST_SLOW_GAIN`] and [`WRIST_FROM_MUSIC`]
/// move a wrist from its place over the keys it plays (a soft limit: `tanh`). 15 px is about
/// 5 cm along the keyboard under this camera (3.9 px per semitone): the wrist may sit that
/// far off the centre of its keys, as a player's does when the fingers reach sideways, and the
/// keys stay under the hand. Unlimited, the wrists went up to 100 px (35 cm) off their keys;
/// limited, the performer's mean r with the authors' model is 0.003 lower (0.503).
const WRIST_MUSIC_LIMIT_PX: f32 = 15.0;
/// Time constant with which a hand takes up [`WRIST_SLOW_GAIN`] and [`WRIST_FROM_MUSIC`] as
/// it starts to play, and lets them go as it goes to rest, s.
const WRIST_MUSIC_FADE_S: f32 = 0.5;
/// Torso displacement when both hands rest: sitting back, away from the keyboard.
const REST_SIT_BACK_PX: [f32; 2] = [8.0, 3.0];
/// Torso displacement per unit of playing intensity: leaning into loud, busy passages,
/// toward the keyboard (image left and down), at the default lean.
const INTENSITY_LEAN_PX: [f32; 2] = [-10.0, 5.0];
/// Intensity 1 is this many onsets per second at full velocity.
const INTENSITY_ONSETS_PER_S: f32 = 8.0;
/// Time constant of the intensity's running mean, s.
const INTENSITY_TIME_S: f32 = 1.0;
/// Highest intensity that still leans further.
const INTENSITY_MAX: f32 = 2.0;
/// Share of its wrist's lift and strike that each shoulder follows.
const SHOULDER_LIFT_SHARE: f32 = 0.3;
/// Direction of a nod: forward (toward the keyboard, image left) and down.
const NOD_DIR: [f32; 2] = [-0.3, 0.954];

/// Strike depth at full velocity and amplitude 1, px down. This and [`LIFT_HEIGHT_PX`] (9
/// and 10 px before) were raised for the wrists' speed, which the wrist's reach
/// ([`REACH_SHARE`]) lowered: speed ratio to the authors' model 0.82 -> 0.87 at the same MAE.
const STRIKE_DEPTH_PX: f32 = 12.0;
/// Lift before an onset at full velocity and amplitude 1, px up.
const LIFT_HEIGHT_PX: f32 = 13.0;
/// Hover height of a hand over keys it has released, px.
const HOVER_PX: f32 = 3.0;
/// Depth a hand rests at on keys it holds, px.
const KEY_CONTACT_PX: f32 = 1.5;
/// Frames the strike target is held after an onset.
const PRESS_FRAMES: u8 = 2;
/// Share of the anticipation time over which the wrist lifts before a known onset.
const LIFT_SHARE: f32 = 0.6;

/// Spring natural frequencies (Hz) and damping ratios, before the style's multipliers.
pub(crate) const WRIST_HZ: f32 = 3.0;
pub(crate) const WRIST_ZETA: f32 = 0.85;
const LIFT_HZ: f32 = 6.0;
const LIFT_ZETA: f32 = 0.45;
const TORSO_HZ: f32 = 1.05;
const TORSO_ZETA: f32 = 1.0;
const SWAY_HZ: f32 = 0.9;
const SWAY_ZETA: f32 = 0.8;
const NOD_HZ: f32 = 1.8;
const NOD_ZETA: f32 = 0.5;

/// Shortest time between two sway flips, s: fast beats flip every other beat or so.
const SWAY_MIN_FLIP_S: f32 = 0.55;
/// Without beats for this long the sway runs on its own timer, s.
const SWAY_NO_BEAT_S: f32 = 3.0;
/// Period of the sway timer without beats, s (one flip per period).
const SWAY_TIMER_S: f32 = 1.2;
/// Strength of a sway flip on a downbeat and on another beat.
const SWAY_STRENGTH: [f32; 2] = [1.0, 0.75];

/// Nod strength on a downbeat, a strong onset and another beat.
const NOD_STRENGTH: [f32; 3] = [1.0, 0.7, 0.5];
/// Frames a nod target is held.
const NOD_HOLD_FRAMES: u8 = 7;
/// Shortest time between two nods, s.
const NOD_MIN_GAP_S: f32 = 0.3;
/// An onset this much louder than the running mean velocity is strong.
const STRONG_ONSET_MARGIN: f32 = 12.0;
/// Onsets in one frame that make a strong chord (when not softer than the mean).
const STRONG_CHORD_NOTES: usize = 3;
/// Rate of the running mean of onset velocities, per onset frame.
const VELOCITY_MEAN_RATE: f32 = 0.1;

/// Share of its drift a wrist keeps at rest in the lap.
const REST_DRIFT_SHARE: f32 = 0.5;

/// Seeded variation: body proportions (share), where the player sits relative to the
/// keyboard (px), style gains (share), spring frequencies (share).
const VARY_SCALE: f32 = 0.03;
const VARY_SEAT_PX: [f32; 2] = [4.0, 3.0];
const VARY_GAIN: f32 = 0.12;
const VARY_FREQ: f32 = 0.08;

/// Joints of each arm `[left, right]`: shoulder, elbow, wrist.
const ARM_JOINTS: [[usize; 3]; 2] = [
    [joint::LEFT_SHOULDER, joint::LEFT_ELBOW, joint::LEFT_WRIST],
    [
        joint::RIGHT_SHOULDER,
        joint::RIGHT_ELBOW,
        joint::RIGHT_WRIST,
    ],
];

/// Where a hand's wrist is in 3-D when the hand is centred over a (fractional) pitch of the
/// 3-D keyboard ([`crate::body::keyboard`]), metres: over the key ([`wrist_pitch`] of it
/// toward the hand's own end of the keyboard), at the hand's `WRIST_OVER_KEYS_M` height,
/// and at depth `depth_z_m` (the hand's white-key depth, less `BLACK_KEY_IN_M` on black
/// keys).
pub fn wrist_over_key_m(hand: Hand, pitch: f32, depth_z_m: f32) -> DVec3 {
    DVec3::new(
        keyboard_x_m(wrist_pitch(hand, pitch)),
        WRIST_OVER_KEYS_M[hand.index()][0],
        f64::from(depth_z_m),
    )
}

/// The pitch a hand's wrist is over when the hand is centred over `pitch`: the pitch itself
/// toward the middle of the keyboard, `REACH_SHARE` (0.65 for the left hand, 1 for the right) of
/// the way from the hand's `NEUTRAL_PITCH` toward its own end.
pub fn wrist_pitch(hand: Hand, pitch: f32) -> f32 {
    let h = hand.index();
    let from_neutral = pitch - NEUTRAL_PITCH[h];
    let outward = match hand {
        Hand::Left => from_neutral < 0.0,
        Hand::Right => from_neutral > 0.0,
    };
    if outward {
        NEUTRAL_PITCH[h] + REACH_SHARE[h] * from_neutral
    } else {
        pitch
    }
}

/// Where a hand's wrist appears on the authors' image plane when the hand plays white keys
/// centred over a pitch, px: the projection of [`wrist_over_key_m`].
pub fn wrist_over_key_px(hand: Hand, pitch: f32) -> [f32; 2] {
    let depth = WRIST_OVER_KEYS_M[hand.index()][1] as f32;
    project_px(
        &PinholeCamera::authors(),
        wrist_over_key_m(hand, pitch, depth),
        NEUTRAL_WRIST_PX[hand.index()],
    )
}

/// `p`'s pixel through `camera`, `fallback` behind it.
fn project_px(camera: &PinholeCamera, p: DVec3, fallback: [f32; 2]) -> [f32; 2] {
    camera
        .project(p)
        .map_or(fallback, |[x, y]| [x as f32, y as f32])
}

/// How a performer moves: the parameters that make distinct players.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Style {
    /// Scale of the wrist lift before onsets and the strike depth (1 = calibrated).
    pub amplitude: f32,
    /// How much the trunk follows the hands: the calm preset's 0.4 follows at 1.2 times
    /// the coupling fitted to the authors' model (`TRUNK_FROM_WRISTS`), proportionally.
    pub lean: f32,
    /// Head nod on a downbeat, px.
    pub nod_px: f32,
    /// Side-to-side sway with the beat, px each way. The presets' were halved (calm 6 -> 3 px,
    /// default 12 -> 6, expressive 17 -> 12): the authors' model hardly sways with the beat,
    /// and calm's MAE ratio against it went from 0.953 to 0.951 at the same r.
    pub sway_px: f32,
    /// Multiplier of every spring's natural frequency: higher is quicker, more agile motion.
    pub agility: f32,
    /// Multiplier of every spring's damping ratio: lower is bouncier.
    pub damping: f32,
    /// How early a hand moves toward and lifts before a known onset, s.
    pub anticipation_s: f32,
    /// Idle time after which a hand goes to rest, s.
    pub rest_after_s: f32,
}

impl Default for Style {
    /// A moderate player: the calibrated middle between [`Style::calm`] and
    /// [`Style::expressive`].
    fn default() -> Self {
        Style {
            amplitude: 1.0,
            lean: 0.65,
            nod_px: 3.0,
            sway_px: 6.0,
            agility: 1.0,
            damping: 1.0,
            anticipation_s: 0.25,
            rest_after_s: 1.5,
        }
    }
}

impl Style {
    /// Names of the presets, as [`Style::preset`] takes them.
    pub const PRESET_NAMES: [&'static str; 4] = ["calm", "default", "lively", "expressive"];

    /// A quiet, economical player: small strikes, little lean, nod and sway, soft springs.
    pub fn calm() -> Self {
        Style {
            amplitude: 0.65,
            lean: 0.4,
            nod_px: 1.3,
            sway_px: 3.0,
            agility: 0.8,
            damping: 1.25,
            anticipation_s: 0.3,
            rest_after_s: 2.0,
        }
    }

    /// A demonstrative player: big strikes, strong lean, deep nods, wide sway, quick and
    /// bouncy springs.
    pub fn expressive() -> Self {
        Style {
            amplitude: 1.4,
            lean: 0.85,
            nod_px: 6.0,
            sway_px: 12.0,
            agility: 1.25,
            damping: 0.75,
            anticipation_s: 0.2,
            rest_after_s: 1.2,
        }
    }

    /// Quick hands with a natural trunk: [`Style::expressive`]'s strikes and springs, with a
    /// lean, nod and sway between calm's and expressive's (expressive's trunk moves 1.4 to 1.7
    /// times as much as the authors' model's real pianists). The default model's second player.
    pub fn lively() -> Self {
        Style {
            lean: 0.62,
            nod_px: 3.5,
            sway_px: 7.5,
            ..Self::expressive()
        }
    }

    /// A preset by name (one of [`Style::PRESET_NAMES`]).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "calm" => Some(Self::calm()),
            "default" => Some(Self::default()),
            "lively" => Some(Self::lively()),
            "expressive" => Some(Self::expressive()),
            _ => None,
        }
    }

    /// The style with every parameter clamped to a range the dynamics stay stable in (a
    /// non-finite value takes the default's), so host-automated values cannot break poses.
    pub fn sanitized(&self) -> Self {
        let d = Style::default();
        let fix = |v: f32, default: f32, lo: f32, hi: f32| {
            if v.is_finite() {
                v.clamp(lo, hi)
            } else {
                default
            }
        };
        Style {
            amplitude: fix(self.amplitude, d.amplitude, 0.0, 3.0),
            lean: fix(self.lean, d.lean, 0.0, 1.5),
            nod_px: fix(self.nod_px, d.nod_px, 0.0, 60.0),
            sway_px: fix(self.sway_px, d.sway_px, 0.0, 40.0),
            agility: fix(self.agility, d.agility, 0.25, 2.5),
            damping: fix(self.damping, d.damping, 0.2, 3.0),
            anticipation_s: fix(self.anticipation_s, d.anticipation_s, 0.0, 1.0),
            rest_after_s: fix(self.rest_after_s, d.rest_after_s, 0.1, 30.0),
        }
    }
}

/// A second-order spring-damper on a 2D point.
/// What a performer's seed fixed: its body, seat and personal gains.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Body {
    /// Neutral (playing, upright) pose of the torso and head joints; arms unused.
    neutral_px: [[f32; 2]; JOINT_COUNT],
    /// Arm lengths `[upper, fore]` per hand.
    arm_px: [[f32; 2]; 2],
    /// Rest wrist position per hand, px.
    rest_wrist_px: [[f32; 2]; 2],
    /// Multipliers of the style's lean, nod and sway.
    gain: [f32; 3],
    /// Multiplier of the spring frequencies.
    freq: f32,
}

impl Body {
    fn new(rng: &mut ChaCha8Rng) -> Self {
        let mut u = || rng.random_range(-1.0f32..=1.0);
        let body_scale = 1.0 + VARY_SCALE * u();
        let seat = [VARY_SEAT_PX[0] * u(), VARY_SEAT_PX[1] * u()];
        let gain = [
            1.0 + VARY_GAIN * u(),
            1.0 + VARY_GAIN * u(),
            1.0 + VARY_GAIN * u(),
        ];
        let freq = 1.0 + VARY_FREQ * u();
        let neck = REFERENCE_MEAN_POSE_PX[joint::NECK];
        let mut neutral_px = REFERENCE_MEAN_POSE_PX;
        for (xy, correction) in neutral_px.iter_mut().zip(NEUTRAL_CORRECTION_PX) {
            for c in 0..2 {
                xy[c] = neck[c] + (xy[c] + correction[c] - neck[c]) * body_scale + seat[c];
            }
        }
        let mut arm_px = ARM_LENGTHS_PX;
        for lengths in arm_px.iter_mut() {
            for l in lengths.iter_mut() {
                *l *= body_scale;
            }
        }
        // The keyboard (and so each wrist's neutral place, NEUTRAL_WRIST_PX) stays where it
        // is; the lap moves with the seat.
        let mut rest_wrist_px = [[0.0; 2]; 2];
        for h in 0..2 {
            for c in 0..2 {
                rest_wrist_px[h][c] = NEUTRAL_WRIST_PX[h][c] + REST_OFFSET_PX[h][c] + seat[c];
            }
        }
        Body {
            neutral_px,
            arm_px,
            rest_wrist_px,
            gain,
            freq,
        }
    }
}

/// The slow part of a wrist's motion in the image: two first-order stages of half
/// [`WRIST_SLOW_TIME_S`] each (the slope never jumps). The wrist keeps its motion faster than
/// this whole and a share of this part ([`WRIST_SLOW_GAIN`]); `examples/fit_trunk_music.rs`
/// steps the same one over the performer's wrists to fit that share.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlowPart {
    stages: [[f32; 2]; 2],
}

impl SlowPart {
    /// A slow part at rest at `xy`.
    pub fn at(xy: [f32; 2]) -> Self {
        SlowPart { stages: [xy; 2] }
    }

    /// Advances one frame with the series' value `xy` and gives the slow part.
    pub fn step(&mut self, xy: [f32; 2]) -> [f32; 2] {
        let rate = (FRAME_DT_S / (0.5 * WRIST_SLOW_TIME_S)).min(1.0);
        let [first, second] = &mut self.stages;
        for c in 0..2 {
            first[c] += rate * (xy[c] - first[c]);
            second[c] += rate * (first[c] - second[c]);
        }
        *second
    }
}

/// A hand's motion state.
#[derive(Clone, Copy, Debug, PartialEq)]
struct HandState {
    /// Pitch the hand is over or heading to (kept while idle).
    pitch: f32,
    /// Frames since the hand last held or struck a key.
    idle_frames: u32,
    /// True while the hand is at (or going to) rest.
    resting: bool,
    /// Wrist position over the keyboard (or at rest), without lift.
    wrist: Spring,
    /// Lift and strike offset of the wrist (image y; negative = up).
    lift: Spring,
    /// The wrist's depth `z` in the 3-D body (in `pos[0]`), metres.
    depth: Spring,
    /// Share of the held keys that are black (kept while the hand holds none).
    black_share: f32,
    /// The wrist target's displacement from its neutral place as the slower trunk follows it.
    trunk_follow: Spring,
    /// Frames left holding the strike.
    press_frames: u8,
    /// Depth of the current strike, px.
    press_depth_px: f32,
    /// The slow part of the wrist's own motion ([`WRIST_SLOW_GAIN`]).
    slow_wrist: SlowPart,
    /// How far the hand has taken up [`WRIST_SLOW_GAIN`] and [`WRIST_FROM_MUSIC`], 0 (at
    /// rest) to 1 (playing).
    music_share: f32,
}

/// What one hand does in the current frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct HandNow {
    /// Keys down or struck.
    keys: KeySet,
    /// Keys struck.
    onsets: usize,
    /// Loudest strike velocity (0 = none).
    velocity: u8,
    /// Sum of the strike velocities over 127.
    loudness: f32,
}

/// A hand's next known onset.
#[derive(Clone, Copy, Debug, PartialEq)]
struct NextOnset {
    /// Frames from now (1 = the next frame).
    frames_ahead: u32,
    /// Centre pitch of the struck keys.
    pitch: f32,
    /// Loudest velocity.
    velocity: u8,
}

/// A streaming procedural pianist: one [`Pose`] per frame from the frame's keys and beats.
///
/// Fixed-size state; [`ProceduralPerformer::step`] and [`ProceduralPerformer::step_handed`]
/// never allocate, so it runs on a plugin worker thread.
#[derive(Clone, Debug)]
pub struct ProceduralPerformer {
    /// The style, sanitized.
    style: Style,
    /// The seed, kept for [`ProceduralPerformer::reset`].
    seed: u64,
    /// Source of the per-frame variation (postural drift, nod depths).
    rng: ChaCha8Rng,
    /// Body, seat and gains the seed fixed.
    body: Body,
    /// Frames stepped since creation or reset.
    frame_index: u64,
    /// Live hand assignment of [`ProceduralPerformer::step`].
    splitter: HandSplitter,
    /// Per hand `[left, right]`.
    hands: [HandState; 2],
    /// Torso lean displacement.
    torso: Spring,
    /// Beat sway displacement.
    sway: Spring,
    /// Side of the sway target (+1 / -1).
    sway_side: f32,
    /// Strength of the current sway side.
    sway_strength: f32,
    /// Frames since the last sway flip.
    frames_since_flip: u32,
    /// Frames since the last beat of the metric input.
    frames_since_beat: u32,
    /// Head nod displacement along [`NOD_DIR`] (in `pos[0]`).
    nod: Spring,
    /// Current nod target, px.
    nod_target_px: f32,
    /// Frames left holding the nod target.
    nod_hold: u8,
    /// Frames since the last nod.
    frames_since_nod: u32,
    /// Running mean of onset velocities.
    velocity_mean: f32,
    /// The music's slow means the trunk follows ([`TRUNK_FROM_MUSIC`]).
    music: MusicMeans,
    /// Running mean of onset density times velocity (1 = [`INTENSITY_ONSETS_PER_S`] loud).
    intensity: f32,
    /// Postural drift of the head, wrists and shoulder girdle.
    drift: PosturalDrift,
    /// Drift of each wrist's depth, metres.
    depth_drift: [f32; 2],
    /// Each wrist's target in the image before the 2-D rig's reach, px: where rule 11 puts
    /// the 3-D wrist's ray.
    wrist_target_px: [[f32; 2]; 2],
    /// Each wrist's depth in the lift of the 2-D rig's pose, metres: where a resting hand's
    /// depth goes.
    lifted_wrist_z_m: [f32; 2],
    /// The camera and body the 2-D rig is lifted with (rule 11).
    lift: (PinholeCamera, LiftBody),
    /// The 3-D body of the last frame, metres.
    body_m: Pose3,
}

impl ProceduralPerformer {
    /// A performer with a style and a seed; it starts with both hands at rest.
    pub fn new(style: Style, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let body = Body::new(&mut rng);
        let sway_side = if rng.random::<bool>() { 1.0 } else { -1.0 };
        let hand = |h: usize| HandState {
            pitch: NEUTRAL_PITCH[h],
            idle_frames: u32::MAX / 2,
            resting: true,
            wrist: Spring::at(body.rest_wrist_px[h]),
            lift: Spring::at([0.0; 2]),
            depth: Spring::at([REST_DEPTH_M, 0.0]),
            black_share: 0.0,
            trunk_follow: Spring::at(sub(body.rest_wrist_px[h], NEUTRAL_WRIST_PX[h])),
            press_frames: 0,
            press_depth_px: 0.0,
            slow_wrist: SlowPart::at(body.rest_wrist_px[h]),
            music_share: 0.0,
        };
        ProceduralPerformer {
            style: style.sanitized(),
            seed,
            rng,
            body,
            frame_index: 0,
            splitter: HandSplitter::new(),
            hands: [hand(0), hand(1)],
            torso: Spring::at(REST_SIT_BACK_PX),
            sway: Spring::at([0.0; 2]),
            sway_side,
            sway_strength: 0.0,
            frames_since_flip: 0,
            frames_since_beat: u32::MAX / 2,
            nod: Spring::at([0.0; 2]),
            nod_target_px: 0.0,
            nod_hold: 0,
            frames_since_nod: u32::MAX / 2,
            velocity_mean: 64.0,
            music: MusicMeans::default(),
            intensity: 0.0,
            drift: PosturalDrift::default(),
            depth_drift: [0.0; 2],
            wrist_target_px: body.rest_wrist_px,
            lifted_wrist_z_m: [REST_DEPTH_M; 2],
            lift: (PinholeCamera::authors(), LiftBody::rest()),
            body_m: LiftBody::rest().rest,
        }
    }

    /// Back to the state of [`ProceduralPerformer::new`] with the same style and seed, so
    /// the same input replays the same poses (transport jump, new piece).
    pub fn reset(&mut self) {
        *self = Self::new(self.style, self.seed);
    }

    /// The style in use (sanitized).
    pub fn style(&self) -> Style {
        self.style
    }

    /// Changes the style from the next frame on, keeping the motion state.
    pub fn set_style(&mut self, style: Style) {
        self.style = style.sanitized();
    }

    /// This performer's arm lengths `[upper, fore]` for a hand, px.
    pub fn arm_lengths_px(&self, hand: Hand) -> [f32; 2] {
        self.body.arm_px[hand.index()]
    }

    /// This performer's rest position of a wrist, px.
    pub fn rest_wrist_px(&self, hand: Hand) -> [f32; 2] {
        self.body.rest_wrist_px[hand.index()]
    }

    /// One live frame: hands come from the built-in streaming [`HandSplitter`]. `upcoming`
    /// holds the known future frames in order (empty when playing live without lookahead);
    /// at most [`MAX_LOOKAHEAD_FRAMES`] are looked at. Does not allocate.
    pub fn step(&mut self, frame: &FrameInput, upcoming: &[FrameInput]) -> Pose {
        let time_s = self.frame_index as f64 / FPS;
        let left = self.splitter.assign_frame(time_s, frame);
        let now = hands_now(frame, left);
        // A copy of the splitter runs ahead, leaving the live one untouched.
        let mut ahead = self.splitter;
        let mut next = [None; 2];
        for (k, future) in upcoming.iter().take(MAX_LOOKAHEAD_FRAMES).enumerate() {
            let left = ahead.assign_frame(time_s + (k + 1) as f64 / FPS, future);
            note_next(&mut next, k, future, left);
            if next.iter().all(Option::is_some) {
                break;
            }
        }
        self.music.step(music_frame(frame, upcoming));
        self.advance(now, next, frame.metric)
    }

    /// One frame with the hands already known (e.g. from [`assign_hands`] over the whole
    /// file); otherwise as [`ProceduralPerformer::step`]. Does not allocate.
    pub fn step_handed(&mut self, frame: &HandedFrame, upcoming: &[HandedFrame]) -> Pose {
        let now = hands_now(&frame.frame, frame.left_keys);
        let mut next = [None; 2];
        for (k, future) in upcoming.iter().take(MAX_LOOKAHEAD_FRAMES).enumerate() {
            note_next(&mut next, k, &future.frame, future.left_keys);
            if next.iter().all(Option::is_some) {
                break;
            }
        }
        self.music.step(&music_frame(frame, upcoming).frame);
        self.advance(now, next, frame.frame.metric)
    }

    /// The seated 3-D body of the last frame (rule 11), metres; the rest body before the
    /// first frame.
    pub fn body(&self) -> &Pose3 {
        &self.body_m
    }

    /// One frame of rules 1-10 on the 2-D rig, then rule 11: the rig lifted to the 3-D body,
    /// and the body's projection as the frame's pose.
    fn advance(
        &mut self,
        now: [HandNow; 2],
        next: [Option<NextOnset>; 2],
        metric: MetricClass,
    ) -> Pose {
        let rig_px = self.advance_rig(now, next, metric);
        let (camera, body) = &self.lift;
        let mut body_m = lift_pose(camera, body, &rig_px, &mut LiftReport::default());
        for (h, arm) in [LEFT_ARM, RIGHT_ARM].into_iter().enumerate() {
            self.lifted_wrist_z_m[h] = body_m.joints_m[arm.wrist][2];
            let target_px = on_canvas(self.wrist_target_px[h]).map(f64::from);
            let depth_m = f64::from(self.hands[h].depth.pos[0]);
            let swivel_rad = ELBOW_SWIVEL_RAD[h];
            place_arm(
                camera,
                body,
                arm,
                target_px,
                depth_m,
                swivel_rad,
                &mut body_m,
            );
        }
        self.body_m = body_m;
        let mut pose = camera.project_pose(&self.body_m).unwrap_or(rig_px);
        for xy in pose.joints.iter_mut() {
            *xy = on_canvas(*xy);
        }
        pose
    }

    /// The motion rules 1-10 of the module doc, for one frame, on the 2-D rig.
    fn advance_rig(
        &mut self,
        now: [HandNow; 2],
        next: [Option<NextOnset>; 2],
        metric: MetricClass,
    ) -> Pose {
        self.frame_index += 1;
        let style = self.style;
        let body = self.body;
        let freq = style.agility * body.freq;
        let zeta = style.damping;

        // Hands: keyboard target, rest, lift and strike.
        let mut wrist_targets = [[0.0f32; 2]; 2];
        for (h, hand) in self.hands.iter_mut().enumerate() {
            let now = now[h];
            let active = !now.keys.is_empty();
            hand.idle_frames = if active {
                0
            } else {
                hand.idle_frames.saturating_add(1)
            };
            if let Some((lo, hi)) = key_range(now.keys) {
                hand.pitch = 0.5 * (lo as f32 + hi as f32);
                let black = (now.keys.0 & BLACK_KEY_MASK).count_ones();
                hand.black_share = black as f32 / now.keys.0.count_ones() as f32;
            }
            let next_in_s = next[h].map(|n| n.frames_ahead as f32 * FRAME_DT_S);
            if let (Some(n), Some(t)) = (next[h], next_in_s) {
                let share = if active {
                    (1.0 - t / style.anticipation_s.max(FRAME_DT_S)).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                hand.pitch += share * (n.pitch - hand.pitch);
            }
            hand.resting = !active
                && next[h].is_none()
                && hand.idle_frames as f32 * FRAME_DT_S >= style.rest_after_s;
            if now.onsets > 0 {
                hand.press_frames = PRESS_FRAMES;
                hand.press_depth_px =
                    STRIKE_DEPTH_PX * style.amplitude * (0.25 + 0.75 * now.velocity as f32 / 127.0);
            }
            let lift_window_s = LIFT_SHARE * style.anticipation_s;
            let lift_y = if hand.resting {
                0.0
            } else if hand.press_frames > 0 {
                hand.press_frames -= 1;
                hand.press_depth_px
            } else if let Some(n) =
                next[h].filter(|_| next_in_s.is_some_and(|t| t <= lift_window_s))
            {
                -LIFT_HEIGHT_PX * style.amplitude * (0.35 + 0.65 * n.velocity as f32 / 127.0)
            } else if active {
                KEY_CONTACT_PX * style.amplitude
            } else {
                -HOVER_PX * style.amplitude
            };
            // The wrist's depth over the 3-D keyboard, and its place in the image: over the
            // key at that depth (rule 11 puts the 3-D wrist where its ray meets the depth).
            let depth_target = if hand.resting {
                self.lifted_wrist_z_m[h]
            } else {
                WRIST_OVER_KEYS_M[h][1] as f32 - BLACK_KEY_IN_M * hand.black_share
                    + self.depth_drift[h]
            };
            hand.depth
                .step([depth_target, 0.0], DEPTH_HZ * freq, DEPTH_ZETA * zeta);
            let (place, drift_share) = if hand.resting {
                (body.rest_wrist_px[h], REST_DRIFT_SHARE)
            } else {
                let over = wrist_over_key_m(Hand::BOTH[h], hand.pitch, hand.depth.pos[0]);
                (project_px(&self.lift.0, over, NEUTRAL_WRIST_PX[h]), 1.0)
            };
            let drift_px = self.drift.offsets_px[PosturalDrift::wrist(h)];
            let target = add(place, scale(drift_px, drift_share));
            wrist_targets[h] = target;
            hand.wrist.step(target, WRIST_HZ * freq, WRIST_ZETA * zeta);
            hand.lift
                .step([0.0, lift_y], LIFT_HZ * freq, LIFT_ZETA * zeta);
        }
        let playing = self.hands.iter().any(|h| !h.resting);

        // The trunk follows both wrists (rule 6); leaning into loud passages; sitting back
        // when both hands rest.
        let mut playing_hands = 0.0;
        for (h, hand) in self.hands.iter_mut().enumerate() {
            if !hand.resting {
                playing_hands += 1.0;
            }
            let displacement = sub(wrist_targets[h], NEUTRAL_WRIST_PX[h]);
            hand.trunk_follow
                .step(displacement, TRUNK_FOLLOW_HZ * freq, TORSO_ZETA * zeta);
        }
        let lean = style.lean * body.gain[0];
        let loudness = now[0].loudness + now[1].loudness;
        self.intensity += (loudness * FPS as f32 / INTENSITY_ONSETS_PER_S - self.intensity)
            * (FRAME_DT_S / INTENSITY_TIME_S);
        let lean_into = self.intensity.min(INTENSITY_MAX) * lean / Style::default().lean;
        let resting_share = (2.0 - playing_hands) / 2.0;
        let torso_target = [
            lean_into * INTENSITY_LEAN_PX[0] + resting_share * REST_SIT_BACK_PX[0],
            lean_into * INTENSITY_LEAN_PX[1] + resting_share * REST_SIT_BACK_PX[1],
        ];
        self.torso
            .step(torso_target, TORSO_HZ * freq, TORSO_ZETA * zeta);

        // Sway with the beat.
        let is_beat = metric != MetricClass::NoBeat;
        self.frames_since_beat = if is_beat {
            0
        } else {
            self.frames_since_beat.saturating_add(1)
        };
        self.frames_since_flip = self.frames_since_flip.saturating_add(1);
        let since_flip_s = self.frames_since_flip as f32 * FRAME_DT_S;
        let beatless = self.frames_since_beat as f32 * FRAME_DT_S > SWAY_NO_BEAT_S;
        let flip_strength = if !playing {
            None
        } else if is_beat && since_flip_s >= SWAY_MIN_FLIP_S {
            Some(SWAY_STRENGTH[(metric != MetricClass::Downbeat) as usize])
        } else if beatless && since_flip_s >= SWAY_TIMER_S {
            Some(SWAY_STRENGTH[1])
        } else {
            None
        };
        if let Some(strength) = flip_strength {
            self.sway_side = -self.sway_side;
            self.sway_strength = strength;
            self.frames_since_flip = 0;
        }
        let sway_target = if playing {
            [
                self.sway_side * self.sway_strength * style.sway_px * body.gain[2],
                0.0,
            ]
        } else {
            [0.0; 2]
        };
        self.sway
            .step(sway_target, SWAY_HZ * freq, SWAY_ZETA * zeta);

        // Nods on downbeats, strong onsets and (a little) beats.
        let onsets = now[0].onsets + now[1].onsets;
        let velocity = now[0].velocity.max(now[1].velocity) as f32;
        let strong = onsets > 0
            && (velocity >= self.velocity_mean + STRONG_ONSET_MARGIN
                || (onsets >= STRONG_CHORD_NOTES && velocity >= self.velocity_mean));
        if onsets > 0 {
            self.velocity_mean += VELOCITY_MEAN_RATE * (velocity - self.velocity_mean);
        }
        self.frames_since_nod = self.frames_since_nod.saturating_add(1);
        let nod_strength = if !playing {
            0.0
        } else if metric == MetricClass::Downbeat {
            NOD_STRENGTH[0]
        } else if strong {
            NOD_STRENGTH[1]
        } else if is_beat {
            NOD_STRENGTH[2]
        } else {
            0.0
        };
        let nod_variation = self.rng.random_range(0.8f32..=1.2);
        if nod_strength > 0.0 && self.frames_since_nod as f32 * FRAME_DT_S >= NOD_MIN_GAP_S {
            self.nod_target_px = nod_strength * style.nod_px * body.gain[1] * nod_variation;
            self.nod_hold = NOD_HOLD_FRAMES;
            self.frames_since_nod = 0;
        }
        let nod_target = if self.nod_hold > 0 {
            self.nod_hold -= 1;
            self.nod_target_px
        } else {
            0.0
        };
        self.nod
            .step([nod_target, 0.0], NOD_HZ * freq, NOD_ZETA * zeta);

        // Postural drift.
        self.drift.step(&mut self.rng);
        let (sigma_m, tau_s) = DEPTH_DRIFT;
        ornstein_uhlenbeck_step(&mut self.depth_drift, sigma_m, tau_s, &mut self.rng);

        // Compose the pose.
        let body_shift = add(self.torso.pos, self.sway.pos);
        let mut joints = [[0.0f32; 2]; JOINT_COUNT];
        for j in [
            joint::NECK,
            joint::LEFT_SHOULDER,
            joint::RIGHT_SHOULDER,
            joint::NOSE,
        ] {
            joints[j] = add(body.neutral_px[j], scale(body_shift, TORSO_GAIN[j]));
        }
        let followed = [
            self.hands[0].trunk_follow.pos[0],
            self.hands[0].trunk_follow.pos[1],
            self.hands[1].trunk_follow.pos[0],
            self.hands[1].trunk_follow.pos[1],
        ];
        let coupling = lean * TRUNK_FOLLOW_PER_LEAN;
        for (&j, per_axis) in TRUNK_JOINTS.iter().zip(&TRUNK_FROM_WRISTS) {
            for (xy, gains) in joints[j].iter_mut().zip(per_axis) {
                let follow: f32 = gains.iter().zip(followed).map(|(g, d)| g * d).sum();
                *xy += coupling * follow;
            }
        }
        let nod = self.nod.pos[0];
        joints[joint::NOSE] = add(
            joints[joint::NOSE],
            add(
                scale(NOD_DIR, nod),
                self.drift.offsets_px[PosturalDrift::HEAD],
            ),
        );
        let music = self.music.values();
        let music_share = style.lean / Style::calm().lean;
        for (k, &j) in TRUNK_JOINTS.iter().enumerate() {
            for c in 0..2 {
                let follow = music_follow_px(&TRUNK_FROM_MUSIC[k][c], &music);
                let own = joints[j][c] - body.neutral_px[j][c];
                joints[j][c] =
                    body.neutral_px[j][c] + TRUNK_OWN_GAIN[k][c] * own + music_share * follow;
            }
        }
        let girdle = self.drift.offsets_px[PosturalDrift::GIRDLE];
        for j in PosturalDrift::GIRDLE_JOINTS {
            joints[j] = add(joints[j], girdle);
        }
        let wrist_music_share = style.amplitude / Style::calm().amplitude;
        for (h, hand) in self.hands.iter_mut().enumerate() {
            let [s, e, w] = ARM_JOINTS[h];
            joints[s][1] += SHOULDER_LIFT_SHARE * hand.lift.pos[1];
            let own_target = add(hand.wrist.pos, hand.lift.pos);
            let slow = hand.slow_wrist.step(own_target);
            let playing_share = if hand.resting { 0.0 } else { 1.0 };
            hand.music_share +=
                (playing_share - hand.music_share) * (FRAME_DT_S / WRIST_MUSIC_FADE_S).min(1.0);
            let mut wrist_target = own_target;
            for c in 0..2 {
                let follow = music_follow_px(&WRIST_FROM_MUSIC[h][c], &music);
                let slow_dropped =
                    (1.0 - WRIST_SLOW_GAIN[h][c]) * (slow[c] - WRIST_SLOW_NEUTRAL_PX[h][c]);
                let off_px = wrist_music_share * follow - slow_dropped;
                wrist_target[c] += hand.music_share
                    * WRIST_MUSIC_LIMIT_PX
                    * (off_px / WRIST_MUSIC_LIMIT_PX).tanh();
            }
            self.wrist_target_px[h] = wrist_target;
            let (elbow, wrist) = two_link_ik(joints[s], wrist_target, body.arm_px[h]);
            joints[e] = elbow;
            joints[w] = wrist;
        }
        for xy in joints.iter_mut() {
            *xy = on_canvas(*xy);
        }
        Pose { joints }
    }
}

/// How far one coordinate moves with the music's slow means, px: `gains` (a row of
/// [`TRUNK_FROM_MUSIC`] or [`WRIST_FROM_MUSIC`]) times each mean less its [`MUSIC_NEUTRAL`].
fn music_follow_px(gains: &[f32; MUSIC_MEAN_COUNT], music: &[f32; MUSIC_MEAN_COUNT]) -> f32 {
    gains
        .iter()
        .zip(music.iter().zip(MUSIC_NEUTRAL))
        .map(|(g, (m, neutral))| g * (m - neutral))
        .sum()
}

/// Each hand's keys, strikes and loudest velocity in a frame.
fn hands_now(frame: &FrameInput, left: KeySet) -> [HandNow; 2] {
    let mut now = [HandNow::default(); 2];
    for (key, &v) in frame.onset_velocity.iter().enumerate() {
        if v > 0 {
            let h = (!left.contains(key as u8)) as usize;
            now[h].onsets += 1;
            now[h].velocity = now[h].velocity.max(v);
            now[h].loudness += v as f32 / 127.0;
            now[h].keys.insert(key as u8);
        }
    }
    now[0].keys.0 |= frame.keys_down.0 & left.0;
    now[1].keys.0 |= frame.keys_down.0 & !left.0;
    now
}

/// Records, for each hand without one yet, its onset in the future frame `k` (0-based).
fn note_next(next: &mut [Option<NextOnset>; 2], k: usize, frame: &FrameInput, left: KeySet) {
    let mut lo = [u8::MAX; 2];
    let mut hi = [0u8; 2];
    let mut velocity = [0u8; 2];
    for (key, &v) in frame.onset_velocity.iter().enumerate() {
        if v > 0 {
            let h = (!left.contains(key as u8)) as usize;
            lo[h] = lo[h].min(key as u8);
            hi[h] = hi[h].max(key as u8);
            velocity[h] = velocity[h].max(v);
        }
    }
    for h in 0..2 {
        if next[h].is_none() && velocity[h] > 0 {
            next[h] = Some(NextOnset {
                frames_ahead: k as u32 + 1,
                pitch: 0.5 * (lo[h] as f32 + hi[h] as f32),
                velocity: velocity[h],
            });
        }
    }
}

fn key_range(keys: KeySet) -> Option<(u8, u8)> {
    if keys.is_empty() {
        return None;
    }
    Some((
        keys.0.trailing_zeros() as u8,
        127 - keys.0.leading_zeros() as u8,
    ))
}

/// Elbow and (reachable) wrist of a two-link arm from `shoulder` toward `wrist_target` with
/// lengths `[upper, fore]`, bending with the elbow on the +x side of the shoulder-wrist line
/// (negative cross product of shoulder->wrist and shoulder->elbow, image coordinates), as
/// every frame of the reference does for both arms.
fn two_link_ik(
    shoulder: [f32; 2],
    wrist_target: [f32; 2],
    [upper, fore]: [f32; 2],
) -> ([f32; 2], [f32; 2]) {
    let to = sub(wrist_target, shoulder);
    let d = (to[0] * to[0] + to[1] * to[1]).sqrt();
    let dir = if d > 1e-3 {
        scale(to, 1.0 / d)
    } else {
        [0.0, 1.0]
    };
    let d = d.clamp((upper - fore).abs() * 1.001 + 1e-3, (upper + fore) * 0.999);
    let wrist = add(shoulder, scale(dir, d));
    let cos_a = ((upper * upper + d * d - fore * fore) / (2.0 * upper * d)).clamp(-1.0, 1.0);
    let sin_a = (1.0 - cos_a * cos_a).max(0.0).sqrt();
    // `dir` rotated by -a: cross(dir, rotated) = -sin a < 0.
    let rotated = [
        dir[0] * cos_a + dir[1] * sin_a,
        -dir[0] * sin_a + dir[1] * cos_a,
    ];
    (add(shoulder, scale(rotated, upper)), wrist)
}

fn add(a: [f32; 2], b: [f32; 2]) -> [f32; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

fn sub(a: [f32; 2], b: [f32; 2]) -> [f32; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn scale(a: [f32; 2], k: f32) -> [f32; 2] {
    [a[0] * k, a[1] * k]
}

/// `xy` on the authors' canvas: clamped to it, its centre for a non-finite coordinate.
fn on_canvas([x, y]: [f32; 2]) -> [f32; 2] {
    [
        finite_or(x, CANVAS_WIDTH_PX / 2.0).clamp(0.0, CANVAS_WIDTH_PX - 1.0),
        finite_or(y, CANVAS_HEIGHT_PX / 2.0).clamp(0.0, CANVAS_HEIGHT_PX - 1.0),
    ]
}

fn finite_or(v: f32, fallback: f32) -> f32 {
    if v.is_finite() {
        v
    } else {
        fallback
    }
}

/// A whole piece offline: hands from [`assign_hands`] over the file, beats from `beats`,
/// [`PERFORM_LOOKAHEAD_FRAMES`] of lookahead; `frame_count` poses from time 0.
pub fn perform(
    notes: &[Note],
    beats: &[Beat],
    frame_count: usize,
    style: &Style,
    seed: u64,
) -> Vec<Pose> {
    perform_bodies(notes, beats, frame_count, style, seed)
        .into_iter()
        .map(|(pose, _)| pose)
        .collect()
}

/// [`perform`] with each frame's 3-D body (rule 11): `(pose in pixels, body in metres)`, the
/// pose being the body's projection through the authors' camera.
pub fn perform_bodies(
    notes: &[Note],
    beats: &[Beat],
    frame_count: usize,
    style: &Style,
    seed: u64,
) -> Vec<(Pose, Pose3)> {
    let hands = assign_hands(notes);
    let frames = handed_frames(notes, &hands, beats, frame_count);
    let mut performer = ProceduralPerformer::new(*style, seed);
    (0..frame_count)
        .map(|f| {
            let end = (f + 1 + PERFORM_LOOKAHEAD_FRAMES).min(frame_count);
            let pose = performer.step_handed(&frames[f], &frames[f + 1..end]);
            (pose, *performer.body())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::metric::beats_constant;

    fn note(onset_s: f64, offset_s: f64, pitch: u8, velocity: u8) -> Note {
        Note {
            onset_s,
            offset_s,
            pitch,
            velocity,
            channel: 0,
            track: 0,
        }
    }

    /// A two-hand piece: left-hand broken chords low, right-hand melody high, 120 bpm.
    fn little_piece(seconds: f64) -> (Vec<Note>, Vec<Beat>, usize) {
        let mut notes = Vec::new();
        let mut t = 0.5;
        let mut i = 0u32;
        while t < seconds {
            notes.push(note(
                t,
                t + 0.24,
                43 + [0, 7, 12, 7][(i % 4) as usize],
                60 + (i % 5) as u8 * 6,
            ));
            if i % 2 == 0 {
                notes.push(note(
                    t,
                    t + 0.45,
                    67 + [0, 4, 7, 12, 7, 4][(i / 2 % 6) as usize],
                    70,
                ));
            }
            t += 0.25;
            i += 1;
        }
        let beats = beats_constant(120.0, "4/4".parse().unwrap(), 0.5, seconds);
        let frames = (seconds * FPS) as usize + 30;
        (notes, beats, frames)
    }

    fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
    }

    #[test]
    fn same_seed_same_poses_other_seed_other_poses() {
        let (notes, beats, frames) = little_piece(8.0);
        let a = perform(&notes, &beats, frames, &Style::default(), 7);
        let b = perform(&notes, &beats, frames, &Style::default(), 7);
        let c = perform(&notes, &beats, frames, &Style::default(), 8);
        assert_eq!(a, b, "same seed must be bit-identical");
        let differing = a.iter().zip(&c).filter(|(p, q)| p != q).count();
        assert!(
            differing > frames * 9 / 10,
            "seeds 7 and 8 differ in only {differing} frames"
        );
        // Reset replays the same seed exactly, live path included.
        let all = crate::input::frames::frames_from_notes(&notes, &beats, frames);
        let mut live = ProceduralPerformer::new(Style::expressive(), 3);
        let first: Vec<Pose> = all.iter().map(|f| live.step(f, &[])).collect();
        live.reset();
        let again: Vec<Pose> = all.iter().map(|f| live.step(f, &[])).collect();
        assert_eq!(first, again);
    }

    #[test]
    fn arm_bones_stay_fixed_in_3d_and_look_like_arms_in_2d() {
        let (notes, beats, frames) = little_piece(10.0);
        let lift_body = LiftBody::rest();
        let v = |p: [f32; 3]| DVec3::from_array(p.map(f64::from));
        for (style, seed) in [
            (Style::default(), 1),
            (Style::expressive(), 2),
            (Style::calm(), 3),
        ] {
            let performer = ProceduralPerformer::new(style, seed);
            for (f, (_, body)) in perform_bodies(&notes, &beats, frames, &style, seed)
                .iter()
                .enumerate()
            {
                for arm in [LEFT_ARM, RIGHT_ARM] {
                    for j in [arm.elbow, arm.wrist, arm.hand] {
                        let parent = crate::body::PARENT3[j].expect("a parent");
                        let length = v(body.joints_m[j]).distance(v(body.joints_m[parent]));
                        let rest = lift_body.bone_length_m(j);
                        assert!(
                            (length - rest).abs() < 1e-4,
                            "frame {f} joint {j}: {length}"
                        );
                    }
                }
            }
            // Seen through the camera, each arm is about as long as the 2-D rig's (the
            // reference's mean arm) on average.
            let poses = perform(&notes, &beats, frames, &style, seed);
            for hand in Hand::BOTH {
                let [upper, fore] = performer.arm_lengths_px(hand);
                let [s, e, w] = ARM_JOINTS[hand.index()];
                let n = poses.len() as f32;
                let u: f32 = poses
                    .iter()
                    .map(|p| dist(p.joints[s], p.joints[e]))
                    .sum::<f32>()
                    / n;
                let l: f32 = poses
                    .iter()
                    .map(|p| dist(p.joints[e], p.joints[w]))
                    .sum::<f32>()
                    / n;
                assert!(
                    (0.75..1.3).contains(&(u / upper)) && (0.75..1.3).contains(&(l / fore)),
                    "{hand:?}: mean upper arm {u} px (rig {upper}), forearm {l} px (rig {fore})"
                );
            }
        }
    }

    #[test]
    fn a_wrist_over_a_key_is_over_that_key_of_the_3d_keyboard() {
        use crate::body::joint3;
        use crate::body::keyboard::{key_centre_x_m, KEY_TOP_Y_M};
        // Left hand holds C3 throughout; the right hand C4, then C#4, then C6 (toward its own
        // end of the keyboard, where the right wrist still follows the key), 6 s each.
        let mut notes = vec![note(0.0, 18.0, 48, 70)];
        for (k, pitch) in [60u8, 61, 84].into_iter().enumerate() {
            notes.push(note(6.0 * k as f64, 6.0 * k as f64 + 5.95, pitch, 70));
        }
        let frames = (18.0 * FPS) as usize;
        let bodies = perform_bodies(&notes, &[], frames, &Style::default(), 7);
        // Means over each hold from 1 s in (the drift averages out).
        let mean = |k: usize, joint: usize| {
            let span = (6 * k + 1) * 30..(6 * k + 6) * 30;
            let n = span.len() as f64;
            let mut m = [0.0f64; 3];
            for (_, body) in &bodies[span] {
                for (mc, c) in m.iter_mut().zip(body.joints_m[joint]) {
                    *mc += f64::from(c) / n;
                }
            }
            m
        };
        for (k, pitch) in [60u8, 61, 84].into_iter().enumerate() {
            let wrist = mean(k, joint3::RIGHT_WRIST);
            // Within the music's pull of the key: `WRIST_MUSIC_LIMIT_PX` per image axis,
            // about 5 cm along the keys, up to 7 cm with the image height's share, and the
            // seed's drift (7.8 cm for this seed over C6).
            let off_m = wrist[0] - key_centre_x_m(pitch);
            assert!(
                off_m.abs() < 0.085,
                "right wrist over {pitch}: {off_m} m off"
            );
            let hand = mean(k, joint3::RIGHT_HAND);
            assert!(
                hand[1] > KEY_TOP_Y_M && hand[2] < wrist[2],
                "{hand:?} {wrist:?}"
            );
            // Below its neutral pitch the left wrist stays inward of the key (the outer
            // fingers reach), over its `wrist_pitch`, still under the hand's span.
            let left = mean(k, joint3::LEFT_WRIST);
            let wrist_place_m = keyboard_x_m(wrist_pitch(Hand::Left, 48.0));
            let off_m = left[0] - wrist_place_m;
            assert!(
                off_m.abs() < 0.065,
                "left wrist over its place for C3: {off_m} m off"
            );
            // Its place is 2 to 9 cm inward; the music's pull moves it up to about 5 cm.
            let inward_m = left[0] - key_centre_x_m(48);
            assert!(
                (-0.04..0.14).contains(&inward_m),
                "left wrist {inward_m} m inward of C3"
            );
        }
        // The hand moves in toward the fall-board for a black key.
        let (white, black) = (mean(0, joint3::RIGHT_WRIST), mean(1, joint3::RIGHT_WRIST));
        assert!(black[2] < white[2] - 0.01, "{} vs {}", black[2], white[2]);
    }

    #[test]
    fn the_keyboard_wrist_places_project_onto_the_calibrated_wrists() {
        for hand in Hand::BOTH {
            let h = hand.index();
            let at = wrist_over_key_px(hand, NEUTRAL_PITCH[h]);
            assert!(dist(at, NEUTRAL_WRIST_PX[h]) < 0.1, "{hand:?}: {at:?}");
        }
        // Higher keys to the image left and up, a few px per semitone.
        let step = sub(
            wrist_over_key_px(Hand::Right, 73.0),
            wrist_over_key_px(Hand::Right, 72.0),
        );
        assert!((-5.0..-2.0).contains(&step[0]) && (-3.0..-0.5).contains(&step[1]));
    }

    #[test]
    fn ik_reaches_and_bends_the_reference_way() {
        let shoulder = [327.0, 192.0];
        let target = [250.0, 350.0];
        let (elbow, wrist) = two_link_ik(shoulder, target, [113.0, 80.3]);
        assert!(dist(wrist, target) < 1e-3, "reachable target is reached");
        let (u, v) = (sub(wrist, shoulder), sub(elbow, shoulder));
        assert!(u[0] * v[1] - u[1] * v[0] < 0.0, "elbow on the +x side");
        let (_, wrist) = two_link_ik(shoulder, [0.0, 479.0], [113.0, 80.3]);
        assert!(
            (dist(wrist, shoulder) - 193.3 * 0.999).abs() < 0.01,
            "out of reach: pulled in"
        );
    }

    /// Holds one note per hand for `hold_s`, returns the mean wrist over the last half second.
    fn held_wrists(left_pitch: u8, right_pitch: u8, hold_s: f64) -> [[f32; 2]; 2] {
        let notes = [
            note(0.2, 0.2 + hold_s, left_pitch, 80),
            note(0.2, 0.2 + hold_s, right_pitch, 80),
        ];
        let frames = ((0.2 + hold_s) * FPS) as usize;
        let poses = perform(&notes, &[], frames, &Style::calm(), 5);
        let tail = &poses[frames - 15..];
        let mean = |j: usize| {
            let n = tail.len() as f32;
            [
                tail.iter().map(|p| p.joints[j][0]).sum::<f32>() / n,
                tail.iter().map(|p| p.joints[j][1]).sum::<f32>() / n,
            ]
        };
        [mean(joint::LEFT_WRIST), mean(joint::RIGHT_WRIST)]
    }

    #[test]
    fn wrists_go_to_their_notes() {
        // Low notes lie to the image right (larger x) and lower; high notes left and higher.
        let low = held_wrists(36, 60, 2.0);
        let high = held_wrists(55, 84, 2.0);
        assert!(
            low[0][0] > high[0][0] + 40.0,
            "left wrist: 36 at x {} vs 55 at x {}",
            low[0][0],
            high[0][0]
        );
        assert!(
            low[1][0] > high[1][0] + 40.0,
            "right wrist: 60 at x {} vs 84 at x {}",
            low[1][0],
            high[1][0]
        );
        assert!(low[0][1] > high[0][1] && low[1][1] > high[1][1]);
        // Each wrist sits near the mapped key position, within the music's pull.
        let near_px = 25.0 + WRIST_MUSIC_LIMIT_PX * std::f32::consts::SQRT_2;
        for (w, hand, pitch) in [(low[0], Hand::Left, 36.0), (high[1], Hand::Right, 84.0)] {
            assert!(
                dist(w, wrist_over_key_px(hand, pitch)) < near_px,
                "{hand:?} at {w:?}"
            );
        }
        // The right hand is to the image left of the left hand.
        assert!(low[1][0] < low[0][0]);
    }

    #[test]
    fn a_wrist_goes_toward_the_register_the_music_is_in_within_its_limit() {
        // The left hand holds C3 while the right hand holds C4 or C6: the music's register
        // (the mean of both) is an octave higher with C6, and the left wrist follows it to
        // the image left (WRIST_FROM_MUSIC), by less than its limit.
        let with_low = held_wrists(48, 60, 4.0)[0];
        let with_high = held_wrists(48, 84, 4.0)[0];
        let moved_px = with_high[0] - with_low[0];
        assert!(
            (-2.0 * WRIST_MUSIC_LIMIT_PX..-4.0).contains(&moved_px),
            "left wrist moved {moved_px} px"
        );
    }

    #[test]
    fn the_slow_part_follows_a_step_in_about_its_time_without_a_jump() {
        let mut part = SlowPart::at([0.0, 10.0]);
        let first = part.step([30.0, 10.0]);
        assert!(first[0] < 0.1 * 30.0 && first[1] == 10.0, "{first:?}");
        let after_s = |s: f32| (s * FPS as f32) as usize;
        let mut at = first;
        for _ in 1..after_s(WRIST_SLOW_TIME_S) {
            at = part.step([30.0, 10.0]);
        }
        // Two stages of half the time each: about 60 % of the step after the time constant.
        assert!((12.0..24.0).contains(&at[0]), "{at:?}");
        for _ in 0..after_s(5.0 * WRIST_SLOW_TIME_S) {
            at = part.step([30.0, 10.0]);
        }
        assert!((at[0] - 30.0).abs() < 0.5, "{at:?}");
    }

    #[test]
    fn idle_hands_go_to_rest_and_come_back_before_the_next_note() {
        let notes = [
            note(0.5, 1.0, 45, 80),
            note(0.5, 1.0, 72, 80),
            note(6.0, 6.5, 72, 80),
        ];
        let frames = 7 * 30;
        let poses = perform(&notes, &[], frames, &Style::default(), 11);
        let performer = ProceduralPerformer::new(Style::default(), 11);
        let rest = [
            performer.rest_wrist_px(Hand::Left),
            performer.rest_wrist_px(Hand::Right),
        ];
        // Playing at 1.0 s: away from rest (the place over pitch 72 is 27.7 px from the
        // neutral one; the seed's seat and drift and the music's pull move the wrist by up to
        // 15 px: 9 to 22 px from rest over seeds 1 to 15), where it is within 8 px below.
        let away = dist(poses[28].joints[joint::RIGHT_WRIST], rest[1]);
        assert!(away > 12.0, "{away} px from rest");
        // Silence from 1.0 s: at rest well after 1.5 s (drift only).
        for f in [110, 140, 155] {
            assert!(
                dist(poses[f].joints[joint::LEFT_WRIST], rest[0]) < 8.0,
                "frame {f}"
            );
            assert!(
                dist(poses[f].joints[joint::RIGHT_WRIST], rest[1]) < 8.0,
                "frame {f}"
            );
        }
        // The right hand is back on the keys for its note at 6 s, the left stays at rest.
        let at_note = poses[181].joints[joint::RIGHT_WRIST];
        assert!(
            dist(at_note, wrist_over_key_px(Hand::Right, 72.0)) < 20.0,
            "{at_note:?}"
        );
        assert!(dist(poses[181].joints[joint::LEFT_WRIST], rest[0]) < 8.0);
    }

    #[test]
    fn live_steps_with_lookahead_match_the_offline_performance() {
        let (notes, beats, frames) = little_piece(12.0);
        let offline = perform(&notes, &beats, frames, &Style::default(), 21);
        let inputs = crate::input::frames::frames_from_notes(&notes, &beats, frames);
        let mut live = ProceduralPerformer::new(Style::default(), 21);
        for (f, input) in inputs.iter().enumerate() {
            let end = (f + 1 + PERFORM_LOOKAHEAD_FRAMES).min(frames);
            assert_eq!(
                live.step(input, &inputs[f + 1..end]),
                offline[f],
                "frame {f}"
            );
        }
        // Without lookahead the wrists still reach their notes, only later.
        let mut causal = ProceduralPerformer::new(Style::default(), 21);
        let poses: Vec<Pose> = inputs.iter().map(|i| causal.step(i, &[])).collect();
        let (mean, _) = pose_stats(&poses[60..frames - 30]);
        let (offline_mean, _) = pose_stats(&offline[60..frames - 30]);
        for j in [joint::LEFT_WRIST, joint::RIGHT_WRIST] {
            assert!(
                dist(mean[j], offline_mean[j]) < 10.0,
                "{:?} vs {:?}",
                mean[j],
                offline_mean[j]
            );
        }
    }

    /// Right-hand notes at `pitch` with one velocity every 0.5 s; the wrist y per frame.
    fn right_wrist_y(velocity: u8, lookahead: usize) -> Vec<f32> {
        let notes: Vec<Note> = (0..8)
            .map(|i| note(1.0 + 0.5 * i as f64, 1.2 + 0.5 * i as f64, 76, velocity))
            .collect();
        let hands = [Hand::Right; 8];
        let frames = handed_frames(&notes, &hands, &[], 150);
        let mut p = ProceduralPerformer::new(Style::default(), 2);
        (0..frames.len())
            .map(|f| {
                let end = (f + 1 + lookahead).min(frames.len());
                p.step_handed(&frames[f], &frames[f + 1..end]).joints[joint::RIGHT_WRIST][1]
            })
            .collect()
    }

    #[test]
    fn wrists_lift_before_known_onsets_and_strike_by_velocity() {
        let loud = right_wrist_y(120, PERFORM_LOOKAHEAD_FRAMES);
        let soft = right_wrist_y(30, PERFORM_LOOKAHEAD_FRAMES);
        let blind = right_wrist_y(120, 0);
        // Onsets at frames 45, 60, ...: compare the frame before an onset with the lowest
        // point just after it (y down).
        let depth = |ys: &[f32], on: usize| {
            ys[on + 1..on + 6].iter().cloned().fold(f32::MIN, f32::max) - ys[on - 1]
        };
        let mut lift_seen = 0;
        for on in [75, 90, 105] {
            assert!(
                depth(&loud, on) > depth(&soft, on) + 2.0,
                "onset {on}: loud strikes deeper"
            );
            // With lookahead the wrist is higher just before the onset than without.
            if loud[on - 1] < blind[on - 1] - 1.0 {
                lift_seen += 1;
            }
        }
        assert_eq!(lift_seen, 3);
    }

    #[test]
    fn torso_leans_toward_the_playing_hands() {
        // The mean pose over frames 80..100 of a hand repeating one key.
        let settled = |pitch: u8, hand: Hand| {
            let notes: Vec<Note> = (0..12)
                .map(|i| note(0.5 + 0.25 * i as f64, 0.7 + 0.25 * i as f64, pitch, 80))
                .collect();
            let frames = handed_frames(&notes, &vec![hand; notes.len()], &[], 110);
            let mut p = ProceduralPerformer::new(Style::default(), 6);
            let poses: Vec<Pose> = (0..frames.len())
                .map(|f| p.step_handed(&frames[f], &frames[f + 1..(f + 16).min(frames.len())]))
                .collect();
            let mut mean = [[0.0f32; 2]; JOINT_COUNT];
            for pose in &poses[80..100] {
                for (m, xy) in mean.iter_mut().zip(pose.joints) {
                    *m = add(*m, scale(xy, 1.0 / 20.0));
                }
            }
            mean
        };
        let (high, middle) = (settled(96, Hand::Right), settled(64, Hand::Right));
        // High right-hand notes lie to the image left: the neck and the near shoulder follow
        // them there (TRUNK_FROM_WRISTS, TRUNK_FROM_MUSIC), and the head comes forward.
        assert!(high[joint::NECK][0] + 10.0 < middle[joint::NECK][0]);
        assert!(high[joint::LEFT_SHOULDER][0] + 10.0 < middle[joint::LEFT_SHOULDER][0]);
        assert!(
            high[joint::NOSE][0] + 10.0 < middle[joint::NOSE][0],
            "nose x {} high vs {} middle",
            high[joint::NOSE][0],
            middle[joint::NOSE][0]
        );
        let (low, middle) = (settled(28, Hand::Left), settled(52, Hand::Left));
        assert!(low[joint::NECK][0] > middle[joint::NECK][0] + 10.0);
    }

    #[test]
    fn the_head_nods_after_downbeats() {
        // An even stream of notes, so only the beats differ: downbeats every 2 s.
        let notes: Vec<Note> = (0..80)
            .map(|i| {
                note(
                    0.25 * i as f64,
                    0.25 * i as f64 + 0.2,
                    if i % 2 == 0 { 50 } else { 70 },
                    64,
                )
            })
            .collect();
        let beats = beats_constant(120.0, "4/4".parse().unwrap(), 1.0, 20.0);
        let calm_head = Style {
            sway_px: 0.0,
            lean: 0.0,
            nod_px: 30.0,
            ..Style::default()
        };
        let poses = perform(&notes, &beats, 600, &calm_head, 8);
        let nose_y = |f: usize| poses[f].joints[joint::NOSE][1] - poses[f].joints[joint::NECK][1];
        let (mut after, mut before) = (0.0, 0.0);
        for bar in 1..9 {
            let downbeat = 30 + bar * 60;
            after += nose_y(downbeat + 6);
            before += nose_y(downbeat - 1);
        }
        assert!(
            after > before + 8.0 * 8.0,
            "nose lower after downbeats: {after} vs {before}"
        );
    }

    #[test]
    fn poses_are_finite_and_on_the_canvas_for_wild_input() {
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let mut frames = vec![FrameInput::default(); 900];
        for f in frames.iter_mut() {
            for _ in 0..rng.random_range(0..6) {
                let key = rng.random_range(21..=108u8);
                f.keys_down.insert(key);
                if rng.random_bool(0.5) {
                    f.onset_velocity[key as usize] = rng.random_range(1..=127);
                }
            }
            f.metric = [
                MetricClass::Downbeat,
                MetricClass::Beat,
                MetricClass::NoBeat,
            ][rng.random_range(0..3)];
        }
        let wild = Style {
            amplitude: 9.0,
            lean: f32::NAN,
            nod_px: 1e9,
            agility: 100.0,
            damping: 0.0,
            ..Style::expressive()
        };
        for style in [Style::default(), Style::calm(), Style::expressive(), wild] {
            let mut p = ProceduralPerformer::new(style, 1);
            for (i, f) in frames.iter().enumerate() {
                let end = (i + 1 + 20).min(frames.len());
                let pose = p.step(f, &frames[i + 1..end]);
                assert!(pose.is_finite());
                for xy in pose.joints {
                    assert!(
                        (0.0..CANVAS_WIDTH_PX).contains(&xy[0])
                            && (0.0..CANVAS_HEIGHT_PX).contains(&xy[1])
                    );
                }
            }
        }
    }

    #[test]
    fn presets_differ_and_expressive_moves_more() {
        let (notes, beats, frames) = little_piece(20.0);
        let spread = |style: &Style| {
            let poses = perform(&notes, &beats, frames, style, 4);
            let stats = pose_stats(&poses[60..]);
            stats.1.iter().map(|s| s[0] + s[1]).sum::<f32>()
        };
        let (calm, default, expressive) = (
            spread(&Style::calm()),
            spread(&Style::default()),
            spread(&Style::expressive()),
        );
        assert!(
            calm < default && default < expressive,
            "{calm} {default} {expressive}"
        );
        for name in Style::PRESET_NAMES {
            assert!(Style::preset(name).is_some());
        }
    }

    /// Per-joint mean and standard deviation of each coordinate.
    fn pose_stats(poses: &[Pose]) -> ([[f32; 2]; JOINT_COUNT], [[f32; 2]; JOINT_COUNT]) {
        let n = poses.len() as f64;
        let mut mean = [[0.0f32; 2]; JOINT_COUNT];
        let mut std = [[0.0f32; 2]; JOINT_COUNT];
        for j in 0..JOINT_COUNT {
            for c in 0..2 {
                let m = poses.iter().map(|p| p.joints[j][c] as f64).sum::<f64>() / n;
                let v = poses
                    .iter()
                    .map(|p| (p.joints[j][c] as f64 - m).powi(2))
                    .sum::<f64>()
                    / n;
                mean[j][c] = m as f32;
                std[j][c] = v.sqrt() as f32;
            }
        }
        (mean, std)
    }

    /// The authors' model outputs on their example pieces, from
    /// `reference/<piece>/pixels_eval.npy`: per-joint mean over frames 30..n-30, and standard
    /// deviation over frames from one second after the first onset (at least 30) to n-30.
    /// The spreads skip the lead-in silence because there the authors' model output is
    /// meaningless (in song_wo_words' 9.4 s lead-in the wrists rise to head height and the nose
    /// drops to the shoulders); over frames 30..n-30 they would be the second list, shown for
    /// information.
    /// One reference piece: the outputs of the authors' model on it.
    struct PieceReference {
        /// File stem of the example MIDI file.
        name: &'static str,
        /// Mean per joint over frames 30..n-30, px.
        mean_px: [[f32; 2]; JOINT_COUNT],
        /// Standard deviation per joint without the lead-in silence, px.
        std_px: [[f32; 2]; JOINT_COUNT],
        /// Standard deviation per joint over frames 30..n-30, px (information only).
        std_all_px: [[f32; 2]; JOINT_COUNT],
    }

    #[rustfmt::skip]
    const REFERENCE: [PieceReference; 4] = [
        PieceReference {
            name: "Bach_FrenchSuite_1",
            mean_px: [[320.5, 127.5], [386.5, 195.6], [326.8, 191.3], [298.5, 301.0], [241.5, 357.7], [445.2, 197.4], [449.0, 360.9], [330.5, 401.9]],
            std_px: [[18.1, 16.0], [11.7, 5.1], [10.8, 6.2], [10.3, 4.7], [16.7, 8.8], [13.0, 6.3], [17.8, 7.8], [22.6, 12.1]],
            std_all_px: [[18.0, 16.1], [11.6, 5.2], [10.7, 6.3], [10.3, 4.7], [16.7, 8.8], [12.9, 6.4], [18.0, 7.9], [22.7, 12.2]],
        },
        PieceReference {
            name: "Beethoven_No31_Op110_Ch1",
            mean_px: [[305.4, 129.4], [373.0, 193.3], [317.5, 193.6], [281.9, 297.5], [213.0, 345.8], [426.9, 191.3], [415.2, 353.0], [297.6, 386.3]],
            std_px: [[28.4, 16.5], [22.3, 6.8], [18.6, 6.4], [20.9, 7.1], [30.9, 15.4], [26.9, 10.0], [36.4, 12.9], [39.4, 19.1]],
            std_all_px: [[28.3, 16.6], [22.2, 6.8], [18.5, 6.5], [21.0, 7.1], [31.0, 15.4], [26.8, 10.0], [36.2, 12.9], [39.3, 19.2]],
        },
        PieceReference {
            name: "Mozart_K545_Ch2",
            mean_px: [[322.0, 123.2], [390.8, 194.0], [334.3, 187.9], [305.6, 301.6], [249.3, 356.5], [445.9, 197.3], [433.0, 362.6], [309.1, 389.4]],
            std_px: [[20.4, 15.3], [13.4, 4.6], [12.7, 5.9], [10.4, 4.3], [17.1, 7.9], [14.2, 5.9], [18.0, 7.9], [18.4, 10.8]],
            std_all_px: [[20.3, 15.4], [13.4, 4.8], [12.7, 6.0], [10.5, 4.3], [17.2, 8.0], [14.2, 6.1], [18.0, 8.1], [18.3, 10.9]],
        },
        PieceReference {
            name: "song_wo_words",
            mean_px: [[327.1, 144.3], [386.8, 199.0], [330.5, 196.0], [306.3, 301.5], [264.2, 356.8], [442.7, 199.7], [431.9, 355.5], [316.3, 382.5]],
            std_px: [[31.6, 16.5], [23.5, 6.4], [20.2, 6.1], [16.5, 4.2], [22.8, 11.0], [26.9, 10.7], [26.9, 14.2], [27.7, 19.7]],
            std_all_px: [[32.6, 33.4], [28.0, 7.3], [20.4, 13.3], [16.6, 17.9], [25.0, 42.9], [36.1, 11.9], [32.3, 40.5], [28.2, 59.1]],
        },
    ];

    #[test]
    fn reference_mean_pose_is_the_average_of_the_pieces() {
        for (j, mean) in REFERENCE_MEAN_POSE_PX.iter().enumerate() {
            for (c, &m) in mean.iter().enumerate() {
                let avg = REFERENCE.iter().map(|r| r.mean_px[j][c]).sum::<f32>() / 4.0;
                assert!((avg - m).abs() < 0.01);
            }
        }
    }

    /// Spread of a joint: the root of its summed x and y variances.
    fn spread(std: [f32; 2]) -> f32 {
        (std[0] * std[0] + std[1] * std[1]).sqrt()
    }

    /// `perform` with the default style on the four example files: the mean pose of the pieces
    /// within 15 px per coordinate of the reference average, each piece's within 25 px of its
    /// own, and every joint's spread within a factor of 2 of the reference, piece by piece (the
    /// head and shoulders within a factor of 2.5 below it: they keep 0.56 to 0.77 of their
    /// own motion, `TRUNK_OWN_GAIN`, and on the slow song without words the authors' head
    /// sways 36 px, the performer's 16).
    const SEED: u64 = 0;

    #[test]
    fn calibrated_against_the_authors_model_outputs() {
        use crate::input::midi::{read_midi_file, TrackSelection};
        use crate::input::time::frame_of;
        use crate::skeleton::JOINT_NAMES;
        let dir = std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../shared/data/skeleton-pianist-2019/example"
        ));
        if !dir.is_dir() {
            pianist_tests::skip_unless_ci(format!(
                "calibration test: example MIDI files missing at {}",
                dir.display()
            ));
            return;
        }
        let mut mean_of_means = [[0.0f32; 2]; JOINT_COUNT];
        let mut failures = Vec::new();
        for PieceReference {
            name,
            mean_px: ref_mean,
            std_px: ref_std,
            std_all_px: ref_std_all,
        } in REFERENCE
        {
            let path = dir.join(format!("{name}.mid"));
            let performance =
                read_midi_file(&path, TrackSelection::All).unwrap_or_else(|e| panic!("{e}"));
            let beats =
                crate::input::metric::beats_from_tempo_map(&performance).unwrap_or_default();
            let frames = performance.frame_count();
            let poses = perform(&performance.notes, &beats, frames, &Style::default(), SEED);
            let first_onset = frame_of(performance.notes[0].onset_s).max(0) as usize;
            let (mean, _) = pose_stats(&poses[30..frames - 30]);
            let (_, std) = pose_stats(&poses[(first_onset + 30).max(30)..frames - 30]);
            let (_, std_all) = pose_stats(&poses[30..frames - 30]);
            eprintln!("{name}: {frames} frames; joint: mean (ref) | std (ref) | spread ratio (all frames)");
            for j in 0..JOINT_COUNT {
                let ratio = spread(std[j]) / spread(ref_std[j]);
                let ratio_all = spread(std_all[j]) / spread(ref_std_all[j]);
                eprintln!(
                    "  {:>14} ({:5.1},{:5.1}) ({:5.1},{:5.1}) | ({:4.1},{:4.1}) ({:4.1},{:4.1}) | {ratio:.2} ({ratio_all:.2})",
                    JOINT_NAMES[j], mean[j][0], mean[j][1], ref_mean[j][0], ref_mean[j][1],
                    std[j][0], std[j][1], ref_std[j][0], ref_std[j][1],
                );
                let lowest = if TRUNK_JOINTS.contains(&j) { 0.4 } else { 0.5 };
                if !(lowest..=2.0).contains(&ratio) {
                    failures.push(format!(
                        "{name} {}: spread {:.1} px vs reference {:.1} px",
                        JOINT_NAMES[j],
                        spread(std[j]),
                        spread(ref_std[j])
                    ));
                }
                for c in 0..2 {
                    mean_of_means[j][c] += mean[j][c] / REFERENCE.len() as f32;
                    if (mean[j][c] - ref_mean[j][c]).abs() > 25.0 {
                        failures.push(format!(
                            "{name} {} {}: mean {:.1} px vs reference {:.1} px",
                            JOINT_NAMES[j],
                            ["x", "y"][c],
                            mean[j][c],
                            ref_mean[j][c]
                        ));
                    }
                }
            }
        }
        eprintln!("average of the pieces: mean (ref)");
        for j in 0..JOINT_COUNT {
            let (m, r) = (mean_of_means[j], REFERENCE_MEAN_POSE_PX[j]);
            eprintln!(
                "  {:>14} ({:5.1},{:5.1}) ({:5.1},{:5.1})",
                JOINT_NAMES[j], m[0], m[1], r[0], r[1]
            );
            for c in 0..2 {
                if (m[c] - r[c]).abs() > 15.0 {
                    failures.push(format!(
                        "average {} {}: mean {:.1} px vs reference {:.1} px",
                        JOINT_NAMES[j],
                        ["x", "y"][c],
                        m[c],
                        r[c]
                    ));
                }
            }
        }
        assert!(
            failures.is_empty(),
            "calibration off:\n{}",
            failures.join("\n")
        );
    }

    /// Rule 11: the 2-D pose is the projection of the 3-D body to well under 0.5 px, the
    /// body's bones keep the lift body's lengths, and the same seed gives the same bodies.
    #[test]
    fn the_pose_is_the_projection_of_a_3d_body_with_constant_bones() {
        use crate::body::PARENT3;
        let (notes, beats, frames) = little_piece(20.0);
        let performed = perform_bodies(&notes, &beats, frames, &Style::expressive(), 3);
        let camera = PinholeCamera::authors();
        let lengths = LiftBody::rest();
        for (f, (pose, body)) in performed.iter().enumerate() {
            let projected = camera.project_pose(body).expect("in front of the camera");
            for (got, want) in projected.joints.iter().zip(&pose.joints) {
                let e = (got[0] - want[0]).hypot(got[1] - want[1]);
                assert!(e < 0.01, "frame {f}: {e} px");
            }
            for (j, parent) in PARENT3.iter().enumerate() {
                let Some(parent) = *parent else { continue };
                let bone: f32 = (0..3)
                    .map(|k| (body.joints_m[j][k] - body.joints_m[parent][k]).powi(2))
                    .sum::<f32>()
                    .sqrt();
                assert!(
                    (f64::from(bone) - lengths.bone_length_m(j)).abs() < 1e-4,
                    "frame {f}: bone {j} is {bone} m"
                );
            }
        }
        let again = perform_bodies(&notes, &beats, frames, &Style::expressive(), 3);
        assert_eq!(performed, again, "deterministic by seed");
        let other = perform_bodies(&notes, &beats, frames, &Style::expressive(), 4);
        assert_ne!(performed, other, "another seed, another player");
        // The body moves in depth too, not only in the image plane.
        let z: Vec<f32> = performed
            .iter()
            .map(|(_, b)| b.joints_m[crate::body::joint3::RIGHT_WRIST][2])
            .collect();
        let (lo, hi) = z
            .iter()
            .fold((f32::MAX, f32::MIN), |(l, h), v| (l.min(*v), h.max(*v)));
        assert!(hi - lo > 0.02, "right wrist depth range {} m", hi - lo);
    }
}
