//! `avatarback train-prior`: trains the built-in generator prior on the procedural population.
//!
//! `--config` names a TOML (`configs/prior.toml` is the shipped prior's recipe, `configs/prior_quick.toml` trains in
//! a minute or two); `--resume runs/<name>` continues a run from its newest intact checkpoint with the run's own
//! config. The run folder ends with `generator.safetensors`, a weights file every generator path loads (`fit
//! --prior`, `invert`, `generate`).

use std::path::PathBuf;

use crate::device::{open, Backend};
use crate::error::input_error;
use crate::prior::train::{read_run_config, train_prior, TrainPriorConfig, TrainPriorOptions};

/// Arguments of `avatarback train-prior`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Config TOML (default: the embedded configs/prior.toml).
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
    /// With --resume: write the newest checkpoint's generator to this file and exit without training.
    #[arg(long, requires = "resume")]
    pub snapshot: Option<PathBuf>,
    /// Compute backend.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: Backend,
    /// Hide the progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// Reads a training config, one line per problem.
pub fn read_config(path: &std::path::Path) -> anyhow::Result<TrainPriorConfig> {
    let text = std::fs::read_to_string(path).map_err(|e| input_error(path, format!("cannot read: {e}")))?;
    let cfg: TrainPriorConfig =
        toml::from_str(&text).map_err(|e| input_error(path, crate::error::toml_error_line(&text, &e)))?;
    if cfg.population.split != crate::data::population::SeedSplit::Train {
        return Err(input_error(path, "population.split: training reads only the training seeds"));
    }
    Ok(cfg)
}

/// Runs `train-prior` and prints the summary as JSON.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let (Some(out), Some(dir)) = (&args.snapshot, &args.resume) {
        let step = crate::prior::train::snapshot(dir, out, &open(args.device)?)?;
        println!("wrote the generator of step {step} to {}", out.display());
        return Ok(());
    }
    let (cfg, run_dir) = match &args.resume {
        Some(dir) => (read_run_config(dir)?, dir.clone()),
        None => {
            let cfg = match &args.config {
                Some(path) => read_config(path)?,
                None => TrainPriorConfig::builtin(),
            };
            let dir = args.out.join(&cfg.name);
            (cfg, dir)
        }
    };
    let opts = TrainPriorOptions {
        run_dir,
        resume: args.resume.is_some(),
        progress: !args.quiet,
        device: open(args.device)?,
        stop_at: args.stop_at,
    };
    let summary = train_prior(&cfg, &opts)?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}
