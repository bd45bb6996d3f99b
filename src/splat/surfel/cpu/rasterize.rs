//! Forward compositing of surfels: every tile in parallel, every pixel front to back over the tile's sorted
//! surfels with the early stop, accumulating colour, alpha, depth, normal, the median depth and the distortion sum
//! (renderer.md §9, SurFhead `renderCUDA`). Also records what the backward replays: the final transmittance, the
//! distortion's running sums, the end of the composited prefix and the median contributor.

use glam::Vec2;
use rayon::prelude::*;

use super::tile::{features, gather_surfels};
use crate::splat::cpu::tile::tile_pixels;
use crate::splat::math::stops;
use crate::splat::surfel::math::{surfel_hit, LocalSurfel};
use crate::splat::surfel::{DistortionForm, SurfelSetup, SURFEL_CHANNELS};

/// One pixel's compositing result.
struct PixelOut {
    image: [f32; SURFEL_CHANNELS],
    final_t: f32,
    sums: [f32; 2],
    last: u32,
    median: u32,
}

/// The rasteriser's per-pixel outputs, H·W each (the image H·W·[`SURFEL_CHANNELS`]).
pub(super) struct RasterOut {
    pub(super) image: Vec<f32>,
    pub(super) final_t: Vec<f32>,
    pub(super) dist_sums: Vec<f32>,
    pub(super) last: Vec<u32>,
    pub(super) median: Vec<u32>,
}

/// Composites the tile's surfels `local` (whose range starts at `start`) at pixel centre `p` over `bg`.
fn composite_pixel(local: &[LocalSurfel], start: u32, p: Vec2, bg: [f32; 3], setup: &SurfelSetup) -> PixelOut {
    let opts = &setup.options;
    let mut t = 1.0f32;
    let mut acc = [0.0f32; 7];
    let (mut distortion, mut s1, mut s2) = (0.0f32, 0.0f32, 0.0f32);
    let (mut median_depth, mut median) = (0.0f32, u32::MAX);
    let mut last = start;
    for (j, s) in local.iter().enumerate() {
        let Some(hit) = surfel_hit(s, p, opts.near, opts.max_alpha, opts.smooth_cutoff) else { continue };
        let t_next = t * (1.0 - hit.alpha);
        if stops(t_next, opts.stop_rule) {
            break;
        }
        let w = hit.alpha * t;
        let front = 1.0 - t;
        let z = hit.depth;
        match opts.distortion {
            DistortionForm::MappedDepth => {
                let (m, _) = opts.mapped_depth(z);
                distortion += (m * m * front + s2 - 2.0 * m * s1) * w;
                s1 += m * w;
                s2 += m * m * w;
            }
            DistortionForm::Gsplat => {
                distortion += 2.0 * (w * z * front - w * s1);
                s1 += w * z;
            }
        }
        for (a, f) in acc.iter_mut().zip(features(s, z)) {
            *a += f * w;
        }
        if t > 0.5 {
            median_depth = z;
            median = start + j as u32;
        }
        t = t_next;
        last = start + j as u32 + 1;
    }
    let image = [
        acc[0] + t * bg[0],
        acc[1] + t * bg[1],
        acc[2] + t * bg[2],
        1.0 - t,
        acc[3],
        acc[4],
        acc[5],
        acc[6],
        median_depth,
        distortion,
    ];
    PixelOut { image, final_t: t, sums: [s1, s2], last, median }
}

/// Composites every tile.
pub(super) fn rasterize_surfels(
    projected: &[f32],
    isect_ids: &[u32],
    tile_offsets: &[u32],
    background: [f32; 3],
    setup: &SurfelSetup,
) -> RasterOut {
    let (w, h) = (setup.camera.width as usize, setup.camera.height as usize);
    let n_tiles = tile_offsets.len() - 1;
    let band = setup.options.smooth_cutoff;
    let tiles: Vec<Vec<(usize, PixelOut)>> = (0..n_tiles)
        .into_par_iter()
        .map(|t| {
            let (start, end) = (tile_offsets[t], tile_offsets[t + 1]);
            let local = gather_surfels(projected, &isect_ids[start as usize..end as usize], band);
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
    let mut r = RasterOut {
        image: vec![0.0f32; w * h * SURFEL_CHANNELS],
        final_t: vec![1.0f32; w * h],
        dist_sums: vec![0.0f32; w * h * 2],
        last: vec![0u32; w * h],
        median: vec![u32::MAX; w * h],
    };
    for (pix, out) in tiles.into_iter().flatten() {
        r.image[pix * SURFEL_CHANNELS..(pix + 1) * SURFEL_CHANNELS].copy_from_slice(&out.image);
        r.final_t[pix] = out.final_t;
        r.dist_sums[2 * pix..2 * pix + 2].copy_from_slice(&out.sums);
        r.last[pix] = out.last;
        r.median[pix] = out.median;
    }
    r
}
