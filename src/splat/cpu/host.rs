//! The renderer's buffers in host memory: the splats' parameters, the forward's results and the gradients.

use glam::Vec3;

use crate::splat::math::SplatParams;

/// The splats' stored parameters, read back to host memory.
#[derive(Debug, Clone, Default)]
pub struct HostSplats {
    pub means: Vec<f32>,
    pub quats: Vec<f32>,
    pub log_scales: Vec<f32>,
    pub opacities: Vec<f32>,
    /// N·K·3.
    pub sh: Vec<f32>,
    pub background: [f32; 3],
    /// SH coefficients per channel.
    pub k: usize,
}

impl HostSplats {
    /// Number of splats.
    pub fn len(&self) -> usize {
        self.opacities.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.opacities.is_empty()
    }

    /// The parameters of splat `i`.
    pub fn params(&self, i: usize) -> SplatParams<'_> {
        let v3 = |v: &[f32]| Vec3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]);
        SplatParams {
            mean: v3(&self.means),
            quat: [self.quats[4 * i], self.quats[4 * i + 1], self.quats[4 * i + 2], self.quats[4 * i + 3]],
            log_scale: v3(&self.log_scales),
            logit_opacity: self.opacities[i],
            sh: &self.sh[i * self.k * 3..(i + 1) * self.k * 3],
        }
    }
}

/// The result of a CPU forward, in host memory.
#[derive(Debug, Clone, Default)]
pub struct HostForward {
    /// H·W·5: r, g, b, alpha, accumulated depth.
    pub image: Vec<f32>,
    pub radii: Vec<f32>,
    /// N·PROJ_STRIDE (zeros for culled splats).
    pub projected: Vec<f32>,
    pub isect_ids: Vec<u32>,
    /// tiles + 1.
    pub tile_offsets: Vec<u32>,
    pub final_t: Vec<f32>,
    /// Absolute end (exclusive) in `isect_ids` of the composited prefix, per pixel.
    pub last: Vec<u32>,
}

/// Gradients in host memory, laid out like the inputs.
#[derive(Debug, Clone, Default)]
pub struct HostGrads {
    pub means: Vec<f32>,
    pub quats: Vec<f32>,
    pub log_scales: Vec<f32>,
    pub opacities: Vec<f32>,
    pub sh: Vec<f32>,
    pub background: [f32; 3],
    /// ‖∂L/∂μ₂‖ in NDC units per splat.
    pub probe: Vec<f32>,
}
