//! The overlap-add of a transposed convolution as one differentiable op: per-tap products [N, C, k·k, H·W] are
//! added into the image at stride `stride`, so that StyleGAN2's ×2 up-sampling convolution is one matrix product
//! of the weights with the input (taps × channels by channels × pixels) followed by this op.
//!
//! Written as a convolution over the zero-inserted input ([`super::im2col`] with stride 2), three quarters of the
//! columns are zeros and the matrix product does four times the work; here the product has the input's own
//! pixels and the scatter is a few additions per output value. The backward is the strided gather. The CPU layers
//! use it; wgpu keeps burn's transposed convolution, and the op's wgpu arm is the host path (read back, compute,
//! upload), kept only so the op is defined on every backend.

// burn-ndarray is deprecated upstream; the design keeps it selectable, so its backend is named here on purpose.
#![allow(deprecated)]

pub mod host;

use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff,
};
use burn::backend::{backend_extension, tensor::FloatTensor, Dispatch, TensorMetadata};
use burn::prelude::*;

pub use host::Spread;

use super::host_op::{constant_output, read_host, write_host};

/// The overlap-add op on every backend.
#[allow(deprecated)]
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait OverlapAddOps: burn::backend::Backend {
    /// Products [N, C, k·k, H·W] → image [N, C, OH, OW] for the geometry `g`.
    fn overlap_add(taps: FloatTensor<Self>, g: Spread) -> FloatTensor<Self>;
    /// Image gradient [N, C, OH, OW] → product gradients [N, C, k·k, H·W].
    fn overlap_add_backward(grad: FloatTensor<Self>, g: Spread) -> FloatTensor<Self>;
}

/// Adds the products `taps` [N, C, k·k, h·w] of a k × k window over an h × w input into the image
/// [N, C, (h − 1)·stride + k, (w − 1)·stride + k]: tap (ty, tx) of sample (iy, ix) lands at
/// (iy·stride + ty, ix·stride + tx).
///
/// # Panics
/// If `taps` is not [N, C, k·k, h·w].
pub fn overlap_add(taps: Tensor<4>, [h, w]: [usize; 2], k: usize, stride: usize) -> Tensor<4> {
    let [n, c, kk, hw] = taps.dims();
    assert!(kk == k * k && hw == h * w, "overlap-add products must be [N, C, k·k, h·w]");
    let g = Spread { n, c, h, w, k, stride: stride.max(1) };
    Tensor::from_dispatch(Dispatch::overlap_add(taps.into_dispatch(), g))
}

fn host_forward<B: burn::backend::Backend>(taps: FloatTensor<B>, g: Spread) -> FloatTensor<B> {
    let device = taps.device();
    let (_, data) = read_host::<B>(taps);
    write_host::<B>(host::forward(&data, g), vec![g.n, g.c, g.out_h(), g.out_w()], &device)
}

fn host_backward<B: burn::backend::Backend>(grad: FloatTensor<B>, g: Spread) -> FloatTensor<B> {
    let device = grad.device();
    let (_, data) = read_host::<B>(grad);
    write_host::<B>(host::backward(&data, g), vec![g.n, g.c, g.k * g.k, g.h * g.w], &device)
}

/// The host arm of the op on a backend.
macro_rules! host_arm {
    ($backend:ty) => {
        impl OverlapAddOps for $backend {
            fn overlap_add(taps: FloatTensor<Self>, g: Spread) -> FloatTensor<Self> {
                host_forward::<Self>(taps, g)
            }
            fn overlap_add_backward(grad: FloatTensor<Self>, g: Spread) -> FloatTensor<Self> {
                host_backward::<Self>(grad, g)
            }
        }
    };
}

host_arm!(burn::backend::Flex);
host_arm!(burn::backend::NdArray);
host_arm!(burn::backend::wgpu::CubeBackend);

impl<B: OverlapAddOps, C: CheckpointStrategy> OverlapAddOps for Autodiff<B, C> {
    fn overlap_add(taps: FloatTensor<Self>, g: Spread) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct OverlapAddBackward;
        impl<B: OverlapAddOps> Backward<B, 1> for OverlapAddBackward {
            type State = Spread;
            fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _c: &mut Checkpointer) {
                let [parent] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                if let Some(node) = parent {
                    grads.register::<B>(node.id, B::overlap_add_backward(grad, ops.state));
                }
            }
        }
        let (taps, guard) = taps.into_parts();
        match OverlapAddBackward.prepare::<C>([guard]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(g, B::overlap_add(taps, g)),
            OpsKind::UnTracked(prep) => prep.finish(B::overlap_add(taps, g)),
        }
    }

    fn overlap_add_backward(grad: FloatTensor<Self>, g: Spread) -> FloatTensor<Self> {
        let (grad, guard) = grad.into_parts();
        constant_output::<B, C>(guard, B::overlap_add_backward(grad, g))
    }
}
