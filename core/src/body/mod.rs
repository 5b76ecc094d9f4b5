//! The seated 3-D pianist: joints in metres on a bench before an 88-key keyboard.
//!
//! This is the shared contract of the 3-D work: the procedural performer moves this body, its
//! projection through the paper's camera is the 2-D skeleton of [`crate::skeleton`], and the
//! avatar exports (BVH, glTF) write its hierarchy.
//!
//! World frame (right-handed, metres, the frame glTF uses): `x` along the keyboard toward the
//! treble (the player's right), `y` up, `z` from the keyboard toward the player (the player
//! faces `-z`). The origin is on the floor under middle C's front edge.
//!
//! - [`keyboard`]: the 88 keys where a real piano has them;
//! - [`camera`]: the paper's camera, whose image is the authors' image plane;
//! - [`ik`]: two-bone arms;
//! - [`BodyMeasures`]: the fixed bone lengths and the neutral seated pose.

pub mod camera;
pub mod ik;
pub mod keyboard;

use glam::Vec3;

/// Number of joints of the 3-D body.
pub const JOINT3_COUNT: usize = 12;

/// Joint names of the 3-D body, as written to BVH, glTF and the 3-D motion formats. The eight
/// joints that the 2-D skeleton shares keep its names ([`crate::skeleton::JOINT_NAMES`]).
pub const JOINT3_NAMES: [&str; JOINT3_COUNT] = [
    "pelvis",
    "spine",
    "neck",
    "nose",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "right_hand",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "left_hand",
];

/// Joint indices of the 3-D body, so code reads `joint3::RIGHT_WRIST` rather than `6`.
pub mod joint3 {
    /// The root: the middle of the hips, on the bench.
    pub const PELVIS: usize = 0;
    /// The top of the lumbar spine (the chest's base), where the trunk leans and twists.
    pub const SPINE: usize = 1;
    /// The base of the neck, between the shoulders (OpenPose's neck).
    pub const NECK: usize = 2;
    /// The head's end at the nose (OpenPose's nose).
    pub const NOSE: usize = 3;
    /// Right shoulder.
    pub const RIGHT_SHOULDER: usize = 4;
    /// Right elbow.
    pub const RIGHT_ELBOW: usize = 5;
    /// Right wrist.
    pub const RIGHT_WRIST: usize = 6;
    /// The right hand's end (knuckles), over the keys.
    pub const RIGHT_HAND: usize = 7;
    /// Left shoulder.
    pub const LEFT_SHOULDER: usize = 8;
    /// Left elbow.
    pub const LEFT_ELBOW: usize = 9;
    /// Left wrist.
    pub const LEFT_WRIST: usize = 10;
    /// The left hand's end (knuckles), over the keys.
    pub const LEFT_HAND: usize = 11;
}

/// Parent of each joint of the 3-D body (`None` for the root), in joint order: every parent
/// comes before its children, so a pass in index order visits parents first.
pub const PARENT3: [Option<usize>; JOINT3_COUNT] = [
    None,                           // pelvis
    Some(joint3::PELVIS),           // spine
    Some(joint3::SPINE),            // neck
    Some(joint3::NECK),             // nose
    Some(joint3::NECK),             // right_shoulder
    Some(joint3::RIGHT_SHOULDER),   // right_elbow
    Some(joint3::RIGHT_ELBOW),      // right_wrist
    Some(joint3::RIGHT_WRIST),      // right_hand
    Some(joint3::NECK),             // left_shoulder
    Some(joint3::LEFT_SHOULDER),    // left_elbow
    Some(joint3::LEFT_ELBOW),       // left_wrist
    Some(joint3::LEFT_WRIST),       // left_hand
];

/// The 3-D joint of each 2-D skeleton joint (OpenPose order), for projection and comparison.
pub const JOINT3_OF_2D: [usize; crate::skeleton::JOINT_COUNT] = [
    joint3::NOSE,
    joint3::NECK,
    joint3::RIGHT_SHOULDER,
    joint3::RIGHT_ELBOW,
    joint3::RIGHT_WRIST,
    joint3::LEFT_SHOULDER,
    joint3::LEFT_ELBOW,
    joint3::LEFT_WRIST,
];

/// One 3-D pose: every joint's position in the world frame, in metres.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose3 {
    /// Joint positions `[x, y, z]` in metres, in [`JOINT3_NAMES`] order.
    pub joints_m: [[f32; 3]; JOINT3_COUNT],
}

impl Pose3 {
    /// Position of a joint, m.
    pub fn joint(&self, j: usize) -> Vec3 {
        Vec3::from_array(self.joints_m[j])
    }

    /// Length of the bone from joint `j`'s parent to `j`, m (0 for the root).
    pub fn bone_length_m(&self, j: usize) -> f32 {
        PARENT3[j].map_or(0.0, |p| self.joint(j).distance(self.joint(p)))
    }

    /// True when every coordinate is finite.
    pub fn is_finite(&self) -> bool {
        self.joints_m.iter().flatten().all(|v| v.is_finite())
    }
}

/// The body's fixed measures: each bone as its offset from its parent in the neutral seated
/// pose (upright trunk, head level, shoulders relaxed), m. Motion rotates these offsets and
/// never stretches them, so bone lengths stay constant; arms are placed by IK with
/// [`BodyMeasures::upper_arm_m`] and [`BodyMeasures::forearm_m`].
///
/// The defaults are an adult of average size, with the trunk, shoulder and head measures
/// fitted together with the paper's camera (`tools/fit_camera.py`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyMeasures {
    /// Where the pelvis (the fixed root) sits on the bench, m.
    pub pelvis_m: Vec3,
    /// Pelvis to spine (lumbar), m.
    pub lumbar_m: Vec3,
    /// Spine to neck (thorax), m.
    pub thorax_m: Vec3,
    /// Neck to nose (neck and head), m.
    pub head_m: Vec3,
    /// Neck to the right shoulder, m; the left one is its mirror image in `x`.
    pub right_shoulder_m: Vec3,
    /// Shoulder to elbow, m.
    pub upper_arm_m: f32,
    /// Elbow to wrist, m.
    pub forearm_m: f32,
    /// Wrist to knuckles, m.
    pub hand_m: f32,
}

impl Default for BodyMeasures {
    fn default() -> Self {
        BodyMeasures {
            pelvis_m: Vec3::new(0.0315, 0.58, 0.42),
            lumbar_m: Vec3::new(0.0, 0.20, -0.02),
            thorax_m: Vec3::new(0.0, 0.2657, -0.0654),
            head_m: Vec3::new(0.0, 0.1632, -0.1391),
            right_shoulder_m: Vec3::new(0.1544, -0.0069, 0.0),
            upper_arm_m: 0.29,
            forearm_m: 0.26,
            hand_m: 0.09,
        }
    }
}

impl BodyMeasures {
    /// The same body scaled by `k` about the pelvis (a smaller or larger player on the same
    /// bench).
    pub fn scaled(&self, k: f32) -> Self {
        BodyMeasures {
            pelvis_m: self.pelvis_m,
            lumbar_m: self.lumbar_m * k,
            thorax_m: self.thorax_m * k,
            head_m: self.head_m * k,
            right_shoulder_m: self.right_shoulder_m * k,
            upper_arm_m: self.upper_arm_m * k,
            forearm_m: self.forearm_m * k,
            hand_m: self.hand_m * k,
        }
    }

    /// The length of every bone (from its parent to the joint, 0 for the root), m.
    pub fn bone_lengths_m(&self) -> [f32; JOINT3_COUNT] {
        let mut lengths = [0.0; JOINT3_COUNT];
        lengths[joint3::SPINE] = self.lumbar_m.length();
        lengths[joint3::NECK] = self.thorax_m.length();
        lengths[joint3::NOSE] = self.head_m.length();
        for (s, e, w, h) in [
            (joint3::RIGHT_SHOULDER, joint3::RIGHT_ELBOW, joint3::RIGHT_WRIST, joint3::RIGHT_HAND),
            (joint3::LEFT_SHOULDER, joint3::LEFT_ELBOW, joint3::LEFT_WRIST, joint3::LEFT_HAND),
        ] {
            lengths[s] = self.right_shoulder_m.length();
            lengths[e] = self.upper_arm_m;
            lengths[w] = self.forearm_m;
            lengths[h] = self.hand_m;
        }
        lengths
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parents_come_before_children_and_the_2d_joints_keep_their_names() {
        for (child, parent) in PARENT3.iter().enumerate() {
            match parent {
                None => assert_eq!(child, joint3::PELVIS),
                Some(parent) => assert!(*parent < child, "joint {child}"),
            }
        }
        for (j2, &j3) in JOINT3_OF_2D.iter().enumerate() {
            assert_eq!(crate::skeleton::JOINT_NAMES[j2], JOINT3_NAMES[j3]);
        }
    }
}
