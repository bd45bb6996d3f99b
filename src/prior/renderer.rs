//! PanoHead's importance renderer: rays from a camera label, stratified + importance samples, the tri-grid decoder
//! at every sample, and MipNeRF-style compositing on interval midpoints.
//!
//! Ray geometry and the sample depths carry no gradient in PanoHead (the importance samples are detached), so they
//! are computed on the host in f32 following the equations of docs/generator.md §8; everything that depends on the
//! generator's weights (tri-grid sampling, decoder, compositing) is tensor code on the device and differentiable.
//!
//! * Rays: uv = (i + 0.5)/res, x = (u − c_x + c_y·sk/f_y − sk·v/f_y)/f_x, y = (v − c_y)/f_y, z = 1, through cam2world.
//! * Coarse depths: linspace(ray_start, ray_end, S), jittered by U(0,1)·Δ in [`Sampling::Stochastic`].
//! * Compositing: σ = softplus(σ_mid − 1), α = 1 − e^{−σδ}, T = Π(1 − α + 1e−10), w = αT; colour Σ w c_mid; depth
//!   Σ w t_mid / Σ w (NaN → +∞, clamped to the overall depth range).
//! * Importance: coarse weights max-pooled (2, stride 1, pad 1), average-pooled (2), + 0.01, and inverse-CDF sampled
//!   over the midpoints with weights[1:−1] (the deterministic variant uses u = linspace(0, 1)).
//! * Crop: samples with |x| or |z| beyond (0.5 − triplane_crop)·box_warp get density −1000.

use burn::prelude::*;
use burn::tensor::{Bool, TensorData};
use rand::Rng;

use super::composite::host::ray_weights;
use super::composite::{composite, RayPlan};
use super::config::{RenderSettings, Sampling};
use super::decoder::Decoder;
use super::trigrid::trigrid_sample;

pub use super::composite::composed::{composite_weights, interval_weights};

/// The rendered rays of a batch.
#[derive(Debug, Clone)]
pub struct RenderOutput {
    /// Composited features [N, R, C] (R = res², row-major pixels).
    pub features: Tensor<3>,
    /// Expected depth [N, R, 1].
    pub depth: Tensor<3>,
    /// Σ w of the final march [N, R, 1].
    pub weights: Tensor<3>,
}

/// Ray origins and unit directions of one camera, row-major pixels.
#[derive(Debug, Clone)]
pub struct Rays {
    /// Ray origins (the camera centre for every pixel), world coordinates.
    pub origins: Vec<[f32; 3]>,
    /// Unit ray directions, world coordinates.
    pub dirs: Vec<[f32; 3]>,
}

/// `torch.linspace(start, end, n)` in f32 (first half counted from start, second half from end).
pub fn linspace(start: f32, end: f32, n: usize) -> Vec<f32> {
    if n == 1 {
        return vec![start];
    }
    let step = (end - start) / (n - 1) as f32;
    let half = n / 2;
    (0..n).map(|i| if i < half { start + step * i as f32 } else { end - step * (n - 1 - i) as f32 }).collect()
}

/// Rays of a 25-float label (16 cam2world row-major, 9 normalised intrinsics) at `res` × `res`.
pub fn rays_from_label(label: &[f32], res: usize) -> Rays {
    let m = |r: usize, c: usize| label[r * 4 + c];
    let k = &label[16..25];
    let (fx, sk, cx, fy, cy) = (k[0], k[1], k[2], k[4], k[5]);
    let origin = [m(0, 3), m(1, 3), m(2, 3)];
    let mut origins = Vec::with_capacity(res * res);
    let mut dirs = Vec::with_capacity(res * res);
    let inv = 1.0 / res as f32;
    let half = 0.5 / res as f32;
    for i in 0..res {
        for j in 0..res {
            let u = j as f32 * inv + half;
            let v = i as f32 * inv + half;
            let x = (u - cx + cy * sk / fy - sk * v / fy) / fx;
            let y = (v - cy) / fy;
            let p = [0, 1, 2].map(|r| m(r, 0) * x + m(r, 1) * y + m(r, 2) + m(r, 3));
            let d = [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]];
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-12);
            origins.push(origin);
            dirs.push([d[0] / len, d[1] / len, d[2] / len]);
        }
    }
    Rays { origins, dirs }
}

/// Coarse depths of one ray.
pub fn stratified_depths(s: &RenderSettings, sampling: Sampling, rng: &mut impl Rng) -> Vec<f32> {
    let n = s.depth_resolution;
    let mut t = linspace(s.ray_start, s.ray_end, n);
    if sampling == Sampling::Stochastic {
        let delta = (s.ray_end - s.ray_start) / (n.max(2) - 1) as f32;
        for v in &mut t {
            *v += rng.random::<f32>() * delta;
        }
    }
    t
}

/// Importance depths of one ray from its coarse depths (S) and coarse weights (S − 1).
pub fn importance_depths(
    depths: &[f32],
    weights: &[f32],
    n: usize,
    sampling: Sampling,
    rng: &mut impl Rng,
) -> Vec<f32> {
    let s = depths.len();
    // max_pool1d(k = 2, stride 1, pad 1) then avg_pool1d(k = 2, stride 1), + 0.01.
    let pooled: Vec<f32> = (0..s)
        .map(|j| {
            let a = if j > 0 { weights[j - 1] } else { f32::NEG_INFINITY };
            let b = if j < s - 1 { weights[j] } else { f32::NEG_INFINITY };
            a.max(b)
        })
        .collect();
    let smooth: Vec<f32> = (0..s - 1).map(|j| (pooled[j] + pooled[j + 1]) / 2.0 + 0.01).collect();
    let bins: Vec<f32> = (0..s - 1).map(|j| 0.5 * (depths[j] + depths[j + 1])).collect();
    let u: Vec<f32> = match sampling {
        Sampling::Deterministic => linspace(0.0, 1.0, n),
        Sampling::Stochastic => (0..n).map(|_| rng.random::<f32>()).collect(),
    };
    sample_pdf(&bins, &smooth[1..smooth.len() - 1], &u)
}

/// Inverse-CDF sampling (NeRF's `sample_pdf`): bins ≥ K + 1 edges, K weights, u in [0, 1].
pub fn sample_pdf(bins: &[f32], weights: &[f32], u: &[f32]) -> Vec<f32> {
    let eps = 1e-5f32;
    let k = weights.len();
    let w: Vec<f32> = weights.iter().map(|w| w + eps).collect();
    let total: f32 = w.iter().sum();
    let mut cdf = Vec::with_capacity(k + 1);
    cdf.push(0.0f32);
    let mut acc = 0.0f64;
    for wi in &w {
        acc += (wi / total) as f64;
        cdf.push(acc as f32);
    }
    u.iter()
        .map(|&uu| {
            let inds = cdf.partition_point(|&c| c <= uu);
            let below = inds.saturating_sub(1);
            let above = inds.min(k);
            let (c0, c1) = (cdf[below], cdf[above]);
            let (b0, b1) = (bins[below], bins[above]);
            let mut denom = c1 - c0;
            if denom < eps {
                denom = 1.0;
            }
            b0 + (uu - c0) / denom * (b1 - b0)
        })
        .collect()
}

/// The renderer settings plus the geometry of one batch.
pub struct RenderJob<'a> {
    /// Sample counts, depth range, box and crop.
    pub settings: &'a RenderSettings,
    /// Jittered or fixed sample depths.
    pub sampling: Sampling,
    /// Rays per image side: resolution² rays per camera.
    pub resolution: usize,
}

/// Largest per-chunk intermediate the renderer aims for, in bytes. wgpu adapters commonly cap one storage buffer
/// binding at 128 MiB (lavapipe does), and the per-sample tensors of a full 128² ray batch (decoder hidden layer,
/// merged coarse + fine features) reach 192 MiB, so rays are processed in chunks that keep every tensor under this.
pub const RAY_CHUNK_BYTES: usize = 64 << 20;

/// Rays per chunk (per camera) for `n` cameras so that no per-sample tensor exceeds [`RAY_CHUNK_BYTES`].
pub fn ray_chunk(n: usize, s: &RenderSettings, decoder: &Decoder) -> usize {
    let [hidden, c] = decoder.fc0.weight.val().dims();
    let out = decoder.fc1.weight.val().dims()[0];
    let (sc, sf) = (s.depth_resolution, s.depth_resolution_importance);
    let widest = hidden.max(out).max(c).max(3);
    let per_ray = (sc.max(sf) * widest).max((sc + sf) * c) * 4 * n.max(1);
    (RAY_CHUNK_BYTES / per_ray.max(1)).max(1)
}

/// Renders `planes` [N, 3·C·D, H, W] from the cameras `labels` (N × 25 floats).
pub fn render(
    planes: Tensor<4>,
    decoder: &Decoder,
    labels: &[Vec<f32>],
    job: &RenderJob,
    rng: &mut impl Rng,
) -> RenderOutput {
    let chunk = ray_chunk(labels.len(), job.settings, decoder);
    render_chunked(planes, decoder, labels, job, rng, chunk)
}

/// Rows `k0..k1` of every camera of a per-ray host array with `s` values per ray ([N, R, s] row-major).
fn ray_rows(v: &[f32], n: usize, r: usize, s: usize, k0: usize, k1: usize) -> Vec<f32> {
    (0..n).flat_map(|b| v[(b * r + k0) * s..(b * r + k1) * s].iter().copied()).collect()
}

/// [`render`] with at most `chunk` rays per camera through the decoder and the compositing at a time. The random
/// draws (coarse jitter of every ray, then importance samples of every ray) are made in the same order as one full
/// batch, and every ray's arithmetic is the same, so the result does not depend on `chunk`.
pub fn render_chunked(
    planes: Tensor<4>,
    decoder: &Decoder,
    labels: &[Vec<f32>],
    job: &RenderJob,
    rng: &mut impl Rng,
    chunk: usize,
) -> RenderOutput {
    let s = job.settings;
    let [n, ch, h, w] = planes.dims();
    let c = decoder.fc0.weight.val().dims()[1];
    let d = ch / (3 * c);
    let planes = planes.reshape([n * 3, c, d, h, w]);
    // Rendered colour features (the decoder's outputs after the density), not the plane features.
    let cf = decoder.fc1.weight.val().dims()[0] - 1;
    let device = planes.device();
    let res = job.resolution;
    let r = res * res;
    let rays: Vec<Rays> = labels.iter().map(|l| rays_from_label(l, res)).collect();
    let chunk = chunk.clamp(1, r.max(1));
    let ranges: Vec<(usize, usize)> = (0..r).step_by(chunk).map(|k0| (k0, (k0 + chunk).min(r))).collect();
    let sub_rays = |k0: usize, k1: usize| -> Vec<Rays> {
        rays.iter().map(|ray| Rays { origins: ray.origins[k0..k1].to_vec(), dirs: ray.dirs[k0..k1].to_vec() }).collect()
    };

    let sc = s.depth_resolution;
    let coarse: Vec<f32> = (0..n * r).flat_map(|_| stratified_depths(s, job.sampling, rng)).collect();
    let mut w_host = vec![0f32; n * r * (sc - 1)];
    let mut coarse_out = Vec::with_capacity(ranges.len());
    for &(k0, k1) in &ranges {
        let rc = k1 - k0;
        let t = ray_rows(&coarse, n, r, sc, k0, k1);
        let (sig_c, feat_c) = run_model(&planes, decoder, &sub_rays(k0, k1), &t, sc, s, &device);
        // The coarse weights only place the importance samples (no gradient): marched on the host.
        let sigma = sig_c.clone().into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 densities");
        let w = ray_weights(&sigma, &t, sc);
        for b in 0..n {
            w_host[(b * r + k0) * (sc - 1)..(b * r + k1) * (sc - 1)]
                .copy_from_slice(&w[b * rc * (sc - 1)..(b + 1) * rc * (sc - 1)]);
        }
        coarse_out.push((sig_c, feat_c));
    }

    let sf = s.depth_resolution_importance;
    let fine: Vec<f32> = (0..n * r)
        .flat_map(|ray| {
            importance_depths(
                &coarse[ray * sc..(ray + 1) * sc],
                &w_host[ray * (sc - 1)..(ray + 1) * (sc - 1)],
                sf,
                job.sampling,
                rng,
            )
        })
        .collect();
    // The depth clamp spans every sample of the batch, whatever the chunk.
    let range = coarse.iter().chain(&fine).fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &t| (a.min(t), b.max(t)));

    let (mut features, mut depths, mut weights) = (Vec::new(), Vec::new(), Vec::new());
    for (&(k0, k1), (sig_c, feat_c)) in ranges.iter().zip(coarse_out) {
        let rc = k1 - k0;
        let tc = ray_rows(&coarse, n, r, sc, k0, k1);
        let tf = ray_rows(&fine, n, r, sf, k0, k1);
        let (sig_f, feat_f) = run_model(&planes, decoder, &sub_rays(k0, k1), &tf, sf, s, &device);
        let (depths_sorted, order) = merge_sorted(&tc, &tf, n * rc, sc, sf);
        let plan = RayPlan {
            rays: n * rc,
            coarse: sc,
            fine: sf,
            channels: cf,
            order,
            depths: depths_sorted,
            range,
            white_back: s.white_back,
        };
        let (f, dep, opacity) = composite([feat_c, feat_f], [sig_c, sig_f], plan, n);
        features.push(f);
        depths.push(dep);
        weights.push(opacity);
    }
    let join = |mut v: Vec<Tensor<3>>| if v.len() == 1 { v.pop().unwrap() } else { Tensor::cat(v, 1) };
    RenderOutput { features: join(features), depth: join(depths), weights: join(weights) }
}

/// Sorts each ray's coarse ∪ fine depths; returns the sorted depths and, for every ray, the indices of its sorted
/// samples into that ray's [coarse | fine].
fn merge_sorted(coarse: &[f32], fine: &[f32], rays: usize, sc: usize, sf: usize) -> (Vec<f32>, Vec<u32>) {
    let st = sc + sf;
    let mut depths = Vec::with_capacity(rays * st);
    let mut order = Vec::with_capacity(rays * st);
    let mut local: Vec<(f32, usize)> = Vec::with_capacity(st);
    for ray in 0..rays {
        local.clear();
        local.extend(coarse[ray * sc..(ray + 1) * sc].iter().copied().zip(0..sc));
        local.extend(fine[ray * sf..(ray + 1) * sf].iter().copied().zip(sc..st));
        local.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(t, k) in &local {
            depths.push(t);
            order.push(k as u32);
        }
    }
    (depths, order)
}

/// Decoder outputs at depths `t` (S per ray) along `rays`: (density [N, R·S, 1] with the crop, features [N, R·S, C]).
fn run_model(
    planes: &Tensor<5>,
    decoder: &Decoder,
    rays: &[Rays],
    t: &[f32],
    s_per_ray: usize,
    s: &RenderSettings,
    device: &Device,
) -> (Tensor<3>, Tensor<3>) {
    let n = rays.len();
    let r = rays[0].origins.len();
    let m = r * s_per_ray;
    let scale = 2.0 / s.box_warp;
    let limit = (0.5 - s.triplane_crop) * s.box_warp;
    let mut coords = Vec::with_capacity(n * m * 3);
    let mut crop = Vec::with_capacity(n * m);
    for (b, ray) in rays.iter().enumerate() {
        for k in 0..r {
            let (o, d) = (ray.origins[k], ray.dirs[k]);
            for j in 0..s_per_ray {
                let tt = t[(b * r + k) * s_per_ray + j];
                let p = [o[0] + tt * d[0], o[1] + tt * d[1], o[2] + tt * d[2]];
                coords.extend(p.iter().map(|v| v * scale));
                crop.push(s.triplane_crop > 0.0 && (p[0].abs() > limit || p[2].abs() > limit));
            }
        }
    }
    let coords = Tensor::<3>::from_data(TensorData::new(coords, [n, m, 3]), device);
    let (sigma, feat) = decoder.forward(trigrid_sample(planes.clone(), coords));
    let mask = Tensor::<3, Bool>::from_data(TensorData::new(crop, [n, m, 1]), device);
    (sigma.mask_fill(mask, -1e3), feat)
}
