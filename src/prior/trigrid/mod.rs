//! Tri-grid sampling: PanoHead's 5-D trilinear `grid_sample` on three feature volumes, averaged over the planes, as
//! one differentiable burn op (CPU, WGSL, autodiff).
//!
//! The backbone's 288 channels are 3 planes × 32 features × depth 3 (channel = plane·96 + feature·3 + depth), i.e.
//! a [N·3, C, D, H, W] volume per plane. A point (x, y, z) in [−1, 1]³ (world coordinates × 2/box_warp) is projected
//! onto the planes keeping all three components, in grid_sample order (W, H, D): plane 0 → (x, y, z), plane 1 →
//! (x, z, y), plane 2 → (y, z, x). Each plane is sampled trilinearly with `align_corners = false`
//! (i = ((g + 1)·size − 1)/2) and zero padding (out-of-range corners contribute nothing, along depth too), and the
//! decoder's mean over the three planes is fused into the op: the output is [N, M, C].
//!
//! burn has no 3-D grid sample, so this is a `#[backend_extension]` op: CPU code for flex and ndarray (channels-last
//! copy of the volume, rayon over points; the backward scatters per plane), a WGSL kernel for wgpu (forward gather,
//! backward with compare-and-swap float atomics), and an `Autodiff` arm whose backward returns the gradients with
//! respect to the volume and the coordinates.

// burn-ndarray is deprecated upstream; the design keeps it selectable, so its backend is named here on purpose.
#![allow(deprecated)]

use burn::backend::{backend_extension, tensor::FloatTensor, Dispatch, TensorMetadata};
use burn::prelude::*;

mod gpu;
mod host;

/// The three projections (grid order W, H, D) as indices into (x, y, z).
pub const PLANE_AXES: [[usize; 3]; 3] = [[0, 1, 2], [0, 2, 1], [1, 2, 0]];

/// The tri-grid op each backend implements: host code for flex and ndarray, WGSL for wgpu, and an autodiff arm.
#[allow(deprecated)]
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait TrigridOps: burn::backend::Backend {
    /// planes [N·3, C, D, H, W], coords [N, M, 3] in [−1, 1] → mean plane features [N, M, C].
    fn trigrid_sample(planes: FloatTensor<Self>, coords: FloatTensor<Self>) -> FloatTensor<Self>;
    /// Gradients (d planes, d coords) for an output gradient [N, M, C].
    fn trigrid_sample_backward(
        planes: FloatTensor<Self>,
        coords: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);
    /// The planes' gradient alone, for samples at constant coordinates.
    fn trigrid_sample_backward_planes(
        planes: FloatTensor<Self>,
        coords: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
}

/// Samples the tri-grid: planes [N·3, C, D, H, W], coords [N, M, 3] (already scaled to [−1, 1]) → [N, M, C].
pub fn trigrid_sample(planes: Tensor<5>, coords: Tensor<3>) -> Tensor<3> {
    Tensor::from_dispatch(Dispatch::trigrid_sample(planes.into_dispatch(), coords.into_dispatch()))
}

/// Volume and point sizes of one call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GridDims {
    /// Batch size N (the planes hold N·3 volumes).
    pub n: usize,
    /// Features per plane C.
    pub c: usize,
    /// Depth D of each plane volume.
    pub d: usize,
    /// Height H of each plane volume.
    pub h: usize,
    /// Width W of each plane volume.
    pub w: usize,
    /// Points per batch entry M.
    pub m: usize,
}

impl GridDims {
    /// Sizes from the planes [N·3, C, D, H, W] and coords [N, M, 3] shapes.
    pub fn from_shapes(planes: &[usize], coords: &[usize]) -> Self {
        assert_eq!(planes.len(), 5, "trigrid planes must be [N*3, C, D, H, W]");
        assert_eq!(coords.len(), 3, "trigrid coords must be [N, M, 3]");
        assert_eq!(planes[0], coords[0] * 3, "planes batch must be 3 × coords batch");
        Self { n: coords[0], c: planes[1], d: planes[2], h: planes[3], w: planes[4], m: coords[1] }
    }
}

pub(crate) use super::host_op::{constant_output, read_host, write_host};
pub use host::{backward_host, forward_host, plane_gradient};

/// The host implementation for any backend (flex, ndarray; wgpu falls back to it only in tests of the fallback).
pub(crate) fn host_forward<B: burn::backend::Backend>(
    planes: FloatTensor<B>,
    coords: FloatTensor<B>,
) -> FloatTensor<B> {
    let device = planes.device();
    let (ps, pd) = read_host::<B>(planes);
    let (cs, cd) = read_host::<B>(coords);
    let dims = GridDims::from_shapes(&ps, &cs);
    write_host::<B>(forward_host(&pd, &cd, dims), vec![dims.n, dims.m, dims.c], &device)
}

/// Host backward for any backend.
pub(crate) fn host_backward<B: burn::backend::Backend>(
    planes: FloatTensor<B>,
    coords: FloatTensor<B>,
    grad: FloatTensor<B>,
) -> (FloatTensor<B>, FloatTensor<B>) {
    let device = planes.device();
    let (ps, pd) = read_host::<B>(planes);
    let (cs, cd) = read_host::<B>(coords);
    let (_, gd) = read_host::<B>(grad);
    let dims = GridDims::from_shapes(&ps, &cs);
    let (gp, gc) = backward_host(&pd, &cd, &gd, dims);
    (write_host::<B>(gp, ps, &device), write_host::<B>(gc, cs, &device))
}

/// Host backward of the planes alone (constant coordinates) for any backend.
pub(crate) fn host_backward_planes<B: burn::backend::Backend>(
    coords: FloatTensor<B>,
    grad: FloatTensor<B>,
    plane_shape: Vec<usize>,
) -> FloatTensor<B> {
    let device = coords.device();
    let (cs, cd) = read_host::<B>(coords);
    let (_, gd) = read_host::<B>(grad);
    let dims = GridDims::from_shapes(&plane_shape, &cs);
    write_host::<B>(plane_gradient(&cd, &gd, dims), plane_shape, &device)
}

/// The host arm of the op on a CPU backend.
macro_rules! host_arm {
    ($backend:ty) => {
        impl TrigridOps for $backend {
            fn trigrid_sample(planes: FloatTensor<Self>, coords: FloatTensor<Self>) -> FloatTensor<Self> {
                host_forward::<Self>(planes, coords)
            }
            fn trigrid_sample_backward(
                planes: FloatTensor<Self>,
                coords: FloatTensor<Self>,
                grad: FloatTensor<Self>,
            ) -> (FloatTensor<Self>, FloatTensor<Self>) {
                host_backward::<Self>(planes, coords, grad)
            }
            fn trigrid_sample_backward_planes(
                planes: FloatTensor<Self>,
                coords: FloatTensor<Self>,
                grad: FloatTensor<Self>,
            ) -> FloatTensor<Self> {
                host_backward_planes::<Self>(coords, grad, planes.shape().to_vec())
            }
        }
    };
}

host_arm!(burn::backend::Flex);
host_arm!(burn::backend::NdArray);

use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff,
};

impl<B: TrigridOps, C: CheckpointStrategy> TrigridOps for Autodiff<B, C> {
    fn trigrid_sample(planes: FloatTensor<Self>, coords: FloatTensor<Self>) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct TrigridBackward;
        impl<B: TrigridOps> Backward<B, 2> for TrigridBackward {
            type State = (FloatTensor<B>, FloatTensor<B>);
            fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _c: &mut Checkpointer) {
                let [node_planes, node_coords] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                let (planes, coords) = ops.state;
                match (node_planes, node_coords) {
                    // The renderer's case: rays are constants, so their gradient is not formed.
                    (Some(node), None) => {
                        grads.register::<B>(node.id, B::trigrid_sample_backward_planes(planes, coords, grad));
                    }
                    (node_planes, node_coords) => {
                        let (gp, gc) = B::trigrid_sample_backward(planes, coords, grad);
                        if let Some(node) = node_planes {
                            grads.register::<B>(node.id, gp);
                        }
                        if let Some(node) = node_coords {
                            grads.register::<B>(node.id, gc);
                        }
                    }
                }
            }
        }
        let (planes, gp) = planes.into_parts();
        let (coords, gc) = coords.into_parts();
        match TrigridBackward.prepare::<C>([gp, gc]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = B::trigrid_sample(planes.clone(), coords.clone());
                prep.finish((planes, coords), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::trigrid_sample(planes, coords)),
        }
    }

    fn trigrid_sample_backward(
        planes: FloatTensor<Self>,
        coords: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        // Second-order gradients are not supported: the results are constants of the graph.
        let (p, gp_guard) = planes.into_parts();
        let (c, gc_guard) = coords.into_parts();
        let (g, _) = grad.into_parts();
        let (gp, gc) = B::trigrid_sample_backward(p, c, g);
        (constant_output::<B, C>(gp_guard, gp), constant_output::<B, C>(gc_guard, gc))
    }

    fn trigrid_sample_backward_planes(
        planes: FloatTensor<Self>,
        coords: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (p, gp_guard) = planes.into_parts();
        let (c, _) = coords.into_parts();
        let (g, _) = grad.into_parts();
        constant_output::<B, C>(gp_guard, B::trigrid_sample_backward_planes(p, c, g))
    }
}
