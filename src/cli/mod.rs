//! The command line: one subcommand per file, each with its own `Args` and `run`.

use clap::{Parser, Subcommand};

pub mod batch;
pub mod bench;
pub mod capture;
pub mod eval_prior;
pub mod eval_refiner;
pub mod fit;
pub mod generate;
pub mod invert;
pub mod render;
pub mod train_prior;
pub mod train_refiner;

/// Complete 3D Gaussian head avatars from front-view captures (AvatarBack).
#[derive(Debug, Parser)]
#[command(name = "avatarback", version, about, long_about = None)]
pub struct Cli {
    /// The subcommand.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Reconstruct a GaussianAvatars-style avatar (the main job; no arguments = the embedded demo).
    Fit(fit::Args),
    /// Draw a head from the PanoHead prior and render it around the yaw circle (PNGs + contact sheet).
    Generate(generate::Args),
    /// Make a procedural subject: a GaussianAvatars-layout dataset with held-out back views.
    Capture(capture::Args),
    /// Render a 3DGS PLY from one camera to PNG (and raw safetensors).
    Render(render::Args),
    /// Measure a prior on held-out population seeds: back views after inverting the frontal rig, against w_avg.
    EvalPrior(eval_prior::Args),
    /// Invert a generator on a set of views (multi-view PTI): latent, tuned generator, novel views.
    Invert(invert::Args),
    /// Train the built-in generator prior on the procedural 360° population (resumable).
    TrainPrior(train_prior::Args),
    /// Train the built-in refiner (a small GCFSR) on degraded population renders (resumable).
    TrainRefiner(train_refiner::Args),
    /// Score a refiner on held-out population seeds against its input and plain bicubic.
    EvalRefiner(eval_refiner::Args),
    /// Many subjects: submit a manifest to Slurm or a local process pool, follow it, tabulate the results.
    #[command(subcommand)]
    Batch(batch::BatchCommand),
    /// Benchmarks: renderer and generator speed and memory.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Fit(args) => fit::run(args),
        Command::Generate(args) => generate::run(args),
        Command::Capture(args) => capture::run(args),
        Command::Render(args) => render::run(args),
        Command::Invert(args) => invert::run(args),
        Command::EvalPrior(args) => eval_prior::run(args),
        Command::TrainPrior(args) => train_prior::run(args),
        Command::TrainRefiner(args) => train_refiner::run(args),
        Command::EvalRefiner(args) => eval_refiner::run(args),
        Command::Batch(cmd) => batch::run(cmd),
        Command::Bench(cmd) => bench::run(cmd),
    }
}
