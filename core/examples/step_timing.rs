//! Times the pieces of one training step (forward, backward, optimizer) with burn.
use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use pianist_core::model::{default_device, metric_tensor, roll_tensor, to_vec, ModelConfig};
use pianist_core::window::{METRIC_LEN, ROLL_LEN};

fn main() {
    let n: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(64);
    let device = default_device().autodiff();
    let mut net = ModelConfig::default().init(&device);
    let roll: Vec<f32> = (0..n * ROLL_LEN).map(|i| ((i * 7919) % 20 == 0) as u8 as f32).collect();
    let metric = vec![0.0f32; n * METRIC_LEN];
    let mut opt = AdamConfig::new().init();
    for _ in 0..3 {
        let t = Instant::now();
        let r = roll_tensor(roll.clone(), n, 1, &device);
        let m = metric_tensor(metric.clone(), n, &device);
        let f = net.features(r.clone(), m.clone());
        let _ = to_vec(f.clone().sum());
        let t_feat = t.elapsed();
        let (y, _) = net.forward_sequence(r, m, 1, None);
        let loss = y.abs().sum();
        let _ = to_vec(loss.clone());
        let t_fwd = t.elapsed();
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        let t_bwd = t.elapsed();
        net = opt.step(1e-3, net, grads);
        let t_opt = t.elapsed();
        println!("n={n} features {:?} fwd {:?} bwd {:?} opt {:?} => {:.0} frames/s", t_feat, t_fwd - t_feat, t_bwd - t_fwd, t_opt - t_bwd, n as f64 / t_opt.as_secs_f64());
    }
}
