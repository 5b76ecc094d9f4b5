//! Host tests: a parameter that changes the latency while the plugin is active.
//!
//! CLAP lets a plugin's latency change only inside `clap_plugin::activate`: an active plugin
//! asks for a restart, keeps the latency it reported until the host restarts it, and reports
//! the new one from `activate`. The host here counts `clap_host_latency.changed` calls inside
//! and outside `activate` and restarts the plugin when asked, as clap-validator and strict
//! hosts do.

mod host_support;

use host_support::*;

/// Live mode's latency at 48 kHz: 29 future frames + 2 of smoothing, 1600 samples a frame.
const LIVE_LATENCY_48K: u32 = 31 * 1600;

/// Index of procedural mode in the `mode` parameter.
const PROCEDURAL: f64 = 2.0;

fn playing() -> TransportPlan {
    TransportPlan::Playing {
        start_s: 0.0,
        loop_s: None,
    }
}

#[test]
fn turning_delay_compensation_off_while_active_waits_for_the_restart() {
    let osc = OscListener::start();
    let mut plugin = configured_plugin(&osc, "live", |_| {});
    let sample_rate = 48_000.0;
    let (mut processor, _) = plugin.activate_honouring_restarts(sample_rate, 512);
    assert_eq!(plugin.latency_samples(), LIVE_LATENCY_48K);
    let (told_in_activate, told_elsewhere) = plugin.latency_changed_calls();
    assert_eq!(told_elsewhere, 0, "latency changed outside activate");

    let pdc = plugin.param_id("Delay compensation");
    let total = 2 * 48_000;
    let result = processor.run(total, 512, playing(), &[(0, In::Param(pdc, 0.0))]);
    // NOTE: no main-thread callback runs before the deactivation: a plugin that left the news
    //       to a callback would tell the host while deactivated (clap-validator's failure).
    assert!(
        plugin.take_restart_request(),
        "an active plugin whose latency should change asks the host for a restart"
    );
    // Until the restart the host compensates the latency it was told, and the plugin keeps to
    // it: the same reported value, and the pass-through still delayed by exactly that much.
    assert_eq!(plugin.latency_samples(), LIVE_LATENCY_48K);
    assert_audio_delayed(&result, u64::from(LIVE_LATENCY_48K), "before the restart");
    plugin.deactivate(processor);
    assert_eq!(
        plugin.latency_changed_calls(),
        (told_in_activate, 0),
        "the host is told nothing while the plugin runs or is deactivated"
    );

    let (mut processor, _) = plugin.activate_honouring_restarts(sample_rate, 512);
    assert_eq!(
        plugin.latency_samples(),
        0,
        "the new latency after reactivation"
    );
    let (in_activate, elsewhere) = plugin.latency_changed_calls();
    assert!(
        in_activate > told_in_activate,
        "the change is announced from activate"
    );
    assert_eq!(elsewhere, 0, "latency changed outside activate");
    let result = processor.run(total, 512, playing(), &[]);
    assert_audio_delayed(&result, 0, "after the restart");
    plugin.pump();
    assert!(!plugin.take_restart_request(), "no further restart wanted");
    plugin.deactivate(processor);
    assert_eq!(plugin.latency_changed_calls().1, 0);
}

#[test]
fn a_faster_mode_keeps_the_skeleton_at_the_reported_latency_until_the_restart() {
    let osc = OscListener::start();
    let mut plugin = configured_plugin(&osc, "live", |_| {});
    let sample_rate = 48_000.0;
    let (mut processor, _) = plugin.activate_honouring_restarts(sample_rate, 512);
    assert_eq!(plugin.latency_samples(), LIVE_LATENCY_48K);

    // Procedural mode has no latency, but the host still compensates live mode's 31 frames:
    // each pose comes out 31 frames after its own, as it would in live mode.
    let mode = plugin.param_id("Mode");
    let total = 3 * 48_000;
    let result = processor.run(total, 512, playing(), &[(0, In::Param(mode, PROCEDURAL))]);
    assert_audio_delayed(
        &result,
        u64::from(LIVE_LATENCY_48K),
        "procedural before the restart",
    );
    plugin.pump();
    assert!(
        plugin.take_restart_request(),
        "live -> procedural asks for a restart"
    );
    let produced = frames_in(total, sample_rate);
    osc.wait_for(|f| f.len() + 31 >= produced);
    let while_active = osc.wait_quiet().len();
    // The held 31 reach the outputs when the worker stops.
    plugin.deactivate(processor);
    osc.wait_for(|f| f.len() >= while_active + 31);
    let all = osc.wait_quiet().len();
    assert_eq!(
        all - while_active,
        31,
        "poses held while active ({while_active} of {all} came out)"
    );
    assert!(
        all.abs_diff(produced) <= 1,
        "{all} poses for {produced} frames"
    );

    // After the restart the skeleton follows at once.
    let (mut processor, _) = plugin.activate_honouring_restarts(sample_rate, 512);
    assert_eq!(plugin.latency_samples(), 0);
    let before = osc.frames().len();
    processor.run(total, 512, playing(), &[]);
    let frames = osc.wait_for(|f| f.len() >= before + produced - 1);
    assert!(
        (frames.len() - before).abs_diff(produced) <= 1,
        "{} poses for {produced} frames with no latency",
        frames.len() - before
    );
    plugin.deactivate(processor);
}
