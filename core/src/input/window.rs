//! The model's input window: a 128 x 60 piano roll and a 3 x 60 metric matrix around one frame
//! (30 past frames, the current one, 29 future).
//!
//! One ring serves the live engine (push the newest frame, read the window of the frame 29
//! behind it) and offline generation (every frame of a piece, zero padding at both ends).

use crate::input::frames::FrameInput;

/// Frames in a window.
pub const WINDOW_FRAMES: usize = 60;
/// Frames before the current one.
pub const PAST_FRAMES: usize = 30;
/// Frames after the current one.
pub const FUTURE_FRAMES: usize = 29;
/// Piano-roll rows (MIDI keys).
pub const PITCHES: usize = 128;
/// Metric rows: downbeat, other beat, no beat.
pub const METRIC_ROWS: usize = 3;
/// Floats in one piano-roll window.
pub const ROLL_LEN: usize = PITCHES * WINDOW_FRAMES;
/// Floats in one metric window.
pub const METRIC_LEN: usize = METRIC_ROWS * WINDOW_FRAMES;

/// Whether the metric matrix carries beats or stays all zero (the paper's ablation).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MetricMode {
    /// One-hot beat classes.
    #[default]
    On,
    /// All rows zero (the paper's "phi_c fixed to 0").
    Off,
}

/// Writes the window column of one frame (`None` = zero padding).
/// `roll` is `[pitch][time]` row-major with `WINDOW_FRAMES` columns, as is `metric`; when it
/// holds two channels the second gets the left-hand hint (as [`piece_hand_window`]).
fn write_column(
    roll: &mut [f32],
    metric: &mut [f32],
    column: usize,
    frame: Option<&FrameInput>,
    mode: MetricMode,
) {
    let hint = roll.len() >= 2 * ROLL_LEN;
    for pitch in 0..PITCHES {
        roll[pitch * WINDOW_FRAMES + column] = 0.0;
        if hint {
            roll[ROLL_LEN + pitch * WINDOW_FRAMES + column] = 0.0;
        }
    }
    for row in 0..METRIC_ROWS {
        metric[row * WINDOW_FRAMES + column] = 0.0;
    }
    let Some(frame) = frame else { return };
    let mut bits = frame.keys_down.0;
    while bits != 0 {
        let pitch = bits.trailing_zeros() as usize;
        roll[pitch * WINDOW_FRAMES + column] = 1.0;
        bits &= bits - 1;
    }
    if hint {
        let mut bits = frame.left_hand.0 & frame.keys_down.0;
        while bits != 0 {
            let pitch = bits.trailing_zeros() as usize;
            roll[ROLL_LEN + pitch * WINDOW_FRAMES + column] = 1.0;
            bits &= bits - 1;
        }
    }
    if mode == MetricMode::On {
        metric[frame.metric.row() * WINDOW_FRAMES + column] = 1.0;
    }
}

/// Fills the window of frame `current` of a piece (zero padding outside `0..frames.len()`).
pub fn piece_window(
    frames: &[FrameInput],
    current: usize,
    mode: MetricMode,
    roll: &mut [f32],
    metric: &mut [f32],
) {
    for column in 0..WINDOW_FRAMES {
        let index = current as i64 - PAST_FRAMES as i64 + column as i64;
        let frame = usize::try_from(index).ok().and_then(|i| frames.get(i));
        write_column(roll, metric, column, frame, mode);
    }
}

/// Fills the hand-hint channel of frame `current`'s window: 1 where a key is down and played
/// by the left hand (zero padding outside the piece). `out` is one `[pitch][time]` channel.
pub fn piece_hand_window(frames: &[FrameInput], current: usize, out: &mut [f32]) {
    out[..ROLL_LEN].fill(0.0);
    for column in 0..WINDOW_FRAMES {
        let index = current as i64 - PAST_FRAMES as i64 + column as i64;
        let Some(frame) = usize::try_from(index).ok().and_then(|i| frames.get(i)) else {
            continue;
        };
        let mut bits = frame.left_hand.0 & frame.keys_down.0;
        while bits != 0 {
            let pitch = bits.trailing_zeros() as usize;
            out[pitch * WINDOW_FRAMES + column] = 1.0;
            bits &= bits - 1;
        }
    }
}

/// Fills a whole `channels`-channel roll window of a piece frame: channel 0 the keys down,
/// channel 1 (when present) the left-hand hint.
pub fn piece_window_channels(
    frames: &[FrameInput],
    current: usize,
    mode: MetricMode,
    channels: usize,
    roll: &mut [f32],
    metric: &mut [f32],
) {
    piece_window(frames, current, mode, &mut roll[..ROLL_LEN], metric);
    if channels > 1 {
        piece_hand_window(frames, current, &mut roll[ROLL_LEN..2 * ROLL_LEN]);
    }
}

/// Columns of a strip holding the windows of `frames` consecutive frames.
pub fn strip_columns(frames: usize) -> usize {
    frames + WINDOW_FRAMES - 1
}

/// Fills a strip: the columns of frames `first - 30 .. first + frames + 29` of a piece in one
/// `[channel][pitch][column]` roll and `[row][column]` metric matrix, zero outside the piece.
/// Window `k` of the strip (the window of frame `first + k`) is columns `k .. k + 60`.
pub fn piece_strip(
    piece: &[FrameInput],
    first: usize,
    frames: usize,
    mode: MetricMode,
    channels: usize,
    roll: &mut [f32],
    metric: &mut [f32],
) {
    let width = strip_columns(frames);
    roll[..channels * PITCHES * width].fill(0.0);
    metric[..METRIC_ROWS * width].fill(0.0);
    for column in 0..width {
        let index = first as i64 - PAST_FRAMES as i64 + column as i64;
        let Some(frame) = usize::try_from(index).ok().and_then(|i| piece.get(i)) else {
            continue;
        };
        let mut bits = frame.keys_down.0;
        while bits != 0 {
            let pitch = bits.trailing_zeros() as usize;
            roll[pitch * width + column] = 1.0;
            if channels > 1 && frame.left_hand.contains(pitch as u8) {
                roll[(PITCHES + pitch) * width + column] = 1.0;
            }
            bits &= bits - 1;
        }
        if mode == MetricMode::On {
            metric[frame.metric.row() * width + column] = 1.0;
        }
    }
}

/// The last 60 frames of a stream, newest last; a fixed array so pushing never allocates.
#[derive(Clone)]
pub struct FrameRing {
    frames: Box<[FrameInput; WINDOW_FRAMES]>,
    /// Index of the oldest frame.
    head: usize,
    /// Frames pushed since the last reset, saturating at the window size.
    filled: usize,
}

impl Default for FrameRing {
    fn default() -> Self {
        FrameRing {
            frames: Box::new([FrameInput::default(); WINDOW_FRAMES]),
            head: 0,
            filled: 0,
        }
    }
}

impl FrameRing {
    /// Appends the newest frame, dropping the oldest.
    pub fn push(&mut self, frame: &FrameInput) {
        self.frames[self.head] = *frame;
        self.head = (self.head + 1) % WINDOW_FRAMES;
        self.filled = (self.filled + 1).min(WINDOW_FRAMES);
    }

    /// Forgets every frame (after a transport jump).
    pub fn reset(&mut self) {
        self.head = 0;
        self.filled = 0;
    }

    /// Frames held, up to 60.
    pub fn filled(&self) -> usize {
        self.filled
    }

    /// The frame `age` pushes ago (0 = newest), if held.
    pub fn get(&self, age: usize) -> Option<&FrameInput> {
        (age < self.filled)
            .then(|| &self.frames[(self.head + WINDOW_FRAMES - 1 - age) % WINDOW_FRAMES])
    }

    /// Fills the window whose newest column is the newest frame, i.e. the window of the frame
    /// 29 behind it. Columns never pushed are zero padding.
    pub fn window(&self, mode: MetricMode, roll: &mut [f32], metric: &mut [f32]) {
        for column in 0..WINDOW_FRAMES {
            let age = WINDOW_FRAMES - 1 - column;
            write_column(roll, metric, column, self.get(age), mode);
        }
    }

    /// Fills the window of the frame `lead` frames after the newest, taking frames after the
    /// newest from `future` (`future[0]` is the next frame; zero padding beyond it): the
    /// anticipation path, where a score supplies the future.
    pub fn window_ahead(
        &self,
        future: &[FrameInput],
        lead: usize,
        mode: MetricMode,
        roll: &mut [f32],
        metric: &mut [f32],
    ) {
        let played_columns = PAST_FRAMES.saturating_sub(lead);
        for column in 0..WINDOW_FRAMES {
            let frame = if column <= played_columns {
                self.get(played_columns - column)
            } else {
                future.get(column - played_columns - 1)
            };
            write_column(roll, metric, column, frame, mode);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::metric::MetricClass;

    fn frame(key: u8, metric: MetricClass) -> FrameInput {
        let mut f = FrameInput {
            metric,
            ..Default::default()
        };
        f.keys_down.insert(key);
        f
    }

    #[test]
    fn piece_window_centers_on_current_frame_with_zero_padding() {
        let frames: Vec<FrameInput> = (0..100)
            .map(|i| frame(i as u8, MetricClass::Beat))
            .collect();
        let (mut roll, mut metric) = (vec![0.0; ROLL_LEN], vec![0.0; METRIC_LEN]);
        piece_window(&frames, 0, MetricMode::On, &mut roll, &mut metric);
        // Column 30 is the current frame 0; columns before it are padding.
        assert_eq!(roll[30], 1.0); // pitch 0, column 30
        assert_eq!(roll[29 * WINDOW_FRAMES + 59], 1.0);
        assert_eq!(metric[WINDOW_FRAMES + 29], 0.0);
        assert_eq!(metric[WINDOW_FRAMES + 30], 1.0);
        assert_eq!(roll.iter().sum::<f32>(), 30.0);
        piece_window(&frames, 50, MetricMode::Off, &mut roll, &mut metric);
        assert_eq!(roll[20 * WINDOW_FRAMES], 1.0);
        assert_eq!(metric.iter().sum::<f32>(), 0.0);
    }

    #[test]
    fn ring_window_equals_piece_window_of_the_frame_29_behind() {
        let frames: Vec<FrameInput> = (0..200)
            .map(|i| {
                frame(
                    (i * 7 % 128) as u8,
                    if i % 10 == 0 {
                        MetricClass::Downbeat
                    } else {
                        MetricClass::NoBeat
                    },
                )
            })
            .collect();
        let mut ring = FrameRing::default();
        let (mut a, mut am) = (vec![0.0; ROLL_LEN], vec![0.0; METRIC_LEN]);
        let (mut b, mut bm) = (vec![0.0; ROLL_LEN], vec![0.0; METRIC_LEN]);
        for (i, f) in frames.iter().enumerate() {
            ring.push(f);
            if i >= FUTURE_FRAMES {
                ring.window(MetricMode::On, &mut a, &mut am);
                piece_window(
                    &frames[..=i],
                    i - FUTURE_FRAMES,
                    MetricMode::On,
                    &mut b,
                    &mut bm,
                );
                assert_eq!(a, b, "frame {i}");
                assert_eq!(am, bm, "frame {i}");
            }
        }
    }

    #[test]
    fn strip_columns_are_the_windows_side_by_side() {
        let frames: Vec<FrameInput> = (0..50)
            .map(|i| frame((i * 3 % 128) as u8, MetricClass::Beat))
            .collect();
        let (t, first) = (7, 20);
        let width = strip_columns(t);
        let (mut roll, mut metric) = (
            vec![0.0; 2 * PITCHES * width],
            vec![0.0; METRIC_ROWS * width],
        );
        piece_strip(&frames, first, t, MetricMode::On, 1, &mut roll, &mut metric);
        let (mut w, mut wm) = (vec![0.0; ROLL_LEN], vec![0.0; METRIC_LEN]);
        for k in 0..t {
            piece_window(&frames, first + k, MetricMode::On, &mut w, &mut wm);
            for p in 0..PITCHES {
                for c in 0..WINDOW_FRAMES {
                    assert_eq!(w[p * WINDOW_FRAMES + c], roll[p * width + k + c]);
                }
            }
            for r in 0..METRIC_ROWS {
                for c in 0..WINDOW_FRAMES {
                    assert_eq!(wm[r * WINDOW_FRAMES + c], metric[r * width + k + c]);
                }
            }
        }
    }

    #[test]
    fn anticipation_window_takes_the_future_from_the_score() {
        let frames: Vec<FrameInput> = (0..120)
            .map(|i| frame(i as u8, MetricClass::Beat))
            .collect();
        let mut ring = FrameRing::default();
        for f in &frames[..=60] {
            ring.push(f);
        }
        let (mut a, mut am) = (vec![0.0; ROLL_LEN], vec![0.0; METRIC_LEN]);
        let (mut b, mut bm) = (vec![0.0; ROLL_LEN], vec![0.0; METRIC_LEN]);
        for lead in 0..3 {
            ring.window_ahead(&frames[61..95], lead, MetricMode::On, &mut a, &mut am);
            piece_window(&frames, 60 + lead, MetricMode::On, &mut b, &mut bm);
            assert_eq!(a, b, "lead {lead}");
            assert_eq!(am, bm, "lead {lead}");
        }
    }
}
