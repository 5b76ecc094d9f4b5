//! The body as an animation rig: a joint hierarchy with rest offsets and, per frame, one local
//! rotation per joint (plus the root's position) that reproduce the 3-D joints by forward
//! kinematics. BVH ([`crate::io::bvh`]) and glTF ([`crate::io::gltf`]) write this rig.
//!
//! # Hierarchy
//!
//! The rig's joints are the body's joints ([`JOINT3_NAMES`]) plus one helper per side,
//! `right_clavicle` and `left_clavicle`, sitting at the neck with the shoulder as their child.
//! A rotation turns every child of a joint together, so a joint with several children can
//! only reproduce them all when their layout is rigid; the neck's children (the nose and the
//! two shoulders) are not (the shoulders shrug and reach while the head nods). The clavicles
//! give each shoulder its own rotation, like a character rig's collar bones, and every joint of
//! the rig then reproduces its child exactly as long as the bone lengths are those of the rest
//! pose.
//!
//! The leaves (`nose`, `right_hand`, `left_hand`) have no child; their rotation is the
//! identity, and the formats give them an end a little beyond them along their bone.
//!
//! # Rotations
//!
//! The rest pose is one [`Pose3`] (the first frame, or the body's rest) with every global
//! rotation the identity, so a joint's rest offset is its rest bone vector in the world frame.
//! In each frame, with `G` a joint's global rotation (its parent's global rotation times its
//! local one):
//!
//! - a joint with one child (spine excepted) turns by the *minimal rotation* that takes the
//!   child's rest offset to the child's current direction, in its parent's frame; the twist
//!   about the bone is therefore the parent's, which is what an animator expects of a limb;
//! - the spine and the neck are solved from *two directions*: the bone to their child (the
//!   neck, the nose) exactly, and the shoulder line (left to right shoulder) for the twist, so a
//!   trunk that turns toward the treble turns the spine and not only the shoulders;
//! - the pelvis, the fixed root on the bench, takes the minimal rotation to the spine from the
//!   world frame, so the hips do not turn with the shoulders.

use glam::{DMat3, DQuat, DVec3};

use super::{joint3, Pose3, JOINT3_COUNT, JOINT3_NAMES};

/// Number of joints of the rig: the body's joints and the two clavicle helpers.
pub const RIG_JOINT_COUNT: usize = JOINT3_COUNT + 2;

/// How a rig joint's rotation is found from the joints' positions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Aim {
    /// The minimal rotation taking the rest offset of rig joint `child` to its direction.
    Child(usize),
    /// Rig joint `child` exactly, the shoulder line for the twist.
    ChildAndShoulderLine(usize),
    /// The minimal rotation from the world frame (not the parent's) to rig joint `child`.
    ChildFromWorld(usize),
    /// A leaf: the identity.
    Leaf,
}

/// One joint of the rig.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RigJoint {
    /// Name written to the files: a body joint's name, or a clavicle helper's.
    pub name: &'static str,
    /// Parent rig joint, `None` for the root.
    pub parent: Option<usize>,
    /// The body joint ([`JOINT3_NAMES`] index) where this joint sits.
    pub body_joint: usize,
    /// How its rotation is solved.
    aim: Aim,
}

const fn rj(name: &'static str, parent: Option<usize>, body_joint: usize, aim: Aim) -> RigJoint {
    RigJoint {
        name,
        parent,
        body_joint,
        aim,
    }
}

/// The rig's joints, parents before children.
pub const RIG_JOINTS: [RigJoint; RIG_JOINT_COUNT] = [
    rj(
        JOINT3_NAMES[joint3::PELVIS],
        None,
        joint3::PELVIS,
        Aim::ChildFromWorld(1),
    ),
    rj(
        JOINT3_NAMES[joint3::SPINE],
        Some(0),
        joint3::SPINE,
        Aim::ChildAndShoulderLine(2),
    ),
    rj(
        JOINT3_NAMES[joint3::NECK],
        Some(1),
        joint3::NECK,
        Aim::ChildAndShoulderLine(3),
    ),
    rj(JOINT3_NAMES[joint3::NOSE], Some(2), joint3::NOSE, Aim::Leaf),
    rj("right_clavicle", Some(2), joint3::NECK, Aim::Child(5)),
    rj(
        JOINT3_NAMES[joint3::RIGHT_SHOULDER],
        Some(4),
        joint3::RIGHT_SHOULDER,
        Aim::Child(6),
    ),
    rj(
        JOINT3_NAMES[joint3::RIGHT_ELBOW],
        Some(5),
        joint3::RIGHT_ELBOW,
        Aim::Child(7),
    ),
    rj(
        JOINT3_NAMES[joint3::RIGHT_WRIST],
        Some(6),
        joint3::RIGHT_WRIST,
        Aim::Child(8),
    ),
    rj(
        JOINT3_NAMES[joint3::RIGHT_HAND],
        Some(7),
        joint3::RIGHT_HAND,
        Aim::Leaf,
    ),
    rj("left_clavicle", Some(2), joint3::NECK, Aim::Child(10)),
    rj(
        JOINT3_NAMES[joint3::LEFT_SHOULDER],
        Some(9),
        joint3::LEFT_SHOULDER,
        Aim::Child(11),
    ),
    rj(
        JOINT3_NAMES[joint3::LEFT_ELBOW],
        Some(10),
        joint3::LEFT_ELBOW,
        Aim::Child(12),
    ),
    rj(
        JOINT3_NAMES[joint3::LEFT_WRIST],
        Some(11),
        joint3::LEFT_WRIST,
        Aim::Child(13),
    ),
    rj(
        JOINT3_NAMES[joint3::LEFT_HAND],
        Some(12),
        joint3::LEFT_HAND,
        Aim::Leaf,
    ),
];

/// The rig joint of each body joint (the one sitting there that is not a clavicle helper).
pub fn rig_joint_of_body(body_joint: usize) -> usize {
    RIG_JOINTS
        .iter()
        .position(|j| j.body_joint == body_joint && !j.name.ends_with("_clavicle"))
        .expect("every body joint is in the rig")
}

/// Length of a leaf's end (the BVH End Site, the bone tail a viewer draws), in metres.
pub const LEAF_END_LENGTH_M: f64 = 0.05;

/// The rig in its rest pose: offsets of every joint from its parent.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    /// The root's rest position in the world frame, in metres.
    pub root_rest_m: DVec3,
    /// Each joint's offset from its parent in the parent's frame, in metres (the root's is
    /// zero: its position is animated).
    pub offsets_m: [DVec3; RIG_JOINT_COUNT],
    /// The shoulder line (left to right shoulder) at rest, for the spine's and neck's twist.
    rest_shoulder_line: DVec3,
}

/// One frame of the rig: the root's position and every joint's local rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigFrame {
    /// The root's position in the world frame, in metres.
    pub root_m: DVec3,
    /// Each joint's rotation relative to its parent, in [`RIG_JOINTS`] order.
    pub local: [DQuat; RIG_JOINT_COUNT],
}

fn position(pose: &Pose3, body_joint: usize) -> DVec3 {
    let [x, y, z] = pose.joints_m[body_joint];
    DVec3::new(f64::from(x), f64::from(y), f64::from(z))
}

fn shoulder_line(pose: &Pose3) -> DVec3 {
    position(pose, joint3::RIGHT_SHOULDER) - position(pose, joint3::LEFT_SHOULDER)
}

/// An orthonormal frame whose first axis is `primary` and whose second lies in the plane of
/// `primary` and `secondary`; `None` when they are (nearly) parallel.
fn frame(primary: DVec3, secondary: DVec3) -> Option<DMat3> {
    let e1 = primary.try_normalize()?;
    let e2 = (secondary - secondary.dot(e1) * e1).try_normalize()?;
    Some(DMat3::from_cols(e1, e2, e1.cross(e2)))
}

/// The minimal rotation taking direction `from` to direction `to` (identity for a zero one).
fn arc(from: DVec3, to: DVec3) -> DQuat {
    match (from.try_normalize(), to.try_normalize()) {
        (Some(a), Some(b)) => DQuat::from_rotation_arc(a, b),
        _ => DQuat::IDENTITY,
    }
}

impl Rig {
    /// The rig whose rest pose is `rest`: offsets are its bone vectors.
    pub fn from_rest(rest: &Pose3) -> Self {
        let mut offsets_m = [DVec3::ZERO; RIG_JOINT_COUNT];
        for (j, joint) in RIG_JOINTS.iter().enumerate() {
            if let Some(parent) = joint.parent {
                offsets_m[j] = position(rest, joint.body_joint)
                    - position(rest, RIG_JOINTS[parent].body_joint);
            }
        }
        Rig {
            root_rest_m: position(rest, joint3::PELVIS),
            offsets_m,
            rest_shoulder_line: shoulder_line(rest),
        }
    }

    /// The first child of each joint, `None` for a leaf.
    pub fn first_child(joint: usize) -> Option<usize> {
        (joint + 1..RIG_JOINT_COUNT).find(|&c| RIG_JOINTS[c].parent == Some(joint))
    }

    /// Where a leaf's end lies relative to it, in its frame: [`LEAF_END_LENGTH_M`] along its
    /// own bone (from its parent).
    pub fn leaf_end_m(&self, joint: usize) -> DVec3 {
        self.offsets_m[joint].normalize_or(DVec3::Y) * LEAF_END_LENGTH_M
    }

    /// The root position and local rotations that reproduce `pose`.
    pub fn solve(&self, pose: &Pose3) -> RigFrame {
        let mut global = [DQuat::IDENTITY; RIG_JOINT_COUNT];
        let mut local = [DQuat::IDENTITY; RIG_JOINT_COUNT];
        let line = shoulder_line(pose);
        for (j, joint) in RIG_JOINTS.iter().enumerate() {
            let parent_global = joint.parent.map_or(DQuat::IDENTITY, |p| global[p]);
            let here = position(pose, joint.body_joint);
            let to = |child: usize| position(pose, RIG_JOINTS[child].body_joint) - here;
            local[j] = match joint.aim {
                Aim::Leaf => DQuat::IDENTITY,
                Aim::Child(c) => arc(self.offsets_m[c], parent_global.inverse() * to(c)),
                Aim::ChildFromWorld(c) => parent_global.inverse() * arc(self.offsets_m[c], to(c)),
                Aim::ChildAndShoulderLine(c) => {
                    match (
                        frame(self.offsets_m[c], self.rest_shoulder_line),
                        frame(to(c), line),
                    ) {
                        (Some(rest), Some(now)) => {
                            let g = DQuat::from_mat3(&(now * rest.transpose())).normalize();
                            parent_global.inverse() * g
                        }
                        _ => arc(self.offsets_m[c], parent_global.inverse() * to(c)),
                    }
                }
            };
            global[j] = (parent_global * local[j]).normalize();
        }
        RigFrame {
            root_m: position(pose, joint3::PELVIS),
            local,
        }
    }

    /// Forward kinematics: every rig joint's world position for `frame`.
    pub fn forward(&self, frame: &RigFrame) -> [DVec3; RIG_JOINT_COUNT] {
        let mut global = [DQuat::IDENTITY; RIG_JOINT_COUNT];
        let mut out = [DVec3::ZERO; RIG_JOINT_COUNT];
        for (j, joint) in RIG_JOINTS.iter().enumerate() {
            match joint.parent {
                None => {
                    out[j] = frame.root_m;
                    global[j] = frame.local[j];
                }
                Some(p) => {
                    out[j] = out[p] + global[p] * self.offsets_m[j];
                    global[j] = global[p] * frame.local[j];
                }
            }
        }
        out
    }
}

/// The largest distance between a pose's joints and the rig's forward kinematics of it, in
/// metres: zero up to rounding when the pose keeps the rest pose's bone lengths.
pub fn fk_error_m(rig: &Rig, pose: &Pose3) -> f64 {
    let fk = rig.forward(&rig.solve(pose));
    RIG_JOINTS
        .iter()
        .zip(fk)
        .map(|(joint, p)| (p - position(pose, joint.body_joint)).length())
        .fold(0.0, f64::max)
}

/// Test bodies shared by the rig's and the formats' tests.
#[cfg(test)]
pub(crate) mod test_bodies {
    use super::*;
    use crate::body::PARENT3;

    /// A seated rest pose in metres (pelvis on a 0.5 m bench, 0.45 m from the keys, the lumbar
    /// spine upright above it).
    pub fn rest() -> Pose3 {
        Pose3 {
            joints_m: [
                [0.0, 0.50, 0.45],
                [0.0, 0.75, 0.45],
                [0.0, 1.00, 0.40],
                [0.0, 1.20, 0.32],
                [0.19, 0.98, 0.40],
                [0.24, 0.72, 0.33],
                [0.20, 0.78, 0.08],
                [0.19, 0.77, 0.00],
                [-0.19, 0.98, 0.40],
                [-0.24, 0.72, 0.33],
                [-0.20, 0.78, 0.08],
                [-0.19, 0.77, 0.00],
            ],
        }
    }

    /// A moving body with the rest pose's bone lengths: every bone turns on its own by
    /// smooth, different rotations (so the neck's children move relative to each other), and
    /// the pelvis slides a little.
    pub fn moving(frames: usize) -> Vec<Pose3> {
        let rest = rest();
        (0..frames)
            .map(|f| {
                let t = f as f64 / 30.0;
                let mut pose = Pose3::default();
                let pelvis = DVec3::from_array(rest.joints_m[0].map(f64::from))
                    + DVec3::new(0.02 * (1.3 * t).sin(), 0.0, 0.01 * (0.7 * t).cos());
                pose.joints_m[0] = pelvis.as_vec3().to_array();
                for (j, parent) in PARENT3.iter().enumerate().skip(1) {
                    let p = parent.expect("non-root");
                    let bone = DVec3::from_array(rest.joints_m[j].map(f64::from))
                        - DVec3::from_array(rest.joints_m[p].map(f64::from));
                    let k = j as f64;
                    let axis = DVec3::new((k * 1.7).sin(), (k * 0.9).cos(), 0.5 + 0.3 * k.sin())
                        .normalize();
                    let angle = 0.6 * (t * (0.8 + 0.13 * k) + k).sin();
                    let turned = DQuat::from_axis_angle(axis, angle) * bone;
                    let parent = DVec3::from_array(pose.joints_m[p].map(f64::from));
                    pose.joints_m[j] = (parent + turned).as_vec3().to_array();
                }
                pose
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::test_bodies::{moving, rest};
    use super::*;

    #[test]
    fn every_body_joint_has_a_rig_joint_and_parents_come_first() {
        for b in 0..JOINT3_COUNT {
            assert_eq!(RIG_JOINTS[rig_joint_of_body(b)].name, JOINT3_NAMES[b]);
        }
        for (j, joint) in RIG_JOINTS.iter().enumerate() {
            if let Some(p) = joint.parent {
                assert!(p < j);
            }
        }
    }

    #[test]
    fn forward_kinematics_reproduces_a_moving_body() {
        let rig = Rig::from_rest(&rest());
        let worst = moving(300)
            .iter()
            .map(|pose| fk_error_m(&rig, pose))
            .fold(0.0, f64::max);
        // f32 positions: rounding only.
        assert!(worst < 1e-5, "worst FK error {worst} m");
    }

    #[test]
    fn the_rest_pose_has_identity_rotations_and_a_twist_turns_the_spine() {
        let rig = Rig::from_rest(&rest());
        let frame = rig.solve(&rest());
        for q in frame.local {
            assert!(q.angle_between(DQuat::IDENTITY) < 1e-6);
        }
        // Turn the whole upper body about the vertical through the pelvis: the spine takes the
        // twist (from the shoulder line), the arms' locals stay the identity.
        let turn = DQuat::from_rotation_y(0.4);
        let mut pose = rest();
        let pelvis = DVec3::from_array(pose.joints_m[0].map(f64::from));
        for joint in pose.joints_m.iter_mut().skip(1) {
            let p = DVec3::from_array(joint.map(f64::from));
            *joint = (pelvis + turn * (p - pelvis)).as_vec3().to_array();
        }
        let frame = rig.solve(&pose);
        assert!(frame.local[1].angle_between(turn) < 1e-5);
        for (j, local) in frame.local.iter().enumerate().skip(2) {
            assert!(local.angle_between(DQuat::IDENTITY) < 1e-5, "{j}");
        }
    }
}
