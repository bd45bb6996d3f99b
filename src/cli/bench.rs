//! `avatarback bench`: speed and memory benchmarks that print their figures (never timed tests); `bench lpips`
//! lives in [`super::bench_lpips`], `bench inception` in [`super::bench_inception`].

use std::path::PathBuf;

use anyhow::Result;

use crate::device::{self, Backend};
use crate::splat::surfel::{bench as surfel_bench, SurfelCloud};
use crate::splat::{bench, ply};

/// The benchmarks.
#[derive(Debug, clap::Subcommand)]
pub enum BenchCommand {
    /// Splat renderers (3D Gaussians, 2D surfels): forward and forward+backward at 802×550 on head-like scenes.
    Render(RenderArgs),
    /// PanoHead generator: tiny forward and PTI step, released-configuration forward.
    Prior(crate::prior::bench::PriorBenchArgs),
    /// LPIPS: forward and forward+backward at 256² and 512² with a given weights file.
    Lpips(super::bench_lpips::LpipsBenchArgs),
    /// FID Inception-v3: pool3 features at 299² (batch 1 and 8) on a weights file.
    Inception(super::bench_inception::InceptionBenchArgs),
}

/// Arguments of `bench render`.
#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// Scene sizes to generate (seeded head-like layout), e.g. 10k,100k,1m.
    #[arg(long, value_delimiter = ',', default_value = "10k,100k,1m")]
    pub sizes: Vec<String>,
    /// Render these PLY files instead of generated scenes.
    #[arg(long)]
    pub ply: Vec<PathBuf>,
    /// Backends to run.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "cpu")]
    pub device: Vec<Backend>,
    /// Renderers to time on the same scenes: `3d` (Gaussians), `surfel` (2D Gaussian surfels: each Gaussian's first
    /// two scales span its disk), or both, e.g. `3d,surfel`.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "3d")]
    pub kind: Vec<RenderKind>,
    /// Timed runs per case (median reported), after one warm-up.
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Also write the results as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// A renderer `bench render` can time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RenderKind {
    /// The 3D Gaussian splat renderer.
    #[value(name = "3d")]
    Gaussians3d,
    /// The 2D Gaussian surfel renderer.
    Surfel,
}

fn parse_size(s: &str) -> Result<usize> {
    let t = s.trim().to_lowercase();
    let (num, mul) = if let Some(n) = t.strip_suffix('k') {
        (n, 1_000)
    } else if let Some(n) = t.strip_suffix('m') {
        (n, 1_000_000)
    } else {
        (t.as_str(), 1)
    };
    let v: f64 = num.parse().map_err(|_| crate::error::input_error("--sizes", format!("`{s}` is not a size")))?;
    Ok((v * mul as f64) as usize)
}

/// Runs a benchmark and prints its table.
pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Render(args) => run_render(args),
        BenchCommand::Prior(args) => crate::prior::bench::run_prior_bench(args),
        BenchCommand::Lpips(args) => super::bench_lpips::run(args),
        BenchCommand::Inception(args) => super::bench_inception::run(args),
    }
}

fn run_render(args: RenderArgs) -> Result<()> {
    let mut scenes = Vec::new();
    if args.ply.is_empty() {
        for s in &args.sizes {
            let n = parse_size(s)?;
            scenes.push((format!("head_{s}"), bench::head_scene(n, 0)));
        }
    } else {
        for p in &args.ply {
            scenes.push((p.display().to_string(), ply::read_ply(p)?));
        }
    }
    println!(
        "{:<24} {:>7} {:>8} {:>10} {:>12} {:>14} {:>10} {:>14}",
        "scene", "kind", "device", "N", "fwd ms", "fwd+bwd ms", "peak MB", "Geval/s"
    );
    let mut results = Vec::new();
    for backend in &args.device {
        let dev = device::open(*backend)?;
        for (name, cloud) in &scenes {
            for kind in &args.kind {
                let runs = args.runs.max(1);
                let r = match kind {
                    RenderKind::Gaussians3d => bench::run_case(cloud, &dev, &backend.to_string(), runs),
                    RenderKind::Surfel => {
                        let surfels = SurfelCloud::from_gaussian_cloud(cloud);
                        surfel_bench::run_case(&surfels, &dev, &backend.to_string(), runs)
                    }
                };
                println!(
                    "{:<24} {:>7} {:>8} {:>10} {:>12.1} {:>14.1} {:>10.0} {:>14.3}",
                    name,
                    r.kind,
                    r.device,
                    r.gaussians,
                    r.forward_ms,
                    r.forward_backward_ms,
                    r.peak_rss_mb,
                    r.evaluations_per_s / 1e9
                );
                results.push(r);
            }
        }
    }
    if let Some(path) = &args.json {
        crate::files::write_json(path, &results)?;
    }
    Ok(())
}
