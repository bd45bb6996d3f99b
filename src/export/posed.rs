//! The avatar posed at one frame, for the world-space exports (`ply`, `mesh`): the head parameters of a timestep,
//! optionally with the expression of a parameter file, and the INRIA 3DGS point cloud of that pose.
//!
//! `--expression NPZ` takes one frame of FLAME parameters (a VHAP `flame_param/NNNNN.npz` or a one-frame stacked
//! file): its `expr` replaces the timestep's expression, and its `jaw_pose`, `eyes_pose` and `neck_pose`, when
//! present, replace those too; the rigid head pose (rotation, translation) stays the timestep's.

use std::path::Path;

use super::resize_sh;
use crate::animate::frame::{avatar_frames, pose_avatar, MotionFrame};
use crate::avatar::model::sh_coeffs;
use crate::avatar::{Avatar, Posed};
use crate::data::npy::{read_npz, Npz};
use crate::error::input_error;
use crate::splat::ply::{write_ply, GaussianCloud};
use crate::splat::surfel::ply::write_surfel_ply;
use crate::splat::surfel::SurfelCloud;

/// The non-rigid part of one frame read from a parameter file.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpressionOverride {
    /// Expression coefficients.
    pub expr: Vec<f32>,
    /// Jaw rotation, when the file has it.
    pub jaw_pose: Option<[f32; 3]>,
    /// Eye rotations, when the file has them.
    pub eyes_pose: Option<[f32; 6]>,
    /// Neck rotation, when the file has it.
    pub neck_pose: Option<[f32; 3]>,
}

impl ExpressionOverride {
    /// `frame` with this expression (and jaw, eyes, neck where given).
    pub fn apply(&self, frame: &MotionFrame) -> MotionFrame {
        MotionFrame {
            expr: self.expr.clone(),
            jaw_pose: self.jaw_pose.unwrap_or(frame.jaw_pose),
            eyes_pose: self.eyes_pose.unwrap_or(frame.eyes_pose),
            neck_pose: self.neck_pose.unwrap_or(frame.neck_pose),
            ..frame.clone()
        }
    }
}

/// Reads one frame's expression from `path` for a head model with `n_expr` coefficients.
pub fn read_expression(path: &Path, n_expr: usize) -> anyhow::Result<ExpressionOverride> {
    let npz = read_npz(path)?;
    expression_of(&npz, n_expr).map_err(|m| input_error(path, m))
}

fn expression_of(npz: &Npz, n_expr: usize) -> Result<ExpressionOverride, String> {
    let expr = npz.get("expr").ok_or("missing the key `expr`")?;
    let rows = if expr.shape.len() >= 2 { expr.shape[0] } else { 1 };
    if rows != 1 {
        return Err(format!("holds {rows} frames; --expression takes a file of one frame"));
    }
    if expr.len() != n_expr {
        return Err(format!("`expr` has {} coefficients but the avatar's head model has {n_expr}", expr.len()));
    }
    fn fixed<const N: usize>(npz: &Npz, key: &str) -> Result<Option<[f32; N]>, String> {
        match npz.get(key) {
            None => Ok(None),
            Some(a) if a.len() == N => Ok(Some(a.to_f32().try_into().expect("N values"))),
            Some(a) => Err(format!("`{key}` has shape {:?}, expected one frame of {N}", a.shape)),
        }
    }
    let out = ExpressionOverride {
        expr: expr.to_f32(),
        jaw_pose: fixed::<3>(npz, "jaw_pose")?,
        eyes_pose: fixed::<6>(npz, "eyes_pose")?,
        neck_pose: fixed::<3>(npz, "neck_pose")?,
    };
    let values = out.expr.iter().chain(out.jaw_pose.iter().flatten()).chain(out.eyes_pose.iter().flatten());
    if !values.chain(out.neck_pose.iter().flatten()).all(|v| v.is_finite()) {
        return Err("non-finite values".into());
    }
    Ok(out)
}

/// The head parameters of `timestep` (checked against the avatar), with `expression` applied when given.
pub fn export_frame(
    avatar: &Avatar,
    timestep: usize,
    expression: Option<&ExpressionOverride>,
) -> anyhow::Result<MotionFrame> {
    let t = avatar.num_timesteps();
    if timestep >= t {
        return Err(input_error("--timestep", format!("{timestep} is out of range: the avatar has {t} timesteps")));
    }
    let frame = avatar_frames(avatar).swap_remove(timestep);
    Ok(expression.map_or_else(|| frame.clone(), |e| e.apply(&frame)))
}

/// A posed avatar as a world-space cloud (no binding), SH padded or truncated to the export's degree.
#[derive(Debug, Clone)]
pub enum PosedCloud {
    /// INRIA 3DGS layout: at degree 3 a vertex is the full 62 floats, 248 bytes.
    Gaussians(GaussianCloud),
    /// 2DGS layout (two scales), each surfel's Jacobian folded into its rotation and scales.
    Surfels(SurfelCloud),
}

impl PosedCloud {
    /// Writes the cloud as a binary PLY in its layout, atomically.
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        match self {
            PosedCloud::Gaussians(c) => write_ply(path, c),
            PosedCloud::Surfels(c) => write_surfel_ply(path, c, None),
        }
    }

    /// As 3D Gaussians, for 3DGS viewers: surfels become flat Gaussians (third scale a tenth of the smaller one).
    pub fn into_gaussian_cloud(self) -> GaussianCloud {
        match self {
            PosedCloud::Gaussians(c) => c,
            PosedCloud::Surfels(c) => c.to_flat_gaussians(0.1),
        }
    }
}

/// The avatar posed by `frame` as a world-space cloud, SH padded or truncated to `sh_degree`.
pub fn posed_cloud(avatar: &Avatar, frame: &MotionFrame, sh_degree: u32) -> PosedCloud {
    let to = sh_coeffs(sh_degree);
    match pose_avatar(avatar, frame) {
        Posed::Gaussians(g) => {
            let mut cloud = GaussianCloud::from_gaussians(&g);
            cloud.sh = resize_sh(&cloud.sh, cloud.len(), cloud.sh_coeffs(), to);
            cloud.sh_degree = sh_degree;
            PosedCloud::Gaussians(cloud)
        }
        Posed::Surfels(s) => {
            let mut cloud = SurfelCloud::from_surfels(&s).baked();
            cloud.sh = resize_sh(&cloud.sh, cloud.len(), cloud.sh_coeffs(), to);
            cloud.sh_degree = sh_degree;
            PosedCloud::Surfels(cloud)
        }
    }
}
