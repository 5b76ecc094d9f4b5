//! Procedural performer: a seated 3-D pianist moved by rules from notes and beats, without a
//! network, and seen through the paper's camera. It makes training data when no recordings
//! exist, and it is a generation mode of its own, live in the plugin included:
//! [`ProceduralPerformer::step`] runs frame by frame, causally, with whatever lookahead the
//! caller has, on fixed-size state, and never allocates.
//!
//! The body is [`crate::body`]'s: joints in metres on a bench before a real 88-key keyboard.
//! Every frame gives the 3-D pose ([`Pose3`]) and its projection through the paper's camera
//! ([`Camera::paper`]), the 2-D skeleton in pixels of the authors' 720x480 image plane (in that
//! view the player's right hand is at the image left, and the keyboard runs from the low keys
//! at the lower right toward the high keys at the upper left). The 2-D pose *is* the projected
//! 3-D pose, so the two always agree.
//!
//! Rules, applied every 1/30 s frame:
//!
//! 1. **Hands.** Each key belongs to a hand ([`crate::input::hands`]: by part or by pitch with
//!    hysteresis; live, a streaming [`HandSplitter`] assigns each onset as it arrives).
//! 2. **Wrists on the keyboard plane.** A hand aims its wrist over the centre of the keys it
//!    holds (`x` from [`keyboard::pitch_x_m`]), and toward the fall-board by its share of
//!    black keys ([`Style::black_key_reach_m`]) and by how far it is from the seat
//!    ([`Style::register_reach`]). When its next onset is known (lookahead) it moves toward it
//!    ahead of time: a free hand at once, a hand still holding keys over the last
//!    [`Style::anticipation_s`].
//! 3. **Lift and strike.** Before a known onset the wrist lifts (more for louder notes); at the
//!    onset it strikes down by velocity and [`Style::amplitude`], rests on held keys, hovers
//!    just above released ones, lifts off the keys in a pause between phrases
//!    ([`Style::phrase_lift_m`] after [`Style::phrase_gap_s`]).
//! 4. **Rest.** A hand with nothing held, nothing struck for [`Style::rest_after_s`] and no
//!    onset within the lookahead drops into the lap; with both hands resting the trunk sits
//!    back.
//! 5. **Trunk.** The pelvis sits on the bench as the fixed root. The trunk leans sideways
//!    ([`Style::lean_side_rad_per_m`]) and twists ([`Style::twist_rad_per_m`]) toward the
//!    hands' centre, leans forward when the hands reach toward the fall-board and into loud,
//!    busy passages ([`Style::lean_forward_rad`]); the lumbar spine takes a share of it, the
//!    chest the rest.
//! 6. **Shoulder girdle.** Each shoulder protracts toward its hand when the arm reaches
//!    beyond its neutral distance ([`Style::girdle_follow_rad_per_m`]) and rises a little with
//!    its wrist's lift.
//! 7. **Head.** The neck and head follow the chest; the head turns toward the hands' centre
//!    ([`Style::head_follow_rad_per_m`]). Nods are rare and small: a downbeat or a strong onset
//!    brings one with probability [`Style::nod_chance`], [`Style::nod_deg`] deep.
//! 8. **Arms.** Two-bone IK ([`crate::body::ik`]) from each shoulder to its wrist target with
//!    fixed upper-arm and forearm lengths, elbows out and back; the hand bone points from the
//!    wrist down to the keys. Every bone keeps its length in every frame.
//! 9. **Dynamics.** Every target is followed by a second-order spring-damper (natural
//!    frequency times [`Style::agility`], damping ratio times [`Style::damping`]) integrated
//!    at a fixed 1/30 s step, so motion is smooth and slightly springy; slow postural drift
//!    (Ornstein-Uhlenbeck: [`Style::sway_rad`], [`Style::head_drift_rad`],
//!    [`Style::wrist_drift_m`]) keeps a living body from ever standing still.
//! 10. **Individuality.** A seed (ChaCha8) varies body size, where the player sits, the gains
//!     of the style and the drift; the same seed and input give bit-identical output, and
//!     [`ProceduralPerformer::reset`] replays it.
//!
//! The sustain pedal moves no joint of the upper body and is ignored. The parameters are a
//! serde struct ([`Style`]); `pianist generate --performer-params FILE.json` loads one, and
//! `tools/fit_performer.py` fits a few of them to statistics of the authors' model's motion.

use std::f32::consts::TAU;

use glam::{Mat3, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::body::camera::Camera;
use crate::body::ik::two_bone_ik;
use crate::body::keyboard::{self, KEY_TOP_Y_M};
use crate::body::{joint3, BodyMeasures, Pose3};
use crate::input::frames::{FrameInput, KeySet};
use crate::input::hands::{assign_hands, handed_frames, Hand, HandSplitter, HandedFrame};
use crate::input::metric::{Beat, MetricClass};
use crate::input::midi::Note;
use crate::input::time::FPS;
use crate::skeleton::{Pose, JOINT_COUNT};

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
/// Mozart_K545_Ch2, song_wo_words}/pixels_eval.npy`, frames 30..n-30, OpenPose order. The
/// paper's camera and the body's neutral measures were fitted to it (`tools/fit_camera.py`).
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

/// Pitch each hand `[left, right]` is over at its neutral wrist position: the mean pitch of
/// each hand's notes by [`assign_hands`] over the four reference pieces (left
/// 54.8/57.9/59.9/59.3, right 71.7/75.6/73.3/66.0).
const NEUTRAL_PITCH: [f32; 2] = [58.0, 71.7];

/// Height of the wrist above the white keys' top when the fingers rest on the keys, m
/// (fitted with the camera).
const WRIST_ABOVE_KEYS_M: f32 = 0.0786;

/// `z` of the wrist over white keys, m: about over the keys' front edge (fitted with the
/// camera).
const WRIST_Z_M: f32 = -0.0036;

/// Nearest and farthest `z` a wrist goes to, m: not behind the keys' front by more than a
/// hand, not past the fall-board.
const WRIST_Z_RANGE_M: [f32; 2] = [keyboard::FALLBOARD_Z_M + 0.03, 0.06];

/// Where each resting wrist `[left, right]` lies relative to the pelvis: on the thighs, m.
const REST_WRIST_FROM_PELVIS_M: [[f32; 3]; 2] = [[-0.13, 0.08, -0.22], [0.13, 0.08, -0.22]];

/// Elbow pole directions `[left, right]`: out, down and back, so both elbows bend the way
/// every frame of the authors' model shows.
const ELBOW_POLE: [[f32; 3]; 2] = [[-0.534, -0.5, 0.832], [0.534, -0.5, 0.832]];

/// Where the knuckles aim relative to the wrist's keyboard point: a little above the keys,
/// 8 cm in, m (the hand bone points there, keeping its length).
const HAND_AIM_M: [f32; 2] = [0.015, -0.08];

/// Share of the trunk's rotation the lumbar spine takes (the chest takes all of it).
const LUMBAR_SHARE: f32 = 0.4;

/// Forward lean per m the hands' mean reaches toward the fall-board beyond neutral, rad/m.
const REACH_LEAN_RAD_PER_M: f32 = 1.2;
/// Trunk lean when both hands rest (sitting back), rad.
const REST_SIT_BACK_RAD: f32 = -0.08;
/// Intensity 1 is this many onsets per second at full velocity.
const INTENSITY_ONSETS_PER_S: f32 = 8.0;
/// Time constant of the intensity's running mean, s.
const INTENSITY_TIME_S: f32 = 1.0;
/// Highest intensity that still leans further.
const INTENSITY_MAX: f32 = 2.0;
/// Time constant of a hand's running share of black keys, s.
const BLACK_SHARE_TIME_S: f32 = 0.6;
/// Shoulder elevation per m of its wrist's lift, rad/m.
const GIRDLE_LIFT_RAD_PER_M: f32 = 1.5;
/// Head pitch (down) per rad of trunk forward lean: the head keeps looking at the keys.
const HEAD_COUNTER_PITCH: f32 = -0.5;

/// Strike depth at full velocity and amplitude 1, m down.
const STRIKE_DEPTH_M: f32 = 0.012;
/// Lift before an onset at full velocity and amplitude 1, m up.
const LIFT_HEIGHT_M: f32 = 0.02;
/// Hover height of a hand over keys it has released, m.
const HOVER_M: f32 = 0.006;
/// Depth a hand rests at on keys it holds, m.
const KEY_CONTACT_M: f32 = 0.002;
/// Frames the strike target is held after an onset.
const PRESS_FRAMES: u8 = 2;
/// Share of the anticipation time over which the wrist lifts before a known onset.
const LIFT_SHARE: f32 = 0.6;

/// Spring natural frequencies (Hz) and damping ratios, before the style's multipliers.
const WRIST_HZ: f32 = 3.0;
const WRIST_ZETA: f32 = 0.85;
const LIFT_HZ: f32 = 6.0;
const LIFT_ZETA: f32 = 0.45;
const TRUNK_HZ: f32 = 0.8;
const TRUNK_ZETA: f32 = 1.0;
const GIRDLE_HZ: f32 = 1.5;
const GIRDLE_ZETA: f32 = 0.9;
const HEAD_HZ: f32 = 1.2;
const HEAD_ZETA: f32 = 0.9;
const NOD_HZ: f32 = 1.8;
const NOD_ZETA: f32 = 0.6;
/// Integration substeps per frame, so stiff springs stay stable at 1/30 s.
const SUBSTEPS: usize = 4;

/// Frames a nod target is held.
const NOD_HOLD_FRAMES: u8 = 6;
/// Shortest time between two nods, s.
const NOD_MIN_GAP_S: f32 = 1.0;
/// An onset this much louder than the running mean velocity is strong.
const STRONG_ONSET_MARGIN: f32 = 12.0;
/// Onsets in one frame that make a strong chord (when not softer than the mean).
const STRONG_CHORD_NOTES: usize = 3;
/// Rate of the running mean of onset velocities, per onset frame.
const VELOCITY_MEAN_RATE: f32 = 0.1;

/// Time constants of the postural drift (trunk, head, wrists), s.
const DRIFT_TIME_S: [f32; 3] = [2.0, 1.2, 0.5];

/// Seeded variation: body size (share), where the player sits (m, `x` and `z`), style gains
/// (share), spring frequencies (share).
const VARY_SCALE: f32 = 0.03;
const VARY_SEAT_M: [f32; 2] = [0.02, 0.02];
const VARY_GAIN: f32 = 0.12;
const VARY_FREQ: f32 = 0.08;

/// Black keys as a [`KeySet`] mask.
const BLACK_KEYS: u128 = {
    let mut mask = 0u128;
    let mut p = 0;
    while p < 128 {
        if matches!(p % 12, 1 | 3 | 6 | 8 | 10) {
            mask |= 1 << p;
        }
        p += 1;
    }
    mask
};

/// How a performer moves: the named parameters that make distinct players, in the units
/// their names give. `pianist generate --performer-params FILE.json` reads one (missing
/// fields take the default's); `tools/fit_performer.py` fits a few to statistics of the
/// authors' model's motion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Style {
    /// Scale of the wrist lift before onsets and of the strike depth (1 = a 2 cm lift and a
    /// 1.2 cm strike at full velocity).
    pub amplitude: f32,
    /// How high a hand lifts off the keys in a pause between its phrases, m.
    pub phrase_lift_m: f32,
    /// Pause in a hand's playing after which it lifts off the keys, s.
    pub phrase_gap_s: f32,
    /// How far toward the fall-board a wrist goes when its hand plays only black keys, m.
    pub black_key_reach_m: f32,
    /// How far toward the fall-board a wrist goes per m its hand is from the seat's centre
    /// (negative: toward the body), m/m.
    pub register_reach: f32,
    /// Sideways lean of the trunk toward the hands' centre, rad per m the centre is from its
    /// neutral place.
    pub lean_side_rad_per_m: f32,
    /// Twist of the chest toward the hands' centre, rad per m.
    pub twist_rad_per_m: f32,
    /// Forward lean into loud, busy passages, rad at intensity 1 (8 full-velocity onsets a
    /// second).
    pub lean_forward_rad: f32,
    /// Shoulder protraction toward its hand, rad per m the arm reaches beyond its neutral
    /// distance.
    pub girdle_follow_rad_per_m: f32,
    /// Head turn toward the hands' centre, rad per m.
    pub head_follow_rad_per_m: f32,
    /// Depth of a nod, degrees.
    pub nod_deg: f32,
    /// Chance that a downbeat or a strong onset brings a nod (at most one a second).
    pub nod_chance: f32,
    /// Standard deviation of the trunk's slow postural sway, rad.
    pub sway_rad: f32,
    /// Standard deviation of the head's drift, rad.
    pub head_drift_rad: f32,
    /// Standard deviation of each wrist's drift, m.
    pub wrist_drift_m: f32,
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
    /// A moderate player, the calibrated middle between [`Style::calm`] and
    /// [`Style::expressive`].
    fn default() -> Self {
        Style {
            amplitude: 1.0,
            phrase_lift_m: 0.03,
            phrase_gap_s: 0.4,
            black_key_reach_m: 0.05,
            register_reach: 0.05,
            lean_side_rad_per_m: 0.35,
            twist_rad_per_m: 0.45,
            lean_forward_rad: 0.07,
            girdle_follow_rad_per_m: 1.5,
            head_follow_rad_per_m: 0.8,
            nod_deg: 4.0,
            nod_chance: 0.15,
            sway_rad: 0.03,
            head_drift_rad: 0.05,
            wrist_drift_m: 0.006,
            agility: 1.0,
            damping: 1.0,
            anticipation_s: 0.25,
            rest_after_s: 1.5,
        }
    }
}

impl Style {
    /// Names of the presets, as [`Style::preset`] takes them.
    pub const PRESET_NAMES: [&'static str; 3] = ["calm", "default", "expressive"];

    /// The style with every gain of motion (lift, lean, twist, girdle, head, nod, drift)
    /// scaled by `k`, the timing kept.
    pub fn with_motion_scaled(&self, k: f32) -> Self {
        Style {
            amplitude: self.amplitude * k,
            phrase_lift_m: self.phrase_lift_m * k,
            black_key_reach_m: self.black_key_reach_m * k,
            lean_side_rad_per_m: self.lean_side_rad_per_m * k,
            twist_rad_per_m: self.twist_rad_per_m * k,
            lean_forward_rad: self.lean_forward_rad * k,
            girdle_follow_rad_per_m: self.girdle_follow_rad_per_m * k,
            head_follow_rad_per_m: self.head_follow_rad_per_m * k,
            nod_deg: self.nod_deg * k,
            sway_rad: self.sway_rad * k,
            head_drift_rad: self.head_drift_rad * k,
            wrist_drift_m: self.wrist_drift_m * k,
            ..*self
        }
    }

    /// A quiet, economical player: the default's motion at 65 %, soft and slow springs.
    pub fn calm() -> Self {
        Style {
            agility: 0.8,
            damping: 1.25,
            anticipation_s: 0.3,
            rest_after_s: 2.0,
            ..Self::default().with_motion_scaled(0.65)
        }
    }

    /// A demonstrative player: the default's motion at 135 %, quick and bouncy springs.
    pub fn expressive() -> Self {
        Style {
            agility: 1.2,
            damping: 0.8,
            anticipation_s: 0.2,
            rest_after_s: 1.2,
            nod_chance: 0.3,
            ..Self::default().with_motion_scaled(1.35)
        }
    }

    /// A preset by name (one of [`Style::PRESET_NAMES`]).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "calm" => Some(Self::calm()),
            "default" => Some(Self::default()),
            "expressive" => Some(Self::expressive()),
            _ => None,
        }
    }

    /// The style with every parameter clamped to a range the body and the dynamics stay
    /// sane in (a non-finite value takes the default's), so host-automated or hand-written
    /// values cannot break poses.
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
            phrase_lift_m: fix(self.phrase_lift_m, d.phrase_lift_m, 0.0, 0.15),
            phrase_gap_s: fix(self.phrase_gap_s, d.phrase_gap_s, 0.05, 10.0),
            black_key_reach_m: fix(self.black_key_reach_m, d.black_key_reach_m, 0.0, 0.1),
            register_reach: fix(self.register_reach, d.register_reach, -0.5, 0.5),
            lean_side_rad_per_m: fix(self.lean_side_rad_per_m, d.lean_side_rad_per_m, 0.0, 1.5),
            twist_rad_per_m: fix(self.twist_rad_per_m, d.twist_rad_per_m, 0.0, 2.0),
            lean_forward_rad: fix(self.lean_forward_rad, d.lean_forward_rad, 0.0, 0.3),
            girdle_follow_rad_per_m: fix(
                self.girdle_follow_rad_per_m,
                d.girdle_follow_rad_per_m,
                0.0,
                5.0,
            ),
            head_follow_rad_per_m: fix(
                self.head_follow_rad_per_m,
                d.head_follow_rad_per_m,
                0.0,
                3.0,
            ),
            nod_deg: fix(self.nod_deg, d.nod_deg, 0.0, 20.0),
            nod_chance: fix(self.nod_chance, d.nod_chance, 0.0, 1.0),
            sway_rad: fix(self.sway_rad, d.sway_rad, 0.0, 0.2),
            head_drift_rad: fix(self.head_drift_rad, d.head_drift_rad, 0.0, 0.3),
            wrist_drift_m: fix(self.wrist_drift_m, d.wrist_drift_m, 0.0, 0.05),
            agility: fix(self.agility, d.agility, 0.25, 2.5),
            damping: fix(self.damping, d.damping, 0.2, 3.0),
            anticipation_s: fix(self.anticipation_s, d.anticipation_s, 0.0, 1.0),
            rest_after_s: fix(self.rest_after_s, d.rest_after_s, 0.1, 30.0),
        }
    }
}

/// A second-order spring-damper on an `N`-dimensional point.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Spring<const N: usize> {
    /// Current position.
    pos: [f32; N],
    /// Current velocity per second.
    vel: [f32; N],
}

impl<const N: usize> Spring<N> {
    fn at(pos: [f32; N]) -> Self {
        Spring { pos, vel: [0.0; N] }
    }

    /// One frame toward `target` (semi-implicit Euler in [`SUBSTEPS`] substeps).
    fn step(&mut self, target: [f32; N], freq_hz: f32, zeta: f32) {
        let w = TAU * freq_hz;
        let h = FRAME_DT_S / SUBSTEPS as f32;
        for _ in 0..SUBSTEPS {
            for ((pos, vel), goal) in self.pos.iter_mut().zip(self.vel.iter_mut()).zip(target) {
                let accel = w * w * (goal - *pos) - 2.0 * zeta * w * *vel;
                *vel += accel * h;
                *pos += *vel * h;
            }
        }
    }
}

/// What a performer's seed fixed: its body, seat and personal gains.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Seat {
    /// Bone measures, the pelvis on the bench included.
    body: BodyMeasures,
    /// Neutral wrist keyboard point `[x, z]` per hand `[left, right]`, m.
    neutral_wrist_m: [[f32; 2]; 2],
    /// Neutral shoulder-to-wrist distance per hand, m.
    neutral_reach_m: [f32; 2],
    /// Multipliers of the style's trunk, head and nod gains.
    gain: [f32; 3],
    /// Multiplier of the spring frequencies.
    freq: f32,
}

impl Seat {
    fn new(rng: &mut ChaCha8Rng) -> Self {
        let mut u = || rng.random_range(-1.0f32..=1.0);
        let mut body = BodyMeasures::default().scaled(1.0 + VARY_SCALE * u());
        body.pelvis_m.x += VARY_SEAT_M[0] * u();
        body.pelvis_m.z += VARY_SEAT_M[1] * u();
        let gain = [
            1.0 + VARY_GAIN * u(),
            1.0 + VARY_GAIN * u(),
            1.0 + VARY_GAIN * u(),
        ];
        let freq = 1.0 + VARY_FREQ * u();
        let mut seat = Seat {
            body,
            neutral_wrist_m: [[0.0; 2]; 2],
            neutral_reach_m: [0.0; 2],
            gain,
            freq,
        };
        let neutral = Trunk::default().place(&body);
        for h in 0..2 {
            let x = keyboard::pitch_x_m(NEUTRAL_PITCH[h]);
            let z = seat.wrist_z_m(x, 0.0, &Style::default());
            seat.neutral_wrist_m[h] = [x, z];
            let wrist = Vec3::new(x, KEY_TOP_Y_M + WRIST_ABOVE_KEYS_M, z);
            seat.neutral_reach_m[h] = wrist.distance(neutral.shoulders[h]);
        }
        seat
    }

    /// A wrist's keyboard-plane `z` at `x` with a share of black keys, m.
    fn wrist_z_m(&self, x_m: f32, black_share: f32, style: &Style) -> f32 {
        let from_seat = (x_m - self.body.pelvis_m.x).abs();
        (WRIST_Z_M - style.register_reach * from_seat - style.black_key_reach_m * black_share)
            .clamp(WRIST_Z_RANGE_M[0], WRIST_Z_RANGE_M[1])
    }

    /// Where a resting wrist lies, m.
    fn rest_wrist_m(&self, h: usize) -> Vec3 {
        self.body.pelvis_m + Vec3::from_array(REST_WRIST_FROM_PELVIS_M[h])
    }
}

/// The trunk's and head's angles, rad: what places the spine, neck, shoulders and nose.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Trunk {
    /// Sideways lean, positive toward the treble (`+x`).
    side: f32,
    /// Forward lean, positive toward the keyboard (`-z`).
    forward: f32,
    /// Twist, positive turning the chest's front toward the treble.
    twist: f32,
    /// Shoulder protraction `[left, right]`, positive forward.
    protraction: [f32; 2],
    /// Shoulder elevation `[left, right]`, positive up.
    elevation: [f32; 2],
    /// Head turn toward the treble, added to the chest's.
    head_turn: f32,
    /// Head pitch, positive down (a nod), added to the chest's.
    head_down: f32,
}

/// The trunk's joints placed from the pelvis.
struct TrunkJoints {
    spine: Vec3,
    neck: Vec3,
    nose: Vec3,
    /// `[left, right]`.
    shoulders: [Vec3; 2],
}

/// Rotation of a lean `side` (top toward `+x`), `forward` (top toward `-z`) and `twist`
/// (front toward `+x`), rad.
fn lean_rotation(side: f32, forward: f32, twist: f32) -> Mat3 {
    Mat3::from_rotation_y(-twist) * Mat3::from_rotation_z(-side) * Mat3::from_rotation_x(-forward)
}

impl Trunk {
    fn place(&self, body: &BodyMeasures) -> TrunkJoints {
        let lumbar = lean_rotation(
            LUMBAR_SHARE * self.side,
            LUMBAR_SHARE * self.forward,
            LUMBAR_SHARE * self.twist,
        );
        let chest = lean_rotation(self.side, self.forward, self.twist);
        let spine = body.pelvis_m + lumbar * body.lumbar_m;
        let neck = spine + chest * body.thorax_m;
        let head = chest * lean_rotation(0.0, self.head_down, self.head_turn);
        let nose = neck + head * body.head_m;
        let right = body.right_shoulder_m;
        let left = Vec3::new(-right.x, right.y, right.z);
        // Protraction turns a shoulder forward about the neck's vertical axis, elevation
        // raises it: the right one (+x) by positive angles, the left one mirrored.
        let girdle = |offset: Vec3, sign: f32, h: usize| {
            Mat3::from_rotation_y(sign * self.protraction[h])
                * Mat3::from_rotation_z(sign * self.elevation[h])
                * offset
        };
        TrunkJoints {
            spine,
            neck,
            nose,
            shoulders: [neck + chest * girdle(left, -1.0, 0), neck + chest * girdle(right, 1.0, 1)],
        }
    }
}

/// A hand's motion state.
#[derive(Clone, Copy, Debug, PartialEq)]
struct HandState {
    /// Pitch the hand is over or heading to (kept while idle).
    pitch: f32,
    /// Running share of black keys among the keys it holds.
    black_share: f32,
    /// Frames since the hand last held or struck a key.
    idle_frames: u32,
    /// True while the hand is at (or going to) rest.
    resting: bool,
    /// Wrist position `[x, y, z]` (keyboard point and height, or at rest), without lift, m.
    wrist: Spring<3>,
    /// Lift and strike offset of the wrist (up positive), m.
    lift: Spring<1>,
    /// Frames left holding the strike.
    press_frames: u8,
    /// Depth of the current strike, m.
    press_depth_m: f32,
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

/// One frame of the performer: the 3-D body and its 2-D projection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Performed {
    /// The 3-D body, m.
    pub body: Pose3,
    /// Its projection through the paper's camera, px on the authors' image plane.
    pub pixels: Pose,
}

/// A streaming procedural pianist: one [`Performed`] frame (3-D body and 2-D pixels) per video
/// frame from the frame's keys and beats.
///
/// Fixed-size state; [`ProceduralPerformer::step`] and [`ProceduralPerformer::step_handed`]
/// never allocate, so it runs on a plugin worker thread.
#[derive(Clone, Debug)]
pub struct ProceduralPerformer {
    /// The style, sanitized.
    style: Style,
    /// The seed, kept for [`ProceduralPerformer::reset`].
    seed: u64,
    /// Source of the per-frame variation (postural drift, nods).
    rng: ChaCha8Rng,
    /// Body, seat and gains the seed fixed.
    seat: Seat,
    /// The camera the 2-D pose is seen through.
    camera: Camera,
    /// Frames stepped since creation or reset.
    frame_index: u64,
    /// Live hand assignment of [`ProceduralPerformer::step`].
    splitter: HandSplitter,
    /// Per hand `[left, right]`.
    hands: [HandState; 2],
    /// Trunk lean `[side, forward, twist]`, rad.
    trunk: Spring<3>,
    /// Shoulder girdle `[left protraction, left elevation, right protraction, right
    /// elevation]`, rad.
    girdle: Spring<4>,
    /// Head `[turn, down]`, rad.
    head: Spring<2>,
    /// Nod angle, rad.
    nod: Spring<1>,
    /// Current nod target, rad.
    nod_target_rad: f32,
    /// Frames left holding the nod target.
    nod_hold: u8,
    /// Frames since the last nod.
    frames_since_nod: u32,
    /// Running mean of onset velocities.
    velocity_mean: f32,
    /// Running mean of onset density times velocity (1 = [`INTENSITY_ONSETS_PER_S`] loud).
    intensity: f32,
    /// Postural drift, unit variance: trunk `[side, forward, twist]`, head `[turn, down]`,
    /// left wrist `[x, y, z]`, right wrist `[x, y, z]`.
    drift: [f32; 11],
}

impl ProceduralPerformer {
    /// A performer with a style and a seed; it starts with both hands at rest.
    pub fn new(style: Style, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let seat = Seat::new(&mut rng);
        let hand = |h: usize| HandState {
            pitch: NEUTRAL_PITCH[h],
            black_share: 0.0,
            idle_frames: u32::MAX / 2,
            resting: true,
            wrist: Spring::at(seat.rest_wrist_m(h).to_array()),
            lift: Spring::at([0.0]),
            press_frames: 0,
            press_depth_m: 0.0,
        };
        ProceduralPerformer {
            style: style.sanitized(),
            seed,
            rng,
            seat,
            camera: Camera::paper(),
            frame_index: 0,
            splitter: HandSplitter::new(),
            hands: [hand(0), hand(1)],
            trunk: Spring::at([0.0, REST_SIT_BACK_RAD, 0.0]),
            girdle: Spring::at([0.0; 4]),
            head: Spring::at([0.0; 2]),
            nod: Spring::at([0.0]),
            nod_target_rad: 0.0,
            nod_hold: 0,
            frames_since_nod: u32::MAX / 2,
            velocity_mean: 64.0,
            intensity: 0.0,
            drift: [0.0; 11],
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

    /// This performer's body measures (what its seed made of [`BodyMeasures::default`]).
    pub fn body_measures(&self) -> BodyMeasures {
        self.seat.body
    }

    /// The camera the 2-D poses are projected through.
    pub fn camera(&self) -> Camera {
        self.camera
    }

    /// Where a resting wrist lies, m.
    pub fn rest_wrist_m(&self, hand: Hand) -> Vec3 {
        self.seat.rest_wrist_m(hand.index())
    }

    /// One live frame: hands come from the built-in streaming [`HandSplitter`]. `upcoming`
    /// holds the known future frames in order (empty when playing live without lookahead);
    /// at most [`MAX_LOOKAHEAD_FRAMES`] are looked at. Returns the 2-D pose in pixels; see
    /// [`ProceduralPerformer::step_both`] for the 3-D body too. Does not allocate.
    pub fn step(&mut self, frame: &FrameInput, upcoming: &[FrameInput]) -> Pose {
        self.step_both(frame, upcoming).pixels
    }

    /// [`ProceduralPerformer::step`] with the 3-D body as well. Does not allocate.
    pub fn step_both(&mut self, frame: &FrameInput, upcoming: &[FrameInput]) -> Performed {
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
        self.advance(now, next, frame.metric)
    }

    /// One frame with the hands already known (e.g. from [`assign_hands`] over the whole
    /// file); otherwise as [`ProceduralPerformer::step`]. Does not allocate.
    pub fn step_handed(&mut self, frame: &HandedFrame, upcoming: &[HandedFrame]) -> Pose {
        self.step_handed_both(frame, upcoming).pixels
    }

    /// [`ProceduralPerformer::step_handed`] with the 3-D body as well. Does not allocate.
    pub fn step_handed_both(&mut self, frame: &HandedFrame, upcoming: &[HandedFrame]) -> Performed {
        let now = hands_now(&frame.frame, frame.left_keys);
        let mut next = [None; 2];
        for (k, future) in upcoming.iter().take(MAX_LOOKAHEAD_FRAMES).enumerate() {
            note_next(&mut next, k, &future.frame, future.left_keys);
            if next.iter().all(Option::is_some) {
                break;
            }
        }
        self.advance(now, next, frame.frame.metric)
    }

    /// The motion rules of the module doc, for one frame.
    fn advance(
        &mut self,
        now: [HandNow; 2],
        next: [Option<NextOnset>; 2],
        metric: MetricClass,
    ) -> Performed {
        self.frame_index += 1;
        let style = self.style;
        let seat = self.seat;
        let freq = style.agility * seat.freq;
        let zeta = style.damping;
        let contact_y = KEY_TOP_Y_M + WRIST_ABOVE_KEYS_M;

        // Hands: keyboard target, rest, lift and strike.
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
                let black = (now.keys.0 & BLACK_KEYS).count_ones() as f32 / now.keys.len() as f32;
                hand.black_share += (black - hand.black_share) * (FRAME_DT_S / BLACK_SHARE_TIME_S);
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
            let idle_s = hand.idle_frames as f32 * FRAME_DT_S;
            hand.resting = !active && next[h].is_none() && idle_s >= style.rest_after_s;
            if now.onsets > 0 {
                hand.press_frames = PRESS_FRAMES;
                hand.press_depth_m =
                    STRIKE_DEPTH_M * style.amplitude * (0.25 + 0.75 * now.velocity as f32 / 127.0);
            }
            let lift_window_s = LIFT_SHARE * style.anticipation_s;
            let lift_m = if hand.resting {
                0.0
            } else if hand.press_frames > 0 {
                hand.press_frames -= 1;
                -hand.press_depth_m
            } else if let Some(n) =
                next[h].filter(|_| next_in_s.is_some_and(|t| t <= lift_window_s))
            {
                LIFT_HEIGHT_M * style.amplitude * (0.35 + 0.65 * n.velocity as f32 / 127.0)
            } else if active {
                -KEY_CONTACT_M * style.amplitude
            } else if idle_s >= style.phrase_gap_s && next_in_s.is_none_or(|t| t > lift_window_s) {
                style.phrase_lift_m
            } else {
                HOVER_M * style.amplitude
            };
            let target = if hand.resting {
                seat.rest_wrist_m(h)
            } else {
                let x = keyboard::pitch_x_m(hand.pitch);
                Vec3::new(x, contact_y, seat.wrist_z_m(x, hand.black_share, &style))
            };
            hand.wrist
                .step(target.to_array(), WRIST_HZ * freq, WRIST_ZETA * zeta);
            hand.lift.step([lift_m], LIFT_HZ * freq, LIFT_ZETA * zeta);
        }
        let playing = self.hands.iter().filter(|h| !h.resting).count();

        // Postural drift: unit-variance Ornstein-Uhlenbeck processes.
        for (k, d) in self.drift.iter_mut().enumerate() {
            let tau_s = DRIFT_TIME_S[match k {
                0..=2 => 0,
                3..=4 => 1,
                _ => 2,
            }];
            let decay = FRAME_DT_S / tau_s;
            let kick = (2.0 * decay).sqrt() * 3f32.sqrt();
            *d += -*d * decay + kick * self.rng.random_range(-1.0f32..=1.0);
        }

        // Trunk: lean and twist toward the playing hands, forward into reach and intensity.
        let mut centre = [0.0f32; 2];
        let mut neutral = [0.0f32; 2];
        for (h, hand) in self.hands.iter().enumerate() {
            if !hand.resting {
                centre[0] += hand.wrist.pos[0];
                centre[1] += hand.wrist.pos[2];
                neutral[0] += seat.neutral_wrist_m[h][0];
                neutral[1] += seat.neutral_wrist_m[h][1];
            }
        }
        let (dx, dz) = if playing > 0 {
            let n = playing as f32;
            ((centre[0] - neutral[0]) / n, (centre[1] - neutral[1]) / n)
        } else {
            (0.0, 0.0)
        };
        let loudness = now[0].loudness + now[1].loudness;
        self.intensity += (loudness * FPS as f32 / INTENSITY_ONSETS_PER_S - self.intensity)
            * (FRAME_DT_S / INTENSITY_TIME_S);
        let trunk_gain = seat.gain[0];
        let resting_share = (2 - playing) as f32 / 2.0;
        let trunk_target = [
            trunk_gain * style.lean_side_rad_per_m * dx,
            trunk_gain
                * (REACH_LEAN_RAD_PER_M * (-dz).max(0.0)
                    + style.lean_forward_rad * self.intensity.min(INTENSITY_MAX))
                + resting_share * REST_SIT_BACK_RAD,
            trunk_gain * style.twist_rad_per_m * dx,
        ];
        self.trunk
            .step(trunk_target, TRUNK_HZ * freq, TRUNK_ZETA * zeta);

        // Shoulder girdle: protraction toward a reaching hand, elevation with its lift.
        let upright = Trunk {
            side: self.trunk.pos[0],
            forward: self.trunk.pos[1],
            twist: self.trunk.pos[2],
            ..Trunk::default()
        }
        .place(&seat.body);
        let mut girdle_target = [0.0f32; 4];
        for (h, hand) in self.hands.iter().enumerate() {
            let wrist = Vec3::from_array(hand.wrist.pos);
            let beyond = wrist.distance(upright.shoulders[h]) - seat.neutral_reach_m[h];
            girdle_target[2 * h] = style.girdle_follow_rad_per_m * beyond.max(0.0);
            girdle_target[2 * h + 1] = GIRDLE_LIFT_RAD_PER_M * hand.lift.pos[0].max(0.0);
        }
        self.girdle
            .step(girdle_target, GIRDLE_HZ * freq, GIRDLE_ZETA * zeta);

        // Head: toward the hands' centre, keeping the eyes on the keys as the trunk leans.
        let head_target = [
            seat.gain[1] * style.head_follow_rad_per_m * dx,
            HEAD_COUNTER_PITCH * self.trunk.pos[1],
        ];
        self.head
            .step(head_target, HEAD_HZ * freq, HEAD_ZETA * zeta);

        // Nods: rare and small, on downbeats and strong onsets.
        let onsets = now[0].onsets + now[1].onsets;
        let velocity = now[0].velocity.max(now[1].velocity) as f32;
        let strong = onsets > 0
            && (velocity >= self.velocity_mean + STRONG_ONSET_MARGIN
                || (onsets >= STRONG_CHORD_NOTES && velocity >= self.velocity_mean));
        if onsets > 0 {
            self.velocity_mean += VELOCITY_MEAN_RATE * (velocity - self.velocity_mean);
        }
        self.frames_since_nod = self.frames_since_nod.saturating_add(1);
        let cue = playing > 0 && (metric == MetricClass::Downbeat || strong);
        let draw: f32 = self.rng.random();
        let depth_variation = self.rng.random_range(0.7f32..=1.3);
        if cue
            && draw < style.nod_chance
            && self.frames_since_nod as f32 * FRAME_DT_S >= NOD_MIN_GAP_S
        {
            self.nod_target_rad = style.nod_deg.to_radians() * seat.gain[2] * depth_variation;
            self.nod_hold = NOD_HOLD_FRAMES;
            self.frames_since_nod = 0;
        }
        let nod_target = if self.nod_hold > 0 {
            self.nod_hold -= 1;
            self.nod_target_rad
        } else {
            0.0
        };
        self.nod.step([nod_target], NOD_HZ * freq, NOD_ZETA * zeta);

        // Compose the body.
        let d = self.drift;
        let trunk = Trunk {
            side: self.trunk.pos[0] + style.sway_rad * d[0],
            forward: self.trunk.pos[1] + 0.5 * style.sway_rad * d[1],
            twist: self.trunk.pos[2] + style.sway_rad * d[2],
            protraction: [self.girdle.pos[0], self.girdle.pos[2]],
            elevation: [self.girdle.pos[1], self.girdle.pos[3]],
            head_turn: self.head.pos[0] + style.head_drift_rad * d[3],
            head_down: self.head.pos[1] + self.nod.pos[0] + style.head_drift_rad * d[4],
        };
        let placed = trunk.place(&seat.body);
        let mut body = Pose3::default();
        let mut set = |j: usize, p: Vec3| body.joints_m[j] = p.to_array();
        set(joint3::PELVIS, seat.body.pelvis_m);
        set(joint3::SPINE, placed.spine);
        set(joint3::NECK, placed.neck);
        set(joint3::NOSE, placed.nose);
        const ARMS: [[usize; 4]; 2] = [
            [
                joint3::LEFT_SHOULDER,
                joint3::LEFT_ELBOW,
                joint3::LEFT_WRIST,
                joint3::LEFT_HAND,
            ],
            [
                joint3::RIGHT_SHOULDER,
                joint3::RIGHT_ELBOW,
                joint3::RIGHT_WRIST,
                joint3::RIGHT_HAND,
            ],
        ];
        for (h, hand) in self.hands.iter().enumerate() {
            let [s, e, w, k] = ARMS[h];
            let shoulder = placed.shoulders[h];
            let drift = Vec3::new(d[5 + 3 * h], 0.5 * d[6 + 3 * h], d[7 + 3 * h]);
            let target = Vec3::from_array(hand.wrist.pos)
                + Vec3::new(0.0, hand.lift.pos[0], 0.0)
                + drift * style.wrist_drift_m;
            let (elbow, wrist) = two_bone_ik(
                shoulder,
                target,
                [seat.body.upper_arm_m, seat.body.forearm_m],
                Vec3::from_array(ELBOW_POLE[h]),
            );
            // The knuckles aim down at the keys in front of the wrist (at rest: forward).
            let aim = Vec3::new(
                wrist.x,
                (KEY_TOP_Y_M + HAND_AIM_M[0]).min(wrist.y - 0.02),
                wrist.z + HAND_AIM_M[1],
            );
            let dir = (aim - wrist).try_normalize().unwrap_or(Vec3::NEG_Z);
            set(s, shoulder);
            set(e, elbow);
            set(w, wrist);
            set(k, wrist + dir * seat.body.hand_m);
        }
        Performed {
            pixels: self.camera.project_pose(&body),
            body,
        }
    }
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

/// A whole piece offline, 3-D body and 2-D pixels: hands from [`assign_hands`] over the file,
/// beats from `beats`, [`PERFORM_LOOKAHEAD_FRAMES`] of lookahead; `frame_count` frames from
/// time 0.
pub fn perform_both(
    notes: &[Note],
    beats: &[Beat],
    frame_count: usize,
    style: &Style,
    seed: u64,
) -> Vec<Performed> {
    let hands = assign_hands(notes);
    let frames = handed_frames(notes, &hands, beats, frame_count);
    let mut performer = ProceduralPerformer::new(*style, seed);
    (0..frame_count)
        .map(|f| {
            let end = (f + 1 + PERFORM_LOOKAHEAD_FRAMES).min(frame_count);
            performer.step_handed_both(&frames[f], &frames[f + 1..end])
        })
        .collect()
}

/// A whole piece offline as 2-D poses in pixels ([`perform_both`] without the 3-D body).
pub fn perform(
    notes: &[Note],
    beats: &[Beat],
    frame_count: usize,
    style: &Style,
    seed: u64,
) -> Vec<Pose> {
    perform_both(notes, beats, frame_count, style, seed)
        .into_iter()
        .map(|p| p.pixels)
        .collect()
}

/// A whole piece offline as 3-D bodies ([`perform_both`] without the projection).
pub fn perform_3d(
    notes: &[Note],
    beats: &[Beat],
    frame_count: usize,
    style: &Style,
    seed: u64,
) -> Vec<Pose3> {
    perform_both(notes, beats, frame_count, style, seed)
        .into_iter()
        .map(|p| p.body)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::{JOINT3_COUNT, PARENT3};
    use crate::input::metric::beats_constant;
    use crate::skeleton::joint;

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
                    67 + [0, 4, 7, 12, 7, 4, 13, 18][(i / 2 % 8) as usize],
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
        let a = perform_both(&notes, &beats, frames, &Style::default(), 7);
        let b = perform_both(&notes, &beats, frames, &Style::default(), 7);
        let c = perform(&notes, &beats, frames, &Style::default(), 8);
        assert_eq!(a, b, "same seed must be bit-identical");
        let differing = a.iter().zip(&c).filter(|(p, q)| p.pixels != **q).count();
        assert!(
            differing > frames * 9 / 10,
            "seeds 7 and 8 differ in only {differing} frames"
        );
        // Reset replays the same seed exactly, live path included.
        let all = crate::input::frames::frames_from_notes(&notes, &beats, frames);
        let mut live = ProceduralPerformer::new(Style::expressive(), 3);
        let first: Vec<Performed> = all.iter().map(|f| live.step_both(f, &[])).collect();
        live.reset();
        let again: Vec<Performed> = all.iter().map(|f| live.step_both(f, &[])).collect();
        assert_eq!(first, again);
    }

    #[test]
    fn bone_lengths_stay_fixed_over_a_piece() {
        let (notes, beats, frames) = little_piece(12.0);
        for (style, seed) in [
            (Style::default(), 1),
            (Style::expressive(), 2),
            (Style::calm(), 3),
        ] {
            let lengths = ProceduralPerformer::new(style, seed)
                .body_measures()
                .bone_lengths_m();
            let bodies = perform_3d(&notes, &beats, frames, &style, seed);
            for (f, body) in bodies.iter().enumerate() {
                assert!(body.is_finite());
                for j in 0..JOINT3_COUNT {
                    let l = body.bone_length_m(j);
                    assert!(
                        (l - lengths[j]).abs() < 1e-4,
                        "seed {seed} frame {f} {}: {l} m vs {} m",
                        crate::body::JOINT3_NAMES[j],
                        lengths[j]
                    );
                }
                assert_eq!(body.joints_m[joint3::PELVIS], bodies[0].joints_m[joint3::PELVIS]);
            }
            // And the body did move: its parts are not frozen.
            let moved = |j: usize| {
                bodies[60..]
                    .iter()
                    .map(|b| b.joint(j).distance(bodies[60].joint(j)))
                    .fold(0.0, f32::max)
            };
            for j in [joint3::NECK, joint3::NOSE, joint3::LEFT_SHOULDER, joint3::RIGHT_WRIST] {
                assert!(moved(j) > 0.01, "{}", crate::body::JOINT3_NAMES[j]);
            }
        }
        assert!(PARENT3[joint3::PELVIS].is_none());
    }

    #[test]
    fn the_2d_pose_is_the_projected_3d_body_and_on_the_canvas() {
        let (notes, beats, frames) = little_piece(10.0);
        let camera = Camera::paper();
        for style in [Style::calm(), Style::expressive()] {
            for performed in perform_both(&notes, &beats, frames, &style, 5) {
                let projected = camera.project_pose(&performed.body);
                for (a, b) in performed.pixels.joints.iter().zip(projected.joints) {
                    assert!(dist(*a, b) <= 0.5, "{a:?} vs {b:?}");
                    assert!((0.0..CANVAS_WIDTH_PX).contains(&a[0]));
                    assert!((0.0..CANVAS_HEIGHT_PX).contains(&a[1]));
                }
            }
        }
    }

    /// Holds one chord per hand for `hold_s`; the mean 3-D wrists and 2-D wrists over the last
    /// half second.
    fn held_wrists(left: &[u8], right: &[u8], hold_s: f64) -> ([Vec3; 2], [[f32; 2]; 2]) {
        let notes: Vec<Note> = left
            .iter()
            .chain(right)
            .map(|&p| note(0.2, 0.2 + hold_s, p, 80))
            .collect();
        let frames = ((0.2 + hold_s) * FPS) as usize;
        let style = Style {
            wrist_drift_m: 0.0,
            sway_rad: 0.0,
            head_drift_rad: 0.0,
            ..Style::calm()
        };
        let performed = perform_both(&notes, &[], frames, &style, 5);
        let tail = &performed[frames - 15..];
        let n = tail.len() as f32;
        let mean3 = |j: usize| tail.iter().map(|p| p.body.joint(j)).sum::<Vec3>() / n;
        let mean2 = |j: usize| {
            [
                tail.iter().map(|p| p.pixels.joints[j][0]).sum::<f32>() / n,
                tail.iter().map(|p| p.pixels.joints[j][1]).sum::<f32>() / n,
            ]
        };
        (
            [mean3(joint3::LEFT_WRIST), mean3(joint3::RIGHT_WRIST)],
            [mean2(joint::LEFT_WRIST), mean2(joint::RIGHT_WRIST)],
        )
    }

    #[test]
    fn wrists_go_over_their_keys() {
        let (low3, low2) = held_wrists(&[36], &[60], 2.0);
        let (high3, high2) = held_wrists(&[55], &[84], 2.0);
        // Over the keys in 3-D.
        for (w, pitch) in [(low3[0], 36), (low3[1], 60), (high3[0], 55), (high3[1], 84)] {
            assert!(
                (w.x - keyboard::key_centre_x_m(pitch)).abs() < 0.02,
                "{pitch}: wrist x {} vs key {}",
                w.x,
                keyboard::key_centre_x_m(pitch)
            );
        }
        // In the image, high notes lie to the left and higher.
        assert!(low2[0][0] > high2[0][0] + 40.0 && low2[1][0] > high2[1][0] + 40.0);
        assert!(low2[0][1] > high2[0][1] && low2[1][1] > high2[1][1]);
        assert!(low2[1][0] < low2[0][0], "the right hand is to the image left");
    }

    #[test]
    fn black_keys_take_the_wrist_toward_the_fall_board() {
        // F#-G#-A# against F-G-A: the same place along the keys, farther in.
        let (white, _) = held_wrists(&[41, 43, 45], &[65, 67, 69], 2.0);
        let (black, _) = held_wrists(&[42, 44, 46], &[66, 68, 70], 2.0);
        for h in 0..2 {
            assert!(
                black[h].z < white[h].z - 0.02,
                "hand {h}: black z {} vs white z {}",
                black[h].z,
                white[h].z
            );
            assert!((black[h].x - white[h].x).abs() < 0.03);
        }
    }

    /// Right-hand notes at one pitch and velocity every 0.5 s; the right wrist's height per
    /// frame, m.
    fn right_wrist_y(velocity: u8, lookahead: usize) -> Vec<f32> {
        let notes: Vec<Note> = (0..8)
            .map(|i| note(1.0 + 0.5 * i as f64, 1.2 + 0.5 * i as f64, 76, velocity))
            .collect();
        let hands = [Hand::Right; 8];
        let frames = handed_frames(&notes, &hands, &[], 150);
        let style = Style {
            wrist_drift_m: 0.0,
            ..Style::default()
        };
        let mut p = ProceduralPerformer::new(style, 2);
        (0..frames.len())
            .map(|f| {
                let end = (f + 1 + lookahead).min(frames.len());
                p.step_handed_both(&frames[f], &frames[f + 1..end]).body.joints_m
                    [joint3::RIGHT_WRIST][1]
            })
            .collect()
    }

    #[test]
    fn wrists_lift_before_known_onsets_and_strike_by_velocity() {
        let loud = right_wrist_y(120, PERFORM_LOOKAHEAD_FRAMES);
        let soft = right_wrist_y(30, PERFORM_LOOKAHEAD_FRAMES);
        let blind = right_wrist_y(120, 0);
        // Onsets at frames 30, 45, 60, ...: the frame before an onset against the lowest
        // point just after it (y up).
        let depth = |ys: &[f32], on: usize| {
            ys[on - 1] - ys[on + 1..on + 6].iter().cloned().fold(f32::MAX, f32::min)
        };
        let mut lift_seen = 0;
        for on in [75, 90, 105] {
            assert!(
                depth(&loud, on) > depth(&soft, on) + 0.003,
                "onset {on}: loud strikes deeper"
            );
            if loud[on - 1] > blind[on - 1] + 0.002 {
                lift_seen += 1;
            }
        }
        assert_eq!(lift_seen, 3, "with lookahead the wrist is higher before an onset");
    }

    /// Mean over frames 80..100 of a joint of the 3-D body, for twelve notes of one hand.
    fn mean_joint(pitch: u8, hand: Hand, j: usize) -> Vec3 {
        let notes: Vec<Note> = (0..12)
            .map(|i| note(0.5 + 0.25 * i as f64, 0.7 + 0.25 * i as f64, pitch, 80))
            .collect();
        let frames = handed_frames(&notes, &vec![hand; notes.len()], &[], 110);
        let mut p = ProceduralPerformer::new(Style::default(), 6);
        let bodies: Vec<Pose3> = (0..frames.len())
            .map(|f| {
                p.step_handed_both(&frames[f], &frames[f + 1..(f + 16).min(frames.len())])
                    .body
            })
            .collect();
        bodies[80..100].iter().map(|b| b.joint(j)).sum::<Vec3>() / 20.0
    }

    #[test]
    fn trunk_and_head_lean_toward_the_register_and_the_girdle_follows_the_reach() {
        let neck = |pitch, hand| mean_joint(pitch, hand, joint3::NECK);
        assert!(neck(96, Hand::Right).x > neck(64, Hand::Right).x + 0.02);
        assert!(neck(28, Hand::Left).x + 0.02 < neck(52, Hand::Left).x);
        // The chest twists: toward the treble the left shoulder comes forward (-z).
        let ls = |pitch| mean_joint(pitch, Hand::Right, joint3::LEFT_SHOULDER);
        assert!(ls(96).z < ls(64).z - 0.01);
        // Reaching far up, the right shoulder protracts toward the hand.
        let rs = |pitch| mean_joint(pitch, Hand::Right, joint3::RIGHT_SHOULDER);
        assert!(rs(100).z < rs(72).z - 0.01, "{} vs {}", rs(100).z, rs(72).z);
        // The head turns toward the hands: the nose moves farther than the neck.
        let nose = |pitch| mean_joint(pitch, Hand::Right, joint3::NOSE);
        assert!(nose(96).x - nose(64).x > neck(96, Hand::Right).x - neck(64, Hand::Right).x);
    }

    /// The nose's height below the neck per frame, m, with downbeats every 2 s.
    fn nose_drop(nod_chance: f32) -> Vec<f32> {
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
        let style = Style {
            nod_chance,
            nod_deg: 8.0,
            head_drift_rad: 0.0,
            sway_rad: 0.0,
            ..Style::default()
        };
        perform_3d(&notes, &beats, 600, &style, 8)
            .iter()
            .map(|b| b.joints_m[joint3::NECK][1] - b.joints_m[joint3::NOSE][1])
            .collect()
    }

    #[test]
    fn nods_come_after_downbeats_and_only_as_often_as_asked() {
        let always = nose_drop(1.0);
        let never = nose_drop(0.0);
        let (mut after, mut before) = (0.0, 0.0);
        for bar in 1..9 {
            let downbeat = 30 + bar * 60;
            after += always[downbeat + 6] - never[downbeat + 6];
            before += always[downbeat - 1] - never[downbeat - 1];
        }
        assert!(after > before + 8.0 * 0.01, "nose lower after downbeats: {after} vs {before}");
        // The default nods rarely: on few of the 9 downbeats.
        let poses = {
            let notes: Vec<Note> = (0..80)
                .map(|i| note(0.25 * i as f64, 0.25 * i as f64 + 0.2, 60, 64))
                .collect();
            let beats = beats_constant(120.0, "4/4".parse().unwrap(), 1.0, 20.0);
            let mut p = ProceduralPerformer::new(Style::default(), 8);
            let frames = crate::input::frames::frames_from_notes(&notes, &beats, 600);
            let mut nods = 0;
            for f in &frames {
                p.step(f, &[]);
                if p.nod_hold == NOD_HOLD_FRAMES {
                    nods += 1;
                }
            }
            nods
        };
        assert!(poses <= 4, "{poses} nods on 10 downbeats");
    }

    #[test]
    fn idle_hands_go_to_rest_and_come_back_before_the_next_note() {
        let notes = [
            note(0.5, 1.0, 45, 80),
            note(0.5, 1.0, 72, 80),
            note(6.0, 6.5, 72, 80),
        ];
        let frames = 7 * 30;
        let bodies = perform_3d(&notes, &[], frames, &Style::default(), 11);
        let performer = ProceduralPerformer::new(Style::default(), 11);
        let rest = [
            performer.rest_wrist_m(Hand::Left),
            performer.rest_wrist_m(Hand::Right),
        ];
        let wrist = |f: usize, j: usize| bodies[f].joint(j);
        assert!(wrist(28, joint3::RIGHT_WRIST).distance(rest[1]) > 0.1);
        for f in [110, 140, 155] {
            assert!(wrist(f, joint3::LEFT_WRIST).distance(rest[0]) < 0.03, "frame {f}");
            assert!(wrist(f, joint3::RIGHT_WRIST).distance(rest[1]) < 0.03, "frame {f}");
        }
        // The right hand is back over its key for the note at 6 s, the left stays at rest.
        let at_note = wrist(181, joint3::RIGHT_WRIST);
        assert!((at_note.x - keyboard::key_centre_x_m(72)).abs() < 0.04, "{at_note:?}");
        assert!(at_note.y > KEY_TOP_Y_M);
        assert!(wrist(181, joint3::LEFT_WRIST).distance(rest[0]) < 0.03);
    }

    #[test]
    fn live_steps_with_lookahead_match_the_offline_performance() {
        let (notes, beats, frames) = little_piece(12.0);
        let offline = perform_both(&notes, &beats, frames, &Style::default(), 21);
        let inputs = crate::input::frames::frames_from_notes(&notes, &beats, frames);
        let mut live = ProceduralPerformer::new(Style::default(), 21);
        for (f, input) in inputs.iter().enumerate() {
            let end = (f + 1 + PERFORM_LOOKAHEAD_FRAMES).min(frames);
            assert_eq!(
                live.step_both(input, &inputs[f + 1..end]),
                offline[f],
                "frame {f}"
            );
        }
    }

    #[test]
    fn steps_do_not_allocate() {
        use crate::test_support::{counting, random_piece};
        let frames = random_piece(300, 9);
        let handed: Vec<HandedFrame> = frames
            .iter()
            .map(|f| HandedFrame {
                frame: *f,
                left_keys: f.left_hand,
            })
            .collect();
        let mut p = ProceduralPerformer::new(Style::expressive(), 4);
        let mut sum = 0.0;
        let before = counting::count();
        for i in 0..frames.len() {
            let end = (i + 1 + MAX_LOOKAHEAD_FRAMES).min(frames.len());
            sum += p.step(&frames[i], &frames[i + 1..end]).joints[4][0];
            sum += p.step_handed_both(&handed[i], &handed[i + 1..end]).body.joints_m[6][0];
            if i == 150 {
                p.reset();
                p.set_style(Style::calm());
            }
        }
        assert_eq!(counting::count() - before, 0);
        assert!(sum.is_finite());
    }

    #[test]
    fn poses_are_finite_and_on_the_canvas_for_wild_input() {
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let mut frames = vec![FrameInput::default(); 900];
        for f in frames.iter_mut() {
            for _ in 0..rng.random_range(0..6) {
                let key = rng.random_range(0..=127u8);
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
            lean_side_rad_per_m: f32::NAN,
            nod_deg: 1e9,
            nod_chance: 1.0,
            agility: 100.0,
            damping: 0.0,
            wrist_drift_m: 1.0,
            ..Style::expressive()
        };
        for style in [Style::default(), Style::calm(), Style::expressive(), wild] {
            let mut p = ProceduralPerformer::new(style, 1);
            for (i, f) in frames.iter().enumerate() {
                let end = (i + 1 + 20).min(frames.len());
                let out = p.step_both(f, &frames[i + 1..end]);
                assert!(out.pixels.is_finite() && out.body.is_finite());
                for xy in out.pixels.joints {
                    assert!(
                        (0.0..CANVAS_WIDTH_PX).contains(&xy[0])
                            && (0.0..CANVAS_HEIGHT_PX).contains(&xy[1]),
                        "{xy:?}"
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

    #[test]
    fn styles_read_from_json_with_defaults_and_reject_unknown_names() {
        let style: Style = serde_json::from_str(r#"{"nod_deg": 2.5}"#).unwrap();
        assert_eq!(
            style,
            Style {
                nod_deg: 2.5,
                ..Style::default()
            }
        );
        let round: Style =
            serde_json::from_str(&serde_json::to_string(&Style::expressive()).unwrap()).unwrap();
        assert_eq!(round, Style::expressive());
        assert!(serde_json::from_str::<Style>(r#"{"nod_px": 2.5}"#).is_err());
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

    /// The neutral body (no motion, hands over their neutral pitches) through the paper's
    /// camera lands on the authors' mean pose: within 8 px per joint.
    #[test]
    fn the_neutral_body_projects_onto_the_authors_mean_pose() {
        let body = BodyMeasures::default();
        let placed = Trunk::default().place(&body);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let seat = Seat::new(&mut rng);
        let camera = Camera::paper();
        let mut pose = Pose3::default();
        pose.joints_m[joint3::NOSE] = placed.nose.to_array();
        pose.joints_m[joint3::NECK] = placed.neck.to_array();
        for h in 0..2 {
            let [s, e, w] = [
                [joint3::LEFT_SHOULDER, joint3::LEFT_ELBOW, joint3::LEFT_WRIST],
                [joint3::RIGHT_SHOULDER, joint3::RIGHT_ELBOW, joint3::RIGHT_WRIST],
            ][h];
            let x = keyboard::pitch_x_m(NEUTRAL_PITCH[h]);
            let target = Vec3::new(x, KEY_TOP_Y_M + WRIST_ABOVE_KEYS_M, WRIST_Z_M);
            let (elbow, wrist) = two_bone_ik(
                placed.shoulders[h],
                target,
                [body.upper_arm_m, body.forearm_m],
                Vec3::from_array(ELBOW_POLE[h]),
            );
            pose.joints_m[s] = placed.shoulders[h].to_array();
            pose.joints_m[e] = elbow.to_array();
            pose.joints_m[w] = wrist.to_array();
        }
        let px = camera.project_pose(&pose);
        for (j, (got, want)) in px.joints.iter().zip(REFERENCE_MEAN_POSE_PX).enumerate() {
            assert!(dist(*got, want) < 8.0, "joint {j}: {got:?} vs {want:?}");
        }
        assert!(seat.neutral_reach_m.iter().all(|&r| r > 0.3 && r < 0.55));
    }

    /// The authors' model outputs on their example pieces, from
    /// `reference/<piece>/pixels_eval.npy`: per-joint mean over frames 30..n-30, and standard
    /// deviation over frames from one second after the first onset (at least 30) to n-30
    /// (in song_wo_words' 9.4 s lead-in the authors' output is meaningless).
    struct PieceReference {
        /// File stem of the example MIDI file.
        name: &'static str,
        /// Mean per joint over frames 30..n-30, px.
        mean_px: [[f32; 2]; JOINT_COUNT],
        /// Standard deviation per joint without the lead-in silence, px.
        std_px: [[f32; 2]; JOINT_COUNT],
    }

    #[rustfmt::skip]
    const REFERENCE: [PieceReference; 4] = [
        PieceReference {
            name: "Bach_FrenchSuite_1",
            mean_px: [[320.5, 127.5], [386.5, 195.6], [326.8, 191.3], [298.5, 301.0], [241.5, 357.7], [445.2, 197.4], [449.0, 360.9], [330.5, 401.9]],
            std_px: [[18.1, 16.0], [11.7, 5.1], [10.8, 6.2], [10.3, 4.7], [16.7, 8.8], [13.0, 6.3], [17.8, 7.8], [22.6, 12.1]],
        },
        PieceReference {
            name: "Beethoven_No31_Op110_Ch1",
            mean_px: [[305.4, 129.4], [373.0, 193.3], [317.5, 193.6], [281.9, 297.5], [213.0, 345.8], [426.9, 191.3], [415.2, 353.0], [297.6, 386.3]],
            std_px: [[28.4, 16.5], [22.3, 6.8], [18.6, 6.4], [20.9, 7.1], [30.9, 15.4], [26.9, 10.0], [36.4, 12.9], [39.4, 19.1]],
        },
        PieceReference {
            name: "Mozart_K545_Ch2",
            mean_px: [[322.0, 123.2], [390.8, 194.0], [334.3, 187.9], [305.6, 301.6], [249.3, 356.5], [445.9, 197.3], [433.0, 362.6], [309.1, 389.4]],
            std_px: [[20.4, 15.3], [13.4, 4.6], [12.7, 5.9], [10.4, 4.3], [17.1, 7.9], [14.2, 5.9], [18.0, 7.9], [18.4, 10.8]],
        },
        PieceReference {
            name: "song_wo_words",
            mean_px: [[327.1, 144.3], [386.8, 199.0], [330.5, 196.0], [306.3, 301.5], [264.2, 356.8], [442.7, 199.7], [431.9, 355.5], [316.3, 382.5]],
            std_px: [[31.6, 16.5], [23.5, 6.4], [20.2, 6.1], [16.5, 4.2], [22.8, 11.0], [26.9, 10.7], [26.9, 14.2], [27.7, 19.7]],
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
    /// own, and every joint's spread within a factor of 2 of the reference, piece by piece.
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
        } in REFERENCE
        {
            let path = dir.join(format!("{name}.mid"));
            let performance =
                read_midi_file(&path, TrackSelection::All).unwrap_or_else(|e| panic!("{e}"));
            let beats = crate::input::metric::beats_from_tempo_map(&performance).unwrap_or_default();
            let frames = performance.frame_count();
            let poses = perform(&performance.notes, &beats, frames, &Style::default(), 0);
            let first_onset = frame_of(performance.notes[0].onset_s).max(0) as usize;
            let (mean, _) = pose_stats(&poses[30..frames - 30]);
            let (_, std) = pose_stats(&poses[(first_onset + 30).max(30)..frames - 30]);
            eprintln!("{name}: {frames} frames; joint: mean (ref) | std (ref) | spread ratio");
            for j in 0..JOINT_COUNT {
                let ratio = spread(std[j]) / spread(ref_std[j]);
                eprintln!(
                    "  {:>14} ({:5.1},{:5.1}) ({:5.1},{:5.1}) | ({:4.1},{:4.1}) ({:4.1},{:4.1}) | {ratio:.2}",
                    JOINT_NAMES[j], mean[j][0], mean[j][1], ref_mean[j][0], ref_mean[j][1],
                    std[j][0], std[j][1], ref_std[j][0], ref_std[j][1],
                );
                if !(0.5..=2.0).contains(&ratio) {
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
        for j in 0..JOINT_COUNT {
            let (m, r) = (mean_of_means[j], REFERENCE_MEAN_POSE_PX[j]);
            eprintln!(
                "  average {:>14} ({:5.1},{:5.1}) ({:5.1},{:5.1})",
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
}
