//! The surfel renderer benchmark: the 3D benchmark's scenes (each Gaussian's first two scales span its disk),
//! camera, loss and timing, so `bench render --kind 3d,surfel` compares the two renderers in one run.

use burn::prelude::*;

use super::{cpu, render_surfels, SurfelCloud, SurfelOptions, SurfelSetup, Surfels};
use crate::splat::bench::{bench_camera, bench_weights, peak_rss_bytes, reset_peak_rss, time_median, BenchResult};
use crate::splat::{Camera, TILE};

/// Surfel-pixel evaluations of one forward: per pixel, the surfels walked up to its last contributor.
pub fn evaluations(cloud: &SurfelCloud, camera: &Camera, options: &SurfelOptions) -> u64 {
    let setup = SurfelSetup::new(*camera, *options, cloud.sh_coeffs(), cloud.jacobians.is_some());
    let f = cpu::surfel_forward_host(&cloud.host([0.0; 3]), &setup);
    let (gw, _) = setup.tile_grid();
    let w = camera.width as usize;
    let mut total = 0u64;
    for (pix, &last) in f.last.iter().enumerate() {
        let (x, y) = ((pix % w) as u32 / TILE, (pix / w) as u32 / TILE);
        total += (last - f.tile_offsets[(y * gw + x) as usize]) as u64;
    }
    total
}

/// Runs one case: `runs` timed forwards and forward+backwards after one warm-up of each.
pub fn run_case(cloud: &SurfelCloud, device: &Device, device_name: &str, runs: usize) -> BenchResult {
    let camera = bench_camera();
    let options = SurfelOptions::default();
    let evals = evaluations(cloud, &camera, &options);
    let ad = device.clone().autodiff();
    let weights = bench_weights(&camera, &ad);
    reset_peak_rss();
    let forward = || {
        let s = cloud.to_surfels(&ad);
        let out = render_surfels(&s, &camera, Tensor::zeros([3], &ad), &options, None);
        let _ = out.rgb.clone().slice(s![0..1, 0..1, 0..1]).into_data();
    };
    let forward_backward = || {
        let s = cloud.to_surfels(&ad);
        let s = Surfels {
            means: s.means.require_grad(),
            quats: s.quats.require_grad(),
            log_scales: s.log_scales.require_grad(),
            logit_opacities: s.logit_opacities.require_grad(),
            sh: s.sh.require_grad(),
            jacobians: s.jacobians,
        };
        let out = render_surfels(&s, &camera, Tensor::zeros([3], &ad), &options, None);
        let loss = (out.rgb * weights.clone()).sum();
        let grads = loss.backward();
        let dm = s.means.grad(&grads).expect("mean gradient");
        let _ = dm.slice(s![0..1, 0..1]).into_data();
    };
    let forward_ms = time_median(runs, &forward);
    let forward_backward_ms = time_median(runs, &forward_backward);
    BenchResult {
        kind: "surfel".to_string(),
        gaussians: cloud.len(),
        device: device_name.to_string(),
        forward_ms,
        forward_backward_ms,
        peak_rss_mb: peak_rss_bytes().unwrap_or(0) as f64 / 1e6,
        evaluations: evals,
        evaluations_per_s: evals as f64 / (forward_ms / 1e3),
    }
}
