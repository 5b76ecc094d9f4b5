//! Writes OpenPose-like training data of the project's own: composer MIDI files and, for each,
//! a directory of OpenPose `*_keypoints.json` files holding the procedural performer's motion
//! with camera-like defects (pixel jitter, varying confidence, occluded joints, frames with
//! nobody detected). It measures `pianist train` on data shaped like a user's recordings
//! without any ASAP file:
//!
//! ```sh
//! cargo run --release -p pianist-core --example openpose_like -- DIR [PIECES [SECONDS]]
//! pianist train $(cat DIR/recordings.args) --epochs 3 --out DIR/model.safetensors
//! ```
//!
//! Defaults: 4 pieces of 170 s (20,400 frames), like four short recorded performances.
use std::fmt::Write as _;
use std::path::PathBuf;

use pianist_core::input::piece::{load_piece, PieceOptions};
use pianist_core::skeleton::JOINT_COUNT;
use pianist_core::synthesis::compose::{compose, to_midi_bytes};
use pianist_core::synthesis::procedural::{perform, Style};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// BODY_25 has 25 keypoints; the first 8 are the joints the network learns.
const BODY_25_KEYPOINTS: usize = 25;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(
        args.next()
            .ok_or("usage: openpose_like DIR [PIECES [SECONDS]]")?,
    );
    let pieces: usize = args.next().map_or(Ok(4), |a| a.parse())?;
    let seconds: f64 = args.next().map_or(Ok(170.0), |a| a.parse())?;
    std::fs::create_dir_all(&dir)?;
    let mut recording_args = String::new();
    let mut total_frames = 0;
    for k in 0..pieces {
        let seed = 300 + k as u64;
        let midi = dir.join(format!("piece{k}.mid"));
        std::fs::write(&midi, to_midi_bytes(&compose(seed, seconds)))?;
        let piece = load_piece(&midi, &PieceOptions::default())?;
        let style = if k % 2 == 0 {
            Style::calm()
        } else {
            Style::expressive()
        };
        let poses = perform(
            &piece.performance.notes,
            &piece.beats,
            piece.frames.len(),
            &style,
            seed,
        );
        let keypoints = dir.join(format!("piece{k}_openpose"));
        std::fs::create_dir_all(&keypoints)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for (f, pose) in poses.iter().enumerate() {
            let mut json = String::from(r#"{"version":1.3,"people":["#);
            // About 1 % of frames: nobody detected (motion blur, the pianist leaves the frame).
            if rng.random::<f32>() >= 0.01 {
                json.push_str(r#"{"person_id":[-1],"pose_keypoints_2d":["#);
                for j in 0..BODY_25_KEYPOINTS {
                    let (x, y, confidence) = if j < JOINT_COUNT {
                        let [x, y] = pose.joints[j];
                        // Wrists hide behind the other hand or the music stand now and then.
                        let hidden = if j == 4 || j == 7 { 0.04 } else { 0.01 };
                        if rng.random::<f32>() < hidden {
                            (0.0, 0.0, 0.0)
                        } else {
                            let (dx, dy) = (rng.random::<f32>() - 0.5, rng.random::<f32>() - 0.5);
                            (x + 3.0 * dx, y + 3.0 * dy, 0.3 + 0.65 * rng.random::<f32>())
                        }
                    } else {
                        (0.0, 0.0, 0.0)
                    };
                    let comma = if j + 1 < BODY_25_KEYPOINTS { "," } else { "" };
                    write!(json, "{x:.3},{y:.3},{confidence:.4}{comma}")?;
                }
                json.push_str("]}");
            }
            json.push_str("]}");
            std::fs::write(
                keypoints.join(format!("piece{k}_{f:012}_keypoints.json")),
                json,
            )?;
        }
        total_frames += poses.len();
        write!(
            recording_args,
            "--recording {}={} ",
            midi.display(),
            keypoints.display()
        )?;
    }
    std::fs::write(dir.join("recordings.args"), recording_args.trim_end())?;
    println!(
        "{pieces} pieces, {total_frames} frames; recordings in {}",
        dir.join("recordings.args").display()
    );
    Ok(())
}
