//! The WGSL files prepended to the splat passes, so the maths lives in one place on the GPU side too:
//! `splat_params.wgsl` (the `CamParams` and `SplatInfo` structs every pass that binds `cam` or `info` declares),
//! `splat_common.wgsl` (the shared maths of the projection and rasterisation passes) and `splat_trace.wgsl` (the
//! projection of one splat, for the two projection passes).

use cubecl::CubeDim;

use crate::wgsl::WG;

pub const PARAMS: &str = include_str!("../../../shaders/splat_params.wgsl");
pub const COMMON: &str = include_str!("../../../shaders/splat_common.wgsl");
pub const TRACE: &str = include_str!("../../../shaders/splat_trace.wgsl");
/// The 3D splats' tile test and key fields for the shared emit pass.
pub const BIN: &str = include_str!("../../../shaders/splat_bin.wgsl");

/// The workgroup of the one-dimensional passes.
pub fn one_d() -> CubeDim {
    CubeDim::new_1d(WG)
}
