//! `avatarback invert`: multi-view PTI of a generator on a set of views (PanoHead's `dataset.json` layout).
//!
//! Writes the latent, the tuned generator, a sheet of novel views and the per-view losses into `--out`. Settings
//! come from `--config` (a TOML of `InvertConfig`, PanoHead's projector values by default) with the step counts
//! overridable on the command line.

use std::path::PathBuf;

use crate::device::{open, Backend};
use crate::error::input_error;
use crate::prior::Generator;
use crate::ssg::invert::outputs::write_inversion;
use crate::ssg::invert::views::load_panohead_dataset;
use crate::ssg::invert::{invert, InvertConfig};

/// Arguments of `avatarback invert`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Generator weights (the built-in prior, a `train-prior` result or converted PanoHead weights).
    #[arg(long)]
    pub prior: PathBuf,
    /// PanoHead-style `dataset.json` (labels: [image name, 25 values]); images beside it.
    #[arg(long)]
    pub views: PathBuf,
    /// Folder of masks with the images' names.
    #[arg(long)]
    pub masks: Option<PathBuf>,
    /// Inversion settings (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Stage-1 (latent) steps, overriding the config.
    #[arg(long)]
    pub latent_steps: Option<usize>,
    /// Stage-2 (weights) steps, overriding the config.
    #[arg(long)]
    pub weight_steps: Option<usize>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Compute backend.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: Backend,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs the inversion.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| input_error(path, format!("cannot read: {e}")))?;
            toml::from_str::<InvertConfig>(&text)
                .map_err(|e| input_error(path, crate::error::toml_error_line(&text, &e)))?
        }
        None => InvertConfig::default(),
    };
    cfg.latent.steps = args.latent_steps.unwrap_or(cfg.latent.steps);
    cfg.weights.steps = args.weight_steps.unwrap_or(cfg.weights.steps);
    let device = open(args.device)?.autodiff();
    let g = Generator::load(&args.prior, &device)?;
    let resolution = g.output_resolution();
    let views = load_panohead_dataset(&args.views, args.masks.as_deref(), resolution)?;
    let total = (cfg.latent.steps + cfg.weights.steps) as u64;
    let bar = crate::progress::bar(!args.quiet, "invert", total, 0);
    let mut on_step = |s: &crate::ssg::invert::InversionStep| {
        bar.inc(1);
        bar.set_message(format!("stage {} loss {:.4}", s.stage, s.loss));
    };
    let inv = invert(g, &views, &cfg, &mut on_step)?;
    bar.finish_and_clear();
    crate::files::write_dir_atomically(&args.out, |dir| write_inversion(dir, &inv, &views))?;
    let mean = inv.per_view.iter().map(|(_, l)| l).sum::<f64>() / inv.per_view.len().max(1) as f64;
    println!("inverted {} views: mean final loss {mean:.4}; wrote {}", views.len(), args.out.display());
    Ok(())
}
