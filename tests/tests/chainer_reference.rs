//! The authors' published Chainer model, run through this project, against the outputs of
//! their own code (`../shared/data/skeleton-pianist-2019/reference`).

use std::path::{Path, PathBuf};

use pianist_core::generate::{
    generate, smooth_zero_padded, GenerateOptions, COMPAT_2019_SMOOTH_HALF_WIDTH,
};
use pianist_core::input::frames::Framing;
use pianist_core::input::midi::TrackSelection;
use pianist_core::input::piece::{load_piece, PieceOptions};
use pianist_core::input::window::MetricMode;
use pianist_core::network::file::PianistModel;
use pianist_core::skeleton::Pose;

/// `path` when it exists; else `None` through [`pianist_tests::skip_unless_ci`] (a panic
/// under CI=true).
fn required(path: PathBuf, what: &str) -> Option<PathBuf> {
    if path.exists() {
        return Some(path);
    }
    pianist_tests::skip_unless_ci(format!("{}: {what} missing", path.display()));
    None
}

fn data_dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/skeleton-pianist-2019");
    required(
        dir.join("model.npz"),
        "the authors' model and reference outputs are",
    )?;
    Some(dir)
}

/// The Python of the Chainer 3 venv (`tests/reference/chainer3_forward.py`'s docstring):
/// `$PIANIST_CHAINER3_PYTHON`, else `../venvs/chainer3/bin/python` beside the checkout.
fn chainer3_python() -> Option<PathBuf> {
    let path = std::env::var_os("PIANIST_CHAINER3_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../venvs/chainer3/bin/python")
        });
    required(
        path,
        "the Chainer 3 + pretty_midi 0.2.8 venv (set PIANIST_CHAINER3_PYTHON) is",
    )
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

/// A piece read as the authors' code reads it: first instrument, their framing, no metric
/// input (what `--compat-2019` reads).
fn compat_piece(midi: &Path) -> pianist_core::input::piece::Piece {
    let options = PieceOptions {
        selection: TrackSelection::FirstInstrument,
        no_metric: true,
        framing: Framing::Authors2019,
        ..Default::default()
    };
    load_piece(midi, &options).unwrap()
}

/// The multi-track test files (`tests/reference/make_multitrack_midi.py`) and their
/// `.roll.json` from pretty_midi 0.2.8 (`chainer3_forward.py --midi ... --roll-out`).
fn multitrack_files() -> Vec<(String, PathBuf, serde_json::Value)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("reference/multitrack");
    let mut out: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mid"))
        .map(|midi| {
            let name = midi.file_stem().unwrap().to_string_lossy().into_owned();
            let json = dir.join(format!("{name}.roll.json"));
            let text = std::fs::read_to_string(&json)
                .unwrap_or_else(|e| panic!("{}: {e}", json.display()));
            (name, midi, serde_json::from_str(&text).unwrap())
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(out.len(), 5, "the files of make_multitrack_midi.py");
    out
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
        assert_outputs_equal(&name, &model, &compat_piece(&midi), &reference);
    }
}

/// Our `--compat-2019` outputs of a piece against the authors' in `reference`
/// (`raw_eval.npy`, `smoothed_eval.npy`, `pixels_eval.npy`): as many rows, raw and smoothed
/// within 1e-4 on every row, pixels within 1.
fn assert_outputs_equal(
    name: &str,
    model: &PianistModel,
    piece: &pianist_core::input::piece::Piece,
    reference: &Path,
) {
    let n = piece.frames.len();
    let raw_options = GenerateOptions {
        metric: MetricMode::Off,
        smooth: false,
        compat_2019: true,
        ..Default::default()
    };
    let raw = generate(model, &piece.frames, &raw_options);
    let (shape, expected) = npy(&reference.join("raw_eval.npy"));
    assert_eq!(shape, [n as u64 - 60, 16], "{name}: raw rows");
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
    assert_eq!(shape, [n as u64, 8, 2], "{name}: pixel rows");
    let mut max_px = 0.0f64;
    for f in 0..n {
        let px = plane.to_pixels(&smooth[f]);
        for j in 0..8 {
            for c in 0..2 {
                max_px = max_px
                    .max((px.joints[j][c].trunc() as f64 - expected[(f * 8 + j) * 2 + c]).abs());
            }
        }
    }
    eprintln!("{name}: pixels max abs diff {max_px}");
    assert!(max_px <= 1.0, "{name}: pixels differ by {max_px}");
}

/// Format-1 and multi-track files (other tracks ending later, a meta-only track, tempo outside
/// track 0, a drum track first, unreleased, zero-length and sub-frame notes at the end, a
/// note-off behind the end-of-track event): our first instrument, frame count and piano roll
/// equal pretty_midi 0.2.8's `instruments[0]` read by the authors' framing. Needs no weights.
#[test]
fn multitrack_frame_count_and_piano_roll_equal_pretty_midis() {
    for (name, midi, expected) in multitrack_files() {
        let piece = compat_piece(&midi);
        assert_eq!(
            piece.performance.notes.len() as u64,
            expected["notes"].as_u64().unwrap(),
            "{name}: notes of the first instrument"
        );
        let n = expected["frames"].as_u64().unwrap() as usize;
        assert_eq!(piece.frames.len(), n, "{name}: frame count");
        let mut roll = vec![[false; 128]; n];
        for run in expected["runs"].as_array().unwrap() {
            let run: Vec<usize> = run
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap() as usize)
                .collect();
            for frame in &mut roll[run[1]..run[2]] {
                frame[run[0]] = true;
            }
        }
        for (f, (ours, theirs)) in piece.frames.iter().zip(&roll).enumerate() {
            for (pitch, &down) in theirs.iter().enumerate() {
                assert_eq!(
                    ours.keys_down.contains(pitch as u8),
                    down,
                    "{name}: pitch {pitch} frame {f}"
                );
            }
        }
    }
}

/// The multi-track files through the authors' whole pipeline (pretty_midi, their network in
/// Chainer 3, smoothing, pixels; run here by `chainer3_forward.py --midi`, since the weights'
/// outputs may not be committed) against ours, as the shared pieces are compared.
#[test]
fn multitrack_outputs_equal_the_authors_pipeline() {
    let Some(dir) = data_dir() else { return };
    let Some(python) = chainer3_python() else {
        return;
    };
    let files = multitrack_files();
    let out = tempfile::tempdir().unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("reference/chainer3_forward.py");
    let status = std::process::Command::new(&python)
        .arg(&script)
        .arg("--midi")
        .args(files.iter().map(|f| &f.1))
        .arg("--out-dir")
        .arg(out.path())
        .arg("--data")
        .arg(&dir)
        .status()
        .unwrap_or_else(|e| panic!("{}: {e}", python.display()));
    assert!(status.success(), "{} failed: {status}", script.display());
    let model =
        PianistModel::load_spec(&format!("chainer:{}", dir.join("model.npz").display())).unwrap();
    for (name, midi, _) in files {
        assert_outputs_equal(&name, &model, &compat_piece(&midi), &out.path().join(&name));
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
