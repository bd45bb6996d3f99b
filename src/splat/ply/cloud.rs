//! Gaussians in host memory as a PLY holds them, and their conversion to and from the renderer's tensors.

use burn::prelude::*;

use super::columns::{SplatArrays, SplatColumns};
use crate::splat::Gaussians;

/// Gaussians in host memory, in the stored parametrisation (what a PLY holds).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GaussianCloud {
    /// N·3 positions.
    pub means: Vec<f32>,
    /// N·4 quaternions w, x, y, z.
    pub quats: Vec<f32>,
    /// N·3 log scales.
    pub log_scales: Vec<f32>,
    /// N logit opacities.
    pub opacities: Vec<f32>,
    /// N·K·3 SH coefficients, coefficient-major.
    pub sh: Vec<f32>,
    /// SH degree (K = (degree+1)²).
    pub sh_degree: u32,
    /// GaussianAvatars face binding, if present.
    pub binding: Option<Vec<i32>>,
}

impl GaussianCloud {
    /// Number of Gaussians.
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

    /// Uploads to `device` as renderer tensors.
    pub fn to_gaussians(&self, device: &Device) -> Gaussians {
        let n = self.len();
        let k = self.sh_coeffs();
        Gaussians {
            means: Tensor::from_data(TensorData::new(self.means.clone(), [n, 3]), device),
            quats: Tensor::from_data(TensorData::new(self.quats.clone(), [n, 4]), device),
            log_scales: Tensor::from_data(TensorData::new(self.log_scales.clone(), [n, 3]), device),
            logit_opacities: Tensor::from_data(TensorData::new(self.opacities.clone(), [n]), device),
            sh: Tensor::from_data(TensorData::new(self.sh.clone(), [n, k, 3]), device),
        }
    }

    /// Downloads renderer tensors.
    pub fn from_gaussians(g: &Gaussians) -> Self {
        let read = |t: Tensor<2>| t.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 tensor");
        let k = g.sh.dims()[1];
        let degree = (k as f32).sqrt().round() as u32 - 1;
        Self {
            means: read(g.means.clone()),
            quats: read(g.quats.clone()),
            log_scales: read(g.log_scales.clone()),
            opacities: g
                .logit_opacities
                .clone()
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("f32 tensor"),
            sh: read(g.sh.clone().flatten(1, 2)),
            sh_degree: degree,
            binding: None,
        }
    }

    /// The arrays the PLY writer reads.
    pub(super) fn arrays(&self) -> SplatArrays<'_> {
        SplatArrays {
            means: &self.means,
            quats: &self.quats,
            log_scales: &self.log_scales,
            opacities: &self.opacities,
            sh: &self.sh,
            sh_degree: self.sh_degree,
            scales: 3,
            binding: self.binding.as_deref(),
        }
    }

    /// The cloud of the columns read from a PLY with three scales.
    pub(super) fn from_columns(c: SplatColumns) -> Self {
        let SplatColumns { means, quats, log_scales, opacities, sh, sh_degree, binding } = c;
        Self { means, quats, log_scales, opacities, sh, sh_degree, binding }
    }
}
