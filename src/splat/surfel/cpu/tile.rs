//! One tile's view of its surfels, shared by the forward and the backward rasteriser: the surfels gathered from the
//! packed projection for locality.

use glam::{Vec2, Vec3};

use crate::splat::cpu::intersections::max_power;
use crate::splat::surfel::math::{LocalSurfel, SURFEL_STRIDE};

/// The surfels `ids` of one tile, read from the packed projection.
pub(super) fn gather_surfels(projected: &[f32], ids: &[u32], band: f32) -> Vec<LocalSurfel> {
    ids.iter()
        .map(|&id| {
            let p = &projected[id as usize * SURFEL_STRIDE..(id as usize + 1) * SURFEL_STRIDE];
            let v3 = |i: usize| Vec3::new(p[i], p[i + 1], p[i + 2]);
            LocalSurfel {
                h: [v3(0), v3(3), v3(6)],
                xy: Vec2::new(p[9], p[10]),
                opacity: p[11],
                color: v3(12),
                normal: v3(15),
                max_power: max_power(p[11], band),
            }
        })
        .collect()
}

/// The seven linearly composited features of a surfel at a hit: colour, hit depth, normal.
#[inline]
pub(super) fn features(s: &LocalSurfel, depth: f32) -> [f32; 7] {
    [s.color.x, s.color.y, s.color.z, depth, s.normal.x, s.normal.y, s.normal.z]
}
