//! The wgpu arm of softplus: `shaders/prior_softplus_forward.wgsl` and `prior_softplus_backward.wgsl`, one thread
//! per element, with the same log1p series as the host arm. Non-f32 tensors take the host path.

use burn::backend::tensor::FloatTensor;
use burn::backend::wgpu::{into_contiguous, CubeBackend, CubeTensor};
use burn::backend::TensorMetadata;
use burn::tensor::DType;
use cubecl::CubeDim;

use super::{host_backward, host_forward, SoftplusOps};
use crate::wgsl::{groups_1d, launch, tensor_like, upload_uniform, wgsl_uniform, WgslPass, F32, WG};

const COMMON: &str = include_str!("../../../shaders/prior_softplus_common.wgsl");
const FORWARD: &str = include_str!("../../../shaders/prior_softplus_forward.wgsl");
const BACKWARD: &str = include_str!("../../../shaders/prior_softplus_backward.wgsl");

wgsl_uniform! {
    /// Size of one call (`struct SoftplusInfo` in prior_softplus_common.wgsl).
    pub struct SoftplusInfo {
        /// Number of elements.
        pub n: u32,
        /// Unused; pads the struct to 16 bytes.
        pub pad0: u32,
        /// Unused; pads the struct to 16 bytes.
        pub pad1: u32,
        /// Unused; pads the struct to 16 bytes.
        pub pad2: u32,
    }
}

fn run(like: &CubeTensor, name: &'static str, body: &str, n: usize, buffers: Vec<cubecl::server::Handle>) {
    let pass = WgslPass::new(name, body, &[COMMON], CubeDim::new_1d(WG));
    launch(&like.client, pass, groups_1d(n), buffers);
}

fn info(like: &CubeTensor, n: usize) -> cubecl::server::Handle {
    upload_uniform(&like.client, &SoftplusInfo { n: n as u32, pad0: 0, pad1: 0, pad2: 0 })
}

fn output_like(like: &CubeTensor) -> CubeTensor {
    let shape = like.shape().to_vec();
    let n: usize = shape.iter().product();
    tensor_like(like, like.client.empty(n.max(1) * 4), shape, F32)
}

impl SoftplusOps for CubeBackend {
    fn softplus(x: FloatTensor<Self>) -> FloatTensor<Self> {
        if x.dtype() != DType::F32 {
            return host_forward::<Self>(x);
        }
        let x = into_contiguous(x);
        let n = x.shape().num_elements();
        let out = output_like(&x);
        let buffers = vec![x.handle.clone(), out.handle.clone(), info(&x, n)];
        run(&x, "prior_softplus_forward", FORWARD, n, buffers);
        out
    }

    fn softplus_backward(x: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
        if x.dtype() != DType::F32 || grad.dtype() != DType::F32 {
            return host_backward::<Self>(x, grad);
        }
        let (x, grad) = (into_contiguous(x), into_contiguous(grad));
        let n = x.shape().num_elements();
        let out = output_like(&x);
        let buffers = vec![x.handle.clone(), grad.handle.clone(), out.handle.clone(), info(&x, n)];
        run(&x, "prior_softplus_backward", BACKWARD, n, buffers);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softplus_info_mirrors_the_wgsl_struct() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/prior_softplus_common.wgsl");
        crate::wgsl::layout::assert_mirrors_wgsl::<SoftplusInfo>(path);
    }
}
