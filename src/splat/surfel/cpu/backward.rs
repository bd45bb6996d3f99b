//! The CPU surfel backward on host data: the per-tile replay, the shared per-splat reduction in intersection order
//! (so gradients do not depend on the thread count), then the projection backward of every surfel.

use glam::Vec3;
use rayon::prelude::*;

use super::host::{HostSurfelForward, HostSurfelGrads, HostSurfels};
use super::rasterize_backward::backward_tile;
use crate::splat::cpu::backward::reduce_per_splat;
use crate::splat::cpu::stage;
use crate::splat::surfel::math::{
    project_surfel_backward, SurfelParamGrads, SurfelProjectedGrad, SURFEL_GRAD_STRIDE, SURFEL_STRIDE,
};
use crate::splat::surfel::SurfelSetup;

/// Runs the projection backward of every rendered surfel on its reduced gradient `raster`; culled surfels get
/// zeros.
fn project_backward_all(
    splats: &HostSurfels,
    fwd: &HostSurfelForward,
    raster: &[f32],
    background: [f32; 3],
    setup: &SurfelSetup,
) -> HostSurfelGrads {
    let n = splats.len();
    let k3 = splats.k * 3;
    let (half_w, half_h) = (setup.camera.width as f32 * 0.5, setup.camera.height as f32 * 0.5);
    let mut sh = vec![0.0f32; n * k3];
    let per_splat: Vec<(SurfelParamGrads, f32)> = sh
        .par_chunks_mut(k3)
        .enumerate()
        .map(|(i, d_sh)| {
            if fwd.radii[i] <= 0.0 {
                return (SurfelParamGrads::default(), 0.0);
            }
            let g = SurfelProjectedGrad::unpack(&raster[i * SURFEL_GRAD_STRIDE..(i + 1) * SURFEL_GRAD_STRIDE]);
            let pg = project_surfel_backward(&splats.params(i), setup, &g, d_sh);
            let p = &fwd.projected[i * SURFEL_STRIDE..];
            let shift = g.translation(Vec3::new(p[6], p[7], p[8]));
            (pg, ((shift.x * half_w).powi(2) + (shift.y * half_h).powi(2)).sqrt())
        })
        .collect();
    let mut out = HostSurfelGrads {
        means: Vec::with_capacity(n * 3),
        quats: Vec::with_capacity(n * 4),
        log_scales: Vec::with_capacity(n * 2),
        opacities: Vec::with_capacity(n),
        sh,
        jacobians: Vec::with_capacity(if setup.jacobians { n * 9 } else { 0 }),
        background,
        probe: Vec::with_capacity(n),
    };
    for (pg, probe) in per_splat {
        out.means.extend_from_slice(&pg.mean.to_array());
        out.quats.extend_from_slice(&pg.quat);
        out.log_scales.extend_from_slice(&pg.log_scale.to_array());
        out.opacities.push(pg.logit_opacity);
        if setup.jacobians {
            out.jacobians.extend_from_slice(&pg.jacobian);
        }
        out.probe.push(probe);
    }
    out
}

/// Full CPU surfel backward on host data; `grad_image` is H·W·[`crate::splat::surfel::SURFEL_CHANNELS`].
pub fn surfel_backward_host(
    splats: &HostSurfels,
    fwd: &HostSurfelForward,
    grad_image: &[f32],
    setup: &SurfelSetup,
) -> HostSurfelGrads {
    let mut clock = std::time::Instant::now();
    let n_tiles = fwd.tile_offsets.len() - 1;
    let per_tile: Vec<(Vec<f32>, [f32; 3])> =
        (0..n_tiles).into_par_iter().map(|t| backward_tile(t, fwd, grad_image, splats.background, setup)).collect();
    stage("surfel rasterize backward", &mut clock);
    let (raster, background) =
        reduce_per_splat(&per_tile, &fwd.tile_offsets, &fwd.isect_ids, splats.len(), SURFEL_GRAD_STRIDE);
    stage("surfel reduce", &mut clock);
    let out = project_backward_all(splats, fwd, &raster, background, setup);
    stage("surfel project backward", &mut clock);
    out
}
