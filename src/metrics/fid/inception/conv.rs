//! torchvision's `BasicConv2d` (conv without bias, BatchNorm with eps 0.001, ReLU) and the three poolings of the
//! Inception blocks.
//!
//! Inference only: the BatchNorm running statistics are folded into the convolution when the weights are loaded,
//! w' = w·γ/√(var + 0.001) per output channel and b' = β − mean·γ/√(var + 0.001) (computed in f64, stored in
//! f32), so each layer is one biased convolution and a ReLU. Pooling follows pytorch-fid: the FID blocks average
//! with `count_include_pad=False`, Mixed_7c max-pools with stride 1, and the reduction blocks max-pool 3/2.

use burn::prelude::*;
use burn::tensor::activation::relu;
use burn::tensor::module::{avg_pool2d, conv2d, max_pool2d};
use burn::tensor::ops::{AvgPoolOptions, ConvOptions, MaxPoolOptions};
use burn::tensor::TensorData;

use super::weights::WeightTaker;
use crate::metrics::fid::error::FidError;

/// BatchNorm epsilon of torchvision's `BasicConv2d`.
pub const BN_EPS: f64 = 0.001;

/// Geometry of one `BasicConv2d`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvSpec {
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel [height, width].
    pub kernel: [usize; 2],
    /// Stride on both axes.
    pub stride: usize,
    /// Zero padding [height, width].
    pub padding: [usize; 2],
}

impl ConvSpec {
    /// A k×k convolution with stride 1 and no padding.
    pub fn new(cin: usize, cout: usize, k: usize) -> Self {
        Self { cin, cout, kernel: [k, k], stride: 1, padding: [0, 0] }
    }

    /// A kh×kw convolution with stride 1 and the "same" padding (kh/2, kw/2).
    pub fn same(cin: usize, cout: usize, kh: usize, kw: usize) -> Self {
        Self { cin, cout, kernel: [kh, kw], stride: 1, padding: [kh / 2, kw / 2] }
    }

    /// The same geometry with stride `s`.
    pub fn stride(self, s: usize) -> Self {
        Self { stride: s, ..self }
    }
}

/// `BasicConv2d` with its BatchNorm folded in.
#[derive(Debug, Clone)]
pub struct BasicConv2d {
    /// Folded weight [out, in, kh, kw].
    pub weight: Tensor<4>,
    /// Folded bias \[out\].
    pub bias: Tensor<1>,
    /// The layer's geometry.
    pub spec: ConvSpec,
}

impl BasicConv2d {
    /// Loads `{name}.conv.weight` and `{name}.bn.{weight, bias, running_mean, running_var}`, checking their shapes,
    /// and folds the BatchNorm into the convolution.
    pub fn load(w: &WeightTaker, name: &str, spec: ConvSpec, device: &Device) -> Result<Self, FidError> {
        let [kh, kw] = spec.kernel;
        let weight = w.take(&format!("{name}.conv.weight"), &[spec.cout, spec.cin, kh, kw])?;
        let bn = |p: &str| w.take(&format!("{name}.bn.{p}"), &[spec.cout]);
        let (gamma, beta, mean, var) = (bn("weight")?, bn("bias")?, bn("running_mean")?, bn("running_var")?);
        let per_out = spec.cin * kh * kw;
        let mut folded = Vec::with_capacity(weight.len());
        let mut bias = Vec::with_capacity(spec.cout);
        for o in 0..spec.cout {
            let s = gamma[o] as f64 / (var[o] as f64 + BN_EPS).sqrt();
            folded.extend(weight[o * per_out..(o + 1) * per_out].iter().map(|&v| (v as f64 * s) as f32));
            bias.push((beta[o] as f64 - mean[o] as f64 * s) as f32);
        }
        Ok(Self {
            weight: Tensor::from_data(TensorData::new(folded, [spec.cout, spec.cin, kh, kw]), device),
            bias: Tensor::from_data(TensorData::new(bias, [spec.cout]), device),
            spec,
        })
    }

    /// x [N, in, H, W] → relu(bn(conv(x))) [N, out, H', W'].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let s = self.spec.stride;
        let options = ConvOptions::new([s, s], self.spec.padding, [1, 1], 1);
        relu(conv2d(x, self.weight.clone(), Some(self.bias.clone()), options))
    }
}

/// `F.avg_pool2d(x, 3, stride=1, padding=1, count_include_pad=False)`: the pool branch of the FID blocks.
pub fn avg_pool_3x3_same(x: Tensor<4>) -> Tensor<4> {
    let options = AvgPoolOptions::new([3, 3]).with_stride([1, 1]).with_padding([1, 1]).with_count_include_pad(false);
    avg_pool2d(x, options)
}

/// `F.max_pool2d(x, 3, stride=1, padding=1)`: the pool branch of Mixed_7c (FIDInceptionE_2).
pub fn max_pool_3x3_same(x: Tensor<4>) -> Tensor<4> {
    max_pool2d(x, MaxPoolOptions::new([3, 3]).with_stride([1, 1]).with_padding([1, 1]))
}

/// `F.max_pool2d(x, 3, stride=2)`: the stem's poolings and the pool branch of Mixed_6a and Mixed_7a.
pub fn max_pool_3x3_s2(x: Tensor<4>) -> Tensor<4> {
    max_pool2d(x, MaxPoolOptions::new([3, 3]).with_stride([2, 2]))
}
