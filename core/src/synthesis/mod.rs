//! Music and motion made without recordings: the seeded composer of piano pieces, the
//! procedural performer and the postural drift it shares with the networks trained on it.

pub mod compose;
pub mod drift;
pub mod music_means;
pub mod procedural;
pub mod spring;
