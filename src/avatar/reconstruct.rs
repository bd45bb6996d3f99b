//! The `reconstruct` stage: GaussianAvatars training on the frontal views, with periodic checkpoints, validation
//! points for the curve, a progress bar, and exact resume from the newest intact checkpoint.

use indicatif::{ProgressBar, ProgressStyle};

use super::checkpoint::{load_latest, write_checkpoint};
use super::evaluate::evaluate_views;
use super::export::{write_json, write_png};
use super::model::Avatar;
use super::plot::training_curve;
use super::stages::{is_done, mark_done, stage_dir, Stage, StageContext, StageOutcome};
use super::terms::build_terms;
use super::train::Trainer;

/// The GaussianAvatars reconstruction stage.
pub struct Reconstruct;

/// Name of the stage.
pub const NAME: &str = "reconstruct";

impl Stage for Reconstruct {
    fn name(&self) -> &'static str {
        NAME
    }

    fn run(&mut self, ctx: &mut StageContext) -> anyhow::Result<StageOutcome> {
        let dir = stage_dir(ctx.run_dir, NAME);
        let ckpt_dir = dir.join("checkpoints");
        let mut trainer = new_trainer(ctx)?;
        let loaded = load_latest(&ckpt_dir);
        for s in &loaded.skipped {
            let msg = format!("skipping checkpoint {}: {}", s.path.display(), s.reason);
            eprintln!("warning: {msg}");
            ctx.warnings.push(msg);
        }
        if let Some(ckpt) = &loaded.checkpoint {
            trainer
                .restore(ckpt)
                .map_err(|e| anyhow::anyhow!("checkpoint of step {} does not fit this run: {e}", ckpt.step))?;
        }
        let cfg = ctx.config;
        let iterations = cfg.train.iterations;
        if !(trainer.finished() && is_done(ctx.run_dir, NAME)) {
            let bar = progress_bar(ctx.progress, iterations, trainer.step_count());
            let (session_start, first_step) = (std::time::Instant::now(), trainer.step_count());
            while !trainer.finished() {
                let report = trainer.step();
                let it = report.step;
                if cfg.eval.interval > 0 && it % cfg.eval.interval == 0 && !ctx.subject.val.is_empty() {
                    let opts = trainer.render_options();
                    if let Some(s) = evaluate_views(&trainer.avatar, &ctx.subject.val, &trainer.background(), &opts) {
                        trainer.record_eval(s.psnr);
                    }
                }
                if let (Some(loss), Some(psnr)) = (report.loss, report.psnr) {
                    bar.set_message(format!(
                        "loss {:.4}  psnr {psnr:5.2} dB  {} gaussians",
                        trainer.ema_loss().unwrap_or(loss),
                        trainer.avatar.len()
                    ));
                }
                bar.set_position(it);
                if it % cfg.checkpoint.interval == 0 || trainer.finished() {
                    write_checkpoint(&ckpt_dir, &trainer.to_checkpoint(), cfg.checkpoint.keep)?;
                    if ctx.stop_at.is_some_and(|s| it >= s) && !trainer.finished() {
                        bar.abandon();
                        return Ok(StageOutcome::Interrupted);
                    }
                }
            }
            bar.finish_and_clear();
            write_figures(ctx, &trainer)?;
            let seconds = session_start.elapsed().as_secs_f64();
            let session_steps = trainer.step_count() - first_step;
            let summary = serde_json::json!({
                "stage": NAME,
                "iterations": iterations,
                "gaussians": trainer.avatar.len(),
                "extent": trainer.extent(),
                "seconds_last_session": seconds,
                "iterations_per_second_last_session": session_steps as f64 / seconds.max(1e-9),
            });
            mark_done(ctx.run_dir, NAME, &summary)?;
            if ctx.progress {
                eprintln!(
                    "{NAME}: {session_steps} iterations in {seconds:.0} s ({:.1} it/s), {} gaussians",
                    session_steps as f64 / seconds.max(1e-9),
                    trainer.avatar.len()
                );
            }
        }
        ctx.history = Some((trainer.curve().to_vec(), trainer.evals().to_vec(), iterations));
        ctx.avatar = Some(trainer.avatar);
        Ok(StageOutcome::Completed)
    }
}

/// A trainer at iteration 0 for this run (same seed, same initialisation every time, so a checkpoint fits it).
pub fn new_trainer(ctx: &StageContext) -> anyhow::Result<Trainer> {
    let cfg = ctx.config;
    let subject = ctx.subject;
    let mut rng = Trainer::seeded_rng(cfg.seed);
    let avatar = match &ctx.avatar {
        Some(a) => a.clone(),
        None => Avatar::new(subject.head.clone(), &subject.flame, cfg.train.sh_degree, &mut rng).map_err(|e| {
            anyhow::anyhow!("cannot initialise the avatar: {e} (datasets tracked with FLAME need --head-model)")
        })?,
    };
    let terms = build_terms(&cfg.extra_losses).map_err(|e| anyhow::anyhow!(e))?;
    Trainer::new(avatar, cfg, subject.train.clone(), subject.extent, terms, rng).map_err(|e| anyhow::anyhow!(e))
}

fn progress_bar(show: bool, len: u64, pos: u64) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    let style = ProgressStyle::with_template("{prefix} {bar:30} {pos}/{len} [{elapsed_precise} < {eta_precise}] {msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_prefix(NAME);
    bar.set_position(pos);
    bar
}

/// The stage's curve (PNG and JSON) in its folder.
fn write_figures(ctx: &StageContext, trainer: &Trainer) -> anyhow::Result<()> {
    let dir = stage_dir(ctx.run_dir, NAME);
    let img = training_curve(trainer.curve(), trainer.evals(), ctx.config.train.iterations);
    write_png(&dir.join("training_curve.png"), &img)?;
    write_json(&dir.join("curve.json"), &serde_json::json!({ "train": trainer.curve(), "val": trainer.evals() }))
}
