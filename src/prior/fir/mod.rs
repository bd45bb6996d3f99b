//! StyleGAN2's FIR resampling (`upfirdn2d` with up = 1 or 2, down = 1) as one differentiable op on the CPU
//! backends.
//!
//! The generator filters with the 4 × 4 kernel [1, 3, 3, 1]ᵀ[1, 3, 3, 1] after every ×2 up-sampling convolution
//! and on the skip path's images. As burn convolutions those are grouped (depthwise) convolutions, whose backward
//! runs through a generic transposed convolution that takes 4–30× the forward on the CPU backends (2.1 ms against
//! 0.2 ms for 16 channels at 65², 18.5 ms against 0.56 ms for 128). Here the forward is a row-wise shifted sum and
//! the backward its exact adjoint ([`host`]), with the kernel a constant of the op (the filter is a buffer, not a
//! weight). wgpu keeps burn's convolutions; the op's wgpu arm is the host path, kept so it is defined everywhere.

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

pub use host::{Fir, MAX_TAPS};

use super::host_op::{constant_output, read_host, write_host};

/// The FIR op on every backend.
#[allow(deprecated)]
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait FirOps: burn::backend::Backend {
    /// x [N, C, H, W] → the filtered [N, C, OH, OW] of `g`.
    fn fir(x: FloatTensor<Self>, g: Fir) -> FloatTensor<Self>;
    /// Output gradient [N, C, OH, OW] → input gradient [N, C, H, W].
    fn fir_backward(grad: FloatTensor<Self>, g: Fir) -> FloatTensor<Self>;
}

/// `upfirdn2d(x, f, up, pad)` with the true-convolution filter `filter` [t, t] (host values) times `gain`:
/// `up − 1` zeros after each sample, `pad = [before, after]` zeros on both axes, then the filter.
///
/// # Panics
/// If the filter is not square or has more than [`MAX_TAPS`] taps a side.
pub fn upfirdn(x: Tensor<4>, filter: &[f32], taps: usize, gain: f32, up: usize, pad: [usize; 2]) -> Tensor<4> {
    assert!(taps <= MAX_TAPS && filter.len() == taps * taps, "FIR filter must be square with at most 8 taps");
    let [n, c, h, w] = x.dims();
    let mut kernel = [0.0f32; MAX_TAPS * MAX_TAPS];
    // A true convolution is the cross-correlation with the flipped filter.
    for (i, k) in kernel.iter_mut().take(taps * taps).enumerate() {
        *k = filter[taps * taps - 1 - i] * gain;
    }
    let g = Fir { n, c, h, w, up: up.max(1), pad, taps, kernel };
    Tensor::from_dispatch(Dispatch::fir(x.into_dispatch(), g))
}

fn host_forward<B: burn::backend::Backend>(x: FloatTensor<B>, g: Fir) -> FloatTensor<B> {
    let device = x.device();
    let (_, data) = read_host::<B>(x);
    write_host::<B>(host::forward(&data, g), vec![g.n, g.c, g.out_h(), g.out_w()], &device)
}

fn host_backward<B: burn::backend::Backend>(grad: FloatTensor<B>, g: Fir) -> FloatTensor<B> {
    let device = grad.device();
    let (_, data) = read_host::<B>(grad);
    write_host::<B>(host::backward(&data, g), vec![g.n, g.c, g.h, g.w], &device)
}

/// The host arm of the op on a backend.
macro_rules! host_arm {
    ($backend:ty) => {
        impl FirOps for $backend {
            fn fir(x: FloatTensor<Self>, g: Fir) -> FloatTensor<Self> {
                host_forward::<Self>(x, g)
            }
            fn fir_backward(grad: FloatTensor<Self>, g: Fir) -> FloatTensor<Self> {
                host_backward::<Self>(grad, g)
            }
        }
    };
}

host_arm!(burn::backend::Flex);
host_arm!(burn::backend::NdArray);
host_arm!(burn::backend::wgpu::CubeBackend);

impl<B: FirOps, C: CheckpointStrategy> FirOps for Autodiff<B, C> {
    fn fir(x: FloatTensor<Self>, g: Fir) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct FirBackward;
        impl<B: FirOps> Backward<B, 1> for FirBackward {
            type State = Fir;
            fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _c: &mut Checkpointer) {
                let [parent] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                if let Some(node) = parent {
                    grads.register::<B>(node.id, B::fir_backward(grad, ops.state));
                }
            }
        }
        let (x, guard) = x.into_parts();
        match FirBackward.prepare::<C>([guard]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(g, B::fir(x, g)),
            OpsKind::UnTracked(prep) => prep.finish(B::fir(x, g)),
        }
    }

    fn fir_backward(grad: FloatTensor<Self>, g: Fir) -> FloatTensor<Self> {
        let (grad, guard) = grad.into_parts();
        constant_output::<B, C>(guard, B::fir_backward(grad, g))
    }
}
