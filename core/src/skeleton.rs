//! The upper-body skeleton: joint order, limbs, poses and the image plane.
//!
//! Joints follow the OpenPose order 0..7 used by the paper and the authors' model.

use serde::{Deserialize, Serialize};

/// Number of joints the model predicts.
pub const JOINT_COUNT: usize = 8;

/// Number of values per pose: 8 joints x (x, y).
pub const POSE_VALUES: usize = JOINT_COUNT * 2;

/// Joint names in OpenPose order, as written to every output format.
pub const JOINT_NAMES: [&str; JOINT_COUNT] = [
    "nose",
    "neck",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
];

/// Joint indices, so code reads `joint::RIGHT_WRIST` rather than `4`.
pub mod joint {
    /// Nose (head).
    pub const NOSE: usize = 0;
    /// Neck, the top of the spine.
    pub const NECK: usize = 1;
    /// Right shoulder.
    pub const RIGHT_SHOULDER: usize = 2;
    /// Right elbow.
    pub const RIGHT_ELBOW: usize = 3;
    /// Right wrist.
    pub const RIGHT_WRIST: usize = 4;
    /// Left shoulder.
    pub const LEFT_SHOULDER: usize = 5;
    /// Left elbow.
    pub const LEFT_ELBOW: usize = 6;
    /// Left wrist.
    pub const LEFT_WRIST: usize = 7;
}

/// The 7 limbs (parent, child) whose displacements enter the paper's second loss term.
pub const LIMBS: [(usize, usize); 7] = [
    (joint::NECK, joint::NOSE),
    (joint::NECK, joint::RIGHT_SHOULDER),
    (joint::RIGHT_SHOULDER, joint::RIGHT_ELBOW),
    (joint::RIGHT_ELBOW, joint::RIGHT_WRIST),
    (joint::NECK, joint::LEFT_SHOULDER),
    (joint::LEFT_SHOULDER, joint::LEFT_ELBOW),
    (joint::LEFT_ELBOW, joint::LEFT_WRIST),
];

/// One skeleton: 8 joints as (x, y).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Joint positions in OpenPose order, `[x, y]` each.
    pub joints: [[f32; 2]; JOINT_COUNT],
}

impl Pose {
    /// A pose from the model's interleaved 16 values `x0, y0, x1, y1, ...`.
    pub fn from_interleaved(values: &[f32]) -> Self {
        let mut pose = Pose::default();
        for (j, xy) in pose.joints.iter_mut().enumerate() {
            *xy = [values[2 * j], values[2 * j + 1]];
        }
        pose
    }

    /// The interleaved 16 values `x0, y0, x1, y1, ...`.
    pub fn to_interleaved(&self) -> [f32; POSE_VALUES] {
        let mut out = [0.0; POSE_VALUES];
        for (j, xy) in self.joints.iter().enumerate() {
            out[2 * j] = xy[0];
            out[2 * j + 1] = xy[1];
        }
        out
    }

    /// The largest coordinate difference to another pose (NaN when either has a NaN), for
    /// comparing evaluators and streams with each other.
    pub fn max_abs_diff(&self, other: &Pose) -> f32 {
        self.joints
            .iter()
            .flatten()
            .zip(other.joints.iter().flatten())
            .map(|(a, b)| (a - b).abs())
            .fold(
                0.0,
                |worst, d| if d.is_nan() || d > worst { d } else { worst },
            )
    }

    /// True when every coordinate is a finite number.
    pub fn is_finite(&self) -> bool {
        self.joints.iter().flatten().all(|v| v.is_finite())
    }
}

/// Which coordinate frame a pose is expressed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum CoordFrame {
    /// Normalized as the generating model's training data: per piece as the paper (mean
    /// centroid at the origin, x and y variances summing to 1), or for a model trained on the
    /// procedural performer one normalization over its corpus. One unit is the generating
    /// model's [`ImagePlane::scale_px`] pixels, which differs between models (the embedded
    /// default's 120.33, the authors' 85.51): two models' normalized poses are not in the same
    /// units until each goes through its own plane.
    Normalized,
    /// Pixels on the image plane (x right, y down).
    #[default]
    Pixels,
}

/// Mapping from normalized coordinates to an image plane, stored with every model.
///
/// `pixel = value * scale_px + center_px`, as the authors' `scale_factor.txt`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImagePlane {
    /// Canvas width in pixels.
    pub width_px: u32,
    /// Canvas height in pixels.
    pub height_px: u32,
    /// Pixel x of the normalized origin.
    pub center_x_px: f32,
    /// Pixel y of the normalized origin.
    pub center_y_px: f32,
    /// Pixels per normalized unit (isotropic).
    pub scale_px: f32,
}

impl Default for ImagePlane {
    /// The authors' canvas: 720x480, camera at the player's left front.
    fn default() -> Self {
        ImagePlane {
            width_px: 720,
            height_px: 480,
            center_x_px: 350.899_14,
            center_y_px: 267.102_02,
            scale_px: 85.514_1,
        }
    }
}

impl ImagePlane {
    /// A normalized pose mapped to pixels.
    pub fn to_pixels(&self, pose: &Pose) -> Pose {
        let mut out = *pose;
        for xy in out.joints.iter_mut() {
            xy[0] = xy[0] * self.scale_px + self.center_x_px;
            xy[1] = xy[1] * self.scale_px + self.center_y_px;
        }
        out
    }

    /// A pixel pose mapped back to normalized coordinates.
    pub fn to_normalized(&self, pose: &Pose) -> Pose {
        let mut out = *pose;
        for xy in out.joints.iter_mut() {
            xy[0] = (xy[0] - self.center_x_px) / self.scale_px;
            xy[1] = (xy[1] - self.center_y_px) / self.scale_px;
        }
        out
    }

    /// A pixel pose scaled to 0..1 of the canvas (x right, y down), as OSC sends it.
    pub fn to_unit(&self, pixel_pose: &Pose) -> Pose {
        let mut out = *pixel_pose;
        for xy in out.joints.iter_mut() {
            xy[0] /= self.width_px as f32;
            xy[1] /= self.height_px as f32;
        }
        out
    }
}

/// Per-piece normalization of the paper: translation and one isotropic scale.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// Mean centroid x in the source frame.
    pub center_x: f32,
    /// Mean centroid y in the source frame.
    pub center_y: f32,
    /// Source units per normalized unit.
    pub scale: f32,
}

impl Normalization {
    /// Fits the normalization of a piece over the given poses, joints weighted by `mask`
    /// (`mask[f][j]` false = joint missing). `None` if nothing is valid or all points coincide.
    pub fn fit(poses: &[Pose], mask: Option<&[[bool; JOINT_COUNT]]>) -> Option<Self> {
        let valid = |f: usize, j: usize| mask.is_none_or(|m| m[f][j]);
        let (mut sx, mut sy, mut n) = (0.0f64, 0.0f64, 0usize);
        for (f, pose) in poses.iter().enumerate() {
            for (j, xy) in pose.joints.iter().enumerate() {
                if valid(f, j) {
                    sx += xy[0] as f64;
                    sy += xy[1] as f64;
                    n += 1;
                }
            }
        }
        if n == 0 {
            return None;
        }
        let (cx, cy) = (sx / n as f64, sy / n as f64);
        let mut var = 0.0f64;
        for (f, pose) in poses.iter().enumerate() {
            for (j, xy) in pose.joints.iter().enumerate() {
                if valid(f, j) {
                    var += (xy[0] as f64 - cx).powi(2) + (xy[1] as f64 - cy).powi(2);
                }
            }
        }
        let scale = (var / n as f64).sqrt();
        if !(scale.is_finite() && scale > 1e-9) {
            return None;
        }
        Some(Normalization {
            center_x: cx as f32,
            center_y: cy as f32,
            scale: scale as f32,
        })
    }

    /// A pose in the source frame mapped to normalized coordinates.
    pub fn apply(&self, pose: &Pose) -> Pose {
        let mut out = *pose;
        for xy in out.joints.iter_mut() {
            xy[0] = (xy[0] - self.center_x) / self.scale;
            xy[1] = (xy[1] - self.center_y) / self.scale;
        }
        out
    }

    /// The image plane (on the default canvas) that maps this normalization's coordinates
    /// back to its source frame: [`ImagePlane::to_pixels`] undoes [`Normalization::apply`].
    pub fn image_plane(&self) -> ImagePlane {
        ImagePlane {
            center_x_px: self.center_x,
            center_y_px: self.center_y,
            scale_px: self.scale,
            ..ImagePlane::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interleaved_round_trip() {
        let values: Vec<f32> = (0..16).map(|v| v as f32).collect();
        let pose = Pose::from_interleaved(&values);
        assert_eq!(pose.joints[3], [6.0, 7.0]);
        assert_eq!(pose.to_interleaved().to_vec(), values);
    }

    #[test]
    fn normalization_centers_and_scales_to_unit_variance() {
        let poses: Vec<Pose> = (0..10)
            .map(|f| {
                let mut p = Pose::default();
                for (j, xy) in p.joints.iter_mut().enumerate() {
                    *xy = [100.0 + 7.0 * j as f32 + f as f32, 50.0 - 3.0 * j as f32];
                }
                p
            })
            .collect();
        let norm = Normalization::fit(&poses, None).unwrap();
        let out: Vec<Pose> = poses.iter().map(|p| norm.apply(p)).collect();
        let pts: Vec<[f32; 2]> = out.iter().flat_map(|p| p.joints).collect();
        let n = pts.len() as f32;
        let mx = pts.iter().map(|p| p[0]).sum::<f32>() / n;
        let my = pts.iter().map(|p| p[1]).sum::<f32>() / n;
        let var = pts.iter().map(|p| p[0] * p[0] + p[1] * p[1]).sum::<f32>() / n;
        assert!(mx.abs() < 1e-5 && my.abs() < 1e-5);
        assert!((var - 1.0).abs() < 1e-4, "variance sum {var}");
    }

    #[test]
    fn pixels_round_trip() {
        let plane = ImagePlane::default();
        let pose = Pose::from_interleaved(&[0.5; 16]);
        let back = plane.to_normalized(&plane.to_pixels(&pose));
        assert!((back.joints[0][0] - 0.5).abs() < 1e-6);
        assert_eq!(
            plane.to_pixels(&Pose::default()).joints[0],
            [350.899_14, 267.102_02]
        );
    }
}
