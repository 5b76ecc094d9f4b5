//! What the engine reads: notes and the tempo map from MIDI, beats, which hand plays each note,
//! and from them, on the 30 fps time base, the per-frame records and the network's input
//! windows.

pub mod authors_midi;
pub mod frames;
pub mod hands;
pub mod metric;
pub mod midi;
pub mod piece;
pub mod time;
pub mod window;
