//! The renderer's buffers in host memory: the splats' parameters, the forward's results and the gradients.

use glam::Vec3;

use crate::splat::math::SplatParams;

/// The splats' stored parameters, read back to host memory.
#[derive(Debug, Clone, Default)]
pub struct HostSplats {
    /// World positions, N·3 row-major.
    pub means: Vec<f32>,
    /// Unnormalised quaternions (w, x, y, z), N·4 row-major.
    pub quats: Vec<f32>,
    /// Log scales, N·3 row-major.
    pub log_scales: Vec<f32>,
    /// Logit opacities, N.
    pub opacities: Vec<f32>,
    /// N·K·3.
    pub sh: Vec<f32>,
    /// Background colour (r, g, b) composited behind the splats.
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
    /// Pixel radius per splat, N (0 for culled splats).
    pub radii: Vec<f32>,
    /// N·PROJ_STRIDE (zeros for culled splats).
    pub projected: Vec<f32>,
    /// Splat index per tile intersection, sorted by (tile, depth).
    pub isect_ids: Vec<u32>,
    /// Start of each tile's range in `isect_ids`, row-major over the tile grid, plus the total at the end: tiles + 1.
    pub tile_offsets: Vec<u32>,
    /// Transmittance left after compositing, per pixel, H·W.
    pub final_t: Vec<f32>,
    /// Absolute end (exclusive) in `isect_ids` of the composited prefix, per pixel.
    pub last: Vec<u32>,
}

/// Gradients in host memory, laid out like the inputs.
#[derive(Debug, Clone, Default)]
pub struct HostGrads {
    /// Gradient of the means, N·3.
    pub means: Vec<f32>,
    /// Gradient of the unnormalised quaternions, N·4.
    pub quats: Vec<f32>,
    /// Gradient of the log scales, N·3.
    pub log_scales: Vec<f32>,
    /// Gradient of the logit opacities, N.
    pub opacities: Vec<f32>,
    /// Gradient of the SH coefficients, N·K·3.
    pub sh: Vec<f32>,
    /// Gradient of the background colour.
    pub background: [f32; 3],
    /// ‖∂L/∂μ₂‖ in NDC units per splat.
    pub probe: Vec<f32>,
}
