//! Hostile input end to end (issue 11, part 4): every class refused by the `pianist` binary
//! with one printable line naming the file, a non-zero exit, no output and no temporary file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use pianist_core::hostile;

fn pianist(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pianist"))
        .args(args)
        .output()
        .expect("the pianist binary runs")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn example_midi(dir: &Path, name: &str, seconds: f64) -> PathBuf {
    let piece = pianist_core::synthesis::compose::compose(5, seconds);
    let path = dir.join(name);
    std::fs::write(
        &path,
        pianist_core::synthesis::compose::to_midi_bytes(&piece),
    )
    .unwrap();
    path
}

/// Names of the files in `dir` (to find temporary files left behind).
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// A failed run: status 1 or 2, one printable line on stderr containing every one of `needles`,
/// no `out` file, no `.tmp` file in `out`'s directory.
fn assert_refused(out: &Output, needles: &[&str], out_file: &Path) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let code = out.status.code();
    assert!(
        matches!(code, Some(1) | Some(2)),
        "exit {code:?} expected 1 or 2: {stderr}"
    );
    let line = stderr.strip_suffix('\n').unwrap_or(&stderr);
    assert!(
        !line.contains('\n') && !line.chars().any(|c| c.is_control()),
        "one printable line expected: {stderr:?}"
    );
    for n in needles {
        assert!(stderr.contains(n), "'{stderr}' should contain '{n}'");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out_file.exists(), "no output may be written on failure");
    let dir = out_file.parent().unwrap();
    assert!(
        !names(dir).iter().any(|n| n.ends_with(".tmp")),
        "temporary file left: {:?}",
        names(dir)
    );
    stderr
}

#[test]
fn overlong_midi_is_refused_quickly_with_the_flag_to_raise_the_limit() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.json");
    let maximal = dir.path().join("maximal.mid");
    let bytes = hostile::maximal_delta_midi();
    assert!(bytes.len() < 300, "{} bytes", bytes.len());
    std::fs::write(&maximal, &bytes).unwrap();
    let day = dir.path().join("day.mid");
    let bytes = hostile::note_after_hours(24.0);
    assert!(bytes.len() < 64, "{} bytes", bytes.len());
    std::fs::write(&day, &bytes).unwrap();
    for file in [&maximal, &day] {
        let started = Instant::now();
        let result = pianist(&["generate", s(file), "--out", s(&out)]);
        assert!(started.elapsed() < Duration::from_secs(10), "slow refusal");
        assert_refused(&result, &[s(file), "--max-minutes", "maximum of 120"], &out);
    }
    // The limit is a flag: a short piece is refused under a tiny limit, accepted by default.
    let short = example_midi(dir.path(), "short.mid", 6.0);
    let result = pianist(&[
        "generate",
        s(&short),
        "--max-minutes",
        "0.05",
        "--generator",
        "procedural",
        "--out",
        s(&out),
    ]);
    assert_refused(&result, &["short.mid", "maximum of 0.05 min"], &out);
    let result = pianist(&[
        "generate",
        s(&short),
        "--generator",
        "procedural",
        "--out",
        s(&out),
    ]);
    assert!(result.status.success(), "{result:?}");
}

#[test]
fn model_files_with_huge_sizes_or_nan_weights_are_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let midi = example_midi(dir.path(), "piece.mid", 3.0);
    let out = dir.path().join("out.json");
    for (name, bytes, needle) in [
        (
            "huge.safetensors",
            hostile::model_file(1 << 40, 128, 10, false),
            "layer size above",
        ),
        (
            "wide.safetensors",
            hostile::model_file(4000, 4000, 10, false),
            "parameters but the file holds 10 values",
        ),
        (
            "overflow.safetensors",
            hostile::model_file(u64::MAX / 2, 128, 10, false),
            "not a Skeleton Pianist model",
        ),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).unwrap();
        let started = Instant::now();
        let result = pianist(&["generate", s(&midi), "--model", s(&path), "--out", s(&out)]);
        assert!(started.elapsed() < Duration::from_secs(20));
        assert_refused(&result, &[name, needle], &out);
    }
    // A real model with one NaN weight.
    let model = pianist_core::network::file::PianistModel::embedded_default();
    let mut bytes = model.to_bytes().unwrap();
    let n = bytes.len();
    bytes[n - 4..].copy_from_slice(&f32::NAN.to_le_bytes());
    let nan = dir.path().join("nan.safetensors");
    std::fs::write(&nan, bytes).unwrap();
    let result = pianist(&["generate", s(&midi), "--model", s(&nan), "--out", s(&out)]);
    assert_refused(&result, &["nan.safetensors", "non-finite"], &out);
}

#[test]
fn npz_headers_are_checked_before_unpacking() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("model.safetensors");
    let cases = [
        (
            "huge.npz",
            hostile::npz_bytes(&[(
                "conv_1/W",
                hostile::npy_bytes("<f4", false, &[1 << 20, 1 << 20, 4], &[0; 16]),
            )]),
            "more than 4194304 values",
        ),
        (
            "big.npz",
            // 2 GB declared (the case), 16 bytes present.
            hostile::npy_bytes("<f4", false, &[1 << 29], &[0; 16]),
            "more than 4194304 values",
        ),
        (
            "fortran.npz",
            hostile::npz_bytes(&[(
                "conv_1/W",
                hostile::npy_bytes("<f4", true, &[10, 1, 5, 5], &[0; 1000]),
            )]),
            "Fortran order",
        ),
        (
            "nan.npz",
            hostile::npz_bytes(&[(
                "conv_1/W",
                hostile::npy_bytes(
                    "<f4",
                    false,
                    &[2],
                    &[f32::NAN.to_le_bytes(), 1f32.to_le_bytes()].concat(),
                ),
            )]),
            "non-finite weight",
        ),
    ];
    for (name, bytes, needle) in cases {
        let bytes = if name == "big.npz" {
            hostile::npz_bytes(&[("linear_1/W", bytes)])
        } else {
            bytes
        };
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).unwrap();
        let result = pianist(&["import-chainer", s(&path), "--out", s(&out)]);
        assert_refused(&result, &[name, needle], &out);
    }
}

#[test]
fn out_naming_an_input_is_refused_and_the_input_kept() {
    let dir = tempfile::tempdir().unwrap();
    let midi = example_midi(dir.path(), "piece.mid", 3.0);
    let original = std::fs::read(&midi).unwrap();
    // The output as a hard link and as a symlink to the input.
    let hard = dir.path().join("hard.json");
    std::fs::hard_link(&midi, &hard).unwrap();
    let soft = dir.path().join("soft.json");
    std::os::unix::fs::symlink(&midi, &soft).unwrap();
    for out in [&hard, &soft] {
        let result = pianist(&[
            "generate",
            s(&midi),
            "--generator",
            "procedural",
            "--out",
            s(out),
        ]);
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert_eq!(result.status.code(), Some(1), "{stderr}");
        assert!(stderr.contains("the output is the input file"), "{stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1);
    }
    assert_eq!(std::fs::read(&midi).unwrap(), original);
    // The beat file as the output.
    let beats = dir.path().join("beats.json");
    std::fs::write(&beats, "0.0\t0.0\tdb\n0.5\t0.5\tb\n").unwrap();
    let result = pianist(&[
        "generate",
        s(&midi),
        "--beats",
        s(&beats),
        "--out",
        s(&dir.path().join(".").join("beats.json")),
    ]);
    assert_eq!(result.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&result.stderr).contains("the output is the input file"));
    // import-chainer onto its own input.
    let npz = dir.path().join("model.npz");
    std::fs::write(&npz, hostile::npz_bytes(&[])).unwrap();
    let before = std::fs::read(&npz).unwrap();
    let result = pianist(&["import-chainer", s(&npz), "--out", s(&npz)]);
    assert_eq!(result.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&result.stderr).contains("the output is the input file"));
    assert_eq!(std::fs::read(&npz).unwrap(), before);
}

/// Starts `args`, waits until a `.tmp` file appears in `dir`, sends `signal` (by the child's
/// id) and returns the exit code; asserts no temporary file is left.
fn interrupt_when_temp_appears(args: &[&str], dir: &Path, signal: &str) -> Option<i32> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_pianist"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut seen = false;
    while Instant::now() < deadline {
        if names(dir).iter().any(|n| n.ends_with(".tmp")) {
            seen = true;
            break;
        }
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(seen, "no temporary file appeared while {args:?} ran");
    let status = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let code = child.wait().unwrap().code();
    let left: Vec<String> = names(dir)
        .into_iter()
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(
        left.is_empty(),
        "temporary files left after {signal}: {left:?}"
    );
    code
}

#[test]
fn sigint_and_sigterm_remove_the_temporary_file() {
    let dir = tempfile::tempdir().unwrap();
    let midi = example_midi(dir.path(), "piece.mid", 40.0);
    let motion = dir.path().join("motion.json");
    let made = pianist(&[
        "generate",
        s(&midi),
        "--generator",
        "procedural",
        "--out",
        s(&motion),
    ]);
    assert!(made.status.success(), "{made:?}");
    let outdir = tempfile::tempdir().unwrap();
    let gif = outdir.path().join("video.gif");
    let args = ["render", s(&motion), "--midi", s(&midi), "--out", s(&gif)];
    assert_eq!(
        interrupt_when_temp_appears(&args, outdir.path(), "-INT"),
        Some(130)
    );
    assert!(!gif.exists());
    assert_eq!(
        interrupt_when_temp_appears(&args, outdir.path(), "-TERM"),
        Some(143)
    );
    assert!(!gif.exists());
}

#[test]
fn control_bytes_from_files_are_escaped_in_the_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let midi = example_midi(dir.path(), "piece.mid", 3.0);
    let out = dir.path().join("out.json");
    let beats = dir.path().join("beats.txt");
    std::fs::write(&beats, "0.0\t0.0\tdb\n0.5\t0.5\tb\x1b[2J\x07\n").unwrap();
    let result = pianist(&["generate", s(&midi), "--beats", s(&beats), "--out", s(&out)]);
    let stderr = assert_refused(&result, &["beats.txt:2", "\\u{1b}[2J"], &out);
    assert!(!stderr.contains('\x1b') && !stderr.contains('\x07'));
    // A file name with a newline and an ESC.
    let odd = dir.path().join("odd\nname\x1b.mid");
    std::fs::write(&odd, b"MThd").unwrap();
    let result = pianist(&["generate", s(&odd), "--out", s(&out)]);
    assert_refused(&result, &["odd\\nname\\u{1b}.mid"], &out);
}

#[test]
fn bad_training_options_are_refused_before_any_work_and_write_no_model() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("model.safetensors");
    for (flag, value, needle) in [
        ("--chunk-frames", "0", "--chunk-frames 0"),
        ("--batch-size", "0", "--batch-size 0"),
        ("--learning-rate", "NaN", "--learning-rate NaN"),
        ("--learning-rate", "-0.001", "--learning-rate -0.001"),
        (
            "--average-epochs",
            "2",
            "--average-epochs 2: expected at most --epochs (1)",
        ),
        ("--synthetic-seconds", "0", "--synthetic-seconds 0"),
        (
            "--synthetic-seconds",
            "1e9",
            "--synthetic-seconds 1000000000",
        ),
    ] {
        let started = Instant::now();
        let option = format!("{flag}={value}");
        let seconds = if flag == "--synthetic-seconds" {
            option.clone()
        } else {
            "--synthetic-seconds=5".to_owned()
        };
        let mut args = vec!["train", "--synthetic", "1", &seconds, "--epochs", "1"];
        if flag != "--synthetic-seconds" {
            args.push(&option);
        }
        args.extend(["--out", s(&out)]);
        let result = pianist(&args);
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{flag} {value}"
        );
        assert_refused(&result, &[needle], &out);
    }
}

#[test]
fn motion_files_with_absurd_fps_or_indices_are_refused_before_rendering() {
    let dir = tempfile::tempdir().unwrap();
    let midi = example_midi(dir.path(), "piece.mid", 3.0);
    let motion = dir.path().join("motion.json");
    assert!(pianist(&[
        "generate",
        s(&midi),
        "--generator",
        "procedural",
        "--out",
        s(&motion)
    ])
    .status
    .success());
    let text = std::fs::read_to_string(&motion).unwrap();
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    let out = dir.path().join("video.gif");
    let write = |name: &str, doc: &serde_json::Value| {
        let p = dir.path().join(name);
        std::fs::write(&p, doc.to_string()).unwrap();
        p
    };
    let mut tiny_fps = doc.clone();
    tiny_fps["fps"] = serde_json::json!(1e-300);
    let mut huge_index = doc.clone();
    let last = huge_index["frames"].as_array().unwrap().len() - 1;
    huge_index["frames"][last]["index"] = serde_json::json!(1i64 << 53);
    let mut long = doc.clone();
    long["frames"][last]["index"] = serde_json::json!(2_000_000);
    for (name, doc, needle) in [
        ("tiny_fps.json", &tiny_fps, "fps is"),
        ("huge_index.json", &huge_index, "beyond"),
        ("long.json", &long, "--max-frames"),
    ] {
        let path = write(name, doc);
        let started = Instant::now();
        let result = pianist(&["render", s(&path), "--midi", s(&midi), "--out", s(&out)]);
        assert!(started.elapsed() < Duration::from_secs(10), "{name}");
        let needles: &[&str] = if name == "long.json" {
            &[needle, "video.gif"]
        } else {
            &[name, needle]
        };
        assert_refused(&result, needles, &out);
    }
}
