//! The stage contract of `avatarback fit`: what a stage receives, how it reports, where its files go, and the
//! registry that turns the names of `stages = [...]` into stages.
//!
//! A stage gets the run folder, the config, the subject and the [`Resources`] the earlier stages built, writes its
//! own outputs and checkpoints under `<run>/<stage>/`, and marks itself complete with `<run>/<stage>/done.json`.
//! A resumed run runs every stage again: a completed one only reloads its artifacts from disk (so a later stage
//! sees exactly what an uninterrupted run would have handed it), the interrupted one continues from its newest
//! intact checkpoint. New stages register in [`build_stage`].

use std::path::{Path, PathBuf};

use super::resources::Resources;
use crate::avatar::config::FitConfig;
use crate::avatar::subject::Subject;

/// What a stage works with.
pub struct StageContext<'a> {
    /// The run folder (`runs/<name>`).
    pub run_dir: &'a Path,
    /// The run's configuration.
    pub config: &'a FitConfig,
    /// The subject being fitted.
    pub subject: &'a Subject,
    /// What earlier stages built (the avatar, its training history, later: generator, pseudo views, alignment).
    pub resources: Resources,
    /// Show a progress bar.
    pub progress: bool,
    /// Testing hook: stop (as if killed) right after the checkpoint of this iteration.
    pub stop_at: Option<u64>,
    /// Warnings collected for the summary (skipped checkpoints, …).
    pub warnings: Vec<String>,
}

impl StageContext<'_> {
    /// Records a warning for the summary and prints it.
    pub fn warn(&mut self, msg: String) {
        eprintln!("warning: {msg}");
        self.warnings.push(msg);
    }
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
    fn name(&self) -> &str;
    /// Runs the stage, or reloads its artifacts when it is already complete.
    fn run(&mut self, ctx: &mut StageContext) -> anyhow::Result<StageOutcome>;
}

/// A config that names a stage this build does not have.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown stage {name:?} (known: {known})")]
pub struct UnknownStage {
    /// The name in the config.
    pub name: String,
    /// The registered names, comma-separated.
    pub known: String,
}

/// Stage names this build knows.
pub const KNOWN_STAGES: [&str; 4] = [
    super::reconstruct::NAME,
    super::avatarback::ssg::NAME,
    super::avatarback::synthesize::NAME,
    super::avatarback::refine::NAME,
];

/// The stage registered under `name`: a known name, or an AvatarBack stage of a later round of the closed loop
/// (`ssg-2`, `synthesize-2`, `refine-2`, …; see [`planned_stages`]).
pub fn build_stage(name: &str) -> Result<Box<dyn Stage>, UnknownStage> {
    use super::avatarback::{refine, ssg, synthesize};
    let unknown = || UnknownStage { name: name.to_string(), known: KNOWN_STAGES.join(", ") };
    let (base, round) = split_round(name).ok_or_else(unknown)?;
    match base {
        super::reconstruct::NAME if round == 1 => Ok(Box::new(super::reconstruct::Reconstruct)),
        ssg::NAME => Ok(Box::new(ssg::Ssg { round })),
        synthesize::NAME => Ok(Box::new(synthesize::Synthesize { round })),
        refine::NAME => Ok(Box::new(refine::Refine { round })),
        _ => Err(unknown()),
    }
}

/// `name` as (base name, round): `ssg` → (`ssg`, 1), `ssg-2` → (`ssg`, 2); `None` for a malformed round.
fn split_round(name: &str) -> Option<(&str, usize)> {
    match name.rsplit_once('-') {
        Some((base, k)) if !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit()) => {
            let round: usize = k.parse().ok()?;
            (round >= 2).then_some((base, round))
        }
        _ => Some((name, 1)),
    }
}

/// The name of an AvatarBack stage in round `round` of the loop: the base name in round 1, `<base>-<round>` after.
pub fn round_name(base: &str, round: usize) -> String {
    if round <= 1 {
        base.to_string()
    } else {
        format!("{base}-{round}")
    }
}

/// The stages a run executes: the config's `stages`, then, for rounds 2…K of the closed loop
/// (`avatarback.rounds`), its AvatarBack stages again under their round names — each round re-inverts the
/// generator on renders of the avatar the previous round refined.
pub fn planned_stages(cfg: &FitConfig) -> Vec<String> {
    use super::avatarback::{refine, ssg, synthesize};
    let looped: Vec<&String> =
        cfg.stages.iter().filter(|s| [ssg::NAME, synthesize::NAME, refine::NAME].contains(&s.as_str())).collect();
    let mut out = cfg.stages.clone();
    for round in 2..=cfg.avatarback.rounds {
        out.extend(looped.iter().map(|s| round_name(s, round)));
    }
    out
}

/// Checks every stage name of a config before anything runs.
pub fn validate_stages(cfg: &FitConfig) -> Result<(), UnknownStage> {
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
    crate::files::write_json(&stage_dir(run_dir, stage).join("done.json"), summary)
}
