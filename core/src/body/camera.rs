//! The paper's camera: a pinhole at the player's left front whose 720x480 image is the
//! authors' image plane, so projecting the 3-D body gives 2-D skeletons in the same pixels
//! as the authors' model ([`crate::skeleton::ImagePlane::default`]).
//!
//! Its pose and focal length were fitted together with the body's neutral measures
//! (`tools/fit_camera.py`) so that the neutral seated body projects onto the authors' mean
//! pose (`procedural::REFERENCE_MEAN_POSE_PX`) within 7 px per joint.

use glam::Vec3;

use super::{Pose3, JOINT3_OF_2D};
use crate::skeleton::{Pose, JOINT_COUNT};

/// Where the paper's camera is, m (world frame): left of the bass end of the player, in front
/// of the keys, above head height.
pub const PAPER_CAMERA_POSITION_M: [f32; 3] = [-0.606_26, 1.333_82, -0.408_29];

/// Turn of the paper camera's view from `+z` toward `+x`, rad (about 44 degrees: it looks back
/// at the player across the keyboard from the bass side).
pub const PAPER_CAMERA_YAW_RAD: f32 = 0.766_79;

/// Tilt of the paper camera's view, rad (negative: looking down, about 22 degrees).
pub const PAPER_CAMERA_PITCH_RAD: f32 = -0.376_64;

/// Roll of the paper camera about its view axis, rad.
pub const PAPER_CAMERA_ROLL_RAD: f32 = -0.156_25;

/// Focal length of the paper camera, px.
pub const PAPER_CAMERA_FOCAL_PX: f32 = 476.596;

/// Image size of the paper camera `[width, height]`, px.
pub const PAPER_IMAGE_SIZE_PX: [f32; 2] = [720.0, 480.0];

/// A pinhole camera: world points in metres to image pixels (x right, y down).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Centre of projection, m.
    pub position_m: Vec3,
    /// Unit view direction.
    pub forward: Vec3,
    /// Unit image-right direction.
    pub right: Vec3,
    /// Unit image-up direction.
    pub up: Vec3,
    /// Focal length, px.
    pub focal_px: f32,
    /// Principal point (where `forward` lands), px.
    pub principal_px: [f32; 2],
}

impl Camera {
    /// A camera at `position_m` looking along the direction of `yaw_rad` (from `+z` toward
    /// `+x`) and `pitch_rad` (up positive), rolled by `roll_rad`, with the principal point at
    /// the image centre.
    pub fn from_angles(
        position_m: Vec3,
        [yaw_rad, pitch_rad, roll_rad]: [f32; 3],
        focal_px: f32,
        image_size_px: [f32; 2],
    ) -> Self {
        let forward = Vec3::new(
            pitch_rad.cos() * yaw_rad.sin(),
            pitch_rad.sin(),
            pitch_rad.cos() * yaw_rad.cos(),
        );
        let right = forward.cross(Vec3::Y).normalize();
        let up = right.cross(forward);
        let (sin, cos) = roll_rad.sin_cos();
        Camera {
            position_m,
            forward,
            right: right * cos + up * sin,
            up: up * cos - right * sin,
            focal_px,
            principal_px: [0.5 * image_size_px[0], 0.5 * image_size_px[1]],
        }
    }

    /// The paper's camera (the constants above).
    pub fn paper() -> Self {
        Self::from_angles(
            Vec3::from_array(PAPER_CAMERA_POSITION_M),
            [
                PAPER_CAMERA_YAW_RAD,
                PAPER_CAMERA_PITCH_RAD,
                PAPER_CAMERA_ROLL_RAD,
            ],
            PAPER_CAMERA_FOCAL_PX,
            PAPER_IMAGE_SIZE_PX,
        )
    }

    /// Distance of a point in front of the camera along its view axis, m.
    pub fn depth_m(&self, point_m: Vec3) -> f32 {
        (point_m - self.position_m).dot(self.forward)
    }

    /// Image position of a world point, px. Points at or behind the camera plane land at the
    /// principal point (the body never goes there; this keeps the output finite).
    pub fn project(&self, point_m: Vec3) -> [f32; 2] {
        let d = point_m - self.position_m;
        let depth = d.dot(self.forward);
        if !(depth > 1e-3) {
            return self.principal_px;
        }
        let k = self.focal_px / depth;
        [
            self.principal_px[0] + k * d.dot(self.right),
            self.principal_px[1] - k * d.dot(self.up),
        ]
    }

    /// The 2-D skeleton (OpenPose order, px) of a 3-D pose: its joints of
    /// [`JOINT3_OF_2D`] projected.
    pub fn project_pose(&self, pose: &Pose3) -> Pose {
        let mut joints = [[0.0f32; 2]; JOINT_COUNT];
        for (xy, &j3) in joints.iter_mut().zip(JOINT3_OF_2D.iter()) {
            *xy = self.project(Vec3::from_array(pose.joints_m[j3]));
        }
        Pose { joints }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::keyboard::{key_top_centre_m, HIGHEST_PITCH, LOWEST_PITCH};

    #[test]
    fn the_paper_camera_sees_the_keyboard_as_the_authors_do() {
        let cam = Camera::paper();
        assert!((cam.forward.length() - 1.0).abs() < 1e-5);
        assert!(cam.right.dot(cam.up).abs() < 1e-5 && cam.right.dot(cam.forward).abs() < 1e-5);
        // The player's right (treble) lies to the image left and higher; bass lower right.
        let treble = cam.project(key_top_centre_m(96));
        let bass = cam.project(key_top_centre_m(36));
        assert!(treble[0] < bass[0] && treble[1] < bass[1], "{treble:?} {bass:?}");
        for p in [LOWEST_PITCH, HIGHEST_PITCH] {
            let xy = cam.project(key_top_centre_m(p));
            assert!(cam.depth_m(key_top_centre_m(p)) > 0.2, "{p} in front of the camera");
            assert!(xy[0].is_finite() && xy[1].is_finite());
        }
        // A point on the view axis lands on the image centre.
        let centre = cam.project(cam.position_m + cam.forward * 2.0);
        assert!((centre[0] - 360.0).abs() < 1e-3 && (centre[1] - 240.0).abs() < 1e-3);
        // Behind the camera: the principal point, not a mirrored or infinite point.
        assert_eq!(cam.project(cam.position_m - cam.forward), cam.principal_px);
    }
}
