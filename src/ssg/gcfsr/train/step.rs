//! One optimisation step: refine the batch's degraded views, compare with the sharp renders (L1 and D-SSIM), and
//! update every weight with Adam at the scheduled learning rate.

use burn::prelude::*;

use super::batch::RefinerBatch;
use super::config::{LossConfig, TrainRefinerConfig};
use crate::metrics::loss::dssim_loss;
use crate::prior::optim::Adam;
use crate::ssg::gcfsr::{Gcfsr, GcfsrNoise};

/// The terms of one step's loss, on the host.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepLosses {
    /// The weighted total.
    pub total: f64,
    /// L1 in \[−1, 1\] units.
    pub l1: f64,
    /// D-SSIM.
    pub dssim: f64,
    /// PSNR of the refined batch against its targets (images in \[0, 1\], clamped).
    pub psnr: f64,
}

/// \[N, 3, H, W\] in \[−1, 1\] as \[H, W, 3N\] in \[0, 1\], the layout of the SSIM loss.
fn unit_hwc(x: Tensor<4>) -> Tensor<3> {
    let [n, c, h, w] = x.dims();
    x.add_scalar(1.0).mul_scalar(0.5).permute([2, 3, 0, 1]).reshape([h, w, n * c])
}

/// The weighted loss of a refined batch and its terms.
pub fn batch_loss(refined: Tensor<4>, target: Tensor<4>, w: &LossConfig) -> (Tensor<1>, StepLosses) {
    let l1 = (refined.clone() - target.clone()).abs().mean();
    let dssim = dssim_loss(unit_hwc(refined.clone()), unit_hwc(target.clone()));
    let total = l1.clone().mul_scalar(w.l1) + dssim.clone().mul_scalar(w.dssim);
    let clamped = refined.detach().clamp(-1.0, 1.0);
    let mse = (clamped - target).square().mean().into_scalar::<f32>() as f64 / 4.0;
    let scalar = |x: &Tensor<1>| x.clone().into_scalar::<f32>() as f64;
    let losses = StepLosses {
        total: scalar(&total),
        l1: scalar(&l1),
        dssim: scalar(&dssim),
        psnr: -10.0 * mse.max(1e-12).log10(),
    };
    (total, losses)
}

/// The StyleConv noise of step `step`.
pub fn step_noise(seed: u64, step: u64) -> GcfsrNoise {
    GcfsrNoise::Seeded(seed ^ step.wrapping_mul(0xd1b5_4a32_d192_ed03))
}

/// Runs step `step` (1-based) on `batch`; returns the updated network and the losses.
pub fn train_step(
    g: Gcfsr,
    adam: &mut Adam,
    cfg: &TrainRefinerConfig,
    step: u64,
    batch: &RefinerBatch,
) -> anyhow::Result<(Gcfsr, StepLosses)> {
    let out = g.forward(batch.input.clone(), Some(batch.in_size.clone()), &step_noise(cfg.seed, step))?;
    let (loss, losses) = batch_loss(out.image, batch.target.clone(), &cfg.loss);
    let grads = loss.backward();
    adam.begin_step();
    let g = adam.step_module(g, &grads, cfg.optim.lr * cfg.optim.schedule(step, cfg.steps));
    Ok((g, losses))
}
