//! `avatarback train-prior`: trains the built-in tri-plane generator on the procedural population.
//!
//! The objective is an auto-decoder: every training subject owns a latent code, and codes and generator are fitted
//! together so that the generator's renders of each code reproduce that subject's 360° views (L1 on the
//! super-resolved and the raw image, L1 on the mask, D-SSIM for sharpness). Nothing adversarial is involved; what
//! the generator learns is a space of heads whose backs follow from their fronts as the population's do, which is
//! what inversion needs. The run is resumable exactly like `fit` (checksummed checkpoints of the weights, Adam's
//! moments by name, the codes with their moments, the curve; batches are a pure function of seed and step),
//! deterministic on the CPU, with a progress bar, sample sheets every `sheet_every` steps and a training curve.
//!
//! The submodules follow the data flow: [`config`] (settings), [`batch`] (which views a step reads), [`codes`]
//! (the latent codes and their sparse Adam), [`step`] (forward, loss, update), [`state`] (checkpoints), [`sheet`]
//! (pictures), [`outputs`] (the run folder's final files).

pub mod batch;
pub mod codes;
pub mod config;
pub mod outputs;
pub mod sheet;
pub mod state;
pub mod step;

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::prelude::*;

use crate::avatar::checkpoint::{load_latest, write_checkpoint};
use crate::data::population::{PopulationImages, SeedSplit};
use crate::error::input_error;
use crate::prior::generator::Generator;
use crate::prior::optim::Adam;
pub use config::TrainPriorConfig;
use state::RunHistory;
use step::{train_step, Optimisers};

/// How a run is started.
#[derive(Debug, Clone)]
pub struct TrainPriorOptions {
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

/// What a finished run reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TrainPriorSummary {
    /// Steps done in total (the configured count unless stopped early).
    pub steps: u64,
    /// The step this session started from (0 for a fresh run).
    pub resumed_from_step: u64,
    /// Steps this session ran.
    pub steps_this_session: u64,
    /// Training seconds over all sessions.
    pub seconds: f64,
    /// Learnable parameters of the generator.
    pub parameters: usize,
    /// Population views rendered per second (0 when the cache was reused).
    pub population_images_per_second: f64,
    /// Mean losses of the last 50 steps.
    pub final_losses: step::StepLosses,
    /// The generator file; `None` when the run stopped early (resume it to finish).
    pub generator: Option<PathBuf>,
}

/// The configuration a run folder was started with.
pub fn read_run_config(run_dir: &Path) -> anyhow::Result<TrainPriorConfig> {
    crate::run_folder::read_run_config(run_dir)
}

/// Trains (or resumes) the prior of `cfg` in `opts.run_dir`.
pub fn train_prior(cfg: &TrainPriorConfig, opts: &TrainPriorOptions) -> anyhow::Result<TrainPriorSummary> {
    if cfg.population.split != SeedSplit::Train {
        return Err(input_error("population.split", "training reads only the training seeds"));
    }
    let dir = &opts.run_dir;
    crate::run_folder::prepare_run_dir(cfg, dir, opts.resume)?;
    let bar = crate::progress::bar(opts.progress, "population", cfg.population.subjects as u64, 0);
    let images = PopulationImages::cached(&dir.join("population.safetensors"), &cfg.population, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let device = opts.device.clone().autodiff();
    let (mut g, mut opt, mut history, start) = initial_state(cfg, dir, &device)?;
    let truth = outputs::sheet_truth(cfg)?;
    let bar = crate::progress::bar(opts.progress, "train-prior", cfg.steps, start);
    let session_start = Instant::now();
    let seconds_before = history.seconds;
    let last = opts.stop_at.unwrap_or(cfg.steps).min(cfg.steps);
    for step in start + 1..=last {
        let plan = batch::plan_batch(&images, cfg.seed, step, cfg.batch_subjects, cfg.views_per_subject);
        let targets = batch::targets(&images, &plan.views, &device);
        let (next, losses) = train_step(g, &mut opt, cfg, step, &plan.subjects, &targets);
        g = next;
        history.curve.push((step, losses));
        bar.set_position(step);
        bar.set_message(format!("loss {:.4} psnr {:.2} dB", losses.total, losses.psnr));
        history.seconds = seconds_before + session_start.elapsed().as_secs_f64();
        if step % cfg.checkpoint_every.max(1) == 0 || step == last {
            write_checkpoint(
                &dir.join("checkpoints"),
                &state::to_checkpoint(step, &g, &opt, &history),
                cfg.keep_checkpoints,
            )?;
        }
        if cfg.sheet_every > 0 && step % cfg.sheet_every == 0 {
            outputs::write_sheet(dir, &format!("step-{step:08}"), &g, &opt.codes, &truth)?;
        }
    }
    bar.finish_and_clear();
    let generator =
        if last == cfg.steps { Some(outputs::finish(dir, cfg, &mut g, &opt, &history, &truth)?) } else { None };
    let recent = &history.curve[history.curve.len().saturating_sub(50)..];
    Ok(TrainPriorSummary {
        steps: last,
        resumed_from_step: start,
        steps_this_session: last.saturating_sub(start),
        seconds: history.seconds,
        parameters: g.parameter_count(),
        population_images_per_second: if images.render_seconds > 0.0 {
            images.len() as f64 / images.render_seconds
        } else {
            0.0
        },
        final_losses: outputs::mean_losses(recent),
        generator,
    })
}

/// Writes the generator of the newest intact checkpoint of the run in `run_dir` to `out` (its `w_avg` set to the
/// mean mapped code, as at the end of training), without training; returns the checkpoint's step.
pub fn snapshot(run_dir: &Path, out: &Path, device: &Device) -> anyhow::Result<u64> {
    let cfg = read_run_config(run_dir)?;
    let loaded = load_latest(&run_dir.join("checkpoints"));
    let ckpt = loaded.checkpoint.ok_or_else(|| input_error(run_dir, "no intact checkpoint to export"))?;
    let (mut g, opt, _) = state::from_checkpoint(&ckpt, cfg.shape.settings(), cfg.optim.betas, device)?;
    let ws = outputs::mean_ws(&g, &opt.codes);
    let wd = ws.dims()[2];
    g.mapping.w_avg = ws.narrow(1, 0, 1).reshape([wd]).inner();
    let mut weights = g.export_weights();
    weights.metadata.insert("trained_by".into(), format!("avatarback train-prior (auto-decoder), step {}", ckpt.step));
    weights.save(out)?;
    Ok(ckpt.step)
}

/// A fresh generator, optimisers and history, or the newest checkpoint's; and the step they are at.
fn initial_state(
    cfg: &TrainPriorConfig,
    dir: &Path,
    device: &Device,
) -> anyhow::Result<(Generator, Optimisers, RunHistory, u64)> {
    let loaded = load_latest(&dir.join("checkpoints"));
    for s in &loaded.skipped {
        eprintln!("warning: skipping checkpoint {}: {}", s.path.display(), s.reason);
    }
    if let Some(ckpt) = loaded.checkpoint {
        let (g, opt, history) = state::from_checkpoint(&ckpt, cfg.shape.settings(), cfg.optim.betas, device)?;
        return Ok((g, opt, history, ckpt.step));
    }
    let g = cfg.shape.random_generator(cfg.seed, device)?;
    let mut generator = Adam::with_betas(cfg.optim.betas[0], cfg.optim.betas[1]);
    generator.name_parameters(g.parameter_names());
    let codes = codes::CodeBook::new(cfg.population.subjects, cfg.shape.latent_dim, cfg.seed);
    Ok((g, Optimisers { generator, codes }, RunHistory::default(), 0))
}
