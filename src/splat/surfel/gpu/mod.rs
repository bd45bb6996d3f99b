//! The wgpu surfel renderer: the surfel kernels in `shaders/surfel_*.wgsl` on the 3D renderer's passes and
//! plumbing ([`crate::splat::gpu`], [`crate::wgsl`]).
//!
//! Forward: surfel project (1 thread per surfel) → the shared prefix sum, intersection count, emit pass (with
//! `surfel_bin.wgsl`'s tile test), bitonic sort and tile offsets → surfel rasterise (1 workgroup per tile).
//! Backward: surfel rasterise backward (per-pixel replay, compare-and-swap float atomics) → surfel project backward
//! (1 thread per surfel); the background gradient is the 3D renderer's tensor-op reduction.

mod backward;
mod forward;
mod uniforms;

use burn::backend::tensor::FloatTensor;
use burn::backend::wgpu::CubeBackend;

use super::op::{SurfelGrads, SurfelInputs, SurfelOps, SurfelState};
use super::SurfelSetup;

pub use uniforms::SurfelInfo;

impl SurfelOps for CubeBackend {
    fn surfel_forward(inputs: SurfelInputs<Self>, setup: SurfelSetup) -> SurfelState<Self> {
        forward::forward(inputs, &setup)
    }
    fn surfel_backward(
        inputs: SurfelInputs<Self>,
        state: SurfelState<Self>,
        grad_image: FloatTensor<Self>,
        setup: SurfelSetup,
    ) -> SurfelGrads<Self> {
        backward::backward(inputs, state, grad_image, &setup)
    }
}
