//! Convolution geometry of StyleGAN2's discriminator layers and the transposes the input-gradient pass needs.
//!
//! A down-sampling layer (`conv2d_resample` with down = 2) low-passes with the 4×4 \[1,3,3,1\] filter at gain 1 and
//! then convolves: a 1×1 layer pads by 1, filters and keeps every second pixel (one depthwise convolution of stride
//! 2), a k×k layer pads by k/2 + 1, filters at stride 1 and convolves at stride 2 without padding. Every step is
//! one `conv2d` with a stride and a symmetric zero padding; the gradient of such a step with respect to its input
//! is the transposed convolution with the same kernel, stride and padding, plus the output padding that restores
//! the input's size. Built from burn's `conv2d`/`conv_transpose2d`, both are differentiable in the kernel and the
//! incoming gradient, which is what makes the R1 penalty's parameter gradients exact.

use burn::prelude::*;
use burn::tensor::module::{conv2d, conv_transpose2d};
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions};

/// Stride and symmetric zero padding of one convolution step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    /// Stride in both directions.
    pub stride: usize,
    /// Zero padding on every side.
    pub pad: usize,
}

impl Step {
    /// A step of stride `stride` and padding `pad`.
    pub const fn new(stride: usize, pad: usize) -> Self {
        Self { stride, pad }
    }
}

/// The two steps of a down-sampling layer with a k×k kernel: (FIR low-pass, convolution).
pub fn down_steps(kernel: usize) -> (Step, Step) {
    if kernel == 1 {
        (Step::new(2, 1), Step::new(1, 0))
    } else {
        (Step::new(1, kernel / 2 + 1), Step::new(2, 0))
    }
}

/// Cross-correlation of x [N, C_in, H, W] with `kernel` [C_out, C_in / groups, k, k].
pub fn convolve(x: Tensor<4>, kernel: Tensor<4>, step: Step, groups: usize) -> Tensor<4> {
    let options = ConvOptions::new([step.stride; 2], [step.pad; 2], [1, 1], groups);
    conv2d(x, kernel, None, options)
}

/// The gradient of [`convolve`] with respect to its input: g [N, C_out, H', W'] → [N, C_in, in_h, in_w].
pub fn convolve_transpose(
    g: Tensor<4>,
    kernel: Tensor<4>,
    step: Step,
    groups: usize,
    [in_h, in_w]: [usize; 2],
) -> Tensor<4> {
    let [_, _, oh, ow] = g.dims();
    let [_, _, kh, kw] = kernel.dims();
    let covered = |o: usize, k: usize| (o - 1) * step.stride + k - 2 * step.pad;
    let pad_out = [in_h - covered(oh, kh), in_w - covered(ow, kw)];
    let options = ConvTransposeOptions::new([step.stride; 2], [step.pad; 2], pad_out, [1, 1], groups);
    conv_transpose2d(g, kernel, None, options)
}

/// The depthwise kernel [C, 1, fh, fw] of `upfirdn2d`'s true convolution with `filter` (gain 1): the filter flipped,
/// since `conv2d` cross-correlates.
pub fn fir_kernel(filter: &Tensor<2>, channels: usize) -> Tensor<4> {
    let [fh, fw] = filter.dims();
    filter.clone().flip([0, 1]).reshape([1, 1, fh, fw]).repeat_dim(0, channels)
}

/// The FIR low-pass of a down-sampling layer on x [N, C, H, W].
pub fn fir(x: Tensor<4>, filter: &Tensor<2>, step: Step) -> Tensor<4> {
    let c = x.dims()[1];
    convolve(x, fir_kernel(filter, c), step, c)
}

/// The gradient of [`fir`] with respect to its input of size `in_hw`.
pub fn fir_transpose(g: Tensor<4>, filter: &Tensor<2>, step: Step, in_hw: [usize; 2]) -> Tensor<4> {
    let c = g.dims()[1];
    convolve_transpose(g, fir_kernel(filter, c), step, c, in_hw)
}
