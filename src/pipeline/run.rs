//! One `avatarback fit` run end to end: the run folder, the subject (made procedurally when no dataset is given),
//! the configured stages in order, and the final outputs with a one-line summary.
//!
//! Run folder `<out>/<name>/`: `config.toml` (what ran), `run.json` (where the data came from, for `--resume`),
//! `data/` (the procedural capture, when made), `<stage>/` (checkpoints, curve, `done.json` per stage), and the
//! final avatar: `point_cloud.ply`, `avatar.safetensors`, `metrics.json`, `turntable/az_XXX.png`, `turntable.png`
//! (contact sheet) and `training_curve.png`, then `finished.json` last. Every file is written atomically, so a run
//! killed at any moment can be resumed with `--resume <out>/<name>`; a preemption request ([`crate::preempt`]) stops
//! the run at the next iteration boundary or between stages, with a checkpoint to resume from.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use burn::prelude::*;

use super::outputs::{export_outputs, Metrics};
use super::resources::Resources;
use super::stage::{build_stage, planned_stages, validate_stages, StageContext, StageOutcome};
use crate::avatar::config::FitConfig;
use crate::avatar::evaluate::SplitScores;
use crate::avatar::subject::{load_subject, Subject};
use crate::device::Backend;
use crate::error::input_error;
use crate::files::write_json;
use crate::head::HeadModel;

/// How to run `fit`.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// Dataset folder; `None` makes the procedural subject under the run folder.
    pub data: Option<PathBuf>,
    /// The configuration (ignored when resuming: the run's own `config.toml` is used).
    pub config: FitConfig,
    /// Parent folder of run folders (`runs`).
    pub out: PathBuf,
    /// An existing run folder to continue.
    pub resume: Option<PathBuf>,
    /// Converted FLAME model for real datasets; `None` = the built-in procedural head.
    pub head_model: Option<PathBuf>,
    /// A GaussianAvatars folder (`point_cloud.ply` with `binding_0` + `flame_param.npz`, e.g. an avatar trained by
    /// GaussianAvatars itself) that replaces the `reconstruct` stage: the AvatarBack stages start from it.
    pub init_from: Option<PathBuf>,
    /// The compute device.
    pub device: Device,
    /// Which backend `device` is (recorded in `run.json`, so a resume picks the same one by default).
    pub backend: Backend,
    /// Show progress bars.
    pub progress: bool,
    /// Testing hook: stop after the checkpoint of this iteration, as if the process had been killed.
    pub stop_at: Option<u64>,
}

/// Where a run's inputs came from, stored in `run.json` so `--resume` needs no other argument.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct RunRecord {
    /// The dataset folder as given, or `None` for the run's own `data/`.
    data: Option<PathBuf>,
    /// The head model file, if not the procedural head.
    head_model: Option<PathBuf>,
    /// The backend the run started on (absent in runs made before it was recorded).
    #[serde(default)]
    device: Option<Backend>,
    /// The GaussianAvatars folder the run starts from instead of `reconstruct`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    init_from: Option<PathBuf>,
}

/// The backend recorded in `<run>/run.json`, if the folder is a run that recorded one.
pub fn recorded_backend(run_dir: &Path) -> Option<Backend> {
    let text = std::fs::read_to_string(run_dir.join("run.json")).ok()?;
    serde_json::from_str::<RunRecord>(&text).ok()?.device
}

/// The inputs a run folder recorded: its dataset folder and the head model file (`None`: the procedural head).
pub fn recorded_inputs(run_dir: &Path) -> anyhow::Result<(PathBuf, Option<PathBuf>)> {
    let path = run_dir.join("run.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| input_error(&path, format!("not a run folder (cannot read: {e})")))?;
    let record: RunRecord = serde_json::from_str(&text).map_err(|e| input_error(&path, e.to_string()))?;
    Ok((record.data.unwrap_or_else(|| run_dir.join("data")), record.head_model))
}

/// What a finished (or interrupted) run reports.
#[derive(Debug, Clone)]
pub struct FitSummary {
    /// The run folder.
    pub run_dir: PathBuf,
    /// Final metrics (`None` when interrupted).
    pub metrics: Option<Metrics>,
    /// Whether every stage completed.
    pub completed: bool,
    /// Seconds spent.
    pub seconds: f64,
    /// Warnings (skipped checkpoints, …).
    pub warnings: Vec<String>,
}

impl FitSummary {
    /// The one-line summary printed at the end.
    pub fn line(&self) -> String {
        let dir = self.run_dir.display();
        match &self.metrics {
            None => format!("interrupted after {:.0} s; continue with `avatarback fit --resume {dir}`", self.seconds),
            Some(m) => {
                let score = |s: &Option<SplitScores>| {
                    s.map_or("n/a".to_string(), |s| format!("{:.2} dB / SSIM {:.4}", s.psnr, s.ssim))
                };
                format!(
                    "done in {:.0} s: front val {}, test {}, back {}; {} {} -> {dir}/{{point_cloud.ply, metrics.json, turntable.png, training_curve.png}}",
                    self.seconds,
                    score(&m.val),
                    score(&m.test),
                    score(&m.back),
                    m.gaussians,
                    m.primitives
                )
            }
        }
    }
}

/// Runs (or resumes) a fit.
pub fn fit(opts: &FitOptions) -> anyhow::Result<FitSummary> {
    let start = Instant::now();
    let (run_dir, config, record) = prepare_run(opts)?;
    let setup = load_inputs(&run_dir, &config, &record, &opts.device);
    let (data_dir, subject) = match setup {
        Ok(inputs) => inputs,
        Err(e) => {
            // A new run whose inputs are bad leaves nothing behind; a resumed one keeps its folder.
            if opts.resume.is_none() {
                let _ = std::fs::remove_dir_all(&run_dir);
            }
            return Err(e);
        }
    };
    let mut ctx = StageContext {
        run_dir: &run_dir,
        config: &config,
        subject: &subject,
        resources: Resources::default(),
        progress: opts.progress,
        stop_at: opts.stop_at,
        warnings: Vec::new(),
    };
    let mut planned = planned_stages(&config);
    if let Some(dir) = &record.init_from {
        let avatar = imported_baseline(dir, &subject)?;
        ctx.resources.avatar = Some(avatar.clone());
        ctx.resources.baseline = Some(avatar);
        planned.retain(|s| s != super::reconstruct::NAME);
    }
    for name in &planned {
        if crate::preempt::requested() {
            return Ok(interrupted(&run_dir, start, &mut ctx));
        }
        let mut stage = build_stage(name).map_err(|e| input_error(run_dir.join("config.toml"), e.to_string()))?;
        let outcome = stage.run(&mut ctx)?;
        crate::failpoint::reached_with(|| format!("stage-done:{name}"));
        if outcome == StageOutcome::Interrupted {
            return Ok(interrupted(&run_dir, start, &mut ctx));
        }
    }
    let avatar = ctx.resources.avatar.take().context("the stages produced no avatar")?;
    let (history, warnings) = (ctx.resources.history.take(), std::mem::take(&mut ctx.warnings));
    let metrics = export_outputs(&run_dir, &config, &subject, &avatar, &data_dir, history.as_ref())?;
    if config.stages.len() > 1 {
        if let Some(baseline) = ctx.resources.baseline.take() {
            export_comparison(
                &run_dir,
                &config,
                &subject,
                &data_dir,
                &baseline,
                &avatar,
                ctx.resources.pseudo_views.as_ref(),
            )?;
        }
    }
    write_json(&run_dir.join(FINISHED_FILE), &serde_json::json!({ "stages": planned }))?;
    Ok(FitSummary {
        run_dir,
        metrics: Some(metrics),
        completed: true,
        seconds: start.elapsed().as_secs_f64(),
        warnings,
    })
}

/// The avatar of the GaussianAvatars folder `dir`, bound to the subject's head model, with one set of head
/// parameters per timestep of the subject's dataset.
fn imported_baseline(dir: &Path, subject: &Subject) -> anyhow::Result<crate::avatar::Avatar> {
    let avatar = crate::export::read_gaussian_avatars(dir, subject.head.clone())?;
    if avatar.num_timesteps() != subject.flame.len() {
        return Err(input_error(
            dir.join("flame_param.npz"),
            format!(
                "holds {} timesteps but the dataset has {}; export the avatar that was trained on this dataset",
                avatar.num_timesteps(),
                subject.flame.len()
            ),
        ));
    }
    Ok(avatar)
}

/// The summary of a run that stopped before its last stage completed.
fn interrupted(run_dir: &Path, start: Instant, ctx: &mut StageContext) -> FitSummary {
    FitSummary {
        run_dir: run_dir.to_path_buf(),
        metrics: None,
        completed: false,
        seconds: start.elapsed().as_secs_f64(),
        warnings: std::mem::take(&mut ctx.warnings),
    }
}

/// The file a run writes last, once every stage and every output is complete (it lists the stages that ran).
pub const FINISHED_FILE: &str = "finished.json";

/// Whether the run in `run_dir` finished: every stage and every output written ([`FINISHED_FILE`] exists).
pub fn is_finished(run_dir: &Path) -> bool {
    run_dir.join(FINISHED_FILE).is_file()
}

/// With stages after `reconstruct`: the baseline's own outputs under `baseline/` and `comparison.png`.
fn export_comparison(
    run_dir: &Path,
    config: &FitConfig,
    subject: &Subject,
    data_dir: &Path,
    baseline: &crate::avatar::Avatar,
    completed: &crate::avatar::Avatar,
    pseudo: Option<&super::artifacts::PseudoViews>,
) -> anyhow::Result<()> {
    let dir = run_dir.join("baseline");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    export_outputs(&dir, config, subject, baseline, data_dir, None)?;
    let device = completed.head.device().clone();
    let white = config.train.white_background;
    let background = Tensor::<1>::from_floats(crate::avatar::train::background_color(white), &device);
    let opts = super::outputs::final_render_options(config);
    let back = crate::avatar::subject::load_back_views(data_dir, &device, white)?;
    let mut columns: Vec<(crate::avatar::train::View, f32)> =
        subject.val.first().map(|v| (v.clone(), 0.0)).into_iter().collect();
    columns.extend(rig_edge_view(subject).map(|v| (v, crate::data::rig::front_angles(RIG_EDGE_CAMERA).0)));
    columns.extend(back.into_iter().zip(super::comparison::back_azimuths(data_dir)));
    let sheet = super::comparison::comparison_sheet(&columns, baseline, completed, pseudo, &background, &opts);
    crate::files::write_png(&run_dir.join("comparison.png"), &sheet)
}

/// The rig camera at the edge of the frontal arc (azimuth 60°), shown after the front in `comparison.png`.
const RIG_EDGE_CAMERA: usize = 7;

/// The first training timestep's view of [`RIG_EDGE_CAMERA`], when the capture is the procedural rig's.
fn rig_edge_view(subject: &Subject) -> Option<crate::avatar::train::View> {
    let t0 = subject.train.iter().map(|v| v.timestep).min()?;
    let suffix = format!("_{RIG_EDGE_CAMERA:02}.png");
    subject.train.iter().find(|v| v.timestep == t0 && v.name.ends_with(&suffix)).cloned()
}

/// The dataset folder (the procedural capture is made first when the run has none) and the subject read from it.
fn load_inputs(
    run_dir: &Path,
    config: &FitConfig,
    record: &RunRecord,
    device: &Device,
) -> anyhow::Result<(PathBuf, Subject)> {
    let data_dir = match &record.data {
        Some(d) => d.clone(),
        None => ensure_capture(run_dir, config)?,
    };
    let head = match &record.head_model {
        Some(p) => HeadModel::load_flame(p, device)?,
        None => HeadModel::procedural(device),
    };
    let subject = load_subject(&data_dir, head, config.train.white_background)?;
    Ok((data_dir, subject))
}

/// The run folder, its config and its record: new (first free `<out>/<name>[-k]`) or resumed.
fn prepare_run(opts: &FitOptions) -> anyhow::Result<(PathBuf, FitConfig, RunRecord)> {
    if let Some(dir) = &opts.resume {
        let cfg_path = dir.join("config.toml");
        let text = std::fs::read_to_string(&cfg_path)
            .map_err(|e| input_error(&cfg_path, format!("not a run folder (cannot read config.toml: {e})")))?;
        let config = FitConfig::from_toml(&text).map_err(|e| input_error(&cfg_path, e.to_string()))?;
        validate_stages(&config).map_err(|e| input_error(&cfg_path, e.to_string()))?;
        let rec_path = dir.join("run.json");
        let rec_text = std::fs::read_to_string(&rec_path).map_err(|e| input_error(&rec_path, e.to_string()))?;
        let record: RunRecord = serde_json::from_str(&rec_text).map_err(|e| input_error(&rec_path, e.to_string()))?;
        crate::files::remove_stale_temporaries(dir);
        return Ok((dir.clone(), config, record));
    }
    opts.config.validate().map_err(|e| input_error("config", e.to_string()))?;
    validate_stages(&opts.config).map_err(|e| input_error("config", e.to_string()))?;
    opts.config.avatarback.check_inputs(&opts.config.stages)?;
    if let Some(d) = &opts.data {
        if !d.join("transforms_train.json").is_file() {
            return Err(input_error(d, "not a dataset folder (no transforms_train.json)"));
        }
    }
    let run_dir = free_run_dir(&opts.out, &opts.config.name);
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    if let Some(dir) = &opts.init_from {
        for f in ["point_cloud.ply", "flame_param.npz"] {
            if !dir.join(f).is_file() {
                return Err(input_error(dir.join(f), "missing: --init-from needs a GaussianAvatars folder"));
            }
        }
    }
    let record = RunRecord {
        data: opts.data.clone(),
        head_model: opts.head_model.clone(),
        device: Some(opts.backend),
        init_from: opts.init_from.clone(),
    };
    let mut config = opts.config.clone();
    config.name = run_dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or(config.name);
    crate::files::write_atomically(&run_dir.join("config.toml"), config.to_toml().as_bytes())?;
    write_json(&run_dir.join("run.json"), &record)?;
    Ok((run_dir, config, record))
}

/// `<out>/<name>`, or `<out>/<name>-2`, `-3`, … when taken.
fn free_run_dir(out: &Path, name: &str) -> PathBuf {
    let first = out.join(name);
    if !first.exists() {
        return first;
    }
    (2..).map(|k| out.join(format!("{name}-{k}"))).find(|p| !p.exists()).expect("some free name")
}

/// The procedural capture under `<run>/data`, made once (into a temporary folder renamed when complete).
fn ensure_capture(run_dir: &Path, config: &FitConfig) -> anyhow::Result<PathBuf> {
    let data = run_dir.join("data");
    if data.join("transforms_train.json").is_file() {
        return Ok(data);
    }
    crate::files::write_dir_atomically(&data, |tmp| {
        crate::data::capture::make_procedural_subject(&config.capture, tmp)
    })?;
    Ok(data)
}
