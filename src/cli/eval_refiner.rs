//! `avatarback eval-refiner`: scores a refiner file on held-out population seeds: PSNR and SSIM of the degraded
//! input, plain bicubic enlargement and the refined image against the sharp render, with the degradation recipe
//! and render settings stored in the file (`--clean`: the plain shrink, no blur or noise). Prints the scores as JSON
//! and a table on stderr.

use std::path::PathBuf;

use crate::data::population::PopulationImages;
use crate::device::{open, Backend};
use crate::error::input_error;
use crate::ssg::gcfsr::train::eval::{evaluate, heldout_spec};
use crate::ssg::gcfsr::train::file::load_refiner;

/// Arguments of `avatarback eval-refiner`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The refiner (`refiner.safetensors` of a train-refiner run).
    #[arg(long)]
    pub refiner: PathBuf,
    /// Held-out subjects (the first of the held-out seeds).
    #[arg(long, default_value_t = 8)]
    pub subjects: usize,
    /// Views per subject, yaw-stratified over 360°.
    #[arg(long, default_value_t = 4)]
    pub views: usize,
    /// Seed of the degradations and the StyleConv noise.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Degrade without blur or noise (the plain ×scale shrink), instead of the stored recipe's ranges.
    #[arg(long)]
    pub clean: bool,
    /// Compute backend.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: Backend,
}

/// Runs `eval-refiner`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.subjects == 0 || args.views == 0 {
        return Err(input_error("--subjects/--views", "must be positive"));
    }
    let device = open(args.device)?;
    let refiner = load_refiner(&args.refiner, &device)?;
    let spec = heldout_spec(&refiner.population, args.subjects, args.views);
    let images = PopulationImages::render(&spec, &|| {})?;
    let mut recipe = refiner.degradation;
    if args.clean {
        recipe.blur_sigma = [0.0, 0.0];
        recipe.noise_sigma = [0.0, 0.0];
    }
    let scores = evaluate(&refiner.network, &recipe, &images, args.seed, &device)?;
    eprint!("{}", scores.table());
    println!("{}", serde_json::to_string_pretty(&scores)?);
    Ok(())
}
