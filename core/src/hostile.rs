//! Hostile input: generators of the malformed files the readers must refuse cleanly (MIDI,
//! beat files, motion JSON, model files, npz), a mutator, and [`run_case`], which feeds one
//! input to the reader it targets. The robustness tests and the fuzz runner
//! (`cargo run --release -p pianist-core --example fuzz`) share them, so a class of bad input
//! found once stays covered.

use std::io::Write;
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Which reader an input targets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// A standard MIDI file, read as `load_piece` reads it (notes, tempo-map beats, frames).
    Midi,
    /// An ASAP beat annotation file.
    Beats,
    /// A motion JSON file.
    MotionJson,
    /// A model file (SafeTensors with the header).
    Model,
    /// The authors' `model.npz`.
    Npz,
}

impl Target {
    /// Every target, in a fixed order.
    pub const ALL: [Target; 5] = [
        Target::Midi,
        Target::Beats,
        Target::MotionJson,
        Target::Model,
        Target::Npz,
    ];

    /// Short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Target::Midi => "midi",
            Target::Beats => "beats",
            Target::MotionJson => "motion-json",
            Target::Model => "model",
            Target::Npz => "npz",
        }
    }

    /// File name a case of this target is written under.
    fn file_name(self) -> &'static str {
        match self {
            Target::Midi => "case.mid",
            Target::Beats => "case_annotations.txt",
            Target::MotionJson => "case.json",
            Target::Model => "case.safetensors",
            Target::Npz => "case.npz",
        }
    }
}

/// A MIDI variable-length quantity (at most 0x0FFF_FFFF).
pub fn var_len(value: u32) -> Vec<u8> {
    let value = value.min(0x0FFF_FFFF);
    let mut out = vec![(value & 0x7F) as u8];
    let mut v = value >> 7;
    while v > 0 {
        out.insert(0, (v & 0x7F) as u8 | 0x80);
        v >>= 7;
    }
    out
}

/// A standard MIDI file from raw track bodies (format 1, metrical division).
pub fn smf(ticks_per_quarter: u16, tracks: &[Vec<u8>]) -> Vec<u8> {
    smf_with(1, ticks_per_quarter.to_be_bytes(), tracks)
}

/// A standard MIDI file of any `format` and raw `division` bytes from raw track bodies (each
/// without its `MTrk` header): the builder of every hand-made MIDI file in the tests.
pub fn smf_with(format: u16, division: [u8; 2], tracks: &[Vec<u8>]) -> Vec<u8> {
    let mut out = b"MThd".to_vec();
    out.extend_from_slice(&6u32.to_be_bytes());
    out.extend_from_slice(&format.to_be_bytes());
    out.extend_from_slice(&(tracks.len() as u16).to_be_bytes());
    out.extend_from_slice(&division);
    for t in tracks {
        out.extend_from_slice(b"MTrk");
        out.extend_from_slice(&(t.len() as u32).to_be_bytes());
        out.extend_from_slice(t);
    }
    out
}

/// The end-of-track meta event at delta time 0, which ends every track body.
pub const END_OF_TRACK: [u8; 4] = [0x00, 0xFF, 0x2F, 0x00];

/// Like the fuzzers' 261-byte file: one note, then note events and time signatures every maximal
/// delta time (0x0FFFFFFF ticks) at the slowest tempo, so the piece is decades long.
pub fn maximal_delta_midi() -> Vec<u8> {
    // Slowest tempo: 0xFFFFFF microseconds per quarter.
    let mut t = vec![0x00, 0xFF, 0x51, 0x03, 0xFF, 0xFF, 0xFF];
    t.extend_from_slice(&[0x00, 0x90, 60, 100]);
    for k in 0..27 {
        t.extend(var_len(0x0FFF_FFFF));
        if k % 3 == 2 {
            t.extend_from_slice(&[0xFF, 0x58, 0x04, 3, 2, 24, 8]);
        } else {
            t.extend_from_slice(&[0x80, 60, 0]);
        }
    }
    t.extend_from_slice(&END_OF_TRACK);
    smf(1, &[t])
}

/// A file of under 45 bytes: one note starting `hours` hours in (at 120 bpm, 96 ticks per quarter, the
/// delta spread over as many maximal deltas as needed).
pub fn note_after_hours(hours: f64) -> Vec<u8> {
    // 120 bpm at 96 ticks per quarter: 192 ticks per second.
    let mut ticks = (hours * 3600.0 * 192.0) as u64;
    let mut t = Vec::new();
    while ticks > 0x0FFF_FFFF {
        t.extend(var_len(0x0FFF_FFFF));
        t.extend_from_slice(&[0xFF, 0x01, 0x00]); // an empty text event
        ticks -= 0x0FFF_FFFF;
    }
    t.extend(var_len(ticks as u32));
    t.extend_from_slice(&[0x90, 60, 100, 0x60, 0x80, 60, 0]);
    t.extend_from_slice(&END_OF_TRACK);
    smf(96, &[t])
}

/// A random well-formed MIDI file: notes, tempo changes, time signatures and pedal, with delta
/// times from small to maximal (structure-aware fuzzing).
pub fn random_midi(rng: &mut impl Rng) -> Vec<u8> {
    let tracks = rng.random_range(1..=3);
    let mut bodies = Vec::new();
    for _ in 0..tracks {
        let mut t = Vec::new();
        for _ in 0..rng.random_range(0..40) {
            let delta = match rng.random_range(0..10) {
                0 => 0x0FFF_FFFF,
                1 => rng.random_range(0..0x0FFF_FFFF),
                _ => rng.random_range(0..500),
            };
            t.extend(var_len(delta));
            match rng.random_range(0..8) {
                0 => {
                    let us: u32 = rng.random_range(1..0xFF_FFFF);
                    t.extend_from_slice(&[0xFF, 0x51, 0x03]);
                    t.extend_from_slice(&us.to_be_bytes()[1..]);
                }
                1 => t.extend_from_slice(&[
                    0xFF,
                    0x58,
                    0x04,
                    rng.random_range(0..=255),
                    rng.random_range(0..=8),
                    24,
                    8,
                ]),
                2 => t.extend_from_slice(&[0xB0, 64, rng.random_range(0..128)]),
                3 | 4 => t.extend_from_slice(&[0x80, rng.random_range(0..128), 0]),
                _ => t.extend_from_slice(&[
                    0x90 | rng.random_range(0..16),
                    rng.random_range(0..128),
                    rng.random_range(0..128),
                ]),
            }
        }
        t.extend_from_slice(&END_OF_TRACK);
        bodies.push(t);
    }
    smf(rng.random_range(1..=960), &bodies)
}

/// A random beat annotation file: increasing, repeated, backwards, subnormal and absurd times,
/// and control bytes in labels.
pub fn random_beats(rng: &mut impl Rng) -> Vec<u8> {
    let mut out = String::new();
    let mut t = 0.0_f64;
    for _ in 0..rng.random_range(0..30) {
        t = match rng.random_range(0..12) {
            0 => t,
            1 => t - 1.0,
            2 => 1e308,
            3 => 5e-324,
            4 => f64::from_bits(rng.random()),
            _ => t + rng.random_range(0.01..2.0),
        };
        let label = ["b", "db", "bR", "db,4/4,0", "x\u{1b}[31m", "b\r"][rng.random_range(0..6)];
        out.push_str(&format!("{t}\t{t}\t{label}\n"));
    }
    out.into_bytes()
}

/// A random motion JSON document: odd fps, huge, negative or repeated indices, bad joints.
pub fn random_motion_json(rng: &mut impl Rng) -> Vec<u8> {
    let fps = [30.0, 1e-300, 0.0, -1.0, 1e300, 0.5, 2000.0][rng.random_range(0..7)];
    let mut frames = Vec::new();
    let mut index: i64 = 0;
    for _ in 0..rng.random_range(0..20) {
        index = match rng.random_range(0..10) {
            0 => 1 << 53,
            1 => 1_000_000_000_000,
            2 => 10_000_000,
            3 => index,
            4 => -index,
            _ => index + rng.random_range(1..5),
        };
        let joints: Vec<String> = (0..8)
            .map(|_| {
                let x = [300.0, 1e39, -0.0, 5e-324][rng.random_range(0..4)];
                format!("[{x},{}]", rng.random_range(0.0..480.0))
            })
            .collect();
        frames.push(format!(
            "{{\"index\":{index},\"time_s\":{},\"beat\":null,\"joints\":[{}]}}",
            index as f64 / 30.0,
            joints.join(",")
        ));
    }
    format!(
        "{{\"format\":\"skeleton-pianist-motion\",\"version\":1,\"fps\":{fps:e},\"coords\":\"pixels\",\
         \"joints\":[\"nose\",\"neck\",\"right_shoulder\",\"right_elbow\",\"right_wrist\",\
         \"left_shoulder\",\"left_elbow\",\"left_wrist\"],\"frames\":[{}]}}",
        frames.join(",")
    )
    .into_bytes()
}

/// A model file whose header asks for `channels` convolution channels and `hidden` LSTM units
/// but holds only the tensors of `tensor_values` values (a NaN among them when `nan`).
pub fn model_file(channels: u64, hidden: u64, tensor_values: usize, nan: bool) -> Vec<u8> {
    let header = crate::network::file::ModelHeader {
        format_version: crate::network::file::MODEL_FORMAT_VERSION,
        config: crate::network::model::ModelConfig {
            roll_channels: 1,
            conv1_channels: channels as usize,
            conv2_channels: channels as usize,
            metric_branch: false,
            lstm1_hidden: hidden as usize,
            lstm2_hidden: hidden as usize,
            ..Default::default()
        },
        image_plane: crate::skeleton::ImagePlane::default(),
        description: String::new(),
        batch_norm_per_window: false,
        postural_drift: false,
    };
    let header = serde_json::to_string(&header).expect("a header serializes");
    let mut values = vec![0.5f32; tensor_values];
    if nan && !values.is_empty() {
        values[0] = f32::NAN;
    }
    safetensors_bytes(&header, &[("w", &values)])
}

/// SafeTensors bytes with `header_json` under the `skeleton-pianist` metadata key.
pub fn safetensors_bytes(header_json: &str, tensors: &[(&str, &[f32])]) -> Vec<u8> {
    let mut json = serde_json::Map::new();
    json.insert(
        "__metadata__".into(),
        serde_json::json!({ "skeleton-pianist": header_json }),
    );
    let mut offset = 0usize;
    for (name, values) in tensors {
        let len = values.len() * 4;
        json.insert(
            (*name).into(),
            serde_json::json!({"dtype": "F32", "shape": [values.len()], "data_offsets": [offset, offset + len]}),
        );
        offset += len;
    }
    let text = serde_json::Value::Object(json).to_string();
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(text.as_bytes());
    for (_, values) in tensors {
        for v in *values {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// An npy array: `descr` (e.g. `<f4`), `fortran_order`, `shape` as written in the header
/// (possibly far larger than `data`), then `data` as raw bytes.
pub fn npy_bytes(descr: &str, fortran_order: bool, shape: &[u64], data: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(u64::to_string).collect();
    let shape_text = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let fortran = if fortran_order { "True" } else { "False" };
    let mut header =
        format!("{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {shape_text}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// An npz archive (stored, uncompressed) of named npy arrays.
pub fn npz_bytes(arrays: &[(&str, Vec<u8>)]) -> Vec<u8> {
    let mut zip = npyz::zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = npyz::zip::write::FileOptions::default()
        .compression_method(npyz::zip::CompressionMethod::Stored);
    for (name, npy) in arrays {
        zip.start_file(format!("{name}.npy"), options)
            .expect("in memory");
        zip.write_all(npy).expect("in memory");
    }
    zip.finish().expect("in memory").into_inner()
}

/// A random npz: arrays named like the authors' with shapes from tiny to 2^40, f4/f8/i8
/// dtypes, Fortran order, data shorter than the header says, NaN weights.
pub fn random_npz(rng: &mut impl Rng) -> Vec<u8> {
    let names = [
        "conv_1/W",
        "conv_1/b",
        "linear_1/W",
        "bn_1/N",
        "lstm_1/upward/W",
    ];
    let arrays: Vec<(&str, Vec<u8>)> = (0..rng.random_range(0..4))
        .map(|_| {
            let name = names[rng.random_range(0..names.len())];
            let shape: Vec<u64> = (0..rng.random_range(1..4))
                .map(|_| match rng.random_range(0..6) {
                    0 => 1 << 40,
                    1 => 1 << 20,
                    _ => rng.random_range(0..12),
                })
                .collect();
            let descr = ["<f4", "<f4", ">f4", "<f8", "<i8", "|u1"][rng.random_range(0..6)];
            let mut data: Vec<u8> = (0..rng.random_range(0..64) * 4)
                .map(|_| rng.random())
                .collect();
            if rng.random_range(0..3) == 0 && data.len() >= 4 {
                data[..4].copy_from_slice(&f32::NAN.to_le_bytes());
            }
            (
                name,
                npy_bytes(descr, rng.random_range(0..4) == 0, &shape, &data),
            )
        })
        .collect();
    npz_bytes(&arrays)
}

/// A structure-aware random case for `target`.
pub fn random_case(target: Target, rng: &mut impl Rng) -> Vec<u8> {
    match target {
        Target::Midi => match rng.random_range(0..8) {
            0 => maximal_delta_midi(),
            1 => note_after_hours(rng.random_range(0.0..48.0)),
            _ => random_midi(rng),
        },
        Target::Beats => random_beats(rng),
        Target::MotionJson => random_motion_json(rng),
        Target::Model => match rng.random_range(0..3) {
            0 => model_file(
                [10, 1 << 20, 1 << 40, u64::MAX / 2][rng.random_range(0..4)],
                [128, 1 << 16, 1 << 33][rng.random_range(0..3)],
                rng.random_range(0..1000),
                rng.random(),
            ),
            _ => {
                let mut bytes = crate::network::file::PianistModel::embedded_default()
                    .to_bytes()
                    .expect("the embedded model encodes");
                // Corrupt the header JSON region (the first bytes after the length).
                let end = bytes.len().min(4096);
                for _ in 0..rng.random_range(1..8) {
                    let i = rng.random_range(8..end);
                    bytes[i] = rng.random();
                }
                bytes
            }
        },
        Target::Npz => random_npz(rng),
    }
}

/// Mutates `bytes` in place: bit flips, byte sets to boundary values, inserted or removed
/// runs, and copied blocks (the classic mutation operators).
pub fn mutate(bytes: &mut Vec<u8>, rng: &mut impl Rng) {
    for _ in 0..rng.random_range(1..6) {
        if bytes.is_empty() {
            bytes.push(rng.random());
            continue;
        }
        let i = rng.random_range(0..bytes.len());
        match rng.random_range(0..6) {
            0 => bytes[i] ^= 1 << rng.random_range(0..8),
            1 => bytes[i] = [0x00, 0x7F, 0x80, 0xFF, 0x1B, b'\n'][rng.random_range(0..6)],
            2 => {
                let run = rng.random_range(1..8).min(bytes.len() - i);
                bytes.drain(i..i + run);
            }
            3 => {
                let b: u8 = rng.random();
                for _ in 0..rng.random_range(1..8) {
                    bytes.insert(i, b);
                }
            }
            4 => {
                let j = rng.random_range(0..bytes.len());
                let run = rng.random_range(1..16).min(bytes.len() - i.max(j));
                let block: Vec<u8> = bytes[j..j + run].to_vec();
                bytes[i..i + run].copy_from_slice(&block);
            }
            _ => bytes.truncate(i.max(1)),
        }
    }
}

/// What a case did: read fine, or refused with one message.
pub type CaseResult = Result<(), String>;

/// Writes `bytes` as a file of `target`'s kind into `dir` and reads it as the CLI would.
/// A panic is not caught here: the caller decides (the fuzz runner counts it as a crash).
pub fn run_case(target: Target, bytes: &[u8], dir: &Path) -> CaseResult {
    let path = dir.join(target.file_name());
    std::fs::write(&path, bytes).map_err(|e| e.to_string())?;
    let err = |e: &dyn std::fmt::Display| e.to_string();
    match target {
        Target::Midi => {
            let options = crate::input::piece::PieceOptions::default();
            crate::input::piece::load_piece(&path, &options)
                .map(|_| ())
                .map_err(|e| err(&e))
        }
        Target::Beats => crate::input::metric::read_asap_annotations(&path)
            .map(|_| ())
            .map_err(|e| err(&e)),
        Target::MotionJson => crate::io::motion::read_motion_json(&path)
            .map(|_| ())
            .map_err(|e| err(&e)),
        Target::Model => crate::network::file::PianistModel::load(&path)
            .map(|_| ())
            .map_err(|e| err(&e)),
        Target::Npz => crate::network::chainer_import::load_chainer_npz(&path)
            .map(|_| ())
            .map_err(|e| err(&e)),
    }
}

/// Runs `cases` random cases (half structure-aware, half mutated) per target from `seed`,
/// returning how many were refused; panics propagate.
pub fn run_cases(cases: usize, seed: u64, dir: &Path) -> usize {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut refused = 0;
    for target in Target::ALL {
        for k in 0..cases {
            let mut bytes = random_case(target, &mut rng);
            if k % 2 == 1 {
                mutate(&mut bytes, &mut rng);
            }
            if run_case(target, &bytes, dir).is_err() {
                refused += 1;
            }
        }
    }
    refused
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_files_have_the_documented_sizes() {
        // The issue's files were 261 and 45 bytes; these are as small.
        assert!(
            maximal_delta_midi().len() <= 262,
            "{}",
            maximal_delta_midi().len()
        );
        assert!(note_after_hours(24.0).len() <= 45);
    }

    /// A bounded fuzz run of every target (structure-aware and mutated): no panic, and the
    /// hostile generators are mostly refused.
    #[test]
    fn bounded_fuzz_run_of_every_reader_does_not_panic() {
        let dir = tempfile::tempdir().unwrap();
        let cases = 24;
        let refused = run_cases(cases, 7, dir.path());
        assert!(refused > cases * Target::ALL.len() / 2, "{refused}");
    }
}
