//! The differentiable 3D Gaussian splat renderer.
//!
//! Semantics follow the INRIA rasterizer that GaussianAvatars uses (with gsplat's options where they differ): EWA
//! projection with the 1.3·tan(fov) clamp, 0.3 low-pass dilation, 16×16 tiles, front-to-back compositing with the
//! 1/255 skip and the 1e-4 transmittance stop, SH colour up to degree 3. The renderer is one burn backend-extension
//! op ([`op::SplatOps`]) with a CPU implementation (flex and ndarray, [`cpu`]), a wgpu implementation with our WGSL
//! kernels ([`gpu`]) and a hand-written autodiff backward, so models upstream (the head model, the alignment) receive
//! gradients through it.

pub mod bench;
pub mod camera;
pub mod cpu;
pub mod gpu;
pub mod image_io;
pub mod math;
pub mod op;
pub mod ply;
pub mod surfel;

use burn::prelude::*;

pub use camera::Camera;
pub use op::{RenderOptions, RenderSetup};
pub use surfel::{render_surfels, SurfelOptions, SurfelOutput, Surfels};

/// Number of image channels the op produces: r, g, b, alpha, accumulated depth.
pub const OUT_CHANNELS: usize = 5;
/// Tile size in pixels (both axes).
pub const TILE: u32 = 16;

/// Tiles per row and per column of `camera`'s image.
pub fn tile_grid(camera: &Camera) -> (u32, u32) {
    (camera.width.div_ceil(TILE), camera.height.div_ceil(TILE))
}

/// A set of 3D Gaussians in the stored (pre-activation) parametrisation.
#[derive(Debug, Clone)]
pub struct Gaussians {
    /// World positions \[N,3\].
    pub means: Tensor<2>,
    /// Rotations as unnormalised quaternions w,x,y,z \[N,4\].
    pub quats: Tensor<2>,
    /// Log scales \[N,3\].
    pub log_scales: Tensor<2>,
    /// Logit opacities \[N\].
    pub logit_opacities: Tensor<1>,
    /// SH coefficients \[N,K,3\], K = (degree+1)², coefficient-major.
    pub sh: Tensor<3>,
}

impl Gaussians {
    /// Number of Gaussians.
    pub fn len(&self) -> usize {
        self.means.dims()[0]
    }

    /// Whether there are no Gaussians.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The SH degree the coefficients can express.
    pub fn sh_degree(&self) -> u32 {
        let k = self.sh.dims()[1];
        (k as f32).sqrt().round() as u32 - 1
    }

    /// The device the tensors live on.
    pub fn device(&self) -> Device {
        self.means.device()
    }
}

/// What one render returns. All images are row-major, `H` rows by `W` columns.
#[derive(Debug, Clone)]
pub struct RenderOutput {
    /// Colour composited over the background \[H,W,3\] (not clamped).
    pub rgb: Tensor<3>,
    /// Accumulated opacity 1 − T_final \[H,W\].
    pub alpha: Tensor<2>,
    /// Alpha-weighted camera depth Σ wᵢ zᵢ \[H,W\]; divide by `alpha` for the expected depth.
    pub depth: Tensor<2>,
    /// Per-Gaussian screen radius in pixels (INRIA's 3σ rule); 0 for culled Gaussians \[N\]. Not differentiable.
    pub radii: Tensor<1>,
}

impl RenderOutput {
    /// Expected depth Σ wᵢ zᵢ / Σ wᵢ, 0 where nothing was hit.
    pub fn expected_depth(&self) -> Tensor<2> {
        let a = self.alpha.clone();
        self.depth.clone() / a.clamp_min(1e-6)
    }

    /// Which Gaussians were rendered (radius > 0) \[N\].
    pub fn visible(&self) -> Tensor<1, Bool> {
        self.radii.clone().greater_elem(0.0)
    }
}

/// Renders `gaussians` from `camera` over `background` (\[3\] rgb).
///
/// `grad_probe`, when given, must be an \[N\] tensor (zeros, usually `require_grad`): after `backward`, its gradient
/// holds each Gaussian's screen-space mean-gradient norm ‖∂L/∂μ₂‖ in NDC units, the densification statistic of
/// GaussianAvatars. Its value does not affect the render.
pub fn render(
    gaussians: &Gaussians,
    camera: &Camera,
    background: Tensor<1>,
    options: &RenderOptions,
    grad_probe: Option<Tensor<1>>,
) -> RenderOutput {
    let n = gaussians.len();
    let device = gaussians.device();
    let probe = grad_probe.unwrap_or_else(|| Tensor::zeros([n], &device));
    let setup = RenderSetup::new(*camera, *options, gaussians.sh.dims()[1]);
    let (image, radii) = op::render_op(gaussians, background, probe, setup);
    let [h, w] = [camera.height as usize, camera.width as usize];
    let rgb = image.clone().slice(s![.., .., 0..3]);
    let alpha = image.clone().slice(s![.., .., 3..4]).reshape([h, w]);
    let depth = image.slice(s![.., .., 4..5]).reshape([h, w]);
    RenderOutput { rgb, alpha, depth, radii }
}
