//! The wgpu arm of the tri-grid op: three WGSL passes in `shaders/prior_trigrid_*.wgsl`, launched through the
//! shared [`crate::wgsl`] module.
//!
//! Forward: one thread per (point, channel) gathers the 3 × 8 corners (consecutive threads take consecutive points of
//! one channel, so neighbouring threads read neighbouring voxels). Backward to the planes: the same threads scatter
//! weight·gradient with compare-and-swap float atomics (WGSL has no native float atomics). Backward to the
//! coordinates: one thread per point, no atomics. Non-f32 tensors take the host path.

use burn::backend::tensor::FloatTensor;
use burn::backend::wgpu::{into_contiguous, CubeBackend, CubeTensor};
use burn::backend::TensorMetadata;
use burn::tensor::DType;
use cubecl::server::Handle;
use cubecl::CubeDim;

use super::{host_backward, host_backward_planes, host_forward, GridDims, TrigridOps};
use crate::wgsl::{groups_1d, launch, tensor_like, upload, upload_uniform, wgsl_uniform, WgslPass, F32, WG};

const COMMON: &str = include_str!("../../../shaders/prior_trigrid_common.wgsl");
const FORWARD: &str = include_str!("../../../shaders/prior_trigrid_forward.wgsl");
const BACKWARD_PLANES: &str = include_str!("../../../shaders/prior_trigrid_backward_planes.wgsl");
const BACKWARD_COORDS: &str = include_str!("../../../shaders/prior_trigrid_backward_coords.wgsl");

wgsl_uniform! {
    /// Sizes of one call (`struct TrigridInfo` in prior_trigrid_common.wgsl): planes [n·3, c, d, h, w], coords
    /// [n, m, 3].
    pub struct TrigridInfo {
        /// Batch size.
        pub n: u32,
        /// Features per plane.
        pub c: u32,
        /// Depth of each plane volume.
        pub d: u32,
        /// Height of each plane volume.
        pub h: u32,
        /// Width of each plane volume.
        pub w: u32,
        /// Points per batch entry.
        pub m: u32,
        /// Unused; pads the struct to 32 bytes.
        pub pad0: u32,
        /// Unused; pads the struct to 32 bytes.
        pub pad1: u32,
    }
}

impl TrigridInfo {
    fn new(d: &GridDims) -> Self {
        let u = |x: usize| x as u32;
        Self { n: u(d.n), c: u(d.c), d: u(d.d), h: u(d.h), w: u(d.w), m: u(d.m), pad0: 0, pad1: 0 }
    }
}

/// One pass: the common prelude + its body, 256 threads per workgroup.
fn pass(name: &'static str, body: &str) -> WgslPass {
    WgslPass::new(name, body, &[COMMON], CubeDim::new_1d(WG))
}

/// Launches `pass` over `threads` threads on the client of `like`.
fn run(like: &CubeTensor, pass: WgslPass, threads: usize, buffers: Vec<Handle>) {
    launch(&like.client, pass, groups_1d(threads), buffers);
}

/// The `info` block of a call.
fn info(like: &CubeTensor, d: &GridDims) -> Handle {
    upload_uniform(&like.client, &TrigridInfo::new(d))
}

/// An f32 output tensor of `shape`, zero-filled when `zeroed` (the atomically accumulated gradient).
fn output(like: &CubeTensor, shape: Vec<usize>, zeroed: bool) -> CubeTensor {
    let n: usize = shape.iter().product();
    let handle = if zeroed { upload(&like.client, &vec![0f32; n.max(1)]) } else { like.client.empty(n.max(1) * 4) };
    tensor_like(like, handle, shape, F32)
}

fn all_f32(ts: &[&CubeTensor]) -> bool {
    ts.iter().all(|t| t.dtype() == DType::F32)
}

impl TrigridOps for CubeBackend {
    fn trigrid_sample(planes: FloatTensor<Self>, coords: FloatTensor<Self>) -> FloatTensor<Self> {
        if !all_f32(&[&planes, &coords]) {
            return host_forward::<Self>(planes, coords);
        }
        let (planes, coords) = (into_contiguous(planes), into_contiguous(coords));
        let dims = GridDims::from_shapes(planes.shape().as_slice(), coords.shape().as_slice());
        let out = output(&planes, vec![dims.n, dims.m, dims.c], false);
        let buffers = vec![planes.handle.clone(), coords.handle.clone(), out.handle.clone(), info(&planes, &dims)];
        run(&planes, pass("prior_trigrid_forward", FORWARD), dims.n * dims.m * dims.c, buffers);
        out
    }

    fn trigrid_sample_backward(
        planes: FloatTensor<Self>,
        coords: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        if !all_f32(&[&planes, &coords, &grad]) {
            return host_backward::<Self>(planes, coords, grad);
        }
        let (planes, coords, grad) = (into_contiguous(planes), into_contiguous(coords), into_contiguous(grad));
        let dims = GridDims::from_shapes(planes.shape().as_slice(), coords.shape().as_slice());
        let gplanes = plane_pass(&planes, &coords, &grad, &dims);
        let gcoords = output(&planes, coords.shape().to_vec(), false);
        let buffers = vec![
            planes.handle.clone(),
            coords.handle.clone(),
            grad.handle.clone(),
            gcoords.handle.clone(),
            info(&planes, &dims),
        ];
        run(&planes, pass("prior_trigrid_backward_coords", BACKWARD_COORDS), dims.n * dims.m, buffers);
        (gplanes, gcoords)
    }

    fn trigrid_sample_backward_planes(
        planes: FloatTensor<Self>,
        coords: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        if !all_f32(&[&planes, &coords, &grad]) {
            return host_backward_planes::<Self>(coords, grad, planes.shape().to_vec());
        }
        let (planes, coords, grad) = (into_contiguous(planes), into_contiguous(coords), into_contiguous(grad));
        let dims = GridDims::from_shapes(planes.shape().as_slice(), coords.shape().as_slice());
        plane_pass(&planes, &coords, &grad, &dims)
    }
}

/// The planes' gradient pass (atomic scatter of every sample's gradient into its corners).
fn plane_pass(planes: &CubeTensor, coords: &CubeTensor, grad: &CubeTensor, dims: &GridDims) -> CubeTensor {
    let gplanes = output(planes, planes.shape().to_vec(), true);
    let buffers = vec![coords.handle.clone(), grad.handle.clone(), gplanes.handle.clone(), info(planes, dims)];
    run(planes, pass("prior_trigrid_backward_planes", BACKWARD_PLANES), dims.n * dims.m * dims.c, buffers);
    gplanes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trigrid_info_mirrors_the_wgsl_struct() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/prior_trigrid_common.wgsl");
        crate::wgsl::layout::assert_mirrors_wgsl::<TrigridInfo>(path);
    }
}
