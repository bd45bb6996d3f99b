//! Spherical-harmonics colour (degree ≤ 3) and its backward.
//!
//! The basis is evaluated at the unit view direction from the camera centre to the splat; the colour is
//! Σ_k Y_k(d) f_k + 0.5 before the clamp at zero. The backward gives the SH coefficient gradients and the gradient of
//! the view direction (through the basis derivatives), which the projection backward carries on to the mean.

use glam::Vec3;

/// Degree-0 real SH normalisation constant, 1/(2√π).
pub const SH_C0: f32 = 0.282_094_8;
/// Degree-1 real SH normalisation constant, √3/(2√π).
pub const SH_C1: f32 = 0.488_602_5;
/// Degree-2 real SH constants for bases 4..9 (the INRIA / gsplat values).
pub const SH_C2: [f32; 5] = [1.092_548_5, -1.092_548_5, 0.315_391_57, -1.092_548_5, 0.546_274_2];
/// Degree-3 real SH constants for bases 9..16 (the INRIA / gsplat values).
pub const SH_C3: [f32; 7] =
    [-0.590_043_6, 2.890_611_4, -0.457_045_8, 0.373_176_33, -0.457_045_8, 1.445_305_7, -0.590_043_6];

/// SH basis values Y_0..Y_{n-1} at unit direction d (n ≤ 16).
pub fn sh_basis(d: Vec3, n: usize) -> [f32; 16] {
    let (x, y, z) = (d.x, d.y, d.z);
    let mut b = [0.0f32; 16];
    b[0] = SH_C0;
    if n > 1 {
        b[1] = -SH_C1 * y;
        b[2] = SH_C1 * z;
        b[3] = -SH_C1 * x;
    }
    if n > 4 {
        let (xx, yy, zz) = (x * x, y * y, z * z);
        b[4] = SH_C2[0] * x * y;
        b[5] = SH_C2[1] * y * z;
        b[6] = SH_C2[2] * (2.0 * zz - xx - yy);
        b[7] = SH_C2[3] * x * z;
        b[8] = SH_C2[4] * (xx - yy);
        if n > 9 {
            b[9] = SH_C3[0] * y * (3.0 * xx - yy);
            b[10] = SH_C3[1] * x * y * z;
            b[11] = SH_C3[2] * y * (4.0 * zz - xx - yy);
            b[12] = SH_C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
            b[13] = SH_C3[4] * x * (4.0 * zz - xx - yy);
            b[14] = SH_C3[5] * z * (xx - yy);
            b[15] = SH_C3[6] * x * (xx - 3.0 * yy);
        }
    }
    b
}

/// Derivatives ∂Y_k/∂(x, y, z) of the SH basis at d, treating x, y, z as independent.
pub fn sh_basis_grad(d: Vec3, n: usize) -> [Vec3; 16] {
    let (x, y, z) = (d.x, d.y, d.z);
    let mut g = [Vec3::ZERO; 16];
    if n > 1 {
        g[1] = Vec3::new(0.0, -SH_C1, 0.0);
        g[2] = Vec3::new(0.0, 0.0, SH_C1);
        g[3] = Vec3::new(-SH_C1, 0.0, 0.0);
    }
    if n > 4 {
        let c = SH_C2;
        g[4] = Vec3::new(c[0] * y, c[0] * x, 0.0);
        g[5] = Vec3::new(0.0, c[1] * z, c[1] * y);
        g[6] = Vec3::new(-2.0 * c[2] * x, -2.0 * c[2] * y, 4.0 * c[2] * z);
        g[7] = Vec3::new(c[3] * z, 0.0, c[3] * x);
        g[8] = Vec3::new(2.0 * c[4] * x, -2.0 * c[4] * y, 0.0);
        if n > 9 {
            let c = SH_C3;
            let (xx, yy, zz) = (x * x, y * y, z * z);
            g[9] = Vec3::new(6.0 * c[0] * x * y, c[0] * (3.0 * xx - 3.0 * yy), 0.0);
            g[10] = Vec3::new(c[1] * y * z, c[1] * x * z, c[1] * x * y);
            g[11] = Vec3::new(-2.0 * c[2] * x * y, c[2] * (4.0 * zz - xx - 3.0 * yy), 8.0 * c[2] * y * z);
            g[12] = Vec3::new(-6.0 * c[3] * x * z, -6.0 * c[3] * y * z, c[3] * (6.0 * zz - 3.0 * xx - 3.0 * yy));
            g[13] = Vec3::new(c[4] * (4.0 * zz - 3.0 * xx - yy), -2.0 * c[4] * x * y, 8.0 * c[4] * x * z);
            g[14] = Vec3::new(2.0 * c[5] * x * z, -2.0 * c[5] * y * z, c[5] * (xx - yy));
            g[15] = Vec3::new(c[6] * (3.0 * xx - 3.0 * yy), -6.0 * c[6] * x * y, 0.0);
        }
    }
    g
}

/// Colour before the clamp: Σ_k Y_k(d) f_k + 0.5.
pub(crate) fn sh_color_raw(sh: &[f32], basis: &[f32; 16], n: usize) -> Vec3 {
    let mut c = Vec3::splat(0.5);
    for (k, &y) in basis.iter().enumerate().take(n) {
        c += y * Vec3::new(sh[k * 3], sh[k * 3 + 1], sh[k * 3 + 2]);
    }
    c
}

/// Backward of the SH colour: writes ∂L/∂f_k = Y_k(d)·∂L/∂c into `d_sh` for the `n` active bases and returns the
/// gradient of the view direction, Σ_k ∇Y_k(d) (f_k · ∂L/∂c). `d_color` must already carry the clamp mask.
pub(crate) fn sh_color_backward(sh: &[f32], dir: Vec3, n: usize, d_color: Vec3, d_sh: &mut [f32]) -> Vec3 {
    let basis = sh_basis(dir, n);
    let basis_grad = sh_basis_grad(dir, n);
    let mut d_dir = Vec3::ZERO;
    for k in 0..n {
        let f = Vec3::new(sh[k * 3], sh[k * 3 + 1], sh[k * 3 + 2]);
        for ch in 0..3 {
            d_sh[k * 3 + ch] = basis[k] * d_color[ch];
        }
        d_dir += basis_grad[k] * f.dot(d_color);
    }
    d_dir
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sh_basis_gradient_matches_finite_differences() {
        let d = Vec3::new(0.3, -0.4, 0.8);
        let g = sh_basis_grad(d, 16);
        let h = 1e-3;
        for axis in 0..3 {
            let mut e = Vec3::ZERO;
            e[axis] = h;
            let plus = sh_basis(d + e, 16);
            let minus = sh_basis(d - e, 16);
            for k in 0..16 {
                let num = (plus[k] - minus[k]) / (2.0 * h);
                assert!((num - g[k][axis]).abs() < 1e-3, "basis {k} axis {axis}: {num} vs {}", g[k][axis]);
            }
        }
    }
}
