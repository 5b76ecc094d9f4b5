//! Output smoothing: a centered moving average over poses.
//!
//! Offline the whole piece is averaged at once; online [`OnlineSmoother`] gives the same
//! numbers `half_width` frames later. At the ends of a piece the average covers only the
//! frames that exist, so a pose is never pulled toward zero.

use crate::skeleton::{Pose, JOINT_COUNT};

/// The paper's 5-frame window: 2 frames each side.
pub const DEFAULT_HALF_WIDTH: usize = 2;

fn average(poses: &[Pose]) -> Pose {
    let mut out = Pose::default();
    for pose in poses {
        for j in 0..JOINT_COUNT {
            out.joints[j][0] += pose.joints[j][0];
            out.joints[j][1] += pose.joints[j][1];
        }
    }
    let n = poses.len().max(1) as f32;
    for xy in out.joints.iter_mut() {
        xy[0] /= n;
        xy[1] /= n;
    }
    out
}

/// Centered moving average of a whole piece (`2 * half_width + 1` frames).
pub fn smooth_offline(poses: &[Pose], half_width: usize) -> Vec<Pose> {
    (0..poses.len())
        .map(|i| {
            let lo = i.saturating_sub(half_width);
            let hi = (i + half_width + 1).min(poses.len());
            average(&poses[lo..hi])
        })
        .collect()
}

/// The same average, frame by frame: each pushed pose releases the pose `half_width` frames
/// older. Fixed-size state, no allocation per frame.
#[derive(Clone, Debug)]
pub struct OnlineSmoother {
    half_width: usize,
    /// The last `2 * half_width + 1` poses, oldest first once full.
    ring: [Pose; 2 * MAX_HALF_WIDTH + 1],
    /// Poses pushed since reset.
    pushed: usize,
}

/// Largest supported half width.
pub const MAX_HALF_WIDTH: usize = 8;

impl OnlineSmoother {
    /// A smoother over `2 * half_width + 1` frames (half width clamped to 8).
    pub fn new(half_width: usize) -> Self {
        OnlineSmoother {
            half_width: half_width.min(MAX_HALF_WIDTH),
            ring: [Pose::default(); 2 * MAX_HALF_WIDTH + 1],
            pushed: 0,
        }
    }

    /// Frames of delay this smoother adds.
    pub fn delay_frames(&self) -> usize {
        self.half_width
    }

    fn len(&self) -> usize {
        2 * self.half_width + 1
    }

    /// Pushes the newest pose; returns the smoothed pose `half_width` frames older once it
    /// exists. The first frames average over what is there, as [`smooth_offline`] does.
    pub fn push(&mut self, pose: Pose) -> Option<Pose> {
        let len = self.len();
        self.ring[self.pushed % len] = pose;
        self.pushed += 1;
        let center = self.pushed.checked_sub(self.half_width + 1)?;
        let lo = center.saturating_sub(self.half_width);
        let mut window = [Pose::default(); 2 * MAX_HALF_WIDTH + 1];
        let count = self.pushed - lo;
        for (k, slot) in window.iter_mut().take(count).enumerate() {
            *slot = self.ring[(lo + k) % len];
        }
        Some(average(&window[..count]))
    }

    /// Releases the last `half_width` frames at the end of a stream, averaged over what exists.
    pub fn flush(&mut self) -> impl Iterator<Item = Pose> + '_ {
        let len = self.len();
        let end = self.pushed;
        let first = end.saturating_sub(self.half_width);
        (first..end).map(move |center| {
            let lo = center
                .saturating_sub(self.half_width)
                .max(end.saturating_sub(len));
            let mut window = [Pose::default(); 2 * MAX_HALF_WIDTH + 1];
            let count = end - lo;
            for (k, slot) in window.iter_mut().take(count).enumerate() {
                *slot = self.ring[(lo + k) % len];
            }
            average(&window[..count])
        })
    }

    /// Forgets every pose (after a transport jump).
    pub fn reset(&mut self) {
        self.pushed = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(v: f32) -> Pose {
        Pose::from_interleaved(&[v; 16])
    }

    #[test]
    fn offline_average_and_edges() {
        let poses: Vec<Pose> = (0..6).map(|i| pose(i as f32)).collect();
        let s = smooth_offline(&poses, 2);
        assert_eq!(s[2].joints[0][0], 2.0);
        assert_eq!(s[0].joints[0][0], 1.0); // (0 + 1 + 2) / 3
        assert_eq!(s[5].joints[7][1], 4.0); // (3 + 4 + 5) / 3
    }

    #[test]
    fn online_equals_offline_with_delay() {
        let poses: Vec<Pose> = (0..20).map(|i| pose(((i * 37) % 11) as f32)).collect();
        let offline = smooth_offline(&poses, 2);
        let mut online = OnlineSmoother::new(2);
        let mut out: Vec<Pose> = poses.iter().filter_map(|p| online.push(*p)).collect();
        assert_eq!(out.len(), 18);
        out.extend(online.flush());
        assert_eq!(out.len(), 20);
        for (a, b) in out.iter().zip(&offline) {
            assert!((a.joints[3][0] - b.joints[3][0]).abs() < 1e-6);
        }
    }
}
