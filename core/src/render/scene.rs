//! The scene: one panel per motion over a strip with the rolling piano roll and beat lines,
//! drawn with tiny-skia for one time at a time.

use std::fs;
use std::path::Path;

use ab_glyph::{point, Font, FontRef, PxScale, ScaleFont};
use tiny_skia::{
    Color, FillRule, FilterQuality, IntSize, LineCap, Paint, PathBuilder, Pixmap, PixmapPaint,
    Rect, Stroke, Transform,
};

use super::{
    Performer, RenderError, BLACK_KEY_ROW_RGB, LEFT_ARM_RGB, PANEL_RGB, RIGHT_ARM_RGB, STRIP_RGB,
    TORSO_RGB,
};
use crate::input::hands::{assign_hands, Hand};
use crate::input::metric::{Beat, BeatKind};
use crate::input::midi::Note;
use crate::input::piece::Piece;
use crate::io::motion::MotionClip;
use crate::skeleton::{joint, CoordFrame, ImagePlane, Pose, JOINT_COUNT, LIMBS};

/// One panel: a motion and how its coordinates map to the panel's pixels.
pub(super) struct Panel {
    label: String,
    clip: MotionClip,
    plane: ImagePlane,
    /// Panel pixels per image-plane pixel, x and y (1 unless the clip's plane differs in size).
    scale: [f32; 2],
    /// The keyboard's top in image-plane pixels, when the view shows it.
    keyboard_px: Option<[[f32; 2]; 4]>,
}

/// Everything a frame is drawn from; drawing a frame reads it only.
pub struct Scene {
    pub(super) panels: Vec<Panel>,
    pub(super) panel_w: u32,
    pub(super) panel_h: u32,
    pub(super) strip_h: u32,
    /// The background scaled to the panel, opaque.
    pub(super) background: Option<Pixmap>,
    pub(super) notes: Vec<Note>,
    pub(super) hands: Vec<Hand>,
    pub(super) beats: Vec<Beat>,
    /// Pitches shown, lowest and highest (inclusive).
    pub(super) pitch_range: (u8, u8),
    pub(super) roll_window_s: f64,
    pub(super) font: Option<FontRef<'static>>,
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
                    keyboard_px: p.keyboard_px,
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
            if let Some(corners) = &p.keyboard_px {
                draw_keyboard(&mut panel, corners, p.scale);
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
pub(super) fn pitch_range(notes: &[Note]) -> (u8, u8) {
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
pub(super) fn pose_at(clip: &MotionClip, time_s: f64) -> Option<(Pose, [bool; JOINT_COUNT])> {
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
pub(super) fn joint_rgb(j: usize) -> [u8; 3] {
    match j {
        joint::RIGHT_SHOULDER | joint::RIGHT_ELBOW | joint::RIGHT_WRIST => RIGHT_ARM_RGB,
        joint::LEFT_SHOULDER | joint::LEFT_ELBOW | joint::LEFT_WRIST => LEFT_ARM_RGB,
        _ => TORSO_RGB,
    }
}

/// Limbs as lines, hands as ovals along the forearm at the wrists, joints as circles on top.
/// `scale` multiplies sizes (1 on a 480-pixel-high panel).
/// The keyboard's top: a light quadrilateral, its front edge brighter.
fn draw_keyboard(pixmap: &mut Pixmap, corners: &[[f32; 2]; 4], scale: [f32; 2]) {
    let at = |i: usize| (corners[i][0] * scale[0], corners[i][1] * scale[1]);
    let mut pb = PathBuilder::new();
    pb.move_to(at(0).0, at(0).1);
    for i in 1..4 {
        pb.line_to(at(i).0, at(i).1);
    }
    pb.close();
    if let Some(path) = pb.finish() {
        pixmap.fill_path(
            &path,
            &paint(rgba([235, 235, 225], 0.35)),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
    let mut edge = PathBuilder::new();
    edge.move_to(at(0).0, at(0).1);
    edge.line_to(at(1).0, at(1).1);
    if let Some(path) = edge.finish() {
        let stroke = Stroke {
            width: 2.0 * scale[1].max(0.5),
            ..Stroke::default()
        };
        pixmap.stroke_path(
            &path,
            &paint(rgb([250, 250, 240])),
            &stroke,
            Transform::identity(),
            None,
        );
    }
}

pub(super) fn draw_skeleton(
    pixmap: &mut Pixmap,
    pose: &Pose,
    valid: &[bool; JOINT_COUNT],
    scale: f32,
) {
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
pub(super) fn draw_hand(
    pixmap: &mut Pixmap,
    wrist: [f32; 2],
    direction: f32,
    arm: [u8; 3],
    scale: f32,
) {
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

pub(super) fn rgb(c: [u8; 3]) -> Color {
    Color::from_rgba8(c[0], c[1], c[2], 255)
}

pub(super) fn rgba(c: [u8; 3], alpha: f32) -> Color {
    Color::from_rgba8(
        c[0],
        c[1],
        c[2],
        (alpha.clamp(0.0, 1.0) * 255.0).round() as u8,
    )
}

/// `a` moved toward `b` by `t` (0..1).
pub(super) fn mix(a: [u8; 3], b: [u8; 3], t: f32) -> [u8; 3] {
    std::array::from_fn(|i| (a[i] as f32 + (b[i] as f32 - a[i] as f32) * t).round() as u8)
}

pub(super) fn paint(colour: Color) -> Paint<'static> {
    let mut paint = Paint::default();
    paint.set_color(colour);
    paint.anti_alias = true;
    paint
}

pub(super) fn fill_rect(pixmap: &mut Pixmap, x: f32, y: f32, w: f32, h: f32, colour: Color) {
    if let Some(rect) = Rect::from_xywh(x, y, w, h) {
        let mut p = paint(colour);
        p.anti_alias = false;
        pixmap.fill_rect(rect, &p, Transform::identity(), None);
    }
}

/// Reads a PNG into an opaque pixmap (transparent parts over the panel colour).
pub(super) fn load_background(path: &Path) -> Result<Pixmap, RenderError> {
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
pub(super) fn fit_background(bg: &Pixmap, w: u32, h: u32) -> Pixmap {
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
pub(super) fn to_rgb(pixmap: &Pixmap, out: &mut Vec<u8>) {
    out.clear();
    out.extend(
        pixmap
            .data()
            .chunks_exact(4)
            .flat_map(|px| [px[0], px[1], px[2]]),
    );
}
