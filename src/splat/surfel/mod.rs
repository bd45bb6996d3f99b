//! The differentiable 2D Gaussian surfel renderer (docs/renderer.md §9), SurFhead's primitive.
//!
//! A surfel is a planar Gaussian disk: a centre, a rotation whose first two axes span the disk, two log scales,
//! an opacity, SH colour and optionally SurFhead's per-surfel Jacobian J, which deforms the disk's tangents as
//! L = J·R·S. There is no EWA approximation: per surfel a ray-to-splat homography H = K·[t_u, t_v, μ_c] maps disk
//! coordinates to pixels, each pixel intersects its ray with the disk exactly (with 2DGS's low-pass fallback for
//! disks seen edge-on), and compositing is the 3D renderer's (1/255 skip, α_max, 1e-4 stop). Besides colour and
//! alpha a render gives depth (Σ w z, expected and median), the camera-space normal map and the depth distortion
//! (SurFhead's mapped-depth form or gsplat's).
//!
//! Like [`crate::splat`] the renderer is one burn backend-extension op ([`op::SurfelOps`]) with a CPU
//! implementation ([`cpu`]), a wgpu implementation ([`gpu`]) and a hand-written autodiff backward; tile keys,
//! the sort, prefix sums, tile offsets and the per-splat reduction are the 3D renderer's, only the projection and
//! the rasterisation are surfel kernels. `bench` times it on the 3D benchmark's scenes.

pub mod bench;
mod cloud;
pub mod cpu;
pub mod gpu;
pub mod math;
pub mod op;
mod options;
pub mod ply;

use burn::prelude::*;

use crate::splat::Camera;
pub use cloud::SurfelCloud;
pub use options::{DistortionForm, SurfelOptions, SurfelRadiusRule, SurfelSetup};
pub use ply::{read_surfel_ply, write_surfel_ply};

/// Channels of the op's image: r, g, b, alpha, Σ w z, normal x, y, z, median depth, distortion.
pub const SURFEL_CHANNELS: usize = 10;

/// A set of surfels in the stored (pre-activation) parametrisation.
#[derive(Debug, Clone)]
pub struct Surfels {
    /// World positions \[N,3\].
    pub means: Tensor<2>,
    /// Rotations as unnormalised quaternions w,x,y,z \[N,4\]; the disk spans the first two rotated axes.
    pub quats: Tensor<2>,
    /// Log scales of the two disk axes \[N,2\].
    pub log_scales: Tensor<2>,
    /// Logit opacities \[N\].
    pub logit_opacities: Tensor<1>,
    /// SH coefficients \[N,K,3\], K = (degree+1)², coefficient-major.
    pub sh: Tensor<3>,
    /// SurFhead's per-surfel deformation J \[N,3,3\] (row-major, world), tangents L = J·R·S; `None` = identity.
    pub jacobians: Option<Tensor<3>>,
}

impl Surfels {
    /// Number of surfels.
    pub fn len(&self) -> usize {
        self.means.dims()[0]
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The device the tensors live on.
    pub fn device(&self) -> Device {
        self.means.device()
    }
}

/// What one surfel render returns. All images are row-major, `H` rows by `W` columns.
#[derive(Debug, Clone)]
pub struct SurfelOutput {
    /// Colour composited over the background \[H,W,3\] (not clamped).
    pub rgb: Tensor<3>,
    /// Accumulated opacity 1 − T_final \[H,W\].
    pub alpha: Tensor<2>,
    /// Alpha-weighted camera depth of the ray hits Σ wᵢ zᵢ \[H,W\]; divide by `alpha` for the expected depth.
    pub depth: Tensor<2>,
    /// Depth of the hit at which the accumulated opacity passes 0.5 (the last one if it never does; 0 for none)
    /// \[H,W\].
    pub median_depth: Tensor<2>,
    /// Alpha-weighted unit normals Σ wᵢ nᵢ in **camera space** (OpenCV axes), each facing the camera \[H,W,3\];
    /// see [`SurfelOutput::normals_world`].
    pub normals: Tensor<3>,
    /// Depth distortion per pixel in the form the options chose \[H,W\].
    pub distortion: Tensor<2>,
    /// Per-surfel screen radius in pixels by the radius rule; 0 for culled surfels \[N\]. Not differentiable.
    pub radii: Tensor<1>,
}

impl SurfelOutput {
    /// Expected depth Σ wᵢ zᵢ / Σ wᵢ, 0 where nothing was hit.
    pub fn expected_depth(&self) -> Tensor<2> {
        self.depth.clone() / self.alpha.clone().clamp_min(1e-6)
    }

    /// Which surfels were rendered (radius > 0) \[N\].
    pub fn visible(&self) -> Tensor<1, Bool> {
        self.radii.clone().greater_elem(0.0)
    }

    /// The rendered normals rotated to world space (Wᵀ·n per pixel) \[H,W,3\].
    pub fn normals_world(&self, camera: &Camera) -> Tensor<3> {
        let [h, w, _] = self.normals.dims();
        let r = camera.rotation();
        let rows: Vec<f32> = (0..3).flat_map(|i| (0..3).map(move |j| r.col(j)[i])).collect();
        let rot = Tensor::<2>::from_data(TensorData::new(rows, [3, 3]), &self.normals.device());
        self.normals.clone().reshape([h * w, 3]).matmul(rot).reshape([h, w, 3])
    }
}

/// Renders `surfels` from `camera` over `background` (\[3\] rgb).
///
/// `grad_probe`, when given, must be an \[N\] tensor (zeros, usually `require_grad`): after `backward`, its gradient
/// holds each surfel's ‖∂L/∂δ‖ in NDC units, δ a screen-space translation of its footprint — the counterpart of
/// the 3D renderer's densification statistic. Its value does not affect the render.
pub fn render_surfels(
    surfels: &Surfels,
    camera: &Camera,
    background: Tensor<1>,
    options: &SurfelOptions,
    grad_probe: Option<Tensor<1>>,
) -> SurfelOutput {
    let n = surfels.len();
    let device = surfels.device();
    let probe = grad_probe.unwrap_or_else(|| Tensor::zeros([n], &device));
    let setup = SurfelSetup::new(*camera, *options, surfels.sh.dims()[1], surfels.jacobians.is_some());
    let jacobians = surfels.jacobians.clone().unwrap_or_else(|| Tensor::zeros([1, 1, 1], &device));
    let (image, radii) = op::surfel_render_op(surfels, jacobians, background, probe, setup);
    let [h, w] = [camera.height as usize, camera.width as usize];
    let channel = |c: usize| image.clone().slice(s![.., .., c..c + 1]).reshape([h, w]);
    SurfelOutput {
        rgb: image.clone().slice(s![.., .., 0..3]),
        alpha: channel(3),
        depth: channel(4),
        normals: image.clone().slice(s![.., .., 5..8]),
        median_depth: channel(8),
        distortion: channel(9),
        radii,
    }
}
