//! The inversion loss of a batch of views: MSE, multi-scale L1 and D-SSIM on the super-resolved image, L1 on the
//! mask where a view has one (the substitute for LPIPS until converted LPIPS weights are supplied).

use burn::prelude::*;

use super::config::InversionLoss;
use crate::metrics::loss::dssim_loss;
use crate::prior::generator::SynthesisOutput;
use crate::prior::train::batch::area_half;

/// Targets of a batch of views.
pub struct ViewTargets {
    /// \[K, 3, R, R\] in \[−1, 1\].
    pub image: Tensor<4>,
    /// \[K, 1, r, r\] coverage at the raw resolution, and which views have one (1) or not (0), \[K, 1, 1, 1\].
    pub mask: Option<(Tensor<4>, Tensor<4>)>,
}

/// Per-view image loss \[K\] (the mean over views is the batch loss).
pub fn view_losses(out: &SynthesisOutput, t: &ViewTargets, w: &InversionLoss) -> Tensor<1> {
    let k = t.image.dims()[0];
    let per_view = |x: Tensor<4>| -> Tensor<1> { x.reshape([k as i32, -1]).mean_dim(1).reshape([k]) };
    let diff = out.image.clone() - t.image.clone();
    let mut loss = per_view(diff.clone().square()).mul_scalar(w.mse);
    if w.multiscale_l1 > 0.0 {
        let mut d = diff;
        for _ in 0..3 {
            loss = loss + per_view(d.clone().abs()).mul_scalar(w.multiscale_l1);
            if d.dims()[2] < 8 {
                break;
            }
            d = area_half(d);
        }
    }
    if w.dssim > 0.0 {
        let dssim: Vec<Tensor<1>> = (0..k)
            .map(|i| {
                let unit = |x: &Tensor<4>| {
                    let v = x.clone().narrow(0, i, 1).add_scalar(1.0).mul_scalar(0.5);
                    let [_, c, h, wd] = v.dims();
                    v.reshape([c, h, wd]).permute([1, 2, 0])
                };
                dssim_loss(unit(&out.image), unit(&t.image))
            })
            .collect();
        loss = loss + Tensor::cat(dssim, 0).mul_scalar(w.dssim);
    }
    if let (Some((mask, has)), true) = (&t.mask, w.mask_l1 > 0.0) {
        let m = (out.image_mask.clone() - mask.clone()).abs() * has.clone();
        loss = loss + per_view(m).mul_scalar(w.mask_l1);
    }
    loss
}

/// A coverage image \[K, 1, R, R\] area-averaged down to `r` (R / r a power of two).
pub fn mask_at(mut mask: Tensor<4>, r: usize) -> Tensor<4> {
    while mask.dims()[2] > r && mask.dims()[2].is_multiple_of(2) {
        mask = area_half(mask);
    }
    mask
}
