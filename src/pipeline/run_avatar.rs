//! Opening a finished run for the commands that come after `fit` (`animate`, `export`): its config, the dataset
//! and head model it recorded, and one of its avatars — the final one or the GaussianAvatars baseline — bound to
//! that head model.
//!
//! An AvatarBack run (stages after `reconstruct`) keeps its baseline in `baseline/avatar.safetensors` and the
//! completed avatar in `avatar.safetensors`; in a reconstruct-only run the run's own avatar is the baseline. Every
//! problem (not a run folder, an unfinished run, a run without a baseline) is an input error naming the file.

use std::path::{Path, PathBuf};

use burn::prelude::*;

use super::outputs::final_render_options;
use super::run::recorded_inputs;
use crate::avatar::config::FitConfig;
use crate::avatar::import::read_avatar;
use crate::avatar::train::background_color;
use crate::avatar::Avatar;
use crate::error::input_error;
use crate::head::HeadModel;
use crate::splat::RenderOptions;

/// Which of a run's avatars to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// The GaussianAvatars baseline (`baseline/avatar.safetensors`; the run's avatar in a reconstruct-only run).
    Baseline,
    /// The run's final avatar (`avatar.safetensors`): the AvatarBack-completed one when the run has those stages.
    Final,
}

impl std::fmt::Display for Variant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Variant::Baseline => "baseline",
            Variant::Final => "final",
        })
    }
}

/// A run folder opened for reading.
#[derive(Debug, Clone)]
pub struct OpenRun {
    /// The run folder.
    pub dir: PathBuf,
    /// The run's `config.toml`.
    pub config: FitConfig,
    /// The dataset folder the run trained on.
    pub data_dir: PathBuf,
    /// The head model file (`None`: the built-in procedural head).
    pub head_model: Option<PathBuf>,
}

impl OpenRun {
    /// Opens `dir`, reading `run.json` and `config.toml`.
    pub fn open(dir: &Path) -> anyhow::Result<Self> {
        if !dir.is_dir() {
            return Err(input_error(dir, "no such run folder"));
        }
        let cfg_path = dir.join("config.toml");
        let text = std::fs::read_to_string(&cfg_path)
            .map_err(|e| input_error(&cfg_path, format!("not a run folder (cannot read: {e})")))?;
        let config = FitConfig::from_toml(&text).map_err(|e| input_error(&cfg_path, e.to_string()))?;
        let (data_dir, head_model) = recorded_inputs(dir)?;
        Ok(Self { dir: dir.to_path_buf(), config, data_dir, head_model })
    }

    /// The head model the run was trained with, on `device`.
    pub fn head(&self, device: &Device) -> anyhow::Result<HeadModel> {
        match &self.head_model {
            Some(p) => HeadModel::load_flame(p, device),
            None => Ok(HeadModel::procedural(device)),
        }
    }

    /// Whether the run has stages after `reconstruct` (and so a separate baseline).
    pub fn is_avatarback(&self) -> bool {
        self.config.stages.iter().any(|s| s != "reconstruct")
    }

    /// Whether the run has a baseline distinct from its final avatar on disk.
    pub fn has_separate_baseline(&self) -> bool {
        self.baseline_file().is_file()
    }

    fn baseline_file(&self) -> PathBuf {
        self.dir.join("baseline").join("avatar.safetensors")
    }

    /// The file of the avatar `variant`, checked to exist.
    pub fn avatar_path(&self, variant: Variant) -> anyhow::Result<PathBuf> {
        let final_file = self.dir.join("avatar.safetensors");
        let path = match variant {
            Variant::Final => final_file,
            Variant::Baseline if self.has_separate_baseline() => self.baseline_file(),
            Variant::Baseline if !self.is_avatarback() => final_file,
            Variant::Baseline => {
                return Err(input_error(
                    self.baseline_file(),
                    "the run has no baseline avatar yet (finish it with `avatarback fit --resume`)",
                ))
            }
        };
        if !path.is_file() {
            return Err(input_error(
                &path,
                "the run has no avatar yet (unfinished? continue it with `avatarback fit --resume`)",
            ));
        }
        Ok(path)
    }

    /// Loads the avatar `variant` onto `head` (the run's head model, on the device to use).
    pub fn load_avatar(&self, variant: Variant, head: HeadModel) -> anyhow::Result<Avatar> {
        read_avatar(&self.avatar_path(variant)?, head)
    }

    /// The renderer options the run's final outputs use (near/far planes, the SH degree training ended with).
    pub fn render_options(&self) -> RenderOptions {
        final_render_options(&self.config)
    }

    /// The background colour the run trained on.
    pub fn background(&self) -> [f32; 3] {
        background_color(self.config.train.white_background)
    }
}
