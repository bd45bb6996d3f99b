//! The CPU forward on host data: project every splat, bin and sort the tile intersections, pack the projected
//! splats, and composite.

use rayon::prelude::*;

use super::host::{HostForward, HostSplats};
use super::intersections::sort_intersections;
use super::rasterize::rasterize_forward;
use super::stage;
use crate::splat::math::{self, Projected, PROJ_STRIDE};
use crate::splat::op::RenderSetup;

/// Projects every splat in parallel.
pub fn project_all(splats: &HostSplats, setup: &RenderSetup) -> Vec<Option<Projected>> {
    (0..splats.len()).into_par_iter().map(|i| math::project(&splats.params(i), setup)).collect()
}

/// The projected splats in the [`PROJ_STRIDE`] layout (zeros for culled splats) and their radii (0 when culled).
fn pack_projected(projected: &[Option<Projected>]) -> (Vec<f32>, Vec<f32>) {
    let mut packed = vec![0.0f32; projected.len() * PROJ_STRIDE];
    let mut radii = vec![0.0f32; projected.len()];
    for (i, p) in projected.iter().enumerate() {
        if let Some(p) = p {
            packed[i * PROJ_STRIDE..(i + 1) * PROJ_STRIDE].copy_from_slice(&p.pack());
            radii[i] = p.radius;
        }
    }
    (packed, radii)
}

/// Full CPU forward on host data.
pub fn forward_host(splats: &HostSplats, setup: &RenderSetup) -> HostForward {
    let mut clock = std::time::Instant::now();
    let projected = project_all(splats, setup);
    stage("project", &mut clock);
    let (isect_ids, tile_offsets) = sort_intersections(&projected, setup);
    stage("sort", &mut clock);
    let (packed, radii) = pack_projected(&projected);
    let (image, final_t, last) = rasterize_forward(&packed, &isect_ids, &tile_offsets, splats.background, setup);
    stage("rasterize", &mut clock);
    HostForward { image, radii, projected: packed, isect_ids, tile_offsets, final_t, last }
}
