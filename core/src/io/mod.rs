//! Files in and out: atomic writes, and the motion formats (the project's JSON, CSV, JSON
//! Lines, OpenPose import).

pub mod atomic;
pub mod motion;
pub mod same_file;
