//! What a surfel render is asked for: the options (docs/renderer.md §9 with SurFhead's defaults) and the setup of
//! one render (camera, options, SH layout, whether per-splat Jacobians are given).

use crate::splat::op::StopRule;
use crate::splat::Camera;

/// How the reported screen radius (and so the tile rectangle) of a surfel follows from the extent of its 1σ
/// bounding box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SurfelRadiusRule {
    /// SurFhead and 2DGS: r = 3·ceil(max extent).
    Surfhead,
    /// gsplat: r = ceil(3.33·max extent).
    Gsplat,
}

/// Which depth-distortion sum the distortion channel holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistortionForm {
    /// SurFhead / diff-surfel: Σᵢ Σ_{j<i} wᵢ wⱼ (mᵢ − mⱼ)² of the mapped depth m = f/(f−n)·(1 − n/z).
    MappedDepth,
    /// gsplat: Σᵢ Σ_{j<i} 2 wᵢ wⱼ (zᵢ − zⱼ) of the camera depth z.
    Gsplat,
}

/// Surfel renderer options. The default is SurFhead parity.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SurfelOptions {
    /// Upper clamp of a surfel's alpha (SurFhead 0.99).
    pub max_alpha: f32,
    /// Near plane: surfels whose centre has camera depth ≤ near are culled, and ray hits nearer than it are
    /// skipped (SurFhead 0.2 for both).
    pub near: f32,
    /// Far plane: surfels whose centre has camera depth ≥ far are culled.
    pub far: f32,
    /// Active SH degree (0..=3), clamped to what the coefficients hold.
    pub sh_degree: u32,
    /// Screen-radius rule.
    pub radius_rule: SurfelRadiusRule,
    /// Early-stop comparison (SurFhead stops when T < 1e-4).
    pub stop_rule: StopRule,
    /// Which distortion sum to render.
    pub distortion: DistortionForm,
    /// Near depth n of the mapped depth (SurFhead `near_n` 0.2).
    pub distortion_near: f32,
    /// Far depth f of the mapped depth (SurFhead `far_n` 100).
    pub distortion_far: f32,
    /// Replace the hard 1/255 alpha cut-off by a C¹ band of this half-width (0 = hard). Only for finite-difference
    /// tests.
    pub smooth_cutoff: f32,
}

impl Default for SurfelOptions {
    fn default() -> Self {
        Self {
            max_alpha: 0.99,
            near: 0.2,
            far: 1e10,
            sh_degree: 3,
            radius_rule: SurfelRadiusRule::Surfhead,
            stop_rule: StopRule::Less,
            distortion: DistortionForm::MappedDepth,
            distortion_near: 0.2,
            distortion_far: 100.0,
            smooth_cutoff: 0.0,
        }
    }
}

impl SurfelOptions {
    /// The mapped depth m(z) = f/(f−n)·(1 − n/z) of the SurFhead distortion, and dm/dz.
    #[inline]
    pub fn mapped_depth(&self, z: f32) -> (f32, f32) {
        let (n, f) = (self.distortion_near, self.distortion_far);
        let scale = f / (f - n);
        (scale * (1.0 - n / z), scale * n / (z * z))
    }
}

/// Everything about one surfel render that is not a tensor.
#[derive(Debug, Clone, Copy)]
pub struct SurfelSetup {
    /// The camera rendered from (OpenCV axes, pixel intrinsics).
    pub camera: Camera,
    /// The renderer options.
    pub options: SurfelOptions,
    /// SH coefficients per channel in the input tensor (K).
    pub sh_coeffs: usize,
    /// Bases actually evaluated: min(K, (active degree + 1)²).
    pub sh_active: usize,
    /// Whether the op's Jacobian input holds one 3×3 matrix per surfel (else every J is the identity).
    pub jacobians: bool,
}

impl SurfelSetup {
    /// A setup for `camera` and `options` with K SH coefficients per channel.
    pub fn new(camera: Camera, options: SurfelOptions, sh_coeffs: usize, jacobians: bool) -> Self {
        let d = options.sh_degree.min(3) as usize;
        Self { camera, options, sh_coeffs, sh_active: sh_coeffs.min((d + 1) * (d + 1)), jacobians }
    }

    /// Tiles per row and per column.
    pub fn tile_grid(&self) -> (u32, u32) {
        crate::splat::tile_grid(&self.camera)
    }
}
