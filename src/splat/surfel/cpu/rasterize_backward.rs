//! Backward surfel rasteriser, one tile: replays every pixel back to front from its final transmittance and last
//! contributor and accumulates the gradient of each of the tile's intersections (H, centre, opacity, colour,
//! normal) and of the background.
//!
//! With wᵢ = αᵢTᵢ, a linearly composited feature (colour, depth, normal) gives ∂/∂αᵢ = fᵢTᵢ − (Σ_{k>i} w_k f_k)/(1−αᵢ).
//! The distortion D is a function of all w and of each hit's depth: eᵢ = ∂D/∂wᵢ enters like a feature, and
//! ∂D/∂zᵢ goes to the hit depth. Mapped form (D = ½ΣΣ wᵢwⱼ(mᵢ−mⱼ)²): eᵢ = mᵢ²A − 2mᵢM₁ + M₂ and
//! ∂D/∂mᵢ = 2wᵢ(mᵢA − M₁) with the final sums A = 1 − T, M₁, M₂. gsplat form (D = Σᵢ Σ_{j<i} 2wᵢwⱼ(zᵢ−zⱼ)):
//! eᵢ = 2(zᵢA_f − Z_f + Z_b − zᵢA_b) and ∂D/∂zᵢ = 2wᵢ(A_f − A_b), with the sums A, Z = Σ w z in front (f) and
//! behind (b).

use glam::Vec2;

use super::host::HostSurfelForward;
use super::tile::{features, gather_surfels};
use crate::splat::cpu::tile::tile_pixels;
use crate::splat::surfel::math::{surfel_hit, surfel_hit_backward, SURFEL_GRAD_STRIDE};
use crate::splat::surfel::{DistortionForm, SurfelSetup, SURFEL_CHANNELS};

/// Per-tile backward: gradients per intersection of the tile (SURFEL_GRAD_STRIDE each) and of the background.
pub(super) fn backward_tile(
    t: usize,
    fwd: &HostSurfelForward,
    grad_image: &[f32],
    background: [f32; 3],
    setup: &SurfelSetup,
) -> (Vec<f32>, [f32; 3]) {
    let opts = &setup.options;
    let w = setup.camera.width as usize;
    let (start, end) = (fwd.tile_offsets[t] as usize, fwd.tile_offsets[t + 1] as usize);
    let local = gather_surfels(&fwd.projected, &fwd.isect_ids[start..end], opts.smooth_cutoff);
    let mut grads = vec![0.0f32; local.len() * SURFEL_GRAD_STRIDE];
    let mut d_bg = [0.0f32; 3];
    let (x0, y0, x1, y1) = tile_pixels(t, &setup.camera);
    for y in y0..y1 {
        for x in x0..x1 {
            let pix = y as usize * w + x as usize;
            let g = &grad_image[pix * SURFEL_CHANNELS..(pix + 1) * SURFEL_CHANNELS];
            // Gradients of the seven features: colour, depth, normal.
            let g_feat = [g[0], g[1], g[2], g[4], g[5], g[6], g[7]];
            let (g_alpha, g_median, g_dist) = (g[3], g[8], g[9]);
            let t_final = fwd.final_t[pix];
            for c in 0..3 {
                d_bg[c] += t_final * g[c];
            }
            let bg_dot = background[0] * g[0] + background[1] * g[1] + background[2] * g[2];
            let a_total = 1.0 - t_final;
            let (s1, s2) = (fwd.dist_sums[2 * pix], fwd.dist_sums[2 * pix + 1]);
            let median = fwd.median[pix] as usize;
            let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let mut t_cur = t_final;
            let mut behind = [0.0f32; 7];
            let (mut behind_w, mut behind_e) = (0.0f32, 0.0f32);
            let last = fwd.last[pix] as usize;
            for j in (0..last.saturating_sub(start)).rev() {
                let s = &local[j];
                let Some(hit) = surfel_hit(s, p, opts.near, opts.max_alpha, opts.smooth_cutoff) else {
                    continue;
                };
                let one_minus = 1.0 - hit.alpha;
                t_cur /= one_minus;
                let weight = hit.alpha * t_cur;
                let z = hit.depth;
                let feat = features(s, z);
                let mut d_alpha = 0.0;
                for c in 0..7 {
                    d_alpha += (feat[c] * t_cur - behind[c] / one_minus) * g_feat[c];
                }
                let (e, d_z_dist) = match opts.distortion {
                    DistortionForm::MappedDepth => {
                        let (m, dm) = opts.mapped_depth(z);
                        (m * m * a_total - 2.0 * m * s1 + s2, 2.0 * weight * (m * a_total - s1) * dm)
                    }
                    DistortionForm::Gsplat => {
                        let a_front = 1.0 - t_cur;
                        let z_behind = behind[3];
                        let z_front = s1 - z_behind - weight * z;
                        let e = 2.0 * (z * a_front - z_front + z_behind - z * behind_w);
                        (e, 2.0 * weight * (a_front - behind_w))
                    }
                };
                d_alpha += (e * t_cur - behind_e / one_minus) * g_dist;
                d_alpha += t_final / one_minus * (g_alpha - bg_dot);
                let mut d_z = weight * g_feat[3] + g_dist * d_z_dist;
                if start + j == median {
                    d_z += g_median;
                }
                let out = &mut grads[j * SURFEL_GRAD_STRIDE..(j + 1) * SURFEL_GRAD_STRIDE];
                for c in 0..3 {
                    out[12 + c] += weight * g_feat[c];
                    out[15 + c] += weight * g_feat[4 + c];
                }
                let d_raw_alpha = d_alpha * hit.d_raw;
                let d_sigma = -s.opacity * hit.gauss * d_raw_alpha;
                out[11] += hit.gauss * d_raw_alpha;
                if d_sigma != 0.0 || d_z != 0.0 {
                    surfel_hit_backward(s, &hit, p, d_sigma, d_z, out);
                }
                for c in 0..7 {
                    behind[c] += feat[c] * weight;
                }
                behind_w += weight;
                behind_e += e * weight;
            }
        }
    }
    (grads, d_bg)
}
