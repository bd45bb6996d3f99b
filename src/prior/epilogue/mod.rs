//! The tail of StyleGAN2's modulated convolution — demodulation, noise, bias, leaky ReLU and the √2 gain — as one
//! differentiable op on the CPU backends.
//!
//! Composed, that tail is six tensor passes forward and more backward for every synthesis layer (eighteen layers
//! in the tiny generator, with the background and super-resolution networks), each waking the thread pool and
//! allocating a plane-sized buffer; it was a large share of a PTI step's time in small ops. As one op the forward
//! is one pass and the backward one pass that also sums the demodulation, noise-strength and bias gradients
//! ([`host`]). The layers use it on the CPU backends without an output clamp and with a noise image; with a clamp,
//! without noise, or on wgpu they keep the composed ops (the op's wgpu arm is the host path, for completeness).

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

pub use host::EpilogueShape;

use super::host_op::{constant_output, read_host, write_host, HostData};

/// The op's tensor inputs.
#[derive(ExtensionType, Debug, Clone)]
pub struct EpilogueTensors<B: burn::backend::Backend> {
    /// Convolution output [N, C, H, W].
    pub x: FloatTensor<B>,
    /// Demodulation coefficients [N, C].
    pub demod: FloatTensor<B>,
    /// Noise image(s) [N or 1, 1, H, W] (no gradient).
    pub noise: FloatTensor<B>,
    /// Noise strength \[1\].
    pub strength: FloatTensor<B>,
    /// Bias \[C\].
    pub bias: FloatTensor<B>,
}

/// Gradients of x, demod, strength and bias.
#[derive(ExtensionType, Debug)]
pub struct EpilogueGrads<B: burn::backend::Backend> {
    /// d x [N, C, H, W].
    pub x: FloatTensor<B>,
    /// d demod [N, C].
    pub demod: FloatTensor<B>,
    /// d strength \[1\].
    pub strength: FloatTensor<B>,
    /// d bias \[C\].
    pub bias: FloatTensor<B>,
}

/// The epilogue op on every backend.
#[allow(deprecated)]
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait EpilogueOps: burn::backend::Backend {
    /// lrelu(x·demod + noise·strength + bias, 0.2)·√2 [N, C, H, W].
    fn modconv_epilogue(#[extension_type] t: EpilogueTensors<Self>, shape: EpilogueShape) -> FloatTensor<Self>;
    /// Gradients for the output gradient [N, C, H, W].
    fn modconv_epilogue_backward(
        #[extension_type] t: EpilogueTensors<Self>,
        grad: FloatTensor<Self>,
        shape: EpilogueShape,
    ) -> EpilogueGrads<Self>;
}

/// lrelu(x·demod + noise·strength + bias, 0.2)·√2 for x [N, C, H, W], demod [N, C], noise [N or 1, 1, H, W],
/// strength \[1\], bias \[C\].
pub fn modconv_epilogue(
    x: Tensor<4>,
    demod: Tensor<2>,
    noise: Tensor<4>,
    strength: Tensor<1>,
    bias: Tensor<1>,
) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let shape = EpilogueShape { n, c, hw: h * w, noise_per_sample: noise.dims()[0] == n && n > 1 };
    let t = EpilogueTensors {
        x: x.into_dispatch(),
        demod: demod.into_dispatch(),
        noise: noise.into_dispatch(),
        strength: strength.into_dispatch(),
        bias: bias.into_dispatch(),
    };
    Tensor::<4>::from_dispatch(Dispatch::modconv_epilogue(t, shape))
}

/// The inputs' values on the host.
struct HostInputs {
    x: HostData,
    demod: HostData,
    noise: HostData,
    strength: f32,
    bias: HostData,
}

impl HostInputs {
    fn read<B: burn::backend::Backend>(t: EpilogueTensors<B>) -> (Self, Vec<usize>) {
        let (shape, x) = read_host::<B>(t.x);
        let strength = read_host::<B>(t.strength).1.first().copied().unwrap_or(0.0);
        let inputs = Self {
            x,
            demod: read_host::<B>(t.demod).1,
            noise: read_host::<B>(t.noise).1,
            strength,
            bias: read_host::<B>(t.bias).1,
        };
        (inputs, shape)
    }

    fn view(&self) -> host::EpilogueInputs<'_> {
        host::EpilogueInputs {
            x: &self.x,
            demod: &self.demod,
            noise: &self.noise,
            strength: self.strength,
            bias: &self.bias,
        }
    }
}

fn host_forward<B: burn::backend::Backend>(t: EpilogueTensors<B>, s: EpilogueShape) -> FloatTensor<B> {
    let device = t.x.device();
    let (inputs, shape) = HostInputs::read::<B>(t);
    write_host::<B>(host::forward(&inputs.view(), &s), shape, &device)
}

fn host_backward<B: burn::backend::Backend>(
    t: EpilogueTensors<B>,
    grad: FloatTensor<B>,
    s: EpilogueShape,
) -> EpilogueGrads<B> {
    let device = t.x.device();
    let (inputs, shape) = HostInputs::read::<B>(t);
    let (_, g) = read_host::<B>(grad);
    let (dx, dd, ds, db) = host::backward(&inputs.view(), &g, &s);
    EpilogueGrads {
        x: write_host::<B>(dx, shape, &device),
        demod: write_host::<B>(dd, vec![s.n, s.c], &device),
        strength: write_host::<B>(vec![ds], vec![1], &device),
        bias: write_host::<B>(db, vec![s.c], &device),
    }
}

macro_rules! host_arm {
    ($backend:ty) => {
        impl EpilogueOps for $backend {
            fn modconv_epilogue(t: EpilogueTensors<Self>, shape: EpilogueShape) -> FloatTensor<Self> {
                host_forward::<Self>(t, shape)
            }
            fn modconv_epilogue_backward(
                t: EpilogueTensors<Self>,
                grad: FloatTensor<Self>,
                shape: EpilogueShape,
            ) -> EpilogueGrads<Self> {
                host_backward::<Self>(t, grad, shape)
            }
        }
    };
}

host_arm!(burn::backend::Flex);
host_arm!(burn::backend::NdArray);
host_arm!(burn::backend::wgpu::CubeBackend);

impl<B: EpilogueOps, C: CheckpointStrategy> EpilogueOps for Autodiff<B, C> {
    fn modconv_epilogue(t: EpilogueTensors<Self>, shape: EpilogueShape) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct EpilogueBackward;
        impl<B: EpilogueOps> Backward<B, 4> for EpilogueBackward {
            type State = (EpilogueTensors<B>, EpilogueShape);
            fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _c: &mut Checkpointer) {
                let grad = grads.consume::<B>(&ops.node);
                let (t, shape) = ops.state;
                let d = B::modconv_epilogue_backward(t, grad, shape);
                for (parent, g) in ops.parents.into_iter().zip([d.x, d.demod, d.strength, d.bias]) {
                    if let Some(node) = parent {
                        grads.register::<B>(node.id, g);
                    }
                }
            }
        }
        let (x, gx) = t.x.into_parts();
        let (demod, gd) = t.demod.into_parts();
        let (noise, _) = t.noise.into_parts();
        let (strength, gs) = t.strength.into_parts();
        let (bias, gb) = t.bias.into_parts();
        let inner = |x, demod, noise, strength, bias| EpilogueTensors { x, demod, noise, strength, bias };
        match EpilogueBackward.prepare::<C>([gx, gd, gs, gb]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let saved = inner(x.clone(), demod.clone(), noise.clone(), strength.clone(), bias.clone());
                let out = B::modconv_epilogue(inner(x, demod, noise, strength, bias), shape);
                prep.finish((saved, shape), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::modconv_epilogue(inner(x, demod, noise, strength, bias), shape)),
        }
    }

    fn modconv_epilogue_backward(
        t: EpilogueTensors<Self>,
        grad: FloatTensor<Self>,
        shape: EpilogueShape,
    ) -> EpilogueGrads<Self> {
        // Second-order gradients are not needed by any caller: the results are constants of the graph.
        let (x, gx) = t.x.into_parts();
        let (demod, gd) = t.demod.into_parts();
        let (noise, _) = t.noise.into_parts();
        let (strength, gs) = t.strength.into_parts();
        let (bias, gb) = t.bias.into_parts();
        let (g, _) = grad.into_parts();
        let d = B::modconv_epilogue_backward(EpilogueTensors { x, demod, noise, strength, bias }, g, shape);
        EpilogueGrads {
            x: constant_output::<B, C>(gx, d.x),
            demod: constant_output::<B, C>(gd, d.demod),
            strength: constant_output::<B, C>(gs, d.strength),
            bias: constant_output::<B, C>(gb, d.bias),
        }
    }
}
