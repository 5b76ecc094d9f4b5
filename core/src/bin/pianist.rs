//! `pianist`: the Skeleton Pianist engine on MIDI files from the command line.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use pianist_core::body::fit::project_body;
use pianist_core::body::lift::lift_sequence;
use pianist_core::generate::{generate, generate_bodies, GenerateOptions};
use pianist_core::input::frames::Framing;
use pianist_core::input::metric::Meter;
use pianist_core::input::midi::TrackSelection;
use pianist_core::input::piece::{load_piece, Piece, PieceOptions};
use pianist_core::input::window::MetricMode;
use pianist_core::io::avatar::{write_avatar_bodies, write_avatar_from_2d, AvatarFormat};
use pianist_core::io::motion::{write_motion, MotionFormat};
use pianist_core::network::file::PianistModel;
use pianist_core::network::model::{default_device, ModelConfig, OutputSpace};
use pianist_core::skeleton::{CoordFrame, Pose};
use pianist_core::synthesis::procedural::{perform_bodies, Style};
use pianist_core::training::dataset::{
    image_plane_from, mean_absolute_error, mean_body, mean_joint_error_mm, mean_pose,
    model_body_error_mm, model_mae, procedural_recording, read_motion_for, recording_from_motion,
    share_one_normalization, synthetic_piece, synthetic_recordings, with_training_hands,
    TrainingHands,
};
use pianist_core::training::train::{
    train, write_loss_csv, EpochRecord, MetricModeSetting, Recording, TrainConfig, TrainEvent,
};

#[path = "pianist/compare_cmd.rs"]
mod compare_cmd;
#[path = "pianist/eval_cmd.rs"]
mod eval_cmd;

#[derive(Parser)]
#[command(
    name = "pianist",
    version,
    about = "MIDI piano performance in, a 30 fps pianist skeleton out"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum GeneratorKind {
    /// The neural network (the embedded default unless --model is given).
    Model,
    /// The procedural performer (no network).
    Procedural,
}

/// What a trained network outputs (`pianist train --output`).
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum OutputArg {
    /// The paper's 2-D skeleton in normalized image coordinates.
    Image2d,
    /// The seated 3-D body's 8 skeleton joints in metres (trained on the procedural
    /// performer's bodies; not on --recording motion files, which are 2-D).
    Body3d,
}

impl OutputArg {
    fn space(self) -> OutputSpace {
        match self {
            OutputArg::Image2d => OutputSpace::Image2d,
            OutputArg::Body3d => OutputSpace::Body3d,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum Coords {
    /// Pixels on the model's 720x480 image plane (x right, y down).
    Pixels,
    /// The model's normalized coordinates (what the network outputs).
    Normalized,
}

#[derive(Clone, Copy, ValueEnum)]
enum StyleName {
    /// Small, steady motion.
    Calm,
    /// Large motion with lean, nods and sway.
    Expressive,
    /// Between the two.
    Default,
    /// Expressive's quick strikes with a trunk that moves like a real pianist's.
    Lively,
}

impl StyleName {
    fn style(self) -> Style {
        match self {
            StyleName::Calm => Style::calm(),
            StyleName::Expressive => Style::expressive(),
            StyleName::Default => Style::default(),
            StyleName::Lively => Style::lively(),
        }
    }

    /// The style's name, as `--style` takes it.
    fn name(self) -> &'static str {
        match self {
            StyleName::Calm => "calm",
            StyleName::Expressive => "expressive",
            StyleName::Default => "default",
            StyleName::Lively => "lively",
        }
    }
}

/// Where a piece's beats come from.
#[derive(clap::Args, Clone)]
struct BeatArgs {
    /// Beat annotations in the ASAP format (default: `<midi stem>_annotations.txt` if present).
    #[arg(long)]
    beats: Option<PathBuf>,
    /// Constant tempo in beat units per minute, used instead of the MIDI tempo map.
    #[arg(long)]
    tempo: Option<f64>,
    /// Meter for --tempo.
    #[arg(long, default_value = "4/4")]
    meter: String,
    /// No metric input (the metric rows all zero: the paper's ablation).
    #[arg(long)]
    no_metric: bool,
    /// Read only the first instrument, as the authors' code does.
    #[arg(long)]
    first_instrument: bool,
    /// Longest piece accepted, in minutes (longer MIDI files are refused before any work).
    #[arg(long, default_value_t = pianist_core::input::piece::DEFAULT_MAX_MINUTES)]
    max_minutes: f64,
}

impl BeatArgs {
    fn options(&self) -> Result<PieceOptions> {
        let meter: Meter = self.meter.parse().map_err(anyhow::Error::msg)?;
        if !(self.max_minutes.is_finite() && self.max_minutes > 0.0 && self.max_minutes <= 1440.0) {
            bail!(
                "--max-minutes {}: expected minutes between 0 and 1440",
                self.max_minutes
            );
        }
        if let Some(bpm) = self.tempo {
            if !(bpm.is_finite() && bpm > 0.0 && bpm < 2000.0) {
                bail!("--tempo {bpm}: expected beats per minute between 0 and 2000");
            }
        }
        Ok(PieceOptions {
            selection: if self.first_instrument {
                TrackSelection::FirstInstrument
            } else {
                TrackSelection::All
            },
            beats_file: self.beats.clone(),
            constant_tempo: self.tempo.map(|bpm| (bpm, meter)),
            no_metric: self.no_metric,
            framing: Framing::default(),
            max_minutes: self.max_minutes,
        })
    }
}

#[derive(Subcommand)]
enum Command {
    /// Generate motion for a MIDI file.
    Generate {
        /// The MIDI file.
        input: PathBuf,
        #[command(flatten)]
        beats: BeatArgs,
        /// Model: a model file, `chainer:PATH` (the authors' model.npz), or `embedded` (the
        /// embedded 2-D model, or for 3-D outputs, .bvh, .glb and --body3d, the embedded 3-D
        /// model; `embedded-2d` and `embedded-3d` name one of them).
        #[arg(long, default_value = "embedded")]
        model: String,
        /// What generates the motion.
        #[arg(long, value_enum, default_value = "model")]
        generator: GeneratorKind,
        /// Player style of the procedural performer.
        #[arg(long, value_enum, default_value = "calm")]
        style: StyleName,
        /// Seed of the procedural performer, and of the postural drift a model trained on it
        /// adds to its output.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// A model's output without the postural drift (a model trained on the procedural
        /// performer adds the performer's small, seeded wander of head, shoulders and wrists,
        /// which no note explains and the network therefore cannot give).
        #[arg(long)]
        no_drift: bool,
        /// Output coordinates.
        #[arg(long, value_enum, default_value = "pixels")]
        coords: Coords,
        /// No moving-average smoothing.
        #[arg(long)]
        no_smooth: bool,
        /// Also write the seated 3-D body (metres) of every frame: `body_m` in JSON and JSON
        /// Lines, 36 more columns in CSV (a 3-D model's fitted body; a 2-D skeleton lifted to
        /// the body).
        #[arg(long)]
        body3d: bool,
        /// Reproduce the authors' script: the first instrument read as their pretty_midi does,
        /// their piano-roll framing, frames 30..n-30, 7-frame zero-padded smoothing, pixels
        /// truncated to integers.
        #[arg(long)]
        compat_2019: bool,
        /// BatchNorm on each window's own statistics (what the authors' script computes).
        #[arg(long)]
        batch_norm_per_window: bool,
        /// Output file: .json, .csv or .jsonl (2-D motion), or .bvh or .glb (a 3-D rig for
        /// Blender, three.js and game engines: a 3-D model's body, or the 2-D motion lifted to
        /// the seated body).
        #[arg(long, short)]
        out: PathBuf,
    },
    /// Train a model on recordings (MIDI + motion) and/or synthetic procedural data.
    Train(TrainArgs),
    /// Mean absolute error of a model on recordings, against the mean-pose baseline (a 3-D
    /// model: mean 3-D joint error in mm against the performer's bodies, beside the statue
    /// and the embedded 2-D model lifted); with --lopo, leave-one-piece-out training and
    /// testing like the paper.
    Eval(EvalArgs),
    /// Judge a generator: two generators (models, the procedural performer, motion files) on
    /// the same MIDI files, A measured against the reference B in one camera's pixels.
    Compare(compare_cmd::CompareArgs),
    /// Generate motion for the built-in example with the embedded model.
    Demo {
        /// Directory to write the example MIDI and its motion into.
        #[arg(long, default_value = "pianist-demo")]
        out_dir: PathBuf,
    },
    /// Benchmark inference and training (one JSON object on stdout, torch_ref.py's keys).
    Bench {
        /// Timed streaming steps.
        #[arg(long, default_value_t = 5000)]
        stream_steps: usize,
        /// Timed steps of `train` (16 chunks of 64 frames each) after a warm-up step.
        #[arg(long, default_value_t = 5)]
        train_steps: usize,
        /// The MIDI file of `peak_rss_mb` (this executable's `generate` run on it); default:
        /// the longest reference piece in ../shared/data, skipped when missing.
        #[arg(long)]
        rss_midi: Option<PathBuf>,
    },
    /// Convert the authors' Chainer model.npz into a model file.
    ImportChainer {
        /// The authors' model.npz.
        input: PathBuf,
        /// The model file to write.
        #[arg(long, short)]
        out: PathBuf,
    },
    /// Render motion as a video: the skeleton over a background, a rolling piano roll with
    /// beat lines beneath; GIF, PNG frames, or MP4 with synthesized audio (needs ffmpeg).
    Render {
        /// The motion JSON file.
        motion: PathBuf,
        /// The MIDI file the motion plays (notes, beats and audio).
        #[arg(long)]
        midi: PathBuf,
        #[command(flatten)]
        beats: BeatArgs,
        /// Background image (PNG), e.g. the authors' canvas.png.
        #[arg(long)]
        background: Option<PathBuf>,
        /// A second motion JSON shown side by side (e.g. the reference).
        #[arg(long)]
        compare: Option<PathBuf>,
        /// Frames per second of the video.
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// First second to show.
        #[arg(long, default_value_t = 0.0)]
        start_s: f64,
        /// Seconds to show (default: to the end of the motion).
        #[arg(long)]
        duration_s: Option<f64>,
        /// Most video frames rendered (longer requests are refused before drawing).
        #[arg(long, default_value_t = pianist_core::render::DEFAULT_MAX_RENDER_FRAMES)]
        max_frames: usize,
        /// Draw the 3-D body (a motion written with `generate --body3d`) from the paper's
        /// camera and from the player's right front, side by side.
        #[arg(long)]
        view3d: bool,
        /// Output: OUT.gif, OUT.mp4, or a directory for PNG frames.
        #[arg(long, short)]
        out: PathBuf,
    },
}

/// Recordings to learn from or evaluate on.
#[derive(clap::Args, Clone)]
struct DataArgs {
    /// A recording: `MIDI=MOTION`, MOTION a motion JSON file or an OpenPose keypoint directory.
    #[arg(long = "recording", value_name = "MIDI=MOTION")]
    recordings: Vec<String>,
    /// Frame offset of OpenPose video frames to MIDI frames (MIDI frame = video frame + offset).
    #[arg(long, default_value_t = 0)]
    openpose_offset: i64,
    /// OpenPose joints below this confidence are left out.
    #[arg(long, default_value_t = 0.05)]
    min_confidence: f32,
    /// MIDI files played by the procedural performer (one style preset each, in turn).
    #[arg(long = "procedural-midi", value_name = "MIDI")]
    procedural_midi: Vec<PathBuf>,
    /// Synthetic pieces from the built-in composer, played by the procedural performer.
    #[arg(long, default_value_t = 0)]
    synthetic: usize,
    /// Length of each synthetic piece in seconds.
    #[arg(long, default_value_t = 60.0)]
    synthetic_seconds: f64,
    /// Seed of the synthetic corpus.
    #[arg(long, default_value_t = 1)]
    data_seed: u64,
    /// The procedural performer's styles, one piece each in turn (`--synthetic` and
    /// `--procedural-midi`).
    #[arg(long, value_enum, value_delimiter = ',', num_args = 1.., default_value = "calm,expressive")]
    players: Vec<StyleName>,
    /// How the procedural performer splits the notes of `--synthetic` and `--procedural-midi`
    /// between the hands: by the file's two parts (the composer writes one per hand), or by
    /// pitch, as it splits one-track MIDI (a live keyboard, most recorded performances),
    /// which is what a network, seeing only the piano roll, can learn to reproduce.
    #[arg(long, value_enum, default_value = "part")]
    hands: HandsArg,
    /// No metric input (the paper's ablation).
    #[arg(long)]
    no_metric: bool,
    /// Normalize each procedural piece on its own, as the paper normalizes each video (by
    /// default the performer's pieces, all filmed by one camera, share one normalization, so
    /// a piece's own lean and reach stay in its targets).
    #[arg(long)]
    per_piece_normalization: bool,
}

/// `--hands`: the training performer's hand split.
#[derive(Clone, Copy, ValueEnum)]
enum HandsArg {
    /// By the file's two parts, when it has them.
    Part,
    /// By pitch, as one-track MIDI.
    Pitch,
}

impl DataArgs {
    /// The training performer's hand split `--hands` asks for.
    fn training_hands(&self) -> TrainingHands {
        match self.hands {
            HandsArg::Part => TrainingHands::ByPart,
            HandsArg::Pitch => TrainingHands::ByPitch,
        }
    }

    /// The named styles `--players` asks for, in turn.
    fn player_styles(&self) -> Vec<(&'static str, Style)> {
        self.players.iter().map(|p| (p.name(), p.style())).collect()
    }
}

#[derive(clap::Args)]
struct TrainArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Epochs in all.
    #[arg(long, default_value_t = 150)]
    epochs: usize,
    /// Epochs of joints-only loss before the limb term joins.
    #[arg(long, default_value_t = 30)]
    joint_only_epochs: usize,
    /// Frames per chunk of truncated backpropagation.
    #[arg(long, default_value_t = 64)]
    chunk_frames: usize,
    /// Parallel chunks per step.
    #[arg(long, default_value_t = 16)]
    batch_size: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    learning_rate: f64,
    /// Weight of the spread term (0 = the paper's loss): asks each chunk for the target's
    /// standard deviation per coordinate, so the network keeps the motion L1 alone shrinks.
    #[arg(long, default_value_t = 0.0)]
    spread_weight: f32,
    /// Weight of the speed term (0 = the paper's loss): asks each chunk for the target's
    /// mean frame-to-frame step per coordinate.
    #[arg(long, default_value_t = 0.0)]
    speed_weight: f32,
    /// Average the weights of this many last epochs into the model (0 or 1: the last
    /// epoch's), which evens out the wander of the weights from epoch to epoch.
    #[arg(long, default_value_t = 0)]
    average_epochs: usize,
    /// Seed (initialization and order): the same seed gives the same model.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Checkpoint directory: saved every epoch, resumed from when it holds one.
    #[arg(long)]
    checkpoint_dir: Option<PathBuf>,
    /// Stop after this many optimizer steps (quick checks).
    #[arg(long)]
    max_steps: Option<usize>,
    /// Add a left-hand hint channel to the piano roll.
    #[arg(long)]
    hand_hint: bool,
    /// What the network outputs: the 2-D image skeleton, or the 3-D body (trained on the
    /// procedural performer's bodies).
    #[arg(long, value_enum, default_value = "image2d")]
    output: OutputArg,
    /// The model file to write.
    #[arg(long, short)]
    out: PathBuf,
}

#[derive(clap::Args)]
struct EvalArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Model to evaluate (a file, `chainer:PATH`, or `embedded`).
    #[arg(long, default_value = "embedded")]
    model: String,
    #[command(flatten)]
    lopo: eval_cmd::LopoArgs,
}

/// On SIGINT or SIGTERM, removes the temporary files being written and exits 128 + signal
/// (130, 143), so an interrupted `generate` or `render` leaves no hidden `.NAME.XXXX.tmp`.
fn remove_temp_files_on_signals() {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM]) else {
        return;
    };
    std::thread::spawn(move || {
        if let Some(signal) = signals.forever().next() {
            pianist_core::io::atomic::remove_live_temp_files();
            std::process::exit(128 + signal);
        }
    });
}

fn main() -> ExitCode {
    remove_temp_files_on_signals();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One clear line: the chain of causes joined.
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            // Bytes from files (ESC, newlines) are escaped so the line stays one printable line.
            eprintln!("error: {}", printable(&dedup_chain(&chain)));
            ExitCode::FAILURE
        }
    }
}

/// `text` with control characters (ESC, newline, DEL ...) escaped as `\u{1b}`, `\n`.
fn printable(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

/// Joins error causes, skipping a cause already contained in the message before it.
fn dedup_chain(chain: &[String]) -> String {
    let mut out: Vec<&str> = Vec::new();
    for c in chain {
        if !out.last().is_some_and(|prev| prev.contains(c.as_str())) {
            out.push(c);
        }
    }
    out.join(": ")
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Generate {
            input,
            beats,
            model,
            generator,
            style,
            seed,
            no_drift,
            coords,
            no_smooth,
            body3d,
            compat_2019,
            batch_norm_per_window,
            out,
        } => {
            let avatar = AvatarFormat::from_path(&out);
            let format = match avatar {
                Some(_) => None,
                None => Some(MotionFormat::from_path(&out).map_err(|_| {
                    anyhow::anyhow!(
                        "{}: unknown output format; use a .json, .csv, .jsonl, .bvh or .glb file name",
                        out.display()
                    )
                })?),
            };
            let model_file = model.strip_prefix("chainer:").unwrap_or(&model);
            refuse_overwriting_inputs(&out, &[input.as_path(), Path::new(model_file)], &beats)?;
            let mut options = beats.options()?;
            if compat_2019 {
                options.selection = TrackSelection::FirstInstrument;
                options.framing = Framing::Authors2019;
            }
            let piece = load_piece(&input, &options)?;
            let wants_3d = avatar.is_some() || body3d;
            // For 3-D outputs the embedded 3-D model is the default; --compat-2019 reproduces
            // the authors' 2-D script, so it keeps the 2-D default (lifted).
            let spec = if wants_3d && model == "embedded" && !compat_2019 {
                "embedded-3d"
            } else {
                model.as_str()
            };
            let started = Instant::now();
            // A 3-D model's own bodies (fitted to the rest bones), else None (the lift).
            let mut own_bodies = None;
            let (poses, plane) = match generator {
                GeneratorKind::Model => {
                    let mut model = PianistModel::load_spec(spec)?;
                    if batch_norm_per_window {
                        model.net.batch_norm_per_window = true;
                    }
                    let is_3d = model.header.config.output == OutputSpace::Body3d;
                    if is_3d && compat_2019 {
                        bail!(
                            "{spec}: a 3-D model; --compat-2019 reproduces the authors' 2-D \
                             script and takes a 2-D model"
                        );
                    }
                    let metric = if beats.no_metric || !model.header.config.metric_branch {
                        MetricMode::Off
                    } else {
                        MetricMode::On
                    };
                    let gen = GenerateOptions {
                        metric,
                        smooth: !no_smooth,
                        compat_2019,
                        drift_seed: (!no_drift).then_some(seed),
                        ..Default::default()
                    };
                    let plane = model.image_plane();
                    if is_3d {
                        let bodies = generate_bodies(&model, &piece.frames, &gen);
                        let poses = bodies
                            .iter()
                            .map(|b| plane.to_normalized(&project_body(b)))
                            .collect();
                        own_bodies = Some((
                            bodies,
                            format!("3-D model {spec}, its joints fitted to the body's bones"),
                        ));
                        (poses, plane)
                    } else {
                        (generate(&model, &piece.frames, &gen), plane)
                    }
                }
                GeneratorKind::Procedural => {
                    let plane = pianist_core::skeleton::ImagePlane::default();
                    let (px, bodies): (Vec<Pose>, Vec<_>) = perform_bodies(
                        &piece.performance.notes,
                        &piece.beats,
                        piece.frames.len(),
                        &style.style(),
                        seed,
                    )
                    .into_iter()
                    .unzip();
                    own_bodies = Some((
                        bodies,
                        "the performer's own 3-D body (hands on the 3-D keyboard)".to_owned(),
                    ));
                    (px.iter().map(|p| plane.to_normalized(p)).collect(), plane)
                }
            };
            let elapsed = started.elapsed().as_secs_f64();
            let generated = format!(
                "{}: {} frames ({:.1} s) in {:.2} s ({:.0} frames/s), beats from {}",
                input.display(),
                poses.len(),
                poses.len() as f64 / 30.0,
                elapsed,
                poses.len() as f64 / elapsed.max(1e-9),
                piece.beat_source,
            );
            let pixels = |poses: &[Pose]| -> Vec<Pose> {
                poses.iter().map(|p| plane.to_pixels(p)).collect()
            };
            if let Some(avatar) = avatar {
                let exported = Instant::now();
                let how = if let Some((bodies, source)) = &own_bodies {
                    write_avatar_bodies(&out, avatar, bodies)?;
                    source.clone()
                } else {
                    let report = write_avatar_from_2d(&out, avatar, &pixels(&poses))?;
                    format!(
                        "2-D model {spec} lifted to 3-D (reprojection mean {:.2} px, max {:.1} px, \
                         {} joints out of reach)",
                        report.mean_reprojection_px,
                        report.max_reprojection_px,
                        report.out_of_reach,
                    )
                };
                let export_s = exported.elapsed().as_secs_f64();
                eprintln!(
                    "{generated}; {how} and exported in {:.3} s ({:.0} frames/s); wrote {}",
                    export_s,
                    poses.len() as f64 / export_s.max(1e-9),
                    out.display()
                );
                return Ok(());
            }
            let (bodies, how) = match (body3d, own_bodies) {
                (false, _) => (None, String::new()),
                (true, Some((bodies, source))) => (Some(bodies), format!("; body: {source}")),
                (true, None) => (
                    Some(lift_sequence(&pixels(&poses)).0),
                    format!("; body: 2-D model {spec} lifted to 3-D"),
                ),
            };
            let (frame, poses) = match coords {
                Coords::Normalized => (CoordFrame::Normalized, poses),
                Coords::Pixels => {
                    let px = pixels(&poses);
                    (
                        CoordFrame::Pixels,
                        if compat_2019 {
                            px.iter().map(truncate_pixels).collect()
                        } else {
                            px
                        },
                    )
                }
            };
            let mut clip = piece.clip(&poses, frame, Some(plane));
            for (frame, body) in clip.frames.iter_mut().zip(bodies.into_iter().flatten()) {
                frame.body_m = Some(body);
            }
            write_motion(&out, &clip, format)?;
            eprintln!("{generated}{how}; wrote {}", out.display());
            Ok(())
        }
        Command::Train(args) => run_train(args),
        Command::Eval(args) if args.lopo.requested() => {
            check_data_options(&args.data)?;
            eval_cmd::run(&args.data, &args.lopo)
        }
        Command::Eval(args) => run_eval(args),
        Command::Compare(args) => compare_cmd::run(&args),
        Command::Demo { out_dir } => run_demo(&out_dir),
        Command::Bench {
            stream_steps,
            train_steps,
            rss_midi,
        } => {
            let midi = rss_midi.unwrap_or_else(pianist_core::bench::default_rss_midi);
            let rss_generate = if midi.exists() {
                Some((std::env::current_exe()?, midi))
            } else {
                eprintln!("{}: not found; peak_rss_mb skipped", midi.display());
                None
            };
            let options = pianist_core::bench::BenchOptions {
                stream_steps,
                train_steps,
                rss_generate,
                ..Default::default()
            };
            println!("{}", pianist_core::bench::run_bench(&options));
            Ok(())
        }
        Command::ImportChainer { input, out } => {
            pianist_core::io::same_file::refuse_overwriting_inputs(&out, &[&input])?;
            let model = PianistModel::load_spec(&format!("chainer:{}", input.display()))?;
            model.save(&out)?;
            eprintln!(
                "{}: imported ({} parameters); wrote {}",
                input.display(),
                model.parameter_count(),
                out.display()
            );
            Ok(())
        }
        Command::Render {
            motion,
            midi,
            beats,
            background,
            compare,
            fps,
            start_s,
            duration_s,
            max_frames,
            view3d,
            out,
        } => {
            let mut inputs: Vec<&Path> = vec![motion.as_path(), midi.as_path()];
            inputs.extend(compare.as_deref());
            inputs.extend(background.as_deref());
            refuse_overwriting_inputs(&out, &inputs, &beats)?;
            let piece = load_piece(&midi, &beats.options()?)?;
            let options = pianist_core::render::RenderOptions {
                fps,
                start_s,
                duration_s,
                background,
                progress: true,
                max_frames,
                view3d,
                ..Default::default()
            };
            eprintln!(
                "{}",
                pianist_core::render::render_files(
                    &motion,
                    compare.as_deref(),
                    &piece,
                    &options,
                    &out
                )?
            );
            Ok(())
        }
    }
}

/// Refuses an output that is one of the inputs or the beat file (given or beside the MIDI).
fn refuse_overwriting_inputs(out: &Path, inputs: &[&Path], beats: &BeatArgs) -> Result<()> {
    let mut all: Vec<PathBuf> = inputs.iter().map(|p| p.to_path_buf()).collect();
    all.extend(beats.beats.clone());
    all.extend(
        inputs
            .iter()
            .filter_map(|p| pianist_core::input::piece::sibling_annotations(p)),
    );
    let all: Vec<&Path> = all.iter().map(PathBuf::as_path).collect();
    pianist_core::io::same_file::refuse_overwriting_inputs(out, &all)?;
    Ok(())
}

/// The authors' pixels: computed in f32 and truncated toward zero.
fn truncate_pixels(p: &Pose) -> Pose {
    let mut out = *p;
    for xy in out.joints.iter_mut() {
        xy[0] = xy[0].trunc();
        xy[1] = xy[1].trunc();
    }
    out
}

/// Loads every recording the data arguments name; returns recordings and their normalizations.
fn load_data(
    data: &DataArgs,
) -> Result<(Vec<Recording>, Vec<pianist_core::skeleton::Normalization>)> {
    let mut recordings = Vec::new();
    let mut norms = Vec::new();
    let options = PieceOptions {
        no_metric: data.no_metric,
        ..Default::default()
    };
    for spec in &data.recordings {
        let (midi, motion) = spec
            .split_once('=')
            .with_context(|| format!("--recording '{spec}': expected MIDI=MOTION"))?;
        let piece = load_piece(Path::new(midi), &options)?;
        let clip = read_motion_for(Path::new(motion), data.openpose_offset, data.min_confidence)?;
        let (rec, norm) = recording_from_motion(midi, &piece, &clip)?;
        recordings.push(rec);
        norms.push(norm);
    }
    let first_procedural = recordings.len();
    let styles = data.player_styles();
    for (k, midi) in data.procedural_midi.iter().enumerate() {
        let piece = with_training_hands(load_piece(midi, &options)?, data.training_hands());
        let (style_name, style) = &styles[k % styles.len()];
        let (rec, norm, _) = procedural_recording(
            &format!("{} ({style_name})", midi.display()),
            &piece,
            style,
            data.data_seed + k as u64,
        );
        recordings.push(rec);
        norms.push(norm);
    }
    if data.synthetic > 0 {
        let (mut recs, mut n) = synthetic_recordings(
            data.synthetic,
            data.synthetic_seconds,
            data.data_seed,
            &styles,
            data.training_hands(),
        );
        if data.no_metric {
            for r in &mut recs {
                for f in &mut r.frames {
                    f.metric = Default::default();
                }
            }
        }
        recordings.append(&mut recs);
        norms.append(&mut n);
    }
    if !data.per_piece_normalization {
        share_one_normalization(
            &mut recordings[first_procedural..],
            &mut norms[first_procedural..],
        );
    }
    if recordings.is_empty() {
        bail!("no training data: give --recording MIDI=MOTION, --procedural-midi MIDI or --synthetic N");
    }
    Ok((recordings, norms))
}

fn run_train(args: TrainArgs) -> Result<()> {
    check_train_options(&args)?;
    let mut inputs: Vec<PathBuf> = args.data.procedural_midi.clone();
    for spec in &args.data.recordings {
        if let Some((midi, motion)) = spec.split_once('=') {
            inputs.push(midi.into());
            inputs.push(motion.into());
        }
    }
    let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    for out in [
        args.out.clone(),
        args.out.with_extension("loss.csv"),
        args.out.with_extension("loss.png"),
    ] {
        pianist_core::io::same_file::refuse_overwriting_inputs(&out, &inputs)?;
    }
    let (recordings, norms) = load_data(&args.data)?;
    let frames: usize = recordings.iter().map(|r| r.frames.len()).sum();
    eprintln!(
        "training on {} recordings, {} frames ({:.1} min)",
        recordings.len(),
        frames,
        frames as f64 / 1800.0
    );
    let model_config = ModelConfig {
        roll_channels: if args.hand_hint { 2 } else { 1 },
        output: args.output.space(),
        ..Default::default()
    };
    let config = train_config(&args);
    let mut start = PianistModel::new(model_config.clone(), &default_device().autodiff());
    start.header.image_plane = image_plane_from(&norms);
    let bar = ProgressBar::new(args.epochs as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} epoch {pos}/{len} {msg} [{elapsed_precise} < {eta_precise}]",
        )
        .expect("valid template"),
    );
    let mut last: Option<EpochRecord> = None;
    let (mut model, history) = train(
        Some(start),
        model_config,
        &recordings,
        &config,
        args.checkpoint_dir.as_deref(),
        &mut |event| match event {
            TrainEvent::Step {
                step,
                steps_per_epoch,
                loss,
                frames_per_s,
                ..
            } => {
                bar.set_message(format!(
                    "step {step}/{steps_per_epoch} loss {loss:.4} {frames_per_s:.0} frames/s"
                ));
            }
            TrainEvent::Epoch(record) => {
                bar.set_position(record.epoch as u64);
                if !std::io::stderr().is_terminal() {
                    // No bar is drawn off a terminal: log a line per epoch instead.
                    eprintln!(
                        "epoch {} loss {:.4} joint MAE {:.4} {:.0} frames/s",
                        record.epoch, record.loss, record.joint_mae, record.frames_per_s
                    );
                }
                last = Some(record.clone());
            }
        },
    )?;
    bar.finish();
    let last = history.last().cloned().or(last);
    // Motion of the performer alone: its drift is given back at generation.
    model.header.postural_drift =
        args.data.recordings.is_empty() && args.output.space() == OutputSpace::Image2d;
    model.header.description = format!(
        "trained by `pianist train` ({} output) on {} recordings ({} frames), {} epochs ({} joints-only){}, seed {}, final loss {:.4}, joint MAE {:.4}",
        args.output.space().name(),
        recordings.len(),
        frames,
        history.len(),
        config.joint_only_epochs.min(history.len()),
        if config.average_epochs > 1 {
            format!(", weights averaged over the last {}", config.average_epochs)
        } else {
            String::new()
        },
        config.seed,
        last.as_ref().map_or(f64::NAN, |r| r.loss),
        last.as_ref().map_or(f64::NAN, |r| r.joint_mae),
    );
    model.save(&args.out)?;
    let csv = args.out.with_extension("loss.csv");
    write_loss_csv(&csv, &history)?;
    let png = args.out.with_extension("loss.png");
    plot_loss(&png, &history)
        .with_context(|| format!("{}: cannot draw the loss plot", png.display()))?;
    eprintln!(
        "{}; wrote {}, {}, {}",
        model.header.description,
        args.out.display(),
        csv.display(),
        png.display()
    );
    Ok(())
}

/// Longest synthetic piece accepted, in seconds (an hour).
const MAX_SYNTHETIC_SECONDS: f64 = 3600.0;

/// Checks the data and training options before any data is made or read.
fn check_data_options(data: &DataArgs) -> Result<()> {
    let s = data.synthetic_seconds;
    if data.synthetic > 0 && !(1.0..=MAX_SYNTHETIC_SECONDS).contains(&s) {
        bail!("--synthetic-seconds {s}: expected 1 to {MAX_SYNTHETIC_SECONDS} seconds");
    }
    if data.synthetic > 10_000 {
        bail!(
            "--synthetic {}: expected at most 10000 pieces",
            data.synthetic
        );
    }
    if !(data.min_confidence.is_finite() && (0.0..=1.0).contains(&data.min_confidence)) {
        bail!("--min-confidence {}: expected 0 to 1", data.min_confidence);
    }
    Ok(())
}

/// The training configuration the command line asks for.
fn train_config(args: &TrainArgs) -> TrainConfig {
    TrainConfig {
        epochs: args.epochs,
        joint_only_epochs: args.joint_only_epochs,
        chunk_frames: args.chunk_frames,
        batch_size: args.batch_size,
        learning_rate: args.learning_rate,
        spread_weight: args.spread_weight,
        speed_weight: args.speed_weight,
        average_epochs: args.average_epochs,
        seed: args.seed,
        metric: if args.data.no_metric {
            MetricModeSetting::Off
        } else {
            MetricModeSetting::On
        },
        max_steps: args.max_steps,
        ..Default::default()
    }
}

/// The training options of the command line, checked like [`TrainConfig::validate`], before
/// any data is made or read.
fn check_train_options(args: &TrainArgs) -> Result<()> {
    check_data_options(&args.data)?;
    check_output_data(args.output.space(), &args.data)?;
    train_config(args).validate()?;
    Ok(())
}

/// Refuses data a model with this output cannot learn from or be measured on: motion files
/// (`--recording`) are 2-D, and a 3-D model needs the procedural performer's bodies.
fn check_output_data(output: OutputSpace, data: &DataArgs) -> Result<()> {
    if output == OutputSpace::Body3d && !data.recordings.is_empty() {
        bail!(
            "--recording reads 2-D motion, which has no 3-D body for a 3-D model (--output \
             body3d): use --synthetic N or --procedural-midi MIDI"
        );
    }
    Ok(())
}

fn run_eval(args: EvalArgs) -> Result<()> {
    check_data_options(&args.data)?;
    let model = PianistModel::load_spec(&args.model)?;
    if model.header.config.output == OutputSpace::Body3d {
        check_output_data(OutputSpace::Body3d, &args.data)?;
        return run_eval_3d(&model, &args.data);
    }
    let (recordings, _) = load_data(&args.data)?;
    let metric = if args.data.no_metric || !model.header.config.metric_branch {
        MetricMode::Off
    } else {
        MetricMode::On
    };
    let options = GenerateOptions {
        metric,
        smooth: false,
        ..Default::default()
    };
    let maes = model_mae(&model, &recordings, &options);
    let baseline = mean_pose(&recordings);
    println!("| recording | model MAE | mean-pose MAE |");
    println!("|---|---|---|");
    let (mut m_sum, mut b_sum) = (0.0, 0.0);
    for (rec, mae) in recordings.iter().zip(&maes) {
        let b = mean_absolute_error(&vec![baseline; rec.frames.len()], rec);
        println!("| {} | {:.4} | {:.4} |", rec.name, mae, b);
        m_sum += mae;
        b_sum += b;
    }
    let n = recordings.len() as f64;
    println!("| **mean** | **{:.4}** | **{:.4}** |", m_sum / n, b_sum / n);
    Ok(())
}

/// `pianist eval` of a 3-D model: per recording the mean 3-D joint error (mm, the 12 joints,
/// the pelvis fixed) of its fitted bodies against the performer's own, beside the
/// performer's mean body over the recording (the statue) and the embedded 2-D model's
/// skeleton lifted to 3-D. Raw output (no smoothing), as the 2-D evaluation.
fn run_eval_3d(model: &PianistModel, data: &DataArgs) -> Result<()> {
    let (recordings, _) = load_data(data)?;
    let options = |m: &PianistModel| GenerateOptions {
        metric: if data.no_metric || !m.header.config.metric_branch {
            MetricMode::Off
        } else {
            MetricMode::On
        },
        smooth: false,
        ..Default::default()
    };
    let errors = model_body_error_mm(model, &recordings, &options(model));
    let lifted_model = PianistModel::try_embedded_default()?;
    let lifted = model_body_error_mm(&lifted_model, &recordings, &options(&lifted_model));
    println!("| recording | 3-D model (mm) | statue (mm) | embedded 2-D lifted (mm) |");
    println!("|---|---|---|---|");
    let (mut sums, mut frames) = ([0.0f64; 3], 0usize);
    for ((rec, e), l) in recordings.iter().zip(&errors).zip(&lifted) {
        let statue =
            mean_joint_error_mm(&vec![mean_body(&rec.bodies); rec.bodies.len()], &rec.bodies);
        println!("| {} | {e:.1} | {statue:.1} | {l:.1} |", rec.name);
        // Frame-weighted, as scripts/heldout3d.py.
        let n = rec.frames.len();
        for (s, v) in sums.iter_mut().zip([*e, statue, *l]) {
            *s += v * n as f64;
        }
        frames += n;
    }
    let [e, statue, l] = sums.map(|s| s / frames.max(1) as f64);
    println!("| **mean** | **{e:.1}** | **{statue:.1}** | **{l:.1}** |");
    Ok(())
}

/// The built-in example: a piece from the composer, fixed seed.
const DEMO_SEED: u64 = 2018;
const DEMO_SECONDS: f64 = 30.0;

fn run_demo(out_dir: &Path) -> Result<()> {
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("{}: cannot create the output directory", out_dir.display()))?;
    let composition = pianist_core::synthesis::compose::compose(DEMO_SEED, DEMO_SECONDS);
    let midi_path = out_dir.join("demo.mid");
    let bytes = pianist_core::synthesis::compose::to_midi_bytes(&composition);
    pianist_core::io::atomic::write_atomically(&midi_path, |w| w.write_all(&bytes))?;
    let piece: Piece = synthetic_piece(DEMO_SEED, DEMO_SECONDS);
    let model = PianistModel::embedded_default();
    let started = Instant::now();
    let poses = generate(&model, &piece.frames, &GenerateOptions::default());
    let elapsed = started.elapsed().as_secs_f64();
    let plane = model.image_plane();
    let pixels: Vec<Pose> = poses.iter().map(|p| plane.to_pixels(p)).collect();
    let out = out_dir.join("demo_motion.json");
    write_motion(
        &out,
        &piece.clip(&pixels, CoordFrame::Pixels, Some(plane)),
        Some(MotionFormat::Json),
    )?;
    println!(
        "wrote {} ({} frames of skeleton, generated in {:.2} s) for {}",
        out.display(),
        pixels.len(),
        elapsed,
        midi_path.display()
    );
    Ok(())
}

/// Draws the loss curve as a PNG.
fn plot_loss(path: &Path, history: &[EpochRecord]) -> Result<()> {
    use plotters::prelude::*;
    // A font that ships inside the binary, so plots need no system fonts.
    let _ = plotters::style::register_font(
        "sans-serif",
        FontStyle::Normal,
        epaint_default_fonts::UBUNTU_LIGHT,
    );
    let root = BitMapBackend::new(path, (800, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let max_loss = history.iter().map(|r| r.loss).fold(1e-6, f64::max);
    let mut chart = ChartBuilder::on(&root)
        .caption("training loss", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(1usize..history.len().max(2), 0.0..max_loss * 1.05)?;
    chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc("loss")
        .draw()?;
    chart
        .draw_series(LineSeries::new(
            history.iter().map(|r| (r.epoch, r.loss)),
            &BLUE,
        ))?
        .label("loss")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLUE));
    chart.configure_series_labels().border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}
