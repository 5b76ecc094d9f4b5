//! From a 3-D network's output to the body: the 3-D head ([`OutputSpace::Body3d`]) predicts the
//! eight skeleton joints freely, so its bones stretch and shrink from frame to frame; the fit
//! puts the joints back on the lift's body ([`LiftBody::rest`]) with every bone at its rest
//! length, so the avatar exports and the 3-D views get a rig with constant bones.
//!
//! Joint by joint, as the lift ([`super::lift`]) does it from rays:
//! - `pelvis`: fixed at the rest pelvis;
//! - `neck`: at the rest trunk length from the pelvis toward the predicted neck; `spine`
//!   between them as the lift bends it;
//! - `nose` and both shoulders from the neck, elbows from the shoulders, wrists from the
//!   elbows: each at its rest bone length along its predicted bone (predicted joint minus
//!   predicted parent), the rest direction where that bone is zero or not finite;
//! - hands: the rest hand bone turned by the minimal rotation that takes the rest forearm to
//!   the fitted one.
//!
//! The network's 3-D units ([`body_values`]): metres from [`BODY_ORIGIN_M`] divided by
//! [`BODY_SCALE_M`], so targets are of order 1 like the 2-D head's normalized coordinates.
//!
//! [`OutputSpace::Body3d`]: crate::network::model::OutputSpace::Body3d

use glam::{DQuat, DVec3};

use super::lift::{spine_between, LiftBody, PinholeCamera};
use super::{joint3, Pose3, JOINT3_COUNT, JOINT3_OF_2D, PARENT3};
use crate::skeleton::{Pose, JOINT_COUNT};

/// The origin of the network's 3-D units, in metres: the rest body's neck
/// ([`LiftBody::rest`]), so the 8 joints' targets are small numbers around 0.
pub const BODY_ORIGIN_M: [f32; 3] = [-0.0056, 1.0239, 0.4402];

/// Metres per unit of the network's 3-D output: 0.25 m, about a bone, so a wrist's reach over
/// the keyboard spans a few units. One fixed scale for every piece (the body is in metres
/// already; no per-piece normalization).
pub const BODY_SCALE_M: f32 = 0.25;

/// Values per frame of the 3-D head: 8 joints x (x, y, z).
pub const BODY_VALUES: usize = JOINT_COUNT * 3;

/// A body's 8 skeleton joints (2-D joint order) in the network's 3-D units: the 3-D head's
/// training target.
pub fn body_values(body: &Pose3) -> [f32; BODY_VALUES] {
    let mut out = [0.0; BODY_VALUES];
    for (xyz, &j3) in out.chunks_exact_mut(3).zip(JOINT3_OF_2D.iter()) {
        for ((v, p), o) in xyz.iter_mut().zip(body.joints_m[j3]).zip(BODY_ORIGIN_M) {
            *v = (p - o) / BODY_SCALE_M;
        }
    }
    out
}

/// The 8 joints in metres (2-D joint order) of one frame of 3-D output (at least
/// [`BODY_VALUES`] values; missing values read as 0).
pub fn joints_of_values(values: &[f32]) -> [[f32; 3]; JOINT_COUNT] {
    let mut joints = [[0.0; 3]; JOINT_COUNT];
    for (j, joint) in joints.iter_mut().enumerate() {
        for (c, v) in joint.iter_mut().enumerate() {
            let unit = values.get(3 * j + c).copied().unwrap_or(0.0);
            *v = unit * BODY_SCALE_M + BODY_ORIGIN_M[c];
        }
    }
    joints
}

/// The body of one frame of 3-D output ([`joints_of_values`] then [`fit_body`]).
pub fn fit_body_values(values: &[f32]) -> Pose3 {
    fit_body(&joints_of_values(values))
}

/// Unit vector of `v`, or of `fallback` when `v` is zero or not finite.
fn direction_or(v: DVec3, fallback: DVec3) -> DVec3 {
    v.try_normalize()
        .or_else(|| fallback.try_normalize())
        .unwrap_or(DVec3::Y)
}

/// The body with the rest bone lengths closest in direction to 8 predicted joints in metres
/// (2-D joint order, world frame): see the module doc. A body that already has the rest
/// bones comes back unchanged; non-finite input gives the rest directions, never NaN.
pub fn fit_body(joints_m: &[[f32; 3]; JOINT_COUNT]) -> Pose3 {
    let body = LiftBody::rest();
    let rest = |j: usize| DVec3::from_array(body.rest.joints_m[j].map(f64::from));
    // The predicted positions by body joint (only the 8 skeleton joints are read).
    let mut predicted = [DVec3::ZERO; JOINT3_COUNT];
    for (j2, &j3) in JOINT3_OF_2D.iter().enumerate() {
        predicted[j3] = DVec3::from_array(joints_m[j2].map(f64::from));
    }
    let mut out = [DVec3::ZERO; JOINT3_COUNT];
    out[joint3::PELVIS] = rest(joint3::PELVIS);
    let trunk = (rest(joint3::NECK) - rest(joint3::PELVIS)).length();
    let up = direction_or(
        predicted[joint3::NECK] - out[joint3::PELVIS],
        rest(joint3::NECK) - rest(joint3::PELVIS),
    );
    out[joint3::NECK] = out[joint3::PELVIS] + up * trunk;
    out[joint3::SPINE] = spine_between(&body, out[joint3::PELVIS], out[joint3::NECK]);
    // The other skeleton joints, parents first (the order of JOINT3_OF_2D).
    for &j in JOINT3_OF_2D.iter().filter(|&&j| j != joint3::NECK) {
        let Some(parent) = PARENT3[j] else { continue };
        let dir = direction_or(predicted[j] - predicted[parent], rest(j) - rest(parent));
        out[j] = out[parent] + dir * body.bone_length_m(j);
    }
    for (elbow, wrist, hand) in [
        (joint3::RIGHT_ELBOW, joint3::RIGHT_WRIST, joint3::RIGHT_HAND),
        (joint3::LEFT_ELBOW, joint3::LEFT_WRIST, joint3::LEFT_HAND),
    ] {
        let rest_fore = (rest(wrist) - rest(elbow)).normalize();
        let fore = direction_or(out[wrist] - out[elbow], rest_fore);
        let turn = DQuat::from_rotation_arc(rest_fore, fore);
        out[hand] = out[wrist] + turn * (rest(hand) - rest(wrist));
    }
    let mut fitted = Pose3::default();
    for (dst, p) in fitted.joints_m.iter_mut().zip(out) {
        *dst = p.as_vec3().to_array();
    }
    fitted
}

/// The 2-D skeleton of a fitted body in pixels of the authors' image plane
/// ([`PinholeCamera::authors`]); the rest body's projection if a joint were behind the camera
/// (a fitted body is within a bone of the rest pose, about a metre in front of it).
pub fn project_body(body: &Pose3) -> Pose {
    let camera = PinholeCamera::authors();
    camera
        .project_pose(body)
        .or_else(|| camera.project_pose(&LiftBody::rest().rest))
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::metric::beats_constant;
    use crate::input::midi::Note;
    use crate::synthesis::procedural::{perform_bodies, Style};

    fn joint(body: &Pose3, j: usize) -> DVec3 {
        DVec3::from_array(body.joints_m[j].map(f64::from))
    }

    fn skeleton_joints(body: &Pose3) -> [[f32; 3]; JOINT_COUNT] {
        JOINT3_OF_2D.map(|j3| body.joints_m[j3])
    }

    fn assert_rest_bones(body: &Pose3) {
        let rest = LiftBody::rest();
        for (j, parent) in PARENT3.iter().enumerate() {
            let Some(parent) = *parent else { continue };
            let length = (joint(body, j) - joint(body, parent)).length();
            assert!(
                (length - rest.bone_length_m(j)).abs() < 1e-5,
                "joint {j}: {length} m vs {} m",
                rest.bone_length_m(j)
            );
        }
    }

    #[test]
    fn the_origin_is_the_rest_neck() {
        assert_eq!(
            BODY_ORIGIN_M,
            LiftBody::rest().rest.joints_m[joint3::NECK],
            "BODY_ORIGIN_M must follow LiftBody::rest"
        );
        let values = body_values(&LiftBody::rest().rest);
        assert!(values[3..6].iter().all(|v| v.abs() < 1e-6), "{values:?}");
        let back = joints_of_values(&values);
        for (a, b) in back.iter().zip(skeleton_joints(&LiftBody::rest().rest)) {
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn fitting_keeps_bone_lengths_whatever_the_prediction() {
        let rest = skeleton_joints(&LiftBody::rest().rest);
        let mut s = 7u64;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        for _ in 0..200 {
            let mut joints = rest;
            for xyz in joints.iter_mut() {
                for v in xyz.iter_mut() {
                    *v += 0.3 * next();
                }
            }
            let body = fit_body(&joints);
            assert_rest_bones(&body);
            assert_eq!(
                body.joints_m[joint3::PELVIS],
                LiftBody::rest().rest.joints_m[joint3::PELVIS]
            );
        }
        // Degenerate input: every joint at one point, or not finite, gives the rest directions.
        for bad in [[[0.0; 3]; JOINT_COUNT], [[f32::NAN; 3]; JOINT_COUNT]] {
            let body = fit_body(&bad);
            assert!(body.joints_m.iter().flatten().all(|v| v.is_finite()));
            assert_rest_bones(&body);
        }
        let rest_fit = fit_body(&[[f32::INFINITY; 3]; JOINT_COUNT]);
        for (a, b) in rest_fit.joints_m.iter().zip(LiftBody::rest().rest.joints_m) {
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() < 1e-5, "{a:?} vs {b:?}");
            }
        }
    }

    /// The procedural performer's bodies are lifts, so they have the rest bones already: the
    /// fit of their 8 joints gives them back, all 12 joints.
    #[test]
    fn a_body_with_the_rest_bones_comes_back_unchanged() {
        let notes: Vec<Note> = (0..40)
            .map(|i| Note {
                onset_s: i as f64 * 0.2,
                offset_s: i as f64 * 0.2 + 0.3,
                pitch: (36 + (i * 7) % 50) as u8,
                velocity: 60 + (i % 5) as u8 * 10,
                channel: 0,
                track: 0,
            })
            .collect();
        let beats = beats_constant(120.0, "4/4".parse().unwrap(), 0.0, 9.0);
        for (_, body) in perform_bodies(&notes, &beats, 240, &Style::expressive(), 2) {
            assert_rest_bones(&body);
            let fitted = fit_body(&skeleton_joints(&body));
            for (j, (a, b)) in fitted.joints_m.iter().zip(body.joints_m).enumerate() {
                for (x, y) in a.iter().zip(b) {
                    assert!((x - y).abs() < 1e-5, "joint {j}: {a:?} vs {b:?}");
                }
            }
            // Through the network's units and back.
            let again = fit_body_values(&body_values(&body));
            assert!(again
                .joints_m
                .iter()
                .flatten()
                .zip(body.joints_m.iter().flatten())
                .all(|(x, y)| (x - y).abs() < 1e-5));
        }
    }

    #[test]
    fn the_projection_of_the_rest_body_is_the_lifts() {
        let rest = LiftBody::rest().rest;
        assert_eq!(
            project_body(&rest),
            PinholeCamera::authors().project_pose(&rest).unwrap()
        );
    }
}
