//! A small CLAP host (clack-host) that loads the built plugin and drives it as a DAW does:
//! state, activation, blocks of audio and events with a moving transport on an audio thread,
//! main-thread callbacks, and an OSC listener.
//!
//! The plugin's cdylib is built here (once per test binary) with `cargo build -p
//! pianist-plugin --features assert_process_allocs`: a dev-dependency only builds the rlib. The
//! debug build aborts on any allocation inside `process()`.

#![allow(dead_code)]

use std::ffi::CString;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use clack_extensions::gui::{GuiSize, HostGui, HostGuiImpl, PluginGui};
use clack_extensions::latency::{HostLatency, HostLatencyImpl, PluginLatency};
use clack_extensions::params::{
    HostParams, HostParamsImplMainThread, HostParamsImplShared, ParamClearFlags, ParamInfoBuffer,
    ParamRescanFlags, PluginParams,
};
use clack_extensions::state::{HostState, HostStateImpl, PluginState};
use clack_host::events::event_types::{
    MidiEvent, NoteOffEvent, NoteOnEvent, ParamValueEvent, TransportEvent, TransportFlags,
};
use clack_host::events::{EventFlags, EventHeader, Match};
use clack_host::prelude::*;
use clack_host::utils::{BeatTime, SecondsTime};
use rosc::{OscPacket, OscType};

/// The plugin's CLAP id.
pub const PLUGIN_ID: &str = "invalid.example.skeleton-pianist";
/// Environment variable of the worker's stall hook (see the plugin's `worker::STALL_ENV`).
pub const STALL_ENV: &str = "SKELETON_PIANIST_TEST_STALL_FILE";
/// Longest a test waits for the worker before failing (a deadline, not a measured time).
pub const DEADLINE: Duration = Duration::from_secs(180);

/// Set to a `.clap` file to test that build (e.g. the release bundle) instead of building one.
pub const PLUGIN_PATH_ENV: &str = "PIANIST_HOST_TEST_CLAP";

/// Builds the plugin's cdylib once and returns its path.
pub fn plugin_path() -> &'static Path {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| match std::env::var_os(PLUGIN_PATH_ENV) {
        Some(path) => PathBuf::from(path),
        None => build_plugin(),
    })
}

fn build_plugin() -> PathBuf {
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is in the workspace");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let output = Command::new(cargo)
        .current_dir(workspace)
        // The workspace's own test build: the plugin's cdylib comes out of it with the same
        // features (`assert_process_allocs` from this crate's dev-dependency) as the rest of
        // `cargo test --workspace`, so inside that run it is already built and nothing
        // compiles twice. A narrower build would resolve other features and rebuild burn.
        .args([
            "test",
            "--workspace",
            "--no-run",
            "--locked",
            "--message-format=json-render-diagnostics",
        ])
        .output()
        .expect("cannot run cargo to build the plugin");
    assert!(
        output.status.success(),
        "building the plugin failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    let lib = stdout
        .lines()
        .filter_map(|line| serde_json::from_str::<serde_json::Value>(line).ok())
        .filter(|msg| {
            msg["reason"] == "compiler-artifact" && msg["target"]["name"] == "pianist_plugin"
        })
        .flat_map(|msg| msg["filenames"].as_array().cloned().unwrap_or_default())
        .filter_map(|f| f.as_str().map(PathBuf::from))
        .find(|f| {
            let ext = f.extension().and_then(|e| e.to_str()).unwrap_or("");
            matches!(ext, "so" | "dylib" | "dll")
        })
        .expect("cargo reported no cdylib for pianist-plugin");
    // A private copy, so a later build replacing the file does not touch the loaded library.
    let dir = workspace.join("target").join("host-tests");
    std::fs::create_dir_all(&dir).unwrap();
    remove_stale_copies(&dir);
    let copy = dir.join(format!("skeleton-pianist-{}.clap", std::process::id()));
    std::fs::copy(&lib, &copy).expect("cannot copy the plugin library");
    copy
}

/// Reads `get()` every 20 ms until `done` holds on it or the deadline passes; returns the last.
fn poll_until<T>(get: impl Fn() -> Vec<T>, done: impl Fn(&[T]) -> bool) -> Vec<T> {
    let start = Instant::now();
    loop {
        let items = get();
        if done(&items) || start.elapsed() > DEADLINE {
            return items;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Removes the plugin and model copies of earlier test processes that have ended (a plugin
/// copy is ~80 MB), so repeated runs do not fill the disk.
fn remove_stale_copies(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let pid = [
            ("skeleton-pianist-", ".clap"),
            ("test-model-", ".safetensors"),
        ]
        .iter()
        .find_map(|(prefix, suffix)| name.strip_prefix(prefix)?.strip_suffix(suffix));
        let ended = pid.is_some_and(|pid| !Path::new("/proc").join(pid).exists());
        if ended && Path::new("/proc/self").exists() {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Host callbacks shared between threads.
#[derive(Default)]
pub struct HostShared {
    callback_requested: AtomicBool,
    restart_requested: AtomicBool,
    /// True while the host is inside `clap_plugin::activate`.
    activating: AtomicBool,
    /// `clap_host_latency.changed` calls inside `activate`, the only place CLAP allows them.
    latency_changed_in_activate: AtomicUsize,
    /// `clap_host_latency.changed` calls anywhere else (a conformance error).
    latency_changed_elsewhere: AtomicUsize,
    latency: OnceLock<Option<PluginLatency>>,
    params: OnceLock<Option<PluginParams>>,
    state: OnceLock<Option<PluginState>>,
    gui: OnceLock<Option<PluginGui>>,
}

impl<'a> SharedHandler<'a> for HostShared {
    fn initializing(&self, instance: InitializingPluginHandle<'a>) {
        let _ = self.latency.set(instance.get_extension());
        let _ = self.params.set(instance.get_extension());
        let _ = self.state.set(instance.get_extension());
        let _ = self.gui.set(instance.get_extension());
    }
    fn request_restart(&self) {
        self.restart_requested.store(true, Ordering::SeqCst);
    }
    fn request_process(&self) {}
    fn request_callback(&self) {
        self.callback_requested.store(true, Ordering::SeqCst);
    }
}

impl HostParamsImplShared for HostShared {
    fn request_flush(&self) {}
}

impl HostGuiImpl for HostShared {
    fn resize_hints_changed(&self) {}
    fn request_resize(&self, _new_size: GuiSize) -> Result<(), HostError> {
        Ok(())
    }
    fn request_show(&self) -> Result<(), HostError> {
        Ok(())
    }
    fn request_hide(&self) -> Result<(), HostError> {
        Ok(())
    }
    fn closed(&self, _was_destroyed: bool) {}
}

/// Main-thread host state.
pub struct HostMain<'a> {
    shared: &'a HostShared,
}

impl<'a> MainThreadHandler<'a> for HostMain<'a> {}

impl HostLatencyImpl for HostMain<'_> {
    fn changed(&self) {
        let counter = if self.shared.activating.load(Ordering::SeqCst) {
            &self.shared.latency_changed_in_activate
        } else {
            &self.shared.latency_changed_elsewhere
        };
        counter.fetch_add(1, Ordering::SeqCst);
    }
}

impl HostStateImpl for HostMain<'_> {
    fn mark_dirty(&self) {}
}

impl HostParamsImplMainThread for HostMain<'_> {
    fn rescan(&self, _flags: ParamRescanFlags) {}
    fn clear(&self, _param_id: ClapId, _flags: ParamClearFlags) {}
}

/// The host type.
pub struct TestHost;

impl HostHandlers for TestHost {
    type Shared<'a> = HostShared;
    type MainThread<'a> = HostMain<'a>;
    type AudioProcessor<'a> = ();

    fn declare_extensions(builder: &mut HostExtensions<Self>, _shared: &Self::Shared<'_>) {
        builder
            .register::<HostLatency>()
            .register::<HostState>()
            .register::<HostParams>()
            .register::<HostGui>();
    }
}

/// A loaded plugin instance.
pub struct Plugin {
    /// Keeps the library loaded (dropped after the instance).
    pub instance: PluginInstance<TestHost>,
    pub entry: PluginEntry,
}

impl Plugin {
    /// Loads and instantiates the plugin.
    pub fn load() -> Plugin {
        // SAFETY: the file is this workspace's own plugin, built just now.
        #[allow(unsafe_code)]
        let entry =
            unsafe { PluginEntry::load(plugin_path()) }.expect("cannot load the plugin library");
        let host = HostInfo::new(
            "pianist host tests",
            "Skeleton Pianist",
            "https://example.invalid",
            "0.1",
        )
        .unwrap();
        let id = CString::new(PLUGIN_ID).unwrap();
        let instance = PluginInstance::<TestHost>::new(
            |_| HostShared::default(),
            |shared| HostMain { shared },
            &entry,
            &id,
            &host,
        )
        .expect("cannot instantiate the plugin");
        Plugin { instance, entry }
    }

    /// Runs pending main-thread callbacks.
    pub fn pump(&mut self) {
        let requested = self
            .instance
            .access_shared_handler(|h| h.callback_requested.swap(false, Ordering::SeqCst));
        if requested {
            self.instance.call_on_main_thread_callback();
        }
    }

    /// The plugin's state bytes.
    pub fn save_state(&mut self) -> Vec<u8> {
        let ext = self
            .instance
            .access_shared_handler(|h| *h.state.get().expect("initialized"))
            .expect("the plugin has the state extension");
        let mut bytes = Vec::new();
        ext.save(&self.instance.plugin_handle(), &mut bytes)
            .expect("state save");
        bytes
    }

    /// Loads state bytes.
    pub fn load_state(&mut self, bytes: &[u8]) {
        let ext = self
            .instance
            .access_shared_handler(|h| *h.state.get().expect("initialized"))
            .expect("the plugin has the state extension");
        ext.load(
            &self.instance.plugin_handle(),
            &mut std::io::Cursor::new(bytes),
        )
        .expect("state load");
        self.pump();
    }

    /// The state as JSON (nice-plug's stream: a little-endian u64 length, then JSON with
    /// `params` and `fields`).
    pub fn state_json(&mut self) -> serde_json::Value {
        let bytes = self.save_state();
        let (len, json) = bytes.split_at(8);
        assert_eq!(
            u64::from_le_bytes(len.try_into().unwrap()) as usize,
            json.len()
        );
        serde_json::from_slice(json).expect("state is JSON")
    }

    /// Loads a JSON state.
    pub fn load_state_json(&mut self, state: &serde_json::Value) {
        let json = serde_json::to_vec(state).unwrap();
        let mut bytes = (json.len() as u64).to_le_bytes().to_vec();
        bytes.extend(json);
        self.load_state(&bytes);
    }

    /// Edits the state as JSON and loads it.
    pub fn edit_state(&mut self, edit: impl FnOnce(&mut serde_json::Value)) {
        let mut state = self.state_json();
        edit(&mut state);
        self.load_state_json(&state);
    }

    /// The plugin's GUI extension.
    pub fn gui(&self) -> PluginGui {
        self.instance
            .access_shared_handler(|h| *h.gui.get().expect("initialized"))
            .expect("the plugin has the gui extension")
    }

    /// Reported latency in samples.
    pub fn latency_samples(&mut self) -> u32 {
        let ext = self
            .instance
            .access_shared_handler(|h| *h.latency.get().expect("initialized"))
            .expect("the plugin has the latency extension");
        ext.get(&self.instance.plugin_handle())
    }

    /// True if the plugin asked for a restart since the last call (clears the request).
    pub fn take_restart_request(&mut self) -> bool {
        self.instance
            .access_shared_handler(|h| h.restart_requested.swap(false, Ordering::SeqCst))
    }

    /// `clap_host_latency.changed` calls so far: (inside `activate`, anywhere else).
    pub fn latency_changed_calls(&self) -> (usize, usize) {
        self.instance.access_shared_handler(|h| {
            (
                h.latency_changed_in_activate.load(Ordering::SeqCst),
                h.latency_changed_elsewhere.load(Ordering::SeqCst),
            )
        })
    }

    /// The CLAP id of the parameter shown as `name`.
    pub fn param_id(&mut self, name: &str) -> ClapId {
        let ext = self
            .instance
            .access_shared_handler(|h| *h.params.get().expect("initialized"))
            .expect("the plugin has the params extension");
        let handle = self.instance.plugin_handle();
        let mut buffer = ParamInfoBuffer::new();
        (0..ext.count(&handle))
            .find_map(|index| {
                let info = ext.get_info(&handle, index, &mut buffer)?;
                (info.name == name.as_bytes()).then_some(info.id)
            })
            .unwrap_or_else(|| panic!("no parameter named {name:?}"))
    }

    /// Activates at a sample rate and block size, starts processing on an audio thread.
    pub fn activate(&mut self, sample_rate: f64, max_block: u32) -> Processor {
        self.instance
            .access_shared_handler(|h| h.activating.store(true, Ordering::SeqCst));
        let stopped = self.instance.activate(
            |_, _| (),
            PluginAudioConfiguration {
                sample_rate,
                min_frames_count: 1,
                max_frames_count: max_block,
            },
        );
        self.instance
            .access_shared_handler(|h| h.activating.store(false, Ordering::SeqCst));
        let stopped = stopped.expect("activate");
        Processor {
            processor: Some(stopped),
            sample_rate,
        }
    }

    /// Deactivates.
    pub fn deactivate(&mut self, mut processor: Processor) {
        let stopped = processor.processor.take().expect("activated");
        self.instance.deactivate(stopped);
        self.pump();
    }

    /// Activates as a host that honours restart requests does: while the plugin asks for a
    /// restart during activation (or the main-thread callbacks it requests), deactivates and
    /// activates again. Returns the processor and the number of restarts (at most 5, else the
    /// plugin is stuck in a loop and this panics).
    pub fn activate_honouring_restarts(
        &mut self,
        sample_rate: f64,
        max_block: u32,
    ) -> (Processor, usize) {
        let mut processor = self.activate(sample_rate, max_block);
        for restarts in 0..=5 {
            self.pump();
            if !self.take_restart_request() {
                return (processor, restarts);
            }
            self.deactivate(processor);
            processor = self.activate(sample_rate, max_block);
        }
        panic!("the plugin keeps asking for a restart after every activation");
    }
}

/// State-JSON helpers.
pub fn set_param(state: &mut serde_json::Value, id: &str, value: serde_json::Value) {
    state["params"][id] = value;
}

/// Sets a persisted field (stored as a JSON string inside the state).
pub fn set_field(state: &mut serde_json::Value, key: &str, value: serde_json::Value) {
    state["fields"][key] = serde_json::Value::String(value.to_string());
}

/// An input event of a test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum In {
    /// Note on: key, velocity 0..1.
    NoteOn(u8, f64),
    /// Note off: key.
    NoteOff(u8),
    /// Raw 3-byte MIDI (CC, pitch bend...).
    Midi([u8; 3]),
    /// A parameter change: CLAP parameter id, plain value (bool 0/1, enum index).
    Param(ClapId, f64),
}

/// An output event, normalized for comparison.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Out {
    /// Note on: key, channel, velocity.
    NoteOn(u8, u8, f64),
    /// Note off: key, channel.
    NoteOff(u8, u8),
    /// Raw MIDI bytes.
    Midi([u8; 3]),
}

/// How the transport moves during a run.
#[derive(Clone, Copy, Debug)]
pub enum TransportPlan {
    /// No transport at all.
    None,
    /// Stopped at a position (seconds).
    Stopped(f64),
    /// Playing from `start_s`, optionally looping `[loop_start_s, loop_end_s)`.
    Playing {
        start_s: f64,
        loop_s: Option<(f64, f64)>,
    },
    /// Playing from `start_s`; at run sample `at` the position jumps to `to_s` (a seek).
    Jump { start_s: f64, at: u64, to_s: f64 },
}

/// What a run produced.
#[derive(Default)]
pub struct RunResult {
    /// Output events at absolute sample positions of the run.
    pub events: Vec<(u64, Out)>,
    /// Output audio, left channel.
    pub left: Vec<f32>,
    /// Output audio, right channel.
    pub right: Vec<f32>,
}

/// An active plugin's audio processor.
pub struct Processor {
    processor: Option<StoppedPluginAudioProcessor<TestHost>>,
    pub sample_rate: f64,
}

/// The test input signal: distinct, non-silent values per channel.
pub fn input_sample(channel: usize, n: u64) -> f32 {
    let phase = n as f32 * 0.01 + channel as f32;
    phase.sin() * 0.5
}

/// Asserts that the output audio is the test input delayed by exactly `delay` samples.
pub fn assert_audio_delayed(result: &RunResult, delay: u64, what: &str) {
    for (ch, out) in [&result.left, &result.right].into_iter().enumerate() {
        for (n, &s) in out.iter().enumerate() {
            let n = n as u64;
            let want = if n < delay {
                0.0
            } else {
                input_sample(ch, n - delay)
            };
            assert_eq!(s, want, "{what}: channel {ch} sample {n}");
        }
    }
}

impl Processor {
    /// Processes `total` samples in blocks of `block`, with `events` at absolute sample
    /// positions and the transport following `plan` (tempo 120, 4/4). Runs on its own thread,
    /// as a host's audio thread.
    pub fn run(
        &mut self,
        total: u64,
        block: u32,
        plan: TransportPlan,
        events: &[(u64, In)],
    ) -> RunResult {
        let stopped = self.processor.take().expect("activated");
        let sample_rate = self.sample_rate;
        let events = events.to_vec();
        let (stopped, result) = std::thread::scope(|s| {
            s.spawn(move || process_blocks(stopped, sample_rate, total, block, plan, &events))
                .join()
                .expect("audio thread panicked")
        });
        self.processor = Some(stopped);
        result
    }
}

fn transport_at(plan: TransportPlan, sample_rate: f64, run_pos: u64) -> Option<TransportEvent> {
    let (playing, position_s, loop_s) = match plan {
        TransportPlan::None => return None,
        TransportPlan::Stopped(at) => (false, at, None),
        TransportPlan::Playing { start_s, loop_s } => {
            let mut t = start_s + run_pos as f64 / sample_rate;
            if let Some((a, b)) = loop_s {
                if t >= b {
                    t = a + (t - a) % (b - a);
                }
            }
            (true, t, loop_s)
        }
        TransportPlan::Jump { start_s, at, to_s } => {
            let t = if run_pos < at {
                start_s + run_pos as f64 / sample_rate
            } else {
                to_s + (run_pos - at) as f64 / sample_rate
            };
            (true, t, None)
        }
    };
    // Positions on whole samples, as hosts keep them.
    let position_s = (position_s * sample_rate).round() / sample_rate;
    let tempo = 120.0;
    let beats = position_s * tempo / 60.0;
    let bar_start = (beats / 4.0).floor() * 4.0;
    let mut flags = TransportFlags::HAS_TEMPO
        | TransportFlags::HAS_BEATS_TIMELINE
        | TransportFlags::HAS_SECONDS_TIMELINE
        | TransportFlags::HAS_TIME_SIGNATURE;
    if playing {
        flags |= TransportFlags::IS_PLAYING;
    }
    let (loop_start, loop_end) = loop_s.unwrap_or((0.0, 0.0));
    if loop_s.is_some() {
        flags |= TransportFlags::IS_LOOP_ACTIVE;
    }
    Some(TransportEvent {
        header: EventHeader::new_core(0, EventFlags::empty()),
        flags,
        song_pos_beats: BeatTime::from_float(beats),
        song_pos_seconds: SecondsTime::from_float(position_s),
        tempo,
        tempo_inc: 0.0,
        loop_start_beats: BeatTime::from_float(loop_start * 2.0),
        loop_end_beats: BeatTime::from_float(loop_end * 2.0),
        loop_start_seconds: SecondsTime::from_float(loop_start),
        loop_end_seconds: SecondsTime::from_float(loop_end),
        bar_start: BeatTime::from_float(bar_start),
        bar_number: (bar_start / 4.0) as i32,
        time_signature_numerator: 4,
        time_signature_denominator: 4,
    })
}

fn process_blocks(
    stopped: StoppedPluginAudioProcessor<TestHost>,
    sample_rate: f64,
    total: u64,
    block: u32,
    plan: TransportPlan,
    events: &[(u64, In)],
) -> (StoppedPluginAudioProcessor<TestHost>, RunResult) {
    let mut processor = stopped.start_processing().expect("start processing");
    let block = block as usize;
    let mut input = [vec![0f32; block], vec![0f32; block]];
    let mut output = [vec![0f32; block], vec![0f32; block]];
    let mut input_ports = AudioPorts::with_capacity(2, 1);
    let mut output_ports = AudioPorts::with_capacity(2, 1);
    let mut in_events = EventBuffer::with_capacity(256);
    let mut out_events = EventBuffer::with_capacity(256);
    let mut result = RunResult {
        left: Vec::with_capacity(total as usize),
        right: Vec::with_capacity(total as usize),
        ..RunResult::default()
    };
    let mut next_event = 0;
    let mut pos = 0u64;
    while pos < total {
        let n = block.min((total - pos) as usize);
        for (ch, buf) in input.iter_mut().enumerate() {
            for (i, s) in buf[..n].iter_mut().enumerate() {
                *s = input_sample(ch, pos + i as u64);
            }
        }
        in_events.clear();
        out_events.clear();
        while next_event < events.len() && events[next_event].0 < pos + n as u64 {
            let (at, ev) = events[next_event];
            let t = (at - pos) as u32;
            match ev {
                In::NoteOn(key, vel) => in_events.push(&NoteOnEvent::new(
                    t,
                    Pckn::new(0u16, 0u16, key as u16, Match::All),
                    vel,
                )),
                In::NoteOff(key) => in_events.push(&NoteOffEvent::new(
                    t,
                    Pckn::new(0u16, 0u16, key as u16, Match::All),
                    0.0,
                )),
                In::Midi(bytes) => in_events.push(&MidiEvent::new(t, 0, bytes)),
                In::Param(id, value) => {
                    in_events.push(&ParamValueEvent::new(t, id, Pckn::match_all(), value))
                }
            }
            next_event += 1;
        }
        let transport = transport_at(plan, sample_rate, pos);
        {
            let (in_l, in_r) = input.split_at_mut(1);
            let (out_l, out_r) = output.split_at_mut(1);
            let inputs = input_ports.with_input_buffers([AudioPortBuffer {
                latency: 0,
                channels: AudioPortBufferType::f32_input_only(
                    [
                        InputChannel::variable(&mut in_l[0][..n]),
                        InputChannel::variable(&mut in_r[0][..n]),
                    ]
                    .into_iter(),
                ),
            }]);
            let mut outputs = output_ports.with_output_buffers([AudioPortBuffer {
                latency: 0,
                channels: AudioPortBufferType::f32_output_only(
                    [&mut out_l[0][..n], &mut out_r[0][..n]].into_iter(),
                ),
            }]);
            processor
                .process(
                    &inputs,
                    &mut outputs,
                    &in_events.as_input(),
                    &mut out_events.as_output(),
                    Some(pos),
                    transport.as_ref(),
                )
                .expect("process");
        }
        result.left.extend_from_slice(&output[0][..n]);
        result.right.extend_from_slice(&output[1][..n]);
        for event in out_events.iter() {
            let at = pos + event.header().time() as u64;
            if let Some(e) = event.as_event::<NoteOnEvent>() {
                let p = e.pckn();
                result.events.push((
                    at,
                    Out::NoteOn(key_of(p.key), key_of(p.channel), e.velocity()),
                ));
            } else if let Some(e) = event.as_event::<NoteOffEvent>() {
                let p = e.pckn();
                result
                    .events
                    .push((at, Out::NoteOff(key_of(p.key), key_of(p.channel))));
            } else if let Some(e) = event.as_event::<MidiEvent>() {
                result.events.push((at, Out::Midi(e.data())));
            }
        }
        pos += n as u64;
    }
    (processor.stop_processing(), result)
}

fn key_of(m: Match<u16>) -> u8 {
    m.into_specific().map_or(255, |v| v as u8)
}

/// One `PREFIX/skeleton` message as received.
#[derive(Clone, Debug)]
pub struct SkeletonFrame {
    /// The address prefix it came with (`/pianist` unless the instance was given another).
    pub prefix: String,
    pub frame_index: i32,
    pub time_s: f32,
    pub beats: f32,
    pub coords: Vec<f32>,
    /// Number of `PREFIX/joint/*` messages in the same bundle.
    pub joint_messages: usize,
    /// The `PREFIX/skeleton3d` message of the same bundle: its frame index and the 3-D body's
    /// joints `x y z` in metres (empty when the bundle had none).
    pub body3d_frame_index: Option<i32>,
    pub body_m: Vec<f32>,
}

/// One `PREFIX/status` message.
#[derive(Clone, Copy, Debug)]
pub struct StatusMessage {
    pub dropped: i32,
    pub sent: i32,
    pub latency_samples: i32,
}

/// Collects OSC frames on a loopback port.
pub struct OscListener {
    pub port: u16,
    frames: Arc<Mutex<Vec<SkeletonFrame>>>,
    statuses: Arc<Mutex<Vec<StatusMessage>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl OscListener {
    /// Binds 127.0.0.1 on a free port and starts receiving.
    pub fn start() -> OscListener {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let port = socket.local_addr().unwrap().port();
        let frames = Arc::new(Mutex::new(Vec::new()));
        let statuses = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (f, st, s) = (frames.clone(), statuses.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut buf = vec![0u8; 65536];
            while !s.load(Ordering::Relaxed) {
                let Ok(n) = socket.recv(&mut buf) else {
                    continue;
                };
                let Ok((_, packet)) = rosc::decoder::decode_udp(&buf[..n]) else {
                    panic!("undecodable OSC packet");
                };
                match packet {
                    OscPacket::Bundle(bundle) => {
                        let mut frame = None;
                        let mut joints = 0;
                        let mut body3d = None;
                        for p in bundle.content {
                            let OscPacket::Message(m) = p else { continue };
                            if let Some(prefix) = m.addr.strip_suffix("/skeleton") {
                                let mut parsed = parse_skeleton(&m.args);
                                parsed.prefix = prefix.to_owned();
                                frame = Some(parsed);
                            } else if m.addr.contains("/joint/") {
                                assert_eq!(m.args.len(), 2);
                                joints += 1;
                            } else if m.addr.ends_with("/skeleton3d") {
                                body3d = Some(parse_skeleton3d(&m.args));
                            }
                        }
                        if let Some(mut fr) = frame {
                            fr.joint_messages = joints;
                            if let Some((index, body_m)) = body3d {
                                fr.body3d_frame_index = Some(index);
                                fr.body_m = body_m;
                            }
                            f.lock().unwrap().push(fr);
                        }
                    }
                    OscPacket::Message(m) if m.addr.ends_with("/status") => {
                        let int = |i: usize| match m.args[i] {
                            OscType::Int(v) => v,
                            ref other => panic!("status arg {i} is {other:?}"),
                        };
                        st.lock().unwrap().push(StatusMessage {
                            dropped: int(0),
                            sent: int(1),
                            latency_samples: int(2),
                        });
                    }
                    _ => {}
                }
            }
        });
        OscListener {
            port,
            frames,
            statuses,
            stop,
            thread: Some(thread),
        }
    }

    /// `127.0.0.1:port`.
    pub fn target(&self) -> String {
        format!("127.0.0.1:{}", self.port)
    }

    /// Frames received so far.
    pub fn frames(&self) -> Vec<SkeletonFrame> {
        self.frames.lock().unwrap().clone()
    }

    /// Status messages received so far.
    pub fn statuses(&self) -> Vec<StatusMessage> {
        self.statuses.lock().unwrap().clone()
    }

    /// Waits until `done(statuses)` holds or the deadline passes; returns the statuses.
    pub fn wait_statuses(&self, done: impl Fn(&[StatusMessage]) -> bool) -> Vec<StatusMessage> {
        poll_until(|| self.statuses(), done)
    }

    /// Waits until `done(frames)` holds or the deadline passes; returns the frames.
    pub fn wait_for(&self, done: impl Fn(&[SkeletonFrame]) -> bool) -> Vec<SkeletonFrame> {
        poll_until(|| self.frames(), done)
    }

    /// Waits until no new frame arrived for a while (the worker has drained its queue).
    pub fn wait_quiet(&self) -> Vec<SkeletonFrame> {
        let start = Instant::now();
        let mut last = usize::MAX;
        let mut stable_since = Instant::now();
        loop {
            let n = self.frames.lock().unwrap().len();
            if n != last {
                last = n;
                stable_since = Instant::now();
            } else if stable_since.elapsed() > Duration::from_millis(1500)
                || start.elapsed() > DEADLINE
            {
                return self.frames();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for OscListener {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// `PREFIX/skeleton3d`: the frame index and the 36 coordinates.
fn parse_skeleton3d(args: &[OscType]) -> (i32, Vec<f32>) {
    assert_eq!(args.len(), 3 + 36, "PREFIX/skeleton3d has i f f + 12 x 3 f");
    let OscType::Int(frame_index) = args[0] else {
        panic!("frame index is not an int: {:?}", args[0])
    };
    let coords = args[3..]
        .iter()
        .map(|a| match a {
            OscType::Float(v) => *v,
            other => panic!("expected a float, got {other:?}"),
        })
        .collect();
    (frame_index, coords)
}

fn parse_skeleton(args: &[OscType]) -> SkeletonFrame {
    assert_eq!(args.len(), 19, "PREFIX/skeleton has i f f + 16 f");
    let OscType::Int(frame_index) = args[0] else {
        panic!("frame index is not an int: {:?}", args[0])
    };
    let float = |a: &OscType| match a {
        OscType::Float(v) => *v,
        other => panic!("expected a float, got {other:?}"),
    };
    SkeletonFrame {
        prefix: String::new(),
        frame_index,
        time_s: float(&args[1]),
        beats: float(&args[2]),
        coords: args[3..].iter().map(float).collect(),
        joint_messages: 0,
        body3d_frame_index: None,
        body_m: Vec::new(),
    }
}

/// Frames completed after `samples` samples from a frame boundary at `sample_rate`.
pub fn frames_in(samples: u64, sample_rate: f64) -> usize {
    (samples as f64 * 30.0 / sample_rate).floor() as usize
}

/// The plugin set up for a test: OSC to `osc`, a mode, optional extra state edits.
pub fn configured_plugin(
    osc: &OscListener,
    mode: &str,
    edit: impl FnOnce(&mut serde_json::Value),
) -> Plugin {
    let mut plugin = Plugin::load();
    let target = osc.target();
    let model = test_model_path().display().to_string();
    plugin.edit_state(|state| {
        set_param(state, "mode", serde_json::json!({ "string": mode }));
        set_field(state, "osc-target", serde_json::json!(target));
        set_field(state, "model-path", serde_json::json!(model));
        edit(state);
    });
    plugin
}

/// A freshly initialized (untrained) model file, written once per test binary with core's
/// model writer: the plugin loads it as a user-chosen model file, so the host tests run the
/// real network whatever model is embedded.
pub fn test_model_path() -> &'static Path {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        use pianist_core::network::file::PianistModel;
        use pianist_core::network::model::{default_device, ModelConfig};
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/host-tests");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("test-model-{}.safetensors", std::process::id()));
        PianistModel::new(ModelConfig::default(), &default_device())
            .save(&path)
            .expect("cannot write the test model");
        path
    })
}
