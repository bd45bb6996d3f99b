//! `avatarback train-refiner`: trains a small controllable GCFSR as the built-in refiner that sharpens the
//! generator prior's views.
//!
//! The data are population renders of training seeds at the refiner's size S; each is degraded the way the
//! generator degrades a view (shrunk by the super-resolution factor with MATLAB's bicubic, optionally blurred and
//! noised, enlarged back) and the network, conditioned on in_size = scale / 64, learns to restore the sharp render
//! (L1 + D-SSIM, Adam with warm-up and cosine decay). The run is resumable exactly like `train-prior`: checksummed
//! checkpoints of the weights, Adam's moments under GCFSR's parameter names and the curve; batches, degradations
//! and noise are a pure function of seed and step. It ends with `refiner.safetensors`, a curve, a sample sheet of
//! held-out subjects and the held-out evaluation (`eval.json`).
//!
//! The submodules follow the data flow: [`config`] (settings), [`degrade`] (the degradation), [`images`] (layouts),
//! [`batch`] (which views a step reads), [`step`] (forward, loss, update), [`state`] (checkpoints), [`eval`]
//! (held-out scores), [`sheet`] (pictures), [`file`](mod@file) (the weights file), [`outputs`] (the run folder's final files).

pub mod batch;
pub mod config;
pub mod degrade;
pub mod eval;
pub mod file;
pub mod images;
pub mod outputs;
pub mod sheet;
pub mod state;
pub mod step;

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::prelude::*;

use crate::avatar::checkpoint::{load_latest, write_checkpoint};
use crate::data::population::PopulationImages;
use crate::error::input_error;
use crate::prior::optim::Adam;
use crate::ssg::gcfsr::Gcfsr;
pub use config::TrainRefinerConfig;
pub use eval::RefinerEval;
use state::RunHistory;

/// How a run is started.
#[derive(Debug, Clone)]
pub struct TrainRefinerOptions {
    /// The run folder.
    pub run_dir: PathBuf,
    /// Continue the run in `run_dir` from its newest checkpoint.
    pub resume: bool,
    /// Show progress bars.
    pub progress: bool,
    /// Where to train (an autodiff device is made from it).
    pub device: Device,
    /// Stop after this many steps in total, leaving a checkpoint to resume from (`None` = run to the end).
    pub stop_at: Option<u64>,
}

/// What a run reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TrainRefinerSummary {
    /// Steps done in total (the configured count unless stopped early).
    pub steps: u64,
    /// The step this session started from (0 for a fresh run).
    pub resumed_from_step: u64,
    /// Steps this session ran.
    pub steps_this_session: u64,
    /// Training seconds over all sessions.
    pub seconds: f64,
    /// Seconds per step in this session.
    pub seconds_per_step: f64,
    /// Learnable parameters of the network.
    pub parameters: usize,
    /// Mean losses of the last 50 steps.
    pub final_losses: step::StepLosses,
    /// The refiner file; `None` when the run stopped early (resume it to finish).
    pub refiner: Option<PathBuf>,
    /// The held-out evaluation of the finished refiner; `None` when stopped early.
    pub eval: Option<RefinerEval>,
}

/// Parses a training config; problems are one line naming `path`.
pub fn parse_config(text: &str, path: &Path) -> anyhow::Result<TrainRefinerConfig> {
    let cfg: TrainRefinerConfig =
        toml::from_str(text).map_err(|e| input_error(path, crate::error::toml_error_line(text, &e)))?;
    cfg.check().map_err(|e| input_error(path, e))?;
    Ok(cfg)
}

/// Reads a training config file.
pub fn read_config(path: &Path) -> anyhow::Result<TrainRefinerConfig> {
    let text = std::fs::read_to_string(path).map_err(|e| input_error(path, format!("cannot read: {e}")))?;
    parse_config(&text, path)
}

/// The configuration a run folder was started with.
pub fn read_run_config(run_dir: &Path) -> anyhow::Result<TrainRefinerConfig> {
    read_config(&run_dir.join("config.toml"))
}

/// Trains (or resumes) the refiner of `cfg` in `opts.run_dir`.
pub fn train_refiner(cfg: &TrainRefinerConfig, opts: &TrainRefinerOptions) -> anyhow::Result<TrainRefinerSummary> {
    cfg.check().map_err(|e| input_error("config", e))?;
    let dir = &opts.run_dir;
    crate::run_folder::prepare_run_dir(cfg, dir, opts.resume)?;
    let images = population(&dir.join("population.safetensors"), &cfg.population, opts.progress)?;
    let heldout_spec = eval::heldout_spec(&cfg.population, cfg.eval.subjects, cfg.eval.views_per_subject);
    let heldout = population(&dir.join("heldout.safetensors"), &heldout_spec, opts.progress)?;
    let sheet_views = eval::heldout_views(&heldout, &cfg.degradation, cfg.eval.seed);
    let sheet_indices = sheet::sheet_indices(cfg.eval.subjects, cfg.eval.views_per_subject);
    let device = opts.device.clone().autodiff();
    let (mut g, mut adam, mut history, start) = initial_state(cfg, dir, &device)?;
    let bar = crate::progress::bar(opts.progress, "train-refiner", cfg.steps, start);
    let session_start = Instant::now();
    let seconds_before = history.seconds;
    let last = opts.stop_at.unwrap_or(cfg.steps).clamp(start, cfg.steps);
    for step in start + 1..=last {
        let batch = batch::batch_of_step(&images, &cfg.degradation, cfg.seed, step, cfg.batch_size, &device);
        let (next, losses) = step::train_step(g, &mut adam, cfg, step, &batch)?;
        g = next;
        history.curve.push((step, losses));
        bar.set_position(step);
        bar.set_message(format!("loss {:.4} psnr {:.2} dB", losses.total, losses.psnr));
        history.seconds = seconds_before + session_start.elapsed().as_secs_f64();
        if step % cfg.checkpoint_every.max(1) == 0 || step == last {
            let ckpt = state::to_checkpoint(step, &g, &adam, &history);
            write_checkpoint(&dir.join("checkpoints"), &ckpt, cfg.keep_checkpoints)?;
        }
        if cfg.sheet_every > 0 && step % cfg.sheet_every == 0 {
            sheet::write_sheet(
                dir,
                &format!("step-{step:08}"),
                &g,
                &sheet_views,
                &sheet_indices,
                cfg.degradation.scale,
            )?;
        }
    }
    bar.finish_and_clear();
    let session_steps = last.saturating_sub(start);
    let (refiner, eval) = if last == cfg.steps {
        let path = outputs::finish(dir, cfg, &g, &history, (&sheet_views, &sheet_indices))?;
        let scores = evaluate_file(&path, &heldout, cfg.eval.seed, &opts.device)?;
        crate::files::write_json(&dir.join("eval.json"), &scores)?;
        (Some(path), Some(scores))
    } else {
        (None, None)
    };
    let recent = &history.curve[history.curve.len().saturating_sub(50)..];
    Ok(TrainRefinerSummary {
        steps: last,
        resumed_from_step: start,
        steps_this_session: session_steps,
        seconds: history.seconds,
        seconds_per_step: session_start.elapsed().as_secs_f64() / session_steps.max(1) as f64,
        parameters: g.num_params(),
        final_losses: outputs::mean_losses(recent),
        refiner,
        eval,
    })
}

/// Scores the refiner file `path` on held-out `images` (the file is read back, so what is scored is what ships).
pub fn evaluate_file(
    path: &Path,
    images: &PopulationImages,
    seed: u64,
    device: &Device,
) -> anyhow::Result<RefinerEval> {
    let refiner = file::load_refiner(path, device)?;
    eval::evaluate(&refiner.network, &refiner.degradation, images, seed, device)
}

/// The cached render of `spec` at `path`, with a progress bar.
fn population(
    path: &Path,
    spec: &crate::data::population::PopulationSpec,
    progress: bool,
) -> anyhow::Result<PopulationImages> {
    let bar = crate::progress::bar(progress, "population", spec.subjects as u64, 0);
    let images = PopulationImages::cached(path, spec, &|| bar.inc(1))?;
    bar.finish_and_clear();
    Ok(images)
}

/// A fresh network, Adam and history, or the newest checkpoint's; and the step they are at.
fn initial_state(
    cfg: &TrainRefinerConfig,
    dir: &Path,
    device: &Device,
) -> anyhow::Result<(Gcfsr, Adam, RunHistory, u64)> {
    let loaded = load_latest(&dir.join("checkpoints"));
    for s in &loaded.skipped {
        eprintln!("warning: skipping checkpoint {}: {}", s.path.display(), s.reason);
    }
    if let Some(ckpt) = loaded.checkpoint {
        let (g, adam, history) = state::from_checkpoint(&ckpt, cfg.optim.betas, device)?;
        return Ok((g, adam, history, ckpt.step));
    }
    let g = Gcfsr::random(&cfg.gcfsr_config(), cfg.seed, device)?;
    let adam = state::named_adam(&g, cfg.optim.betas);
    Ok((g, adam, RunHistory::default(), 0))
}
