//! Benchmarks: `Plugin::process()` per 512-sample block with 16 note events (a fake host
//! context around the real plugin), and the worker's engine step per frame.
//!
//! `cargo bench -p pianist-plugin --bench process`

// The fake host hands the plugin raw channel slices, as a real host does.
#![allow(unsafe_code)]

use std::collections::VecDeque;
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use nice_plug::context::process::SendEventError;
use nice_plug::context::PluginApi;
use nice_plug::midi::{Channel, Key, VoiceID};
use nice_plug::prelude::*;
use pianist_core::input::frames::FrameInput;
use pianist_core::live::{Generator, LiveEngine};
use pianist_core::network::file::PianistModel;
use pianist_core::network::model::{default_device, ModelConfig};
use pianist_plugin::SkeletonPianist;

const BLOCK: usize = 512;
const SAMPLE_RATE: f32 = 48_000.0;

/// A host's process context: queued input events, a transport, a counted output.
struct FakeProcess {
    transport: Transport,
    events: VecDeque<PluginNoteEvent<SkeletonPianist>>,
    sent: usize,
}

impl ProcessContext<SkeletonPianist> for FakeProcess {
    fn plugin_api(&self) -> PluginApi {
        PluginApi::Clap
    }
    fn execute_background(&self, _task: ()) {}
    fn execute_gui(&self, _task: ()) {}
    fn transport(&self) -> &Transport {
        &self.transport
    }
    fn next_event(&mut self) -> Option<PluginNoteEvent<SkeletonPianist>> {
        self.events.pop_front()
    }
    fn try_send_event(
        &mut self,
        event: PluginNoteEvent<SkeletonPianist>,
    ) -> Result<(), (PluginNoteEvent<SkeletonPianist>, SendEventError)> {
        black_box(event);
        self.sent += 1;
        Ok(())
    }
    fn set_latency_samples(&self, _samples: u32) {}
    fn request_restart(&self) {}
    fn set_current_voice_capacity(&self, _capacity: u32) {}
}

struct FakeActivate;

impl ActivateContext<SkeletonPianist> for FakeActivate {
    fn plugin_api(&self) -> PluginApi {
        PluginApi::Clap
    }
    fn execute(&self, _task: ()) {}
    fn set_latency_samples(&self, _samples: u32) {}
    fn set_current_voice_capacity(&self, _capacity: u32) {}
}

/// 16 events spread over a block: 8 note-ons, 8 note-offs.
fn block_events(events: &mut VecDeque<PluginNoteEvent<SkeletonPianist>>) {
    events.clear();
    for i in 0..16u32 {
        let timing = i * (BLOCK as u32 / 16);
        let key = Key::Number(48 + (i / 2) as u8);
        events.push_back(if i % 2 == 0 {
            NoteEvent::NoteOn {
                timing,
                voice_id: VoiceID::Wildcard,
                channel: Channel::Number(0),
                key,
                velocity: 0.7,
            }
        } else {
            NoteEvent::NoteOff {
                timing,
                voice_id: VoiceID::Wildcard,
                channel: Channel::Number(0),
                key,
                velocity: 0.0,
            }
        });
    }
}

fn bench_process(c: &mut Criterion) {
    let mut plugin = SkeletonPianist::default();
    let layout = &SkeletonPianist::AUDIO_IO_LAYOUTS[0];
    let config = BufferConfig {
        sample_rate: SAMPLE_RATE,
        min_buffer_size: None,
        max_buffer_size: BLOCK as u32,
        process_mode: ProcessMode::Realtime,
    };
    assert!(plugin.activate(layout, &config, &mut FakeActivate));
    plugin.reset();
    let mut left = vec![0.1f32; BLOCK];
    let mut right = vec![0.2f32; BLOCK];
    let mut buffer = Buffer::default();
    let mut context = FakeProcess {
        transport: Transport::new(SAMPLE_RATE),
        events: VecDeque::with_capacity(64),
        sent: 0,
    };
    context.transport.playing = true;
    context.transport.tempo = Some(120.0);
    context.transport.time_sig_numerator = Some(4);
    context.transport.time_sig_denominator = Some(4);
    let mut position = 0i64;
    c.bench_function("process 512 samples, 16 events, live mode", |b| {
        b.iter(|| {
            block_events(&mut context.events);
            context.transport.pos_samples = Some(position);
            context.transport.pos_beats = Some(position as f64 / SAMPLE_RATE as f64 * 2.0);
            position += BLOCK as i64;
            // SAFETY: the slices live through the process call and all have BLOCK samples.
            unsafe {
                buffer.set_slices(BLOCK, |slices| {
                    slices.clear();
                    slices.push(std::slice::from_raw_parts_mut(left.as_mut_ptr(), BLOCK));
                    slices.push(std::slice::from_raw_parts_mut(right.as_mut_ptr(), BLOCK));
                });
            }
            let mut aux = AuxiliaryBuffers {
                inputs: &mut [],
                outputs: &mut [],
            };
            black_box(plugin.process(&mut buffer, &mut aux, &mut context));
        })
    });
    plugin.deactivate();
}

fn bench_worker_step(c: &mut Criterion) {
    // The engine the worker runs per frame, on a freshly initialized model of the default size.
    let model = std::sync::Arc::new(PianistModel::new(ModelConfig::default(), &default_device()));
    let mut engine = LiveEngine::new(Generator::Model(model), true);
    let mut frame = FrameInput::default();
    frame.keys_down.insert(60);
    frame.keys_down.insert(64);
    for _ in 0..40 {
        engine.push_live(&frame);
    }
    c.bench_function("worker engine step per frame (live, model)", |b| {
        b.iter(|| black_box(engine.push_live(black_box(&frame))))
    });
    let future = [frame; 31];
    c.bench_function("worker engine step per frame (anticipation, model)", |b| {
        b.iter(|| black_box(engine.push_anticipated(black_box(&frame), &future)))
    });
}

criterion_group!(benches, bench_process, bench_worker_step);
criterion_main!(benches);
