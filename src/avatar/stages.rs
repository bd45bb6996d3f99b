//! Named, resumable stages of `avatarback fit`, declared in the config (`stages = ["reconstruct", …]`).
//!
//! A stage gets the run folder, the config, the subject and the avatar the previous stage produced, writes its
//! own outputs and checkpoints under `<run>/<stage>/`, and marks itself complete with `<run>/<stage>/done.json`.
//! A resumed run skips completed stages (reloading their final avatar from their last checkpoint) and resumes
//! the interrupted one from its newest intact checkpoint. Today's only stage is [`super::reconstruct`]; the
//! AvatarBack stages (generator inversion, pseudo back views, pseudo-view refinement) register here by name.

use std::path::{Path, PathBuf};

use super::config::FitConfig;
use super::model::Avatar;
use super::subject::Subject;
use super::train::{CurvePoint, EvalPoint};

/// What a stage works with.
pub struct StageContext<'a> {
    /// The run folder (`runs/<name>`).
    pub run_dir: &'a Path,
    /// The run's configuration.
    pub config: &'a FitConfig,
    /// The subject being fitted.
    pub subject: &'a Subject,
    /// The avatar the previous stage produced (`None` before the first stage); a stage replaces it with its own.
    pub avatar: Option<Avatar>,
    /// Training history of the last training stage, for the curve figure: (curve, validation points, iterations).
    pub history: Option<(Vec<CurvePoint>, Vec<EvalPoint>, u64)>,
    /// Show a progress bar.
    pub progress: bool,
    /// Testing hook: stop (as if killed) right after the checkpoint of this iteration.
    pub stop_at: Option<u64>,
    /// Warnings collected for the summary (skipped checkpoints, …).
    pub warnings: Vec<String>,
}

/// How a stage ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageOutcome {
    /// Finished; `done.json` written.
    Completed,
    /// Stopped early by `stop_at`; resumable.
    Interrupted,
}

/// One stage of the fit pipeline.
pub trait Stage {
    /// The name used in `stages = [...]` and as the stage folder.
    fn name(&self) -> &'static str;
    /// Runs or resumes the stage.
    fn run(&mut self, ctx: &mut StageContext) -> anyhow::Result<StageOutcome>;
}

/// Stage names this build knows.
pub const KNOWN_STAGES: [&str; 1] = ["reconstruct"];

/// The stage registered under `name`.
pub fn build_stage(name: &str) -> Result<Box<dyn Stage>, String> {
    match name {
        "reconstruct" => Ok(Box::new(super::reconstruct::Reconstruct)),
        other => Err(format!("unknown stage {other:?} (known: {})", KNOWN_STAGES.join(", "))),
    }
}

/// Checks every stage name of a config before anything runs.
pub fn validate_stages(cfg: &FitConfig) -> Result<(), String> {
    cfg.stages.iter().try_for_each(|s| build_stage(s).map(|_| ()))
}

/// `<run>/<stage>`.
pub fn stage_dir(run_dir: &Path, stage: &str) -> PathBuf {
    run_dir.join(stage)
}

/// Whether `<run>/<stage>/done.json` exists.
pub fn is_done(run_dir: &Path, stage: &str) -> bool {
    stage_dir(run_dir, stage).join("done.json").is_file()
}

/// Writes `<run>/<stage>/done.json` with a summary value.
pub fn mark_done(run_dir: &Path, stage: &str, summary: &serde_json::Value) -> anyhow::Result<()> {
    super::export::write_json(&stage_dir(run_dir, stage).join("done.json"), summary)
}
