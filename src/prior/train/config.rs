//! The settings of `avatarback train-prior`, read from TOML with every field defaulted and unknown fields refused.

use crate::data::population::PopulationSpec;
use crate::prior::shape::PriorShape;

/// Everything that decides a prior training run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainPriorConfig {
    /// Run name: outputs go to `<out>/<name>/`.
    pub name: String,
    /// Seed of the initial weights, the initial codes and the batch order.
    pub seed: u64,
    /// Optimisation steps.
    pub steps: u64,
    /// Subjects per step (one backbone pass each).
    pub batch_subjects: usize,
    /// Views rendered per subject per step.
    pub views_per_subject: usize,
    /// Steps between checkpoints.
    pub checkpoint_every: u64,
    /// Checkpoints kept.
    pub keep_checkpoints: usize,
    /// Steps between sample sheets (0 = only at the end).
    pub sheet_every: u64,
    /// The training population (training seeds only).
    pub population: PopulationSpec,
    /// Size of the generator.
    pub shape: PriorShape,
    /// Learning rates and their schedule.
    pub optim: OptimConfig,
    /// Loss weights.
    pub loss: LossConfig,
}

/// `configs/prior.toml`, the shipped prior's recipe, embedded in the binary.
pub const PRIOR_TOML: &str = include_str!("../../../configs/prior.toml");

impl TrainPriorConfig {
    /// The shipped prior's recipe (`configs/prior.toml`).
    pub fn builtin() -> Self {
        toml::from_str(PRIOR_TOML).expect("configs/prior.toml parses (checked by a test)")
    }
}

impl Default for TrainPriorConfig {
    fn default() -> Self {
        Self {
            name: "prior".into(),
            seed: 0,
            steps: 6000,
            batch_subjects: 2,
            views_per_subject: 2,
            checkpoint_every: 100,
            keep_checkpoints: 2,
            sheet_every: 500,
            population: PopulationSpec::default(),
            shape: PriorShape::default(),
            optim: OptimConfig::default(),
            loss: LossConfig::default(),
        }
    }
}

/// Adam settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimConfig {
    /// Learning rate of the generator's weights.
    pub lr_generator: f32,
    /// Learning rate of the per-subject latent codes.
    pub lr_codes: f32,
    /// Adam's β₁, β₂.
    pub betas: [f32; 2],
    /// Linear warm-up steps.
    pub warmup_steps: u64,
    /// Learning rate at the end of the cosine decay, as a fraction of the peak.
    pub final_fraction: f32,
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self { lr_generator: 2e-3, lr_codes: 1e-2, betas: [0.9, 0.99], warmup_steps: 100, final_fraction: 0.1 }
    }
}

impl OptimConfig {
    /// The factor on both learning rates at `step` (1-based) of `total`.
    pub fn schedule(&self, step: u64, total: u64) -> f32 {
        let warm = if self.warmup_steps > 0 { (step as f32 / self.warmup_steps as f32).min(1.0) } else { 1.0 };
        let t = (step as f32 / total.max(1) as f32).clamp(0.0, 1.0);
        let cosine = 0.5 * (1.0 + (std::f32::consts::PI * t).cos());
        warm * (self.final_fraction + (1.0 - self.final_fraction) * cosine)
    }
}

/// Weights of the reconstruction terms (the auto-decoder objective).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LossConfig {
    /// L1 between the super-resolved image and the view, both in \[−1, 1\].
    pub image_l1: f32,
    /// L1 between the raw image and the view area-downsampled to the raw resolution.
    pub raw_l1: f32,
    /// L1 between the generator's mask and the view's coverage at the raw resolution.
    pub mask_l1: f32,
    /// D-SSIM of the super-resolved image (sharpness).
    pub image_dssim: f32,
}

impl Default for LossConfig {
    fn default() -> Self {
        Self { image_l1: 1.0, raw_l1: 0.5, mask_l1: 0.5, image_dssim: 0.2 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_recipes_parse() {
        let builtin = TrainPriorConfig::builtin();
        assert_eq!(builtin.name, "prior");
        let quick: TrainPriorConfig = toml::from_str(include_str!("../../../configs/prior_quick.toml")).unwrap();
        assert!(quick.steps < builtin.steps / 10);
    }
}
