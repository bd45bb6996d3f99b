//! Extra supervision for the training loop: the [`LossTerm`] trait and the registry that builds terms from config.
//!
//! The trainer adds `weight · term.loss(ctx)` for every configured term to the photometric loss of the iteration,
//! inside the same autodiff graph. A term sees the iteration's camera, render and target, and can pose the avatar
//! at any timestep and render it from any camera (pseudo back views, other captures), so later AvatarBack stages add
//! their supervision by registering a kind here and naming it in `[[extra_losses]]`, without touching the loop.
//! Terms must be deterministic functions of the context (or checkpoint their state) so resumed runs stay exact.

use burn::prelude::*;

use super::config::LossTermSpec;
use crate::splat::{render, Camera, Gaussians, RenderOptions, RenderOutput};

/// What a loss term can see during one iteration.
pub struct StepContext<'a> {
    /// Iteration number (1-based).
    pub step: u64,
    /// Timestep of this iteration's training view.
    pub timestep: usize,
    /// The posed Gaussians of `timestep`, in the autodiff graph.
    pub gaussians: &'a Gaussians,
    /// This iteration's camera.
    pub camera: &'a Camera,
    /// This iteration's render.
    pub render: &'a RenderOutput,
    /// This iteration's ground-truth image [H,W,3].
    pub target: &'a Tensor<3>,
    /// Background colour [3].
    pub background: &'a Tensor<1>,
    /// Renderer options (active SH degree included).
    pub options: &'a RenderOptions,
    /// Poses the avatar at another timestep, in the same graph.
    pub pose: &'a dyn Fn(usize) -> Gaussians,
}

impl StepContext<'_> {
    /// Renders the avatar at `timestep` (this iteration's Gaussians when it is the current one) from `camera`.
    pub fn render_view(&self, timestep: usize, camera: &Camera) -> RenderOutput {
        let gaussians = if timestep == self.timestep { self.gaussians.clone() } else { (self.pose)(timestep) };
        render(&gaussians, camera, self.background.clone(), self.options, None)
    }
}

/// One extra loss term.
pub trait LossTerm {
    /// Name for logs and curves.
    fn name(&self) -> &str;
    /// Weight in the total loss.
    fn weight(&self) -> f64;
    /// The unweighted loss of this iteration, or `None` when the term does not apply now.
    fn loss(&mut self, ctx: &StepContext) -> Option<Tensor<1>>;
}

/// Builds the terms named in the config.
pub fn build_terms(specs: &[LossTermSpec]) -> Result<Vec<Box<dyn LossTerm>>, String> {
    specs.iter().map(build_term).collect()
}

/// Builds one term from its spec; unknown kinds and bad options are errors.
pub fn build_term(spec: &LossTermSpec) -> Result<Box<dyn LossTerm>, String> {
    if !spec.weight.is_finite() {
        return Err(format!("loss term {:?}: weight must be finite", spec.kind));
    }
    match spec.kind.as_str() {
        "alpha_coverage" => Ok(Box::new(AlphaCoverage::from_spec(spec)?)),
        other => Err(format!("unknown loss term kind {other:?} (known: alpha_coverage)")),
    }
}

/// Pushes the accumulated opacity towards 1 wherever the target differs from the background: a simple mask term
/// (mean over pixels of relu(mask − α)), useful to fill holes when the background colour also occurs on the subject.
#[derive(Debug, Clone)]
pub struct AlphaCoverage {
    weight: f64,
    /// Colour distance to the background above which a pixel counts as foreground.
    threshold: f32,
}

impl AlphaCoverage {
    fn from_spec(spec: &LossTermSpec) -> Result<Self, String> {
        let threshold = match spec.options.get("threshold") {
            None => 0.02,
            Some(v) => v.as_float().ok_or("alpha_coverage: options.threshold must be a float")? as f32,
        };
        if let Some(k) = spec.options.keys().find(|k| k.as_str() != "threshold") {
            return Err(format!("alpha_coverage: unknown option {k:?}"));
        }
        Ok(Self { weight: spec.weight, threshold })
    }
}

impl LossTerm for AlphaCoverage {
    fn name(&self) -> &str {
        "alpha_coverage"
    }

    fn weight(&self) -> f64 {
        self.weight
    }

    fn loss(&mut self, ctx: &StepContext) -> Option<Tensor<1>> {
        let [h, w, _] = ctx.target.dims();
        let bg: Tensor<3> = ctx.background.clone().inner().reshape([1, 1, 3]);
        let diff = (ctx.target.clone().inner() - bg).abs().max_dim(2).reshape([h, w]);
        let mask = diff.greater_elem(self.threshold).float().autodiff();
        Some(burn::tensor::activation::relu(mask - ctx.render.alpha.clone()).mean())
    }
}
