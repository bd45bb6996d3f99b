//! The loss phases of PanoHead's `StyleGAN2Loss.accumulate_gradients` as functions a training loop calls: `Gmain`
//! (non-saturating generator loss plus the camera self-adaptation penalty), `Dmain` (logistic loss on fakes and
//! reals) and `Dreg` (R1, with the lazy-regularisation gain), plus `run_D`'s blur and the real-image dictionary
//! the loss builds. Each returns the reported values and the `objective` to call `backward()` on: it already
//! includes the phase gain, and Dmain's two backward passes are one objective (gradients add the same way).
//!
//! D is always conditioned on the dataset camera of the batch (`gen_c` for fakes, `real_c` for reals), never on
//! the generator's adapted camera. In Gmain only the generator's gradients are meant to be used (PanoHead freezes D
//! there); Dmain detaches the fakes, so no gradient reaches the generator.

use burn::prelude::*;

use super::blur::blur;
use super::r1::{r1_penalty, R1};
use super::GanLossConfig;
use crate::prior::discriminator::{DiscInput, DualDiscriminator};
use crate::prior::layers::softplus;
use crate::prior::resize::resize_bilinear;

/// PanoHead's `run_D`: blurs the image entry (only it) with `sigma`, then runs D. Returns the images D saw.
pub fn run_d(d: &DualDiscriminator, input: &DiscInput, c: Tensor<2>, sigma: f64) -> (DiscInput, Tensor<2>) {
    let seen = blurred(input, sigma);
    let logits = d.forward(&seen, c);
    (seen, logits)
}

/// `input` with its image blurred (the raw image and the mask untouched).
pub fn blurred(input: &DiscInput, sigma: f64) -> DiscInput {
    DiscInput { image: blur(input.image.clone(), sigma), ..input.clone() }
}

/// The real dictionary the loss builds from a dataset batch: the image, the raw target (antialiased resize of the
/// image to the neural rendering resolution `nrr`, blurred with `sigma` when `blur_raw_target`) and the mask
/// resized the same way (never blurred). The image itself is blurred later, in [`run_d`].
pub fn real_images(real_img: Tensor<4>, real_seg: Tensor<4>, nrr: usize, sigma: f64, cfg: &GanLossConfig) -> DiscInput {
    let raw = resize_bilinear(real_img.clone(), nrr, nrr, true);
    let raw = if cfg.blur_raw_target { blur(raw, sigma) } else { raw };
    DiscInput { image: real_img, image_raw: raw, image_mask: resize_bilinear(real_seg, nrr, nrr, true) }
}

/// The values of one Gmain phase.
#[derive(Debug, Clone)]
pub struct GMain {
    /// D's logits on the fakes [N, 1] (`Loss/scores/fake`).
    pub scores_fake: Tensor<2>,
    /// softplus(−logits) [N, 1] (`Loss/G/loss`).
    pub g_loss: Tensor<2>,
    /// trans_reg · ‖mean over the batch of δc‖² \[1\] (`Loss/G/trans_reg_loss`; 0 without δc).
    pub trans_reg_loss: Tensor<1>,
    /// (g_loss + trans_reg_loss).mean() · gain \[1\], to back-propagate into G.
    pub objective: Tensor<1>,
}

/// Gmain on the generator's images `fake` under labels `gen_c`, with its camera offsets `delta_c` [N, 3].
pub fn g_main(
    d: &DualDiscriminator,
    fake: &DiscInput,
    gen_c: Tensor<2>,
    delta_c: Option<Tensor<2>>,
    sigma: f64,
    cfg: &GanLossConfig,
    gain: f32,
) -> GMain {
    let (_, scores_fake) = run_d(d, fake, gen_c, sigma);
    let g_loss = softplus(scores_fake.clone().neg());
    let trans_reg_loss = match delta_c {
        Some(dc) => dc.mean_dim(0).square().sum().mul_scalar(cfg.trans_reg),
        None => Tensor::zeros([1], &scores_fake.device()),
    };
    let objective = (g_loss.clone() + trans_reg_loss.clone().reshape([1, 1])).mean().mul_scalar(gain);
    GMain { scores_fake, g_loss, trans_reg_loss, objective }
}

/// The values of one Dmain phase.
#[derive(Debug, Clone)]
pub struct DMain {
    /// Logits of the fakes [N, 1].
    pub scores_fake: Tensor<2>,
    /// Logits of the reals [N, 1].
    pub scores_real: Tensor<2>,
    /// softplus(fake) + softplus(−real) per sample [N, 1] (`Loss/D/loss`).
    pub d_loss: Tensor<2>,
    /// (mean softplus(fake) + mean softplus(−real)) · gain \[1\], to back-propagate into D.
    pub objective: Tensor<1>,
}

/// Dmain: fakes (detached) under `gen_c`, reals under `real_c`, both blurred with `sigma`.
pub fn d_main(
    d: &DualDiscriminator,
    fake: &DiscInput,
    gen_c: Tensor<2>,
    real: &DiscInput,
    real_c: Tensor<2>,
    sigma: f64,
    gain: f32,
) -> DMain {
    let (_, scores_fake) = run_d(d, &fake.detach(), gen_c, sigma);
    let (_, scores_real) = run_d(d, &real.detach(), real_c, sigma);
    let loss_gen = softplus(scores_fake.clone());
    let loss_real = softplus(scores_real.clone().neg());
    let objective = (loss_gen.clone().mean() + loss_real.clone().mean()).mul_scalar(gain);
    DMain { scores_fake, scores_real, d_loss: loss_gen + loss_real, objective }
}

/// The values of one Dreg phase.
#[derive(Debug, Clone)]
pub struct DReg {
    /// The R1 terms (logits `Loss/scores/real`, gradients, `r1_penalty`, `r1_penalty_seg`).
    pub r1: R1,
    /// penalty·γ/2 + penalty_seg·γ_seg/2 per sample \[N\] (`Loss/D/reg`).
    pub d_reg: Tensor<1>,
    /// mean(d_reg) · gain \[1\], to back-propagate into D (gain = the lazy-regularisation interval).
    pub objective: Tensor<1>,
}

/// Dreg: R1 on the reals under `real_c`, the image blurred with `sigma`.
///
/// PanoHead's R1 gives `b4.out.bias` no gradient at all (its `.grad` stays `None` and Adam skips it), while the
/// other parameters after the minibatch-stddev layer get exact zeros; burn's gradients of `objective` have the
/// same structure.
pub fn d_reg(
    d: &DualDiscriminator,
    real: &DiscInput,
    real_c: Tensor<2>,
    sigma: f64,
    cfg: &GanLossConfig,
    gain: f32,
) -> DReg {
    let r1 = r1_penalty(d, &blurred(&real.detach(), sigma), real_c);
    let d_reg = r1.loss(cfg.r1_gamma, cfg.r1_gamma_seg);
    let objective = d_reg.clone().mean().mul_scalar(gain);
    DReg { r1, d_reg, objective }
}
