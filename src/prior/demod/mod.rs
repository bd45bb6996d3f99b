//! StyleGAN2's demodulation coefficients, d[n, o] = 1/√(Σ_{i,k} (W[o, i, k]·s[n, i])² + 1e-8), as one
//! differentiable op on the CPU backends.
//!
//! Composed, the coefficients are nine tensor ops forward (squares, a sum over the taps, a product with the styles'
//! squares, the root and its inverse) and about as many backward, for every synthesis layer: at the tiny
//! configuration they cost as much as a layer's convolution. As one op the forward is a pass over the weights and
//! the backward one more ([`host`]), the styles' and weights' gradients together. The layers use it on the CPU
//! backends; wgpu keeps the composed ops (the op's wgpu arm is the host path, for completeness).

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

pub use host::DemodShape;

use super::host_op::{constant_output, read_host, write_host};

/// The gradients of the styles and the weight.
#[derive(ExtensionType, Debug)]
pub struct DemodGrads<B: burn::backend::Backend> {
    /// d styles [N, C_in].
    pub styles: FloatTensor<B>,
    /// d weight [C_out, C_in, k, k].
    pub weight: FloatTensor<B>,
}

/// The demodulation op on every backend.
#[allow(deprecated)]
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait DemodOps: burn::backend::Backend {
    /// styles [N, C_in], weight [C_out, C_in, k, k] → coefficients [N, C_out].
    fn demodulation(styles: FloatTensor<Self>, weight: FloatTensor<Self>, shape: DemodShape) -> FloatTensor<Self>;
    /// The gradients for the coefficients' gradient [N, C_out].
    fn demodulation_backward(
        styles: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        shape: DemodShape,
    ) -> DemodGrads<Self>;
}

/// d[n, o] = 1/√(Σ_i s[n, i]²·Σ_k W[o, i, k]² + 1e-8) for styles [N, C_in] and weight [C_out, C_in, k, k].
pub fn demodulation(styles: Tensor<2>, weight: Tensor<4>) -> Tensor<2> {
    let [n, cin] = styles.dims();
    let [cout, _, kh, kw] = weight.dims();
    let shape = DemodShape { n, cin, cout, taps: kh * kw };
    Tensor::from_dispatch(Dispatch::demodulation(styles.into_dispatch(), weight.into_dispatch(), shape))
}

fn host_forward<B: burn::backend::Backend>(
    styles: FloatTensor<B>,
    weight: FloatTensor<B>,
    s: DemodShape,
) -> FloatTensor<B> {
    let device = styles.device();
    let (_, a) = read_host::<B>(styles);
    let (_, w) = read_host::<B>(weight);
    write_host::<B>(host::forward(&a, &w, s), vec![s.n, s.cout], &device)
}

fn host_backward<B: burn::backend::Backend>(
    styles: FloatTensor<B>,
    weight: FloatTensor<B>,
    grad: FloatTensor<B>,
    s: DemodShape,
) -> DemodGrads<B> {
    let device = styles.device();
    let (_, a) = read_host::<B>(styles);
    let (shape, w) = read_host::<B>(weight);
    let (_, g) = read_host::<B>(grad);
    let (d_styles, d_weight) = host::backward(&a, &w, &g, s);
    DemodGrads {
        styles: write_host::<B>(d_styles, vec![s.n, s.cin], &device),
        weight: write_host::<B>(d_weight, shape, &device),
    }
}

macro_rules! host_arm {
    ($backend:ty) => {
        impl DemodOps for $backend {
            fn demodulation(styles: FloatTensor<Self>, weight: FloatTensor<Self>, s: DemodShape) -> FloatTensor<Self> {
                host_forward::<Self>(styles, weight, s)
            }
            fn demodulation_backward(
                styles: FloatTensor<Self>,
                weight: FloatTensor<Self>,
                grad: FloatTensor<Self>,
                s: DemodShape,
            ) -> DemodGrads<Self> {
                host_backward::<Self>(styles, weight, grad, s)
            }
        }
    };
}

host_arm!(burn::backend::Flex);
host_arm!(burn::backend::NdArray);
host_arm!(burn::backend::wgpu::CubeBackend);

impl<B: DemodOps, C: CheckpointStrategy> DemodOps for Autodiff<B, C> {
    fn demodulation(styles: FloatTensor<Self>, weight: FloatTensor<Self>, s: DemodShape) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct DemodBackward;
        impl<B: DemodOps> Backward<B, 2> for DemodBackward {
            type State = (FloatTensor<B>, FloatTensor<B>, DemodShape);
            fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _c: &mut Checkpointer) {
                let grad = grads.consume::<B>(&ops.node);
                let (styles, weight, s) = ops.state;
                let d = B::demodulation_backward(styles, weight, grad, s);
                for (parent, g) in ops.parents.into_iter().zip([d.styles, d.weight]) {
                    if let Some(node) = parent {
                        grads.register::<B>(node.id, g);
                    }
                }
            }
        }
        let (styles, gs) = styles.into_parts();
        let (weight, gw) = weight.into_parts();
        match DemodBackward.prepare::<C>([gs, gw]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = B::demodulation(styles.clone(), weight.clone(), s);
                prep.finish((styles, weight, s), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::demodulation(styles, weight, s)),
        }
    }

    fn demodulation_backward(
        styles: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        s: DemodShape,
    ) -> DemodGrads<Self> {
        // Second-order gradients are not needed by any caller: the results are constants of the graph.
        let (styles, gs) = styles.into_parts();
        let (weight, gw) = weight.into_parts();
        let (grad, _) = grad.into_parts();
        let d = B::demodulation_backward(styles, weight, grad, s);
        DemodGrads { styles: constant_output::<B, C>(gs, d.styles), weight: constant_output::<B, C>(gw, d.weight) }
    }
}
