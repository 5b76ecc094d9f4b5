//! Training (`pianist train`): truncated backpropagation through time over recordings, the
//! paper's two-stage L1 loss, Adam, checkpoints every epoch, seeded and resumable.
//!
//! Stage 1 (the first `joint_only_epochs`): L1 on joints with weight decay 1e-8. Stage 2: L1 on
//! joints plus L1 on the 7 limb displacements (paper eq. 2). Missing or low-confidence joints
//! are masked out of both terms. Beyond the paper, two terms in both stages can ask each chunk
//! for the target's spread and speed ([`TrainConfig::spread_weight`],
//! [`TrainConfig::speed_weight`]). Recordings are laid end to end into `batch_size` parallel
//! streams cut into `chunk_frames`-frame chunks; the LSTM state runs on from chunk to chunk of a
//! stream (detached) and restarts where a recording starts. Streams are balanced: when a few
//! long recordings would leave most streams empty, their last chunks move to the short streams.
//!
//! Training runs on [`training_device`] (burn's Flex backend in the default build) and hands
//! the model back on [`default_device`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn_store::{BurnpackStore, ModuleSnapshot};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::body::fit::body_values;
use crate::body::Pose3;
use crate::input::frames::FrameInput;
use crate::input::window::{piece_strip, strip_columns, MetricMode, METRIC_ROWS, PITCHES};
use crate::network::file::{ModelError, PianistModel};
use crate::network::model::{
    default_device, to_vec, training_device, ModelConfig, NetState, OutputSpace, PianistNet,
};
use crate::skeleton::{Pose, JOINT_COUNT, LIMBS};

/// One piece to learn from: per-frame inputs and the normalized target poses.
#[derive(Clone, Debug)]
pub struct Recording {
    /// Name for reports.
    pub name: String,
    /// Per-frame inputs.
    pub frames: Vec<FrameInput>,
    /// Target poses, normalized (per piece, or one normalization for a procedural corpus), one
    /// per frame.
    pub poses: Vec<Pose>,
    /// Which joints of each frame are present and confident.
    pub valid: Vec<[bool; JOINT_COUNT]>,
    /// The performer's 3-D body per frame, in metres, when the recording has one (the
    /// procedural performer's recordings); empty for motion files, which are 2-D. A 3-D model
    /// ([`OutputSpace::Body3d`]) trains on these ([`crate::body::fit::body_values`]).
    pub bodies: Vec<Pose3>,
}

/// Settings of a training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    /// Epochs in all.
    pub epochs: usize,
    /// Epochs of stage 1 (joints only, weight decay).
    pub joint_only_epochs: usize,
    /// Frames per chunk of truncated backpropagation.
    pub chunk_frames: usize,
    /// Parallel streams per step.
    pub batch_size: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// L2 weight decay of stage 1.
    pub weight_decay: f32,
    /// Seed of initialization and stream order.
    pub seed: u64,
    /// Metric input on or off (the paper's ablation).
    pub metric: MetricModeSetting,
    /// Stop after this many optimizer steps in all (for tests); `None` = no limit.
    pub max_steps: Option<usize>,
    /// Weight of the spread term (0 = the paper's loss): per chunk and coordinate, the L1
    /// gap between the predicted and the target standard deviation over the chunk's frames.
    /// L1 on positions pulls an uncertain network toward the median pose, which shrinks the
    /// motion; this term asks for the target's amount of motion without asking when it
    /// happens.
    pub spread_weight: f32,
    /// Weight of the speed term (0 = the paper's loss): per chunk and coordinate, the L1 gap
    /// between the predicted and the target mean absolute frame-to-frame step.
    pub speed_weight: f32,
    /// Epochs at the end whose weights are averaged into the trained model
    /// ([`crate::network::average`]); 0 or 1: the last epoch's weights.
    pub average_epochs: usize,
}

/// Largest chunk of truncated backpropagation accepted, in frames (a minute at 30 fps).
pub const MAX_CHUNK_FRAMES: usize = 1800;
/// Largest batch accepted, in parallel chunks.
pub const MAX_BATCH_SIZE: usize = 4096;

impl TrainConfig {
    /// Checks every setting before any work, so a bad one is one clear error, not a panic
    /// or a model of NaN weights.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |m: String| Err(TrainError::BadOption(m));
        if self.chunk_frames == 0 || self.chunk_frames > MAX_CHUNK_FRAMES {
            return bad(format!(
                "--chunk-frames {}: expected 1 to {MAX_CHUNK_FRAMES} frames",
                self.chunk_frames
            ));
        }
        if self.batch_size == 0 || self.batch_size > MAX_BATCH_SIZE {
            return bad(format!(
                "--batch-size {}: expected 1 to {MAX_BATCH_SIZE} chunks",
                self.batch_size
            ));
        }
        if !(self.learning_rate.is_finite()
            && self.learning_rate > 0.0
            && self.learning_rate <= 1.0)
        {
            return bad(format!(
                "--learning-rate {}: expected a number above 0 and at most 1",
                self.learning_rate
            ));
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return bad(format!(
                "weight decay {}: expected a finite number >= 0",
                self.weight_decay
            ));
        }
        if self.epochs == 0 {
            return bad("--epochs 0: expected at least one epoch".into());
        }
        if self.average_epochs > self.epochs {
            return bad(format!(
                "--average-epochs {}: expected at most --epochs ({})",
                self.average_epochs, self.epochs
            ));
        }
        for (name, weight) in [
            ("--spread-weight", self.spread_weight),
            ("--speed-weight", self.speed_weight),
        ] {
            if !(weight.is_finite() && (0.0..=100.0).contains(&weight)) {
                return bad(format!("{name} {weight}: expected a number from 0 to 100"));
            }
        }
        Ok(())
    }
}

/// Serializable [`MetricMode`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MetricModeSetting {
    /// Beats in the metric rows.
    #[default]
    On,
    /// Metric rows all zero.
    Off,
}

impl From<MetricModeSetting> for MetricMode {
    fn from(m: MetricModeSetting) -> Self {
        match m {
            MetricModeSetting::On => MetricMode::On,
            MetricModeSetting::Off => MetricMode::Off,
        }
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            epochs: 150,
            joint_only_epochs: 30,
            chunk_frames: 64,
            batch_size: 16,
            learning_rate: 1e-3,
            weight_decay: 1e-8,
            seed: 1,
            metric: MetricModeSetting::On,
            max_steps: None,
            spread_weight: 0.0,
            speed_weight: 0.0,
            average_epochs: 0,
        }
    }
}

/// What happened in one epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss of the epoch.
    pub loss: f64,
    /// Mean joint L1 (per coordinate, valid joints) of the epoch.
    pub joint_mae: f64,
    /// Training speed: frames of the recordings trained on per second of wall time (the
    /// frames of a step's chunks, masked joints or not; not the empty slots of short streams).
    pub frames_per_s: f64,
}

/// Progress reported while training.
#[derive(Clone, Debug)]
pub enum TrainEvent {
    /// One optimizer step finished.
    Step {
        /// 1-based epoch.
        epoch: usize,
        /// Step within the epoch, 1-based.
        step: usize,
        /// Steps per epoch.
        steps_per_epoch: usize,
        /// Loss of the step.
        loss: f64,
        /// Speed so far this epoch (as [`EpochRecord::frames_per_s`]).
        frames_per_s: f64,
    },
    /// An epoch finished (and was checkpointed when a directory is set).
    Epoch(EpochRecord),
}

/// Why training stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Nothing to train on.
    #[error("no training frames: {0}")]
    NoData(String),
    /// A checkpoint could not be written or read.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// Checkpoint directory.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
    /// The model could not be saved or loaded.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A training setting is out of range.
    #[error("{0}")]
    BadOption(String),
    /// A 3-D model was asked of a recording without 3-D bodies.
    #[error(
        "{0}: no 3-D body to train a 3-D model on (motion files are 2-D; the procedural \
         performer's recordings carry their bodies)"
    )]
    NoBodies(String),
    /// The loss became NaN or infinite.
    #[error("the loss diverged (not finite) at epoch {epoch}")]
    Diverged {
        /// Epoch where it happened.
        epoch: usize,
    },
}

/// Saved progress, beside the model in a checkpoint directory.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct CheckpointState {
    config: TrainConfig,
    epochs_done: usize,
    history: Vec<EpochRecord>,
    /// [`data_fingerprint`] of the recordings trained on; absent in checkpoints written
    /// before it was kept, which resume unchecked.
    #[serde(default)]
    data_fingerprint: Option<u32>,
}

/// A CRC-32 of the recordings a run trains on (names, frame counts, target poses, masks,
/// bodies), kept in the checkpoint: a resume on other data (another performer, other pieces,
/// other players) would silently continue one run's weights on another's data and match
/// neither, so it is refused.
fn data_fingerprint(recordings: &[Recording]) -> u32 {
    let mut crc = crc32fast::Hasher::new();
    crc.update(&(recordings.len() as u64).to_le_bytes());
    for r in recordings {
        crc.update(&(r.name.len() as u64).to_le_bytes());
        crc.update(r.name.as_bytes());
        crc.update(&(r.frames.len() as u64).to_le_bytes());
        for pose in &r.poses {
            for v in pose.joints.as_flattened() {
                crc.update(&v.to_le_bytes());
            }
        }
        for valid in &r.valid {
            crc.update(&valid.map(u8::from));
        }
        crc.update(&(r.bodies.len() as u64).to_le_bytes());
        for body in &r.bodies {
            for v in body.joints_m.as_flattened() {
                crc.update(&v.to_le_bytes());
            }
        }
    }
    crc.finalize()
}

/// The settings a checkpoint was made with that differ from the asked ones, named as options
/// (`--speed-weight 0.0 then, 3.0 now`):
/// every one but those a resumed run may change (the epoch count, the epochs averaged at the
/// end, the step limit of tests).
fn changed_settings(held: &TrainConfig, asked: &TrainConfig) -> Vec<String> {
    let comparable = |c: &TrainConfig| TrainConfig {
        epochs: 0,
        average_epochs: 0,
        max_steps: None,
        ..c.clone()
    };
    let (held, asked) = (
        serde_json::to_value(comparable(held)).unwrap_or_default(),
        serde_json::to_value(comparable(asked)).unwrap_or_default(),
    );
    let (Some(held), Some(asked)) = (held.as_object(), asked.as_object()) else {
        return Vec::new();
    };
    asked
        .iter()
        .filter(|(key, value)| held.get(*key) != Some(*value))
        .map(|(key, value)| {
            let then = held.get(key).map_or("unset".to_owned(), |v| v.to_string());
            format!("--{} {then} then, {value} now", key.replace('_', "-"))
        })
        .collect()
}

/// One chunk slot of one stream: frames `start..start + len` of a recording.
#[derive(Clone, Copy, Debug)]
struct ChunkRef {
    recording: usize,
    start: usize,
    /// Restart the LSTM state before this chunk (a recording starts here).
    reset: bool,
}

/// Streams of chunks for one epoch: recordings in a seeded order, balanced over the streams.
fn plan_streams(
    recordings: &[Recording],
    config: &TrainConfig,
    rng: &mut ChaCha8Rng,
) -> Vec<Vec<Option<ChunkRef>>> {
    let mut order: Vec<usize> = (0..recordings.len()).collect();
    order.shuffle(rng);
    let mut streams: Vec<Vec<Option<ChunkRef>>> = vec![Vec::new(); config.batch_size.max(1)];
    for r in order {
        let shortest = (0..streams.len())
            .min_by_key(|&s| streams[s].len())
            .unwrap_or(0);
        let frames = recordings[r].frames.len();
        for (k, start) in (0..frames).step_by(config.chunk_frames).enumerate() {
            streams[shortest].push(Some(ChunkRef {
                recording: r,
                start,
                reset: k == 0,
            }));
        }
    }
    balance_streams(&mut streams);
    let longest = streams.iter().map(Vec::len).max().unwrap_or(0);
    for s in &mut streams {
        s.resize(longest, None);
    }
    streams
}

/// Moves chunks off streams longer than the balanced length (all chunks over all streams,
/// rounded up) onto the shortest streams, so that every step trains on full batches even
/// when there are fewer recordings than streams. Each moved run of chunks starts with a fresh
/// state. Streams already within the balanced length stay as they are, so a corpus that
/// balances by whole recordings keeps its plan.
fn balance_streams(streams: &mut [Vec<Option<ChunkRef>>]) {
    let total: usize = streams.iter().map(Vec::len).sum();
    let balanced = total.div_ceil(streams.len().max(1));
    for s in 0..streams.len() {
        while streams[s].len() > balanced {
            // Some stream is shorter than `balanced`, since the total is at most
            // `balanced * streams.len()` and this one is longer.
            let Some(shortest) = (0..streams.len()).min_by_key(|&k| streams[k].len()) else {
                return;
            };
            let take = (balanced - streams[shortest].len()).min(streams[s].len() - balanced);
            let at = streams[s].len() - take;
            let mut moved = streams[s].split_off(at);
            if let Some(Some(first)) = moved.first_mut() {
                first.reset = true;
            }
            streams[shortest].append(&mut moved);
        }
    }
}

/// Host buffers of one step: windows, targets, masks.
struct StepBatch {
    roll: Vec<f32>,
    metric: Vec<f32>,
    target: Vec<f32>,
    /// Coordinates per joint of the targets: 2 (image) or 3 (body).
    coords: usize,
    /// Per value (16, or 24 for 3-D, per frame): 1 where the joint is valid.
    mask: Vec<f32>,
    /// Per limb coordinate (14, or 21 for 3-D, per frame): 1 where both ends are valid.
    limb_mask: Vec<f32>,
    /// Per stream: 0 where the state restarts.
    keep_state: Vec<f32>,
    /// Per stream: 1 when its chunk is whole and every joint of it valid (the motion term's
    /// standard deviations and steps are taken over such chunks only).
    whole_chunk: Vec<f32>,
    /// Frames with at least one valid joint (the loss averages over these).
    valid_frames: usize,
    /// Frames of recordings in the step (the chunks' frames, not the empty slots).
    frames: usize,
}

fn build_step(
    recordings: &[Recording],
    chunks: &[Option<ChunkRef>],
    t_len: usize,
    mode: MetricMode,
    channels: usize,
    output: OutputSpace,
) -> StepBatch {
    let b = chunks.len();
    let n = b * t_len;
    let width = strip_columns(t_len);
    let (values, coords) = (output.values(), output.coords());
    let mut batch = StepBatch {
        roll: vec![0.0; b * channels * PITCHES * width],
        metric: vec![0.0; b * METRIC_ROWS * width],
        target: vec![0.0; n * values],
        coords,
        mask: vec![0.0; n * values],
        limb_mask: vec![0.0; n * LIMBS.len() * coords],
        keep_state: vec![1.0; b],
        whole_chunk: vec![0.0; b],
        valid_frames: 0,
        frames: 0,
    };
    for (s, chunk) in chunks.iter().enumerate() {
        let Some(chunk) = chunk else {
            batch.keep_state[s] = 0.0;
            continue;
        };
        if chunk.reset {
            batch.keep_state[s] = 0.0;
        }
        let rec = &recordings[chunk.recording];
        let roll =
            &mut batch.roll[s * channels * PITCHES * width..(s + 1) * channels * PITCHES * width];
        let metric = &mut batch.metric[s * METRIC_ROWS * width..(s + 1) * METRIC_ROWS * width];
        piece_strip(
            &rec.frames,
            chunk.start,
            t_len,
            mode,
            channels,
            roll,
            metric,
        );
        let end = chunk.start + t_len;
        if end <= rec.frames.len() && rec.valid[chunk.start..end].iter().flatten().all(|&v| v) {
            batch.whole_chunk[s] = 1.0;
        }
        for t in 0..t_len {
            let f = chunk.start + t;
            if f >= rec.frames.len() {
                break;
            }
            let i = s * t_len + t;
            let target = &mut batch.target[i * values..(i + 1) * values];
            match output {
                OutputSpace::Image2d => target.copy_from_slice(&rec.poses[f].to_interleaved()),
                // train() checked that every recording has its bodies.
                OutputSpace::Body3d => target.copy_from_slice(&body_values(&rec.bodies[f])),
            }
            let valid = rec.valid[f];
            let mask = &mut batch.mask[i * values..(i + 1) * values];
            for (xyz, &v) in mask.chunks_exact_mut(coords).zip(&valid) {
                xyz.fill(v as u8 as f32);
            }
            for (l, &(a, c)) in LIMBS.iter().enumerate() {
                let m = (valid[a] && valid[c]) as u8 as f32;
                let at = (i * LIMBS.len() + l) * coords;
                batch.limb_mask[at..at + coords].fill(m);
            }
            batch.valid_frames += valid.iter().any(|&v| v) as usize;
            batch.frames += 1;
        }
    }
    batch
}

/// Limb displacement vectors `child - parent` of joints with `coords` coordinates each:
/// `[n, 16]` -> `[n, 14]` in 2-D, `[n, 24]` -> `[n, 21]` in 3-D.
fn limbs(poses: Tensor<2>, coords: usize) -> Tensor<2> {
    let parts: Vec<Tensor<2>> = LIMBS
        .iter()
        .map(|&(a, c)| {
            poses.clone().narrow(1, coords * c, coords)
                - poses.clone().narrow(1, coords * a, coords)
        })
        .collect();
    Tensor::cat(parts, 1)
}

/// Per chunk and coordinate of `[chunks, frames, values]` poses: the standard deviation over
/// the frames and the mean absolute step, `[chunks, 1, values]` each.
fn motion_stats(poses: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
    let t_len = poses.dims()[1];
    let mean = poses.clone().mean_dim(1);
    let std = (poses.clone() - mean)
        .powi_scalar(2)
        .mean_dim(1)
        .add_scalar(1e-8)
        .sqrt();
    let steps = poses.clone().narrow(1, 1, t_len - 1) - poses.narrow(1, 0, t_len - 1);
    (std, steps.abs().mean_dim(1))
}

/// The paper's loss on one batch, plus the spread and speed terms at `[spread, speed]`
/// weights when they are above 0; returns (loss, joint L1 per valid coordinate).
fn loss(
    pred: Tensor<2>,
    batch: &StepBatch,
    limb_term: bool,
    [spread_weight, speed_weight]: [f32; 2],
    device: &Device,
) -> (Tensor<1>, Tensor<1>) {
    let values = JOINT_COUNT * batch.coords;
    let n = batch.target.len() / values;
    let target: Tensor<2> =
        Tensor::from_data(TensorData::new(batch.target.clone(), [n, values]), device);
    let mask: Tensor<2> =
        Tensor::from_data(TensorData::new(batch.mask.clone(), [n, values]), device);
    let frames = batch.valid_frames.max(1) as f64;
    let coords = batch.mask.iter().sum::<f32>().max(1.0) as f64;
    let joint_abs = (pred.clone() - target.clone()).abs() * mask;
    // Per frame: the sum over its 16 (or 24) values, averaged over frames (as torch_ref).
    let mut joint_loss = joint_abs.clone().sum() / frames;
    let joint_mae = joint_abs.sum().detach() / coords;
    let chunks = batch.whole_chunk.len();
    let t_len = n / chunks.max(1);
    let whole_chunks: f32 = batch.whole_chunk.iter().sum();
    if (spread_weight > 0.0 || speed_weight > 0.0) && t_len > 1 && whole_chunks > 0.0 {
        let whole: Tensor<3> = Tensor::from_data(
            TensorData::new(batch.whole_chunk.clone(), [chunks, 1, 1]),
            device,
        );
        let (pred_std, pred_step) = motion_stats(pred.clone().reshape([chunks, t_len, values]));
        let (target_std, target_step) =
            motion_stats(target.clone().reshape([chunks, t_len, values]));
        let gap = (pred_std - target_std).abs().mul_scalar(spread_weight)
            + (pred_step - target_step).abs().mul_scalar(speed_weight);
        // Per chunk: the sum over its coordinates, averaged over whole chunks.
        joint_loss = joint_loss + (gap * whole).sum().div_scalar(whole_chunks);
    }
    if !limb_term {
        return (joint_loss, joint_mae);
    }
    let limb_mask: Tensor<2> = Tensor::from_data(
        TensorData::new(batch.limb_mask.clone(), [n, LIMBS.len() * batch.coords]),
        device,
    );
    let limb_loss = ((limbs(pred, batch.coords) - limbs(target, batch.coords)).abs() * limb_mask)
        .sum()
        / frames;
    (joint_loss + limb_loss, joint_mae)
}

fn checkpoint_error(path: &Path, reason: impl ToString) -> TrainError {
    TrainError::Checkpoint {
        path: path.to_owned(),
        reason: reason.to_string(),
    }
}

/// Trains a model; with `checkpoint_dir` it saves after every epoch and resumes from what the
/// directory holds. `start` is the model to begin from when not resuming.
pub fn train(
    start: Option<PianistModel>,
    model_config: ModelConfig,
    recordings: &[Recording],
    config: &TrainConfig,
    checkpoint_dir: Option<&Path>,
    progress: &mut dyn FnMut(&TrainEvent),
) -> Result<(PianistModel, Vec<EpochRecord>), TrainError> {
    config.validate()?;
    let total_frames: usize = recordings.iter().map(|r| r.frames.len()).sum();
    if total_frames == 0 {
        return Err(TrainError::NoData(format!(
            "{} recordings with no frames",
            recordings.len()
        )));
    }
    if recordings
        .iter()
        .any(|r| r.poses.len() != r.frames.len() || r.valid.len() != r.frames.len())
    {
        return Err(TrainError::NoData(
            "a recording has different numbers of frames and poses".into(),
        ));
    }
    let device = training_device().autodiff();
    let fingerprint = data_fingerprint(recordings);
    let mut history = Vec::new();
    let mut epochs_done = 0;
    let asked_output = model_config.output;
    let mut model =
        start.unwrap_or_else(|| PianistModel::new_seeded(model_config, &device, config.seed));
    let resumed = match checkpoint_dir {
        Some(dir) if dir.join("state.json").exists() => {
            let text = std::fs::read_to_string(dir.join("state.json"))
                .map_err(|e| checkpoint_error(dir, e))?;
            let state: CheckpointState =
                serde_json::from_str(&text).map_err(|e| checkpoint_error(dir, e))?;
            let changed = changed_settings(&state.config, config);
            if !changed.is_empty() {
                return Err(checkpoint_error(
                    dir,
                    format!(
                        "was made with other settings ({}); resume with the same ones or use \
                         another checkpoint directory",
                        changed.join(", ")
                    ),
                ));
            }
            if state
                .data_fingerprint
                .is_some_and(|held| held != fingerprint)
            {
                return Err(checkpoint_error(
                    dir,
                    "was made on other training data (other pieces, players, hands or \
                     performer); resume with the same data or use another checkpoint directory",
                ));
            }
            model = PianistModel::load(&dir.join("model.safetensors"))?;
            // The same weights with their parameter ids, which the optimizer's state is keyed
            // by (SafeTensors keeps no ids): without them Adam's moments would start again.
            let with_ids = dir.join(NET_WITH_IDS);
            if with_ids.exists() {
                model
                    .net
                    .load_from(&mut BurnpackStore::from_file(&with_ids))
                    .map_err(|e| checkpoint_error(dir, format!("{e:?}")))?;
            }
            let (held, asked) = (model.header.config.output, asked_output);
            if held != asked {
                return Err(checkpoint_error(
                    dir,
                    format!(
                        "holds a model with {} output, not {}; use another checkpoint directory",
                        held.name(),
                        asked.name()
                    ),
                ));
            }
            epochs_done = state.epochs_done;
            history = state.history;
            true
        }
        _ => false,
    };
    let channels = model.header.config.roll_channels;
    let output = model.header.config.output;
    if output == OutputSpace::Body3d {
        if let Some(r) = recordings.iter().find(|r| r.bodies.len() != r.frames.len()) {
            return Err(TrainError::NoBodies(r.name.clone()));
        }
    }
    // Moved to the training device (a no-op for a fresh network, which starts there; a
    // resumed or given model comes from the inference device).
    let mut net: PianistNet = model.net.fork(&device).train();
    let mode: MetricMode = config.metric.into();
    let adam = |decay: bool| {
        let c = AdamConfig::new();
        if decay {
            c.with_weight_decay(Some(WeightDecayConfig::new(config.weight_decay)))
                .init()
        } else {
            c.init()
        }
    };
    let stage = |epoch: usize| epoch < config.joint_only_epochs;
    let mut optimizer = adam(stage(epochs_done));
    if resumed && checkpoint_dir.is_some_and(|d| d.join("optimizer.bpk").exists()) {
        let dir = checkpoint_dir.expect("checked");
        optimizer = optimizer
            .load(dir.join("optimizer.bpk"))
            .map_err(|e| checkpoint_error(dir, format!("{e:?}")))?;
    }
    // The models of the epochs to average, kept beside the checkpoint so a resumed run has them.
    let averaging = config.average_epochs > 1;
    let averaged_from = config.epochs + 1 - config.average_epochs;
    let mut to_average = Vec::new();
    if let (true, Some(dir)) = (averaging, checkpoint_dir) {
        for epoch in averaged_from..=epochs_done.min(config.epochs) {
            to_average.push(PianistModel::load(&averaged_path(dir, epoch))?);
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    // Skip the stream orders of the epochs already done, so a resumed run equals an unbroken one.
    for _ in 0..epochs_done {
        plan_streams(recordings, config, &mut rng);
    }
    let mut steps_total = 0usize;
    for epoch in epochs_done..config.epochs {
        if epoch == config.joint_only_epochs && epoch > 0 {
            // Stage 2 starts with a fresh optimizer without weight decay.
            optimizer = adam(false);
        }
        let limb_term = !stage(epoch);
        let streams = plan_streams(recordings, config, &mut rng);
        let steps = streams.first().map_or(0, Vec::len);
        let started = Instant::now();
        let (mut loss_sum, mut mae_sum, mut frames_done) = (0.0, 0.0, 0usize);
        let mut state: Option<NetState> = None;
        for step in 0..steps {
            let chunks: Vec<Option<ChunkRef>> = streams.iter().map(|s| s[step]).collect();
            let batch = build_step(
                recordings,
                &chunks,
                config.chunk_frames,
                mode,
                channels,
                output,
            );
            let b = chunks.len();
            let n = b * config.chunk_frames;
            let keep: Tensor<2> =
                Tensor::from_data(TensorData::new(batch.keep_state.clone(), [b, 1]), &device);
            state = state.map(|s| {
                let k = |st: burn::nn::LstmState<2>| {
                    burn::nn::LstmState::new(st.cell * keep.clone(), st.hidden * keep.clone())
                };
                NetState {
                    lstm1: k(s.lstm1),
                    lstm2: k(s.lstm2),
                }
            });
            let width = strip_columns(config.chunk_frames);
            let roll = Tensor::from_data(
                TensorData::new(batch.roll.clone(), [b, channels, PITCHES, width]),
                &device,
            );
            let metric = Tensor::from_data(
                TensorData::new(batch.metric.clone(), [b, 1, METRIC_ROWS, width]),
                &device,
            );
            let (out, new_state) = net.forward_strips(roll, metric, config.chunk_frames, state);
            state = Some(new_state.detach());
            let (loss_value, mae) = loss(
                out.reshape([n, output.values()]),
                &batch,
                limb_term,
                [config.spread_weight, config.speed_weight],
                &device,
            );
            let loss_host = to_vec(loss_value.clone())[0] as f64;
            if !loss_host.is_finite() {
                return Err(TrainError::Diverged { epoch: epoch + 1 });
            }
            let grads = GradientsParams::from_grads(loss_value.backward(), &net);
            net = optimizer.step(config.learning_rate, net, grads);
            loss_sum += loss_host;
            mae_sum += to_vec(mae)[0] as f64;
            frames_done += batch.frames;
            steps_total += 1;
            progress(&TrainEvent::Step {
                epoch: epoch + 1,
                step: step + 1,
                steps_per_epoch: steps,
                loss: loss_host,
                frames_per_s: frames_done as f64 / started.elapsed().as_secs_f64().max(1e-9),
            });
            if config.max_steps.is_some_and(|m| steps_total >= m) {
                break;
            }
        }
        let done_steps = steps.max(1) as f64;
        let record = EpochRecord {
            epoch: epoch + 1,
            loss: loss_sum / done_steps,
            joint_mae: mae_sum / done_steps,
            frames_per_s: frames_done as f64 / started.elapsed().as_secs_f64().max(1e-9),
        };
        history.push(record.clone());
        model.net = net.valid().to_device(&default_device());
        if averaging && epoch + 1 >= averaged_from {
            if let Some(dir) = checkpoint_dir {
                model.save(&averaged_path(dir, epoch + 1))?;
            }
            to_average.push(model.clone());
        }
        if let Some(dir) = checkpoint_dir {
            save_checkpoint(
                dir,
                &model,
                &optimizer,
                config,
                fingerprint,
                epoch + 1,
                &history,
            )?;
        }
        progress(&TrainEvent::Epoch(record));
        if config.max_steps.is_some_and(|m| steps_total >= m) {
            break;
        }
    }
    model.net = net.valid().to_device(&default_device());
    if !to_average.is_empty() {
        model = crate::network::average::average_models(&to_average)?;
    }
    Ok((model, history))
}

/// The checkpoint's network in burn's own format, which keeps the parameter ids.
const NET_WITH_IDS: &str = "net.bpk";

/// Where a checkpoint directory keeps the model of an epoch to average.
fn averaged_path(dir: &Path, epoch: usize) -> PathBuf {
    dir.join(format!("epoch-{epoch}.safetensors"))
}

fn save_checkpoint(
    dir: &Path,
    model: &PianistModel,
    optimizer: &burn::optim::ModuleOptimizer,
    config: &TrainConfig,
    data_fingerprint: u32,
    epochs_done: usize,
    history: &[EpochRecord],
) -> Result<(), TrainError> {
    std::fs::create_dir_all(dir).map_err(|e| checkpoint_error(dir, e))?;
    model.save(&dir.join("model.safetensors"))?;
    let tmp = dir.join("net.bpk.tmp");
    model
        .net
        .save_into(&mut BurnpackStore::from_file(&tmp).overwrite(true))
        .map_err(|e| checkpoint_error(dir, format!("{e:?}")))?;
    std::fs::rename(&tmp, dir.join(NET_WITH_IDS)).map_err(|e| checkpoint_error(dir, e))?;
    let tmp = dir.join("optimizer.bpk.tmp");
    optimizer
        .save(&tmp)
        .map_err(|e| checkpoint_error(dir, format!("{e:?}")))?;
    std::fs::rename(&tmp, dir.join("optimizer.bpk")).map_err(|e| checkpoint_error(dir, e))?;
    let state = CheckpointState {
        config: config.clone(),
        epochs_done,
        history: history.to_vec(),
        data_fingerprint: Some(data_fingerprint),
    };
    let json = serde_json::to_string_pretty(&state).map_err(|e| checkpoint_error(dir, e))?;
    crate::io::atomic::write_atomically(&dir.join("state.json"), |w| w.write_all(json.as_bytes()))
        .map_err(|e| checkpoint_error(dir, e))?;
    write_loss_csv(&dir.join("loss.csv"), history).map_err(|e| checkpoint_error(dir, e))
}

/// Writes the loss curve as CSV (`epoch,loss,joint_mae,frames_per_s`).
pub fn write_loss_csv(
    path: &Path,
    history: &[EpochRecord],
) -> Result<(), crate::io::atomic::AtomicWriteError> {
    crate::io::atomic::write_atomically(path, |w| {
        writeln!(w, "epoch,loss,joint_mae,frames_per_s")?;
        for r in history {
            writeln!(
                w,
                "{},{},{},{:.1}",
                r.epoch, r.loss, r.joint_mae, r.frames_per_s
            )?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::metric::MetricClass;
    use crate::skeleton::POSE_VALUES;

    /// A recording where the target follows the notes, so there is something to learn.
    fn toy_recording(name: &str, frames: usize, seed: u64) -> Recording {
        let mut s = seed;
        let mut inputs = Vec::new();
        let mut poses = Vec::new();
        for f in 0..frames {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
            let mut frame = FrameInput {
                metric: if f % 15 == 0 {
                    MetricClass::Beat
                } else {
                    MetricClass::NoBeat
                },
                ..Default::default()
            };
            let key = 40 + ((s >> 50) % 40) as u8;
            frame.keys_down.insert(key);
            inputs.push(frame);
            let x = (key as f32 - 60.0) / 20.0;
            poses.push(Pose::from_interleaved(&[
                x, -x, 0.5, 0.1, -0.5, 0.2, x, 0.3, 0.1, 0.1, x, 0.0, -x, 0.4, 0.2, -0.2,
            ]));
        }
        Recording {
            name: name.into(),
            frames: inputs,
            poses,
            valid: vec![[true; JOINT_COUNT]; frames],
            bodies: Vec::new(),
        }
    }

    fn small_config() -> TrainConfig {
        TrainConfig {
            epochs: 2,
            joint_only_epochs: 1,
            chunk_frames: 8,
            batch_size: 2,
            learning_rate: 3e-3,
            ..Default::default()
        }
    }

    /// A fresh 2-D model trained on `recs` without progress reports.
    fn train_2d(
        recs: &[Recording],
        config: &TrainConfig,
        dir: Option<&Path>,
    ) -> Result<(PianistModel, Vec<EpochRecord>), TrainError> {
        train(None, ModelConfig::default(), recs, config, dir, &mut |_| {})
    }

    #[test]
    fn loss_goes_down_and_masks_apply() {
        let recs = vec![toy_recording("a", 24, 1), toy_recording("b", 20, 2)];
        let config = TrainConfig {
            epochs: 4,
            ..small_config()
        };
        let (_, history) = train_2d(&recs, &config, None).unwrap();
        assert_eq!(history.len(), 4);
        assert!(history[3].joint_mae < history[0].joint_mae, "{history:?}");
        // Masked joints never count: a recording with every joint invalid trains on nothing.
        let mut hidden = toy_recording("c", 16, 3);
        hidden.valid = vec![[false; JOINT_COUNT]; 16];
        let one_epoch = TrainConfig {
            epochs: 1,
            ..small_config()
        };
        let (_, h) = train_2d(&[hidden], &one_epoch, None).unwrap();
        assert_eq!(h[0].loss, 0.0);
    }

    #[test]
    fn a_3d_model_learns_the_performers_bodies_and_refuses_recordings_without() {
        let (recs, _) = crate::training::dataset::synthetic_recordings(
            2,
            4.0,
            3,
            &crate::training::dataset::style_presets(),
            crate::training::dataset::TrainingHands::ByPart,
        );
        assert!(recs.iter().all(|r| r.bodies.len() == r.frames.len()));
        let model_config = ModelConfig {
            output: OutputSpace::Body3d,
            ..ModelConfig::default()
        };
        let config = TrainConfig {
            epochs: 4,
            joint_only_epochs: 2,
            chunk_frames: 16,
            batch_size: 4,
            learning_rate: 3e-3,
            ..Default::default()
        };
        let (model, history) = train(
            None,
            model_config.clone(),
            &recs,
            &config,
            None,
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(model.header.config.output, OutputSpace::Body3d);
        assert_eq!(model.net.output_values(), 24);
        assert!(
            history[1].joint_mae < history[0].joint_mae,
            "stage 1: {history:?}"
        );
        assert!(
            history[3].joint_mae < history[2].joint_mae,
            "stage 2: {history:?}"
        );
        let flat = toy_recording("motion file", 20, 1);
        let err = train(None, model_config, &[flat], &config, None, &mut |_| {}).unwrap_err();
        assert!(matches!(err, TrainError::NoBodies(_)), "{err}");
        assert!(
            err.to_string().starts_with("motion file: no 3-D body"),
            "{err}"
        );
    }

    #[test]
    fn the_3d_limb_term_covers_three_coordinates() {
        let device = training_device();
        let n = 2;
        // One value per joint coordinate; the limb vectors differ only in z.
        let target: Vec<f32> = (0..n * 24)
            .map(|i| (i % 3 == 2) as u8 as f32 * (i / 3) as f32)
            .collect();
        let batch = StepBatch {
            roll: Vec::new(),
            metric: Vec::new(),
            target: target.clone(),
            coords: 3,
            mask: vec![1.0; n * 24],
            limb_mask: vec![1.0; n * LIMBS.len() * 3],
            keep_state: vec![1.0; 1],
            whole_chunk: vec![0.0; 1],
            valid_frames: n,
            frames: n,
        };
        let pred = |v: Vec<f32>| Tensor::from_data(TensorData::new(v, [n, 24]), &device);
        let at_target = to_vec(loss(pred(target.clone()), &batch, true, [0.0, 0.0], &device).0)[0];
        assert!(at_target.abs() < 1e-6);
        // Every z moved by 1: 8 joints x 1 per frame, limbs unchanged.
        let shifted: Vec<f32> = target
            .iter()
            .enumerate()
            .map(|(i, v)| v + (i % 3 == 2) as u8 as f32)
            .collect();
        let l = to_vec(loss(pred(shifted), &batch, true, [0.0, 0.0], &device).0)[0];
        assert!((l - 8.0).abs() < 1e-4, "{l}");
    }

    #[test]
    fn the_motion_term_asks_for_the_targets_spread_and_speed() {
        let device = training_device();
        let (chunks, t_len) = (2, 8);
        let n = chunks * t_len;
        // Targets swing; a still prediction at their mean has the same joint L1 either way.
        let target: Vec<f32> = (0..n * POSE_VALUES)
            .map(|i| {
                if (i / POSE_VALUES) % 2 == 0 {
                    0.5
                } else {
                    -0.5
                }
            })
            .collect();
        let batch = StepBatch {
            roll: Vec::new(),
            metric: Vec::new(),
            target: target.clone(),
            coords: 2,
            mask: vec![1.0; n * POSE_VALUES],
            limb_mask: vec![1.0; n * LIMBS.len() * 2],
            keep_state: vec![1.0; chunks],
            whole_chunk: vec![1.0; chunks],
            valid_frames: n,
            frames: n,
        };
        let eval = |pred: &[f32], weight: [f32; 2]| {
            let pred = Tensor::from_data(TensorData::new(pred.to_vec(), [n, POSE_VALUES]), &device);
            to_vec(loss(pred, &batch, false, weight, &device).0)[0]
        };
        let still = vec![0.0; n * POSE_VALUES];
        assert!((eval(&still, [0.0, 0.0]) - 8.0).abs() < 1e-4);
        // Spread 0.5 and step 1 per coordinate missing: 16 x (2 x 0.5 + 3 x 1) per chunk.
        let both = eval(&still, [2.0, 3.0]);
        assert!((both - (8.0 + 16.0 * 4.0)).abs() < 1e-2, "{both}");
        assert!((eval(&still, [2.0, 0.0]) - 24.0).abs() < 1e-2);
        // The target itself pays nothing, with or without the terms.
        assert!(eval(&target, [2.0, 3.0]).abs() < 1e-3);
        // A part chunk (the end of a recording) leaves the term out.
        let batch = StepBatch {
            whole_chunk: vec![0.0; chunks],
            ..batch
        };
        let pred = Tensor::from_data(TensorData::new(still, [n, POSE_VALUES]), &device);
        assert!((to_vec(loss(pred, &batch, false, [2.0, 3.0], &device).0)[0] - 8.0).abs() < 1e-4);
    }

    #[test]
    fn seeded_runs_repeat_and_resume_equals_unbroken() {
        let recs = vec![toy_recording("a", 20, 5), toy_recording("b", 18, 6)];
        let config = small_config();
        let run = |dir: Option<&Path>, config: &TrainConfig| train_2d(&recs, config, dir).unwrap();
        let (m1, h1) = run(None, &config);
        let (m2, h2) = run(None, &config);
        assert_eq!(
            h1.iter().map(|r| r.loss).collect::<Vec<_>>(),
            h2.iter().map(|r| r.loss).collect::<Vec<_>>()
        );
        assert_eq!(
            to_vec(m1.net.out.weight.val()),
            to_vec(m2.net.out.weight.val())
        );
        let dir = tempfile::tempdir().unwrap();
        run(
            Some(dir.path()),
            &TrainConfig {
                epochs: 1,
                ..config.clone()
            },
        );
        assert!(
            dir.path().join("model.safetensors").exists() && dir.path().join("loss.csv").exists()
        );
        let (m3, h3) = run(Some(dir.path()), &config);
        assert_eq!(h3.len(), 2);
        assert!(
            (h3[1].loss - h1[1].loss).abs() < 1e-5 * h1[1].loss.abs().max(1.0),
            "{h3:?} vs {h1:?}"
        );
        let (a, b) = (
            to_vec(m3.net.out.weight.val()),
            to_vec(m1.net.out.weight.val()),
        );
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5));
        // The checkpoint holds a 2-D model: resuming it as a 3-D one is a clear error.
        let body3d = ModelConfig {
            output: OutputSpace::Body3d,
            ..ModelConfig::default()
        };
        let err = train(None, body3d, &recs, &config, Some(dir.path()), &mut |_| {})
            .expect_err("a 2-D checkpoint for a 3-D model");
        assert!(
            err.to_string()
                .contains("holds a model with image2d output, not body3d"),
            "{err}"
        );
        // Other settings, or other data, would continue one run on another's: refused.
        let other_speed = TrainConfig {
            speed_weight: 3.0,
            ..config.clone()
        };
        let err = train_2d(&recs, &other_speed, Some(dir.path())).expect_err("other settings");
        assert!(
            err.to_string().contains("--speed-weight 0.0 then, 3.0 now"),
            "{err}"
        );
        let other_data = vec![toy_recording("a", 20, 5), toy_recording("b", 18, 7)];
        let err = train_2d(&other_data, &config, Some(dir.path())).expect_err("other data");
        assert!(err.to_string().contains("other training data"), "{err}");
        // More epochs on the same data and settings is what resuming is for.
        let more = TrainConfig {
            epochs: config.epochs + 1,
            ..config.clone()
        };
        let (_, h4) = train_2d(&recs, &more, Some(dir.path())).unwrap();
        assert_eq!(h4.len(), config.epochs + 1);
    }

    #[test]
    fn resumed_and_averaged_runs_equal_unbroken_ones() {
        let recs = vec![toy_recording("a", 20, 5), toy_recording("b", 18, 6)];
        let epochs = |n: usize, average_epochs: usize| TrainConfig {
            epochs: n,
            joint_only_epochs: 1,
            average_epochs,
            ..small_config()
        };
        let run =
            |dir: Option<&Path>, config: &TrainConfig| train_2d(&recs, config, dir).unwrap().0;
        let weights = |m: &PianistModel| to_vec(m.net.out.weight.val());
        // The last two of three epochs, by hand: the models of unaveraged runs of 2 and 3 epochs.
        let (second, third) = (run(None, &epochs(2, 0)), run(None, &epochs(3, 0)));
        let by_hand = crate::network::average::average_models(&[second, third.clone()]).unwrap();
        let averaged = run(None, &epochs(3, 2));
        assert_eq!(weights(&averaged), weights(&by_hand));
        assert_ne!(weights(&averaged), weights(&third));
        // Interrupted before the epochs to average and within them, then resumed: the same
        // model (the second run's checkpoint keeps the model of epoch 2 to average).
        let gap = |a: &PianistModel, b: &PianistModel| {
            let (a, b) = (weights(a), weights(b));
            a.iter()
                .zip(&b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f32::max)
        };
        // Resumed within a stage, where Adam's moments carry over (they are keyed by the
        // parameter ids the checkpoint's `net.bpk` keeps): the unbroken run's weights.
        let dir = tempfile::tempdir().unwrap();
        run(Some(dir.path()), &epochs(2, 0));
        let resumed = run(Some(dir.path()), &epochs(3, 0));
        assert!(gap(&resumed, &third) < 1e-5, "{}", gap(&resumed, &third));
        for (first, kept) in [(epochs(1, 0), None), (epochs(2, 2), Some("epoch-2"))] {
            let dir = tempfile::tempdir().unwrap();
            run(Some(dir.path()), &first);
            if let Some(name) = kept {
                assert!(dir.path().join(format!("{name}.safetensors")).exists());
            }
            let resumed = run(Some(dir.path()), &epochs(3, 2));
            assert!(dir.path().join("epoch-3.safetensors").exists());
            let worst = gap(&resumed, &averaged);
            assert!(
                worst < 1e-5,
                "resumed after {} epochs: {worst}",
                first.epochs
            );
        }
        // More epochs to average than epochs is a clear error.
        let err = train_2d(&recs, &epochs(2, 3), None).expect_err("--average-epochs 3 of 2");
        assert!(err.to_string().contains("--average-epochs 3"), "{err}");
    }

    /// Every chunk of every recording once per epoch, in order within a stream, with a fresh
    /// state at each recording's start.
    fn check_plan(recordings: &[Recording], config: &TrainConfig, plan: &[Vec<Option<ChunkRef>>]) {
        let mut seen: Vec<(usize, usize)> = plan
            .iter()
            .flatten()
            .flatten()
            .map(|c| (c.recording, c.start))
            .collect();
        seen.sort_unstable();
        let mut expected: Vec<(usize, usize)> = recordings
            .iter()
            .enumerate()
            .flat_map(|(r, rec)| {
                (0..rec.frames.len())
                    .step_by(config.chunk_frames)
                    .map(move |s| (r, s))
            })
            .collect();
        expected.sort_unstable();
        assert_eq!(seen, expected);
        for stream in plan {
            for pair in stream.windows(2) {
                if let [Some(a), Some(b)] = pair {
                    if !b.reset {
                        assert_eq!(
                            (b.recording, b.start),
                            (a.recording, a.start + config.chunk_frames)
                        );
                    }
                }
            }
            for chunk in stream.iter().flatten() {
                assert!(chunk.reset || chunk.start > 0);
            }
        }
    }

    #[test]
    fn few_long_recordings_fill_every_stream() {
        // Four recordings for 16 streams (a user's few long performances): before balancing,
        // 12 of the 16 chunks of every step were empty.
        let recs: Vec<Recording> = (0..4)
            .map(|k| toy_recording("r", 640 + 64 * k, k as u64))
            .collect();
        let config = TrainConfig {
            batch_size: 16,
            chunk_frames: 64,
            ..Default::default()
        };
        let plan = plan_streams(&recs, &config, &mut ChaCha8Rng::seed_from_u64(3));
        check_plan(&recs, &config, &plan);
        let chunks: usize = recs.iter().map(|r| r.frames.len().div_ceil(64)).sum();
        assert_eq!(plan[0].len(), chunks.div_ceil(16), "steps per epoch");
        for step in 0..plan[0].len() - 1 {
            assert!(
                plan.iter().all(|s| s[step].is_some()),
                "step {step} has an empty slot"
            );
        }
    }

    #[test]
    fn balanced_corpora_keep_whole_recordings_per_stream() {
        let recs: Vec<Recording> = (0..6).map(|k| toy_recording("r", 40, k)).collect();
        let config = TrainConfig {
            batch_size: 3,
            chunk_frames: 8,
            ..Default::default()
        };
        let plan = plan_streams(&recs, &config, &mut ChaCha8Rng::seed_from_u64(9));
        check_plan(&recs, &config, &plan);
        for stream in &plan {
            assert_eq!(stream.len(), 10);
            // Two whole recordings of 5 chunks: a fresh state only where each begins.
            let resets: Vec<usize> = (0..10)
                .filter(|&i| stream[i].is_some_and(|c| c.reset))
                .collect();
            assert_eq!(resets, [0, 5]);
        }
    }

    #[test]
    fn the_trained_model_comes_back_on_the_inference_device() {
        let recs = vec![toy_recording("a", 16, 1)];
        let (model, _) = train_2d(&recs, &small_config(), None).unwrap();
        let device = default_device();
        let (roll, metric) = (
            vec![0.0; crate::input::window::ROLL_LEN],
            vec![0.0; crate::input::window::METRIC_LEN],
        );
        let (out, _) = model.net.step(
            crate::network::model::roll_tensor(roll, 1, 1, &device),
            crate::network::model::metric_tensor(metric, 1, &device),
            None,
        );
        assert!(to_vec(out).iter().all(|v| v.is_finite()));
        assert_eq!(model.net.out.weight.val().device(), device);
    }

    #[test]
    fn empty_data_is_an_error() {
        let err = train_2d(&[], &small_config(), None).unwrap_err();
        assert!(matches!(err, TrainError::NoData(_)));
    }
}
