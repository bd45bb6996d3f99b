//! Surfel PLY files in the layout 2DGS (hbb1/2d-gaussian-splatting, `GaussianModel.save_ply`) writes and 2DGS
//! viewers read: the 3DGS property list with two scales, `x y z nx ny nz f_dc_0..2 f_rest_* opacity scale_0
//! scale_1 rot_0..3`, binary little endian floats, plus GaussianAvatars' optional trailing `binding_0`.
//!
//! The format has no Jacobians, so a cloud that has them is written baked ([`SurfelCloud::baked`], exact). The
//! reader and writer are the 3DGS ones of [`crate::splat::ply`] with two scales; [`crate::splat::ply::ply_scale_count`]
//! tells the two kinds of file apart.

use std::path::Path;

use anyhow::Result;

use super::SurfelCloud;
use crate::splat::ply::{read_splats, write_splats, SplatArrays, SplatColumns};

/// Writes `cloud` (baked first if it has Jacobians) as a binary little-endian 2DGS PLY, with `binding_0` when
/// `binding` is given (one face index per surfel). Atomic like [`crate::splat::ply::write_ply`]: a temporary file
/// renamed into place.
pub fn write_surfel_ply(path: &Path, cloud: &SurfelCloud, binding: Option<&[i32]>) -> Result<()> {
    let baked;
    let cloud = if cloud.jacobians.is_some() {
        baked = cloud.baked();
        &baked
    } else {
        cloud
    };
    let arrays = SplatArrays {
        means: &cloud.means,
        quats: &cloud.quats,
        log_scales: &cloud.log_scales,
        opacities: &cloud.opacities,
        sh: &cloud.sh,
        sh_degree: cloud.sh_degree,
        scales: 2,
        binding,
    };
    write_splats(path, &arrays)
}

/// Reads a 2DGS surfel PLY (exactly two `scale_*` properties): the cloud (without Jacobians) and the face binding
/// if the file has `binding_0`. Every defect is one error line naming the file.
pub fn read_surfel_ply(path: &Path) -> Result<(SurfelCloud, Option<Vec<i32>>)> {
    let SplatColumns { means, quats, log_scales, opacities, sh, sh_degree, binding } = read_splats(path, 2)?;
    let cloud = SurfelCloud { means, quats, log_scales, opacities, sh, sh_degree, jacobians: None };
    Ok((cloud, binding))
}
