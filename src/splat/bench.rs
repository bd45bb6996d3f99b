//! The renderer benchmark: forward and forward+backward times, peak memory and Gaussian-pixel evaluations per
//! second on head-like scenes (the layout of the shared benchmark scenes, made here from a seed so that 1M splats
//! need no 248 MB file).

use std::time::Instant;

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::ply::GaussianCloud;
use super::{cpu, render, Camera, RenderOptions, RenderSetup};
use crate::bench_util::median;
pub use crate::bench_util::{peak_rss_bytes, reset_peak_rss};

/// The benchmark camera: 802×550, f = 1500 px, 1 m in front of the head, looking at it.
pub fn bench_camera() -> Camera {
    let c2w = glam::Mat4::from_translation(glam::Vec3::new(0.0, 0.0, 1.0));
    Camera::from_c2w_opengl(c2w, 802, 550, 1500.0, 1500.0, 401.0, 275.0).expect("invertible")
}

fn normal(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.random_range(1e-7f32..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// A head-like scene of `n` Gaussians: 80 % on an ellipsoid shell of radii (0.09, 0.12, 0.11) m with ~2 mm radial
/// jitter, the rest inside; log-scales around log(4 mm) ± 0.3; random rotations; opacity logits N(1, 1); SH degree 3
/// with DC ~ N(0, 0.5) and higher orders ~ N(0, 0.05).
pub fn head_scene(n: usize, seed: u64) -> GaussianCloud {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let radii = glam::Vec3::new(0.09, 0.12, 0.11);
    let mut cloud = GaussianCloud { sh_degree: 3, ..Default::default() };
    for i in 0..n {
        let dir = glam::Vec3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)).normalize_or(glam::Vec3::Z);
        let r = if i * 5 < n * 4 { 1.0 + normal(&mut rng) * 0.02 } else { rng.random::<f32>().cbrt() };
        cloud.means.extend_from_slice(&(dir * radii * r).to_array());
        let q = [normal(&mut rng), normal(&mut rng), normal(&mut rng), normal(&mut rng)];
        cloud.quats.extend_from_slice(&q);
        for _ in 0..3 {
            cloud.log_scales.push(0.004f32.ln() + 0.3 * normal(&mut rng));
        }
        cloud.opacities.push(normal(&mut rng) + 1.0);
        for k in 0..16 {
            let s = if k == 0 { 0.5 } else { 0.05 };
            for _ in 0..3 {
                cloud.sh.push(normal(&mut rng) * s);
            }
        }
    }
    cloud
}

/// Gaussian-pixel evaluations of one forward: per pixel, the splats walked up to its last contributor.
pub fn evaluations(cloud: &GaussianCloud, camera: &Camera, options: &RenderOptions) -> u64 {
    let host = cpu::HostSplats {
        means: cloud.means.clone(),
        quats: cloud.quats.clone(),
        log_scales: cloud.log_scales.clone(),
        opacities: cloud.opacities.clone(),
        sh: cloud.sh.clone(),
        background: [0.0; 3],
        k: cloud.sh_coeffs(),
    };
    let setup = RenderSetup::new(*camera, *options, cloud.sh_coeffs());
    let f = cpu::forward_host(&host, &setup);
    let (gw, _) = setup.tile_grid();
    let w = camera.width as usize;
    let mut total = 0u64;
    for (pix, &last) in f.last.iter().enumerate() {
        let (x, y) = ((pix % w) as u32 / super::TILE, (pix / w) as u32 / super::TILE);
        total += (last - f.tile_offsets[(y * gw + x) as usize]) as u64;
    }
    total
}

/// Timings of one case, in milliseconds (median of the runs).
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchResult {
    /// The primitive rendered: `3d` (Gaussians) or `surfel` (2D Gaussian surfels).
    pub kind: String,
    /// Number of Gaussians in the scene.
    pub gaussians: usize,
    /// Name of the device the case ran on.
    pub device: String,
    /// Median forward time.
    pub forward_ms: f64,
    /// Median forward plus backward time.
    pub forward_backward_ms: f64,
    /// Peak resident memory of the process during the case (VmHWM, Linux; 0 where unavailable), in MB (10⁶ bytes).
    pub peak_rss_mb: f64,
    /// Gaussian-pixel evaluations of one forward (see [`evaluations`]).
    pub evaluations: u64,
    /// Gaussian-pixel evaluations per second of the median forward.
    pub evaluations_per_s: f64,
}

/// The median time in milliseconds of `runs` calls of `f`, after one warm-up call.
pub fn time_median(runs: usize, f: &dyn Fn()) -> f64 {
    f();
    median(
        (0..runs)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    )
}

/// Deterministic loss weights for the benchmark's backward: one uniform value per pixel and colour channel.
pub fn bench_weights(camera: &Camera, device: &Device) -> Tensor<3> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let n = (camera.width * camera.height * 3) as usize;
    let r: Vec<f32> = (0..n).map(|_| rng.random::<f32>()).collect();
    Tensor::<3>::from_data(TensorData::new(r, [camera.height as usize, camera.width as usize, 3]), device)
}

/// Runs one case: `runs` timed forwards and forward+backwards after one warm-up of each.
pub fn run_case(cloud: &GaussianCloud, device: &Device, device_name: &str, runs: usize) -> BenchResult {
    let camera = bench_camera();
    let options = RenderOptions::default();
    let evals = evaluations(cloud, &camera, &options);
    let ad = device.clone().autodiff();
    let weights = bench_weights(&camera, &ad);
    reset_peak_rss();
    let forward = || {
        let g = cloud.to_gaussians(&ad);
        let out = render(&g, &camera, Tensor::zeros([3], &ad), &options, None);
        let _ = out.rgb.clone().slice(s![0..1, 0..1, 0..1]).into_data();
    };
    let forward_backward = || {
        let g = cloud.to_gaussians(&ad);
        let g = super::Gaussians {
            means: g.means.require_grad(),
            quats: g.quats.require_grad(),
            log_scales: g.log_scales.require_grad(),
            logit_opacities: g.logit_opacities.require_grad(),
            sh: g.sh.require_grad(),
        };
        let out = render(&g, &camera, Tensor::zeros([3], &ad), &options, None);
        let loss = (out.rgb * weights.clone()).sum();
        let grads = loss.backward();
        let dm = g.means.grad(&grads).expect("mean gradient");
        let _ = dm.slice(s![0..1, 0..1]).into_data();
    };
    let forward_ms = time_median(runs, &forward);
    let forward_backward_ms = time_median(runs, &forward_backward);
    BenchResult {
        kind: "3d".to_string(),
        gaussians: cloud.len(),
        device: device_name.to_string(),
        forward_ms,
        forward_backward_ms,
        peak_rss_mb: peak_rss_bytes().unwrap_or(0) as f64 / 1e6,
        evaluations: evals,
        evaluations_per_s: evals as f64 / (forward_ms / 1e3),
    }
}
