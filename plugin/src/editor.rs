//! The editor (egui): the skeleton as in the paper's figure (or, on request, the 3-D body over
//! the keyboard from a camera the user drags round the player), a rolling piano roll of the
//! model's window with beat and bar lines, status, and the controls.
//!
//! The editor only reads what the worker publishes ([`Shared`]); settings it changes land in
//! the persisted params, which the worker polls. Nothing here touches the audio thread.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use egui::{Align2, Color32, FontId, Pos2, Rect, Sense, Stroke, StrokeKind, Vec2};
use nice_plug::context::gui::GuiContext;
use nice_plug::prelude::*;
use nice_plug_egui::widgets::ParamSlider;
use nice_plug_egui::{Frame, NiceEguiApp};
use pianist_core::body::keyboard::keyboard_outline_px;
use pianist_core::body::lift::{lift_pose, LiftBody, LiftReport, PinholeCamera};
use pianist_core::body::{JOINT3_NAMES, PARENT3};
use pianist_core::skeleton::{joint, Pose, JOINT_COUNT, LIMBS};

use crate::params::{read_setting, write_setting, Mode, PianistParams};
use crate::recording::{export_source, spawn_export};
use crate::shared::{EditorView, Shared, ROLL_FRAMES, ROLL_NOW};

/// Lowest key drawn in the roll (A0).
const ROLL_LOW_KEY: u8 = 21;
/// Highest key drawn in the roll (C8).
const ROLL_HIGH_KEY: u8 = 108;

/// Colors of the drawing.
const BACKGROUND: Color32 = Color32::from_rgb(24, 26, 30);
const BONE: Color32 = Color32::from_rgb(230, 230, 220);
const RIGHT_SIDE: Color32 = Color32::from_rgb(240, 150, 90);
const LEFT_SIDE: Color32 = Color32::from_rgb(110, 170, 240);
const PLAYED_NOTE: Color32 = Color32::from_rgb(120, 200, 140);
const SCORE_NOTE: Color32 = Color32::from_rgb(200, 170, 90);
const ERROR_TEXT: Color32 = Color32::from_rgb(240, 110, 100);
const KEYBOARD: Color32 = Color32::from_rgb(140, 140, 150);
/// How far a drag across the 3-D view turns its camera, radians per point.
const ORBIT_RAD_PER_POINT: f64 = 0.01;

/// Text fields being edited (committed to the persisted settings with Enter or a button).
#[derive(Default)]
struct Fields {
    model_path: String,
    score_path: String,
    osc_target: String,
    osc_prefix: String,
    export_path: String,
    jsonl_path: String,
}

/// The egui app.
pub struct PianistEditor {
    /// Parameters and persisted settings.
    params: Arc<PianistParams>,
    /// What the worker publishes.
    shared: Arc<Shared>,
    /// The host context for setting parameters; present while the window is open.
    gui: Option<GuiContext>,
    /// Text fields.
    fields: Fields,
    /// Whether the picture is the 3-D body rather than the 2-D skeleton.
    view3d: bool,
    /// Where the 3-D view's camera is round the player ([`PinholeCamera::orbiting`]).
    orbit_yaw_rad: f64,
}

impl PianistEditor {
    /// An editor over the plugin's parameters and shared state.
    pub fn new(params: Arc<PianistParams>, shared: Arc<Shared>) -> Self {
        PianistEditor {
            params,
            shared,
            gui: None,
            fields: Fields::default(),
            view3d: false,
            orbit_yaw_rad: PinholeCamera::RIGHT_FRONT_YAW_RAD,
        }
    }

    /// Loads the text fields from the persisted settings.
    fn load_fields(&mut self) {
        let p = &self.params;
        self.fields = Fields {
            model_path: read_setting(&p.model_path),
            score_path: read_setting(&p.score_path),
            osc_target: read_setting(&p.osc_target),
            osc_prefix: read_setting(&p.osc_prefix),
            export_path: read_setting(&p.export_path),
            jsonl_path: read_setting(&p.jsonl_path),
        };
    }
}

impl NiceEguiApp for PianistEditor {
    fn build(
        &mut self,
        egui_ctx: egui::Context,
        nice_gui_ctx: GuiContext,
        _frame: &mut Frame,
    ) -> Result<(), nice_plug_egui::baseview::HandlerError> {
        egui_ctx.set_visuals(egui::Visuals::dark());
        self.gui = Some(nice_gui_ctx);
        self.load_fields();
        Ok(())
    }

    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut Frame) {
        let Some(gui) = self.gui.clone() else {
            return;
        };
        let setter = gui.param_setter();
        let view = self.shared.view.load();
        ui.horizontal_top(|ui| {
            ui.vertical(|ui| {
                let size = Vec2::new(540.0, 360.0);
                if self.view3d {
                    draw_body3d(ui, &view, size, &mut self.orbit_yaw_rad);
                } else {
                    draw_skeleton(ui, &view, size);
                }
                draw_roll(ui, &view, Vec2::new(540.0, 220.0));
            });
            ui.separator();
            ui.vertical(|ui| {
                ui.set_width(400.0);
                self.controls(ui, &setter);
                ui.separator();
                self.status(ui);
            });
        });
        // The worker asks for repaints when poses arrive; this keeps counters fresh otherwise.
        ui.ctx()
            .request_repaint_after(std::time::Duration::from_millis(250));
    }

    fn editor_closed(&mut self) {
        self.gui = None;
    }
}

impl PianistEditor {
    fn controls(&mut self, ui: &mut egui::Ui, setter: &ParamSetter) {
        let p = self.params.clone();
        ui.heading("Skeleton Pianist");
        ui.checkbox(
            &mut self.view3d,
            "3-D view (drag it to turn round the player)",
        );
        egui::Grid::new("params").num_columns(2).show(ui, |ui| {
            ui.label("Mode");
            ui.add(ParamSlider::for_param(&p.mode, setter));
            ui.end_row();
            ui.label("Smoothing");
            ui.add(ParamSlider::for_param(&p.smoothing, setter));
            ui.end_row();
            ui.label("Postural drift");
            ui.add(ParamSlider::for_param(&p.postural_drift, setter));
            ui.end_row();
            ui.label("Motion scale");
            ui.add(ParamSlider::for_param(&p.motion_scale, setter));
            ui.end_row();
            ui.label("Delay compensation");
            ui.add(ParamSlider::for_param(&p.delay_compensation, setter));
            ui.end_row();
            ui.label("OSC out");
            ui.add(ParamSlider::for_param(&p.osc_enabled, setter));
            ui.end_row();
            ui.label("Record");
            ui.add(ParamSlider::for_param(&p.record, setter));
            ui.end_row();
        });
        ui.add_space(6.0);
        egui::Grid::new("files").num_columns(3).show(ui, |ui| {
            path_row(
                ui,
                "Model",
                "empty = embedded default; PATH or chainer:PATH",
                &mut self.fields.model_path,
                &p.model_path,
            );
            path_row(
                ui,
                "Score",
                "MIDI file for anticipation mode",
                &mut self.fields.score_path,
                &p.score_path,
            );
            path_row(
                ui,
                "OSC target",
                "host:port",
                &mut self.fields.osc_target,
                &p.osc_target,
            );
            path_row(
                ui,
                "OSC prefix",
                "start of every address: /pianist, or /duet/left for one of two players",
                &mut self.fields.osc_prefix,
                &p.osc_prefix,
            );
            path_row(
                ui,
                "JSON Lines",
                "stream frames while recording; empty = off",
                &mut self.fields.jsonl_path,
                &p.jsonl_path,
            );
            path_row(
                ui,
                "Export to",
                "the whole arrangement: motion .json, or a .bvh / .glb rig",
                &mut self.fields.export_path,
                &p.export_path,
            );
        });
        ui.horizontal(|ui| {
            if ui.button("Export now").clicked() {
                write_setting(&p.export_path, &self.fields.export_path);
                spawn_export(
                    self.shared.clone(),
                    PathBuf::from(self.fields.export_path.trim()),
                    export_source(&p, &self.shared),
                );
            }
            let mut on_stop = p.export_on_stop.load(Ordering::Relaxed);
            if ui
                .checkbox(&mut on_stop, "export when the transport stops")
                .changed()
            {
                p.export_on_stop.store(on_stop, Ordering::Relaxed);
            }
            if ui.button("Clear recording").clicked() {
                self.shared.recording().clear();
                self.shared
                    .status
                    .recorded_frames
                    .store(0, Ordering::Relaxed);
            }
        });
    }

    fn status(&self, ui: &mut egui::Ui) {
        let s = &self.shared.status;
        let messages = self.shared.messages().clone();
        let mode = Mode::from_index(s.active_mode.load(Ordering::Relaxed));
        let latency = s.latency_samples.load(Ordering::Relaxed);
        let wanted_latency = s.wanted_latency_samples.load(Ordering::Relaxed);
        let running = s.worker_running.load(Ordering::Relaxed);
        egui::Grid::new("status").num_columns(2).show(ui, |ui| {
            let row = |ui: &mut egui::Ui, name: &str, value: String| {
                ui.label(name);
                ui.monospace(value);
                ui.end_row();
            };
            row(
                ui,
                "Worker",
                if running {
                    "running".into()
                } else {
                    "stopped (plugin inactive)".into()
                },
            );
            row(ui, "Mode", mode.label().into());
            row(
                ui,
                "Latency",
                if running && wanted_latency != latency {
                    format!(
                        "{latency} samples ({wanted_latency} once the host restarts the plugin)"
                    )
                } else {
                    format!("{latency} samples")
                },
            );
            row(
                ui,
                "Inference",
                format!(
                    "{:.2} ms per frame (max {:.2})",
                    s.inference_mean_us.load(Ordering::Relaxed) / 1000.0,
                    s.inference_max_us.load(Ordering::Relaxed) / 1000.0
                ),
            );
            row(
                ui,
                "Frames in / out",
                format!(
                    "{} / {}",
                    s.frames_in.load(Ordering::Relaxed),
                    s.poses_out.load(Ordering::Relaxed)
                ),
            );
            row(
                ui,
                "Queue drops",
                s.queue_dropped.load(Ordering::Relaxed).to_string(),
            );
            row(
                ui,
                "OSC",
                format!(
                    "{} sent to {} as {}/...{}",
                    s.osc_sent.load(Ordering::Relaxed),
                    read_setting(&self.params.osc_target),
                    read_setting(&self.params.osc_prefix),
                    if self.params.osc_enabled.value() {
                        ""
                    } else {
                        " (off)"
                    }
                ),
            );
            row(
                ui,
                "Recorded",
                format!("{} frames", s.recorded_frames.load(Ordering::Relaxed)),
            );
            row(ui, "Model", messages.model.clone());
            row(ui, "Score", messages.score.clone());
        });
        for text in [&messages.osc_error, &messages.jsonl, &messages.export] {
            if !text.is_empty() {
                let color =
                    if text.contains("fail") || text.contains("cannot") || text.contains("OSC") {
                        ERROR_TEXT
                    } else {
                        ui.visuals().text_color()
                    };
                ui.colored_label(color, text.as_str());
            }
        }
    }
}

/// A label, a text field and an Apply button that writes the persisted setting.
fn path_row(
    ui: &mut egui::Ui,
    name: &str,
    hint: &str,
    field: &mut String,
    setting: &std::sync::RwLock<String>,
) {
    ui.label(name);
    // A fixed size: inside a grid the field would shrink to its column's width.
    let edit = ui.add_sized(
        Vec2::new(230.0, 20.0),
        egui::TextEdit::singleline(field).hint_text(hint),
    );
    let enter = edit.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
    if ui.button("Apply").clicked() || enter {
        write_setting(setting, field.trim());
    }
    ui.end_row();
}

/// Draws the skeleton: limbs as lines, joints as dots, the head and the hands.
fn draw_skeleton(ui: &mut egui::Ui, view: &EditorView, size: Vec2) {
    let (response, painter) = ui.allocate_painter(size, Sense::hover());
    let rect = response.rect;
    painter.rect_filled(rect, 4.0, BACKGROUND);
    if !view.valid {
        draw_waiting(&painter, rect);
        return;
    }
    let plane = view.plane;
    let scale = (rect.width() / plane.width_px as f32).min(rect.height() / plane.height_px as f32);
    let origin =
        rect.center() - Vec2::new(plane.width_px as f32, plane.height_px as f32) * scale / 2.0;
    let to_screen = |xy: [f32; 2]| Pos2::new(origin.x + xy[0] * scale, origin.y + xy[1] * scale);
    let pose: &Pose = &view.pose_px;
    if !pose.is_finite() {
        return;
    }
    let side = |j: usize| match j {
        joint::RIGHT_SHOULDER | joint::RIGHT_ELBOW | joint::RIGHT_WRIST => RIGHT_SIDE,
        joint::LEFT_SHOULDER | joint::LEFT_ELBOW | joint::LEFT_WRIST => LEFT_SIDE,
        _ => BONE,
    };
    let width = 5.0 * scale.max(0.5);
    for (a, b) in LIMBS {
        painter.line_segment(
            [to_screen(pose.joints[a]), to_screen(pose.joints[b])],
            Stroke::new(width, side(b)),
        );
    }
    // Head: a circle around the nose, sized from the neck.
    let nose = to_screen(pose.joints[joint::NOSE]);
    let neck = to_screen(pose.joints[joint::NECK]);
    let head_r = (nose.distance(neck) * 0.45).clamp(6.0, 60.0);
    painter.circle_stroke(nose, head_r, Stroke::new(2.0, BONE));
    // Hands: a short paddle continuing the forearm past the wrist.
    for (elbow, wrist) in [
        (joint::RIGHT_ELBOW, joint::RIGHT_WRIST),
        (joint::LEFT_ELBOW, joint::LEFT_WRIST),
    ] {
        let e = to_screen(pose.joints[elbow]);
        let w = to_screen(pose.joints[wrist]);
        let dir = (w - e).normalized();
        if dir.is_finite() {
            let tip = w + dir * head_r * 0.9;
            painter.line_segment([w, tip], Stroke::new(width * 1.8, side(wrist)));
            painter.circle_filled(tip, width * 0.9, side(wrist));
        }
    }
    for j in 0..JOINT_COUNT {
        painter.circle_filled(to_screen(pose.joints[j]), width * 0.8, Color32::WHITE);
    }
    let beats = if view.host_beats.is_finite() {
        format!("{:.2} beats", view.host_beats)
    } else {
        "no musical time".into()
    };
    painter.text(
        rect.left_top() + Vec2::new(8.0, 6.0),
        Align2::LEFT_TOP,
        format!(
            "frame {}  {:.2} s  {beats}",
            view.frame_index, view.host_time_s
        ),
        FontId::monospace(12.0),
        Color32::GRAY,
    );
}

/// Draws the 3-D body over the keyboard from the orbit camera at `yaw_rad`, which a drag
/// across the view turns: the body the `skeleton3d` OSC messages carry (the performer's own,
/// else the pose lifted to it).
fn draw_body3d(ui: &mut egui::Ui, view: &EditorView, size: Vec2, yaw_rad: &mut f64) {
    let (response, painter) = ui.allocate_painter(size, Sense::drag());
    *yaw_rad += f64::from(response.drag_delta().x) * ORBIT_RAD_PER_POINT;
    let rect = response.rect;
    painter.rect_filled(rect, 4.0, BACKGROUND);
    if !view.valid || !view.pose_px.is_finite() {
        draw_waiting(&painter, rect);
        return;
    }
    let body = view.body_m.unwrap_or_else(|| {
        lift_pose(
            &PinholeCamera::authors(),
            &LiftBody::rest(),
            &view.pose_px,
            &mut LiftReport::default(),
        )
    });
    let camera = PinholeCamera::orbiting(*yaw_rad);
    let [width_px, height_px] = [720.0f32, 480.0];
    let scale = (rect.width() / width_px).min(rect.height() / height_px);
    let origin = rect.center() - Vec2::new(width_px, height_px) * scale / 2.0;
    let to_screen = |xy: [f32; 2]| Pos2::new(origin.x + xy[0] * scale, origin.y + xy[1] * scale);
    let seen = |j: usize| camera.project_point_m(body.joints_m[j]).map(to_screen);
    if let Some(corners) = keyboard_outline_px(&camera) {
        let outline = corners.iter().map(|&c| to_screen(c)).collect();
        painter.add(egui::Shape::closed_line(
            outline,
            Stroke::new(1.5, KEYBOARD),
        ));
    }
    let side = |j: usize| match JOINT3_NAMES[j] {
        name if name.starts_with("right_") => RIGHT_SIDE,
        name if name.starts_with("left_") => LEFT_SIDE,
        _ => BONE,
    };
    let width = 4.0 * scale.max(0.5);
    for (j, parent) in PARENT3.iter().enumerate() {
        if let (Some(a), Some(b)) = (parent.and_then(seen), seen(j)) {
            painter.line_segment([a, b], Stroke::new(width, side(j)));
        }
    }
    for j in 0..PARENT3.len() {
        if let Some(p) = seen(j) {
            painter.circle_filled(p, width * 0.8, Color32::WHITE);
        }
    }
    painter.text(
        rect.left_top() + Vec2::new(8.0, 6.0),
        Align2::LEFT_TOP,
        format!(
            "frame {}  3-D body, camera at {:.0} deg",
            view.frame_index,
            yaw_rad.to_degrees().rem_euclid(360.0)
        ),
        FontId::monospace(12.0),
        Color32::GRAY,
    );
}

/// Draws the window's piano roll: 30 frames before the skeleton's frame and 30 after, with bar
/// and beat lines; future frames from the score in another color.
fn draw_roll(ui: &mut egui::Ui, view: &EditorView, size: Vec2) {
    let (response, painter) = ui.allocate_painter(size, Sense::hover());
    let rect = response.rect;
    painter.rect_filled(rect, 4.0, BACKGROUND);
    let keys = (ROLL_HIGH_KEY - ROLL_LOW_KEY + 1) as f32;
    let col_w = rect.width() / ROLL_FRAMES as f32;
    let row_h = rect.height() / keys;
    for slot in 0..ROLL_FRAMES {
        let x = rect.left() + slot as f32 * col_w;
        match view.roll_metric[slot] {
            0 => {
                painter.vline(x, rect.y_range(), Stroke::new(2.0, Color32::from_gray(140)));
            }
            1 => {
                painter.vline(x, rect.y_range(), Stroke::new(1.0, Color32::from_gray(70)));
            }
            _ => {}
        }
        let bits = view.roll_keys[slot];
        if bits == 0 {
            continue;
        }
        let color = if view.roll_from_score[slot] {
            SCORE_NOTE
        } else {
            PLAYED_NOTE
        };
        for key in ROLL_LOW_KEY..=ROLL_HIGH_KEY {
            if bits & (1u128 << key) != 0 {
                let y = rect.bottom() - (key - ROLL_LOW_KEY + 1) as f32 * row_h;
                let cell =
                    Rect::from_min_size(Pos2::new(x, y), Vec2::new(col_w.max(1.0), row_h.max(1.0)));
                painter.rect_filled(cell, 0.0, color);
            }
        }
    }
    let now_x = rect.left() + ROLL_NOW as f32 * col_w;
    painter.vline(
        now_x,
        rect.y_range(),
        Stroke::new(1.5, Color32::from_rgb(230, 80, 80)),
    );
    painter.rect_stroke(
        rect,
        4.0,
        Stroke::new(1.0, Color32::from_gray(60)),
        StrokeKind::Inside,
    );
    painter.text(
        rect.left_top() + Vec2::new(6.0, 4.0),
        Align2::LEFT_TOP,
        "past",
        FontId::proportional(11.0),
        Color32::GRAY,
    );
    painter.text(
        rect.right_top() + Vec2::new(-6.0, 4.0),
        Align2::RIGHT_TOP,
        "future",
        FontId::proportional(11.0),
        Color32::GRAY,
    );
}

/// The placeholder of the skeleton and 3-D panes before the first frame arrives.
fn draw_waiting(painter: &egui::Painter, rect: Rect) {
    painter.text(
        rect.center(),
        Align2::CENTER_CENTER,
        "waiting for frames…",
        FontId::proportional(16.0),
        Color32::GRAY,
    );
}
