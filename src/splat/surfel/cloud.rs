//! Surfels in host memory, their conversion to and from the renderer's tensors and host buffers, the exact folding
//! of SurFhead's per-surfel Jacobians into rotation and scales ([`SurfelCloud::baked`]) and the flat-Gaussian
//! approximation for 3DGS viewers ([`SurfelCloud::to_flat_gaussians`]).
//!
//! Baking: the disk {J·R·S·x : ‖x‖ ≤ 1} is the image of the unit disk under the 3×2 matrix
//! L = J·[r₀ r₁]·diag(s₀, s₁). With its SVD L = U·Σ·Vᵀ the same set is {U·Σ·y : ‖y‖ ≤ 1} (V is orthogonal), so a
//! surfel with axes U[:,0], U[:,1], normal U[:,0] × U[:,1] and scales σ₀, σ₁ and no J is the same disk, with the
//! same Gaussian falloff over it. The 2×2 eigenproblem of LᵀL is solved in closed form in f64.

use burn::prelude::*;
use glam::{DMat3, DQuat, DVec3};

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

    /// Downloads renderer tensors (the SH degree follows from K).
    pub fn from_surfels(s: &Surfels) -> Self {
        let k = s.sh.dims()[1];
        Self {
            means: host_values(s.means.clone()),
            quats: host_values(s.quats.clone()),
            log_scales: host_values(s.log_scales.clone()),
            opacities: host_values(s.logit_opacities.clone()),
            sh: host_values(s.sh.clone()),
            sh_degree: (k as f64).sqrt().round() as u32 - 1,
            jacobians: s.jacobians.clone().map(host_values),
        }
    }

    /// The same surfels with every J folded exactly into rotation and scales, and no Jacobians (see the module
    /// doc). Renders equal the unbaked cloud's up to f32 rounding. A surfel the renderer culls for its J (non-finite,
    /// or a J that flattens the disk to a segment: ‖J·r₀ × J·r₁‖ ≤ 1e-30) or for a zero quaternion gets the zero
    /// quaternion, which the renderer culls too; a scale that underflows is kept at 1e-30 so its log stays
    /// finite. Without Jacobians this is a copy.
    pub fn baked(&self) -> SurfelCloud {
        let Some(jacobians) = &self.jacobians else {
            return self.clone();
        };
        let mut out = SurfelCloud { jacobians: None, ..self.clone() };
        for i in 0..self.len() {
            let disk = bake_disk(
                &self.quats[4 * i..4 * i + 4],
                &self.log_scales[2 * i..2 * i + 2],
                &jacobians[9 * i..9 * i + 9],
            );
            out.quats[4 * i..4 * i + 4].copy_from_slice(&disk.quat);
            out.log_scales[2 * i..2 * i + 2].copy_from_slice(&disk.log_scales);
        }
        out
    }

    /// 3D Gaussians for 3DGS viewers (and our WebGL viewer): the baked surfels with a third, normal axis of log
    /// scale ln(thickness·min(σ₀, σ₁)). An approximation: a 3DGS renderer projects the flat Gaussian with the EWA
    /// affine approximation and a low-pass dilation instead of intersecting rays with the disk, so disks seen
    /// obliquely or up close differ from the surfel render (a disk facing the camera agrees closely). `thickness`
    /// (> 0, clamped to the smallest positive f32) is relative to the smaller disk scale.
    pub fn to_flat_gaussians(&self, thickness: f32) -> GaussianCloud {
        let baked = self.baked();
        let ln_thickness = thickness.max(f32::MIN_POSITIVE).ln();
        let log_scales = baked.log_scales.chunks_exact(2).flat_map(|s| [s[0], s[1], s[0].min(s[1]) + ln_thickness]);
        GaussianCloud {
            means: baked.means,
            quats: baked.quats,
            log_scales: log_scales.collect(),
            opacities: baked.opacities,
            sh: baked.sh,
            sh_degree: baked.sh_degree,
            binding: None,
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

/// A tensor's values in host memory, row-major.
fn host_values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 tensor")
}

/// The smallest scale a baked axis gets, so that its log stays finite (a disk squashed almost to a segment).
const MIN_BAKED_SCALE: f64 = 1e-30;

/// One surfel's disk without a Jacobian: quaternion (w, x, y, z) and the two log scales.
#[derive(Debug, Clone, Copy, PartialEq)]
struct BakedDisk {
    quat: [f32; 4],
    log_scales: [f32; 2],
}

/// Folds the row-major J `jac` into the rotation `quat` and the log scales of one surfel.
fn bake_disk(quat: &[f32], log_scales: &[f32], jac: &[f32]) -> BakedDisk {
    let culled = BakedDisk { quat: [0.0; 4], log_scales: [log_scales[0], log_scales[1]] };
    let q = DQuat::from_xyzw(quat[1] as f64, quat[2] as f64, quat[3] as f64, quat[0] as f64);
    let j = DMat3::from_cols_array(&std::array::from_fn(|i| jac[i] as f64)).transpose();
    if !(q.length_squared() >= 1e-12) || !j.is_finite() {
        return culled;
    }
    let rot = DMat3::from_quat(q.normalize());
    let (a0, a1) = (j * rot.x_axis, j * rot.y_axis);
    if !(a0.cross(a1).length() > 1e-30) {
        return culled;
    }
    let (s0, s1) = ((log_scales[0] as f64).exp(), (log_scales[1] as f64).exp());
    let (u0, u1, sigma0, sigma1) = tangent_svd(a0 * s0, a1 * s1);
    let baked = DQuat::from_mat3(&DMat3::from_cols(u0, u1, u0.cross(u1))).normalize();
    let ln = |sigma: f64| sigma.max(MIN_BAKED_SCALE).ln() as f32;
    let disk = BakedDisk {
        quat: [baked.w as f32, baked.x as f32, baked.y as f32, baked.z as f32],
        log_scales: [ln(sigma0), ln(sigma1)],
    };
    let finite = disk.quat.iter().chain(&disk.log_scales).all(|v| v.is_finite());
    if finite {
        disk
    } else {
        culled
    }
}

/// The SVD of the 3×2 matrix [l0 l1] (rank 2, so σ₀ > 0): its unit left singular vectors, orthogonal to each
/// other, and the singular values σ₀ ≥ σ₁. The right singular vectors are (cos θ, sin θ) and (−sin θ, cos θ) with
/// tan 2θ = 2 l0·l1 / (l0·l0 − l1·l1), the closed-form eigenvectors of LᵀL; θ = 0 when σ₀ = σ₁.
fn tangent_svd(l0: DVec3, l1: DVec3) -> (DVec3, DVec3, f64, f64) {
    let (a, b, c) = (l0.dot(l0), l0.dot(l1), l1.dot(l1));
    let (sin, cos) = (0.5 * (2.0 * b).atan2(a - c)).sin_cos();
    let (v0, v1) = (l0 * cos + l1 * sin, l1 * cos - l0 * sin);
    let (sigma0, sigma1) = (v0.length(), v1.length());
    let u0 = v0 / sigma0;
    let u1 = (v1 - u0 * u0.dot(v1)).try_normalize().unwrap_or_else(|| u0.any_orthonormal_vector());
    (u0, u1, sigma0, sigma1)
}
