//! Adaptive density control during training: the densification statistics, clone/split/prune with binding
//! inheritance (docs/avatar.md §4.3) applied to every parameter group and its Adam moments, and GA's opacity reset.

use burn::prelude::*;

use super::Trainer;
use crate::avatar::densify::{plan_densify, DensifyInput, DensifyParams, DensifyPlan};
use crate::avatar::model::group;
use crate::avatar::optim::ParamGroup;

/// Per-Gaussian densification statistics, [N] tensors on the device.
#[derive(Debug, Clone)]
pub(super) struct Stats {
    pub(super) grad_accum: Tensor<1>,
    pub(super) denom: Tensor<1>,
    pub(super) max_radii: Tensor<1>,
}

impl Stats {
    pub(super) fn zeros(n: usize, device: &Device) -> Self {
        Self {
            grad_accum: Tensor::zeros([n], device),
            denom: Tensor::zeros([n], device),
            max_radii: Tensor::zeros([n], device),
        }
    }
}

impl Trainer {
    /// Clone, split and prune (docs/avatar.md §4.3), then reset the statistics.
    pub(super) fn densify_and_prune(&mut self, face_scale: Tensor<1>, screen_pruning: bool) -> (usize, usize, usize) {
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
            scale_dims: self.avatar.kind().scale_dims(),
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
            if i == 2 {
                crate::failpoint::reached_with(|| format!("densify@{}", self.step + 1));
            }
        }
        let counts = (plan.cloned, plan.split, plan.pruned);
        self.avatar.set_binding(plan.binding);
        self.stats = Stats::zeros(self.avatar.len(), &device);
        counts
    }

    /// o ← min(o, logit(0.01)) with zeroed moments (GA `reset_opacity`).
    pub(super) fn reset_opacity(&mut self) {
        let cap = (0.01f32 / 0.99).ln();
        let g = &mut self.avatar.gaussians[group::OPACITY];
        g.value = g.value.clone().clamp_max(cap);
        g.reset_moments();
    }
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
    // Means have 3 columns; log scales 3 (Gaussians) or 2 (surfels), the overrides' leading entries.
    for &(row, vals) in overrides.into_iter().flatten() {
        nv[row * cols..row * cols + cols].copy_from_slice(&vals[..cols]);
    }
    let t = |d: Vec<f32>| Tensor::<2>::from_data(TensorData::new(d, [rows, cols]), device);
    group.value = t(nv);
    group.m = t(nm);
    group.v = t(nvv);
}
