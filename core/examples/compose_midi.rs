//! Writes pieces of the built-in composer as MIDI files, e.g. held-out pieces for
//! `pianist compare` (the README's figures of the default model against the performer):
//! `cargo run --release --example compose_midi -- DIR FIRST_SEED COUNT SECONDS [--one-track]`.
//!
//! The composer writes each hand as its own track, which the performer plays one track per
//! hand; `--one-track` writes every note in one track, so the performer splits the hands by
//! pitch, as `pianist train --hands pitch` (the embedded default's training data) does.

use std::path::PathBuf;

use pianist_core::synthesis::compose::{compose, to_midi_bytes};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let usage = "usage: compose_midi DIR FIRST_SEED COUNT SECONDS [--one-track]";
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let one_track = args.last().is_some_and(|a| a == "--one-track");
    if one_track {
        args.pop();
    }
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
        let mut piece = compose(seed, seconds);
        if one_track {
            for note in &mut piece.notes {
                note.track = 0;
            }
        }
        std::fs::write(&path, to_midi_bytes(&piece))?;
    }
    eprintln!("wrote {count} pieces to {}", dir.display());
    Ok(())
}
