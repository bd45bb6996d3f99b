//! The surfel op on a burn CPU backend (flex, ndarray): reads the input tensors into host memory, runs the host
//! forward or backward, and wraps the results as tensors again (with the 3D renderer's tensor helpers).

use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, TensorMetadata};

use super::backward::surfel_backward_host;
use super::forward::surfel_forward_host;
use super::host::{HostSurfelForward, HostSurfels};
use crate::splat::cpu::backend::{floats, ints, read_floats, read_ints};
use crate::splat::cpu::stage;
use crate::splat::surfel::math::SURFEL_STRIDE;
use crate::splat::surfel::op::{SurfelGrads, SurfelInputs, SurfelState};
use crate::splat::surfel::{SurfelSetup, SURFEL_CHANNELS};

/// Reads the op inputs into host memory.
pub fn read_surfel_inputs<B: Backend>(inputs: SurfelInputs<B>, setup: &SurfelSetup) -> HostSurfels {
    let bg = read_floats::<B>(inputs.background);
    HostSurfels {
        means: read_floats::<B>(inputs.means),
        quats: read_floats::<B>(inputs.quats),
        log_scales: read_floats::<B>(inputs.log_scales),
        opacities: read_floats::<B>(inputs.opacities),
        sh: read_floats::<B>(inputs.sh),
        jacobians: setup.jacobians.then(|| read_floats::<B>(inputs.jacobians)),
        background: [bg[0], bg[1], bg[2]],
        k: setup.sh_coeffs,
    }
}

/// The op's forward on a CPU backend.
pub fn forward<B: Backend>(inputs: SurfelInputs<B>, setup: &SurfelSetup) -> SurfelState<B> {
    let device = inputs.means.device();
    let mut clock = std::time::Instant::now();
    let host = read_surfel_inputs::<B>(inputs, setup);
    stage("surfel read inputs", &mut clock);
    let f = surfel_forward_host(&host, setup);
    let (w, h) = (setup.camera.width as usize, setup.camera.height as usize);
    let n = host.len();
    let state = SurfelState {
        image: floats::<B>(f.image, vec![h, w, SURFEL_CHANNELS], &device),
        radii: floats::<B>(f.radii, vec![n], &device),
        projected: floats::<B>(f.projected, vec![n, SURFEL_STRIDE], &device),
        isect_ids: ints::<B>(f.isect_ids, &device),
        tile_offsets: ints::<B>(f.tile_offsets, &device),
        final_t: floats::<B>(f.final_t, vec![h * w], &device),
        dist_sums: floats::<B>(f.dist_sums, vec![h * w * 2], &device),
        last: ints::<B>(f.last, &device),
        median: ints::<B>(f.median, &device),
    };
    stage("surfel write outputs", &mut clock);
    state
}

/// The op's backward on a CPU backend.
pub fn backward<B: Backend>(
    inputs: SurfelInputs<B>,
    state: SurfelState<B>,
    grad_image: FloatTensor<B>,
    setup: &SurfelSetup,
) -> SurfelGrads<B> {
    let device = inputs.means.device();
    let jac_shape = inputs.jacobians.shape().to_vec();
    let host = read_surfel_inputs::<B>(inputs, setup);
    let fwd = HostSurfelForward {
        image: Vec::new(),
        radii: read_floats::<B>(state.radii),
        projected: read_floats::<B>(state.projected),
        isect_ids: read_ints::<B>(state.isect_ids),
        tile_offsets: read_ints::<B>(state.tile_offsets),
        final_t: read_floats::<B>(state.final_t),
        dist_sums: read_floats::<B>(state.dist_sums),
        last: read_ints::<B>(state.last),
        median: read_ints::<B>(state.median),
    };
    let grad_image = read_floats::<B>(grad_image);
    let g = surfel_backward_host(&host, &fwd, &grad_image, setup);
    let n = host.len();
    let jacobians = if setup.jacobians { g.jacobians } else { vec![0.0; jac_shape.iter().product()] };
    SurfelGrads {
        means: floats::<B>(g.means, vec![n, 3], &device),
        quats: floats::<B>(g.quats, vec![n, 4], &device),
        log_scales: floats::<B>(g.log_scales, vec![n, 2], &device),
        opacities: floats::<B>(g.opacities, vec![n], &device),
        sh: floats::<B>(g.sh, vec![n, host.k, 3], &device),
        jacobians: floats::<B>(jacobians, jac_shape, &device),
        background: floats::<B>(g.background.to_vec(), vec![3], &device),
        probe: floats::<B>(g.probe, vec![n], &device),
    }
}
