//! The decoder MLP (FC → softplus → FC, equalised learning rate) as one differentiable op on the CPU backends.
//!
//! Composed from burn ops, the decoder runs at every ray sample (32 768 per 32² view of the shipped prior) as about
//! a dozen tensor passes forward and as many backward, each with its buffers and autodiff nodes; a profile showed
//! the composed forward under autodiff at twice its arithmetic and the backward at twice that. As one op its
//! forward is two matrix products and a softplus per block of samples; under the graph it keeps the pre-activation
//! and the hidden layer ([M, H] each) for the backward, which forms the five gradients with four more products
//! ([`host`]). The generator's decoder takes this path on the
//! CPU backends; on wgpu it keeps the composed ops (the op's wgpu arm is the host path, defined for completeness).

// burn-ndarray is deprecated upstream; the design keeps it selectable, so its backend is named here on purpose.
#![allow(deprecated)]

pub mod host;

use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff,
};
use burn::backend::{backend_extension, tensor::FloatTensor, Dispatch, ExtensionType, TensorMetadata};
use burn::prelude::*;

pub use host::MlpShape;

use super::host_op::{constant_output, read_host, write_host};

/// Input gradient and the four parameter gradients of one call, shaped like them.
#[derive(ExtensionType, Debug)]
pub struct MlpGrads<B: burn::backend::Backend> {
    /// d x [M, C].
    pub x: FloatTensor<B>,
    /// d w0 [H, C].
    pub w0: FloatTensor<B>,
    /// d b0 \[H\].
    pub b0: FloatTensor<B>,
    /// d w1 [K, H].
    pub w1: FloatTensor<B>,
    /// d b1 \[K\].
    pub b1: FloatTensor<B>,
}

/// The MLP op on every backend.
#[allow(deprecated)]
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait MlpOps: burn::backend::Backend {
    /// x [M, C], w0 [H, C], b0 \[H\], w1 [K, H], b1 \[K\] → softplus(x·(g₀w0)ᵀ + g₁b0)·(g₂w1)ᵀ + g₃b1 [M, K].
    fn decoder_mlp(
        x: FloatTensor<Self>,
        w0: FloatTensor<Self>,
        b0: FloatTensor<Self>,
        w1: FloatTensor<Self>,
        b1: FloatTensor<Self>,
        shape: MlpShape,
    ) -> FloatTensor<Self>;
    /// [`MlpOps::decoder_mlp`] that also returns the pre-activation and hidden layer the backward needs.
    fn decoder_mlp_kept(
        x: FloatTensor<Self>,
        w0: FloatTensor<Self>,
        b0: FloatTensor<Self>,
        w1: FloatTensor<Self>,
        b1: FloatTensor<Self>,
        shape: MlpShape,
    ) -> MlpForward<Self>;
    /// Gradients (x, w0, b0, w1, b1) for the output gradient [M, K], from the kept pre-activation and hidden layer.
    #[allow(clippy::too_many_arguments)]
    fn decoder_mlp_backward(
        x: FloatTensor<Self>,
        w0: FloatTensor<Self>,
        b0: FloatTensor<Self>,
        w1: FloatTensor<Self>,
        b1: FloatTensor<Self>,
        pre: FloatTensor<Self>,
        hidden: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        shape: MlpShape,
    ) -> MlpGrads<Self>;
}

/// The kept forward: output [M, K], pre-activation [M, H] and hidden layer [M, H].
#[derive(ExtensionType, Debug)]
pub struct MlpForward<B: burn::backend::Backend> {
    /// The output.
    pub y: FloatTensor<B>,
    /// x·(g₀w0)ᵀ + g₁b0.
    pub pre: FloatTensor<B>,
    /// softplus of the pre-activation.
    pub hidden: FloatTensor<B>,
}

/// The decoder MLP of x [M, C] with weights [H, C], \[H\], [K, H], \[K\] and gains (w0, b0, w1, b1) → [M, K].
pub fn decoder_mlp(
    x: Tensor<2>,
    w0: Tensor<2>,
    b0: Tensor<1>,
    w1: Tensor<2>,
    b1: Tensor<1>,
    gains: [f32; 4],
) -> Tensor<2> {
    let [m, c] = x.dims();
    let [h, _] = w0.dims();
    let [k, _] = w1.dims();
    let shape = MlpShape { m, c, h, k, gains };
    Tensor::from_dispatch(Dispatch::decoder_mlp(
        x.into_dispatch(),
        w0.into_dispatch(),
        b0.into_dispatch(),
        w1.into_dispatch(),
        b1.into_dispatch(),
        shape,
    ))
}

fn host_params<B: burn::backend::Backend>(
    w0: FloatTensor<B>,
    b0: FloatTensor<B>,
    w1: FloatTensor<B>,
    b1: FloatTensor<B>,
    s: &MlpShape,
) -> host::Scaled {
    let (_, w0) = read_host::<B>(w0);
    let (_, b0) = read_host::<B>(b0);
    let (_, w1) = read_host::<B>(w1);
    let (_, b1) = read_host::<B>(b1);
    host::Scaled::new(&w0, &b0, &w1, &b1, s)
}

fn host_forward<B: burn::backend::Backend>(
    x: FloatTensor<B>,
    w0: FloatTensor<B>,
    b0: FloatTensor<B>,
    w1: FloatTensor<B>,
    b1: FloatTensor<B>,
    s: MlpShape,
) -> FloatTensor<B> {
    let device = x.device();
    let (_, xv) = read_host::<B>(x);
    let p = host_params::<B>(w0, b0, w1, b1, &s);
    write_host::<B>(host::forward(&xv, &p, &s), vec![s.m, s.k], &device)
}

fn host_forward_kept<B: burn::backend::Backend>(
    x: FloatTensor<B>,
    w0: FloatTensor<B>,
    b0: FloatTensor<B>,
    w1: FloatTensor<B>,
    b1: FloatTensor<B>,
    s: MlpShape,
) -> MlpForward<B> {
    let device = x.device();
    let (_, xv) = read_host::<B>(x);
    let p = host_params::<B>(w0, b0, w1, b1, &s);
    let [y, pre, hidden] = host::forward_kept(&xv, &p, &s);
    MlpForward {
        y: write_host::<B>(y, vec![s.m, s.k], &device),
        pre: write_host::<B>(pre, vec![s.m, s.h], &device),
        hidden: write_host::<B>(hidden, vec![s.m, s.h], &device),
    }
}

#[allow(clippy::too_many_arguments)]
fn host_backward<B: burn::backend::Backend>(
    x: FloatTensor<B>,
    w0: FloatTensor<B>,
    b0: FloatTensor<B>,
    w1: FloatTensor<B>,
    b1: FloatTensor<B>,
    pre: FloatTensor<B>,
    hidden: FloatTensor<B>,
    grad: FloatTensor<B>,
    s: MlpShape,
) -> MlpGrads<B> {
    let device = x.device();
    let (_, xv) = read_host::<B>(x);
    let (_, gv) = read_host::<B>(grad);
    let (pre, hidden) = (read_host::<B>(pre).1, read_host::<B>(hidden).1);
    let p = host_params::<B>(w0, b0, w1, b1, &s);
    let kept = host::Kept { pre: &pre, hidden: &hidden };
    let [dx, dw0, db0, dw1, db1] = host::backward(&xv, &p, kept, &gv, &s);
    let up = |v: Vec<f32>, shape: Vec<usize>| write_host::<B>(v, shape, &device);
    MlpGrads {
        x: up(dx, vec![s.m, s.c]),
        w0: up(dw0, vec![s.h, s.c]),
        b0: up(db0, vec![s.h]),
        w1: up(dw1, vec![s.k, s.h]),
        b1: up(db1, vec![s.k]),
    }
}

macro_rules! host_arm {
    ($backend:ty) => {
        impl MlpOps for $backend {
            fn decoder_mlp(
                x: FloatTensor<Self>,
                w0: FloatTensor<Self>,
                b0: FloatTensor<Self>,
                w1: FloatTensor<Self>,
                b1: FloatTensor<Self>,
                shape: MlpShape,
            ) -> FloatTensor<Self> {
                host_forward::<Self>(x, w0, b0, w1, b1, shape)
            }
            fn decoder_mlp_kept(
                x: FloatTensor<Self>,
                w0: FloatTensor<Self>,
                b0: FloatTensor<Self>,
                w1: FloatTensor<Self>,
                b1: FloatTensor<Self>,
                shape: MlpShape,
            ) -> MlpForward<Self> {
                host_forward_kept::<Self>(x, w0, b0, w1, b1, shape)
            }
            fn decoder_mlp_backward(
                x: FloatTensor<Self>,
                w0: FloatTensor<Self>,
                b0: FloatTensor<Self>,
                w1: FloatTensor<Self>,
                b1: FloatTensor<Self>,
                pre: FloatTensor<Self>,
                hidden: FloatTensor<Self>,
                grad: FloatTensor<Self>,
                shape: MlpShape,
            ) -> MlpGrads<Self> {
                host_backward::<Self>(x, w0, b0, w1, b1, pre, hidden, grad, shape)
            }
        }
    };
}

host_arm!(burn::backend::Flex);
host_arm!(burn::backend::NdArray);
host_arm!(burn::backend::wgpu::CubeBackend);

impl<B: MlpOps, C: CheckpointStrategy> MlpOps for Autodiff<B, C> {
    fn decoder_mlp(
        x: FloatTensor<Self>,
        w0: FloatTensor<Self>,
        b0: FloatTensor<Self>,
        w1: FloatTensor<Self>,
        b1: FloatTensor<Self>,
        shape: MlpShape,
    ) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct MlpBackward;
        impl<B: MlpOps> Backward<B, 5> for MlpBackward {
            /// The five inputs, the kept pre-activation and hidden layer, and the shape.
            type State = ([FloatTensor<B>; 5], [FloatTensor<B>; 2], MlpShape);
            fn backward(self, ops: Ops<Self::State, 5>, grads: &mut Gradients, _c: &mut Checkpointer) {
                let grad = grads.consume::<B>(&ops.node);
                let ([x, w0, b0, w1, b1], [pre, hidden], shape) = ops.state;
                let d = B::decoder_mlp_backward(x, w0, b0, w1, b1, pre, hidden, grad, shape);
                for (parent, g) in ops.parents.into_iter().zip([d.x, d.w0, d.b0, d.w1, d.b1]) {
                    if let Some(node) = parent {
                        grads.register::<B>(node.id, g);
                    }
                }
            }
        }
        let ([x, w0, b0, w1, b1], guards) = split_parts::<B, C>([x, w0, b0, w1, b1]);
        match MlpBackward.prepare::<C>(guards).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = B::decoder_mlp_kept(x.clone(), w0.clone(), b0.clone(), w1.clone(), b1.clone(), shape);
                prep.finish(([x, w0, b0, w1, b1], [out.pre, out.hidden], shape), out.y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::decoder_mlp(x, w0, b0, w1, b1, shape)),
        }
    }

    fn decoder_mlp_kept(
        x: FloatTensor<Self>,
        w0: FloatTensor<Self>,
        b0: FloatTensor<Self>,
        w1: FloatTensor<Self>,
        b1: FloatTensor<Self>,
        shape: MlpShape,
    ) -> MlpForward<Self> {
        // The graph's path is `decoder_mlp`, which keeps these itself; here every result is a constant.
        let ([x, w0, b0, w1, b1], [gx, g0, g1, _, _]) = split_parts::<B, C>([x, w0, b0, w1, b1]);
        let out = B::decoder_mlp_kept(x, w0, b0, w1, b1, shape);
        MlpForward {
            y: constant_output::<B, C>(gx, out.y),
            pre: constant_output::<B, C>(g0, out.pre),
            hidden: constant_output::<B, C>(g1, out.hidden),
        }
    }

    fn decoder_mlp_backward(
        x: FloatTensor<Self>,
        w0: FloatTensor<Self>,
        b0: FloatTensor<Self>,
        w1: FloatTensor<Self>,
        b1: FloatTensor<Self>,
        pre: FloatTensor<Self>,
        hidden: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        shape: MlpShape,
    ) -> MlpGrads<Self> {
        // Second-order gradients are not needed by any caller: the results are constants of the graph.
        let ([x, w0, b0, w1, b1], [gx, g0, g1, g2, g3]) = split_parts::<B, C>([x, w0, b0, w1, b1]);
        let (g, _) = grad.into_parts();
        let (pre, hidden) = (pre.into_parts().0, hidden.into_parts().0);
        let d = B::decoder_mlp_backward(x, w0, b0, w1, b1, pre, hidden, g, shape);
        MlpGrads {
            x: constant_output::<B, C>(gx, d.x),
            w0: constant_output::<B, C>(g0, d.w0),
            b0: constant_output::<B, C>(g1, d.b0),
            w1: constant_output::<B, C>(g2, d.w1),
            b1: constant_output::<B, C>(g3, d.b1),
        }
    }
}

/// The inner primitives and the graph guards of the op's five inputs.
fn split_parts<B: burn::backend::Backend, C: CheckpointStrategy>(
    inputs: [FloatTensor<Autodiff<B, C>>; 5],
) -> ([FloatTensor<B>; 5], [burn::backend::autodiff::ops::NodeGuard; 5]) {
    let [a, b, c, d, e] = inputs.map(<FloatTensor<Autodiff<B, C>>>::into_parts);
    ([a.0, b.0, c.0, d.0, e.0], [a.1, b.1, c.1, d.1, e.1])
}
