//! The wgpu arm of the tri-grid op: three WGSL passes in `shaders/prior_trigrid_*.wgsl`.
//!
//! Forward: one thread per (point, channel) gathers the 3 × 8 corners (consecutive threads take consecutive points of
//! one channel, so neighbouring threads read neighbouring voxels). Backward to the planes: the same threads scatter
//! weight·gradient with compare-and-swap float atomics (WGSL has no native float atomics). Backward to the
//! coordinates: one thread per point, no atomics. Non-f32 tensors take the host path.

use burn::backend::tensor::FloatTensor;
use burn::backend::wgpu::{into_contiguous, CubeBackend, CubeTensor, KernelSource, SourceKernel, SourceTemplate};
use burn::backend::TensorMetadata;
use burn::tensor::DType;
use burn::tensor::Shape;
use cubecl::{prelude::KernelId, server::KernelArguments, CubeCount, CubeDim};

use super::trigrid::{host_backward, host_forward, GridDims, TrigridOps};

const COMMON: &str = include_str!("../../shaders/prior_trigrid_common.wgsl");
const FORWARD: &str = include_str!("../../shaders/prior_trigrid_forward.wgsl");
const BACKWARD_PLANES: &str = include_str!("../../shaders/prior_trigrid_backward_planes.wgsl");
const BACKWARD_COORDS: &str = include_str!("../../shaders/prior_trigrid_backward_coords.wgsl");
const WG: u32 = 256;

/// One WGSL pass (the common prelude + its body).
#[derive(Debug, Clone)]
struct Pass {
    name: &'static str,
    body: &'static str,
}

impl KernelSource for Pass {
    fn source(&self) -> SourceTemplate {
        SourceTemplate::new(format!("{COMMON}\n{}", self.body))
    }
    fn id(&self) -> KernelId {
        KernelId::new::<Self>().info(self.name)
    }
    fn lang(&self) -> &'static str {
        "wgsl"
    }
}

fn groups(threads: usize) -> CubeCount {
    let g = (threads as u32).div_ceil(WG).max(1);
    let x = g.min(65535);
    CubeCount::Static(x, g.div_ceil(x), 1)
}

fn launch(like: &CubeTensor, pass: Pass, threads: usize, buffers: Vec<cubecl::server::Handle>) {
    let cube_dim = CubeDim::new_1d(WG);
    like.client.launch(
        Box::new(SourceKernel::new(pass, cube_dim)),
        groups(threads),
        KernelArguments::new().with_buffers(buffers.into_iter().map(|h| h.binding()).collect()),
    );
}

fn info(like: &CubeTensor, d: &GridDims) -> cubecl::server::Handle {
    let v = [d.n, d.c, d.d, d.h, d.w, d.m, 0, 0].map(|x| x as u32);
    like.client.create_from_slice(bytemuck::cast_slice(&v))
}

fn output(like: &CubeTensor, shape: Vec<usize>, zeroed: bool) -> CubeTensor {
    let n: usize = shape.iter().product();
    let handle = if zeroed {
        like.client.create_from_slice(bytemuck::cast_slice(&vec![0f32; n.max(1)]))
    } else {
        like.client.empty(n.max(1) * 4)
    };
    CubeTensor::new_contiguous(like.client.clone(), like.device.clone(), Shape::from(shape), handle, DType::F32)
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
        let pass = Pass { name: "prior_trigrid_forward", body: FORWARD };
        let buffers = vec![planes.handle.clone(), coords.handle.clone(), out.handle.clone(), info(&planes, &dims)];
        launch(&planes, pass, dims.n * dims.m * dims.c, buffers);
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
        let gplanes = output(&planes, planes.shape().to_vec(), true);
        let gcoords = output(&planes, coords.shape().to_vec(), false);
        let inf = info(&planes, &dims);
        let pass = Pass { name: "prior_trigrid_backward_planes", body: BACKWARD_PLANES };
        let buffers = vec![coords.handle.clone(), grad.handle.clone(), gplanes.handle.clone(), inf.clone()];
        launch(&planes, pass, dims.n * dims.m * dims.c, buffers);
        let pass = Pass { name: "prior_trigrid_backward_coords", body: BACKWARD_COORDS };
        let buffers =
            vec![planes.handle.clone(), coords.handle.clone(), grad.handle.clone(), gcoords.handle.clone(), inf];
        launch(&planes, pass, dims.n * dims.m, buffers);
        (gplanes, gcoords)
    }
}
