//! The refiner's evaluation on held-out subjects: PSNR and SSIM against the sharp render of (a) the degraded
//! input as it is (the low-resolution pixels repeated up to S), (b) its plain bicubic enlargement (the network's
//! input) and (c) the refined image.
//!
//! The subjects are the first of the held-out seeds ([`SeedSplit::HeldOut`], which no training path reads), their
//! views yaw-stratified over 360° as in training, degraded with the recipe stored in the refiner and drawn from a
//! fixed seed, so the numbers repeat. PSNR is one value over all three channels ([`PsnrMode::WholeImage`], the
//! usual super-resolution convention), SSIM the 3DGS variant; both are means over the images.

use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::batch::{degrade_views, DegradedViews};
use super::degrade::{nearest_enlarge, Degradation, DegradationRecipe};
use super::images::{from_network, to_network};
use crate::data::population::{PopulationImages, PopulationSpec, SeedSplit, ViewSpec};
use crate::error::input_error;
use crate::metrics::psnr::{psnr, PsnrMode};
use crate::metrics::ssim::ssim;
use crate::metrics::{mean_scores, ImageScores};
use crate::ssg::gcfsr::preprocess::in_size_tensor;
use crate::ssg::gcfsr::{Gcfsr, GcfsrNoise, HwcImage};

/// Images refined per forward pass.
const CHUNK: usize = 8;

/// The scores of the three images against ground truth.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RefinerEval {
    /// The held-out seeds scored.
    pub seeds: Vec<u64>,
    /// Images scored.
    pub images: usize,
    /// The super-resolution factor.
    pub scale: f32,
    /// The degraded input as it is (low-resolution pixels repeated).
    pub input: ImageScores,
    /// Plain bicubic enlargement of the low-resolution image.
    pub bicubic: ImageScores,
    /// The refiner's output.
    pub refined: ImageScores,
}

impl RefinerEval {
    /// A short table for the terminal.
    pub fn table(&self) -> String {
        let row = |name: &str, s: &ImageScores| format!("  {name:<8} PSNR {:6.2} dB  SSIM {:.4}\n", s.psnr, s.ssim);
        format!(
            "held-out evaluation: {} images of {} subjects (seeds {}..), x{}\n{}{}{}",
            self.images,
            self.seeds.len(),
            self.seeds.first().copied().unwrap_or(0),
            self.scale,
            row("input", &self.input),
            row("bicubic", &self.bicubic),
            row("refined", &self.refined)
        )
    }
}

/// The held-out population of an evaluation: `subjects` held-out seeds from the first, `views` each, rendered
/// like `base` (resolution, supersampling, background, frame, camera radius and pitch).
pub fn heldout_spec(base: &PopulationSpec, subjects: usize, views: usize) -> PopulationSpec {
    PopulationSpec {
        split: SeedSplit::HeldOut,
        first: 0,
        subjects,
        views: ViewSpec { views_per_subject: views, ..base.views.clone() },
        ..base.clone()
    }
}

/// The fixed degradations of `n` evaluation images.
pub fn eval_degradations(n: usize, recipe: &DegradationRecipe, seed: u64) -> Vec<Degradation> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xe7a1_0000);
    (0..n).map(|_| recipe.draw(&mut rng)).collect()
}

/// Refines enlarged degraded images (S×S, \[0, 1\]) at factor `scale`, in chunks, with noise drawn from `seed`.
pub fn refine(
    g: &Gcfsr,
    inputs: &[&HwcImage],
    scale: f32,
    seed: u64,
    device: &Device,
) -> anyhow::Result<Vec<HwcImage>> {
    let mut out = Vec::with_capacity(inputs.len());
    for (k, chunk) in inputs.chunks(CHUNK).enumerate() {
        let x = to_network(chunk, device);
        let cond = in_size_tensor(&vec![scale; chunk.len()], device);
        let refined = g.forward(x, Some(cond), &GcfsrNoise::Seeded(seed ^ k as u64))?;
        out.extend(from_network(refined.image.detach()));
    }
    Ok(out)
}

/// The degraded views of a held-out population (every view, degradations from `seed`).
pub fn heldout_views(images: &PopulationImages, recipe: &DegradationRecipe, seed: u64) -> DegradedViews {
    let views: Vec<usize> = (0..images.len()).collect();
    degrade_views(images, &views, &eval_degradations(images.len(), recipe, seed), recipe)
}

fn score(a: &HwcImage, truth: &HwcImage) -> ImageScores {
    ImageScores {
        psnr: psnr(&a.data, &truth.data, 3, PsnrMode::WholeImage),
        ssim: ssim(&a.data, &truth.data, truth.height, truth.width, 3),
    }
}

fn mean(images: &[HwcImage], truth: &[HwcImage]) -> ImageScores {
    let scores: Vec<ImageScores> = images.iter().zip(truth).map(|(a, t)| score(a, t)).collect();
    mean_scores(&scores).unwrap_or(ImageScores { psnr: 0.0, ssim: 0.0 })
}

/// Scores `g` on the held-out `images` degraded with `recipe` (evaluation seed `seed`).
pub fn evaluate(
    g: &Gcfsr,
    recipe: &DegradationRecipe,
    images: &PopulationImages,
    seed: u64,
    device: &Device,
) -> anyhow::Result<RefinerEval> {
    if images.spec.split != SeedSplit::HeldOut {
        return Err(input_error("eval", "the refiner is evaluated on held-out seeds only"));
    }
    let side = images.spec.resolution;
    let views = heldout_views(images, recipe, seed);
    let inputs: Vec<&HwcImage> = views.degraded.iter().map(|d| &d.bicubic).collect();
    let refined = refine(g, &inputs, recipe.scale, seed, device)?;
    let nearest: Vec<HwcImage> = views.degraded.iter().map(|d| nearest_enlarge(&d.low, side)).collect();
    let bicubic: Vec<HwcImage> = inputs.into_iter().cloned().collect();
    Ok(RefinerEval {
        seeds: images.spec.seeds(),
        images: images.len(),
        scale: recipe.scale,
        input: mean(&nearest, &views.sharp),
        bicubic: mean(&bicubic, &views.sharp),
        refined: mean(&refined, &views.sharp),
    })
}
