//! The wgpu renderer: our WGSL kernels in `shaders/`, launched through burn-wgpu's custom-kernel API.
//!
//! Forward: project (1 thread per splat) → prefix sum of tile counts → read back the intersection count (the one
//! host sync) → emit (tile, depth, id) keys → bitonic sort → tile offsets → rasterise (1 workgroup per tile).
//! Backward: rasterise backward (per-pixel replay with compare-and-swap float atomics) → project backward (1 thread
//! per splat); the background gradient is a reduction done with burn's own tensor ops.

mod backward;
mod forward;
mod kernel;

use burn::backend::tensor::FloatTensor;
use burn::backend::wgpu::CubeBackend;

use super::op::{RenderSetup, SplatGrads, SplatInputs, SplatOps, SplatState};

/// The compute client type of a CubeCL tensor.
pub(crate) type Client = cubecl::client::Client;

impl SplatOps for CubeBackend {
    fn splat_forward(inputs: SplatInputs<Self>, setup: RenderSetup) -> SplatState<Self> {
        forward::forward(inputs, &setup)
    }
    fn splat_backward(
        inputs: SplatInputs<Self>,
        state: SplatState<Self>,
        grad_image: FloatTensor<Self>,
        setup: RenderSetup,
    ) -> SplatGrads<Self> {
        backward::backward(inputs, state, grad_image, &setup)
    }
}
