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
//! | [`io`] | files: motion formats in and out, the avatar exports (BVH, glTF) |
//! | [`hostile`] | generators of malformed input and the fuzz cases the readers must refuse cleanly |
//! | `render` | videos of the skeleton over the piano roll (feature `cli`) |
//! | [`skeleton`], [`body`], [`smooth`] | the 2-D skeleton and image plane, the 3-D body, smoothing |
//! | [`bench`](mod@bench) | the performance benchmark (`pianist bench`) |
//!
//! # Example: MIDI in, motion out
//!
//! What `pianist generate piece.mid -o piece.json` does, with the embedded default model:
//!
//! ```
//! use pianist_core::generate::{generate, GenerateOptions};
//! use pianist_core::input::piece::{load_piece, PieceOptions};
//! use pianist_core::io::motion::{read_motion_json, write_motion};
//! use pianist_core::network::file::PianistModel;
//! use pianist_core::skeleton::CoordFrame;
//! use pianist_core::synthesis::compose::{compose, to_midi_bytes};
//!
//! let dir = tempfile::tempdir()?;
//! let midi = dir.path().join("piece.mid");
//! std::fs::write(&midi, to_midi_bytes(&compose(1, 4.0)))?; // a 4-second piece
//!
//! let piece = load_piece(&midi, &PieceOptions::default())?;
//! let model = PianistModel::load_spec("embedded")?;
//! let normalized = generate(&model, &piece.frames, &GenerateOptions::default());
//! let plane = model.image_plane();
//! let pixels: Vec<_> = normalized.iter().map(|p| plane.to_pixels(p)).collect();
//!
//! let out = dir.path().join("piece.json");
//! write_motion(&out, &piece.clip(&pixels, CoordFrame::Pixels, Some(plane)), None)?;
//! let written = read_motion_json(&out)?;
//! assert_eq!(written.frames.len(), piece.frames.len());
//! assert!(written.frames.iter().all(|f| f.all_valid()));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod bench;
pub mod body;
pub mod eval;
pub mod generate;
pub mod hostile;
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
