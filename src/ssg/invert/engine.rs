//! The multi-view PTI engine: stage 1 fits the latent (W or W+) from w_avg with PanoHead's schedule and latent
//! noise, stage 2 fine-tunes every generator weight around the fitted latent (the pivot).
//!
//! Each step renders a seeded, cycling subset of the views from one backbone pass, so K views cost one tri-grid and
//! K ray-marched images. The whole run is deterministic: the view order and the latent noise come from the seed, the
//! ray samples are fixed.

use burn::module::Module;
use burn::prelude::*;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::config::{EarlyStop, InvertConfig, LatentSpace};
use super::loss::{mask_at, perceptual_net, perceptual_size, view_losses, ViewTargets};
use super::views::InversionView;
use crate::prior::camera::sampler_label;
use crate::prior::config::{NoiseMode, Sampling};
use crate::prior::generator::{Generator, SynthesisOptions, SynthesisOutput};
use crate::prior::optim::Adam;
use crate::prior::weights::gaussian;

/// One recorded optimisation step.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct InversionStep {
    /// 1 (latent) or 2 (weights).
    pub stage: u8,
    /// Step within the stage.
    pub step: usize,
    /// The step's loss.
    pub loss: f64,
    /// Its learning rate.
    pub lr: f32,
}

/// What an inversion found.
pub struct Inversion {
    /// The fitted latent, \[1, num_ws, w_dim\].
    pub ws: Tensor<3>,
    /// The generator after stage 2 (unchanged when stage 2 has no steps).
    pub generator: Generator,
    /// The labels used for rendering (after camera self-adaptation), one per view.
    pub labels: Vec<[f32; 25]>,
    /// Every step.
    pub curve: Vec<InversionStep>,
    /// The final loss of each view (name, loss).
    pub per_view: Vec<(String, f64)>,
}

/// The latents' centre and spread from `samples` mapped z at the frontal camera, and the mean z (for δc).
pub struct LatentStatistics {
    /// w_avg \[w_dim\].
    pub w_avg: Vec<f32>,
    /// √(Σ‖w − w_avg‖² / N).
    pub w_std: f32,
    /// Mean of the z samples \[z_dim\].
    pub z_mean: Vec<f32>,
}

/// w_avg and w_std as PanoHead's projector computes them (our seeded normal sampler instead of NumPy's), or the
/// file's `w_avg` buffer with a unit spread when `samples` is 0.
pub fn latent_statistics(g: &Generator, samples: usize, seed: u64) -> LatentStatistics {
    let device = g.mapping.w_avg.device();
    let (zd, wd) = (g.arch.z_dim, g.arch.w_dim);
    if samples == 0 {
        let w_avg = g.mapping.w_avg.clone().try_into_vec_as::<f32>().expect("f32 w_avg");
        return LatentStatistics { w_avg, w_std: 1.0, z_mean: vec![0.0; zd] };
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let z: Vec<f32> = (0..samples * zd).map(|_| gaussian(&mut rng)).collect();
    let frontal = sampler_label(0.0, 0.0, glam::Vec3::from(g.settings.avg_camera_pivot), g.settings.avg_camera_radius);
    let mut ws = Vec::with_capacity(samples * wd);
    for chunk in z.chunks(1000 * zd) {
        let n = chunk.len() / zd;
        let zt = Tensor::<2>::from_data(TensorData::new(chunk.to_vec(), [n, zd]), &device).inner();
        let c = Tensor::<2>::from_data(TensorData::new(frontal.repeat(n), [n, 25]), &device).inner();
        let w = g.mapping(zt, c, 1.0, None).narrow(1, 0, 1).reshape([n, wd]);
        ws.extend(w.try_into_vec_as::<f32>().expect("f32 ws"));
    }
    let mean = |v: &[f32], d: usize| -> Vec<f32> {
        let n = v.len() / d;
        (0..d).map(|j| (0..n).map(|i| v[i * d + j] as f64).sum::<f64>() as f32 / n as f32).collect()
    };
    let w_avg = mean(&ws, wd);
    let var: f64 =
        ws.chunks(wd).map(|w| w.iter().zip(&w_avg).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>()).sum();
    LatentStatistics { w_avg, w_std: (var / samples as f64).sqrt() as f32, z_mean: mean(&z, zd) }
}

/// The views' labels after the generator's camera self-adaptation (unchanged without a `t_mapping`).
fn adapted_labels(g: &Generator, views: &[InversionView], stats: &LatentStatistics, on: bool) -> Vec<[f32; 25]> {
    if !on || g.t_mapping.is_none() {
        return views.iter().map(|v| v.label).collect();
    }
    let device = g.mapping.w_avg.device();
    let n = views.len();
    let z = Tensor::<2>::from_data(TensorData::new(stats.z_mean.repeat(n), [n, g.arch.z_dim]), &device).inner();
    let flat: Vec<f32> = views.iter().flat_map(|v| v.label).collect();
    let c = Tensor::<2>::from_data(TensorData::new(flat, [n, 25]), &device).inner();
    let adapted = g.adapt_camera(z, c, 1.0, None).try_into_vec_as::<f32>().expect("f32 labels");
    adapted.chunks(25).map(|c| c.try_into().expect("25 values")).collect()
}

/// Targets and labels of the views `idx` on `device`.
fn batch(
    views: &[InversionView],
    labels: &[[f32; 25]],
    idx: &[usize],
    raw: usize,
    device: &Device,
) -> (ViewTargets, Tensor<2>) {
    let r = views[0].resolution;
    let k = idx.len();
    let image: Vec<f32> = idx.iter().flat_map(|&i| views[i].image.iter().copied()).collect();
    let image = Tensor::<4>::from_data(TensorData::new(image, [k, 3, r, r]), device);
    let mask = idx.iter().any(|&i| views[i].mask.is_some()).then(|| {
        let m: Vec<f32> = idx.iter().flat_map(|&i| views[i].mask.clone().unwrap_or_else(|| vec![0.0; r * r])).collect();
        let has: Vec<f32> = idx.iter().map(|&i| f32::from(u8::from(views[i].mask.is_some()))).collect();
        let m = mask_at(Tensor::<4>::from_data(TensorData::new(m, [k, 1, r, r]), device), raw);
        (m, Tensor::<4>::from_data(TensorData::new(has, [k, 1, 1, 1]), device))
    });
    let flat: Vec<f32> = idx.iter().flat_map(|&i| labels[i]).collect();
    (ViewTargets { image, mask }, Tensor::from_data(TensorData::new(flat, [k, 25]), device))
}

/// Renders `ws` \[1, num_ws, w_dim\] from `labels` \[K, 25\] with one backbone pass.
pub fn render_views(g: &Generator, ws: Tensor<3>, labels: Tensor<2>) -> SynthesisOutput {
    let k = labels.dims()[0];
    let opts = SynthesisOptions { noise: NoiseMode::Const, sampling: Sampling::Deterministic, ..Default::default() };
    let planes = g.planes(ws.clone(), opts.noise);
    g.render_planes(planes, ws.repeat_dim(0, k), labels, &opts)
}

/// Tracks a stage's best loss for early stopping.
struct Plateau<'a> {
    rule: &'a EarlyStop,
    best: f64,
    since: usize,
}

impl Plateau<'_> {
    fn stop(&mut self, loss: f64) -> bool {
        if loss < self.best * (1.0 - self.rule.min_delta as f64) {
            self.best = loss;
            self.since = 0;
        } else {
            self.since += 1;
        }
        self.rule.patience > 0 && self.since >= self.rule.patience
    }
}

/// Fits `views` with `g` (on an autodiff device); `on_step` is called after every step.
pub fn invert(
    g: Generator,
    views: &[InversionView],
    cfg: &InvertConfig,
    on_step: &mut dyn FnMut(&InversionStep),
) -> anyhow::Result<Inversion> {
    anyhow::ensure!(!views.is_empty(), "no views to invert");
    let device = g.mapping.w_avg.device();
    let lpips = perceptual_net(&cfg.loss, &device)?;
    if let Some(net) = &lpips {
        let side = perceptual_size(views[0].resolution);
        if side < net.min_size() {
            return Err(crate::error::input_error(
                "loss.lpips",
                format!(
                    "LPIPS-{} needs images of at least {}²; the views are {side}² after resizing",
                    net.net(),
                    net.min_size()
                ),
            ));
        }
    }
    let stats = latent_statistics(&g, cfg.w_avg_samples, cfg.w_avg_seed);
    let labels = adapted_labels(&g, views, &stats, cfg.camera_adaptation);
    let raw = g.settings.neural_rendering_resolution;
    let (num_ws, wd) = (g.arch.backbone.num_ws(), g.arch.w_dim);
    let rows = match cfg.space {
        LatentSpace::W => 1,
        LatentSpace::WPlus => num_ws,
    };
    let w_avg = Tensor::<3>::from_data(TensorData::new(stats.w_avg.repeat(rows), [1, rows, wd]), &device);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut order: Vec<usize> = (0..views.len()).collect();
    order.shuffle(&mut rng);
    let k = cfg.views_per_step.clamp(1, views.len());
    let pick = |i: usize| -> Vec<usize> { (0..k).map(|j| order[(i * k + j) % order.len()]).collect() };
    let mut curve = Vec::new();

    // Stage 1: the latent.
    let g = g.set_require_grad(false);
    let mut w = w_avg.clone().require_grad();
    let mut adam = Adam::new();
    let mut plateau = Plateau { rule: &cfg.early_stop, best: f64::INFINITY, since: 0 };
    for i in 0..cfg.latent.steps {
        let lr = cfg.latent.learning_rate(i);
        let scale = cfg.latent.noise_scale(i, stats.w_std);
        let noise: Vec<f32> = (0..rows * wd).map(|_| gaussian(&mut rng) * scale).collect();
        let noise = Tensor::<3>::from_data(TensorData::new(noise, [1, rows, wd]), &device);
        let ws = (w.clone() + noise).expand([1, num_ws, wd]);
        let (targets, c) = batch(views, &labels, &pick(i), raw, &device);
        let out = render_views(&g, ws, c);
        let reg = (w.clone() - w_avg.clone()).square().mean().mul_scalar(cfg.loss.w_reg);
        let loss = view_losses(&out, &targets, &cfg.loss, lpips.as_ref()).mean() + reg;
        let value = loss.clone().into_scalar::<f32>() as f64;
        let grads = loss.backward();
        adam.begin_step();
        w = adam.step_tensor("w", w, &grads, lr);
        let record = InversionStep { stage: 1, step: i + 1, loss: value, lr };
        on_step(&record);
        curve.push(record);
        if plateau.stop(value) {
            break;
        }
    }

    // Stage 2: the weights around the pivot (a leaf of its own: every step's backward consumes its graph).
    let pivot = w.detach().expand([1, num_ws, wd]).detach();
    let mut g = g.set_require_grad(true);
    let mut adam = Adam::new();
    let mut plateau = Plateau { rule: &cfg.early_stop, best: f64::INFINITY, since: 0 };
    for i in 0..cfg.weights.steps {
        let (targets, c) = batch(views, &labels, &pick(cfg.latent.steps + i), raw, &device);
        let out = render_views(&g, pivot.clone(), c);
        let loss = view_losses(&out, &targets, &cfg.loss, lpips.as_ref()).mean();
        let value = loss.clone().into_scalar::<f32>() as f64;
        let grads = loss.backward();
        adam.begin_step();
        g = adam.step_module(g, &grads, cfg.weights.lr);
        let record = InversionStep { stage: 2, step: i + 1, loss: value, lr: cfg.weights.lr };
        on_step(&record);
        curve.push(record);
        if plateau.stop(value) {
            break;
        }
    }

    let per_view = final_losses(&g, &pivot, views, &labels, raw, cfg, lpips.as_ref());
    Ok(Inversion { ws: pivot, generator: g, labels, curve, per_view })
}

/// Each view's loss with the final latent and generator.
fn final_losses(
    g: &Generator,
    ws: &Tensor<3>,
    views: &[InversionView],
    labels: &[[f32; 25]],
    raw: usize,
    cfg: &InvertConfig,
    lpips: Option<&crate::metrics::lpips::Lpips>,
) -> Vec<(String, f64)> {
    let device = ws.device();
    (0..views.len())
        .map(|i| {
            let (targets, c) = batch(views, labels, &[i], raw, &device);
            let out = render_views(g, ws.clone(), c);
            let loss = view_losses(&out, &targets, &cfg.loss, lpips).into_scalar::<f32>() as f64;
            (views[i].name.clone(), loss)
        })
        .collect()
}
