//! Skeleton Pianist engine: MIDI and beats in, a 30 fps upper-body pianist skeleton out.
//!
//! The method is Li, Maezawa and Duan, "Skeleton plays piano" (ISMIR 2018): a piano-roll CNN
//! and a metric CNN feed a two-layer LSTM that predicts 8 joints per video frame. This crate
//! knows nothing of plugins: the plugin and the `pianist` command line both drive it.

pub mod body;
pub mod chainer;
pub mod chainer_forward;
pub mod compose;
pub mod dataset;
pub mod engine;
pub mod eval;
pub mod fast;
pub mod frames;
pub mod generate;
pub mod hands;
pub mod metric;
pub mod model;
pub mod model_file;
pub mod motion;
pub mod notes;
pub mod piece;
pub mod procedural;
#[cfg(feature = "cli")]
pub mod render;
pub mod skeleton;
pub mod smooth;
pub mod train;
pub mod window;
