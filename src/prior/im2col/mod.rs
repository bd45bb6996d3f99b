//! Sliding-window columns (im2col) as one differentiable op, so that the generator's small convolutions become a
//! matrix product on the CPU backends.
//!
//! burn's autodiff computes a convolution's weight gradient as another convolution whose kernel is the whole output
//! gradient (64 × 64 for the last super-resolution layer of the shipped prior), which the CPU backends run an order
//! of magnitude slower than the forward; the grouped and transposed convolutions of StyleGAN2's up-sampling and FIR
//! filters are slow there too. Written as columns [N, C, k·k, OH·OW] (this op) times a weight matrix, every
//! gradient is a matrix product or the columns' adjoint, whose CPU arm ([`host`]) is a fixed-order gather.
//!
//! The op reads the input after inserting `stride − 1` zeros between samples and padding by `pad`, so it also
//! expresses the ×2 transposed convolution (stride 2, flipped kernel). The layers use it for their stride-1 dense
//! convolutions on the CPU backends (the ×2 transposed convolution goes through [`super::overlap_add`], a quarter
//! of the work) for columns of at most [`MAX_COLUMNS`] values and keep burn's
//! own convolutions on wgpu and for larger tensors; the wgpu arm of the op is the host path (read back, compute,
//! upload), kept only so the op is defined on every backend.

// burn-ndarray is deprecated upstream; the design keeps it selectable, so its backend is named here on purpose.
#![allow(deprecated)]

pub mod conv;
pub mod host;

use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff,
};
use burn::backend::{backend_extension, tensor::FloatTensor, Dispatch, TensorMetadata};
use burn::prelude::*;

pub use host::Window;

use super::host_op::{constant_output, read_host, write_host};

/// Largest column tensor (values) the layers build; beyond it they use burn's convolutions (64 MiB of f32).
pub const MAX_COLUMNS: usize = 16 << 20;

/// The columns op on every backend.
#[allow(deprecated)]
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait Im2colOps: burn::backend::Backend {
    /// x [N, C, H, W] → columns [N, C, k·k, OH·OW] for the window `g`.
    fn im2col(x: FloatTensor<Self>, g: Window) -> FloatTensor<Self>;
    /// Column gradients [N, C, k·k, OH·OW] → the input gradient [N, C, H, W].
    fn im2col_backward(grad: FloatTensor<Self>, g: Window) -> FloatTensor<Self>;
}

/// Columns of x [N, C, H, W] for a k × k window over x with `stride − 1` zeros inserted between samples and `pad`
/// zeros around: [N, C, k·k, OH·OW].
pub fn im2col(x: Tensor<4>, k: usize, pad: usize, stride: usize) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let g = Window { n, c, h, w, k, pad, stride };
    Tensor::from_dispatch(Dispatch::im2col(x.into_dispatch(), g))
}

fn host_forward<B: burn::backend::Backend>(x: FloatTensor<B>, g: Window) -> FloatTensor<B> {
    let device = x.device();
    let (_, data) = read_host::<B>(x);
    write_host::<B>(host::forward(&data, g), vec![g.n, g.c, g.k * g.k, g.out_h() * g.out_w()], &device)
}

fn host_backward<B: burn::backend::Backend>(grad: FloatTensor<B>, g: Window) -> FloatTensor<B> {
    let device = grad.device();
    let (_, data) = read_host::<B>(grad);
    write_host::<B>(host::backward(&data, g), vec![g.n, g.c, g.h, g.w], &device)
}

/// The host arm of the op on a backend.
macro_rules! host_arm {
    ($backend:ty) => {
        impl Im2colOps for $backend {
            fn im2col(x: FloatTensor<Self>, g: Window) -> FloatTensor<Self> {
                host_forward::<Self>(x, g)
            }
            fn im2col_backward(grad: FloatTensor<Self>, g: Window) -> FloatTensor<Self> {
                host_backward::<Self>(grad, g)
            }
        }
    };
}

host_arm!(burn::backend::Flex);
host_arm!(burn::backend::NdArray);
host_arm!(burn::backend::wgpu::CubeBackend);

impl<B: Im2colOps, C: CheckpointStrategy> Im2colOps for Autodiff<B, C> {
    fn im2col(x: FloatTensor<Self>, g: Window) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct Im2colBackward;
        impl<B: Im2colOps> Backward<B, 1> for Im2colBackward {
            type State = Window;
            fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _c: &mut Checkpointer) {
                let [parent] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                if let Some(node) = parent {
                    grads.register::<B>(node.id, B::im2col_backward(grad, ops.state));
                }
            }
        }
        let (x, guard) = x.into_parts();
        match Im2colBackward.prepare::<C>([guard]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(g, B::im2col(x, g)),
            OpsKind::UnTracked(prep) => prep.finish(B::im2col(x, g)),
        }
    }

    fn im2col_backward(grad: FloatTensor<Self>, g: Window) -> FloatTensor<Self> {
        let (grad, guard) = grad.into_parts();
        constant_output::<B, C>(guard, B::im2col_backward(grad, g))
    }
}

/// Whether the layers should take the columns path on `device` for `columns` values: CPU backends only.
pub fn use_columns(device: &Device, columns: usize) -> bool {
    columns <= MAX_COLUMNS && host_ops_apply(device)
}

/// Whether the generator's CPU-only fused ops (columns, decoder MLP, epilogue) apply on `device`: any backend that
/// is not wgpu.
pub fn host_ops_apply(device: &Device) -> bool {
    crate::wgsl::client_of(device).is_err()
}
