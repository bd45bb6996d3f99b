//! The surfel renderer as a burn backend-extension op, with its hand-written autodiff backward.
//!
//! `surfel_forward` rasterises and returns, besides the image, what the backward replays (projected surfels,
//! sorted intersections, tile ranges, final transmittance, distortion sums, last and median contributor per pixel).
//! `surfel_backward` turns the image gradient into gradients of every input. The `Autodiff` implementation records
//! one node with eight parents (means, quaternions, log-scales, opacities, SH, Jacobians, background, gradient
//! probe). CPU backends (flex, ndarray) share [`super::cpu`]; the CubeCL backend (wgpu) runs the WGSL kernels of
//! [`super::gpu`].

// burn-ndarray is deprecated upstream; the design keeps it selectable, so its backend is named here on purpose.
#![allow(deprecated)]

use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff,
};
use burn::backend::tensor::{FloatTensor, IntTensor};
use burn::backend::AutodiffBackend;
use burn::backend::{backend_extension, Dispatch, ExtensionType};
use burn::prelude::*;

use super::{SurfelSetup, Surfels};

/// The op's tensor inputs, in the stored parametrisation.
#[derive(ExtensionType, Debug)]
pub struct SurfelInputs<B: burn::backend::Backend> {
    /// \[N,3\] world positions.
    pub means: FloatTensor<B>,
    /// \[N,4\] unnormalised quaternions w, x, y, z.
    pub quats: FloatTensor<B>,
    /// \[N,2\] log scales.
    pub log_scales: FloatTensor<B>,
    /// \[N\] logit opacities.
    pub opacities: FloatTensor<B>,
    /// \[N,K,3\] SH coefficients.
    pub sh: FloatTensor<B>,
    /// \[N,3,3\] row-major Jacobians when the setup says so, else a \[1\] placeholder.
    pub jacobians: FloatTensor<B>,
    /// \[3\] background colour.
    pub background: FloatTensor<B>,
    /// Zero-valued \[N\] input whose gradient receives the screen-translation gradient norm.
    pub probe: FloatTensor<B>,
}

impl<B: burn::backend::Backend> Clone for SurfelInputs<B> {
    fn clone(&self) -> Self {
        Self {
            means: self.means.clone(),
            quats: self.quats.clone(),
            log_scales: self.log_scales.clone(),
            opacities: self.opacities.clone(),
            sh: self.sh.clone(),
            jacobians: self.jacobians.clone(),
            background: self.background.clone(),
            probe: self.probe.clone(),
        }
    }
}

/// Forward results: the image, the radii, and the buffers the backward replays.
#[derive(ExtensionType, Debug)]
pub struct SurfelState<B: burn::backend::Backend> {
    /// \[H,W,10\]: r, g, b, alpha, Σ w z, normal (3), median depth, distortion.
    pub image: FloatTensor<B>,
    /// \[N\] pixel radius (0 = culled).
    pub radii: FloatTensor<B>,
    /// \[N, SURFEL_STRIDE\] projected surfels.
    pub projected: FloatTensor<B>,
    /// \[M\] surfel index of each intersection, sorted by (tile, depth).
    pub isect_ids: IntTensor<B>,
    /// \[tiles + 1\] start of each tile's range.
    pub tile_offsets: IntTensor<B>,
    /// \[H·W\] final transmittance.
    pub final_t: FloatTensor<B>,
    /// \[H·W·2\] the distortion's running sums at the end.
    pub dist_sums: FloatTensor<B>,
    /// \[H·W\] one past the absolute index of each pixel's last composited surfel.
    pub last: IntTensor<B>,
    /// \[H·W\] absolute index of the median-depth contributor (−1 for none).
    pub median: IntTensor<B>,
}

impl<B: burn::backend::Backend> Clone for SurfelState<B> {
    fn clone(&self) -> Self {
        Self {
            image: self.image.clone(),
            radii: self.radii.clone(),
            projected: self.projected.clone(),
            isect_ids: self.isect_ids.clone(),
            tile_offsets: self.tile_offsets.clone(),
            final_t: self.final_t.clone(),
            dist_sums: self.dist_sums.clone(),
            last: self.last.clone(),
            median: self.median.clone(),
        }
    }
}

/// Gradients of the op's inputs, shaped like them.
#[derive(ExtensionType, Debug)]
pub struct SurfelGrads<B: burn::backend::Backend> {
    /// \[N,3\].
    pub means: FloatTensor<B>,
    /// \[N,4\].
    pub quats: FloatTensor<B>,
    /// \[N,2\].
    pub log_scales: FloatTensor<B>,
    /// \[N\].
    pub opacities: FloatTensor<B>,
    /// \[N,K,3\].
    pub sh: FloatTensor<B>,
    /// Shaped like the Jacobian input (zeros for the placeholder).
    pub jacobians: FloatTensor<B>,
    /// \[3\].
    pub background: FloatTensor<B>,
    /// \[N\] ‖∂L/∂(screen translation)‖ in NDC units, not a true gradient.
    pub probe: FloatTensor<B>,
}

/// The surfel renderer op on every backend.
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait SurfelOps: burn::backend::Backend {
    /// Rasterises the surfels; the state holds the image and what the backward needs.
    fn surfel_forward(#[extension_type] inputs: SurfelInputs<Self>, setup: SurfelSetup) -> SurfelState<Self>;

    /// Gradients of all inputs from the gradient of the image \[H,W,10\].
    fn surfel_backward(
        #[extension_type] inputs: SurfelInputs<Self>,
        #[extension_type] state: SurfelState<Self>,
        grad_image: FloatTensor<Self>,
        setup: SurfelSetup,
    ) -> SurfelGrads<Self>;
}

impl SurfelOps for burn::backend::Flex {
    fn surfel_forward(inputs: SurfelInputs<Self>, setup: SurfelSetup) -> SurfelState<Self> {
        super::cpu::forward::<Self>(inputs, &setup)
    }
    fn surfel_backward(
        inputs: SurfelInputs<Self>,
        state: SurfelState<Self>,
        grad_image: FloatTensor<Self>,
        setup: SurfelSetup,
    ) -> SurfelGrads<Self> {
        super::cpu::backward::<Self>(inputs, state, grad_image, &setup)
    }
}

impl SurfelOps for burn::backend::NdArray {
    fn surfel_forward(inputs: SurfelInputs<Self>, setup: SurfelSetup) -> SurfelState<Self> {
        super::cpu::forward::<Self>(inputs, &setup)
    }
    fn surfel_backward(
        inputs: SurfelInputs<Self>,
        state: SurfelState<Self>,
        grad_image: FloatTensor<Self>,
        setup: SurfelSetup,
    ) -> SurfelGrads<Self> {
        super::cpu::backward::<Self>(inputs, state, grad_image, &setup)
    }
}

/// What the backward node keeps: the inner inputs, the forward state and the setup.
#[derive(Debug, Clone)]
struct SavedSurfelRender<B: burn::backend::Backend> {
    inputs: SurfelInputs<B>,
    state: SurfelState<B>,
    setup: SurfelSetup,
}

#[derive(Debug)]
struct SurfelRenderBackward;

impl<B: SurfelOps> Backward<B, 8> for SurfelRenderBackward {
    type State = SavedSurfelRender<B>;

    fn backward(self, ops: Ops<Self::State, 8>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let grad_image = grads.consume::<B>(&ops.node);
        let SavedSurfelRender { inputs, state, setup } = ops.state;
        let g = B::surfel_backward(inputs, state, grad_image, setup);
        let [means, quats, log_scales, opacities, sh, jacobians, background, probe] = ops.parents;
        let pairs = [
            (means, g.means),
            (quats, g.quats),
            (log_scales, g.log_scales),
            (opacities, g.opacities),
            (sh, g.sh),
            (jacobians, g.jacobians),
            (background, g.background),
            (probe, g.probe),
        ];
        for (node, grad) in pairs {
            if let Some(node) = node {
                grads.register::<B>(node.id, grad);
            }
        }
    }
}

/// The inner backend's view of the inputs (autodiff tracking dropped).
fn inner_inputs<B: SurfelOps, C: CheckpointStrategy>(inputs: SurfelInputs<Autodiff<B, C>>) -> SurfelInputs<B> {
    SurfelInputs {
        means: inputs.means.into_primitive(),
        quats: inputs.quats.into_primitive(),
        log_scales: inputs.log_scales.into_primitive(),
        opacities: inputs.opacities.into_primitive(),
        sh: inputs.sh.into_primitive(),
        jacobians: inputs.jacobians.into_primitive(),
        background: inputs.background.into_primitive(),
        probe: inputs.probe.into_primitive(),
    }
}

/// An autodiff tensor that no gradient flows through.
fn untracked<B: SurfelOps, C: CheckpointStrategy>(t: FloatTensor<B>) -> FloatTensor<Autodiff<B, C>> {
    <Autodiff<B, C> as AutodiffBackend>::from_inner(t)
}

impl<B: SurfelOps, C: CheckpointStrategy> SurfelOps for Autodiff<B, C> {
    fn surfel_forward(inputs: SurfelInputs<Self>, setup: SurfelSetup) -> SurfelState<Self> {
        let nodes = [
            inputs.means.node(),
            inputs.quats.node(),
            inputs.log_scales.node(),
            inputs.opacities.node(),
            inputs.sh.node(),
            inputs.jacobians.node(),
            inputs.background.node(),
            inputs.probe.node(),
        ];
        let inner = inner_inputs(inputs);
        let prepared = SurfelRenderBackward.prepare::<C>(nodes).compute_bound().stateful();
        let state = B::surfel_forward(inner.clone(), setup);
        let image_inner = state.image.clone();
        let image = match prepared {
            OpsKind::Tracked(prep) => {
                prep.finish(SavedSurfelRender { inputs: inner, state: state.clone(), setup }, image_inner)
            }
            OpsKind::UnTracked(prep) => prep.finish(image_inner),
        };
        SurfelState {
            image,
            radii: untracked::<B, C>(state.radii),
            projected: untracked::<B, C>(state.projected),
            isect_ids: state.isect_ids,
            tile_offsets: state.tile_offsets,
            final_t: untracked::<B, C>(state.final_t),
            dist_sums: untracked::<B, C>(state.dist_sums),
            last: state.last,
            median: state.median,
        }
    }

    /// Second-order derivatives are not supported: the backward runs on the inner values as constants.
    fn surfel_backward(
        inputs: SurfelInputs<Self>,
        state: SurfelState<Self>,
        grad_image: FloatTensor<Self>,
        setup: SurfelSetup,
    ) -> SurfelGrads<Self> {
        let inner_state = SurfelState::<B> {
            image: state.image.into_primitive(),
            radii: state.radii.into_primitive(),
            projected: state.projected.into_primitive(),
            isect_ids: state.isect_ids,
            tile_offsets: state.tile_offsets,
            final_t: state.final_t.into_primitive(),
            dist_sums: state.dist_sums.into_primitive(),
            last: state.last,
            median: state.median,
        };
        let g = B::surfel_backward(inner_inputs(inputs), inner_state, grad_image.into_primitive(), setup);
        SurfelGrads {
            means: untracked::<B, C>(g.means),
            quats: untracked::<B, C>(g.quats),
            log_scales: untracked::<B, C>(g.log_scales),
            opacities: untracked::<B, C>(g.opacities),
            sh: untracked::<B, C>(g.sh),
            jacobians: untracked::<B, C>(g.jacobians),
            background: untracked::<B, C>(g.background),
            probe: untracked::<B, C>(g.probe),
        }
    }
}

/// Runs the forward op on tensors; returns the image \[H,W,10\] and the radii \[N\]. `jacobians` must be the
/// \[N,3,3\] tensor when `setup.jacobians` is set, and any tensor otherwise.
pub fn surfel_render_op(
    s: &Surfels,
    jacobians: Tensor<3>,
    background: Tensor<1>,
    probe: Tensor<1>,
    setup: SurfelSetup,
) -> (Tensor<3>, Tensor<1>) {
    let inputs = SurfelInputs::<Dispatch> {
        means: s.means.clone().into_dispatch(),
        quats: s.quats.clone().into_dispatch(),
        log_scales: s.log_scales.clone().into_dispatch(),
        opacities: s.logit_opacities.clone().into_dispatch(),
        sh: s.sh.clone().into_dispatch(),
        jacobians: jacobians.into_dispatch(),
        background: background.into_dispatch(),
        probe: probe.into_dispatch(),
    };
    let state = <Dispatch as SurfelOps>::surfel_forward(inputs, setup);
    (Tensor::from_dispatch(state.image), Tensor::from_dispatch(state.radii))
}
