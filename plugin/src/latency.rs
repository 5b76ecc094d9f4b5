//! The latency the host is told, and keeping to it until the host restarts the plugin.
//!
//! CLAP and VST3 both let a plugin's latency change only while the host (re)activates it: an
//! active plugin whose latency should change asks for a restart (CLAP `request_restart`,
//! VST3 `restartComponent(kLatencyChanged)`, both `ProcessContext::request_restart` in
//! nice-plug) and reports the new value from `activate`. Until the host does restart, the
//! plugin keeps to the latency it reported: the pass-through delay stays that long (changing it
//! would shift this track against the host's compensation), and the skeleton is published that
//! many frames behind the played stream ([`PoseHold`]) when the engine now in use is faster.
//! An engine slower than the reported latency (delay compensation or live mode switched on
//! while active) cannot be made earlier: its skeleton trails by the difference, as with delay
//! compensation off, until the restart.

use std::collections::VecDeque;
use std::sync::atomic::Ordering;

use crate::params::{Mode, PianistParams};
use crate::pose_source;
use crate::shared::{self, Shared};

/// Video frames per second of the frame clock.
const FRAMES_PER_S: i64 = 30;

/// Frames of latency the current parameters ask for: the engine's own latency once the worker
/// has built it for this mode (a model that fails to load falls back to a zero-latency engine),
/// the mode's usual latency before; 0 without delay compensation.
pub fn wanted_latency_frames(params: &PianistParams, shared: &Shared) -> usize {
    if !params.delay_compensation.value() {
        return 0;
    }
    let (mode, smoothing) = (params.mode.value(), params.smoothing.value());
    let built = shared.status.engine_latency.load(Ordering::Relaxed);
    shared::unpack_engine_latency(built, mode.index(), smoothing)
        .unwrap_or_else(|| pose_source::latency_frames(mode, smoothing))
        .min(max_latency_frames())
}

/// Samples of a latency of `frames` video frames at `sample_rate_hz`.
pub fn frames_to_samples(frames: usize, sample_rate_hz: i64) -> u32 {
    (frames as i64 * sample_rate_hz).div_euclid(FRAMES_PER_S) as u32
}

/// Latency to report for the current parameters, in samples.
pub fn wanted_latency_samples(params: &PianistParams, shared: &Shared, sample_rate_hz: i64) -> u32 {
    frames_to_samples(wanted_latency_frames(params, shared), sample_rate_hz)
}

/// Largest latency any setting can ask for, in frames.
pub fn max_latency_frames() -> usize {
    pose_source::latency_frames(Mode::Live, true)
}

/// Largest latency any setting can ask for, in samples (sizes the delay line).
pub fn max_latency_samples(sample_rate_hz: i64) -> usize {
    frames_to_samples(max_latency_frames(), sample_rate_hz) as usize + 1
}

/// The audio thread's view of the latency between two activations: what the host was told,
/// and whether a restart was already asked for the latency the parameters want now.
#[derive(Clone, Copy, Debug)]
pub struct LatencyTracker {
    /// Latency reported to the host at activation, in samples (fixed until the next one).
    reported_samples: u32,
    /// The wanted latency a restart was last asked for (`None`: none asked since activation).
    restart_asked_for_samples: Option<u32>,
}

impl LatencyTracker {
    /// A tracker for an activation that reported `reported_samples`.
    pub fn new(reported_samples: u32) -> Self {
        LatencyTracker {
            reported_samples,
            restart_asked_for_samples: None,
        }
    }

    /// Latency reported to the host, in samples.
    pub fn reported_samples(&self) -> u32 {
        self.reported_samples
    }

    /// Takes the latency the parameters want now (every block); true when the host should be
    /// asked for a restart: once per new wanted value that differs from the reported one, so a
    /// host that does not restart at once is not asked every block, but is asked again when
    /// the wanted value changes.
    pub fn should_request_restart(&mut self, wanted_samples: u32) -> bool {
        if wanted_samples == self.reported_samples
            || self.restart_asked_for_samples == Some(wanted_samples)
        {
            return false;
        }
        self.restart_asked_for_samples = Some(wanted_samples);
        true
    }
}

/// Poses held back until their frame is `hold_frames` behind the newest played frame, so the
/// skeleton keeps the latency the host was told while a faster engine runs. Poses come out in
/// the order they went in.
pub struct PoseHold<T> {
    /// Frames a pose's frame must be behind the newest played frame to come out.
    hold_frames: u64,
    /// Held poses with the stream position (records received) of the frame each belongs to.
    queue: VecDeque<(u64, T)>,
}

impl<T> PoseHold<T> {
    /// A hold of `hold_frames` (0 = every pose comes out at once). Allocates its queue here.
    pub fn new(hold_frames: usize) -> Self {
        PoseHold {
            hold_frames: hold_frames as u64,
            queue: VecDeque::with_capacity(hold_frames + 2),
        }
    }

    /// Frames poses are held behind the newest played frame.
    pub fn hold_frames(&self) -> usize {
        self.hold_frames as usize
    }

    /// Takes the pose of the frame at stream position `frame_position`.
    pub fn push(&mut self, frame_position: u64, pose: T) {
        self.queue.push_back((frame_position, pose));
    }

    /// The oldest held pose if its frame is at least `hold_frames` behind the newest played
    /// frame `newest_position`, with how many frames behind it is (call until `None`).
    pub fn pop_due(&mut self, newest_position: u64) -> Option<(usize, T)> {
        let &(position, _) = self.queue.front()?;
        let behind = newest_position.saturating_sub(position);
        if behind < self.hold_frames {
            return None;
        }
        self.queue
            .pop_front()
            .map(|(_, pose)| (behind as usize, pose))
    }

    /// The oldest held pose whether due or not (the worker stops: the last frames of a take
    /// still reach the outputs).
    pub fn pop_any(&mut self, newest_position: u64) -> Option<(usize, T)> {
        let (position, pose) = self.queue.pop_front()?;
        Some((newest_position.saturating_sub(position) as usize, pose))
    }

    /// Poses held now.
    pub fn len(&self) -> usize {
        self.queue.len()
    }

    /// True when no pose is held.
    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_follows_mode_smoothing_and_compensation() {
        let params = PianistParams::default();
        let shared = Shared::new();
        // Live with smoothing by default: 31 frames at 48 kHz.
        assert_eq!(wanted_latency_frames(&params, &shared), 31);
        assert_eq!(wanted_latency_samples(&params, &shared, 48_000), 31 * 1600);
        assert_eq!(wanted_latency_samples(&params, &shared, 44_100), 31 * 1470);
        // An engine that fell back to zero latency for this mode wins.
        let packed = shared::pack_engine_latency(Mode::Live.index(), true, 0);
        shared
            .status
            .engine_latency
            .store(packed, Ordering::Relaxed);
        assert_eq!(wanted_latency_samples(&params, &shared, 48_000), 0);
        assert!(max_latency_samples(48_000) > 31 * 1600);
    }

    #[test]
    fn a_restart_is_asked_once_per_new_wanted_latency() {
        let mut tracker = LatencyTracker::new(49_600);
        assert!(!tracker.should_request_restart(49_600), "nothing changed");
        assert!(tracker.should_request_restart(0), "live mode left");
        assert!(!tracker.should_request_restart(0), "asked already");
        assert!(
            !tracker.should_request_restart(49_600),
            "back to what was reported"
        );
        assert!(tracker.should_request_restart(46_400), "smoothing off");
        assert!(tracker.should_request_restart(0), "another value");
        assert_eq!(
            tracker.reported_samples(),
            49_600,
            "reported until reactivation"
        );
    }

    #[test]
    fn held_poses_come_out_hold_frames_behind_in_order() {
        let mut hold = PoseHold::new(3);
        let mut out = Vec::new();
        // An engine with no latency: the pose of frame n is ready when frame n is the newest.
        for newest in 0..8u64 {
            hold.push(newest, newest * 10);
            while let Some((behind, pose)) = hold.pop_due(newest) {
                out.push((newest, behind, pose));
            }
        }
        assert_eq!(
            out,
            [(3, 3, 0), (4, 3, 10), (5, 3, 20), (6, 3, 30), (7, 3, 40)]
        );
        assert_eq!(hold.len(), 3);
        // An engine already later than the hold: out at once, as far behind as it is.
        let mut late = PoseHold::new(3);
        let mut got = Vec::new();
        late.push(2, 'a');
        late.push(6, 'b');
        while let Some(due) = late.pop_due(7) {
            got.push(due);
        }
        assert_eq!(got, [(5, 'a')], "b is 1 frame behind, held");
        assert_eq!(late.len(), 1);
        // Stopping hands out what is left.
        let mut rest = Vec::new();
        while let Some(any) = hold.pop_any(8) {
            rest.push(any);
        }
        assert_eq!(rest, [(3, 50), (2, 60), (1, 70)]);
        assert!(hold.is_empty());
    }

    #[test]
    fn no_hold_passes_every_pose_at_once() {
        let mut hold = PoseHold::new(0);
        let mut out = Vec::new();
        hold.push(5, 1);
        out.extend(hold.pop_due(5));
        assert_eq!(out, [(0, 1)]);
        assert_eq!(hold.hold_frames(), 0);
    }
}
