//! Leave-one-piece-out training and testing (`pianist eval --lopo`) over recordings grouped
//! by piece.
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

use std::time::Instant;

use super::EvalError;
use crate::generate::{generate, GenerateOptions};
use crate::input::piece::Piece;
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
                        .truncate((s * crate::input::time::FPS).round().max(1.0) as usize);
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
}
