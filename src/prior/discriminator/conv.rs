//! StyleGAN2's `Conv2dLayer` as the discriminator uses it: equalised-lr weight (gain 1/√(C_in·k²)), optional ×2
//! down-sampling through the FIR filter, bias, activation and clamp; plus its input gradient written out as burn
//! operations, for the R1 penalty.
//!
//! [`DiscConv::forward_traced`] returns, beside the output, what the backward pass needs: the activation's local
//! slope and the spatial sizes before each convolution step. [`DiscConv::backward_input`] maps a gradient at the
//! output to one at the input (activation slope, then the transposed convolution steps); it is itself an ordinary
//! differentiable burn expression in the weight and the incoming gradient.

use anyhow::Result;
use burn::module::Param;
use burn::prelude::*;

use super::activation::Activation;
use super::resample::{convolve, convolve_transpose, down_steps, fir, fir_transpose, Step};
use crate::prior::layers::Loader;

/// How a layer is built (what PanoHead's constructor arguments and call-time gain say).
#[derive(Debug, Clone, Copy)]
pub struct ConvSpec {
    /// Whether the layer has a bias (the skip connection has none).
    pub bias: bool,
    /// Whether the layer down-samples ×2.
    pub down: bool,
    /// Activation, gain and clamp after the bias.
    pub activation: Activation,
}

/// One convolution layer.
#[derive(Module, Debug)]
pub struct DiscConv {
    /// Weight [C_out, C_in, k, k] as stored, without the equalised-lr gain.
    pub weight: Param<Tensor<4>>,
    /// Bias \[C_out\], when the layer has one.
    pub bias: Option<Param<Tensor<1>>>,
    /// The 4×4 FIR filter of the down-sampling (buffer, stored for every layer).
    pub resample_filter: Tensor<2>,
    /// Run-time weight gain 1/√(C_in·k·k) (double precision; rounded to the weight's float type when applied).
    pub weight_gain: f64,
    /// Whether the layer down-samples ×2.
    pub down: bool,
    /// Activation after the bias.
    #[module(skip)]
    pub activation: Activation,
}

/// What [`DiscConv::backward_input`] needs from the forward pass.
#[derive(Debug, Clone)]
pub struct ConvTrace {
    /// d output / d pre-activation, `None` when constant.
    pub slope: Option<Tensor<4>>,
    /// Spatial size of the layer input.
    pub input_hw: [usize; 2],
    /// Spatial size after the FIR step (down-sampling layers).
    pub filtered_hw: [usize; 2],
}

impl DiscConv {
    /// Loads `{prefix}.weight`, `{prefix}.bias` (when `spec.bias`) and `{prefix}.resample_filter`.
    pub fn load(l: &Loader, prefix: &str, spec: ConvSpec) -> Result<Self> {
        let weight = l.param::<4>(&format!("{prefix}.weight"))?;
        let [_, cin, kh, kw] = weight.val().dims();
        let bias = if spec.bias { Some(l.param(&format!("{prefix}.bias"))?) } else { None };
        Ok(Self {
            weight,
            bias,
            resample_filter: l.tensor(&format!("{prefix}.resample_filter"))?,
            weight_gain: 1.0 / ((cin * kh * kw) as f64).sqrt(),
            down: spec.down,
            activation: spec.activation,
        })
    }

    /// x [N, C_in, H, W] → [N, C_out, H', W'] (H' = H/2 when down-sampling).
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.activation.apply(self.pre_activation(x).0)
    }

    /// [`DiscConv::forward`] plus what the input-gradient pass needs.
    pub fn forward_traced(&self, x: Tensor<4>) -> (Tensor<4>, ConvTrace) {
        let [_, _, h, w] = x.dims();
        let (pre, filtered_hw) = self.pre_activation(x);
        let slope = self.activation.slope(&pre);
        (self.activation.apply(pre), ConvTrace { slope, input_hw: [h, w], filtered_hw })
    }

    /// Maps d(loss)/d(output) to d(loss)/d(input), as a differentiable expression.
    pub fn backward_input(&self, g: Tensor<4>, trace: &ConvTrace) -> Tensor<4> {
        let g = self.activation.backward(g, trace.slope.as_ref());
        let w = self.effective_weight();
        if !self.down {
            return convolve_transpose(g, w, self.same_step(), 1, trace.input_hw);
        }
        let (fir_step, conv_step) = down_steps(self.kernel_size());
        let g = convolve_transpose(g, w, conv_step, 1, trace.filtered_hw);
        fir_transpose(g, &self.resample_filter, fir_step, trace.input_hw)
    }

    /// Convolution plus bias, and the spatial size after the FIR step.
    fn pre_activation(&self, x: Tensor<4>) -> (Tensor<4>, [usize; 2]) {
        let w = self.effective_weight();
        let (y, filtered_hw) = if self.down {
            let (fir_step, conv_step) = down_steps(self.kernel_size());
            let x = fir(x, &self.resample_filter, fir_step);
            let [_, _, h, wd] = x.dims();
            (convolve(x, w, conv_step, 1), [h, wd])
        } else {
            let [_, _, h, wd] = x.dims();
            (convolve(x, w, self.same_step(), 1), [h, wd])
        };
        let y = match &self.bias {
            Some(b) => {
                let c = y.dims()[1];
                y + b.val().reshape([1, c, 1, 1])
            }
            None => y,
        };
        (y, filtered_hw)
    }

    fn effective_weight(&self) -> Tensor<4> {
        self.weight.val().mul_scalar(self.weight_gain)
    }

    fn kernel_size(&self) -> usize {
        self.weight.val().dims()[2]
    }

    fn same_step(&self) -> Step {
        Step::new(1, self.kernel_size() / 2)
    }
}
