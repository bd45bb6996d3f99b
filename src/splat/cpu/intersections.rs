//! Tile binning and sort: one (tile, depth) key per tile a projected splat can reach above the alpha cut-off, sorted,
//! then the start of each tile's range. The ellipse–tile test here is the one `shaders/splat_common.wgsl` mirrors.

use glam::Vec2;
use rayon::prelude::*;

use crate::splat::math::{self, Projected};
use crate::splat::op::RenderSetup;
use crate::splat::TILE;

/// The largest Gaussian power σ at which a splat of opacity `opacity` can still pass the alpha cut-off, with a
/// small margin so that this pre-test never disagrees with the exact one. Negative: the splat never passes.
pub(crate) fn max_power(opacity: f32, band: f32) -> f32 {
    let lowest = if band > 0.0 { math::ALPHA_THRESHOLD - band } else { math::ALPHA_THRESHOLD };
    if opacity > lowest {
        (opacity / lowest).ln() + 1e-3
    } else {
        -1.0
    }
}

/// The minimum of σ(μ₂ − p) over pixel centres p in the tile rectangle [x0, x1) × [y0, y1) (pixels), for the
/// positive-definite conic: 0 when μ₂ is inside, else the minimum over the four edges.
fn min_power_over_tile(xy: Vec2, conic: [f32; 3], x0: f32, x1: f32, y0: f32, y1: f32) -> f32 {
    let (dx_lo, dx_hi) = (xy.x - (x1 - 0.5), xy.x - (x0 + 0.5));
    let (dy_lo, dy_hi) = (xy.y - (y1 - 0.5), xy.y - (y0 + 0.5));
    if dx_lo <= 0.0 && dx_hi >= 0.0 && dy_lo <= 0.0 && dy_hi >= 0.0 {
        return 0.0;
    }
    let [a, b, c] = conic;
    let mut best = f32::INFINITY;
    for dx in [dx_lo, dx_hi] {
        let dy = (-b * dx / c).clamp(dy_lo, dy_hi);
        best = best.min(math::gaussian_power(conic, dx, dy));
    }
    for dy in [dy_lo, dy_hi] {
        let dx = (-b * dy / a).clamp(dx_lo, dx_hi);
        best = best.min(math::gaussian_power(conic, dx, dy));
    }
    best
}

/// The sort key of one intersection: the tile id above the depth's f32 bits (positive depths sort like their
/// values), as in INRIA's `duplicateWithKeys`.
#[inline]
pub(crate) fn tile_key(tile_id: u32, depth: f32) -> u64 {
    ((tile_id as u64) << 32) | depth.to_bits() as u64
}

/// Sorts the (key, splat) pairs emitted per splat and finds each tile's range: returns the splat index per
/// intersection, sorted by (tile, depth, splat), and the `n_tiles + 1` tile offsets. Shared by every primitive
/// the renderers draw; only the emission of the keys differs between them.
pub(crate) fn sort_tile_keys(per_splat: Vec<Vec<(u64, u32)>>, n_tiles: usize) -> (Vec<u32>, Vec<u32>) {
    let mut keys: Vec<(u64, u32)> = per_splat.concat();
    keys.par_sort_unstable();
    let mut offsets = vec![0u32; n_tiles + 1];
    let mut cursor = 0usize;
    for (t, offset) in offsets.iter_mut().enumerate() {
        while cursor < keys.len() && ((keys[cursor].0 >> 32) as usize) < t {
            cursor += 1;
        }
        *offset = cursor as u32;
    }
    (keys.into_iter().map(|(_, id)| id).collect(), offsets)
}

/// Emits and sorts the (tile, depth) intersections; returns the splat index per intersection and the tile offsets.
/// A splat is emitted for each tile of its rectangle that it can reach with an alpha above the cut-off (an exact
/// ellipse–rectangle test), which leaves the image unchanged and skips the tiles it cannot affect.
pub fn sort_intersections(projected: &[Option<Projected>], setup: &RenderSetup) -> (Vec<u32>, Vec<u32>) {
    let (gw, gh) = setup.tile_grid();
    let band = setup.options.smooth_cutoff;
    let tile = TILE as f32;
    let per_splat: Vec<Vec<(u64, u32)>> = projected
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let Some(p) = p else { return Vec::new() };
            let limit = max_power(p.opacity, band);
            let mut keys = Vec::with_capacity(p.tile_count() as usize);
            for ty in p.rect[2]..p.rect[3] {
                for tx in p.rect[0]..p.rect[1] {
                    let (x0, y0) = (tx as f32 * tile, ty as f32 * tile);
                    if min_power_over_tile(p.xy, p.conic, x0, x0 + tile, y0, y0 + tile) > limit {
                        continue;
                    }
                    keys.push((tile_key(ty * gw + tx, p.depth), i as u32));
                }
            }
            keys
        })
        .collect();
    sort_tile_keys(per_splat, (gw * gh) as usize)
}
