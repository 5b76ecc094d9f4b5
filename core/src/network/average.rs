//! Weight averaging: one model from the weights of several epochs of one training run.
//!
//! From epoch to epoch the weights of a run wander around the region the loss has found, and
//! so do the figures that matter beyond the training data: on the 51 ASAP performances the
//! 2-D default's mean r against the authors' model went 0.508, 0.514, 0.499 at epochs 15, 18
//! and 21 of one run. The mean of the last epochs' weights sits nearer the middle of that
//! wander (Polyak averaging, as in stochastic weight averaging) and removes the luck of which
//! epoch ends the run. BatchNorm's running statistics are averaged like the weights.

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::network::file::{ModelError, PianistModel};

/// Names the average in errors.
const ORIGIN: &str = "weight average";

/// The model whose every tensor is the mean of that tensor over `models`, with the header of
/// the last. The models must have the same tensors (names, shapes, all f32), as the epochs of
/// one run have.
pub fn average_models(models: &[PianistModel]) -> Result<PianistModel, ModelError> {
    let fail = |reason: String| ModelError::Format {
        origin: ORIGIN.to_owned(),
        reason,
    };
    if models.is_empty() {
        return Err(fail("no models to average".into()));
    }
    let encoded = models
        .iter()
        .map(PianistModel::to_bytes)
        .collect::<Result<Vec<_>, _>>()
        .map_err(fail)?;
    let parsed = encoded
        .iter()
        .map(|bytes| SafeTensors::deserialize(bytes))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| fail(e.to_string()))?;
    let mut names: Vec<String> = parsed[0].names().into_iter().map(str::to_owned).collect();
    names.sort();
    if parsed.iter().any(|p| p.len() != names.len()) {
        return Err(fail("the models have different tensors".into()));
    }
    let mut averaged: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::with_capacity(names.len());
    for name in names {
        let mut shape: Option<Vec<usize>> = None;
        let mut sum: Vec<f64> = Vec::new();
        for tensors in &parsed {
            let view = tensors
                .tensor(&name)
                .map_err(|e| fail(format!("{name}: {e}")))?;
            if view.dtype() != Dtype::F32 {
                return Err(fail(format!("{name}: {:?}, not f32", view.dtype())));
            }
            match &shape {
                None => {
                    shape = Some(view.shape().to_vec());
                    sum = vec![0.0; view.data().len() / 4];
                }
                Some(s) if s.as_slice() != view.shape() => {
                    return Err(fail(format!("{name}: shapes {s:?} and {:?}", view.shape())));
                }
                Some(_) => {}
            }
            for (acc, value) in sum.iter_mut().zip(view.data().chunks_exact(4)) {
                *acc += f64::from(f32::from_le_bytes(
                    value.try_into().expect("chunks of 4 bytes"),
                ));
            }
        }
        let count = parsed.len() as f64;
        let data = sum
            .iter()
            .flat_map(|s| ((s / count) as f32).to_le_bytes())
            .collect();
        averaged.push((name, shape.expect("at least one model"), data));
    }
    let views = averaged
        .iter()
        .map(|(name, shape, data)| {
            TensorView::new(Dtype::F32, shape.clone(), data).map(|view| (name.as_str(), view))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| fail(e.to_string()))?;
    let last = encoded.last().expect("checked non-empty");
    let (_, metadata) = SafeTensors::read_metadata(last).map_err(|e| fail(e.to_string()))?;
    let bytes = safetensors::serialize(views, metadata.metadata().clone())
        .map_err(|e| fail(e.to_string()))?;
    PianistModel::from_bytes(&bytes, ORIGIN)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::model::{default_device, ModelConfig, OutputSpace};

    fn seeded(seed: u64) -> PianistModel {
        PianistModel::new_seeded(ModelConfig::default(), &default_device(), seed)
    }

    /// Every tensor of a model, by name, as f32 values.
    fn tensors(model: &PianistModel) -> Vec<(String, Vec<f32>)> {
        let bytes = model.to_bytes().unwrap();
        let parsed = SafeTensors::deserialize(&bytes).unwrap();
        let mut all: Vec<(String, Vec<f32>)> = parsed
            .tensors()
            .into_iter()
            .map(|(name, view)| {
                let values = view
                    .data()
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                    .collect();
                (name, values)
            })
            .collect();
        all.sort_by(|a, b| a.0.cmp(&b.0));
        all
    }

    #[test]
    fn every_tensor_is_the_mean_and_the_header_is_the_last_models() {
        let (a, mut b) = (seeded(1), seeded(2));
        b.header.description = "the last".into();
        let mean = average_models(&[a.clone(), b.clone()]).unwrap();
        assert_eq!(mean.header.description, "the last");
        let (ta, tb, tm) = (tensors(&a), tensors(&b), tensors(&mean));
        assert_eq!(tm.len(), ta.len());
        let mut differing = 0;
        for (((name, va), (_, vb)), (mean_name, vm)) in ta.iter().zip(&tb).zip(&tm) {
            assert_eq!(name, mean_name);
            for ((x, y), m) in va.iter().zip(vb).zip(vm) {
                assert!(
                    (m - (x + y) / 2.0).abs() <= 1e-6 * (1.0 + m.abs()),
                    "{name}"
                );
                differing += usize::from(x != y);
            }
        }
        // Two seeds give different weights, so the mean is not either model.
        assert!(differing > 1000, "{differing}");
        // One model averages to itself.
        assert_eq!(
            tensors(&average_models(std::slice::from_ref(&a)).unwrap()),
            ta
        );
    }

    #[test]
    fn models_of_different_networks_or_none_are_refused() {
        assert!(average_models(&[]).is_err());
        let three_d = PianistModel::new_seeded(
            ModelConfig {
                output: OutputSpace::Body3d,
                ..ModelConfig::default()
            },
            &default_device(),
            1,
        );
        let error = average_models(&[seeded(1), three_d])
            .unwrap_err()
            .to_string();
        assert!(error.contains("weight average"), "{error}");
    }
}
