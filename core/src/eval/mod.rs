//! Evaluation like the paper: ASAP discovery ([`asap`]), leave-one-piece-out training and
//! testing ([`lopo`]) and its report (Markdown table and chart).

use std::path::PathBuf;

use crate::input::piece::PieceError;
use crate::training::train::TrainError;

pub mod asap;
pub mod compare;
pub mod lopo;
mod report;

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The dataset directory does not exist or is not a directory.
    #[error("{0}: not a directory")]
    NotADirectory(PathBuf),
    /// A directory could not be listed.
    #[error("{path}: cannot read the directory: {source}")]
    ReadDir {
        /// The directory.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The dataset holds no performance MIDI file.
    #[error("{0}: no performance MIDI files (*.mid other than midi_score.mid)")]
    NoPerformances(PathBuf),
    /// Leave-one-piece-out needs a piece to hold out and one to train on.
    #[error("leave-one-piece-out needs at least 2 pieces, got {0}")]
    TooFewPieces(usize),
    /// No player (style preset) to play the pieces.
    #[error("no players: give at least one style preset")]
    NoPlayers,
    /// A performance could not be read.
    #[error(transparent)]
    Piece(#[from] PieceError),
    /// Training a fold's model failed.
    #[error("fold {piece}, {condition}: {source}")]
    Train {
        /// The held-out piece.
        piece: String,
        /// The condition whose model failed.
        condition: String,
        /// What failed.
        source: TrainError,
    },
    /// A report could not be written.
    #[error(transparent)]
    Write(#[from] crate::io::atomic::AtomicWriteError),
    /// The chart could not be drawn.
    #[error("{path}: cannot draw the chart: {reason}")]
    Chart {
        /// The chart file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}
