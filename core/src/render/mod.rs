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
use std::fs;
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use ab_glyph::{point, Font, FontRef, PxScale, ScaleFont};
use tiny_skia::{
    Color, FillRule, FilterQuality, IntSize, LineCap, Paint, PathBuilder, Pixmap, PixmapPaint,
    Rect, Stroke, Transform,
};

use crate::input::hands::{assign_hands, Hand};
use crate::input::metric::{Beat, BeatKind};
use crate::input::midi::{Note, PedalChange};
use crate::input::piece::Piece;
use crate::io::atomic::{write_atomically, AtomicWriteError};
use crate::io::motion::{read_motion_json, MotionClip, MotionError};
use crate::skeleton::{joint, CoordFrame, ImagePlane, Pose, JOINT_COUNT, LIMBS};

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
    /// An output file could not be written.
    #[error(transparent)]
    Write(#[from] AtomicWriteError),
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
        }
    }
}

/// One motion to draw, with the label shown over its panel in side-by-side mode.
#[derive(Clone, Debug)]
pub struct Performer {
    /// Shown at the panel's top left when there is more than one panel.
    pub label: String,
    /// The motion.
    pub clip: MotionClip,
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
        performers.push(Performer {
            label,
            clip: read_motion_json(path)?,
        });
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
    let frame_count = ((duration_s * options.fps) + 1e-6).floor().max(1.0) as usize;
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

// ---------------------------------------------------------------------------------------------
// The scene

/// One panel: a motion and how its coordinates map to the panel's pixels.
struct Panel {
    label: String,
    clip: MotionClip,
    plane: ImagePlane,
    /// Panel pixels per image-plane pixel, x and y (1 unless the clip's plane differs in size).
    scale: [f32; 2],
}

/// Everything a frame is drawn from; drawing a frame reads it only.
pub struct Scene {
    panels: Vec<Panel>,
    panel_w: u32,
    panel_h: u32,
    strip_h: u32,
    /// The background scaled to the panel, opaque.
    background: Option<Pixmap>,
    notes: Vec<Note>,
    hands: Vec<Hand>,
    beats: Vec<Beat>,
    /// Pitches shown, lowest and highest (inclusive).
    pitch_range: (u8, u8),
    roll_window_s: f64,
    font: Option<FontRef<'static>>,
}

impl Scene {
    /// A scene of the performers side by side over the piece's piano roll. The panel takes
    /// the first performer's image plane (the default plane when it has none).
    pub fn new(
        performers: &[Performer],
        piece: &Piece,
        background: Option<Pixmap>,
        roll_window_s: f64,
    ) -> Self {
        let first_plane = performers
            .first()
            .and_then(|p| p.clip.image_plane)
            .unwrap_or_default();
        let (panel_w, panel_h) = (first_plane.width_px.max(16), first_plane.height_px.max(16));
        let panels = performers
            .iter()
            .map(|p| {
                let plane = p.clip.image_plane.unwrap_or_default();
                let scale = [
                    panel_w as f32 / plane.width_px.max(1) as f32,
                    panel_h as f32 / plane.height_px.max(1) as f32,
                ];
                Panel {
                    label: p.label.clone(),
                    clip: p.clip.clone(),
                    plane,
                    scale,
                }
            })
            .collect();
        let background = background.map(|bg| fit_background(&bg, panel_w, panel_h));
        // A quarter of the panel height, even so that video encoders take the frame.
        let strip_h = ((panel_h / 4).max(48) + 1) & !1;
        let notes = piece.performance.notes.clone();
        let hands = assign_hands(&notes);
        Scene {
            panels,
            panel_w,
            panel_h,
            strip_h,
            background,
            pitch_range: pitch_range(&notes),
            notes,
            hands,
            beats: piece.beats.clone(),
            roll_window_s,
            font: FontRef::try_from_slice(epaint_default_fonts::UBUNTU_LIGHT).ok(),
        }
    }

    /// Frame width in pixels: one panel per motion.
    pub fn width(&self) -> u32 {
        self.panel_w * self.panels.len().max(1) as u32
    }

    /// Frame height in pixels: the panel and the piano roll strip.
    pub fn height(&self) -> u32 {
        self.panel_h + self.strip_h
    }

    /// A new frame-sized pixmap.
    pub fn new_pixmap(&self) -> Pixmap {
        Pixmap::new(self.width(), self.height()).expect("frame size is positive and bounded")
    }

    /// Draws the frame at `time_s` seconds into `frame` (of [`Scene::new_pixmap`]'s size).
    pub fn draw(&self, time_s: f64, frame: &mut Pixmap) {
        frame.fill(rgb(STRIP_RGB));
        let mut panel = Pixmap::new(self.panel_w, self.panel_h).expect("panel size is positive");
        let scale = self.panel_h as f32 / 480.0;
        for (i, p) in self.panels.iter().enumerate() {
            match &self.background {
                Some(bg) => panel.data_mut().copy_from_slice(bg.data()),
                None => panel.fill(rgb(PANEL_RGB)),
            }
            if let Some((pose, valid)) = pose_at(&p.clip, time_s) {
                let mut px = if p.clip.coords == CoordFrame::Normalized {
                    p.plane.to_pixels(&pose)
                } else {
                    pose
                };
                for xy in px.joints.iter_mut() {
                    xy[0] *= p.scale[0];
                    xy[1] *= p.scale[1];
                }
                draw_skeleton(&mut panel, &px, &valid, scale);
            }
            if self.panels.len() > 1 {
                self.draw_label(
                    &mut panel,
                    &p.label,
                    10.0 * scale,
                    8.0 * scale,
                    22.0 * scale,
                );
            }
            let x0 = (i as u32 * self.panel_w) as i32;
            frame.draw_pixmap(
                x0,
                0,
                panel.as_ref(),
                &PixmapPaint::default(),
                Transform::identity(),
                None,
            );
        }
        // Dividers between panels.
        for i in 1..self.panels.len() {
            let x = (i as u32 * self.panel_w) as f32;
            fill_rect(
                frame,
                x - 1.0,
                0.0,
                2.0,
                self.panel_h as f32,
                rgb([0, 0, 0]),
            );
        }
        self.draw_roll(frame, time_s);
    }

    /// The piano roll strip: pitch up, time to the right, now in the middle.
    fn draw_roll(&self, frame: &mut Pixmap, time_s: f64) {
        let (w, y0, h) = (
            self.width() as f32,
            self.panel_h as f32,
            self.strip_h as f32,
        );
        let half = self.roll_window_s / 2.0;
        let (t0, t1) = (time_s - half, time_s + half);
        let x_of = |t: f64| ((t - t0) / self.roll_window_s) as f32 * w;
        let (lo, hi) = self.pitch_range;
        let rows = (hi - lo) as f32 + 1.0;
        let pad = 3.0;
        let row_h = (h - 2.0 * pad) / rows;
        let y_of = |pitch: u8| y0 + pad + (hi - pitch) as f32 * row_h;

        for pitch in lo..=hi {
            if matches!(pitch % 12, 1 | 3 | 6 | 8 | 10) {
                fill_rect(frame, 0.0, y_of(pitch), w, row_h, rgb(BLACK_KEY_ROW_RGB));
            }
        }
        for beat in self
            .beats
            .iter()
            .filter(|b| b.time_s >= t0 && b.time_s <= t1)
        {
            let (width, shade) = match beat.kind {
                BeatKind::Downbeat => (3.0, [150, 150, 168]),
                BeatKind::Beat => (1.0, [78, 78, 92]),
            };
            fill_rect(
                frame,
                x_of(beat.time_s) - width / 2.0,
                y0,
                width,
                h,
                rgb(shade),
            );
        }
        for (note, hand) in self.notes.iter().zip(&self.hands) {
            if note.offset_s < t0 || note.onset_s > t1 || note.pitch < lo || note.pitch > hi {
                continue;
            }
            let base = match hand {
                Hand::Right => RIGHT_ARM_RGB,
                Hand::Left => LEFT_ARM_RGB,
            };
            let sounding = note.onset_s <= time_s && time_s < note.offset_s;
            let colour = if sounding {
                mix(base, [255, 255, 255], 0.45)
            } else {
                base
            };
            let alpha = if sounding {
                1.0
            } else {
                0.35 + 0.65 * note.velocity as f32 / 127.0
            };
            let x = x_of(note.onset_s);
            let width = (x_of(note.offset_s) - x).max(2.0);
            fill_rect(
                frame,
                x,
                y_of(note.pitch),
                width,
                (row_h - 0.5).max(1.0),
                rgba(colour, alpha),
            );
        }
        // Now.
        fill_rect(frame, w / 2.0 - 1.0, y0, 2.0, h, rgb([240, 240, 240]));
        // The boundary between the panels and the strip.
        fill_rect(frame, 0.0, y0, w, 1.0, rgb([0, 0, 0]));
        let size = (h * 0.16).clamp(11.0, 18.0);
        self.draw_label(frame, &format!("{time_s:.1} s"), 6.0, y0 + 4.0, size);
    }

    /// Text on a dark translucent box, its top left at (x, y).
    fn draw_label(&self, pixmap: &mut Pixmap, text: &str, x: f32, y: f32, size_px: f32) {
        let Some(font) = &self.font else { return };
        let scaled = font.as_scaled(PxScale::from(size_px));
        let width: f32 = text
            .chars()
            .map(|c| scaled.h_advance(scaled.glyph_id(c)))
            .sum();
        let margin = size_px * 0.25;
        let box_h = scaled.ascent() - scaled.descent() + 2.0 * margin;
        fill_rect(
            pixmap,
            x,
            y,
            width + 2.0 * margin,
            box_h,
            rgba([0, 0, 0], 0.55),
        );
        let mut caret = point(x + margin, y + margin + scaled.ascent());
        let (pw, ph) = (pixmap.width() as i32, pixmap.height() as i32);
        let data = pixmap.data_mut();
        for c in text.chars() {
            let id = scaled.glyph_id(c);
            let glyph = id.with_scale_and_position(size_px, caret);
            caret.x += scaled.h_advance(id);
            let Some(outlined) = font.outline_glyph(glyph) else {
                continue;
            };
            let bounds = outlined.px_bounds();
            outlined.draw(|gx, gy, coverage| {
                let (px, py) = (
                    bounds.min.x as i32 + gx as i32,
                    bounds.min.y as i32 + gy as i32,
                );
                if px < 0 || py < 0 || px >= pw || py >= ph {
                    return;
                }
                // The frame is opaque, so premultiplied and straight colour agree.
                let at = ((py * pw + px) * 4) as usize;
                let a = coverage.clamp(0.0, 1.0);
                for ch in &mut data[at..at + 3] {
                    *ch = (*ch as f32 * (1.0 - a) + 245.0 * a).round() as u8;
                }
            });
        }
    }
}

/// The pitches the roll shows: the piece's range with a margin, at least three octaves.
fn pitch_range(notes: &[Note]) -> (u8, u8) {
    let (mut lo, mut hi) = notes.iter().fold((127i32, 0i32), |(lo, hi), n| {
        (lo.min(n.pitch as i32), hi.max(n.pitch as i32))
    });
    if lo > hi {
        (lo, hi) = (48, 84);
    }
    lo -= 2;
    hi += 2;
    while hi - lo < 36 {
        lo -= 1;
        hi += 1;
    }
    (lo.clamp(0, 127) as u8, hi.clamp(0, 127) as u8)
}

/// The pose at a time, interpolated between the clip's frames; per joint whether it is known.
/// `None` where the clip has no frame.
fn pose_at(clip: &MotionClip, time_s: f64) -> Option<(Pose, [bool; JOINT_COUNT])> {
    let position = time_s * clip.fps;
    let i0 = position.floor() as i64;
    let frac = (position - i0 as f64) as f32;
    let find = |index: i64| {
        clip.frames
            .binary_search_by_key(&index, |f| f.index)
            .ok()
            .map(|k| &clip.frames[k])
    };
    match (find(i0), find(i0 + 1)) {
        (Some(a), Some(b)) => {
            let mut pose = a.pose;
            let valid = std::array::from_fn(|j| a.valid[j] || b.valid[j]);
            for (j, xy) in pose.joints.iter_mut().enumerate() {
                let (pa, pb) = (a.pose.joints[j], b.pose.joints[j]);
                *xy = match (a.valid[j], b.valid[j]) {
                    (true, true) => [
                        pa[0] + (pb[0] - pa[0]) * frac,
                        pa[1] + (pb[1] - pa[1]) * frac,
                    ],
                    (false, true) => pb,
                    _ => pa,
                };
            }
            Some((pose, valid))
        }
        (Some(a), None) => Some((a.pose, a.valid)),
        (None, Some(b)) if frac >= 0.5 => Some((b.pose, b.valid)),
        _ => None,
    }
}

/// Colour of a joint: head and neck, or the arm it belongs to.
fn joint_rgb(j: usize) -> [u8; 3] {
    match j {
        joint::RIGHT_SHOULDER | joint::RIGHT_ELBOW | joint::RIGHT_WRIST => RIGHT_ARM_RGB,
        joint::LEFT_SHOULDER | joint::LEFT_ELBOW | joint::LEFT_WRIST => LEFT_ARM_RGB,
        _ => TORSO_RGB,
    }
}

/// Limbs as lines, hands as ovals along the forearm at the wrists, joints as circles on top.
/// `scale` multiplies sizes (1 on a 480-pixel-high panel).
fn draw_skeleton(pixmap: &mut Pixmap, pose: &Pose, valid: &[bool; JOINT_COUNT], scale: f32) {
    let ok = |j: usize| valid[j] && pose.joints[j].iter().all(|v| v.is_finite());
    let limb_w = 5.0 * scale;
    for pass in 0..2 {
        for &(a, b) in &LIMBS {
            if !(ok(a) && ok(b)) {
                continue;
            }
            let mut pb = PathBuilder::new();
            pb.move_to(pose.joints[a][0], pose.joints[a][1]);
            pb.line_to(pose.joints[b][0], pose.joints[b][1]);
            let Some(path) = pb.finish() else { continue };
            // A dark outline first keeps the limbs visible on light and dark backgrounds.
            let (colour, width) = if pass == 0 {
                (rgba([0, 0, 0], 0.6), limb_w + 3.0 * scale)
            } else {
                (rgb(joint_rgb(b)), limb_w)
            };
            let stroke = Stroke {
                width,
                line_cap: LineCap::Round,
                ..Stroke::default()
            };
            pixmap.stroke_path(&path, &paint(colour), &stroke, Transform::identity(), None);
        }
    }
    for (wrist, elbow) in [
        (joint::RIGHT_WRIST, joint::RIGHT_ELBOW),
        (joint::LEFT_WRIST, joint::LEFT_ELBOW),
    ] {
        if ok(wrist) {
            let direction = if ok(elbow) {
                let (dx, dy) = (
                    pose.joints[wrist][0] - pose.joints[elbow][0],
                    pose.joints[wrist][1] - pose.joints[elbow][1],
                );
                if dx.hypot(dy) > 1e-3 {
                    dy.atan2(dx)
                } else {
                    std::f32::consts::FRAC_PI_2
                }
            } else {
                std::f32::consts::FRAC_PI_2
            };
            draw_hand(
                pixmap,
                pose.joints[wrist],
                direction,
                joint_rgb(wrist),
                scale,
            );
        }
    }
    let radius = 5.5 * scale;
    for j in (0..JOINT_COUNT).filter(|&j| ok(j)) {
        let [x, y] = pose.joints[j];
        let Some(circle) = PathBuilder::from_circle(x, y, radius) else {
            continue;
        };
        pixmap.fill_path(
            &circle,
            &paint(rgb(joint_rgb(j))),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
        let outline = Stroke {
            width: 1.5 * scale,
            ..Stroke::default()
        };
        let Some(ring) = PathBuilder::from_circle(x, y, radius + 0.75 * scale) else {
            continue;
        };
        pixmap.stroke_path(
            &ring,
            &paint(rgba([0, 0, 0], 0.8)),
            &outline,
            Transform::identity(),
            None,
        );
    }
}

/// A hand: a filled oval reaching past the wrist along the forearm (`direction`, radians).
fn draw_hand(pixmap: &mut Pixmap, wrist: [f32; 2], direction: f32, arm: [u8; 3], scale: f32) {
    let (length, width) = (26.0 * scale, 15.0 * scale);
    // The oval starts a little behind the wrist so the hand joins the forearm.
    let back = 4.0 * scale;
    let Some(rect) = Rect::from_xywh(wrist[0] - back, wrist[1] - width / 2.0, length, width) else {
        return;
    };
    let Some(oval) = PathBuilder::from_oval(rect) else {
        return;
    };
    let turn = Transform::from_rotate_at(direction.to_degrees(), wrist[0], wrist[1]);
    pixmap.fill_path(
        &oval,
        &paint(rgb(mix(arm, [255, 255, 255], 0.55))),
        FillRule::Winding,
        turn,
        None,
    );
    let outline = Stroke {
        width: 1.5 * scale,
        ..Stroke::default()
    };
    pixmap.stroke_path(&oval, &paint(rgb(arm)), &outline, turn, None);
}

fn rgb(c: [u8; 3]) -> Color {
    Color::from_rgba8(c[0], c[1], c[2], 255)
}

fn rgba(c: [u8; 3], alpha: f32) -> Color {
    Color::from_rgba8(
        c[0],
        c[1],
        c[2],
        (alpha.clamp(0.0, 1.0) * 255.0).round() as u8,
    )
}

/// `a` moved toward `b` by `t` (0..1).
fn mix(a: [u8; 3], b: [u8; 3], t: f32) -> [u8; 3] {
    std::array::from_fn(|i| (a[i] as f32 + (b[i] as f32 - a[i] as f32) * t).round() as u8)
}

fn paint(colour: Color) -> Paint<'static> {
    let mut paint = Paint::default();
    paint.set_color(colour);
    paint.anti_alias = true;
    paint
}

fn fill_rect(pixmap: &mut Pixmap, x: f32, y: f32, w: f32, h: f32, colour: Color) {
    if let Some(rect) = Rect::from_xywh(x, y, w, h) {
        let mut p = paint(colour);
        p.anti_alias = false;
        pixmap.fill_rect(rect, &p, Transform::identity(), None);
    }
}

/// Reads a PNG into an opaque pixmap (transparent parts over the panel colour).
fn load_background(path: &Path) -> Result<Pixmap, RenderError> {
    let fail = |reason: String| RenderError::Background {
        path: path.to_owned(),
        reason,
    };
    let bytes = fs::read(path).map_err(|e| fail(e.to_string()))?;
    let image = image::load_from_memory(&bytes)
        .map_err(|e| fail(e.to_string()))?
        .to_rgba8();
    let (w, h) = image.dimensions();
    let size = IntSize::from_wh(w, h).ok_or_else(|| fail("the image is empty".into()))?;
    let mut data = image.into_raw();
    for px in data.chunks_exact_mut(4) {
        let a = px[3] as u16;
        for c in &mut px[..3] {
            *c = ((*c as u16 * a + 127) / 255) as u8;
        }
    }
    let decoded =
        Pixmap::from_vec(data, size).ok_or_else(|| fail("the image is too large".into()))?;
    let mut opaque = Pixmap::new(w, h).ok_or_else(|| fail("the image is too large".into()))?;
    opaque.fill(rgb(PANEL_RGB));
    opaque.draw_pixmap(
        0,
        0,
        decoded.as_ref(),
        &PixmapPaint::default(),
        Transform::identity(),
        None,
    );
    Ok(opaque)
}

/// The background scaled to the panel size (bilinear).
fn fit_background(bg: &Pixmap, w: u32, h: u32) -> Pixmap {
    let mut out = Pixmap::new(w, h).expect("panel size is positive");
    out.fill(rgb(PANEL_RGB));
    let paint = PixmapPaint {
        quality: FilterQuality::Bilinear,
        ..PixmapPaint::default()
    };
    let t = Transform::from_scale(w as f32 / bg.width() as f32, h as f32 / bg.height() as f32);
    out.draw_pixmap(0, 0, bg.as_ref(), &paint, t, None);
    out
}

/// RGB bytes of an opaque pixmap.
fn to_rgb(pixmap: &Pixmap, out: &mut Vec<u8>) {
    out.clear();
    out.extend(
        pixmap
            .data()
            .chunks_exact(4)
            .flat_map(|px| [px[0], px[1], px[2]]),
    );
}

// ---------------------------------------------------------------------------------------------
// Output

/// A progress bar on a terminal, nothing otherwise.
struct Progress(Option<indicatif::ProgressBar>);

impl Progress {
    fn new(wanted: bool, frames: usize) -> Self {
        use std::io::IsTerminal;
        let bar = (wanted && io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(frames as u64);
            if let Ok(style) =
                indicatif::ProgressStyle::with_template("render {bar:40} {pos}/{len} frames {eta}")
            {
                bar.set_style(style);
            }
            bar
        });
        Progress(bar)
    }

    fn tick(&self) {
        if let Some(bar) = &self.0 {
            bar.inc(1);
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.0 {
            bar.finish_and_clear();
        }
    }
}

/// GIF delays are in hundredths of a second: frame `k`'s delay keeps the running total on
/// time (30 fps gives 3, 3, 4, ...).
fn gif_delay_cs(k: usize, fps: f64) -> u16 {
    let at = |k: usize| (k as f64 * 100.0 / fps).round() as i64;
    (at(k + 1) - at(k)).clamp(1, u16::MAX as i64) as u16
}

/// Palette index that marks a pixel unchanged since the previous GIF frame.
const GIF_UNCHANGED: u8 = 255;

/// One palette for the whole GIF, learnt from frames at the start, middle and end (the
/// background dominates every frame; the skeleton's and the roll's colours are in all three).
fn gif_palette(scene: &Scene, times: &[f64]) -> color_quant::NeuQuant {
    let mut pixmap = scene.new_pixmap();
    let mut sample = Vec::new();
    let picks = [0, times.len() / 2, times.len().saturating_sub(1)];
    for &k in &picks[..times.len().min(3)] {
        scene.draw(times[k], &mut pixmap);
        sample.extend_from_slice(pixmap.data());
    }
    color_quant::NeuQuant::new(GIF_QUANTIZE_SPEED, GIF_UNCHANGED as usize, &sample)
}

/// A looping GIF with one global palette. After the first frame each frame holds only the
/// rectangle that changed, unchanged pixels in it transparent: the background costs nothing
/// after the first frame, which keeps a textured canvas from making every frame heavy.
fn write_gif(
    scene: &Scene,
    times: &[f64],
    fps: f64,
    out: &Path,
    progress: &Progress,
) -> Result<(), RenderError> {
    let too_large = || RenderError::Write {
        path: out.to_owned(),
        reason: format!(
            "{}x{} is too large for a GIF",
            scene.width(),
            scene.height()
        ),
    };
    let w = u16::try_from(scene.width()).map_err(|_| too_large())?;
    let h = u16::try_from(scene.height()).map_err(|_| too_large())?;
    let quantizer = gif_palette(scene, times);
    let mut palette = quantizer.color_map_rgb();
    palette.extend_from_slice(&[0, 0, 0]);
    write_atomically(out, |sink| {
        let mut encoder = gif::Encoder::new(sink, w, h, &palette).map_err(io::Error::other)?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .map_err(io::Error::other)?;
        let mut pixmap = scene.new_pixmap();
        let mut previous: Option<Vec<u8>> = None;
        let (wu, hu) = (w as usize, h as usize);
        for (k, &t) in times.iter().enumerate() {
            scene.draw(t, &mut pixmap);
            let now = pixmap.data();
            let changed = |x: usize, y: usize| {
                previous
                    .as_ref()
                    .is_none_or(|p| p[(y * wu + x) * 4..][..3] != now[(y * wu + x) * 4..][..3])
            };
            // The bounding box of changed pixels (at least one pixel: a frame needs a size).
            let (mut x0, mut y0, mut x1, mut y1) = (wu, hu, 0, 0);
            for y in 0..hu {
                for x in 0..wu {
                    if changed(x, y) {
                        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
                    }
                }
            }
            if x0 >= x1 {
                (x0, y0, x1, y1) = (0, 0, 1, 1);
            }
            let mut indices = Vec::with_capacity((x1 - x0) * (y1 - y0));
            for y in y0..y1 {
                for x in x0..x1 {
                    indices.push(if changed(x, y) {
                        quantizer.index_of(&now[(y * wu + x) * 4..][..4]) as u8
                    } else {
                        GIF_UNCHANGED
                    });
                }
            }
            let frame = gif::Frame {
                left: x0 as u16,
                top: y0 as u16,
                width: (x1 - x0) as u16,
                height: (y1 - y0) as u16,
                delay: gif_delay_cs(k, fps),
                dispose: gif::DisposalMethod::Keep,
                transparent: previous.is_some().then_some(GIF_UNCHANGED),
                buffer: std::borrow::Cow::Owned(indices),
                ..gif::Frame::default()
            };
            encoder.write_frame(&frame).map_err(io::Error::other)?;
            match &mut previous {
                Some(p) => p.copy_from_slice(now),
                None => previous = Some(now.to_vec()),
            }
            progress.tick();
        }
        encoder.into_inner().map_err(io::Error::other)?;
        Ok(())
    })?;
    Ok(())
}

fn encode_png(sink: &mut dyn Write, rgb: &[u8], w: u32, h: u32) -> io::Result<()> {
    use image::ImageEncoder;
    image::codecs::png::PngEncoder::new(sink)
        .write_image(rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(io::Error::other)
}

fn write_png_frames(
    scene: &Scene,
    times: &[f64],
    dir: &Path,
    progress: &Progress,
) -> Result<(), RenderError> {
    fs::create_dir_all(dir).map_err(|e| RenderError::Write {
        path: dir.to_owned(),
        reason: e.to_string(),
    })?;
    let mut pixmap = scene.new_pixmap();
    let mut rgb = Vec::new();
    for (k, &t) in times.iter().enumerate() {
        scene.draw(t, &mut pixmap);
        to_rgb(&pixmap, &mut rgb);
        write_atomically(&dir.join(format!("frame_{k:06}.png")), |sink| {
            encode_png(sink, &rgb, scene.width(), scene.height())
        })?;
        progress.tick();
    }
    Ok(())
}

/// A program on the PATH (or at the path it names), if it is there and executable.
fn find_program(name: &OsStr, path_var: Option<&OsStr>) -> Option<PathBuf> {
    let executable = |p: &Path| {
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            p.metadata()
                .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        }
        #[cfg(not(unix))]
        {
            p.is_file()
        }
    };
    let named = Path::new(name);
    if named.components().count() > 1 {
        return executable(named).then(|| named.to_owned());
    }
    std::env::split_paths(path_var?)
        .map(|dir| dir.join(name))
        .find(|p| executable(p))
}

/// Renders the frames into ffmpeg as raw RGB, with the audio as a WAV second input, into a
/// temporary file beside `out` that replaces `out` only when ffmpeg succeeds.
fn write_mp4(
    scene: &Scene,
    times: &[f64],
    fps: f64,
    audio: &[i16],
    ffmpeg: &Path,
    out: &Path,
    progress: &Progress,
) -> Result<(), RenderError> {
    let write_err = |reason: String| RenderError::Write {
        path: out.to_owned(),
        reason,
    };
    let failed = |reason: String| RenderError::Ffmpeg {
        path: out.to_owned(),
        reason,
    };
    let dir = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(write_err(format!(
            "directory {} does not exist",
            dir.display()
        )));
    }
    let mut wav = tempfile::Builder::new()
        .prefix(".pianist-audio-")
        .suffix(".wav")
        .tempfile()
        .map_err(|e| write_err(format!("cannot create the temporary audio file: {e}")))?;
    write_wav(wav.as_file_mut(), audio, AUDIO_SAMPLE_RATE)
        .map_err(|e| write_err(format!("cannot write the temporary audio file: {e}")))?;

    let mut prefix = OsString::from(".");
    prefix.push(out.file_name().unwrap_or(OsStr::new("video")));
    prefix.push(".");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(fs::Permissions::from_mode(0o666));
    }
    let video = builder
        .tempfile_in(dir)
        .map_err(|e| write_err(format!("cannot create a file in {}: {e}", dir.display())))?;

    let size = format!("{}x{}", scene.width(), scene.height());
    let mut child = Command::new(ffmpeg)
        .args(["-hide_banner", "-loglevel", "error", "-nostdin", "-y"])
        .args([
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-video_size",
            &size,
            "-framerate",
            &fps.to_string(),
            "-i",
            "pipe:0",
        ])
        .arg("-i")
        .arg(wav.path())
        .args([
            "-map", "0:v", "-map", "1:a", "-pix_fmt", "yuv420p", "-c:a", "aac", "-b:a", "160k",
        ])
        .args([
            "-vf",
            "pad=ceil(iw/2)*2:ceil(ih/2)*2",
            "-shortest",
            "-movflags",
            "+faststart",
            "-f",
            "mp4",
        ])
        .arg(video.path())
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| match e.kind() {
            io::ErrorKind::NotFound => RenderError::FfmpegMissing {
                path: out.to_owned(),
            },
            _ => failed(format!("cannot start {}: {e}", ffmpeg.display())),
        })?;
    // Drained on its own thread so a chatty ffmpeg never blocks on a full pipe.
    let mut stderr = child.stderr.take().expect("stderr is piped");
    let log = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = stderr.read_to_string(&mut text);
        text
    });
    let mut stdin = child.stdin.take().expect("stdin is piped");
    let mut pixmap = scene.new_pixmap();
    let mut rgb = Vec::new();
    let mut pipe_error = None;
    for &t in times {
        scene.draw(t, &mut pixmap);
        to_rgb(&pixmap, &mut rgb);
        if let Err(e) = stdin.write_all(&rgb) {
            pipe_error = Some(e);
            break;
        }
        progress.tick();
    }
    drop(stdin);
    let status = child.wait().map_err(|e| failed(e.to_string()))?;
    let log = log.join().unwrap_or_default();
    if !status.success() || pipe_error.is_some() {
        let last = log
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .map(str::trim);
        let reason = match (last, pipe_error) {
            (Some(line), _) => line.to_owned(),
            (None, Some(e)) if status.success() => format!("stopped reading frames: {e}"),
            _ => status.to_string(),
        };
        return Err(failed(reason));
    }
    video
        .persist(out)
        .map_err(|e| write_err(e.error.to_string()))?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Audio

/// Relative amplitudes of the partials of the synthetic piano tone.
const PARTIALS: [f64; 6] = [1.0, 0.5, 0.28, 0.14, 0.08, 0.04];

/// The time a note stops sounding: its key-up, or the pedal's release when the pedal holds it.
fn sounding_end_s(note: &Note, sustain: &[PedalChange]) -> f64 {
    let at = sustain.partition_point(|c| c.time_s <= note.offset_s);
    if at == 0 || !sustain[at - 1].down {
        return note.offset_s;
    }
    sustain[at..]
        .iter()
        .find(|c| !c.down)
        .map_or(note.offset_s.max(note.onset_s) + 8.0, |c| c.time_s)
}

/// A piano-ish mono signal for `[start_s, start_s + duration_s)`: each note a sum of
/// slightly inharmonic decaying sines, louder and brighter with velocity, damped at key-up
/// (or pedal-up). Normalized so the loudest sample is 1 dB below full scale.
pub fn synthesize(
    notes: &[Note],
    sustain: &[PedalChange],
    start_s: f64,
    duration_s: f64,
    sample_rate: u32,
) -> Vec<i16> {
    let sr = sample_rate as f64;
    let n = (duration_s.max(0.0) * sr).ceil() as usize;
    let mut mix = vec![0.0f64; n];
    let (attack_s, release_s) = (0.004, 0.12);
    for note in notes {
        let freq = 440.0 * 2f64.powf((note.pitch as f64 - 69.0) / 12.0);
        let loud = note.velocity as f64 / 127.0;
        let amp = 0.15 * loud.powf(1.6);
        // Low strings ring longer than high ones.
        let tau = (1.6 * (261.6 / freq).powf(0.6)).clamp(0.2, 5.0);
        let end_s = sounding_end_s(note, sustain);
        let stop_s = (end_s + 5.0 * release_s).min(note.onset_s + 6.0 * tau);
        let first = (((note.onset_s - start_s) * sr).ceil().max(0.0)) as usize;
        let last = ((((stop_s - start_s) * sr).ceil()).max(0.0) as usize).min(n);
        if first >= last {
            continue;
        }
        let t_first = start_s + first as f64 / sr - note.onset_s;
        for (k, &weight) in PARTIALS.iter().enumerate() {
            let order = (k + 1) as f64;
            let f = freq * order * (1.0 + 0.0004 * order * order).sqrt();
            if f >= sr * 0.45 {
                break;
            }
            // Soft notes are duller: upper partials fade in with velocity.
            let weight = amp * weight * loud.powf(0.5 * k as f64);
            let tau_k = tau / order.powf(0.7);
            // Phasor and envelope advanced by multiplication, sample by sample.
            let step = 2.0 * std::f64::consts::PI * f / sr;
            let (mut re, mut im) = ((step * t_first * sr).cos(), (step * t_first * sr).sin());
            let (c, s) = (step.cos(), step.sin());
            let mut envelope = (-t_first / tau_k).exp();
            let decay = (-1.0 / (tau_k * sr)).exp();
            for (i, out) in mix[first..last].iter_mut().enumerate() {
                let t = t_first + i as f64 / sr;
                let attack = (t / attack_s).min(1.0);
                let after_end = start_s + (first + i) as f64 / sr - end_s;
                let damper = if after_end > 0.0 {
                    (-after_end / release_s).exp()
                } else {
                    1.0
                };
                *out += weight * envelope * attack * damper * im;
                (re, im) = (re * c - im * s, re * s + im * c);
                envelope *= decay;
            }
        }
    }
    let peak = mix.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let gain = if peak > 0.0 { 0.89 / peak } else { 0.0 };
    mix.iter()
        .map(|v| (v * gain * i16::MAX as f64).round() as i16)
        .collect()
}

/// A 16-bit mono PCM WAV file.
fn write_wav(sink: &mut impl Write, samples: &[i16], sample_rate: u32) -> io::Result<()> {
    let data_len =
        u32::try_from(samples.len() * 2).map_err(|_| io::Error::other("audio too long for WAV"))?;
    let mut w = io::BufWriter::new(sink);
    w.write_all(b"RIFF")?;
    w.write_all(&(36 + data_len).to_le_bytes())?;
    w.write_all(b"WAVEfmt ")?;
    w.write_all(&16u32.to_le_bytes())?;
    w.write_all(&1u16.to_le_bytes())?; // PCM
    w.write_all(&1u16.to_le_bytes())?; // mono
    w.write_all(&sample_rate.to_le_bytes())?;
    w.write_all(&(sample_rate * 2).to_le_bytes())?; // bytes per second
    w.write_all(&2u16.to_le_bytes())?; // bytes per frame
    w.write_all(&16u16.to_le_bytes())?; // bits per sample
    w.write_all(b"data")?;
    w.write_all(&data_len.to_le_bytes())?;
    for s in samples {
        w.write_all(&s.to_le_bytes())?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::metric::{beats_constant, Meter};
    use crate::input::midi::{frame_time_s, Performance, TempoMap};
    use crate::input::piece::BeatSource;
    use crate::io::motion::MotionFrame;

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
