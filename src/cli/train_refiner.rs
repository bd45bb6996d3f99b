//! `avatarback train-refiner`: trains the built-in refiner (a small controllable GCFSR) that sharpens the
//! generator prior's views, on degraded renders of the procedural population.
//!
//! `--config` names a TOML (`configs/refiner.toml` is the shipped refiner's recipe, `configs/refiner_quick.toml`
//! trains in seconds); `--resume runs/<name>` continues a run from its newest intact checkpoint with the run's own
//! config; `--stop-at N` stops after step N, resumable. The run folder ends with `refiner.safetensors` (loadable by
//! the GCFSR loader), `curve.png`, `samples/final.png` and `eval.json`; the summary is printed as JSON, the held-out
//! evaluation also as a table on stderr.

use std::path::PathBuf;

use crate::device::{open, Backend};
use crate::ssg::gcfsr::train::{read_config, read_run_config, train_refiner, TrainRefinerConfig, TrainRefinerOptions};

/// Arguments of `avatarback train-refiner`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Config TOML (default: the embedded configs/refiner.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Folder that receives run folders.
    #[arg(long, default_value = "runs")]
    pub out: PathBuf,
    /// Continue the run in this folder from its newest intact checkpoint.
    #[arg(long, conflicts_with = "config")]
    pub resume: Option<PathBuf>,
    /// Stop after this many steps in total (the run can be resumed later; the config's count is kept).
    #[arg(long)]
    pub stop_at: Option<u64>,
    /// Compute backend.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: Backend,
    /// Hide the progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `train-refiner` and prints the summary as JSON.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (cfg, run_dir) = match &args.resume {
        Some(dir) => (read_run_config(dir)?, dir.clone()),
        None => {
            let cfg = match &args.config {
                Some(path) => read_config(path)?,
                None => TrainRefinerConfig::builtin(),
            };
            let dir = args.out.join(&cfg.name);
            (cfg, dir)
        }
    };
    let opts = TrainRefinerOptions {
        run_dir,
        resume: args.resume.is_some(),
        progress: !args.quiet,
        device: open(args.device)?,
        stop_at: args.stop_at,
    };
    let summary = train_refiner(&cfg, &opts)?;
    if let Some(eval) = &summary.eval {
        eprint!("{}", eval.table());
    }
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}
