//! Extra supervision for the training loop: the [`LossTerm`] trait, the parameters a term may train, and the
//! avatar's own extra terms.
//!
//! The trainer adds `weight · term.loss(ctx, params)` for every term to the photometric loss of the iteration,
//! inside the same autodiff graph. A term sees the iteration's camera, render and target, and can pose the avatar
//! at any timestep and render it from any camera (pseudo back views, other captures). A term may own parameters
//! ([`TermParameter`]: a value with its Adam state and its own learning-rate schedule, e.g. the learnable alignment
//! of AvatarBack); the trainer makes them autodiff leaves each iteration, passes them to `loss`, steps them with
//! the gradients of the same backward, and saves and restores them in checkpoints. Everything else a term holds
//! must be a deterministic function of its construction, so resumed runs stay exact. The registry that builds
//! terms from `[[extra_losses]]` (and from what earlier stages produced) is `pipeline::terms`.

use std::cell::RefCell;

use burn::prelude::*;

use super::config::LossTermSpec;
use super::model::VertexMap;
use super::optim::ParamGroup;
use super::posed::Posed;
use crate::splat::{Camera, RenderOptions, RenderOutput};

/// What a loss term can see during one iteration.
pub struct StepContext<'a> {
    /// Iteration number (1-based).
    pub step: u64,
    /// Timestep of this iteration's training view.
    pub timestep: usize,
    /// The avatar posed at `timestep` (Gaussians or surfels), in the autodiff graph.
    pub posed: &'a Posed,
    /// This iteration's camera.
    pub camera: &'a Camera,
    /// This iteration's render.
    pub render: &'a RenderOutput,
    /// This iteration's ground-truth image \[H,W,3\].
    pub target: &'a Tensor<3>,
    /// Background colour \[3\].
    pub background: &'a Tensor<1>,
    /// Renderer options (active SH degree included).
    pub options: &'a RenderOptions,
    /// Poses the avatar at another timestep, in the same graph.
    pub pose: &'a dyn Fn(usize) -> Posed,
    /// Poses the avatar at a timestep with its head-model vertices moved by a map first, in the same graph.
    pub pose_mapped: &'a dyn Fn(usize, VertexMap) -> Posed,
    /// This iteration's head-model parameter groups (autodiff leaves when the head is fine-tuned), in the order of
    /// `avatar::model::head_group`, each \[timesteps, k\].
    pub head: &'a [Tensor<2>],
    /// Where extra views record their densification probes, while density control is on (`None`: off).
    pub density_views: Option<&'a DensityViews>,
}

/// The densification probes of the extra views rendered in one iteration, so that views a term supervises (the
/// pseudo back views) count in GaussianAvatars' view-space gradient statistic as the training view does.
#[derive(Default)]
pub struct DensityViews(RefCell<Vec<DensityView>>);

/// One extra view's probe (the autodiff leaf whose gradient is each Gaussian's view-space gradient norm), its
/// radii, and the weight its loss enters the total with (divided out, so each view counts at unit weight).
pub struct DensityView {
    /// The probe leaf, \[N\].
    pub probe: Tensor<1>,
    /// Screen radii of the render (0 = not visible), \[N\].
    pub radii: Tensor<1>,
    /// The term's weight.
    pub weight: f64,
}

impl DensityViews {
    /// The probes recorded so far, leaving none.
    pub fn take(&self) -> Vec<DensityView> {
        self.0.take()
    }

    fn push(&self, view: DensityView) {
        self.0.borrow_mut().push(view);
    }
}

impl StepContext<'_> {
    /// Renders the avatar at `timestep` (this iteration's Gaussians when it is the current one) from `camera`.
    pub fn render_view(&self, timestep: usize, camera: &Camera) -> RenderOutput {
        self.posed_at(timestep).render(camera, self.background.clone(), self.options, None)
    }

    /// The avatar posed at `timestep`: this iteration's when it is the current one.
    fn posed_at(&self, timestep: usize) -> Posed {
        if timestep == self.timestep {
            self.posed.clone()
        } else {
            (self.pose)(timestep)
        }
    }
}

impl StepContext<'_> {
    /// Renders the avatar at `timestep` with its vertices moved by `map`, from `camera`.
    pub fn render_view_mapped(&self, timestep: usize, camera: &Camera, map: VertexMap) -> RenderOutput {
        (self.pose_mapped)(timestep, map).render(camera, self.background.clone(), self.options, None)
    }

    /// As [`StepContext::render_view_mapped`], for a view whose loss enters the total with `weight`: while density
    /// control is on, the view also counts in the densification statistic (at unit weight).
    pub fn render_counted_view_mapped(
        &self,
        timestep: usize,
        camera: &Camera,
        map: VertexMap,
        weight: f64,
    ) -> RenderOutput {
        let posed = (self.pose_mapped)(timestep, map);
        self.render_counted(&posed, camera, weight)
    }

    /// As [`StepContext::render_view`], counted in the densification statistic like
    /// [`StepContext::render_counted_view_mapped`].
    pub fn render_counted_view(&self, timestep: usize, camera: &Camera, weight: f64) -> RenderOutput {
        self.render_counted(&self.posed_at(timestep), camera, weight)
    }

    fn render_counted(&self, posed: &Posed, camera: &Camera, weight: f64) -> RenderOutput {
        let sink = self.density_views.filter(|_| weight > 0.0);
        let Some(sink) = sink else {
            return posed.render(camera, self.background.clone(), self.options, None);
        };
        let device = self.background.clone().inner().device();
        let probe = Tensor::<1>::zeros([posed.len()], &device).autodiff().require_grad();
        let out = posed.render(camera, self.background.clone(), self.options, Some(probe.clone()));
        sink.push(DensityView { probe, radii: out.radii.clone().inner(), weight });
        out
    }
}

/// One extra loss term.
pub trait LossTerm {
    /// Name for logs, curves and checkpoint keys (unique among a trainer's terms).
    fn name(&self) -> &str;
    /// Weight in the total loss.
    fn weight(&self) -> f64;
    /// Parameters trained together with the avatar (none by default).
    fn parameters(&self) -> &[TermParameter] {
        &[]
    }
    /// Mutable access for the optimiser and checkpoint restore.
    fn parameters_mut(&mut self) -> &mut [TermParameter] {
        &mut []
    }
    /// The unweighted loss of this iteration, or `None` when the term does not apply now. `params` are this
    /// iteration's autodiff leaves of [`LossTerm::parameters`], in order.
    fn loss(&mut self, ctx: &StepContext, params: &[Tensor<2>]) -> Option<Tensor<1>>;
}

/// A parameter a loss term trains: its value and Adam state, and its learning-rate schedule.
#[derive(Debug, Clone)]
pub struct TermParameter {
    /// Value, moments and step count (the group's name is its checkpoint key under the term).
    pub group: ParamGroup,
    /// Learning rate per iteration.
    pub schedule: LrSchedule,
}

/// A learning-rate schedule over iterations (1-based, as the trainer counts them).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum LrSchedule {
    /// The same rate throughout.
    Constant {
        /// The rate.
        lr: f64,
    },
    /// Cosine annealing from `lr` to `min_lr` over `steps` optimiser steps (PyTorch's `CosineAnnealingLR` with
    /// `T_max = steps`, `eta_min = min_lr`): iteration k uses min + (lr − min)·(1 + cos(π·(k − 1)/steps))/2,
    /// held at `min_lr` after `steps`.
    Cosine {
        /// Initial rate.
        lr: f64,
        /// Final rate.
        min_lr: f64,
        /// Annealing length.
        steps: u64,
    },
}

impl LrSchedule {
    /// The rate of iteration `it`.
    pub fn at(&self, it: u64) -> f64 {
        match *self {
            LrSchedule::Constant { lr } => lr,
            LrSchedule::Cosine { lr, min_lr, steps } => {
                let k = it.saturating_sub(1).min(steps.max(1)) as f64;
                min_lr + (lr - min_lr) * 0.5 * (1.0 + (std::f64::consts::PI * k / steps.max(1) as f64).cos())
            }
        }
    }
}

/// Pushes the accumulated opacity towards 1 wherever the target differs from the background: a simple mask term
/// (mean over pixels of relu(mask − α)), useful to fill holes when the background colour also occurs on the subject.
/// With `two_sided = true` it is the mask loss mean |mask − α|, which also pulls α to 0 over the background (against
/// semi-transparent floaters around the head).
#[derive(Debug, Clone)]
pub struct AlphaCoverage {
    weight: f64,
    /// Colour distance to the background above which a pixel counts as foreground.
    threshold: f32,
    /// Also penalise α over the background.
    two_sided: bool,
}

impl AlphaCoverage {
    /// Builds the term from its spec (`options.threshold`, default 0.02; `options.two_sided`, default false).
    pub fn from_spec(spec: &LossTermSpec) -> Result<Self, String> {
        let threshold = match spec.options.get("threshold") {
            None => 0.02,
            Some(v) => v.as_float().ok_or("alpha_coverage: options.threshold must be a float")? as f32,
        };
        let two_sided = match spec.options.get("two_sided") {
            None => false,
            Some(v) => v.as_bool().ok_or("alpha_coverage: options.two_sided must be a bool")?,
        };
        if let Some(k) = spec.options.keys().find(|k| !["threshold", "two_sided"].contains(&k.as_str())) {
            return Err(format!("alpha_coverage: unknown option {k:?}"));
        }
        Ok(Self { weight: spec.weight, threshold, two_sided })
    }
}

impl LossTerm for AlphaCoverage {
    fn name(&self) -> &str {
        "alpha_coverage"
    }

    fn weight(&self) -> f64 {
        self.weight
    }

    fn loss(&mut self, ctx: &StepContext, _params: &[Tensor<2>]) -> Option<Tensor<1>> {
        let [h, w, _] = ctx.target.dims();
        let bg: Tensor<3> = ctx.background.clone().inner().reshape([1, 1, 3]);
        let diff = (ctx.target.clone().inner() - bg).abs().max_dim(2).reshape([h, w]);
        let mask = diff.greater_elem(self.threshold).float().autodiff();
        let gap = mask - ctx.render.alpha.clone();
        Some(if self.two_sided { gap.abs().mean() } else { burn::tensor::activation::relu(gap).mean() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_schedule_matches_pytorch_cosine_annealing() {
        let s = LrSchedule::Cosine { lr: 0.005, min_lr: 0.0, steps: 100 };
        assert_eq!(s.at(1), 0.005);
        assert!((s.at(51) - 0.0025).abs() < 1e-15);
        assert!(s.at(101).abs() < 1e-15 && s.at(500).abs() < 1e-15);
        // PyTorch's recursive form: eta_{k} = eta_min + (eta_{k-1} - eta_min)(1 + cos(pi k/T))/(1 + cos(pi (k-1)/T)).
        let mut eta = 0.005f64;
        for k in 1..100u64 {
            let t = 100.0;
            let pi = std::f64::consts::PI;
            eta *= (1.0 + (pi * k as f64 / t).cos()) / (1.0 + (pi * (k - 1) as f64 / t).cos());
            assert!((s.at(k + 1) - eta).abs() < 1e-12, "step {k}");
        }
        assert_eq!(LrSchedule::Constant { lr: 0.3 }.at(77), 0.3);
    }
}
