//! Skeleton Pianist engine: MIDI and beats in, a 30 fps upper-body pianist skeleton out.
//!
//! The method is Li, Maezawa and Duan, "Skeleton plays piano" (ISMIR 2018): a piano-roll CNN
//! and a metric CNN feed a two-layer LSTM that predicts 8 joints per video frame. This crate
//! knows nothing of plugins: the plugin and the `pianist` command line both drive it.
//!
//! # Module map
//!
//! | module | what it holds |
//! |---|---|
//! | [`input`] | MIDI, beats, hands and the per-frame records and windows the network reads |
//! | [`network`] | the network (burn), model files, the Chainer import, the fast and Chainer-order evaluators |
//! | [`generate`] | offline generation: a whole piece in, one pose per frame out |
//! | [`live`] | live generation: one frame record in, the newest pose out (the plugin's worker) |
//! | [`synthesis`] | music and motion without recordings: the composer, the procedural performer |
//! | [`training`] | training data sets and the trainer |
//! | [`eval`] | evaluation like the paper: ASAP discovery, leave-one-piece-out, reports |
//! | [`io`] | files: motion formats in and out |
//! | `render` | videos of the skeleton over the piano roll (feature `cli`) |
//! | [`skeleton`], [`body`], [`smooth`] | the 2-D skeleton and image plane, the 3-D body, smoothing |
//! | [`bench`] | the performance benchmark (`pianist bench`) |

pub mod bench;
pub mod body;
pub mod eval;
pub mod generate;
pub mod input;
pub mod io;
pub mod live;
pub mod network;
#[cfg(feature = "cli")]
pub mod render;
pub mod skeleton;
pub mod smooth;
pub mod synthesis;
#[cfg(test)]
pub(crate) mod test_support;
pub mod training;
