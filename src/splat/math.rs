//! Per-splat and per-pixel maths shared by the CPU rasteriser (and mirrored line by line in `shaders/`).
//!
//! Forward: quaternion → rotation, Σ = R S Sᵀ Rᵀ, EWA projection with the Jacobian clamp, 0.3 dilation, optional
//! antialias compensation, conic, INRIA radius and tile rectangle, SH colour. Backward: the exact vector–Jacobian
//! products of all of that (docs/renderer.md §7.2), including the view-direction path of SH and the quaternion
//! normalisation. Everything is f32 and written so that a NaN fails every guard.

use glam::{Mat3, Vec2, Vec3};

use super::op::{RadiusRule, RenderSetup, StopRule};
use super::TILE;

/// f32 lanes per projected splat: x, y, conic (a, b, c), opacity, r, g, b, depth, radius, unused.
pub const PROJ_STRIDE: usize = 12;
/// f32 lanes of a rasteriser gradient per intersection: xy (2), conic (3), opacity, colour (3), depth.
pub const RASTER_GRAD_STRIDE: usize = 10;
/// Alpha below which a splat is skipped at a pixel.
pub const ALPHA_THRESHOLD: f32 = 1.0 / 255.0;
/// Transmittance at which compositing stops.
pub const T_STOP: f32 = 1e-4;

pub const SH_C0: f32 = 0.282_094_8;
pub const SH_C1: f32 = 0.488_602_5;
pub const SH_C2: [f32; 5] = [1.092_548_5, -1.092_548_5, 0.315_391_57, -1.092_548_5, 0.546_274_2];
pub const SH_C3: [f32; 7] =
    [-0.590_043_6, 2.890_611_4, -0.457_045_8, 0.373_176_33, -0.457_045_8, 1.445_305_7, -0.590_043_6];

/// One splat's parameters as stored (pre-activation).
#[derive(Debug, Clone, Copy)]
pub struct SplatParams<'a> {
    pub mean: Vec3,
    pub quat: [f32; 4],
    pub log_scale: Vec3,
    pub logit_opacity: f32,
    /// K·3 coefficients, coefficient-major: sh[k*3 + channel].
    pub sh: &'a [f32],
}

/// A splat after projection: what the rasteriser needs, plus its tile rectangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projected {
    pub xy: Vec2,
    pub conic: [f32; 3],
    pub opacity: f32,
    pub color: Vec3,
    pub depth: f32,
    pub radius: f32,
    /// Tile rectangle [x0, x1) × [y0, y1).
    pub rect: [u32; 4],
}

impl Projected {
    /// Packs into the [`PROJ_STRIDE`] layout.
    pub fn pack(&self) -> [f32; PROJ_STRIDE] {
        [
            self.xy.x,
            self.xy.y,
            self.conic[0],
            self.conic[1],
            self.conic[2],
            self.opacity,
            self.color.x,
            self.color.y,
            self.color.z,
            self.depth,
            self.radius,
            0.0,
        ]
    }

    /// Number of tiles in the rectangle.
    pub fn tile_count(&self) -> u32 {
        (self.rect[1] - self.rect[0]) * (self.rect[3] - self.rect[2])
    }
}

/// Gradient of the loss with respect to one projected splat.
#[derive(Debug, Clone, Copy, Default)]
pub struct ProjectedGrad {
    pub xy: Vec2,
    pub conic: [f32; 3],
    pub opacity: f32,
    pub color: Vec3,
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
    pub mean: Vec3,
    pub quat: [f32; 4],
    pub log_scale: Vec3,
    pub logit_opacity: f32,
}

/// Matrix element (row i, column j).
#[inline]
fn at(m: &Mat3, i: usize, j: usize) -> f32 {
    m.col(j)[i]
}

/// A matrix from its rows.
#[inline]
fn from_rows(r0: Vec3, r1: Vec3, r2: Vec3) -> Mat3 {
    Mat3::from_cols(r0, r1, r2).transpose()
}

/// Rotation matrix of a unit quaternion (w, x, y, z).
pub fn quat_to_rotmat(q: [f32; 4]) -> Mat3 {
    let [w, x, y, z] = q;
    from_rows(
        Vec3::new(1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        Vec3::new(2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
        Vec3::new(2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
    )
}

/// Vector–Jacobian product of [`quat_to_rotmat`]: gradient of the unit quaternion from the matrix gradient.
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
fn sh_color_raw(sh: &[f32], basis: &[f32; 16], n: usize) -> Vec3 {
    let mut c = Vec3::splat(0.5);
    for (k, &y) in basis.iter().enumerate().take(n) {
        c += y * Vec3::new(sh[k * 3], sh[k * 3 + 1], sh[k * 3 + 2]);
    }
    c
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Intermediate values of one splat's projection, shared by the forward and the backward.
struct ProjectionTrace {
    q: [f32; 4],
    q_norm: f32,
    rot: Mat3,
    scale: Vec3,
    t: Vec3,
    clamped: [bool; 2],
    u_clamped: [f32; 2],
    j0: Vec3,
    j1: Vec3,
    cov_cam: Mat3,
    /// Dilated 2D covariance (a, b, c).
    cov2: [f32; 3],
    det: f32,
    /// Antialias compensation ρ (1 in classic mode).
    rho: f32,
    opacity: f32,
    view_dir: Vec3,
    view_dist: f32,
    color_raw: Vec3,
}

/// Runs the projection up to the point where a splat is culled or fully described.
fn trace_projection(p: &SplatParams, setup: &RenderSetup) -> Option<ProjectionTrace> {
    let cam = &setup.camera;
    let opts = &setup.options;
    let finite = p.mean.is_finite() && p.log_scale.is_finite() && p.quat.iter().all(|v| v.is_finite());
    if !(finite && p.logit_opacity.is_finite()) {
        return None;
    }
    let q_norm2 = p.quat.iter().map(|v| v * v).sum::<f32>();
    if !(q_norm2 >= 1e-12) {
        return None;
    }
    let q_norm = q_norm2.sqrt();
    let q = p.quat.map(|v| v / q_norm);
    let w = cam.rotation();
    let t = w * p.mean + cam.translation();
    if !(t.z > opts.near && t.z < opts.far) {
        return None;
    }
    let rot = quat_to_rotmat(q);
    let scale = p.log_scale.map(f32::exp);
    let m = rot * Mat3::from_diagonal(scale);
    let cov3 = m * m.transpose();
    let (fx, fy) = (cam.fx, cam.fy);
    let (width, height) = (cam.width as f32, cam.height as f32);
    let tan_fx = width / (2.0 * fx);
    let tan_fy = height / (2.0 * fy);
    let lim_x = [cam.cx / fx + 0.3 * tan_fx, (width - cam.cx) / fx + 0.3 * tan_fx];
    let lim_y = [cam.cy / fy + 0.3 * tan_fy, (height - cam.cy) / fy + 0.3 * tan_fy];
    let u = t.x / t.z;
    let v = t.y / t.z;
    let uc = u.clamp(-lim_x[0], lim_x[1]);
    let vc = v.clamp(-lim_y[0], lim_y[1]);
    let clamped = [uc != u, vc != v];
    let j0 = Vec3::new(fx / t.z, 0.0, -fx * uc / t.z);
    let j1 = Vec3::new(0.0, fy / t.z, -fy * vc / t.z);
    let cov_cam = w * cov3 * w.transpose();
    let a0 = j0.dot(cov_cam * j0);
    let b = j0.dot(cov_cam * j1);
    let c0 = j1.dot(cov_cam * j1);
    let det0 = a0 * c0 - b * b;
    let (a, c) = (a0 + opts.eps2d, c0 + opts.eps2d);
    let det = a * c - b * b;
    if !(det > 0.0) {
        return None;
    }
    let rho = if opts.antialiased { (det0 / det).max(0.0).sqrt() } else { 1.0 };
    let opacity = sigmoid(p.logit_opacity) * rho;
    let to_mean = p.mean - cam.center();
    let view_dist = to_mean.length().max(1e-12);
    let view_dir = to_mean / view_dist;
    let basis = sh_basis(view_dir, setup.sh_active);
    let color_raw = sh_color_raw(p.sh, &basis, setup.sh_active);
    Some(ProjectionTrace {
        q,
        q_norm,
        rot,
        scale,
        t,
        clamped,
        u_clamped: [uc, vc],
        j0,
        j1,
        cov_cam,
        cov2: [a, b, c],
        det,
        rho,
        opacity,
        view_dir,
        view_dist,
        color_raw,
    })
}

/// Pixel radius and tile rectangle of a projected splat; `None` when it touches no tile.
fn extent(tr: &ProjectionTrace, xy: Vec2, setup: &RenderSetup) -> Option<(f32, [u32; 4])> {
    let [a, _, c] = tr.cov2;
    let (rx, ry, radius) = match setup.options.radius_rule {
        RadiusRule::Inria3Sigma => {
            let mid = 0.5 * (a + c);
            let lambda = mid + (mid * mid - tr.det).max(0.1).sqrt();
            let r = (3.0 * lambda.sqrt()).ceil();
            (r, r, r)
        }
        RadiusRule::GsplatOpacityAware => {
            if !(tr.opacity >= ALPHA_THRESHOLD) {
                return None;
            }
            let k = (2.0 * (tr.opacity / ALPHA_THRESHOLD).ln()).sqrt().min(3.33);
            let rx = (k * a.sqrt()).ceil();
            let ry = (k * c.sqrt()).ceil();
            (rx, ry, rx.max(ry))
        }
    };
    if !(radius > 0.0) {
        return None;
    }
    let (gw, gh) = setup.tile_grid();
    let tile = TILE as f32;
    let clamp_x = |v: f32| v.clamp(0.0, gw as f32) as u32;
    let clamp_y = |v: f32| v.clamp(0.0, gh as f32) as u32;
    let x0 = clamp_x(((xy.x - rx) / tile).floor());
    let x1 = clamp_x(((xy.x + rx) / tile).ceil());
    let y0 = clamp_y(((xy.y - ry) / tile).floor());
    let y1 = clamp_y(((xy.y + ry) / tile).ceil());
    if x1 <= x0 || y1 <= y0 {
        return None;
    }
    Some((radius, [x0, x1, y0, y1]))
}

/// Projects one splat; `None` when culled (behind the near plane, degenerate, non-finite or off-screen).
pub fn project(p: &SplatParams, setup: &RenderSetup) -> Option<Projected> {
    let tr = trace_projection(p, setup)?;
    let cam = &setup.camera;
    let xy = Vec2::new(cam.fx * tr.t.x / tr.t.z + cam.cx, cam.fy * tr.t.y / tr.t.z + cam.cy);
    if !xy.is_finite() {
        return None;
    }
    let (radius, rect) = extent(&tr, xy, setup)?;
    let [a, b, c] = tr.cov2;
    let conic = [c / tr.det, -b / tr.det, a / tr.det];
    let color = tr.color_raw.max(Vec3::ZERO);
    Some(Projected { xy, conic, opacity: tr.opacity, color, depth: tr.t.z, radius, rect })
}

/// 2×2 symmetric matrix product helper: (A·B) for row-major [a00, a01, a10, a11].
fn mul2(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
    [a[0] * b[0] + a[1] * b[2], a[0] * b[1] + a[1] * b[3], a[2] * b[0] + a[3] * b[2], a[2] * b[1] + a[3] * b[3]]
}

/// Backward of [`project`]: from the gradient of the projected splat to the stored parameters. Writes the SH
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
    let n = setup.sh_active;
    let basis = sh_basis(tr.view_dir, n);
    let basis_grad = sh_basis_grad(tr.view_dir, n);
    let mut d_dir = Vec3::ZERO;
    for k in 0..n {
        let f = Vec3::new(p.sh[k * 3], p.sh[k * 3 + 1], p.sh[k * 3 + 2]);
        for ch in 0..3 {
            d_sh[k * 3 + ch] = basis[k] * d_color[ch];
        }
        d_dir += basis_grad[k] * f.dot(d_color);
    }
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

fn outer(a: Vec3, b: Vec3) -> Mat3 {
    Mat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// The alpha a splat contributes at a pixel, with the hard or smooth 1/255 cut-off.
/// Returns `(alpha_used, d alpha_used / d alpha)`, or `None` when the splat is skipped.
#[inline]
pub fn cutoff(alpha: f32, band: f32) -> Option<(f32, f32)> {
    if band <= 0.0 {
        return if alpha >= ALPHA_THRESHOLD { Some((alpha, 1.0)) } else { None };
    }
    let lo = ALPHA_THRESHOLD - band;
    if !(alpha > lo) {
        return None;
    }
    let s = ((alpha - lo) / (2.0 * band)).min(1.0);
    let h = s * s * (3.0 - 2.0 * s);
    let dh = if s < 1.0 { 6.0 * s * (1.0 - s) / (2.0 * band) } else { 0.0 };
    Some((alpha * h, h + alpha * dh))
}

/// Whether compositing stops before a splat that would leave transmittance `t_next`.
#[inline]
pub fn stops(t_next: f32, rule: StopRule) -> bool {
    match rule {
        StopRule::Less => t_next < T_STOP,
        StopRule::LessEqual => t_next <= T_STOP,
    }
}

/// σ = ½(Qa dx² + Qc dy²) + Qb dx dy for the offset d = μ₂ − p.
#[inline]
pub fn gaussian_power(conic: [f32; 3], dx: f32, dy: f32) -> f32 {
    0.5 * (conic[0] * dx * dx + conic[2] * dy * dy) + conic[1] * dx * dy
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_of_unit_quaternion_is_orthonormal() {
        let q = [0.3f32, -0.5, 0.2, 0.7];
        let n = q.iter().map(|v| v * v).sum::<f32>().sqrt();
        let r = quat_to_rotmat(q.map(|v| v / n));
        assert!((r * r.transpose()).abs_diff_eq(Mat3::IDENTITY, 1e-5));
        assert!((r.determinant() - 1.0).abs() < 1e-5);
    }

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

    #[test]
    fn smooth_cutoff_is_continuous_and_matches_hard_cutoff_far_from_the_band() {
        assert_eq!(cutoff(0.5, 0.0), Some((0.5, 1.0)));
        assert_eq!(cutoff(0.001, 0.0), None);
        let (a, _) = cutoff(0.5, 1e-3).unwrap();
        assert_eq!(a, 0.5);
        assert!(cutoff(ALPHA_THRESHOLD - 1.1e-3, 1e-3).is_none());
        let (lo, _) = cutoff(ALPHA_THRESHOLD - 0.999e-3, 1e-3).unwrap();
        assert!(lo < 1e-8);
    }
}
