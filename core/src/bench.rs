//! The project's performance benchmark (`pianist bench`): the same measurements, under the same
//! JSON keys, as `shared/bench/torch_ref.py`, plus burn's numbers for comparison.
//!
//! Inputs follow torch_ref: the default network with random weights, piano rolls with 5 % of
//! the cells set (random frames with 6 or 7 keys down), a 5400-frame (3-minute) piece offline,
//! 16 chunks of 64 frames for training (`train::train` itself, on its training device: Flex in
//! the default build). Times are wall clock.
//!
//! NOTE: training runs on one thread without a thread pool. burn-flex 0.22.1 parallelizes
//! only behind its optional `rayon` feature (gemm's `Parallelism::Rayon` for large products,
//! `par_iter` in pooling and reductions), which burn's `flex` feature does not enable
//! (burn-flex has no rayon dependency in Cargo.lock), and burn-ndarray's matrixmultiply has no
//! threading either. `train_cpu_per_wall` (process CPU time over wall time while training, ~1
//! on one thread) checks this on every run.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use serde_json::json;

use crate::input::frames::FrameInput;
use crate::input::metric::MetricClass;
use crate::input::window::{FrameRing, MetricMode, METRIC_LEN, ROLL_LEN};
use crate::network::fast::{generate_raw_threads, FastNet, FastStream};
use crate::network::file::PianistModel;
use crate::network::model::{default_device, metric_tensor, roll_tensor, to_vec, ModelConfig};
use crate::skeleton::{Pose, JOINT_COUNT, POSE_VALUES};
use crate::training::train::{train, Recording, TrainConfig, TrainEvent};

/// What [`run_bench`] measures and how long.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchOptions {
    /// Timed streaming steps of the fast path (after 300 untimed ones).
    pub stream_steps: usize,
    /// Frames of the offline piece (torch_ref: 5400).
    pub offline_frames: usize,
    /// Offline passes; the median is reported.
    pub offline_runs: usize,
    /// Threads of `offline_frames_per_s_all_threads` (0 = every available core).
    pub threads_all: usize,
    /// Timed burn streaming steps (0 skips `burn_stream_step_us`).
    pub burn_stream_steps: usize,
    /// Frames of burn's offline pass (0 skips `burn_offline_frames_per_s`).
    pub burn_offline_frames: usize,
    /// Timed steps of `train::train`, 16 chunks of 64 frames each, after one warm-up step (0
    /// skips `train_frames_per_s`).
    pub train_steps: usize,
    /// Seed of the random piece.
    pub seed: u64,
    /// `peak_rss_mb`: the `pianist` executable to run `generate` with, and the MIDI file
    /// (`None` skips the measurement).
    pub rss_generate: Option<(PathBuf, PathBuf)>,
}

/// The longest reference piece, relative to the shared data directory: the longest ASAP
/// performance (Liszt's Sonata, Dvorkine03: 29 minutes, 52,755 frames); the authors' four
/// 2019 examples are all much shorter.
pub const LONGEST_REFERENCE_PIECE: &str = "asap/Liszt/Sonata/Dvorkine03.mid";

/// Where [`LONGEST_REFERENCE_PIECE`] is in a checkout beside the shared data (`../shared`).
pub fn default_rss_midi() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(LONGEST_REFERENCE_PIECE)
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions {
            stream_steps: 5000,
            offline_frames: 5400,
            offline_runs: 3,
            threads_all: 0,
            burn_stream_steps: 30,
            burn_offline_frames: 256,
            train_steps: 5,
            seed: 1,
            rss_generate: None,
        }
    }
}

/// Frames with about 5 % of the piano roll set and random beats.
fn bench_piece(frames: usize, seed: u64) -> Vec<FrameInput> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    (0..frames)
        .map(|_| {
            let mut f = FrameInput::default();
            while f.keys_down.len() < 6 + (next() % 2) as usize {
                f.keys_down.insert((next() % 128) as u8);
            }
            f.metric = [
                MetricClass::Downbeat,
                MetricClass::Beat,
                MetricClass::NoBeat,
            ][(next() % 3) as usize];
            f
        })
        .collect()
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Runs the benchmark and returns its JSON object: `stream_step_us`,
/// `stream_anticipation_step_us` (the score agrees with the performance),
/// `stream_anticipation_diverging_step_us` (it never does), `offline_frames_per_s`, `offline_frames_per_s_all_threads`,
/// `train_frames_per_s` (with `train_cpu_per_wall` and `train_backend`), `burn_stream_step_us`,
/// `burn_offline_frames_per_s`, `peak_rss_mb` (with `peak_rss_midi` and `peak_rss_frames`, when
/// [`BenchOptions::rss_generate`] is set; measured first, `peak_rss_floor_mb` is this process's
/// peak at the spawn, which bounds it from below) and the context (`threads`, `threads_all`, `params`).
pub fn run_bench(options: &BenchOptions) -> serde_json::Value {
    let mut result = json!({});
    // Memory first: a child's peak resident set includes its parent's at the spawn (Linux
    // folds the pre-exec image's high-water mark into it), so the child runs while this
    // process is still small; `peak_rss_floor_mb` is that floor.
    if let Some((exe, midi)) = &options.rss_generate {
        result["peak_rss_midi"] = json!(midi.display().to_string());
        if let Some(kb) = rusage::max_rss_kb(rusage::SELF) {
            result["peak_rss_floor_mb"] = json!(kb as f64 / 1024.0);
        }
        match generate_peak_rss_mb(exe, midi) {
            Ok((mb, frames)) => {
                result["peak_rss_mb"] = json!(mb);
                result["peak_rss_frames"] = json!(frames);
            }
            Err(why) => {
                eprintln!("peak_rss_mb: {why}");
                result["peak_rss_mb"] = serde_json::Value::Null;
            }
        }
    }
    let device = default_device();
    let model = PianistModel::new(ModelConfig::default(), &device);
    let net =
        Arc::new(FastNet::from_model(&model).expect("the default model runs on the fast path"));
    let threads_all = match options.threads_all {
        0 => std::thread::available_parallelism().map_or(1, usize::from),
        n => n,
    };
    let piece = bench_piece(
        options
            .offline_frames
            .max(options.stream_steps + 300)
            .max(64),
        options.seed,
    );
    result["threads"] = json!(1);
    result["threads_all"] = json!(threads_all);
    result["params"] = json!(model.parameter_count());

    // Streaming: one frame per call, carrying the LSTM state, as the live engine.
    let mut stream = FastStream::new(net.clone());
    let mut frames = piece.iter().cycle();
    let mut sink = 0.0f32;
    for frame in frames.by_ref().take(300) {
        sink += stream.push(frame, MetricMode::On)[0];
    }
    let started = Instant::now();
    for frame in frames.by_ref().take(options.stream_steps) {
        sink += stream.push(frame, MetricMode::On)[0];
    }
    result["stream_step_us"] =
        json!(started.elapsed().as_secs_f64() * 1e6 / options.stream_steps.max(1) as f64);
    // Anticipation: the played frame plus the score's 31 next frames, 2 frames ahead.
    let steps = options.stream_steps.min(piece.len().saturating_sub(40));
    let started = Instant::now();
    for i in 0..steps {
        stream.push_frame(&piece[i]);
        sink += stream.step_ahead(&piece[i + 1..i + 32], 2, MetricMode::On)[0];
    }
    result["stream_anticipation_step_us"] =
        json!(started.elapsed().as_secs_f64() * 1e6 / steps.max(1) as f64);
    // The worst case: a score that never agrees with what is then played.
    let other = bench_piece(piece.len(), options.seed + 1);
    let started = Instant::now();
    for i in 0..steps {
        stream.push_frame(&piece[i]);
        sink += stream.step_ahead(&other[i + 1..i + 32], 2, MetricMode::On)[0];
    }
    result["stream_anticipation_diverging_step_us"] =
        json!(started.elapsed().as_secs_f64() * 1e6 / steps.max(1) as f64);

    // Offline: a whole piece, one thread and all threads.
    let offline = &piece[..options.offline_frames];
    let _ = generate_raw_threads(
        &net,
        &offline[..offline.len().min(300)],
        0..offline.len().min(300),
        MetricMode::On,
        1,
    );
    for (key, threads) in [
        ("offline_frames_per_s", 1),
        ("offline_frames_per_s_all_threads", threads_all),
    ] {
        let rates = (0..options.offline_runs.max(1))
            .map(|_| {
                let started = Instant::now();
                let poses =
                    generate_raw_threads(&net, offline, 0..offline.len(), MetricMode::On, threads);
                sink += poses.last().map_or(0.0, |p| p.joints[0][0]);
                offline.len() as f64 / started.elapsed().as_secs_f64()
            })
            .collect();
        result[key] = json!(median(rates));
    }

    // burn for comparison: streaming step and batched offline pass.
    if options.burn_stream_steps > 0 {
        let mut ring = FrameRing::default();
        let (mut roll, mut metric) = (vec![0.0; ROLL_LEN], vec![0.0; METRIC_LEN]);
        let mut state = None;
        let mut elapsed = 0.0;
        for (i, frame) in piece.iter().take(options.burn_stream_steps + 3).enumerate() {
            ring.push(frame);
            ring.window(MetricMode::On, &mut roll, &mut metric);
            let started = Instant::now();
            let (out, s) = model.net.step(
                roll_tensor(roll.clone(), 1, 1, &device),
                metric_tensor(metric.clone(), 1, &device),
                state.take(),
            );
            state = Some(s);
            sink += to_vec(out)[0];
            if i >= 3 {
                elapsed += started.elapsed().as_secs_f64();
            }
        }
        result["burn_stream_step_us"] = json!(elapsed * 1e6 / options.burn_stream_steps as f64);
    }
    if options.burn_offline_frames > 0 {
        let n = options.burn_offline_frames.min(piece.len());
        let options = crate::generate::GenerateOptions {
            smooth: false,
            ..Default::default()
        };
        let started = Instant::now();
        let poses = crate::generate::run_model_burn(&model, &piece[..n], 0..n, &options);
        sink += poses.last().map_or(0.0, |p| p.joints[0][0]);
        result["burn_offline_frames_per_s"] = json!(n as f64 / started.elapsed().as_secs_f64());
    }

    // Training: `train::train` on 16 streams, steps of 16 chunks of 64 frames.
    if options.train_steps > 0 {
        let (wall, cpu) = (Instant::now(), rusage::cpu_seconds(rusage::SELF));
        result["train_frames_per_s"] = json!(train_frames_per_s(&piece, options.train_steps));
        result["train_backend"] = json!(crate::network::model::training_backend_name());
        if let (Some(before), Some(after)) = (cpu, rusage::cpu_seconds(rusage::SELF)) {
            result["train_cpu_per_wall"] = json!((after - before) / wall.elapsed().as_secs_f64());
        }
    }

    std::hint::black_box(sink);
    result
}

/// Training throughput of [`crate::training::train::train`] itself, in the units of torch_ref's
/// `train_frames_per_s`: `BATCH` recordings of random frames and poses, one per stream, with
/// the default [`TrainConfig`] (16 chunks of 64 frames per step, Adam with weight decay,
/// the joints-only loss of the first epoch, the LSTM state carried from step to step) on
/// [`crate::network::model::training_device`]. The first step warms up; the `steps` after it are timed
/// from progress event to progress event, so the per-step work of `train` (building the
/// strips, masks and targets, the loss, the optimizer) is all inside.
fn train_frames_per_s(piece: &[FrameInput], steps: usize) -> f64 {
    let config = TrainConfig {
        epochs: 1,
        max_steps: Some(steps + 1),
        ..TrainConfig::default()
    };
    let frames = config.chunk_frames * (steps + 1);
    let recordings: Vec<Recording> = (0..config.batch_size)
        .map(|r| {
            let first = (r * frames) % piece.len().saturating_sub(frames).max(1);
            let poses = (0..frames)
                .map(|f| {
                    let values: Vec<f32> = (0..POSE_VALUES)
                        .map(|v| {
                            (((r * frames + f) * POSE_VALUES + v) * 7919 % 200) as f32 / 100.0 - 1.0
                        })
                        .collect();
                    Pose::from_interleaved(&values)
                })
                .collect();
            Recording {
                name: format!("bench-{r}"),
                frames: piece
                    .iter()
                    .cycle()
                    .skip(first)
                    .take(frames)
                    .cloned()
                    .collect(),
                poses,
                valid: vec![[true; JOINT_COUNT]; frames],
                bodies: Vec::new(),
            }
        })
        .collect();
    let mut timed: Option<(Instant, usize)> = None;
    let mut frames_timed = 0usize;
    let mut elapsed = 0.0;
    let result = train(
        None,
        ModelConfig::default(),
        &recordings,
        &config,
        None,
        &mut |event| {
            if let TrainEvent::Step { step, .. } = event {
                match timed {
                    None => timed = Some((Instant::now(), *step)),
                    Some((started, first)) => {
                        elapsed = started.elapsed().as_secs_f64();
                        frames_timed = (step - first) * config.batch_size * config.chunk_frames;
                    }
                }
            }
        },
    );
    match result {
        Ok(_) if elapsed > 0.0 => frames_timed as f64 / elapsed,
        _ => f64::NAN,
    }
}

/// Peak resident memory in MB (2^20 bytes) of `exe generate midi --out <temp>.json`, and the
/// piece's frame count. The child is the only process this benchmark waits for, so the
/// children's peak from `getrusage(RUSAGE_CHILDREN)` is its own, but never below the calling
/// process's peak at the spawn (see `run_bench`).
pub fn generate_peak_rss_mb(exe: &Path, midi: &Path) -> Result<(f64, usize), String> {
    let dir = tempfile::tempdir().map_err(|e| format!("temporary directory: {e}"))?;
    let output = std::process::Command::new(exe)
        .arg("generate")
        .arg(midi)
        .arg("--out")
        .arg(dir.path().join("motion.json"))
        .stdin(std::process::Stdio::null())
        .output()
        .map_err(|e| format!("{}: cannot run: {e}", exe.display()))?;
    if !output.status.success() {
        return Err(format!(
            "{} generate {} failed: {}",
            exe.display(),
            midi.display(),
            String::from_utf8_lossy(&output.stderr).trim()
        ));
    }
    let kb = rusage::max_rss_kb(rusage::CHILDREN)
        .ok_or("getrusage is not available on this platform")?;
    // Only now: the piece read here must not raise this process's peak before the spawn.
    let frames = crate::input::piece::load_piece(midi, &Default::default())
        .map_err(|e| e.to_string())?
        .frames
        .len();
    Ok((kb as f64 / 1024.0, frames))
}

/// `getrusage(2)` through the C library std links anyway (the crate has no libc dependency).
mod rusage {
    /// `RUSAGE_SELF`: the calling process.
    pub const SELF: i32 = 0;
    /// `RUSAGE_CHILDREN`: the waited-for children (`ru_maxrss`: the largest one's peak).
    pub const CHILDREN: i32 = -1;

    #[cfg(target_os = "linux")]
    #[repr(C)]
    #[derive(Default)]
    struct Rusage {
        /// `ru_utime` and `ru_stime` as `timeval`s: seconds and microseconds each.
        times: [libc_long; 4],
        /// `ru_maxrss` (KB on Linux) and the 13 counters after it.
        counters: [libc_long; 14],
    }

    #[cfg(target_os = "linux")]
    #[allow(non_camel_case_types)]
    type libc_long = std::ffi::c_long;

    #[cfg(target_os = "linux")]
    extern "C" {
        fn getrusage(who: i32, usage: *mut Rusage) -> i32;
    }

    #[cfg(target_os = "linux")]
    fn get(who: i32) -> Option<Rusage> {
        let mut usage = Rusage::default();
        // SAFETY: `Rusage` has the layout of Linux's `struct rusage` (two `timeval`s of two
        // longs, then 14 longs) and lives for the call; getrusage only writes into it.
        #[allow(unsafe_code)]
        let rc = unsafe { getrusage(who, &mut usage) };
        (rc == 0).then_some(usage)
    }

    /// Peak resident set in KB.
    #[cfg(target_os = "linux")]
    pub fn max_rss_kb(who: i32) -> Option<u64> {
        get(who).map(|u| u.counters[0] as u64)
    }

    /// User plus system CPU seconds.
    #[cfg(target_os = "linux")]
    pub fn cpu_seconds(who: i32) -> Option<f64> {
        get(who).map(|u| {
            let t = u.times.map(|v| v as f64);
            t[0] + t[1] * 1e-6 + t[2] + t[3] * 1e-6
        })
    }

    /// Peak resident set in KB (not measured off Linux).
    #[cfg(not(target_os = "linux"))]
    pub fn max_rss_kb(_who: i32) -> Option<u64> {
        None
    }

    /// User plus system CPU seconds (not measured off Linux).
    #[cfg(not(target_os = "linux"))]
    pub fn cpu_seconds(_who: i32) -> Option<f64> {
        None
    }
}
