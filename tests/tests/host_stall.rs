//! Host test: a stalled worker makes `process()` drop and count frame records, never block.
//!
//! Its own test binary, because the stall hook is an environment variable of the process.

mod host_support;

use host_support::*;

#[test]
#[allow(unsafe_code)] // sets the stall hook's environment variable, see the SAFETY note
fn stalled_worker_makes_process_drop_and_count() {
    if std::env::var_os(PLUGIN_PATH_ENV).is_some() {
        // Another build (e.g. the release bundle) has no `test-hooks` feature, so no stall file.
        eprintln!("skipping the stall test: {PLUGIN_PATH_ENV} names a build without test hooks");
        return;
    }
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
    // The counts come from the worker's own `/pianist/status` messages: the burst of 512 bundles
    // the resumed worker sends at once may overflow the loopback socket's receive buffer.
    // The first status reports the drops as soon as the worker resumes, with the queue still
    // full; then wait until its bundles stop arriving (the worker has drained the queue), or
    // the next second's records would meet a full queue and be dropped too. The statuses in
    // between may be lost with the burst, so the drain is seen from the frames' arrival.
    let statuses = osc.wait_statuses(|s| s.iter().any(|m| m.dropped > 0));
    let status = statuses
        .iter()
        .find(|m| m.dropped > 0)
        .copied()
        .expect("a status reported the drops");
    osc.wait_quiet();
    assert_eq!(
        status.dropped as usize,
        produced - capacity,
        "every record beyond the queue is counted"
    );
    assert_eq!(status.latency_samples, 0);
    // Processing continues normally afterwards; when the worker stops it reports every queued
    // record and the new second processed, and no further drop.
    processor.run(
        48_000,
        512,
        TransportPlan::Playing {
            start_s: 40.0,
            loop_s: None,
        },
        &[],
    );
    plugin.deactivate(processor);
    let statuses =
        osc.wait_statuses(|s| s.last().is_some_and(|m| m.sent as usize >= capacity + 30));
    let last = statuses.last().copied().expect("status messages arrive");
    assert_eq!(
        last.sent as usize,
        capacity + 30,
        "bundles sent: the queued records, then one second"
    );
    assert_eq!(
        last.dropped as usize,
        produced - capacity,
        "no drop after the stall"
    );
}
