//! The seated 3-D body seen by two cameras side by side (`pianist render --view3d`): the
//! paper's camera, whose view of the body is the 2-D skeleton, and a second camera at the
//! player's right front that shows what the 2-D view hides (how far the hands reach toward the
//! fall-board, how the trunk leans). The keyboard's top is drawn under the body in both.

use super::Performer;
use crate::body::keyboard::keyboard_outline_px;
use crate::body::lift::PinholeCamera;
use crate::io::motion::{MotionClip, MotionFrame};
use crate::skeleton::{CoordFrame, ImagePlane};

/// The second camera: at the player's right front, above the keys, looking at the chest.
pub fn right_front_camera() -> PinholeCamera {
    PinholeCamera::orbiting(PinholeCamera::RIGHT_FRONT_YAW_RAD)
}

/// The two views of `clip`'s 3-D body as performers (labelled `"<label>: paper's camera"` and
/// `"<label>: right front"`), in pixels of a 720x480 image; `None` when no frame has a body.
/// Frames without a body are gaps (all joints invalid).
pub fn body_views(label: &str, clip: &MotionClip) -> Option<[Performer; 2]> {
    if !clip.frames.iter().any(|f| f.body_m.is_some()) {
        return None;
    }
    let view = |camera: &PinholeCamera, name: &str| {
        let mut out = MotionClip::new(CoordFrame::Pixels, Some(ImagePlane::default()));
        out.fps = clip.fps;
        out.frames = clip
            .frames
            .iter()
            .map(
                |f| match f.body_m.as_ref().and_then(|b| camera.project_pose(b)) {
                    Some(pose) => MotionFrame {
                        beat: f.beat,
                        ..MotionFrame::new(f.index, f.time_s, pose)
                    },
                    None => MotionFrame::missing(f.index, f.time_s),
                },
            )
            .collect();
        Performer {
            label: format!("{label}: {name}"),
            clip: out,
            keyboard_px: keyboard_outline_px(camera),
        }
    };
    Some([
        view(&PinholeCamera::authors(), "paper's camera"),
        view(&right_front_camera(), "right front"),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::lift::lift_sequence;
    use crate::skeleton::Pose;
    use crate::synthesis::procedural::REFERENCE_MEAN_POSE_PX;
    use glam::DVec3;

    #[test]
    fn the_paper_view_of_a_lifted_body_is_its_2d_skeleton_and_the_second_view_differs() {
        let mut poses = Vec::new();
        for i in 0..30 {
            let mut pose = Pose {
                joints: REFERENCE_MEAN_POSE_PX,
            };
            pose.joints[4][0] += i as f32;
            poses.push(pose);
        }
        let (bodies, _) = lift_sequence(&poses);
        let mut clip = MotionClip::new(CoordFrame::Pixels, Some(ImagePlane::default()));
        for (i, (pose, body)) in poses.iter().zip(bodies).enumerate() {
            clip.frames.push(MotionFrame {
                body_m: Some(body),
                ..MotionFrame::new(i as i64, i as f64 / 30.0, *pose)
            });
        }
        clip.frames[3].body_m = None;
        let [paper, right] = body_views("take", &clip).expect("a body");
        assert_eq!(paper.label, "take: paper's camera");
        assert!(
            !paper.clip.frames[3].all_valid(),
            "a frame without a body is a gap"
        );
        for (got, want) in paper
            .clip
            .frames
            .iter()
            .zip(&poses)
            .filter(|(f, _)| f.all_valid())
        {
            for (g, w) in got.pose.joints.iter().zip(&want.joints) {
                assert!((g[0] - w[0]).hypot(g[1] - w[1]) < 0.5, "{g:?} vs {w:?}");
            }
        }
        // The second camera sees the body, inside its image, elsewhere than the first.
        for frame in right.clip.frames.iter().filter(|f| f.all_valid()) {
            for xy in frame.pose.joints {
                assert!(
                    (0.0..720.0).contains(&xy[0]) && (0.0..480.0).contains(&xy[1]),
                    "{xy:?}"
                );
            }
        }
        assert!(right.clip.frames[0].pose != paper.clip.frames[0].pose);
        for corners in [paper.keyboard_px, right.keyboard_px] {
            assert!(corners
                .expect("the keyboard is in view")
                .iter()
                .flatten()
                .all(|v| v.is_finite()));
        }
        assert!(body_views("plain", &MotionClip::new(CoordFrame::Pixels, None)).is_none());
    }

    #[test]
    fn orbit_cameras_see_the_body_from_every_side() {
        let right = right_front_camera();
        assert!((right.position_m - DVec3::new(1.35, 1.5, -0.85)).length() < 1e-3);
        let rest = crate::body::lift::LiftBody::rest().rest;
        for step in 0..12 {
            let camera = PinholeCamera::orbiting(f64::from(step) * std::f64::consts::TAU / 12.0);
            let pose = camera.project_pose(&rest).expect("in front of the camera");
            for xy in pose.joints {
                assert!(
                    (0.0..720.0).contains(&xy[0]) && (0.0..480.0).contains(&xy[1]),
                    "step {step}: {xy:?}"
                );
            }
        }
    }
}
