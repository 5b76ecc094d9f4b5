//! Host test: a stalled worker makes `process()` drop and count frame records, never block.
//!
//! Its own test binary, because the stall hook is an environment variable of the process.

mod host_support;

use host_support::*;

#[test]
fn stalled_worker_makes_process_drop_and_count() {
    let dir = tempfile::tempdir().unwrap();
    let stall = dir.path().join("stall");
    std::fs::write(&stall, b"").unwrap();
    // SAFETY: this binary has this one test, and nothing else reads the environment meanwhile.
    unsafe { std::env::set_var(STALL_ENV, &stall) };

    let osc = OscListener::start();
    let mut plugin = configured_plugin(&osc, "procedural", |_| {});
    let sample_rate = 48_000.0;
    let mut processor = plugin.activate(sample_rate, 512);
    // 40 s of host time while the worker takes nothing: 1200 records for a 512-record queue.
    // Every block returns (the audio thread does not wait) and the surplus is dropped.
    let total = 40 * 48_000;
    processor.run(
        total,
        512,
        TransportPlan::Playing {
            start_s: 0.0,
            loop_s: None,
        },
        &[],
    );
    let produced = frames_in(total, sample_rate);
    let capacity = 512;

    std::fs::remove_file(&stall).unwrap();
    let frames = osc.wait_for(|f| f.len() >= capacity);
    assert_eq!(
        frames.len(),
        capacity,
        "the queued records are processed once the worker resumes"
    );
    let start = std::time::Instant::now();
    let status = loop {
        let s = osc.statuses();
        if let Some(last) = s.last().copied().filter(|m| m.dropped > 0) {
            break last;
        }
        assert!(
            start.elapsed() < DEADLINE,
            "no /pianist/status message reported the drops"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    assert_eq!(
        status.dropped as usize,
        produced - capacity,
        "every record beyond the queue is counted"
    );
    assert_eq!(status.latency_samples, 0);
    // Processing continues normally afterwards.
    processor.run(
        48_000,
        512,
        TransportPlan::Playing {
            start_s: 40.0,
            loop_s: None,
        },
        &[],
    );
    let frames = osc.wait_for(|f| f.len() >= capacity + 30);
    assert!(frames.len().abs_diff(capacity + 30) <= 1);
    plugin.deactivate(processor);
}
