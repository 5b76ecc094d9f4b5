//! Postural drift: the quick, small wander of a player's head, shoulders and wrists that no note
//! explains.
//!
//! The procedural performer moves its head, shoulders and wrist targets by it, and a network trained on
//! that performer gets it back at generation ([`OutputDrift`]): a network fitted with L1 can
//! only give the median of what its input does not determine, which for a random wander is
//! no wander at all, and without it the wrists stand still between notes (18 % of the frames
//! of the performer without drift, against 2 % of the authors' model on the ASAP
//! performances) and trace lines instead of 2-D clouds.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::skeleton::{joint, ImagePlane, Pose};
use crate::synthesis::procedural::{FRAME_DT_S, WRIST_HZ, WRIST_ZETA};
use crate::synthesis::spring::Spring;

/// Standard deviation (px on the authors' camera) and time constant (s) of the drift, for the
/// head, for each wrist and for the shoulder girdle (neck and shoulders together, the head
/// riding on them). The wrists' keeps them from ever freezing and moves them across the
/// keyboard line as well as along it, as real wrists do (4 px: 5 px moved them a little
/// further from the authors' model, 3 px left them still in 3 % of frames). The girdle's is
/// small, quick and side to side only. A slow wander of the torso unrelated to the music was
/// what most set an early performer apart from the authors' model (dropping a torso drift
/// of 4 px raised the mean r from 0.38 to 0.42), but 1.2 px over 0.15 s adds little spread
/// and moves the neck and shoulders toward the authors' model's speed (1.1 to 1.2 px a frame
/// on the ASAP performances, the performer's 0.3 to 0.7 without it). The same wander up and
/// down as well cost r (0.502 -> 0.496): the reference's trunk moves mostly side to side
/// (its neck's standard deviation is 19 px in x, 6 px in y).
///
/// The time constants are fitted to the authors' model's joint speed: its nose moves 2.2 px a
/// frame on the ASAP performances, the performer's a fifth of that, and its wrists never
/// rest. A quick wander (head 3 px over 0.25 s, was 1 px over 1.2 s; wrists over 0.08 s, was
/// 0.45 s, which the wrist spring smooths) moves as much with less slow offset: on the 51
/// ASAP performances the performer's speed ratio went from 0.83 to 0.97 at the same MAE
/// ratio and r. Part of what it matches is the keypoint jitter of the video the authors'
/// model learnt from, part the small quick motion of a real player's head, trunk and hands.
pub const DRIFT: [(f32, f32); 3] = [(3.0, 0.25), (4.0, 0.08), (1.2, 0.15)];

/// Share of a wrist's drift, and of the girdle's, its elbow takes in [`OutputDrift`]: the
/// forearm swings with the wrist and the upper arm with the shoulder, so their lengths in the
/// image change less than either end moves.
const ELBOW_SHARE: f32 = 0.5;

/// Ornstein-Uhlenbeck drift of the head, both wrists and the shoulder girdle, px; stepped with
/// the caller's random source, so a performer's seed fixes it with everything else.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PosturalDrift {
    /// Head, left wrist, right wrist, girdle: `[x, y]` px.
    pub offsets_px: [[f32; 2]; 4],
}

impl PosturalDrift {
    /// Index of the head's offset in [`PosturalDrift::offsets_px`].
    pub const HEAD: usize = 0;

    /// Index of a wrist's offset (`hand`: 0 left, 1 right).
    pub const fn wrist(hand: usize) -> usize {
        1 + hand
    }

    /// Index of the shoulder girdle's offset, which moves every joint of [`Self::GIRDLE_JOINTS`].
    pub const GIRDLE: usize = 3;

    /// The joints the girdle's offset moves as one: neck, shoulders and the head on them.
    pub const GIRDLE_JOINTS: [usize; 4] = [
        joint::NECK,
        joint::LEFT_SHOULDER,
        joint::RIGHT_SHOULDER,
        joint::NOSE,
    ];

    /// One frame: each offset decays toward zero and takes a uniform kick scaled so its
    /// standard deviation is [`DRIFT`]'s. Draws seven numbers from `rng`, head first, the
    /// girdle's last (side to side only).
    pub fn step(&mut self, rng: &mut ChaCha8Rng) {
        let params = [DRIFT[0], DRIFT[1], DRIFT[1]];
        for (offset, &(sigma, tau_s)) in self.offsets_px.iter_mut().zip(&params) {
            ornstein_uhlenbeck_step(offset, sigma, tau_s, rng);
        }
        let (sigma, tau_s) = DRIFT[2];
        ornstein_uhlenbeck_step(&mut self.offsets_px[Self::GIRDLE][..1], sigma, tau_s, rng);
    }
}

/// One frame of an Ornstein-Uhlenbeck wander for each value: it decays toward zero with time
/// constant `tau_s` and takes a uniform kick scaled so that its stationary standard deviation
/// is `sigma` (in the values' unit). Draws one number per value from `rng`, in order.
pub fn ornstein_uhlenbeck_step(values: &mut [f32], sigma: f32, tau_s: f32, rng: &mut ChaCha8Rng) {
    let decay = FRAME_DT_S / tau_s;
    let kick = sigma * (2.0 * decay).sqrt() * 3f32.sqrt();
    for v in values.iter_mut() {
        *v += -*v * decay + kick * rng.random_range(-1.0f32..=1.0);
    }
}

/// The drift a network trained on the performer gets back at generation, added to its raw
/// normalized output frame by frame: the head's offset to the nose, each wrist's to the wrist
/// and `ELBOW_SHARE` (half) of it to the elbow, the girdle's to the neck, the shoulders and
/// the nose and half of it to the elbows. A wrist's offset is followed by the performer's
/// wrist spring, as the performer's wrist follows its drifting target. Seeded;
/// [`OutputDrift::reset`] replays it, so live generation after a reset equals offline
/// generation.
#[derive(Clone, Debug)]
pub struct OutputDrift {
    seed: u64,
    rng: ChaCha8Rng,
    drift: PosturalDrift,
    /// Each wrist following its drift, px.
    wrists: [Spring; 2],
}

impl OutputDrift {
    /// A drift starting at rest, from a seed.
    pub fn new(seed: u64) -> Self {
        OutputDrift {
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
            drift: PosturalDrift::default(),
            wrists: [Spring::at([0.0; 2]); 2],
        }
    }

    /// Back to the start of the seed's sequence.
    pub fn reset(&mut self) {
        *self = Self::new(self.seed);
    }

    /// Steps one frame and adds the drift to a normalized pose. Does not allocate.
    pub fn apply(&mut self, pose: &mut Pose) {
        self.drift.step(&mut self.rng);
        // DRIFT's pixels are the authors' camera's ([`ImagePlane::default`]).
        let scale_px = ImagePlane::default().scale_px;
        let unit = |px: [f32; 2], share: f32| px.map(|v| v * share / scale_px);
        let mut add = |j: usize, d: [f32; 2]| {
            pose.joints[j][0] += d[0];
            pose.joints[j][1] += d[1];
        };
        let offsets = self.drift.offsets_px;
        add(joint::NOSE, unit(offsets[PosturalDrift::HEAD], 1.0));
        let girdle = offsets[PosturalDrift::GIRDLE];
        for j in PosturalDrift::GIRDLE_JOINTS {
            add(j, unit(girdle, 1.0));
        }
        for (hand, [elbow, wrist]) in [
            [joint::LEFT_ELBOW, joint::LEFT_WRIST],
            [joint::RIGHT_ELBOW, joint::RIGHT_WRIST],
        ]
        .into_iter()
        .enumerate()
        {
            let spring = &mut self.wrists[hand];
            spring.step(offsets[PosturalDrift::wrist(hand)], WRIST_HZ, WRIST_ZETA);
            let d = spring.pos;
            add(wrist, unit(d, 1.0));
            add(
                elbow,
                unit([d[0] + girdle[0], d[1] + girdle[1]], ELBOW_SHARE),
            );
        }
    }

    /// [`OutputDrift::apply`] on every pose of a sequence, in order.
    pub fn apply_all(&mut self, poses: &mut [Pose]) {
        for pose in poses {
            self.apply(pose);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drift_has_its_standard_deviation_and_moves_the_girdle_rigidly() {
        let mut drift = OutputDrift::new(5);
        let frames = 60_000;
        let mut poses = vec![Pose::default(); frames];
        drift.apply_all(&mut poses);
        let std = |j: usize, axis: usize| {
            let v: Vec<f32> = poses.iter().map(|p| p.joints[j][axis]).collect();
            let mean = v.iter().sum::<f32>() / v.len() as f32;
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / v.len() as f32).sqrt()
                * ImagePlane::default().scale_px
        };
        let [(head_px, _), (wrist_px, _), (girdle_px, _)] = DRIFT;
        for axis in 0..2 {
            // The girdle only sways side to side.
            let girdle_px = if axis == 0 { girdle_px } else { 0.0 };
            // Head and girdle wander independently: their variances add at the nose.
            let nose = std(joint::NOSE, axis);
            let expected = head_px.hypot(girdle_px);
            assert!(
                (0.8 * expected..1.2 * expected).contains(&nose),
                "nose {nose} px"
            );
            let neck = std(joint::NECK, axis);
            assert!(
                (0.8 * girdle_px..=1.2 * girdle_px).contains(&neck),
                "neck {neck} px"
            );
            for (wrist, elbow) in [
                (joint::LEFT_WRIST, joint::LEFT_ELBOW),
                (joint::RIGHT_WRIST, joint::RIGHT_ELBOW),
            ] {
                let (w, e) = (std(wrist, axis), std(elbow, axis));
                // The spring smooths the quick wander and keeps most of it.
                assert!(
                    (0.6 * wrist_px..1.1 * wrist_px).contains(&w),
                    "wrist {w} px"
                );
                let expected = ELBOW_SHARE * w.hypot(neck);
                assert!(
                    (e / expected - 1.0).abs() < 0.1,
                    "elbow {e} px, wrist {w} px, neck {neck} px"
                );
            }
        }
        // The girdle moves as one: neck and shoulders keep their distances.
        for pose in &poses {
            for shoulder in [joint::LEFT_SHOULDER, joint::RIGHT_SHOULDER] {
                assert_eq!(pose.joints[shoulder], pose.joints[joint::NECK]);
            }
        }
        // Quick but smooth: a wrist moves about a pixel a frame, under the 1.6 px of the
        // authors' model's right wrist on the ASAP performances.
        let x: Vec<f32> = poses
            .iter()
            .map(|p| p.joints[joint::RIGHT_WRIST][0])
            .collect();
        let step_px = x.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f32>() / frames as f32
            * ImagePlane::default().scale_px;
        assert!((0.4..1.4).contains(&step_px), "{step_px} px a frame");
    }

    #[test]
    fn drift_is_seeded_and_replays_after_a_reset() {
        let run = |drift: &mut OutputDrift| {
            let mut poses = vec![Pose::default(); 100];
            drift.apply_all(&mut poses);
            poses
        };
        let mut a = OutputDrift::new(1);
        let first = run(&mut a);
        assert_eq!(first, run(&mut OutputDrift::new(1)));
        assert_ne!(first, run(&mut OutputDrift::new(2)));
        a.reset();
        assert_eq!(first, run(&mut a));
    }
}
