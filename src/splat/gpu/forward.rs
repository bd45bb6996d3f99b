//! Host orchestration of the forward passes (project → prefix sum → emit → sort → tile offsets → rasterise).

use burn::backend::wgpu::{into_contiguous, CubeBackend, CubeTensor};
use burn::tensor::Shape;
use cubecl::{CubeCount, CubeDim};

use super::kernel::{
    self, cam_params, groups_1d, info_params, launch, scratch, upload, WgslPass, COMMON, F32, I32, TRACE,
};
use crate::splat::math::PROJ_STRIDE;
use crate::splat::op::{RenderSetup, SplatInputs, SplatState};
use crate::splat::OUT_CHANNELS;

const PROJECT: &str = include_str!("../../../shaders/splat_project_forward.wgsl");
const PREFIX_SUM: &str = include_str!("../../../shaders/splat_prefix_sum.wgsl");
const EMIT: &str = include_str!("../../../shaders/splat_emit_intersections.wgsl");
const SORT_STEP: &str = include_str!("../../../shaders/splat_sort_step.wgsl");
const TILE_OFFSETS: &str = include_str!("../../../shaders/splat_tile_offsets.wgsl");
const RASTERIZE: &str = include_str!("../../../shaders/splat_rasterize_forward.wgsl");

fn one_d() -> CubeDim {
    CubeDim::new_1d(kernel::WG)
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

fn tensor(
    like: &CubeTensor,
    handle: cubecl::server::Handle,
    shape: Vec<usize>,
    dtype: burn::tensor::DType,
) -> CubeTensor {
    CubeTensor::new_contiguous(like.client.clone(), like.device.clone(), Shape::from(shape), handle, dtype)
}

/// The number of intersections, read back from the prefix sum's total.
fn read_total(client: &super::Client, total: cubecl::server::Handle) -> usize {
    let bytes = client.read_one(total).expect("read the intersection count");
    u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) as usize
}

pub fn forward(inputs: SplatInputs<CubeBackend>, setup: &RenderSetup) -> SplatState<CubeBackend> {
    let inputs = contiguous(inputs);
    let client = inputs.means.client.clone();
    let n = inputs.opacities.meta.shape().num_elements();
    let (w, h) = (setup.camera.width as usize, setup.camera.height as usize);
    let (gw, gh) = setup.tile_grid();
    let n_tiles = (gw * gh) as usize;
    let cam = upload(&client, &cam_params(setup));
    let info0 = upload(&client, &info_params(setup, n, 0, 0));

    // 1. Project.
    let projected = scratch(&client, n * PROJ_STRIDE);
    let radii = scratch(&client, n);
    let rects = scratch(&client, n * 4);
    let counts = scratch(&client, n);
    let project = WgslPass::new("splat_project_forward", PROJECT, &[COMMON, TRACE], one_d());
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
    let offsets = scratch(&client, n + 1);
    let total = scratch(&client, 1);
    let prefix = WgslPass::new("splat_prefix_sum", PREFIX_SUM, &[], one_d());
    launch(&client, prefix, CubeCount::Static(1, 1, 1), vec![counts, offsets.clone(), info0, total.clone()]);
    let m = read_total(&client, total);
    let sort_size = m.next_power_of_two().max(1);
    let info = upload(&client, &info_params(setup, n, m, sort_size));

    // 3. Emit keys (and pad to the sort size).
    let key_tile = scratch(&client, sort_size);
    let key_depth = scratch(&client, sort_size);
    let key_id = scratch(&client, sort_size);
    let emit = WgslPass::new("splat_emit_intersections", EMIT, &[COMMON], one_d());
    launch(
        &client,
        emit,
        groups_1d(n.max(sort_size - m)),
        vec![
            projected.clone(),
            rects,
            offsets,
            info.clone(),
            key_tile.clone(),
            key_depth.clone(),
            key_id.clone(),
            cam.clone(),
        ],
    );

    // 4. Bitonic sort by (tile, depth, id).
    let mut k = 2usize;
    while k <= sort_size {
        let mut j = k / 2;
        while j > 0 {
            let step = upload(&client, &[k as u32, j as u32, sort_size as u32, 0]);
            let pass = WgslPass::new("splat_sort_step", SORT_STEP, &[], one_d());
            launch(
                &client,
                pass,
                groups_1d(sort_size),
                vec![key_tile.clone(), key_depth.clone(), key_id.clone(), step],
            );
            j /= 2;
        }
        k *= 2;
    }

    // 5. Tile offsets.
    let tile_offsets = scratch(&client, n_tiles + 1);
    let offsets_pass = WgslPass::new("splat_tile_offsets", TILE_OFFSETS, &[], one_d());
    launch(&client, offsets_pass, groups_1d(n_tiles + 1), vec![key_tile, info.clone(), tile_offsets.clone()]);

    // 6. Rasterise.
    let image = scratch(&client, w * h * OUT_CHANNELS);
    let final_t = scratch(&client, w * h);
    let last = scratch(&client, w * h);
    let raster = WgslPass::new("splat_rasterize_forward", RASTERIZE, &[COMMON], CubeDim::new_2d(16, 16));
    launch(
        &client,
        raster,
        CubeCount::Static(gw, gh, 1),
        vec![
            projected.clone(),
            key_id.clone(),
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
        image: tensor(like, image, vec![h, w, OUT_CHANNELS], F32),
        radii: tensor(like, radii, vec![n], F32),
        projected: tensor(like, projected, vec![n, PROJ_STRIDE], F32),
        isect_ids: tensor(like, key_id, vec![m], I32),
        tile_offsets: tensor(like, tile_offsets, vec![n_tiles + 1], I32),
        final_t: tensor(like, final_t, vec![h * w], F32),
        last: tensor(like, last, vec![h * w], I32),
    }
}
