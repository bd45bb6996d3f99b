//! The command line: one subcommand per file, each with its own `Args` and `run`.

use clap::{Parser, Subcommand};

pub mod animate;
pub mod batch;
pub mod bench;
pub mod bench_inception;
pub mod bench_lpips;
pub mod capture;
pub mod eval;
pub mod eval_prior;
pub mod eval_refiner;
pub mod export;
pub mod fit;
pub mod frame;
pub mod generate;
pub mod invert;
pub mod judge;
pub mod render;
pub mod train_prior;
pub mod train_refiner;
pub mod view;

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
    /// Fit a head avatar and complete its back: reconstruct, then AvatarBack (no arguments = the embedded demo).
    Fit(fit::Args),
    /// Draw a head from the PanoHead prior and render it around the yaw circle (PNGs + contact sheet).
    Generate(generate::Args),
    /// Make a procedural subject: a GaussianAvatars-layout dataset with held-out back views.
    Capture(capture::Args),
    /// Render a 3DGS PLY from one camera to PNG (and raw safetensors).
    Render(render::Args),
    /// Score a run (baseline and AvatarBack) or a PLY as the papers do: metrics.json, report.md, report.html.
    Eval(eval::Args),
    /// Measure a prior on held-out population seeds: back views after inverting the frontal rig, against w_avg.
    EvalPrior(eval_prior::Args),
    /// Invert a generator on a set of views (multi-view PTI): latent, tuned generator, novel views.
    Invert(invert::Args),
    /// Find the `[avatarback] frame` of a head model and a generator: its face registered to the mean head.
    Frame(frame::Args),
    /// Train the built-in generator prior on the procedural 360° population (resumable).
    TrainPrior(train_prior::Args),
    /// Train the built-in refiner (a small GCFSR) on degraded population renders (resumable).
    TrainRefiner(train_refiner::Args),
    /// Score a refiner on held-out population seeds against its input and plain bicubic.
    EvalRefiner(eval_refiner::Args),
    /// Drive a run's avatar with a motion (dataset, flame_param.npz or run): PNG frames, GIF, MP4.
    Animate(animate::Args),
    /// Export a run's avatar: GaussianAvatars folder, posed 3DGS PLY, or posed mesh OBJ.
    Export(export::Args),
    /// Serve a run to a browser: a 3D Gaussian splat viewer of its avatars, its comparison sheet and metrics.
    View(view::Args),
    /// Many subjects: submit a manifest to Slurm or a local process pool, follow it, tabulate the results.
    #[command(subcommand)]
    Batch(batch::BatchCommand),
    /// Benchmarks: renderer, generator, LPIPS and FID Inception speed and memory.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// VLM judge of back-head renders: send judge packets to an OpenAI-compatible server, or score saved answers.
    #[command(subcommand)]
    Judge(judge::JudgeCommand),
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Fit(args) => fit::run(args),
        Command::Generate(args) => generate::run(args),
        Command::Capture(args) => capture::run(args),
        Command::Render(args) => render::run(args),
        Command::Invert(args) => invert::run(args),
        Command::Frame(args) => frame::run(args),
        Command::Eval(args) => eval::run(args),
        Command::EvalPrior(args) => eval_prior::run(args),
        Command::TrainPrior(args) => train_prior::run(args),
        Command::TrainRefiner(args) => train_refiner::run(args),
        Command::EvalRefiner(args) => eval_refiner::run(args),
        Command::Animate(args) => animate::run(args),
        Command::Export(args) => export::run(args),
        Command::View(args) => view::run(args),
        Command::Batch(cmd) => batch::run(cmd),
        Command::Bench(cmd) => bench::run(cmd),
        Command::Judge(cmd) => judge::run(cmd),
    }
}
