//! Per-splat projection, backward: the exact vector–Jacobian products of [`super::project`] (docs/renderer.md §7.2),
//! from the rasteriser's gradient of a projected splat to its stored parameters, including the view-direction path
//! of SH and the quaternion normalisation. It replays the forward's `ProjectionTrace` rather than recomputing it.

use glam::{Mat3, Vec2, Vec3};

use super::project::{at, sigmoid, trace_projection, SplatParams};
use super::sh::sh_color_backward;
use crate::splat::op::RenderSetup;

/// f32 lanes of a rasteriser gradient per intersection: xy (2), conic (3), opacity, colour (3), depth.
pub const RASTER_GRAD_STRIDE: usize = 10;

/// Gradient of the loss with respect to one projected splat.
#[derive(Debug, Clone, Copy, Default)]
pub struct ProjectedGrad {
    /// Gradient of the pixel-space mean.
    pub xy: Vec2,
    /// Gradient of the conic (a, b, c), with b the single off-diagonal entry.
    pub conic: [f32; 3],
    /// Gradient of the activated opacity.
    pub opacity: f32,
    /// Gradient of the clamped colour.
    pub color: Vec3,
    /// Gradient of the camera-space depth.
    pub depth: f32,
}

impl ProjectedGrad {
    /// Reads the [`RASTER_GRAD_STRIDE`] layout.
    pub fn unpack(g: &[f32]) -> Self {
        Self {
            xy: Vec2::new(g[0], g[1]),
            conic: [g[2], g[3], g[4]],
            opacity: g[5],
            color: Vec3::new(g[6], g[7], g[8]),
            depth: g[9],
        }
    }
}

/// Gradient of the loss with respect to one splat's stored parameters (SH written separately).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ParamGrads {
    /// Gradient of the world position (including the SH view-direction path).
    pub mean: Vec3,
    /// Gradient of the stored, unnormalised quaternion (w, x, y, z).
    pub quat: [f32; 4],
    /// Gradient of the log scales.
    pub log_scale: Vec3,
    /// Gradient of the opacity logit.
    pub logit_opacity: f32,
}

/// Vector–Jacobian product of [`super::quat_to_rotmat`]: gradient of the unit quaternion from the matrix gradient.
pub fn quat_to_rotmat_vjp(q: [f32; 4], g: &Mat3) -> [f32; 4] {
    let [w, x, y, z] = q;
    let gm = |i, j| at(g, i, j);
    let dw = 2.0 * (-z * gm(0, 1) + y * gm(0, 2) + z * gm(1, 0) - x * gm(1, 2) - y * gm(2, 0) + x * gm(2, 1));
    let dx = 2.0
        * (y * gm(0, 1) + z * gm(0, 2) + y * gm(1, 0) - 2.0 * x * gm(1, 1) - w * gm(1, 2)
            + z * gm(2, 0)
            + w * gm(2, 1)
            - 2.0 * x * gm(2, 2));
    let dy = 2.0
        * (-2.0 * y * gm(0, 0) + x * gm(0, 1) + w * gm(0, 2) + x * gm(1, 0) + z * gm(1, 2) - w * gm(2, 0)
            + z * gm(2, 1)
            - 2.0 * y * gm(2, 2));
    let dz = 2.0
        * (-2.0 * z * gm(0, 0) - w * gm(0, 1) + x * gm(0, 2) + w * gm(1, 0) - 2.0 * z * gm(1, 1)
            + y * gm(1, 2)
            + x * gm(2, 0)
            + y * gm(2, 1));
    [dw, dx, dy, dz]
}

/// 2×2 symmetric matrix product helper: (A·B) for row-major [a00, a01, a10, a11].
fn mul2(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
    [a[0] * b[0] + a[1] * b[2], a[0] * b[1] + a[1] * b[3], a[2] * b[0] + a[3] * b[2], a[2] * b[1] + a[3] * b[3]]
}

/// Backward of [`super::project`]: from the gradient of the projected splat to the stored parameters. Writes the SH
/// gradient (K·3, zeros beyond the active bases) into `d_sh`. Returns zeros for culled splats.
pub fn project_backward(p: &SplatParams, setup: &RenderSetup, g: &ProjectedGrad, d_sh: &mut [f32]) -> ParamGrads {
    d_sh.iter_mut().for_each(|v| *v = 0.0);
    let Some(tr) = trace_projection(p, setup) else {
        return ParamGrads::default();
    };
    let cam = &setup.camera;
    let (fx, fy) = (cam.fx, cam.fy);
    let t = tr.t;
    let w = cam.rotation();

    // Colour: clamp mask, SH coefficients and the view direction.
    let mut d_color = g.color;
    for ch in 0..3 {
        if tr.color_raw[ch] < 0.0 {
            d_color[ch] = 0.0;
        }
    }
    let d_dir = sh_color_backward(p.sh, tr.view_dir, setup.sh_active, d_color, d_sh);
    let d_mean_sh = (d_dir - tr.view_dir * tr.view_dir.dot(d_dir)) / tr.view_dist;

    // Opacity, through the antialias compensation.
    let base_opacity = sigmoid(p.logit_opacity);
    let d_base_opacity = g.opacity * tr.rho;
    let d_logit = d_base_opacity * base_opacity * (1.0 - base_opacity);

    // Conic → dilated 2D covariance: G_Σ2 = −Q G_Q Q.
    let [a, b, c] = tr.cov2;
    let inv_det = 1.0 / tr.det;
    let q_mat = [c * inv_det, -b * inv_det, -b * inv_det, a * inv_det];
    let gq = [g.conic[0], 0.5 * g.conic[1], 0.5 * g.conic[1], g.conic[2]];
    let qgq = mul2(mul2(q_mat, gq), q_mat);
    let mut g2 = qgq.map(|v| -v);
    if setup.options.antialiased && tr.rho > 0.0 {
        // ∂ρ/∂Σ_orig = ½ (adj(Σ_orig)/(ρ·det) − ρ·Q), Σ_orig = Σ₂ − eps·I.
        let d_rho = g.opacity * base_opacity;
        let eps = setup.options.eps2d;
        let adj = [c - eps, -b, -b, a - eps];
        for i in 0..4 {
            g2[i] += d_rho * 0.5 * (adj[i] / (tr.rho * tr.det) - tr.rho * q_mat[i]);
        }
    }

    // Σ₂ = J Σc Jᵀ.
    let (j0, j1) = (tr.j0, tr.j1);
    let g_cov_cam = g2[0] * outer(j0, j0) + g2[1] * outer(j0, j1) + g2[2] * outer(j1, j0) + g2[3] * outer(j1, j1);
    let sc_j0 = tr.cov_cam * j0;
    let sc_j1 = tr.cov_cam * j1;
    let d_j0 = 2.0 * (g2[0] * sc_j0 + g2[1] * sc_j1);
    let d_j1 = 2.0 * (g2[2] * sc_j0 + g2[3] * sc_j1);

    // J (and μ₂, depth) → camera-space position t.
    let tz2 = t.z * t.z;
    let mut d_t = Vec3::ZERO;
    d_t.z += -fx / tz2 * d_j0.x - fy / tz2 * d_j1.y;
    if tr.clamped[0] {
        d_t.z += fx * tr.u_clamped[0] / tz2 * d_j0.z;
    } else {
        d_t.x += -fx / tz2 * d_j0.z;
        d_t.z += 2.0 * fx * t.x / (tz2 * t.z) * d_j0.z;
    }
    if tr.clamped[1] {
        d_t.z += fy * tr.u_clamped[1] / tz2 * d_j1.z;
    } else {
        d_t.y += -fy / tz2 * d_j1.z;
        d_t.z += 2.0 * fy * t.y / (tz2 * t.z) * d_j1.z;
    }
    d_t.x += fx / t.z * g.xy.x;
    d_t.y += fy / t.z * g.xy.y;
    d_t.z += -fx * t.x / tz2 * g.xy.x - fy * t.y / tz2 * g.xy.y;
    d_t.z += g.depth;

    // Σc = W Σ Wᵀ, Σ = M Mᵀ, M = R S.
    let g_cov3 = w.transpose() * g_cov_cam * w;
    let m = tr.rot * Mat3::from_diagonal(tr.scale);
    let g_m = (g_cov3 + g_cov3.transpose()) * m;
    let g_rot = g_m * Mat3::from_diagonal(tr.scale);
    let mut d_log_scale = Vec3::ZERO;
    for j in 0..3 {
        let mut s = 0.0;
        for i in 0..3 {
            s += at(&g_m, i, j) * at(&tr.rot, i, j);
        }
        d_log_scale[j] = s * tr.scale[j];
    }
    let dq_unit = quat_to_rotmat_vjp(tr.q, &g_rot);
    let dot = (0..4).map(|i| dq_unit[i] * tr.q[i]).sum::<f32>();
    let quat = [0, 1, 2, 3].map(|i| (dq_unit[i] - dot * tr.q[i]) / tr.q_norm);

    ParamGrads { mean: w.transpose() * d_t + d_mean_sh, quat, log_scale: d_log_scale, logit_opacity: d_logit }
}

/// The outer product a bᵀ.
fn outer(a: Vec3, b: Vec3) -> Mat3 {
    Mat3::from_cols(a * b.x, a * b.y, a * b.z)
}
