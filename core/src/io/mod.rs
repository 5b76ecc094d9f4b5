//! Files in and out: the motion formats (the project's JSON, CSV, JSON Lines, OpenPose import).

pub mod motion;
