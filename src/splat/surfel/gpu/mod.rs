//! TEMPORARY
use burn::backend::tensor::FloatTensor;
use burn::backend::wgpu::CubeBackend;

use super::op::{SurfelGrads, SurfelInputs, SurfelOps, SurfelState};
use super::SurfelSetup;

impl SurfelOps for CubeBackend {
    fn surfel_forward(_inputs: SurfelInputs<Self>, _setup: SurfelSetup) -> SurfelState<Self> {
        unimplemented!()
    }
    fn surfel_backward(
        _inputs: SurfelInputs<Self>,
        _state: SurfelState<Self>,
        _grad_image: FloatTensor<Self>,
        _setup: SurfelSetup,
    ) -> SurfelGrads<Self> {
        unimplemented!()
    }
}
