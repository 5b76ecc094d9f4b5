//! Fits the procedural performer's `TRUNK_OWN_GAIN`, `TRUNK_FROM_MUSIC`, `MUSIC_NEUTRAL`,
//! `WRIST_SLOW_GAIN` and `WRIST_FROM_MUSIC` (`core/src/synthesis/procedural.rs`) to a
//! reference generator's motion, from statistics of that motion only: how the reference's
//! head, shoulders and wrists go with the music's slow means ([`MusicMeans`]) over and above
//! the performer's own.
//!
//! Per performance every series is taken relative to its mean; then each of the reference's
//! eight trunk coordinates is regressed on the performer's own trunk coordinate and the six
//! means, over all frames of all performances: ordinary least squares, a 7x7 normal-equation
//! solve (hand-written: `core` has no linear-algebra crate beyond glam's 4x4). Each of the
//! four wrist coordinates is regressed the same way on the slow part of the performer's own
//! ([`SlowPart`]) and the six means, less the faster rest of its own over the boost (the
//! performer keeps that rest whole). The gains printed are the fit's times
//! `TRUNK_MUSIC_BOOST` and `WRIST_MUSIC_BOOST`. One pass, on the performer's motion with the
//! tables at rest (own gains all 1, music gains all 0), as the tables in the source were
//! fitted; refitted on the final performer the trunk's x gains come back to within 0.01, the
//! neck's and right shoulder's y gains lower (0.37 for 0.57 and 0.59: the 3-D body's fixed
//! bones tie the trunk's heights together). Only these sums leave the folders, as printed
//! numbers; no frame of the reference is used for anything else. The mean pose moves with
//! the tables; `fit_performer` then gives `NEUTRAL_CORRECTION_PX`.
//!
//! ```sh
//! pianist compare ../shared/data/asap --a embedded \
//!     --b chainer:../shared/data/skeleton-pianist-2019/model.npz --save-b ref
//! pianist compare ../shared/data/asap --a procedural --b motion:ref --save-a performer
//! cargo run --release --example fit_trunk_music -- ref performer ../shared/data/asap
//! ```

#[path = "common/motion_files.rs"]
mod motion_files;

use std::path::Path;

use motion_files::smoothed_motion_files;
use pianist_core::input::frames::frames_from_notes;
use pianist_core::input::piece::{load_piece, PieceOptions};
use pianist_core::io::motion::read_motion_json;
use pianist_core::skeleton::JOINT_NAMES;
use pianist_core::synthesis::music_means::{
    music_frame, MusicMeans, MUSIC_MEAN_COUNT, MUSIC_MEAN_NAMES,
};
use pianist_core::synthesis::procedural::{
    SlowPart, MUSIC_NEUTRAL, TRUNK_JOINTS, TRUNK_MUSIC_BOOST, WRIST_JOINTS, WRIST_MUSIC_BOOST,
    WRIST_SLOW_NEUTRAL_PX,
};

/// Unknowns of each regression: the own coordinate (or its slow part) and the six means.
const N: usize = 1 + MUSIC_MEAN_COUNT;
/// Coordinates fitted: the trunk's 8, then the wrists' 4.
const C: usize = 2 * (TRUNK_JOINTS.len() + WRIST_JOINTS.len());
/// The first wrist coordinate.
const FIRST_WRIST: usize = 2 * TRUNK_JOINTS.len();

/// A motion file's fitted coordinates per frame (`[joint x, joint y]` in `TRUNK_JOINTS`,
/// then `WRIST_JOINTS` order).
fn coordinates(path: &Path) -> Result<Vec<[f64; C]>, Box<dyn std::error::Error>> {
    let clip = read_motion_json(path)?;
    let mut out: Vec<[f64; C]> = Vec::with_capacity(clip.frames.len());
    for frame in &clip.frames {
        if frame.all_valid() {
            let mut row = [0.0; C];
            for (k, &j) in TRUNK_JOINTS.iter().chain(&WRIST_JOINTS).enumerate() {
                for c in 0..2 {
                    row[2 * k + c] = f64::from(frame.pose.joints[j][c]);
                }
            }
            out.push(row);
        } else if let Some(&last) = out.last() {
            out.push(last);
        }
    }
    Ok(out)
}

/// The mean of each column.
fn column_means<const W: usize>(rows: &[[f64; W]]) -> [f64; W] {
    let mut m = [0.0; W];
    for row in rows {
        for (mc, v) in m.iter_mut().zip(row) {
            *mc += v / rows.len() as f64;
        }
    }
    m
}

/// Solves `a x = b` by Gaussian elimination with partial pivoting; `None` if singular.
fn solve(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
    for col in 0..N {
        let pivot = (col..N).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        let pivot_row = a[col];
        for row in col + 1..N {
            let f = a[row][col] / pivot_row[col];
            for (v, p) in a[row][col..].iter_mut().zip(&pivot_row[col..]) {
                *v -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; N];
    for row in (0..N).rev() {
        let tail: f64 = (row + 1..N).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - tail) / a[row][row];
    }
    Some(x)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let (Some(reference_dir), Some(performer_dir), Some(midi_dir)) =
        (args.next(), args.next(), args.next())
    else {
        return Err(
            "usage: fit_trunk_music REFERENCE_MOTION_DIR PERFORMER_MOTION_DIR MIDI_DIR".into(),
        );
    };
    let mut files = Vec::new();
    smoothed_motion_files(Path::new(&reference_dir), &mut files)?;
    files.sort();
    if files.is_empty() {
        return Err(format!("no motion .json files below {reference_dir}").into());
    }
    let mut xtx = [[[0.0f64; N]; N]; C];
    let mut xty = [[0.0f64; N]; C];
    let mut music_sum = [0.0f64; MUSIC_MEAN_COUNT];
    let mut slow_sum = [0.0f64; C - FIRST_WRIST];
    let (mut frames, mut pairs) = (0usize, 0usize);
    for file in &files {
        let relative = file.strip_prefix(&reference_dir)?;
        let performer_file = Path::new(&performer_dir).join(relative);
        let midi = Path::new(&midi_dir).join(relative).with_extension("mid");
        let reference = coordinates(file)?;
        let performer = coordinates(&performer_file)
            .map_err(|e| format!("{}: {e}", performer_file.display()))?;
        let n = reference.len().min(performer.len());
        if n < 2 {
            continue;
        }
        let piece = load_piece(&midi, &PieceOptions::default())
            .map_err(|e| format!("{}: {e}", midi.display()))?;
        let inputs = frames_from_notes(&piece.performance.notes, &piece.beats, n);
        let mut means = MusicMeans::default();
        let music: Vec<[f64; MUSIC_MEAN_COUNT]> = (0..n)
            .map(|t| {
                means.step(music_frame(&inputs[t], &inputs[t + 1..]));
                means.values().map(f64::from)
            })
            .collect();
        pairs += 1;
        frames += n;
        let (mean_ref, mean_perf) = (column_means(&reference[..n]), column_means(&performer[..n]));
        let mean_music = column_means(&music);
        for (s, m) in music_sum.iter_mut().zip(mean_music) {
            *s += m * n as f64;
        }
        // The slow part of each of the performer's wrists, and its mean.
        let mut slow_parts = WRIST_JOINTS.map(|_| None::<SlowPart>);
        let slow: Vec<[f64; C]> = performer[..n]
            .iter()
            .map(|row| {
                let mut out = *row;
                for (h, part) in slow_parts.iter_mut().enumerate() {
                    let c = FIRST_WRIST + 2 * h;
                    let xy = [row[c] as f32, row[c + 1] as f32];
                    let s = part.get_or_insert(SlowPart::at(xy)).step(xy);
                    out[c] = f64::from(s[0]);
                    out[c + 1] = f64::from(s[1]);
                }
                out
            })
            .collect();
        let mean_slow = column_means(&slow);
        for (s, m) in slow_sum.iter_mut().zip(&mean_slow[FIRST_WRIST..]) {
            *s += m * n as f64;
        }
        let wrist_boost = f64::from(WRIST_MUSIC_BOOST);
        for t in 0..n {
            let m: [f64; MUSIC_MEAN_COUNT] = std::array::from_fn(|f| music[t][f] - mean_music[f]);
            for c in 0..C {
                let own = performer[t][c] - mean_perf[c];
                let (x0, kept_whole) = if c < FIRST_WRIST {
                    (own, 0.0)
                } else {
                    let slow = slow[t][c] - mean_slow[c];
                    (slow, (own - slow) / wrist_boost)
                };
                let mut x = [x0; N];
                x[1..].copy_from_slice(&m);
                let y = reference[t][c] - mean_ref[c] - kept_whole;
                for i in 0..N {
                    for j in 0..N {
                        xtx[c][i][j] += x[i] * x[j];
                    }
                    xty[c][i] += x[i] * y;
                }
            }
        }
    }
    if pairs == 0 {
        return Err("no performance long enough in both folders".into());
    }
    let mut own_gain = [[0.0f64; 2]; C / 2];
    let mut from_music = [[[0.0f64; MUSIC_MEAN_COUNT]; 2]; C / 2];
    for c in 0..C {
        let boost = f64::from(if c < FIRST_WRIST {
            TRUNK_MUSIC_BOOST
        } else {
            WRIST_MUSIC_BOOST
        });
        let x = solve(xtx[c], xty[c]).ok_or("the normal equations are singular")?;
        own_gain[c / 2][c % 2] = boost * x[0];
        for f in 0..MUSIC_MEAN_COUNT {
            from_music[c / 2][c % 2][f] = boost * x[1 + f];
        }
    }
    println!(
        "{pairs} performances, {frames} frames; least squares times {TRUNK_MUSIC_BOOST:.2} \
         (TRUNK_MUSIC_BOOST) and {WRIST_MUSIC_BOOST:.2} (WRIST_MUSIC_BOOST)"
    );
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.3}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let joints: Vec<usize> = TRUNK_JOINTS.iter().chain(&WRIST_JOINTS).copied().collect();
    let trunk = 0..TRUNK_JOINTS.len();
    let wrists = TRUNK_JOINTS.len()..joints.len();
    for (own_name, music_name, rows) in [
        ("TRUNK_OWN_GAIN", "TRUNK_FROM_MUSIC", trunk),
        ("WRIST_SLOW_GAIN", "WRIST_FROM_MUSIC", wrists),
    ] {
        let count = rows.len();
        println!("pub const {own_name}: [[f32; 2]; {count}] = [");
        for k in rows.clone() {
            println!("    [{}], // {}", fmt(&own_gain[k]), JOINT_NAMES[joints[k]]);
        }
        println!("];");
        println!("(columns: {})", MUSIC_MEAN_NAMES.join(", "));
        println!("pub const {music_name}: [[[f32; MUSIC_MEAN_COUNT]; 2]; {count}] = [");
        for k in rows {
            println!("    // {}", JOINT_NAMES[joints[k]]);
            println!(
                "    [[{}], [{}]],",
                fmt(&from_music[k][0]),
                fmt(&from_music[k][1])
            );
        }
        println!("];");
    }
    let neutral = music_sum.map(|s| s / frames as f64);
    println!(
        "pub const MUSIC_NEUTRAL: [f32; MUSIC_MEAN_COUNT] = [{}];",
        fmt(&neutral)
    );
    println!("(in force: MUSIC_NEUTRAL {:?})", MUSIC_NEUTRAL);
    let slow_neutral = slow_sum.map(|s| s / frames as f64);
    println!(
        "pub const WRIST_SLOW_NEUTRAL_PX: [[f32; 2]; 2] = [[{}], [{}]];",
        fmt(&slow_neutral[..2]),
        fmt(&slow_neutral[2..])
    );
    println!(
        "(in force: WRIST_SLOW_NEUTRAL_PX {:?})",
        WRIST_SLOW_NEUTRAL_PX
    );
    Ok(())
}
