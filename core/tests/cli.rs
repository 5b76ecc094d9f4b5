//! The `pianist` binary end to end: files written and read back, and every kind of bad input
//! giving one clear line, a non-zero exit and no output file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use pianist_core::io::motion::{read_motion_json, read_motion_jsonl};

fn pianist(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pianist"))
        .args(args)
        .output()
        .expect("the pianist binary runs")
}

/// Runs `pianist` and asserts that it succeeded, showing its stderr when it did not.
fn pianist_ok(args: &[&str]) -> Output {
    let out = pianist(args);
    assert!(
        out.status.success(),
        "pianist {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A small MIDI file from the built-in composer.
fn example_midi(dir: &Path, seconds: f64) -> PathBuf {
    let piece = pianist_core::synthesis::compose::compose(5, seconds);
    let path = dir.join("example.mid");
    std::fs::write(
        &path,
        pianist_core::synthesis::compose::to_midi_bytes(&piece),
    )
    .unwrap();
    path
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Asserts a failed run: non-zero exit, one line on stderr naming `names`, no `out` file.
fn assert_clean_failure(out: &Output, names: &str, out_file: &Path) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "expected failure, got success: {stderr}"
    );
    assert_eq!(
        stderr.trim_end().lines().count(),
        1,
        "one line expected: {stderr}"
    );
    assert!(stderr.contains(names), "'{stderr}' should name {names}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out_file.exists(), "no output may be written on failure");
}

/// Like [`assert_clean_failure`] for a failure found after the run started: progress lines may
/// come first, and the error is then the one last line.
fn assert_clean_failure_after_progress(out: &Output, names: &str, out_file: &Path) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "expected failure, got success: {stderr}"
    );
    let last = stderr.trim_end().lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error:"),
        "the last line is the error: {stderr}"
    );
    assert_eq!(
        stderr.matches("error:").count(),
        1,
        "one error line: {stderr}"
    );
    assert!(last.contains(names), "'{last}' should name {names}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out_file.exists(), "no output may be written on failure");
}

#[test]
fn generate_writes_json_csv_and_jsonl_for_every_frame() {
    let dir = tempfile::tempdir().unwrap();
    let midi = example_midi(dir.path(), 8.0);
    let perf = pianist_core::input::midi::read_midi_file(&midi, Default::default()).unwrap();
    let frames = perf.frame_count();
    let json = dir.path().join("out.json");
    pianist_ok(&["generate", s(&midi), "--out", s(&json)]);
    let clip = read_motion_json(&json).unwrap();
    assert_eq!(clip.frames.len(), frames);
    assert!(clip
        .frames
        .iter()
        .all(|f| f.pose.is_finite() && f.beat.is_some()));
    assert!((clip.frames[30].time_s - 1.0).abs() < 1e-9);

    let csv = dir.path().join("out.csv");
    pianist_ok(&[
        "generate",
        s(&midi),
        "--generator",
        "procedural",
        "--coords",
        "normalized",
        "--out",
        s(&csv),
    ]);
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.starts_with("index,time_s,beat,nose_x,nose_y"));
    assert_eq!(text.lines().count(), frames + 1);

    let jsonl = dir.path().join("out.jsonl");
    pianist_ok(&[
        "generate",
        s(&midi),
        "--no-metric",
        "--no-smooth",
        "--tempo",
        "90",
        "--out",
        s(&jsonl),
    ]);
    assert_eq!(read_motion_jsonl(&jsonl).unwrap().frames.len(), frames);
}

/// The avatar exports from the command line: the default model and the procedural performer,
/// each to `.bvh` and `.glb`, one animation frame per video frame, read back (the BVH's
/// hierarchy and motion lines, the GLB by gltf's validating reader); an unknown extension is
/// one clear line naming the file.
#[test]
fn generate_writes_bvh_and_glb_for_the_model_and_the_performer() {
    use pianist_core::body::rig::{RIG_JOINTS, RIG_JOINT_COUNT};
    let dir = tempfile::tempdir().unwrap();
    let midi = example_midi(dir.path(), 6.0);
    let frames = pianist_core::input::midi::read_midi_file(&midi, Default::default())
        .unwrap()
        .frame_count();
    for generator in ["model", "procedural"] {
        let bvh = dir.path().join(format!("{generator}.bvh"));
        let glb = dir.path().join(format!("{generator}.glb"));
        for out in [&bvh, &glb] {
            let run = pianist_ok(&[
                "generate",
                s(&midi),
                "--generator",
                generator,
                "--out",
                s(out),
            ]);
            let stderr = String::from_utf8_lossy(&run.stderr);
            // The model generator's default for 3-D outputs is the embedded 3-D model; the
            // performer writes its own 3-D body.
            let path = match generator {
                "model" => "3-D model embedded-3d",
                _ => "the performer's own 3-D body",
            };
            assert!(stderr.contains(path), "{stderr}");
        }

        let text = std::fs::read_to_string(&bvh).unwrap();
        let (hierarchy, motion) = text.split_once("MOTION\n").expect("a MOTION section");
        for joint in RIG_JOINTS {
            assert!(
                hierarchy.contains(&format!("JOINT {}\n", joint.name))
                    || hierarchy.contains(&format!("ROOT {}\n", joint.name)),
                "{generator}: no joint {} in the BVH",
                joint.name
            );
        }
        let mut lines = motion.lines();
        assert_eq!(lines.next(), Some(format!("Frames: {frames}").as_str()));
        assert!(lines.next().unwrap().starts_with("Frame Time: 0.0333333"));
        let rows: Vec<&str> = lines.collect();
        assert_eq!(
            rows.len(),
            frames,
            "{generator}: one BVH frame per video frame"
        );
        for row in &rows {
            let values: Vec<f64> = row.split_whitespace().map(|v| v.parse().unwrap()).collect();
            assert_eq!(values.len(), 6 + 3 * (RIG_JOINT_COUNT - 1));
            assert!(values.iter().all(|v| v.is_finite()));
        }

        let gltf = gltf::Gltf::open(&glb).expect("a valid GLB");
        assert_eq!(gltf.document.nodes().count(), RIG_JOINT_COUNT);
        let animation = gltf.document.animations().next().expect("an animation");
        let blob = gltf.blob.as_deref().expect("a BIN chunk");
        for channel in animation.channels() {
            let keys = channel
                .reader(|_| Some(blob))
                .read_inputs()
                .unwrap()
                .count();
            assert_eq!(keys, frames, "{generator}: one glTF key per video frame");
        }
    }

    // --body3d: every frame of the motion JSON carries the body, bones at the lift body's
    // lengths: the 3-D model's fitted body by default, the 2-D model's lifted on request.
    let json = dir.path().join("body.json");
    let run = pianist_ok(&["generate", s(&midi), "--body3d", "--out", s(&json)]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("body: 3-D model embedded-3d"), "{stderr}");
    let mut clips = vec![read_motion_json(&json).unwrap()];
    let run = pianist_ok(&[
        "generate",
        s(&midi),
        "--body3d",
        "--model",
        "embedded-2d",
        "--out",
        s(&json),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("2-D model embedded-2d lifted to 3-D"),
        "{stderr}"
    );
    clips.push(read_motion_json(&json).unwrap());
    let body = pianist_core::body::lift::LiftBody::rest();
    for frame in clips.iter().flat_map(|c| &c.frames) {
        let joints = frame.body_m.expect("a 3-D body in every frame").joints_m;
        for (j, parent) in pianist_core::body::PARENT3.iter().enumerate() {
            let Some(parent) = *parent else { continue };
            let length: f32 = (0..3)
                .map(|k| (joints[j][k] - joints[parent][k]).powi(2))
                .sum::<f32>()
                .sqrt();
            assert!((f64::from(length) - body.bone_length_m(j)).abs() < 1e-3);
        }
    }
    assert!(clips.iter().all(|c| c.frames.len() == frames));

    let bad = dir.path().join("out.fbx");
    let run = pianist(&["generate", s(&midi), "--out", s(&bad)]);
    assert_clean_failure(&run, "out.fbx", &bad);
}

/// `generate X.mid --out X.bvh` without `--model` runs the embedded 3-D model and says so; its
/// 2-D output is the fitted body's projection, which the BVH's bodies reproduce; a 2-D model
/// (`--model embedded-2d`) still goes through the lift.
#[test]
fn generate_bvh_uses_the_embedded_3d_model_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let midi = example_midi(dir.path(), 4.0);
    let bvh = dir.path().join("x.bvh");
    let run = pianist_ok(&["generate", s(&midi), "--out", s(&bvh)]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("3-D model embedded-3d, its joints fitted to the body's bones"),
        "{stderr}"
    );
    let text = std::fs::read_to_string(&bvh).unwrap();
    assert!(text.contains("MOTION\n"));
    let run = pianist_ok(&[
        "generate",
        s(&midi),
        "--model",
        "embedded-2d",
        "--out",
        s(&bvh),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("2-D model embedded-2d lifted to 3-D"),
        "{stderr}"
    );
    // --compat-2019 reproduces the authors' 2-D script: it refuses a 3-D model.
    let out = dir.path().join("compat.json");
    let run = pianist(&[
        "generate",
        s(&midi),
        "--compat-2019",
        "--model",
        "embedded-3d",
        "--out",
        s(&out),
    ]);
    assert_clean_failure(&run, "--compat-2019", &out);
}

/// `--compat-2019` on format-1 and multi-track files writes the authors' frame count (one row
/// per frame of pretty_midi's `instruments[0]`, `tests/reference/multitrack/*.roll.json`), not
/// one that runs to the end of another track: the two-track file wrote 4407 rows for
/// the authors' 4392.
#[test]
fn compat_2019_writes_the_authors_frame_count_on_multitrack_files() {
    let dir = tempfile::tempdir().unwrap();
    let reference = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/reference/multitrack");
    for name in ["two_tracks", "two_tracks_unreleased", "many_tracks"] {
        let json = reference.join(format!("{name}.roll.json"));
        let expected: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let midi = reference.join(format!("{name}.mid"));
        let out_file = dir.path().join(format!("{name}.json"));
        pianist_ok(&["generate", s(&midi), "--compat-2019", "--out", s(&out_file)]);
        let clip = read_motion_json(&out_file).unwrap();
        assert_eq!(
            clip.frames.len() as u64,
            expected["frames"].as_u64().unwrap(),
            "{name}: rows"
        );
    }
}

#[test]
fn demo_writes_the_example_and_its_motion() {
    let dir = tempfile::tempdir().unwrap();
    let out = pianist_ok(&["demo", "--out-dir", s(dir.path())]);
    let clip = read_motion_json(&dir.path().join("demo_motion.json")).unwrap();
    assert!(clip.frames.len() > 800);
    assert!(pianist_core::input::midi::read_midi_file(
        &dir.path().join("demo.mid"),
        Default::default()
    )
    .is_ok());
    assert!(String::from_utf8_lossy(&out.stdout).contains("demo_motion.json"));
}

#[test]
fn train_a_few_steps_checkpoints_resumes_and_evaluates() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.safetensors");
    let ckpt = dir.path().join("ckpt");
    let args = [
        "train",
        "--synthetic",
        "2",
        "--synthetic-seconds",
        "6",
        "--epochs",
        "2",
        "--joint-only-epochs",
        "1",
        "--batch-size",
        "2",
        "--chunk-frames",
        "32",
    ];
    let mut first: Vec<&str> = args.to_vec();
    first.extend([
        "--max-steps",
        "2",
        "--checkpoint-dir",
        s(&ckpt),
        "--out",
        s(&model),
    ]);
    pianist_ok(&first);
    assert!(model.exists() && ckpt.join("state.json").exists());
    assert!(model.with_extension("loss.csv").exists() && model.with_extension("loss.png").exists());
    let mut resume: Vec<&str> = args.to_vec();
    resume.extend(["--checkpoint-dir", s(&ckpt), "--out", s(&model)]);
    pianist_ok(&resume);
    let csv = std::fs::read_to_string(model.with_extension("loss.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "two epochs after resuming: {csv}");
    // Resuming with another loss would mix two runs: refused, naming the setting, and the
    // model written before stays as it was.
    let written = std::fs::read(&model).unwrap();
    let mut other: Vec<&str> = args.to_vec();
    other.extend([
        "--speed-weight",
        "2",
        "--checkpoint-dir",
        s(&ckpt),
        "--out",
        s(&model),
    ]);
    let refused = pianist(&other);
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success(), "{stderr}");
    assert!(
        stderr.contains("--speed-weight 0.0 then, 2.0 now"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(&model).unwrap(), written);
    let out = pianist_ok(&[
        "eval",
        "--model",
        s(&model),
        "--synthetic",
        "1",
        "--synthetic-seconds",
        "5",
        "--data-seed",
        "99",
    ]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("| **mean** |"), "{table}");
}

#[test]
fn bad_inputs_give_one_clear_line_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let out_file = dir.path().join("out.json");
    let good = example_midi(dir.path(), 4.0);
    let bytes = std::fs::read(&good).unwrap();

    let truncated = dir.path().join("truncated.mid");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    assert_clean_failure(
        &pianist(&["generate", s(&truncated), "--out", s(&out_file)]),
        "truncated.mid",
        &out_file,
    );

    let random = dir.path().join("random.mid");
    std::fs::write(
        &random,
        (0..4000u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
            .collect::<Vec<_>>(),
    )
    .unwrap();
    assert_clean_failure(
        &pianist(&["generate", s(&random), "--out", s(&out_file)]),
        "random.mid",
        &out_file,
    );

    let empty = dir.path().join("empty.mid");
    std::fs::write(&empty, b"").unwrap();
    assert_clean_failure(
        &pianist(&["generate", s(&empty), "--out", s(&out_file)]),
        "empty.mid",
        &out_file,
    );

    let silent = dir.path().join("silent.mid");
    // A valid file with one track and only an end-of-track event.
    std::fs::write(
        &silent,
        b"MThd\x00\x00\x00\x06\x00\x00\x00\x01\x01\xe0MTrk\x00\x00\x00\x04\x00\xff\x2f\x00",
    )
    .unwrap();
    let out = pianist(&["generate", s(&silent), "--out", s(&out_file)]);
    assert_clean_failure(&out, "silent.mid", &out_file);
    assert!(String::from_utf8_lossy(&out.stderr).contains("no notes"));

    let garbage = dir.path().join("beats.txt");
    std::fs::write(&garbage, "1.0\t1.0\tdb\nnot a beat line\n").unwrap();
    assert_clean_failure(
        &pianist(&[
            "generate",
            s(&good),
            "--beats",
            s(&garbage),
            "--out",
            s(&out_file),
        ]),
        "beats.txt:2",
        &out_file,
    );

    let backwards = dir.path().join("backwards.txt");
    std::fs::write(&backwards, "2.0\t2.0\tdb\n1.0\t1.0\tb\n").unwrap();
    assert_clean_failure(
        &pianist(&[
            "generate",
            s(&good),
            "--beats",
            s(&backwards),
            "--out",
            s(&out_file),
        ]),
        "backwards",
        &out_file,
    );

    let bad_model = dir.path().join("model.safetensors");
    std::fs::write(&bad_model, b"{\"not\": \"a model\"}").unwrap();
    assert_clean_failure(
        &pianist(&[
            "generate",
            s(&good),
            "--model",
            s(&bad_model),
            "--out",
            s(&out_file),
        ]),
        "model.safetensors",
        &out_file,
    );

    let bad_npz = dir.path().join("model.npz");
    std::fs::write(&bad_npz, b"PK not really").unwrap();
    let spec = format!("chainer:{}", s(&bad_npz));
    assert_clean_failure(
        &pianist(&[
            "generate",
            s(&good),
            "--model",
            &spec,
            "--out",
            s(&out_file),
        ]),
        "model.npz",
        &out_file,
    );

    let unwritable = dir.path().join("no/such/dir/out.json");
    assert_clean_failure(
        &pianist(&["generate", s(&good), "--out", s(&unwritable)]),
        "out.json",
        &unwritable,
    );

    let unknown = dir.path().join("out.txt");
    assert_clean_failure(
        &pianist(&["generate", s(&good), "--out", s(&unknown)]),
        "out.txt",
        &unknown,
    );

    let people = dir.path().join("openpose");
    std::fs::create_dir(&people).unwrap();
    std::fs::write(
        people.join("v_000000000000_keypoints.json"),
        "{\"people\": []}",
    )
    .unwrap();
    std::fs::write(
        people.join("v_000000000001_keypoints.json"),
        "{\"people\": [{\"pose_keypoints_2d\": [1, 2]}]}",
    )
    .unwrap();
    let model = dir.path().join("trained.safetensors");
    let spec = format!("{}={}", s(&good), s(&people));
    let out = pianist(&[
        "train",
        "--recording",
        &spec,
        "--epochs",
        "1",
        "--out",
        s(&model),
    ]);
    assert_clean_failure(&out, "no valid joints", &model);

    // The output space: a bad name is a usage error listing the good ones; motion files are
    // 2-D, so a 3-D model cannot learn from them.
    let out = pianist(&[
        "train",
        "--output",
        "body4d",
        "--synthetic",
        "1",
        "--out",
        s(&model),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("invalid value 'body4d' for '--output <OUTPUT>'")
            && stderr.contains("[possible values: image2d, body3d]"),
        "{stderr}"
    );
    assert!(!model.exists());
    let out = pianist(&[
        "train",
        "--output",
        "body3d",
        "--recording",
        &spec,
        "--out",
        s(&model),
    ]);
    assert_clean_failure(&out, "--recording reads 2-D motion", &model);

    // An existing output survives a failed run.
    std::fs::write(&out_file, "old").unwrap();
    let out = pianist(&["generate", s(&truncated), "--out", s(&out_file)]);
    assert!(!out.status.success());
    assert_eq!(std::fs::read_to_string(&out_file).unwrap(), "old");
}

#[test]
fn eval_lopo_on_tiny_synthetic_data_writes_table_and_chart() {
    let dir = tempfile::tempdir().unwrap();
    let table = dir.path().join("eval.md");
    let chart = dir.path().join("eval.png");
    let out = pianist(&[
        "eval",
        "--lopo",
        "--hand-hint-compare",
        "--synthetic",
        "3",
        "--synthetic-seconds",
        "2",
        "--epochs",
        "1",
        "--joint-only-epochs",
        "1",
        "--batch-size",
        "1",
        "--chunk-frames",
        "8",
        "--max-steps",
        "1",
        "--table",
        s(&table),
        "--chart",
        s(&chart),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert_eq!(stderr.matches("holding out").count(), 3, "{stderr}");
    let md = std::fs::read_to_string(&table).unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains("**overall**"));
    for heading in [
        "with metric",
        "without metric",
        "metric + hand hint",
        "per player",
        "mean pose",
        "procedural",
        "wrist MAE",
        "## Time per fold",
    ] {
        assert!(md.contains(heading), "{heading} missing from {md}");
    }
    let png = std::fs::read(&chart).unwrap();
    assert!(png.starts_with(b"\x89PNG"));
}

#[test]
fn eval_lopo_bad_data_gives_one_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let table = dir.path().join("eval.md");
    let missing = dir.path().join("no-such-dir");
    let run = |asap: &Path| {
        pianist(&[
            "eval",
            "--lopo",
            "--asap",
            s(asap),
            "--epochs",
            "1",
            "--table",
            s(&table),
        ])
    };
    assert_clean_failure(&run(&missing), "not a directory", &table);
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert_clean_failure(&run(&empty), "no performance MIDI files", &table);
    assert_clean_failure(
        &pianist(&["eval", "--lopo", "--table", s(&table)]),
        "--asap DIR or --synthetic N",
        &table,
    );
    // Each player is measured against another player's motion: one is not enough.
    assert_clean_failure(
        &pianist(&[
            "eval",
            "--lopo",
            "--synthetic",
            "3",
            "--players",
            "calm",
            "--table",
            s(&table),
        ]),
        "at least two --players",
        &table,
    );
}

#[test]
fn compare_writes_table_json_and_chart_and_reads_its_saved_reference() {
    let dir = tempfile::tempdir().unwrap();
    let midis = dir.path().join("midi");
    std::fs::create_dir_all(midis.join("sub")).unwrap();
    for (k, name) in ["one.mid", "sub/two.mid"].iter().enumerate() {
        let piece = pianist_core::synthesis::compose::compose(10 + k as u64, 12.0);
        std::fs::write(
            midis.join(name),
            pianist_core::synthesis::compose::to_midi_bytes(&piece),
        )
        .unwrap();
    }
    let (md, json, png, saved) = (
        dir.path().join("t.md"),
        dir.path().join("t.json"),
        dir.path().join("t.png"),
        dir.path().join("ref"),
    );
    pianist_ok(&[
        "compare",
        s(&midis),
        "--a",
        "embedded",
        "--b",
        "procedural:expressive:3",
        "--table",
        s(&md),
        "--json",
        s(&json),
        "--chart",
        s(&png),
        "--save-b",
        s(&saved),
    ]);
    let table = std::fs::read_to_string(&md).unwrap();
    assert!(
        table.contains("| mean Pearson r per coordinate with B |"),
        "{table}"
    );
    assert!(table.contains("| sub/two |"), "{table}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["pieces"].as_array().unwrap().len(), 2);
    let mae = report["overall"]["table"]["mae"].as_f64().unwrap();
    assert!(mae > 0.0 && mae < 2.0, "{mae}");
    assert!(report["overall"]["raw"]["a"]["jerk"].as_f64().unwrap() > 0.0);
    assert_eq!(report["b"]["spec"], "procedural:expressive:3");
    let png_bytes = std::fs::read(&png).unwrap();
    assert_eq!(&png_bytes[1..4], b"PNG");
    assert!(saved.join("sub/two.json").exists());

    // The saved reference gives the same figures.
    let json2 = dir.path().join("t2.json");
    let motion = format!("motion:{}", saved.display());
    pianist_ok(&[
        "compare",
        s(&midis),
        "--a",
        "embedded",
        "--b",
        &motion,
        "--json",
        s(&json2),
    ]);
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json2).unwrap()).unwrap();
    assert_eq!(again["overall"], report["overall"]);
}

#[test]
fn compare_bad_inputs_give_one_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let midi = example_midi(dir.path(), 6.0);
    let json = dir.path().join("out.json");
    // A missing folder.
    let out = pianist(&[
        "compare",
        "/no/such/folder",
        "--b",
        "procedural",
        "--json",
        s(&json),
    ]);
    assert_clean_failure(&out, "/no/such/folder", &json);
    assert_eq!(out.status.code(), Some(1));
    // A reference that is not a model file.
    let bad = dir.path().join("model.npz");
    std::fs::write(&bad, b"not a model").unwrap();
    let spec = format!("chainer:{}", bad.display());
    let out = pianist(&["compare", s(&midi), "--b", &spec, "--json", s(&json)]);
    assert_clean_failure(&out, "model.npz", &json);
    let bad_model = dir.path().join("m.safetensors");
    std::fs::write(&bad_model, b"garbage").unwrap();
    let out = pianist(&[
        "compare",
        s(&midi),
        "--b",
        s(&bad_model),
        "--json",
        s(&json),
    ]);
    assert_clean_failure(&out, "not a Skeleton Pianist model", &json);
    // A motion folder whose file has the wrong number of frames, or is unreadable.
    let motion_dir = dir.path().join("motion");
    std::fs::create_dir_all(&motion_dir).unwrap();
    // A piece three times as long: the composer rounds to whole bars, so close lengths can tie.
    let other = example_midi(&motion_dir, 18.0);
    let gen = pianist(&[
        "generate",
        s(&other),
        "--generator",
        "procedural",
        "--out",
        s(&motion_dir.join("example.json")),
    ]);
    assert!(gen.status.success());
    let spec = format!("motion:{}", motion_dir.display());
    let out = pianist(&["compare", s(&midi), "--b", &spec, "--json", s(&json)]);
    assert_clean_failure_after_progress(&out, "frames, but its MIDI file has", &json);
    std::fs::write(motion_dir.join("example.json"), b"{").unwrap();
    let out = pianist(&["compare", s(&midi), "--b", &spec, "--json", s(&json)]);
    assert_clean_failure_after_progress(&out, "example.json", &json);
    // No such motion folder, a bad spec, a missing --b (a usage error: exit 2).
    let out = pianist(&[
        "compare",
        s(&midi),
        "--b",
        "motion:/no/motion",
        "--json",
        s(&json),
    ]);
    assert_clean_failure(&out, "motion folder not found", &json);
    let out = pianist(&[
        "compare",
        s(&midi),
        "--b",
        "procedural:wild",
        "--json",
        s(&json),
    ]);
    assert_clean_failure(&out, "unknown style", &json);
    let out = pianist(&["compare", s(&midi)]);
    assert_eq!(out.status.code(), Some(2));
}
