//! Trained models on disk and in memory: the network, its configuration, and the mapping from
//! normalized coordinates to the image plane.
//!
//! A model file is a SafeTensors file (readable by any SafeTensors tool) whose metadata entry
//! `skeleton-pianist` holds the JSON [`ModelHeader`]: format version, [`ModelConfig`],
//! [`ImagePlane`] and how the model was trained.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::prelude::Device;
use burn_store::{ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};

use crate::network::model::{default_device, ModelConfig, PianistNet};
use crate::skeleton::ImagePlane;

/// Metadata key of the header in the SafeTensors file.
const HEADER_KEY: &str = "skeleton-pianist";
/// Version of the header layout this build reads and writes.
pub const MODEL_FORMAT_VERSION: u32 = 1;

/// The embedded default model (trained on procedural-performer motion, see the README).
static EMBEDDED_DEFAULT: &[u8] = include_bytes!("../../assets/default_model.safetensors");

/// The embedded default 3-D model: the same network with a 3-D head, trained on the
/// procedural performer's bodies; the default for 3-D outputs (BVH, glTF, `--body3d`).
static EMBEDDED_DEFAULT_3D: &[u8] = include_bytes!("../../assets/default_model_3d.safetensors");

/// Everything about a model besides its weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelHeader {
    /// Layout version ([`MODEL_FORMAT_VERSION`]).
    pub format_version: u32,
    /// Network shape.
    pub config: ModelConfig,
    /// Mapping of normalized outputs to pixels.
    pub image_plane: ImagePlane,
    /// Free-form description: data, epochs, final loss.
    #[serde(default)]
    pub description: String,
    /// BatchNorm on each window's own statistics (what the authors' Chainer script computes).
    #[serde(default)]
    pub batch_norm_per_window: bool,
    /// Trained on the procedural performer's motion, whose postural drift no input explains:
    /// generation adds it back ([`crate::synthesis::drift::OutputDrift`]). Absent (false) in
    /// older files and in the authors' model.
    #[serde(default)]
    pub postural_drift: bool,
}

/// Why a model could not be loaded or saved.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be read.
    #[error("{path}: cannot read model file: {source}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The bytes are not a model this build understands.
    #[error("{origin}: not a Skeleton Pianist model: {reason}")]
    Format {
        /// File or source that failed.
        origin: String,
        /// What is wrong.
        reason: String,
    },
    /// The weights do not fit the network the header describes.
    #[error("{origin}: model weights do not fit the network: {reason}")]
    Shape {
        /// File or source that failed.
        origin: String,
        /// Which tensors differ.
        reason: String,
    },
    /// Writing the model failed.
    #[error("{path}: cannot write model file: {reason}")]
    Write {
        /// File that failed.
        path: PathBuf,
        /// Underlying error.
        reason: String,
    },
}

/// Checks a SafeTensors file's tensors against the network `config` describes before any of it
/// is allocated: enough values in all, and every weight finite.
fn check_tensors(bytes: &[u8], config: &ModelConfig) -> Result<(), String> {
    let tensors = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| format!("not a SafeTensors file ({e})"))?;
    let present: u64 = tensors
        .tensors()
        .iter()
        .map(|(_, t)| t.shape().iter().map(|&d| d as u64).product::<u64>())
        .sum();
    let needed = config
        .parameter_count()
        .ok_or("the header's layer sizes overflow the parameter count")?;
    if needed > present {
        return Err(format!(
            "the header describes {needed} parameters but the file holds {present} values"
        ));
    }
    check_finite_tensors(&tensors)
}

/// Fails when a float tensor of SafeTensors bytes holds NaN or infinity.
fn check_finite(bytes: &[u8]) -> Result<(), String> {
    let tensors = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| format!("not a SafeTensors file ({e})"))?;
    check_finite_tensors(&tensors)
}

fn check_finite_tensors(tensors: &safetensors::SafeTensors<'_>) -> Result<(), String> {
    use safetensors::Dtype;
    for (name, t) in tensors.tensors() {
        let bad = match t.dtype() {
            Dtype::F32 => t
                .data()
                .chunks_exact(4)
                .filter(|c| !f32::from_le_bytes([c[0], c[1], c[2], c[3]]).is_finite())
                .count(),
            Dtype::F64 => t
                .data()
                .chunks_exact(8)
                .filter(|c| {
                    !f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])
                        .is_finite()
                })
                .count(),
            _ => 0,
        };
        if bad > 0 {
            return Err(format!(
                "tensor '{}' holds {bad} non-finite values (NaN or infinity)",
                name.escape_debug()
            ));
        }
    }
    Ok(())
}

/// A network with its header, ready to run.
#[derive(Clone, Debug)]
pub struct PianistModel {
    /// The network (inference mode unless training).
    pub net: PianistNet,
    /// Shape, image plane and description.
    pub header: ModelHeader,
}

impl PianistModel {
    /// A freshly initialized model (for training).
    pub fn new(config: ModelConfig, device: &Device) -> Self {
        let net = config.init(device);
        Self::with_net(net, config)
    }

    /// A freshly initialized model drawn from `seed` (for reproducible training).
    pub fn new_seeded(config: ModelConfig, device: &Device, seed: u64) -> Self {
        let net = config.init_seeded(device, seed);
        Self::with_net(net, config)
    }

    /// A model of a new network with a default header.
    fn with_net(net: PianistNet, config: ModelConfig) -> Self {
        PianistModel {
            net,
            header: ModelHeader {
                format_version: MODEL_FORMAT_VERSION,
                config,
                image_plane: ImagePlane::default(),
                description: String::new(),
                batch_norm_per_window: false,
                postural_drift: false,
            },
        }
    }

    /// The model embedded in the binary, for callers that must not panic (the plugin).
    pub fn try_embedded_default() -> Result<Self, ModelError> {
        Self::from_bytes(EMBEDDED_DEFAULT, "embedded default model")
    }

    /// The model embedded in the binary; it always decodes (a unit test checks it).
    pub fn embedded_default() -> Self {
        Self::try_embedded_default().expect("the embedded model is checked by a unit test")
    }

    /// The embedded 3-D model ([`OutputSpace::Body3d`]), for callers that must not panic.
    ///
    /// [`OutputSpace::Body3d`]: crate::network::model::OutputSpace::Body3d
    pub fn try_embedded_default_3d() -> Result<Self, ModelError> {
        Self::from_bytes(EMBEDDED_DEFAULT_3D, "embedded default 3-D model")
    }

    /// The embedded 3-D model; it always decodes (a unit test checks it).
    pub fn embedded_default_3d() -> Self {
        Self::try_embedded_default_3d().expect("the embedded 3-D model is checked by a unit test")
    }

    /// Loads a model from a spec: `embedded` (or `embedded-2d`: the 2-D default),
    /// `embedded-3d` (the 3-D default), a model file path, or `chainer:PATH`.
    pub fn load_spec(spec: &str) -> Result<Self, ModelError> {
        if spec == "embedded" || spec == "default" || spec == "embedded-2d" {
            return Self::try_embedded_default();
        }
        if spec == "embedded-3d" {
            return Self::try_embedded_default_3d();
        }
        if let Some(path) = spec.strip_prefix("chainer:") {
            return crate::network::chainer_import::load_chainer_npz(Path::new(path));
        }
        Self::load(Path::new(spec))
    }

    /// Loads a model file.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_bytes(&bytes, &path.display().to_string())
    }

    /// Decodes a model file's bytes; `origin` names it in errors.
    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<Self, ModelError> {
        let format = |reason: String| ModelError::Format {
            origin: origin.to_owned(),
            reason,
        };
        let (_, metadata) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| format(format!("not a SafeTensors file ({e})")))?;
        let header_json = metadata
            .metadata()
            .as_ref()
            .and_then(|m| m.get(HEADER_KEY))
            .ok_or_else(|| {
                format(format!(
                    "no '{HEADER_KEY}' header in the SafeTensors metadata"
                ))
            })?;
        let header: ModelHeader =
            serde_json::from_str(header_json).map_err(|e| format(format!("bad header: {e}")))?;
        if header.format_version != MODEL_FORMAT_VERSION {
            return Err(format(format!(
                "format version {} (this build reads {MODEL_FORMAT_VERSION})",
                header.format_version
            )));
        }
        header.config.validate().map_err(format)?;
        check_tensors(bytes, &header.config).map_err(format)?;
        let device = default_device();
        let mut net = header.config.init(&device);
        let mut store = SafetensorsStore::from_bytes(Some(bytes.to_vec())).validate(true);
        let result = net.load_from(&mut store).map_err(|e| ModelError::Shape {
            origin: origin.to_owned(),
            reason: e.to_string(),
        })?;
        if !result.missing.is_empty() || !result.errors.is_empty() {
            let missing: Vec<&str> = result.missing.iter().map(|m| m.0.as_str()).collect();
            return Err(ModelError::Shape {
                origin: origin.to_owned(),
                reason: format!("missing {:?}, errors {:?}", missing, result.errors),
            });
        }
        net.batch_norm_per_window = header.batch_norm_per_window;
        Ok(PianistModel {
            net: net.valid(),
            header,
        })
    }

    /// Encodes the model as SafeTensors bytes with the header in the metadata.
    pub fn to_bytes(&self) -> Result<Vec<u8>, String> {
        let header = serde_json::to_string(&self.header).map_err(|e| e.to_string())?;
        let mut store = SafetensorsStore::from_bytes(None).metadata(HEADER_KEY, header);
        self.net.save_into(&mut store).map_err(|e| e.to_string())?;
        store.get_bytes().map_err(|e| e.to_string())
    }

    /// Saves the model atomically (a failed write leaves any old file intact).
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let write_error = |reason: String| ModelError::Write {
            path: path.to_owned(),
            reason,
        };
        let bytes = self.to_bytes().map_err(write_error)?;
        check_finite(&bytes).map_err(write_error)?;
        crate::io::atomic::write_atomically(path, |w| w.write_all(&bytes))
            .map_err(|e| write_error(e.to_string()))
    }

    /// Mapping of normalized outputs to pixels.
    pub fn image_plane(&self) -> ImagePlane {
        self.header.image_plane
    }

    /// Number of trainable values.
    pub fn parameter_count(&self) -> usize {
        self.net.num_params()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::window::{METRIC_LEN, ROLL_LEN};
    use crate::network::model::{metric_tensor, roll_tensor, to_vec};

    #[test]
    fn parameter_count_matches_the_tensors_of_real_models() {
        for bytes in [
            EMBEDDED_DEFAULT.to_vec(),
            PianistModel::new(
                ModelConfig {
                    metric_branch: false,
                    roll_channels: 2,
                    ..Default::default()
                },
                &default_device(),
            )
            .to_bytes()
            .unwrap(),
        ] {
            let model = PianistModel::from_bytes(&bytes, "test").unwrap();
            let tensors = safetensors::SafeTensors::deserialize(&bytes).unwrap();
            let present: u64 = tensors
                .tensors()
                .iter()
                .map(|(_, t)| t.shape().iter().map(|&d| d as u64).product::<u64>())
                .sum();
            assert_eq!(model.header.config.parameter_count(), Some(present));
        }
    }

    #[test]
    fn nan_weights_are_refused_on_load_and_save() {
        let mut bytes = EMBEDDED_DEFAULT.to_vec();
        let n = bytes.len();
        bytes[n - 4..].copy_from_slice(&f32::NAN.to_le_bytes());
        let err = PianistModel::from_bytes(&bytes, "nan.safetensors").unwrap_err();
        assert!(err.to_string().contains("nan.safetensors"), "{err}");
        assert!(err.to_string().contains("non-finite"), "{err}");
        let model = PianistModel::embedded_default();
        let mut net = model.net.clone();
        net.out.bias = net.out.bias.map(|b| b.map(|t| t.mul_scalar(f32::NAN)));
        let broken = PianistModel {
            net,
            header: model.header.clone(),
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.safetensors");
        let err = broken.save(&path).unwrap_err();
        assert!(err.to_string().contains("non-finite"), "{err}");
        assert!(!path.exists());
    }

    #[test]
    fn embedded_model_loads_and_gives_finite_output() {
        let model = PianistModel::embedded_default();
        let device = default_device();
        let mut roll = vec![0.0; 3 * ROLL_LEN];
        for (i, v) in roll.iter_mut().enumerate() {
            *v = (i % 97 == 0) as u8 as f32;
        }
        let channels = model.header.config.roll_channels;
        let roll = roll_tensor(roll.repeat(channels), 3, channels, &device);
        let (out, _) = model.net.forward_sequence(
            roll,
            metric_tensor(vec![0.0; 3 * METRIC_LEN], 3, &device),
            1,
            None,
        );
        let out = to_vec(out);
        assert_eq!(out.len(), 48);
        assert!(out.iter().all(|v| v.is_finite()));
        assert!(EMBEDDED_DEFAULT.len() < 3_000_000);
    }

    #[test]
    fn embedded_3d_model_loads_and_gives_24_finite_values_per_frame() {
        use crate::network::model::OutputSpace;
        let model = PianistModel::embedded_default_3d();
        assert_eq!(model.header.config.output, OutputSpace::Body3d);
        assert_eq!(
            PianistModel::load_spec("embedded-3d").unwrap().header,
            model.header
        );
        assert_eq!(
            PianistModel::load_spec("embedded-2d").unwrap().header,
            PianistModel::embedded_default().header
        );
        let device = default_device();
        let channels = model.header.config.roll_channels;
        let (out, _) = model.net.forward_sequence(
            roll_tensor(vec![0.0; 2 * ROLL_LEN * channels], 2, channels, &device),
            metric_tensor(vec![0.0; 2 * METRIC_LEN], 2, &device),
            1,
            None,
        );
        let out = to_vec(out);
        assert_eq!(out.len(), 48);
        assert!(out.iter().all(|v| v.is_finite()));
        assert!(EMBEDDED_DEFAULT_3D.len() < 3_000_000);
    }

    #[test]
    fn save_and_load_round_trip() {
        let device = default_device();
        let mut model = PianistModel::new(ModelConfig::default(), &device);
        model.header.description = "test".into();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        model.save(&path).unwrap();
        let back = PianistModel::load(&path).unwrap();
        assert_eq!(back.header, model.header);
        let a = to_vec(model.net.roll_fc.weight.val());
        let b = to_vec(back.net.roll_fc.weight.val());
        assert_eq!(a, b);
    }

    #[test]
    fn the_output_space_survives_a_round_trip_and_old_headers_read_as_2d() {
        use crate::network::model::OutputSpace;
        let device = default_device();
        let model = PianistModel::new(
            ModelConfig {
                output: OutputSpace::Body3d,
                ..ModelConfig::default()
            },
            &device,
        );
        let back = PianistModel::from_bytes(&model.to_bytes().unwrap(), "3d").unwrap();
        assert_eq!(back.header.config.output, OutputSpace::Body3d);
        assert_eq!(back.net.output_values(), 24);
        assert_eq!(
            back.header.config.parameter_count(),
            model.header.config.parameter_count()
        );
        // A header written before the field existed: the embedded default's without it.
        let (_, metadata) = safetensors::SafeTensors::read_metadata(EMBEDDED_DEFAULT).unwrap();
        let json = &metadata.metadata().as_ref().unwrap()[HEADER_KEY];
        let mut old: serde_json::Value = serde_json::from_str(json).unwrap();
        old["config"]
            .as_object_mut()
            .expect("a config object")
            .remove("output");
        assert!(!old.to_string().contains("\"output\""), "{old}");
        // Nor the drift flag: an older model has no drift.
        old.as_object_mut()
            .expect("a header object")
            .remove("postural_drift");
        let header: ModelHeader = serde_json::from_value(old).unwrap();
        assert_eq!(header.config.output, OutputSpace::Image2d);
        assert!(!header.postural_drift);
        let embedded = PianistModel::embedded_default();
        assert_eq!(embedded.header.config.output, OutputSpace::Image2d);
        // Trained on the performer alone, it gets the performer's drift back.
        assert!(embedded.header.postural_drift);
        assert_eq!(embedded.net.output_values(), 16);
        // 3-D weights under a 2-D header do not load.
        let mut lying = model.clone();
        lying.header.config.output = OutputSpace::Image2d;
        let err = PianistModel::from_bytes(&lying.to_bytes().unwrap(), "lying").unwrap_err();
        assert!(matches!(err, ModelError::Shape { .. }), "{err}");
    }

    #[test]
    fn wrong_files_give_clear_errors() {
        let err = PianistModel::from_bytes(b"definitely not a model", "x.bin").unwrap_err();
        assert!(matches!(err, ModelError::Format { .. }), "{err}");
        assert!(err.to_string().starts_with("x.bin: "));
        // Weights of one shape under a header claiming another.
        let device = default_device();
        let model = PianistModel::new(ModelConfig::default(), &device);
        let mut other = model.clone();
        other.header.config.lstm1_hidden = 64;
        let bytes = {
            let header = serde_json::to_string(&other.header).unwrap();
            let mut store = SafetensorsStore::from_bytes(None).metadata(HEADER_KEY, header);
            model.net.save_into(&mut store).unwrap();
            store.get_bytes().unwrap()
        };
        let err = PianistModel::from_bytes(&bytes, "wrong.safetensors").unwrap_err();
        assert!(matches!(err, ModelError::Shape { .. }), "{err}");
        let missing = PianistModel::load(Path::new("/nonexistent/model.safetensors")).unwrap_err();
        assert!(matches!(missing, ModelError::Io { .. }));
    }
}
