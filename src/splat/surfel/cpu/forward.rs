//! The CPU surfel forward on host data: project every surfel, emit one key per tile it can reach and sort them
//! with the 3D renderer's shared sort, pack the projected surfels, and composite.

use rayon::prelude::*;

use super::host::{HostSurfelForward, HostSurfels};
use super::rasterize::rasterize_surfels;
use crate::splat::cpu::intersections::{max_power, sort_tile_keys, tile_key};
use crate::splat::cpu::stage;
use crate::splat::surfel::math::{project_surfel, reaches_tile, ProjectedSurfel, SURFEL_STRIDE};
use crate::splat::surfel::SurfelSetup;

/// Projects every surfel in parallel.
pub fn project_surfels(splats: &HostSurfels, setup: &SurfelSetup) -> Vec<Option<ProjectedSurfel>> {
    (0..splats.len()).into_par_iter().map(|i| project_surfel(&splats.params(i), setup)).collect()
}

/// The (tile, depth) keys of every surfel: one per tile of its rectangle that [`reaches_tile`] admits.
fn emit_keys(projected: &[Option<ProjectedSurfel>], setup: &SurfelSetup) -> Vec<Vec<(u64, u32)>> {
    let (gw, _) = setup.tile_grid();
    let band = setup.options.smooth_cutoff;
    projected
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let Some(p) = p else { return Vec::new() };
            let limit = max_power(p.opacity, band);
            let mut keys = Vec::new();
            for ty in p.rect[2]..p.rect[3] {
                for tx in p.rect[0]..p.rect[1] {
                    if reaches_tile(p.xy, p.bbox, limit, tx, ty) {
                        keys.push((tile_key(ty * gw + tx, p.depth()), i as u32));
                    }
                }
            }
            keys
        })
        .collect()
}

/// The projected surfels in the [`SURFEL_STRIDE`] layout (zeros for culled ones) and their radii (0 when culled).
fn pack(projected: &[Option<ProjectedSurfel>]) -> (Vec<f32>, Vec<f32>) {
    let mut packed = vec![0.0f32; projected.len() * SURFEL_STRIDE];
    let mut radii = vec![0.0f32; projected.len()];
    for (i, p) in projected.iter().enumerate() {
        if let Some(p) = p {
            packed[i * SURFEL_STRIDE..(i + 1) * SURFEL_STRIDE].copy_from_slice(&p.pack());
            radii[i] = p.radius;
        }
    }
    (packed, radii)
}

/// Full CPU surfel forward on host data.
pub fn surfel_forward_host(splats: &HostSurfels, setup: &SurfelSetup) -> HostSurfelForward {
    let mut clock = std::time::Instant::now();
    let projected = project_surfels(splats, setup);
    stage("surfel project", &mut clock);
    let (gw, gh) = setup.tile_grid();
    let (isect_ids, tile_offsets) = sort_tile_keys(emit_keys(&projected, setup), (gw * gh) as usize);
    stage("surfel sort", &mut clock);
    let (packed, radii) = pack(&projected);
    let r = rasterize_surfels(&packed, &isect_ids, &tile_offsets, splats.background, setup);
    stage("surfel rasterize", &mut clock);
    HostSurfelForward {
        image: r.image,
        radii,
        projected: packed,
        isect_ids,
        tile_offsets,
        final_t: r.final_t,
        dist_sums: r.dist_sums,
        last: r.last,
        median: r.median,
    }
}
