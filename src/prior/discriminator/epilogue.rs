//! StyleGAN2's `DiscriminatorEpilogue` (resnet, `b4`) with projection conditioning: minibatch stddev, a 3×3
//! convolution, an FC layer on the flattened 4×4 features, the output FC to `cmap_dim`, and the logit
//! ⟨out, cmap⟩/√cmap_dim. Forward, traced forward (with the intermediates PanoHead's fixture stores) and the
//! input gradient of the summed logits.

use anyhow::Result;
use burn::prelude::*;

use super::activation::Activation;
use super::conv::{ConvSpec, ConvTrace, DiscConv};
use super::dense;
use super::mbstd::{minibatch_std, minibatch_std_backward};
use crate::prior::layers::{EqLinear, Loader};

/// The epilogue `b4`.
#[derive(Module, Debug)]
pub struct Epilogue {
    /// 3×3 convolution of the features plus the stddev channels.
    pub conv: DiscConv,
    /// FC on the flattened features, lrelu.
    pub fc: EqLinear,
    /// FC to `cmap_dim`, linear.
    pub out: EqLinear,
    /// Largest minibatch-stddev group.
    pub mbstd_group_size: usize,
    /// Channels appended by the minibatch-stddev layer.
    pub mbstd_channels: usize,
}

/// The epilogue's intermediates and what its input gradient needs.
#[derive(Debug, Clone)]
pub struct EpilogueTrace {
    /// Input features [N, C, 4, 4].
    pub input: Tensor<4>,
    /// After minibatch stddev [N, C + F, 4, 4].
    pub mbstd: Tensor<4>,
    /// After the convolution [N, C, 4, 4].
    pub conv: Tensor<4>,
    /// After the FC layer [N, C].
    pub fc: Tensor<2>,
    /// Output features [N, cmap_dim].
    pub out: Tensor<2>,
    /// The conditioning embedding [N, cmap_dim].
    pub cmap: Tensor<2>,
    /// The convolution's trace.
    pub conv_trace: ConvTrace,
    /// d fc / d pre-activation of the FC layer.
    pub fc_slope: Option<Tensor<2>>,
}

impl Epilogue {
    /// Loads `b4.conv`, `b4.fc`, `b4.out`.
    pub fn load(l: &Loader, conv_clamp: Option<f32>, mbstd_group_size: usize, mbstd_channels: usize) -> Result<Self> {
        let spec = ConvSpec { bias: true, down: false, activation: Activation::lrelu(1.0, conv_clamp) };
        Ok(Self {
            conv: DiscConv::load(l, "b4.conv", spec)?,
            fc: EqLinear::load(l, "b4.fc", 1.0, true)?,
            out: EqLinear::load(l, "b4.out", 1.0, false)?,
            mbstd_group_size,
            mbstd_channels,
        })
    }

    /// x [N, C, 4, 4], cmap [N, cmap_dim] → logits [N, 1].
    pub fn forward(&self, x: Tensor<4>, cmap: Tensor<2>) -> Tensor<2> {
        let x = self.conv.forward(minibatch_std(x, self.mbstd_group_size, self.mbstd_channels));
        let out = self.out.forward(self.fc.forward(x.flatten(1, 3)));
        project(out, cmap)
    }

    /// [`Epilogue::forward`] plus its intermediates and trace.
    pub fn forward_traced(&self, x: Tensor<4>, cmap: Tensor<2>) -> (Tensor<2>, EpilogueTrace) {
        let mbstd = minibatch_std(x.clone(), self.mbstd_group_size, self.mbstd_channels);
        let (conv, conv_trace) = self.conv.forward_traced(mbstd.clone());
        let fc_act = dense::activation(&self.fc);
        let fc_pre = dense::pre_activation(&self.fc, conv.clone().flatten(1, 3));
        let fc_slope = fc_act.slope(&fc_pre);
        let fc = fc_act.apply(fc_pre);
        let out = self.out.forward(fc.clone());
        let logits = project(out.clone(), cmap.clone());
        (logits, EpilogueTrace { input: x, mbstd, conv, fc, out, cmap, conv_trace, fc_slope })
    }

    /// d(Σ logits)/d(input) [N, C, 4, 4], as a differentiable expression.
    pub fn backward_input(&self, trace: &EpilogueTrace) -> Tensor<4> {
        let g_out = trace.cmap.clone().mul_scalar(projection_scale(&trace.cmap));
        let g_fc = dense::backward_input(&self.out, g_out);
        let g_fc = dense::activation(&self.fc).backward(g_fc, trace.fc_slope.as_ref());
        let g_conv = dense::backward_input(&self.fc, g_fc).reshape(trace.conv.dims());
        let g_mbstd = self.conv.backward_input(g_conv, &trace.conv_trace);
        let c = trace.input.dims()[1];
        let g_direct = g_mbstd.clone().narrow(1, 0, c);
        let g_std = g_mbstd.narrow(1, c, self.mbstd_channels);
        g_direct + minibatch_std_backward(trace.input.clone(), g_std, self.mbstd_group_size)
    }
}

/// ⟨out, cmap⟩ / √cmap_dim per sample: [N, 1].
fn project(out: Tensor<2>, cmap: Tensor<2>) -> Tensor<2> {
    let scale = projection_scale(&cmap);
    (out * cmap).sum_dim(1).mul_scalar(scale)
}

/// 1/√cmap_dim.
fn projection_scale(cmap: &Tensor<2>) -> f64 {
    1.0 / (cmap.dims()[1] as f64).sqrt()
}
