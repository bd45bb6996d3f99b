//! The CPU backward on host data: the per-tile replay, a reduction of the per-intersection gradients per splat in
//! intersection order (a fixed order, so gradients do not depend on the thread count), then the projection
//! backward of every splat.

use rayon::prelude::*;

use super::host::{HostForward, HostGrads, HostSplats};
use super::rasterize_backward::backward_tile;
use super::stage;
use crate::splat::math::{self, ParamGrads, ProjectedGrad, RASTER_GRAD_STRIDE};
use crate::splat::op::RenderSetup;

/// Sums the per-tile gradients (`stride` lanes per intersection of the tile, in the tile's range order) into one
/// gradient per splat, in intersection order, and the per-tile background gradients. Shared by every primitive.
pub(crate) fn reduce_per_splat(
    per_tile: &[(Vec<f32>, [f32; 3])],
    tile_offsets: &[u32],
    isect_ids: &[u32],
    n: usize,
    stride: usize,
) -> (Vec<f32>, [f32; 3]) {
    let mut raster = vec![0.0f32; n * stride];
    let mut background = [0.0f32; 3];
    for (t, (grads, d_bg)) in per_tile.iter().enumerate() {
        let start = tile_offsets[t] as usize;
        for (j, g) in grads.chunks_exact(stride).enumerate() {
            let id = isect_ids[start + j] as usize;
            for (acc, v) in raster[id * stride..(id + 1) * stride].iter_mut().zip(g) {
                *acc += v;
            }
        }
        for c in 0..3 {
            background[c] += d_bg[c];
        }
    }
    (raster, background)
}

/// Runs the projection backward of every rendered splat on its reduced screen-space gradient `raster`; culled
/// splats get zeros.
fn project_backward_all(
    splats: &HostSplats,
    fwd: &HostForward,
    raster: &[f32],
    background: [f32; 3],
    setup: &RenderSetup,
) -> HostGrads {
    let n = splats.len();
    let k3 = splats.k * 3;
    let (half_w, half_h) = (setup.camera.width as f32 * 0.5, setup.camera.height as f32 * 0.5);
    // SH gradients are written in place, one K·3 chunk per splat; the rest is collected per splat.
    let mut sh = vec![0.0f32; n * k3];
    let per_splat: Vec<(ParamGrads, f32)> = sh
        .par_chunks_mut(k3)
        .enumerate()
        .map(|(i, d_sh)| {
            if fwd.radii[i] <= 0.0 {
                return (ParamGrads::default(), 0.0);
            }
            let g = ProjectedGrad::unpack(&raster[i * RASTER_GRAD_STRIDE..(i + 1) * RASTER_GRAD_STRIDE]);
            let pg = math::project_backward(&splats.params(i), setup, &g, d_sh);
            let probe = ((g.xy.x * half_w).powi(2) + (g.xy.y * half_h).powi(2)).sqrt();
            (pg, probe)
        })
        .collect();

    let mut out = HostGrads {
        means: Vec::with_capacity(n * 3),
        quats: Vec::with_capacity(n * 4),
        log_scales: Vec::with_capacity(n * 3),
        opacities: Vec::with_capacity(n),
        sh,
        background,
        probe: Vec::with_capacity(n),
    };
    for (pg, probe) in per_splat {
        out.means.extend_from_slice(&pg.mean.to_array());
        out.quats.extend_from_slice(&pg.quat);
        out.log_scales.extend_from_slice(&pg.log_scale.to_array());
        out.opacities.push(pg.logit_opacity);
        out.probe.push(probe);
    }
    out
}

/// Full CPU backward on host data.
pub fn backward_host(splats: &HostSplats, fwd: &HostForward, grad_image: &[f32], setup: &RenderSetup) -> HostGrads {
    let n = splats.len();
    let mut clock = std::time::Instant::now();
    let n_tiles = fwd.tile_offsets.len() - 1;
    let per_tile: Vec<(Vec<f32>, [f32; 3])> =
        (0..n_tiles).into_par_iter().map(|t| backward_tile(t, fwd, grad_image, splats.background, setup)).collect();

    stage("rasterize backward", &mut clock);
    let (raster, background) = reduce_per_splat(&per_tile, &fwd.tile_offsets, &fwd.isect_ids, n, RASTER_GRAD_STRIDE);

    stage("reduce", &mut clock);
    let out = project_backward_all(splats, fwd, &raster, background, setup);
    stage("project backward", &mut clock);
    out
}
