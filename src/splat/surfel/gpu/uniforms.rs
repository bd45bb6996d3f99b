//! The parameter blocks of the surfel passes: the 3D renderer's `CamParams` and `SplatInfo` filled from a surfel
//! setup, and the surfels' own [`SurfelInfo`] (the mirror of `shaders/surfel_params.wgsl`).

use crate::splat::gpu::uniforms::{CamParams, SplatInfo};
use crate::splat::op::StopRule;
use crate::splat::surfel::{DistortionForm, SurfelRadiusRule, SurfelSetup};
use crate::wgsl::wgsl_uniform;

wgsl_uniform! {
    /// The surfel options the kernels read (`surfel` in the shaders).
    pub struct SurfelInfo {
        /// 0: SurFhead's mapped depth, 1: gsplat's distortion.
        pub distortion: u32,
        /// 1 when the Jacobian buffer holds N row-major 3×3 matrices.
        pub jacobians: u32,
        /// 0: SurFhead 3·ceil(extent), 1: gsplat ceil(3.33·extent).
        pub radius_rule: u32,
        /// n of the mapped depth.
        pub dist_near: f32,
        /// f of the mapped depth.
        pub dist_far: f32,
    }
}

impl SurfelInfo {
    /// The block of `setup`.
    pub fn new(setup: &SurfelSetup) -> Self {
        let o = &setup.options;
        Self {
            distortion: matches!(o.distortion, DistortionForm::Gsplat) as u32,
            jacobians: setup.jacobians as u32,
            radius_rule: matches!(o.radius_rule, SurfelRadiusRule::Gsplat) as u32,
            dist_near: o.distortion_near,
            dist_far: o.distortion_far,
        }
    }
}

/// The camera block of a surfel render (no dilation: surfels have no EWA covariance).
pub fn cam_params(setup: &SurfelSetup) -> CamParams {
    let o = &setup.options;
    CamParams::of(&setup.camera, o.near, o.far, 0.0, o.max_alpha, o.smooth_cutoff)
}

/// The sizes block of a surfel render with `n` surfels, `m` intersections and a sort over `sort_size` keys.
pub fn splat_info(setup: &SurfelSetup, n: usize, m: usize, sort_size: usize) -> SplatInfo {
    let (tiles_x, tiles_y) = setup.tile_grid();
    let o = &setup.options;
    SplatInfo {
        n: n as u32,
        sh_coeffs: setup.sh_coeffs as u32,
        sh_active: setup.sh_active as u32,
        intersections: m as u32,
        width: setup.camera.width,
        height: setup.camera.height,
        tiles_x,
        tiles_y,
        radius_rule: matches!(o.radius_rule, SurfelRadiusRule::Gsplat) as u32,
        stop_rule: matches!(o.stop_rule, StopRule::LessEqual) as u32,
        antialiased: 0,
        sort_size: sort_size as u32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn surfel_info_mirrors_the_wgsl_struct() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/surfel_params.wgsl");
        crate::wgsl::layout::assert_mirrors_wgsl::<SurfelInfo>(path);
    }
}
