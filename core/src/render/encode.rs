//! The encoders: animated GIF, PNG frames, and MP4 through `ffmpeg` with the synthesized audio.

use std::ffi::{OsStr, OsString};
use std::fs;
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use super::scene::{to_rgb, Scene};
use super::synth::write_wav;
use super::{RenderError, AUDIO_SAMPLE_RATE, GIF_QUANTIZE_SPEED};
use crate::io::atomic::write_atomically;

/// A progress bar on a terminal, nothing otherwise.
pub(super) struct Progress(Option<indicatif::ProgressBar>);

impl Progress {
    pub(super) fn new(wanted: bool, frames: usize) -> Self {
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

    pub(super) fn tick(&self) {
        if let Some(bar) = &self.0 {
            bar.inc(1);
        }
    }

    pub(super) fn finish(&self) {
        if let Some(bar) = &self.0 {
            bar.finish_and_clear();
        }
    }
}

/// GIF delays are in hundredths of a second: frame `k`'s delay keeps the running total on
/// time (30 fps gives 3, 3, 4, ...).
pub(super) fn gif_delay_cs(k: usize, fps: f64) -> u16 {
    let at = |k: usize| (k as f64 * 100.0 / fps).round() as i64;
    (at(k + 1) - at(k)).clamp(1, u16::MAX as i64) as u16
}

/// Palette index that marks a pixel unchanged since the previous GIF frame.
pub(super) const GIF_UNCHANGED: u8 = 255;

/// One palette for the whole GIF, learnt from frames at the start, middle and end (the
/// background dominates every frame; the skeleton's and the roll's colours are in all three).
pub(super) fn gif_palette(scene: &Scene, times: &[f64]) -> color_quant::NeuQuant {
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
pub(super) fn write_gif(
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

pub(super) fn encode_png(sink: &mut dyn Write, rgb: &[u8], w: u32, h: u32) -> io::Result<()> {
    use image::ImageEncoder;
    image::codecs::png::PngEncoder::new(sink)
        .write_image(rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(io::Error::other)
}

pub(super) fn write_png_frames(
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
pub(super) fn find_program(name: &OsStr, path_var: Option<&OsStr>) -> Option<PathBuf> {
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
pub(super) fn write_mp4(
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
    let _wav_listed = crate::io::atomic::TempRegistration::new(wav.path());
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
    let _video_listed = crate::io::atomic::TempRegistration::new(video.path());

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
