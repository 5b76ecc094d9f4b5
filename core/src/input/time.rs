//! The crate's time base: 30 video frames per second, and the frame a time falls in.

/// Video frame rate of every skeleton stream.
pub const FPS: f64 = 30.0;

/// The video frame a time belongs to: `trunc(t / (1/30))`, computed in f64 exactly as the
/// authors' code does (`t * 30` rounds differently for a few times).
pub fn frame_of(time_s: f64) -> i64 {
    (time_s / (1.0 / FPS)).trunc() as i64
}

/// Start time of a frame in seconds.
pub fn frame_time_s(frame: i64) -> f64 {
    frame as f64 / FPS
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_truncate_like_the_authors_code() {
        assert_eq!(frame_of(0.1), 3);
        assert_eq!(frame_of(1.0 - 1e-9), 29);
        assert_eq!(frame_of(1.0), 30);
        assert_eq!(frame_time_s(45), 1.5);
        assert_eq!(frame_of(frame_time_s(1234)), 1234);
    }
}
