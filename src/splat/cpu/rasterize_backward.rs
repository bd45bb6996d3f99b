//! Backward rasteriser, one tile: replays every pixel back to front from its final transmittance and last
//! contributor and accumulates the gradient of each of the tile's intersections (screen mean, conic, opacity,
//! colour, depth) and of the background.

use glam::Vec2;

use super::host::HostForward;
use super::tile::{gather_tile, splat_alpha, tile_pixels};
use crate::splat::math::RASTER_GRAD_STRIDE;
use crate::splat::op::RenderSetup;
use crate::splat::OUT_CHANNELS;

/// Per-tile backward: gradients per intersection of the tile (RASTER_GRAD_STRIDE each) and of the background.
pub(super) fn backward_tile(
    t: usize,
    fwd: &HostForward,
    grad_image: &[f32],
    background: [f32; 3],
    setup: &RenderSetup,
) -> (Vec<f32>, [f32; 3]) {
    let opts = &setup.options;
    let w = setup.camera.width as usize;
    let (start, end) = (fwd.tile_offsets[t] as usize, fwd.tile_offsets[t + 1] as usize);
    let local = gather_tile(&fwd.projected, &fwd.isect_ids[start..end], opts.smooth_cutoff);
    let mut grads = vec![0.0f32; local.len() * RASTER_GRAD_STRIDE];
    let mut d_bg = [0.0f32; 3];
    let (x0, y0, x1, y1) = tile_pixels(t, &setup.camera);
    for y in y0..y1 {
        for x in x0..x1 {
            let pix = y as usize * w + x as usize;
            let g = &grad_image[pix * OUT_CHANNELS..(pix + 1) * OUT_CHANNELS];
            let g_color = [g[0], g[1], g[2], g[4]];
            let g_alpha = g[3];
            let t_final = fwd.final_t[pix];
            for c in 0..3 {
                d_bg[c] += t_final * g[c];
            }
            let bg_dot = background[0] * g[0] + background[1] * g[1] + background[2] * g[2];
            let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let mut t_cur = t_final;
            let mut behind = [0.0f32; 4];
            let last = fwd.last[pix] as usize;
            for j in (0..last.saturating_sub(start)).rev() {
                let s = &local[j];
                let Some((alpha, d_raw, gauss, dx, dy)) = splat_alpha(s, p, opts.max_alpha, opts.smooth_cutoff) else {
                    continue;
                };
                let one_minus = 1.0 - alpha;
                t_cur /= one_minus;
                let weight = alpha * t_cur;
                let out = &mut grads[j * RASTER_GRAD_STRIDE..(j + 1) * RASTER_GRAD_STRIDE];
                let mut d_alpha = 0.0;
                for c in 0..4 {
                    d_alpha += (s.color[c] * t_cur - behind[c] / one_minus) * g_color[c];
                }
                for c in 0..3 {
                    out[6 + c] += weight * g_color[c];
                }
                out[9] += weight * g_color[3];
                d_alpha += t_final / one_minus * (g_alpha - bg_dot);
                let d_raw_alpha = d_alpha * d_raw;
                if d_raw_alpha != 0.0 {
                    let d_sigma = -s.opacity * gauss * d_raw_alpha;
                    out[5] += gauss * d_raw_alpha;
                    out[2] += 0.5 * dx * dx * d_sigma;
                    out[3] += dx * dy * d_sigma;
                    out[4] += 0.5 * dy * dy * d_sigma;
                    out[0] += d_sigma * (s.conic[0] * dx + s.conic[1] * dy);
                    out[1] += d_sigma * (s.conic[1] * dx + s.conic[2] * dy);
                }
                for c in 0..4 {
                    behind[c] += s.color[c] * weight;
                }
            }
        }
    }
    (grads, d_bg)
}
