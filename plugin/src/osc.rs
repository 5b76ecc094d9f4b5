//! OSC output over UDP (worker thread only).
//!
//! Every address starts with the instance's prefix (default `/pianist`, saved with the
//! project), so the players of a duet can send to one port and a visuals patch tells them apart
//! (`/duet/left/skeleton`, `/duet/right/skeleton`). Per frame one time-tagged bundle:
//! - `PREFIX/skeleton i f f f*16`: frame index, host seconds, host quarter notes, then
//!   `x0 y0 .. x7 y7` in image-plane coordinates scaled to 0..1 (x right, y down), OpenPose order;
//! - `PREFIX/joint/<name> f f` for each joint (`nose`, `neck`, `right_shoulder`, ...);
//! - `PREFIX/skeleton3d i f f f*36`: frame index, host seconds, host quarter notes, then
//!   `x y z` in metres for each of the seated 3-D body's 12 joints (`pelvis`, `spine`, `neck`,
//!   `nose`, `right_shoulder`, `right_elbow`, `right_wrist`, `right_hand`, `left_shoulder`,
//!   `left_elbow`, `left_wrist`, `left_hand`): `x` toward the treble, `y` up, `z` from the keys
//!   toward the player, origin on the floor under middle C's front edge. In procedural mode
//!   (at *Motion scale* 1) it is the performer's own body, whose wrists are over the keys it
//!   plays and whose projection is the 2-D skeleton; a network's 2-D pose is lifted to the
//!   body ([`pianist_core::body::lift`]).
//!
//! About once a second, and whenever frames were dropped, a plain message
//! `PREFIX/status i i i f` = frames dropped by the audio thread, bundles sent, latency in
//! samples, mean engine time per frame in milliseconds.

use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::SystemTime;

use pianist_core::body::lift::{lift_pose, LiftBody, LiftReport, PinholeCamera};
use pianist_core::body::{Pose3, JOINT3_COUNT};
use pianist_core::skeleton::{ImagePlane, Pose, JOINT_COUNT, JOINT_NAMES};
use rosc::{OscBundle, OscMessage, OscPacket, OscTime, OscType};

/// The address prefix of an instance that was not given another.
pub const DEFAULT_OSC_PREFIX: &str = "/pianist";
/// Address of the whole-skeleton message, after the prefix.
pub const SKELETON_ADDRESS: &str = "/skeleton";
/// Start of the per-joint messages' addresses, after the prefix.
pub const JOINT_ADDRESS: &str = "/joint/";
/// Address of the 3-D skeleton message, after the prefix.
pub const SKELETON3D_ADDRESS: &str = "/skeleton3d";
/// Address of the status message, after the prefix.
pub const STATUS_ADDRESS: &str = "/status";

/// Why `prefix` cannot start OSC addresses, or `None` when it can: one or more `/`-separated
/// parts of printable ASCII without spaces or the characters OSC reserves for patterns
/// (`#*,/?[]{}`), e.g. `/pianist` or `/duet/left`.
pub fn osc_prefix_problem(prefix: &str) -> Option<&'static str> {
    if !prefix.starts_with('/') {
        return Some("must start with '/'");
    }
    if prefix.ends_with('/') {
        return Some("must not end with '/'");
    }
    if prefix.split('/').skip(1).any(str::is_empty) {
        return Some("has an empty part ('//')");
    }
    if prefix.len() > 128 {
        return Some("is longer than 128 characters");
    }
    let allowed = |c: char| c.is_ascii_graphic() && !"#*,?[]{}".contains(c);
    if !prefix.chars().all(allowed) {
        return Some("may hold only printable ASCII without spaces or any of # * , ? [ ] { }");
    }
    None
}

/// Why OSC output is not working.
#[derive(Debug, thiserror::Error)]
pub enum OscError {
    /// The target is not `host:port`.
    #[error("OSC target '{0}' is not host:port")]
    BadTarget(String),
    /// The address prefix cannot start OSC addresses.
    #[error("OSC prefix '{}' {reason}", prefix.escape_debug())]
    BadPrefix {
        /// The prefix as typed.
        prefix: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// Binding or sending failed.
    #[error("OSC to {target}: {source}")]
    Io {
        /// The target.
        target: String,
        /// The socket error.
        source: std::io::Error,
    },
}

/// One frame's values as OSC sends them.
#[derive(Clone, Copy, Debug)]
pub struct OscFrame {
    /// Frame index on the host timeline.
    pub frame_index: i64,
    /// Host seconds of the frame.
    pub host_time_s: f64,
    /// Host quarter notes of the frame (sent as -1 when unknown, so receivers get a float).
    pub host_beats: f64,
    /// The pose in image-plane pixels.
    pub pose_px: Pose,
    /// The 3-D body the pose is the projection of, when the generator has one (the
    /// procedural performer's); `None` lifts the pose.
    pub body_m: Option<Pose3>,
}

/// A UDP socket and reusable packet buffers.
pub struct OscSender {
    /// Socket bound to an ephemeral local port.
    socket: UdpSocket,
    /// Resolved destination.
    target: SocketAddr,
    /// The target as the user typed it (for messages).
    target_text: String,
    /// The bundle, rebuilt in place each frame.
    packet: OscPacket,
    /// `PREFIX/status`.
    status_address: String,
    /// Encoding buffer, reused.
    buffer: Vec<u8>,
    /// The camera and body that lift each 2-D pose to the 3-D message.
    lift: (PinholeCamera, LiftBody),
}

impl OscSender {
    /// Resolves `target` (`host:port`) and binds a local socket; every address starts with
    /// `prefix` ([`osc_prefix_problem`] says which are refused).
    pub fn connect(target: &str, prefix: &str) -> Result<Self, OscError> {
        if let Some(reason) = osc_prefix_problem(prefix) {
            return Err(OscError::BadPrefix {
                prefix: prefix.to_owned(),
                reason,
            });
        }
        let addr = target
            .to_socket_addrs()
            .map_err(|_| OscError::BadTarget(target.to_owned()))?
            .next()
            .ok_or_else(|| OscError::BadTarget(target.to_owned()))?;
        let bind: SocketAddr = if addr.is_ipv4() {
            "0.0.0.0:0".parse().expect("valid literal")
        } else {
            "[::]:0".parse().expect("valid literal")
        };
        let io = |source| OscError::Io {
            target: target.to_owned(),
            source,
        };
        let socket = UdpSocket::bind(bind).map_err(io)?;
        socket.set_nonblocking(true).map_err(io)?;
        let mut content = Vec::with_capacity(2 + JOINT_COUNT);
        content.push(OscPacket::Message(OscMessage {
            addr: format!("{prefix}{SKELETON_ADDRESS}"),
            args: vec![OscType::Int(0); 3 + 2 * JOINT_COUNT],
        }));
        for name in JOINT_NAMES {
            content.push(OscPacket::Message(OscMessage {
                addr: format!("{prefix}{JOINT_ADDRESS}{name}"),
                args: vec![OscType::Float(0.0); 2],
            }));
        }
        content.push(OscPacket::Message(OscMessage {
            addr: format!("{prefix}{SKELETON3D_ADDRESS}"),
            args: vec![OscType::Int(0); 3 + 3 * JOINT3_COUNT],
        }));
        Ok(OscSender {
            socket,
            target: addr,
            target_text: target.to_owned(),
            packet: OscPacket::Bundle(OscBundle {
                timetag: OscTime {
                    seconds: 0,
                    fractional: 1,
                },
                content,
            }),
            status_address: format!("{prefix}{STATUS_ADDRESS}"),
            buffer: Vec::with_capacity(1024),
            lift: (PinholeCamera::authors(), LiftBody::rest()),
        })
    }

    /// The target as typed.
    pub fn target(&self) -> &str {
        &self.target_text
    }

    /// Sends one frame's bundle, time-tagged with the current wall-clock time.
    pub fn send_frame(&mut self, frame: &OscFrame, plane: &ImagePlane) -> Result<(), OscError> {
        let body_m = frame.body_m.unwrap_or_else(|| {
            let (camera, body) = &self.lift;
            lift_pose(camera, body, &frame.pose_px, &mut LiftReport::default())
        });
        fill_bundle(&mut self.packet, frame, plane, &body_m, SystemTime::now());
        self.send_packet()
    }

    /// Sends the status message.
    pub fn send_status(
        &mut self,
        dropped: u64,
        sent: u64,
        latency_samples: u32,
        inference_ms: f32,
    ) -> Result<(), OscError> {
        let status = OscPacket::Message(OscMessage {
            addr: self.status_address.clone(),
            args: vec![
                OscType::Int(dropped.min(i32::MAX as u64) as i32),
                OscType::Int(sent.min(i32::MAX as u64) as i32),
                OscType::Int(latency_samples.min(i32::MAX as u32) as i32),
                OscType::Float(inference_ms),
            ],
        });
        self.buffer.clear();
        rosc::encoder::encode_into(&status, &mut self.buffer).expect("Vec output is infallible");
        self.send_buffer()
    }

    fn send_packet(&mut self) -> Result<(), OscError> {
        self.buffer.clear();
        rosc::encoder::encode_into(&self.packet, &mut self.buffer)
            .expect("Vec output is infallible");
        self.send_buffer()
    }

    fn send_buffer(&mut self) -> Result<(), OscError> {
        match self.socket.send_to(&self.buffer, self.target) {
            Ok(_) => Ok(()),
            Err(source) => Err(OscError::Io {
                target: self.target_text.clone(),
                source,
            }),
        }
    }
}

/// Writes a frame's values into the bundle's preallocated arguments: the 2-D skeleton, the
/// joints, then the 3-D body `body_m`.
fn fill_bundle(
    packet: &mut OscPacket,
    frame: &OscFrame,
    plane: &ImagePlane,
    body_m: &Pose3,
    now: SystemTime,
) {
    let OscPacket::Bundle(bundle) = packet else {
        return;
    };
    bundle.timetag = OscTime::try_from(now).unwrap_or(OscTime {
        seconds: 0,
        fractional: 1,
    });
    let unit = plane.to_unit(&frame.pose_px);
    let finite = |v: f32| if v.is_finite() { v } else { 0.0 };
    let beats = if frame.host_beats.is_finite() {
        frame.host_beats
    } else {
        -1.0
    };
    let header = |args: &mut [OscType]| {
        args[0] = OscType::Int(frame.frame_index.clamp(i32::MIN as i64, i32::MAX as i64) as i32);
        args[1] = OscType::Float(frame.host_time_s as f32);
        args[2] = OscType::Float(beats as f32);
    };
    for (i, item) in bundle.content.iter_mut().enumerate() {
        let OscPacket::Message(msg) = item else {
            continue;
        };
        match i {
            0 => {
                header(&mut msg.args);
                for (j, xy) in unit.joints.iter().enumerate() {
                    msg.args[3 + 2 * j] = OscType::Float(finite(xy[0]));
                    msg.args[4 + 2 * j] = OscType::Float(finite(xy[1]));
                }
            }
            1..=JOINT_COUNT => {
                let xy = unit.joints[i - 1];
                msg.args[0] = OscType::Float(finite(xy[0]));
                msg.args[1] = OscType::Float(finite(xy[1]));
            }
            _ => {
                header(&mut msg.args);
                for (j, xyz) in body_m.joints_m.iter().enumerate() {
                    for (k, v) in xyz.iter().enumerate() {
                        msg.args[3 + 3 * j + k] = OscType::Float(finite(*v));
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundle_follows_the_schema_and_reaches_a_socket() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(std::time::Duration::from_secs(5)))
            .unwrap();
        let mut tx =
            OscSender::connect(&rx.local_addr().unwrap().to_string(), DEFAULT_OSC_PREFIX).unwrap();
        let plane = ImagePlane::default();
        let pose = Pose::from_interleaved(&[
            360.0, 240.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 720.0, 480.0,
        ]);
        let frame = OscFrame {
            frame_index: 42,
            host_time_s: 1.4,
            host_beats: 2.8,
            pose_px: pose,
            body_m: None,
        };
        tx.send_frame(&frame, &plane).unwrap();
        let mut buf = [0u8; 2048];
        let n = rx.recv(&mut buf).unwrap();
        let (_, packet) = rosc::decoder::decode_udp(&buf[..n]).unwrap();
        let OscPacket::Bundle(bundle) = packet else {
            panic!("not a bundle")
        };
        assert_eq!(bundle.content.len(), 10);
        let OscPacket::Message(skeleton) = &bundle.content[0] else {
            panic!()
        };
        assert_eq!(skeleton.addr, "/pianist/skeleton");
        assert_eq!(skeleton.args.len(), 19);
        assert_eq!(skeleton.args[0], OscType::Int(42));
        assert_eq!(skeleton.args[3], OscType::Float(0.5));
        assert_eq!(skeleton.args[4], OscType::Float(0.5));
        let OscPacket::Message(wrist) = &bundle.content[8] else {
            panic!()
        };
        assert_eq!(wrist.addr, "/pianist/joint/left_wrist");
        assert_eq!(wrist.args, vec![OscType::Float(1.0), OscType::Float(1.0)]);
        let OscPacket::Message(body) = &bundle.content[9] else {
            panic!()
        };
        assert_eq!(body.addr, "/pianist/skeleton3d");
        assert_eq!(body.args.len(), 3 + 3 * JOINT3_COUNT);
        assert_eq!(body.args[0], OscType::Int(42));
        assert!(body.args[3..]
            .iter()
            .all(|a| matches!(a, OscType::Float(v) if v.is_finite())));
        assert!(OscSender::connect("no port here", DEFAULT_OSC_PREFIX).is_err());
        tx.send_status(1, 2, 3, 4.0).unwrap();
        let n = rx.recv(&mut buf).unwrap();
        let (_, packet) = rosc::decoder::decode_udp(&buf[..n]).unwrap();
        let OscPacket::Message(status) = packet else {
            panic!("status is not a message")
        };
        assert_eq!(status.addr, "/pianist/status");
    }

    #[test]
    fn a_prefix_names_every_address_and_bad_prefixes_are_refused() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(std::time::Duration::from_secs(5)))
            .unwrap();
        let target = rx.local_addr().unwrap().to_string();
        let mut tx = OscSender::connect(&target, "/duet/left").unwrap();
        let frame = OscFrame {
            frame_index: 1,
            host_time_s: 0.0,
            host_beats: 0.0,
            pose_px: Pose::default(),
            body_m: None,
        };
        tx.send_frame(&frame, &ImagePlane::default()).unwrap();
        let mut buf = [0u8; 2048];
        let n = rx.recv(&mut buf).unwrap();
        let (_, OscPacket::Bundle(bundle)) = rosc::decoder::decode_udp(&buf[..n]).unwrap() else {
            panic!("not a bundle")
        };
        let addrs: Vec<String> = bundle
            .content
            .iter()
            .map(|p| match p {
                OscPacket::Message(m) => m.addr.clone(),
                OscPacket::Bundle(_) => panic!("nested bundle"),
            })
            .collect();
        assert_eq!(addrs[0], "/duet/left/skeleton");
        assert_eq!(addrs[1], "/duet/left/joint/nose");
        assert!(addrs.iter().all(|a| a.starts_with("/duet/left/")));
        for bad in [
            "pianist",
            "/pianist/",
            "/a//b",
            "/with space",
            "/star*",
            "/",
            "",
        ] {
            let err = OscSender::connect(&target, bad).err();
            assert!(
                matches!(err, Some(OscError::BadPrefix { .. })),
                "{bad:?} accepted"
            );
        }
        assert!(osc_prefix_problem("/pianist").is_none());
        assert!(osc_prefix_problem("/duet/left_2").is_none());
    }

    /// Sends `frame` to a real socket and returns the joints' floats of the bundle's 3-D
    /// message (after its frame index, seconds and beats).
    fn skeleton3d_sent(frame: &OscFrame) -> Vec<f32> {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(std::time::Duration::from_secs(5)))
            .unwrap();
        let mut tx =
            OscSender::connect(&rx.local_addr().unwrap().to_string(), DEFAULT_OSC_PREFIX).unwrap();
        tx.send_frame(frame, &ImagePlane::default()).unwrap();
        let mut buf = [0u8; 2048];
        let n = rx.recv(&mut buf).unwrap();
        let (_, OscPacket::Bundle(bundle)) = rosc::decoder::decode_udp(&buf[..n]).unwrap() else {
            panic!("not a bundle")
        };
        let Some(OscPacket::Message(message)) = bundle.content.last() else {
            panic!("no 3-D message")
        };
        assert_eq!(message.addr, "/pianist/skeleton3d");
        message.args[3..]
            .iter()
            .map(|a| match a {
                OscType::Float(v) => *v,
                other => panic!("{other:?}"),
            })
            .collect()
    }

    /// The 3-D message is the 2-D pose lifted to the body: its joints, projected through the
    /// lift's camera, land on the 2-D joints that were sent.
    #[test]
    fn the_3d_message_projects_onto_the_2d_pose() {
        use pianist_core::body::JOINT3_OF_2D;
        use pianist_core::synthesis::procedural::REFERENCE_MEAN_POSE_PX;
        let mut pose = Pose {
            joints: REFERENCE_MEAN_POSE_PX,
        };
        pose.joints[pianist_core::skeleton::joint::RIGHT_WRIST][0] += 25.0;
        let frame = OscFrame {
            frame_index: 7,
            host_time_s: 0.2,
            host_beats: 0.4,
            pose_px: pose,
            body_m: None,
        };
        let values: Vec<f64> = skeleton3d_sent(&frame).into_iter().map(f64::from).collect();
        let camera = PinholeCamera::authors();
        for (j2, &j3) in JOINT3_OF_2D.iter().enumerate() {
            let p = glam::DVec3::from_slice(&values[3 * j3..3 * j3 + 3]);
            let [x, y] = camera.project(p).expect("in front of the camera");
            let [u, v] = pose.joints[j2].map(f64::from);
            assert!(
                ((x - u).powi(2) + (y - v).powi(2)).sqrt() < 0.5,
                "joint {j2}: ({x}, {y}) vs ({u}, {v})"
            );
        }
    }

    /// A frame that comes with its body (the procedural performer's) sends that body as it
    /// is, not a lift of the 2-D pose.
    #[test]
    fn a_frame_with_its_body_sends_that_body() {
        use pianist_core::body::lift::LiftBody;
        let mut body = LiftBody::rest().rest;
        for (j, joint) in body.joints_m.iter_mut().enumerate() {
            joint[0] += 0.01 * j as f32;
        }
        let frame = OscFrame {
            frame_index: 3,
            host_time_s: 0.1,
            host_beats: 0.2,
            pose_px: Pose::default(),
            body_m: Some(body),
        };
        let sent = skeleton3d_sent(&frame);
        let expected: Vec<f32> = body.joints_m.iter().flatten().copied().collect();
        assert_eq!(sent, expected);
    }
}
