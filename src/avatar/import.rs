//! Reading a bound avatar back from `avatar.safetensors` (written by [`super::export::write_avatar`]), so commands
//! that come after `fit` — evaluation, animation — drive the same animatable avatar the run trained rather than
//! the PLY posed at one timestep.
//!
//! The file holds the local Gaussian groups, the binding, the per-timestep head parameters, the identity and the
//! face list; every shape is checked against the head model the avatar is bound to, so an avatar of one head model
//! is never silently posed on another.

use std::collections::BTreeMap;
use std::path::Path;

use burn::prelude::*;
use rand::SeedableRng;

use super::checkpoint::HostTensor;
use super::export::read_avatar_tensors;
use super::kind::AvatarKind;
use super::model::{Avatar, BLEND_WEIGHTS_GROUP, HEAD_GROUPS};
use super::optim::ParamGroup;
use crate::error::input_error;
use crate::head::{FlameParams, HeadModel};

/// Loads the avatar at `path` onto `head` (the head model it was trained with, on the device to use).
pub fn read_avatar(path: &Path, head: HeadModel) -> anyhow::Result<Avatar> {
    let tensors = read_avatar_tensors(path)?;
    avatar_from_tensors(&tensors, head).map_err(|msg| input_error(path, msg))
}

/// The avatar of `tensors`, or what is wrong with them.
fn avatar_from_tensors(tensors: &BTreeMap<String, HostTensor>, head: HeadModel) -> Result<Avatar, String> {
    check_faces(tensors, &head)?;
    let device = head.device().clone();
    let binding = binding_of(tensors, head.num_faces())?;
    let timesteps = float::<2>(tensors, "head/rotation", &device)?.dims()[0];
    if timesteps == 0 {
        return Err("the avatar has no timesteps".into());
    }
    let zeros = vec![FlameParams::zeros(head.n_shape(), head.n_expr()); timesteps];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let sh_rest = float::<2>(tensors, "gaussians/sh_rest", &device)?;
    let degree = sh_degree_of(sh_rest.dims()[1])?;
    let kind = kind_of(tensors)?;
    let mut avatar = Avatar::with_kind(kind, head, &zeros, degree, &mut rng).map_err(|e| e.to_string())?;
    let n = binding.len();
    for i in 0..avatar.gaussians.len() {
        let name = avatar.gaussians[i].name.clone();
        let cols = avatar.gaussians[i].cols();
        let value = float(tensors, &format!("gaussians/{name}"), &device)?;
        expect_shape(&format!("gaussians/{name}"), &value.dims(), &[n, cols])?;
        avatar.gaussians[i] = ParamGroup::new(&name, value);
    }
    for (i, name) in HEAD_GROUPS.iter().enumerate() {
        let cols = avatar.head_params[i].cols();
        let value = float(tensors, &format!("head/{name}"), &device)?;
        expect_shape(&format!("head/{name}"), &value.dims(), &[timesteps, cols])?;
        avatar.head_params[i] = ParamGroup::new(*name, value);
    }
    let shape: Tensor<2> = float(tensors, "head/shape", &device)?;
    expect_shape("head/shape", &shape.dims(), &avatar.shape.dims())?;
    let offset: Tensor<3> = float(tensors, "head/static_offset", &device)?;
    expect_shape("head/static_offset", &offset.dims(), &avatar.static_offset.dims())?;
    avatar.shape = shape;
    avatar.static_offset = offset;
    avatar.set_binding(binding);
    Ok(avatar)
}

/// The SH degree whose higher coefficients fill `cols` columns (degree 0 keeps a one-column placeholder).
/// The avatar kind the tensors describe: two log-scale columns are SurFhead surfels, with Jacobian blending when
/// the blend weights are present.
fn kind_of(tensors: &BTreeMap<String, HostTensor>) -> Result<AvatarKind, String> {
    let scales = tensors.get("gaussians/log_scales").ok_or("missing tensor `gaussians/log_scales`")?;
    match scales.shape().get(1) {
        Some(3) => Ok(AvatarKind::GaussianAvatars),
        Some(2) => Ok(AvatarKind::Surfhead {
            jacobian_blend: tensors.contains_key(&format!("gaussians/{BLEND_WEIGHTS_GROUP}")),
        }),
        _ => Err(format!("`gaussians/log_scales` has shape {:?}: neither 3 scales nor 2", scales.shape())),
    }
}

fn sh_degree_of(cols: usize) -> Result<u32, String> {
    if cols == 1 {
        return Ok(0);
    }
    (1..=4u32)
        .find(|&d| (super::model::sh_coeffs(d) - 1) * 3 == cols)
        .ok_or_else(|| format!("gaussians/sh_rest has {cols} columns, which is no SH degree"))
}

fn check_faces(tensors: &BTreeMap<String, HostTensor>, head: &HeadModel) -> Result<(), String> {
    let Some(HostTensor::I32 { shape, data }) = tensors.get("faces") else {
        return Err("missing the i32 tensor `faces`".into());
    };
    let same = shape.as_slice() == [head.num_faces(), 3]
        && data.iter().zip(head.faces().iter().flatten()).all(|(&a, &b)| a as u32 == b);
    if same {
        Ok(())
    } else {
        Err(format!(
            "the avatar is bound to a head model with {} faces that differs from the one given ({} faces); pass the \
             head model the run was trained with",
            shape.first().copied().unwrap_or(0),
            head.num_faces()
        ))
    }
}

fn binding_of(tensors: &BTreeMap<String, HostTensor>, faces: usize) -> Result<Vec<u32>, String> {
    let Some(HostTensor::I32 { data, .. }) = tensors.get("binding") else {
        return Err("missing the i32 tensor `binding`".into());
    };
    if data.iter().any(|&b| b < 0 || b as usize >= faces) {
        return Err("`binding` refers to faces the head model does not have".into());
    }
    Ok(data.iter().map(|&b| b as u32).collect())
}

fn float<const D: usize>(
    tensors: &BTreeMap<String, HostTensor>,
    name: &str,
    device: &Device,
) -> Result<Tensor<D>, String> {
    let t = tensors.get(name).ok_or_else(|| format!("missing tensor `{name}`"))?;
    t.to_float::<D>(device).ok_or_else(|| format!("`{name}` is not an f32 tensor of rank {D}"))
}

fn expect_shape(name: &str, got: &[usize], want: &[usize]) -> Result<(), String> {
    if got == want {
        Ok(())
    } else {
        Err(format!("`{name}` has shape {got:?}, expected {want:?}"))
    }
}
