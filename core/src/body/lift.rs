//! Lifting a 2-D skeleton to the 3-D body: every 2-D generator (the authors' model, the
//! trained networks, anything that writes pixels) can then export a rig.
//!
//! # The method
//!
//! The 2-D skeleton is a view of the body through a camera, so each 2-D joint says that the
//! 3-D joint lies on one ray from the camera. The body's bone lengths are fixed
//! ([`LiftBody`]), so walking down the hierarchy from the fixed pelvis, each joint is the
//! point of its ray at its bone length from its (already placed) parent: a quadratic with two
//! roots, the nearer and the farther of the two points at that distance. The lift takes
//! the root nearer to where the joint would be if the bone kept its rest direction (parent
//! plus the rest bone vector), which puts elbows out and wrists in front of the body over the
//! keys, as the rest pose has them, and does not flip between frames while the ray is not
//! tangent. When the ray passes farther from the parent than the bone is long (the 2-D bone is
//! longer than the 3-D one can look), the joint goes at its bone length toward the ray's
//! nearest point: the bone keeps its length and the projection is off by the difference,
//! which [`LiftReport`] measures.
//!
//! Joint by joint, in the body's order:
//! - `pelvis`: fixed, where the rest pose has it (the root on the bench);
//! - `neck`: on its ray at the fixed pelvis-to-neck distance, so the trunk leans but keeps its
//!   length; `spine`: between them at its two fixed lengths, bent as at rest;
//! - `nose`, both shoulders: on their rays at their bone lengths from the neck;
//! - elbows from the shoulders, wrists from the elbows, the same way;
//! - hands (which the 2-D skeleton lacks): the rest hand bone turned by the minimal rotation
//!   that takes the rest forearm to the current one.
//!
//! # The camera
//!
//! [`PinholeCamera::authors`] is a pinhole at the player's left front, fitted together with
//! [`LiftBody::rest`] (a maximum a posteriori fit: reprojection at 3 px against a prior of 4 cm
//! around a seated pianist's joints, left and right bones equal) so that the rest pose projects
//! onto the mean pose of the authors' model (`crate::synthesis::procedural::REFERENCE_MEAN_POSE_PX`),
//! within 1 px per joint. Its image is the authors' 720x480 image plane, so the lift reads
//! pixels in the authors' image plane.

use glam::{DQuat, DVec3, EulerRot};

use super::{joint3, Pose3, JOINT3_COUNT, JOINT3_OF_2D, PARENT3};
use crate::skeleton::{Pose, JOINT_COUNT};

/// A pinhole camera: it looks along its own `-z`, `x` to the image's right and `y` up; image
/// rows grow downward.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeCamera {
    /// The camera's centre in the world frame, in metres.
    pub position_m: DVec3,
    /// The camera-to-world rotation.
    pub orientation: DQuat,
    /// Focal length in pixels.
    pub focal_px: f64,
    /// The principal point (image centre) in pixels, `[x, y]`.
    pub principal_px: [f64; 2],
}

impl PinholeCamera {
    /// The camera of the authors' videos, as the lift models it (see the module doc): 0.89 m
    /// to the player's left, 0.24 m in front of the keyboard's front edge, 1.34 m high.
    pub fn authors() -> Self {
        PinholeCamera {
            position_m: DVec3::new(-0.8877, 1.3417, -0.2382),
            // Yaw (about y), pitch (about x), roll (about z), in that order.
            orientation: DQuat::from_euler(EulerRot::YXZ, 4.1222, -0.3449, -0.2709),
            focal_px: 553.66,
            principal_px: [360.0, 240.0],
        }
    }

    /// Where [`PinholeCamera::orbiting`] is at the player's right front (the second camera of
    /// the 3-D views): radians.
    pub const RIGHT_FRONT_YAW_RAD: f64 = -0.683_709_3;

    /// A camera on a circle round the seated player, 0.6 m above and 1.74 m across the floor
    /// from the chest, looking at it with the authors' lens: `yaw_rad` 0 is at the player's
    /// right (toward the treble), growing toward the player's back. The editor's turnable
    /// 3-D view drags it round.
    pub fn orbiting(yaw_rad: f64) -> Self {
        const TARGET_M: DVec3 = DVec3::new(0.0, 0.9, 0.25);
        const RADIUS_M: f64 = 1.7415;
        const RISE_M: f64 = 0.6;
        let offset = DVec3::new(RADIUS_M * yaw_rad.cos(), RISE_M, RADIUS_M * yaw_rad.sin());
        Self::looking_at(TARGET_M + offset, TARGET_M, 553.66, [360.0, 240.0])
    }

    /// A camera at `position_m` looking at `target_m`, image up toward the world's `y`.
    pub fn looking_at(
        position_m: DVec3,
        target_m: DVec3,
        focal_px: f64,
        principal_px: [f64; 2],
    ) -> Self {
        // The camera's axes in the world: it looks along its -z, x to the image's right.
        let forward = (target_m - position_m).normalize();
        let right = forward.cross(DVec3::Y).normalize();
        let back = -forward;
        let up = back.cross(right);
        PinholeCamera {
            position_m,
            orientation: DQuat::from_mat3(&glam::DMat3::from_cols(right, up, back)).normalize(),
            focal_px,
            principal_px,
        }
    }

    /// The pixel where world point `p` appears, `None` behind the camera.
    pub fn project(&self, p: DVec3) -> Option<[f64; 2]> {
        let c = self.orientation.inverse() * (p - self.position_m);
        (c.z < 0.0).then(|| {
            [
                self.principal_px[0] + self.focal_px * c.x / -c.z,
                self.principal_px[1] - self.focal_px * c.y / -c.z,
            ]
        })
    }

    /// The pixel where a body joint at `p_m` (metres) appears, `None` behind the camera.
    pub fn project_point_m(&self, p_m: [f32; 3]) -> Option<[f32; 2]> {
        self.project(DVec3::from_array(p_m.map(f64::from)))
            .map(|xy| xy.map(|v| v as f32))
    }

    /// The 2-D skeleton of `body`: its eight 2-D joints' pixels, `None` if one is behind the
    /// camera.
    pub fn project_pose(&self, body: &Pose3) -> Option<Pose> {
        let mut pose = Pose::default();
        for (out, &j3) in pose.joints.iter_mut().zip(JOINT3_OF_2D.iter()) {
            let p = DVec3::from_array(body.joints_m[j3].map(f64::from));
            *out = self.project(p)?.map(|v| v as f32);
        }
        Some(pose)
    }

    /// The unit direction, in the world frame, of the ray through pixel `px`.
    pub fn ray(&self, px: [f64; 2]) -> DVec3 {
        let c = DVec3::new(
            (px[0] - self.principal_px[0]) / self.focal_px,
            -(px[1] - self.principal_px[1]) / self.focal_px,
            -1.0,
        );
        (self.orientation * c).normalize()
    }
}

/// The body the lift builds: its rest pose, whose bone lengths every lifted pose keeps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LiftBody {
    /// The rest pose in metres; the pelvis stays here.
    pub rest: Pose3,
}

impl LiftBody {
    /// The seated pianist fitted with [`PinholeCamera::authors`]: neck to shoulder 0.18 m,
    /// pelvis to neck 0.476 m, then lengthened along the camera's rays (so the rest pose still
    /// projects onto the authors' mean pose) to an adult's neck to nose 0.25 m, upper arm
    /// 0.32 m and forearm 0.26 m; hands 0.08 m; the pelvis 0.55 m above the floor and 0.48 m
    /// behind the keys' front edge.
    ///
    /// The lengths are what lets 2-D motion be reached: a 2-D bone longer than its 3-D bone
    /// can look is a joint the lift cannot put on its pixel. Over the 81 MIDI files of the
    /// shared ASAP data, the first fit (0.20, 0.288 and 0.229 m) missed 9.0 % of the embedded
    /// model's joints and 9.9 % of the procedural performer's 2-D rig (mean reprojection 0.46
    /// and 0.76 px); these lengths miss 0.01 % and 1.3 % (0.000 and 0.064 px), and 2.7 % of
    /// the authors' model's on its four example pieces (0.19 px).
    pub fn rest() -> Self {
        LiftBody {
            rest: Pose3 {
                joints_m: [
                    [0.0, 0.55, 0.48],
                    [0.0, 0.79, 0.47],
                    [-0.0056, 1.0239, 0.4402],
                    [-0.0747, 1.2066, 0.2842],
                    [0.1729, 1.0283, 0.4208],
                    [0.3123, 0.7550, 0.3297],
                    [0.1881, 0.7700, 0.1017],
                    [0.1501, 0.7547, 0.0329],
                    [-0.1842, 1.0375, 0.4265],
                    [-0.1545, 0.7297, 0.3442],
                    [-0.1212, 0.8034, 0.0971],
                    [-0.1090, 0.8079, 0.0180],
                ],
            },
        }
    }

    fn rest_m(&self, j: usize) -> DVec3 {
        DVec3::from_array(self.rest.joints_m[j].map(f64::from))
    }

    /// The rest length of the bone from joint `j`'s parent to `j`, in metres.
    pub fn bone_length_m(&self, j: usize) -> f64 {
        PARENT3[j].map_or(0.0, |p| (self.rest_m(j) - self.rest_m(p)).length())
    }
}

/// How well a lift kept to its 2-D input.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LiftReport {
    /// The largest distance between an input joint and its lifted joint's projection, pixels.
    pub max_reprojection_px: f64,
    /// The mean of those distances over every joint of every frame, pixels.
    pub mean_reprojection_px: f64,
    /// Joints (of all frames) whose ray passed beyond their bone's reach.
    pub out_of_reach: usize,
}

/// The point on the ray `origin + t * dir` (t > 0) at `length` from `centre` nearer to
/// `prior`; when none is, the point at `length` from `centre` toward the ray. Returns the point
/// and whether the ray was within reach.
fn on_ray_at(origin: DVec3, dir: DVec3, centre: DVec3, length: f64, prior: DVec3) -> (DVec3, bool) {
    // |origin + t dir - centre|^2 = length^2, dir unit: t^2 + 2 b t + c = 0.
    let oc = origin - centre;
    let b = dir.dot(oc);
    let c = oc.length_squared() - length * length;
    let disc = b * b - c;
    if disc >= 0.0 {
        let s = disc.sqrt();
        let candidates = [-b - s, -b + s];
        let best = candidates
            .into_iter()
            .filter(|t| *t > 0.0)
            .map(|t| origin + t * dir)
            .min_by(|p, q| p.distance(prior).total_cmp(&q.distance(prior)));
        if let Some(p) = best {
            return (p, true);
        }
    }
    let nearest = origin + (-b).max(0.0) * dir;
    let towards = (nearest - centre).normalize_or((prior - centre).normalize_or(DVec3::Y));
    (centre + towards * length, false)
}

/// Lifts one pose in pixels of `camera`'s image to the body, counting into `report`.
pub fn lift_pose(
    camera: &PinholeCamera,
    body: &LiftBody,
    pose_px: &Pose,
    report: &mut LiftReport,
) -> Pose3 {
    let mut out = [DVec3::ZERO; JOINT3_COUNT];
    let ray = |b: usize| {
        let j2 = JOINT3_OF_2D
            .iter()
            .position(|&x| x == b)
            .expect("a 2-D joint");
        let [x, y] = pose_px.joints[j2];
        camera.ray([f64::from(x), f64::from(y)])
    };
    let o = camera.position_m;
    let mut place = |out: &mut [DVec3; JOINT3_COUNT], j: usize, from: usize, length: f64| {
        let prior = out[from] + (body.rest_m(j) - body.rest_m(from)).normalize() * length;
        let (p, reached) = on_ray_at(o, ray(j), out[from], length, prior);
        report.out_of_reach += usize::from(!reached);
        out[j] = p;
    };

    out[joint3::PELVIS] = body.rest_m(joint3::PELVIS);
    let trunk = (body.rest_m(joint3::NECK) - body.rest_m(joint3::PELVIS)).length();
    place(&mut out, joint3::NECK, joint3::PELVIS, trunk);
    out[joint3::SPINE] = spine_between(body, out[joint3::PELVIS], out[joint3::NECK]);
    // The other 2-D joints, parents first (the order of JOINT3_OF_2D).
    for &j in JOINT3_OF_2D.iter().filter(|&&j| j != joint3::NECK) {
        let parent = PARENT3[j].expect("not the root");
        place(&mut out, j, parent, body.bone_length_m(j));
    }
    for (elbow, wrist, hand) in [
        (joint3::RIGHT_ELBOW, joint3::RIGHT_WRIST, joint3::RIGHT_HAND),
        (joint3::LEFT_ELBOW, joint3::LEFT_WRIST, joint3::LEFT_HAND),
    ] {
        let rest_fore = body.rest_m(wrist) - body.rest_m(elbow);
        let turn =
            DQuat::from_rotation_arc(rest_fore.normalize(), (out[wrist] - out[elbow]).normalize());
        out[hand] = out[wrist] + turn * (body.rest_m(hand) - body.rest_m(wrist));
    }

    let mut lifted = Pose3::default();
    for (dst, p) in lifted.joints_m.iter_mut().zip(out) {
        *dst = p.as_vec3().to_array();
    }
    lifted
}

/// The spine at its two rest lengths from the pelvis and the neck, bent to the side the rest
/// pose bends it (in the plane of the trunk and the rest bend).
pub(crate) fn spine_between(body: &LiftBody, pelvis: DVec3, neck: DVec3) -> DVec3 {
    let a = body.bone_length_m(joint3::SPINE);
    let b = body.bone_length_m(joint3::NECK);
    let d = neck - pelvis;
    let len = d.length().max(1e-9);
    let u = d / len;
    let along = ((a * a - b * b + len * len) / (2.0 * len)).clamp(-a, a);
    let across = (a * a - along * along).max(0.0).sqrt();
    let rest_u = (body.rest_m(joint3::NECK) - body.rest_m(joint3::PELVIS)).normalize();
    let rest_bend = body.rest_m(joint3::SPINE) - body.rest_m(joint3::PELVIS);
    let bend = rest_bend - rest_bend.dot(rest_u) * rest_u;
    let w = (bend - bend.dot(u) * u).normalize_or(DVec3::ZERO);
    pelvis + along * u + across * w
}

/// Lifts a whole sequence of poses in pixels of the authors' image plane, with the authors'
/// camera and the fitted body; the report says how far the lifted body's projection is from
/// the input.
pub fn lift_sequence(poses_px: &[Pose]) -> (Vec<Pose3>, LiftReport) {
    let camera = PinholeCamera::authors();
    let body = LiftBody::rest();
    let mut report = LiftReport::default();
    let mut sum_px = 0.0;
    let mut count = 0usize;
    let lifted = poses_px
        .iter()
        .map(|pose| {
            let p3 = lift_pose(&camera, &body, pose, &mut report);
            for (j2, &j3) in JOINT3_OF_2D.iter().enumerate().take(JOINT_COUNT) {
                let [x, y, z] = p3.joints_m[j3].map(f64::from);
                if let Some(px) = camera.project(DVec3::new(x, y, z)) {
                    let [u, v] = pose.joints[j2].map(f64::from);
                    let e = ((px[0] - u).powi(2) + (px[1] - v).powi(2)).sqrt();
                    report.max_reprojection_px = report.max_reprojection_px.max(e);
                    sum_px += e;
                    count += 1;
                }
            }
            p3
        })
        .collect();
    report.mean_reprojection_px = if count > 0 {
        sum_px / count as f64
    } else {
        0.0
    };
    (lifted, report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthesis::procedural::REFERENCE_MEAN_POSE_PX;

    fn project_pose(camera: &PinholeCamera, pose: &Pose3) -> Pose {
        camera.project_pose(pose).expect("in front of the camera")
    }

    #[test]
    fn the_rest_pose_projects_onto_the_authors_mean_pose() {
        let projected = project_pose(&PinholeCamera::authors(), &LiftBody::rest().rest);
        for (got, want) in projected.joints.iter().zip(REFERENCE_MEAN_POSE_PX) {
            let e = ((got[0] - want[0]).powi(2) + (got[1] - want[1]).powi(2)).sqrt();
            assert!(e < 1.0, "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn a_camera_looking_at_a_point_sees_it_at_the_image_centre() {
        let target = DVec3::new(0.1, 0.9, 0.3);
        let camera =
            PinholeCamera::looking_at(DVec3::new(1.2, 1.5, -0.8), target, 500.0, [360.0, 240.0]);
        let [x, y] = camera.project(target).expect("in front");
        assert!((x - 360.0).abs() < 1e-9 && (y - 240.0).abs() < 1e-9);
        // World up is image up: a point above the target is higher in the image (smaller y).
        let [_, above] = camera.project(target + DVec3::Y * 0.1).expect("in front");
        assert!(above < 240.0);
    }

    #[test]
    fn rays_go_through_their_pixels() {
        let camera = PinholeCamera::authors();
        for px in [[0.0, 0.0], [360.0, 240.0], [700.0, 50.0]] {
            let p = camera.position_m + 2.0 * camera.ray(px);
            let back = camera.project(p).expect("in front");
            assert!((back[0] - px[0]).abs() < 1e-9 && (back[1] - px[1]).abs() < 1e-9);
        }
    }

    /// A moving body with the lift body's bone lengths (arms swinging over the keys, the trunk
    /// leaning), projected, lifts back to itself: lengths hold, the projection is the input's.
    #[test]
    fn lifting_a_projected_body_recovers_it_and_keeps_bone_lengths() {
        let camera = PinholeCamera::authors();
        let body = LiftBody::rest();
        let rest = body.rest;
        let mut poses_px = Vec::new();
        let mut truth = Vec::new();
        for f in 0..120 {
            let t = f as f64 / 30.0;
            let mut p = [DVec3::ZERO; JOINT3_COUNT];
            let r = |j: usize| DVec3::from_array(rest.joints_m[j].map(f64::from));
            p[0] = r(0);
            let lean = DQuat::from_rotation_x(-0.1 * (0.9 * t).sin())
                * DQuat::from_rotation_z(0.05 * (0.5 * t).sin());
            for (j, parent) in PARENT3.iter().enumerate().skip(1) {
                let parent = parent.expect("non-root");
                let swing = match j {
                    joint3::RIGHT_ELBOW | joint3::LEFT_ELBOW => {
                        DQuat::from_rotation_y(0.15 * (1.3 * t + j as f64).sin())
                    }
                    joint3::RIGHT_WRIST | joint3::LEFT_WRIST => {
                        DQuat::from_rotation_y(0.25 * (1.7 * t + j as f64).sin())
                    }
                    _ => DQuat::IDENTITY,
                };
                p[j] = p[parent] + lean * swing * (r(j) - r(parent));
            }
            let mut pose = Pose3::default();
            for (d, q) in pose.joints_m.iter_mut().zip(p) {
                *d = q.as_vec3().to_array();
            }
            poses_px.push(project_pose(&camera, &pose));
            truth.push(pose);
        }
        let (lifted, report) = lift_sequence(&poses_px);
        assert_eq!(report.out_of_reach, 0);
        assert!(report.max_reprojection_px < 0.01, "{report:?}");
        let mut worst_m = [0.0f64; JOINT3_COUNT];
        for (got, want) in lifted.iter().zip(&truth) {
            for (j, parent) in PARENT3.iter().enumerate().skip(1) {
                let g = |pose: &Pose3, k: usize| DVec3::from_array(pose.joints_m[k].map(f64::from));
                let parent = parent.expect("non-root");
                let length = (g(got, j) - g(got, parent)).length();
                assert!((length - body.bone_length_m(j)).abs() < 1e-5, "joint {j}");
                worst_m[j] = worst_m[j].max((g(got, j) - g(want, j)).length());
            }
        }
        eprintln!("worst error per joint, m: {worst_m:?}");
        // The joints the 2-D skeleton sees pick the root nearer their rest direction, which
        // is the true one here.
        for &j in &JOINT3_OF_2D {
            assert!(worst_m[j] < 1e-3, "joint {j}: worst error {} m", worst_m[j]);
        }
    }

    #[test]
    fn a_bone_too_long_in_the_image_keeps_its_3d_length() {
        let camera = PinholeCamera::authors();
        let body = LiftBody::rest();
        let mut pose = project_pose(&camera, &body.rest);
        pose.joints[crate::skeleton::joint::LEFT_WRIST][1] += 150.0;
        let mut report = LiftReport::default();
        let lifted = lift_pose(&camera, &body, &pose, &mut report);
        assert!(report.out_of_reach >= 1);
        let g = |k: usize| DVec3::from_array(lifted.joints_m[k].map(f64::from));
        let fore = (g(joint3::LEFT_WRIST) - g(joint3::LEFT_ELBOW)).length();
        assert!((fore - body.bone_length_m(joint3::LEFT_WRIST)).abs() < 1e-5);
    }
}
