//! StyleGAN2's residual `DiscriminatorBlock` at one resolution: (first block only) a 1×1 `fromrgb`, then the sum
//! of a down-sampling 1×1 skip connection (no bias, linear, gain √½) and two 3×3 convolutions, the second
//! down-sampling with gain √½, so the block halves the resolution. Forward, traced forward and input gradient.

use anyhow::Result;
use burn::prelude::*;

use super::activation::Activation;
use super::conv::{ConvSpec, ConvTrace, DiscConv};
use crate::prior::layers::Loader;

/// √½, the gain of the residual branches (as PanoHead computes it, in double precision).
const SQRT_HALF: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// One residual block `b{res}`.
#[derive(Module, Debug)]
pub struct DiscBlock {
    /// 1×1 convolution from the D input (the first block only).
    pub fromrgb: Option<DiscConv>,
    /// 3×3 convolution at the block's resolution.
    pub conv0: DiscConv,
    /// 3×3 down-sampling convolution, gain √½.
    pub conv1: DiscConv,
    /// 1×1 down-sampling skip connection, no bias, linear, gain √½.
    pub skip: DiscConv,
    /// The block's own FIR filter (buffer; unused by the resnet architecture, kept for the state dict).
    pub resample_filter: Tensor<2>,
}

/// The traces of one block's layers.
#[derive(Debug, Clone)]
pub struct BlockTrace {
    /// `fromrgb`'s trace (first block).
    pub fromrgb: Option<ConvTrace>,
    /// `conv0`'s trace.
    pub conv0: ConvTrace,
    /// `conv1`'s trace.
    pub conv1: ConvTrace,
    /// `skip`'s trace.
    pub skip: ConvTrace,
}

impl DiscBlock {
    /// Loads `b{res}.*`; `first` adds the `fromrgb` layer.
    pub fn load(l: &Loader, res: usize, first: bool, conv_clamp: Option<f32>) -> Result<Self> {
        let p = format!("b{res}");
        let lrelu = |gain| ConvSpec { bias: true, down: false, activation: Activation::lrelu(gain, conv_clamp) };
        let fromrgb = if first { Some(DiscConv::load(l, &format!("{p}.fromrgb"), lrelu(1.0))?) } else { None };
        let conv1_spec = ConvSpec { down: true, ..lrelu(SQRT_HALF) };
        let skip_spec = ConvSpec { bias: false, down: true, activation: Activation::linear(SQRT_HALF) };
        Ok(Self {
            fromrgb,
            conv0: DiscConv::load(l, &format!("{p}.conv0"), lrelu(1.0))?,
            conv1: DiscConv::load(l, &format!("{p}.conv1"), conv1_spec)?,
            skip: DiscConv::load(l, &format!("{p}.skip"), skip_spec)?,
            resample_filter: l.tensor(&format!("{p}.resample_filter"))?,
        })
    }

    /// x [N, C, R, R] (the D input for the first block) → [N, C', R/2, R/2].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = match &self.fromrgb {
            Some(f) => f.forward(x),
            None => x,
        };
        let y = self.skip.forward(x.clone());
        y + self.conv1.forward(self.conv0.forward(x))
    }

    /// [`DiscBlock::forward`] plus the layer traces.
    pub fn forward_traced(&self, x: Tensor<4>) -> (Tensor<4>, BlockTrace) {
        let (x, fromrgb) = match &self.fromrgb {
            Some(f) => {
                let (x, t) = f.forward_traced(x);
                (x, Some(t))
            }
            None => (x, None),
        };
        let (y, skip) = self.skip.forward_traced(x.clone());
        let (h, conv0) = self.conv0.forward_traced(x);
        let (h, conv1) = self.conv1.forward_traced(h);
        (y + h, BlockTrace { fromrgb, conv0, conv1, skip })
    }

    /// Maps d(loss)/d(block output) to d(loss)/d(block input).
    pub fn backward_input(&self, g: Tensor<4>, trace: &BlockTrace) -> Tensor<4> {
        let through_convs = self.conv0.backward_input(self.conv1.backward_input(g.clone(), &trace.conv1), &trace.conv0);
        let g = self.skip.backward_input(g, &trace.skip) + through_convs;
        match (&self.fromrgb, &trace.fromrgb) {
            (Some(f), Some(t)) => f.backward_input(g, t),
            _ => g,
        }
    }
}
