//! Fits the procedural performer's trunk coupling (`TRUNK_FROM_WRISTS_PX` in
//! `core/src/synthesis/procedural.rs`) to a reference generator's motion: how far the nose,
//! the neck and each shoulder move per pixel that each wrist moves, the way the reference's
//! players do it.
//!
//! The reference is a folder of motion files, as `pianist compare --save-b DIR` writes them
//! (the authors' model on the ASAP performances). Per performance every coordinate is taken
//! relative to its mean, then each trunk coordinate is regressed on the four wrist coordinates
//! (left x, left y, right x, right y) over all frames of all performances: ordinary least
//! squares, a 4x4 normal-equation solve. Only these second-order statistics of the reference
//! leave the folder, as 32 printed numbers; no frame of it is used for anything else.
//!
//! ```sh
//! pianist compare ../shared/data/asap --a embedded \
//!     --b chainer:../shared/data/skeleton-pianist-2019/model.npz --save-b ref
//! cargo run --release --example fit_performer -- ref
//! ```

use std::path::{Path, PathBuf};

use glam::{DMat4, DVec4};
use pianist_core::io::motion::read_motion_json;
use pianist_core::skeleton::{joint, JOINT_NAMES};

/// The trunk joints the coupling moves, in the table's order.
const TRUNK: [usize; 4] = [
    joint::NOSE,
    joint::NECK,
    joint::RIGHT_SHOULDER,
    joint::LEFT_SHOULDER,
];

/// Every `*.json` below `dir` that is not a raw (`*.raw.json`) file.
fn smoothed_motion_files(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            smoothed_motion_files(&path, out)?;
        } else {
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.ends_with(".json") && !name.ends_with(".raw.json") {
                out.push(path);
            }
        }
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args()
        .nth(1)
        .ok_or("usage: fit_performer REFERENCE_MOTION_DIR")?;
    let mut files = Vec::new();
    smoothed_motion_files(Path::new(&dir), &mut files)?;
    files.sort();
    if files.is_empty() {
        return Err(format!("no motion .json files below {dir}").into());
    }
    let mut xtx = DMat4::ZERO;
    let mut xty = [DVec4::ZERO; 8];
    let mut yy = [0.0f64; 8];
    let mut frames = 0usize;
    for file in &files {
        let clip = read_motion_json(file)?;
        let rows: Vec<(DVec4, [f64; 8])> = clip
            .frames
            .iter()
            .filter(|f| f.all_valid())
            .map(|f| {
                let j = f.pose.joints;
                let w = DVec4::new(
                    j[joint::LEFT_WRIST][0] as f64,
                    j[joint::LEFT_WRIST][1] as f64,
                    j[joint::RIGHT_WRIST][0] as f64,
                    j[joint::RIGHT_WRIST][1] as f64,
                );
                let mut t = [0.0; 8];
                for (k, &jt) in TRUNK.iter().enumerate() {
                    t[2 * k] = j[jt][0] as f64;
                    t[2 * k + 1] = j[jt][1] as f64;
                }
                (w, t)
            })
            .collect();
        if rows.is_empty() {
            continue;
        }
        let n = rows.len() as f64;
        let mean_w = rows.iter().map(|r| r.0).sum::<DVec4>() / n;
        let mut mean_t = [0.0; 8];
        for r in &rows {
            for (m, v) in mean_t.iter_mut().zip(r.1) {
                *m += v / n;
            }
        }
        for (w, t) in rows {
            let w = w - mean_w;
            let tc: [f64; 8] = std::array::from_fn(|c| t[c] - mean_t[c]);
            xtx += DMat4::from_cols(w * w.x, w * w.y, w * w.z, w * w.w);
            for c in 0..8 {
                xty[c] += w * tc[c];
                yy[c] += tc[c] * tc[c];
            }
        }
        frames += clip.frames.len();
    }
    let inverse = xtx.inverse();
    let coefficients: Vec<DVec4> = xty.iter().map(|&b| inverse * b).collect();
    println!(
        "{} performances, {} frames of {dir}; trunk displacement per px of wrist displacement",
        files.len(),
        frames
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
    Ok(())
}
