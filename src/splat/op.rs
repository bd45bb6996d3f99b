//! The renderer as a burn backend-extension op, with its hand-written autodiff backward.
//!
//! `splat_forward` rasterises and returns, besides the image, everything the backward needs (projected splats,
//! sorted intersections, tile ranges, final transmittance and last contributor per pixel). `splat_backward` turns
//! the image gradient into gradients of every input. The `Autodiff` implementation records one node with seven
//! parents (means, quaternions, log-scales, opacities, SH, background, gradient probe), so any model upstream of
//! the Gaussians receives gradients through the render. CPU backends (flex, ndarray) share [`super::cpu`]; the
//! CubeCL backend (wgpu) runs our WGSL kernels in [`super::gpu`].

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

use super::{Camera, Gaussians};

/// How many pixels a splat's tile rectangle covers, and so which tiles it is sorted into.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RadiusRule {
    /// INRIA: r = ceil(3·sqrt(λ_max)), isotropic (GaussianAvatars parity).
    Inria3Sigma,
    /// gsplat ≥ 1.5: per axis ceil(k·sqrt(Σᵢᵢ)), k = min(3.33, sqrt(2·ln(255·o))).
    GsplatOpacityAware,
}

/// When compositing stops: INRIA stops when T_next < 1e-4, gsplat when T_next ≤ 1e-4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopRule {
    /// Stop when T_next < 1e-4 (INRIA, GaussianAvatars).
    Less,
    /// Stop when T_next ≤ 1e-4 (gsplat).
    LessEqual,
}

/// Renderer options (docs/renderer.md §11). The default is GaussianAvatars parity except for the near plane.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RenderOptions {
    /// Upper clamp of a splat's alpha: 0.99 (INRIA, GaussianAvatars, gsplat ≥ 1.6) or 0.999 (gsplat ≤ 1.5, brush).
    pub max_alpha: f32,
    /// Near plane: splats with camera depth ≤ near are culled.
    pub near: f32,
    /// Far plane: splats with camera depth ≥ far are culled.
    pub far: f32,
    /// Low-pass dilation added to the 2D covariance diagonal.
    pub eps2d: f32,
    /// Antialiased mode: scale opacity by sqrt(det(Σ₂)/det(Σ₂ + eps2d·I)).
    pub antialiased: bool,
    /// Active SH degree (0..=3); bases beyond it are ignored. Clamped to what the coefficients hold.
    pub sh_degree: u32,
    /// Tile-rectangle rule.
    pub radius_rule: RadiusRule,
    /// Early-stop comparison.
    pub stop_rule: StopRule,
    /// Replace the hard 1/255 alpha cut-off by a C¹ band of this half-width (0 = hard cut-off). Only for
    /// finite-difference tests: it makes the image a differentiable function of the inputs.
    pub smooth_cutoff: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            max_alpha: 0.99,
            near: 0.01,
            far: 1e10,
            eps2d: 0.3,
            antialiased: false,
            sh_degree: 3,
            radius_rule: RadiusRule::Inria3Sigma,
            stop_rule: StopRule::Less,
            smooth_cutoff: 0.0,
        }
    }
}

impl RenderOptions {
    /// The settings of the gsplat fixtures (gsplat ≤ 1.5 classic mode): max alpha 0.999, opacity-aware radius,
    /// stop at T ≤ 1e-4, near 0.01, far 1e12.
    pub fn gsplat_classic() -> Self {
        Self {
            max_alpha: 0.999,
            far: 1e12,
            radius_rule: RadiusRule::GsplatOpacityAware,
            stop_rule: StopRule::LessEqual,
            ..Self::default()
        }
    }
}

/// Everything about one render that is not a tensor: camera, options and the SH layout.
#[derive(Debug, Clone, Copy)]
pub struct RenderSetup {
    /// The camera rendered from (OpenCV axes, pixel intrinsics).
    pub camera: Camera,
    /// The renderer options.
    pub options: RenderOptions,
    /// Number of SH coefficients per channel in the input tensor (K).
    pub sh_coeffs: usize,
    /// Number of bases actually evaluated: min(K, (active degree + 1)²).
    pub sh_active: usize,
}

impl RenderSetup {
    /// A setup for `camera` and `options` with K SH coefficients per channel.
    pub fn new(camera: Camera, options: RenderOptions, sh_coeffs: usize) -> Self {
        let d = options.sh_degree.min(3) as usize;
        Self { camera, options, sh_coeffs, sh_active: sh_coeffs.min((d + 1) * (d + 1)) }
    }

    /// Tiles per row and per column.
    pub fn tile_grid(&self) -> (u32, u32) {
        super::tile_grid(&self.camera)
    }
}

/// The op's tensor inputs, in the stored parametrisation.
#[derive(ExtensionType, Debug)]
pub struct SplatInputs<B: burn::backend::Backend> {
    /// \[N,3\] world positions.
    pub means: FloatTensor<B>,
    /// \[N,4\] unnormalised quaternions w, x, y, z.
    pub quats: FloatTensor<B>,
    /// \[N,3\] log scales.
    pub log_scales: FloatTensor<B>,
    /// \[N\] logit opacities.
    pub opacities: FloatTensor<B>,
    /// \[N,K,3\] SH coefficients, coefficient-major.
    pub sh: FloatTensor<B>,
    /// \[3\] background colour.
    pub background: FloatTensor<B>,
    /// Zero-valued \[N\] input whose gradient receives the screen-space mean-gradient norm.
    pub probe: FloatTensor<B>,
}

impl<B: burn::backend::Backend> Clone for SplatInputs<B> {
    fn clone(&self) -> Self {
        Self {
            means: self.means.clone(),
            quats: self.quats.clone(),
            log_scales: self.log_scales.clone(),
            opacities: self.opacities.clone(),
            sh: self.sh.clone(),
            background: self.background.clone(),
            probe: self.probe.clone(),
        }
    }
}

/// Forward results: the image, the radii, and the buffers the backward replays.
#[derive(ExtensionType, Debug)]
pub struct SplatState<B: burn::backend::Backend> {
    /// \[H,W,5\]: r, g, b, alpha, accumulated depth.
    pub image: FloatTensor<B>,
    /// \[N\] pixel radius (0 = culled).
    pub radii: FloatTensor<B>,
    /// [N, PROJ_STRIDE] projected splats (see `math::Projected`).
    pub projected: FloatTensor<B>,
    /// \[M\] splat index of each intersection, sorted by (tile, depth).
    pub isect_ids: IntTensor<B>,
    /// [tiles + 1] start of each tile's range in `isect_ids`.
    pub tile_offsets: IntTensor<B>,
    /// [H·W] final transmittance.
    pub final_t: FloatTensor<B>,
    /// [H·W] one past the (absolute) index into `isect_ids` of each pixel's last composited splat.
    pub last: IntTensor<B>,
}

impl<B: burn::backend::Backend> Clone for SplatState<B> {
    fn clone(&self) -> Self {
        Self {
            image: self.image.clone(),
            radii: self.radii.clone(),
            projected: self.projected.clone(),
            isect_ids: self.isect_ids.clone(),
            tile_offsets: self.tile_offsets.clone(),
            final_t: self.final_t.clone(),
            last: self.last.clone(),
        }
    }
}

/// Gradients of the op's inputs, shaped like them.
#[derive(ExtensionType, Debug)]
pub struct SplatGrads<B: burn::backend::Backend> {
    /// \[N,3\] gradient of the means.
    pub means: FloatTensor<B>,
    /// \[N,4\] gradient of the unnormalised quaternions.
    pub quats: FloatTensor<B>,
    /// \[N,3\] gradient of the log scales.
    pub log_scales: FloatTensor<B>,
    /// \[N\] gradient of the logit opacities.
    pub opacities: FloatTensor<B>,
    /// \[N,K,3\] gradient of the SH coefficients.
    pub sh: FloatTensor<B>,
    /// \[3\] gradient of the background colour.
    pub background: FloatTensor<B>,
    /// \[N\] screen-space mean-gradient norm ‖∂L/∂μ₂‖ in NDC units (the densification statistic), not a true gradient.
    pub probe: FloatTensor<B>,
}

/// The renderer op on every backend.
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait SplatOps: burn::backend::Backend {
    /// Rasterises the splats; the state holds the image and what the backward needs.
    fn splat_forward(#[extension_type] inputs: SplatInputs<Self>, setup: RenderSetup) -> SplatState<Self>;

    /// Gradients of all inputs from the gradient of the image \[H,W,5\].
    fn splat_backward(
        #[extension_type] inputs: SplatInputs<Self>,
        #[extension_type] state: SplatState<Self>,
        grad_image: FloatTensor<Self>,
        setup: RenderSetup,
    ) -> SplatGrads<Self>;
}

impl SplatOps for burn::backend::Flex {
    fn splat_forward(inputs: SplatInputs<Self>, setup: RenderSetup) -> SplatState<Self> {
        super::cpu::forward::<Self>(inputs, &setup)
    }
    fn splat_backward(
        inputs: SplatInputs<Self>,
        state: SplatState<Self>,
        grad_image: FloatTensor<Self>,
        setup: RenderSetup,
    ) -> SplatGrads<Self> {
        super::cpu::backward::<Self>(inputs, state, grad_image, &setup)
    }
}

#[allow(deprecated)]
impl SplatOps for burn::backend::NdArray {
    fn splat_forward(inputs: SplatInputs<Self>, setup: RenderSetup) -> SplatState<Self> {
        super::cpu::forward::<Self>(inputs, &setup)
    }
    fn splat_backward(
        inputs: SplatInputs<Self>,
        state: SplatState<Self>,
        grad_image: FloatTensor<Self>,
        setup: RenderSetup,
    ) -> SplatGrads<Self> {
        super::cpu::backward::<Self>(inputs, state, grad_image, &setup)
    }
}

/// What the backward node keeps: the inner inputs, the forward state and the setup.
#[derive(Debug, Clone)]
struct SavedRender<B: burn::backend::Backend> {
    inputs: SplatInputs<B>,
    state: SplatState<B>,
    setup: RenderSetup,
}

#[derive(Debug)]
struct RenderBackward;

impl<B: SplatOps> Backward<B, 7> for RenderBackward {
    type State = SavedRender<B>;

    fn backward(self, ops: Ops<Self::State, 7>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let grad_image = grads.consume::<B>(&ops.node);
        let SavedRender { inputs, state, setup } = ops.state;
        let g = B::splat_backward(inputs, state, grad_image, setup);
        let [means, quats, log_scales, opacities, sh, background, probe] = ops.parents;
        let pairs = [
            (means, g.means),
            (quats, g.quats),
            (log_scales, g.log_scales),
            (opacities, g.opacities),
            (sh, g.sh),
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
fn inner_inputs<B: SplatOps, C: CheckpointStrategy>(inputs: SplatInputs<Autodiff<B, C>>) -> SplatInputs<B> {
    SplatInputs {
        means: inputs.means.into_primitive(),
        quats: inputs.quats.into_primitive(),
        log_scales: inputs.log_scales.into_primitive(),
        opacities: inputs.opacities.into_primitive(),
        sh: inputs.sh.into_primitive(),
        background: inputs.background.into_primitive(),
        probe: inputs.probe.into_primitive(),
    }
}

/// An autodiff tensor that no gradient flows through.
fn untracked<B: SplatOps, C: CheckpointStrategy>(t: FloatTensor<B>) -> FloatTensor<Autodiff<B, C>> {
    <Autodiff<B, C> as AutodiffBackend>::from_inner(t)
}

impl<B: SplatOps, C: CheckpointStrategy> SplatOps for Autodiff<B, C> {
    fn splat_forward(inputs: SplatInputs<Self>, setup: RenderSetup) -> SplatState<Self> {
        let nodes = [
            inputs.means.node(),
            inputs.quats.node(),
            inputs.log_scales.node(),
            inputs.opacities.node(),
            inputs.sh.node(),
            inputs.background.node(),
            inputs.probe.node(),
        ];
        let inner = inner_inputs(inputs);
        let prepared = RenderBackward.prepare::<C>(nodes).compute_bound().stateful();
        let state = B::splat_forward(inner.clone(), setup);
        let image_inner = state.image.clone();
        let image = match prepared {
            OpsKind::Tracked(prep) => {
                prep.finish(SavedRender { inputs: inner, state: state.clone(), setup }, image_inner)
            }
            OpsKind::UnTracked(prep) => prep.finish(image_inner),
        };
        SplatState {
            image,
            radii: untracked::<B, C>(state.radii),
            projected: untracked::<B, C>(state.projected),
            isect_ids: state.isect_ids,
            tile_offsets: state.tile_offsets,
            final_t: untracked::<B, C>(state.final_t),
            last: state.last,
        }
    }

    /// Second-order derivatives are not supported: the backward runs on the inner values as constants.
    fn splat_backward(
        inputs: SplatInputs<Self>,
        state: SplatState<Self>,
        grad_image: FloatTensor<Self>,
        setup: RenderSetup,
    ) -> SplatGrads<Self> {
        let inner_inputs = inner_inputs(inputs);
        let inner_state = SplatState::<B> {
            image: state.image.into_primitive(),
            radii: state.radii.into_primitive(),
            projected: state.projected.into_primitive(),
            isect_ids: state.isect_ids,
            tile_offsets: state.tile_offsets,
            final_t: state.final_t.into_primitive(),
            last: state.last,
        };
        let g = B::splat_backward(inner_inputs, inner_state, grad_image.into_primitive(), setup);
        SplatGrads {
            means: untracked::<B, C>(g.means),
            quats: untracked::<B, C>(g.quats),
            log_scales: untracked::<B, C>(g.log_scales),
            opacities: untracked::<B, C>(g.opacities),
            sh: untracked::<B, C>(g.sh),
            background: untracked::<B, C>(g.background),
            probe: untracked::<B, C>(g.probe),
        }
    }
}

/// Runs the forward op on tensors; returns the image \[H,W,5\] and the radii \[N\].
pub fn render_op(g: &Gaussians, background: Tensor<1>, probe: Tensor<1>, setup: RenderSetup) -> (Tensor<3>, Tensor<1>) {
    let inputs = SplatInputs::<Dispatch> {
        means: g.means.clone().into_dispatch(),
        quats: g.quats.clone().into_dispatch(),
        log_scales: g.log_scales.clone().into_dispatch(),
        opacities: g.logit_opacities.clone().into_dispatch(),
        sh: g.sh.clone().into_dispatch(),
        background: background.into_dispatch(),
        probe: probe.into_dispatch(),
    };
    let state = <Dispatch as SplatOps>::splat_forward(inputs, setup);
    (Tensor::from_dispatch(state.image), Tensor::from_dispatch(state.radii))
}
