//! `avatarback fit`: the main job. Runs the configured stages: `reconstruct` (a GaussianAvatars or SurFhead avatar
//! from the frontal views), then AvatarBack's `ssg`, `synthesize` and `refine`, which complete the back of the head.
//!
//! With no arguments it runs the embedded demo: makes the procedural subject, runs every stage with the built-in
//! prior and refiner and writes `runs/<name>/` (config, checkpoints, `baseline/`, PLY, avatar, metrics,
//! `comparison.png`, turntable, training curve). `--resume runs/<name>` continues a run from its newest intact
//! checkpoint with the run's own config and data. SIGUSR1 (a cluster engine's warning before a time limit) writes a
//! checkpoint at the next iteration and exits with 75.

use std::path::PathBuf;

use crate::avatar::FitConfig;
use crate::device::{open, Backend};
use crate::error::input_error;
use crate::pipeline::run::recorded_backend;
use crate::pipeline::stage::validate_stages;
use crate::pipeline::{fit, FitOptions};

/// Arguments of `avatarback fit`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Dataset folder (VHAP/GaussianAvatars layout); default: make the procedural subject.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Config TOML (default: the embedded configs/demo.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Compute backend (default: cpu; when resuming, the backend the run started on, for a bit-exact continuation).
    #[arg(long, value_enum)]
    pub device: Option<Backend>,
    /// Folder that receives run folders.
    #[arg(long, default_value = "runs")]
    pub out: PathBuf,
    /// Continue the run in this folder (e.g. runs/demo) from its newest intact checkpoint.
    #[arg(long, conflicts_with_all = ["data", "config"])]
    pub resume: Option<PathBuf>,
    /// Converted FLAME model (scripts/convert_flame.py) for real datasets; default: the built-in head.
    #[arg(long)]
    pub head_model: Option<PathBuf>,
    /// Start the AvatarBack stages from a GaussianAvatars folder (point_cloud.ply with binding_0 +
    /// flame_param.npz: `avatarback export --format gaussian-avatars`, or GaussianAvatars' own output) instead of
    /// running `reconstruct`; it must be the avatar of `--data` (same timesteps and head model).
    #[arg(long, conflicts_with = "resume")]
    pub init_from: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `fit` and prints the summary line. SIGUSR1 stops it at the next iteration boundary with a checkpoint
/// ([`crate::preempt`]): the error is then [`crate::preempt::Preempted`] (exit code 75).
pub fn run(args: Args) -> anyhow::Result<()> {
    crate::preempt::install();
    let config = match &args.config {
        None => FitConfig::demo(),
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| input_error(path, format!("cannot read: {e}")))?;
            let config = FitConfig::from_toml(&text).map_err(|e| input_error(path, e.to_string()))?;
            validate_stages(&config).map_err(|e| input_error(path, e.to_string()))?;
            config
        }
    };
    let recorded = args.resume.as_deref().and_then(recorded_backend);
    let backend = args.device.or(recorded).unwrap_or(Backend::Cpu);
    if let (Some(r), Some(_)) = (recorded, &args.resume) {
        if r != backend {
            eprintln!(
                "warning: the run started on {r}; continuing on {backend} is not bit-identical to an uninterrupted run"
            );
        }
    }
    let device = open(backend)?;
    let opts = FitOptions {
        data: args.data,
        config,
        out: args.out,
        resume: args.resume,
        head_model: args.head_model,
        init_from: args.init_from,
        device,
        backend,
        progress: !args.quiet,
        stop_at: None,
    };
    let summary = fit(&opts)?;
    for w in &summary.warnings {
        eprintln!("warning: {w}");
    }
    if !summary.completed && crate::preempt::requested() {
        return Err(crate::preempt::Preempted { run_dir: summary.run_dir }.into());
    }
    println!("{}", summary.line());
    Ok(())
}
