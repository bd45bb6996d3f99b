//! Host orchestration of the forward passes (project → prefix sum → emit → sort → tile offsets → rasterise); the
//! middle four are [`bin_and_sort`], which the surfel renderer shares.

use burn::backend::wgpu::{into_contiguous, CubeBackend};
use cubecl::{CubeCount, CubeDim};

use super::prefix_sum::{exclusive_scan, read_total};
use super::prelude::{one_d, BIN, COMMON, PARAMS, TRACE};
use super::sort::{bitonic_sort, SortKeys};
use super::uniforms::{CamParams, SplatInfo};
use crate::splat::math::PROJ_STRIDE;
use crate::splat::op::{RenderSetup, SplatInputs, SplatState};
use crate::splat::OUT_CHANNELS;
use crate::wgsl::{groups_1d, launch, scratch, tensor_like, upload_uniform, Client, WgslPass, F32, I32};
use cubecl::server::Handle;

const PROJECT: &str = include_str!("../../../shaders/splat_project_forward.wgsl");
/// The shared emit pass (with a primitive's tile test prepended, see [`bin_and_sort`]).
pub(crate) const EMIT: &str = include_str!("../../../shaders/splat_emit_intersections.wgsl");
const TILE_OFFSETS: &str = include_str!("../../../shaders/splat_tile_offsets.wgsl");
const RASTERIZE: &str = include_str!("../../../shaders/splat_rasterize_forward.wgsl");

/// What the shared passes 2–5 of a forward leave: the sorted keys, the tile offsets, the parameter block with the
/// intersection count, and that count.
pub(crate) struct Binned {
    /// The sorted (tile, depth, id) keys; `id` holds the splat index of each intersection.
    pub(crate) keys: SortKeys,
    /// Start of each tile's range, tiles + 1 entries.
    pub(crate) tile_offsets: Handle,
    /// `make_info(m, sort_size)` uploaded.
    pub(crate) info: Handle,
    /// Number of intersections M.
    pub(crate) m: usize,
}

/// Passes 2–5 of a forward, shared by the 3D and the surfel renderer: the exclusive prefix sum of the per-splat
/// tile counts, the one read-back of the intersection count M, the primitive's `emit` pass (the shared
/// `splat_emit_intersections.wgsl` with the primitive's tile test prepended, bound to
/// `[projected, rects, offsets, info, key_tile, key_depth, key_id, cam]`), the bitonic sort and the tile offsets.
/// `bins` is `[projected, rects, counts]`; `info0` holds N; `make_info(m, sort_size)` the full parameter block.
pub(crate) fn bin_and_sort(
    client: &Client,
    bins: [Handle; 3],
    cam: Handle,
    n_tiles: usize,
    info0: Handle,
    make_info: &dyn Fn(usize, usize) -> SplatInfo,
    emit: WgslPass,
) -> Binned {
    let [projected, rects, counts] = bins;
    let n = make_info(0, 0).n as usize;
    let (offsets, total) = exclusive_scan(client, counts, n, info0);
    let m = read_total(client, total);
    let sort_size = m.next_power_of_two().max(1);
    let info = upload_uniform(client, &make_info(m, sort_size));

    // Emit keys (and pad to the sort size).
    let keys = SortKeys {
        tile: scratch(client, sort_size),
        depth: scratch(client, sort_size),
        id: scratch(client, sort_size),
    };
    launch(
        client,
        emit,
        groups_1d(n.max(sort_size - m)),
        vec![projected, rects, offsets, info.clone(), keys.tile.clone(), keys.depth.clone(), keys.id.clone(), cam],
    );

    // Bitonic sort by (tile, depth, id).
    bitonic_sort(client, &keys, sort_size);

    // Tile offsets.
    let tile_offsets = scratch(client, n_tiles + 1);
    let offsets_pass = WgslPass::new("splat_tile_offsets", TILE_OFFSETS, &[PARAMS], one_d());
    launch(client, offsets_pass, groups_1d(n_tiles + 1), vec![keys.tile.clone(), info.clone(), tile_offsets.clone()]);
    Binned { keys, tile_offsets, info, m }
}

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

    // 2–5. Prefix sum, intersection count, keys, sort, tile offsets.
    let emit = WgslPass::new("splat_emit_intersections", EMIT, &[PARAMS, COMMON, BIN], one_d());
    let make_info = |m: usize, sort_size: usize| SplatInfo::new(setup, n, m, sort_size);
    let binned =
        bin_and_sort(&client, [projected.clone(), rects, counts], cam.clone(), n_tiles, info0, &make_info, emit);
    let (keys, tile_offsets, info, m) = (binned.keys, binned.tile_offsets, binned.info, binned.m);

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
