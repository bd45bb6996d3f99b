//! The two parameter blocks of the splat passes, mirrors of the structs in `shaders/splat_params.wgsl`: the camera
//! with the per-pixel options ([`CamParams`]) and the sizes and switches of one render ([`SplatInfo`]).

use crate::splat::op::{RadiusRule, RenderSetup, StopRule};
use crate::splat::Camera;
use crate::wgsl::wgsl_uniform;

wgsl_uniform! {
    /// The camera and the options the maths reads (`cam` in the shaders).
    pub struct CamParams {
        /// World-to-camera rotation, row-major.
        pub r00: f32,
        pub r01: f32,
        pub r02: f32,
        pub r10: f32,
        pub r11: f32,
        pub r12: f32,
        pub r20: f32,
        pub r21: f32,
        pub r22: f32,
        /// World-to-camera translation.
        pub tx: f32,
        pub ty: f32,
        pub tz: f32,
        /// Intrinsics in pixels.
        pub fx: f32,
        pub fy: f32,
        pub cx: f32,
        pub cy: f32,
        /// Camera centre in world space.
        pub center_x: f32,
        pub center_y: f32,
        pub center_z: f32,
        pub near: f32,
        pub far: f32,
        pub eps2d: f32,
        pub max_alpha: f32,
        /// Half-width of the smooth alpha cut-off band (0 = hard cut-off).
        pub smooth_cutoff: f32,
    }
}

wgsl_uniform! {
    /// Sizes and switches of one render (`info` in the shaders).
    pub struct SplatInfo {
        /// Splats (N).
        pub n: u32,
        /// SH coefficients per channel in the input (K).
        pub sh_coeffs: u32,
        /// SH bases evaluated.
        pub sh_active: u32,
        /// Tile intersections (M).
        pub intersections: u32,
        pub width: u32,
        pub height: u32,
        /// Tiles per row and per column.
        pub tiles_x: u32,
        pub tiles_y: u32,
        /// 0: INRIA 3σ, 1: gsplat opacity-aware.
        pub radius_rule: u32,
        /// 0: stop when T < 1e-4, 1: when T ≤ 1e-4.
        pub stop_rule: u32,
        /// 1 in antialiased mode.
        pub antialiased: u32,
        /// Keys the sort runs over (P, a power of two ≥ M).
        pub sort_size: u32,
    }
}

impl CamParams {
    /// The parameters of `setup`'s camera and options.
    pub fn new(setup: &RenderSetup) -> Self {
        let o = &setup.options;
        Self::of(&setup.camera, o.near, o.far, o.eps2d, o.max_alpha, o.smooth_cutoff)
    }

    /// The parameters of `camera` with the per-pixel options given one by one (the surfel renderer's way in).
    pub fn of(c: &Camera, near: f32, far: f32, eps2d: f32, max_alpha: f32, smooth_cutoff: f32) -> Self {
        let r = c.rotation();
        let t = c.translation();
        let centre = c.center();
        let row = |i: usize| [r.col(0)[i], r.col(1)[i], r.col(2)[i]];
        let [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]] = [row(0), row(1), row(2)];
        Self {
            r00,
            r01,
            r02,
            r10,
            r11,
            r12,
            r20,
            r21,
            r22,
            tx: t.x,
            ty: t.y,
            tz: t.z,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            center_x: centre.x,
            center_y: centre.y,
            center_z: centre.z,
            near,
            far,
            eps2d,
            max_alpha,
            smooth_cutoff,
        }
    }
}

impl SplatInfo {
    /// The block for `n` splats, `m` intersections and a sort over `sort_size` keys.
    pub fn new(setup: &RenderSetup, n: usize, m: usize, sort_size: usize) -> Self {
        let (tiles_x, tiles_y) = setup.tile_grid();
        let o = &setup.options;
        Self {
            n: n as u32,
            sh_coeffs: setup.sh_coeffs as u32,
            sh_active: setup.sh_active as u32,
            intersections: m as u32,
            width: setup.camera.width,
            height: setup.camera.height,
            tiles_x,
            tiles_y,
            radius_rule: matches!(o.radius_rule, RadiusRule::GsplatOpacityAware) as u32,
            stop_rule: matches!(o.stop_rule, StopRule::LessEqual) as u32,
            antialiased: o.antialiased as u32,
            sort_size: sort_size as u32,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wgsl::layout::assert_mirrors_wgsl;

    const PARAMS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/splat_params.wgsl");

    #[test]
    fn cam_params_mirror_the_wgsl_struct() {
        assert_mirrors_wgsl::<CamParams>(PARAMS);
    }

    #[test]
    fn splat_info_mirrors_the_wgsl_struct() {
        assert_mirrors_wgsl::<SplatInfo>(PARAMS);
    }
}
