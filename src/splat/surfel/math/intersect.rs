//! Per-pixel ray–surfel intersection (docs/renderer.md §9), forward and backward: the two homogeneous planes
//! h_u = p_x·H_w − H_u and h_v = p_y·H_w − H_v through the pixel's ray, their intersection ζ = h_u × h_v in disk
//! coordinates (u, v) = (ζ_x/ζ_z, ζ_y/ζ_z), the ray branch ρ₃ = u² + v² against the low-pass fallback
//! ρ₂ = 2‖xy − p‖² for disks seen edge-on, σ = ½·min(ρ₃, ρ₂), and the depth at the hit (the ray's camera depth on
//! the ray branch, the centre's on the fallback). The WGSL mirror is `surfel_hit` in `shaders/surfel_common.wgsl`.

use glam::{Vec2, Vec3};

use super::ProjectedSurfel;
use crate::splat::cpu::intersections::max_power;
use crate::splat::math::cutoff;

/// A surfel as the rasteriser reads it, gathered per tile for locality.
#[derive(Debug, Clone, Copy)]
pub struct LocalSurfel {
    /// Rows H_u, H_v, H_w of the homography.
    pub h: [Vec3; 3],
    /// AABB centre in pixels.
    pub xy: Vec2,
    /// Activated opacity.
    pub opacity: f32,
    /// Colour.
    pub color: Vec3,
    /// Camera-space unit normal facing the camera.
    pub normal: Vec3,
    /// σ above which the surfel is certainly cut off (`max_power` of its opacity).
    pub max_power: f32,
}

impl LocalSurfel {
    /// The rasteriser's view of a projected surfel, with the cut-off pre-test for the smooth band `band`.
    pub fn from_projected(p: &ProjectedSurfel, band: f32) -> Self {
        Self {
            h: p.h,
            xy: p.xy,
            opacity: p.opacity,
            color: p.color,
            normal: p.normal,
            max_power: max_power(p.opacity, band),
        }
    }
}

/// One surfel evaluated at one pixel centre, with what the backward needs.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    /// Alpha after the clamp and the cut-off.
    pub alpha: f32,
    /// ∂alpha/∂(opacity·G) (0 where the clamp at max alpha is active).
    pub d_raw: f32,
    /// G = exp(−σ).
    pub gauss: f32,
    /// Camera depth at the hit.
    pub depth: f32,
    /// True on the ray branch (ρ₃ ≤ ρ₂), false on the low-pass fallback.
    pub ray: bool,
    /// Disk coordinates of the ray's hit.
    pub u: f32,
    /// Disk coordinates of the ray's hit.
    pub v: f32,
    /// The planes through the pixel's ray and their cross product.
    pub hu: Vec3,
    /// See `hu`.
    pub hv: Vec3,
    /// ζ = h_u × h_v.
    pub zeta: Vec3,
    /// xy − p.
    pub d: Vec2,
}

/// Evaluates `s` at pixel centre `p`; `None` when skipped (ray parallel to the disk, hit nearer than `near`,
/// below the alpha cut-off).
#[inline]
pub fn surfel_hit(s: &LocalSurfel, p: Vec2, near: f32, max_alpha: f32, band: f32) -> Option<Hit> {
    let [h_u, h_v, h_w] = s.h;
    let hu = p.x * h_w - h_u;
    let hv = p.y * h_w - h_v;
    let zeta = hu.cross(hv);
    if zeta.z == 0.0 {
        return None;
    }
    let u = zeta.x / zeta.z;
    let v = zeta.y / zeta.z;
    let rho3 = u * u + v * v;
    let d = s.xy - p;
    let rho2 = 2.0 * (d.x * d.x + d.y * d.y);
    let ray = rho3 <= rho2;
    let (sigma, depth) = if ray { (0.5 * rho3, u * h_w.x + v * h_w.y + h_w.z) } else { (0.5 * rho2, h_w.z) };
    if !(depth >= near && sigma <= s.max_power) {
        return None;
    }
    let gauss = (-sigma).exp();
    let raw = s.opacity * gauss;
    let (alpha, d_used) = cutoff(raw.min(max_alpha), band)?;
    let d_raw = if raw > max_alpha { 0.0 } else { d_used };
    Some(Hit { alpha, d_raw, gauss, depth, ray, u, v, hu, hv, zeta, d })
}

/// Backward of [`surfel_hit`]'s σ and depth: adds ∂L/∂H (rows u, v, w: lanes 0..9) and ∂L/∂xy (lanes 9..11) of
/// the surfel to `out`, from ∂L/∂σ and ∂L/∂depth at pixel centre `p`.
#[inline]
pub fn surfel_hit_backward(s: &LocalSurfel, hit: &Hit, p: Vec2, d_sigma: f32, d_depth: f32, out: &mut [f32]) {
    if hit.ray {
        let h_w = s.h[2];
        let du = d_sigma * hit.u + d_depth * h_w.x;
        let dv = d_sigma * hit.v + d_depth * h_w.y;
        let iz = 1.0 / hit.zeta.z;
        let d_zeta = Vec3::new(du * iz, dv * iz, -(du * hit.u + dv * hit.v) * iz);
        // ζ = h_u × h_v.
        let d_hu = hit.hv.cross(d_zeta);
        let d_hv = d_zeta.cross(hit.hu);
        let d_hw = d_depth * Vec3::new(hit.u, hit.v, 1.0) + p.x * d_hu + p.y * d_hv;
        for c in 0..3 {
            out[c] -= d_hu[c];
            out[3 + c] -= d_hv[c];
            out[6 + c] += d_hw[c];
        }
    } else {
        // σ = ‖xy − p‖², depth = H_w.z.
        out[9] += 2.0 * hit.d.x * d_sigma;
        out[10] += 2.0 * hit.d.y * d_sigma;
        out[8] += d_depth;
    }
}
