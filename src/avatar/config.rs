//! The `fit` configuration: what runs (stages), on what subject, with which training recipe.
//!
//! One TOML file drives a run; `configs/gaussian_avatars.toml` is GaussianAvatars' published recipe and
//! `configs/demo.toml` the small CPU default that is embedded in the binary. Every field is documented here and in
//! the TOML files; unknown fields are rejected so a typo cannot silently fall back to a default. The config that
//! ran is written to `runs/<name>/config.toml`.

use serde::{Deserialize, Serialize};

use super::optim::AdamConfig;
use crate::data::capture::CaptureConfig;

/// The embedded default configuration (`configs/demo.toml`).
pub const DEMO_TOML: &str = include_str!("../../configs/demo.toml");

/// A whole `fit` run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitConfig {
    /// Run name: outputs go to `<out>/<name>/`.
    pub name: String,
    /// Seed of every random choice (initial colours, camera order, split samples).
    pub seed: u64,
    /// Stages, run in this order; each is resumable and writes under the run folder. Known: `reconstruct`, `ssg`,
    /// `synthesize`, `refine`.
    pub stages: Vec<String>,
    /// The procedural subject made when no `--data` is given (see `data::capture::CaptureConfig`).
    pub capture: CaptureConfig,
    /// The GaussianAvatars training recipe.
    pub train: TrainConfig,
    /// Renderer settings used for training and evaluation.
    pub render: RenderSection,
    /// Checkpointing.
    pub checkpoint: CheckpointConfig,
    /// Evaluation, turntable and curves.
    pub eval: EvalConfig,
    /// Extra supervision added to the training loss (see [`super::terms`]).
    #[serde(default)]
    pub extra_losses: Vec<LossTermSpec>,
    /// The AvatarBack stages' settings (`ssg`, `synthesize`, `refine`).
    #[serde(default)]
    pub avatarback: crate::pipeline::avatarback::AvatarBackConfig,
    /// Which avatar is trained: GaussianAvatars (default) or SurFhead.
    #[serde(default)]
    pub avatar: super::kind::AvatarSection,
}

/// The training recipe (docs/avatar.md §4). Iterations count from 1, as in GaussianAvatars.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Number of iterations (GA: 600 000).
    pub iterations: u64,
    /// Maximum SH degree (GA: 3).
    pub sh_degree: u32,
    /// The active SH degree grows by one every this many iterations (GA: 1000).
    pub sh_increase_interval: u64,
    /// Initial learning rate of the local means, times the scene extent E (GA: 0.005).
    pub position_lr_init: f64,
    /// Final learning rate of the local means, times E (GA: 0.00005).
    pub position_lr_final: f64,
    /// Iterations over which the mean learning rate decays log-linearly (GA: 600 000).
    pub position_lr_max_steps: u64,
    /// Learning rate of the SH DC coefficients (GA: 0.0025); higher bases use it divided by 20.
    pub feature_lr: f64,
    /// Learning rate of the logit opacities (GA: 0.05).
    pub opacity_lr: f64,
    /// Learning rate of the local log scales (GA: 0.017).
    pub scaling_lr: f64,
    /// Learning rate of the local rotations (GA: 0.001).
    pub rotation_lr: f64,
    /// Fine-tune the per-timestep head parameters (pose, jaw, eyes, translation, expression) through the render.
    pub finetune_head: bool,
    /// Learning rate of the global rotation, neck, jaw and eye poses (GA: 1e-5).
    pub head_pose_lr: f64,
    /// Learning rate of the translation (GA: 1e-6).
    pub head_translation_lr: f64,
    /// Learning rate of the expression coefficients (GA: 1e-3).
    pub head_expr_lr: f64,
    /// Weight of D-SSIM in the photometric loss (1 − λ)·L1 + λ·(1 − SSIM) (GA: 0.2).
    pub lambda_dssim: f64,
    /// Weight of the local-position regulariser mean(relu(‖μ_local‖ − threshold_xyz)) (GA: 0.01).
    pub lambda_xyz: f64,
    /// Threshold of the position regulariser, in face-normalised units (GA: 1.0).
    pub threshold_xyz: f64,
    /// Weight of the scale regulariser mean(‖relu(exp(s_local) − threshold_scale)‖) (GA: 1.0).
    pub lambda_scale: f64,
    /// Threshold of the scale regulariser, face-normalised (GA: 0.6).
    pub threshold_scale: f64,
    /// Densification runs for iterations strictly above this (GA: 10 000).
    pub densify_from_iter: u64,
    /// Statistics, densification and opacity resets stop at this iteration (GA: 600 000).
    pub densify_until_iter: u64,
    /// Densify and prune every this many iterations (GA: 2000).
    pub densification_interval: u64,
    /// Average view-space gradient norm (NDC) that triggers densification (GA: 0.0002).
    pub densify_grad_threshold: f32,
    /// Clone/split boundary on the max world scale, as a fraction of E (GA: 0.01).
    pub percent_dense: f32,
    /// Prune Gaussians with opacity below this (GA: 0.005).
    pub min_opacity: f32,
    /// Opacity reset every this many iterations (GA: 60 000); also enables screen-size pruning after it.
    pub opacity_reset_interval: u64,
    /// Screen radius in pixels above which Gaussians are pruned once past the first opacity reset (GA: 20).
    pub max_screen_size: f32,
    /// Prune Gaussians whose max world scale exceeds this fraction of E (with screen-size pruning; GA: 0.1).
    pub big_extent_factor: f32,
    /// Render over white (GA's `--white_background`); also resets opacity once at `densify_from_iter`.
    pub white_background: bool,
    /// Adam hyper-parameters.
    pub adam: AdamConfig,
    /// Record loss and PSNR of the training view every this many iterations for the curve.
    pub log_interval: u64,
    /// SurFhead avatars only: the geometry losses and the blend-weight learning rate.
    #[serde(default)]
    pub surfel: SurfelTrainConfig,
    /// Extra Gaussians seeded on the training masks' visual hull where the head model has no surface (shoulders
    /// of a bust, hair far from the scalp); `points = 0`, the default, is GaussianAvatars' initialisation alone.
    #[serde(default)]
    pub hull: super::hull::HullConfig,
}

/// The SurFhead additions to the recipe (docs/avatar.md §10; defaults are SurFhead's published recipe).
/// Iteration thresholds count like `iterations`: a loss is on for iterations strictly above its `from_iter`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfelTrainConfig {
    /// Weight of the normal-consistency loss mean(1 − ⟨n_rendered, n_depth⟩) (SurFhead 0.05).
    pub lambda_normal: f64,
    /// The normal loss is on after this iteration (SurFhead 70 000 of 300 000).
    pub normal_from_iter: u64,
    /// Weight of the depth-distortion loss mean(distortion) (SurFhead 100 with the mapped-depth form).
    pub lambda_dist: f64,
    /// The distortion loss is on after this iteration (SurFhead 30 000).
    pub dist_from_iter: u64,
    /// Surface depth for the normal loss: (1 − r)·expected + r·median (SurFhead 1: the median depth).
    pub depth_ratio: f32,
    /// Distortion sum: `mapped_depth` (SurFhead's) or `gsplat`.
    pub distortion: crate::splat::surfel::DistortionForm,
    /// Learning rate of the blend-weight logits (SurFhead 0.001).
    pub blend_weight_lr: f64,
}

impl Default for SurfelTrainConfig {
    fn default() -> Self {
        Self {
            lambda_normal: 0.05,
            normal_from_iter: 70_000,
            lambda_dist: 100.0,
            dist_from_iter: 30_000,
            depth_ratio: 1.0,
            distortion: crate::splat::surfel::DistortionForm::MappedDepth,
            blend_weight_lr: 0.001,
        }
    }
}

/// Renderer options that a run may change (the rest are GaussianAvatars parity).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderSection {
    /// Near plane in camera depth (GA's rasterizer: 0.2; our default 0.01 suits close cameras).
    pub near: f32,
    /// Far plane.
    pub far: f32,
}

/// Checkpoint cadence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointConfig {
    /// Write a checkpoint every this many iterations (and at the end of each stage).
    pub interval: u64,
    /// Keep the newest this many checkpoints per stage.
    pub keep: usize,
}

/// Evaluation and figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Evaluate the validation camera for the curve every this many iterations (0 = only at the end).
    pub interval: u64,
    /// Turntable frames, evenly spaced in azimuth (12 = every 30°).
    pub turntable_frames: u32,
    /// Turntable image size in pixels (square).
    pub turntable_resolution: u32,
    /// Turntable camera distance from the head centre, in metres.
    pub turntable_distance: f32,
    /// Turntable focal length in pixels.
    pub turntable_focal: f32,
}

/// One extra loss term: a registered kind, its weight and kind-specific options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossTermSpec {
    /// Registered kind (see `avatar::terms::build_term`).
    pub kind: String,
    /// Weight of the term in the total loss.
    pub weight: f64,
    /// Kind-specific options.
    #[serde(default)]
    pub options: toml::Table,
}

impl FitConfig {
    /// The embedded demo configuration.
    pub fn demo() -> Self {
        Self::from_toml(DEMO_TOML).expect("configs/demo.toml is valid")
    }

    /// Parses and validates a TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let cfg: FitConfig =
            toml::from_str(text).map_err(|e| ConfigError::Syntax(crate::error::toml_error_line(text, &e)))?;
        reject_unknown_capture_keys(text)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The config as TOML (what `runs/<name>/config.toml` holds).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a FitConfig always serialises")
    }

    /// Checks values that would make training meaningless or crash.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let t = &self.train;
        let positive = [
            ("train.iterations", t.iterations as f64),
            ("train.sh_increase_interval", t.sh_increase_interval as f64),
            ("train.densification_interval", t.densification_interval as f64),
            ("train.opacity_reset_interval", t.opacity_reset_interval as f64),
            ("train.position_lr_max_steps", t.position_lr_max_steps as f64),
            ("train.log_interval", t.log_interval as f64),
            ("checkpoint.interval", self.checkpoint.interval as f64),
        ];
        for (name, v) in positive {
            if v.is_nan() || v <= 0.0 {
                return Err(ConfigError::NotPositive(name));
            }
        }
        if t.sh_degree > 3 {
            return Err(ConfigError::OutOfRange { field: "train.sh_degree", range: "at most 3" });
        }
        if !(0.0..=1.0).contains(&t.lambda_dssim) {
            return Err(ConfigError::OutOfRange { field: "train.lambda_dssim", range: "in [0, 1]" });
        }
        if self.avatarback.supersample.is_some_and(|k| !(1..=8).contains(&k)) {
            return Err(ConfigError::OutOfRange { field: "avatarback.supersample", range: "1 to 8" });
        }
        if !(1..=8).contains(&self.avatarback.ssg.hybrid_supersample) {
            return Err(ConfigError::OutOfRange { field: "avatarback.ssg.hybrid_supersample", range: "1 to 8" });
        }
        if self.stages.is_empty() {
            return Err(ConfigError::NoStages);
        }
        if self.name.is_empty() || self.name.contains(['/', '\\']) || self.name.starts_with('.') {
            return Err(ConfigError::BadName(self.name.clone()));
        }
        Ok(())
    }
}

/// `CaptureConfig` accepts unknown keys; a typo in `[capture]` must not silently fall back to a default.
fn reject_unknown_capture_keys(text: &str) -> Result<(), ConfigError> {
    let table: toml::Table =
        toml::from_str(text).map_err(|e| ConfigError::Syntax(crate::error::toml_error_line(text, &e)))?;
    let Some(capture) = table.get("capture").and_then(|v| v.as_table()) else { return Ok(()) };
    let known = toml::Table::try_from(CaptureConfig::default()).expect("the default capture config serialises");
    // Optional fields are absent from the serialised default.
    let optional = ["hairstyle", "population_seed"];
    match capture.keys().find(|k| !known.contains_key(k.as_str()) && !optional.contains(&k.as_str())) {
        Some(k) => Err(ConfigError::UnknownCaptureField(k.clone())),
        None => Ok(()),
    }
}

/// Why a config is rejected (one line each; the caller names the file).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// Malformed TOML, a wrong type or an unknown field, with its line and column.
    #[error("{0}")]
    Syntax(String),
    /// A `[capture]` key that `CaptureConfig` does not have.
    #[error("unknown field `{0}` in [capture]")]
    UnknownCaptureField(String),
    /// A count or interval that must be positive.
    #[error("{0} must be positive")]
    NotPositive(&'static str),
    /// A value outside its allowed range.
    #[error("{field} must be {range}")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// The allowed range, in words.
        range: &'static str,
    },
    /// `stages` is empty.
    #[error("stages must name at least one stage")]
    NoStages,
    /// The run name cannot be a folder name.
    #[error("name {0:?} is not a plain folder name")]
    BadName(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_configs_parse_and_round_trip() {
        let demo = FitConfig::demo();
        assert_eq!(FitConfig::from_toml(&demo.to_toml()).unwrap(), demo);
        let ga = FitConfig::from_toml(include_str!("../../configs/gaussian_avatars.toml")).unwrap();
        assert_eq!(ga.train.iterations, 600_000);
        assert_eq!(ga.train.densification_interval, 2000);
        assert_eq!(ga.stages, vec!["reconstruct".to_string()]);
        assert_eq!(ga.avatar.kind(), crate::avatar::AvatarKind::GaussianAvatars);
        let sf = FitConfig::from_toml(include_str!("../../configs/surfhead.toml")).unwrap();
        assert_eq!(sf.avatar.kind(), crate::avatar::AvatarKind::Surfhead { jacobian_blend: true });
        assert_eq!(
            (sf.train.iterations, sf.train.densification_interval, sf.train.opacity_reset_interval),
            (300_000, 1000, 30_000)
        );
        assert_eq!(sf.train.surfel, SurfelTrainConfig::default());
        let demo = FitConfig::from_toml(include_str!("../../configs/surfhead_demo.toml")).unwrap();
        assert!(demo.avatar.kind().is_surfhead());
        assert_eq!((demo.train.surfel.dist_from_iter, demo.train.surfel.normal_from_iter), (120, 280));
        // The SurFhead demo is the GaussianAvatars demo with only the avatar changed: same capture, stages and
        // AvatarBack settings, the same visual-hull seeding and the same (constant) mean learning rate.
        let ga_demo = FitConfig::demo();
        assert_eq!(
            (demo.stages.clone(), demo.capture.clone(), demo.avatarback.clone()),
            (ga_demo.stages.clone(), ga_demo.capture.clone(), ga_demo.avatarback.clone())
        );
        assert_eq!(demo.train.hull, ga_demo.train.hull);
        assert_eq!(
            (demo.train.position_lr_init, demo.train.position_lr_final, demo.train.position_lr_max_steps),
            (ga_demo.train.position_lr_init, ga_demo.train.position_lr_final, ga_demo.train.position_lr_max_steps)
        );
    }

    #[test]
    fn typos_are_rejected() {
        let typo = DEMO_TOML.replace("lambda_dssim", "lambda_dsim");
        assert!(FitConfig::from_toml(&typo).unwrap_err().to_string().contains("lambda_dsim"));
        let typo = DEMO_TOML.replace("back_views", "back_view");
        assert!(FitConfig::from_toml(&typo).unwrap_err().to_string().contains("back_view"));
    }
}
