//! Import of the Chainer weights the paper's authors published (`model.npz`).
//!
//! Their network is this crate's default without the metric branch. Conversions: Chainer's
//! `Linear.W` is `[out, in]` (burn: `[in, out]`); the LSTM's `upward` (input, with bias) and
//! `lateral` (hidden, no bias) matrices hold 4 gates interleaved per unit, row `4j + g` being
//! gate `g` of unit `j` with g = 0 cell input (tanh), 1 input, 2 forget, 3 output gate.

use std::collections::HashMap;
use std::path::Path;

use burn::module::{Param, RunningState};
use burn::nn::{BatchNorm, Linear, Lstm};
use burn::prelude::*;

use crate::network::file::{ModelError, ModelHeader, PianistModel, MODEL_FORMAT_VERSION};
use crate::network::model::{default_device, ModelConfig};
use crate::skeleton::ImagePlane;

/// Most values one npy array of a model.npz may declare (4 Mi, far above the authors' largest
/// array): a larger header is refused before its data is unpacked.
pub const MAX_NPY_VALUES: u64 = 1 << 22;

/// What is wrong with the shape an npy header declares (more than [`MAX_NPY_VALUES`] values,
/// or a product that overflows), read from the header text alone; `None` when it is fine or
/// not readable here (the npy reader then reports it).
fn npy_shape_problem(reader: &mut impl std::io::Read) -> Option<String> {
    let mut start = [0u8; 12];
    reader.read_exact(&mut start[..10]).ok()?;
    if &start[..6] != b"\x93NUMPY" {
        return None;
    }
    let len = if start[6] == 1 {
        u16::from_le_bytes([start[8], start[9]]) as usize
    } else {
        reader.read_exact(&mut start[10..12]).ok()?;
        u32::from_le_bytes([start[8], start[9], start[10], start[11]]) as usize
    };
    if len > 1 << 16 {
        return Some(format!("npy header of {len} bytes"));
    }
    let mut text = vec![0u8; len];
    reader.read_exact(&mut text).ok()?;
    let text = String::from_utf8_lossy(&text);
    let after = &text[text.find("'shape'")? + 7..];
    let dims = &after[after.find('(')? + 1..after.find(')')?];
    let mut count: Option<u64> = Some(1);
    for d in dims.split(',').map(str::trim).filter(|d| !d.is_empty()) {
        let d: u64 = d.trim_end_matches('L').parse().ok()?;
        count = count.and_then(|c| c.checked_mul(d));
    }
    match count {
        Some(n) if n <= MAX_NPY_VALUES => None,
        _ => Some(format!(
            "shape ({dims}) declares more than {MAX_NPY_VALUES} values"
        )),
    }
}

/// Arrays of an npz archive by name, as flat f32 with their shapes.
struct Arrays {
    origin: String,
    arrays: HashMap<String, (Vec<u64>, Vec<f32>)>,
}

impl Arrays {
    fn read(path: &Path) -> Result<Self, ModelError> {
        let origin = path.display().to_string();
        let format = |reason: String| ModelError::Format {
            origin: origin.clone(),
            reason,
        };
        let file = std::fs::File::open(path).map_err(|source| ModelError::Io {
            path: path.to_owned(),
            source,
        })?;
        let mut npz = npyz::npz::NpzArchive::new(std::io::BufReader::new(file))
            .map_err(|e| format(format!("not an npz archive ({e})")))?;
        let names: Vec<String> = npz.array_names().map(str::to_owned).collect();
        let mut arrays = HashMap::new();
        for name in names {
            // The shape is checked on the raw header first: the npy reader multiplies it out
            // unchecked.
            if let Ok(mut entry) = npz.zip_archive().by_name(&format!("{name}.npy")) {
                if let Some(problem) = npy_shape_problem(&mut entry) {
                    return Err(format(format!(
                        "array '{}': {problem}",
                        name.escape_debug()
                    )));
                }
            }
            let Some(npy) = npz
                .by_name(&name)
                .map_err(|e| format(format!("array '{name}': {e}")))?
            else {
                continue;
            };
            // Everything is checked on the npy header before the data is unpacked.
            let header = npy.header().clone();
            let shape = header.shape().to_vec();
            let shown = name.escape_debug().to_string();
            // Counters such as `bn_1/N` are integers; only f32 arrays are weights.
            let is_f32 = matches!(header.dtype(), npyz::DType::Plain(t)
                if t.type_char() == npyz::TypeChar::Float && t.size_field() == 4);
            if !is_f32 {
                continue;
            }
            let count = shape
                .iter()
                .try_fold(1u64, |n, &d| n.checked_mul(d))
                .filter(|&n| n <= MAX_NPY_VALUES)
                .ok_or_else(|| {
                    format(format!(
                        "array '{shown}' has shape {shape:?}, more than {MAX_NPY_VALUES} values"
                    ))
                })?;
            if header.order() == npyz::Order::Fortran
                && shape.iter().filter(|&&d| d > 1).count() > 1
            {
                return Err(format(format!(
                    "array '{shown}' is stored in Fortran order; the authors' arrays are in C order"
                )));
            }
            let values = npy
                .into_vec::<f32>()
                .map_err(|e| format(format!("array '{shown}': {e}")))?;
            if values.len() as u64 != count {
                return Err(format(format!(
                    "array '{shown}' holds {} values, its header says {count}",
                    values.len()
                )));
            }
            if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
                return Err(format(format!(
                    "array '{shown}' holds a non-finite weight ({bad})"
                )));
            }
            arrays.insert(name, (shape, values));
        }
        Ok(Arrays { origin, arrays })
    }

    fn get(&self, name: &str, shape: &[u64]) -> Result<&[f32], ModelError> {
        let (found, values) = self.arrays.get(name).ok_or_else(|| ModelError::Format {
            origin: self.origin.clone(),
            reason: format!("no array '{name}' (is this the authors' model.npz?)"),
        })?;
        if found != shape {
            return Err(ModelError::Shape {
                origin: self.origin.clone(),
                reason: format!("'{name}' has shape {found:?}, the network needs {shape:?}"),
            });
        }
        Ok(values)
    }
}

fn tensor<const D: usize>(values: &[f32], shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values.to_vec(), shape), device)
}

/// Chainer `[out, in]` to burn `[in, out]`.
fn transposed(values: &[f32], out: usize, inp: usize) -> Vec<f32> {
    let mut t = vec![0.0; values.len()];
    for o in 0..out {
        for i in 0..inp {
            t[i * out + o] = values[o * inp + i];
        }
    }
    t
}

fn set_linear(
    linear: &mut Linear,
    a: &Arrays,
    name: &str,
    out: usize,
    inp: usize,
    device: &Device,
) -> Result<(), ModelError> {
    let w = a.get(&format!("{name}/W"), &[out as u64, inp as u64])?;
    let b = a.get(&format!("{name}/b"), &[out as u64])?;
    linear.weight = Param::from_tensor(tensor(&transposed(w, out, inp), [inp, out], device));
    linear.bias = Some(Param::from_tensor(tensor(b, [out], device)));
    Ok(())
}

fn set_batch_norm(
    bn: &mut BatchNorm,
    a: &Arrays,
    name: &str,
    channels: usize,
    device: &Device,
) -> Result<(), ModelError> {
    let c = [channels as u64];
    bn.gamma = Param::from_tensor(tensor(
        a.get(&format!("{name}/gamma"), &c)?,
        [channels],
        device,
    ));
    bn.beta = Param::from_tensor(tensor(
        a.get(&format!("{name}/beta"), &c)?,
        [channels],
        device,
    ));
    bn.running_mean = RunningState::new(tensor(
        a.get(&format!("{name}/avg_mean"), &c)?,
        [channels],
        device,
    ));
    bn.running_var = RunningState::new(tensor(
        a.get(&format!("{name}/avg_var"), &c)?,
        [channels],
        device,
    ));
    bn.epsilon = 2e-5;
    Ok(())
}

fn set_lstm(
    lstm: &mut Lstm,
    a: &Arrays,
    name: &str,
    inp: usize,
    hidden: usize,
    device: &Device,
) -> Result<(), ModelError> {
    let four = 4 * hidden as u64;
    let up_w = a.get(&format!("{name}/upward/W"), &[four, inp as u64])?;
    let up_b = a.get(&format!("{name}/upward/b"), &[four])?;
    let lat_w = a.get(&format!("{name}/lateral/W"), &[four, hidden as u64])?;
    // Gate g's rows 4j+g, as burn's [in, hidden] matrix and [hidden] bias.
    let gate = |g: usize, w: &[f32], cols: usize| {
        let mut m = vec![0.0; cols * hidden];
        for j in 0..hidden {
            for i in 0..cols {
                m[i * hidden + j] = w[(4 * j + g) * cols + i];
            }
        }
        m
    };
    let bias = |g: usize| (0..hidden).map(|j| up_b[4 * j + g]).collect::<Vec<f32>>();
    let set = |controller: &mut burn::nn::GateController, g: usize| {
        controller.input_transform.weight =
            Param::from_tensor(tensor(&gate(g, up_w, inp), [inp, hidden], device));
        controller.input_transform.bias =
            Some(Param::from_tensor(tensor(&bias(g), [hidden], device)));
        controller.hidden_transform.weight =
            Param::from_tensor(tensor(&gate(g, lat_w, hidden), [hidden, hidden], device));
        controller.hidden_transform.bias =
            Some(Param::from_tensor(Tensor::zeros([hidden], device)));
    };
    set(&mut lstm.cell_gate, 0);
    set(&mut lstm.input_gate, 1);
    match lstm.forget_gate.as_mut() {
        Some(forget) => set(forget, 2),
        None => {
            return Err(ModelError::Format {
                origin: a.origin.clone(),
                reason: "the LSTM has no forget gate".into(),
            })
        }
    }
    set(&mut lstm.output_gate, 3);
    Ok(())
}

/// The authors' image plane from `scale_factor.txt` (`mean_x mean_y std`) beside the model,
/// or their published values when the file is absent.
fn image_plane_near(path: &Path) -> Result<ImagePlane, ModelError> {
    let Some(scale_path) = path
        .parent()
        .map(|d| d.join("scale_factor.txt"))
        .filter(|p| p.exists())
    else {
        return Ok(ImagePlane::default());
    };
    let text = std::fs::read_to_string(&scale_path).map_err(|source| ModelError::Io {
        path: scale_path.clone(),
        source,
    })?;
    let values: Vec<f32> = text
        .split_whitespace()
        .filter_map(|v| v.parse().ok())
        .collect();
    match values[..] {
        [center_x_px, center_y_px, scale_px] => Ok(ImagePlane {
            center_x_px,
            center_y_px,
            scale_px,
            ..ImagePlane::default()
        }),
        _ => Err(ModelError::Format {
            origin: scale_path.display().to_string(),
            reason: "expected three numbers: mean_x mean_y std".into(),
        }),
    }
}

/// Loads the authors' `model.npz` as a native model (no metric branch; BatchNorm with the
/// stored running averages). `scale_factor.txt` beside it sets the image plane.
pub fn load_chainer_npz(path: &Path) -> Result<PianistModel, ModelError> {
    let arrays = Arrays::read(path)?;
    let config = ModelConfig {
        metric_branch: false,
        ..ModelConfig::default()
    };
    let device = default_device();
    let mut net = config.init(&device);
    let conv1 = arrays.get("conv_1/W", &[10, 1, 5, 5])?;
    net.conv1.weight = Param::from_tensor(tensor(conv1, [10, 1, 5, 5], &device));
    net.conv1.bias = Some(Param::from_tensor(tensor(
        arrays.get("conv_1/b", &[10])?,
        [10],
        &device,
    )));
    let conv2 = arrays.get("conv_2/W", &[20, 10, 5, 5])?;
    net.conv2.weight = Param::from_tensor(tensor(conv2, [20, 10, 5, 5], &device));
    net.conv2.bias = Some(Param::from_tensor(tensor(
        arrays.get("conv_2/b", &[20])?,
        [20],
        &device,
    )));
    if let Some(bn) = net.bn1.as_mut() {
        set_batch_norm(bn, &arrays, "bn_1", 10, &device)?;
    }
    if let Some(bn) = net.bn2.as_mut() {
        set_batch_norm(bn, &arrays, "bn_2", 20, &device)?;
    }
    set_linear(
        &mut net.roll_fc,
        &arrays,
        "linear_1",
        50,
        config.roll_flat_len(),
        &device,
    )?;
    set_lstm(&mut net.lstm1, &arrays, "lstm_1", 50, 128, &device)?;
    set_lstm(&mut net.lstm2, &arrays, "lstm_2", 128, 50, &device)?;
    set_linear(&mut net.out, &arrays, "fc_out", 16, 50, &device)?;
    Ok(PianistModel {
        net: net.valid(),
        header: ModelHeader {
            format_version: MODEL_FORMAT_VERSION,
            config,
            image_plane: image_plane_near(path)?,
            description: format!(
                "imported from the authors' Chainer model {}",
                path.display()
            ),
            batch_norm_per_window: false,
            postural_drift: false,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transpose_is_out_in_to_in_out() {
        // [[1, 2, 3], [4, 5, 6]] as [out=2, in=3] -> [in=3, out=2].
        assert_eq!(
            transposed(&[1., 2., 3., 4., 5., 6.], 2, 3),
            [1., 4., 2., 5., 3., 6.]
        );
    }

    #[test]
    fn not_an_npz_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.npz");
        std::fs::write(&path, b"nope").unwrap();
        let err = load_chainer_npz(&path).unwrap_err();
        assert!(err.to_string().contains("not an npz archive"), "{err}");
    }
}
