//! One training iteration: pose, render, the GaussianAvatars loss plus the extra terms, one backward through the
//! whole graph, the densification statistics, density control when due, and Adam on every group that keeps its
//! gradient — the avatar's groups at their named learning rates and each term's own parameters at its schedule.

use burn::prelude::*;
use burn::tensor::activation::relu;
use burn::tensor::Gradients;

use super::report::{image_psnr, CurvePoint, StepReport};
use super::Trainer;
use crate::avatar::model::{group, VertexMap};
use crate::avatar::schedule::{expon_lr, sh_degree_at};
use crate::avatar::surface::geometry_loss;
use crate::avatar::terms::{DensityViews, StepContext};
use crate::metrics::{dssim_loss, l1_loss};
use crate::splat::RenderOptions;

/// The autodiff leaves of one iteration.
struct Leaves {
    gaussians: Vec<Tensor<2>>,
    head: Vec<Tensor<2>>,
    /// Per term, its parameters' leaves in order.
    terms: Vec<Vec<Tensor<2>>>,
}

impl Trainer {
    /// Runs one iteration.
    pub fn step(&mut self) -> StepReport {
        let it = self.step + 1;
        let cfg = self.cfg.clone();
        let device = self.avatar.head.device().clone();
        let opts =
            RenderOptions { sh_degree: sh_degree_at(it, cfg.sh_increase_interval, cfg.sh_degree), ..self.options };
        let view_index = self.next_view();
        let view = self.views[view_index].clone();
        let leaves = self.leaves();

        let (posed, face_scale) = self.avatar.pose(&leaves.gaussians, &leaves.head, view.timestep);
        let probe = Tensor::<1>::zeros([posed.len()], &device).autodiff().require_grad();
        let background = self.background.clone().autodiff();
        let distortion = cfg.surfel.distortion;
        let (out, surface) =
            posed.render_surface(&view.camera, background.clone(), &opts, distortion, Some(probe.clone()));
        let target = view.image.clone().autodiff();

        let lambda = cfg.lambda_dssim;
        let photometric = l1_loss(out.rgb.clone(), target.clone()).mul_scalar(1.0 - lambda)
            + dssim_loss(out.rgb.clone(), target.clone()).mul_scalar(lambda);
        let radii = out.radii.clone().inner();
        let visible = radii.clone().greater_elem(0.0).float();
        let mut loss = photometric + self.regularisers(&leaves.gaussians, visible.clone().autodiff());
        if let Some(geometry) = surface.as_ref().and_then(|s| geometry_loss(s, &view.camera, &cfg.surfel, it)) {
            loss = loss + geometry;
        }
        let avatar = &self.avatar;
        let pose = |t: usize| avatar.pose(&leaves.gaussians, &leaves.head, t).0;
        let pose_mapped = |t: usize, map: VertexMap| avatar.pose_mapped(&leaves.gaussians, &leaves.head, t, map).0;
        let density_views = DensityViews::default();
        let densifying = it < cfg.densify_until_iter;
        let ctx = StepContext {
            step: it,
            timestep: view.timestep,
            posed: &posed,
            camera: &view.camera,
            render: &out,
            target: &target,
            background: &background,
            options: &opts,
            pose: &pose,
            pose_mapped: &pose_mapped,
            head: &leaves.head,
            density_views: densifying.then_some(&density_views),
        };
        for (term, params) in self.terms.iter_mut().zip(&leaves.terms) {
            if let Some(l) = term.loss(&ctx, params) {
                loss = loss + l.mul_scalar(term.weight());
            }
        }
        let measure = it.is_multiple_of(cfg.log_interval) || it == cfg.iterations;
        let loss_value = measure.then(|| loss.clone().inner().into_scalar::<f32>() as f64);
        let psnr_value = measure.then(|| image_psnr(out.rgb.clone().inner(), view.image.clone()));
        let grads = loss.backward();

        let (densified, opacity_replaced) = if densifying {
            self.accumulate_statistics(probe.grad(&grads), visible, radii);
            for extra in density_views.take() {
                let grad = extra.probe.grad(&grads).map(|g| g.div_scalar(extra.weight));
                let visible = extra.radii.clone().greater_elem(0.0).float();
                self.accumulate_statistics(grad, visible, extra.radii);
            }
            self.density_control(it, face_scale.inner())
        } else {
            (None, false)
        };
        if it < cfg.iterations {
            self.adam_steps(it, &leaves, &grads, densified.is_some(), opacity_replaced);
        }

        self.step = it;
        if let (Some(l), Some(p)) = (loss_value, psnr_value) {
            self.ema_loss = Some(self.ema_loss.map_or(l, |e| 0.4 * l + 0.6 * e));
            self.curve.push(CurvePoint { step: it, loss: l, psnr: p, gaussians: self.avatar.len() });
        }
        StepReport { step: it, loss: loss_value, psnr: psnr_value, densified }
    }

    /// Autodiff leaves of every parameter group (head groups track gradients only when fine-tuned).
    fn leaves(&self) -> Leaves {
        let finetune = self.cfg.finetune_head;
        let leaf = |v: &Tensor<2>, grad: bool| {
            let t = v.clone().autodiff();
            if grad {
                t.require_grad()
            } else {
                t
            }
        };
        Leaves {
            gaussians: self.avatar.gaussians.iter().map(|g| leaf(&g.value, true)).collect(),
            head: self.avatar.head_params.iter().map(|g| leaf(&g.value, finetune)).collect(),
            terms: self
                .terms
                .iter()
                .map(|t| t.parameters().iter().map(|p| leaf(&p.group.value, true)).collect())
                .collect(),
        }
    }

    /// GA's view-space gradient statistics over the visible Gaussians.
    fn accumulate_statistics(&mut self, probe_grad: Option<Tensor<1>>, visible: Tensor<1>, radii: Tensor<1>) {
        if let Some(g) = probe_grad {
            self.stats.grad_accum = self.stats.grad_accum.clone() + g * visible.clone();
        }
        self.stats.denom = self.stats.denom.clone() + visible;
        self.stats.max_radii = self.stats.max_radii.clone().max_pair(radii);
    }

    /// Densify and prune, or reset opacity, when iteration `it` calls for it: (counts, opacity replaced).
    fn density_control(&mut self, it: u64, face_scale: Tensor<1>) -> (Option<(usize, usize, usize)>, bool) {
        let cfg = &self.cfg;
        let densify = it > cfg.densify_from_iter && it.is_multiple_of(cfg.densification_interval);
        let screen_pruning = it > cfg.opacity_reset_interval;
        let reset =
            it.is_multiple_of(cfg.opacity_reset_interval) || (cfg.white_background && it == cfg.densify_from_iter);
        let densified = densify.then(|| self.densify_and_prune(face_scale, screen_pruning));
        if reset {
            self.reset_opacity();
        }
        (densified, reset)
    }

    /// Adam on every group that still has its gradient: GA replaces the Gaussian tensors when it densifies (and the
    /// opacities when it resets them), so those skip this step.
    fn adam_steps(&mut self, it: u64, leaves: &Leaves, grads: &Gradients, densified: bool, opacity_reset: bool) {
        let adam = self.cfg.adam;
        for (i, leaf) in leaves.gaussians.iter().enumerate() {
            let replaced = densified || (i == group::OPACITY && opacity_reset);
            if let (false, Some(grad)) = (replaced, leaf.grad(grads)) {
                let lr = self.learning_rate(&self.avatar.gaussians[i].name, it);
                self.avatar.gaussians[i].adam_step(grad, lr, &adam);
            }
        }
        if self.cfg.finetune_head {
            for (i, leaf) in leaves.head.iter().enumerate() {
                if let Some(grad) = leaf.grad(grads) {
                    let lr = self.learning_rate(&self.avatar.head_params[i].name, it);
                    self.avatar.head_params[i].adam_step(grad, lr, &adam);
                }
            }
        }
        for (term, term_leaves) in self.terms.iter_mut().zip(&leaves.terms) {
            for (p, leaf) in term.parameters_mut().iter_mut().zip(term_leaves) {
                if let Some(grad) = leaf.grad(grads) {
                    let lr = p.schedule.at(it);
                    p.group.adam_step(grad, lr, &adam);
                }
            }
        }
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

    /// The learning rate of the avatar group named `group` at iteration `it` (GA's recipe: the local means decay
    /// log-linearly and scale with the extent E; SH bands above the DC use the feature rate / 20).
    pub fn learning_rate(&self, group: &str, it: u64) -> f64 {
        let c = &self.cfg;
        match group {
            "means" => {
                let e = self.extent as f64;
                expon_lr(it, c.position_lr_init * e, c.position_lr_final * e, c.position_lr_max_steps)
            }
            "rotations" => c.rotation_lr,
            "log_scales" => c.scaling_lr,
            "opacity" => c.opacity_lr,
            "sh_dc" => c.feature_lr,
            "sh_rest" => c.feature_lr / 20.0,
            "blend_weights" => c.surfel.blend_weight_lr,
            "expr" => c.head_expr_lr,
            "rotation" | "neck_pose" | "jaw_pose" | "eyes_pose" => c.head_pose_lr,
            "translation" => c.head_translation_lr,
            other => panic!("no learning rate for parameter group {other:?}"),
        }
    }
}
