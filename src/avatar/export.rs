//! Writing a trained avatar: the world-space 3DGS PLY (with GA's `binding_0`), the bound avatar itself (local
//! Gaussians, binding, per-timestep head parameters) as safetensors, and `metrics.json`.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;

use super::checkpoint::{serialize_tensors, HostTensor};
use super::model::{Avatar, HEAD_GROUPS};
use super::posed::Posed;
use crate::files::write_atomically;
use crate::splat::ply::{write_ply, GaussianCloud};
use crate::splat::surfel::ply::write_surfel_ply;
use crate::splat::surfel::SurfelCloud;

/// Writes the avatar posed at `timestep` in world space with the binding as `binding_0`: a standard 3DGS PLY for
/// Gaussians, the 2DGS layout (two scales, Jacobians folded into rotation and scales) for surfels.
pub fn write_point_cloud(path: &Path, avatar: &Avatar, timestep: usize) -> anyhow::Result<()> {
    write_posed_ply(path, &avatar.pose_current(timestep), avatar.binding())
}

/// Writes posed primitives as [`write_point_cloud`] does.
pub fn write_posed_ply(path: &Path, posed: &Posed, binding: &[u32]) -> anyhow::Result<()> {
    let binding: Vec<i32> = binding.iter().map(|&b| b as i32).collect();
    match posed {
        Posed::Gaussians(g) => {
            let mut cloud = GaussianCloud::from_gaussians(g);
            cloud.binding = Some(binding);
            write_ply(path, &cloud).with_context(|| format!("writing {}", path.display()))
        }
        Posed::Surfels(s) => write_surfel_ply(path, &SurfelCloud::from_surfels(s), Some(&binding))
            .with_context(|| format!("writing {}", path.display())),
    }
}

/// The bound avatar as named tensors: `gaussians/<group>` (local values; a SurFhead avatar has two log-scale
/// columns and, with Jacobian blending, `gaussians/blend_weights`), `binding` \[N\] i32,
/// `head/<name>` [T, ·] per-timestep parameters, `head/shape` [1, S], `head/static_offset` [1, V, 3], `faces` [F, 3].
pub fn avatar_tensors(avatar: &Avatar) -> BTreeMap<String, HostTensor> {
    let mut t = BTreeMap::new();
    for g in &avatar.gaussians {
        t.insert(format!("gaussians/{}", g.name), HostTensor::from_float(&g.value));
    }
    for (name, g) in HEAD_GROUPS.iter().zip(&avatar.head_params) {
        t.insert(format!("head/{name}"), HostTensor::from_float(&g.value));
    }
    t.insert("head/shape".into(), HostTensor::from_float(&avatar.shape));
    t.insert("head/static_offset".into(), HostTensor::from_float(&avatar.static_offset));
    let binding: Vec<i32> = avatar.binding().iter().map(|&b| b as i32).collect();
    t.insert("binding".into(), HostTensor::I32 { shape: vec![binding.len()], data: binding });
    let faces: Vec<i32> = avatar.head.faces().iter().flatten().map(|&i| i as i32).collect();
    t.insert("faces".into(), HostTensor::I32 { shape: vec![faces.len() / 3, 3], data: faces });
    t
}

/// Writes [`avatar_tensors`] to `path` atomically.
pub fn write_avatar(path: &Path, avatar: &Avatar) -> anyhow::Result<()> {
    let bytes = serialize_tensors(&avatar_tensors(avatar))?;
    write_atomically(path, &bytes)
}

/// Number of Gaussians bound to each face (never zero after training).
pub fn faces_covered(avatar: &Avatar) -> usize {
    let counts = super::densify::face_counts(avatar.binding(), avatar.head.num_faces());
    counts.iter().filter(|&&c| c > 0).count()
}

/// Reads back the tensors of a file written by [`write_avatar`] (for tests and later stages).
pub fn read_avatar_tensors(path: &Path) -> anyhow::Result<BTreeMap<String, HostTensor>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    super::checkpoint::deserialize_tensors(&bytes).map_err(|e| crate::error::input_error(path, format!("{e:#}")))
}
