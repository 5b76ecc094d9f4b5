//! The authors' published Chainer model, run through this project, against the outputs of
//! their own code (`../shared/data/skeleton-pianist-2019/reference`).

use std::path::{Path, PathBuf};

use pianist_core::generate::{
    generate, smooth_zero_padded, GenerateOptions, COMPAT_2019_SMOOTH_HALF_WIDTH,
};
use pianist_core::input::midi::TrackSelection;
use pianist_core::input::piece::{load_piece, PieceOptions};
use pianist_core::input::window::MetricMode;
use pianist_core::network::file::PianistModel;
use pianist_core::skeleton::Pose;

fn data_dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/skeleton-pianist-2019");
    if dir.join("model.npz").exists() {
        return Some(dir);
    }
    pianist_tests::skip_unless_ci(format!(
        "{}: the authors' model and reference outputs are missing",
        dir.display()
    ));
    None
}

fn npy(path: &Path) -> (Vec<u64>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let file = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = file.shape().to_vec();
    let values = match file.dtype() {
        npyz::DType::Plain(t) if t.type_char() == npyz::TypeChar::Float => file
            .into_vec::<f32>()
            .unwrap()
            .into_iter()
            .map(f64::from)
            .collect(),
        _ => {
            let file = npyz::NpyFile::new(&bytes[..]).unwrap();
            file.into_vec::<i32>()
                .unwrap()
                .into_iter()
                .map(f64::from)
                .collect()
        }
    };
    (shape, values)
}

/// Largest |ours - reference| over frames `30..n-30` (reference row k = frame k + 30), and the
/// frame where it is.
fn max_diff(ours: &[Pose], reference: &[f64], skip: impl Fn(usize) -> bool) -> (f64, usize) {
    let n = ours.len();
    let mut worst = (0.0f64, 0usize);
    for k in 0..n - 60 {
        if skip(k + 30) {
            continue;
        }
        for (v, value) in ours[k + 30].to_interleaved().iter().enumerate() {
            let d = (*value as f64 - reference[k * 16 + v]).abs();
            if d > worst.0 {
                worst = (d, k + 30);
            }
        }
    }
    worst
}

/// A piece read as the authors' code reads it: first instrument, no metric input.
fn compat_piece(midi: &Path) -> pianist_core::input::piece::Piece {
    let options = PieceOptions {
        selection: TrackSelection::FirstInstrument,
        no_metric: true,
        ..Default::default()
    };
    load_piece(midi, &options).unwrap()
}

fn pieces(dir: &Path) -> Vec<(String, PathBuf, PathBuf)> {
    let mut out: Vec<_> = std::fs::read_dir(dir.join("reference"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|r| {
            let name = r.file_name().unwrap().to_string_lossy().into_owned();
            let midi = dir.join("example").join(format!("{name}.mid"));
            (name, midi, r)
        })
        .collect();
    out.sort();
    assert_eq!(out.len(), 4);
    out
}

#[test]
fn piano_roll_equals_the_authors() {
    let Some(dir) = data_dir() else { return };
    for (name, midi, reference) in pieces(&dir) {
        let piece = compat_piece(&midi);
        let (shape, roll) = npy(&reference.join("pianoroll.npy"));
        let n = shape[1] as usize;
        assert_eq!(piece.frames.len(), n, "{name}: frame count");
        for pitch in 0..128 {
            for f in 0..n {
                let ours = piece.frames[f].keys_down.contains(pitch as u8);
                assert_eq!(
                    ours,
                    roll[pitch * n + f] > 0.5,
                    "{name}: pitch {pitch} frame {f}"
                );
            }
        }
    }
}

/// Raw output on every row (silent stretches included) to 1e-4, the 7-frame smoothing and the
/// truncated pixels. Measured with Chainer's float32 order (`chainer_forward`): Bach 5.8e-6,
/// Beethoven 2.2e-5, Mozart 8.1e-6, song_wo_words 6.8e-5 (frame 45, in its silent opening,
/// where an order-agnostic float64 run is 3.4e-4 away).
#[test]
fn raw_smoothed_and_pixel_output_equal_the_authors() {
    let Some(dir) = data_dir() else { return };
    let model =
        PianistModel::load_spec(&format!("chainer:{}", dir.join("model.npz").display())).unwrap();
    for (name, midi, reference) in pieces(&dir) {
        let piece = compat_piece(&midi);
        let n = piece.frames.len();
        let raw_options = GenerateOptions {
            metric: MetricMode::Off,
            smooth: false,
            compat_2019: true,
            ..Default::default()
        };
        let raw = generate(&model, &piece.frames, &raw_options);
        let (shape, expected) = npy(&reference.join("raw_eval.npy"));
        assert_eq!(shape, [n as u64 - 60, 16]);
        let (diff, frame) = max_diff(&raw, &expected, |_| false);
        eprintln!("{name}: raw max abs diff {diff:e} (frame {frame})");
        assert!(
            diff < 1e-4,
            "{name}: raw differs by {diff} at frame {frame}"
        );

        // The authors' 7-frame zero-padded smoothing over the frames their script covers.
        let mut smooth = raw.clone();
        let inner = smooth_zero_padded(&raw[30..n - 30], COMPAT_2019_SMOOTH_HALF_WIDTH);
        smooth[30..n - 30].copy_from_slice(&inner);
        let (_, expected) = npy(&reference.join("smoothed_eval.npy"));
        let (diff, frame) = max_diff(&smooth, &expected, |_| false);
        eprintln!("{name}: smoothed max abs diff {diff:e} (frame {frame})");
        assert!(
            diff < 1e-4,
            "{name}: smoothed differs by {diff} at frame {frame}"
        );

        let plane = model.image_plane();
        let (shape, expected) = npy(&reference.join("pixels_eval.npy"));
        assert_eq!(shape, [n as u64, 8, 2]);
        let mut max_px = 0.0f64;
        for f in 0..n {
            let px = plane.to_pixels(&smooth[f]);
            for j in 0..8 {
                for c in 0..2 {
                    max_px = max_px.max(
                        (px.joints[j][c].trunc() as f64 - expected[(f * 8 + j) * 2 + c]).abs(),
                    );
                }
            }
        }
        eprintln!("{name}: pixels max abs diff {max_px}");
        assert!(max_px <= 1.0, "{name}: pixels differ by {max_px}");
    }
}

/// What the authors' script really computes (Chainer's train mode: BatchNorm on each window's
/// own statistics) to 1e-3 outside silent windows, as the issue asks, and to 1e-4 on every row.
/// Measured: Bach 1.7e-5, Beethoven 2.2e-5, Mozart 2.3e-6, song_wo_words 5e-5 on every row.
/// Before NumPy's summation order was followed, Beethoven was 1.06e-3 and song_wo_words 4.4e-3
/// away: a quiet window's variance nearly cancels, so its float32 rounding shows.
#[test]
fn per_window_batch_norm_equals_what_the_authors_script_computes() {
    let Some(dir) = data_dir() else { return };
    let mut model =
        PianistModel::load_spec(&format!("chainer:{}", dir.join("model.npz").display())).unwrap();
    model.net.batch_norm_per_window = true;
    for (name, midi, reference) in pieces(&dir) {
        let piece = compat_piece(&midi);
        let raw = generate(
            &model,
            &piece.frames,
            &GenerateOptions {
                metric: MetricMode::Off,
                smooth: false,
                compat_2019: true,
                ..Default::default()
            },
        );
        let (_, expected) = npy(&reference.join("raw_train.npy"));
        // A silent window's variance is rounding noise; skip those rows and the 5 s after one
        // while the LSTM still carries it, for the bound.
        let silent: Vec<bool> = (0..piece.frames.len())
            .map(|f| {
                (f.saturating_sub(30)..(f + 30).min(piece.frames.len()))
                    .all(|g| piece.frames[g].keys_down.is_empty())
            })
            .collect();
        let skip = |f: usize| silent[f.saturating_sub(150)..=f].iter().any(|&s| s);
        let (diff, frame) = max_diff(&raw, &expected, skip);
        eprintln!("{name}: per-window BatchNorm max abs diff {diff:e} outside silent windows (frame {frame})");
        assert!(
            diff < 1e-3,
            "{name}: per-window output differs by {diff} at frame {frame}"
        );
        let (diff, frame) = max_diff(&raw, &expected, |_| false);
        eprintln!(
            "{name}: per-window BatchNorm max abs diff {diff:e} on every row (frame {frame})"
        );
        assert!(
            diff < 1e-4,
            "{name}: per-window output differs by {diff} at frame {frame} (every row)"
        );
    }
}
