//! The generator's equalised-lr [`EqLinear`] (StyleGAN2's `FullyConnectedLayer`) split into pre-activation and
//! activation, with its input gradient, for the epilogue's traced forward and the R1 input-gradient pass.

use burn::prelude::*;

use super::activation::Activation;
use crate::prior::layers::EqLinear;

/// The layer's activation: lrelu·√2 (no clamp; FC layers are never clamped) or linear.
pub fn activation(l: &EqLinear) -> Activation {
    if l.lrelu {
        Activation::lrelu(1.0, None)
    } else {
        Activation::linear(1.0)
    }
}

/// x·(W·gain)ᵀ + b·bias_gain for x [N, in].
pub fn pre_activation(l: &EqLinear, x: Tensor<2>) -> Tensor<2> {
    let w = l.weight.val().mul_scalar(l.weight_gain).transpose();
    x.matmul(w) + l.bias.val().mul_scalar(l.bias_gain).unsqueeze_dim::<2>(0)
}

/// Maps d(loss)/d(pre-activation) [N, out] to d(loss)/d(input) [N, in].
pub fn backward_input(l: &EqLinear, g_pre: Tensor<2>) -> Tensor<2> {
    g_pre.matmul(l.weight.val().mul_scalar(l.weight_gain))
}
