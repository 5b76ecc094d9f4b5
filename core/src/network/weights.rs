//! Reading a burn network's weights into plain f32 buffers, shared by the evaluators that do
//! not run on burn ([`super::fast`], [`super::chainer_order`]): shapes checked against the
//! configuration, layers checked to be the plain kinds those evaluators implement.

use burn::nn::activation::Activation;
use burn::nn::conv::Conv2d;
use burn::nn::{Linear, Lstm, PaddingConfig2d};
use burn::prelude::*;

use crate::network::model::to_vec;

/// Why a network's weights cannot be read into plain buffers.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WeightError {
    /// A layer is of a kind the plain evaluators do not implement.
    #[error("unsupported layer {0}")]
    Unsupported(String),
    /// A tensor does not have the shape the model's configuration implies.
    #[error("model tensor {name} has shape {found:?}, the configuration implies {expected:?}")]
    Shape {
        /// Which tensor.
        name: String,
        /// Its shape.
        found: Vec<usize>,
        /// The shape the configuration implies.
        expected: Vec<usize>,
    },
}

/// A tensor's values after checking its shape.
pub(crate) fn values<const D: usize>(
    t: Tensor<D>,
    name: &str,
    expected: [usize; D],
) -> Result<Vec<f32>, WeightError> {
    let found = t.dims();
    if found != expected {
        return Err(WeightError::Shape {
            name: name.into(),
            found: found.to_vec(),
            expected: expected.to_vec(),
        });
    }
    Ok(to_vec(t))
}

/// A linear layer as (`[in][out]` row-major weight, bias).
pub(crate) fn linear(
    l: &Linear,
    name: &str,
    input: usize,
    output: usize,
) -> Result<(Vec<f32>, Vec<f32>), WeightError> {
    let w = values(l.weight.val(), &format!("{name}.weight"), [input, output])?;
    let b = match &l.bias {
        Some(b) => values(b.val(), &format!("{name}.bias"), [output])?,
        None => vec![0.0; output],
    };
    Ok((w, b))
}

/// A convolution's (`[out][in][kh][kw]` weight, bias) after checking it is the plain
/// stride-1, unpadded, ungrouped convolution the network uses.
pub(crate) fn conv(
    c: &Conv2d,
    name: &str,
    shape: [usize; 4],
) -> Result<(Vec<f32>, Vec<f32>), WeightError> {
    if c.stride != [1, 1]
        || c.dilation != [1, 1]
        || c.groups != 1
        || !matches!(c.padding, PaddingConfig2d::Valid)
    {
        return Err(WeightError::Unsupported(format!(
            "{name}: only stride 1, no dilation, groups or padding"
        )));
    }
    let w = values(c.weight.val(), &format!("{name}.weight"), shape)?;
    let b = match &c.bias {
        Some(b) => values(b.val(), &format!("{name}.bias"), [shape[0]])?,
        None => vec![0.0; shape[0]],
    };
    Ok((w, b))
}

/// The forget gate of a standard LSTM (sigmoid gates, tanh cell, no coupling, clipping or
/// reversal) with `hidden` units; an error for any other kind.
pub(crate) fn standard_lstm_forget_gate<'a>(
    l: &'a Lstm,
    name: &str,
    hidden: usize,
) -> Result<&'a burn::nn::GateController, WeightError> {
    let standard = matches!(l.gate_activation, Activation::Sigmoid(_))
        && matches!(l.cell_activation, Activation::Tanh(_))
        && matches!(l.hidden_activation, Activation::Tanh(_));
    if l.d_hidden != hidden || l.reverse || l.clip.is_some() || l.input_forget || !standard {
        return Err(WeightError::Unsupported(format!(
            "{name}: only the standard uncoupled, unclipped LSTM"
        )));
    }
    l.forget_gate
        .as_ref()
        .ok_or_else(|| WeightError::Unsupported(format!("{name}: no forget gate")))
}
