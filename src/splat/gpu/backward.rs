//! Host orchestration of the backward passes (rasterise backward → project backward) and the background gradient.

use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::wgpu::{into_contiguous, CubeBackend, CubeTensor};
use burn::tensor::Shape;
use cubecl::{CubeCount, CubeDim};

use super::forward::{contiguous, parameter_buffers};
use super::prelude::{one_d, COMMON, PARAMS, TRACE};
use super::uniforms::{CamParams, SplatInfo};
use crate::splat::math::RASTER_GRAD_STRIDE;
use crate::splat::op::{RenderSetup, SplatGrads, SplatInputs, SplatState};
use crate::splat::OUT_CHANNELS;
use crate::wgsl::{groups_1d, launch, scratch, tensor_like, upload, upload_uniform, WgslPass, F32};

const RASTERIZE_BACKWARD: &str = include_str!("../../../shaders/splat_rasterize_backward.wgsl");
const PROJECT_BACKWARD: &str = include_str!("../../../shaders/splat_project_backward.wgsl");

/// A float tensor over a gradient buffer.
fn tensor(like: &CubeTensor, handle: cubecl::server::Handle, shape: Vec<usize>) -> CubeTensor {
    tensor_like(like, handle, shape, F32)
}

/// ∂L/∂bg_c = Σ_pixels T_final · ∂L/∂rgb_c, with burn's tensor ops; `channels` per pixel in `grad_image`, rgb
/// first.
pub(crate) fn background_grad(
    final_t: CubeTensor,
    grad_image: CubeTensor,
    h: usize,
    w: usize,
    channels: usize,
) -> FloatTensor<CubeBackend> {
    let t = CubeBackend::float_reshape(final_t, Shape::from(vec![h * w, 1]));
    let g = CubeBackend::float_reshape(grad_image, Shape::from(vec![h * w, channels]));
    let g_rgb = CubeBackend::float_slice(g, &[burn::tensor::Slice::from(0..h * w), burn::tensor::Slice::from(0..3)]);
    let weighted = CubeBackend::float_mul(g_rgb, t);
    let summed = CubeBackend::float_sum_dim(weighted, 0);
    CubeBackend::float_reshape(summed, Shape::from(vec![3]))
}

pub fn backward(
    inputs: SplatInputs<CubeBackend>,
    state: SplatState<CubeBackend>,
    grad_image: FloatTensor<CubeBackend>,
    setup: &RenderSetup,
) -> SplatGrads<CubeBackend> {
    let inputs = contiguous(inputs);
    let grad_image = into_contiguous(grad_image);
    let client = inputs.means.client.clone();
    let n = inputs.opacities.meta.shape().num_elements();
    let m = state.isect_ids.meta.shape().num_elements();
    let k = setup.sh_coeffs;
    let (w, h) = (setup.camera.width as usize, setup.camera.height as usize);
    let (gw, gh) = setup.tile_grid();
    let cam = upload_uniform(&client, &CamParams::new(setup));
    let info = upload_uniform(&client, &SplatInfo::new(setup, n, m, m.next_power_of_two()));

    // 1. Rasterise backward into per-splat screen-space gradients.
    let raster_grads = upload(&client, &vec![0u32; (n * RASTER_GRAD_STRIDE).max(4)]);
    let raster =
        WgslPass::new("splat_rasterize_backward", RASTERIZE_BACKWARD, &[PARAMS, COMMON], CubeDim::new_2d(16, 16));
    launch(
        &client,
        raster,
        CubeCount::Static(gw, gh, 1),
        vec![
            state.projected.handle.clone(),
            state.isect_ids.handle.clone(),
            state.tile_offsets.handle.clone(),
            inputs.background.handle.clone(),
            cam.clone(),
            info.clone(),
            grad_image.handle.clone(),
            state.final_t.handle.clone(),
            state.last.handle.clone(),
            raster_grads.clone(),
        ],
    );

    // 2. Project backward into parameter gradients.
    let d_means = scratch(&client, n * 3);
    let d_quats = scratch(&client, n * 4);
    let d_log_scales = scratch(&client, n * 3);
    let d_opacities = scratch(&client, n);
    let d_sh = scratch(&client, n * k * 3);
    let d_probe = scratch(&client, n);
    let project = WgslPass::new("splat_project_backward", PROJECT_BACKWARD, &[PARAMS, COMMON, TRACE], one_d());
    launch(
        &client,
        project,
        groups_1d(n),
        parameter_buffers(&inputs)
            .into_iter()
            .chain([cam, info, state.radii.handle.clone(), raster_grads])
            .chain([d_means.clone(), d_quats.clone(), d_log_scales.clone(), d_opacities.clone()])
            .chain([d_sh.clone(), d_probe.clone()])
            .collect(),
    );

    let like = &inputs.means;
    let background = background_grad(state.final_t, grad_image, h, w, OUT_CHANNELS);
    SplatGrads {
        means: tensor(like, d_means, vec![n, 3]),
        quats: tensor(like, d_quats, vec![n, 4]),
        log_scales: tensor(like, d_log_scales, vec![n, 3]),
        opacities: tensor(like, d_opacities, vec![n]),
        sh: tensor(like, d_sh, vec![n, k, 3]),
        background,
        probe: tensor(like, d_probe, vec![n]),
    }
}
