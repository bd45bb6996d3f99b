//! Host orchestration of the surfel forward passes: surfel project → the 3D renderer's shared binning
//! ([`bin_and_sort`]: prefix sum, count read-back, emit, sort, tile offsets) → surfel rasterise.

use burn::backend::wgpu::{into_contiguous, CubeBackend};
use cubecl::{CubeCount, CubeDim};

use super::uniforms::{cam_params, splat_info, SurfelInfo};
use crate::splat::gpu::forward::{bin_and_sort, EMIT};
use crate::splat::gpu::prelude::{one_d, COMMON, PARAMS};
use crate::splat::surfel::math::SURFEL_STRIDE;
use crate::splat::surfel::op::{SurfelInputs, SurfelState};
use crate::splat::surfel::{SurfelSetup, SURFEL_CHANNELS};
use crate::wgsl::{groups_1d, launch, scratch, tensor_like, upload_uniform, WgslPass, F32, I32};

pub(super) const SURFEL_PARAMS: &str = include_str!("../../../../shaders/surfel_params.wgsl");
pub(super) const SURFEL_COMMON: &str = include_str!("../../../../shaders/surfel_common.wgsl");
pub(super) const SURFEL_TRACE: &str = include_str!("../../../../shaders/surfel_trace.wgsl");
const SURFEL_BIN: &str = include_str!("../../../../shaders/surfel_bin.wgsl");
const PROJECT: &str = include_str!("../../../../shaders/surfel_project_forward.wgsl");
const RASTERIZE: &str = include_str!("../../../../shaders/surfel_rasterize_forward.wgsl");

/// Contiguous inputs, ready to bind.
pub(super) fn contiguous(inputs: SurfelInputs<CubeBackend>) -> SurfelInputs<CubeBackend> {
    SurfelInputs {
        means: into_contiguous(inputs.means),
        quats: into_contiguous(inputs.quats),
        log_scales: into_contiguous(inputs.log_scales),
        opacities: into_contiguous(inputs.opacities),
        sh: into_contiguous(inputs.sh),
        jacobians: into_contiguous(inputs.jacobians),
        background: into_contiguous(inputs.background),
        probe: inputs.probe,
    }
}

/// The buffers of the surfel parameters, in the binding order of the projection passes.
pub(super) fn parameter_buffers(inputs: &SurfelInputs<CubeBackend>) -> Vec<cubecl::server::Handle> {
    [&inputs.means, &inputs.quats, &inputs.log_scales, &inputs.opacities, &inputs.sh, &inputs.jacobians]
        .map(|t| t.handle.clone())
        .to_vec()
}

pub fn forward(inputs: SurfelInputs<CubeBackend>, setup: &SurfelSetup) -> SurfelState<CubeBackend> {
    let inputs = contiguous(inputs);
    let client = inputs.means.client.clone();
    let n = inputs.opacities.meta.shape().num_elements();
    let (w, h) = (setup.camera.width as usize, setup.camera.height as usize);
    let (gw, gh) = setup.tile_grid();
    let n_tiles = (gw * gh) as usize;
    let cam = upload_uniform(&client, &cam_params(setup));
    let info0 = upload_uniform(&client, &splat_info(setup, n, 0, 0));
    let surfel = upload_uniform(&client, &SurfelInfo::new(setup));

    // 1. Project.
    let projected = scratch(&client, n * SURFEL_STRIDE);
    let radii = scratch(&client, n);
    let rects = scratch(&client, n * 4);
    let counts = scratch(&client, n);
    let prelude = [PARAMS, COMMON, SURFEL_PARAMS, SURFEL_COMMON];
    let project = WgslPass::new("surfel_project_forward", PROJECT, &[&prelude[..], &[SURFEL_TRACE]].concat(), one_d());
    launch(
        &client,
        project,
        groups_1d(n),
        parameter_buffers(&inputs)
            .into_iter()
            .chain([cam.clone(), info0.clone(), surfel.clone()])
            .chain([projected.clone(), radii.clone(), rects.clone(), counts.clone()])
            .collect(),
    );

    // 2–5. The shared binning, with the surfels' tile test.
    let emit = WgslPass::new("surfel_emit_intersections", EMIT, &[&prelude[..], &[SURFEL_BIN]].concat(), one_d());
    let make_info = |m: usize, sort_size: usize| splat_info(setup, n, m, sort_size);
    let binned =
        bin_and_sort(&client, [projected.clone(), rects, counts], cam.clone(), n_tiles, info0, &make_info, emit);

    // 6. Rasterise.
    let image = scratch(&client, w * h * SURFEL_CHANNELS);
    let final_t = scratch(&client, w * h);
    let dist_sums = scratch(&client, w * h * 2);
    let last = scratch(&client, w * h);
    let median = scratch(&client, w * h);
    let raster = WgslPass::new("surfel_rasterize_forward", RASTERIZE, &prelude, CubeDim::new_2d(16, 16));
    launch(
        &client,
        raster,
        CubeCount::Static(gw, gh, 1),
        vec![
            projected.clone(),
            binned.keys.id.clone(),
            binned.tile_offsets.clone(),
            inputs.background.handle.clone(),
            cam,
            binned.info,
            surfel,
            image.clone(),
            final_t.clone(),
            dist_sums.clone(),
            last.clone(),
            median.clone(),
        ],
    );

    let like = &inputs.means;
    SurfelState {
        image: tensor_like(like, image, vec![h, w, SURFEL_CHANNELS], F32),
        radii: tensor_like(like, radii, vec![n], F32),
        projected: tensor_like(like, projected, vec![n, SURFEL_STRIDE], F32),
        isect_ids: tensor_like(like, binned.keys.id, vec![binned.m], I32),
        tile_offsets: tensor_like(like, binned.tile_offsets, vec![n_tiles + 1], I32),
        final_t: tensor_like(like, final_t, vec![h * w], F32),
        dist_sums: tensor_like(like, dist_sums, vec![h * w * 2], F32),
        last: tensor_like(like, last, vec![h * w], I32),
        median: tensor_like(like, median, vec![h * w], I32),
    }
}
