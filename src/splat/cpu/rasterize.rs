//! Forward compositing: every tile in parallel, every pixel front to back over the tile's sorted splats, with the
//! early stop on transmittance. Also records what the backward replays: the final transmittance and the end of
//! the composited prefix per pixel.

use glam::Vec2;
use rayon::prelude::*;

use super::tile::{gather_tile, splat_alpha, tile_pixels, LocalSplat};
use crate::splat::math;
use crate::splat::op::RenderSetup;
use crate::splat::OUT_CHANNELS;

/// One pixel's compositing result.
struct PixelOut {
    rgbad: [f32; OUT_CHANNELS],
    final_t: f32,
    last: u32,
}

/// Composites the tile's splats `local` (whose range starts at `start`) at pixel centre `p` over `bg`.
fn composite_pixel(local: &[LocalSplat], start: u32, p: Vec2, bg: [f32; 3], setup: &RenderSetup) -> PixelOut {
    let opts = &setup.options;
    let mut t = 1.0f32;
    let mut acc = [0.0f32; 4];
    let mut last = start;
    for (j, s) in local.iter().enumerate() {
        let Some((alpha, ..)) = splat_alpha(s, p, opts.max_alpha, opts.smooth_cutoff) else { continue };
        let t_next = t * (1.0 - alpha);
        if math::stops(t_next, opts.stop_rule) {
            break;
        }
        let w = alpha * t;
        for c in 0..4 {
            acc[c] += s.color[c] * w;
        }
        t = t_next;
        last = start + j as u32 + 1;
    }
    PixelOut { rgbad: [acc[0] + t * bg[0], acc[1] + t * bg[1], acc[2] + t * bg[2], 1.0 - t, acc[3]], final_t: t, last }
}

/// Composites every tile; fills the image, final transmittance and last-contributor buffers.
pub fn rasterize_forward(
    projected: &[f32],
    isect_ids: &[u32],
    tile_offsets: &[u32],
    background: [f32; 3],
    setup: &RenderSetup,
) -> (Vec<f32>, Vec<f32>, Vec<u32>) {
    let (w, h) = (setup.camera.width as usize, setup.camera.height as usize);
    let n_tiles = tile_offsets.len() - 1;
    let tiles: Vec<Vec<(usize, PixelOut)>> = (0..n_tiles)
        .into_par_iter()
        .map(|t| {
            let (start, end) = (tile_offsets[t], tile_offsets[t + 1]);
            let local = gather_tile(projected, &isect_ids[start as usize..end as usize], setup.options.smooth_cutoff);
            let (x0, y0, x1, y1) = tile_pixels(t, &setup.camera);
            let mut out = Vec::with_capacity(((x1 - x0) * (y1 - y0)) as usize);
            for y in y0..y1 {
                for x in x0..x1 {
                    let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                    out.push((y as usize * w + x as usize, composite_pixel(&local, start, p, background, setup)));
                }
            }
            out
        })
        .collect();
    let mut image = vec![0.0f32; w * h * OUT_CHANNELS];
    let mut final_t = vec![1.0f32; w * h];
    let mut last = vec![0u32; w * h];
    for (pix, out) in tiles.into_iter().flatten() {
        image[pix * OUT_CHANNELS..(pix + 1) * OUT_CHANNELS].copy_from_slice(&out.rgbad);
        final_t[pix] = out.final_t;
        last[pix] = out.last;
    }
    (image, final_t, last)
}
