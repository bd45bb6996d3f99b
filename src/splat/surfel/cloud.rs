//! Surfels in host memory, and their conversion to the renderer's tensors and host buffers.

use burn::prelude::*;

use super::cpu::HostSurfels;
use super::Surfels;
use crate::splat::ply::GaussianCloud;

/// Surfels in host memory, in the stored parametrisation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SurfelCloud {
    /// N·3 positions.
    pub means: Vec<f32>,
    /// N·4 quaternions w, x, y, z.
    pub quats: Vec<f32>,
    /// N·2 log scales of the two disk axes.
    pub log_scales: Vec<f32>,
    /// N logit opacities.
    pub opacities: Vec<f32>,
    /// N·K·3 SH coefficients, coefficient-major.
    pub sh: Vec<f32>,
    /// SH degree (K = (degree+1)²).
    pub sh_degree: u32,
    /// N·9 row-major Jacobians J of L = J·R·S, if any.
    pub jacobians: Option<Vec<f32>>,
}

impl SurfelCloud {
    /// Number of surfels.
    pub fn len(&self) -> usize {
        self.opacities.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.opacities.is_empty()
    }

    /// SH coefficients per channel.
    pub fn sh_coeffs(&self) -> usize {
        ((self.sh_degree + 1) * (self.sh_degree + 1)) as usize
    }

    /// Surfels with the layout of a 3D cloud: the first two scales of each Gaussian span its disk.
    pub fn from_gaussian_cloud(cloud: &GaussianCloud) -> Self {
        Self {
            means: cloud.means.clone(),
            quats: cloud.quats.clone(),
            log_scales: cloud.log_scales.chunks_exact(3).flat_map(|s| [s[0], s[1]]).collect(),
            opacities: cloud.opacities.clone(),
            sh: cloud.sh.clone(),
            sh_degree: cloud.sh_degree,
            jacobians: None,
        }
    }

    /// Uploads to `device` as renderer tensors.
    pub fn to_surfels(&self, device: &Device) -> Surfels {
        let n = self.len();
        let k = self.sh_coeffs();
        Surfels {
            means: Tensor::from_data(TensorData::new(self.means.clone(), [n, 3]), device),
            quats: Tensor::from_data(TensorData::new(self.quats.clone(), [n, 4]), device),
            log_scales: Tensor::from_data(TensorData::new(self.log_scales.clone(), [n, 2]), device),
            logit_opacities: Tensor::from_data(TensorData::new(self.opacities.clone(), [n]), device),
            sh: Tensor::from_data(TensorData::new(self.sh.clone(), [n, k, 3]), device),
            jacobians: self
                .jacobians
                .as_ref()
                .map(|j| Tensor::from_data(TensorData::new(j.clone(), [n, 3, 3]), device)),
        }
    }

    /// The host buffers of the CPU renderer, with a background colour.
    pub fn host(&self, background: [f32; 3]) -> HostSurfels {
        HostSurfels {
            means: self.means.clone(),
            quats: self.quats.clone(),
            log_scales: self.log_scales.clone(),
            opacities: self.opacities.clone(),
            sh: self.sh.clone(),
            jacobians: self.jacobians.clone(),
            background,
            k: self.sh_coeffs(),
        }
    }
}
