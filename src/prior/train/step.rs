//! One optimisation step of the auto-decoder: map the batch's codes, build each subject's tri-grid once, render
//! its views, compare with the population renders, and update the generator (Adam over every weight) and the codes.

use burn::prelude::*;

use super::batch::BatchTargets;
use super::codes::CodeBook;
use super::config::{LossConfig, TrainPriorConfig};
use crate::metrics::loss::dssim_loss;
use crate::prior::config::{NoiseMode, Sampling};
use crate::prior::generator::{Generator, SynthesisOptions, SynthesisOutput};
use crate::prior::optim::Adam;
use crate::tensor_ops::select_rows;

/// The terms of one step's loss, on the host.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepLosses {
    /// The weighted total.
    pub total: f64,
    /// L1 of the super-resolved image.
    pub image_l1: f64,
    /// L1 of the raw image.
    pub raw_l1: f64,
    /// L1 of the mask.
    pub mask_l1: f64,
    /// D-SSIM of the super-resolved image.
    pub dssim: f64,
    /// PSNR of the super-resolved image against its target (images in \[0, 1\]).
    pub psnr: f64,
}

/// Renders the views of a batch: one backbone pass per subject, the tri-grid shared by that subject's views.
pub fn render_batch(
    g: &Generator,
    z: Tensor<2>,
    labels: Tensor<2>,
    views_per_subject: usize,
    opts: &SynthesisOptions,
) -> SynthesisOutput {
    let [b, _] = z.dims();
    let c = Tensor::<2>::zeros([b, 25], &z.device());
    let ws = g.mapping(z, c, 1.0, None);
    let planes = g.planes(ws.clone(), opts.noise);
    let index: Vec<i64> = (0..b as i64).flat_map(|s| std::iter::repeat_n(s, views_per_subject)).collect();
    let index = Tensor::<1, Int>::from_data(TensorData::new(index, [b * views_per_subject]), &ws.device());
    let planes = select_rows(planes, index.clone());
    let ws = select_rows(ws, index);
    g.render_planes(planes, ws, labels, opts)
}

/// The weighted loss of a rendered batch and its terms.
pub fn batch_loss(out: &SynthesisOutput, t: &BatchTargets, w: &LossConfig) -> (Tensor<1>, StepLosses) {
    let image_l1 = (out.image.clone() - t.image.clone()).abs().mean();
    let raw_l1 = (out.image_raw.clone() - t.image_raw.clone()).abs().mean();
    let mask_l1 = (out.image_mask.clone() - t.mask_raw.clone()).abs().mean();
    let unit = |x: Tensor<4>| {
        let [n, c, h, wd] = x.dims();
        x.add_scalar(1.0).mul_scalar(0.5).permute([2, 3, 0, 1]).reshape([h, wd, n * c])
    };
    let dssim = dssim_loss(unit(out.image.clone()), unit(t.image.clone()));
    let total = image_l1.clone().mul_scalar(w.image_l1)
        + raw_l1.clone().mul_scalar(w.raw_l1)
        + mask_l1.clone().mul_scalar(w.mask_l1)
        + dssim.clone().mul_scalar(w.image_dssim);
    let mse = (out.image.clone().detach() - t.image.clone()).square().mean().into_scalar::<f32>() as f64 / 4.0;
    let scalar = |x: &Tensor<1>| x.clone().into_scalar::<f32>() as f64;
    let losses = StepLosses {
        total: scalar(&total),
        image_l1: scalar(&image_l1),
        raw_l1: scalar(&raw_l1),
        mask_l1: scalar(&mask_l1),
        dssim: scalar(&dssim),
        psnr: -10.0 * mse.max(1e-12).log10(),
    };
    (total, losses)
}

/// The optimiser state a step updates.
pub struct Optimisers {
    /// Adam over the generator's weights, keyed by PanoHead name.
    pub generator: Adam,
    /// The codes and their sparse Adam.
    pub codes: CodeBook,
}

/// Runs step `step` (1-based) on `subjects`' codes with `targets`; returns the updated generator and the losses.
pub fn train_step(
    g: Generator,
    opt: &mut Optimisers,
    cfg: &TrainPriorConfig,
    step: u64,
    subjects: &[usize],
    targets: &BatchTargets,
) -> (Generator, StepLosses) {
    let device = targets.image.device();
    let dim = opt.codes.dim;
    let z = Tensor::<2>::from_data(TensorData::new(opt.codes.gather(subjects), [subjects.len(), dim]), &device)
        .require_grad();
    let opts = SynthesisOptions {
        noise: NoiseMode::Const,
        sampling: Sampling::Stochastic,
        seed: cfg.seed ^ step.wrapping_mul(0xd1b5_4a32_d192_ed03),
        ..SynthesisOptions::default()
    };
    let out = render_batch(&g, z.clone(), targets.labels.clone(), cfg.views_per_subject, &opts);
    let (loss, losses) = batch_loss(&out, targets, &cfg.loss);
    let grads = loss.backward();
    let factor = cfg.optim.schedule(step, cfg.steps);
    if let Some(gz) = z.grad(&grads) {
        let gz = gz.try_into_vec_as::<f32>().expect("f32 gradient");
        opt.codes.adam_step(subjects, &gz, cfg.optim.lr_codes * factor, cfg.optim.betas);
    }
    opt.generator.begin_step();
    let g = opt.generator.step_module(g, &grads, cfg.optim.lr_generator * factor);
    (g, losses)
}
