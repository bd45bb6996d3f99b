//! The wgpu renderer: our WGSL kernels in `shaders/`, launched through burn-wgpu's custom-kernel API
//! ([`crate::wgsl`]).
//!
//! Forward: project (1 thread per splat) → prefix sum of tile counts → read back the intersection count (the one
//! host sync) → emit (tile, depth, id) keys → bitonic sort → tile offsets → rasterise (1 workgroup per tile).
//! Backward: rasterise backward (per-pixel replay with compare-and-swap float atomics) → project backward (1 thread
//! per splat); the background gradient is a reduction done with burn's own tensor ops.
//!
//! `forward` and `backward` drive the passes; [`prefix_sum`] and [`sort`] are the two generic passes of the
//! forward, each also runnable alone on host data; `uniforms` holds the parameter blocks and `prelude` the shared
//! WGSL files.

pub(crate) mod backward;
pub(crate) mod forward;
pub mod prefix_sum;
pub(crate) mod prelude;
pub mod sort;
pub(crate) mod uniforms;

use burn::backend::tensor::FloatTensor;
use burn::backend::wgpu::CubeBackend;

use super::op::{RenderSetup, SplatGrads, SplatInputs, SplatOps, SplatState};

pub use prefix_sum::prefix_sum_on;
pub use sort::sort_keys_on;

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
