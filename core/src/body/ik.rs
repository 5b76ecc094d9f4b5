//! Two-bone inverse kinematics: an arm (shoulder, elbow, wrist) reaching for a target with
//! fixed bone lengths, the elbow bending toward a pole direction.

use glam::Vec3;

/// Elbow and wrist of a two-bone limb from `root` toward `target` with bone lengths
/// `[upper, lower]` (m), the middle joint bent toward `pole` (a direction; only its part
/// across the root-target line counts). A target out of reach (or too near) is moved along
/// the root-target line to the nearest reachable distance, so both bone lengths hold exactly.
/// Returns `(middle, end)`.
pub fn two_bone_ik(root: Vec3, target: Vec3, [upper, lower]: [f32; 2], pole: Vec3) -> (Vec3, Vec3) {
    let to = target - root;
    let dir = to.try_normalize().unwrap_or(Vec3::NEG_Y);
    let reach_max = (upper + lower) * 0.9995;
    let reach_min = (upper - lower).abs() * 1.0005 + 1e-4;
    let d = to.length().clamp(reach_min, reach_max);
    let end = root + dir * d;
    let cos_a = ((upper * upper + d * d - lower * lower) / (2.0 * upper * d)).clamp(-1.0, 1.0);
    let sin_a = (1.0 - cos_a * cos_a).max(0.0).sqrt();
    let across = (pole - dir * pole.dot(dir))
        .try_normalize()
        .unwrap_or_else(|| dir.any_orthonormal_vector());
    (root + (dir * cos_a + across * sin_a) * upper, end)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reaches_with_fixed_lengths_and_bends_toward_the_pole() {
        let root = Vec3::new(0.2, 1.0, 0.3);
        let pole = Vec3::new(1.0, -0.5, 0.8);
        let target = Vec3::new(0.15, 0.8, 0.0);
        let (mid, end) = two_bone_ik(root, target, [0.29, 0.26], pole);
        assert!(end.distance(target) < 1e-5);
        assert!(((mid - root).length() - 0.29).abs() < 1e-5);
        assert!(((end - mid).length() - 0.26).abs() < 1e-5);
        let line = (target - root).normalize();
        let bend = (mid - root) - line * (mid - root).dot(line);
        assert!(bend.dot(pole) > 0.0, "bends toward the pole");
        // Too far and too near: pulled onto the reachable shell, lengths still exact.
        for target in [Vec3::new(2.0, 0.0, -1.0), root + Vec3::new(0.0, 0.0, 0.001), root] {
            let (mid, end) = two_bone_ik(root, target, [0.29, 0.26], pole);
            assert!(((mid - root).length() - 0.29).abs() < 1e-4);
            assert!(((end - mid).length() - 0.26).abs() < 1e-4);
            assert!(mid.is_finite() && end.is_finite());
        }
    }
}
