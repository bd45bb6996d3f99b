//! The renderer's compositing as one differentiable op on the CPU backends: merge each ray's coarse and fine
//! samples in depth order, march them, and return colour, expected depth and opacity per ray.
//!
//! As burn ops ([`composed`]) the merge and the march are two concatenations, two row gathers and about thirty
//! small elementwise, cumulative-product and reduction passes, forward and backward, each a graph node and a
//! buffer; at the tiny configuration they were a tenth of a PTI step. Here the forward is one pass over the rays
//! and the backward its exact adjoint ([`host`]), with the merge order, the sorted depths and the depth range
//! constants of the op (they carry no gradient in PanoHead). [`composite`] takes this op where the generator's host
//! ops apply and the composed ops elsewhere (wgpu); the op's wgpu arm is the host path, for completeness.

// burn-ndarray is deprecated upstream; the design keeps it selectable, so its backend is named here on purpose.
#![allow(deprecated)]

pub mod composed;
pub mod host;

use std::sync::Arc;

use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff,
};
use burn::backend::{backend_extension, tensor::FloatTensor, Dispatch, ExtensionType, TensorMetadata};
use burn::prelude::*;

pub use host::RayPlan;

use super::host_op::{constant_output, read_host, write_host, HostData};
use super::im2col::host_ops_apply;

/// The op's per-sample inputs: colours [N, R·S, C] and raw densities [N, R·S, 1], coarse and fine.
#[derive(ExtensionType, Debug, Clone)]
pub struct SampleTensors<B: burn::backend::Backend> {
    /// Coarse colours.
    pub colors_coarse: FloatTensor<B>,
    /// Fine colours.
    pub colors_fine: FloatTensor<B>,
    /// Coarse raw densities.
    pub sigma_coarse: FloatTensor<B>,
    /// Fine raw densities.
    pub sigma_fine: FloatTensor<B>,
}

/// The compositing op on every backend.
#[allow(deprecated)]
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait CompositeOps: burn::backend::Backend {
    /// Samples → [rays, C + 2] rows of (colour, depth, opacity).
    fn composite_rays(#[extension_type] samples: SampleTensors<Self>, plan: Arc<RayPlan>) -> FloatTensor<Self>;
    /// The samples' gradients for the output gradient [rays, C + 2].
    fn composite_rays_backward(
        #[extension_type] samples: SampleTensors<Self>,
        grad: FloatTensor<Self>,
        plan: Arc<RayPlan>,
    ) -> SampleTensors<Self>;
}

/// The composited (features [N, R, C], depth [N, R, 1], opacity [N, R, 1]) of `n` cameras' rays from coarse and
/// fine colours [N, R·S, C] and raw densities [N, R·S, 1]: the fused op where the host ops apply, else [`composed`].
pub fn composite(
    colors: [Tensor<3>; 2],
    sigma: [Tensor<3>; 2],
    plan: RayPlan,
    n: usize,
) -> (Tensor<3>, Tensor<3>, Tensor<3>) {
    if host_ops_apply(&colors[0].device()) {
        composite_fused(colors, sigma, plan, n)
    } else {
        composed::composite(colors, sigma, &plan, n)
    }
}

/// [`composite`] through the fused op on any backend.
pub fn composite_fused(
    colors: [Tensor<3>; 2],
    sigma: [Tensor<3>; 2],
    plan: RayPlan,
    n: usize,
) -> (Tensor<3>, Tensor<3>, Tensor<3>) {
    let (c, r) = (plan.channels, plan.rays / n.max(1));
    let [colors_coarse, colors_fine] = colors.map(Tensor::into_dispatch);
    let [sigma_coarse, sigma_fine] = sigma.map(Tensor::into_dispatch);
    let samples = SampleTensors { colors_coarse, colors_fine, sigma_coarse, sigma_fine };
    let out = Tensor::<2>::from_dispatch(Dispatch::composite_rays(samples, Arc::new(plan))).reshape([n, r, c + 2]);
    (out.clone().narrow(2, 0, c), out.clone().narrow(2, c, 1), out.narrow(2, c + 1, 1))
}

/// The four sample tensors' values on the host.
struct HostSamples([HostData; 4]);

impl HostSamples {
    fn read<B: burn::backend::Backend>(t: SampleTensors<B>) -> Self {
        Self([t.colors_coarse, t.colors_fine, t.sigma_coarse, t.sigma_fine].map(|x| read_host::<B>(x).1))
    }

    fn view(&self) -> host::Samples<'_> {
        let [cc, cf, sc, sf] = &self.0;
        host::Samples { colors_coarse: cc, colors_fine: cf, sigma_coarse: sc, sigma_fine: sf }
    }
}

fn host_forward<B: burn::backend::Backend>(t: SampleTensors<B>, plan: &RayPlan) -> FloatTensor<B> {
    let device = t.colors_coarse.device();
    let samples = HostSamples::read::<B>(t);
    write_host::<B>(host::forward(samples.view(), plan), vec![plan.rays, plan.outputs()], &device)
}

fn host_backward<B: burn::backend::Backend>(
    t: SampleTensors<B>,
    grad: FloatTensor<B>,
    plan: &RayPlan,
) -> SampleTensors<B> {
    let device = t.colors_coarse.device();
    let shapes = [&t.colors_coarse, &t.colors_fine, &t.sigma_coarse, &t.sigma_fine].map(|x| x.shape().to_vec());
    let samples = HostSamples::read::<B>(t);
    let (_, g) = read_host::<B>(grad);
    let d = host::backward(samples.view(), plan, &g);
    let [s0, s1, s2, s3] = shapes;
    SampleTensors {
        colors_coarse: write_host::<B>(d.colors_coarse, s0, &device),
        colors_fine: write_host::<B>(d.colors_fine, s1, &device),
        sigma_coarse: write_host::<B>(d.sigma_coarse, s2, &device),
        sigma_fine: write_host::<B>(d.sigma_fine, s3, &device),
    }
}

macro_rules! host_arm {
    ($backend:ty) => {
        impl CompositeOps for $backend {
            fn composite_rays(samples: SampleTensors<Self>, plan: Arc<RayPlan>) -> FloatTensor<Self> {
                host_forward::<Self>(samples, &plan)
            }
            fn composite_rays_backward(
                samples: SampleTensors<Self>,
                grad: FloatTensor<Self>,
                plan: Arc<RayPlan>,
            ) -> SampleTensors<Self> {
                host_backward::<Self>(samples, grad, &plan)
            }
        }
    };
}

host_arm!(burn::backend::Flex);
host_arm!(burn::backend::NdArray);
host_arm!(burn::backend::wgpu::CubeBackend);

impl<B: CompositeOps, C: CheckpointStrategy> CompositeOps for Autodiff<B, C> {
    fn composite_rays(samples: SampleTensors<Self>, plan: Arc<RayPlan>) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct CompositeBackward;
        impl<B: CompositeOps> Backward<B, 4> for CompositeBackward {
            type State = (SampleTensors<B>, Arc<RayPlan>);
            fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _c: &mut Checkpointer) {
                let grad = grads.consume::<B>(&ops.node);
                let (samples, plan) = ops.state;
                let d = B::composite_rays_backward(samples, grad, plan);
                let parts = [d.colors_coarse, d.colors_fine, d.sigma_coarse, d.sigma_fine];
                for (parent, g) in ops.parents.into_iter().zip(parts) {
                    if let Some(node) = parent {
                        grads.register::<B>(node.id, g);
                    }
                }
            }
        }
        let (inner, guards) = split_samples::<B, C>(samples);
        match CompositeBackward.prepare::<C>(guards).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = B::composite_rays(inner.clone(), plan.clone());
                prep.finish((inner, plan), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::composite_rays(inner, plan)),
        }
    }

    fn composite_rays_backward(
        samples: SampleTensors<Self>,
        grad: FloatTensor<Self>,
        plan: Arc<RayPlan>,
    ) -> SampleTensors<Self> {
        // Second-order gradients are not needed by any caller: the results are constants of the graph.
        let (inner, [gcc, gcf, gsc, gsf]) = split_samples::<B, C>(samples);
        let (g, _) = grad.into_parts();
        let d = B::composite_rays_backward(inner, g, plan);
        SampleTensors {
            colors_coarse: constant_output::<B, C>(gcc, d.colors_coarse),
            colors_fine: constant_output::<B, C>(gcf, d.colors_fine),
            sigma_coarse: constant_output::<B, C>(gsc, d.sigma_coarse),
            sigma_fine: constant_output::<B, C>(gsf, d.sigma_fine),
        }
    }
}

/// The inner primitives and the graph guards of the four sample tensors.
fn split_samples<B: burn::backend::Backend, C: CheckpointStrategy>(
    t: SampleTensors<Autodiff<B, C>>,
) -> (SampleTensors<B>, [burn::backend::autodiff::ops::NodeGuard; 4]) {
    let (cc, gcc) = t.colors_coarse.into_parts();
    let (cf, gcf) = t.colors_fine.into_parts();
    let (sc, gsc) = t.sigma_coarse.into_parts();
    let (sf, gsf) = t.sigma_fine.into_parts();
    (SampleTensors { colors_coarse: cc, colors_fine: cf, sigma_coarse: sc, sigma_fine: sf }, [gcc, gcf, gsc, gsf])
}
