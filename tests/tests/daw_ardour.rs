//! A real DAW: Ardour 7 (Debian's `ardour`, its headless `ardour7-lua` on the Dummy audio
//! backend) loads the workspace's test build of the plugin as a VST3 bundle and plays a MIDI
//! track through it, in live, anticipation (with a score file) and procedural mode.
//!
//! Each mode is one test: a private HOME with the bundle in `~/.vst3`, Ardour's VST3 scanner,
//! then two `ardour7-lua` runs of `tests/daw/ardour_session.lua`. The first creates the session
//! (the note generator `tests/daw/smoke_notes.lua`, then the plugin, Mode set through Ardour's
//! parameter API) and saves it; the test writes the plugin's settings into the VST3 state that
//! Ardour saved (OSC to this test's own UDP port, the export path, the score or model file);
//! the second run loads the session, rolls the transport, stops it and waits for the export.
//! Checked: the frames received over UDP (every frame of the played stretch once, 1/30 s
//! apart, beats at 120 bpm, the pose at the playhead when the transport stopped), the mode's
//! latency as Ardour and the plugin report it, and the exported motion read back from disk
//! (frame count, indices, times, beats, the same poses as streamed, the model that made them).
//!
//! Skipped with a message when Ardour is not installed, unless `CI=true`: then it fails.
//! `PIANIST_DAW_TEST_VST3=DIR.vst3` tests that bundle (e.g. the release bundle) instead of the
//! test build. Every wait has a deadline; Ardour runs in its own process group, killed when a
//! test ends or fails.

// host_support loads the plugin library (an unsafe call), as in every host test.
#[allow(unsafe_code)]
mod host_support;

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};

use base64::Engine as _;
use pianist_core::io::motion::read_motion_json_with_source;
use rosc::{OscPacket, OscType};

/// Ardour's headless Lua session tool (Debian package `ardour`).
const LUA_TOOL: &str = "ardour7-lua";
/// Ardour's VST3 scanner, which writes the plugin cache the session reads.
const VST3_SCANNER: &str = "/usr/lib/ardour7/ardour-vst3-scanner";
/// Set to a `.vst3` bundle to test it instead of a bundle made from the test build.
const BUNDLE_ENV: &str = "PIANIST_DAW_TEST_VST3";
/// The bundle's name, as a user installs it.
const BUNDLE_NAME: &str = "Skeleton Pianist.vst3";
/// Transport time each mode plays, in seconds.
const PLAY_SECONDS: f64 = 5.0;
/// The session's sample rate.
const SAMPLE_RATE_HZ: f64 = 48_000.0;
/// Ardour's default tempo, in quarter notes per minute.
const TEMPO_BPM: f64 = 120.0;
/// Video frames per second of the plugin's stream.
const FPS: f64 = 30.0;
/// Live mode's latency in frames with smoothing on (the model's future half window + the
/// smoother's half width), as the plugin documents it.
const LIVE_LATENCY_FRAMES: f64 = 31.0;
/// Longest a session phase, the scanner or a wait may take before the test fails.
const PHASE_DEADLINE: Duration = Duration::from_secs(90);
/// Largest distance between the frame streamed when the stop was requested and where it
/// should be (the playhead, or one latency before it), in seconds: the worker's queue, the
/// UDP hop and the 10 ms poll of the session script.
const ALIGN_TOLERANCE_S: f64 = 0.15;

/// The plugin's mode under test, and what characterizes it.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    Live,
    Anticipation,
    Procedural,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Live => "live",
            Mode::Anticipation => "anticipation",
            Mode::Procedural => "procedural",
        }
    }

    /// The latency the plugin reports (delay compensation on, smoothing on).
    fn latency_samples(self) -> i64 {
        match self {
            Mode::Live => (LIVE_LATENCY_FRAMES * SAMPLE_RATE_HZ / FPS) as i64,
            Mode::Anticipation | Mode::Procedural => 0,
        }
    }
}

#[test]
fn ardour_plays_the_vst3_in_live_mode() {
    smoke(Mode::Live);
}

#[test]
fn ardour_plays_the_vst3_in_anticipation_mode_with_a_score() {
    smoke(Mode::Anticipation);
}

#[test]
fn ardour_plays_the_vst3_in_procedural_mode_without_a_model() {
    smoke(Mode::Procedural);
}

/// True when Ardour's tools are installed; panics under `CI=true` when they are not.
fn ardour_available() -> bool {
    let on_path = std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|d| d.join(LUA_TOOL).is_file()));
    if on_path && Path::new(VST3_SCANNER).is_file() {
        return true;
    }
    pianist_tests::skip_unless_ci(format!(
        "Ardour 7 is not installed ({LUA_TOOL} on PATH and {VST3_SCANNER}; Debian package \
         `ardour`, which .ci/run installs)"
    ));
    false
}

/// The plugin library to bundle: the test build (see `host_support`) or `PIANIST_DAW_TEST_VST3`.
fn plugin_library() -> PathBuf {
    match std::env::var_os(BUNDLE_ENV) {
        Some(bundle) => {
            let dir = Path::new(&bundle).join("Contents/x86_64-linux");
            std::fs::read_dir(&dir)
                .unwrap_or_else(|e| panic!("{BUNDLE_ENV}: {}: {e}", dir.display()))
                .flatten()
                .map(|e| e.path())
                .find(|p| p.extension().is_some_and(|e| e == "so"))
                .unwrap_or_else(|| panic!("{BUNDLE_ENV}: no .so in {}", dir.display()))
        }
        None => host_support::plugin_path().to_path_buf(),
    }
}

/// Lays out `DIR/Skeleton Pianist.vst3/Contents/x86_64-linux/Skeleton Pianist.so` around the
/// library (a copy) and returns the bundle.
fn make_bundle(library: &Path, dir: &Path) -> PathBuf {
    let bundle = dir.join(BUNDLE_NAME);
    let arch = bundle.join("Contents/x86_64-linux");
    std::fs::create_dir_all(&arch).unwrap();
    let so = arch.join("Skeleton Pianist.so");
    // A copy (not a hard link: Ardour then leaves the plugin out of its list).
    std::fs::copy(library, &so).expect("cannot copy the plugin library into the bundle");
    // Ardour trusts its VST3 cache only when the module is older, in whole seconds, than the
    // cache file: a module made in the same second as the scan is left out of the plugin list.
    let past = SystemTime::now() - Duration::from_secs(10);
    for path in [&so, &arch, &bundle.join("Contents"), &bundle] {
        std::fs::File::open(path)
            .and_then(|f| f.set_modified(past))
            .unwrap_or_else(|e| panic!("cannot set the time of {}: {e}", path.display()));
    }
    bundle
}

/// One `/pianist/skeleton` bundle as received, with its arrival time.
#[derive(Clone, Debug)]
struct Frame {
    index: i32,
    time_s: f64,
    beats: f64,
    coords: Vec<f32>,
    joint_messages: usize,
    /// The bundle's `/pianist/skeleton3d` had the same frame index and 12 finite joints.
    body3d: bool,
    arrived: Instant,
}

/// Frames and `/pianist/status` latencies received on a loopback UDP port of this test.
struct Listener {
    port: u16,
    frames: Arc<Mutex<Vec<Frame>>>,
    status_latencies: Arc<Mutex<Vec<(i32, i32)>>>,
    errors: Arc<Mutex<Vec<String>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Listener {
    fn start() -> Listener {
        let socket = UdpSocket::bind("127.0.0.1:0").expect("cannot bind a UDP port");
        socket
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let port = socket.local_addr().unwrap().port();
        let frames = Arc::new(Mutex::new(Vec::new()));
        let status_latencies = Arc::new(Mutex::new(Vec::new()));
        let errors = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (f, st, er, s) = (
            frames.clone(),
            status_latencies.clone(),
            errors.clone(),
            stop.clone(),
        );
        let thread = std::thread::spawn(move || {
            let mut buf = vec![0u8; 65536];
            while !s.load(Ordering::Relaxed) {
                let Ok(n) = socket.recv(&mut buf) else {
                    continue;
                };
                let arrived = Instant::now();
                match rosc::decoder::decode_udp(&buf[..n]) {
                    Ok((_, packet)) => match parse_packet(packet, arrived) {
                        Ok(Parsed::Frame(frame)) => f.lock().unwrap().push(frame),
                        Ok(Parsed::Status(dropped, latency)) => {
                            st.lock().unwrap().push((dropped, latency))
                        }
                        Ok(Parsed::Other) => {}
                        Err(e) => er.lock().unwrap().push(e),
                    },
                    Err(e) => er.lock().unwrap().push(format!("undecodable packet: {e}")),
                }
            }
        });
        Listener {
            port,
            frames,
            status_latencies,
            errors,
            stop,
            thread: Some(thread),
        }
    }

    /// Stops receiving and returns frames, `(dropped, latency_samples)` statuses and errors.
    fn finish(mut self) -> (Vec<Frame>, Vec<(i32, i32)>, Vec<String>) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.join().expect("the listener thread panicked");
        }
        fn take<T>(m: &Mutex<Vec<T>>) -> Vec<T> {
            std::mem::take(&mut *m.lock().unwrap())
        }
        (
            take(&self.frames),
            take(&self.status_latencies),
            take(&self.errors),
        )
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

enum Parsed {
    Frame(Frame),
    Status(i32, i32),
    Other,
}

fn parse_packet(packet: OscPacket, arrived: Instant) -> Result<Parsed, String> {
    match packet {
        OscPacket::Bundle(bundle) => {
            let mut frame = None;
            let mut joints = 0;
            let mut body3d_index = None;
            for p in bundle.content {
                let OscPacket::Message(m) = p else {
                    return Err("nested bundle".into());
                };
                if m.addr == "/pianist/skeleton" {
                    let float = |a: &OscType| match a {
                        OscType::Float(v) => Ok(*v),
                        other => Err(format!("/pianist/skeleton: {other:?} is not a float")),
                    };
                    let [OscType::Int(index), rest @ ..] = &m.args[..] else {
                        return Err(format!("/pianist/skeleton args {:?}", m.args));
                    };
                    if rest.len() != 18 {
                        return Err(format!("/pianist/skeleton has {} args", m.args.len()));
                    }
                    let values = rest.iter().map(float).collect::<Result<Vec<_>, _>>()?;
                    frame = Some(Frame {
                        index: *index,
                        time_s: values[0] as f64,
                        beats: values[1] as f64,
                        coords: values[2..].to_vec(),
                        joint_messages: 0,
                        body3d: false,
                        arrived,
                    });
                } else if m.addr.starts_with("/pianist/joint/") && m.args.len() == 2 {
                    joints += 1;
                } else if m.addr == "/pianist/skeleton3d" {
                    let finite = m.args[3..]
                        .iter()
                        .all(|a| matches!(a, OscType::Float(v) if v.is_finite()));
                    if let (true, 39, Some(OscType::Int(index))) =
                        (finite, m.args.len(), m.args.first())
                    {
                        body3d_index = Some(*index);
                    }
                }
            }
            let mut frame = frame.ok_or("a bundle without /pianist/skeleton")?;
            frame.joint_messages = joints;
            frame.body3d = body3d_index == Some(frame.index);
            Ok(Parsed::Frame(frame))
        }
        OscPacket::Message(m) if m.addr == "/pianist/status" => match m.args[..] {
            [OscType::Int(dropped), OscType::Int(_sent), OscType::Int(latency), ..] => {
                Ok(Parsed::Status(dropped, latency))
            }
            _ => Err(format!("/pianist/status args {:?}", m.args)),
        },
        OscPacket::Message(_) => Ok(Parsed::Other),
    }
}

/// A child process in its own process group: the group is killed when this is dropped, so a
/// failing or timed-out test leaves no Ardour (nor a scanner it started) behind.
struct Group {
    child: Child,
    /// The child has been waited for: its id (and group id) may belong to another process now.
    reaped: bool,
    lines: Arc<Mutex<Vec<(Instant, String)>>>,
    reader: Option<std::thread::JoinHandle<()>>,
}

impl Group {
    /// Starts `command` with stdout read line by line (each line timestamped on arrival) and
    /// stderr into `stderr_log`.
    fn spawn(mut command: Command, stderr_log: &Path) -> Group {
        let stderr = std::fs::File::create(stderr_log).unwrap();
        command
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(stderr)
            .process_group(0);
        let mut child = command
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {command:?}: {e}"));
        let stdout = child.stdout.take().unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let sink = lines.clone();
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                sink.lock().unwrap().push((Instant::now(), line));
            }
        });
        Group {
            child,
            reaped: false,
            lines,
            reader: Some(reader),
        }
    }

    /// Waits for the exit, at most `deadline`; returns the exit code (`None`: killed by a
    /// signal) or `Err` on timeout (the group is then killed).
    fn wait(&mut self, deadline: Duration) -> Result<Option<i32>, String> {
        let start = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                // Right after the exit the group id is still this group's (a process id is not
                // reused at once): end what the child left running (a scanner holding the pipe).
                self.kill_group();
                self.reaped = true;
                if let Some(reader) = self.reader.take() {
                    let _ = reader.join();
                }
                return Ok(status.code());
            }
            if start.elapsed() > deadline {
                self.kill_group();
                return Err(format!("did not finish within {} s", deadline.as_secs()));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    // Killing a process group has no safe std API.
    #[allow(unsafe_code)]
    fn kill_group(&mut self) {
        let pgid = self.child.id() as i32;
        // SAFETY: kill(2) on the process group this struct created; no memory is involved.
        unsafe {
            libc::kill(-pgid, libc::SIGKILL);
        }
    }

    fn lines(&self) -> Vec<(Instant, String)> {
        self.lines.lock().unwrap().clone()
    }
}

impl Drop for Group {
    fn drop(&mut self) {
        if !self.reaped {
            self.kill_group();
            let _ = self.child.wait();
        }
        if let Some(reader) = self.reader.take() {
            let _ = reader.join();
        }
    }
}

/// The `smoke: KEY=VALUE` results of a session run, with their arrival times.
struct Results {
    values: HashMap<String, (Instant, String)>,
    output: String,
}

impl Results {
    fn from_lines(lines: &[(Instant, String)], stderr_log: &Path) -> Results {
        let mut values = HashMap::new();
        let mut output = String::new();
        for (at, line) in lines {
            output.push_str(line);
            output.push('\n');
            if let Some((k, v)) = line.strip_prefix("smoke: ").and_then(|l| l.split_once('=')) {
                values.insert(k.to_owned(), (*at, v.to_owned()));
            }
        }
        let stderr = std::fs::read_to_string(stderr_log).unwrap_or_default();
        output.push_str(&stderr);
        Results { values, output }
    }

    fn get(&self, key: &str) -> &str {
        match self.values.get(key) {
            Some((_, v)) => v,
            None => panic!(
                "the session printed no {key}; its output ends:\n{}",
                tail(&self.output, 40)
            ),
        }
    }

    fn number(&self, key: &str) -> f64 {
        let v = self.get(key);
        v.parse()
            .unwrap_or_else(|_| panic!("{key}={v} is not a number"))
    }

    fn arrival(&self, key: &str) -> Instant {
        self.get(key);
        self.values[key].0
    }
}

fn tail(text: &str, lines: usize) -> String {
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// A private Ardour installation: HOME with the bundle and the note generator, scanned.
struct Workspace {
    dir: tempfile::TempDir,
    bundle: PathBuf,
}

impl Workspace {
    fn new(mode: Mode) -> Workspace {
        let target = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/daw-tests");
        std::fs::create_dir_all(&target).unwrap();
        // Without `..`: the scanner keys its cache by the module path as given, Ardour looks it
        // up by the resolved path, so a `..` in HOME leaves the plugin out of the list.
        let target = target
            .canonicalize()
            .unwrap_or_else(|e| panic!("{}: {e}", target.display()));
        let dir = tempfile::Builder::new()
            .prefix(&format!("ardour-{}-", mode.name()))
            .tempdir_in(&target)
            .unwrap();
        let home = dir.path().join("home");
        for sub in [".vst3", ".config/ardour7/scripts", ".cache", ".local/share"] {
            std::fs::create_dir_all(home.join(sub)).unwrap();
        }
        std::fs::copy(
            daw_dir().join("smoke_notes.lua"),
            home.join(".config/ardour7/scripts/smoke_notes.lua"),
        )
        .unwrap();
        let bundle = make_bundle(&plugin_library(), &home.join(".vst3"));
        let ws = Workspace { dir, bundle };
        let mut scan = ws.command(VST3_SCANNER);
        scan.env("LD_LIBRARY_PATH", "/usr/lib/ardour7")
            .arg("-f")
            .arg(&ws.bundle);
        let log = ws.path("scan.log");
        let mut group = Group::spawn(scan, &log);
        let code = group.wait(PHASE_DEADLINE);
        let results = Results::from_lines(&group.lines(), &log);
        assert_eq!(
            code,
            Ok(Some(0)),
            "ardour-vst3-scanner failed:\n{}",
            tail(&results.output, 30)
        );
        let cache = home.join(".cache/ardour7/vst");
        let cached = std::fs::read_dir(&cache)
            .map(|d| {
                d.flatten()
                    .any(|e| e.path().extension().is_some_and(|x| x == "v3i"))
            })
            .unwrap_or(false);
        assert!(
            cached,
            "the scanner wrote no .v3i cache in {}:\n{}",
            cache.display(),
            tail(&results.output, 30)
        );
        ws
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
}

impl Drop for Workspace {
    /// A failing test keeps its work folder (HOME, session, logs) for inspection.
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.dir.disable_cleanup(true);
            eprintln!("kept the Ardour work folder {}", self.dir.path().display());
        }
    }
}

impl Workspace {
    /// A command with this HOME and XDG folders, run in the work folder.
    fn command(&self, program: &str) -> Command {
        let home = self.path("home");
        let mut command = Command::new(program);
        command
            .current_dir(self.dir.path())
            .env("HOME", &home)
            .env("XDG_CONFIG_HOME", home.join(".config"))
            .env("XDG_CACHE_HOME", home.join(".cache"))
            .env("XDG_DATA_HOME", home.join(".local/share"));
        command
    }

    /// Runs one phase of `ardour_session.lua`; panics with its output when it fails.
    fn session(&self, phase: &str, mode: Mode, env: &[(&str, String)]) -> Results {
        let mut command = self.command(LUA_TOOL);
        command
            .arg("-X")
            .arg(daw_dir().join("ardour_session.lua"))
            .env("SMOKE_PHASE", phase)
            .env("SMOKE_MODE", mode.name())
            .env("SMOKE_SESSION_DIR", self.path("session"))
            .env("SMOKE_BUNDLE_DIR", &self.bundle);
        for (k, v) in env {
            command.env(k, v);
        }
        let log = self.path(&format!("{phase}.stderr.log"));
        let mut group = Group::spawn(command, &log);
        let code = group.wait(PHASE_DEADLINE);
        let results = Results::from_lines(&group.lines(), &log);
        let error = results.values.get("error").map(|(_, e)| e.clone());
        assert!(
            code == Ok(Some(0)) && error.is_none(),
            "Ardour's {phase} phase ({}) failed: {:?}, error {:?}; output ends:\n{}",
            mode.name(),
            code,
            error,
            tail(&results.output, 40)
        );
        results
    }
}

fn daw_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("daw")
}

/// The notes of `tests/daw/smoke_notes.lua` as a score: right hand every 1/8 s (0.1 s long),
/// left hand on every fourth (0.2 s long), for `seconds`.
fn generator_score(seconds: f64) -> pianist_core::synthesis::compose::Composition {
    use pianist_core::input::midi::Note;
    const RIGHT: [u8; 12] = [60, 64, 67, 72, 76, 79, 84, 79, 76, 72, 67, 64];
    const LEFT: [u8; 4] = [36, 43, 48, 43];
    let mut notes = Vec::new();
    let steps = (seconds * 8.0) as usize;
    for k in 0..steps {
        let onset_s = k as f64 / 8.0;
        notes.push(Note {
            onset_s,
            offset_s: onset_s + 0.1,
            pitch: RIGHT[k % RIGHT.len()],
            velocity: 70 + (k % 4) as u8 * 10,
            channel: 0,
            track: 0,
        });
        if k % 4 == 0 {
            notes.push(Note {
                onset_s,
                offset_s: onset_s + 0.2,
                pitch: LEFT[(k / 4) % LEFT.len()],
                velocity: 80,
                channel: 0,
                track: 1,
            });
        }
    }
    notes.sort_by(|a, b| a.onset_s.total_cmp(&b.onset_s));
    pianist_core::synthesis::compose::Composition {
        notes,
        sustain: Vec::new(),
        beats: Vec::new(),
        meter: pianist_core::input::metric::Meter {
            numerator: 4,
            denominator: 4,
        },
        bpm: TEMPO_BPM,
        duration_s: seconds,
    }
}

/// Rewrites the plugin's saved state in the session file: `edit` changes the nice-plug state
/// JSON (`params` and `fields`) inside Ardour's base64 VST3 chunk.
fn edit_saved_state(session_file: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let xml = std::fs::read_to_string(session_file)
        .unwrap_or_else(|e| panic!("{}: {e}", session_file.display()));
    let (start, end, chunk) = vst3_chunk(&xml).unwrap_or_else(|| {
        panic!(
            "no Skeleton Pianist VST3 state in {}",
            session_file.display()
        )
    });
    let mut state = state_json(&chunk);
    edit(&mut state);
    let json = serde_json::to_vec(&state).unwrap();
    let chunk = replace_component_state(&chunk, &json);
    let encoded = base64::engine::general_purpose::STANDARD.encode(chunk);
    let edited = format!("{}{}{}", &xml[..start], encoded, &xml[end..]);
    std::fs::write(session_file, edited).unwrap();
}

/// The base64 text of the Skeleton Pianist's `<chunk>` in a session file: byte range and the
/// decoded chunk.
fn vst3_chunk(xml: &str) -> Option<(usize, usize, Vec<u8>)> {
    let processor = xml.find("name=\"Skeleton Pianist\"")?;
    let open = processor + xml[processor..].find("<chunk>")? + "<chunk>".len();
    let close = open + xml[open..].find("</chunk>")?;
    let text: String = xml[open..close].split_whitespace().collect();
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(text)
        .ok()?;
    Some((open, close, bytes))
}

/// Ardour's VST3 state chunk (the layout of a `.vstpreset`): a 48-byte header ("VST3", version,
/// the class id in 32 ASCII hex digits, the offset of the chunk list), the chunks, and the list
/// ("List", a count, then id, offset and size of each chunk; little-endian).
const VST3_HEADER_BYTES: usize = 48;
const LIST_OFFSET_POS: usize = 40;

fn read_i64(bytes: &[u8], at: usize) -> usize {
    i64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize
}

/// The component state ("Comp", nice-plug's JSON) of a chunk.
fn state_json(chunk: &[u8]) -> serde_json::Value {
    assert_eq!(&chunk[..4], b"VST3", "not a VST3 state chunk");
    let list = read_i64(chunk, LIST_OFFSET_POS);
    assert_eq!(&chunk[list..list + 4], b"List", "no chunk list at {list}");
    let count = i32::from_le_bytes(chunk[list + 4..list + 8].try_into().unwrap()) as usize;
    for i in 0..count {
        let entry = list + 8 + i * 20;
        if &chunk[entry..entry + 4] == b"Comp" {
            let offset = read_i64(chunk, entry + 4);
            let size = read_i64(chunk, entry + 12);
            return serde_json::from_slice(&chunk[offset..offset + size])
                .expect("the component state is nice-plug's JSON");
        }
    }
    panic!("no component state in the VST3 chunk");
}

/// The chunk with its component state replaced by `json`, in the layout Ardour writes: the
/// header, each chunk in its order (the new state in place of the old), then the list.
fn replace_component_state(chunk: &[u8], json: &[u8]) -> Vec<u8> {
    let list = read_i64(chunk, LIST_OFFSET_POS);
    let count = i32::from_le_bytes(chunk[list + 4..list + 8].try_into().unwrap()) as usize;
    let mut out = chunk[..VST3_HEADER_BYTES].to_vec();
    let mut entries = Vec::new();
    for i in 0..count {
        let entry = list + 8 + i * 20;
        let id: [u8; 4] = chunk[entry..entry + 4].try_into().unwrap();
        let (offset, size) = (read_i64(chunk, entry + 4), read_i64(chunk, entry + 12));
        let data = if &id == b"Comp" {
            json
        } else {
            &chunk[offset..offset + size]
        };
        entries.push((id, out.len(), data.len()));
        out.extend_from_slice(data);
    }
    let list_at = out.len();
    out[LIST_OFFSET_POS..LIST_OFFSET_POS + 8].copy_from_slice(&(list_at as i64).to_le_bytes());
    out.extend_from_slice(b"List");
    out.extend_from_slice(&(count as i32).to_le_bytes());
    for (id, offset, size) in entries {
        out.extend_from_slice(&id);
        out.extend_from_slice(&(offset as i64).to_le_bytes());
        out.extend_from_slice(&(size as i64).to_le_bytes());
    }
    out
}

/// Sets a persisted field of the plugin (stored as a JSON string inside the state).
fn set_field(state: &mut serde_json::Value, key: &str, value: serde_json::Value) {
    state["fields"][key] = serde_json::Value::String(value.to_string());
}

#[derive(Debug)]
struct SmokeLine {
    frames: usize,
    max_dt_err_s: f64,
    max_beat_err: f64,
    align_s: f64,
    expected_align_s: f64,
    latency_samples: i64,
    exported: usize,
}

fn smoke(mode: Mode) {
    if !ardour_available() {
        return;
    }
    // One Ardour at a time: the plugin's worker must keep up with 30 frames/s on 2 cores.
    static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let started = Instant::now();
    let ws = Workspace::new(mode);
    let listener = Listener::start();
    ws.session(
        "prepare",
        mode,
        &[("SMOKE_SECONDS", PLAY_SECONDS.to_string())],
    );

    let export = ws.path("export.json");
    let score = ws.path("score.mid");
    let missing_model = ws.path("no-such-model.safetensors");
    if mode == Mode::Anticipation {
        std::fs::write(
            &score,
            pianist_core::synthesis::compose::to_midi_bytes(&generator_score(PLAY_SECONDS + 2.0)),
        )
        .unwrap();
    }
    let target = format!("127.0.0.1:{}", listener.port);
    edit_saved_state(&ws.path("session/smoke.ardour"), |state| {
        // Ardour 7 restores a VST3 plugin's parameters from this state: it sets the `<Port>`
        // values of its own XML first, then loads the chunk and takes the plugin's values from
        // it (a chunk with another Mode wins; the play phase checks the Mode restored). So the
        // Mode set through Ardour's parameter API must have reached the plugin before the save.
        assert_eq!(
            state["params"]["mode"],
            serde_json::json!({ "string": mode.name() }),
            "the Mode set through Ardour is not in the plugin's saved state"
        );
        set_field(state, "osc-target", serde_json::json!(target));
        set_field(
            state,
            "export-path",
            serde_json::json!(export.display().to_string()),
        );
        set_field(state, "export-on-stop", serde_json::json!(true));
        match mode {
            Mode::Live => {}
            Mode::Anticipation => set_field(
                state,
                "score-path",
                serde_json::json!(score.display().to_string()),
            ),
            // Procedural mode needs no model: point it at one that does not exist.
            Mode::Procedural => set_field(
                state,
                "model-path",
                serde_json::json!(missing_model.display().to_string()),
            ),
        }
    });

    let play = ws.session(
        "play",
        mode,
        &[
            ("SMOKE_SECONDS", PLAY_SECONDS.to_string()),
            ("SMOKE_WAIT_FILE", export.display().to_string()),
            ("SMOKE_WAIT_SECONDS", "30".into()),
        ],
    );
    let (frames, statuses, errors) = listener.finish();
    let line = check(mode, &play, &frames, &statuses, &errors, &export, &score);
    println!(
        "ardour smoke {}: PASS: {} frames over UDP, dt err max {:.1e} s, beat err max {:.1e}, \
         frame at stop - playhead {:+.3} s (expected {:+.3} s), latency {} samples, export {} \
         frames read back; {:.1} s",
        mode.name(),
        line.frames,
        line.max_dt_err_s,
        line.max_beat_err,
        line.align_s,
        line.expected_align_s,
        line.latency_samples,
        line.exported,
        started.elapsed().as_secs_f64()
    );
}

fn check(
    mode: Mode,
    play: &Results,
    frames: &[Frame],
    statuses: &[(i32, i32)],
    errors: &[String],
    export: &Path,
    score: &Path,
) -> SmokeLine {
    let name = mode.name();
    assert!(errors.is_empty(), "{name}: bad OSC packets: {errors:?}");
    assert_eq!(play.number("sample_rate"), SAMPLE_RATE_HZ);

    // Latency: what Ardour uses for delay compensation and what the plugin says it reports.
    let latency_samples = play.number("latency_samples") as i64;
    assert_eq!(
        latency_samples,
        mode.latency_samples(),
        "{name}: Ardour's latency of the plugin"
    );
    assert_eq!(
        play.number("mode_param"),
        [Mode::Live, Mode::Anticipation, Mode::Procedural]
            .iter()
            .position(|&m| m == mode)
            .unwrap() as f64,
        "{name}: the Mode Ardour restored"
    );
    assert!(!statuses.is_empty(), "{name}: no /pianist/status message");
    // Before the worker has built the mode's engine the plugin may still report the default
    // (live) latency; from the first status with the mode's latency on, every one has it.
    let settled = statuses
        .iter()
        .position(|&(_, latency)| latency as i64 == mode.latency_samples())
        .unwrap_or_else(|| panic!("{name}: no status with the mode's latency: {statuses:?}"));
    assert!(
        statuses[..settled]
            .iter()
            .all(|&(_, latency)| latency as i64 == Mode::Live.latency_samples())
            && statuses[settled..]
                .iter()
                .all(|&(_, latency)| latency as i64 == mode.latency_samples())
            && statuses.iter().all(|&(dropped, _)| dropped == 0),
        "{name}: statuses (dropped, latency) {statuses:?}"
    );

    // The export, read back from disk: the frames recorded while the transport played.
    let (clip, source) = read_motion_json_with_source(export)
        .unwrap_or_else(|e| panic!("{name}: cannot read the export back: {e}"));
    let source = source.unwrap_or_else(|| panic!("{name}: the export names no source"));
    let stopped_at_s = play.number("stopped_at_seconds");
    assert!(
        stopped_at_s >= PLAY_SECONDS - 0.1,
        "{name}: stopped at {stopped_at_s} s"
    );
    // Frames up to the stop; the first is where the plugin's timeline started: Ardour pre-rolls
    // the plugin's latency before the playhead leaves 0 (live: one latency before 0).
    let end = (stopped_at_s * FPS).floor() as i64;
    let first = clip
        .frames
        .first()
        .unwrap_or_else(|| panic!("{name}: the export is empty"))
        .index;
    let latency_frames = (mode.latency_samples() as f64 * FPS / SAMPLE_RATE_HZ).round() as i64;
    assert!(
        (-latency_frames - 2..=-latency_frames).contains(&first),
        "{name}: the played stretch starts at frame {first}, expected one latency \
         ({latency_frames} frames) before 0 (Ardour's pre-roll)"
    );

    // The stream: the run of frames from `first` (the frames of the plugin's free-running
    // clock before the roll have other indices), every frame to the stop once, in order.
    let start = frames
        .iter()
        .rposition(|f| f.index as i64 == first)
        .unwrap_or_else(|| panic!("{name}: no frame {first} among {} frames", frames.len()));
    let run: Vec<&Frame> = frames[start..]
        .iter()
        .take_while(|f| (f.index as i64) < end)
        .collect();
    let indices: Vec<i64> = run.iter().map(|f| f.index as i64).collect();
    let expected: Vec<i64> = (first..end).collect();
    assert_eq!(
        indices, expected,
        "{name}: every frame of the played stretch (to {stopped_at_s} s) once, in order"
    );
    let mut max_dt_err_s = 0.0f64;
    let mut max_beat_err = 0.0f64;
    for (i, f) in run.iter().enumerate() {
        let dt = f.time_s - f.index as f64 / FPS;
        max_dt_err_s = max_dt_err_s.max(dt.abs());
        max_beat_err = max_beat_err.max((f.beats - f.time_s * TEMPO_BPM / 60.0).abs());
        assert_eq!(f.joint_messages, 8, "{name}: frame {i}: joint messages");
        assert!(
            f.body3d,
            "{name}: frame {i}: no matching /pianist/skeleton3d"
        );
        assert!(
            f.coords
                .iter()
                .all(|v| v.is_finite() && (0.0..=1.0).contains(v)),
            "{name}: frame {i}: coordinates {:?}",
            f.coords
        );
    }
    assert!(
        max_dt_err_s < 1e-3,
        "{name}: frame times off the 30 fps grid by {max_dt_err_s} s"
    );
    assert!(
        max_beat_err < 1e-3,
        "{name}: beats off 120 bpm by {max_beat_err}"
    );
    let motion = (0..16)
        .map(|k| {
            let (lo, hi) = run.iter().fold((f32::MAX, f32::MIN), |(lo, hi), f| {
                (lo.min(f.coords[k]), hi.max(f.coords[k]))
            });
            hi - lo
        })
        .fold(0.0f32, f32::max);
    assert!(
        motion > 1e-3,
        "{name}: the skeleton did not move ({motion})"
    );

    // When the stop was requested, the newest frame is at the playhead (no latency) or one
    // latency before it (live: the pose of a frame comes out once its future has been played).
    let stop_at = play.arrival("stop_requested");
    let playhead_s = play.number("transport_seconds_at_stop");
    let at_stop = run
        .iter()
        .rfind(|f| f.arrived <= stop_at)
        .unwrap_or_else(|| panic!("{name}: no frame had arrived when the stop was requested"));
    let align_s = at_stop.time_s - playhead_s;
    let expected_align_s = -(mode.latency_samples() as f64) / SAMPLE_RATE_HZ;
    assert!(
        (align_s - expected_align_s).abs() < ALIGN_TOLERANCE_S,
        "{name}: the frame streamed at the stop is at {align_s:+.3} s from the playhead, \
         expected {expected_align_s:+.3} s"
    );

    // The export holds the same frames as streamed.
    assert_eq!(
        clip.frames.len(),
        run.len(),
        "{name}: exported frames for the played stretch"
    );
    let plane = clip
        .image_plane
        .unwrap_or_else(|| panic!("{name}: the export has no image plane"));
    for (i, f) in clip.frames.iter().enumerate() {
        assert_eq!(f.index, first + i as i64, "{name}: exported frame index");
        assert!(
            (f.time_s - f.index as f64 / FPS).abs() < 1e-9,
            "{name}: exported frame {i} at {} s",
            f.time_s
        );
        let beat = f
            .beat
            .unwrap_or_else(|| panic!("{name}: frame {i} has no beat"));
        // Ardour's musical position, as streamed (a few samples off the frame's time).
        assert!(
            (beat - f.time_s * TEMPO_BPM / 60.0).abs() < 1e-3 && (beat - run[i].beats).abs() < 1e-4,
            "{name}: exported frame {i} beat {beat}, streamed {}",
            run[i].beats
        );
        assert!(
            f.all_valid(),
            "{name}: exported frame {i} has invalid joints"
        );
        let unit = plane.to_unit(&f.pose);
        let streamed = &run[i].coords;
        for (j, xy) in unit.joints.iter().enumerate() {
            for c in 0..2 {
                assert!(
                    (xy[c] - streamed[2 * j + c]).abs() < 1e-4,
                    "{name}: frame {i} joint {j}: exported {} vs streamed {}",
                    xy[c],
                    streamed[2 * j + c]
                );
            }
        }
    }
    let model = source.model.as_deref().unwrap_or("");
    match mode {
        Mode::Live => {
            assert_eq!(
                model, "embedded default model",
                "{name}: the export's model"
            );
            assert_eq!(source.midi, None);
        }
        Mode::Anticipation => {
            assert_eq!(
                model, "embedded default model",
                "{name}: the export's model"
            );
            assert_eq!(source.midi.as_deref(), Some(&*score.display().to_string()));
        }
        Mode::Procedural => {
            assert_eq!(
                model, "procedural performer",
                "{name}: procedural mode uses no model (its model file does not exist)"
            );
        }
    }
    SmokeLine {
        frames: run.len(),
        max_dt_err_s,
        max_beat_err,
        align_s,
        expected_align_s,
        latency_samples,
        exported: clip.frames.len(),
    }
}
