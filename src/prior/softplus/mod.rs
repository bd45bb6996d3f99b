//! Softplus log(1 + eˣ) as one differentiable op: the decoder's hidden activation and the density activation of
//! the ray marcher, evaluated at every ray sample (1.2 M values for three 16² views, 6 M at 64²).
//!
//! Composed from burn primitives, softplus = relu(x) + log1p(e^{−|x|}) is five passes forward and as many backward,
//! each with its own buffer and autodiff node, and the scalar `expf`/`log1pf` calls dominated a profile of the
//! generator. As a `#[backend_extension]` op it is one pass each way: the CPU arm ([`host`]) uses a vectorisable
//! exponential and log1p series (a few ulp of f32), the wgpu arm (`gpu.rs`) one WGSL pass per direction, and the
//! `Autodiff` arm saves the input and multiplies the gradient by σ(x), the derivative of softplus.

// burn-ndarray is deprecated upstream; the design keeps it selectable, so its backend is named here on purpose.
#![allow(deprecated)]

mod gpu;
pub mod host;

use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff,
};
use burn::backend::{backend_extension, tensor::FloatTensor, Dispatch, TensorMetadata};
use burn::prelude::*;

use super::trigrid::{read_host, write_host};

/// Softplus forward and its input gradient, on every backend.
#[allow(deprecated)]
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait SoftplusOps: burn::backend::Backend {
    /// softplus(x), elementwise, any shape.
    fn softplus(x: FloatTensor<Self>) -> FloatTensor<Self>;
    /// grad · σ(x), the gradient of softplus at x for the output gradient `grad` (same shape).
    fn softplus_backward(x: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self>;
}

/// Numerically stable softplus log(1 + eˣ) of every element (PyTorch's threshold 20 is within f32 rounding of it).
pub fn softplus<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(Dispatch::softplus(x.into_dispatch()))
}

/// The host arm for any backend: read back, one vectorised pass, upload.
pub(crate) fn host_forward<B: burn::backend::Backend>(x: FloatTensor<B>) -> FloatTensor<B> {
    let device = x.device();
    let (shape, data) = read_host::<B>(x);
    write_host::<B>(host::forward(&data), shape, &device)
}

/// Host backward for any backend.
pub(crate) fn host_backward<B: burn::backend::Backend>(x: FloatTensor<B>, grad: FloatTensor<B>) -> FloatTensor<B> {
    let device = x.device();
    let (shape, data) = read_host::<B>(x);
    let (_, g) = read_host::<B>(grad);
    write_host::<B>(host::backward(&data, &g), shape, &device)
}

/// The host arm of the op on a CPU backend.
macro_rules! host_arm {
    ($backend:ty) => {
        impl SoftplusOps for $backend {
            fn softplus(x: FloatTensor<Self>) -> FloatTensor<Self> {
                host_forward::<Self>(x)
            }
            fn softplus_backward(x: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
                host_backward::<Self>(x, grad)
            }
        }
    };
}

host_arm!(burn::backend::Flex);
host_arm!(burn::backend::NdArray);

impl<B: SoftplusOps, C: CheckpointStrategy> SoftplusOps for Autodiff<B, C> {
    fn softplus(x: FloatTensor<Self>) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct SoftplusBackward;
        impl<B: SoftplusOps> Backward<B, 1> for SoftplusBackward {
            type State = FloatTensor<B>;
            fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _c: &mut Checkpointer) {
                let [parent] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                if let Some(node) = parent {
                    grads.register::<B>(node.id, B::softplus_backward(ops.state, grad));
                }
            }
        }
        let (x, guard) = x.into_parts();
        match SoftplusBackward.prepare::<C>([guard]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = B::softplus(x.clone());
                prep.finish(x, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::softplus(x)),
        }
    }

    fn softplus_backward(x: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
        // Second-order gradients are not needed by any caller: the result is a constant of the graph.
        let (x, guard) = x.into_parts();
        let (g, _) = grad.into_parts();
        super::trigrid::constant_output::<B, C>(guard, B::softplus_backward(x, g))
    }
}
