//! Prints the fast path's benchmark JSON (`pianist_core::bench::run_bench`).
//!
//! `cargo run --release -p pianist-core --example fast_bench [fast]`: `fast` skips burn's
//! (slow) comparison numbers and training.
use pianist_core::bench::{run_bench, BenchOptions};

fn main() {
    let mut options = BenchOptions::default();
    if std::env::args().any(|a| a == "fast") {
        options = BenchOptions {
            burn_stream_steps: 0,
            burn_offline_frames: 0,
            train_steps: 0,
            ..options
        };
    }
    println!("{}", run_bench(&options));
}
