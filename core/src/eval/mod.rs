//! Evaluation like the paper (`pianist eval --lopo`): leave-one-piece-out training and
//! testing over recordings grouped by piece.
//!
//! A *piece* holds one or more performances (in ASAP, the directory of a piece holds one MIDI
//! file per pianist); a *recording* is one performance played by one procedural style preset,
//! the *player*. Each fold holds one piece out, trains on the recordings of the others and
//! tests on the held-out piece's recordings. Conditions:
//!
//! - a model with the metric input, and one without (the metric rows all zero: the paper's
//!   phi_c = 0 ablation);
//! - optionally a model with the metric input and the hand-hint piano-roll channel;
//! - per player: one model per player trained and tested on that player's recordings only;
//! - the mean pose of the fold's training recordings;
//! - the procedural performer as a non-learned baseline: the held-out MIDI played by another
//!   preset with another seed than the ones that made the target.
//!
//! The error is the paper's: mean absolute error per coordinate over the valid joints, in
//! per-recording normalized coordinates, on the raw (unsmoothed) model output.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::generate::{generate, GenerateOptions};
use crate::input::piece::{load_piece, Piece, PieceError, PieceOptions};
use crate::input::window::MetricMode;
use crate::network::file::PianistModel;
use crate::network::model::ModelConfig;
use crate::skeleton::{joint, Pose, JOINT_COUNT};
use crate::synthesis::procedural::Style;
use crate::training::dataset::{mean_pose, procedural_recording};
use crate::training::train::{
    train, MetricModeSetting, Recording, TrainConfig, TrainError, TrainEvent,
};

/// The wrists, whose error the hand hint is meant to lower.
pub const WRIST_JOINTS: [usize; 2] = [joint::RIGHT_WRIST, joint::LEFT_WRIST];

/// Seed distance between a target's performer and the procedural baseline's.
const BASELINE_SEED_OFFSET: u64 = 0x5EED_0000;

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

/// A piece: its name and its performances.
#[derive(Clone, Debug)]
pub struct EvalPiece {
    /// Name for reports (for ASAP, the piece directory relative to the dataset root).
    pub name: String,
    /// The performances, already clipped.
    pub performances: Vec<Piece>,
}

/// One recording: a performance of a piece played by a player.
#[derive(Clone, Debug)]
pub struct EvalRecording {
    /// Index into [`EvalDataset::pieces`].
    pub piece: usize,
    /// Index into the piece's performances.
    pub performance: usize,
    /// Index into [`EvalDataset::players`].
    pub player: usize,
    /// Seed of the procedural performer that made the target.
    pub seed: u64,
    /// Inputs and normalized target motion.
    pub recording: Recording,
}

/// Recordings grouped by piece, each performance played by every player.
#[derive(Clone, Debug)]
pub struct EvalDataset {
    /// Where the data came from, for reports.
    pub source: String,
    /// The pieces.
    pub pieces: Vec<EvalPiece>,
    /// The players: style presets of the procedural performer.
    pub players: Vec<(String, Style)>,
    /// Every (performance, player) pair.
    pub recordings: Vec<EvalRecording>,
    /// Seconds each performance was clipped to, when it was.
    pub clip_s: Option<f64>,
}

impl EvalDataset {
    /// Makes the recordings: every performance (clipped to `clip_s` seconds from its start) is
    /// played by every player, performer seeds from `seed`.
    pub fn new(
        source: impl Into<String>,
        mut pieces: Vec<EvalPiece>,
        players: Vec<(String, Style)>,
        clip_s: Option<f64>,
        seed: u64,
    ) -> Result<Self, EvalError> {
        if players.is_empty() {
            return Err(EvalError::NoPlayers);
        }
        if pieces.len() < 2 {
            return Err(EvalError::TooFewPieces(pieces.len()));
        }
        let mut recordings = Vec::new();
        for (p, piece) in pieces.iter_mut().enumerate() {
            for (k, perf) in piece.performances.iter_mut().enumerate() {
                if let Some(s) = clip_s {
                    perf.frames
                        .truncate((s * crate::input::midi::FPS).round().max(1.0) as usize);
                }
                let perf_name = perf
                    .midi_path
                    .file_stem()
                    .map_or_else(|| format!("{k}"), |s| s.to_string_lossy().into_owned());
                for (pl, (player, style)) in players.iter().enumerate() {
                    let index = recordings.len() as u64;
                    let rec_seed = seed.wrapping_mul(1_000_003).wrapping_add(index);
                    let name = format!("{}/{} ({player})", piece.name, perf_name);
                    let (recording, _, _) = procedural_recording(&name, perf, style, rec_seed);
                    recordings.push(EvalRecording {
                        piece: p,
                        performance: k,
                        player: pl,
                        seed: rec_seed,
                        recording,
                    });
                }
            }
        }
        Ok(EvalDataset {
            source: source.into(),
            pieces,
            players,
            recordings,
            clip_s,
        })
    }

    /// Total frames of all recordings.
    pub fn frame_count(&self) -> usize {
        self.recordings
            .iter()
            .map(|r| r.recording.frames.len())
            .sum()
    }
}

/// The performances of an ASAP-layout dataset: every `*.mid` under `dir` except
/// `midi_score.mid`, grouped by the directory that holds them (one piece per directory),
/// pieces and performances in path order.
pub fn find_asap_performances(dir: &Path) -> Result<Vec<(String, Vec<PathBuf>)>, EvalError> {
    if !dir.is_dir() {
        return Err(EvalError::NotADirectory(dir.to_owned()));
    }
    let mut pieces = Vec::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        let entries = std::fs::read_dir(&d).map_err(|source| EvalError::ReadDir {
            path: d.clone(),
            source,
        })?;
        let mut midis = Vec::new();
        for entry in entries {
            let path = entry
                .map_err(|source| EvalError::ReadDir {
                    path: d.clone(),
                    source,
                })?
                .path();
            if path.is_dir() {
                stack.push(path);
            } else if path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("mid"))
                && path.file_name().is_some_and(|n| n != "midi_score.mid")
            {
                midis.push(path);
            }
        }
        if !midis.is_empty() {
            midis.sort();
            let name = d
                .strip_prefix(dir)
                .ok()
                .filter(|p| !p.as_os_str().is_empty())
                .map_or_else(
                    || d.display().to_string(),
                    |p| p.to_string_lossy().into_owned(),
                );
            pieces.push((name, midis));
        }
    }
    if pieces.is_empty() {
        return Err(EvalError::NoPerformances(dir.to_owned()));
    }
    pieces.sort();
    Ok(pieces)
}

/// `max` of `items` spread evenly over the list (all of them when `max` is `None` or larger),
/// so a bounded run still samples the whole dataset rather than its first directories.
pub fn spread_selection<T: Clone>(items: &[T], max: Option<usize>) -> Vec<T> {
    match max {
        Some(m) if m < items.len() => (0..m).map(|i| items[i * items.len() / m].clone()).collect(),
        _ => items.to_vec(),
    }
}

/// Loads the pieces [`find_asap_performances`] found (beats from each performance's sibling
/// `_annotations.txt`).
pub fn load_asap_pieces(
    found: &[(String, Vec<PathBuf>)],
    options: &PieceOptions,
) -> Result<Vec<EvalPiece>, EvalError> {
    found
        .iter()
        .map(|(name, midis)| {
            Ok(EvalPiece {
                name: name.clone(),
                performances: midis
                    .iter()
                    .map(|m| load_piece(m, options))
                    .collect::<Result<_, _>>()?,
            })
        })
        .collect()
}

/// What is compared.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Condition {
    /// The model with the metric input.
    Metric,
    /// The model without it (metric rows zero in training and testing).
    NoMetric,
    /// The model with the metric input and the hand-hint piano-roll channel.
    HandHint,
    /// One model per player, trained and tested on that player's recordings (with metric).
    PerPlayer,
    /// The mean pose of the fold's training recordings.
    MeanPose,
    /// The procedural performer with another preset and seed than the target's.
    Procedural,
}

impl Condition {
    /// Short label for tables and charts.
    pub fn label(self) -> &'static str {
        match self {
            Condition::Metric => "with metric",
            Condition::NoMetric => "without metric",
            Condition::HandHint => "metric + hand hint",
            Condition::PerPlayer => "per player",
            Condition::MeanPose => "mean pose",
            Condition::Procedural => "procedural",
        }
    }

    /// Whether the condition trains a model.
    pub fn is_learned(self) -> bool {
        matches!(
            self,
            Condition::Metric | Condition::NoMetric | Condition::HandHint | Condition::PerPlayer
        )
    }
}

impl std::fmt::Display for Condition {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// How to run the leave-one-piece-out evaluation.
#[derive(Clone, Debug)]
pub struct LopoOptions {
    /// Training of every model (epochs, joint-only epochs, seed, batch, ...); its `metric`
    /// is set per condition.
    pub train: TrainConfig,
    /// Conditions to run, in report order; baselines cost nearly nothing.
    pub conditions: Vec<Condition>,
}

impl LopoOptions {
    /// The paper's set: with and without metric, per player, mean pose, procedural.
    pub fn paper(train: TrainConfig) -> Self {
        LopoOptions {
            train,
            conditions: vec![
                Condition::Metric,
                Condition::NoMetric,
                Condition::PerPlayer,
                Condition::MeanPose,
                Condition::Procedural,
            ],
        }
    }

    /// The hand-hint comparison: with metric, with metric and hand hint, and the baselines.
    pub fn hand_hint(train: TrainConfig) -> Self {
        LopoOptions {
            train,
            conditions: vec![
                Condition::Metric,
                Condition::HandHint,
                Condition::MeanPose,
                Condition::Procedural,
            ],
        }
    }
}

/// An accumulated absolute error: mean per coordinate when read.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Mae {
    /// Sum of absolute coordinate errors.
    pub sum: f64,
    /// Coordinates summed.
    pub count: usize,
}

impl Mae {
    /// The mean absolute error per coordinate (NaN when nothing was counted).
    pub fn value(&self) -> f64 {
        if self.count == 0 {
            f64::NAN
        } else {
            self.sum / self.count as f64
        }
    }

    /// Adds another accumulation.
    pub fn add(&mut self, other: &Mae) {
        self.sum += other.sum;
        self.count += other.count;
    }

    /// Error of `predicted` against a recording over the valid joints in `joints`.
    pub fn of(predicted: &[Pose], recording: &Recording, joints: &[usize]) -> Mae {
        let mut m = Mae::default();
        for ((p, t), valid) in predicted.iter().zip(&recording.poses).zip(&recording.valid) {
            for &j in joints.iter().filter(|&&j| valid[j]) {
                m.sum += (p.joints[j][0] - t.joints[j][0]).abs() as f64
                    + (p.joints[j][1] - t.joints[j][1]).abs() as f64;
                m.count += 2;
            }
        }
        m
    }
}

/// One recording tested under one condition.
#[derive(Clone, Debug, PartialEq)]
pub struct TestResult {
    /// Index into [`EvalDataset::recordings`].
    pub recording: usize,
    /// The condition.
    pub condition: Condition,
    /// Error over all joints.
    pub all: Mae,
    /// Error over the wrists ([`WRIST_JOINTS`]).
    pub wrist: Mae,
}

/// A model trained in a fold.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainedModel {
    /// Its condition.
    pub condition: Condition,
    /// The player it is for (per-player models only).
    pub player: Option<usize>,
    /// Recordings it was trained on (indices into [`EvalDataset::recordings`]).
    pub train_recordings: Vec<usize>,
    /// Training wall time, s.
    pub train_s: f64,
    /// Training loss of the last epoch.
    pub final_loss: f64,
    /// Joint MAE on the training data in the last epoch.
    pub final_train_mae: f64,
}

/// One held-out piece.
#[derive(Clone, Debug, PartialEq)]
pub struct Fold {
    /// Index into [`EvalDataset::pieces`].
    pub piece: usize,
    /// Recordings tested (the held-out piece's).
    pub test_recordings: Vec<usize>,
    /// Models trained.
    pub models: Vec<TrainedModel>,
    /// Every test result.
    pub results: Vec<TestResult>,
    /// Wall time of the fold (training and testing), s.
    pub wall_s: f64,
}

/// Progress of a run.
#[derive(Clone, Debug)]
pub enum LopoEvent<'a> {
    /// A fold starts.
    FoldStarted {
        /// 0-based fold.
        fold: usize,
        /// Folds in all.
        folds: usize,
        /// The held-out piece.
        piece: &'a str,
    },
    /// A model is being trained (forwarded from the trainer).
    Training {
        /// The condition.
        condition: Condition,
        /// The player of a per-player model.
        player: Option<&'a str>,
        /// The trainer's event.
        event: &'a TrainEvent,
    },
    /// A fold finished.
    FoldDone(&'a Fold),
}

/// Results of a leave-one-piece-out run.
#[derive(Clone, Debug)]
pub struct LopoReport {
    /// Where the data came from.
    pub source: String,
    /// Piece names.
    pub pieces: Vec<String>,
    /// Player names.
    pub players: Vec<String>,
    /// Per recording: name, piece, player, frames.
    pub recordings: Vec<(String, usize, usize, usize)>,
    /// Conditions in report order.
    pub conditions: Vec<Condition>,
    /// The training settings.
    pub train: TrainConfig,
    /// Seconds each performance was clipped to.
    pub clip_s: Option<f64>,
    /// What the procedural baseline plays, in words.
    pub procedural_baseline: String,
    /// The folds, one per piece.
    pub folds: Vec<Fold>,
}

fn train_error(
    piece: &str,
    condition: Condition,
    player: Option<&str>,
) -> impl FnOnce(TrainError) -> EvalError {
    let piece = piece.to_owned();
    let condition = match player {
        Some(p) => format!("{condition} ({p})"),
        None => condition.to_string(),
    };
    move |source| EvalError::Train {
        piece,
        condition,
        source,
    }
}

/// The player that plays the procedural baseline for a target of `player`: the next one.
fn baseline_player(player: usize, players: usize) -> usize {
    (player + 1) % players
}

/// Runs the evaluation: one fold per piece.
pub fn run_lopo(
    data: &EvalDataset,
    options: &LopoOptions,
    progress: &mut dyn FnMut(&LopoEvent),
) -> Result<LopoReport, EvalError> {
    if data.pieces.len() < 2 {
        return Err(EvalError::TooFewPieces(data.pieces.len()));
    }
    let mut folds = Vec::new();
    for (p, piece) in data.pieces.iter().enumerate() {
        progress(&LopoEvent::FoldStarted {
            fold: p,
            folds: data.pieces.len(),
            piece: &piece.name,
        });
        let started = Instant::now();
        let test: Vec<usize> = (0..data.recordings.len())
            .filter(|&r| data.recordings[r].piece == p)
            .collect();
        let train_idx: Vec<usize> = (0..data.recordings.len())
            .filter(|&r| data.recordings[r].piece != p)
            .collect();
        let mut fold = Fold {
            piece: p,
            test_recordings: test.clone(),
            models: Vec::new(),
            results: Vec::new(),
            wall_s: 0.0,
        };
        for &condition in &options.conditions {
            match condition {
                Condition::Metric | Condition::NoMetric | Condition::HandHint => {
                    let model = train_fold_model(
                        data,
                        options,
                        &piece.name,
                        condition,
                        None,
                        &train_idx,
                        &mut fold,
                        progress,
                    )?;
                    for &r in &test {
                        fold.results.push(test_model(&model, condition, data, r));
                    }
                }
                Condition::PerPlayer => {
                    for pl in 0..data.players.len() {
                        let mine: Vec<usize> = train_idx
                            .iter()
                            .copied()
                            .filter(|&r| data.recordings[r].player == pl)
                            .collect();
                        let model = train_fold_model(
                            data,
                            options,
                            &piece.name,
                            condition,
                            Some(pl),
                            &mine,
                            &mut fold,
                            progress,
                        )?;
                        for &r in test.iter().filter(|&&r| data.recordings[r].player == pl) {
                            fold.results.push(test_model(&model, condition, data, r));
                        }
                    }
                }
                Condition::MeanPose => {
                    let recs: Vec<Recording> = train_idx
                        .iter()
                        .map(|&r| data.recordings[r].recording.clone())
                        .collect();
                    let pose = mean_pose(&recs);
                    for &r in &test {
                        let rec = &data.recordings[r].recording;
                        fold.results.push(result_of(
                            r,
                            condition,
                            &vec![pose; rec.frames.len()],
                            rec,
                        ));
                    }
                }
                Condition::Procedural => {
                    for &r in &test {
                        let er = &data.recordings[r];
                        let (name, style) =
                            &data.players[baseline_player(er.player, data.players.len())];
                        let perf = &data.pieces[er.piece].performances[er.performance];
                        let (baseline, _, _) = procedural_recording(
                            name,
                            perf,
                            style,
                            er.seed.wrapping_add(BASELINE_SEED_OFFSET),
                        );
                        fold.results
                            .push(result_of(r, condition, &baseline.poses, &er.recording));
                    }
                }
            }
        }
        fold.wall_s = started.elapsed().as_secs_f64();
        progress(&LopoEvent::FoldDone(&fold));
        folds.push(fold);
    }
    let procedural_baseline = if data.players.len() > 1 {
        let pairs: Vec<String> = (0..data.players.len())
            .map(|p| {
                format!(
                    "{} targets by {}",
                    data.players[p].0,
                    data.players[baseline_player(p, data.players.len())].0
                )
            })
            .collect();
        format!(
            "the held-out MIDI played by the procedural performer with the other style preset ({}) and a different seed than the target's, normalized on its own",
            pairs.join(", ")
        )
    } else {
        "the held-out MIDI played by the procedural performer with the same preset but a different seed than the target's, normalized on its own".to_owned()
    };
    Ok(LopoReport {
        source: data.source.clone(),
        pieces: data.pieces.iter().map(|p| p.name.clone()).collect(),
        players: data.players.iter().map(|p| p.0.clone()).collect(),
        recordings: data
            .recordings
            .iter()
            .map(|r| {
                (
                    r.recording.name.clone(),
                    r.piece,
                    r.player,
                    r.recording.frames.len(),
                )
            })
            .collect(),
        conditions: options.conditions.clone(),
        train: options.train.clone(),
        clip_s: data.clip_s,
        procedural_baseline,
        folds,
    })
}

#[allow(clippy::too_many_arguments)]
fn train_fold_model(
    data: &EvalDataset,
    options: &LopoOptions,
    piece: &str,
    condition: Condition,
    player: Option<usize>,
    train_idx: &[usize],
    fold: &mut Fold,
    progress: &mut dyn FnMut(&LopoEvent),
) -> Result<PianistModel, EvalError> {
    let player_name = player.map(|p| data.players[p].0.as_str());
    let recs: Vec<Recording> = train_idx
        .iter()
        .map(|&r| data.recordings[r].recording.clone())
        .collect();
    let model_config = ModelConfig {
        roll_channels: if condition == Condition::HandHint {
            2
        } else {
            1
        },
        ..Default::default()
    };
    let config = TrainConfig {
        metric: if condition == Condition::NoMetric {
            MetricModeSetting::Off
        } else {
            MetricModeSetting::On
        },
        ..options.train.clone()
    };
    let started = Instant::now();
    let (model, history) = train(None, model_config, &recs, &config, None, &mut |event| {
        progress(&LopoEvent::Training {
            condition,
            player: player_name,
            event,
        })
    })
    .map_err(train_error(piece, condition, player_name))?;
    let last = history.last();
    fold.models.push(TrainedModel {
        condition,
        player,
        train_recordings: train_idx.to_vec(),
        train_s: started.elapsed().as_secs_f64(),
        final_loss: last.map_or(f64::NAN, |r| r.loss),
        final_train_mae: last.map_or(f64::NAN, |r| r.joint_mae),
    });
    Ok(model)
}

fn test_model(
    model: &PianistModel,
    condition: Condition,
    data: &EvalDataset,
    r: usize,
) -> TestResult {
    let options = GenerateOptions {
        metric: if condition == Condition::NoMetric {
            MetricMode::Off
        } else {
            MetricMode::On
        },
        smooth: false,
        ..Default::default()
    };
    let rec = &data.recordings[r].recording;
    result_of(r, condition, &generate(model, &rec.frames, &options), rec)
}

fn result_of(r: usize, condition: Condition, predicted: &[Pose], rec: &Recording) -> TestResult {
    let all: Vec<usize> = (0..JOINT_COUNT).collect();
    TestResult {
        recording: r,
        condition,
        all: Mae::of(predicted, rec, &all),
        wrist: Mae::of(predicted, rec, &WRIST_JOINTS),
    }
}

impl LopoReport {
    fn results(&self) -> impl Iterator<Item = &TestResult> {
        self.folds.iter().flat_map(|f| &f.results)
    }

    fn pooled(&self, condition: Condition, keep: impl Fn(&TestResult) -> bool) -> (Mae, Mae) {
        let (mut all, mut wrist) = (Mae::default(), Mae::default());
        for r in self
            .results()
            .filter(|r| r.condition == condition && keep(r))
        {
            all.add(&r.all);
            wrist.add(&r.wrist);
        }
        (all, wrist)
    }

    /// Error (all joints, wrists) of a condition over every test frame.
    pub fn overall(&self, condition: Condition) -> (Mae, Mae) {
        self.pooled(condition, |_| true)
    }

    /// Error (all joints, wrists) of a condition on one held-out piece.
    pub fn piece(&self, piece: usize, condition: Condition) -> (Mae, Mae) {
        self.pooled(condition, |r| self.recordings[r.recording].1 == piece)
    }

    /// Error (all joints, wrists) of a condition on one player's recordings.
    pub fn player(&self, player: usize, condition: Condition) -> (Mae, Mae) {
        self.pooled(condition, |r| self.recordings[r.recording].2 == player)
    }

    /// Relative change of `b` against `a` overall, in percent (negative: `b` is better).
    pub fn relative_change(&self, a: Condition, b: Condition) -> f64 {
        let (x, y) = (self.overall(a).0.value(), self.overall(b).0.value());
        (y - x) / x * 100.0
    }

    /// The report as markdown: settings, a table per piece and overall, the overall errors
    /// with wrist errors, per player, and the time per fold.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let frames: usize = self.recordings.iter().map(|r| r.3).sum();
        let _ = writeln!(s, "# Leave-one-piece-out evaluation\n");
        let _ = writeln!(
            s,
            "- Data: {} — {} pieces, {} recordings ({} performances x {} players: {}), {} frames ({:.1} min){}.",
            self.source,
            self.pieces.len(),
            self.recordings.len(),
            self.recordings.len() / self.players.len().max(1),
            self.players.len(),
            self.players.join(", "),
            frames,
            frames as f64 / 1800.0,
            self.clip_s
                .map_or(String::new(), |c| format!(", each performance clipped to its first {c} s"))
        );
        let _ = writeln!(
            s,
            "- Targets: the procedural performer's motion, normalized per recording (mean centroid at the origin, x and y variances summing to 1)."
        );
        let _ = writeln!(
            s,
            "- MAE: mean absolute error per coordinate over all 8 joints (wrist MAE: joints 4 and 7), normalized units as the paper, on the raw model output (no smoothing), pooled over every test frame."
        );
        let t = &self.train;
        let _ = writeln!(
            s,
            "- Training per model: {} epochs ({} joints-only), chunks of {} frames, batch {}, Adam lr {}, seed {}{}.",
            t.epochs,
            t.joint_only_epochs.min(t.epochs),
            t.chunk_frames,
            t.batch_size,
            t.learning_rate,
            t.seed,
            t.max_steps
                .map_or(String::new(), |m| format!(", at most {m} steps"))
        );
        let _ = writeln!(s, "- Without metric: metric rows all zero in training and testing (the paper's phi_c = 0).");
        if self.conditions.contains(&Condition::PerPlayer) {
            let _ = writeln!(s, "- Per player: one model per player, trained and tested on that player's recordings only (with metric).");
        }
        if self.conditions.contains(&Condition::HandHint) {
            let _ = writeln!(s, "- Hand hint: a second piano-roll channel with the left hand's keys (hand split rule of the procedural performer), with metric.");
        }
        let _ = writeln!(
            s,
            "- Mean pose: the mean normalized pose of the fold's training recordings."
        );
        let _ = writeln!(s, "- Procedural: {}.\n", self.procedural_baseline);

        let _ = writeln!(s, "## MAE per held-out piece\n");
        let _ = write!(s, "| # | piece | recordings |");
        for c in &self.conditions {
            let _ = write!(s, " {c} |");
        }
        let _ = writeln!(s, " fold s |");
        let _ = write!(s, "|---|---|---|");
        for _ in &self.conditions {
            let _ = write!(s, "---|");
        }
        let _ = writeln!(s, "---|");
        for fold in &self.folds {
            let _ = write!(
                s,
                "| {} | {} | {} |",
                fold.piece + 1,
                self.pieces[fold.piece],
                fold.test_recordings.len()
            );
            for &c in &self.conditions {
                let _ = write!(s, " {:.4} |", self.piece(fold.piece, c).0.value());
            }
            let _ = writeln!(s, " {:.0} |", fold.wall_s);
        }
        let _ = write!(s, "| | **overall** | {} |", self.recordings.len());
        for &c in &self.conditions {
            let _ = write!(s, " **{:.4}** |", self.overall(c).0.value());
        }
        let wall: f64 = self.folds.iter().map(|f| f.wall_s).sum();
        let _ = writeln!(s, " {wall:.0} |\n");

        let _ = writeln!(s, "## Overall per condition\n");
        let _ = writeln!(s, "| condition | MAE | wrist MAE | recordings tested |");
        let _ = writeln!(s, "|---|---|---|---|");
        for &c in &self.conditions {
            let (all, wrist) = self.overall(c);
            let n = self.results().filter(|r| r.condition == c).count();
            let _ = writeln!(
                s,
                "| {c} | {:.4} | {:.4} | {n} |",
                all.value(),
                wrist.value()
            );
        }
        let _ = writeln!(s);
        if self.conditions.contains(&Condition::Metric) {
            for other in [Condition::NoMetric, Condition::HandHint] {
                if self.conditions.contains(&other) {
                    let (a, b) = (self.overall(Condition::Metric), self.overall(other));
                    let _ = writeln!(
                        s,
                        "- {other} vs with metric: MAE {:.4} vs {:.4} ({:+.1} %), wrist MAE {:.4} vs {:.4} ({:+.1} %).",
                        b.0.value(),
                        a.0.value(),
                        (b.0.value() - a.0.value()) / a.0.value() * 100.0,
                        b.1.value(),
                        a.1.value(),
                        (b.1.value() - a.1.value()) / a.1.value() * 100.0,
                    );
                }
            }
            let _ = writeln!(s);
        }

        let _ = writeln!(s, "## Per player\n");
        let _ = write!(s, "| player | recordings |");
        for c in &self.conditions {
            let _ = write!(s, " {c} |");
        }
        let _ = writeln!(s);
        let _ = write!(s, "|---|---|");
        for _ in &self.conditions {
            let _ = write!(s, "---|");
        }
        let _ = writeln!(s);
        for (pl, name) in self.players.iter().enumerate() {
            let n = self.recordings.iter().filter(|r| r.2 == pl).count();
            let _ = write!(s, "| {name} | {n} |");
            for &c in &self.conditions {
                let _ = write!(s, " {:.4} |", self.player(pl, c).0.value());
            }
            let _ = writeln!(s);
        }
        let _ = writeln!(s);

        let _ = writeln!(s, "## Time per fold\n");
        let _ = writeln!(
            s,
            "| # | piece | models | train recordings (frames) | wall s |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|");
        for fold in &self.folds {
            let models: Vec<String> = fold
                .models
                .iter()
                .map(|m| {
                    let who = m
                        .player
                        .map_or(String::new(), |p| format!(" {}", self.players[p]));
                    format!("{}{who} {:.0} s", m.condition, m.train_s)
                })
                .collect();
            let train: Vec<usize> = fold
                .models
                .iter()
                .find(|m| m.player.is_none())
                .or(fold.models.first())
                .map_or_else(Vec::new, |m| m.train_recordings.clone());
            let train_frames: usize = train.iter().map(|&r| self.recordings[r].3).sum();
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} ({}) | {:.0} |",
                fold.piece + 1,
                self.pieces[fold.piece],
                models.join(", "),
                train.len(),
                train_frames,
                fold.wall_s
            );
        }
        s
    }

    /// Writes [`LopoReport::markdown`] to a file (atomically).
    pub fn write_markdown(&self, path: &Path) -> Result<(), EvalError> {
        let text = self.markdown();
        crate::io::atomic::write_atomically(path, |w| w.write_all(text.as_bytes()))?;
        Ok(())
    }

    /// Draws a bar chart (PNG): MAE per held-out piece (numbered as in the table) and
    /// overall, one bar per condition.
    #[cfg(feature = "cli")]
    pub fn write_chart(&self, path: &Path) -> Result<(), EvalError> {
        let (w, h) = (1000u32, 520u32);
        let mut buf = vec![0u8; (w * h * 3) as usize];
        self.draw_chart(&mut buf, (w, h))
            .map_err(|reason| EvalError::Chart {
                path: path.to_owned(),
                reason,
            })?;
        let img = image::RgbImage::from_raw(w, h, buf).expect("buffer matches the size");
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| EvalError::Chart {
                path: path.to_owned(),
                reason: e.to_string(),
            })?;
        crate::io::atomic::write_atomically(path, |out| out.write_all(&png))?;
        Ok(())
    }

    #[cfg(feature = "cli")]
    fn draw_chart(&self, buf: &mut [u8], size: (u32, u32)) -> Result<(), String> {
        use plotters::prelude::*;
        let err = |e: &dyn std::fmt::Display| e.to_string();
        // A font that ships inside the binary, so charts need no system fonts.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        );
        let groups: Vec<(String, Vec<f64>)> = self
            .folds
            .iter()
            .map(|f| {
                (
                    format!("{}", f.piece + 1),
                    self.conditions
                        .iter()
                        .map(|&c| self.piece(f.piece, c).0.value())
                        .collect(),
                )
            })
            .chain(std::iter::once((
                "overall".to_owned(),
                self.conditions
                    .iter()
                    .map(|&c| self.overall(c).0.value())
                    .collect(),
            )))
            .collect();
        let max = groups
            .iter()
            .flat_map(|g| g.1.iter().copied())
            .filter(|v| v.is_finite())
            .fold(1e-6, f64::max);
        let root = BitMapBackend::with_buffer(buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "MAE per held-out piece (normalized units, raw output)",
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(-0.5f64..groups.len() as f64 - 0.5, 0.0..max * 1.15)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .x_desc("held-out piece (# as in the table)")
            .y_desc("MAE")
            .draw()
            .map_err(|e| err(&e))?;
        let n = self.conditions.len().max(1) as f64;
        let width = 0.8 / n;
        for (k, &c) in self.conditions.iter().enumerate() {
            let color = Palette99::pick(k).to_rgba();
            chart
                .draw_series(groups.iter().enumerate().filter_map(|(g, (_, v))| {
                    let v = v[k];
                    v.is_finite().then(|| {
                        let x0 = g as f64 - 0.4 + k as f64 * width;
                        Rectangle::new([(x0, 0.0), (x0 + width * 0.92, v)], color.filled())
                    })
                }))
                .map_err(|e| err(&e))?
                .label(c.label())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled())
                });
        }
        // Group labels under the axis, at each group's centre.
        for (g, (name, _)) in groups.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(g as f64, 0.0));
            root.draw(&Text::new(
                name.clone(),
                (px - 4 * name.len() as i32 / 2, py + 6),
                ("sans-serif", 14),
            ))
            .map_err(|e| err(&e))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::training::dataset::{style_presets, synthetic_piece};

    fn tiny_data(pieces: usize, seconds: f64) -> EvalDataset {
        let pieces = (0..pieces)
            .map(|k| EvalPiece {
                name: format!("piece-{k}"),
                performances: vec![synthetic_piece(100 + k as u64, seconds)],
            })
            .collect();
        let players = style_presets()
            .into_iter()
            .map(|(n, s)| (n.to_owned(), s))
            .collect();
        EvalDataset::new("tiny synthetic", pieces, players, Some(seconds), 3).unwrap()
    }

    fn tiny_train() -> TrainConfig {
        TrainConfig {
            epochs: 1,
            joint_only_epochs: 1,
            chunk_frames: 8,
            batch_size: 1,
            max_steps: Some(1),
            ..Default::default()
        }
    }

    /// The paper's conditions plus the hand hint on 3 tiny pieces, run once for every test
    /// that reads it (training is the slow part).
    fn tiny_report() -> &'static (EvalDataset, LopoOptions, LopoReport, usize) {
        static REPORT: std::sync::OnceLock<(EvalDataset, LopoOptions, LopoReport, usize)> =
            std::sync::OnceLock::new();
        REPORT.get_or_init(|| {
            let data = tiny_data(3, 2.0);
            let mut options = LopoOptions::paper(tiny_train());
            options.conditions.insert(1, Condition::HandHint);
            let mut started = 0;
            let report = run_lopo(&data, &options, &mut |e| {
                if let LopoEvent::FoldStarted { .. } = e {
                    started += 1;
                }
            })
            .unwrap();
            (data, options, report, started)
        })
    }

    #[test]
    fn folds_hold_each_piece_out_and_test_every_recording_once_per_condition() {
        let (data, options, report, started) = tiny_report();
        assert_eq!(data.recordings.len(), 6);
        assert_eq!(*started, 3);
        assert_eq!(report.folds.len(), 3);
        for fold in &report.folds {
            // The held-out piece never appears in training.
            for m in &fold.models {
                assert!(!m.train_recordings.is_empty());
                assert!(m
                    .train_recordings
                    .iter()
                    .all(|&r| data.recordings[r].piece != fold.piece));
                if let Some(pl) = m.player {
                    assert!(m
                        .train_recordings
                        .iter()
                        .all(|&r| data.recordings[r].player == pl));
                }
            }
            assert!(fold
                .test_recordings
                .iter()
                .all(|&r| data.recordings[r].piece == fold.piece));
            // metric, hand hint, no metric, and one per player.
            assert_eq!(fold.models.len(), 3 + data.players.len());
            assert!(fold.wall_s > 0.0);
        }
        for &c in &options.conditions {
            let mut tested: Vec<usize> = report
                .results()
                .filter(|r| r.condition == c)
                .map(|r| r.recording)
                .collect();
            tested.sort();
            assert_eq!(
                tested,
                (0..data.recordings.len()).collect::<Vec<_>>(),
                "{c}"
            );
            let (all, wrist) = report.overall(c);
            assert!(all.value().is_finite() && wrist.value().is_finite(), "{c}");
        }
        assert!(report
            .procedural_baseline
            .contains("calm targets by expressive"));
    }

    #[test]
    fn procedural_baseline_differs_from_the_target() {
        let data = tiny_data(2, 3.0);
        let options = LopoOptions {
            train: tiny_train(),
            conditions: vec![Condition::Procedural, Condition::MeanPose],
        };
        let report = run_lopo(&data, &options, &mut |_| {}).unwrap();
        let (proc_mae, _) = report.overall(Condition::Procedural);
        assert!(
            proc_mae.value() > 1e-3,
            "the baseline must not be the target itself"
        );
        assert!(report.folds.iter().all(|f| f.models.is_empty()));
    }

    #[test]
    fn markdown_and_chart_are_written_and_read_back() {
        let (_, options, report, _) = tiny_report();
        let dir = tempfile::tempdir().unwrap();
        let md = dir.path().join("eval.md");
        report.write_markdown(&md).unwrap();
        let text = std::fs::read_to_string(&md).unwrap();
        let section = |title: &str| -> Vec<String> {
            text.split(&format!("## {title}\n"))
                .nth(1)
                .unwrap()
                .lines()
                .skip_while(|l| l.is_empty())
                .take_while(|l| l.starts_with('|'))
                .map(str::to_owned)
                .collect()
        };
        // Header, separator, one row per piece, overall.
        let per_piece = section("MAE per held-out piece");
        assert_eq!(per_piece.len(), 2 + 3 + 1, "{text}");
        assert!(per_piece[0].contains("with metric") && per_piece[0].contains("without metric"));
        assert!(per_piece[5].contains("**overall**"));
        assert_eq!(
            section("Overall per condition").len(),
            2 + options.conditions.len()
        );
        assert_eq!(section("Per player").len(), 2 + 2);
        assert_eq!(section("Time per fold").len(), 2 + 3);
        assert!(text.contains("raw model output (no smoothing)"));
        #[cfg(feature = "cli")]
        {
            let png = dir.path().join("eval.png");
            report.write_chart(&png).unwrap();
            let img = image::open(&png).unwrap().to_rgb8();
            assert_eq!(img.dimensions(), (1000, 520));
            // Something besides the white background was drawn.
            assert!(img.pixels().filter(|p| p.0 != [255, 255, 255]).count() > 1000);
        }
    }

    #[test]
    fn asap_layout_is_found_and_bad_dirs_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        assert!(matches!(
            find_asap_performances(&dir.path().join("missing")),
            Err(EvalError::NotADirectory(_))
        ));
        assert!(matches!(
            find_asap_performances(dir.path()),
            Err(EvalError::NoPerformances(_))
        ));
        for (piece, files) in [
            (
                "Bach/Fugue/1",
                vec!["A.mid", "B.mid", "midi_score.mid", "A_annotations.txt"],
            ),
            ("Chopin/2", vec!["C.mid", "midi_score.mid"]),
        ] {
            let d = dir.path().join(piece);
            std::fs::create_dir_all(&d).unwrap();
            for f in files {
                std::fs::write(d.join(f), b"").unwrap();
            }
        }
        let found = find_asap_performances(dir.path()).unwrap();
        assert_eq!(found.len(), 2);
        assert_eq!(found[0].0, "Bach/Fugue/1");
        assert_eq!(found[0].1.len(), 2);
        assert_eq!(found[1].1.len(), 1);
        assert!(found
            .iter()
            .flat_map(|p| &p.1)
            .all(|m| m.file_name().unwrap() != "midi_score.mid"));
        assert_eq!(
            spread_selection(&[0, 1, 2, 3, 4, 5], Some(3)),
            vec![0, 2, 4]
        );
        assert_eq!(spread_selection(&[0, 1], Some(5)), vec![0, 1]);
    }
}
