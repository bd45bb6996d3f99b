//! The loop every training stage shares: restore the newest intact checkpoint (reporting the ones skipped), train
//! to the end with periodic validation points and checkpoints and a progress bar, and mark the stage done with a
//! summary that records where this session started. A preemption request ([`crate::preempt`]) writes a checkpoint
//! at the iteration it is seen and interrupts the stage. A stage that is already done only reloads its final state.
//!
//! Stages differ in how they build their [`Trainer`] (views, terms, recipe); the resume and bookkeeping logic is
//! here once, so every stage resumes exactly the same way.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::resources::TrainingHistory;
use super::stage::{is_done, mark_done, stage_dir, StageContext, StageOutcome};
use crate::avatar::checkpoint::{load_latest, write_checkpoint};
use crate::avatar::config::CheckpointConfig;
use crate::avatar::evaluate::evaluate_views;
use crate::avatar::plot::training_curve;
use crate::avatar::train::{Trainer, View};
use crate::files::{write_json, write_png};

/// How one training stage runs.
pub struct TrainingSpec<'a> {
    /// The stage name (its folder under the run).
    pub stage: &'a str,
    /// Views for the validation points of the curve (may be empty).
    pub eval_views: &'a [View],
    /// Validation every this many iterations (0: never during training).
    pub eval_interval: u64,
    /// Checkpoint cadence.
    pub checkpoint: CheckpointConfig,
}

/// What a training stage ends with.
pub struct Trained {
    /// Completed or interrupted.
    pub outcome: StageOutcome,
    /// The trainer at its last iteration (restored from disk when the stage was already done).
    pub trainer: Trainer,
    /// The checkpoint iteration this session started from (`None`: from scratch).
    pub resumed_from: Option<u64>,
}

impl Trained {
    /// The stage's training history, for the figures.
    pub fn history(&self) -> TrainingHistory {
        TrainingHistory {
            curve: self.trainer.curve().to_vec(),
            evals: self.trainer.evals().to_vec(),
            iterations: self.trainer.iterations(),
        }
    }
}

/// Restores `trainer` from the stage's newest intact checkpoint, trains it to the end, writes the stage's curve
/// and `done.json`. `extra` fields are added to the summary.
pub fn run_training_stage(
    ctx: &mut StageContext,
    spec: &TrainingSpec,
    mut trainer: Trainer,
    extra: serde_json::Value,
) -> anyhow::Result<Trained> {
    let ckpt_dir = checkpoint_dir(ctx.run_dir, spec.stage);
    let resumed_from = restore_newest(ctx, &ckpt_dir, &mut trainer)?;
    if trainer.finished() && is_done(ctx.run_dir, spec.stage) {
        return Ok(Trained { outcome: StageOutcome::Completed, trainer, resumed_from });
    }
    if ctx.progress && resumed_from.is_some() {
        eprintln!("{}: resuming at iteration {}", spec.stage, trainer.step_count());
    }
    let bar = crate::progress::bar(ctx.progress, spec.stage, trainer.iterations(), trainer.step_count());
    let (start, first_step) = (Instant::now(), trainer.step_count());
    while !trainer.finished() {
        let report = trainer.step();
        let it = report.step;
        if spec.eval_interval > 0 && it.is_multiple_of(spec.eval_interval) {
            record_validation(&mut trainer, spec.eval_views, it);
        }
        if let (Some(loss), Some(psnr)) = (report.loss, report.psnr) {
            let shown = trainer.ema_loss().unwrap_or(loss);
            bar.set_message(format!("loss {shown:.4}  psnr {psnr:5.2} dB  {} gaussians", trainer.avatar.len()));
        }
        bar.set_position(it);
        // A preemption warning (SIGUSR1) checkpoints this iteration whatever the cadence, then stops.
        let preempted = crate::preempt::requested();
        if it.is_multiple_of(spec.checkpoint.interval) || trainer.finished() || preempted {
            write_checkpoint(&ckpt_dir, &trainer.to_checkpoint(), spec.checkpoint.keep)?;
            let stop = preempted || ctx.stop_at.is_some_and(|s| it >= s);
            if stop && !trainer.finished() {
                bar.abandon();
                return Ok(Trained { outcome: StageOutcome::Interrupted, trainer, resumed_from });
            }
        }
    }
    bar.finish_and_clear();
    let session = SessionStats { steps: trainer.step_count() - first_step, seconds: start.elapsed().as_secs_f64() };
    finish_stage(ctx, spec.stage, &trainer, resumed_from, session, extra)?;
    Ok(Trained { outcome: StageOutcome::Completed, trainer, resumed_from })
}

/// `<run>/<stage>/checkpoints`.
pub fn checkpoint_dir(run_dir: &Path, stage: &str) -> PathBuf {
    stage_dir(run_dir, stage).join("checkpoints")
}

/// Loads the newest intact checkpoint into `trainer`; returns its iteration.
fn restore_newest(ctx: &mut StageContext, dir: &Path, trainer: &mut Trainer) -> anyhow::Result<Option<u64>> {
    let loaded = load_latest(dir);
    for s in &loaded.skipped {
        ctx.warn(format!("skipping checkpoint {}: {}", s.path.display(), s.reason));
    }
    let Some(ckpt) = &loaded.checkpoint else { return Ok(None) };
    trainer.restore(ckpt).map_err(|e| {
        crate::error::input_error(dir, format!("checkpoint of step {} does not fit this run: {e}", ckpt.step))
    })?;
    Ok(Some(ckpt.step))
}

/// Scores the validation views for the curve.
fn record_validation(trainer: &mut Trainer, views: &[View], it: u64) {
    if views.is_empty() {
        return;
    }
    let opts = trainer.render_options();
    if let Some(s) = evaluate_views(&trainer.avatar, views, &trainer.background(), &opts) {
        crate::failpoint::reached_with(|| format!("eval@{it}"));
        trainer.record_eval(s.psnr);
    }
}

/// Iterations and seconds of the current process.
struct SessionStats {
    steps: u64,
    seconds: f64,
}

/// The stage's curve (PNG and JSON) and `done.json`.
fn finish_stage(
    ctx: &StageContext,
    stage: &str,
    trainer: &Trainer,
    resumed_from: Option<u64>,
    session: SessionStats,
    extra: serde_json::Value,
) -> anyhow::Result<()> {
    let dir = stage_dir(ctx.run_dir, stage);
    write_png(
        &dir.join("training_curve.png"),
        &training_curve(trainer.curve(), trainer.evals(), trainer.iterations()),
    )?;
    write_json(&dir.join("curve.json"), &serde_json::json!({ "train": trainer.curve(), "val": trainer.evals() }))?;
    let rate = session.steps as f64 / session.seconds.max(1e-9);
    let mut summary = serde_json::json!({
        "stage": stage,
        "iterations": trainer.iterations(),
        "gaussians": trainer.avatar.len(),
        "extent": trainer.extent(),
        "resumed_from_step": resumed_from,
        "iterations_last_session": session.steps,
        "seconds_last_session": session.seconds,
        "iterations_per_second_last_session": rate,
    });
    if let (Some(map), serde_json::Value::Object(more)) = (summary.as_object_mut(), extra) {
        map.extend(more);
    }
    mark_done(ctx.run_dir, stage, &summary)?;
    if ctx.progress {
        eprintln!(
            "{stage}: {} iterations in {:.0} s ({rate:.1} it/s), {} gaussians",
            session.steps,
            session.seconds,
            trainer.avatar.len()
        );
    }
    Ok(())
}
