//! The host kernels of the fused compositing: per ray, gather the coarse and fine samples in depth order, march
//! them (forward), or run the march's exact adjoint and scatter the gradients back (backward).
//!
//! Per ray with sorted depths t₀ … t_{S−1}, raw densities σⱼ and colours cⱼ of the merged samples, interval
//! j = 0 … S − 2 has δⱼ = t_{j+1} − tⱼ, midpoint density, colour and depth (σⱼ + σ_{j+1})/2, (cⱼ + c_{j+1})/2,
//! (tⱼ + t_{j+1})/2, density sⱼ = softplus(σ_mid − 1), αⱼ = 1 − e^{−sⱼδⱼ}, transmittance Tⱼ = Π_{k<j}(1 − α_k)
//! and weight wⱼ = αⱼTⱼ. The ray's colour is Σ wⱼ c_mid (plus 1 − Σ w on a white background), its depth
//! Σ wⱼ t_mid / Σ wⱼ (the far end of the range for an empty ray) clamped to the batch's range, and its opacity Σ wⱼ.
//!
//! Backward, with Gⱼ = ∂L/∂wⱼ, the transmittance's chain needs no division: ∂L/∂αⱼ = Tⱼ(Gⱼ − Uⱼ) with
//! Uⱼ = Σ_{i>j} Gᵢαᵢ Π_{j<k<i}(1 − α_k), accumulated from the ray's far end (U_{S−2} = 0,
//! Uⱼ = G_{j+1}α_{j+1} + (1 − α_{j+1})U_{j+1}).

use rayon::prelude::*;

use crate::prior::softplus::host::{sigmoid_one, softplus_one};

/// Rays per parallel task.
const RAYS_PER_TASK: usize = 16;

/// The host constants of one call: sizes, the merge order and sorted depths of every ray, the depth range.
#[derive(Debug, Clone, PartialEq)]
pub struct RayPlan {
    /// Rays (all cameras of the chunk together: N·R).
    pub rays: usize,
    /// Coarse samples per ray.
    pub coarse: usize,
    /// Fine samples per ray.
    pub fine: usize,
    /// Colour channels.
    pub channels: usize,
    /// For every ray, its merged samples in depth order as indices into [coarse | fine] of that ray.
    pub order: Vec<u32>,
    /// For every ray, its merged sample depths, sorted.
    pub depths: Vec<f32>,
    /// The depth range of the whole batch: the clamp of the expected depth, and the depth of an empty ray (`hi`).
    pub range: (f32, f32),
    /// Whether the background is white (colour + 1 − Σ w).
    pub white_back: bool,
}

impl RayPlan {
    /// Merged samples per ray.
    pub fn samples(&self) -> usize {
        self.coarse + self.fine
    }

    /// Output values per ray: colour, depth, opacity.
    pub fn outputs(&self) -> usize {
        self.channels + 2
    }
}

/// The per-sample values of one call: colours [rays, coarse | fine, C] and raw densities [rays, coarse | fine].
#[derive(Debug, Clone, Copy)]
pub struct Samples<'a> {
    /// Coarse colours [rays · coarse, C].
    pub colors_coarse: &'a [f32],
    /// Fine colours [rays · fine, C].
    pub colors_fine: &'a [f32],
    /// Coarse raw densities [rays · coarse].
    pub sigma_coarse: &'a [f32],
    /// Fine raw densities [rays · fine].
    pub sigma_fine: &'a [f32],
}

/// One ray's merged samples, gathered in depth order.
struct Ray {
    colors: Vec<f32>,
    sigma: Vec<f32>,
}

fn gather(s: &Samples<'_>, plan: &RayPlan, ray: usize, out: &mut Ray) {
    let (sc, sf, c, st) = (plan.coarse, plan.fine, plan.channels, plan.samples());
    for (i, &k) in plan.order[ray * st..(ray + 1) * st].iter().enumerate() {
        let k = k as usize;
        let (colors, sigma) = if k < sc {
            (&s.colors_coarse[(ray * sc + k) * c..(ray * sc + k + 1) * c], s.sigma_coarse[ray * sc + k])
        } else {
            let k = k - sc;
            (&s.colors_fine[(ray * sf + k) * c..(ray * sf + k + 1) * c], s.sigma_fine[ray * sf + k])
        };
        out.colors[i * c..(i + 1) * c].copy_from_slice(colors);
        out.sigma[i] = sigma;
    }
}

/// The march of one ray's intervals: αⱼ, Tⱼ, wⱼ and e^{−sⱼδⱼ}.
struct Intervals {
    alpha: Vec<f32>,
    trans: Vec<f32>,
    weight: Vec<f32>,
    decay: Vec<f32>,
}

fn march(sigma: &[f32], t: &[f32], iv: &mut Intervals) {
    let mut trans = 1.0f32;
    for j in 0..sigma.len() - 1 {
        let density = softplus_one((sigma[j] + sigma[j + 1]) * 0.5 - 1.0);
        let decay = (-(density * (t[j + 1] - t[j]))).exp();
        let alpha = 1.0 - decay;
        iv.alpha[j] = alpha;
        iv.trans[j] = trans;
        iv.weight[j] = alpha * trans;
        iv.decay[j] = decay;
        trans *= -alpha + 1.0;
    }
}

impl Intervals {
    fn new(n: usize) -> Self {
        Self { alpha: vec![0.0; n], trans: vec![0.0; n], weight: vec![0.0; n], decay: vec![0.0; n] }
    }
}

/// The compositing weights [rays, S − 1] of rays with `s` raw densities each at sorted depths `t` (both
/// [rays, S], row-major).
pub fn ray_weights(sigma: &[f32], t: &[f32], s: usize) -> Vec<f32> {
    let intervals = s.saturating_sub(1);
    let mut out = vec![0.0f32; sigma.len() / s.max(1) * intervals];
    if intervals == 0 {
        return out;
    }
    let mut iv = Intervals::new(intervals);
    for ((sg, tt), dst) in sigma.chunks_exact(s).zip(t.chunks_exact(s)).zip(out.chunks_exact_mut(intervals)) {
        march(sg, tt, &mut iv);
        dst.copy_from_slice(&iv.weight);
    }
    out
}

/// Σ w, Σ w·t_mid and the unclamped expected depth of one ray (the last `None` for an empty ray).
fn depth_sums(weight: &[f32], t: &[f32]) -> (f32, f32, Option<f32>) {
    let total: f32 = weight.iter().sum();
    let num: f32 = weight.iter().enumerate().map(|(j, w)| w * ((t[j] + t[j + 1]) * 0.5)).sum();
    (total, num, (total != 0.0).then(|| num / total))
}

/// Forward: [rays, C + 2] rows of (colour, depth, opacity).
pub fn forward(s: Samples<'_>, plan: &RayPlan) -> Vec<f32> {
    let (c, st, width) = (plan.channels, plan.samples(), plan.outputs());
    let mut out = vec![0.0f32; plan.rays * width];
    out.par_chunks_mut(width * RAYS_PER_TASK).enumerate().for_each(|(task, rows)| {
        let mut ray = Ray { colors: vec![0.0; st * c], sigma: vec![0.0; st] };
        let mut iv = Intervals::new(st - 1);
        for (i, row) in rows.chunks_exact_mut(width).enumerate() {
            let index = task * RAYS_PER_TASK + i;
            gather(&s, plan, index, &mut ray);
            let t = &plan.depths[index * st..(index + 1) * st];
            march(&ray.sigma, t, &mut iv);
            let (rgb, rest) = row.split_at_mut(c);
            for (j, &w) in iv.weight.iter().enumerate() {
                let (a, b) = (&ray.colors[j * c..(j + 1) * c], &ray.colors[(j + 1) * c..(j + 2) * c]);
                for ((o, x), y) in rgb.iter_mut().zip(a).zip(b) {
                    *o += w * ((x + y) * 0.5);
                }
            }
            let (total, _, depth) = depth_sums(&iv.weight, t);
            if plan.white_back {
                rgb.iter_mut().for_each(|o| *o += -total + 1.0);
            }
            rest[0] = depth.unwrap_or(plan.range.1).clamp(plan.range.0, plan.range.1);
            rest[1] = total;
        }
    });
    out
}

/// The gradients of one call: colours and raw densities, coarse then fine, shaped like the inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleGrads {
    /// d coarse colours [rays · coarse, C].
    pub colors_coarse: Vec<f32>,
    /// d fine colours [rays · fine, C].
    pub colors_fine: Vec<f32>,
    /// d coarse raw densities [rays · coarse].
    pub sigma_coarse: Vec<f32>,
    /// d fine raw densities [rays · fine].
    pub sigma_fine: Vec<f32>,
}

/// Backward for the output gradient [rays, C + 2].
pub fn backward(s: Samples<'_>, plan: &RayPlan, grad: &[f32]) -> SampleGrads {
    let (sc, sf, c) = (plan.coarse, plan.fine, plan.channels);
    let mut g = SampleGrads {
        colors_coarse: vec![0.0; plan.rays * sc * c],
        colors_fine: vec![0.0; plan.rays * sf * c],
        sigma_coarse: vec![0.0; plan.rays * sc],
        sigma_fine: vec![0.0; plan.rays * sf],
    };
    let k = RAYS_PER_TASK;
    g.colors_coarse
        .par_chunks_mut((sc * c * k).max(1))
        .zip(g.colors_fine.par_chunks_mut((sf * c * k).max(1)))
        .zip(g.sigma_coarse.par_chunks_mut((sc * k).max(1)))
        .zip(g.sigma_fine.par_chunks_mut((sf * k).max(1)))
        .enumerate()
        .for_each(|(task, (((cc, cf), sgc), sgf))| {
            let mut scratch = Scratch::new(plan);
            let rays = (plan.rays - task * k).min(k);
            for i in 0..rays {
                let index = task * k + i;
                let out = RayGradOut {
                    colors_coarse: &mut cc[i * sc * c..(i + 1) * sc * c],
                    colors_fine: &mut cf[i * sf * c..(i + 1) * sf * c],
                    sigma_coarse: &mut sgc[i * sc..(i + 1) * sc],
                    sigma_fine: &mut sgf[i * sf..(i + 1) * sf],
                };
                ray_backward(
                    &s,
                    plan,
                    index,
                    &grad[index * plan.outputs()..(index + 1) * plan.outputs()],
                    &mut scratch,
                    out,
                );
            }
        });
    g
}

/// Per-task buffers of the backward.
struct Scratch {
    ray: Ray,
    iv: Intervals,
    dcolors: Vec<f32>,
    dsigma: Vec<f32>,
}

impl Scratch {
    fn new(plan: &RayPlan) -> Self {
        let (st, c) = (plan.samples(), plan.channels);
        Self {
            ray: Ray { colors: vec![0.0; st * c], sigma: vec![0.0; st] },
            iv: Intervals::new(st - 1),
            dcolors: vec![0.0; st * c],
            dsigma: vec![0.0; st],
        }
    }
}

/// One ray's slices of the gradients.
struct RayGradOut<'a> {
    colors_coarse: &'a mut [f32],
    colors_fine: &'a mut [f32],
    sigma_coarse: &'a mut [f32],
    sigma_fine: &'a mut [f32],
}

fn ray_backward(s: &Samples<'_>, plan: &RayPlan, index: usize, grad: &[f32], w: &mut Scratch, out: RayGradOut<'_>) {
    let (c, st) = (plan.channels, plan.samples());
    gather(s, plan, index, &mut w.ray);
    let t = &plan.depths[index * st..(index + 1) * st];
    march(&w.ray.sigma, t, &mut w.iv);
    let (g_rgb, g_depth, g_total) = (&grad[..c], grad[c], grad[c + 1]);
    // ∂L/∂wⱼ shared by every interval: the opacity, the white background, the expected depth.
    let mut shared = g_total;
    if plan.white_back {
        shared -= g_rgb.iter().sum::<f32>();
    }
    let (total, _, depth) = depth_sums(&w.iv.weight, t);
    let depth_slope = match depth {
        Some(d) if d >= plan.range.0 && d <= plan.range.1 => Some((d, g_depth / total)),
        _ => None,
    };
    w.dcolors.iter_mut().for_each(|v| *v = 0.0);
    w.dsigma.iter_mut().for_each(|v| *v = 0.0);
    let n = st - 1;
    let mut u = 0.0f32;
    for j in (0..n).rev() {
        let (a, b) = (&w.ray.colors[j * c..(j + 1) * c], &w.ray.colors[(j + 1) * c..(j + 2) * c]);
        let mut gw = shared;
        for ((gr, x), y) in g_rgb.iter().zip(a).zip(b) {
            gw += gr * ((x + y) * 0.5);
        }
        if let Some((d, slope)) = depth_slope {
            gw += slope * ((t[j] + t[j + 1]) * 0.5 - d);
        }
        let (alpha, weight) = (w.iv.alpha[j], w.iv.weight[j]);
        let d_alpha = w.iv.trans[j] * (gw - u);
        u = gw * alpha + (-alpha + 1.0) * u;
        let d_density = d_alpha * w.iv.decay[j] * (t[j + 1] - t[j]);
        let d_mid = d_density * sigmoid_one((w.ray.sigma[j] + w.ray.sigma[j + 1]) * 0.5 - 1.0) * 0.5;
        w.dsigma[j] += d_mid;
        w.dsigma[j + 1] += d_mid;
        for (ch, gr) in g_rgb.iter().enumerate() {
            let v = weight * gr * 0.5;
            w.dcolors[j * c + ch] += v;
            w.dcolors[(j + 1) * c + ch] += v;
        }
    }
    scatter(plan, index, w, out);
}

/// Writes one ray's gathered-order gradients back to the coarse and fine rows they came from.
fn scatter(plan: &RayPlan, index: usize, w: &Scratch, out: RayGradOut<'_>) {
    let (sc, c, st) = (plan.coarse, plan.channels, plan.samples());
    for (i, &k) in plan.order[index * st..(index + 1) * st].iter().enumerate() {
        let k = k as usize;
        let (colors, sigma) = if k < sc {
            (&mut out.colors_coarse[k * c..(k + 1) * c], &mut out.sigma_coarse[k])
        } else {
            (&mut out.colors_fine[(k - sc) * c..(k - sc + 1) * c], &mut out.sigma_fine[k - sc])
        };
        colors.copy_from_slice(&w.dcolors[i * c..(i + 1) * c]);
        *sigma = w.dsigma[i];
    }
}
