//! The op on a burn CPU backend (flex, ndarray): reads the input tensors into host memory, runs the host forward
//! or backward, and wraps the results as tensors again.

use burn::backend::tensor::{FloatTensor, IntTensor};
use burn::backend::{read_sync, Backend, TensorMetadata};
use burn::prelude::TensorData;

use super::backward::backward_host;
use super::forward::forward_host;
use super::host::{HostForward, HostSplats};
use super::stage;
use crate::splat::math::PROJ_STRIDE;
use crate::splat::op::{RenderSetup, SplatGrads, SplatInputs, SplatState};
use crate::splat::OUT_CHANNELS;

/// A float tensor's values as f32.
pub(crate) fn read_floats<B: Backend>(t: FloatTensor<B>) -> Vec<f32> {
    read_sync(B::float_into_data(t)).expect("read float tensor").try_into_vec_as::<f32>().expect("float data")
}

/// An int tensor's values as u32 (the index buffers are non-negative).
pub(crate) fn read_ints<B: Backend>(t: IntTensor<B>) -> Vec<u32> {
    let v = read_sync(B::int_into_data(t)).expect("read int tensor").try_into_vec_as::<i64>().expect("int data");
    v.into_iter().map(|x| x as u32).collect()
}

/// A float tensor of `shape` from host values.
pub(crate) fn floats<B: Backend>(
    v: Vec<f32>,
    shape: Vec<usize>,
    device: &burn::backend::tensor::Device<B>,
) -> FloatTensor<B> {
    B::float_from_data(TensorData::new(v, shape), device)
}

/// A one-dimensional int tensor from host indices.
pub(crate) fn ints<B: Backend>(v: Vec<u32>, device: &burn::backend::tensor::Device<B>) -> IntTensor<B> {
    let n = v.len();
    let v: Vec<i32> = v.into_iter().map(|x| x as i32).collect();
    B::int_from_data(TensorData::new(v, [n]), device)
}

/// Reads the op inputs into host memory.
pub fn read_inputs<B: Backend>(inputs: SplatInputs<B>, sh_coeffs: usize) -> HostSplats {
    let bg = read_floats::<B>(inputs.background);
    HostSplats {
        means: read_floats::<B>(inputs.means),
        quats: read_floats::<B>(inputs.quats),
        log_scales: read_floats::<B>(inputs.log_scales),
        opacities: read_floats::<B>(inputs.opacities),
        sh: read_floats::<B>(inputs.sh),
        background: [bg[0], bg[1], bg[2]],
        k: sh_coeffs,
    }
}

/// The op's forward on a CPU backend.
pub fn forward<B: Backend>(inputs: SplatInputs<B>, setup: &RenderSetup) -> SplatState<B> {
    let device = inputs.means.device();
    let mut clock = std::time::Instant::now();
    let host = read_inputs::<B>(inputs, setup.sh_coeffs);
    stage("read inputs", &mut clock);
    let f = forward_host(&host, setup);
    let (w, h) = (setup.camera.width as usize, setup.camera.height as usize);
    let n = host.len();
    let state = SplatState {
        image: floats::<B>(f.image, vec![h, w, OUT_CHANNELS], &device),
        radii: floats::<B>(f.radii, vec![n], &device),
        projected: floats::<B>(f.projected, vec![n, PROJ_STRIDE], &device),
        isect_ids: ints::<B>(f.isect_ids, &device),
        tile_offsets: ints::<B>(f.tile_offsets, &device),
        final_t: floats::<B>(f.final_t, vec![h * w], &device),
        last: ints::<B>(f.last, &device),
    };
    stage("write outputs", &mut clock);
    state
}

/// The op's backward on a CPU backend.
pub fn backward<B: Backend>(
    inputs: SplatInputs<B>,
    state: SplatState<B>,
    grad_image: FloatTensor<B>,
    setup: &RenderSetup,
) -> SplatGrads<B> {
    let device = inputs.means.device();
    let host = read_inputs::<B>(inputs, setup.sh_coeffs);
    let fwd = HostForward {
        image: Vec::new(),
        radii: read_floats::<B>(state.radii),
        projected: read_floats::<B>(state.projected),
        isect_ids: read_ints::<B>(state.isect_ids),
        tile_offsets: read_ints::<B>(state.tile_offsets),
        final_t: read_floats::<B>(state.final_t),
        last: read_ints::<B>(state.last),
    };
    let grad_image = read_floats::<B>(grad_image);
    let g = backward_host(&host, &fwd, &grad_image, setup);
    let n = host.len();
    SplatGrads {
        means: floats::<B>(g.means, vec![n, 3], &device),
        quats: floats::<B>(g.quats, vec![n, 4], &device),
        log_scales: floats::<B>(g.log_scales, vec![n, 3], &device),
        opacities: floats::<B>(g.opacities, vec![n], &device),
        sh: floats::<B>(g.sh, vec![n, host.k, 3], &device),
        background: floats::<B>(g.background.to_vec(), vec![3], &device),
        probe: floats::<B>(g.probe, vec![n], &device),
    }
}
