//! Writes pieces of the built-in composer as MIDI files, e.g. held-out pieces for
//! `pianist compare` (the README's figures of the default model against the performer):
//! `cargo run --release --example compose_midi -- DIR FIRST_SEED COUNT SECONDS`.

use std::path::PathBuf;

use pianist_core::synthesis::compose::{compose, to_midi_bytes};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let usage = "usage: compose_midi DIR FIRST_SEED COUNT SECONDS";
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [dir, first, count, seconds] = args.as_slice() else {
        return Err(usage.into());
    };
    let dir = PathBuf::from(dir);
    let first: u64 = first.parse().map_err(|_| usage)?;
    let count: u64 = count.parse().map_err(|_| usage)?;
    let seconds: f64 = seconds.parse().map_err(|_| usage)?;
    if !(1.0..=3600.0).contains(&seconds) {
        return Err("SECONDS must be between 1 and 3600".into());
    }
    std::fs::create_dir_all(&dir)?;
    for seed in first..first.saturating_add(count) {
        let path = dir.join(format!("composer-{seed}.mid"));
        std::fs::write(&path, to_midi_bytes(&compose(seed, seconds)))?;
    }
    eprintln!("wrote {count} pieces to {}", dir.display());
    Ok(())
}
