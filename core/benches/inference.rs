//! Criterion benches of the fast inference path: the streaming step (live and anticipation)
//! and offline generation of a one-minute piece.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pianist_core::input::frames::FrameInput;
use pianist_core::input::window::MetricMode;
use pianist_core::network::fast::{generate_raw, generate_raw_threads, FastNet, FastStream};
use pianist_core::network::file::PianistModel;
use pianist_core::network::model::{default_device, ModelConfig};

/// A piece with 6 keys down per frame (about 5 % of the piano roll), moving.
fn piece(frames: usize) -> Vec<FrameInput> {
    (0..frames)
        .map(|i| {
            let mut f = FrameInput::default();
            for k in 0..6 {
                f.keys_down.insert(((i * 7 + k * 19) % 88 + 21) as u8);
            }
            f
        })
        .collect()
}

fn net() -> Arc<FastNet> {
    let model = PianistModel::new(ModelConfig::default(), &default_device());
    Arc::new(FastNet::from_model(&model).expect("the default model runs on the fast path"))
}

fn streaming(c: &mut Criterion) {
    let net = net();
    let frames = piece(600);
    let mut group = c.benchmark_group("stream");
    let mut stream = FastStream::new(net.clone());
    let mut i = 0;
    group.bench_function("live_step", |b| {
        b.iter(|| {
            i = (i + 1) % frames.len();
            black_box(stream.push(&frames[i], MetricMode::On)[0])
        })
    });
    let mut stream = FastStream::new(net);
    let mut i = 0;
    group.bench_function("anticipation_step", |b| {
        b.iter(|| {
            i = (i + 1) % (frames.len() - 32);
            stream.push_frame(&frames[i]);
            black_box(stream.step_ahead(&frames[i + 1..i + 32], 2, MetricMode::On)[0])
        })
    });
    group.finish();
}

fn offline(c: &mut Criterion) {
    let net = net();
    let frames = piece(1800);
    let mut group = c.benchmark_group("offline_1800_frames");
    group
        .sample_size(10)
        .throughput(Throughput::Elements(frames.len() as u64));
    group.bench_function("one_thread", |b| {
        b.iter(|| black_box(generate_raw(&net, &frames, 0..frames.len(), MetricMode::On)))
    });
    group.bench_function("two_threads", |b| {
        b.iter(|| {
            black_box(generate_raw_threads(
                &net,
                &frames,
                0..frames.len(),
                MetricMode::On,
                2,
            ))
        })
    });
    group.finish();
}

criterion_group!(benches, streaming, offline);
criterion_main!(benches);
