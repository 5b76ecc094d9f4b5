//! Host tests: the built CLAP plugin driven through clack-host as a DAW drives it.
//!
//! Every test activates the plugin, processes blocks on an audio thread with a moving (or no)
//! transport and checks what comes out: MIDI and audio, OSC frames on a loopback socket, the
//! exported motion, the reported latency and the saved state. The plugin is a debug build with
//! `assert_process_allocs`, so an allocation inside `process()` aborts the test binary.

mod host_support;

use host_support::*;
use pianist_core::body::lift::LiftBody;
use pianist_core::body::{JOINT3_COUNT, PARENT3};
use serde_json::json;

/// Input events for pass-through checks: notes, CCs and pitch bends at odd offsets.
fn test_events(total: u64) -> Vec<(u64, In)> {
    let mut events = Vec::new();
    let mut t = 7u64;
    let mut key = 40u8;
    while t + 2000 < total {
        events.push((t, In::NoteOn(key, 100.0 / 127.0)));
        events.push((t + 333, In::Midi([0xB0, 1, (key % 128) & 0x7F])));
        events.push((t + 500, In::Midi([0xE0, 0x12, 0x34])));
        events.push((t + 1201, In::NoteOff(key)));
        events.push((
            t + 1300,
            In::Midi([0xB0, 64, if key & 1 == 0 { 127 } else { 0 }]),
        ));
        t += 1777;
        key = 40 + (key - 39) % 40;
    }
    events
}

/// What the events look like after the plugin: the same, shifted by `delay` samples.
fn expected_out(events: &[(u64, In)], delay: u64, total: u64) -> Vec<(u64, Out)> {
    events
        .iter()
        .filter(|(t, _)| t + delay < total)
        .filter_map(|&(t, e)| {
            let out = match e {
                In::NoteOn(k, v) => Out::NoteOn(k, 0, v),
                In::NoteOff(k) => Out::NoteOff(k, 0),
                In::Midi(b) => Out::Midi(b),
                // Parameter changes are the host's to the plugin; they do not pass through.
                In::Param(..) => return None,
            };
            Some((t + delay, out))
        })
        .collect()
}

fn assert_events_match(got: &[(u64, Out)], want: &[(u64, Out)], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: event count");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert_eq!(g.0, w.0, "{what}: event {i} time ({g:?} vs {w:?})");
        match (g.1, w.1) {
            (Out::NoteOn(gk, gc, gv), Out::NoteOn(wk, wc, wv)) => {
                assert_eq!((gk, gc), (wk, wc), "{what}: event {i}");
                assert!(
                    (gv - wv).abs() < 1e-6,
                    "{what}: event {i} velocity {gv} vs {wv}"
                );
            }
            (g, w) => assert_eq!(g, w, "{what}: event {i}"),
        }
    }
}

fn assert_frames_sane(frames: &[SkeletonFrame]) {
    for f in frames {
        assert_eq!(f.prefix, "/pianist", "the default address prefix");
        assert_eq!(f.coords.len(), 16);
        assert!(
            f.coords.iter().all(|v| v.is_finite()),
            "frame {} has non-finite coordinates",
            f.frame_index
        );
        assert_eq!(
            f.joint_messages, 8,
            "eight PREFIX/joint messages per bundle"
        );
        assert!(
            (f.time_s - f.frame_index as f32 / 30.0).abs() < 1e-3,
            "frame {} time {}",
            f.frame_index,
            f.time_s
        );
        // The 3-D body of the same frame, its bones at the lift body's lengths.
        assert_eq!(
            f.body3d_frame_index,
            Some(f.frame_index),
            "a skeleton3d per bundle"
        );
        assert_eq!(f.body_m.len(), 3 * JOINT3_COUNT);
        let joint = |j: usize| {
            let p = &f.body_m[3 * j..3 * j + 3];
            glam::DVec3::new(p[0].into(), p[1].into(), p[2].into())
        };
        let body = LiftBody::rest();
        for (j, parent) in PARENT3.iter().enumerate() {
            let Some(parent) = *parent else { continue };
            let length = (joint(j) - joint(parent)).length();
            assert!(
                (length - body.bone_length_m(j)).abs() < 1e-3,
                "frame {}: bone {j} is {length} m, the body's is {} m",
                f.frame_index,
                body.bone_length_m(j)
            );
        }
    }
}

#[test]
fn midi_and_audio_pass_through_unchanged_at_any_block_size() {
    for sample_rate in [44_100.0, 48_000.0] {
        for block in [1u32, 17, 512, 4096] {
            let osc = OscListener::start();
            let mut plugin = configured_plugin(&osc, "procedural", |_| {});
            let mut processor = plugin.activate(sample_rate, 4096);
            assert_eq!(
                plugin.latency_samples(),
                0,
                "procedural mode has no latency"
            );
            let total = sample_rate as u64; // one second
            let events = test_events(total);
            let result = processor.run(
                total,
                block,
                TransportPlan::Playing {
                    start_s: 0.0,
                    loop_s: None,
                },
                &events,
            );
            let what = format!("{sample_rate} Hz, block {block}");
            assert_events_match(&result.events, &expected_out(&events, 0, total), &what);
            assert_audio_delayed(&result, 0, &what);

            let expected = frames_in(total, sample_rate);
            let frames = osc.wait_for(|f| f.len() >= expected);
            let frames = if frames.len() >= expected {
                osc.wait_quiet()
            } else {
                frames
            };
            assert!(
                frames.len().abs_diff(expected) <= 1,
                "{what}: {} OSC frames for {expected} frames of host time",
                frames.len()
            );
            assert_frames_sane(&frames);
            let indices: Vec<i32> = frames.iter().map(|f| f.frame_index).collect();
            assert_eq!(
                indices,
                (0..frames.len() as i32).collect::<Vec<_>>(),
                "{what}: consecutive frames"
            );
            assert!(
                (frames[15].beats - 1.0).abs() < 1e-3,
                "frame 15 is beat 1 at 120 bpm"
            );
            plugin.deactivate(processor);
        }
    }
}

#[test]
fn live_mode_reports_latency_and_delays_the_pass_through_by_it() {
    let osc = OscListener::start();
    let mut plugin = configured_plugin(&osc, "live", |_| {});
    let sample_rate = 48_000.0;
    let mut processor = plugin.activate(sample_rate, 512);
    let latency = plugin.latency_samples() as u64;
    // 29 future frames + 2 of smoothing, at 1600 samples per frame.
    assert_eq!(latency, 31 * 1600);
    let total = 3 * 48_000;
    let events = test_events(total);
    let result = processor.run(
        total,
        512,
        TransportPlan::Playing {
            start_s: 0.0,
            loop_s: None,
        },
        &events,
    );
    assert_events_match(
        &result.events,
        &expected_out(&events, latency, total),
        "live, delay compensation",
    );
    assert_audio_delayed(&result, latency, "live, delay compensation");
    let expected = frames_in(total, sample_rate) - 31;
    let frames = osc.wait_for(|f| f.len() >= expected);
    assert!(
        frames.len().abs_diff(expected) <= 1,
        "{} poses for {expected}",
        frames.len()
    );
    assert_eq!(
        frames[0].frame_index, 0,
        "the first pose belongs to frame 0"
    );
    assert_frames_sane(&frames);
    plugin.deactivate(processor);
    // The worker kept up: its last status message (sent once a second and when it stops)
    // counts no dropped frame record.
    let statuses = osc.wait_statuses(|s| s.len() >= 2);
    let last = statuses.last().expect("status messages arrive");
    assert_eq!(last.dropped, 0, "frame records dropped");
    assert_eq!(last.latency_samples as u64, latency);

    // Without delay compensation: no latency, immediate pass-through, same skeleton lag.
    let mut plugin = configured_plugin(&osc, "live", |s| {
        set_param(s, "pdc", json!({ "bool": false }))
    });
    let mut processor = plugin.activate(sample_rate, 512);
    assert_eq!(plugin.latency_samples(), 0);
    let result = processor.run(
        total,
        512,
        TransportPlan::Playing {
            start_s: 0.0,
            loop_s: None,
        },
        &events,
    );
    assert_events_match(
        &result.events,
        &expected_out(&events, 0, total),
        "live, no delay compensation",
    );
    assert_audio_delayed(&result, 0, "live, no delay compensation");
    plugin.deactivate(processor);
}

#[test]
fn transport_jump_resets_the_stream() {
    let osc = OscListener::start();
    let mut plugin = configured_plugin(&osc, "live", |_| {});
    let mut processor = plugin.activate(48_000.0, 512);
    // Two seconds from 0, then (in the middle of the same run) a seek to 10 s for two more.
    // The jump resets the window and LSTM state: the poses of frames 29..59 (still in the
    // window at the jump) never come and the next pose is the jump target's frame 300.
    let plan = TransportPlan::Jump {
        start_s: 0.0,
        at: 96_256,
        to_s: 10.0,
    };
    processor.run(96_256 + 96_000, 512, plan, &[]);
    let frames = osc.wait_for(|f| f.len() >= 58);
    let frames = if frames.len() >= 58 {
        osc.wait_quiet()
    } else {
        frames
    };
    let indices: Vec<i32> = frames.iter().map(|f| f.frame_index).collect();
    let before: Vec<i32> = (0..29).collect();
    let after: Vec<i32> = (300..329).collect();
    assert_eq!(indices, [before, after].concat(), "poses around a jump");
    assert_frames_sane(&frames);
    plugin.deactivate(processor);
}

#[test]
fn loop_restart_replays_and_replaces_the_recording() {
    let osc = OscListener::start();
    let dir = tempfile::tempdir().unwrap();
    let export = dir.path().join("loop.json");
    let mut plugin = plugin_exporting_on_stop(&osc, &export);
    let mut processor = plugin.activate(48_000.0, 1600);
    // Loop [2 s, 3 s), playing from 2.5 s for 1.5 s: frames 75..89, then 60..89 again.
    let plan = TransportPlan::Playing {
        start_s: 2.5,
        loop_s: Some((2.0, 3.0)),
    };
    processor.run(72_000, 1600, plan, &[]);
    processor.run(24_000, 1600, TransportPlan::Stopped(3.0), &[]);
    let frames = osc.wait_for(|f| f.len() >= 45);
    let indices: Vec<i32> = frames.iter().take(45).map(|f| f.frame_index).collect();
    assert_eq!(
        indices,
        [(75..90).collect::<Vec<i32>>(), (60..90).collect()].concat()
    );
    let doc = wait_for_json(&export);
    let exported = doc["frames"].as_array().unwrap();
    assert_eq!(exported.len(), 30, "the loop's 30 frames, each kept once");
    assert_eq!(exported[0]["index"], 60);
    plugin.deactivate(processor);
}

/// A procedural-mode plugin that exports the arrangement to `path` whenever the transport
/// stops.
fn plugin_exporting_on_stop(osc: &OscListener, path: &std::path::Path) -> Plugin {
    let path = path.display().to_string();
    configured_plugin(osc, "procedural", |s| {
        set_field(s, "export-path", json!(path));
        set_field(s, "export-on-stop", json!(true));
    })
}

/// Waits for a file to appear and hold valid JSON.
fn wait_for_json(path: &std::path::Path) -> serde_json::Value {
    wait_for_file(path, |path| {
        let text = std::fs::read_to_string(path).ok()?;
        serde_json::from_str(&text).ok()
    })
}

/// Waits until `read` makes something of the file at `path` (it appears and is complete).
fn wait_for_file<T>(path: &std::path::Path, read: impl Fn(&std::path::Path) -> Option<T>) -> T {
    let start = std::time::Instant::now();
    loop {
        if let Some(value) = read(path) {
            return value;
        }
        assert!(
            start.elapsed() < DEADLINE,
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn export_reads_back_with_frame_count_and_times() {
    let osc = OscListener::start();
    let dir = tempfile::tempdir().unwrap();
    let export = dir.path().join("arrangement.json");
    let jsonl = dir.path().join("stream.jsonl");
    let (export_text, jsonl_text) = (export.display().to_string(), jsonl.display().to_string());
    let mut plugin = configured_plugin(&osc, "procedural", |s| {
        set_field(s, "export-path", json!(export_text));
        set_field(s, "export-on-stop", json!(true));
        set_field(s, "jsonl-path", json!(jsonl_text));
    });
    let sample_rate = 44_100.0;
    let mut processor = plugin.activate(sample_rate, 512);
    let total = 2 * 44_100;
    processor.run(
        total,
        512,
        TransportPlan::Playing {
            start_s: 0.0,
            loop_s: None,
        },
        &test_events(total),
    );
    processor.run(22_050, 512, TransportPlan::Stopped(2.0), &[]);
    let doc = wait_for_json(&export);
    assert_eq!(doc["format"], "skeleton-pianist-motion");
    assert_eq!(doc["fps"], 30.0);
    let frames = doc["frames"].as_array().unwrap();
    assert_eq!(frames.len(), frames_in(total, sample_rate));
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f["index"], i as i64);
        let t = f["time_s"].as_f64().unwrap();
        assert!((t - i as f64 / 30.0).abs() < 1e-9, "frame {i} time {t}");
        let beat = f["beat"].as_f64().unwrap();
        assert!(
            (beat - t * 2.0).abs() < 1e-6,
            "frame {i} beat {beat} at 120 bpm"
        );
        let joints = f["joints"].as_array().unwrap();
        assert_eq!(joints.len(), 8);
    }
    // Playing the first second again replaces those frames: the export keeps its length.
    std::fs::remove_file(&export).unwrap();
    processor.run(
        44_100,
        512,
        TransportPlan::Playing {
            start_s: 0.0,
            loop_s: None,
        },
        &[],
    );
    processor.run(22_050, 512, TransportPlan::Stopped(1.0), &[]);
    let doc = wait_for_json(&export);
    assert_eq!(
        doc["frames"].as_array().unwrap().len(),
        frames_in(total, sample_rate)
    );
    plugin.deactivate(processor);
    let lines = std::fs::read_to_string(&jsonl).unwrap();
    let count = lines
        .lines()
        .filter(|l| serde_json::from_str::<serde_json::Value>(l).is_ok())
        .count();
    assert_eq!(
        count,
        60 + 30,
        "the JSON Lines stream holds every recorded frame as played"
    );
}

/// The arrangement export to a `.glb` path writes the rig on stop: one animation key per
/// played frame, read back with gltf's validating reader.
#[test]
fn export_to_a_glb_path_writes_the_rig() {
    let osc = OscListener::start();
    let dir = tempfile::tempdir().unwrap();
    let export = dir.path().join("arrangement.glb");
    let mut plugin = plugin_exporting_on_stop(&osc, &export);
    let sample_rate = 44_100.0;
    let mut processor = plugin.activate(sample_rate, 512);
    let total = 44_100;
    processor.run(
        total,
        512,
        TransportPlan::Playing {
            start_s: 0.0,
            loop_s: None,
        },
        &test_events(total),
    );
    processor.run(22_050, 512, TransportPlan::Stopped(1.0), &[]);
    let gltf = wait_for_file(&export, |path| gltf::Gltf::open(path).ok());
    plugin.deactivate(processor);
    let animation = gltf.document.animations().next().expect("an animation");
    let blob = gltf.blob.as_deref().expect("a BIN chunk");
    for channel in animation.channels() {
        let keys = channel
            .reader(|_| Some(blob))
            .read_inputs()
            .unwrap()
            .count();
        assert_eq!(
            keys,
            frames_in(total, sample_rate),
            "one key per played frame"
        );
    }
    let names: Vec<&str> = gltf.document.nodes().filter_map(|n| n.name()).collect();
    assert!(
        names.contains(&"right_wrist") && names.contains(&"pelvis"),
        "{names:?}"
    );
}

#[test]
fn frames_keep_coming_without_transport() {
    let osc = OscListener::start();
    let mut plugin = configured_plugin(&osc, "procedural", |_| {});
    let mut processor = plugin.activate(48_000.0, 4096);
    let total = 48_000;
    for block in [333u32, 1, 4096] {
        processor.run(
            total / 4,
            block,
            TransportPlan::None,
            &[(5, In::NoteOn(60, 0.5)), (900, In::NoteOff(60))],
        );
    }
    processor.run(total / 4, 17, TransportPlan::Stopped(4.0), &[]);
    let frames = osc.wait_for(|f| f.len() >= 30);
    let frames = if frames.len() >= 30 {
        osc.wait_quiet()
    } else {
        frames
    };
    assert!(
        frames.len().abs_diff(30) <= 1,
        "{} frames for one second without transport",
        frames.len()
    );
    assert!(frames
        .iter()
        .all(|f| f.coords.iter().all(|v| v.is_finite())));
    plugin.deactivate(processor);
}

#[test]
fn anticipation_mode_follows_a_score_with_no_latency() {
    let osc = OscListener::start();
    let dir = tempfile::tempdir().unwrap();
    let score = dir.path().join("score.mid");
    std::fs::write(
        &score,
        pianist_core::synthesis::compose::to_midi_bytes(
            &pianist_core::synthesis::compose::eighths_at_quarters(&[
                (0, 60),
                (1, 64),
                (2, 67),
                (3, 72),
            ]),
        ),
    )
    .unwrap();
    let score_text = score.display().to_string();
    let mut plugin = configured_plugin(&osc, "anticipation", |s| {
        set_field(s, "score-path", json!(score_text))
    });
    let mut processor = plugin.activate(48_000.0, 512);
    assert_eq!(plugin.latency_samples(), 0);
    let total = 96_000;
    processor.run(
        total,
        512,
        TransportPlan::Playing {
            start_s: 0.0,
            loop_s: None,
        },
        &test_events(total),
    );
    let frames = osc.wait_for(|f| f.len() >= 60);
    assert!(
        frames.len().abs_diff(60) <= 1,
        "{} poses for 60 frames",
        frames.len()
    );
    assert_eq!(frames[0].frame_index, 0);
    assert_frames_sane(&frames);
    plugin.deactivate(processor);
}

#[test]
fn two_instances_on_one_port_are_told_apart_by_their_prefixes() {
    let osc = OscListener::start();
    let mut left = configured_plugin(&osc, "procedural", |s| {
        set_field(s, "osc-prefix", json!("/duet/left"));
    });
    let mut right = configured_plugin(&osc, "procedural", |s| {
        set_field(s, "osc-prefix", json!("/duet/right"));
    });
    let mut left_processor = left.activate(48_000.0, 512);
    let mut right_processor = right.activate(48_000.0, 512);
    // Both instances are active at once, each with its own worker sending to the one port;
    // their audio runs one after the other (the test host has one audio thread per run).
    let plan = TransportPlan::Playing {
        start_s: 0.0,
        loop_s: None,
    };
    left_processor.run(48_000, 512, plan, &[]);
    right_processor.run(24_000, 512, plan, &[]);
    let frames = osc.wait_for(|f| f.len() >= 45);
    let frames = if frames.len() >= 45 {
        osc.wait_quiet()
    } else {
        frames
    };
    let count = |prefix: &str| frames.iter().filter(|f| f.prefix == prefix).count();
    assert_eq!(count("/duet/left"), 30, "one second from the left player");
    assert_eq!(
        count("/duet/right"),
        15,
        "half a second from the right player"
    );
    assert_eq!(count("/pianist"), 0, "no frame under the default prefix");
    // Indices count within each player.
    let left_indices: Vec<i32> = frames
        .iter()
        .filter(|f| f.prefix == "/duet/left")
        .map(|f| f.frame_index)
        .collect();
    assert_eq!(left_indices, (0..30).collect::<Vec<i32>>());
    let saved = left.state_json();
    assert_eq!(saved["fields"]["osc-prefix"], json!("\"/duet/left\""));
    left.deactivate(left_processor);
    right.deactivate(right_processor);
}

#[test]
fn a_bad_osc_prefix_sends_nothing() {
    let osc = OscListener::start();
    let mut plugin = configured_plugin(&osc, "procedural", |s| {
        set_field(s, "osc-prefix", json!("no slash"));
    });
    let mut processor = plugin.activate(48_000.0, 512);
    let plan = TransportPlan::Playing {
        start_s: 0.0,
        loop_s: None,
    };
    processor.run(24_000, 512, plan, &[]);
    let frames = osc.wait_quiet();
    assert!(frames.is_empty(), "{} frames sent", frames.len());
    plugin.deactivate(processor);
}

#[test]
fn state_round_trips_through_save_and_load() {
    let mut plugin = Plugin::load();
    let defaults = plugin.state_json();
    assert_eq!(defaults["params"]["mode"], json!({ "string": "live" }));
    assert_eq!(
        defaults["fields"]["osc-target"],
        json!("\"127.0.0.1:9000\"")
    );
    plugin.edit_state(|s| {
        set_param(s, "mode", json!({ "string": "anticipation" }));
        set_param(s, "smooth", json!({ "bool": false }));
        set_param(s, "drift", json!({ "bool": false }));
        set_param(s, "motion", json!({ "f32": 1.75 }));
        set_param(s, "osc", json!({ "bool": false }));
        set_param(s, "pdc", json!({ "bool": false }));
        set_param(s, "record", json!({ "bool": false }));
        set_field(s, "model-path", json!("chainer:/models/pianist.npz"));
        set_field(s, "score-path", json!("/scores/etude.mid"));
        set_field(s, "osc-target", json!("10.0.0.7:7000"));
        set_field(s, "export-path", json!("/renders/take 1.json"));
        set_field(s, "export-on-stop", json!(true));
        set_field(s, "jsonl-path", json!("/renders/take 1.jsonl"));
        set_field(s, "osc-prefix", json!("/duet/left"));
    });
    let saved = plugin.save_state();
    let first = plugin.state_json();

    let mut other = Plugin::load();
    other.load_state(&saved);
    let second = other.state_json();
    assert_eq!(first, second, "state survives save and load unchanged");
    assert_eq!(
        second["params"]["mode"],
        json!({ "string": "anticipation" })
    );
    assert_eq!(second["params"]["motion"], json!({ "f32": 1.75 }));
    assert_eq!(second["params"]["drift"], json!({ "bool": false }));
    assert_eq!(
        second["fields"]["score-path"],
        json!("\"/scores/etude.mid\"")
    );
    assert_eq!(second["fields"]["export-on-stop"], json!("true"));
    // The loaded instance runs with the restored settings (no latency in anticipation mode).
    let mut processor = other.activate(48_000.0, 512);
    assert_eq!(other.latency_samples(), 0);
    processor.run(4800, 512, TransportPlan::None, &[]);
    other.deactivate(processor);
}
