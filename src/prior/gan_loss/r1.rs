//! The R1 penalty of PanoHead's dual discrimination: the squared gradient of D's summed logits on real images,
//! ‖∂D/∂image‖² + ‖∂D/∂image_raw‖² per sample and, weighted separately, ‖∂D/∂image_mask‖². The image gradient is
//! taken with respect to the image D saw (the blurred one while the blur is on); the raw image and the mask are
//! differentiated at their own resolution, before D's up-sampling (and the mask's 2m − 1).
//!
//! The input gradient comes from [`DualDiscriminator::input_gradient`], a hand-written backward pass made of
//! differentiable burn operations, so a single first-order `backward()` of the penalty gives the exact parameter
//! gradients that PyTorch obtains with `create_graph=True` double backprop.

use burn::prelude::*;

use crate::prior::discriminator::{DiscInput, DualDiscriminator};

/// The R1 terms of one batch.
#[derive(Debug, Clone)]
pub struct R1 {
    /// D's logits on the batch [N, 1].
    pub logits: Tensor<2>,
    /// d(Σ logits)/d(image, image_raw, image_mask).
    pub grads: DiscInput,
    /// ‖∂/∂image‖² + ‖∂/∂image_raw‖² per sample \[N\] (`r1_penalty`).
    pub penalty: Tensor<1>,
    /// ‖∂/∂image_mask‖² per sample \[N\] (`r1_penalty_seg`).
    pub penalty_seg: Tensor<1>,
}

impl R1 {
    /// penalty · γ/2 + penalty_seg · γ_seg/2 per sample \[N\] (`loss_Dr1`, PanoHead's `Loss/D/reg`).
    pub fn loss(&self, gamma: f32, gamma_seg: f32) -> Tensor<1> {
        self.penalty.clone().mul_scalar(gamma / 2.0) + self.penalty_seg.clone().mul_scalar(gamma_seg / 2.0)
    }
}

/// The R1 terms of D on `input` (already blurred, as D sees it) under labels `c`.
pub fn r1_penalty(d: &DualDiscriminator, input: &DiscInput, c: Tensor<2>) -> R1 {
    let trace = d.forward_traced(input, c);
    let grads = d.input_gradient(&trace);
    let penalty = squared_norm(&grads.image) + squared_norm(&grads.image_raw);
    let penalty_seg = squared_norm(&grads.image_mask);
    R1 { logits: trace.logits, grads, penalty, penalty_seg }
}

/// Σ over channels and pixels of x² per sample: [N, C, H, W] → \[N\].
fn squared_norm(x: &Tensor<4>) -> Tensor<1> {
    let n = x.dims()[0];
    x.clone().square().reshape([n as i32, -1]).sum_dim(1).reshape([n])
}
