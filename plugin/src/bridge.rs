//! The audio thread to worker channel: a bounded lock-free queue of [`FrameRecord`]s, built as a
//! pair of ends so the audio side can only push and the worker can only pop.
//!
//! When the queue is full the audio thread drops the record and counts it; it never waits.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use crossbeam::queue::ArrayQueue;

use crate::clock::FrameRecord;

/// Frames the queue holds: about 17 s of video, so a worker that stalls for a moment (loading a
/// model, a slow disk) loses nothing.
pub const FRAME_QUEUE_CAPACITY: usize = 512;

/// State both ends share.
struct Channel {
    /// The records in flight.
    queue: ArrayQueue<FrameRecord>,
    /// Records pushed successfully since the channel was made.
    pushed: AtomicU64,
    /// Records dropped because the queue was full.
    dropped: AtomicU64,
}

/// Makes a channel holding up to `capacity` records (allocates; call outside `process()`).
pub fn frame_channel(capacity: usize) -> (FrameSender, FrameReceiver) {
    let channel = Arc::new(Channel {
        queue: ArrayQueue::new(capacity.max(1)),
        pushed: AtomicU64::new(0),
        dropped: AtomicU64::new(0),
    });
    (
        FrameSender {
            channel: channel.clone(),
        },
        FrameReceiver { channel },
    )
}

/// The audio thread's end.
pub struct FrameSender {
    /// Shared queue and counters.
    channel: Arc<Channel>,
}

impl FrameSender {
    /// Pushes a record, or drops and counts it when the queue is full. Realtime-safe.
    pub fn send(&self, record: FrameRecord) -> bool {
        match self.channel.queue.push(record) {
            Ok(()) => {
                self.channel.pushed.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(_) => {
                self.channel.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.channel.dropped.load(Ordering::Relaxed)
    }
}

/// The worker's end.
pub struct FrameReceiver {
    /// Shared queue and counters.
    channel: Arc<Channel>,
}

impl FrameReceiver {
    /// The oldest waiting record, if any.
    pub fn recv(&self) -> Option<FrameRecord> {
        self.channel.queue.pop()
    }

    /// Records waiting.
    pub fn len(&self) -> usize {
        self.channel.queue.len()
    }

    /// True when nothing waits.
    pub fn is_empty(&self) -> bool {
        self.channel.queue.is_empty()
    }

    /// Records dropped by the audio thread so far.
    pub fn dropped(&self) -> u64 {
        self.channel.dropped.load(Ordering::Relaxed)
    }

    /// Records the audio thread handed over so far.
    pub fn pushed(&self) -> u64 {
        self.channel.pushed.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pianist_core::input::frames::FrameInput;

    fn record(i: i64) -> FrameRecord {
        FrameRecord {
            input: FrameInput::default(),
            frame_index: i,
            position_samples: 0,
            host_time_s: 0.0,
            host_beats: 0.0,
            tempo_bpm: 120.0,
            flags: 0,
        }
    }

    #[test]
    fn full_queue_drops_and_counts() {
        let (tx, rx) = frame_channel(3);
        let sent: Vec<bool> = (0..5).map(|i| tx.send(record(i))).collect();
        assert_eq!(sent, [true, true, true, false, false]);
        assert_eq!((rx.dropped(), rx.pushed(), rx.len()), (2, 3, 3));
        assert_eq!(rx.recv().map(|r| r.frame_index), Some(0));
        assert!(tx.send(record(9)));
    }
}
