//! glTF 2.0 binary (`.glb`) export of the 3-D body, for Blender, three.js, Unity and Unreal.
//!
//! One scene with the [`Rig`]'s joint hierarchy as nodes (named like the BVH's joints; each
//! node's translation is its rest offset, metres, in glTF's frame, which is the body's world
//! frame), a skin over all of them with their inverse bind matrices (so a character mesh can be
//! bound to it), and one animation, `performance`: a rotation channel per joint and the
//! root's translation, one key per video frame (time `frame / 30` s, linear interpolation).
//! The document is written with `serde_json` and packed into the GLB container here (12-byte
//! header, a JSON chunk, a BIN chunk). NOTE: the `gltf`/`gltf-json` crates would do both, but
//! they need `serde_json`'s `raw_value` feature, which rebuilds every `burn` crate of the
//! workspace; moving to them is left for a build that can afford it.

use std::io::{self, Write};

use glam::{DMat4, DQuat, DVec3};
use serde_json::{json, Value};

use crate::body::rig::{Rig, RIG_JOINTS, RIG_JOINT_COUNT};
use crate::body::Pose3;

/// Seconds between animation keys: one video frame.
pub const GLTF_FRAME_TIME_S: f64 = 1.0 / 30.0;

/// Name of the one animation in the file.
pub const ANIMATION_NAME: &str = "performance";

/// Name of the skin (a viewer's armature).
pub const SKIN_NAME: &str = "pianist";

/// glTF's component type code for 32-bit floats.
const FLOAT: u32 = 5126;

/// The binary chunk being filled, with its buffer views and accessors.
#[derive(Default)]
struct Bin {
    bytes: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Bin {
    /// Appends `values` as one buffer view and one float accessor of `type_` (`"SCALAR"`,
    /// `"VEC3"`, `"VEC4"`, `"MAT4"`); returns the accessor's index.
    fn accessor(&mut self, values: &[f32], type_: &str, min_max: Option<(f32, f32)>) -> usize {
        let components = match type_ {
            "SCALAR" => 1,
            "VEC3" => 3,
            "VEC4" => 4,
            _ => 16,
        };
        let offset = self.bytes.len();
        for v in values {
            self.bytes.extend_from_slice(&v.to_le_bytes());
        }
        self.views.push(json!({
            "buffer": 0,
            "byteOffset": offset,
            "byteLength": values.len() * 4,
        }));
        let mut accessor = json!({
            "bufferView": self.views.len() - 1,
            "componentType": FLOAT,
            "count": values.len() / components,
            "type": type_,
        });
        if let Some((min, max)) = min_max {
            accessor["min"] = json!([min]);
            accessor["max"] = json!([max]);
        }
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }
}

fn f32s(v: DVec3) -> [f32; 3] {
    v.as_vec3().to_array()
}

/// Writes `poses` as a GLB file to `out`, the skin's bind pose being `rig`'s rest pose.
pub fn write_glb(out: &mut dyn Write, rig: &Rig, poses: &[Pose3]) -> io::Result<()> {
    let mut bin = Bin::default();

    // Nodes: the rig's joints, the rest offsets as translations.
    let mut rest_world = [DVec3::ZERO; RIG_JOINT_COUNT];
    let mut nodes = Vec::with_capacity(RIG_JOINT_COUNT);
    for (j, joint) in RIG_JOINTS.iter().enumerate() {
        let translation = match joint.parent {
            None => rig.root_rest_m,
            Some(_) => rig.offsets_m[j],
        };
        rest_world[j] = joint.parent.map_or(DVec3::ZERO, |p| rest_world[p]) + translation;
        let children: Vec<usize> = (j + 1..RIG_JOINT_COUNT)
            .filter(|&c| RIG_JOINTS[c].parent == Some(j))
            .collect();
        let mut node = json!({"name": joint.name, "translation": f32s(translation)});
        if !children.is_empty() {
            node["children"] = json!(children);
        }
        nodes.push(node);
    }

    // The skin: the bind pose is the rest pose, whose global rotations are the identity.
    let inverse_bind: Vec<f32> = rest_world
        .iter()
        .flat_map(|p| DMat4::from_translation(-*p).as_mat4().to_cols_array())
        .collect();
    let inverse_bind = bin.accessor(&inverse_bind, "MAT4", None);
    let skin = json!({
        "name": SKIN_NAME,
        "joints": (0..RIG_JOINT_COUNT).collect::<Vec<_>>(),
        "inverseBindMatrices": inverse_bind,
        "skeleton": 0,
    });

    let animations = if poses.is_empty() {
        Vec::new()
    } else {
        vec![animation(&mut bin, rig, poses)]
    };

    while bin.bytes.len() % 4 != 0 {
        bin.bytes.push(0);
    }
    let document = json!({
        "asset": {"version": "2.0", "generator": format!("pianist {}", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"name": "pianist", "nodes": [0]}],
        "nodes": nodes,
        "skins": [skin],
        "animations": animations,
        "accessors": bin.accessors,
        "bufferViews": bin.views,
        "buffers": [{"byteLength": bin.bytes.len()}],
    });
    let mut json_bytes = serde_json::to_vec(&document).map_err(io::Error::other)?;
    // Both chunks are padded to 4 bytes: the JSON with spaces, the binary with zeros.
    while json_bytes.len() % 4 != 0 {
        json_bytes.push(b' ');
    }
    let length = 12 + 8 + json_bytes.len() + 8 + bin.bytes.len();
    let length = u32::try_from(length)
        .map_err(|_| io::Error::other("the GLB file would exceed 4 GiB"))?;
    let chunk_len = |n: usize| u32::try_from(n).unwrap_or(u32::MAX).to_le_bytes();
    out.write_all(b"glTF")?;
    out.write_all(&2u32.to_le_bytes())?;
    out.write_all(&length.to_le_bytes())?;
    out.write_all(&chunk_len(json_bytes.len()))?;
    out.write_all(b"JSON")?;
    out.write_all(&json_bytes)?;
    out.write_all(&chunk_len(bin.bytes.len()))?;
    out.write_all(b"BIN\0")?;
    out.write_all(&bin.bytes)
}

/// The animation: the keys' times, the root's translation, every joint's rotation.
fn animation(bin: &mut Bin, rig: &Rig, poses: &[Pose3]) -> Value {
    let n = poses.len();
    let times: Vec<f32> = (0..n).map(|i| (i as f64 * GLTF_FRAME_TIME_S) as f32).collect();
    let last = times[n - 1];
    let mut translations = Vec::with_capacity(3 * n);
    let mut rotations = vec![Vec::with_capacity(4 * n); RIG_JOINT_COUNT];
    let mut previous = [DQuat::IDENTITY; RIG_JOINT_COUNT];
    for pose in poses {
        let frame = rig.solve(pose);
        translations.extend_from_slice(&f32s(frame.root_m));
        for (j, q) in frame.local.iter().enumerate() {
            // Keep consecutive keys in one hemisphere so interpolation takes the short way.
            let q = if q.dot(previous[j]) < 0.0 { -*q } else { *q };
            previous[j] = q;
            rotations[j].extend_from_slice(&q.as_quat().to_array());
        }
    }
    let input = bin.accessor(&times, "SCALAR", Some((0.0, last)));
    let mut samplers = Vec::with_capacity(RIG_JOINT_COUNT + 1);
    let mut channels = Vec::with_capacity(RIG_JOINT_COUNT + 1);
    let output = bin.accessor(&translations, "VEC3", None);
    samplers.push(json!({"input": input, "output": output, "interpolation": "LINEAR"}));
    channels.push(json!({"sampler": 0, "target": {"node": 0, "path": "translation"}}));
    for (j, values) in rotations.iter().enumerate() {
        let output = bin.accessor(values, "VEC4", None);
        samplers.push(json!({"input": input, "output": output, "interpolation": "LINEAR"}));
        channels.push(json!({
            "sampler": samplers.len() - 1,
            "target": {"node": j, "path": "rotation"},
        }));
    }
    json!({"name": ANIMATION_NAME, "channels": channels, "samplers": samplers})
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::rig::test_bodies::{moving, rest};
    use crate::body::{JOINT3_COUNT, JOINT3_NAMES};

    /// Splits a GLB file into its JSON document and binary chunk, checking the container.
    fn unpack(glb: &[u8]) -> (Value, &[u8]) {
        let word = |at: usize| u32::from_le_bytes(glb[at..at + 4].try_into().expect("4 bytes"));
        assert_eq!(&glb[0..4], b"glTF");
        assert_eq!(word(4), 2);
        assert_eq!(word(8) as usize, glb.len());
        let json_len = word(12) as usize;
        assert_eq!(&glb[16..20], b"JSON");
        assert_eq!(json_len % 4, 0);
        let doc = serde_json::from_slice(&glb[20..20 + json_len]).expect("JSON chunk");
        let at = 20 + json_len;
        let bin_len = word(at) as usize;
        assert_eq!(&glb[at + 4..at + 8], b"BIN\0");
        assert_eq!(at + 8 + bin_len, glb.len());
        (doc, &glb[at + 8..])
    }

    /// The floats of accessor `index`.
    fn floats(doc: &Value, bin: &[u8], index: &Value) -> Vec<f64> {
        let accessor = &doc["accessors"][index.as_u64().expect("index") as usize];
        assert_eq!(accessor["componentType"], FLOAT);
        let view = &doc["bufferViews"][accessor["bufferView"].as_u64().expect("view") as usize];
        let start = view["byteOffset"].as_u64().expect("offset") as usize;
        let len = view["byteLength"].as_u64().expect("length") as usize;
        let per = match accessor["type"].as_str().expect("type") {
            "SCALAR" => 1,
            "VEC3" => 3,
            "VEC4" => 4,
            "MAT4" => 16,
            other => panic!("type {other}"),
        };
        assert_eq!(accessor["count"].as_u64().expect("count") as usize * per * 4, len);
        bin[start..start + len]
            .chunks_exact(4)
            .map(|b| f64::from(f32::from_le_bytes(b.try_into().expect("4 bytes"))))
            .collect()
    }

    #[test]
    fn the_animation_read_back_reproduces_the_body_to_a_millimetre() {
        let rig = Rig::from_rest(&rest());
        let poses = moving(240);
        let mut out = Vec::new();
        write_glb(&mut out, &rig, &poses).expect("write");
        let (doc, bin) = unpack(&out);
        assert_eq!(doc["asset"]["version"], "2.0");
        let nodes = doc["nodes"].as_array().expect("nodes");
        assert_eq!(nodes.len(), RIG_JOINT_COUNT);
        let mut parent = vec![None; nodes.len()];
        for (i, node) in nodes.iter().enumerate() {
            for child in node["children"].as_array().into_iter().flatten() {
                parent[child.as_u64().expect("child") as usize] = Some(i);
            }
        }
        let rest_t: Vec<DVec3> = nodes
            .iter()
            .map(|n| {
                let t: Vec<f64> = n["translation"]
                    .as_array()
                    .expect("translation")
                    .iter()
                    .map(|v| v.as_f64().expect("number"))
                    .collect();
                DVec3::new(t[0], t[1], t[2])
            })
            .collect();

        // The skin binds the rest pose: each inverse bind matrix undoes its joint's rest
        // global transform.
        let skin = &doc["skins"][0];
        let ibm = floats(&doc, bin, &skin["inverseBindMatrices"]);
        let mut rest_global = vec![DMat4::IDENTITY; nodes.len()];
        for j in 0..nodes.len() {
            rest_global[j] = parent[j].map_or(DMat4::IDENTITY, |p| rest_global[p])
                * DMat4::from_translation(rest_t[j]);
        }
        for (k, joint) in skin["joints"].as_array().expect("joints").iter().enumerate() {
            let j = joint.as_u64().expect("joint") as usize;
            let m = DMat4::from_cols_slice(&ibm[16 * k..16 * k + 16]);
            assert!((m * rest_global[j]).abs_diff_eq(DMat4::IDENTITY, 1e-5), "joint {j}");
        }

        let animation = &doc["animations"][0];
        assert_eq!(animation["name"], ANIMATION_NAME);
        let mut translation = vec![rest_t.clone(); poses.len()];
        let mut rotation = vec![vec![DQuat::IDENTITY; nodes.len()]; poses.len()];
        for channel in animation["channels"].as_array().expect("channels") {
            let sampler = &animation["samplers"][channel["sampler"].as_u64().expect("s") as usize];
            let times = floats(&doc, bin, &sampler["input"]);
            assert_eq!(times.len(), poses.len());
            for (i, t) in times.iter().enumerate() {
                assert!((t - i as f64 / 30.0).abs() < 1e-5);
            }
            let node = channel["target"]["node"].as_u64().expect("node") as usize;
            let values = floats(&doc, bin, &sampler["output"]);
            match channel["target"]["path"].as_str().expect("path") {
                "translation" => {
                    for (i, v) in values.chunks_exact(3).enumerate() {
                        translation[i][node] = DVec3::new(v[0], v[1], v[2]);
                    }
                }
                "rotation" => {
                    for (i, v) in values.chunks_exact(4).enumerate() {
                        rotation[i][node] = DQuat::from_xyzw(v[0], v[1], v[2], v[3]);
                    }
                }
                other => panic!("channel {other}"),
            }
        }

        let mut worst_m = 0.0f64;
        for (i, pose) in poses.iter().enumerate() {
            let mut global = vec![DMat4::IDENTITY; nodes.len()];
            for j in 0..nodes.len() {
                let local = DMat4::from_rotation_translation(rotation[i][j], translation[i][j]);
                global[j] = parent[j].map_or(DMat4::IDENTITY, |p| global[p]) * local;
            }
            for (b, name) in JOINT3_NAMES.iter().enumerate().take(JOINT3_COUNT) {
                let node = nodes.iter().position(|n| n["name"] == *name).expect(name);
                let got = global[node].w_axis.truncate();
                let want = DVec3::from_array(pose.joints_m[b].map(f64::from));
                worst_m = worst_m.max((got - want).length());
            }
        }
        eprintln!("glTF forward kinematics: worst error {:.4} mm", worst_m * 1e3);
        assert!(worst_m < 1e-3, "worst FK error {worst_m} m");
    }
}
