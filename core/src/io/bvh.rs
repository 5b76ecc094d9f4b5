//! BVH (Biovision Hierarchy) export of the 3-D body, for Blender, MotionBuilder and the
//! retargeting tools that read motion capture.
//!
//! The hierarchy is the [`Rig`]'s: joints named after the body's joints ([`JOINT3_NAMES`]:
//! `pelvis`, `spine`, `neck`, `nose`, `right_shoulder`, ...) plus the `right_clavicle` and
//! `left_clavicle` helpers at the neck, and an End Site beyond each leaf (`nose`,
//! `right_hand`, `left_hand`). Offsets are the rest pose's bone vectors in metres in the body's
//! world frame (`y` up, the player facing `-z`, BVH's usual axes). The root `pelvis` has a zero
//! offset and six channels (`Xposition Yposition Zposition Zrotation Xrotation Yrotation`:
//! its position in the world, so readers that add the offset and readers that do not agree);
//! every other joint has three (`Zrotation Xrotation Yrotation`), in degrees, the rotation
//! matrix being `Rz * Rx * Ry`. One frame per video frame, `Frame Time` 1/30 s.
//!
//! [`JOINT3_NAMES`]: crate::body::JOINT3_NAMES

use std::io::{self, Write};

use glam::{DQuat, EulerRot};

use crate::body::rig::{Rig, RigFrame, RIG_JOINTS, RIG_JOINT_COUNT};
use crate::body::Pose3;

/// Seconds per BVH frame: one video frame.
pub const BVH_FRAME_TIME_S: f64 = 1.0 / 30.0;

/// The Euler order of every rotation channel: `Zrotation Xrotation Yrotation`.
const ROTATION_CHANNELS: &str = "Zrotation Xrotation Yrotation";

/// Writes `poses` as BVH to `out`, the hierarchy's rest pose being `rig`'s.
pub fn write_bvh(out: &mut dyn Write, rig: &Rig, poses: &[Pose3]) -> io::Result<()> {
    write_hierarchy(out, rig)?;
    writeln!(out, "MOTION")?;
    writeln!(out, "Frames: {}", poses.len())?;
    writeln!(out, "Frame Time: {BVH_FRAME_TIME_S:.9}")?;
    let order: Vec<usize> = file_order().collect();
    let mut line = String::with_capacity(16 * (3 + 3 * RIG_JOINT_COUNT));
    let mut previous: Option<[[f64; 3]; RIG_JOINT_COUNT]> = None;
    for pose in poses {
        line.clear();
        let frame = rig.solve(pose);
        let mut angles = [[0.0; 3]; RIG_JOINT_COUNT];
        for (j, a) in angles.iter_mut().enumerate() {
            *a = zxy_degrees(frame.local[j]);
            if let Some(prev) = &previous {
                unwrap_degrees(a, &prev[j]);
            }
        }
        format_frame(&mut line, &frame, &order, &angles);
        previous = Some(angles);
        out.write_all(line.as_bytes())?;
    }
    Ok(())
}

/// Moves each angle by whole turns to the one nearest the previous frame's, so a reader that
/// interpolates between frames does not spin a joint round when an angle crosses +-180.
fn unwrap_degrees(angles: &mut [f64; 3], previous: &[f64; 3]) {
    for (a, p) in angles.iter_mut().zip(previous) {
        *a -= 360.0 * ((*a - p) / 360.0).round();
    }
}

fn write_hierarchy(out: &mut dyn Write, rig: &Rig) -> io::Result<()> {
    writeln!(out, "HIERARCHY")?;
    write_joint(out, rig, 0, 0)
}

fn write_joint(out: &mut dyn Write, rig: &Rig, joint: usize, depth: usize) -> io::Result<()> {
    let indent = "\t".repeat(depth);
    let info = &RIG_JOINTS[joint];
    let kind = if info.parent.is_none() {
        "ROOT"
    } else {
        "JOINT"
    };
    writeln!(out, "{indent}{kind} {}", info.name)?;
    writeln!(out, "{indent}{{")?;
    let o = rig.offsets_m[joint];
    writeln!(out, "{indent}\tOFFSET {:.6} {:.6} {:.6}", o.x, o.y, o.z)?;
    if info.parent.is_none() {
        writeln!(
            out,
            "{indent}\tCHANNELS 6 Xposition Yposition Zposition {ROTATION_CHANNELS}"
        )?;
    } else {
        writeln!(out, "{indent}\tCHANNELS 3 {ROTATION_CHANNELS}")?;
    }
    let children: Vec<usize> = (joint + 1..RIG_JOINT_COUNT)
        .filter(|&c| RIG_JOINTS[c].parent == Some(joint))
        .collect();
    if children.is_empty() {
        let e = rig.leaf_end_m(joint);
        writeln!(out, "{indent}\tEnd Site")?;
        writeln!(out, "{indent}\t{{")?;
        writeln!(out, "{indent}\t\tOFFSET {:.6} {:.6} {:.6}", e.x, e.y, e.z)?;
        writeln!(out, "{indent}\t}}")?;
    }
    for child in children {
        write_joint(out, rig, child, depth + 1)?;
    }
    writeln!(out, "{indent}}}")
}

/// Euler angles in degrees `[z, x, y]` with `Rz * Rx * Ry = q`.
pub fn zxy_degrees(q: DQuat) -> [f64; 3] {
    let (z, x, y) = q.to_euler(EulerRot::ZXY);
    [z.to_degrees(), x.to_degrees(), y.to_degrees()]
}

/// One motion line: the root position, then every joint's `Z X Y` rotation, in file order.
fn format_frame(line: &mut String, frame: &RigFrame, order: &[usize], angles: &[[f64; 3]]) {
    use std::fmt::Write as _;
    let r = frame.root_m;
    // Writing to a String cannot fail.
    let _ = write!(line, "{:.6} {:.6} {:.6}", r.x, r.y, r.z);
    for &joint in order {
        for angle in angles[joint] {
            let _ = write!(line, " {angle:.6}");
        }
    }
    line.push('\n');
}

/// The rig's joints in the order the hierarchy lists them (depth first, children in index
/// order), which is the order of each motion line's channels.
pub fn file_order() -> impl Iterator<Item = usize> {
    let mut order = Vec::with_capacity(RIG_JOINT_COUNT);
    let mut stack = vec![0usize];
    while let Some(j) = stack.pop() {
        order.push(j);
        let children = (j + 1..RIG_JOINT_COUNT).filter(|&c| RIG_JOINTS[c].parent == Some(j));
        let mut children: Vec<usize> = children.collect();
        children.reverse();
        stack.extend(children);
    }
    order.into_iter()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::rig::test_bodies::{moving, rest};
    use crate::body::{JOINT3_COUNT, JOINT3_NAMES};
    use glam::{DMat3, DVec3};

    /// A joint parsed back from a BVH file.
    struct Parsed {
        name: String,
        parent: Option<usize>,
        offset: DVec3,
        channels: Vec<String>,
    }

    /// A minimal BVH reader, independent of the writer: the hierarchy, then the motion.
    fn parse(text: &str) -> (Vec<Parsed>, f64, Vec<Vec<f64>>) {
        let mut tokens = text.split_whitespace().peekable();
        let mut joints: Vec<Parsed> = Vec::new();
        let mut stack: Vec<Option<usize>> = Vec::new();
        let mut in_end_site = false;
        let num = |t: Option<&str>| t.expect("token").parse::<f64>().expect("number");
        assert_eq!(tokens.next(), Some("HIERARCHY"));
        loop {
            match tokens.next().expect("token") {
                "ROOT" | "JOINT" => {
                    let name = tokens.next().expect("name").to_owned();
                    let parent = stack.last().copied().flatten();
                    joints.push(Parsed {
                        name,
                        parent,
                        offset: DVec3::ZERO,
                        channels: Vec::new(),
                    });
                }
                "End" => {
                    assert_eq!(tokens.next(), Some("Site"));
                    in_end_site = true;
                }
                "{" => stack.push(if in_end_site {
                    None
                } else {
                    Some(joints.len() - 1)
                }),
                "}" => {
                    stack.pop();
                    in_end_site = false;
                    if stack.is_empty() {
                        break;
                    }
                }
                "OFFSET" => {
                    let o = DVec3::new(num(tokens.next()), num(tokens.next()), num(tokens.next()));
                    if !in_end_site {
                        joints.last_mut().expect("joint").offset = o;
                    }
                }
                "CHANNELS" => {
                    let n = num(tokens.next()) as usize;
                    let channels = (0..n).map(|_| tokens.next().expect("channel").to_owned());
                    joints.last_mut().expect("joint").channels = channels.collect();
                }
                other => panic!("unexpected token {other}"),
            }
        }
        assert_eq!(tokens.next(), Some("MOTION"));
        assert_eq!(tokens.next(), Some("Frames:"));
        let frames = num(tokens.next()) as usize;
        assert_eq!(
            (tokens.next(), tokens.next()),
            (Some("Frame"), Some("Time:"))
        );
        let frame_time = num(tokens.next());
        let per_frame: usize = joints.iter().map(|j| j.channels.len()).sum();
        let values: Vec<f64> = tokens.map(|t| t.parse().expect("number")).collect();
        assert_eq!(values.len(), frames * per_frame);
        let motion = values.chunks(per_frame).map(<[f64]>::to_vec).collect();
        (joints, frame_time, motion)
    }

    /// Forward kinematics of one parsed frame: world positions of the joints.
    fn forward(joints: &[Parsed], values: &[f64]) -> Vec<DVec3> {
        let mut rot = Vec::<DMat3>::new();
        let mut pos = Vec::<DVec3>::new();
        let mut k = 0;
        for joint in joints {
            let mut local_t = joint.offset;
            let mut local_r = DMat3::IDENTITY;
            for channel in &joint.channels {
                let v = values[k];
                k += 1;
                match channel.as_str() {
                    "Xposition" => local_t.x += v,
                    "Yposition" => local_t.y += v,
                    "Zposition" => local_t.z += v,
                    "Xrotation" => local_r *= DMat3::from_rotation_x(v.to_radians()),
                    "Yrotation" => local_r *= DMat3::from_rotation_y(v.to_radians()),
                    "Zrotation" => local_r *= DMat3::from_rotation_z(v.to_radians()),
                    other => panic!("channel {other}"),
                }
            }
            match joint.parent {
                None => {
                    pos.push(local_t);
                    rot.push(local_r);
                }
                Some(p) => {
                    pos.push(pos[p] + rot[p] * local_t);
                    rot.push(rot[p] * local_r);
                }
            }
        }
        pos
    }

    #[test]
    fn forward_kinematics_of_the_written_file_reproduces_the_body_to_a_millimetre() {
        let rig = Rig::from_rest(&rest());
        let poses = moving(240);
        let mut out = Vec::new();
        write_bvh(&mut out, &rig, &poses).expect("write");
        let (joints, frame_time, motion) = parse(std::str::from_utf8(&out).expect("utf-8"));
        assert!((frame_time - 1.0 / 30.0).abs() < 1e-8);
        assert_eq!(motion.len(), poses.len());
        assert_eq!(joints.len(), RIG_JOINT_COUNT);
        let mut worst_m = 0.0f64;
        for (pose, values) in poses.iter().zip(&motion) {
            let fk = forward(&joints, values);
            for (b, name) in JOINT3_NAMES.iter().enumerate().take(JOINT3_COUNT) {
                let j = joints.iter().position(|j| j.name == *name).expect(name);
                let want = DVec3::from_array(pose.joints_m[b].map(f64::from));
                worst_m = worst_m.max((fk[j] - want).length());
            }
        }
        eprintln!(
            "BVH forward kinematics: worst error {:.4} mm",
            worst_m * 1e3
        );
        assert!(worst_m < 1e-3, "worst FK error {worst_m} m");
        // The rest hierarchy is the rig's.
        for (j, joint) in RIG_JOINTS.iter().enumerate() {
            let p = joints
                .iter()
                .position(|x| x.name == joint.name)
                .expect("joint");
            assert!((joints[p].offset - rig.offsets_m[j]).length() < 1e-6);
            let parent = joints[p].parent.map(|q| joints[q].name.as_str());
            assert_eq!(parent, joint.parent.map(|q| RIG_JOINTS[q].name));
        }
    }

    #[test]
    fn euler_angles_compose_as_rz_rx_ry() {
        let q = DQuat::from_euler(EulerRot::YXZ, 0.3, -0.7, 1.1);
        let [z, x, y] = zxy_degrees(q);
        let m = DMat3::from_rotation_z(z.to_radians())
            * DMat3::from_rotation_x(x.to_radians())
            * DMat3::from_rotation_y(y.to_radians());
        let v = DVec3::new(0.2, -0.5, 0.9);
        assert!((m * v - q * v).length() < 1e-12);
    }
}
