//! StyleGAN2's `bias_act` after the bias: leaky ReLU (slope 0.2) or identity, times a gain, then an optional clamp,
//! together with its local derivative for the hand-written input-gradient pass.
//!
//! The derivative d y / d pre is piecewise constant: gain · (1 where pre > 0, else 0.2) · (1 inside the clamp, else
//! 0). It is built from comparisons, so it carries no gradient of its own, exactly as PyTorch's double backward of
//! `leaky_relu` and `clamp` gives none. PyTorch still keeps the pre-activation in the second-order graph with a zero
//! derivative, so every parameter before an activation receives a (possibly all-zero) R1 gradient rather than none;
//! [`Activation::slope`] reproduces that by adding `0 · pre`, which keeps the same set of parameters in the graph and
//! adds exactly nothing.

use burn::prelude::*;
use burn::tensor::activation::leaky_relu;

/// Negative-side slope of StyleGAN2's leaky ReLU.
const LRELU_SLOPE: f64 = 0.2;

/// One activation: `lrelu(pre)·gain` or `pre·gain`, clamped to ±`clamp` when set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Activation {
    /// Leaky ReLU (otherwise linear).
    pub lrelu: bool,
    /// Total gain: √2 · layer gain for lrelu, the layer gain for linear (double precision, as PanoHead computes it;
    /// rounded to the tensors' float type when applied).
    pub gain: f64,
    /// Clamp of the output (already scaled by the layer gain, as `bias_act` does).
    pub clamp: Option<f64>,
}

impl Activation {
    /// Leaky ReLU with StyleGAN2's √2 gain times `layer_gain`, and `conv_clamp · layer_gain` when clamped.
    pub fn lrelu(layer_gain: f64, conv_clamp: Option<f32>) -> Self {
        let gain = std::f64::consts::SQRT_2 * layer_gain;
        Self { lrelu: true, gain, clamp: conv_clamp.map(|c| c as f64 * layer_gain) }
    }

    /// The identity times `layer_gain`, no clamp.
    pub fn linear(layer_gain: f64) -> Self {
        Self { lrelu: false, gain: layer_gain, clamp: None }
    }

    /// y = clamp(act(pre) · gain).
    pub fn apply<const D: usize>(&self, pre: Tensor<D>) -> Tensor<D> {
        let y = self.unclamped(pre);
        match self.clamp {
            Some(c) => y.clamp(-c, c),
            None => y,
        }
    }

    /// d y / d pre at `pre`, or `None` when it is the constant `gain` (linear, no clamp).
    pub fn slope<const D: usize>(&self, pre: &Tensor<D>) -> Option<Tensor<D>> {
        if !self.lrelu && self.clamp.is_none() {
            return None;
        }
        let mut slope = if self.lrelu {
            let negative_side = pre.zeros_like().add_scalar(LRELU_SLOPE * self.gain);
            negative_side.mask_fill(pre.clone().greater_elem(0.0), self.gain)
        } else {
            pre.ones_like().mul_scalar(self.gain)
        };
        if let Some(c) = self.clamp {
            slope = slope * self.unclamped(pre.clone()).abs().lower_equal_elem(c).float();
        }
        Some(slope + pre.clone().mul_scalar(0.0))
    }

    /// Back through the activation: g · (d y / d pre).
    pub fn backward<const D: usize>(&self, g: Tensor<D>, slope: Option<&Tensor<D>>) -> Tensor<D> {
        match slope {
            Some(s) => g * s.clone(),
            None if self.gain == 1.0 => g,
            None => g.mul_scalar(self.gain),
        }
    }

    fn unclamped<const D: usize>(&self, pre: Tensor<D>) -> Tensor<D> {
        let y = if self.lrelu { leaky_relu(pre, LRELU_SLOPE) } else { pre };
        if self.gain == 1.0 {
            y
        } else {
            y.mul_scalar(self.gain)
        }
    }
}
