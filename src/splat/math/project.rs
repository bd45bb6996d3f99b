//! Per-splat projection, forward: quaternion → rotation, Σ = R S Sᵀ Rᵀ, EWA projection with the 1.3·tan(fov)
//! Jacobian clamp, 0.3 dilation, optional antialias compensation, conic, INRIA or gsplat radius, tile rectangle and
//! SH colour.
//!
//! `trace_projection` keeps every intermediate value in a `ProjectionTrace`, so that the backward (the sibling
//! module `project_backward`) replays exactly the same computation instead of re-deriving it.

use glam::{Mat3, Vec2, Vec3};

use super::raster::ALPHA_THRESHOLD;
use super::sh::{sh_basis, sh_color_raw};
use crate::splat::op::{RadiusRule, RenderSetup};
use crate::splat::TILE;

/// f32 lanes per projected splat: x, y, conic (a, b, c), opacity, r, g, b, depth, radius, unused.
pub const PROJ_STRIDE: usize = 12;

/// One splat's parameters as stored (pre-activation).
#[derive(Debug, Clone, Copy)]
pub struct SplatParams<'a> {
    /// World position.
    pub mean: Vec3,
    /// Rotation as an unnormalised quaternion (w, x, y, z).
    pub quat: [f32; 4],
    /// Natural log of the per-axis scales (world units).
    pub log_scale: Vec3,
    /// Opacity before the sigmoid.
    pub logit_opacity: f32,
    /// K·3 coefficients, coefficient-major: sh[k*3 + channel].
    pub sh: &'a [f32],
}

/// A splat after projection: what the rasteriser needs, plus its tile rectangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projected {
    /// Projected mean in pixels (OpenCV image axes; pixel centres at col + 0.5, row + 0.5).
    pub xy: Vec2,
    /// Inverse of the dilated 2D covariance [[a, b], [b, c]], stored as (a, b, c), in 1/pixels².
    pub conic: [f32; 3],
    /// Activated opacity (sigmoid of the logit, times the antialias compensation when enabled).
    pub opacity: f32,
    /// SH colour (+0.5 offset), clamped at zero.
    pub color: Vec3,
    /// Camera-space z (distance along the optical axis).
    pub depth: f32,
    /// Screen-space radius in pixels, by the configured [`RadiusRule`].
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

/// Matrix element (row i, column j).
#[inline]
pub(super) fn at(m: &Mat3, i: usize, j: usize) -> f32 {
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

/// The logistic function, the opacity activation.
pub(crate) fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Intermediate values of one splat's projection, shared by the forward and the backward.
pub(super) struct ProjectionTrace {
    pub(super) q: [f32; 4],
    pub(super) q_norm: f32,
    pub(super) rot: Mat3,
    pub(super) scale: Vec3,
    pub(super) t: Vec3,
    pub(super) clamped: [bool; 2],
    pub(super) u_clamped: [f32; 2],
    pub(super) j0: Vec3,
    pub(super) j1: Vec3,
    pub(super) cov_cam: Mat3,
    /// Dilated 2D covariance (a, b, c).
    pub(super) cov2: [f32; 3],
    pub(super) det: f32,
    /// Antialias compensation ρ (1 in classic mode).
    pub(super) rho: f32,
    pub(super) opacity: f32,
    pub(super) view_dir: Vec3,
    pub(super) view_dist: f32,
    pub(super) color_raw: Vec3,
}

/// Runs the projection up to the point where a splat is culled or fully described.
pub(super) fn trace_projection(p: &SplatParams, setup: &RenderSetup) -> Option<ProjectionTrace> {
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
}
