//! The seated 3-D pianist: joints in metres on a bench before an 88-key keyboard.
//!
//! This is the shared contract of the 3-D work: the procedural performer moves this body, its
//! projection through the paper's camera is the 2-D skeleton of [`crate::skeleton`], and the
//! avatar exports (BVH, glTF) write its hierarchy.
//!
//! World frame (right-handed, metres, the frame glTF uses): `x` along the keyboard toward the
//! treble (the player's right), `y` up, `z` from the keyboard toward the player (the player
//! faces `-z`). The origin is on the floor under middle C's front edge.

pub mod arm;
pub mod fit;
pub mod keyboard;
pub mod lift;
pub mod rig;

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
    None,                         // pelvis
    Some(joint3::PELVIS),         // spine
    Some(joint3::SPINE),          // neck
    Some(joint3::NECK),           // nose
    Some(joint3::NECK),           // right_shoulder
    Some(joint3::RIGHT_SHOULDER), // right_elbow
    Some(joint3::RIGHT_ELBOW),    // right_wrist
    Some(joint3::RIGHT_WRIST),    // right_hand
    Some(joint3::NECK),           // left_shoulder
    Some(joint3::LEFT_SHOULDER),  // left_elbow
    Some(joint3::LEFT_ELBOW),     // left_wrist
    Some(joint3::LEFT_WRIST),     // left_hand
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
