//! `pianist eval --lopo` and `--hand-hint-compare`: leave-one-piece-out evaluation like the
//! paper, over ASAP performances or synthetic pieces played by the procedural performer.

use std::path::PathBuf;

use anyhow::{bail, Result};

use pianist_core::eval::asap::{find_asap_performances, load_asap_pieces, spread_selection};
use pianist_core::eval::lopo::{
    run_lopo, Condition, EvalDataset, EvalPiece, LopoEvent, LopoOptions,
};
use pianist_core::input::piece::PieceOptions;
use pianist_core::training::dataset::synthetic_piece;
use pianist_core::training::train::{TrainConfig, TrainEvent};

use crate::DataArgs;

/// Options of the leave-one-piece-out evaluation.
#[derive(clap::Args, Clone)]
pub struct LopoArgs {
    /// Leave-one-piece-out: per held-out piece, train with and without the metric input, per
    /// player, and compare with the mean-pose and procedural baselines.
    #[arg(long)]
    pub lopo: bool,
    /// Leave-one-piece-out with and without the hand-hint channel (wrist MAE reported); with
    /// --lopo too, every condition at once.
    #[arg(long)]
    pub hand_hint_compare: bool,
    /// An ASAP-layout directory: every *.mid except midi_score.mid is a performance, the
    /// directory holding it is its piece, beats from its sibling _annotations.txt.
    #[arg(long, value_name = "DIR")]
    pub asap: Option<PathBuf>,
    /// Use at most this many pieces, spread evenly over the dataset's path order.
    #[arg(long)]
    pub max_pieces: Option<usize>,
    /// Clip every performance to its first S seconds.
    #[arg(long, value_name = "S")]
    pub clip_seconds: Option<f64>,
    /// Epochs per model, in all.
    #[arg(long, default_value_t = 10)]
    pub epochs: usize,
    /// Joints-only epochs per model before the limb term joins.
    #[arg(long, default_value_t = 3)]
    pub joint_only_epochs: usize,
    /// Frames per chunk of truncated backpropagation.
    #[arg(long, default_value_t = 64)]
    pub chunk_frames: usize,
    /// Parallel chunks per step.
    #[arg(long, default_value_t = 16)]
    pub batch_size: usize,
    /// Training seed of every model (the performer seeds come from --data-seed).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop every training after this many optimizer steps (quick checks).
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Write the markdown table here.
    #[arg(long, value_name = "OUT.md")]
    pub table: Option<PathBuf>,
    /// Write the PNG bar chart here.
    #[arg(long, value_name = "OUT.png")]
    pub chart: Option<PathBuf>,
}

impl LopoArgs {
    /// Whether a leave-one-piece-out run was asked for.
    pub fn requested(&self) -> bool {
        self.lopo || self.hand_hint_compare
    }
}

/// Builds the dataset the arguments name.
fn dataset(data: &DataArgs, args: &LopoArgs) -> Result<EvalDataset> {
    if !data.recordings.is_empty() || !data.procedural_midi.is_empty() {
        bail!("--lopo takes its data from --asap DIR or --synthetic N, not --recording or --procedural-midi");
    }
    if data.no_metric {
        bail!("--lopo trains with and without the metric input itself; leave out --no-metric");
    }
    if data.players.len() < 2 {
        bail!(
            "--lopo measures each player against another one's motion: give at least two --players"
        );
    }
    if let Some(c) = args.clip_seconds {
        if !(c.is_finite() && c > 0.0) {
            bail!("--clip-seconds {c}: expected a positive number of seconds");
        }
    }
    let (source, pieces) = match (&args.asap, data.synthetic) {
        (Some(_), n) if n > 0 => bail!("give either --asap DIR or --synthetic N, not both"),
        (Some(dir), _) => {
            let found = find_asap_performances(dir)?;
            let total = found.len();
            let chosen = spread_selection(&found, args.max_pieces);
            let pieces = load_asap_pieces(&chosen, &PieceOptions::default())?;
            (
                format!(
                    "ASAP performances in {} ({} of {total} pieces)",
                    dir.display(),
                    chosen.len()
                ),
                pieces,
            )
        }
        (None, 0) => bail!("--lopo needs data: --asap DIR or --synthetic N"),
        (None, n) => {
            let n = args.max_pieces.map_or(n, |m| m.min(n));
            let pieces = (0..n)
                .map(|k| {
                    let seed = data.data_seed.wrapping_mul(1000).wrapping_add(k as u64);
                    EvalPiece {
                        name: format!("synthetic-{seed}"),
                        performances: vec![synthetic_piece(seed, data.synthetic_seconds)],
                    }
                })
                .collect();
            (
                format!(
                    "{n} composed pieces of {} s (data seed {})",
                    data.synthetic_seconds, data.data_seed
                ),
                pieces,
            )
        }
    };
    let players = data
        .player_styles()
        .into_iter()
        .map(|(n, s)| (n.to_owned(), s))
        .collect();
    Ok(EvalDataset::new(
        source,
        pieces,
        players,
        args.clip_seconds,
        data.data_seed,
    )?)
}

/// Runs `pianist eval --lopo` / `--hand-hint-compare`.
pub fn run(data: &DataArgs, args: &LopoArgs) -> Result<()> {
    if args.epochs == 0 {
        bail!("--epochs 0: expected at least one epoch");
    }
    let data = dataset(data, args)?;
    let train = TrainConfig {
        epochs: args.epochs,
        joint_only_epochs: args.joint_only_epochs,
        chunk_frames: args.chunk_frames.max(1),
        batch_size: args.batch_size.max(1),
        seed: args.seed,
        max_steps: args.max_steps,
        ..Default::default()
    };
    let mut options = if args.lopo {
        LopoOptions::paper(train.clone())
    } else {
        LopoOptions::hand_hint(train.clone())
    };
    if args.lopo && args.hand_hint_compare {
        options.conditions.insert(2, Condition::HandHint);
    }
    eprintln!(
        "leave-one-piece-out: {} pieces, {} recordings, {} frames ({:.1} min); conditions: {}",
        data.pieces.len(),
        data.recordings.len(),
        data.frame_count(),
        data.frame_count() as f64 / 1800.0,
        options
            .conditions
            .iter()
            .map(|c| c.label())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let report = run_lopo(&data, &options, &mut |event| match event {
        LopoEvent::FoldStarted { fold, folds, piece } => {
            eprintln!("fold {}/{folds}: holding out {piece}", fold + 1);
        }
        LopoEvent::Training {
            condition,
            player,
            event: TrainEvent::Epoch(r),
        } => {
            eprintln!(
                "  {condition}{}: epoch {} loss {:.4} joint MAE {:.4} {:.0} frames/s",
                player.map_or(String::new(), |p| format!(" ({p})")),
                r.epoch,
                r.loss,
                r.joint_mae,
                r.frames_per_s
            );
        }
        LopoEvent::Training { .. } => {}
        LopoEvent::FoldDone(fold) => {
            let maes: Vec<String> = options
                .conditions
                .iter()
                .map(|&c| {
                    let (mut m, mut n) = (0.0, 0usize);
                    for r in fold.results.iter().filter(|r| r.condition == c) {
                        m += r.all.sum;
                        n += r.all.count;
                    }
                    format!("{c} {:.4}", m / n.max(1) as f64)
                })
                .collect();
            eprintln!("  done in {:.0} s: {}", fold.wall_s, maes.join(", "));
        }
    })?;
    let md = report.markdown();
    println!("{md}");
    if let Some(path) = &args.table {
        report.write_markdown(path)?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(path) = &args.chart {
        report.write_chart(path)?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}
