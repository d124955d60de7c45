//! A trained network made wider without forgetting: every old channel of the wider network
//! computes what it computed before, so training goes on from the narrow network's function with
//! the new capacity instead of from scratch (Net2Net's aim, by zero padding). New channels get the
//! fresh network's incoming weights and zero outgoing weights: they start silent for the old
//! outputs, and their outgoing weights get gradients from the first step.
//! [`super::ModelConfig::check_widens`] says which configs can be widened into which.

use burn::module::{Param, RunningState};
use burn::nn::conv::{Conv3d, ConvTranspose3d};
use burn::nn::{BatchNorm, Linear};
use burn::tensor::Tensor;
use std::ops::Range;

/// `wide` (fresh) with `narrow` in its leading corner; along `input_dim`, every weight that
/// reads a new input channel set to zero.
pub fn embed<const D: usize>(wide: Tensor<D>, narrow: Tensor<D>, input_dim: Option<usize>) -> Tensor<D> {
    let (n, w) = (narrow.dims(), wide.dims());
    let mut out = wide;
    if let Some(d) = input_dim.filter(|&d| w[d] > n[d]) {
        let mut new_inputs: [Range<usize>; D] = w.map(|k| 0..k);
        new_inputs[d] = n[d]..w[d];
        out = out.slice_fill(new_inputs, 0.0);
    }
    out.slice_assign(n.map(|k| 0..k), narrow)
}

fn param<const D: usize>(wide: Param<Tensor<D>>, narrow: &Param<Tensor<D>>, input_dim: Option<usize>) -> Param<Tensor<D>> {
    let narrow = narrow.val();
    wide.map(|w| embed(w, narrow, input_dim))
}

fn bias(wide: Option<Param<Tensor<1>>>, narrow: &Option<Param<Tensor<1>>>) -> Option<Param<Tensor<1>>> {
    match (wide, narrow) {
        (Some(w), Some(n)) => Some(param(w, n, None)),
        (w, _) => w,
    }
}

/// Weights [out, in, k...].
pub fn conv3d(mut wide: Conv3d, narrow: &Conv3d) -> Conv3d {
    wide.weight = param(wide.weight, &narrow.weight, Some(1));
    wide.bias = bias(wide.bias, &narrow.bias);
    wide
}

/// Weights [in, out, k...].
pub fn conv_transpose3d(mut wide: ConvTranspose3d, narrow: &ConvTranspose3d) -> ConvTranspose3d {
    wide.weight = param(wide.weight, &narrow.weight, Some(0));
    wide.bias = bias(wide.bias, &narrow.bias);
    wide
}

/// Weights [in, out]; the decoder's maps keep their shape, so this copies them.
pub fn linear(mut wide: Linear, narrow: &Linear) -> Linear {
    wide.weight = param(wide.weight, &narrow.weight, Some(0));
    wide.bias = bias(wide.bias, &narrow.bias);
    wide
}

/// New channels keep the fresh norm: gamma 1, beta 0, mean 0, variance 1.
pub fn batch_norm(mut wide: BatchNorm, narrow: &BatchNorm) -> BatchNorm {
    wide.gamma = param(wide.gamma, &narrow.gamma, None);
    wide.beta = param(wide.beta, &narrow.beta, None);
    wide.running_mean = RunningState::new(embed(wide.running_mean.value(), narrow.running_mean.value(), None));
    wide.running_var = RunningState::new(embed(wide.running_var.value(), narrow.running_var.value(), None));
    wide
}
