//! Blender as a real consumer of the avatar exports: Debian's `blender` (3.4) imports the
//! `.bvh` and the `.glb` headless (tests/blender/import_check.py) and reports the armature,
//! its bone names, the keyframes and every bone's position per frame; this test checks them
//! against the 3-D poses the files were written from.
//!
//! Without `blender` on the PATH the test skips, except with `CI=true`, where it fails.

use std::path::Path;
use std::process::Command;

use pianist_core::body::lift::{lift_sequence, LiftBody};
use pianist_core::body::rig::{RIG_JOINTS, RIG_JOINT_COUNT};
use pianist_core::body::{Pose3, JOINT3_NAMES};
use pianist_core::input::midi::Note;
use pianist_core::io::avatar::{write_avatar, AvatarFormat};
use pianist_core::synthesis::procedural::{perform, Style};
use serde_json::Value;

/// Frames of the test clip (2 s).
const FRAMES: usize = 60;

/// A short two-handed passage, performed and lifted: real motion through the real pipeline.
fn poses() -> Vec<Pose3> {
    let notes: Vec<Note> = (0..16)
        .map(|i| {
            let onset_s = 0.12 * i as f64;
            Note {
                onset_s,
                offset_s: onset_s + 0.2,
                pitch: if i % 2 == 0 {
                    72 + (i % 7) as u8
                } else {
                    48 + (i % 5) as u8
                },
                velocity: 70 + (i * 3) as u8,
                channel: 0,
                track: 0,
            }
        })
        .collect();
    let px = perform(&notes, &[], FRAMES, &Style::default(), 3);
    lift_sequence(&px).0
}

fn blender_available() -> bool {
    Command::new("blender")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Blender's Z-up world (the importers turn glTF's and BVH's Y-up by +90 degrees about x)
/// back to the body's frame: `(x, y, z)` Blender is `(x, -z, y)` ours.
fn ours_from_blender(p: &[f64]) -> [f64; 3] {
    [p[0], p[2], -p[1]]
}

fn check_import(kind: &str, report: &Value, poses: &[Pose3]) -> Vec<String> {
    let mut problems = Vec::new();
    if let Some(error) = report.get("error") {
        return vec![format!("{kind}: {error}")];
    }
    let bones: Vec<&str> = report["bones"]
        .as_array()
        .expect("bones")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for joint in RIG_JOINTS {
        if !bones.contains(&joint.name) {
            problems.push(format!("{kind}: no bone {} (bones: {bones:?})", joint.name));
        }
    }
    if bones.len() != RIG_JOINT_COUNT {
        problems.push(format!(
            "{kind}: {} bones, expected {RIG_JOINT_COUNT}",
            bones.len()
        ));
    }
    let keyframes = report["keyframes"].as_object().expect("keyframes");
    for joint in RIG_JOINTS {
        let n = keyframes.get(joint.name).and_then(Value::as_u64);
        if n != Some(poses.len() as u64) {
            problems.push(format!(
                "{kind}: bone {} has {n:?} rotation keyframes, expected {}",
                joint.name,
                poses.len()
            ));
        }
    }
    let positions = report["positions"].as_array().expect("positions");
    if positions.len() != poses.len() {
        problems.push(format!(
            "{kind}: {} keyframed frames, expected {}",
            positions.len(),
            poses.len()
        ));
    }
    let mut worst_m = 0.0f64;
    for (frame, (got, pose)) in positions.iter().zip(poses).enumerate() {
        for (b, name) in JOINT3_NAMES.iter().enumerate() {
            let Some(p) = got.get(*name).and_then(Value::as_array) else {
                problems.push(format!("{kind}: frame {frame} has no {name}"));
                continue;
            };
            let p: Vec<f64> = p.iter().filter_map(Value::as_f64).collect();
            let got = ours_from_blender(&p);
            let want = pose.joints_m[b].map(f64::from);
            let e = (0..3)
                .map(|k| (got[k] - want[k]).powi(2))
                .sum::<f64>()
                .sqrt();
            worst_m = worst_m.max(e);
        }
    }
    eprintln!(
        "{kind}: Blender's joints within {:.4} mm of ours",
        worst_m * 1e3
    );
    if worst_m > 1e-3 {
        problems.push(format!(
            "{kind}: Blender's joints are up to {:.2} mm from ours",
            worst_m * 1e3
        ));
    }
    problems
}

#[test]
fn blender_imports_the_bvh_and_the_glb_with_our_joints_and_one_key_per_frame() {
    if !blender_available() {
        let msg = "blender not found on the PATH (apt-get install blender python3-numpy)";
        if std::env::var("CI").as_deref() == Ok("true") {
            panic!("{msg}");
        }
        eprintln!("skipping the Blender import test: {msg}");
        return;
    }
    let poses = poses();
    assert_eq!(poses.len(), FRAMES);
    let dir = tempfile::tempdir().expect("temporary directory");
    let bvh = dir.path().join("pianist.bvh");
    let glb = dir.path().join("pianist.glb");
    let rest = LiftBody::rest().rest;
    write_avatar(&bvh, AvatarFormat::Bvh, &rest, &poses).expect("write the BVH");
    write_avatar(&glb, AvatarFormat::Glb, &rest, &poses).expect("write the GLB");

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("blender/import_check.py");
    let output = Command::new("blender")
        .args(["-b", "--factory-startup", "--python"])
        .arg(&script)
        .arg("--")
        .arg(&bvh)
        .arg(&glb)
        .output()
        .expect("run blender");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    let Some(line) = stdout.lines().find_map(|l| l.strip_prefix("PIANIST_JSON ")) else {
        panic!(
            "blender printed no report (status {}):\n{stdout}\n{stderr}",
            output.status
        );
    };
    let report: Value = serde_json::from_str(line).expect("the report is JSON");
    if let Some(error) = report.get("error") {
        panic!("the Blender script failed: {error}\n{stdout}\n{stderr}");
    }
    let mut problems = check_import("bvh", &report["bvh"], &poses);
    problems.extend(check_import("glb", &report["glb"], &poses));
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
