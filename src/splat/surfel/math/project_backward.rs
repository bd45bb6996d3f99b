//! Per-surfel projection, backward: the exact vector–Jacobian products of [`super::project_surfel`] from the
//! rasteriser's gradient of a projected surfel (H, centre, opacity, colour, normal) to its stored parameters and
//! its Jacobian, including the SH view-direction path and the quaternion normalisation. It replays the forward's
//! `SurfelTrace`.

use glam::{Mat3, Vec2, Vec3};

use super::project::{trace_surfel, SurfelParams};
use crate::splat::math::{quat_to_rotmat_vjp, sh_color_backward, sigmoid};
use crate::splat::surfel::SurfelSetup;

/// f32 lanes of a rasteriser gradient per intersection: H rows (9), centre xy (2), opacity, colour (3), normal (3).
pub const SURFEL_GRAD_STRIDE: usize = 18;

/// Gradient of the loss with respect to one projected surfel.
#[derive(Debug, Clone, Copy, Default)]
pub struct SurfelProjectedGrad {
    /// Gradient of the rows H_u, H_v, H_w.
    pub h: [Vec3; 3],
    /// Gradient of the AABB centre (through the low-pass fallback only).
    pub xy: Vec2,
    /// Gradient of the activated opacity.
    pub opacity: f32,
    /// Gradient of the clamped colour.
    pub color: Vec3,
    /// Gradient of the camera-space unit normal.
    pub normal: Vec3,
}

impl SurfelProjectedGrad {
    /// Reads the [`SURFEL_GRAD_STRIDE`] layout.
    pub fn unpack(g: &[f32]) -> Self {
        let v3 = |i: usize| Vec3::new(g[i], g[i + 1], g[i + 2]);
        Self { h: [v3(0), v3(3), v3(6)], xy: Vec2::new(g[9], g[10]), opacity: g[11], color: v3(12), normal: v3(15) }
    }

    /// The gradient of a screen-space translation of the surfel's whole footprint by δ (pixels), given its row
    /// H_w: a translation maps H_u → H_u + δ_x H_w, H_v → H_v + δ_y H_w and moves the centre by δ. This is the
    /// surfel's counterpart of ∂L/∂μ₂, the densification statistic.
    pub fn translation(&self, h_w: Vec3) -> Vec2 {
        Vec2::new(self.h[0].dot(h_w) + self.xy.x, self.h[1].dot(h_w) + self.xy.y)
    }
}

/// Gradient of the loss with respect to one surfel's stored parameters (SH written separately).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SurfelParamGrads {
    /// Gradient of the world position (including the SH view-direction path).
    pub mean: Vec3,
    /// Gradient of the stored, unnormalised quaternion (w, x, y, z).
    pub quat: [f32; 4],
    /// Gradient of the two log scales.
    pub log_scale: Vec2,
    /// Gradient of the opacity logit.
    pub logit_opacity: f32,
    /// Gradient of the Jacobian J, row-major.
    pub jacobian: [f32; 9],
}

/// Backward of [`super::project_surfel`]: from the gradient of the projected surfel to the stored parameters.
/// Writes the SH gradient (K·3, zeros beyond the active bases) into `d_sh`. Returns zeros for culled surfels.
pub fn project_surfel_backward(
    p: &SurfelParams,
    setup: &SurfelSetup,
    g: &SurfelProjectedGrad,
    d_sh: &mut [f32],
) -> SurfelParamGrads {
    d_sh.iter_mut().for_each(|v| *v = 0.0);
    let Some(tr) = trace_surfel(p, setup) else {
        return SurfelParamGrads::default();
    };
    let cam = &setup.camera;
    let w = cam.rotation();
    let wt = w.transpose();

    // Colour: clamp mask, SH coefficients and the view direction.
    let mut d_color = g.color;
    for ch in 0..3 {
        if tr.color_raw[ch] < 0.0 {
            d_color[ch] = 0.0;
        }
    }
    let d_dir = sh_color_backward(p.sh, tr.view_dir, setup.sh_active, d_color, d_sh);
    let d_mean_sh = (d_dir - tr.view_dir * tr.view_dir.dot(d_dir)) / tr.view_dist;

    let opacity = sigmoid(p.logit_opacity);
    let d_logit = g.opacity * opacity * (1.0 - opacity);

    // AABB centre xy = (H_u·t·H_w, H_v·t·H_w) / (H_w·t·H_w), t = diag(1, 1, −1).
    let [h_u, h_v, h_w] = tr.h;
    let t = Vec3::new(1.0, 1.0, -1.0);
    let d_cu = g.xy.x / tr.dist;
    let d_cv = g.xy.y / tr.dist;
    let d_dist = -(g.xy.x * tr.xy.x + g.xy.y * tr.xy.y) / tr.dist;
    let dh =
        [g.h[0] + d_cu * t * h_w, g.h[1] + d_cv * t * h_w, g.h[2] + t * (d_cu * h_u + d_cv * h_v + 2.0 * d_dist * h_w)];

    // Rows of H → its columns K·t_u, K·t_v, K·μ_c → Kᵀ.
    let (fx, fy, cx, cy) = (cam.fx, cam.fy, cam.cx, cam.cy);
    let k_t = |c: usize| {
        let v = Vec3::new(dh[0][c], dh[1][c], dh[2][c]);
        Vec3::new(fx * v.x, fy * v.y, cx * v.x + cy * v.y + v.z)
    };
    let (d_tu, d_tv, d_mu_c) = (k_t(0), k_t(1), k_t(2));

    // Normal: n = flip · W(a0 × a1)/‖·‖.
    let n_hat = tr.cross_c / tr.cross_len;
    let d_nhat = g.normal * tr.flip;
    let d_cross = wt * ((d_nhat - n_hat * n_hat.dot(d_nhat)) / tr.cross_len);
    let mut d_a0 = tr.a1.cross(d_cross);
    let mut d_a1 = d_cross.cross(tr.a0);

    // Tangents t_u = W a0 s0, t_v = W a1 s1.
    let (d_tu_w, d_tv_w) = (wt * d_tu, wt * d_tv);
    d_a0 += tr.scale.x * d_tu_w;
    d_a1 += tr.scale.y * d_tv_w;
    let log_scale = Vec2::new(tr.scale.x * tr.a0.dot(d_tu_w), tr.scale.y * tr.a1.dot(d_tv_w));

    // a_k = J R[:,k].
    let (r0, r1) = (tr.rot.col(0), tr.rot.col(1));
    let jt = tr.jac.transpose();
    let g_rot = Mat3::from_cols(jt * d_a0, jt * d_a1, Vec3::ZERO);
    let mut jacobian = [0.0f32; 9];
    for i in 0..3 {
        for j in 0..3 {
            jacobian[3 * i + j] = d_a0[i] * r0[j] + d_a1[i] * r1[j];
        }
    }
    let dq_unit = quat_to_rotmat_vjp(tr.q, &g_rot);
    let dot = (0..4).map(|i| dq_unit[i] * tr.q[i]).sum::<f32>();
    let quat = [0, 1, 2, 3].map(|i| (dq_unit[i] - dot * tr.q[i]) / tr.q_norm);

    SurfelParamGrads { mean: wt * d_mu_c + d_mean_sh, quat, log_scale, logit_opacity: d_logit, jacobian }
}
