//! Videos like the paper's listening tests: the skeleton over the camera's background, a
//! rolling piano roll with beat lines beneath it, as an animated GIF, PNG frames, or an MP4
//! with the MIDI synthesized to audio (through `ffmpeg`, when it is on the PATH).
//!
//! Drawing is tiny-skia, PNG is `image`, GIF is `gif`; labels use the Ubuntu Light font that
//! `epaint_default_fonts` embeds, rasterized with ab_glyph. A frame is laid out as one panel
//! per motion (two side by side with a comparison), each the size of the first motion's image
//! plane, over a strip the full width of the frame with the piano roll.

use std::ffi::{OsStr, OsString};
use std::fmt;
use std::path::{Path, PathBuf};

use crate::input::piece::Piece;
use crate::io::atomic::AtomicWriteError;
use crate::io::motion::{read_motion_json, MotionClip, MotionError};

mod encode;
mod scene;
mod synth;
mod views3d;

use encode::{find_program, write_gif, write_mp4, write_png_frames, Progress};
use scene::load_background;
pub use scene::Scene;
pub use synth::synthesize;
pub use views3d::{body_views, right_front_camera};

/// Seconds of piano roll shown at once, the current time in the middle.
pub const DEFAULT_ROLL_WINDOW_S: f64 = 5.0;

/// Sample rate of the synthesized audio.
pub const AUDIO_SAMPLE_RATE: u32 = 44_100;

/// NeuQuant sampling factor for the GIF palette (1 best and slowest, 30 fastest).
const GIF_QUANTIZE_SPEED: i32 = 10;

/// The player's right arm (right shoulder, elbow, wrist and the limbs to them).
pub const RIGHT_ARM_RGB: [u8; 3] = [255, 96, 64];
/// The player's left arm.
pub const LEFT_ARM_RGB: [u8; 3] = [64, 200, 255];
/// Head and neck.
pub const TORSO_RGB: [u8; 3] = [255, 224, 72];
/// A panel without a background image.
const PANEL_RGB: [u8; 3] = [44, 46, 54];
/// The piano roll strip.
const STRIP_RGB: [u8; 3] = [18, 18, 24];
/// Rows of black keys in the piano roll.
const BLACK_KEY_ROW_RGB: [u8; 3] = [28, 28, 38];

/// Why a video could not be made. Every message is one line naming the file at fault.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// A motion file could not be read.
    #[error(transparent)]
    Motion(#[from] MotionError),
    /// An output file could not be written atomically.
    #[error(transparent)]
    AtomicWrite(#[from] AtomicWriteError),
    /// The background image could not be read or decoded.
    #[error("{path}: cannot read the background image: {reason}")]
    Background {
        /// The image file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The output path names no format this module writes.
    #[error("{path}: unknown output; expected .gif, .mp4, or a directory for PNG frames")]
    UnknownOutput {
        /// The output path.
        path: PathBuf,
    },
    /// The options leave nothing to draw, or are out of range.
    #[error("{path}: nothing to render: {reason}")]
    Empty {
        /// The output path.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A directory or video file could not be written.
    #[error("{path}: cannot write: {reason}")]
    Write {
        /// The file or directory.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// MP4 output was asked for and ffmpeg is not on the PATH.
    #[error(
        "{path}: MP4 output needs ffmpeg, which is not on the PATH (install it, or write a .gif or a directory of PNG frames)"
    )]
    FfmpegMissing {
        /// The MP4 that was asked for.
        path: PathBuf,
    },
    /// ffmpeg ran and failed.
    #[error("{path}: ffmpeg failed: {reason}")]
    Ffmpeg {
        /// The MP4 that was asked for.
        path: PathBuf,
        /// ffmpeg's last line of error output, or its exit status.
        reason: String,
    },
}

/// What kind of output a path asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputKind {
    /// An animated GIF (`.gif`), looping.
    Gif,
    /// A directory of `frame_000000.png`, ... (an existing directory, a path ending in `/`,
    /// or a path without an extension).
    PngFrames,
    /// An H.264/AAC MP4 with synthesized audio (`.mp4`), through ffmpeg.
    Mp4,
}

impl OutputKind {
    /// The kind an output path names.
    pub fn from_path(path: &Path) -> Result<Self, RenderError> {
        let text = path.as_os_str().to_string_lossy();
        if path.is_dir() || text.ends_with('/') || text.ends_with(std::path::MAIN_SEPARATOR) {
            return Ok(OutputKind::PngFrames);
        }
        match path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
        {
            None => Ok(OutputKind::PngFrames),
            Some(e) if e == "gif" => Ok(OutputKind::Gif),
            Some(e) if e == "mp4" => Ok(OutputKind::Mp4),
            Some(_) => Err(RenderError::UnknownOutput {
                path: path.to_owned(),
            }),
        }
    }
}

impl fmt::Display for OutputKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            OutputKind::Gif => "GIF",
            OutputKind::PngFrames => "PNG frames",
            OutputKind::Mp4 => "MP4",
        })
    }
}

/// How to render.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// Most video frames rendered ([`DEFAULT_MAX_RENDER_FRAMES`]); longer requests are refused
    /// before any frame is drawn.
    pub max_frames: usize,
    /// Output frames per second (motion is interpolated between its own frames).
    pub fps: f64,
    /// First second of the piece to show.
    pub start_s: f64,
    /// Seconds to show; `None` = to the end of the motion.
    pub duration_s: Option<f64>,
    /// A background image for each panel (PNG), scaled to the panel when its size differs.
    pub background: Option<PathBuf>,
    /// Seconds of piano roll shown at once.
    pub roll_window_s: f64,
    /// The ffmpeg program, looked up on the PATH unless it names a path.
    pub ffmpeg: OsString,
    /// Show a progress bar on a terminal.
    pub progress: bool,
    /// Draw each motion's 3-D body (`body_m`, from `pianist generate --body3d`) from the
    /// paper's camera and from the player's right front, side by side, over the keyboard.
    pub view3d: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            fps: 30.0,
            start_s: 0.0,
            duration_s: None,
            background: None,
            roll_window_s: DEFAULT_ROLL_WINDOW_S,
            ffmpeg: OsString::from("ffmpeg"),
            progress: false,
            max_frames: DEFAULT_MAX_RENDER_FRAMES,
            view3d: false,
        }
    }
}

/// Default bound of the frames one render draws: two hours at 30 fps.
pub const DEFAULT_MAX_RENDER_FRAMES: usize = 2 * 3600 * 30;

/// One motion to draw, with the label shown over its panel in side-by-side mode.
#[derive(Clone, Debug)]
pub struct Performer {
    /// Shown at the panel's top left when there is more than one panel.
    pub label: String,
    /// The motion.
    pub clip: MotionClip,
    /// The keyboard's top as four corners in the clip's image pixels, drawn under the
    /// skeleton (the 3-D views have it; 2-D motion has no keyboard in view).
    pub keyboard_px: Option<[[f32; 2]; 4]>,
}

/// What a render wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSummary {
    /// The file or directory written.
    pub out: PathBuf,
    /// What was written.
    pub kind: OutputKind,
    /// Frames written.
    pub frames: usize,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// Seconds shown.
    pub duration_s: f64,
}

impl fmt::Display for RenderSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "wrote {} ({} frames, {}x{}, {:.2} s) to {}",
            self.kind,
            self.frames,
            self.width,
            self.height,
            self.duration_s,
            self.out.display()
        )
    }
}

/// Renders a motion JSON file (and optionally a second one beside it) over `piece`'s notes
/// and beats. Panels are labelled with the file names.
pub fn render_files(
    motion: &Path,
    compare: Option<&Path>,
    piece: &Piece,
    options: &RenderOptions,
    out: &Path,
) -> Result<RenderSummary, RenderError> {
    let mut performers = Vec::new();
    for path in std::iter::once(motion).chain(compare) {
        let label = path.file_stem().map_or_else(
            || path.display().to_string(),
            |s| s.to_string_lossy().into_owned(),
        );
        let clip = read_motion_json(path)?;
        if options.view3d {
            let views = body_views(&label, &clip).ok_or_else(|| RenderError::Empty {
                path: path.to_owned(),
                reason: "no frame has a 3-D body (\"body_m\"); write the motion with \
                         pianist generate --body3d"
                    .into(),
            })?;
            performers.extend(views);
        } else {
            performers.push(Performer {
                label,
                clip,
                keyboard_px: None,
            });
        }
    }
    render(&performers, piece, options, out)
}

/// Renders performers side by side over `piece`'s notes and beats into `out`, whose kind is
/// chosen by [`OutputKind::from_path`].
pub fn render(
    performers: &[Performer],
    piece: &Piece,
    options: &RenderOptions,
    out: &Path,
) -> Result<RenderSummary, RenderError> {
    render_with_path(
        performers,
        piece,
        options,
        out,
        std::env::var_os("PATH").as_deref(),
    )
}

/// [`render`] with the PATH that ffmpeg is looked up on given (tests clear it).
fn render_with_path(
    performers: &[Performer],
    piece: &Piece,
    options: &RenderOptions,
    out: &Path,
    path_var: Option<&OsStr>,
) -> Result<RenderSummary, RenderError> {
    let kind = OutputKind::from_path(out)?;
    let empty = |reason: String| RenderError::Empty {
        path: out.to_owned(),
        reason,
    };
    if performers.is_empty() {
        return Err(empty("no motion given".into()));
    }
    if !(options.fps.is_finite() && options.fps > 0.0 && options.fps <= 240.0) {
        return Err(empty(format!(
            "fps {} is not between 0 and 240",
            options.fps
        )));
    }
    if !(options.roll_window_s.is_finite() && options.roll_window_s > 0.0) {
        return Err(empty(format!(
            "piano roll window {} s is not positive",
            options.roll_window_s
        )));
    }
    let end_s = performers
        .iter()
        .map(|p| clip_end_s(&p.clip))
        .fold(0.0, f64::max);
    if !(options.start_s.is_finite() && options.start_s >= 0.0 && options.start_s < end_s) {
        return Err(empty(format!(
            "start {} s is outside the motion (0 to {end_s:.2} s)",
            options.start_s
        )));
    }
    let duration_s = match options.duration_s {
        Some(d) if !(d.is_finite() && d > 0.0) => {
            return Err(empty(format!("duration {d} s is not positive")))
        }
        Some(d) => d.min(end_s - options.start_s),
        None => end_s - options.start_s,
    };
    let frames_f = ((duration_s * options.fps) + 1e-6).floor().max(1.0);
    if frames_f.is_nan() || frames_f > options.max_frames as f64 {
        return Err(empty(format!(
            "{frames_f} frames ({duration_s:.1} s at {} fps) is more than the maximum of {} \
             (raise it with --max-frames, or give --duration-s)",
            options.fps, options.max_frames
        )));
    }
    let frame_count = frames_f as usize;
    let times: Vec<f64> = (0..frame_count)
        .map(|k| options.start_s + k as f64 / options.fps)
        .collect();

    // A missing ffmpeg is found before anything slow happens.
    let ffmpeg = match kind {
        OutputKind::Mp4 => Some(find_program(&options.ffmpeg, path_var).ok_or_else(|| {
            RenderError::FfmpegMissing {
                path: out.to_owned(),
            }
        })?),
        _ => None,
    };
    let background = options
        .background
        .as_deref()
        .map(load_background)
        .transpose()?;
    let scene = Scene::new(performers, piece, background, options.roll_window_s);
    let (width, height) = (scene.width(), scene.height());
    let progress = Progress::new(options.progress, frame_count);
    match kind {
        OutputKind::Gif => write_gif(&scene, &times, options.fps, out, &progress)?,
        OutputKind::PngFrames => write_png_frames(&scene, &times, out, &progress)?,
        OutputKind::Mp4 => {
            let audio = synthesize(
                &piece.performance.notes,
                &piece.performance.sustain,
                options.start_s,
                duration_s,
                AUDIO_SAMPLE_RATE,
            );
            write_mp4(
                &scene,
                &times,
                options.fps,
                &audio,
                ffmpeg.as_deref().unwrap_or(Path::new("ffmpeg")),
                out,
                &progress,
            )?;
        }
    }
    progress.finish();
    Ok(RenderSummary {
        out: out.to_owned(),
        kind,
        frames: frame_count,
        width,
        height,
        duration_s: frame_count as f64 / options.fps,
    })
}

/// End of a clip in seconds: the end of its last frame.
fn clip_end_s(clip: &MotionClip) -> f64 {
    clip.frames
        .last()
        .map_or(0.0, |f| (f.index + 1) as f64 / clip.fps)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::metric::{beats_constant, Meter};
    use crate::input::midi::{Note, PedalChange, Performance, TempoMap};
    use crate::input::piece::BeatSource;
    use crate::input::time::frame_time_s;
    use crate::io::motion::MotionFrame;
    use crate::skeleton::{joint, CoordFrame, ImagePlane, Pose, JOINT_COUNT};
    use scene::{mix, pose_at};
    use std::fs;
    use synth::{sounding_end_s, write_wav};
    use tiny_skia::Pixmap;

    /// The reference pose of the motion JSON docs, in pixels.
    const POSE_PX: [[f32; 2]; JOINT_COUNT] = [
        [352.1, 181.0],
        [350.2, 240.3],
        [301.7, 245.9],
        [280.4, 310.2],
        [330.0, 352.8],
        [398.6, 236.4],
        [420.9, 305.1],
        [395.3, 350.7],
    ];

    fn piece(seconds: f64) -> Piece {
        let notes: Vec<Note> = (0..(seconds * 4.0) as usize)
            .map(|i| {
                let onset_s = i as f64 * 0.25;
                Note {
                    onset_s,
                    offset_s: onset_s + 0.2,
                    pitch: if i % 2 == 0 { 72 } else { 48 },
                    velocity: 80,
                    channel: 0,
                    track: 0,
                }
            })
            .collect();
        let performance = Performance {
            notes,
            sustain: Vec::new(),
            tempo_map: TempoMap::constant_bpm(120.0),
            time_signatures: Vec::new(),
            end_s: seconds,
            track_count: 1,
        };
        let meter: Meter = "4/4".parse().unwrap();
        let beats = beats_constant(120.0, meter, 0.0, seconds);
        Piece::new(
            PathBuf::from("test.mid"),
            performance,
            beats,
            BeatSource::Constant { bpm: 120.0, meter },
        )
    }

    /// A clip of `frames` frames swaying a few pixels, in pixels on the default plane.
    fn clip(frames: usize) -> MotionClip {
        let mut clip = MotionClip::new(CoordFrame::Pixels, Some(ImagePlane::default()));
        for i in 0..frames {
            let mut pose = Pose { joints: POSE_PX };
            for xy in pose.joints.iter_mut() {
                xy[0] += (i as f32 * 0.3).sin() * 4.0;
            }
            clip.frames
                .push(MotionFrame::new(i as i64, frame_time_s(i as i64), pose));
        }
        clip
    }

    fn performer(label: &str, frames: usize) -> Performer {
        Performer {
            label: label.into(),
            clip: clip(frames),
            keyboard_px: None,
        }
    }

    fn ten_frames() -> RenderOptions {
        RenderOptions {
            duration_s: Some(10.0 / 30.0),
            ..RenderOptions::default()
        }
    }

    fn pixel(pixmap: &Pixmap, x: f32, y: f32) -> [u8; 3] {
        let p = pixmap.pixel(x as u32, y as u32).unwrap();
        [p.red(), p.green(), p.blue()]
    }

    #[test]
    fn gif_has_the_frames_and_size() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("clip.gif");
        let summary = render(&[performer("gen", 60)], &piece(2.0), &ten_frames(), &out).unwrap();
        assert_eq!(
            (summary.kind, summary.frames, summary.width),
            (OutputKind::Gif, 10, 720)
        );
        assert_eq!(summary.height, 480 + 120);

        let mut options = gif::DecodeOptions::new();
        options.set_color_output(gif::ColorOutput::RGBA);
        let mut decoder = options.read_info(fs::File::open(&out).unwrap()).unwrap();
        assert_eq!((decoder.width(), decoder.height()), (720, 600));
        // Composite the frames as a viewer would (each holds what changed, the rest transparent).
        let mut canvas = vec![0u8; 720 * 600 * 4];
        let mut delays = Vec::new();
        while let Some(frame) = decoder.read_next_frame().unwrap() {
            delays.push(frame.delay);
            let (left, top, fw) = (
                frame.left as usize,
                frame.top as usize,
                frame.width as usize,
            );
            for (i, px) in frame.buffer.chunks_exact(4).enumerate() {
                if px[3] != 0 {
                    let at = ((top + i / fw) * 720 + left + i % fw) * 4;
                    canvas[at..at + 4].copy_from_slice(px);
                }
            }
        }
        assert_eq!(delays.len(), 10);
        let scene = Scene::new(&[performer("gen", 60)], &piece(2.0), None, 5.0);
        let last = one_frame(&scene, 9.0 / 30.0);
        let diff: u64 = last
            .data()
            .iter()
            .zip(&canvas)
            .map(|(&a, &b)| (a as i64 - b as i64).unsigned_abs())
            .sum();
        let mean = diff as f64 / (720.0 * 600.0 * 4.0);
        assert!(
            mean < 3.0,
            "the last composited frame is off by {mean} per channel"
        );
        // 30 fps in hundredths: a third of a second every 10 frames... within one hundredth.
        let total: u32 = delays.iter().map(|&d| d as u32).sum();
        assert!((33..=34).contains(&total), "{delays:?}");
        let names: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["clip.gif"], "no temporary file is left");
    }

    #[test]
    fn png_frames_into_a_directory() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("frames");
        let summary = render(
            &[performer("gen", 60)],
            &piece(2.0),
            &RenderOptions {
                start_s: 1.0,
                ..ten_frames()
            },
            &out,
        )
        .unwrap();
        assert_eq!(summary.kind, OutputKind::PngFrames);
        let mut names: Vec<String> = fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names.len(), 10);
        assert_eq!(
            (names[0].as_str(), names[9].as_str()),
            ("frame_000000.png", "frame_000009.png")
        );
        let image = image::open(out.join("frame_000003.png")).unwrap();
        assert_eq!((image.width(), image.height()), (720, 600));
    }

    #[test]
    fn side_by_side_doubles_the_width() {
        let one = Scene::new(&[performer("a", 10)], &piece(1.0), None, 5.0);
        let two = Scene::new(
            &[performer("generated", 10), performer("reference", 10)],
            &piece(1.0),
            None,
            5.0,
        );
        assert_eq!(two.width(), 2 * one.width());
        assert_eq!(two.height(), one.height());
        let mut frame = two.new_pixmap();
        two.draw(0.0, &mut frame);
        // The second panel has its own skeleton, offset by a panel width.
        let elbow = POSE_PX[joint::RIGHT_ELBOW];
        assert_eq!(pixel(&frame, elbow[0] + 720.0, elbow[1]), RIGHT_ARM_RGB);
        // The label box darkens the panel's top left corner.
        assert_ne!(pixel(&frame, 12.0, 12.0), PANEL_RGB);
        assert_eq!(pixel(&one_frame(&one, 0.0), 12.0, 12.0), PANEL_RGB);
    }

    fn one_frame(scene: &Scene, t: f64) -> Pixmap {
        let mut frame = scene.new_pixmap();
        scene.draw(t, &mut frame);
        frame
    }

    #[test]
    fn joints_are_drawn_in_their_arm_colour() {
        let scene = Scene::new(&[performer("a", 10)], &piece(1.0), None, 5.0);
        let frame = one_frame(&scene, 0.0);
        let at = |j: usize| pixel(&frame, POSE_PX[j][0], POSE_PX[j][1]);
        assert_eq!(at(joint::RIGHT_ELBOW), RIGHT_ARM_RGB);
        assert_eq!(at(joint::LEFT_ELBOW), LEFT_ARM_RGB);
        assert_eq!(at(joint::NOSE), TORSO_RGB);
        assert_eq!(
            pixel(&frame, 600.0, 60.0),
            PANEL_RGB,
            "away from the skeleton"
        );
        // The hands: past the wrists along the forearms, a tint of the arm colour.
        let (w, e) = (POSE_PX[joint::RIGHT_WRIST], POSE_PX[joint::RIGHT_ELBOW]);
        let len = (w[0] - e[0]).hypot(w[1] - e[1]);
        let hand = pixel(
            &frame,
            w[0] + (w[0] - e[0]) / len * 14.0,
            w[1] + (w[1] - e[1]) / len * 14.0,
        );
        assert_eq!(hand, mix(RIGHT_ARM_RGB, [255, 255, 255], 0.55));
        // An invalid joint is not drawn.
        let mut p = performer("a", 10);
        for f in &mut p.clip.frames {
            f.valid[joint::LEFT_ELBOW] = false;
        }
        let frame = one_frame(&Scene::new(&[p], &piece(1.0), None, 5.0), 0.0);
        assert_ne!(
            pixel(
                &frame,
                POSE_PX[joint::LEFT_ELBOW][0],
                POSE_PX[joint::LEFT_ELBOW][1]
            ),
            LEFT_ARM_RGB
        );
    }

    #[test]
    fn normalized_motion_is_mapped_with_the_plane() {
        let mut p = performer("a", 10);
        let plane = ImagePlane::default();
        p.clip.coords = CoordFrame::Normalized;
        for f in &mut p.clip.frames {
            f.pose = plane.to_normalized(&f.pose);
        }
        let frame = one_frame(&Scene::new(&[p], &piece(1.0), None, 5.0), 0.0);
        let e = POSE_PX[joint::RIGHT_ELBOW];
        assert_eq!(pixel(&frame, e[0], e[1]), RIGHT_ARM_RGB);
    }

    #[test]
    fn piano_roll_shows_notes_beats_and_now() {
        let scene = Scene::new(&[performer("a", 90)], &piece(3.0), None, 5.0);
        // At 1.1 s the note of 1.0 s (pitch 72, right hand) is sounding, a third of the way
        // past the middle line it is lit at the now line.
        let frame = one_frame(&scene, 1.1);
        let (lo, hi) = scene.pitch_range;
        assert!(lo <= 48 && hi >= 72 && hi - lo >= 36);
        let row_h = (scene.strip_h as f32 - 6.0) / (hi - lo + 1) as f32;
        let y = 480.0 + 3.0 + (hi - 72) as f32 * row_h + row_h / 2.0;
        let x_of = |t: f64| ((t - (1.1 - 2.5)) / 5.0) as f32 * 720.0;
        assert_eq!(
            pixel(&frame, x_of(1.05), y),
            mix(RIGHT_ARM_RGB, [255, 255, 255], 0.45)
        );
        assert_eq!(
            pixel(&frame, 360.0, y - row_h * 3.0),
            [240, 240, 240],
            "now line"
        );
        // A downbeat at 2.0 s (bar of four beats at 120 bpm) is a light line.
        let down = pixel(&frame, x_of(2.0), 480.0 + 20.0);
        assert_eq!(down, [150, 150, 168]);
    }

    #[test]
    fn mp4_without_ffmpeg_is_one_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("video.mp4");
        let piece = piece(1.0);
        let err = render_with_path(
            &[performer("a", 30)],
            &piece,
            &ten_frames(),
            &out,
            Some(OsStr::new("")),
        )
        .unwrap_err();
        assert!(matches!(err, RenderError::FfmpegMissing { .. }));
        let text = err.to_string();
        assert!(
            text.starts_with(&out.display().to_string()) && text.contains("needs ffmpeg"),
            "{text}"
        );
        assert_eq!(text.lines().count(), 1);
        let options = RenderOptions {
            ffmpeg: "pianist-no-such-ffmpeg".into(),
            ..ten_frames()
        };
        let err = render(&[performer("a", 30)], &piece, &options, &out).unwrap_err();
        assert!(matches!(err, RenderError::FfmpegMissing { .. }), "{err}");
        assert!(!out.exists());
    }

    #[cfg(unix)]
    #[test]
    fn failing_ffmpeg_is_reported_and_leaves_no_file() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let fake = dir.path().join("fake-ffmpeg");
        fs::write(
            &fake,
            "#!/bin/sh\ncat > /dev/null\necho 'Unknown encoder libnothing' >&2\nexit 1\n",
        )
        .unwrap();
        fs::set_permissions(&fake, fs::Permissions::from_mode(0o755)).unwrap();
        let out = dir.path().join("video.mp4");
        let options = RenderOptions {
            ffmpeg: fake.into_os_string(),
            ..ten_frames()
        };
        let err = render(&[performer("a", 30)], &piece(1.0), &options, &out)
            .unwrap_err()
            .to_string();
        assert!(
            err.ends_with("video.mp4: ffmpeg failed: Unknown encoder libnothing"),
            "{err}"
        );
        let names: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["fake-ffmpeg"], "no partial video is left");
    }

    #[test]
    fn mp4_with_ffmpeg_when_present() {
        // Only where ffmpeg is installed; the missing case is tested above.
        if find_program(OsStr::new("ffmpeg"), std::env::var_os("PATH").as_deref()).is_none() {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("video.mp4");
        let summary = render(&[performer("a", 30)], &piece(1.0), &ten_frames(), &out).unwrap();
        assert_eq!(summary.kind, OutputKind::Mp4);
        let bytes = fs::read(&out).unwrap();
        assert_eq!(&bytes[4..8], b"ftyp");
    }

    #[test]
    fn output_kinds_and_option_errors() {
        let k = |p: &str| OutputKind::from_path(Path::new(p));
        assert_eq!(k("a.gif").unwrap(), OutputKind::Gif);
        assert_eq!(k("a.MP4").unwrap(), OutputKind::Mp4);
        assert_eq!(k("frames/").unwrap(), OutputKind::PngFrames);
        assert_eq!(k("frames").unwrap(), OutputKind::PngFrames);
        let err = k("a.avi").unwrap_err().to_string();
        assert!(err.starts_with("a.avi: unknown output"), "{err}");

        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("x.gif");
        let late = RenderOptions {
            start_s: 5.0,
            ..RenderOptions::default()
        };
        let err = render(&[performer("a", 30)], &piece(1.0), &late, &out)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("start 5 s is outside the motion (0 to 1.00 s)"),
            "{err}"
        );
        let bad_bg = RenderOptions {
            background: Some(dir.path().join("none.png")),
            ..ten_frames()
        };
        let err = render(&[performer("a", 30)], &piece(1.0), &bad_bg, &out)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("none.png: cannot read the background image"),
            "{err}"
        );
    }

    #[test]
    fn background_is_scaled_to_the_panel() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bg.png");
        let image = image::RgbaImage::from_pixel(36, 24, image::Rgba([10, 200, 30, 255]));
        image.save(&path).unwrap();
        let scene = Scene::new(
            &[performer("a", 10)],
            &piece(1.0),
            Some(load_background(&path).unwrap()),
            5.0,
        );
        let frame = one_frame(&scene, 0.0);
        assert_eq!(pixel(&frame, 700.0, 20.0), [10, 200, 30]);
        assert_eq!(pixel(&frame, 5.0, 470.0), [10, 200, 30]);
    }

    #[test]
    fn interpolates_between_frames_and_stops_past_the_end() {
        let c = clip(3);
        let (pose, valid) = pose_at(&c, 0.5 / 30.0).unwrap();
        let want = (c.frames[0].pose.joints[0][0] + c.frames[1].pose.joints[0][0]) / 2.0;
        assert!((pose.joints[0][0] - want).abs() < 1e-4 && valid.iter().all(|&v| v));
        assert_eq!(pose_at(&c, 2.5 / 30.0).unwrap().0, c.frames[2].pose);
        assert!(pose_at(&c, 3.2 / 30.0).is_none());
    }

    #[test]
    fn synthesized_audio_follows_the_notes() {
        let note = Note {
            onset_s: 0.5,
            offset_s: 0.7,
            pitch: 69,
            velocity: 100,
            channel: 0,
            track: 0,
        };
        let audio = synthesize(&[note], &[], 0.0, 1.5, 8000);
        assert_eq!(audio.len(), 12_000);
        let rms = |r: std::ops::Range<f64>| {
            let s = &audio[(r.start * 8000.0) as usize..(r.end * 8000.0) as usize];
            (s.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / s.len() as f64).sqrt()
        };
        assert_eq!(rms(0.0..0.49), 0.0, "silent before the onset");
        assert!(rms(0.5..0.7) > 1000.0);
        assert!(rms(1.2..1.5) < rms(0.5..0.7) / 50.0, "damped after key-up");
        // The pedal holds it.
        let pedal = [
            PedalChange {
                time_s: 0.1,
                down: true,
                channel: 0,
            },
            PedalChange {
                time_s: 1.4,
                down: false,
                channel: 0,
            },
        ];
        assert!((sounding_end_s(&note, &pedal) - 1.4).abs() < 1e-12);
        let held = synthesize(&[note], &pedal, 0.0, 1.5, 8000);
        assert!(held[(1.2 * 8000.0) as usize..]
            .iter()
            .any(|&v| v.abs() > 100));

        let mut wav = Vec::new();
        write_wav(&mut wav, &audio, 8000).unwrap();
        assert_eq!(wav.len(), 44 + 2 * audio.len());
        assert_eq!(&wav[..4], b"RIFF");
        assert_eq!(&wav[8..16], b"WAVEfmt ");
    }
}
