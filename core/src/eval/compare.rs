//! `pianist compare`: two generators on the same MIDI files, measured against each other.
//!
//! Generator A is judged against generator B, the *reference* (usually the authors' model,
//! trained on video of real pianists). Each generator is a model (`embedded`, a model file,
//! `chainer:model.npz`), the procedural performer, or a folder of motion files.
//!
//! # Units
//! Every generator's output first goes to pixels through **its own** image plane (a model's
//! header, the performer's camera, a motion file's `image_plane`), then every position is
//! divided by the reference's `scale_px` (85.5141 for the authors' model, from their
//! `scale_factor.txt`). Per-piece normalized coordinates are never compared directly: the
//! embedded default model's image plane (scale 120.33 px) differs from the authors'
//! (85.51 px), so two models' normalized outputs are not in the same units. The still-wrist
//! threshold is in pixels.
//!
//! # Which output each figure uses
//! Every figure is computed twice, on the generator's output with default options
//! (`default`: models smoothed by the 5-frame moving average, as `pianist generate` writes it)
//! and on its raw output (`raw`: `--no-smooth`). The procedural performer is not smoothed by
//! `pianist generate`, so its two are the same. The summary table (and the JSON `table`
//! object) takes, like issue 10's table, MAE, mean-pose MAE, r, spread, speed and still wrists
//! from `default`, and trajectory axes, hand-pitch correlations, head nods, jerk and limb-length
//! variation from `raw`, where smoothing cannot hide or create them.
//!
//! # Definitions (per piece; `n` frames at 30 fps, positions in the units above)
//! - **MAE**: mean over frames and the 16 coordinates of `|a - b|`.
//! - **Mean-pose MAE**: the same for B's own mean pose over the piece held still (a statue).
//! - **r**: Pearson r of A's and B's time series per coordinate, averaged over the 16
//!   coordinates; a constant series has r = 0 with anything.
//! - **Spread**: standard deviation over frames per coordinate, averaged over coordinates.
//! - **Speed**: `|p[t] - p[t-1]|` per joint, averaged over joints and frames 1..n.
//! - **Still wrists**: the share of (frame t >= 1, wrist) pairs whose wrist moved less than
//!   [`STILL_WRIST_PX_PER_FRAME`] pixels from frame t-1.
//! - **Trajectory axis ratio**: per wrist, the piece is cut into windows of
//!   [`TRAJECTORY_WINDOW_FRAMES`] (10 s; the trailing remainder is dropped, a piece shorter
//!   than one window is one window); per window, the principal axes of the wrist's 2-D
//!   positions (eigenvalues of their covariance) give `sqrt(minor / major)`, the ratio of the
//!   axes of the ellipse the wrist covers (0 = a line, 1 = a round cloud); averaged over
//!   windows, then over the two wrists. Windows where the wrist does not move are skipped.
//! - **r(left wrist x, hand pitch)**: hands from [`crate::input::hands::assign_hands`]; per frame and
//!   hand, the mean MIDI pitch of the keys that hand holds; a frame where the hand holds none
//!   carries the last value over (frames before the hand's first note take its first value);
//!   Pearson r of that series with the left wrist's x over the piece.
//! - **Head nod against downbeats**: the nose's y velocity `y[t] - y[t-1]` (y down: positive
//!   is a nod down) against an impulse train that is 1 on each downbeat's frame, Pearson r at
//!   every lag of up to [`NOD_MAX_LAG_FRAMES`] (0.5 s) either way; the peak is the largest
//!   |r| (its lag and sign are kept). NaN without downbeats.
//! - **Jerk**: `|p[t] - 3p[t-1] + 3p[t-2] - p[t-3]|` per joint times 30^3, averaged: units/s^3.
//! - **Limb-length variation**: per limb of [`LIMBS`], standard deviation over mean of its
//!   length over the piece (coefficient of variation), averaged over the 7 limbs.
//!
//! Overall figures are frame-weighted means of the per-piece figures (pieces where a figure is
//! undefined left out); ratios overall are ratios of the overall figures.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::Serialize;

use crate::eval::asap::{find_asap_performances, spread_selection};
use crate::eval::EvalError;
use crate::generate::{generate_raw, GenerateOptions};
use crate::input::metric::BeatKind;
use crate::input::piece::{load_piece, Piece, PieceError, PieceOptions};
use crate::input::time::{frame_of, FPS};
use crate::input::window::MetricMode;
use crate::io::motion::{read_motion_json, read_motion_jsonl, write_motion, MotionError};
use crate::network::file::{ModelError, PianistModel};
use crate::skeleton::{joint, CoordFrame, ImagePlane, Pose, JOINT_COUNT, LIMBS, POSE_VALUES};
use crate::smooth::{smooth_offline, DEFAULT_HALF_WIDTH};
use crate::synthesis::procedural::{perform, Style};

/// A wrist moving less than this many pixels from one frame to the next is still.
pub const STILL_WRIST_PX_PER_FRAME: f64 = 0.17;

/// Length of the windows of the wrist trajectory's principal axes: 10 s.
pub const TRAJECTORY_WINDOW_FRAMES: usize = 300;

/// Largest lag of the head-nod cross-correlation, either way: 0.5 s.
pub const NOD_MAX_LAG_FRAMES: usize = 15;

/// Length of the chart's excerpt: 10 s.
pub const CHART_EXCERPT_FRAMES: usize = 300;

/// Version of the JSON report's layout (bumped when a key changes meaning or goes away).
pub const REPORT_VERSION: u32 = 1;

/// Why a comparison could not run.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    /// A generator spec could not be parsed.
    #[error("generator '{spec}': {reason}")]
    BadSpec {
        /// The spec as given.
        spec: String,
        /// What is wrong.
        reason: String,
    },
    /// A model generator's file failed to load.
    #[error("generator '{spec}': {source}")]
    Model {
        /// The spec as given.
        spec: String,
        /// What failed.
        source: ModelError,
    },
    /// A motion folder does not exist.
    #[error("{0}: motion folder not found")]
    NoMotionFolder(PathBuf),
    /// A motion folder has no file for a performance.
    #[error("{dir}: no motion file {name}.json or {name}.jsonl")]
    MissingMotion {
        /// The motion folder.
        dir: PathBuf,
        /// The performance's name (its MIDI path below the input folder, no extension).
        name: String,
    },
    /// A motion file could not be read.
    #[error(transparent)]
    Motion(#[from] MotionError),
    /// A motion file's frames do not fit its MIDI file.
    #[error("{path}: {found} frames, but its MIDI file has {expected} (frames 0..{expected} at 30 fps expected)")]
    FrameCount {
        /// The motion file.
        path: PathBuf,
        /// Frames in the file.
        found: usize,
        /// Frames of the MIDI file.
        expected: usize,
    },
    /// A motion file does not start at frame 0 or has gaps.
    #[error("{path}: frame {position} has index {index}; frames must run 0, 1, 2, ... from the start of the MIDI file")]
    FrameIndex {
        /// The motion file.
        path: PathBuf,
        /// Position in the file.
        position: usize,
        /// Index found there.
        index: i64,
    },
    /// A motion file has missing joints.
    #[error("{path}: frame {index} has missing joints; compare needs every joint of every frame")]
    MissingJoints {
        /// The motion file.
        path: PathBuf,
        /// Frame index.
        index: i64,
    },
    /// A normalized motion file without an image plane cannot be put in pixels.
    #[error("{0}: normalized coordinates without an image_plane cannot be put in pixels")]
    NoImagePlane(PathBuf),
    /// An input path is neither a folder nor a MIDI file.
    #[error("{0}: not found (expected a folder of MIDI files or a .mid file)")]
    NoInput(PathBuf),
    /// Finding the performances failed.
    #[error(transparent)]
    Dataset(#[from] EvalError),
    /// A MIDI file or its beats could not be read.
    #[error(transparent)]
    Piece(#[from] PieceError),
    /// A folder for saved motion could not be made.
    #[error("{path}: cannot create the folder: {source}")]
    CreateDir {
        /// The folder.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The chart's piece is not among the compared ones.
    #[error("--chart-piece '{0}': no compared performance has that name")]
    NoChartPiece(String),
    /// The chart could not be drawn.
    #[error("{path}: cannot draw the chart: {reason}")]
    Chart {
        /// The chart file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
    /// The report could not be encoded.
    #[error("cannot encode the report: {0}")]
    Json(String),
}

// ---------------------------------------------------------------------------------------------
// Generators

/// What generates motion, as the user names it on the command line.
#[derive(Clone, Debug, PartialEq)]
pub enum GeneratorSpec {
    /// A model spec as [`PianistModel::load_spec`] reads it: `embedded`, a model file,
    /// `chainer:model.npz`.
    Model(String),
    /// The procedural performer: `procedural[:STYLE[:SEED]]`.
    Procedural {
        /// Style preset name ([`Style::preset`]).
        style: String,
        /// Seed of the performer.
        seed: u64,
    },
    /// A folder of motion files: `motion:DIR`, one `NAME.json` (or `.jsonl`) per performance,
    /// `NAME` its MIDI path below the input folder without extension, optionally with
    /// `NAME.raw.json` holding the unsmoothed output.
    Motion(PathBuf),
}

impl FromStr for GeneratorSpec {
    type Err = CompareError;

    fn from_str(spec: &str) -> Result<Self, CompareError> {
        let bad = |reason: &str| CompareError::BadSpec {
            spec: spec.to_owned(),
            reason: reason.to_owned(),
        };
        if let Some(dir) = spec.strip_prefix("motion:") {
            if dir.is_empty() {
                return Err(bad("expected motion:DIR"));
            }
            return Ok(GeneratorSpec::Motion(PathBuf::from(dir)));
        }
        if spec == "procedural" || spec.starts_with("procedural:") {
            let mut parts = spec.split(':').skip(1);
            let style = parts.next().unwrap_or("calm").to_owned();
            if Style::preset(&style).is_none() {
                return Err(bad("unknown style (expected calm, default or expressive)"));
            }
            let seed = match parts.next() {
                None => 1,
                Some(s) => s
                    .parse()
                    .map_err(|_| bad("the seed must be a whole number"))?,
            };
            if parts.next().is_some() {
                return Err(bad("expected procedural[:STYLE[:SEED]]"));
            }
            return Ok(GeneratorSpec::Procedural { style, seed });
        }
        if spec.is_empty() {
            return Err(bad("empty"));
        }
        Ok(GeneratorSpec::Model(spec.to_owned()))
    }
}

impl std::fmt::Display for GeneratorSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GeneratorSpec::Model(s) => write!(f, "{s}"),
            GeneratorSpec::Procedural { style, seed } => write!(f, "procedural:{style}:{seed}"),
            GeneratorSpec::Motion(dir) => write!(f, "motion:{}", dir.display()),
        }
    }
}

/// A generator ready to run.
#[derive(Clone, Debug)]
pub enum Generator {
    /// A loaded network.
    Model {
        /// The spec it was loaded from.
        spec: String,
        /// The network.
        model: Box<PianistModel>,
    },
    /// The procedural performer.
    Procedural {
        /// Style preset name.
        style_name: String,
        /// The style.
        style: Style,
        /// Seed.
        seed: u64,
    },
    /// Motion files.
    Motion {
        /// Their folder.
        dir: PathBuf,
    },
}

/// One generator's motion for one piece, in pixels of its own camera.
#[derive(Clone, Debug, PartialEq)]
pub struct GeneratedMotion {
    /// The output with default options (models smoothed).
    pub default_px: Vec<Pose>,
    /// The raw output (`--no-smooth`).
    pub raw_px: Vec<Pose>,
    /// The camera the pixels are on.
    pub image_plane: ImagePlane,
}

impl Generator {
    /// Loads what a spec names (a model file, a motion folder's existence).
    pub fn load(spec: &GeneratorSpec) -> Result<Self, CompareError> {
        Ok(match spec {
            GeneratorSpec::Model(s) => Generator::Model {
                spec: s.clone(),
                model: Box::new(PianistModel::load_spec(s).map_err(|source| {
                    CompareError::Model {
                        spec: s.clone(),
                        source,
                    }
                })?),
            },
            GeneratorSpec::Procedural { style, seed } => Generator::Procedural {
                style_name: style.clone(),
                style: Style::preset(style).ok_or_else(|| CompareError::BadSpec {
                    spec: spec.to_string(),
                    reason: "unknown style".into(),
                })?,
                seed: *seed,
            },
            GeneratorSpec::Motion(dir) => {
                if !dir.is_dir() {
                    return Err(CompareError::NoMotionFolder(dir.clone()));
                }
                Generator::Motion { dir: dir.clone() }
            }
        })
    }

    /// The generator as a spec string, for reports.
    pub fn label(&self) -> String {
        match self {
            Generator::Model { spec, .. } => spec.clone(),
            Generator::Procedural {
                style_name, seed, ..
            } => format!("procedural:{style_name}:{seed}"),
            Generator::Motion { dir } => format!("motion:{}", dir.display()),
        }
    }

    /// The camera of a model or of the performer (`None` for motion files: each file has
    /// its own).
    pub fn image_plane(&self) -> Option<ImagePlane> {
        match self {
            Generator::Model { model, .. } => Some(model.image_plane()),
            Generator::Procedural { .. } => Some(ImagePlane::default()),
            Generator::Motion { .. } => None,
        }
    }

    /// Motion for one performance; `name` finds a motion folder's file.
    pub fn run(&self, name: &str, piece: &Piece) -> Result<GeneratedMotion, CompareError> {
        let n = piece.frames.len();
        match self {
            Generator::Model { model, .. } => {
                let plane = model.image_plane();
                let options = GenerateOptions {
                    metric: if model.header.config.metric_branch {
                        MetricMode::On
                    } else {
                        MetricMode::Off
                    },
                    smooth: false,
                    ..Default::default()
                };
                // What `generate` does with default options: the raw output (with the model's
                // postural drift), smoothed.
                let raw = generate_raw(model, &piece.frames, &options);
                let default = smooth_offline(&raw, DEFAULT_HALF_WIDTH);
                let px = |poses: &[Pose]| poses.iter().map(|p| plane.to_pixels(p)).collect();
                Ok(GeneratedMotion {
                    default_px: px(&default),
                    raw_px: px(&raw),
                    image_plane: plane,
                })
            }
            Generator::Procedural { style, seed, .. } => {
                let px = perform(&piece.performance.notes, &piece.beats, n, style, *seed);
                Ok(GeneratedMotion {
                    default_px: px.clone(),
                    raw_px: px,
                    image_plane: ImagePlane::default(),
                })
            }
            Generator::Motion { dir } => {
                let json = dir.join(format!("{name}.json"));
                let jsonl = dir.join(format!("{name}.jsonl"));
                let path = if json.exists() {
                    json
                } else if jsonl.exists() {
                    jsonl
                } else {
                    return Err(CompareError::MissingMotion {
                        dir: dir.clone(),
                        name: name.to_owned(),
                    });
                };
                let (default_px, image_plane) = read_pixels(&path, n)?;
                let raw = dir.join(format!("{name}.raw.json"));
                let raw_px = if raw.exists() {
                    read_pixels(&raw, n)?.0
                } else {
                    default_px.clone()
                };
                Ok(GeneratedMotion {
                    default_px,
                    raw_px,
                    image_plane,
                })
            }
        }
    }
}

/// Reads a motion file as `frames` poses in pixels, with its camera (the authors' when a
/// pixel file names none).
fn read_pixels(path: &Path, frames: usize) -> Result<(Vec<Pose>, ImagePlane), CompareError> {
    let clip = if path.extension().is_some_and(|e| e == "jsonl") {
        read_motion_jsonl(path)?
    } else {
        read_motion_json(path)?
    };
    if clip.frames.len() != frames {
        return Err(CompareError::FrameCount {
            path: path.to_owned(),
            found: clip.frames.len(),
            expected: frames,
        });
    }
    for (position, frame) in clip.frames.iter().enumerate() {
        if frame.index != position as i64 {
            return Err(CompareError::FrameIndex {
                path: path.to_owned(),
                position,
                index: frame.index,
            });
        }
        if !frame.all_valid() {
            return Err(CompareError::MissingJoints {
                path: path.to_owned(),
                index: frame.index,
            });
        }
    }
    let poses = clip.poses();
    match clip.coords {
        CoordFrame::Pixels => Ok((poses, clip.image_plane.unwrap_or_default())),
        CoordFrame::Normalized => {
            let plane = clip
                .image_plane
                .ok_or_else(|| CompareError::NoImagePlane(path.to_owned()))?;
            Ok((poses.iter().map(|p| plane.to_pixels(p)).collect(), plane))
        }
    }
}

/// Writes a generator's motion for a piece as `dir/NAME.json` (default options) and
/// `dir/NAME.raw.json` (raw), in pixels with the generator's image plane: what
/// [`GeneratorSpec::Motion`] reads back, so a slow reference runs once.
pub fn save_motion(
    dir: &Path,
    name: &str,
    piece: &Piece,
    motion: &GeneratedMotion,
) -> Result<(), CompareError> {
    let path = dir.join(format!("{name}.json"));
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|source| CompareError::CreateDir {
            path: parent.to_owned(),
            source,
        })?;
    }
    let plane = Some(motion.image_plane);
    write_motion(
        &path,
        &piece.clip(&motion.default_px, CoordFrame::Pixels, plane),
        Some(crate::io::motion::MotionFormat::Json),
    )?;
    write_motion(
        &dir.join(format!("{name}.raw.json")),
        &piece.clip(&motion.raw_px, CoordFrame::Pixels, plane),
        Some(crate::io::motion::MotionFormat::Json),
    )?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Inputs

/// One performance to compare on.
#[derive(Clone, Debug, PartialEq)]
pub struct PerformanceFile {
    /// Its MIDI path below the input folder without extension (the stem for a file given
    /// directly): the report's name and the motion folders' file name.
    pub name: String,
    /// The MIDI file.
    pub midi: PathBuf,
}

/// The performances of the inputs: every `*.mid` below each folder except `midi_score.mid`
/// (the ASAP layout's score; beats come from each performance's `_annotations.txt` when it has
/// one), and each `.mid` file given directly; at most `max` of them, spread evenly.
pub fn find_performances(
    inputs: &[PathBuf],
    max: Option<usize>,
) -> Result<Vec<PerformanceFile>, CompareError> {
    let mut out = Vec::new();
    for input in inputs {
        if input.is_dir() {
            for (_, midis) in find_asap_performances(input)? {
                for midi in midis {
                    let rel = midi.strip_prefix(input).unwrap_or(&midi).with_extension("");
                    out.push(PerformanceFile {
                        name: rel.to_string_lossy().replace('\\', "/"),
                        midi,
                    });
                }
            }
        } else if input.is_file() {
            let stem = input
                .file_stem()
                .map_or_else(|| "piece".into(), |s| s.to_string_lossy().into_owned());
            out.push(PerformanceFile {
                name: stem,
                midi: input.clone(),
            });
        } else {
            return Err(CompareError::NoInput(input.clone()));
        }
    }
    Ok(spread_selection(&out, max))
}

// ---------------------------------------------------------------------------------------------
// Figures

/// Figures of one generator's motion on its own.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct MotionFigures {
    /// Standard deviation per coordinate, averaged (units).
    pub spread: f64,
    /// Mean joint speed (units per frame).
    pub speed: f64,
    /// Share of (frame, wrist) pairs moving under [`STILL_WRIST_PX_PER_FRAME`], 0..1.
    pub still_wrists: f64,
    /// Right wrist's trajectory minor/major axis ratio.
    pub axis_ratio_right: f64,
    /// Left wrist's trajectory minor/major axis ratio.
    pub axis_ratio_left: f64,
    /// Mean of the two wrists' axis ratios.
    pub axis_ratio: f64,
    /// r(left wrist x, left-hand pitch centroid).
    pub r_left_wrist_x_left_pitch: f64,
    /// r(left wrist x, right-hand pitch centroid).
    pub r_left_wrist_x_right_pitch: f64,
    /// Peak |r| of nose y velocity against downbeats over lags of +-0.5 s.
    pub nod_peak_r: f64,
    /// The signed r at the peak (per piece; the overall is the mean of the pieces' values).
    pub nod_signed_r: f64,
    /// Lag of the peak in seconds, positive = the head moves after the downbeat (per piece;
    /// the overall is the mean of the pieces' lags).
    pub nod_lag_s: f64,
    /// Mean jerk magnitude (units per s^3).
    pub jerk: f64,
    /// Mean coefficient of variation of the limb lengths.
    pub limb_cv: f64,
}

/// Figures of A against B on one output kind (default or raw).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FigureSet {
    /// MAE per coordinate of A against B (units).
    pub mae: f64,
    /// MAE per coordinate of B's mean pose against B (units).
    pub mean_pose_mae: f64,
    /// `mae / mean_pose_mae`: below 1 is closer to the reference than a statue.
    pub mae_ratio: f64,
    /// Mean Pearson r per coordinate.
    pub r: f64,
    /// A's spread over B's.
    pub spread_ratio: f64,
    /// A's speed over B's.
    pub speed_ratio: f64,
    /// A's jerk over B's.
    pub jerk_ratio: f64,
    /// A's own figures.
    pub a: MotionFigures,
    /// B's own figures.
    pub b: MotionFigures,
}

/// The figures of issue 10's table, each from the output kind the module doc names.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TableFigures {
    /// MAE against B (default output).
    pub mae: f64,
    /// B's mean-pose MAE (default output).
    pub mean_pose_mae: f64,
    /// Their ratio.
    pub mae_ratio: f64,
    /// Mean r per coordinate (default output).
    pub r: f64,
    /// Spread ratio (default output).
    pub spread_ratio: f64,
    /// Speed ratio (default output).
    pub speed_ratio: f64,
    /// A's still-wrist share (default output).
    pub still_wrists_a: f64,
    /// B's still-wrist share (default output).
    pub still_wrists_b: f64,
    /// A's trajectory axis ratio, both wrists (raw).
    pub axis_ratio_a: f64,
    /// B's trajectory axis ratio (raw).
    pub axis_ratio_b: f64,
    /// A's right wrist axis ratio (raw).
    pub axis_ratio_right_a: f64,
    /// A's left wrist axis ratio (raw).
    pub axis_ratio_left_a: f64,
    /// B's right wrist axis ratio (raw).
    pub axis_ratio_right_b: f64,
    /// B's left wrist axis ratio (raw).
    pub axis_ratio_left_b: f64,
    /// A's r(left wrist x, left-hand pitch) (raw).
    pub r_left_wrist_x_left_pitch_a: f64,
    /// B's r(left wrist x, left-hand pitch) (raw).
    pub r_left_wrist_x_left_pitch_b: f64,
    /// A's r(left wrist x, right-hand pitch) (raw).
    pub r_left_wrist_x_right_pitch_a: f64,
    /// B's r(left wrist x, right-hand pitch) (raw).
    pub r_left_wrist_x_right_pitch_b: f64,
    /// A's head-nod peak r (raw).
    pub nod_peak_r_a: f64,
    /// B's head-nod peak r (raw).
    pub nod_peak_r_b: f64,
    /// A's jerk (raw).
    pub jerk_a: f64,
    /// B's jerk (raw).
    pub jerk_b: f64,
    /// Jerk ratio (raw).
    pub jerk_ratio: f64,
    /// A's limb-length variation (raw).
    pub limb_cv_a: f64,
    /// B's limb-length variation (raw).
    pub limb_cv_b: f64,
}

impl TableFigures {
    fn from_sets(default: &FigureSet, raw: &FigureSet) -> Self {
        TableFigures {
            mae: default.mae,
            mean_pose_mae: default.mean_pose_mae,
            mae_ratio: default.mae_ratio,
            r: default.r,
            spread_ratio: default.spread_ratio,
            speed_ratio: default.speed_ratio,
            still_wrists_a: default.a.still_wrists,
            still_wrists_b: default.b.still_wrists,
            axis_ratio_a: raw.a.axis_ratio,
            axis_ratio_b: raw.b.axis_ratio,
            axis_ratio_right_a: raw.a.axis_ratio_right,
            axis_ratio_left_a: raw.a.axis_ratio_left,
            axis_ratio_right_b: raw.b.axis_ratio_right,
            axis_ratio_left_b: raw.b.axis_ratio_left,
            r_left_wrist_x_left_pitch_a: raw.a.r_left_wrist_x_left_pitch,
            r_left_wrist_x_left_pitch_b: raw.b.r_left_wrist_x_left_pitch,
            r_left_wrist_x_right_pitch_a: raw.a.r_left_wrist_x_right_pitch,
            r_left_wrist_x_right_pitch_b: raw.b.r_left_wrist_x_right_pitch,
            nod_peak_r_a: raw.a.nod_peak_r,
            nod_peak_r_b: raw.b.nod_peak_r,
            jerk_a: raw.a.jerk,
            jerk_b: raw.b.jerk,
            jerk_ratio: raw.jerk_ratio,
            limb_cv_a: raw.a.limb_cv,
            limb_cv_b: raw.b.limb_cv,
        }
    }
}

/// The figures of one performance, or of all of them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PieceFigures {
    /// The performance's name (`overall` for the whole set).
    pub name: String,
    /// Frames (30 fps).
    pub frames: usize,
    /// Issue 10's table.
    pub table: TableFigures,
    /// Every figure on the default output.
    pub default: FigureSet,
    /// Every figure on the raw output.
    pub raw: FigureSet,
}

/// Per-frame pitch centroid of each hand `[left, right]`, carried over frames where the hand
/// holds no key (frames before its first note take its first value; 0 if it never plays).
pub fn hand_pitch_centroids(piece: &Piece) -> [Vec<f64>; 2] {
    let mut out = [Vec::new(), Vec::new()];
    for (h, series) in out.iter_mut().enumerate() {
        let mut raw: Vec<Option<f64>> = piece
            .frames
            .iter()
            .map(|f| {
                let left = f.keys_down.0 & f.left_hand.0;
                let keys = if h == 0 { left } else { f.keys_down.0 & !left };
                let (mut sum, mut count) = (0u32, 0u32);
                for k in 0..128u32 {
                    if keys >> k & 1 == 1 {
                        sum += k;
                        count += 1;
                    }
                }
                (count > 0).then(|| sum as f64 / count as f64)
            })
            .collect();
        let first = raw.iter().flatten().next().copied().unwrap_or(0.0);
        let mut last = first;
        for v in raw.iter_mut() {
            last = v.unwrap_or(last);
            *v = Some(last);
        }
        *series = raw.into_iter().map(|v| v.unwrap_or(first)).collect();
    }
    out
}

/// Frames that hold a downbeat, as an impulse train of `frames` values.
pub fn downbeat_train(piece: &Piece, frames: usize) -> Vec<f64> {
    let mut train = vec![0.0; frames];
    for beat in piece.beats.iter().filter(|b| b.kind == BeatKind::Downbeat) {
        if let Some(v) = usize::try_from(frame_of(beat.time_s))
            .ok()
            .and_then(|f| train.get_mut(f))
        {
            *v = 1.0;
        }
    }
    train
}

/// Pearson r; 0 when either series is constant, NaN with fewer than 2 values.
pub fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    if n < 2 {
        return f64::NAN;
    }
    let (x, y) = (&x[..n], &y[..n]);
    let mx = x.iter().sum::<f64>() / n as f64;
    let my = y.iter().sum::<f64>() / n as f64;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        let (da, db) = (a - mx, b - my);
        sxy += da * db;
        sxx += da * da;
        syy += db * db;
    }
    // Relative to the values' size, so rounding noise of a constant does not count as motion.
    let tiny = |s: f64, m: f64| s <= 1e-20 * n as f64 * (1.0 + m * m);
    if tiny(sxx, mx) || tiny(syy, my) {
        return 0.0;
    }
    sxy / (sxx * syy).sqrt()
}

/// Positions in units (pixels over `unit_px`), one `[f64; 16]` per frame.
fn to_units(poses: &[Pose], unit_px: f64) -> Vec<[f64; POSE_VALUES]> {
    poses
        .iter()
        .map(|p| {
            let mut out = [0.0; POSE_VALUES];
            for (o, v) in out.iter_mut().zip(p.to_interleaved()) {
                *o = v as f64 / unit_px;
            }
            out
        })
        .collect()
}

fn column(poses: &[[f64; POSE_VALUES]], c: usize) -> Vec<f64> {
    poses.iter().map(|p| p[c]).collect()
}

fn std_dev(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    let m = x.iter().sum::<f64>() / x.len() as f64;
    (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
}

fn mean(values: impl IntoIterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for v in values {
        s += v;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Mean of the values that are not NaN (NaN if none is).
fn mean_defined(values: impl IntoIterator<Item = f64>) -> f64 {
    mean(values.into_iter().filter(|v| !v.is_nan()))
}

fn joint_xy(p: &[f64; POSE_VALUES], j: usize) -> [f64; 2] {
    [p[2 * j], p[2 * j + 1]]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// `sqrt(minor / major)` of one wrist's positions per window, averaged (see the module doc).
fn axis_ratio(poses: &[[f64; POSE_VALUES]], j: usize) -> f64 {
    let n = poses.len();
    let windows: Vec<&[[f64; POSE_VALUES]]> = if n < TRAJECTORY_WINDOW_FRAMES {
        vec![poses]
    } else {
        poses.chunks_exact(TRAJECTORY_WINDOW_FRAMES).collect()
    };
    mean_defined(windows.into_iter().map(|w| {
        if w.len() < 2 {
            return f64::NAN;
        }
        let xs: Vec<f64> = w.iter().map(|p| p[2 * j]).collect();
        let ys: Vec<f64> = w.iter().map(|p| p[2 * j + 1]).collect();
        let (mx, my) = (mean(xs.iter().copied()), mean(ys.iter().copied()));
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        for (x, y) in xs.iter().zip(&ys) {
            a += (x - mx) * (x - mx);
            b += (x - mx) * (y - my);
            c += (y - my) * (y - my);
        }
        let k = w.len() as f64;
        let (a, b, c) = (a / k, b / k, c / k);
        let half_trace = (a + c) / 2.0;
        let root = (((a - c) / 2.0).powi(2) + b * b).sqrt();
        let (major, minor) = (half_trace + root, (half_trace - root).max(0.0));
        if major <= 1e-18 {
            return f64::NAN;
        }
        (minor / major).sqrt()
    }))
}

/// Peak |r| of the nose's y velocity against the downbeat train over lags of
/// +-[`NOD_MAX_LAG_FRAMES`]: (|r|, signed r, lag in frames).
fn nod_peak(poses: &[[f64; POSE_VALUES]], downbeats: &[f64]) -> (f64, f64, f64) {
    let n = poses.len();
    if n < 2 || !downbeats.iter().any(|&d| d > 0.0) {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    // velocity[t - 1] = y[t] - y[t - 1], t = 1..n
    let y = 2 * joint::NOSE + 1;
    let velocity: Vec<f64> = poses.windows(2).map(|w| w[1][y] - w[0][y]).collect();
    let mut best = (f64::NAN, f64::NAN, f64::NAN);
    let max_lag = NOD_MAX_LAG_FRAMES as i64;
    for lag in -max_lag..=max_lag {
        // Head velocity at frame t against the downbeat at frame t - lag.
        let (mut v, mut d) = (Vec::new(), Vec::new());
        for t in 1..n as i64 {
            let s = t - lag;
            if s >= 0 && (s as usize) < n {
                v.push(velocity[t as usize - 1]);
                d.push(downbeats[s as usize]);
            }
        }
        let r = pearson(&v, &d);
        if !r.is_nan() && (best.0.is_nan() || r.abs() > best.0) {
            best = (r.abs(), r, lag as f64);
        }
    }
    best
}

/// The figures of one generator's motion on one piece.
pub fn motion_figures(
    poses_px: &[Pose],
    unit_px: f64,
    pitch: &[Vec<f64>; 2],
    downbeats: &[f64],
) -> MotionFigures {
    let p = to_units(poses_px, unit_px);
    let n = p.len();
    let spread = mean((0..POSE_VALUES).map(|c| std_dev(&column(&p, c))));
    let speed =
        mean(p.windows(2).flat_map(|w| {
            (0..JOINT_COUNT).map(move |j| dist(joint_xy(&w[1], j), joint_xy(&w[0], j)))
        }));
    let wrists = [joint::RIGHT_WRIST, joint::LEFT_WRIST];
    let still_wrists = mean(p.windows(2).flat_map(|w| {
        wrists.iter().map(move |&j| {
            let px = dist(joint_xy(&w[1], j), joint_xy(&w[0], j)) * unit_px;
            if px < STILL_WRIST_PX_PER_FRAME {
                1.0
            } else {
                0.0
            }
        })
    }));
    let axis_ratio_right = axis_ratio(&p, joint::RIGHT_WRIST);
    let axis_ratio_left = axis_ratio(&p, joint::LEFT_WRIST);
    let left_x = column(&p, 2 * joint::LEFT_WRIST);
    let (nod_peak_r, nod_signed_r, lag) = nod_peak(&p, downbeats);
    let jerk = if n < 4 {
        f64::NAN
    } else {
        mean(p.windows(4).flat_map(|w| {
            (0..JOINT_COUNT).map(move |j| {
                let d = |c: usize| w[3][c] - 3.0 * w[2][c] + 3.0 * w[1][c] - w[0][c];
                (d(2 * j).powi(2) + d(2 * j + 1).powi(2)).sqrt() * FPS.powi(3)
            })
        }))
    };
    let limb_cv = mean(LIMBS.iter().map(|&(a, b)| {
        let lengths: Vec<f64> = p
            .iter()
            .map(|q| dist(joint_xy(q, a), joint_xy(q, b)))
            .collect();
        let m = mean(lengths.iter().copied());
        if m > 0.0 {
            std_dev(&lengths) / m
        } else {
            f64::NAN
        }
    }));
    MotionFigures {
        spread,
        speed,
        still_wrists,
        axis_ratio_right,
        axis_ratio_left,
        axis_ratio: mean_defined([axis_ratio_right, axis_ratio_left]),
        r_left_wrist_x_left_pitch: pearson(&left_x, &pitch[0]),
        r_left_wrist_x_right_pitch: pearson(&left_x, &pitch[1]),
        nod_peak_r,
        nod_signed_r,
        nod_lag_s: lag / FPS,
        jerk,
        limb_cv,
    }
}

/// A's figures against B's on one piece; both in pixels of their own camera, divided by
/// `unit_px`. `a_px` and `b_px` must have the same length.
pub fn figure_set(
    a_px: &[Pose],
    b_px: &[Pose],
    unit_px: f64,
    pitch: &[Vec<f64>; 2],
    downbeats: &[f64],
) -> FigureSet {
    assert_eq!(
        a_px.len(),
        b_px.len(),
        "one pose per frame from each generator"
    );
    let a = to_units(a_px, unit_px);
    let b = to_units(b_px, unit_px);
    let mae = mean(
        a.iter()
            .zip(&b)
            .flat_map(|(x, y)| x.iter().zip(y).map(|(u, v)| (u - v).abs())),
    );
    let b_mean: Vec<f64> = (0..POSE_VALUES)
        .map(|c| mean(b.iter().map(|p| p[c])))
        .collect();
    let mean_pose_mae = mean(
        b.iter()
            .flat_map(|p| p.iter().zip(&b_mean).map(|(v, m)| (v - m).abs())),
    );
    let r = mean((0..POSE_VALUES).map(|c| pearson(&column(&a, c), &column(&b, c))));
    let fa = motion_figures(a_px, unit_px, pitch, downbeats);
    let fb = motion_figures(b_px, unit_px, pitch, downbeats);
    FigureSet {
        mae,
        mean_pose_mae,
        mae_ratio: mae / mean_pose_mae,
        r,
        spread_ratio: fa.spread / fb.spread,
        speed_ratio: fa.speed / fb.speed,
        jerk_ratio: fa.jerk / fb.jerk,
        a: fa,
        b: fb,
    }
}

/// Frame-weighted mean of the defined values.
fn weighted(items: &[(f64, f64)]) -> f64 {
    let (mut s, mut w) = (0.0, 0.0);
    for &(weight, v) in items {
        if !v.is_nan() {
            s += weight * v;
            w += weight;
        }
    }
    if w > 0.0 {
        s / w
    } else {
        f64::NAN
    }
}

fn overall_motion(items: &[(f64, &MotionFigures)]) -> MotionFigures {
    let wm = |f: fn(&MotionFigures) -> f64| {
        weighted(&items.iter().map(|(w, m)| (*w, f(m))).collect::<Vec<_>>())
    };
    MotionFigures {
        spread: wm(|m| m.spread),
        speed: wm(|m| m.speed),
        still_wrists: wm(|m| m.still_wrists),
        axis_ratio_right: wm(|m| m.axis_ratio_right),
        axis_ratio_left: wm(|m| m.axis_ratio_left),
        axis_ratio: wm(|m| m.axis_ratio),
        r_left_wrist_x_left_pitch: wm(|m| m.r_left_wrist_x_left_pitch),
        r_left_wrist_x_right_pitch: wm(|m| m.r_left_wrist_x_right_pitch),
        nod_peak_r: wm(|m| m.nod_peak_r),
        nod_signed_r: wm(|m| m.nod_signed_r),
        nod_lag_s: wm(|m| m.nod_lag_s),
        jerk: wm(|m| m.jerk),
        limb_cv: wm(|m| m.limb_cv),
    }
}

fn overall_set(items: &[(f64, &FigureSet)]) -> FigureSet {
    let wm = |f: fn(&FigureSet) -> f64| {
        weighted(&items.iter().map(|(w, s)| (*w, f(s))).collect::<Vec<_>>())
    };
    let a = overall_motion(&items.iter().map(|(w, s)| (*w, &s.a)).collect::<Vec<_>>());
    let b = overall_motion(&items.iter().map(|(w, s)| (*w, &s.b)).collect::<Vec<_>>());
    let mae = wm(|s| s.mae);
    let mean_pose_mae = wm(|s| s.mean_pose_mae);
    FigureSet {
        mae,
        mean_pose_mae,
        mae_ratio: mae / mean_pose_mae,
        r: wm(|s| s.r),
        spread_ratio: a.spread / b.spread,
        speed_ratio: a.speed / b.speed,
        jerk_ratio: a.jerk / b.jerk,
        a,
        b,
    }
}

/// The figures of one performance from both generators' motion.
pub fn piece_figures(
    name: &str,
    piece: &Piece,
    a: &GeneratedMotion,
    b: &GeneratedMotion,
) -> PieceFigures {
    let n = piece.frames.len();
    let unit_px = b.image_plane.scale_px as f64;
    let pitch = hand_pitch_centroids(piece);
    let downbeats = downbeat_train(piece, n);
    let default = figure_set(&a.default_px, &b.default_px, unit_px, &pitch, &downbeats);
    let raw = figure_set(&a.raw_px, &b.raw_px, unit_px, &pitch, &downbeats);
    PieceFigures {
        name: name.to_owned(),
        frames: n,
        table: TableFigures::from_sets(&default, &raw),
        default,
        raw,
    }
}

/// The frame-weighted overall figures of several performances.
pub fn overall_figures(pieces: &[PieceFigures]) -> PieceFigures {
    let default = overall_set(
        &pieces
            .iter()
            .map(|p| (p.frames as f64, &p.default))
            .collect::<Vec<_>>(),
    );
    let raw = overall_set(
        &pieces
            .iter()
            .map(|p| (p.frames as f64, &p.raw))
            .collect::<Vec<_>>(),
    );
    PieceFigures {
        name: "overall".into(),
        frames: pieces.iter().map(|p| p.frames).sum(),
        table: TableFigures::from_sets(&default, &raw),
        default,
        raw,
    }
}

// ---------------------------------------------------------------------------------------------
// The run

/// How to compare.
#[derive(Clone, Debug, Default)]
pub struct CompareOptions {
    /// How to read the MIDI files (beats from `_annotations.txt` beside each when present).
    pub piece: PieceOptions,
    /// Save A's motion here (as [`save_motion`] writes it).
    pub save_a: Option<PathBuf>,
    /// Save B's motion here, so the next run can read it with `motion:DIR`.
    pub save_b: Option<PathBuf>,
    /// The performance the chart shows (default: the first).
    pub chart_piece: Option<String>,
    /// First second of the chart's excerpt (default: 5 s before the performance's middle).
    pub chart_start_s: Option<f64>,
}

/// Progress of a comparison.
#[derive(Clone, Debug)]
pub enum CompareEvent<'a> {
    /// A performance's figures are done.
    PieceDone {
        /// Its position, from 0.
        index: usize,
        /// Performances in all.
        count: usize,
        /// Its figures.
        figures: &'a PieceFigures,
        /// Seconds it took.
        wall_s: f64,
    },
}

/// A 10 s excerpt of both generators' default output, for the trail chart.
#[derive(Clone, Debug, PartialEq)]
pub struct ChartExcerpt {
    /// The performance.
    pub name: String,
    /// First second of the excerpt.
    pub start_s: f64,
    /// A's poses in units.
    pub a: Vec<Pose>,
    /// B's poses in units.
    pub b: Vec<Pose>,
}

/// Generator descriptions in the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GeneratorInfo {
    /// The spec.
    pub spec: String,
    /// Its camera, when one camera serves every piece (not for motion folders).
    pub image_plane: Option<ImagePlane>,
}

/// The constants of the definitions, written into the report.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Definitions {
    /// Still-wrist threshold, pixels per frame.
    pub still_wrist_px_per_frame: f64,
    /// Trajectory window, s.
    pub trajectory_window_s: f64,
    /// Largest head-nod lag either way, s.
    pub nod_max_lag_s: f64,
    /// Half width of the default output's moving average, frames.
    pub smooth_half_width_frames: usize,
    /// Frames per second.
    pub fps: f64,
}

impl Default for Definitions {
    fn default() -> Self {
        Definitions {
            still_wrist_px_per_frame: STILL_WRIST_PX_PER_FRAME,
            trajectory_window_s: TRAJECTORY_WINDOW_FRAMES as f64 / FPS,
            nod_max_lag_s: NOD_MAX_LAG_FRAMES as f64 / FPS,
            smooth_half_width_frames: DEFAULT_HALF_WIDTH,
            fps: FPS,
        }
    }
}

/// Everything a comparison found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CompareReport {
    /// [`REPORT_VERSION`].
    pub version: u32,
    /// What the positions are divided by: the reference's `scale_px` (of the first piece).
    pub unit_px: f64,
    /// What the units are, in words.
    pub units: String,
    /// Generator A.
    pub a: GeneratorInfo,
    /// Generator B, the reference.
    pub b: GeneratorInfo,
    /// The constants of the definitions.
    pub definitions: Definitions,
    /// All performances together, frame-weighted.
    pub overall: PieceFigures,
    /// Per performance.
    pub pieces: Vec<PieceFigures>,
    /// The chart's excerpt.
    #[serde(skip)]
    pub chart: Option<ChartExcerpt>,
}

/// Runs both generators on every performance and measures A against B.
pub fn run_compare(
    a: &Generator,
    b: &Generator,
    performances: &[PerformanceFile],
    options: &CompareOptions,
    progress: &mut dyn FnMut(CompareEvent),
) -> Result<CompareReport, CompareError> {
    if let Some(name) = &options.chart_piece {
        if !performances.iter().any(|p| &p.name == name) {
            return Err(CompareError::NoChartPiece(name.clone()));
        }
    }
    let mut pieces = Vec::with_capacity(performances.len());
    let mut chart = None;
    let mut unit_px = None;
    for (index, perf) in performances.iter().enumerate() {
        let started = std::time::Instant::now();
        let piece = load_piece(&perf.midi, &options.piece)?;
        let ma = a.run(&perf.name, &piece)?;
        let mb = b.run(&perf.name, &piece)?;
        if let Some(dir) = &options.save_a {
            save_motion(dir, &perf.name, &piece, &ma)?;
        }
        if let Some(dir) = &options.save_b {
            save_motion(dir, &perf.name, &piece, &mb)?;
        }
        let unit = mb.image_plane.scale_px as f64;
        unit_px.get_or_insert(unit);
        let wanted = match &options.chart_piece {
            Some(name) => &perf.name == name,
            None => index == 0,
        };
        if wanted {
            chart = Some(excerpt(&perf.name, &ma, &mb, unit, options.chart_start_s));
        }
        let figures = piece_figures(&perf.name, &piece, &ma, &mb);
        progress(CompareEvent::PieceDone {
            index,
            count: performances.len(),
            figures: &figures,
            wall_s: started.elapsed().as_secs_f64(),
        });
        pieces.push(figures);
    }
    let unit_px = unit_px.unwrap_or(ImagePlane::default().scale_px as f64);
    Ok(CompareReport {
        version: REPORT_VERSION,
        unit_px,
        units: format!(
            "pixels of each generator's own image plane divided by the reference's scale_px ({unit_px})"
        ),
        a: GeneratorInfo {
            spec: a.label(),
            image_plane: a.image_plane(),
        },
        b: GeneratorInfo {
            spec: b.label(),
            image_plane: b.image_plane(),
        },
        definitions: Definitions::default(),
        overall: overall_figures(&pieces),
        pieces,
        chart,
    })
}

fn excerpt(
    name: &str,
    a: &GeneratedMotion,
    b: &GeneratedMotion,
    unit_px: f64,
    start_s: Option<f64>,
) -> ChartExcerpt {
    let n = a.default_px.len();
    let start = match start_s {
        Some(s) => ((s.max(0.0) * FPS) as usize).min(n.saturating_sub(1)),
        None => (n / 2).saturating_sub(CHART_EXCERPT_FRAMES / 2),
    };
    let end = (start + CHART_EXCERPT_FRAMES).min(n);
    let units = |poses: &[Pose]| -> Vec<Pose> {
        poses[start..end]
            .iter()
            .map(|p| {
                let mut q = *p;
                for xy in q.joints.iter_mut() {
                    xy[0] /= unit_px as f32;
                    xy[1] /= unit_px as f32;
                }
                q
            })
            .collect()
    };
    ChartExcerpt {
        name: name.to_owned(),
        start_s: start as f64 / FPS,
        a: units(&a.default_px),
        b: units(&b.default_px),
    }
}

// ---------------------------------------------------------------------------------------------
// Output

fn f2(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{v:.2}")
    }
}

fn f3(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{v:.3}")
    }
}

fn pct(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{:.1} %", 100.0 * v)
    }
}

fn signed(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{v:+.2}")
    }
}

impl CompareReport {
    /// The summary table (issue 10's rows) and the per-performance table, as markdown.
    pub fn markdown(&self) -> String {
        let t = &self.overall.table;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "A = `{}` against B = `{}` on {} performances ({} frames, {:.1} min); positions in pixels of each generator's image plane / {:.4} (B's scale). Rows 1-6 on the default (smoothed) output, the rest on raw output.\n",
            self.a.spec,
            self.b.spec,
            self.pieces.len(),
            self.overall.frames,
            self.overall.frames as f64 / 1800.0,
            self.unit_px
        );
        let _ = writeln!(s, "| figure | A | B |\n|---|---|---|");
        let rows: [(&str, String, String); 14] = [
            ("MAE per coordinate against B", f3(t.mae), "-".into()),
            (
                "the same for B's own mean pose (a statue)",
                f3(t.mean_pose_mae),
                "-".into(),
            ),
            ("MAE ratio (A / statue)", f2(t.mae_ratio), "-".into()),
            ("mean Pearson r per coordinate with B", f2(t.r), "1".into()),
            (
                "spread (std per coordinate), ratio to B",
                f2(t.spread_ratio),
                "1".into(),
            ),
            ("mean joint speed, ratio", f2(t.speed_ratio), "1".into()),
            (
                "wrists still (< 0.17 px a frame)",
                pct(t.still_wrists_a),
                pct(t.still_wrists_b),
            ),
            (
                "wrist trajectory minor/major axis (right / left)",
                format!("{} / {}", f2(t.axis_ratio_right_a), f2(t.axis_ratio_left_a)),
                format!("{} / {}", f2(t.axis_ratio_right_b), f2(t.axis_ratio_left_b)),
            ),
            (
                "wrist trajectory minor/major axis (mean)",
                f2(t.axis_ratio_a),
                f2(t.axis_ratio_b),
            ),
            (
                "r(left wrist x, left-hand pitch)",
                signed(t.r_left_wrist_x_left_pitch_a),
                signed(t.r_left_wrist_x_left_pitch_b),
            ),
            (
                "r(left wrist x, right-hand pitch)",
                signed(t.r_left_wrist_x_right_pitch_a),
                signed(t.r_left_wrist_x_right_pitch_b),
            ),
            (
                "head nod against downbeats, peak r",
                f2(t.nod_peak_r_a),
                f2(t.nod_peak_r_b),
            ),
            (
                "jerk (units/s^3), A / B ratio in brackets",
                format!("{:.0} ({})", t.jerk_a, f2(t.jerk_ratio)),
                format!("{:.0}", t.jerk_b),
            ),
            (
                "limb-length variation (CV)",
                f3(t.limb_cv_a),
                f3(t.limb_cv_b),
            ),
        ];
        for (name, a, b) in rows {
            let _ = writeln!(s, "| {name} | {a} | {b} |");
        }
        let _ = writeln!(
            s,
            "\n| performance | frames | MAE | statue MAE | ratio | r | spread | speed | still A / B | axis A / B | r(lwx, LH) A / B | r(lwx, RH) A / B | nod A / B |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for p in self.pieces.iter().chain(std::iter::once(&self.overall)) {
            let t = &p.table;
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} / {} | {} / {} | {} / {} | {} / {} | {} / {} |",
                p.name,
                p.frames,
                f3(t.mae),
                f3(t.mean_pose_mae),
                f2(t.mae_ratio),
                f2(t.r),
                f2(t.spread_ratio),
                f2(t.speed_ratio),
                pct(t.still_wrists_a),
                pct(t.still_wrists_b),
                f2(t.axis_ratio_a),
                f2(t.axis_ratio_b),
                signed(t.r_left_wrist_x_left_pitch_a),
                signed(t.r_left_wrist_x_left_pitch_b),
                signed(t.r_left_wrist_x_right_pitch_a),
                signed(t.r_left_wrist_x_right_pitch_b),
                f2(t.nod_peak_r_a),
                f2(t.nod_peak_r_b),
            );
        }
        s
    }

    /// The report as JSON (NaN figures as `null`): stable keys, every figure per performance
    /// and overall.
    pub fn json(&self) -> Result<String, CompareError> {
        serde_json::to_string_pretty(self).map_err(|e| CompareError::Json(e.to_string()))
    }

    /// Writes [`CompareReport::markdown`] atomically.
    pub fn write_markdown(&self, path: &Path) -> Result<(), CompareError> {
        let text = self.markdown();
        crate::io::atomic::write_atomically(path, |w| w.write_all(text.as_bytes()))
            .map_err(MotionError::from)?;
        Ok(())
    }

    /// Writes [`CompareReport::json`] atomically.
    pub fn write_json(&self, path: &Path) -> Result<(), CompareError> {
        let text = self.json()?;
        crate::io::atomic::write_atomically(path, |w| w.write_all(text.as_bytes()))
            .map_err(MotionError::from)?;
        Ok(())
    }

    /// Draws the joint trails of A and B side by side over the excerpt (PNG), on the same
    /// axes, as in the paper's figures.
    #[cfg(feature = "cli")]
    pub fn write_chart(&self, path: &Path) -> Result<(), CompareError> {
        let chart_error = |reason: String| CompareError::Chart {
            path: path.to_owned(),
            reason,
        };
        let excerpt = self
            .chart
            .as_ref()
            .ok_or_else(|| chart_error("no performance was compared".into()))?;
        let (w, h) = (1200u32, 560u32);
        let mut buf = vec![0u8; (w * h * 3) as usize];
        draw_trails(excerpt, [&self.a.spec, &self.b.spec], &mut buf, (w, h))
            .map_err(chart_error)?;
        let img = image::RgbImage::from_raw(w, h, buf).expect("buffer matches the size");
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| chart_error(e.to_string()))?;
        crate::io::atomic::write_atomically(path, |out| out.write_all(&png))
            .map_err(MotionError::from)?;
        Ok(())
    }
}

#[cfg(feature = "cli")]
fn draw_trails(
    excerpt: &ChartExcerpt,
    labels: [&str; 2],
    buf: &mut [u8],
    size: (u32, u32),
) -> Result<(), String> {
    use plotters::prelude::*;
    let err = |e: &dyn std::fmt::Display| e.to_string();
    let _ = plotters::style::register_font(
        "sans-serif",
        FontStyle::Normal,
        epaint_default_fonts::UBUNTU_LIGHT,
    );
    let colors = [
        RGBColor(200, 30, 30),
        RGBColor(120, 60, 20),
        RGBColor(30, 90, 200),
        RGBColor(40, 160, 200),
        RGBColor(20, 150, 60),
        RGBColor(160, 40, 160),
        RGBColor(230, 130, 20),
        RGBColor(120, 120, 20),
    ];
    // Same axes for both panels: the range of every joint of both, with a margin.
    let all = excerpt.a.iter().chain(&excerpt.b).flat_map(|p| p.joints);
    let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for [x, y] in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        return Err("the excerpt is empty".into());
    }
    let pad = 0.08 * (x1 - x0).max(y1 - y0).max(1e-3);
    let (x0, x1, y0, y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    let root = BitMapBackend::with_buffer(buf, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(
            &format!(
                "joint trails, {} from {:.0} s, 10 s (units: px / reference scale; y down)",
                excerpt.name, excerpt.start_s
            ),
            ("sans-serif", 18),
        )
        .map_err(|e| err(&e))?;
    let panels = root.split_evenly((1, 2));
    for (panel, (poses, label)) in panels
        .iter()
        .zip([(&excerpt.a, labels[0]), (&excerpt.b, labels[1])])
    {
        let mut chart = ChartBuilder::on(panel)
            .caption(label, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(44)
            // y runs down, as on the image.
            .build_cartesian_2d(x0..x1, y1..y0)
            .map_err(|e| err(&e))?;
        chart.configure_mesh().draw().map_err(|e| err(&e))?;
        if let Some(first) = poses.first() {
            // The first pose of the excerpt as a grey skeleton, for orientation.
            for &(a, b) in &LIMBS {
                chart
                    .draw_series(LineSeries::new(
                        [a, b].map(|j| (first.joints[j][0], first.joints[j][1])),
                        RGBColor(190, 190, 190).stroke_width(2),
                    ))
                    .map_err(|e| err(&e))?;
            }
        }
        for (j, color) in colors.iter().enumerate() {
            chart
                .draw_series(LineSeries::new(
                    poses.iter().map(|p| (p.joints[j][0], p.joints[j][1])),
                    color,
                ))
                .map_err(|e| err(&e))?
                .label(crate::skeleton::JOINT_NAMES[j])
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], *color));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 11))
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::metric::Beat;
    use crate::input::midi::{Note, Performance, TempoMap};
    use crate::input::piece::BeatSource;

    const UNIT: f64 = 85.5141;

    /// A moving pose in pixels: every coordinate a sine of its own period and phase.
    fn moving(n: usize) -> Vec<Pose> {
        (0..n)
            .map(|t| {
                let mut v = [0.0f32; POSE_VALUES];
                for (c, x) in v.iter_mut().enumerate() {
                    let w = 0.05 + 0.01 * c as f64;
                    *x = (300.0 + 10.0 * c as f64 + 20.0 * (w * t as f64 + c as f64).sin()) as f32;
                }
                Pose::from_interleaved(&v)
            })
            .collect()
    }

    fn no_pitch(n: usize) -> [Vec<f64>; 2] {
        [vec![48.0; n], vec![72.0; n]]
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn identical_inputs_have_r_1_mae_0_and_ratios_1() {
        let p = moving(600);
        let f = figure_set(&p, &p, UNIT, &no_pitch(600), &vec![0.0; 600]);
        assert_eq!(f.mae, 0.0);
        assert!(close(f.r, 1.0, 1e-9), "r {}", f.r);
        assert!(close(f.spread_ratio, 1.0, 1e-12));
        assert!(close(f.speed_ratio, 1.0, 1e-12));
        assert!(close(f.jerk_ratio, 1.0, 1e-12));
        assert!(f.mean_pose_mae > 0.0);
        assert_eq!(f.mae_ratio, 0.0);
        // Debug text, so that the figures undefined on both sides (NaN) compare equal too.
        assert_eq!(format!("{:?}", f.a), format!("{:?}", f.b));
    }

    #[test]
    fn a_scaled_copy_has_the_spread_and_speed_ratio_of_its_scale() {
        let b = moving(900);
        let scale = 0.6f32;
        let a: Vec<Pose> = b
            .iter()
            .map(|p| {
                let mut q = *p;
                for xy in q.joints.iter_mut() {
                    xy[0] = 100.0 + scale * xy[0];
                    xy[1] = -50.0 + scale * xy[1];
                }
                q
            })
            .collect();
        let f = figure_set(&a, &b, UNIT, &no_pitch(900), &vec![0.0; 900]);
        assert!(close(f.spread_ratio, 0.6, 1e-5), "{}", f.spread_ratio);
        assert!(close(f.speed_ratio, 0.6, 1e-4), "{}", f.speed_ratio);
        assert!(close(f.r, 1.0, 1e-6), "r {}", f.r);
        // Limb lengths scale too, so their variation (a ratio) does not change.
        assert!(close(f.a.limb_cv, f.b.limb_cv, 1e-5));
        assert!(close(f.a.axis_ratio, f.b.axis_ratio, 1e-4));
    }

    #[test]
    fn a_constant_pose_has_speed_0_and_still_wrists_everywhere() {
        let n = 400;
        let still = vec![moving(1)[0]; n];
        let f = motion_figures(&still, UNIT, &no_pitch(n), &vec![0.0; n]);
        assert_eq!(f.speed, 0.0);
        assert_eq!(f.still_wrists, 1.0);
        // The mean of equal values is exact only up to rounding.
        assert!(f.spread.abs() < 1e-9, "spread {}", f.spread);
        assert!(f.jerk.abs() < 1e-9, "jerk {}", f.jerk);
        assert!(f.limb_cv.abs() < 1e-9, "limb cv {}", f.limb_cv);
        assert!(f.axis_ratio.is_nan(), "no axes without motion");
        // Against a moving reference: r 0, and the MAE of B's own mean pose is the statue's.
        let b = moving(n);
        let mut mean = [0.0f64; POSE_VALUES];
        for p in &b {
            for (m, v) in mean.iter_mut().zip(p.to_interleaved()) {
                *m += v as f64 / n as f64;
            }
        }
        let statue = vec![Pose::from_interleaved(&mean.map(|v| v as f32)); n];
        let g = figure_set(&statue, &b, UNIT, &no_pitch(n), &vec![0.0; n]);
        assert_eq!(g.r, 0.0);
        assert!(close(g.mae, g.mean_pose_mae, 1e-6));
        assert!(close(g.mae_ratio, 1.0, 1e-5));
    }

    #[test]
    fn still_wrists_use_the_pixel_threshold() {
        let n = 101;
        // Wrists move 0.1 px a frame (still), everything else 1 px.
        let poses: Vec<Pose> = (0..n)
            .map(|t| {
                let mut p = Pose::default();
                for (j, xy) in p.joints.iter_mut().enumerate() {
                    let step = if j == joint::LEFT_WRIST || j == joint::RIGHT_WRIST {
                        0.1
                    } else {
                        1.0
                    };
                    *xy = [100.0 + step * t as f32, 200.0];
                }
                p
            })
            .collect();
        let f = motion_figures(&poses, UNIT, &no_pitch(n), &vec![0.0; n]);
        assert_eq!(f.still_wrists, 1.0);
        let faster: Vec<Pose> = poses
            .iter()
            .map(|p| {
                let mut q = *p;
                for xy in q.joints.iter_mut() {
                    xy[0] *= 2.0;
                }
                q
            })
            .collect();
        // 0.2 px a frame is above 0.17.
        let g = motion_figures(&faster, UNIT, &no_pitch(n), &vec![0.0; n]);
        assert_eq!(g.still_wrists, 0.0);
        // Speed: 6 joints at 1 px, 2 at 0.1 px, per frame.
        assert!(
            close(f.speed * UNIT, (6.0 + 0.2) / 8.0, 1e-6),
            "{}",
            f.speed
        );
    }

    fn with_wrists(n: usize, at: impl Fn(usize) -> [f32; 2]) -> Vec<Pose> {
        (0..n)
            .map(|t| {
                let mut p = moving(1)[0];
                p.joints[joint::LEFT_WRIST] = at(t);
                p.joints[joint::RIGHT_WRIST] = at(t);
                p
            })
            .collect()
    }

    #[test]
    fn trajectory_axes_of_a_line_a_circle_and_an_ellipse() {
        let n = 900;
        let angle = |t: usize| t as f32 * 2.0 * std::f32::consts::PI / 100.0;
        let line = with_wrists(n, |t| [200.0 + 30.0 * angle(t).sin(), 300.0]);
        let circle = with_wrists(n, |t| {
            [200.0 + 30.0 * angle(t).cos(), 300.0 + 30.0 * angle(t).sin()]
        });
        // Axes 40 and 20, turned 30 degrees.
        let ellipse = with_wrists(n, |t| {
            let (u, v) = (40.0 * angle(t).cos(), 20.0 * angle(t).sin());
            let (c, s) = (0.5f32.sqrt() * 1.2247449, 0.5);
            [200.0 + c * u - s * v, 300.0 + s * u + c * v]
        });
        let f = |p: &[Pose]| motion_figures(p, UNIT, &no_pitch(n), &vec![0.0; n]);
        assert!(f(&line).axis_ratio < 1e-3);
        assert!(close(f(&circle).axis_ratio, 1.0, 1e-3));
        let e = f(&ellipse);
        assert!(close(e.axis_ratio_left, 0.5, 1e-3), "{}", e.axis_ratio_left);
        assert!(close(e.axis_ratio_right, 0.5, 1e-3));
    }

    #[test]
    fn head_nods_on_downbeats_peak_at_their_lag() {
        let n = 1200;
        let mut downbeats = vec![0.0; n];
        for f in (40..n).step_by(60) {
            downbeats[f] = 1.0;
        }
        // The nose drops 3 px in one frame, 4 frames after each downbeat.
        let poses: Vec<Pose> = (0..n)
            .map(|t| {
                let mut p = moving(1)[0];
                let drops = (0..=t)
                    .filter(|&s| s >= 4 && downbeats[s - 4] > 0.0)
                    .count();
                p.joints[joint::NOSE][1] = 200.0 + 3.0 * drops as f32;
                p
            })
            .collect();
        let f = motion_figures(&poses, UNIT, &no_pitch(n), &downbeats);
        assert!(close(f.nod_peak_r, 1.0, 1e-9), "{}", f.nod_peak_r);
        assert!(close(f.nod_signed_r, 1.0, 1e-9));
        assert!(close(f.nod_lag_s, 4.0 / 30.0, 1e-12), "{}", f.nod_lag_s);
        // No downbeats: undefined.
        assert!(motion_figures(&poses, UNIT, &no_pitch(n), &vec![0.0; n])
            .nod_peak_r
            .is_nan());
    }

    #[test]
    fn jerk_of_a_cubic_and_limb_variation_of_a_stretching_arm() {
        let n = 50;
        let poses: Vec<Pose> = (0..n)
            .map(|t| {
                let mut p = Pose::default();
                for (j, xy) in p.joints.iter_mut().enumerate() {
                    *xy = [(t as f32).powi(3) * 0.01, j as f32 * 10.0];
                }
                p
            })
            .collect();
        let f = motion_figures(&poses, 1.0, &no_pitch(n), &vec![0.0; n]);
        // Third difference of 0.01 t^3 is 0.06 a frame^3; the poses are f32, and third
        // differences of values up to 1,200 px keep about 1e-4 of relative precision.
        assert!(close(f.jerk, 0.06 * 27_000.0, 0.5), "{}", f.jerk);
        // The neck-nose limb alternates 10 and 30 px long (CV 0.5), the others stay 10 px.
        let poses: Vec<Pose> = (0..n)
            .map(|t| {
                let mut p = Pose::default();
                for (j, xy) in p.joints.iter_mut().enumerate() {
                    *xy = [0.0, j as f32 * 10.0];
                }
                p.joints[joint::NOSE] = [0.0, if t % 2 == 0 { 0.0 } else { -20.0 }];
                p
            })
            .collect();
        let f = motion_figures(&poses, 1.0, &no_pitch(n), &vec![0.0; n]);
        // Limbs: neck-nose CV 0.5; neck-shoulder (10 px), shoulder-elbow, ... all constant.
        assert!(close(f.limb_cv, 0.5 / 7.0, 1e-6), "{}", f.limb_cv);
    }

    fn note(onset_s: f64, offset_s: f64, pitch: u8) -> Note {
        Note {
            onset_s,
            offset_s,
            pitch,
            velocity: 80,
            channel: 0,
            track: 0,
        }
    }

    fn piece(notes: Vec<Note>, frames_s: f64, beats: Vec<Beat>) -> Piece {
        let performance = Performance {
            notes,
            sustain: Vec::new(),
            tempo_map: TempoMap::constant_bpm(120.0),
            time_signatures: Vec::new(),
            end_s: frames_s,
            track_count: 1,
        };
        let mut p = Piece::new(PathBuf::from("x.mid"), performance, beats, BeatSource::None);
        p.frames.resize(
            (frames_s * FPS) as usize,
            crate::input::frames::FrameInput::default(),
        );
        p
    }

    #[test]
    fn hand_pitch_centroids_carry_over_silence() {
        // Left hand C3+E3 then, after a rest, G2; right hand C5 from 1 s.
        let p = piece(
            vec![
                note(0.5, 1.0, 48),
                note(0.5, 1.0, 52),
                note(2.0, 2.5, 43),
                note(1.0, 3.0, 72),
            ],
            4.0,
            Vec::new(),
        );
        let [left, right] = hand_pitch_centroids(&p);
        assert_eq!(left.len(), 120);
        assert_eq!(left[0], 50.0, "before the first note: its value");
        assert_eq!(left[20], 50.0);
        assert_eq!(left[45], 50.0, "carried over the rest");
        assert_eq!(left[65], 43.0);
        assert_eq!(left[119], 43.0);
        assert_eq!(right[0], 72.0);
        assert_eq!(right[119], 72.0);
    }

    #[test]
    fn left_wrist_following_the_left_hand_correlates_with_its_pitch() {
        let n = 300;
        let pitch = [
            (0..n).map(|t| 40.0 + (t / 30) as f64).collect::<Vec<_>>(),
            (0..n).map(|t| 80.0 - (t / 30) as f64).collect(),
        ];
        let poses = with_wrists(n, |t| [100.0 + 5.0 * (t / 30) as f32, 300.0]);
        let f = motion_figures(&poses, UNIT, &pitch, &vec![0.0; n]);
        assert!(close(f.r_left_wrist_x_left_pitch, 1.0, 1e-9));
        assert!(close(f.r_left_wrist_x_right_pitch, -1.0, 1e-9));
    }

    #[test]
    fn downbeat_train_marks_downbeat_frames_only() {
        let beats = vec![
            Beat {
                time_s: 0.5,
                kind: BeatKind::Downbeat,
            },
            Beat {
                time_s: 1.0,
                kind: BeatKind::Beat,
            },
            Beat {
                time_s: 99.0,
                kind: BeatKind::Downbeat,
            },
        ];
        let p = piece(vec![note(0.0, 2.0, 60)], 2.0, beats);
        let d = downbeat_train(&p, 60);
        assert_eq!(d.iter().sum::<f64>(), 1.0);
        assert_eq!(d[15], 1.0);
    }

    #[test]
    fn overall_figures_are_frame_weighted() {
        let p = moving(300);
        let q = moving(900);
        let still = |n| vec![moving(1)[0]; n];
        let piece_a = PieceFigures {
            name: "a".into(),
            frames: 300,
            table: TableFigures::default(),
            default: figure_set(&still(300), &p, UNIT, &no_pitch(300), &vec![0.0; 300]),
            raw: figure_set(&p, &p, UNIT, &no_pitch(300), &vec![0.0; 300]),
        };
        let piece_b = PieceFigures {
            name: "b".into(),
            frames: 900,
            table: TableFigures::default(),
            default: figure_set(&q, &q, UNIT, &no_pitch(900), &vec![0.0; 900]),
            raw: figure_set(&q, &q, UNIT, &no_pitch(900), &vec![0.0; 900]),
        };
        let all = overall_figures(&[piece_a.clone(), piece_b.clone()]);
        assert_eq!(all.frames, 1200);
        let expect_mae = (300.0 * piece_a.default.mae + 900.0 * piece_b.default.mae) / 1200.0;
        assert!(close(all.default.mae, expect_mae, 1e-12));
        // r: 0 on the still piece, 1 on the other.
        assert!(close(all.default.r, 0.75, 1e-9), "{}", all.default.r);
        assert!(close(all.table.r, 0.75, 1e-9));
        let still_share = (300.0 * 1.0 + 900.0 * piece_b.default.a.still_wrists) / 1200.0;
        assert!(close(all.table.still_wrists_a, still_share, 1e-12));
        // Ratios overall are ratios of the overall figures.
        assert!(close(
            all.default.spread_ratio,
            all.default.a.spread / all.default.b.spread,
            1e-12
        ));
    }

    #[test]
    fn generator_specs_parse() {
        let p = |s: &str| s.parse::<GeneratorSpec>();
        assert_eq!(
            p("embedded").unwrap(),
            GeneratorSpec::Model("embedded".into())
        );
        assert_eq!(
            p("chainer:x/model.npz").unwrap(),
            GeneratorSpec::Model("chainer:x/model.npz".into())
        );
        assert_eq!(
            p("procedural").unwrap(),
            GeneratorSpec::Procedural {
                style: "calm".into(),
                seed: 1
            }
        );
        assert_eq!(
            p("procedural:expressive:7").unwrap(),
            GeneratorSpec::Procedural {
                style: "expressive".into(),
                seed: 7
            }
        );
        assert_eq!(
            p("motion:out").unwrap(),
            GeneratorSpec::Motion("out".into())
        );
        for bad in [
            "procedural:wild",
            "procedural:calm:x",
            "procedural:calm:1:2",
            "motion:",
            "",
        ] {
            let e = p(bad).unwrap_err().to_string();
            assert!(e.starts_with(&format!("generator '{bad}'")), "{e}");
        }
        assert_eq!(
            p("procedural:expressive:7").unwrap().to_string(),
            "procedural:expressive:7"
        );
    }

    #[test]
    fn saved_motion_reads_back_as_the_same_figures_and_bad_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let composition = crate::synthesis::compose::compose(3, 12.0);
        let midi = dir.path().join("in/piece.mid");
        std::fs::create_dir_all(midi.parent().unwrap()).unwrap();
        std::fs::write(
            &midi,
            crate::synthesis::compose::to_midi_bytes(&composition),
        )
        .unwrap();
        let perfs = find_performances(&[dir.path().join("in")], None).unwrap();
        assert_eq!(perfs.len(), 1);
        assert_eq!(perfs[0].name, "piece");
        let a = Generator::load(&"procedural:expressive:2".parse().unwrap()).unwrap();
        let b = Generator::load(&"procedural:calm:5".parse().unwrap()).unwrap();
        let saved = dir.path().join("saved");
        let options = CompareOptions {
            save_b: Some(saved.clone()),
            ..Default::default()
        };
        let first = run_compare(&a, &b, &perfs, &options, &mut |_| {}).unwrap();
        assert!(saved.join("piece.json").exists() && saved.join("piece.raw.json").exists());
        let cached = Generator::load(&GeneratorSpec::Motion(saved.clone())).unwrap();
        let second =
            run_compare(&a, &cached, &perfs, &CompareOptions::default(), &mut |_| {}).unwrap();
        assert_eq!(first.overall, second.overall);
        assert!(first.overall.table.r.is_finite() && first.overall.table.r < 1.0);
        // The JSON has the table of each performance.
        let json: serde_json::Value = serde_json::from_str(&first.json().unwrap()).unwrap();
        assert_eq!(json["pieces"][0]["name"], "piece");
        assert!(json["overall"]["table"]["mae"].as_f64().unwrap() > 0.0);
        assert_eq!(json["unit_px"].as_f64().unwrap() as f32, 85.5141);

        // A motion file from another MIDI file: the frame count does not fit.
        let piece = load_piece(&midi, &PieceOptions::default()).unwrap();
        let short = GeneratedMotion {
            default_px: vec![Pose::default(); 10],
            raw_px: vec![Pose::default(); 10],
            image_plane: ImagePlane::default(),
        };
        save_motion(&saved, "piece", &piece, &short).unwrap();
        let e = cached.run("piece", &piece).unwrap_err().to_string();
        assert!(e.contains("10 frames, but its MIDI file has"), "{e}");
        // No file for a performance.
        let e = cached.run("other", &piece).unwrap_err().to_string();
        assert!(e.contains("no motion file other.json"), "{e}");
        // An unreadable file.
        std::fs::write(saved.join("piece.json"), b"not json").unwrap();
        let e = cached.run("piece", &piece).unwrap_err().to_string();
        assert!(e.contains("piece.json"), "{e}");
    }

    #[test]
    fn missing_inputs_and_models_give_clear_errors() {
        let e = find_performances(&[PathBuf::from("/no/such/dir")], None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("/no/such/dir") && e.contains("not found"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let e = find_performances(&[dir.path().to_owned()], None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no performance MIDI files"), "{e}");
        let bad = dir.path().join("bad.pianist");
        std::fs::write(&bad, b"garbage").unwrap();
        let spec = GeneratorSpec::Model(bad.display().to_string());
        let e = Generator::load(&spec).unwrap_err().to_string();
        assert!(
            e.contains("bad.pianist") && e.contains("not a Skeleton Pianist model"),
            "{e}"
        );
        let e = Generator::load(&GeneratorSpec::Motion(dir.path().join("none")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("motion folder not found"), "{e}");
    }
}
