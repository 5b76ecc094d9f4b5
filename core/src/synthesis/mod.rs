//! Music and motion made without recordings: the seeded composer of piano pieces and the
//! procedural performer.

pub mod compose;
pub mod procedural;
