//! The pseudo-view loss with ASA: L1 between the avatar, its head-model vertices moved by the learnable similarity
//! T = \[R(r)·diag(s) | t\], rendered at a pseudo view's camera and timestep, and the pseudo image.
//!
//! The term owns s, r and t as [`TermParameter`]s (initialised to the identity: s = 1, r = 0, t = 0), so the trainer
//! steps them with the gradients of the same backward as the avatar, with their own schedule (the paper: Adam, lr
//! 0.005, cosine annealing), and checkpoints them with the run. Iteration k uses pseudo view (k − 1) mod n, so the
//! term is deterministic and resumes exactly.

use burn::prelude::*;

use super::similarity::apply_similarity;
use crate::avatar::optim::ParamGroup;
use crate::avatar::terms::{LossTerm, LrSchedule, StepContext, TermParameter};
use crate::avatar::train::View;
use crate::metrics::l1_loss;
use crate::pipeline::artifacts::Alignment;
use crate::tensor_ops::box_downsample;

/// Names of the three parameters, in order.
pub const PARAMETER_NAMES: [&str; 3] = ["scale", "rotation", "translation"];

/// The similarity held by the term's parameters (scale, rotation, translation, in [`PARAMETER_NAMES`] order).
pub fn alignment_of(params: &[TermParameter]) -> Alignment {
    let get = |i: usize| -> [f32; 3] {
        let v = params[i].group.value.clone().try_into_vec_as::<f32>().expect("f32 parameter");
        [v[0], v[1], v[2]]
    };
    Alignment { scale: get(0), rotation: get(1), translation: get(2) }
}

/// The aligned pseudo-view term.
pub struct AlignedPseudoViewLoss {
    weight: f64,
    views: Vec<View>,
    params: Vec<TermParameter>,
    supersample: usize,
}

impl AlignedPseudoViewLoss {
    /// A term over `views` starting from `start` (usually the identity), each parameter on `schedule`.
    pub fn new(weight: f64, views: Vec<View>, start: Alignment, schedule: LrSchedule, device: &Device) -> Self {
        let row = |v: [f32; 3]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, 3]), device);
        let values = [start.scale, start.rotation, start.translation];
        let params = PARAMETER_NAMES
            .iter()
            .zip(values)
            .map(|(name, v)| TermParameter { group: ParamGroup::new(*name, row(v)), schedule })
            .collect();
        Self { weight, views, params, supersample: 1 }
    }

    /// The same term rendering the avatar `k` times finer than each pseudo view and box-filtering it down to the
    /// view's pixels (`k` = 1: at the view's own resolution).
    pub fn with_supersample(mut self, k: usize) -> Self {
        self.supersample = k.max(1);
        self
    }

    /// The current similarity.
    pub fn alignment(&self) -> Alignment {
        alignment_of(&self.params)
    }

    /// The unweighted loss of one view with the similarity (s, r, t), each \[1, 3\], the avatar rendered `k` times
    /// finer than the view and box-filtered down to it.
    pub fn view_loss(ctx: &StepContext, view: &View, [s, r, t]: [&Tensor<2>; 3], k: usize) -> Tensor<1> {
        Self::weighted_view_loss(ctx, view, [s, r, t], 0.0, k)
    }

    /// As [`AlignedPseudoViewLoss::view_loss`], for a loss that enters the total with `weight` (> 0: the view also
    /// counts in the densification statistic while density control is on), rendered `k` times finer.
    fn weighted_view_loss(
        ctx: &StepContext,
        view: &View,
        [s, r, t]: [&Tensor<2>; 3],
        weight: f64,
        k: usize,
    ) -> Tensor<1> {
        let map = |v: Tensor<2>| apply_similarity(v, s.clone(), r.clone(), t.clone());
        let out = ctx.render_counted_view_mapped(view.timestep, &view.camera.scaled(k as f32), &map, weight);
        l1_loss(box_downsample(out.rgb, k), view.image.clone().autodiff())
    }
}

impl LossTerm for AlignedPseudoViewLoss {
    fn name(&self) -> &str {
        "aligned_pseudo_views"
    }

    fn weight(&self) -> f64 {
        self.weight
    }

    fn parameters(&self) -> &[TermParameter] {
        &self.params
    }

    fn parameters_mut(&mut self) -> &mut [TermParameter] {
        &mut self.params
    }

    fn loss(&mut self, ctx: &StepContext, params: &[Tensor<2>]) -> Option<Tensor<1>> {
        let view = &self.views[((ctx.step - 1) % self.views.len() as u64) as usize];
        Some(Self::weighted_view_loss(ctx, view, [&params[0], &params[1], &params[2]], self.weight, self.supersample))
    }
}
