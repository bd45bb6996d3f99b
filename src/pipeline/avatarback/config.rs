//! The `[avatarback]` section of a fit config: the generator prior and refiner, the frame between the avatar and
//! the generator, and the settings of the `ssg`, `synthesize` and `refine` stages.

use std::path::PathBuf;

use crate::data::population::GeneratorFrame;
use crate::ssg::invert::InvertConfig;

/// Where the built-in prior is shipped.
pub const BUILTIN_PRIOR: &str = "models/prior/generator.safetensors";

/// Settings of the AvatarBack stages.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AvatarBackConfig {
    /// Generator weights (PanoHead layout); default: the built-in prior.
    pub prior: PathBuf,
    /// Refiner weights (GCFSR layout) applied to the pseudo views; none = the generator's own super-resolution.
    pub refiner: Option<PathBuf>,
    /// Head-model → generator similarity (exact for the procedural head with the built-in prior).
    pub frame: GeneratorFrame,
    /// The hybrid inversion.
    pub ssg: SsgConfig,
    /// The pseudo back views.
    pub synthesize: SynthesizeConfig,
    /// The refinement with ASA.
    pub refine: RefineConfig,
    /// Rounds K of the closed loop `ssg → synthesize → refine` (round k ≥ 2 re-inverts on renders of the avatar
    /// round k − 1 refined; its stage folders are `ssg-k`, `synthesize-k`, `refine-k`).
    pub rounds: usize,
    /// `refine`'s pseudo-view loss (staged and joint) renders the avatar this many times finer than each pseudo view
    /// and box-filters it down to the view's pixels (1–8; 1: rendered at them). At the generator's 64² the
    /// rasteriser's fixed screen-space dilation widens a head by several percent, which ASA would otherwise absorb
    /// by shrinking the avatar. Absent (the default): [`auto_supersample`] of the pseudo views' width.
    pub supersample: Option<usize>,
}

impl AvatarBackConfig {
    /// The supersampling of the pseudo-view render for pseudo views `width` pixels wide: the configured factor, or
    /// [`auto_supersample`].
    pub fn supersample_for(&self, width: u32) -> usize {
        self.supersample.unwrap_or_else(|| auto_supersample(width))
    }
}

/// The smallest factor that draws a `width`-pixel pseudo view at least 256 pixels across, at most 8: 4 for the
/// built-in prior's 64², 1 for PanoHead's 512², whose pixels are already small next to the rasteriser's dilation.
pub fn auto_supersample(width: u32) -> usize {
    256usize.div_ceil(width.max(1) as usize).clamp(1, 8)
}

impl Default for AvatarBackConfig {
    fn default() -> Self {
        Self {
            prior: PathBuf::from(BUILTIN_PRIOR),
            refiner: None,
            frame: GeneratorFrame::PROCEDURAL,
            ssg: SsgConfig::default(),
            synthesize: SynthesizeConfig::default(),
            refine: RefineConfig::default(),
            rounds: 1,
            supersample: None,
        }
    }
}

impl AvatarBackConfig {
    /// Checks, before anything runs, the files the listed stages will read: the prior (when `ssg` runs) must be a
    /// generator weights file of a consistent architecture with finite values (and the LPIPS weights, when the
    /// inversion loss has an LPIPS term, an LPIPS file), the refiner (when `synthesize` runs with one) a GCFSR file.
    /// Problems are one-line errors naming the file.
    pub fn check_inputs(&self, stages: &[String]) -> anyhow::Result<()> {
        let has = |name: &str| stages.iter().any(|s| s == name);
        if has(super::ssg::NAME) {
            let weights = crate::prior::WeightMap::load(&self.prior)?;
            let arch = crate::prior::Architecture::from_shapes(&weights, &self.prior)?;
            arch.check(&self.prior)?;
            weights.validate(&arch.keys(), &self.prior)?;
            crate::ssg::invert::loss::perceptual_net(&self.ssg.invert.loss, &burn::prelude::Device::flex())?;
        }
        if let (true, Some(refiner)) = (has(super::synthesize::NAME), &self.refiner) {
            crate::ssg::gcfsr::Gcfsr::load(refiner, &burn::prelude::Device::flex())?;
        }
        Ok(())
    }
}

/// The `ssg` stage: which views the inversion fits.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SsgConfig {
    /// Real frontal views of the first training timestep used (spread over the rig; 0 = none).
    pub real_views: usize,
    /// Azimuths (degrees) of the avatar renders added to the set (the hybrid part; empty = real views only).
    pub hybrid_azimuths: Vec<f32>,
    /// Elevation (degrees) of those renders.
    pub hybrid_elevation: f32,
    /// Those renders are made this many times finer and box-filtered down to the generator's pixels (1–8; 1, the
    /// default: rendered at them, which gave the better back views on both subjects it was measured on).
    pub hybrid_supersample: usize,
    /// The inversion itself.
    pub invert: InvertConfig,
}

impl Default for SsgConfig {
    fn default() -> Self {
        Self {
            real_views: 8,
            hybrid_azimuths: vec![-80.0, -70.0, 70.0, 80.0],
            hybrid_elevation: 0.0,
            hybrid_supersample: 1,
            invert: InvertConfig { latent: Default::default(), ..InvertConfig::default() },
        }
    }
}

/// The `synthesize` stage: the pseudo back views.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthesizeConfig {
    /// First azimuth (degrees).
    pub azimuth_from: f32,
    /// Last azimuth (degrees, inclusive).
    pub azimuth_to: f32,
    /// Azimuth step (degrees).
    pub azimuth_step: f32,
    /// Elevations (degrees), each combined with every azimuth.
    pub elevations: Vec<f32>,
}

impl Default for SynthesizeConfig {
    fn default() -> Self {
        Self { azimuth_from: 90.0, azimuth_to: 270.0, azimuth_step: 22.5, elevations: vec![0.0] }
    }
}

impl SynthesizeConfig {
    /// Every (azimuth, elevation) of the pseudo views.
    pub fn angles(&self) -> Vec<(f32, f32)> {
        let step = self.azimuth_step.max(1e-3);
        let n = ((self.azimuth_to - self.azimuth_from) / step + 1e-4).floor().max(0.0) as usize + 1;
        self.elevations.iter().flat_map(|&e| (0..n).map(move |i| (self.azimuth_from + step * i as f32, e))).collect()
    }
}

/// The `refine` stage: real views with their GaussianAvatars losses plus the pseudo views through ASA.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineConfig {
    /// Iterations.
    pub iterations: u64,
    /// Weight of the pseudo-view loss (the paper: 0.01).
    pub pseudo_weight: f64,
    /// Weight of the head regulariser ‖φ − φ_orig‖² (the paper: 0.5).
    pub head_weight: f64,
    /// Initial learning rate of s, r, t (Adam, cosine annealing to 0 over the stage; the paper: 0.005).
    pub asa_lr: f64,
    /// Learn the alignment (false: pseudo views rendered through the fixed frame only; the ablation).
    pub asa: bool,
    /// `staged`: the cached pseudo views of `synthesize` (the paper's procedure); `joint`: generated live in the
    /// same autodiff graph as the avatar (`[avatarback.refine.joint]`).
    pub mode: RefineMode,
    /// Learning rates of the joint mode.
    pub joint: JointConfig,
    /// Pseudo views also supervise the other training timesteps, their cameras moved with the head's rigid pose
    /// (false, the default: only the timestep the inversion used, as the paper does).
    pub all_timesteps: bool,
    /// Density control during the refinement, with the pseudo views counted in its view-space gradient statistic
    /// (each at unit weight): clone, split and prune every `train.densification_interval` iterations until this
    /// iteration (0: off; no opacity reset either way).
    pub densify_until: u64,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            iterations: 600,
            pseudo_weight: 0.01,
            head_weight: 0.5,
            asa_lr: 0.005,
            asa: true,
            mode: RefineMode::Staged,
            joint: JointConfig::default(),
            all_timesteps: false,
            densify_until: 0,
        }
    }
}

/// How `refine` gets its pseudo views.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefineMode {
    /// The images `synthesize` cached.
    Staged,
    /// Rendered live through the generator (and refiner) at every iteration, one backward for everything.
    Joint,
}

/// The joint mode's own learning rates (Adam, constant; 0 freezes that part) and the anchor's weight.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JointConfig {
    /// Learning rate of the latent w.
    pub w_lr: f64,
    /// Learning rate of every generator weight.
    pub generator_lr: f64,
    /// Learning rate of every refiner weight.
    pub refiner_lr: f64,
    /// Weight of the anchor: the generator's L1 against the inversion's real views while w or its weights train.
    pub anchor_weight: f64,
}

impl Default for JointConfig {
    fn default() -> Self {
        Self { w_lr: 1e-3, generator_lr: 1e-5, refiner_lr: 1e-5, anchor_weight: 1.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pseudo_view_render_is_supersampled_to_at_least_256_pixels_unless_the_config_says() {
        let auto = AvatarBackConfig::default();
        let widths = [16, 64, 100, 128, 256, 512];
        assert_eq!(widths.map(|w| auto.supersample_for(w)), [8, 4, 3, 2, 1, 1]);
        let fixed = AvatarBackConfig { supersample: Some(2), ..AvatarBackConfig::default() };
        assert_eq!(widths.map(|w| fixed.supersample_for(w)), [2; 6]);
    }

    #[test]
    fn back_angles_cover_90_to_270() {
        let a = SynthesizeConfig::default().angles();
        assert_eq!(a.len(), 9);
        assert_eq!((a[0].0, a[8].0), (90.0, 270.0));
    }
}
