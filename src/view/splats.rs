//! The avatar posed at a timestep as the compact binary the browser viewer draws (`/api/splats`), made on demand
//! from the run's avatars and kept in a bounded cache.
//!
//! Layout, little endian: the 8 bytes `ABSPLAT1`, `u32` count N, `u32` floats per splat F (13), then N records
//! of F `f32`: world position x y z; the 3D covariance Σ = R S Sᵀ Rᵀ as its upper triangle xx xy xz yy yz zz
//! (R from the normalised quaternion, S = exp(log scale), as the renderer builds it); colour r g b from the SH DC
//! term (0.5 + C0·f_dc, clamped to \[0, 1\] — the view-independent part of the renderer's colour); opacity
//! (sigmoid of the logit). The 16-byte header keeps the records aligned for a `Float32Array`.

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;

use glam::{Mat3, Vec3};

use crate::avatar::Avatar;
use crate::export::posed::{export_frame, posed_cloud};
use crate::pipeline::run_avatar::Variant;
use crate::splat::math::{quat_to_rotmat, SH_C0};
use crate::splat::ply::GaussianCloud;

/// The first bytes of a splat buffer.
pub const MAGIC: &[u8; 8] = b"ABSPLAT1";
/// `f32` values per splat.
pub const FLOATS_PER_SPLAT: usize = 13;
/// Bytes before the first record.
pub const HEADER_BYTES: usize = 16;
/// Most bytes of splat buffers kept in the cache; older ones are dropped first.
const CACHE_BYTES: usize = 512 << 20;

/// The 3D covariance's upper triangle (xx xy xz yy yz zz) of a splat with quaternion `q` (w x y z, any norm) and
/// log scales `log_scale`.
pub fn covariance(q: [f32; 4], log_scale: [f32; 3]) -> [f32; 6] {
    let norm = q.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
    let rot = quat_to_rotmat(q.map(|v| v / norm));
    let m = rot * Mat3::from_diagonal(Vec3::from(log_scale.map(f32::exp)));
    let s = m * m.transpose();
    [s.x_axis.x, s.y_axis.x, s.z_axis.x, s.y_axis.y, s.z_axis.y, s.z_axis.z]
}

/// `cloud` (SH coefficient-major, any degree) as a splat buffer.
pub fn encode(cloud: &GaussianCloud) -> Vec<u8> {
    let n = cloud.len();
    let k = cloud.sh_coeffs();
    let mut out = Vec::with_capacity(HEADER_BYTES + n * FLOATS_PER_SPLAT * 4);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(n as u32).to_le_bytes());
    out.extend_from_slice(&(FLOATS_PER_SPLAT as u32).to_le_bytes());
    for i in 0..n {
        let q: [f32; 4] = cloud.quats[4 * i..4 * i + 4].try_into().expect("4 values");
        let s: [f32; 3] = cloud.log_scales[3 * i..3 * i + 3].try_into().expect("3 values");
        let dc = &cloud.sh[3 * k * i..3 * k * i + 3];
        let colour = [0, 1, 2].map(|c| (0.5 + SH_C0 * dc[c]).clamp(0.0, 1.0));
        let opacity = 1.0 / (1.0 + (-cloud.opacities[i]).exp());
        let record = cloud.means[3 * i..3 * i + 3].iter().copied().chain(covariance(q, s)).chain(colour);
        for v in record.chain([opacity]) {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// A cache entry's key: the variant (as its discriminant) and the timestep.
type CacheKey = (u8, usize);

/// The run's avatars and the splat buffers made from them so far.
pub struct SplatSource {
    avatars: Vec<(Variant, Avatar)>,
    cache: HashMap<CacheKey, Arc<[u8]>>,
    order: VecDeque<CacheKey>,
    cached_bytes: usize,
}

/// Why no splat buffer was made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SplatRequestError {
    /// The run has no such avatar.
    #[error("the run has no {0} avatar")]
    NoVariant(Variant),
    /// The timestep is past the avatar's last.
    #[error("timestep {t} is out of range: the avatar has {n} timesteps")]
    Timestep {
        /// Asked for.
        t: usize,
        /// Timesteps of the avatar.
        n: usize,
    },
}

impl SplatSource {
    /// A source drawing from `avatars`.
    pub fn new(avatars: Vec<(Variant, Avatar)>) -> Self {
        Self { avatars, cache: HashMap::new(), order: VecDeque::new(), cached_bytes: 0 }
    }

    /// The variants available, in the order given.
    pub fn variants(&self) -> Vec<Variant> {
        self.avatars.iter().map(|(v, _)| *v).collect()
    }

    /// The avatar `variant`, when the run has it.
    pub fn avatar(&self, variant: Variant) -> Option<&Avatar> {
        self.avatars.iter().find(|(v, _)| *v == variant).map(|(_, a)| a)
    }

    /// The splat buffer of `variant` posed at timestep `t` (made now or taken from the cache).
    pub fn splats(&mut self, variant: Variant, t: usize) -> Result<Arc<[u8]>, SplatRequestError> {
        if let Some(bytes) = self.cache.get(&(variant as u8, t)) {
            return Ok(bytes.clone());
        }
        let avatar = self.avatar(variant).ok_or(SplatRequestError::NoVariant(variant))?;
        let n = avatar.num_timesteps();
        let frame = export_frame(avatar, t, None).map_err(|_| SplatRequestError::Timestep { t, n })?;
        let bytes: Arc<[u8]> = encode(&posed_cloud(avatar, &frame, 0).into_gaussian_cloud()).into();
        self.remember((variant as u8, t), bytes.clone());
        Ok(bytes)
    }

    fn remember(&mut self, key: CacheKey, bytes: Arc<[u8]>) {
        self.cached_bytes += bytes.len();
        self.cache.insert(key, bytes);
        self.order.push_back(key);
        while self.cached_bytes > CACHE_BYTES && self.order.len() > 1 {
            let old = self.order.pop_front().expect("non-empty");
            if let Some(b) = self.cache.remove(&old) {
                self.cached_bytes -= b.len();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covariance_of_a_rotated_anisotropic_splat() {
        // 90° about z: the x scale (2) ends up along y.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let c = covariance([2.0 * h, 0.0, 0.0, 2.0 * h], [2f32.ln(), 0.5f32.ln(), 1f32.ln()]);
        let want = [0.25, 0.0, 0.0, 4.0, 0.0, 1.0];
        for (a, b) in c.iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "{c:?}");
        }
    }

    #[test]
    fn encoding_has_the_documented_layout() {
        let cloud = GaussianCloud {
            means: vec![1.0, 2.0, 3.0],
            quats: vec![1.0, 0.0, 0.0, 0.0],
            log_scales: vec![0.0; 3],
            opacities: vec![0.0],
            sh: vec![1.0, -10.0, 0.0],
            sh_degree: 0,
            binding: None,
        };
        let b = encode(&cloud);
        assert_eq!(&b[..8], MAGIC);
        assert_eq!(b.len(), HEADER_BYTES + 4 * FLOATS_PER_SPLAT);
        let f: Vec<f32> = b[16..].chunks(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
        assert_eq!(&f[..9], &[1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0]);
        assert!((f[9] - (0.5 + SH_C0)).abs() < 1e-6 && f[10] == 0.0 && f[11] == 0.5 && f[12] == 0.5);
    }
}
