//! GCFSR's plain convolutions: `EqualConv2d` (equalised learning rate), the three forms of `ConvLayer` (3×3 conv
//! with a biased leaky ReLU, the same after a blur and with stride 2, and a biased conv without activation), and the
//! fused leaky ReLU they share.
//!
//! The weights are stored without their gain 1/√(in·k²), as in GCFSR, and the gain is applied at run time, so the
//! parameters stay interchangeable with GCFSR's `state_dict`. The down-sampling blur is the \[1,3,3,1\] kernel with
//! gain 1 and two zeros of padding on each side (H → H + 1), so the stride-2 valid convolution after it lands
//! exactly on H/2.

use anyhow::Result;
use burn::module::Param;
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;
use burn::tensor::module::conv2d;
use burn::tensor::ops::ConvOptions;

use super::params::{ParamList, ParamRef};
use crate::prior::layers::Loader;

const SQRT_2: f32 = std::f32::consts::SQRT_2;

/// lrelu(x + bias\[c\], 0.2)·√2: GCFSR's `FusedLeakyReLU` on x \[N, C, H, W\].
pub fn biased_lrelu(x: Tensor<4>, bias: &Param<Tensor<1>>) -> Tensor<4> {
    let c = bias.val().dims()[0];
    leaky_relu(x + bias.val().reshape([1, c, 1, 1]), 0.2).mul_scalar(SQRT_2)
}

/// Depthwise correlation of x \[N, C, H, W\] with the 2-D `kernel` and `pad` zeros on every side (upfirdn2d with
/// up = down = 1; the \[1,3,3,1\] kernel is symmetric, so correlation and convolution agree).
pub fn blur(x: Tensor<4>, kernel: &Tensor<2>, pad: usize) -> Tensor<4> {
    let c = x.dims()[1];
    let [kh, kw] = kernel.dims();
    let k = kernel.clone().reshape([1, 1, kh, kw]).repeat_dim(0, c);
    conv2d(x, k, None, ConvOptions::new([1, 1], [pad, pad], [1, 1], c))
}

/// `EqualConv2d`: conv2d(x, W/√(in·k²), b) with a stride and symmetric zero padding.
#[derive(Module, Debug)]
pub struct EqualConv2d {
    /// Weight [out, in, k, k] as stored, without the gain.
    pub weight: Param<Tensor<4>>,
    /// Bias \[out\], when the layer has one.
    pub bias: Option<Param<Tensor<1>>>,
    /// Run-time gain 1/√(in·k²).
    pub scale: f32,
    /// Stride on both axes.
    pub stride: usize,
    /// Zero padding on every side.
    pub padding: usize,
}

impl EqualConv2d {
    /// Loads `{prefix}.weight` and, when `with_bias`, `{prefix}.bias`.
    pub fn load(l: &Loader, prefix: &str, with_bias: bool, stride: usize, padding: usize) -> Result<Self> {
        let weight = l.param::<4>(&format!("{prefix}.weight"))?;
        let [_, cin, k, _] = weight.val().dims();
        let bias = if with_bias { Some(l.param::<1>(&format!("{prefix}.bias"))?) } else { None };
        Ok(Self { weight, bias, scale: 1.0 / ((cin * k * k) as f32).sqrt(), stride, padding })
    }

    /// x [N, in, H, W] → [N, out, H', W'].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let (s, p) = (self.stride, self.padding);
        let w = self.weight.val().mul_scalar(self.scale);
        conv2d(x, w, self.bias.as_ref().map(Param::val), ConvOptions::new([s, s], [p, p], [1, 1], 1))
    }

    /// Adds `{prefix}.weight` (and `.bias`) to `out`.
    pub fn params<'a>(&'a self, prefix: &str, out: &mut ParamList<'a>) {
        out.add(prefix, "weight", ParamRef::R4(&self.weight));
        if let Some(b) = &self.bias {
            out.add(prefix, "bias", ParamRef::R1(b));
        }
    }
}

/// The three forms of GCFSR's `ConvLayer` (an `nn.Sequential`, so the form decides the key indices).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConvLayerForm {
    /// `.0` 3×3 conv (pad 1, no bias), `.1` fused leaky ReLU.
    Plain,
    /// `.0` blur (no parameters), `.1` 3×3 conv (stride 2, pad 0, no bias), `.2` fused leaky ReLU.
    Down,
    /// `.0` 3×3 conv (pad 1) with its own bias and no activation (`activate=False`).
    Linear,
}

impl ConvLayerForm {
    /// Index of the convolution in the `Sequential`.
    fn conv_index(self) -> usize {
        if self == ConvLayerForm::Down {
            1
        } else {
            0
        }
    }
}

/// GCFSR's `ConvLayer` with a 3×3 kernel.
#[derive(Module, Debug)]
pub struct ConvLayer {
    /// The convolution.
    pub conv: EqualConv2d,
    /// Bias of the fused leaky ReLU; `None` without activation.
    pub act_bias: Option<Param<Tensor<1>>>,
    /// Whether a blur precedes a stride-2 convolution.
    pub down: bool,
    /// The blur kernel outer(\[1,3,3,1\])/64 (buffer).
    pub kernel: Tensor<2>,
}

impl ConvLayer {
    /// Loads the layer stored under `prefix` in the given form.
    pub fn load(l: &Loader, prefix: &str, form: ConvLayerForm, kernel: &Tensor<2>) -> Result<Self> {
        let ci = form.conv_index();
        let (stride, padding) = if form == ConvLayerForm::Down { (2, 0) } else { (1, 1) };
        let conv = EqualConv2d::load(l, &format!("{prefix}.{ci}"), form == ConvLayerForm::Linear, stride, padding)?;
        let act_bias = match form {
            ConvLayerForm::Linear => None,
            _ => Some(l.param::<1>(&format!("{prefix}.{}.bias", ci + 1))?),
        };
        Ok(Self { conv, act_bias, down: form == ConvLayerForm::Down, kernel: kernel.clone() })
    }

    /// The form the layer was loaded in.
    pub fn form(&self) -> ConvLayerForm {
        match (self.down, self.act_bias.is_some()) {
            (true, _) => ConvLayerForm::Down,
            (false, true) => ConvLayerForm::Plain,
            (false, false) => ConvLayerForm::Linear,
        }
    }

    /// x [N, in, H, W] → [N, out, H, W], or [N, out, H/2, W/2] when down-sampling.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = if self.down { blur(x, &self.kernel, 2) } else { x };
        let x = self.conv.forward(x);
        match &self.act_bias {
            Some(b) => biased_lrelu(x, b),
            None => x,
        }
    }

    /// Adds the layer's parameters under `prefix` with the `Sequential` indices of its form.
    pub fn params<'a>(&'a self, prefix: &str, out: &mut ParamList<'a>) {
        let ci = self.form().conv_index();
        self.conv.params(&format!("{prefix}.{ci}"), out);
        if let Some(b) = &self.act_bias {
            out.add(&format!("{prefix}.{}", ci + 1), "bias", ParamRef::R1(b));
        }
    }
}
