//! Host orchestration of the forward passes (project → prefix sum → emit → sort → tile offsets → rasterise).

use burn::backend::wgpu::{into_contiguous, CubeBackend};
use cubecl::{CubeCount, CubeDim};

use super::prefix_sum::{exclusive_scan, read_total};
use super::prelude::{one_d, COMMON, PARAMS, TRACE};
use super::sort::{bitonic_sort, SortKeys};
use super::uniforms::{CamParams, SplatInfo};
use crate::splat::math::PROJ_STRIDE;
use crate::splat::op::{RenderSetup, SplatInputs, SplatState};
use crate::splat::OUT_CHANNELS;
use crate::wgsl::{groups_1d, launch, scratch, tensor_like, upload_uniform, WgslPass, F32, I32};

const PROJECT: &str = include_str!("../../../shaders/splat_project_forward.wgsl");
const EMIT: &str = include_str!("../../../shaders/splat_emit_intersections.wgsl");
const TILE_OFFSETS: &str = include_str!("../../../shaders/splat_tile_offsets.wgsl");
const RASTERIZE: &str = include_str!("../../../shaders/splat_rasterize_forward.wgsl");

/// Contiguous inputs, ready to bind.
pub(super) fn contiguous(inputs: SplatInputs<CubeBackend>) -> SplatInputs<CubeBackend> {
    SplatInputs {
        means: into_contiguous(inputs.means),
        quats: into_contiguous(inputs.quats),
        log_scales: into_contiguous(inputs.log_scales),
        opacities: into_contiguous(inputs.opacities),
        sh: into_contiguous(inputs.sh),
        background: into_contiguous(inputs.background),
        probe: inputs.probe,
    }
}

/// The buffers of the splat parameters, in the binding order of the projection passes.
pub(super) fn parameter_buffers(inputs: &SplatInputs<CubeBackend>) -> Vec<cubecl::server::Handle> {
    [&inputs.means, &inputs.quats, &inputs.log_scales, &inputs.opacities, &inputs.sh].map(|t| t.handle.clone()).to_vec()
}

pub fn forward(inputs: SplatInputs<CubeBackend>, setup: &RenderSetup) -> SplatState<CubeBackend> {
    let inputs = contiguous(inputs);
    let client = inputs.means.client.clone();
    let n = inputs.opacities.meta.shape().num_elements();
    let (w, h) = (setup.camera.width as usize, setup.camera.height as usize);
    let (gw, gh) = setup.tile_grid();
    let n_tiles = (gw * gh) as usize;
    let cam = upload_uniform(&client, &CamParams::new(setup));
    let info0 = upload_uniform(&client, &SplatInfo::new(setup, n, 0, 0));

    // 1. Project.
    let projected = scratch(&client, n * PROJ_STRIDE);
    let radii = scratch(&client, n);
    let rects = scratch(&client, n * 4);
    let counts = scratch(&client, n);
    let project = WgslPass::new("splat_project_forward", PROJECT, &[PARAMS, COMMON, TRACE], one_d());
    launch(
        &client,
        project,
        groups_1d(n),
        parameter_buffers(&inputs)
            .into_iter()
            .chain([cam.clone(), info0.clone(), projected.clone(), radii.clone(), rects.clone(), counts.clone()])
            .collect(),
    );

    // 2. Prefix sum and the intersection count.
    let (offsets, total) = exclusive_scan(&client, counts, n, info0);
    let m = read_total(&client, total);
    let sort_size = m.next_power_of_two().max(1);
    let info = upload_uniform(&client, &SplatInfo::new(setup, n, m, sort_size));

    // 3. Emit keys (and pad to the sort size).
    let keys = SortKeys {
        tile: scratch(&client, sort_size),
        depth: scratch(&client, sort_size),
        id: scratch(&client, sort_size),
    };
    let emit = WgslPass::new("splat_emit_intersections", EMIT, &[PARAMS, COMMON], one_d());
    launch(
        &client,
        emit,
        groups_1d(n.max(sort_size - m)),
        vec![
            projected.clone(),
            rects,
            offsets,
            info.clone(),
            keys.tile.clone(),
            keys.depth.clone(),
            keys.id.clone(),
            cam.clone(),
        ],
    );

    // 4. Bitonic sort by (tile, depth, id).
    bitonic_sort(&client, &keys, sort_size);

    // 5. Tile offsets.
    let tile_offsets = scratch(&client, n_tiles + 1);
    let offsets_pass = WgslPass::new("splat_tile_offsets", TILE_OFFSETS, &[PARAMS], one_d());
    launch(&client, offsets_pass, groups_1d(n_tiles + 1), vec![keys.tile, info.clone(), tile_offsets.clone()]);

    // 6. Rasterise.
    let image = scratch(&client, w * h * OUT_CHANNELS);
    let final_t = scratch(&client, w * h);
    let last = scratch(&client, w * h);
    let raster = WgslPass::new("splat_rasterize_forward", RASTERIZE, &[PARAMS, COMMON], CubeDim::new_2d(16, 16));
    launch(
        &client,
        raster,
        CubeCount::Static(gw, gh, 1),
        vec![
            projected.clone(),
            keys.id.clone(),
            tile_offsets.clone(),
            inputs.background.handle.clone(),
            cam,
            info,
            image.clone(),
            final_t.clone(),
            last.clone(),
        ],
    );

    let like = &inputs.means;
    SplatState {
        image: tensor_like(like, image, vec![h, w, OUT_CHANNELS], F32),
        radii: tensor_like(like, radii, vec![n], F32),
        projected: tensor_like(like, projected, vec![n, PROJ_STRIDE], F32),
        isect_ids: tensor_like(like, keys.id, vec![m], I32),
        tile_offsets: tensor_like(like, tile_offsets, vec![n_tiles + 1], I32),
        final_t: tensor_like(like, final_t, vec![h * w], F32),
        last: tensor_like(like, last, vec![h * w], I32),
    }
}
