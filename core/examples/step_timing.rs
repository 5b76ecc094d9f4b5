//! Times one training step with burn (forward, backward, Adam) on 16 strips of 64 frames, the
//! batch torch_ref.py trains on: `cargo run --release -p pianist-core --example step_timing`.
use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use pianist_core::input::window::{strip_columns, METRIC_ROWS, PITCHES};
use pianist_core::network::model::{default_device, to_vec, ModelConfig};

fn main() {
    let (b, t) = (16usize, 64usize);
    let width = strip_columns(t);
    let device = default_device().autodiff();
    let mut net = ModelConfig::default().init(&device);
    let roll: Vec<f32> = (0..b * PITCHES * width)
        .map(|i| ((i * 7919) % 20 == 0) as u8 as f32)
        .collect();
    let metric = vec![0.0f32; b * METRIC_ROWS * width];
    let mut opt = AdamConfig::new().init();
    for _ in 0..4 {
        let started = Instant::now();
        let r = Tensor::from_data(
            TensorData::new(roll.clone(), [b, 1, PITCHES, width]),
            &device,
        );
        let m = Tensor::from_data(
            TensorData::new(metric.clone(), [b, 1, METRIC_ROWS, width]),
            &device,
        );
        let (y, _) = net.forward_strips(r, m, t, None);
        let loss = y.abs().sum();
        let _ = to_vec(loss.clone());
        let forward = started.elapsed();
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        let backward = started.elapsed();
        net = opt.step(1e-3, net, grads);
        let total = started.elapsed();
        println!(
            "forward {forward:?} backward {:?} adam {:?} => {:.0} frames/s",
            backward - forward,
            total - backward,
            (b * t) as f64 / total.as_secs_f64()
        );
    }
}
