//! Files in and out: atomic writes, and the motion formats (the project's JSON, CSV, JSON
//! Lines, OpenPose import).

pub mod atomic;
pub mod avatar;
pub mod bvh;
pub mod gltf;
pub mod motion;
pub mod same_file;
