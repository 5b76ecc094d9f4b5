//! Fits two sets of the procedural performer's named parameters
//! (`core/src/synthesis/procedural.rs`) to a reference generator's motion, from statistics of
//! that motion only:
//!
//! - the trunk coupling `TRUNK_FROM_WRISTS`: how far the nose, the neck and each shoulder move
//!   per pixel that each of **the performer's** wrists moves, so that the performer's trunk
//!   follows its own hands the way the reference's trunk goes with the music. Per performance
//!   every coordinate is taken relative to its mean, then each of the reference's trunk
//!   coordinates is regressed on the performer's four wrist coordinates (left x, left y, right
//!   x, right y) [`WRIST_LAG_FRAMES`] frames earlier, over all frames of all performances:
//!   ordinary least squares, a 4x4 normal-equation solve. (Regressing on the reference's own
//!   wrists, as this example did before, fits how the reference's trunk goes with the
//!   reference's hands; applied to the performer's hands, which agree with those at r 0.6, it
//!   gave the trunk a mean r of 0.38 with the reference where this fit gives 0.43.)
//! - the mean pose: how far the performer's mean pose over all frames lies from the
//!   reference's, per joint, to subtract from `NEUTRAL_CORRECTION_PX` (head and shoulders) and
//!   from `NEUTRAL_WRIST_PX` (then solve `WRIST_OVER_KEYS_M` again, see its test).
//!
//! The wrists do not depend on the trunk coupling (they aim over the keys), so one pass fits
//! it; the mean offsets move with every parameter and are fitted last. Only these sums leave
//! the folders, as printed numbers; no frame of the reference is used for anything else.
//!
//! ```sh
//! pianist compare ../shared/data/asap --a embedded \
//!     --b chainer:../shared/data/skeleton-pianist-2019/model.npz --save-b ref
//! pianist compare ../shared/data/asap --a procedural --b motion:ref --save-a performer
//! cargo run --release --example fit_performer -- ref performer
//! ```

#[path = "common/motion_files.rs"]
mod motion_files;

use std::path::Path;

use glam::{DMat4, DVec4};
use motion_files::smoothed_motion_files;
use pianist_core::io::motion::read_motion_json;
use pianist_core::skeleton::{joint, JOINT_COUNT, JOINT_NAMES};

/// The trunk joints the coupling moves, in the table's order.
const TRUNK: [usize; 4] = [
    joint::NOSE,
    joint::NECK,
    joint::RIGHT_SHOULDER,
    joint::LEFT_SHOULDER,
];

/// How much earlier the performer's wrists are taken than the reference's trunk, frames: the
/// performer's trunk follows its wrists' targets through a spring, about this much behind.
const WRIST_LAG_FRAMES: usize = 3;

/// A motion file's poses as `[x, y]` per joint, invalid frames held from the last valid one.
fn poses(path: &Path) -> Result<Vec<[[f64; 2]; JOINT_COUNT]>, Box<dyn std::error::Error>> {
    let clip = read_motion_json(path)?;
    let mut out = Vec::with_capacity(clip.frames.len());
    for frame in &clip.frames {
        if frame.all_valid() {
            out.push(frame.pose.joints.map(|xy| xy.map(f64::from)));
        } else if let Some(&last) = out.last() {
            out.push(last);
        }
    }
    Ok(out)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let (Some(reference_dir), Some(performer_dir)) = (args.next(), args.next()) else {
        return Err("usage: fit_performer REFERENCE_MOTION_DIR PERFORMER_MOTION_DIR".into());
    };
    let mut files = Vec::new();
    smoothed_motion_files(Path::new(&reference_dir), &mut files)?;
    files.sort();
    if files.is_empty() {
        return Err(format!("no motion .json files below {reference_dir}").into());
    }
    let mut xtx = DMat4::ZERO;
    let mut xty = [DVec4::ZERO; 8];
    let mut yy = [0.0f64; 8];
    let mut offset_sum = [[0.0f64; 2]; JOINT_COUNT];
    let (mut frames, mut pairs) = (0usize, 0usize);
    for file in &files {
        let relative = file.strip_prefix(&reference_dir)?;
        let performer_file = Path::new(&performer_dir).join(relative);
        let reference = poses(file)?;
        let performer =
            poses(&performer_file).map_err(|e| format!("{}: {e}", performer_file.display()))?;
        let n = reference.len().min(performer.len());
        if n <= WRIST_LAG_FRAMES {
            continue;
        }
        pairs += 1;
        frames += n;
        let mean = |p: &[[[f64; 2]; JOINT_COUNT]]| {
            let mut m = [[0.0f64; 2]; JOINT_COUNT];
            for pose in &p[..n] {
                for (mj, j) in m.iter_mut().zip(pose) {
                    for c in 0..2 {
                        mj[c] += j[c] / n as f64;
                    }
                }
            }
            m
        };
        let (mean_ref, mean_perf) = (mean(&reference), mean(&performer));
        for j in 0..JOINT_COUNT {
            for c in 0..2 {
                offset_sum[j][c] += (mean_perf[j][c] - mean_ref[j][c]) * n as f64;
            }
        }
        for t in WRIST_LAG_FRAMES..n {
            let p = &performer[t - WRIST_LAG_FRAMES];
            let at = |j: usize, c: usize| p[j][c] - mean_perf[j][c];
            let w = DVec4::new(
                at(joint::LEFT_WRIST, 0),
                at(joint::LEFT_WRIST, 1),
                at(joint::RIGHT_WRIST, 0),
                at(joint::RIGHT_WRIST, 1),
            );
            xtx += DMat4::from_cols(w * w.x, w * w.y, w * w.z, w * w.w);
            for (k, &jt) in TRUNK.iter().enumerate() {
                for c in 0..2 {
                    let y = reference[t][jt][c] - mean_ref[jt][c];
                    xty[2 * k + c] += w * y;
                    yy[2 * k + c] += y * y;
                }
            }
        }
    }
    if pairs == 0 {
        return Err("no performance long enough in both folders".into());
    }
    let inverse = xtx.inverse();
    let coefficients: Vec<DVec4> = xty.iter().map(|&b| inverse * b).collect();
    println!(
        "{pairs} performances, {frames} frames; the reference's trunk displacement per px of the \
         performer's wrist displacement {WRIST_LAG_FRAMES} frames earlier"
    );
    println!("(columns: left wrist x, left wrist y, right wrist x, right wrist y)");
    println!("const TRUNK_FROM_WRISTS: [[[f32; 4]; 2]; 4] = [");
    for (k, &jt) in TRUNK.iter().enumerate() {
        // Correlation of each fitted coordinate with the reference's own, from the sums
        // above: the fit p = b.w has sum(p p) = b.(XtX b) and sum(p t) = b.Xty.
        let r = [2 * k, 2 * k + 1].map(|c| {
            let b = coefficients[c];
            b.dot(xty[c]) / (b.dot(xtx * b) * yy[c]).sqrt()
        });
        let row = |c: usize| {
            let v = coefficients[c];
            format!("[{:.3}, {:.3}, {:.3}, {:.3}]", v.x, v.y, v.z, v.w)
        };
        println!(
            "    [{}, {}], // {}: r {:.2} (x), {:.2} (y)",
            row(2 * k),
            row(2 * k + 1),
            JOINT_NAMES[jt],
            r[0],
            r[1]
        );
    }
    println!("];");
    println!("mean pose of the performer minus the reference's, px (frame-weighted):");
    for (j, name) in JOINT_NAMES.iter().enumerate() {
        let [x, y] = offset_sum[j].map(|s| s / frames as f64);
        println!("  {name:>14} {x:+6.1} {y:+6.1}");
    }
    Ok(())
}
