//! The surfel renderer's buffers in host memory: the surfels' parameters, the forward's results and the gradients.

use glam::{Mat3, Vec2, Vec3};

use crate::splat::surfel::math::SurfelParams;

/// The surfels' stored parameters in host memory.
#[derive(Debug, Clone, Default)]
pub struct HostSurfels {
    /// World positions, N·3.
    pub means: Vec<f32>,
    /// Unnormalised quaternions (w, x, y, z), N·4.
    pub quats: Vec<f32>,
    /// Log scales of the two disk axes, N·2.
    pub log_scales: Vec<f32>,
    /// Logit opacities, N.
    pub opacities: Vec<f32>,
    /// SH coefficients, N·K·3.
    pub sh: Vec<f32>,
    /// Row-major 3×3 Jacobians J of L = J·R·S, N·9; `None` for identities.
    pub jacobians: Option<Vec<f32>>,
    /// Background colour.
    pub background: [f32; 3],
    /// SH coefficients per channel.
    pub k: usize,
}

impl HostSurfels {
    /// Number of surfels.
    pub fn len(&self) -> usize {
        self.opacities.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.opacities.is_empty()
    }

    /// The parameters of surfel `i`.
    pub fn params(&self, i: usize) -> SurfelParams<'_> {
        let jacobian = self.jacobians.as_ref().map(|j| {
            let m: [f32; 9] = j[9 * i..9 * i + 9].try_into().expect("nine entries");
            Mat3::from_cols_array(&m).transpose()
        });
        SurfelParams {
            mean: Vec3::new(self.means[3 * i], self.means[3 * i + 1], self.means[3 * i + 2]),
            quat: [self.quats[4 * i], self.quats[4 * i + 1], self.quats[4 * i + 2], self.quats[4 * i + 3]],
            log_scale: Vec2::new(self.log_scales[2 * i], self.log_scales[2 * i + 1]),
            logit_opacity: self.opacities[i],
            sh: &self.sh[i * self.k * 3..(i + 1) * self.k * 3],
            jacobian,
        }
    }
}

/// The result of a CPU forward, in host memory.
#[derive(Debug, Clone, Default)]
pub struct HostSurfelForward {
    /// H·W·[`crate::splat::surfel::SURFEL_CHANNELS`]: r, g, b, alpha, Σ w z, normal (3), median depth, distortion.
    pub image: Vec<f32>,
    /// Pixel radius per surfel, N (0 for culled surfels).
    pub radii: Vec<f32>,
    /// N·SURFEL_STRIDE (zeros for culled surfels).
    pub projected: Vec<f32>,
    /// Surfel index per tile intersection, sorted by (tile, depth).
    pub isect_ids: Vec<u32>,
    /// Start of each tile's range in `isect_ids`, plus the total: tiles + 1.
    pub tile_offsets: Vec<u32>,
    /// Transmittance left after compositing, H·W.
    pub final_t: Vec<f32>,
    /// The distortion's running sums at the end, H·W·2: (Σ w m, Σ w m²) in the mapped form, (Σ w z, 0) in
    /// gsplat's.
    pub dist_sums: Vec<f32>,
    /// Absolute end (exclusive) in `isect_ids` of the composited prefix, per pixel.
    pub last: Vec<u32>,
    /// Absolute index in `isect_ids` of the median-depth contributor per pixel, `u32::MAX` for none.
    pub median: Vec<u32>,
}

/// Gradients in host memory, laid out like the inputs.
#[derive(Debug, Clone, Default)]
pub struct HostSurfelGrads {
    /// N·3.
    pub means: Vec<f32>,
    /// N·4.
    pub quats: Vec<f32>,
    /// N·2.
    pub log_scales: Vec<f32>,
    /// N.
    pub opacities: Vec<f32>,
    /// N·K·3.
    pub sh: Vec<f32>,
    /// N·9 (empty when the render had no Jacobians).
    pub jacobians: Vec<f32>,
    /// Gradient of the background colour.
    pub background: [f32; 3],
    /// ‖∂L/∂(screen translation)‖ in NDC units per surfel.
    pub probe: Vec<f32>,
}
