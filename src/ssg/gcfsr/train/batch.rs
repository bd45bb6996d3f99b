//! One training batch: which population views a step reads and how each is degraded (a pure function of the seed
//! and the step, so a resumed run draws exactly the batches an uninterrupted one would), and its tensors.

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::degrade::{Degradation, DegradationRecipe, Degraded};
use super::images::{planar_to_hwc, to_network};
use crate::data::population::PopulationImages;
use crate::ssg::gcfsr::preprocess::in_size_tensor;
use crate::ssg::gcfsr::HwcImage;

/// The views of one step and their degradations.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchPlan {
    /// Distinct view indices into the population.
    pub views: Vec<usize>,
    /// One degradation per view.
    pub degradations: Vec<Degradation>,
}

/// Draws the batch of `step`: `size` distinct views (all of them when the population is smaller).
pub fn plan_batch(n_views: usize, recipe: &DegradationRecipe, seed: u64, step: u64, size: usize) -> BatchPlan {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ step.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0x5e1f_0001);
    let mut views: Vec<usize> = Vec::with_capacity(size);
    while views.len() < size.min(n_views) {
        let v = rng.random_range(0..n_views);
        if !views.contains(&v) {
            views.push(v);
        }
    }
    let degradations = views.iter().map(|_| recipe.draw(&mut rng)).collect();
    BatchPlan { views, degradations }
}

/// Sharp views and their degraded versions, host side.
pub struct DegradedViews {
    /// The sharp renders (targets).
    pub sharp: Vec<HwcImage>,
    /// Their degradations.
    pub degraded: Vec<Degraded>,
}

/// Degrades `views` of `images` with `degradations` (same length).
pub fn degrade_views(
    images: &PopulationImages,
    views: &[usize],
    degradations: &[Degradation],
    recipe: &DegradationRecipe,
) -> DegradedViews {
    let side = images.spec.resolution;
    let sharp: Vec<HwcImage> = views.iter().map(|&v| planar_to_hwc(&images.view(v).0, side, 3)).collect();
    let degraded = sharp.iter().zip(degradations).map(|(hr, d)| recipe.apply(hr, d)).collect();
    DegradedViews { sharp, degraded }
}

/// A batch as the network takes it.
pub struct RefinerBatch {
    /// Enlarged degraded views \[B, 3, S, S\] in \[−1, 1\].
    pub input: Tensor<4>,
    /// The sharp views, like `input`.
    pub target: Tensor<4>,
    /// GCFSR's condition \[B, 1\]: scale / 64.
    pub in_size: Tensor<2>,
}

impl RefinerBatch {
    /// The tensors of `views` on `device`, at factor `scale`.
    pub fn new(views: &DegradedViews, scale: f32, device: &Device) -> Self {
        let input: Vec<&HwcImage> = views.degraded.iter().map(|d| &d.bicubic).collect();
        let target: Vec<&HwcImage> = views.sharp.iter().collect();
        Self {
            input: to_network(&input, device),
            target: to_network(&target, device),
            in_size: in_size_tensor(&vec![scale; input.len()], device),
        }
    }
}

/// The tensors of `step`'s batch.
pub fn batch_of_step(
    images: &PopulationImages,
    recipe: &DegradationRecipe,
    seed: u64,
    step: u64,
    size: usize,
    device: &Device,
) -> RefinerBatch {
    let plan = plan_batch(images.len(), recipe, seed, step, size);
    let views = degrade_views(images, &plan.views, &plan.degradations, recipe);
    RefinerBatch::new(&views, recipe.scale, device)
}
