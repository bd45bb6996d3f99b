//! One tile's view of its splats, shared by the forward and the backward rasteriser: the splats gathered for
//! locality, the tile's pixel rectangle and a splat's alpha at a pixel centre.

use glam::Vec2;

use super::intersections::max_power;
use crate::splat::math::{self, PROJ_STRIDE};
use crate::splat::{Camera, TILE};

/// A splat as the rasteriser reads it, gathered per tile for locality.
#[derive(Debug, Clone, Copy)]
pub(super) struct LocalSplat {
    pub(super) xy: Vec2,
    pub(super) conic: [f32; 3],
    pub(super) opacity: f32,
    pub(super) color: [f32; 4],
    /// σ above which the splat is certainly cut off (see [`max_power`]).
    pub(super) max_power: f32,
}

/// The splats `ids` of one tile, read from the packed projection.
pub(super) fn gather_tile(projected: &[f32], ids: &[u32], band: f32) -> Vec<LocalSplat> {
    ids.iter()
        .map(|&id| {
            let p = &projected[id as usize * PROJ_STRIDE..(id as usize + 1) * PROJ_STRIDE];
            LocalSplat {
                xy: Vec2::new(p[0], p[1]),
                conic: [p[2], p[3], p[4]],
                opacity: p[5],
                color: [p[6], p[7], p[8], p[9]],
                max_power: max_power(p[5], band),
            }
        })
        .collect()
}

/// Pixel rectangle of tile `t` of `camera`'s image: (x0, y0, x1, y1).
pub(crate) fn tile_pixels(t: usize, camera: &Camera) -> (u32, u32, u32, u32) {
    let (gw, _) = crate::splat::tile_grid(camera);
    let (tx, ty) = (t as u32 % gw, t as u32 / gw);
    let (w, h) = (camera.width, camera.height);
    (tx * TILE, ty * TILE, ((tx + 1) * TILE).min(w), ((ty + 1) * TILE).min(h))
}

/// Alpha of `s` at pixel centre `p`, after the cut-off, as (alpha, ∂alpha/∂(opacity·G), G, dx, dy) with G the
/// Gaussian and d = μ₂ − p; `None` when skipped.
#[inline]
pub(super) fn splat_alpha(s: &LocalSplat, p: Vec2, max_alpha: f32, band: f32) -> Option<(f32, f32, f32, f32, f32)> {
    let dx = s.xy.x - p.x;
    let dy = s.xy.y - p.y;
    let sigma = math::gaussian_power(s.conic, dx, dy);
    if !(sigma >= 0.0 && sigma <= s.max_power) {
        return None;
    }
    let g = (-sigma).exp();
    let raw = s.opacity * g;
    let alpha = raw.min(max_alpha);
    let (used, d_used) = math::cutoff(alpha, band)?;
    let d_raw = if raw > max_alpha { 0.0 } else { d_used };
    Some((used, d_raw, g, dx, dy))
}
