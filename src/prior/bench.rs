//! `avatarback bench prior`: speed and memory of the generator (printed figures, never timed tests).
//!
//! * Tiny configuration (the reference fixture's weights, batch = its 3 views, deterministic sampling): forward, and
//!   one PTI step = forward + backward + Adam over w and every weight.
//! * Released configuration (randomly initialised weights of PanoHead's released shapes, 512² output, 48 + 48
//!   samples) at neural rendering resolutions 64 and 128: forward time, the process's peak resident memory, and the
//!   GFLOP/s implied by PanoHead's measured 324 / 334 GFLOP per forward (docs/generator.md §16).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use burn::prelude::*;
use burn::tensor::TensorData;

use super::config::{NoiseMode, RenderSettings, Sampling};
use super::generator::{Generator, SynthesisOptions};
use super::optim::Adam;
use super::weights::{Architecture, WeightMap};
use crate::bench_util::{median, peak_rss_bytes};
use crate::device::{self, Backend};

/// Arguments of `avatarback bench prior`.
#[derive(Debug, clap::Args)]
pub struct PriorBenchArgs {
    /// Tiny-configuration weights (a reference fixture).
    #[arg(long, default_value = "tests/fixtures/panohead/tiny_a.safetensors")]
    pub tiny: PathBuf,
    /// Backends to run.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "cpu")]
    pub device: Vec<Backend>,
    /// Also run the released configuration (random weights) at these neural rendering resolutions.
    #[arg(long, value_delimiter = ',')]
    pub released: Vec<usize>,
    /// Timed runs per case (median reported), after one warm-up.
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
}

/// Runs the generator benchmarks and prints one line per case.
pub fn run_prior_bench(args: PriorBenchArgs) -> Result<()> {
    for &backend in &args.device {
        let device = device::open(backend)?;
        bench_tiny(&args.tiny, &device, backend, args.runs)?;
        for &nrr in &args.released {
            bench_released(&device, backend, nrr, args.runs)?;
        }
    }
    Ok(())
}

fn timed<F: FnMut()>(runs: usize, mut f: F) -> f64 {
    f();
    median(
        (0..runs.max(1))
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

/// Peak resident set size of this process in MiB (Linux `VmHWM`), if known.
pub fn peak_rss_mib() -> Option<f64> {
    peak_rss_bytes().map(|b| b as f64 / (1024.0 * 1024.0))
}

fn tiny_settings(g: &mut Generator, meta: &std::collections::HashMap<String, String>) {
    let get = |k: &str| meta.get(k).and_then(|v| v.trim().parse::<f64>().ok());
    g.settings.depth_resolution = get("depth_resolution").map(|v| v as usize).unwrap_or(12);
    g.settings.depth_resolution_importance = get("depth_resolution_importance").map(|v| v as usize).unwrap_or(12);
}

fn inputs(g: &Generator, n: usize, device: &Device) -> (Tensor<3>, Tensor<2>) {
    let z = Tensor::<2>::random([n, g.arch.z_dim], burn::tensor::Distribution::Normal(0.0, 1.0), device);
    let labels: Vec<f32> = (0..n)
        .flat_map(|i| super::camera::orbit_label((i as f32 * 90.0).to_radians(), 0.0, glam::Vec3::ZERO, 2.7))
        .collect();
    let c = Tensor::<2>::from_data(TensorData::new(labels, [n, 25]), device);
    (g.mapping(z, c.clone(), 0.7, None), c)
}

fn bench_tiny(path: &Path, device: &Device, backend: Backend, runs: usize) -> Result<()> {
    let weights = WeightMap::load(path)?;
    let mut g = Generator::from_weights(&weights, path, device)?;
    tiny_settings(&mut g, &weights.metadata);
    let opts = SynthesisOptions { noise: NoiseMode::Const, sampling: Sampling::Deterministic, ..Default::default() };
    let (ws, c) = inputs(&g, 3, device);
    let fwd = timed(runs, || {
        let out = g.synthesis(ws.clone(), c.clone(), &opts);
        let _ = out.image.into_data();
    });
    println!(
        "prior tiny  {backend:<7} forward, 3 views, nrr {:>3}: {:8.3} s",
        g.settings.neural_rendering_resolution, fwd
    );

    let ad = device.clone().autodiff();
    let mut g = Generator::from_weights(&weights, path, &ad)?;
    tiny_settings(&mut g, &weights.metadata);
    let (ws, c) = inputs(&g, 1, &ad);
    let target = g.synthesis(ws.clone(), c.clone(), &opts).image.detach();
    let mut w = ws.detach().require_grad();
    let mut adam = Adam::new();
    let mut step = || {
        let out = g.synthesis(w.clone(), c.clone(), &opts);
        let loss = (out.image - target.clone()).square().mean();
        let grads = loss.backward();
        adam.begin_step();
        w = adam.step_tensor("w", w.clone(), &grads, 0.01);
        g = adam.step_module(g.clone(), &grads, 3e-4);
    };
    let pti = timed(runs, &mut step);
    println!("prior tiny  {backend:<7} PTI step (fwd+bwd+Adam, w + all weights), 1 view: {pti:8.3} s");
    Ok(())
}

fn bench_released(device: &Device, backend: Backend, nrr: usize, runs: usize) -> Result<()> {
    let arch = Architecture::released();
    let weights = WeightMap::random(&arch, 0);
    let settings = RenderSettings { neural_rendering_resolution: nrr, ..RenderSettings::default() };
    let g = Generator::build(&weights, arch, settings, device)?;
    drop(weights);
    let opts = SynthesisOptions { noise: NoiseMode::Const, sampling: Sampling::Stochastic, ..Default::default() };
    let (ws, c) = inputs(&g, 1, device);
    if let Err(e) = g.synthesis(ws.clone(), c.clone(), &opts).image.try_into_data() {
        println!("prior released {backend:<7} forward 512², nrr {nrr:>3}: failed ({e})");
        return Ok(());
    }
    let fwd = timed(runs, || {
        let out = g.synthesis(ws.clone(), c.clone(), &opts);
        let _ = out.image.into_data();
    });
    let gflop = if nrr >= 128 { 334.0 } else { 324.0 };
    let peak = peak_rss_mib().map(|m| format!("{m:.0} MiB")).unwrap_or_else(|| "n/a".into());
    println!(
        "prior released {backend:<7} forward 512², nrr {nrr:>3}: {fwd:8.3} s, {:6.1} GFLOP/s (of {gflop} GFLOP), peak RSS {peak}",
        gflop / fwd
    );
    Ok(())
}
