//! GCFSR's style-modulated layers: `ModulatedConv2d` (plain or up-sampling ×2), `StyleConv` with and without the
//! scale-and-shift condition (`StyleConv_norm_scale_shift`), and `ToRGB` with its up-sampled skip connection.
//!
//! The modulation follows StyleGAN2 as BasicSR writes it: the style s = EqualLinear(w) scales the input channels of
//! the weight together with the gain 1/√(in·k²), and demodulation divides each output channel by the norm of that
//! scaled weight. Here the scaling is applied to the activations instead (inputs × s·gain, shared convolution,
//! outputs × demodulation coefficient), which is the same linear map and batches without grouped convolutions. The
//! up-sampling path is the transposed convolution (stride 2, weight read as [in, out, k, k]) followed by the
//! \[1,3,3,1\] blur with gain 4 and padding 1; the skip path is upfirdn2d with up 2, gain 4 and padding (2, 1). Both are
//! the decompositions [`crate::prior::layers`] already implements for StyleGAN2-ADA, which agree with BasicSR's
//! upfirdn2d for this symmetric kernel.

use anyhow::Result;
use burn::module::Param;
use burn::prelude::*;

use super::conv::biased_lrelu;
use super::params::{ParamList, ParamRef};
use crate::prior::layers::{
    conv_same, conv_up2, demodulation_coefficients, modulate_inputs, upsample2d, EqLinear, Loader,
};

/// The encoder's condition at one resolution, as the decoder's conditioned StyleConv consumes it.
#[derive(Debug, Clone)]
pub struct Condition {
    /// `condition_scale1` output as [N or 1, C, 1, 1].
    pub scale1: Tensor<4>,
    /// `condition_scale2` output as [N or 1, C, 1, 1].
    pub scale2: Tensor<4>,
    /// `condition_shift` output [N, C, H, W].
    pub shift: Tensor<4>,
}

/// `ModulatedConv2d`.
#[derive(Module, Debug)]
pub struct ModulatedConv2d {
    /// Weight [out, in, k, k] (GCFSR stores it as [1, out, in, k, k]), without the gain.
    pub weight: Param<Tensor<4>>,
    /// w → s, the per-input-channel style (bias initialised to 1).
    pub modulation: EqLinear,
    /// Run-time gain 1/√(in·k²).
    pub scale: f32,
    /// Whether each output channel is normalised (all but ToRGB).
    pub demodulate: bool,
    /// Whether the layer doubles the resolution.
    pub upsample: bool,
    /// The \[1,3,3,1\] kernel outer product / 64 (buffer); the up-sampling helpers apply the gain 4.
    pub kernel: Tensor<2>,
}

impl ModulatedConv2d {
    /// Loads `{prefix}.weight` and `{prefix}.modulation`.
    pub fn load(l: &Loader, prefix: &str, demodulate: bool, upsample: bool, kernel: &Tensor<2>) -> Result<Self> {
        let stored = l.tensor::<5>(&format!("{prefix}.weight"))?;
        let [_, cout, cin, kh, kw] = stored.dims();
        Ok(Self {
            weight: Param::from_tensor(stored.reshape([cout, cin, kh, kw])),
            modulation: EqLinear::load(l, &format!("{prefix}.modulation"), 1.0, false)?,
            scale: 1.0 / ((cin * kh * kw) as f32).sqrt(),
            demodulate,
            upsample,
            kernel: kernel.clone(),
        })
    }

    /// x [N, in, H, W], w [N, F] → [N, out, H', W'] (H' = 2H when up-sampling).
    pub fn forward(&self, x: Tensor<4>, w: Tensor<2>) -> Tensor<4> {
        let styles = self.modulation.forward(w).mul_scalar(self.scale);
        let weight = self.weight.val();
        let demod = self.demodulate.then(|| demodulation_coefficients(&weight, &styles));
        let x = modulate_inputs(x, &styles);
        let y = if self.upsample { conv_up2(x, weight, &self.kernel) } else { conv_same(x, weight) };
        match demod {
            Some(d) => {
                let [n, c] = d.dims();
                y * d.reshape([n, c, 1, 1])
            }
            None => y,
        }
    }

    /// Adds `{prefix}.weight` (with its 5-D PyTorch shape) and `{prefix}.modulation.*`.
    pub fn params<'a>(&'a self, prefix: &str, out: &mut ParamList<'a>) {
        let [o, i, kh, kw] = self.weight.val().dims();
        out.add_shaped(prefix, "weight", ParamRef::R4(&self.weight), vec![1, o, i, kh, kw]);
        let m = format!("{prefix}.modulation");
        out.add(&m, "weight", ParamRef::R2(&self.modulation.weight));
        out.add(&m, "bias", ParamRef::R1(&self.modulation.bias));
    }
}

/// `StyleConv` (3×3, demodulated): modulated conv, + strength·noise, fused leaky ReLU. With a [`Condition`] it is
/// `StyleConv_norm_scale_shift`, which has the same parameters.
#[derive(Module, Debug)]
pub struct StyleConv {
    /// The modulated convolution.
    pub modulated_conv: ModulatedConv2d,
    /// Noise strength (GCFSR's `.weight`, one value, initialised to 0).
    pub noise_strength: Param<Tensor<1>>,
    /// Bias of the fused leaky ReLU (`.activate.bias`).
    pub activate_bias: Param<Tensor<1>>,
}

impl StyleConv {
    /// Loads the layer stored under `prefix`.
    pub fn load(l: &Loader, prefix: &str, upsample: bool, kernel: &Tensor<2>) -> Result<Self> {
        Ok(Self {
            modulated_conv: ModulatedConv2d::load(l, &format!("{prefix}.modulated_conv"), true, upsample, kernel)?,
            noise_strength: l.param::<1>(&format!("{prefix}.weight"))?,
            activate_bias: l.param::<1>(&format!("{prefix}.activate.bias"))?,
        })
    }

    /// x [N, in, H, W], w [N, F], noise [N, 1, H', W'] → [N, out, H', W'], scaled and shifted by `condition` when
    /// given.
    pub fn forward(&self, x: Tensor<4>, w: Tensor<2>, noise: Tensor<4>, condition: Option<&Condition>) -> Tensor<4> {
        let y = self.modulated_conv.forward(x, w);
        let y = y + noise * self.noise_strength.val().reshape([1, 1, 1, 1]);
        let y = match condition {
            Some(c) => scale_and_shift(y, c),
            None => y,
        };
        biased_lrelu(y, &self.activate_bias)
    }

    /// Adds the layer's parameters under `prefix`.
    pub fn params<'a>(&'a self, prefix: &str, out: &mut ParamList<'a>) {
        self.modulated_conv.params(&format!("{prefix}.modulated_conv"), out);
        out.add(prefix, "weight", ParamRef::R1(&self.noise_strength));
        out.add(&format!("{prefix}.activate"), "bias", ParamRef::R1(&self.activate_bias));
    }
}

/// y·s1 + shift·s2 with (s1, s2) = (a, c)/√(a² + c² + 1e-8) elementwise, a and c the two condition scales.
fn scale_and_shift(y: Tensor<4>, c: &Condition) -> Tensor<4> {
    let norm = (c.scale1.clone().square() + c.scale2.clone().square()).add_scalar(1e-8).sqrt();
    let s1 = c.scale1.clone() / norm.clone();
    let s2 = c.scale2.clone() / norm;
    y * s1 + c.shift.clone() * s2
}

/// `ToRGB`: 1×1 modulated conv to 3 channels without demodulation, + bias, + the previous image up-sampled ×2.
#[derive(Module, Debug)]
pub struct ToRgb {
    /// The modulated 1×1 convolution.
    pub modulated_conv: ModulatedConv2d,
    /// Bias [1, 3, 1, 1].
    pub bias: Param<Tensor<4>>,
}

impl ToRgb {
    /// Loads the layer stored under `prefix`.
    pub fn load(l: &Loader, prefix: &str, kernel: &Tensor<2>) -> Result<Self> {
        Ok(Self {
            modulated_conv: ModulatedConv2d::load(l, &format!("{prefix}.modulated_conv"), false, false, kernel)?,
            bias: l.param::<4>(&format!("{prefix}.bias"))?,
        })
    }

    /// x [N, in, H, W], w [N, F], skip [N, 3, H/2, W/2] or none → [N, 3, H, W].
    pub fn forward(&self, x: Tensor<4>, w: Tensor<2>, skip: Option<Tensor<4>>) -> Tensor<4> {
        let y = self.modulated_conv.forward(x, w) + self.bias.val();
        match skip {
            Some(s) => y + upsample2d(s, &self.modulated_conv.kernel),
            None => y,
        }
    }

    /// Adds the layer's parameters under `prefix`.
    pub fn params<'a>(&'a self, prefix: &str, out: &mut ParamList<'a>) {
        self.modulated_conv.params(&format!("{prefix}.modulated_conv"), out);
        out.add(prefix, "bias", ParamRef::R4(&self.bias));
    }
}
