//! Scalar shaping functions shared by the distance field, the skinning weights and the blendshapes: a Hermite
//! smooth step and an isotropic Gaussian bump.

use glam::Vec3;

/// Hermite smoothstep from `e0` to `e1` (either order).
pub fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Isotropic Gaussian bump.
pub(super) fn bump(p: Vec3, c: Vec3, sigma: f32) -> f32 {
    (-(p - c).length_squared() / (2.0 * sigma * sigma)).exp()
}
