//! glTF 2.0 binary (`.glb`) export of the 3-D body, for Blender, three.js, Unity and Unreal.
//!
//! One scene with the [`Rig`]'s joint hierarchy as nodes (named like the BVH's joints; each
//! node's translation is its rest offset, metres, in glTF's frame, which is the body's world
//! frame), a skin over all of them with their inverse bind matrices (so a character mesh can be
//! bound to it), and one animation, `performance`: a rotation channel per joint and the
//! root's translation, one key per video frame (time `frame / 30` s, linear interpolation).
//! The document is built with `gltf-json` (the gltf-rs project's typed glTF schema) and packed
//! into the GLB container by `gltf`'s writer; the tests read it back with `gltf`'s validating
//! reader.

use std::borrow::Cow;
use std::io::{self, Write};

use glam::{DMat4, DQuat, DVec3};
use gltf::binary::{Glb, Header};
use gltf::json::accessor::{ComponentType, GenericComponentType, Type};
use gltf::json::animation::{Channel, Interpolation, Property, Sampler, Target};
use gltf::json::validation::{Checked, USize64};
use gltf::json::{self as gj, Index, Root};

use crate::body::rig::{Rig, RIG_JOINTS, RIG_JOINT_COUNT};
use crate::body::Pose3;

/// Seconds between animation keys: one video frame.
pub const GLTF_FRAME_TIME_S: f64 = 1.0 / 30.0;

/// Name of the one animation in the file.
pub const ANIMATION_NAME: &str = "performance";

/// Name of the skin (a viewer's armature).
pub const SKIN_NAME: &str = "pianist";

/// Appends `values` to the binary chunk as one buffer view with one float accessor of
/// `type_`, with `min_max` for the animation's key times (which glTF requires); returns the
/// accessor.
fn push_floats(
    root: &mut Root,
    bin: &mut Vec<u8>,
    values: &[f32],
    type_: Type,
    min_max: Option<(f32, f32)>,
) -> Index<gj::Accessor> {
    let offset = bin.len();
    for v in values {
        bin.extend_from_slice(&v.to_le_bytes());
    }
    let view = root.push(gj::buffer::View {
        buffer: Index::new(0),
        byte_length: USize64::from(bin.len() - offset),
        byte_offset: Some(USize64::from(offset)),
        byte_stride: None,
        name: None,
        target: None,
        extensions: None,
        extras: Default::default(),
    });
    root.push(gj::Accessor {
        buffer_view: Some(view),
        byte_offset: None,
        count: USize64::from(values.len() / type_.multiplicity()),
        component_type: Checked::Valid(GenericComponentType(ComponentType::F32)),
        extensions: None,
        extras: Default::default(),
        type_: Checked::Valid(type_),
        min: min_max.map(|(min, _)| gj::Value::from(vec![min])),
        max: min_max.map(|(_, max)| gj::Value::from(vec![max])),
        name: None,
        normalized: false,
        sparse: None,
    })
}

fn f32s(v: DVec3) -> [f32; 3] {
    v.as_vec3().to_array()
}

/// Writes `poses` as a GLB file to `out`, the skin's bind pose being `rig`'s rest pose.
pub fn write_glb(out: &mut dyn Write, rig: &Rig, poses: &[Pose3]) -> io::Result<()> {
    let mut root = Root {
        asset: gj::Asset {
            generator: Some(format!("pianist {}", env!("CARGO_PKG_VERSION"))),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut bin = Vec::new();

    // Nodes: the rig's joints, the rest offsets as translations.
    let mut rest_world = [DVec3::ZERO; RIG_JOINT_COUNT];
    for (j, joint) in RIG_JOINTS.iter().enumerate() {
        let translation = match joint.parent {
            None => rig.root_rest_m,
            Some(_) => rig.offsets_m[j],
        };
        rest_world[j] = joint.parent.map_or(DVec3::ZERO, |p| rest_world[p]) + translation;
        let children: Vec<Index<gj::Node>> = (j + 1..RIG_JOINT_COUNT)
            .filter(|&c| RIG_JOINTS[c].parent == Some(j))
            .map(|c| Index::new(c as u32))
            .collect();
        root.push(gj::Node {
            name: Some(joint.name.to_owned()),
            translation: Some(f32s(translation)),
            children: (!children.is_empty()).then_some(children),
            ..Default::default()
        });
    }
    let scene = root.push(gj::Scene {
        name: Some("pianist".to_owned()),
        nodes: vec![Index::new(0)],
        extensions: None,
        extras: Default::default(),
    });
    root.scene = Some(scene);

    // The skin: the bind pose is the rest pose, whose global rotations are the identity.
    let inverse_bind: Vec<f32> = rest_world
        .iter()
        .flat_map(|p| DMat4::from_translation(-*p).as_mat4().to_cols_array())
        .collect();
    let inverse_bind = push_floats(&mut root, &mut bin, &inverse_bind, Type::Mat4, None);
    root.push(gj::Skin {
        name: Some(SKIN_NAME.to_owned()),
        joints: (0..RIG_JOINT_COUNT as u32).map(Index::new).collect(),
        inverse_bind_matrices: Some(inverse_bind),
        skeleton: Some(Index::new(0)),
        extensions: None,
        extras: Default::default(),
    });

    if !poses.is_empty() {
        let animation = animation(&mut root, &mut bin, rig, poses);
        root.push(animation);
    }

    root.push(gj::Buffer {
        byte_length: USize64::from(bin.len()),
        name: None,
        uri: None,
        extensions: None,
        extras: Default::default(),
    });
    let json = root.to_vec().map_err(io::Error::other)?;
    // The header's length is filled in by the writer.
    let glb = Glb {
        header: Header {
            magic: *b"glTF",
            version: 2,
            length: 0,
        },
        json: Cow::Owned(json),
        bin: Some(Cow::Owned(bin)),
    };
    if glb.json.len() + glb.bin.as_ref().map_or(0, |b| b.len()) > (u32::MAX - 64) as usize {
        return Err(io::Error::other("the GLB file would exceed 4 GiB"));
    }
    glb.to_writer(out).map_err(|e| match e {
        gltf::Error::Io(e) => e,
        other => io::Error::other(other),
    })
}

/// The animation: the keys' times, the root's translation, every joint's rotation.
fn animation(root: &mut Root, bin: &mut Vec<u8>, rig: &Rig, poses: &[Pose3]) -> gj::Animation {
    let n = poses.len();
    let times: Vec<f32> = (0..n)
        .map(|i| (i as f64 * GLTF_FRAME_TIME_S) as f32)
        .collect();
    let last = times[n - 1];
    let mut translations = Vec::with_capacity(3 * n);
    let mut rotations: Vec<Vec<f32>> = (0..RIG_JOINT_COUNT)
        .map(|_| Vec::with_capacity(4 * n))
        .collect();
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
    let input = push_floats(root, bin, &times, Type::Scalar, Some((0.0, last)));
    let mut samplers = Vec::with_capacity(RIG_JOINT_COUNT + 1);
    let mut channels = Vec::with_capacity(RIG_JOINT_COUNT + 1);
    let mut channel = |samplers: &mut Vec<Sampler>, output, node: usize, path| {
        let sampler = Index::push(
            samplers,
            Sampler {
                input,
                output,
                interpolation: Checked::Valid(Interpolation::Linear),
                extensions: None,
                extras: Default::default(),
            },
        );
        channels.push(Channel {
            sampler,
            target: Target {
                node: Index::new(node as u32),
                path: Checked::Valid(path),
                extensions: None,
                extras: Default::default(),
            },
            extensions: None,
            extras: Default::default(),
        });
    };
    let output = push_floats(root, bin, &translations, Type::Vec3, None);
    channel(&mut samplers, output, 0, Property::Translation);
    for (j, values) in rotations.iter().enumerate() {
        let output = push_floats(root, bin, values, Type::Vec4, None);
        channel(&mut samplers, output, j, Property::Rotation);
    }
    gj::Animation {
        name: Some(ANIMATION_NAME.to_owned()),
        channels,
        samplers,
        extensions: None,
        extras: Default::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::rig::test_bodies::{moving, rest};
    use crate::body::{JOINT3_COUNT, JOINT3_NAMES};
    use glam::Mat4;
    use gltf::animation::util::ReadOutputs;

    /// The file is read back with `gltf`'s validating reader, and the skeleton it animates is
    /// rebuilt from the document alone (hierarchy, rest translations, keys), as a viewer does.
    #[test]
    fn the_animation_read_back_reproduces_the_body_to_a_millimetre() {
        let rig = Rig::from_rest(&rest());
        let poses = moving(240);
        let mut out = Vec::new();
        write_glb(&mut out, &rig, &poses).expect("write");
        let gltf = gltf::Gltf::from_slice(&out).expect("a valid GLB");
        let blob = gltf.blob.as_deref().expect("a BIN chunk");
        let nodes: Vec<gltf::Node> = gltf.document.nodes().collect();
        assert_eq!(nodes.len(), RIG_JOINT_COUNT);
        let mut parent = vec![None; nodes.len()];
        for node in &nodes {
            for child in node.children() {
                parent[child.index()] = Some(node.index());
            }
        }
        let rest_t: Vec<DVec3> = nodes
            .iter()
            .map(|n| DVec3::from_array(n.transform().decomposed().0.map(f64::from)))
            .collect();

        // The skin binds the rest pose: each inverse bind matrix undoes its joint's rest
        // global transform.
        let skin = gltf.document.skins().next().expect("a skin");
        assert_eq!(skin.name(), Some(SKIN_NAME));
        let ibm: Vec<[[f32; 4]; 4]> = skin
            .reader(|_| Some(blob))
            .read_inverse_bind_matrices()
            .expect("inverse bind matrices")
            .collect();
        let mut rest_global = vec![DMat4::IDENTITY; nodes.len()];
        for j in 0..nodes.len() {
            rest_global[j] = parent[j].map_or(DMat4::IDENTITY, |p| rest_global[p])
                * DMat4::from_translation(rest_t[j]);
        }
        for (k, joint) in skin.joints().enumerate() {
            let m = Mat4::from_cols_array_2d(&ibm[k]).as_dmat4();
            let j = joint.index();
            assert!(
                (m * rest_global[j]).abs_diff_eq(DMat4::IDENTITY, 1e-5),
                "joint {j}"
            );
        }

        let animation = gltf.document.animations().next().expect("an animation");
        assert_eq!(animation.name(), Some(ANIMATION_NAME));
        let mut translation = vec![rest_t.clone(); poses.len()];
        let mut rotation = vec![vec![DQuat::IDENTITY; nodes.len()]; poses.len()];
        for channel in animation.channels() {
            let reader = channel.reader(|_| Some(blob));
            let times: Vec<f32> = reader.read_inputs().expect("key times").collect();
            assert_eq!(times.len(), poses.len());
            for (i, t) in times.iter().enumerate() {
                assert!((f64::from(*t) - i as f64 / 30.0).abs() < 1e-5);
            }
            let node = channel.target().node().index();
            match reader.read_outputs().expect("key values") {
                ReadOutputs::Translations(values) => {
                    for (i, v) in values.enumerate() {
                        translation[i][node] = DVec3::from_array(v.map(f64::from));
                    }
                }
                ReadOutputs::Rotations(values) => {
                    for (i, v) in values.into_f32().enumerate() {
                        rotation[i][node] = DQuat::from_array(v.map(f64::from));
                    }
                }
                _ => panic!("a channel that is neither translation nor rotation"),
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
                let node = nodes
                    .iter()
                    .position(|n| n.name() == Some(name))
                    .expect(name);
                let got = global[node].w_axis.truncate();
                let want = DVec3::from_array(pose.joints_m[b].map(f64::from));
                worst_m = worst_m.max((got - want).length());
            }
        }
        eprintln!(
            "glTF forward kinematics: worst error {:.4} mm",
            worst_m * 1e3
        );
        assert!(worst_m < 1e-3, "worst FK error {worst_m} m");
    }
}
