//! `pianist compare`: two generators on the same MIDI files, A measured against the reference
//! B (see `pianist_core::eval::compare` for every figure's definition).

use std::path::PathBuf;

use anyhow::{bail, Result};

use pianist_core::eval::compare::{
    find_performances, run_compare, CompareEvent, CompareOptions, Generator, GeneratorSpec,
};
use pianist_core::input::midi::TrackSelection;
use pianist_core::input::piece::PieceOptions;

/// Options of `pianist compare`.
#[derive(clap::Args, Clone)]
pub struct CompareArgs {
    /// MIDI folders (every *.mid below, except ASAP's midi_score.mid; beats from each file's
    /// `_annotations.txt` when present, else its tempo map) or MIDI files.
    #[arg(required = true, value_name = "MIDI_OR_DIR")]
    pub inputs: Vec<PathBuf>,
    /// Generator A, the one judged: a model (`embedded`, a model file, `chainer:model.npz`),
    /// `procedural[:STYLE[:SEED]]`, or `motion:DIR` (DIR/NAME.json per performance, NAME its
    /// MIDI path below the input folder without extension; DIR/NAME.raw.json for raw output).
    #[arg(long = "a", value_name = "SPEC", default_value = "embedded")]
    pub a: String,
    /// Generator B, the reference (same forms as --a), usually the authors' model:
    /// `chainer:PATH/model.npz`; its image plane's scale is the unit of every figure.
    #[arg(long = "b", value_name = "SPEC")]
    pub b: String,
    /// Use at most this many performances, spread evenly over the path order.
    #[arg(long)]
    pub max_pieces: Option<usize>,
    /// Read only the first instrument of each MIDI file.
    #[arg(long)]
    pub first_instrument: bool,
    /// Write the markdown tables here.
    #[arg(long, value_name = "OUT.md")]
    pub table: Option<PathBuf>,
    /// Write every figure per performance and overall as JSON here.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// Draw the joint trails of A and B side by side over a 10 s excerpt (PNG).
    #[arg(long, value_name = "OUT.png")]
    pub chart: Option<PathBuf>,
    /// The performance the chart shows, by its name in the table (default: the first).
    #[arg(long, value_name = "NAME")]
    pub chart_piece: Option<String>,
    /// First second of the chart's excerpt (default: 5 s before the performance's middle).
    #[arg(long, value_name = "S")]
    pub chart_start_s: Option<f64>,
    /// Save A's motion in this folder (NAME.json and NAME.raw.json, read back by motion:DIR).
    #[arg(long, value_name = "DIR")]
    pub save_a: Option<PathBuf>,
    /// Save B's motion in this folder, so the next run can use `--b motion:DIR`.
    #[arg(long, value_name = "DIR")]
    pub save_b: Option<PathBuf>,
    /// Models' output without the postural drift a model trained on the procedural performer
    /// adds (the network alone).
    #[arg(long)]
    pub no_drift: bool,
}

/// Runs `pianist compare`.
pub fn run(args: &CompareArgs) -> Result<()> {
    if let Some(s) = args.chart_start_s {
        if !(s.is_finite() && s >= 0.0) {
            bail!("--chart-start-s {s}: expected a second at or after 0");
        }
    }
    if args.max_pieces == Some(0) {
        bail!("--max-pieces 0: expected at least one performance");
    }
    let a_spec: GeneratorSpec = args.a.parse()?;
    let b_spec: GeneratorSpec = args.b.parse()?;
    // Inputs first: a missing folder is the most common mistake and the cheapest to find.
    let performances = find_performances(&args.inputs, args.max_pieces)?;
    let mut a = Generator::load(&a_spec)?;
    let mut b = Generator::load(&b_spec)?;
    if args.no_drift {
        for generator in [&mut a, &mut b] {
            if let Generator::Model { model, .. } = generator {
                model.header.postural_drift = false;
            }
        }
    }
    let options = CompareOptions {
        piece: PieceOptions {
            selection: if args.first_instrument {
                TrackSelection::FirstInstrument
            } else {
                TrackSelection::All
            },
            ..Default::default()
        },
        save_a: args.save_a.clone(),
        save_b: args.save_b.clone(),
        chart_piece: args.chart_piece.clone(),
        chart_start_s: args.chart_start_s,
    };
    eprintln!(
        "compare: A = {}, B = {}, {} performances",
        a.label(),
        b.label(),
        performances.len()
    );
    let report = run_compare(&a, &b, &performances, &options, &mut |event| match event {
        CompareEvent::PieceDone {
            index,
            count,
            figures,
            wall_s,
        } => {
            let t = &figures.table;
            eprintln!(
                "{}/{count} {}: {} frames, MAE {:.3} (statue {:.3}), r {:.2}, spread {:.2}, speed {:.2} [{wall_s:.1} s]",
                index + 1,
                figures.name,
                figures.frames,
                t.mae,
                t.mean_pose_mae,
                t.r,
                t.spread_ratio,
                t.speed_ratio
            );
        }
    })?;
    println!("{}", report.markdown());
    if let Some(path) = &args.table {
        report.write_markdown(path)?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(path) = &args.json {
        report.write_json(path)?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(path) = &args.chart {
        report.write_chart(path)?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}
