//! Writing a trained avatar: the world-space 3DGS PLY (with GA's `binding_0`), the bound avatar itself (local
//! Gaussians, binding, per-timestep head parameters) as safetensors, and `metrics.json`.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;

use super::checkpoint::{serialize_tensors, HostTensor};
use super::model::{Avatar, GAUSSIAN_GROUPS, HEAD_GROUPS};
use crate::files::write_atomically;
use crate::splat::ply::{write_ply, GaussianCloud};

/// Writes the avatar posed at `timestep` as a standard 3DGS PLY (world space) with the binding as `binding_0`.
pub fn write_point_cloud(path: &Path, avatar: &Avatar, timestep: usize) -> anyhow::Result<()> {
    let g = avatar.pose_current(timestep);
    let mut cloud = GaussianCloud::from_gaussians(&g);
    cloud.binding = Some(avatar.binding().iter().map(|&b| b as i32).collect());
    write_ply(path, &cloud).with_context(|| format!("writing {}", path.display()))
}

/// The bound avatar as named tensors: `gaussians/<group>` (local values), `binding` \[N\] i32,
/// `head/<name>` [T, ·] per-timestep parameters, `head/shape` [1, S], `head/static_offset` [1, V, 3], `faces` [F, 3].
pub fn avatar_tensors(avatar: &Avatar) -> BTreeMap<String, HostTensor> {
    let mut t = BTreeMap::new();
    for (name, g) in GAUSSIAN_GROUPS.iter().zip(&avatar.gaussians) {
        t.insert(format!("gaussians/{name}"), HostTensor::from_float(&g.value));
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
