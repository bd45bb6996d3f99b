//! Per-surfel projection, forward (docs/renderer.md §9): the tangents L = J·R·S of the disk, the ray-to-splat
//! homography H = K·[t_u, t_v, μ_c] (camera space), the camera-facing normal from the plane the tangents span, the
//! AABB centre and 1σ extent from the dual conic (SurFhead `compute_aabb`), the screen radius, the bounding box of
//! the region a ray can hit above the alpha cut-off, the tile rectangle and SH colour.
//!
//! `trace_surfel` keeps every intermediate value in a `SurfelTrace`, which the backward (the sibling module
//! `project_backward`) replays instead of re-deriving it.

use glam::{Mat3, Vec2, Vec3};

use crate::splat::cpu::intersections::max_power;
use crate::splat::math::{quat_to_rotmat, sh_basis, sh_color_raw, sigmoid};
use crate::splat::surfel::{SurfelRadiusRule, SurfelSetup};
use crate::splat::TILE;

/// f32 lanes per projected surfel: H rows (u, v, w: 9), centre xy (2), opacity, r, g, b, normal (3), the cut-off
/// bounding box (x0, x1, y0, y1), radius, unused. The sort depth is H_w.z (lane 8), the centre's camera depth.
pub const SURFEL_STRIDE: usize = 24;

/// A bounding-box coordinate standing for "unbounded" (finite, so that WGSL handles it too).
pub const UNBOUNDED: f32 = 1e30;

/// One surfel's parameters as stored (pre-activation).
#[derive(Debug, Clone, Copy)]
pub struct SurfelParams<'a> {
    /// World position of the disk centre.
    pub mean: Vec3,
    /// Rotation as an unnormalised quaternion (w, x, y, z); its first two axes span the disk.
    pub quat: [f32; 4],
    /// Natural log of the two in-plane scales (world units).
    pub log_scale: Vec2,
    /// Opacity before the sigmoid.
    pub logit_opacity: f32,
    /// K·3 coefficients, coefficient-major: sh[k*3 + channel].
    pub sh: &'a [f32],
    /// The SurFhead deformation J of L = J·R·S (world), `None` for the identity.
    pub jacobian: Option<Mat3>,
}

/// A surfel after projection: what the rasteriser reads, plus its tile rectangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectedSurfel {
    /// Rows H_u, H_v, H_w of the homography H = K·[t_u, t_v, μ_c] from disk coordinates (u, v, 1) to pixels.
    pub h: [Vec3; 3],
    /// AABB centre in pixels (the low-pass filter's centre).
    pub xy: Vec2,
    /// Activated opacity.
    pub opacity: f32,
    /// SH colour (+0.5 offset), clamped at zero.
    pub color: Vec3,
    /// Unit normal in camera space, facing the camera.
    pub normal: Vec3,
    /// Bounding box (x0, x1, y0, y1) in pixels of the pixels whose ray hits the disk above the alpha cut-off;
    /// ±[`UNBOUNDED`] when that region reaches the camera plane.
    pub bbox: [f32; 4],
    /// Screen radius in pixels, by the configured [`SurfelRadiusRule`].
    pub radius: f32,
    /// Tile rectangle [x0, x1) × [y0, y1).
    pub rect: [u32; 4],
}

impl ProjectedSurfel {
    /// Camera depth of the centre (the sort key).
    pub fn depth(&self) -> f32 {
        self.h[2].z
    }

    /// Packs into the [`SURFEL_STRIDE`] layout.
    pub fn pack(&self) -> [f32; SURFEL_STRIDE] {
        let [u, v, w] = self.h;
        let (c, n, b) = (self.color, self.normal, self.bbox);
        [
            u.x,
            u.y,
            u.z,
            v.x,
            v.y,
            v.z,
            w.x,
            w.y,
            w.z,
            self.xy.x,
            self.xy.y,
            self.opacity,
            c.x,
            c.y,
            c.z,
            n.x,
            n.y,
            n.z,
            b[0],
            b[1],
            b[2],
            b[3],
            self.radius,
            0.0,
        ]
    }
}

/// The K matrix applied to a camera-space vector: (f_x v_x + c_x v_z, f_y v_y + c_y v_z, v_z).
#[inline]
pub(super) fn apply_k(v: Vec3, fx: f32, fy: f32, cx: f32, cy: f32) -> Vec3 {
    Vec3::new(fx * v.x + cx * v.z, fy * v.y + cy * v.z, v.z)
}

/// a·diag(1, 1, −w)·b, the bilinear form of the dual conic of the disk u² + v² = 1/w.
#[inline]
pub(super) fn dual(a: Vec3, b: Vec3, w: f32) -> f32 {
    a.x * b.x + a.y * b.y - w * a.z * b.z
}

/// Intermediate values of one surfel's projection, shared by the forward and the backward.
pub(super) struct SurfelTrace {
    pub(super) q: [f32; 4],
    pub(super) q_norm: f32,
    pub(super) rot: Mat3,
    pub(super) scale: Vec2,
    pub(super) jac: Mat3,
    /// Unscaled world tangents J·R[:,0] and J·R[:,1].
    pub(super) a0: Vec3,
    pub(super) a1: Vec3,
    /// Rows H_u, H_v, H_w.
    pub(super) h: [Vec3; 3],
    /// W·(a0 × a1), its length, and the sign (±1) that turns its direction towards the camera.
    pub(super) cross_c: Vec3,
    pub(super) cross_len: f32,
    pub(super) flip: f32,
    /// H_w·diag(1,1,−1)·H_w (negative for a disk in front of the camera plane).
    pub(super) dist: f32,
    pub(super) xy: Vec2,
    pub(super) extent: Vec2,
    pub(super) opacity: f32,
    pub(super) view_dir: Vec3,
    pub(super) view_dist: f32,
    pub(super) color_raw: Vec3,
}

impl SurfelTrace {
    /// The unit normal in camera space, facing the camera.
    pub(super) fn normal(&self) -> Vec3 {
        self.cross_c * (self.flip / self.cross_len)
    }
}

/// Whether all parameters are finite (a NaN or infinity culls the surfel).
fn finite(p: &SurfelParams) -> bool {
    let jac_ok = p.jacobian.is_none_or(|j| j.is_finite());
    p.mean.is_finite()
        && p.log_scale.is_finite()
        && p.quat.iter().all(|v| v.is_finite())
        && p.logit_opacity.is_finite()
        && jac_ok
}

/// Runs the projection up to the point where a surfel is culled or fully described.
pub(super) fn trace_surfel(p: &SurfelParams, setup: &SurfelSetup) -> Option<SurfelTrace> {
    let cam = &setup.camera;
    let opts = &setup.options;
    if !finite(p) {
        return None;
    }
    let q_norm2 = p.quat.iter().map(|v| v * v).sum::<f32>();
    if !(q_norm2 >= 1e-12) {
        return None;
    }
    let q_norm = q_norm2.sqrt();
    let q = p.quat.map(|v| v / q_norm);
    let w = cam.rotation();
    let mu_c = w * p.mean + cam.translation();
    if !(mu_c.z > opts.near && mu_c.z < opts.far) {
        return None;
    }
    let rot = quat_to_rotmat(q);
    let scale = p.log_scale.map(f32::exp);
    let jac = p.jacobian.unwrap_or(Mat3::IDENTITY);
    let a0 = jac * rot.col(0);
    let a1 = jac * rot.col(1);
    let (fx, fy, cx, cy) = (cam.fx, cam.fy, cam.cx, cam.cy);
    let h0 = apply_k(w * a0 * scale.x, fx, fy, cx, cy);
    let h1 = apply_k(w * a1 * scale.y, fx, fy, cx, cy);
    let h2 = apply_k(mu_c, fx, fy, cx, cy);
    let h = [Vec3::new(h0.x, h1.x, h2.x), Vec3::new(h0.y, h1.y, h2.y), Vec3::new(h0.z, h1.z, h2.z)];
    let cross_c = w * a0.cross(a1);
    let cross_len = cross_c.length();
    if !(cross_len > 1e-30 && cross_len.is_finite()) {
        return None;
    }
    let flip = if cross_c.dot(mu_c) > 0.0 { -1.0 } else { 1.0 };
    let dist = dual(h[2], h[2], 1.0);
    if !(dist < 0.0) {
        return None;
    }
    let xy = Vec2::new(dual(h[0], h[2], 1.0) / dist, dual(h[1], h[2], 1.0) / dist);
    let spread = Vec2::new(dual(h[0], h[0], 1.0) / dist, dual(h[1], h[1], 1.0) / dist);
    let extent = (xy * xy - spread).max(Vec2::splat(1e-4)).map(f32::sqrt);
    let opacity = sigmoid(p.logit_opacity);
    let to_mean = p.mean - cam.center();
    let view_dist = to_mean.length().max(1e-12);
    let view_dir = to_mean / view_dist;
    let basis = sh_basis(view_dir, setup.sh_active);
    let color_raw = sh_color_raw(p.sh, &basis, setup.sh_active);
    Some(SurfelTrace {
        q,
        q_norm,
        rot,
        scale,
        jac,
        a0,
        a1,
        h,
        cross_c,
        cross_len,
        flip,
        dist,
        xy,
        extent,
        opacity,
        view_dir,
        view_dist,
        color_raw,
    })
}

/// Bounding box of the pixels whose ray hits the disk at u² + v² ≤ r2 (the exact box of that conic), or the
/// unbounded box when the disk reaches the camera plane.
pub fn cutoff_bbox(h: &[Vec3; 3], r2: f32) -> [f32; 4] {
    let inv = 1.0 / r2;
    let dist = dual(h[2], h[2], inv);
    if !(r2 > 0.0) {
        return [UNBOUNDED, -UNBOUNDED, UNBOUNDED, -UNBOUNDED];
    }
    if !(dist < 0.0) {
        return [-UNBOUNDED, UNBOUNDED, -UNBOUNDED, UNBOUNDED];
    }
    let c = Vec2::new(dual(h[0], h[2], inv) / dist, dual(h[1], h[2], inv) / dist);
    let spread = Vec2::new(dual(h[0], h[0], inv) / dist, dual(h[1], h[1], inv) / dist);
    let e = (c * c - spread).max(Vec2::ZERO).map(f32::sqrt);
    [c.x - e.x, c.x + e.x, c.y - e.y, c.y + e.y]
}

/// The screen radius of the rule, from the 1σ extent.
fn radius_of(extent: Vec2, rule: SurfelRadiusRule) -> f32 {
    let e = extent.x.max(extent.y);
    match rule {
        SurfelRadiusRule::Surfhead => 3.0 * e.ceil(),
        SurfelRadiusRule::Gsplat => (3.33 * e).ceil(),
    }
}

/// Tile rectangle [x0, x1) × [y0, y1) of a square of half-width `r` around `xy`; `None` when empty.
fn tile_rect(xy: Vec2, r: f32, setup: &SurfelSetup) -> Option<[u32; 4]> {
    let (gw, gh) = setup.tile_grid();
    let tile = TILE as f32;
    let clamp_x = |v: f32| v.clamp(0.0, gw as f32) as u32;
    let clamp_y = |v: f32| v.clamp(0.0, gh as f32) as u32;
    let x0 = clamp_x(((xy.x - r) / tile).floor());
    let x1 = clamp_x(((xy.x + r) / tile).ceil());
    let y0 = clamp_y(((xy.y - r) / tile).floor());
    let y1 = clamp_y(((xy.y + r) / tile).ceil());
    (x1 > x0 && y1 > y0).then_some([x0, x1, y0, y1])
}

/// Projects one surfel; `None` when culled (non-finite, degenerate, behind the near plane, reaching the camera
/// plane with its 1σ disk, or off-screen).
pub fn project_surfel(p: &SurfelParams, setup: &SurfelSetup) -> Option<ProjectedSurfel> {
    let tr = trace_surfel(p, setup)?;
    if !tr.xy.is_finite() {
        return None;
    }
    let radius = radius_of(tr.extent, setup.options.radius_rule);
    if !(radius > 0.0) {
        return None;
    }
    let rect = tile_rect(tr.xy, radius, setup)?;
    let limit = max_power(tr.opacity, setup.options.smooth_cutoff);
    let bbox = cutoff_bbox(&tr.h, 2.0 * limit);
    Some(ProjectedSurfel {
        h: tr.h,
        xy: tr.xy,
        opacity: tr.opacity,
        color: tr.color_raw.max(Vec3::ZERO),
        normal: tr.normal(),
        bbox,
        radius,
        rect,
    })
}

/// Whether a surfel can reach any pixel centre of tile (tx, ty) above the alpha cut-off: its ray-hit box overlaps
/// the tile, or its low-pass disk ‖p − xy‖² ≤ `limit` does. `limit` is `max_power` of its opacity. The same test
/// as `reaches_tile` in `shaders/surfel_bin.wgsl`.
pub fn reaches_tile(xy: Vec2, bbox: [f32; 4], limit: f32, tx: u32, ty: u32) -> bool {
    let tile = TILE as f32;
    let (lo_x, lo_y) = (tx as f32 * tile + 0.5, ty as f32 * tile + 0.5);
    let (hi_x, hi_y) = (lo_x + tile - 1.0, lo_y + tile - 1.0);
    let ray = bbox[0] <= hi_x && bbox[1] >= lo_x && bbox[2] <= hi_y && bbox[3] >= lo_y;
    let dx = xy.x - xy.x.clamp(lo_x, hi_x);
    let dy = xy.y - xy.y.clamp(lo_y, hi_y);
    ray || dx * dx + dy * dy <= limit
}
