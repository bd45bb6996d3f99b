//! The settings of a capture ([`CaptureConfig`], checked before anything is rendered) and what it produced
//! ([`CaptureSummary`]).

use std::path::PathBuf;

use crate::data::appearance::Hairstyle;
use crate::error::input_error;

/// Settings of a procedural capture.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CaptureConfig {
    /// Seed of the appearance, identity and animation.
    pub seed: u64,
    /// Image size as a fraction of 802×550.
    pub scale: f32,
    /// Number of timesteps (training + held-out).
    pub timesteps: usize,
    /// How many of the last timesteps are held out for self-reenactment (the test split).
    pub test_timesteps: usize,
    /// Hairstyle; `None` draws one from the seed.
    pub hairstyle: Option<Hairstyle>,
    /// Capture the population subject of this seed (its appearance and identity; `data::population`) instead of
    /// the subject `seed` draws; `seed` still draws the animation. Held-out seeds are allowed (evaluation data).
    pub population_seed: Option<u64>,
    /// Number of back views (azimuths 90°–270°).
    pub back_views: usize,
    /// Samples per pixel along each axis; 0 picks 3 below scale 0.5 and 2 otherwise.
    pub supersample: u32,
    /// Show a progress bar.
    pub progress: bool,
    /// Add shoulders and an upper chest below the neck (`data::torso`), as real captures have.
    pub torso: bool,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            scale: 1.0,
            timesteps: 8,
            test_timesteps: 2,
            hairstyle: None,
            population_seed: None,
            back_views: 8,
            supersample: 0,
            progress: false,
            torso: false,
        }
    }
}

impl CaptureConfig {
    /// A small, fast capture for demos and tests (scale 0.25, 4 timesteps, 4 back views).
    pub fn small(seed: u64) -> Self {
        Self { seed, scale: 0.25, timesteps: 4, test_timesteps: 1, back_views: 4, ..Self::default() }
    }

    pub(super) fn validate(&self) -> anyhow::Result<()> {
        if !(self.scale.is_finite() && self.scale > 0.0 && self.scale <= 4.0) {
            return Err(input_error("--scale", format!("must be in (0, 4], got {}", self.scale)));
        }
        if self.timesteps < 2 || self.timesteps > 10_000 {
            return Err(input_error("--timesteps", format!("must be between 2 and 10000, got {}", self.timesteps)));
        }
        if self.test_timesteps == 0 || self.test_timesteps >= self.timesteps {
            return Err(input_error(
                "--test-timesteps",
                format!("must be at least 1 and below --timesteps ({}), got {}", self.timesteps, self.test_timesteps),
            ));
        }
        Ok(())
    }

    pub(super) fn samples(&self) -> u32 {
        match self.supersample {
            0 if self.scale < 0.5 => 3,
            0 => 2,
            s => s.min(8),
        }
    }
}

/// What a capture produced.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CaptureSummary {
    /// The directory the capture was written to.
    pub out_dir: PathBuf,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Number of timesteps (training + held-out).
    pub timesteps: usize,
    /// Frames in `transforms_train.json`: front cameras except the validation camera, training timesteps.
    pub train_frames: usize,
    /// Frames in `transforms_val.json`: the validation camera on the training timesteps.
    pub val_frames: usize,
    /// Frames in `transforms_test.json`: every front camera on the held-out timesteps.
    pub test_frames: usize,
    /// Frames in `transforms_back.json`: the back views on every timestep.
    pub back_frames: usize,
    /// The hairstyle (procedural subjects).
    pub hairstyle: Option<Hairstyle>,
    /// Triangles rendered per view (head, eyes and hair shell).
    pub triangles: usize,
    /// Wall-clock time of the whole capture, in seconds.
    pub seconds: f64,
    /// Things the user should know (e.g. a scan with UVs but no colour map).
    pub warnings: Vec<String>,
}
