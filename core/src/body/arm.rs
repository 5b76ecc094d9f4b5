//! The seated body's arms by inverse kinematics in 3-D: the wrist on the ray of its pixel at
//! the depth the hand is playing at, the elbow from two-bone IK with the body's fixed upper
//! arm and forearm, bending out to the side as a seated pianist's elbows do.
//!
//! This is how the procedural performer puts a hand on the 3-D keyboard
//! ([`crate::body::keyboard`]) while its 2-D skeleton stays the body's projection: a point
//! anywhere on the wrist's ray projects to the same pixel, so the depth (toward the
//! fall-board for black keys, back toward the body at rest) is free in 3-D.

use glam::{DQuat, DVec3};

use super::lift::{LiftBody, PinholeCamera};
use super::{joint3, Pose3};

/// One arm's joints in the body: shoulder, elbow, wrist, hand.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ArmJoints {
    /// The shoulder (already placed).
    pub shoulder: usize,
    /// The elbow IK places.
    pub elbow: usize,
    /// The wrist IK places.
    pub wrist: usize,
    /// The hand's end, turned with the forearm.
    pub hand: usize,
}

/// The right arm's joints.
pub const RIGHT_ARM: ArmJoints = ArmJoints {
    shoulder: joint3::RIGHT_SHOULDER,
    elbow: joint3::RIGHT_ELBOW,
    wrist: joint3::RIGHT_WRIST,
    hand: joint3::RIGHT_HAND,
};

/// The left arm's joints.
pub const LEFT_ARM: ArmJoints = ArmJoints {
    shoulder: joint3::LEFT_SHOULDER,
    elbow: joint3::LEFT_ELBOW,
    wrist: joint3::LEFT_WRIST,
    hand: joint3::LEFT_HAND,
};

/// Share of the arm's full reach IK keeps the wrist within, so the elbow never locks
/// straight (a locked elbow has no bend direction and flips).
const MAX_REACH_SHARE: f64 = 0.995;

/// Where an arm's wrist went.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WristPlacement {
    /// On its ray at the asked depth.
    AtDepth,
    /// On its ray, nearer or farther than asked, because the asked depth was out of reach.
    OnRay,
    /// Off its ray: the ray passes beyond the arm's reach, so the projection misses the pixel.
    OffRay,
}

/// Places `arm`'s elbow, wrist and hand in `pose` (whose shoulder is already placed): the
/// wrist where the ray through `wrist_px` crosses the plane `z = depth_z_m`, within the arm's
/// reach along the ray if that crossing is not, the elbow by two-bone IK with `body`'s bone
/// lengths bent toward the rest pose's elbow side turned by `swivel_rad` about the line from
/// the shoulder to the wrist (right-handed about that direction; 0 keeps the rest pose's
/// side), the hand's rest bone turned like the forearm.
pub fn place_arm(
    camera: &PinholeCamera,
    body: &LiftBody,
    arm: ArmJoints,
    wrist_px: [f64; 2],
    depth_z_m: f64,
    swivel_rad: f64,
    pose: &mut Pose3,
) -> WristPlacement {
    let get = |p: &Pose3, j: usize| DVec3::from_array(p.joints_m[j].map(f64::from));
    let rest = |j: usize| DVec3::from_array(body.rest.joints_m[j].map(f64::from));
    let shoulder = get(pose, arm.shoulder);
    let upper = body.bone_length_m(arm.elbow);
    let fore = body.bone_length_m(arm.wrist);
    let reach = (upper + fore) * MAX_REACH_SHARE;
    let closest = (upper - fore).abs() * 1.01 + 1e-4;

    let origin = camera.position_m;
    let ray = camera.ray(wrist_px);
    let at_depth = (ray.z.abs() > 1e-9)
        .then(|| (depth_z_m - origin.z) / ray.z)
        .filter(|t| t.is_finite() && *t > 0.0)
        .map(|t| origin + t * ray);
    // Without a crossing in front of the camera, the ray's point nearest the rest wrist.
    let asked =
        at_depth.unwrap_or_else(|| origin + (rest(arm.wrist) - origin).dot(ray).max(0.0) * ray);
    let distance = asked.distance(shoulder);
    let (wrist, placement) = if at_depth.is_some() && (closest..=reach).contains(&distance) {
        (asked, WristPlacement::AtDepth)
    } else {
        // The point of the ray at the nearest allowed distance from the shoulder, on the
        // side of the asked point.
        let length = distance.clamp(closest, reach);
        match point_on_ray_at(origin, ray, shoulder, length, asked) {
            Some(w) => (w, WristPlacement::OnRay),
            None => {
                let towards = (asked - shoulder).normalize_or(DVec3::NEG_Y);
                (shoulder + towards * length, WristPlacement::OffRay)
            }
        }
    };

    // The elbow on the circle of points at `upper` from the shoulder and `fore` from the
    // wrist, on the side of the rest pose's elbow.
    let axis_vec = wrist - shoulder;
    let d = axis_vec.length().max(1e-9);
    let axis = axis_vec / d;
    let along = (upper * upper - fore * fore + d * d) / (2.0 * d);
    let radius = (upper * upper - along * along).max(0.0).sqrt();
    let rest_axis = (rest(arm.wrist) - rest(arm.shoulder)).normalize();
    let rest_bend = rest(arm.elbow) - rest(arm.shoulder);
    let pole = rest_bend - rest_bend.dot(rest_axis) * rest_axis;
    let bend = (pole - pole.dot(axis) * axis)
        .try_normalize()
        .or_else(|| (DVec3::X - DVec3::X.dot(axis) * axis).try_normalize())
        .unwrap_or(DVec3::Z);
    let bend = DQuat::from_axis_angle(axis, swivel_rad) * bend;
    let elbow = shoulder + along * axis + radius * bend;

    let rest_fore = rest(arm.wrist) - rest(arm.elbow);
    let turn = DQuat::from_rotation_arc(rest_fore.normalize(), (wrist - elbow).normalize());
    let hand = wrist + turn * (rest(arm.hand) - rest(arm.wrist));
    for (j, p) in [(arm.elbow, elbow), (arm.wrist, wrist), (arm.hand, hand)] {
        pose.joints_m[j] = p.as_vec3().to_array();
    }
    placement
}

/// The point of the ray `origin + t dir` (t > 0, `dir` unit) at `length` from `centre`
/// nearer to `prior`, `None` when the ray never comes that close.
fn point_on_ray_at(
    origin: DVec3,
    dir: DVec3,
    centre: DVec3,
    length: f64,
    prior: DVec3,
) -> Option<DVec3> {
    let oc = origin - centre;
    let b = dir.dot(oc);
    let disc = b * b - (oc.length_squared() - length * length);
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    [-b - s, -b + s]
        .into_iter()
        .filter(|t| *t > 0.0)
        .map(|t| origin + t * dir)
        .min_by(|p, q| p.distance(prior).total_cmp(&q.distance(prior)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(p: [f32; 3]) -> DVec3 {
        DVec3::from_array(p.map(f64::from))
    }

    #[test]
    fn the_wrist_lands_on_its_pixel_at_the_depth_with_the_bones_kept() {
        let camera = PinholeCamera::authors();
        let body = LiftBody::rest();
        for (arm, target) in [
            (RIGHT_ARM, DVec3::new(0.25, 0.80, 0.06)),
            (LEFT_ARM, DVec3::new(-0.30, 0.76, 0.10)),
            (RIGHT_ARM, DVec3::new(0.0, 0.78, 0.03)),
        ] {
            let mut pose = body.rest;
            let px = camera.project(target).expect("in front of the camera");
            let placed = place_arm(&camera, &body, arm, px, target.z, 0.0, &mut pose);
            assert_eq!(placed, WristPlacement::AtDepth);
            assert!(v(pose.joints_m[arm.wrist]).distance(target) < 1e-5);
            for j in [arm.elbow, arm.wrist, arm.hand] {
                let parent = crate::body::PARENT3[j].expect("a parent");
                let length = v(pose.joints_m[j]).distance(v(pose.joints_m[parent]));
                assert!((length - body.bone_length_m(j)).abs() < 1e-5, "joint {j}");
            }
            // The elbow bends to the side the rest pose's elbow does.
            let bend = |p: &Pose3| {
                let (s, e, w) = (
                    v(p.joints_m[arm.shoulder]),
                    v(p.joints_m[arm.elbow]),
                    v(p.joints_m[arm.wrist]),
                );
                let axis = (w - s).normalize();
                (e - s) - (e - s).dot(axis) * axis
            };
            assert!(bend(&pose).dot(bend(&body.rest)) > 0.0);
        }
    }

    #[test]
    fn a_depth_out_of_reach_slides_along_the_ray() {
        let camera = PinholeCamera::authors();
        let body = LiftBody::rest();
        let mut pose = body.rest;
        // A pixel over the keys, asked behind the player and behind the camera.
        let px = camera
            .project(DVec3::new(0.2, 0.8, 0.05))
            .expect("in front");
        for depth_m in [0.9, -1.5] {
            let placed = place_arm(&camera, &body, RIGHT_ARM, px, depth_m, 0.0, &mut pose);
            assert_eq!(placed, WristPlacement::OnRay, "{depth_m}");
            let back = camera
                .project(v(pose.joints_m[RIGHT_ARM.wrist]))
                .expect("in front");
            assert!((back[0] - px[0]).abs() < 1e-3 && (back[1] - px[1]).abs() < 1e-3);
        }
        // A pixel no arm can reach from this shoulder: the wrist leaves the ray, bones kept.
        let placed = place_arm(&camera, &body, RIGHT_ARM, [5.0, 5.0], 0.0, 0.0, &mut pose);
        assert_eq!(placed, WristPlacement::OffRay);
        let fore = v(pose.joints_m[RIGHT_ARM.wrist]).distance(v(pose.joints_m[RIGHT_ARM.elbow]));
        assert!((fore - body.bone_length_m(RIGHT_ARM.wrist)).abs() < 1e-5);
        assert!(pose.joints_m.iter().flatten().all(|c| c.is_finite()));
    }
}
