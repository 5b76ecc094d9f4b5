//! The leave-one-piece-out report: pooled and per-fold errors as a Markdown table, and a bar
//! chart of the error per held-out piece.

use std::fmt::Write as _;
use std::path::Path;

use super::lopo::{Condition, LopoReport, Mae, TestResult};
use super::EvalError;

impl LopoReport {
    pub(super) fn results(&self) -> impl Iterator<Item = &TestResult> {
        self.folds.iter().flat_map(|f| &f.results)
    }

    fn pooled(&self, condition: Condition, keep: impl Fn(&TestResult) -> bool) -> (Mae, Mae) {
        let (mut all, mut wrist) = (Mae::default(), Mae::default());
        for r in self
            .results()
            .filter(|r| r.condition == condition && keep(r))
        {
            all.add(&r.all);
            wrist.add(&r.wrist);
        }
        (all, wrist)
    }

    /// Error (all joints, wrists) of a condition over every test frame.
    pub fn overall(&self, condition: Condition) -> (Mae, Mae) {
        self.pooled(condition, |_| true)
    }

    /// Error (all joints, wrists) of a condition on one held-out piece.
    pub fn piece(&self, piece: usize, condition: Condition) -> (Mae, Mae) {
        self.pooled(condition, |r| self.recordings[r.recording].1 == piece)
    }

    /// Error (all joints, wrists) of a condition on one player's recordings.
    pub fn player(&self, player: usize, condition: Condition) -> (Mae, Mae) {
        self.pooled(condition, |r| self.recordings[r.recording].2 == player)
    }

    /// Relative change of `b` against `a` overall, in percent (negative: `b` is better).
    pub fn relative_change(&self, a: Condition, b: Condition) -> f64 {
        let (x, y) = (self.overall(a).0.value(), self.overall(b).0.value());
        (y - x) / x * 100.0
    }

    /// The report as markdown: settings, a table per piece and overall, the overall errors
    /// with wrist errors, per player, and the time per fold.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let frames: usize = self.recordings.iter().map(|r| r.3).sum();
        let _ = writeln!(s, "# Leave-one-piece-out evaluation\n");
        let _ = writeln!(
            s,
            "- Data: {} — {} pieces, {} recordings ({} performances x {} players: {}), {} frames ({:.1} min){}.",
            self.source,
            self.pieces.len(),
            self.recordings.len(),
            self.recordings.len() / self.players.len().max(1),
            self.players.len(),
            self.players.join(", "),
            frames,
            frames as f64 / 1800.0,
            self.clip_s
                .map_or(String::new(), |c| format!(", each performance clipped to its first {c} s"))
        );
        let _ = writeln!(
            s,
            "- Targets: the procedural performer's motion, normalized per recording (mean centroid at the origin, x and y variances summing to 1)."
        );
        let _ = writeln!(
            s,
            "- MAE: mean absolute error per coordinate over all 8 joints (wrist MAE: joints 4 and 7), normalized units as the paper, on the raw model output (no smoothing), pooled over every test frame."
        );
        let t = &self.train;
        let _ = writeln!(
            s,
            "- Training per model: {} epochs ({} joints-only), chunks of {} frames, batch {}, Adam lr {}, seed {}{}.",
            t.epochs,
            t.joint_only_epochs.min(t.epochs),
            t.chunk_frames,
            t.batch_size,
            t.learning_rate,
            t.seed,
            t.max_steps
                .map_or(String::new(), |m| format!(", at most {m} steps"))
        );
        let _ = writeln!(s, "- Without metric: metric rows all zero in training and testing (the paper's phi_c = 0).");
        if self.conditions.contains(&Condition::PerPlayer) {
            let _ = writeln!(s, "- Per player: one model per player, trained and tested on that player's recordings only (with metric).");
        }
        if self.conditions.contains(&Condition::HandHint) {
            let _ = writeln!(s, "- Hand hint: a second piano-roll channel with the left hand's keys (hand split rule of the procedural performer), with metric.");
        }
        let _ = writeln!(
            s,
            "- Mean pose: the mean normalized pose of the fold's training recordings."
        );
        let _ = writeln!(s, "- Procedural: {}.\n", self.procedural_baseline);

        let _ = writeln!(s, "## MAE per held-out piece\n");
        let _ = write!(s, "| # | piece | recordings |");
        for c in &self.conditions {
            let _ = write!(s, " {c} |");
        }
        let _ = writeln!(s, " fold s |");
        let _ = write!(s, "|---|---|---|");
        for _ in &self.conditions {
            let _ = write!(s, "---|");
        }
        let _ = writeln!(s, "---|");
        for fold in &self.folds {
            let _ = write!(
                s,
                "| {} | {} | {} |",
                fold.piece + 1,
                self.pieces[fold.piece],
                fold.test_recordings.len()
            );
            for &c in &self.conditions {
                let _ = write!(s, " {:.4} |", self.piece(fold.piece, c).0.value());
            }
            let _ = writeln!(s, " {:.0} |", fold.wall_s);
        }
        let _ = write!(s, "| | **overall** | {} |", self.recordings.len());
        for &c in &self.conditions {
            let _ = write!(s, " **{:.4}** |", self.overall(c).0.value());
        }
        let wall: f64 = self.folds.iter().map(|f| f.wall_s).sum();
        let _ = writeln!(s, " {wall:.0} |\n");

        let _ = writeln!(s, "## Overall per condition\n");
        let _ = writeln!(s, "| condition | MAE | wrist MAE | recordings tested |");
        let _ = writeln!(s, "|---|---|---|---|");
        for &c in &self.conditions {
            let (all, wrist) = self.overall(c);
            let n = self.results().filter(|r| r.condition == c).count();
            let _ = writeln!(
                s,
                "| {c} | {:.4} | {:.4} | {n} |",
                all.value(),
                wrist.value()
            );
        }
        let _ = writeln!(s);
        if self.conditions.contains(&Condition::Metric) {
            for other in [Condition::NoMetric, Condition::HandHint] {
                if self.conditions.contains(&other) {
                    let (a, b) = (self.overall(Condition::Metric), self.overall(other));
                    let _ = writeln!(
                        s,
                        "- {other} vs with metric: MAE {:.4} vs {:.4} ({:+.1} %), wrist MAE {:.4} vs {:.4} ({:+.1} %).",
                        b.0.value(),
                        a.0.value(),
                        (b.0.value() - a.0.value()) / a.0.value() * 100.0,
                        b.1.value(),
                        a.1.value(),
                        (b.1.value() - a.1.value()) / a.1.value() * 100.0,
                    );
                }
            }
            let _ = writeln!(s);
        }

        let _ = writeln!(s, "## Per player\n");
        let _ = write!(s, "| player | recordings |");
        for c in &self.conditions {
            let _ = write!(s, " {c} |");
        }
        let _ = writeln!(s);
        let _ = write!(s, "|---|---|");
        for _ in &self.conditions {
            let _ = write!(s, "---|");
        }
        let _ = writeln!(s);
        for (pl, name) in self.players.iter().enumerate() {
            let n = self.recordings.iter().filter(|r| r.2 == pl).count();
            let _ = write!(s, "| {name} | {n} |");
            for &c in &self.conditions {
                let _ = write!(s, " {:.4} |", self.player(pl, c).0.value());
            }
            let _ = writeln!(s);
        }
        let _ = writeln!(s);

        let _ = writeln!(s, "## Time per fold\n");
        let _ = writeln!(
            s,
            "| # | piece | models | train recordings (frames) | wall s |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|");
        for fold in &self.folds {
            let models: Vec<String> = fold
                .models
                .iter()
                .map(|m| {
                    let who = m
                        .player
                        .map_or(String::new(), |p| format!(" {}", self.players[p]));
                    format!("{}{who} {:.0} s", m.condition, m.train_s)
                })
                .collect();
            let train: Vec<usize> = fold
                .models
                .iter()
                .find(|m| m.player.is_none())
                .or(fold.models.first())
                .map_or_else(Vec::new, |m| m.train_recordings.clone());
            let train_frames: usize = train.iter().map(|&r| self.recordings[r].3).sum();
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} ({}) | {:.0} |",
                fold.piece + 1,
                self.pieces[fold.piece],
                models.join(", "),
                train.len(),
                train_frames,
                fold.wall_s
            );
        }
        s
    }

    /// Writes [`LopoReport::markdown`] to a file (atomically).
    pub fn write_markdown(&self, path: &Path) -> Result<(), EvalError> {
        let text = self.markdown();
        crate::io::atomic::write_atomically(path, |w| w.write_all(text.as_bytes()))?;
        Ok(())
    }

    /// Draws a bar chart (PNG): MAE per held-out piece (numbered as in the table) and
    /// overall, one bar per condition.
    #[cfg(feature = "cli")]
    pub fn write_chart(&self, path: &Path) -> Result<(), EvalError> {
        let (w, h) = (1000u32, 520u32);
        let mut buf = vec![0u8; (w * h * 3) as usize];
        self.draw_chart(&mut buf, (w, h))
            .map_err(|reason| EvalError::Chart {
                path: path.to_owned(),
                reason,
            })?;
        let img = image::RgbImage::from_raw(w, h, buf).expect("buffer matches the size");
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| EvalError::Chart {
                path: path.to_owned(),
                reason: e.to_string(),
            })?;
        crate::io::atomic::write_atomically(path, |out| out.write_all(&png))?;
        Ok(())
    }

    #[cfg(feature = "cli")]
    fn draw_chart(&self, buf: &mut [u8], size: (u32, u32)) -> Result<(), String> {
        use plotters::prelude::*;
        let err = |e: &dyn std::fmt::Display| e.to_string();
        // A font that ships inside the binary, so charts need no system fonts.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        );
        let groups: Vec<(String, Vec<f64>)> = self
            .folds
            .iter()
            .map(|f| {
                (
                    format!("{}", f.piece + 1),
                    self.conditions
                        .iter()
                        .map(|&c| self.piece(f.piece, c).0.value())
                        .collect(),
                )
            })
            .chain(std::iter::once((
                "overall".to_owned(),
                self.conditions
                    .iter()
                    .map(|&c| self.overall(c).0.value())
                    .collect(),
            )))
            .collect();
        let max = groups
            .iter()
            .flat_map(|g| g.1.iter().copied())
            .filter(|v| v.is_finite())
            .fold(1e-6, f64::max);
        let root = BitMapBackend::with_buffer(buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "MAE per held-out piece (normalized units, raw output)",
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(-0.5f64..groups.len() as f64 - 0.5, 0.0..max * 1.15)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .x_desc("held-out piece (# as in the table)")
            .y_desc("MAE")
            .draw()
            .map_err(|e| err(&e))?;
        let n = self.conditions.len().max(1) as f64;
        let width = 0.8 / n;
        for (k, &c) in self.conditions.iter().enumerate() {
            let color = Palette99::pick(k).to_rgba();
            chart
                .draw_series(groups.iter().enumerate().filter_map(|(g, (_, v))| {
                    let v = v[k];
                    v.is_finite().then(|| {
                        let x0 = g as f64 - 0.4 + k as f64 * width;
                        Rectangle::new([(x0, 0.0), (x0 + width * 0.92, v)], color.filled())
                    })
                }))
                .map_err(|e| err(&e))?
                .label(c.label())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled())
                });
        }
        // Group labels under the axis, at each group's centre.
        for (g, (name, _)) in groups.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(g as f64, 0.0));
            root.draw(&Text::new(
                name.clone(),
                (px - 4 * name.len() as i32 / 2, py + 6),
                ("sans-serif", 14),
            ))
            .map_err(|e| err(&e))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
        Ok(())
    }
}
