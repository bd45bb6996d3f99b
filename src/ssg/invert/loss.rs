//! The inversion loss of a batch of views: MSE, multi-scale L1, D-SSIM and LPIPS (when weights are given) on the
//! super-resolved image, L1 on the mask where a view has one.
//!
//! LPIPS is PanoHead's perceptual term: both images area-downsampled to 256² when larger, then LPIPS v0.1 with the
//! [−1, 1] images mapped correctly ([`InputRange::Neg1To1`]), on whichever trunk the weights file holds. PanoHead's
//! projector uses NVIDIA's VGG16 LPIPS export; LPIPS-VGG with the `lpips` package's heads is the nearest open one.

use burn::prelude::*;

use super::config::InversionLoss;
use crate::error::{input_error, InputError};
use crate::metrics::loss::dssim_loss;
use crate::metrics::lpips::{InputRange, Lpips};
use crate::prior::generator::SynthesisOutput;
use crate::prior::train::batch::area_half;

/// Targets of a batch of views.
pub struct ViewTargets {
    /// \[K, 3, R, R\] in \[−1, 1\].
    pub image: Tensor<4>,
    /// \[K, 1, r, r\] coverage at the raw resolution, and which views have one (1) or not (0), \[K, 1, 1, 1\].
    pub mask: Option<(Tensor<4>, Tensor<4>)>,
}

/// Side above which images are area-downsampled before LPIPS (PanoHead's projector: 256).
pub const LPIPS_SIZE: usize = 256;

/// The LPIPS network the loss needs, loaded on `device`; `None` when the term is off (`lpips` ≤ 0).
pub fn perceptual_net(w: &InversionLoss, device: &Device) -> anyhow::Result<Option<Lpips>> {
    if !(w.lpips > 0.0) {
        return Ok(None);
    }
    let path = w.lpips_weights.as_ref().ok_or_else(|| {
        input_error("loss.lpips_weights", "loss.lpips > 0 needs converted LPIPS weights (scripts/convert_lpips.py)")
    })?;
    Ok(Some(Lpips::load(path, device).map_err(InputError::from)?))
}

/// The side at which LPIPS sees an image of side `r`.
pub fn perceptual_size(r: usize) -> usize {
    let mut r = r;
    while r > LPIPS_SIZE && r.is_multiple_of(2) {
        r /= 2;
    }
    r
}

/// LPIPS per view \[K\] between two \[K, 3, R, R\] batches in \[−1, 1\], at [`perceptual_size`].
pub fn perceptual_distance(net: &Lpips, image: &Tensor<4>, target: &Tensor<4>) -> Tensor<1> {
    let side = perceptual_size(image.dims()[2]);
    let prepare = |x: &Tensor<4>| {
        let mut x = x.clone().add_scalar(1.0).mul_scalar(0.5);
        while x.dims()[2] > side {
            x = area_half(x);
        }
        x
    };
    net.distance(prepare(image), prepare(target), InputRange::Neg1To1)
}

/// Per-view image loss \[K\] (the mean over views is the batch loss); `lpips` is the network of the LPIPS term
/// (from [`perceptual_net`]), used when `w.lpips` > 0.
pub fn view_losses(out: &SynthesisOutput, t: &ViewTargets, w: &InversionLoss, lpips: Option<&Lpips>) -> Tensor<1> {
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
    if let (Some(net), true) = (lpips, w.lpips > 0.0) {
        loss = loss + perceptual_distance(net, &out.image, &t.image).mul_scalar(w.lpips);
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
