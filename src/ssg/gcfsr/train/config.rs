//! The settings of `avatarback train-refiner`, read from TOML with every field defaulted and unknown fields refused,
//! and checked once ([`TrainRefinerConfig::check`]) so a bad size is one line naming the field, not a panic later.

use std::collections::BTreeMap;

use super::degrade::DegradationRecipe;
use crate::data::population::{PopulationSpec, SeedSplit, ViewSpec};
use crate::ssg::gcfsr::{GcfsrConfig, GcfsrKind};

/// Everything that decides a refiner training run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainRefinerConfig {
    /// Run name: outputs go to `<out>/<name>/`.
    pub name: String,
    /// Seed of the initial weights, the batch order, the degradations and the StyleConv noise.
    pub seed: u64,
    /// Optimisation steps.
    pub steps: u64,
    /// Views per step.
    pub batch_size: usize,
    /// Steps between checkpoints.
    pub checkpoint_every: u64,
    /// Checkpoints kept.
    pub keep_checkpoints: usize,
    /// Steps between sample sheets (0 = only at the end).
    pub sheet_every: u64,
    /// The training population (training seeds only); its resolution is the refiner's size S.
    pub population: PopulationSpec,
    /// How a sharp render is turned into the refiner's input.
    pub degradation: DegradationRecipe,
    /// Size of the network.
    pub model: RefinerShape,
    /// Adam and its schedule.
    pub optim: OptimConfig,
    /// Loss weights.
    pub loss: LossConfig,
    /// The held-out evaluation (and the sample sheet's subjects).
    pub eval: EvalConfig,
}

/// `configs/refiner.toml`, the shipped refiner's recipe, embedded in the binary.
pub const REFINER_TOML: &str = include_str!("../../../../configs/refiner.toml");

impl TrainRefinerConfig {
    /// The shipped refiner's recipe (`configs/refiner.toml`).
    pub fn builtin() -> Self {
        toml::from_str(REFINER_TOML).expect("configs/refiner.toml parses (checked by a test)")
    }
}

impl Default for TrainRefinerConfig {
    fn default() -> Self {
        Self {
            name: "refiner".into(),
            seed: 0,
            steps: 5000,
            batch_size: 8,
            checkpoint_every: 250,
            keep_checkpoints: 2,
            sheet_every: 1000,
            population: PopulationSpec {
                subjects: 256,
                views: ViewSpec { views_per_subject: 12, ..ViewSpec::default() },
                ..PopulationSpec::default()
            },
            degradation: DegradationRecipe::default(),
            model: RefinerShape::default(),
            optim: OptimConfig::default(),
            loss: LossConfig::default(),
            eval: EvalConfig::default(),
        }
    }
}

impl TrainRefinerConfig {
    /// The network this configuration trains (out_size = the population's resolution).
    pub fn gcfsr_config(&self) -> GcfsrConfig {
        let s = self.population.resolution;
        let channels: BTreeMap<usize, usize> =
            self.model.widths.iter().enumerate().map(|(i, &w)| (4usize << i, w)).collect();
        GcfsrConfig { kind: GcfsrKind::Controllable, out_size: s, num_style_feat: self.model.num_style_feat, channels }
    }

    /// The first problem with the settings, as `field: what is wrong`.
    pub fn check(&self) -> Result<(), String> {
        if self.population.split != SeedSplit::Train {
            return Err("population.split: training reads only the training seeds".into());
        }
        let s = self.population.resolution;
        if !s.is_power_of_two() || s < 16 {
            return Err(format!("population.resolution: {s} is not a power of two of at least 16 (GCFSR's S)"));
        }
        let levels = s.trailing_zeros() as usize - 1;
        if self.model.widths.len() != levels || self.model.widths.contains(&0) {
            return Err(format!(
                "model.widths: {} positive widths needed (resolutions 4, 8, …, {s}), got {:?}",
                levels, self.model.widths
            ));
        }
        if self.model.num_style_feat == 0 {
            return Err("model.num_style_feat: must be positive".into());
        }
        if self.batch_size == 0 || self.population.subjects == 0 {
            return Err("batch_size and population.subjects must be positive".into());
        }
        if self.eval.subjects == 0 || self.eval.views_per_subject == 0 {
            return Err("eval.subjects and eval.views_per_subject must be positive".into());
        }
        self.degradation.check(s)
    }
}

/// GCFSR's size: the width at each resolution and the style width.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefinerShape {
    /// Widths at resolutions 4, 8, 16, …, S (log2 S − 1 values).
    pub widths: Vec<usize>,
    /// Width F of one style code.
    pub num_style_feat: usize,
}

impl Default for RefinerShape {
    fn default() -> Self {
        Self { widths: vec![64, 64, 64, 32, 16], num_style_feat: 64 }
    }
}

/// Adam settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimConfig {
    /// Peak learning rate.
    pub lr: f32,
    /// Adam's β₁, β₂.
    pub betas: [f32; 2],
    /// Linear warm-up steps.
    pub warmup_steps: u64,
    /// Learning rate at the end of the cosine decay, as a fraction of the peak.
    pub final_fraction: f32,
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self { lr: 2e-3, betas: [0.9, 0.99], warmup_steps: 100, final_fraction: 0.05 }
    }
}

impl OptimConfig {
    /// The factor on the learning rate at `step` (1-based) of `total`: linear warm-up, then cosine decay.
    pub fn schedule(&self, step: u64, total: u64) -> f32 {
        let warm = if self.warmup_steps > 0 { (step as f32 / self.warmup_steps as f32).min(1.0) } else { 1.0 };
        let t = (step as f32 / total.max(1) as f32).clamp(0.0, 1.0);
        let cosine = 0.5 * (1.0 + (std::f32::consts::PI * t).cos());
        warm * (self.final_fraction + (1.0 - self.final_fraction) * cosine)
    }
}

/// Weights of the reconstruction terms.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LossConfig {
    /// L1 between the refined image and the sharp render, both in \[−1, 1\].
    pub l1: f32,
    /// D-SSIM (1 − SSIM) of the refined image in \[0, 1\].
    pub dssim: f32,
}

impl Default for LossConfig {
    fn default() -> Self {
        Self { l1: 1.0, dssim: 0.2 }
    }
}

/// The held-out evaluation.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Held-out subjects (the first of the held-out seeds).
    pub subjects: usize,
    /// Views of each, yaw-stratified over 360°.
    pub views_per_subject: usize,
    /// Seed of the evaluation's degradations and noise.
    pub seed: u64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self { subjects: 8, views_per_subject: 4, seed: 7 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_recipes_parse_and_the_defaults_are_the_recipe() {
        let builtin = TrainRefinerConfig::builtin();
        assert_eq!(builtin.check(), Ok(()));
        assert_eq!(builtin, TrainRefinerConfig::default());
        let quick: TrainRefinerConfig = toml::from_str(include_str!("../../../../configs/refiner_quick.toml")).unwrap();
        assert_eq!(quick.check(), Ok(()));
        assert!(quick.steps < builtin.steps / 100);
    }
}
