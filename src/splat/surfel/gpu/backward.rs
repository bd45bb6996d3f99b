//! Host orchestration of the surfel backward passes (rasterise backward → project backward) and the background
//! gradient (the 3D renderer's reduction).

use burn::backend::tensor::FloatTensor;
use burn::backend::wgpu::{into_contiguous, CubeBackend, CubeTensor};
use cubecl::{CubeCount, CubeDim};

use super::forward::{contiguous, parameter_buffers, SURFEL_COMMON, SURFEL_PARAMS, SURFEL_TRACE};
use super::uniforms::{cam_params, splat_info, SurfelInfo};
use crate::splat::gpu::backward::background_grad;
use crate::splat::gpu::prelude::{one_d, COMMON, PARAMS};
use crate::splat::surfel::math::SURFEL_GRAD_STRIDE;
use crate::splat::surfel::op::{SurfelGrads, SurfelInputs, SurfelState};
use crate::splat::surfel::{SurfelSetup, SURFEL_CHANNELS};
use crate::wgsl::{groups_1d, launch, scratch, tensor_like, upload, upload_uniform, WgslPass, F32};

const RASTERIZE_BACKWARD: &str = include_str!("../../../../shaders/surfel_rasterize_backward.wgsl");
const PROJECT_BACKWARD: &str = include_str!("../../../../shaders/surfel_project_backward.wgsl");

/// A float tensor over a gradient buffer.
fn tensor(like: &CubeTensor, handle: cubecl::server::Handle, shape: Vec<usize>) -> CubeTensor {
    tensor_like(like, handle, shape, F32)
}

pub fn backward(
    inputs: SurfelInputs<CubeBackend>,
    state: SurfelState<CubeBackend>,
    grad_image: FloatTensor<CubeBackend>,
    setup: &SurfelSetup,
) -> SurfelGrads<CubeBackend> {
    let inputs = contiguous(inputs);
    let grad_image = into_contiguous(grad_image);
    let client = inputs.means.client.clone();
    let n = inputs.opacities.meta.shape().num_elements();
    let m = state.isect_ids.meta.shape().num_elements();
    let k = setup.sh_coeffs;
    let (w, h) = (setup.camera.width as usize, setup.camera.height as usize);
    let (gw, gh) = setup.tile_grid();
    let cam = upload_uniform(&client, &cam_params(setup));
    let info = upload_uniform(&client, &splat_info(setup, n, m, m.next_power_of_two()));
    let surfel = upload_uniform(&client, &SurfelInfo::new(setup));
    let prelude = [PARAMS, COMMON, SURFEL_PARAMS, SURFEL_COMMON];

    // 1. Rasterise backward into per-surfel gradients.
    let raster_grads = upload(&client, &vec![0u32; (n * SURFEL_GRAD_STRIDE).max(4)]);
    let raster = WgslPass::new("surfel_rasterize_backward", RASTERIZE_BACKWARD, &prelude, CubeDim::new_2d(16, 16));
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
            surfel.clone(),
            grad_image.handle.clone(),
            state.final_t.handle.clone(),
            state.dist_sums.handle.clone(),
            state.last.handle.clone(),
            state.median.handle.clone(),
            raster_grads.clone(),
        ],
    );

    // 2. Project backward into parameter gradients.
    let d_means = scratch(&client, n * 3);
    let d_quats = scratch(&client, n * 4);
    let d_log_scales = scratch(&client, n * 2);
    let d_opacities = scratch(&client, n);
    let d_sh = scratch(&client, n * k * 3);
    let jac_shape = inputs.jacobians.meta.shape().to_vec();
    let d_jacobians = if setup.jacobians {
        scratch(&client, n * 9)
    } else {
        upload(&client, &vec![0.0f32; jac_shape.iter().product::<usize>().max(4)])
    };
    let d_probe = scratch(&client, n);
    let project =
        WgslPass::new("surfel_project_backward", PROJECT_BACKWARD, &[&prelude[..], &[SURFEL_TRACE]].concat(), one_d());
    launch(
        &client,
        project,
        groups_1d(n),
        parameter_buffers(&inputs)
            .into_iter()
            .chain([cam, info, surfel, state.radii.handle.clone(), raster_grads])
            .chain([d_means.clone(), d_quats.clone(), d_log_scales.clone(), d_opacities.clone()])
            .chain([d_sh.clone(), d_jacobians.clone(), d_probe.clone()])
            .collect(),
    );

    let like = &inputs.means;
    let background = background_grad(state.final_t, grad_image, h, w, SURFEL_CHANNELS);
    SurfelGrads {
        means: tensor(like, d_means, vec![n, 3]),
        quats: tensor(like, d_quats, vec![n, 4]),
        log_scales: tensor(like, d_log_scales, vec![n, 2]),
        opacities: tensor(like, d_opacities, vec![n]),
        sh: tensor(like, d_sh, vec![n, k, 3]),
        jacobians: tensor(like, d_jacobians, jac_shape),
        background,
        probe: tensor(like, d_probe, vec![n]),
    }
}
