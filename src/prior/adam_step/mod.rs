//! One Adam update of a parameter tensor as a single op on the CPU backends.
//!
//! Composed from tensor ops, an update is about a dozen elementwise passes per parameter tensor, each allocating a
//! buffer; a PTI step of the generator updates every weight, and those passes were 7–8 % of a step at the tiny
//! configuration. As one op ([`host`]) it reads the parameter, gradient and moments once and writes the three
//! results once. [`super::optim::Adam`] calls it on the CPU backends and keeps the tensor ops on wgpu, where the
//! values never leave the device (the op's wgpu arm is the host path, for completeness).

// burn-ndarray is deprecated upstream; the design keeps it selectable, so its backend is named here on purpose.
#![allow(deprecated)]

pub mod host;

use burn::backend::autodiff::{checkpoint::strategy::CheckpointStrategy, Autodiff};
use burn::backend::{backend_extension, tensor::FloatTensor, Dispatch, ExtensionType, TensorMetadata};
use burn::prelude::*;

pub use host::{AdamHyper, AdamInputs};

use super::host_op::{constant_output, read_host, write_host};

/// The updated parameter and moments, flat tensors of one length.
#[derive(ExtensionType, Debug)]
pub struct AdamUpdate<B: burn::backend::Backend> {
    /// The parameter.
    pub x: FloatTensor<B>,
    /// The first moment.
    pub m: FloatTensor<B>,
    /// The second moment.
    pub v: FloatTensor<B>,
}

/// The Adam update op on every backend.
#[allow(deprecated)]
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait AdamStepOps: burn::backend::Backend {
    /// The updated parameter and moments of parameter `x` with gradient `g` and moments `m`, `v`.
    fn adam_step(
        x: FloatTensor<Self>,
        g: FloatTensor<Self>,
        m: FloatTensor<Self>,
        v: FloatTensor<Self>,
        h: AdamHyper,
    ) -> AdamUpdate<Self>;
}

/// One update of the flat parameter `x` with gradient `g` and moments `m`, `v` (all of one length, no autodiff):
/// (x′, m′, v′).
pub fn adam_step(x: Tensor<1>, g: Tensor<1>, m: Tensor<1>, v: Tensor<1>, h: AdamHyper) -> [Tensor<1>; 3] {
    let out = Dispatch::adam_step(x.into_dispatch(), g.into_dispatch(), m.into_dispatch(), v.into_dispatch(), h);
    [out.x, out.m, out.v].map(Tensor::<1>::from_dispatch)
}

fn host_step<B: burn::backend::Backend>(
    x: FloatTensor<B>,
    g: FloatTensor<B>,
    m: FloatTensor<B>,
    v: FloatTensor<B>,
    h: AdamHyper,
) -> AdamUpdate<B> {
    let device = x.device();
    let (shape, x) = read_host::<B>(x);
    let (g, m, v) = (read_host::<B>(g).1, read_host::<B>(m).1, read_host::<B>(v).1);
    let (xo, mo, vo) = host::step(AdamInputs { x: &x, g: &g, m: &m, v: &v }, h);
    AdamUpdate {
        x: write_host::<B>(xo, shape.clone(), &device),
        m: write_host::<B>(mo, shape.clone(), &device),
        v: write_host::<B>(vo, shape, &device),
    }
}

macro_rules! host_arm {
    ($backend:ty) => {
        impl AdamStepOps for $backend {
            fn adam_step(
                x: FloatTensor<Self>,
                g: FloatTensor<Self>,
                m: FloatTensor<Self>,
                v: FloatTensor<Self>,
                h: AdamHyper,
            ) -> AdamUpdate<Self> {
                host_step::<Self>(x, g, m, v, h)
            }
        }
    };
}

host_arm!(burn::backend::Flex);
host_arm!(burn::backend::NdArray);
host_arm!(burn::backend::wgpu::CubeBackend);

impl<B: AdamStepOps, C: CheckpointStrategy> AdamStepOps for Autodiff<B, C> {
    fn adam_step(
        x: FloatTensor<Self>,
        g: FloatTensor<Self>,
        m: FloatTensor<Self>,
        v: FloatTensor<Self>,
        h: AdamHyper,
    ) -> AdamUpdate<Self> {
        // An optimiser step is outside the graph: its results are constants.
        let (x, gx) = x.into_parts();
        let (g, _) = g.into_parts();
        let (m, gm) = m.into_parts();
        let (v, gv) = v.into_parts();
        let out = B::adam_step(x, g, m, v, h);
        AdamUpdate {
            x: constant_output::<B, C>(gx, out.x),
            m: constant_output::<B, C>(gm, out.m),
            v: constant_output::<B, C>(gv, out.v),
        }
    }
}
