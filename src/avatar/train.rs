//! The GaussianAvatars training loop (docs/avatar.md §4), one iteration at a time, with exact checkpoint state.
//!
//! An iteration, in GA's order: set the position learning rate and the active SH degree; pop a random training
//! view; pose the avatar at the view's timestep (head model → face frames → world Gaussians, all autodiff leaves);
//! render; loss = (1 − λ)·L1 + λ·D-SSIM + position and scale regularisers + extra terms; backward; accumulate the
//! densification statistics; densify and prune or reset opacity when due; Adam step on every group that still has
//! its gradient (GA replaces the Gaussian tensors when it densifies, so they skip that step; the last iteration takes
//! no step). All randomness comes from one seeded ChaCha8 stream that is saved in checkpoints, so a resumed run
//! replays the uninterrupted one bit for bit on a deterministic backend.

use std::collections::BTreeMap;

use burn::prelude::*;
use burn::tensor::activation::relu;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::checkpoint::{Checkpoint, HostTensor};
use super::config::{FitConfig, TrainConfig};
use super::densify::{plan_densify, DensifyInput, DensifyParams, DensifyPlan};
use super::model::{group, Avatar, GAUSSIAN_GROUPS};
use super::optim::ParamGroup;
use super::schedule::{expon_lr, sh_degree_at};
use super::terms::{LossTerm, StepContext};
use crate::metrics::{dssim_loss, l1_loss, psnr, PsnrMode};
use crate::splat::{render, Camera, Gaussians, RenderOptions};

/// One training or evaluation image with its camera and timestep.
#[derive(Debug, Clone)]
pub struct View {
    /// Camera (OpenCV axes, pixel intrinsics).
    pub camera: Camera,
    /// Timestep index into the avatar's head parameters.
    pub timestep: usize,
    /// Ground truth [H,W,3] in [0,1], composited over the run's background, on the training device.
    pub image: Tensor<3>,
    /// Name for logs (the image path).
    pub name: String,
}

/// A point of the training curve.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CurvePoint {
    /// Iteration.
    pub step: u64,
    /// Total loss of the iteration.
    pub loss: f64,
    /// PSNR of the iteration's render against its target.
    pub psnr: f64,
    /// Number of Gaussians.
    pub gaussians: usize,
}

/// A validation point of the curve.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalPoint {
    /// Iteration.
    pub step: u64,
    /// Mean PSNR over the validation views.
    pub psnr: f64,
}

/// What one iteration reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Iteration just completed.
    pub step: u64,
    /// Total loss, when measured this iteration (every `log_interval`).
    pub loss: Option<f64>,
    /// Training-view PSNR, when measured.
    pub psnr: Option<f64>,
    /// Densification counts when it ran: (cloned, split, pruned).
    pub densified: Option<(usize, usize, usize)>,
}

/// Per-Gaussian densification statistics, [N] tensors on the device.
#[derive(Debug, Clone)]
struct Stats {
    grad_accum: Tensor<1>,
    denom: Tensor<1>,
    max_radii: Tensor<1>,
}

impl Stats {
    fn zeros(n: usize, device: &Device) -> Self {
        Self {
            grad_accum: Tensor::zeros([n], device),
            denom: Tensor::zeros([n], device),
            max_radii: Tensor::zeros([n], device),
        }
    }
}

/// The non-tensor state that goes into checkpoints. Floats are stored as their bit patterns, so the history
/// survives the JSON round trip exactly.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct TrainerState {
    step: u64,
    rng: ChaCha8Rng,
    queue: Vec<usize>,
    steps: BTreeMap<String, u64>,
    /// (step, loss bits, PSNR bits, Gaussians) per curve point.
    curve: Vec<(u64, u64, u64, usize)>,
    /// (step, PSNR bits) per validation point.
    evals: Vec<(u64, u64)>,
    ema_loss: Option<u64>,
}

/// The trainer: an avatar, its training views, the optimiser state and the RNG.
pub struct Trainer {
    /// The avatar being trained.
    pub avatar: Avatar,
    cfg: TrainConfig,
    options: RenderOptions,
    views: Vec<View>,
    extent: f32,
    background: Tensor<1>,
    stats: Stats,
    rng: ChaCha8Rng,
    queue: Vec<usize>,
    step: u64,
    curve: Vec<CurvePoint>,
    evals: Vec<EvalPoint>,
    ema_loss: Option<f64>,
    terms: Vec<Box<dyn LossTerm>>,
}

/// The background colour of a run.
pub fn background_color(white: bool) -> [f32; 3] {
    if white {
        [1.0; 3]
    } else {
        [0.0; 3]
    }
}

impl Trainer {
    /// A trainer at iteration 0. `extent` is GA's scene extent E of the training cameras (the dataset's
    /// `cameras_extent`); `rng` must be the stream that initialised `avatar` (it continues from there).
    pub fn new(
        avatar: Avatar,
        cfg: &FitConfig,
        views: Vec<View>,
        extent: f32,
        terms: Vec<Box<dyn LossTerm>>,
        rng: ChaCha8Rng,
    ) -> Result<Self, String> {
        if views.is_empty() {
            return Err("no training views".into());
        }
        if !(extent.is_finite() && extent > 1e-6) {
            return Err(format!("scene extent {extent}: training needs cameras at two or more positions"));
        }
        if let Some(v) = views.iter().find(|v| v.timestep >= avatar.num_timesteps()) {
            return Err(format!(
                "view {} has timestep {} but only {} exist",
                v.name,
                v.timestep,
                avatar.num_timesteps()
            ));
        }
        let device = avatar.head.device().clone();
        let bg = background_color(cfg.train.white_background);
        let options =
            RenderOptions { near: cfg.render.near, far: cfg.render.far, sh_degree: 0, ..RenderOptions::default() };
        let n = avatar.len();
        Ok(Self {
            cfg: cfg.train.clone(),
            options,
            background: Tensor::from_floats(bg, &device),
            stats: Stats::zeros(n, &device),
            views,
            extent,
            avatar,
            rng,
            queue: Vec::new(),
            step: 0,
            curve: Vec::new(),
            evals: Vec::new(),
            ema_loss: None,
            terms,
        })
    }

    /// Iterations completed.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// Whether all configured iterations are done.
    pub fn finished(&self) -> bool {
        self.step >= self.cfg.iterations
    }

    /// The scene extent E.
    pub fn extent(&self) -> f32 {
        self.extent
    }

    /// The training curve so far.
    pub fn curve(&self) -> &[CurvePoint] {
        &self.curve
    }

    /// Validation points so far.
    pub fn evals(&self) -> &[EvalPoint] {
        &self.evals
    }

    /// Records a validation PSNR for the curve (kept in checkpoints).
    pub fn record_eval(&mut self, psnr: f64) {
        self.evals.push(EvalPoint { step: self.step, psnr });
    }

    /// Renderer options with the SH degree active at the current iteration.
    pub fn render_options(&self) -> RenderOptions {
        RenderOptions {
            sh_degree: sh_degree_at(self.step.max(1), self.cfg.sh_increase_interval, self.cfg.sh_degree),
            ..self.options
        }
    }

    /// The background colour tensor.
    pub fn background(&self) -> Tensor<1> {
        self.background.clone()
    }

    /// GA's camera order: pop a random entry of a queue refilled with every view when empty.
    fn next_view(&mut self) -> usize {
        if self.queue.is_empty() {
            self.queue = (0..self.views.len()).collect();
        }
        let i = self.rng.random_range(0..self.queue.len());
        self.queue.remove(i)
    }

    /// Runs one iteration.
    pub fn step(&mut self) -> StepReport {
        let it = self.step + 1;
        let cfg = self.cfg.clone();
        let device = self.avatar.head.device().clone();
        let opts =
            RenderOptions { sh_degree: sh_degree_at(it, cfg.sh_increase_interval, cfg.sh_degree), ..self.options };
        let view_index = self.next_view();
        let view = self.views[view_index].clone();

        let g_leaves: Vec<Tensor<2>> =
            self.avatar.gaussians.iter().map(|g| g.value.clone().autodiff().require_grad()).collect();
        let h_leaves: Vec<Tensor<2>> =
            self.avatar
                .head_params
                .iter()
                .map(|g| {
                    if cfg.finetune_head {
                        g.value.clone().autodiff().require_grad()
                    } else {
                        g.value.clone().autodiff()
                    }
                })
                .collect();
        let (gaussians, frames) = self.avatar.pose(&g_leaves, &h_leaves, view.timestep);
        let n = gaussians.len();
        let probe = Tensor::<1>::zeros([n], &device).autodiff().require_grad();
        let background = self.background.clone().autodiff();
        let out = render(&gaussians, &view.camera, background.clone(), &opts, Some(probe.clone()));
        let target = view.image.clone().autodiff();

        let lambda = cfg.lambda_dssim;
        let photometric = l1_loss(out.rgb.clone(), target.clone()).mul_scalar(1.0 - lambda)
            + dssim_loss(out.rgb.clone(), target.clone()).mul_scalar(lambda);
        let radii = out.radii.clone().inner();
        let visible = radii.clone().greater_elem(0.0).float();
        let mut loss = photometric + self.regularisers(&g_leaves, visible.clone().autodiff());
        let avatar = &self.avatar;
        let pose = |t: usize| avatar.pose(&g_leaves, &h_leaves, t).0;
        let ctx = StepContext {
            step: it,
            timestep: view.timestep,
            gaussians: &gaussians,
            camera: &view.camera,
            render: &out,
            target: &target,
            background: &background,
            options: &opts,
            pose: &pose,
        };
        for term in self.terms.iter_mut() {
            if let Some(l) = term.loss(&ctx) {
                loss = loss + l.mul_scalar(term.weight());
            }
        }
        let measure = it % cfg.log_interval == 0 || it == cfg.iterations;
        let loss_value = measure.then(|| loss.clone().inner().into_scalar::<f32>() as f64);
        let psnr_value = measure.then(|| image_psnr(out.rgb.clone().inner(), view.image.clone()));
        let grads = loss.backward();

        // Densification statistics and density control (GA: below densify_until_iter only).
        let mut densified = None;
        let mut opacity_replaced = false;
        if it < cfg.densify_until_iter {
            if let Some(g) = probe.grad(&grads) {
                self.stats.grad_accum = self.stats.grad_accum.clone() + g * visible.clone();
            }
            self.stats.denom = self.stats.denom.clone() + visible;
            self.stats.max_radii = self.stats.max_radii.clone().max_pair(radii);
            if it > cfg.densify_from_iter && it % cfg.densification_interval == 0 {
                let face_scale = frames.scale.clone().inner();
                densified = Some(self.densify_and_prune(face_scale, it > cfg.opacity_reset_interval));
            }
            if it % cfg.opacity_reset_interval == 0 || (cfg.white_background && it == cfg.densify_from_iter) {
                self.reset_opacity();
                opacity_replaced = true;
            }
        }

        if it < cfg.iterations {
            let lrs = self.learning_rates(it);
            for (i, leaf) in g_leaves.iter().enumerate() {
                let replaced = densified.is_some() || (i == group::OPACITY && opacity_replaced);
                if let (false, Some(grad)) = (replaced, leaf.grad(&grads)) {
                    self.avatar.gaussians[i].adam_step(grad, lrs[i], &cfg.adam);
                }
            }
            if cfg.finetune_head {
                for (i, leaf) in h_leaves.iter().enumerate() {
                    if let Some(grad) = leaf.grad(&grads) {
                        self.avatar.head_params[i].adam_step(grad, lrs[GAUSSIAN_GROUPS.len() + i], &cfg.adam);
                    }
                }
            }
        }

        self.step = it;
        if let (Some(l), Some(p)) = (loss_value, psnr_value) {
            self.ema_loss = Some(self.ema_loss.map_or(l, |e| 0.4 * l + 0.6 * e));
            self.curve.push(CurvePoint { step: it, loss: l, psnr: p, gaussians: self.avatar.len() });
        }
        StepReport { step: it, loss: loss_value, psnr: psnr_value, densified }
    }

    /// GA's regularisers over the visible Gaussians: λ_xyz·mean(relu(‖μ_local‖ − t_xyz)) and
    /// λ_scale·mean(‖relu(exp(s_local) − t_scale)‖).
    fn regularisers(&self, g: &[Tensor<2>], visible: Tensor<1>) -> Tensor<1> {
        let n = visible.dims()[0];
        let count = visible.clone().sum().clamp_min(1.0);
        let row_norm = |x: Tensor<2>| (x.clone() * x).sum_dim(1).clamp_min(1e-20).sqrt().reshape([n]);
        let xyz = relu(row_norm(g[group::MEANS].clone()).sub_scalar(self.cfg.threshold_xyz));
        let scale = row_norm(relu(g[group::LOG_SCALES].clone().exp().sub_scalar(self.cfg.threshold_scale)));
        let xyz = (xyz * visible.clone()).sum() / count.clone();
        let scale = (scale * visible).sum() / count;
        xyz.mul_scalar(self.cfg.lambda_xyz) + scale.mul_scalar(self.cfg.lambda_scale)
    }

    /// Learning rates of iteration `it`: the six Gaussian groups, then the six head groups.
    fn learning_rates(&self, it: u64) -> [f64; 12] {
        let c = &self.cfg;
        let e = self.extent as f64;
        let xyz = expon_lr(it, c.position_lr_init * e, c.position_lr_final * e, c.position_lr_max_steps);
        let pose = c.head_pose_lr;
        [
            xyz,
            c.rotation_lr,
            c.scaling_lr,
            c.opacity_lr,
            c.feature_lr,
            c.feature_lr / 20.0,
            c.head_expr_lr,
            pose,
            pose,
            pose,
            pose,
            c.head_translation_lr,
        ]
    }

    /// Clone, split and prune (docs/avatar.md §4.3), then reset the statistics.
    fn densify_and_prune(&mut self, face_scale: Tensor<1>, screen_pruning: bool) -> (usize, usize, usize) {
        let device = self.avatar.head.device().clone();
        let host = |t: Tensor<1>| t.try_into_vec_as::<f32>().expect("f32");
        let host2 = |t: &Tensor<2>| t.try_to_vec_as::<f32>().expect("f32");
        let binding = self.avatar.binding().to_vec();
        let binding_i: Vec<i32> = binding.iter().map(|&b| b as i32).collect();
        let idx = Tensor::<1, Int>::from_data(TensorData::new(binding_i, [binding.len()]), &device);
        let k = host(face_scale.select(0, idx));
        let (grad, denom, radii) =
            (host(self.stats.grad_accum.clone()), host(self.stats.denom.clone()), host(self.stats.max_radii.clone()));
        let g = &self.avatar.gaussians;
        let (means, quats, scales, opacity) = (
            host2(&g[group::MEANS].value),
            host2(&g[group::ROTATIONS].value),
            host2(&g[group::LOG_SCALES].value),
            host2(&g[group::OPACITY].value),
        );
        let input = DensifyInput {
            grad_accum: &grad,
            denom: &denom,
            max_radii: &radii,
            local_means: &means,
            local_quats: &quats,
            local_log_scales: &scales,
            logit_opacity: &opacity,
            face_scale: &k,
            binding: &binding,
            faces: self.avatar.head.num_faces(),
        };
        let params = DensifyParams {
            grad_threshold: self.cfg.densify_grad_threshold,
            percent_dense: self.cfg.percent_dense,
            extent: self.extent,
            min_opacity: self.cfg.min_opacity,
            max_screen_size: screen_pruning.then_some(self.cfg.max_screen_size),
            big_extent_factor: self.cfg.big_extent_factor,
        };
        let plan = plan_densify(&input, &params, &mut self.rng);
        for (i, group) in self.avatar.gaussians.iter_mut().enumerate() {
            apply_plan(group, &plan, i, &device);
        }
        let counts = (plan.cloned, plan.split, plan.pruned);
        self.avatar.set_binding(plan.binding);
        self.stats = Stats::zeros(self.avatar.len(), &device);
        counts
    }

    /// o ← min(o, logit(0.01)) with zeroed moments (GA `reset_opacity`).
    fn reset_opacity(&mut self) {
        let cap = (0.01f32 / 0.99).ln();
        let g = &mut self.avatar.gaussians[group::OPACITY];
        g.value = g.value.clone().clamp_max(cap);
        g.reset_moments();
    }

    /// Everything needed to continue exactly: tensors and trainer state.
    pub fn to_checkpoint(&self) -> Checkpoint {
        let mut tensors = BTreeMap::new();
        let mut steps = BTreeMap::new();
        let groups = self
            .avatar
            .gaussians
            .iter()
            .map(|g| ("gaussians", g))
            .chain(self.avatar.head_params.iter().map(|g| ("head", g)));
        for (prefix, g) in groups {
            let key = format!("{prefix}/{}", g.name);
            tensors.insert(format!("{key}/value"), HostTensor::from_float(&g.value));
            tensors.insert(format!("{key}/m"), HostTensor::from_float(&g.m));
            tensors.insert(format!("{key}/v"), HostTensor::from_float(&g.v));
            steps.insert(key, g.step);
        }
        let binding: Vec<i32> = self.avatar.binding().iter().map(|&b| b as i32).collect();
        tensors.insert("binding".into(), HostTensor::I32 { shape: vec![binding.len()], data: binding });
        tensors.insert("stats/grad_accum".into(), HostTensor::from_float(&self.stats.grad_accum));
        tensors.insert("stats/denom".into(), HostTensor::from_float(&self.stats.denom));
        tensors.insert("stats/max_radii".into(), HostTensor::from_float(&self.stats.max_radii));
        let state = TrainerState {
            step: self.step,
            rng: self.rng.clone(),
            queue: self.queue.clone(),
            steps,
            curve: self.curve.iter().map(|p| (p.step, p.loss.to_bits(), p.psnr.to_bits(), p.gaussians)).collect(),
            evals: self.evals.iter().map(|e| (e.step, e.psnr.to_bits())).collect(),
            ema_loss: self.ema_loss.map(f64::to_bits),
        };
        Checkpoint { step: self.step, tensors, state: serde_json::to_value(state).expect("state serialises") }
    }

    /// Restores a checkpoint written by [`Trainer::to_checkpoint`] for the same subject and config.
    pub fn restore(&mut self, ckpt: &Checkpoint) -> Result<(), String> {
        let device = self.avatar.head.device().clone();
        let state: TrainerState = serde_json::from_value(ckpt.state.clone()).map_err(|e| format!("state: {e}"))?;
        let binding = match ckpt.tensors.get("binding") {
            Some(HostTensor::I32 { data, .. }) => data.clone(),
            _ => return Err("missing binding".into()),
        };
        let faces = self.avatar.head.num_faces() as i32;
        if binding.iter().any(|&b| b < 0 || b >= faces) {
            return Err("binding refers to faces the head model does not have".into());
        }
        let n = binding.len();
        let get = |name: &str, rows: usize, cols: usize| -> Result<Tensor<2>, String> {
            let t = ckpt.tensors.get(name).ok_or_else(|| format!("missing tensor {name}"))?;
            if t.shape() != [rows, cols] {
                return Err(format!("{name} has shape {:?}, expected [{rows}, {cols}]", t.shape()));
            }
            t.to_float::<2>(&device).ok_or_else(|| format!("{name} is not f32"))
        };
        let restore_group = |prefix: &str, g: &mut ParamGroup, rows: usize| -> Result<(), String> {
            let key = format!("{prefix}/{}", g.name);
            let cols = g.cols();
            g.value = get(&format!("{key}/value"), rows, cols)?;
            g.m = get(&format!("{key}/m"), rows, cols)?;
            g.v = get(&format!("{key}/v"), rows, cols)?;
            g.step = *state.steps.get(&key).ok_or_else(|| format!("missing step count of {key}"))?;
            Ok(())
        };
        for g in self.avatar.gaussians.iter_mut() {
            restore_group("gaussians", g, n)?;
        }
        let t = self.avatar.num_timesteps();
        for g in self.avatar.head_params.iter_mut() {
            restore_group("head", g, t)?;
        }
        let stat = |name: &str| -> Result<Tensor<1>, String> {
            let t = ckpt.tensors.get(name).ok_or_else(|| format!("missing tensor {name}"))?;
            if t.shape() != [n] {
                return Err(format!("{name} has shape {:?}, expected [{n}]", t.shape()));
            }
            t.to_float::<1>(&device).ok_or_else(|| format!("{name} is not f32"))
        };
        self.stats = Stats {
            grad_accum: stat("stats/grad_accum")?,
            denom: stat("stats/denom")?,
            max_radii: stat("stats/max_radii")?,
        };
        if state.queue.iter().any(|&i| i >= self.views.len()) {
            return Err("camera queue refers to views the dataset does not have".into());
        }
        self.avatar.set_binding(binding.into_iter().map(|b| b as u32).collect());
        self.step = state.step;
        self.rng = state.rng;
        self.queue = state.queue;
        self.curve = state
            .curve
            .iter()
            .map(|&(step, l, p, gaussians)| CurvePoint {
                step,
                loss: f64::from_bits(l),
                psnr: f64::from_bits(p),
                gaussians,
            })
            .collect();
        self.evals = state.evals.iter().map(|&(step, p)| EvalPoint { step, psnr: f64::from_bits(p) }).collect();
        self.ema_loss = state.ema_loss.map(f64::from_bits);
        Ok(())
    }

    /// The smoothed loss shown by the progress bar.
    pub fn ema_loss(&self) -> Option<f64> {
        self.ema_loss
    }

    /// A fresh seeded stream for `seed` (the one that initialises the avatar, then drives training).
    pub fn seeded_rng(seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed)
    }

    /// Renders the current avatar (no autodiff) for `view`.
    pub fn render_view(&self, view: &View) -> Tensor<3> {
        let g: Gaussians = self.avatar.pose_current(view.timestep);
        render(&g, &view.camera, self.background.clone(), &self.render_options(), None).rgb
    }
}

/// PSNR (mean of channels) of a render against its target.
pub fn image_psnr(render: Tensor<3>, target: Tensor<3>) -> f64 {
    let a = render.try_into_vec_as::<f32>().expect("f32");
    let b = target.try_into_vec_as::<f32>().expect("f32");
    psnr(&a, &b, 3, PsnrMode::MeanOfChannels)
}

/// Rebuilds one group's rows after densification: copies rows by source, overrides split children's means and
/// log scales, zeroes the moments of new rows.
fn apply_plan(group: &mut ParamGroup, plan: &DensifyPlan, index: usize, device: &Device) {
    let cols = group.cols();
    let read = |t: &Tensor<2>| t.try_to_vec_as::<f32>().expect("f32");
    let (value, m, v) = (read(&group.value), read(&group.m), read(&group.v));
    let rows = plan.source.len();
    let mut nv = Vec::with_capacity(rows * cols);
    let mut nm = Vec::with_capacity(rows * cols);
    let mut nvv = Vec::with_capacity(rows * cols);
    for (&src, &fresh) in plan.source.iter().zip(&plan.fresh) {
        let r = src * cols..(src + 1) * cols;
        nv.extend_from_slice(&value[r.clone()]);
        if fresh {
            nm.extend(std::iter::repeat_n(0.0, cols));
            nvv.extend(std::iter::repeat_n(0.0, cols));
        } else {
            nm.extend_from_slice(&m[r.clone()]);
            nvv.extend_from_slice(&v[r]);
        }
    }
    let overrides = match index {
        group::MEANS => Some(&plan.mean_overrides),
        group::LOG_SCALES => Some(&plan.log_scale_overrides),
        _ => None,
    };
    for &(row, vals) in overrides.into_iter().flatten() {
        nv[row * cols..row * cols + 3].copy_from_slice(&vals);
    }
    let t = |d: Vec<f32>| Tensor::<2>::from_data(TensorData::new(d, [rows, cols]), device);
    group.value = t(nv);
    group.m = t(nm);
    group.v = t(nvv);
}
