//! The settings of a multi-view PTI inversion, with PanoHead's projector values as defaults (docs/generator.md §14).

use std::path::PathBuf;

/// Which latent space stage 1 optimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum LatentSpace {
    /// One w shared by every layer.
    W,
    /// One w per layer (PanoHead's projector).
    #[default]
    WPlus,
}

/// Stage 1: the latent.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LatentStage {
    /// Optimisation steps.
    pub steps: usize,
    /// Peak learning rate.
    pub lr: f32,
    /// Fraction of the steps over which the rate ramps down (cosine).
    pub ramp_down: f32,
    /// Fraction of the steps over which the rate ramps up (linear).
    pub ramp_up: f32,
    /// Scale of the latent noise, as a fraction of the latents' spread.
    pub noise_strength: f32,
    /// Fraction of the steps after which the latent noise is gone (quadratic decay).
    pub noise_ramp: f32,
}

impl Default for LatentStage {
    fn default() -> Self {
        Self { steps: 500, lr: 0.1, ramp_down: 0.25, ramp_up: 0.05, noise_strength: 0.05, noise_ramp: 0.75 }
    }
}

impl LatentStage {
    /// PanoHead's schedule at step `i` of `steps`: lr₀·(½ − ½cos(π·min(1, (1 − t)/ramp_down)))·min(1, t/ramp_up).
    pub fn learning_rate(&self, i: usize) -> f32 {
        let t = i as f32 / self.steps.max(1) as f32;
        let down = 0.5 - 0.5 * (std::f32::consts::PI * ((1.0 - t) / self.ramp_down).min(1.0)).cos();
        let up = if self.ramp_up > 0.0 { (t / self.ramp_up).min(1.0) } else { 1.0 };
        self.lr * down * up
    }

    /// The latent noise scale at step `i`: spread·strength·max(0, 1 − t/noise_ramp)².
    pub fn noise_scale(&self, i: usize, spread: f32) -> f32 {
        let t = i as f32 / self.steps.max(1) as f32;
        spread * self.noise_strength * (1.0 - t / self.noise_ramp).max(0.0).powi(2)
    }
}

/// Stage 2: the generator's weights (pivotal tuning).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WeightStage {
    /// Optimisation steps (0 skips the stage).
    pub steps: usize,
    /// Constant learning rate.
    pub lr: f32,
}

impl Default for WeightStage {
    fn default() -> Self {
        Self { steps: 500, lr: 3e-4 }
    }
}

/// Weights of the inversion loss. PanoHead's projector uses 0.1·MSE plus a VGG16 perceptual distance (weight 1);
/// here that distance is LPIPS v0.1 (`lpips`, with the converted weights file `lpips_weights`, VGG16 or AlexNet as
/// the file holds). It is off by default because no trained weights ship with the program; multi-scale L1 and
/// D-SSIM stand in for it then and may be combined with it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InversionLoss {
    /// Weight of the MSE of images in \[−1, 1\] (PanoHead: 0.1).
    pub mse: f32,
    /// Weight of the L1 at full, half and quarter resolution (summed).
    pub multiscale_l1: f32,
    /// Weight of D-SSIM.
    pub dssim: f32,
    /// Weight of LPIPS between the super-resolved image and the target, both area-downsampled to 256² when larger
    /// (as PanoHead's projector does); 0 = off (PanoHead: 1 with VGG16).
    pub lpips: f32,
    /// LPIPS weights (`scripts/convert_lpips.py`); required when `lpips` > 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lpips_weights: Option<PathBuf>,
    /// Weight of mean((w − w_avg)²) in stage 1 (PanoHead: 1).
    pub w_reg: f32,
    /// Weight of the L1 between the generator's mask and a view's mask, where the view has one.
    pub mask_l1: f32,
}

impl Default for InversionLoss {
    fn default() -> Self {
        Self { mse: 0.1, multiscale_l1: 1.0, dssim: 0.5, lpips: 0.0, lpips_weights: None, w_reg: 1.0, mask_l1: 0.1 }
    }
}

/// Stop a stage when its loss has not improved by `min_delta` (relative) over `patience` steps.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EarlyStop {
    /// Steps without improvement before stopping (0 = never stop early).
    pub patience: usize,
    /// Relative improvement that counts.
    pub min_delta: f32,
}

impl Default for EarlyStop {
    fn default() -> Self {
        Self { patience: 0, min_delta: 1e-3 }
    }
}

/// Everything an inversion needs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InvertConfig {
    /// W or W+.
    pub space: LatentSpace,
    /// z samples whose mapped mean is w_avg (PanoHead: 10 000); 0 uses the file's `w_avg` buffer.
    pub w_avg_samples: usize,
    /// Seed of those samples (PanoHead: 123).
    pub w_avg_seed: u64,
    /// Views per optimisation step (all when larger than the set); cycled in a seeded order.
    pub views_per_step: usize,
    /// Seed of the view order and the latent noise.
    pub seed: u64,
    /// Stage 1.
    pub latent: LatentStage,
    /// Stage 2.
    pub weights: WeightStage,
    /// Loss weights.
    pub loss: InversionLoss,
    /// Early stopping of both stages.
    pub early_stop: EarlyStop,
    /// Apply the generator's camera self-adaptation δc (PanoHead's projector does, once, from the mean z).
    pub camera_adaptation: bool,
}

impl Default for InvertConfig {
    fn default() -> Self {
        Self {
            space: LatentSpace::WPlus,
            w_avg_samples: 10_000,
            w_avg_seed: 123,
            views_per_step: 4,
            seed: 666,
            latent: LatentStage::default(),
            weights: WeightStage::default(),
            loss: InversionLoss::default(),
            early_stop: EarlyStop::default(),
            camera_adaptation: true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panohead_schedule() {
        let s = LatentStage::default();
        assert_eq!(s.learning_rate(0), 0.0);
        // Ramp-up ends at 5 %, the plateau holds until 75 %, then a cosine to 0.
        assert!((s.learning_rate(25) - 0.1).abs() < 1e-6);
        assert!((s.learning_rate(250) - 0.1).abs() < 1e-6);
        assert!(s.learning_rate(450) < 0.1 && s.learning_rate(450) > 0.0);
        assert!(s.learning_rate(500).abs() < 1e-7);
        assert!((s.noise_scale(0, 2.0) - 0.1).abs() < 1e-6);
        assert_eq!(s.noise_scale(375, 2.0), 0.0);
    }
}
